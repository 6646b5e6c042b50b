"""Closest point of a path to a position: grid search over a gamma window, then safeguarded
Newton steps (row-wise, so one call serves one path or a fleet)."""

from __future__ import annotations

from typing import Callable

import numpy as np

EvalND = Callable[[np.ndarray, int], tuple[np.ndarray, ...]]
"""eval_nd(gamma, n) -> (p, d1, ..., d_n): a path and its gamma-derivatives, row k of gamma
belonging to row k of the result."""

DEFAULT_GRID = 32
"""Grid points of closest_gamma's search over [gamma_lo, gamma_hi]."""
DEFAULT_NEWTON = 6
"""Maximum safeguarded Newton steps of closest_gamma after the grid search."""


def closest_gamma_rows(
    eval_nd: EvalND, p, gamma_lo, gamma_hi, grid: int = DEFAULT_GRID,
    newton: int = DEFAULT_NEWTON,
) -> np.ndarray:
    """Row-wise argmin over gamma in [lo_k, hi_k] of |p_k - p_d,k(gamma)| (K,).

    ``eval_nd(gamma, n)`` returns (p, d1, ..., d_n) for gamma of shape (K,) or (K, G), row k of
    gamma belonging to row k of p. A grid of ``grid`` points per row finds the best sample; then
    at most ``newton`` safeguarded Newton steps on f = -(p - p_d)·d1 (half of d/dgamma |p - p_d|^2,
    f' = |d1|^2 - (p - p_d)·d2) inside the bracket of the neighbouring grid points, bisecting
    whenever Newton leaves the bracket or f' <= 0; it stops once every step is below
    1e-10 (1 + |gamma|) (Newton then has converged to ~1e-20). The result is never farther than
    the best grid sample.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"p must be (K, 3) [m], got shape {p.shape}")
    if int(grid) < 2:
        raise ValueError(f"grid must be >= 2, got {grid!r}")
    k = p.shape[0]
    lo = np.asarray(gamma_lo, dtype=float) + np.zeros(k)
    hi = np.asarray(gamma_hi, dtype=float) + np.zeros(k)
    if lo.shape != (k,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()
                                and (hi >= lo).all()):
        raise ValueError("closest_gamma needs finite gamma_lo <= gamma_hi, scalars or (K,)")
    spacing = (hi - lo) / (int(grid) - 1)
    g = lo[:, None] + spacing[:, None] * np.arange(int(grid))
    (pg,) = eval_nd(g, 0)
    dist2 = ((pg - p[:, None, :]) ** 2).sum(-1)
    i_best = dist2.argmin(1)
    rows = np.arange(k)
    gamma_grid = g[rows, i_best]
    dist2_grid = dist2[rows, i_best]
    a = np.maximum(lo, gamma_grid - spacing)
    b = np.minimum(hi, gamma_grid + spacing)
    gamma = gamma_grid
    for _ in range(int(newton)):
        pd, d1, d2 = eval_nd(gamma, 2)
        r = p - pd
        f = -(r * d1).sum(-1)
        fp = (d1 * d1 - r * d2).sum(-1)
        b = np.where(f > 0, gamma, b)
        a = np.where(f < 0, gamma, a)
        convex = fp > 0
        g_newton = gamma - f / np.where(convex, fp, np.inf)
        ok = convex & (g_newton >= a) & (g_newton <= b)
        g_next = np.where(ok, g_newton, 0.5 * (a + b))
        converged = (np.abs(g_next - gamma) <= 1e-10 * (1.0 + np.abs(gamma))).all()
        gamma = g_next
        if converged:
            break
    (pf,) = eval_nd(gamma, 0)
    dist2_final = ((pf - p) ** 2).sum(-1)
    return np.where(dist2_final <= dist2_grid, gamma, gamma_grid)
