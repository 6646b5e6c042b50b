"""Lemma 3: the spectra of U_p'U_p over the link subsets and the closed-form rates (14) with
X = diag(I, x I), checked against the LMIs (13) by eigenvalues."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.graph_checks import check_graph, link_subsets
from analysis.lpv import block_X, certified_rates, check_13, check_gains
from cpf.graph import Edge, M_bar, laplacian


@dataclass(frozen=True)
class Spectra:
    """Eigenvalue extremes of U_p'U_p (proof of Lemma 3) and the graph they belong to.

    lam_c_max, lam_c_min: max / min over p in P_c of sigma(U_p'U_p) = sigma(L_p) minus {0}.
    lam_d_max: max over p in P_dc of the eigenvalues of U_p'U_p (0 for the empty set).
    """

    lam_c_max: float
    lam_c_min: float
    lam_d_max: float
    ids: tuple[int, ...]
    edges: tuple[Edge, ...]


def spectra(ids: Sequence[int] | None, edges: Iterable[Sequence[int]] | str) -> Spectra:
    """Spectra of U_p'U_p, U_p = M_p' M_bar, over P_c and P_dc (computed from U_p'U_p itself)."""
    ids, edges = check_graph(edges, ids)
    Mb = M_bar(len(ids))
    P_c, P_dc = link_subsets(ids, edges)

    def eig_UtU(p):
        # U_p'U_p = M_bar' M_p M_p' M_bar = M_bar' L_p M_bar (Lemma 1)
        return np.linalg.eigvalsh(Mb.T @ laplacian(ids, p) @ Mb)

    ev_c = np.concatenate([eig_UtU(p) for p in P_c])
    ev_d = np.concatenate([eig_UtU(p) for p in P_dc])
    return Spectra(
        lam_c_max=float(ev_c.max()), lam_c_min=float(ev_c.min()),
        lam_d_max=float(max(ev_d.max(), 0.0)), ids=ids, edges=edges,
    )


@dataclass(frozen=True)
class Eq14:
    """Lemma 3's closed form (14) with X = diag(I, x I), and whether it really certifies (13).

    lambda_c, lambda_d [1/s], x [-], lambda_p [-] as printed by (14); lambda_c_X, lambda_d_X:
    the rates that X = diag(I, x I) actually certifies (eigenvalues). valid iff x > 0,
    2 a1 a2 > lambda_p and (13) holds with (lambda_c, lambda_d) for every p. NaN when undefined.
    """

    lambda_c: float
    lambda_d: float
    x: float
    lambda_p: float
    valid: bool
    lambda_c_X: float
    lambda_d_X: float
    why: str = ""          # why it is not a certificate ("" when valid)


X_CONDITION_MAX = 1e8
"""A certificate whose X = diag(I, x I) has a condition number past this is numerically
meaningless (its eigenvalue checks and the rates it gives are rounding noise)."""


def eq14(sp: Spectra, a1: float, a2: float) -> Eq14:
    """Evaluate (14) for the graph of ``sp`` and gains a1, a2 > 0 [1/s], and check it."""
    check_gains(a1, a2)
    lam_p = sp.lam_c_max * sp.lam_c_min / (sp.lam_c_max + sp.lam_c_min)
    lambda_c = lam_p * (a1 + 2 * a2) / (2 * a1 * a2)
    nan = float("nan")
    if not 2 * a1 * a2 > lam_p:
        return Eq14(lambda_c, nan, nan, lam_p, False, nan, nan,
                    f"2 a1 a2 = {2 * a1 * a2:.3g} is not above lambda_p = {lam_p:.3g}")
    x = a1**2 * a2 * (sp.lam_c_max + sp.lam_c_min) / ((a1 + 2 * a2) * (2 * a1 * a2 - lam_p))
    lambda_d = math.sqrt((a1 + a2) ** 2 + x) - (a1 + a2)
    if not (1.0 / X_CONDITION_MAX < x < X_CONDITION_MAX):
        return Eq14(lambda_c, lambda_d, x, lam_p, False, nan, nan,
                    f"x = {x:.3g} makes X = diag(I, x I) numerically singular (condition number "
                    f"past {X_CONDITION_MAX:.0e}): 2 a1 a2 - lambda_p = {2 * a1 * a2 - lam_p:.3g} "
                    f"is rounding noise")
    X = block_X(len(sp.ids), x)
    lc_X, ld_X = certified_rates(sp.ids, sp.edges, a1, a2, X)
    valid = check_13(sp.ids, sp.edges, a1, a2, X, lambda_c, lambda_d)
    why = "" if valid else f"(13) fails with these numbers (X certifies only lambda_c = {lc_X:.3g})"
    return Eq14(lambda_c, lambda_d, x, lam_p, bool(valid), lc_X, ld_X, why)
