"""Coordination control law (10) of the paper, decentralised, as pure functions.

For vehicle i with neighbour set N_i,p (the neighbours whose coordination state currently
reaches it)::

    gamma_dot_i = v_L + z_i - (1/a1_i) * sum_{j in N_i,p} (gamma_i - gamma_j)
    z_dot_i     = -(a1_i + a2_i) z_i + sum_{j in N_i,p} (gamma_i - gamma_j)

gamma is the dimensionless path parameter; v_L [1/s] the formation's reference gamma-rate.
Arrays carry a leading vehicle axis; ``disagreement`` is sum_j (gamma_i - gamma_j) [-].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class CCGains:
    """Gains of law (10): a1, a2 > 0 (diagonal entries of A1, A2)."""

    a1: float
    a2: float

    def __post_init__(self) -> None:
        if not (self.a1 > 0 and self.a2 > 0):
            raise ValueError(f"a1 and a2 must be positive, got a1={self.a1}, a2={self.a2}")


def cc_rates(
    gamma: np.ndarray, z: np.ndarray, disagreement: np.ndarray, v_L: float, gains: CCGains
) -> tuple[np.ndarray, np.ndarray]:
    """(gamma_dot [1/s], z_dot [1/s^2]) of law (10) for each vehicle."""
    gamma_dot = v_L + z - disagreement / gains.a1
    z_dot = -(gains.a1 + gains.a2) * z + disagreement
    return gamma_dot, z_dot


def disagreement(gamma_self: float, gamma_neighbours: np.ndarray) -> float:
    """sum_j (gamma_i - gamma_j) over the neighbours currently heard."""
    gamma_neighbours = np.asarray(gamma_neighbours, dtype=float)
    return float(gamma_neighbours.size * gamma_self - gamma_neighbours.sum())


RK4_NODES = (0.0, 0.5, 1.0)
"""Where, as fractions of the control period, the CC step needs its neighbours' gamma_j."""


def cc_step(
    gamma: np.ndarray, z: np.ndarray, gamma_neighbours_at: np.ndarray, n_neighbours: np.ndarray,
    v_L: float, gains: CCGains, dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance (gamma, z) over one control period dt [s].

    ``gamma_neighbours_at`` (N, 3): for each vehicle, sum_j gamma_j over its heard neighbours
    as its estimator predicts them at t_k + s, s = RK4_NODES * dt (the start, the middle and the
    end of the period). Holding gamma_j constant while gamma_i runs at v_L would inject a
    disagreement of n v_L s into the period and bias the formation; the estimator moves them
    on. Law (10) is then linear with a known input for each vehicle, integrated by classical
    RK4. Returns ``(gamma_dot_at_start, gamma_next, z_next)``; gamma_dot_at_start is the rate
    the PF law uses over the period (eta = gamma_dot - v_L).

    The step runs in a compiled kernel (``_cc_rk4``: one scalar loop over vehicles, the
    formulas of ``cc_rates`` in their algebraic order, so the result is the same to the bit as
    the same RK4 written with ``cc_rates`` over arrays; ~1.5 us instead of ~22 us for N = 3).
    """
    f64 = np.float64
    gamma = np.ascontiguousarray(gamma, dtype=f64)
    z = np.ascontiguousarray(z, dtype=f64)
    nbr = np.ascontiguousarray(gamma_neighbours_at, dtype=f64)
    count = np.ascontiguousarray(n_neighbours, dtype=f64)
    n = gamma.shape[0] if gamma.ndim == 1 else -1
    if z.shape != (n,) or nbr.shape != (n, len(RK4_NODES)) or count.shape != (n,):
        raise ValueError(f"cc_step: expected gamma, z, n_neighbours of shape (N,) and "
                         f"gamma_neighbours_at (N, {len(RK4_NODES)}), got {gamma.shape}, "
                         f"{z.shape}, {count.shape} and {nbr.shape}")
    return _cc_rk4(gamma, z, nbr, count, float(v_L), float(gains.a1), float(gains.a2),
                   float(dt))


@njit(cache=True, error_model="numpy")
def _cc_rk4(gamma, z, nbr, count, v_L, a1, a2, dt):  # pragma: no cover - compiled
    """RK4 of law (10) over dt for each vehicle; nbr[i, m]: its neighbours' sum at node m."""
    n = gamma.shape[0]
    gamma_dot0, gamma_next, z_next = np.empty(n), np.empty(n), np.empty(n)
    h = 0.5 * dt
    a12 = a1 + a2
    w = dt / 6.0
    for i in range(n):
        g, zz, m = gamma[i], z[i], count[i]
        d = m * g - nbr[i, 0]                        # disagreement at the start
        k1g, k1z = v_L + zz - d / a1, -a12 * zz + d   # cc_rates
        g2, z2 = g + h * k1g, zz + h * k1z
        d = m * g2 - nbr[i, 1]                       # the middle
        k2g, k2z = v_L + z2 - d / a1, -a12 * z2 + d
        g3, z3 = g + h * k2g, zz + h * k2z
        d = m * g3 - nbr[i, 1]
        k3g, k3z = v_L + z3 - d / a1, -a12 * z3 + d
        g4, z4 = g + dt * k3g, zz + dt * k3z
        d = m * g4 - nbr[i, 2]                       # the end
        k4g, k4z = v_L + z4 - d / a1, -a12 * z4 + d
        gamma_dot0[i] = k1g
        gamma_next[i] = g + w * (k1g + 2 * k2g + 2 * k3g + k4g)
        z_next[i] = zz + w * (k1z + 2 * k2z + 2 * k3z + k4z)
    return gamma_dot0, gamma_next, z_next
