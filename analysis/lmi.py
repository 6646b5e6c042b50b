"""Remark 1: the best certified rates from the LMIs (13), by SDP over a full X or by
eigenvalues over X = diag(I, x I); every X is rechecked by eigenvalues."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from analysis.graph_checks import check_graph
from analysis.lemma4 import lemma4_bound
from analysis.lpv import A_lists, block_X, check_13, check_gains, rates_of, satisfies_13


@dataclass(frozen=True, eq=False)
class LmiResult:
    """Best certified pair from the LMIs (13) (Remark 1).

    lambda_c, lambda_d [1/s]: rates X certifies (eigenvalues, so exact for this X); X: the
    (2n-1, 2n-1) certificate, normalised X >= I (full) or X = diag(I, x I) (block, x given);
    bound = lemma4_bound(lambda_c, lambda_d); verified: (13) rechecked by eigenvalues;
    solver: 'CLARABEL', 'SCS' or 'eigenvalues' (block X needs no SDP); n_solves: SDP solves.
    """

    lambda_c: float
    lambda_d: float
    X: np.ndarray
    full_X: bool
    bound: float
    verified: bool
    solver: str
    n_solves: int
    x: float | None = None


LAMBDA_D_GRID = (0.0, 1e-6, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)  # [1/s]


def lmi_best(
    ids: Sequence[int] | None, edges: Iterable[Sequence[int]] | str, a1: float, a2: float,
    full_X: bool = True, lambda_d_grid: Sequence[float] = LAMBDA_D_GRID,
) -> LmiResult:
    """Best (lambda_c, lambda_d) from (13), maximising the Lemma 4 bound (ties: larger lambda_c).

    full_X: X symmetric, I <= X <= 100 I; for each lambda_d in the grid, bisection on
    lambda_c (feasibility is monotone in each) of the SDP "maximise t s.t. (13) with margin
    t I", solved by CLARABEL (SCS if CLARABEL fails); a point counts as feasible only if the
    returned X passes the eigenvalue check. lambda_c is bounded above by -2 max Re sigma(A_c(p)),
    p in P_c. lambda_d = 0 is never strictly feasible (A_c(empty) has zero eigenvalues).
    full_X=False: X = diag(I, x I); then (13) reduces to eigenvalues for each x, and x is
    optimised directly (log-scan then bounded refinement).
    """
    ids, edges = check_graph(edges, ids)
    check_gains(a1, a2)
    if not full_X:
        return _lmi_block(ids, edges, a1, a2)
    return _lmi_full(ids, edges, a1, a2, lambda_d_grid)


def _lmi_block(ids, edges, a1, a2) -> LmiResult:
    n = len(ids)
    A_pc, A_pd = A_lists(ids, edges, a1, a2)

    def rates(u):
        return rates_of(A_pc, A_pd, block_X(n, math.exp(u)))

    def cost(u):
        lc, ld = rates(u)
        return -lemma4_bound(lc, ld) if lc > 0 else 1.0 - lc

    grid = np.linspace(-14.0, 8.0, 221)
    k = int(np.argmin([cost(u) for u in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    u = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}).x
    if cost(grid[k]) < cost(u):
        u = grid[k]
    x = math.exp(u)
    X = block_X(n, x)
    lc, ld = rates(u)
    ok = lc > 0 and check_13(ids, edges, a1, a2, X, lc, ld)
    return LmiResult(lc, ld, X, False, lemma4_bound(lc, ld) if lc > 0 else float("nan"),
                     bool(ok), "eigenvalues", 0, x)


def _lmi_full(ids, edges, a1, a2, lambda_d_grid) -> LmiResult:
    import cvxpy as cp

    n = len(ids)
    m = 2 * n - 1
    A_pc, A_pd = A_lists(ids, edges, a1, a2)
    I = np.eye(m)
    X = cp.Variable((m, m), symmetric=True)
    t = cp.Variable()
    lc = cp.Parameter(nonneg=True)
    ld = cp.Parameter(nonneg=True)
    cons = [X >> I, X << 100.0 * I, t <= 1.0]
    cons += [A @ X + X @ A.T + lc * X << -t * I for A in A_pc]
    cons += [A @ X + X @ A.T - ld * X << -t * I for A in A_pd]
    prob = cp.Problem(cp.Maximize(t), cons)
    solves = 0
    used = {"solver": "CLARABEL"}

    def feasible(lc_v: float, ld_v: float) -> np.ndarray | None:
        nonlocal solves
        lc.value, ld.value = lc_v, ld_v
        solves += 1
        status = _solve(cp, prob, used)
        if status not in ("optimal", "optimal_inaccurate") or t.value is None or t.value <= 0:
            return None
        Xv = 0.5 * (X.value + X.value.T)
        return Xv if satisfies_13(A_pc, A_pd, Xv, lc_v, ld_v, 0.0) else None

    lc_hi = min(-2.0 * float(np.linalg.eigvals(A).real.max()) for A in A_pc)
    best = None  # (bound, lambda_c, lambda_d, X)
    for ld_v in lambda_d_grid:
        X_lo = feasible(1e-3 * lc_hi, ld_v)
        if X_lo is None:
            continue
        lo, hi = 1e-3 * lc_hi, lc_hi
        X_top = feasible(lc_hi * (1 - 1e-6), ld_v)
        if X_top is not None:
            lo, X_lo = lc_hi * (1 - 1e-6), X_top
        while hi - lo > 1e-6 * lc_hi:
            mid = 0.5 * (lo + hi)
            X_mid = feasible(mid, ld_v)
            if X_mid is None:
                hi = mid
            else:
                lo, X_lo = mid, X_mid
        lc_X, ld_X = rates_of(A_pc, A_pd, X_lo)
        cand = (lemma4_bound(lc_X, ld_X), lc_X, ld_X, X_lo)
        if best is None or cand[0] > best[0] + 1e-9 or (
            abs(cand[0] - best[0]) <= 1e-9 and cand[1] > best[1]
        ):
            best = cand
    if best is None:
        nan = float("nan")
        return LmiResult(nan, nan, np.full((m, m), nan), True, nan, False, used["solver"], solves)
    bound, lc_X, ld_X, X_best = best
    ok = lc_X > 0 and check_13(ids, edges, a1, a2, X_best, lc_X, ld_X)
    return LmiResult(lc_X, ld_X, X_best, True, bound, bool(ok), used["solver"], solves)


def _solve(cp, prob, used: dict) -> str:
    """Solve with CLARABEL (tight tolerances); fall back to SCS for good if it fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "may be inaccurate": every X is checked anyway
        if used["solver"] == "CLARABEL":
            try:
                prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                           tol_feas=1e-10)
                return prob.status
            except (cp.SolverError, ValueError):
                used["solver"] = "SCS"
        try:
            prob.solve(solver="SCS", eps=1e-9, max_iters=20000)
            return prob.status
        except cp.SolverError:
            return "error"
