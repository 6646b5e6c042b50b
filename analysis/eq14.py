"""Lemma 3: the spectra of U_p'U_p over the link subsets and the closed-form rates (14) with
X = diag(I, x I), checked against the LMIs (13).

Neither needs the 2^E link subsets (scalar gains a1, a2):

- Spectra. sigma(U_p'U_p) = sigma(L_p) minus one 0 (Lemma 1), and L_p grows (Loewner order) with
  the links it has, so lambda_max and lambda_2 grow too. lam_c_max = lambda_max(L) of the whole
  graph; lam_d_max = max over vehicles v of lambda_max of the graph without v (a disconnected p
  lies inside G[C] + G[V - C] for a component C, both inside some G - v); lam_c_min = min over
  spanning trees of lambda_2, which is 2 (1 - cos(pi/n)), the path's, when the graph has a
  Hamiltonian path (Fiedler: no connected graph on n vertices has less, and among trees only
  the path reaches it). Without one found, lam_c_min is enumerated (at most MAX_EDGES links) or
  bounded below by that value (``lam_c_min_exact`` False: the certificate stays sound, it only
  covers more).
- (13) with X = diag(I, x I). With theta = M_bar' gamma and the z part split along M_bar and 1,
  A_c(p) is block diagonal in the eigenvectors of U_p'U_p: one 2x2 block
  [[-lam/a1, 1], [lam, -(a1 + a2)]] per eigenvalue lam and the scalar -(a1 + a2) of the mean of
  z. A 2x2 inequality M(lam) <= 0 holds on an interval of lam (its determinant is concave in
  lam), so (13) for every p holds iff it holds at lam = lam_c_min, lam_c_max (connected) and
  lam = 0, lam_d_max (disconnected), and the best rates X certifies are taken there too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.graph_checks import MAX_EDGES, check_graph, link_subsets
from analysis.lpv import RTOL_13, check_gains
from cpf.graph import Edge, laplacian

HAMILTON_SEARCH_STEPS = 200_000
"""Most extension steps the Hamiltonian path search takes before it gives up."""


@dataclass(frozen=True)
class Spectra:
    """Eigenvalue extremes of U_p'U_p (proof of Lemma 3) and the graph they belong to.

    lam_c_max, lam_c_min: max / min over p in P_c of sigma(U_p'U_p) = sigma(L_p) minus {0}.
    lam_d_max: max over p in P_dc of the eigenvalues of U_p'U_p (0 for the empty set).
    lam_c_min_exact: False when lam_c_min is Fiedler's lower bound 2 (1 - cos(pi/n)) (no
    Hamiltonian path found in a graph too large to enumerate).
    """

    lam_c_max: float
    lam_c_min: float
    lam_d_max: float
    ids: tuple[int, ...]
    edges: tuple[Edge, ...]
    lam_c_min_exact: bool = True


def path_lambda_2(n: int) -> float:
    """lambda_2 of the path on n vertices, 2 (1 - cos(pi/n)): the least of any connected
    graph on n vertices (Fiedler 1973)."""
    return 2.0 * (1.0 - math.cos(math.pi / n))


def hamiltonian_path(ids: Sequence[int], edges: Sequence[Edge],
                     max_steps: int = HAMILTON_SEARCH_STEPS) -> tuple[int, ...] | None:
    """A path through every vehicle along the graph's links (ids in order), or None if none
    was found within ``max_steps`` extensions (depth first, fewest onward links first)."""
    nbrs: dict[int, set[int]] = {v: set() for v in ids}
    for i, j in edges:
        nbrs[i].add(j)
        nbrs[j].add(i)
    n = len(ids)
    steps = 0
    for start in sorted(ids, key=lambda v: (len(nbrs[v]), v)):
        path, on = [start], {start}
        stack = [iter(sorted(nbrs[start], key=lambda w: (len(nbrs[w]), w)))]
        while stack:
            if len(path) == n:
                return tuple(path)
            nxt = next((w for w in stack[-1] if w not in on), None)
            if nxt is None:
                stack.pop()
                on.discard(path.pop())
                continue
            steps += 1
            if steps > max_steps:
                return None
            path.append(nxt)
            on.add(nxt)
            stack.append(iter(sorted((w for w in nbrs[nxt] if w not in on),
                                     key=lambda w: (len(nbrs[w] - on), w))))
    return None


def _lambda_max(ids: Sequence[int], edges: Iterable[Edge]) -> float:
    L = laplacian(ids, edges)
    return float(np.linalg.eigvalsh(L)[-1]) if L.size else 0.0


def spectra(ids: Sequence[int] | None, edges: Iterable[Sequence[int]] | str) -> Spectra:
    """Spectra of U_p'U_p over P_c and P_dc, without enumerating them (module docstring)."""
    ids, edges = check_graph(edges, ids)
    n = len(ids)
    lam_c_max = _lambda_max(ids, edges)
    lam_d_max = max(_lambda_max([u for u in ids if u != v],
                                [e for e in edges if v not in e]) for v in ids)
    exact = True
    if hamiltonian_path(ids, edges) is not None:
        lam_c_min = path_lambda_2(n)
    elif len(edges) <= MAX_EDGES:
        P_c, _ = link_subsets(ids, edges)
        lam_c_min = min(float(np.linalg.eigvalsh(laplacian(ids, p))[1]) for p in P_c)
    else:
        lam_c_min, exact = path_lambda_2(n), False
    return Spectra(lam_c_max=lam_c_max, lam_c_min=lam_c_min, lam_d_max=max(lam_d_max, 0.0),
                   ids=ids, edges=edges, lam_c_min_exact=exact)


def block_rates(lam_c: tuple[float, float], lam_d_max: float, a1: float, a2: float,
                x: float) -> tuple[float, float]:
    """The best (lambda_c, lambda_d) [1/s] that X = diag(I, x I) satisfies (13) with, when the
    eigenvalues of U_p'U_p lie in [lam_c[0], lam_c[1]] over P_c (both reached) and in
    [0, lam_d_max] over P_dc (both reached): the 2x2 blocks at the interval ends and the mean
    of z (module docstring). Scalar gains a1, a2 [1/s], x > 0."""
    lam = np.array([lam_c[0], lam_c[1], 0.0, lam_d_max])
    # X^-1/2 (A X + X A') X^-1/2 of the block [[-lam/a1, 1], [lam, -(a1 + a2)]], X = diag(1, x)
    d1, d2 = -2.0 * lam / a1, np.full(4, -2.0 * (a1 + a2))
    off = (x + lam) / math.sqrt(x)
    top = 0.5 * (d1 + d2) + np.sqrt(0.25 * (d1 - d2) ** 2 + off**2)
    z_mean = -2.0 * (a1 + a2)
    return float(min(-top[0], -top[1], -z_mean)), float(max(top[2], top[3], z_mean))


@dataclass(frozen=True)
class Eq14:
    """Lemma 3's closed form (14) with X = diag(I, x I), and whether it really certifies (13).

    lambda_c, lambda_d [1/s], x [-], lambda_p [-] as printed by (14); lambda_c_X, lambda_d_X:
    the rates that X = diag(I, x I) actually certifies. valid iff x > 0, 2 a1 a2 > lambda_p
    and (13) holds with (lambda_c, lambda_d) for every p. NaN when undefined.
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
    """Evaluate (14) for the graph of ``sp`` and scalar gains a1, a2 > 0 [1/s], and check it
    against (13) for every link subset (``block_rates``, round-off slack RTOL_13)."""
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
    lc_X, ld_X = block_rates((sp.lam_c_min, sp.lam_c_max), sp.lam_d_max, a1, a2, x)
    valid = (lc_X >= lambda_c - RTOL_13 * (1 + abs(lambda_c))
             and ld_X <= lambda_d + RTOL_13 * (1 + abs(lambda_d)))
    why = "" if valid else f"(13) fails with these numbers (X certifies only lambda_c = {lc_X:.3g})"
    return Eq14(lambda_c, lambda_d, x, lam_p, bool(valid), lc_X, ld_X, why)
