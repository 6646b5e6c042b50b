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
    """
    nbr = np.asarray(gamma_neighbours_at, dtype=float)

    def rates(node, g, zz):
        return cc_rates(g, zz, n_neighbours * g - nbr[:, node], v_L, gains)

    h = 0.5 * dt
    k1g, k1z = rates(0, gamma, z)
    k2g, k2z = rates(1, gamma + h * k1g, z + h * k1z)
    k3g, k3z = rates(1, gamma + h * k2g, z + h * k2z)
    k4g, k4z = rates(2, gamma + dt * k3g, z + dt * k3z)
    gamma_next = gamma + dt / 6.0 * (k1g + 2 * k2g + 2 * k3g + k4g)
    z_next = z + dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
    return k1g, gamma_next, z_next
