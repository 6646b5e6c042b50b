"""The coordination state of law (10) as the LPV system (11)-(12), and the eigenvalue check
of the LMIs (13).

For gains A1 = a1 I, A2 = a2 I the coordination state x_c = (theta, z), theta = M_bar' gamma,
obeys x_c' = A_c(p) x_c, p the set of links up. A matrix X > 0 certifies rates
(lambda_c, lambda_d) [1/s] if (13) holds::

    A_c(p) X + X A_c(p)' <= -lambda_c X   for all p in P_c
    A_c(p) X + X A_c(p)' <= +lambda_d X   for all p in P_dc
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from analysis.graph_checks import link_subsets
from cpf.errors import ConfigError
from cpf.graph import Edge, M_bar, laplacian

RTOL_13 = 1e-9  # relative slack when checking (13) by eigenvalues (round-off only)


def check_gains(a1: float, a2: float) -> None:
    """ConfigError unless the gains a1, a2 [1/s] (scalars or per-vehicle arrays) are > 0."""
    for name, a in (("a1", a1), ("a2", a2)):
        if not (np.all(np.isfinite(a)) and np.all(np.asarray(a) > 0)):
            raise ConfigError(f"gain {name} must be positive and finite, got {a}")


def A_c(L_p: np.ndarray, a1: float, a2: float) -> np.ndarray:
    """A_c(p) of eq. (11), (2n-1, 2n-1), for state x_c = (theta, z), theta = M_bar' gamma.

    Uses M_bar U_p'U_p = L_p M_bar and U_p'U_p = M_bar' L_p M_bar. a1, a2 [1/s] scalars or
    per-vehicle arrays (A1 = diag(a1), A2 = diag(a2)).
    """
    check_gains(a1, a2)
    n = L_p.shape[0]
    Mb = M_bar(n)
    A1_inv = np.diag(1.0 / np.broadcast_to(np.asarray(a1, float), (n,)))
    A12 = np.diag(np.broadcast_to(np.asarray(a1, float) + np.asarray(a2, float), (n,)))
    LMb = L_p @ Mb  # = M_bar U_p'U_p
    return np.block([[-Mb.T @ A1_inv @ LMb, Mb.T], [LMb, -A12]])


def C_c(L_p: np.ndarray, a1: float) -> np.ndarray:
    """C_c(p) of eq. (11), (n, 2n-1): eta = gamma_dot - v_L 1 = C_c x_c."""
    n = L_p.shape[0]
    A1_inv = np.diag(1.0 / np.broadcast_to(np.asarray(a1, float), (n,)))
    return np.hstack([-A1_inv @ L_p @ M_bar(n), np.eye(n)])


def coordination_state(gamma: np.ndarray, z: np.ndarray) -> np.ndarray:
    """x_c = (M_bar' gamma, z), (2n-1,)."""
    gamma = np.asarray(gamma, float)
    return np.concatenate([M_bar(gamma.shape[0]).T @ gamma, np.asarray(z, float)])


def A_lists(ids: Sequence[int], edges: Sequence[Edge], a1: float,
            a2: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """([A_c(p) for p in P_c], [A_c(p) for p in P_dc])."""
    P_c, P_dc = link_subsets(ids, edges)
    return ([A_c(laplacian(ids, p), a1, a2) for p in P_c],
            [A_c(laplacian(ids, p), a1, a2) for p in P_dc])


def rates_of(A_pc: list[np.ndarray], A_pd: list[np.ndarray], X: np.ndarray) -> tuple[float, float]:
    """The best (lambda_c, lambda_d) [1/s] X satisfies (13) with, for these A_c(p) (generalised
    symmetric eigenproblems); lambda_d = 0 without disconnected topologies."""
    def top(A):
        from scipy.linalg import eigh        # only for an LMI check (scipy.linalg: 0.2 s import)

        return float(eigh(A @ X + X @ A.T, X, eigvals_only=True)[-1])

    return min(-top(A) for A in A_pc), max((top(A) for A in A_pd), default=0.0)


def certified_rates(
    ids: Sequence[int], edges: Sequence[Edge], a1: float, a2: float, X: np.ndarray
) -> tuple[float, float]:
    """The best (lambda_c, lambda_d) [1/s] that X satisfies (13) with, by eigenvalues.

    lambda_c = min over P_c of -lambda_max(X^-1/2 (A X + X A') X^-1/2), lambda_d = max over
    P_dc of the same without the sign (generalised symmetric eigenproblems).
    """
    return rates_of(*A_lists(ids, edges, a1, a2), np.asarray(X, float))


def check_13(
    ids: Sequence[int], edges: Sequence[Edge], a1: float, a2: float, X: np.ndarray,
    lambda_c: float, lambda_d: float, rtol: float = RTOL_13,
) -> bool:
    """True if X > 0 satisfies both inequalities (13) for every link subset (round-off slack)."""
    return satisfies_13(*A_lists(ids, edges, a1, a2), X, lambda_c, lambda_d, rtol)


def satisfies_13(A_pc, A_pd, X, lambda_c: float, lambda_d: float, rtol: float) -> bool:
    """check_13 for given lists of A_c(p) over P_c and P_dc."""
    X = np.asarray(X, float)
    if not (np.allclose(X, X.T, rtol=0, atol=1e-12) and np.linalg.eigvalsh(X)[0] > 0):
        return False
    lc, ld = rates_of(A_pc, A_pd, X)
    return (lc >= lambda_c - rtol * (1 + abs(lambda_c))
            and ld <= lambda_d + rtol * (1 + abs(lambda_d)))


def block_X(n: int, x: float) -> np.ndarray:
    """X = diag(I_{n-1}, x I_n), the certificate shape of Lemma 3."""
    return np.diag(np.r_[np.ones(n - 1), np.full(n, x)])
