"""Gain certification for coordination law (10): Lemmas 3-4 and Remark 1 of the paper.

Links of the given communication graph can fail, so the switching parameter p ranges over all
subsets of its edges: P_c are the subsets whose graph on all n vehicles is connected, P_dc the
others (the empty set included). For gains A1 = a1 I, A2 = a2 I the coordination state
x_c = (theta, z), theta = M_bar' gamma, obeys the LPV system (12) x_c' = A_c(p) x_c, and a
matrix X > 0 certifies rates (lambda_c, lambda_d) [1/s] if (13) holds::

    A_c(p) X + X A_c(p)' <= -lambda_c X   for all p in P_c
    A_c(p) X + X A_c(p)' <= +lambda_d X   for all p in P_dc

Lemma 4: with V = x_c' X^-1 x_c, brief connectivity losses (5) with alpha < lambda_c /
(lambda_c + lambda_d) give V(t) <= V(0) exp(-lambda t) exp((1 - alpha)(lambda_c + lambda_d) T0),
lambda = (1 - alpha) lambda_c - alpha lambda_d; ||x_c|| decays at lambda / 2.

Everything here is a pure function; every certificate is checked by eigenvalues.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import minimize_scalar

from cpf.errors import ConfigError, GraphError
from cpf.graph import Edge, M_bar, is_connected, laplacian, normalize_edges, parse_edges

MAX_EDGES = 16  # 2^16 link subsets is the most we enumerate
RTOL_13 = 1e-9  # relative slack when checking (13) by eigenvalues (round-off only)


# ----------------------------------------------------------------------------- graphs
def check_graph(
    edges: Iterable[Sequence[int]] | str, ids: Sequence[int] | None = None
) -> tuple[tuple[int, ...], tuple[Edge, ...]]:
    """(ids, edges) of a usable graph, or GraphError saying why not.

    ids default to the sorted ids appearing in the edges. Refused: fewer than 2 vehicles,
    more than MAX_EDGES links, edges to ids not in ``ids``, a disconnected graph.
    """
    edges = parse_edges(edges) if isinstance(edges, str) else normalize_edges(edges)
    if ids is None:
        ids = tuple(sorted({v for e in edges for v in e}))
    else:
        ids = tuple(int(v) for v in ids)
        if len(set(ids)) != len(ids):
            raise GraphError(f"vehicle ids {list(ids)} contain duplicates")
        ids = tuple(sorted(ids))
        unknown = sorted({v for e in edges for v in e} - set(ids))
        if unknown:
            raise GraphError(f"edges name vehicles {unknown} that are not in ids {list(ids)}")
    if len(ids) < 2:
        raise GraphError(f"coordination needs at least 2 vehicles, the graph has {len(ids)}")
    if len(edges) > MAX_EDGES:
        raise GraphError(
            f"the graph has {len(edges)} links: certification enumerates all 2^m link subsets "
            f"and is limited to m <= {MAX_EDGES}"
        )
    if not _connected(ids, edges):
        raise GraphError(
            f"the graph on vehicles {list(ids)} with links "
            f"{', '.join(f'{i}-{j}' for i, j in edges) or 'none'} is disconnected: "
            "no gains can coordinate it"
        )
    return ids, edges


def _connected(ids: Sequence[int], edges: Iterable[Edge]) -> bool:
    index = {v: k for k, v in enumerate(ids)}
    return is_connected(len(ids), [(index[i], index[j]) for i, j in edges])


def link_subsets(
    ids: Sequence[int], edges: Sequence[Edge]
) -> tuple[tuple[tuple[Edge, ...], ...], tuple[tuple[Edge, ...], ...]]:
    """(P_c, P_dc): all subsets of ``edges`` whose graph on ``ids`` is / is not connected."""
    P_c, P_dc = [], []
    for k in range(len(edges) + 1):
        for p in itertools.combinations(edges, k):
            (P_c if _connected(ids, p) else P_dc).append(p)
    return tuple(P_c), tuple(P_dc)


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


# ----------------------------------------------------------------------------- LPV model (11)
def _check_gains(a1: float, a2: float) -> None:
    for name, a in (("a1", a1), ("a2", a2)):
        if not (np.all(np.isfinite(a)) and np.all(np.asarray(a) > 0)):
            raise ConfigError(f"gain {name} must be positive and finite, got {a}")


def A_c(L_p: np.ndarray, a1: float, a2: float) -> np.ndarray:
    """A_c(p) of eq. (11), (2n-1, 2n-1), for state x_c = (theta, z), theta = M_bar' gamma.

    Uses M_bar U_p'U_p = L_p M_bar and U_p'U_p = M_bar' L_p M_bar. a1, a2 [1/s] scalars or
    per-vehicle arrays (A1 = diag(a1), A2 = diag(a2)).
    """
    _check_gains(a1, a2)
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


def certified_rates(
    ids: Sequence[int], edges: Sequence[Edge], a1: float, a2: float, X: np.ndarray
) -> tuple[float, float]:
    """The best (lambda_c, lambda_d) [1/s] that X satisfies (13) with, by eigenvalues.

    lambda_c = min over P_c of -lambda_max(X^-1/2 (A X + X A') X^-1/2), lambda_d = max over
    P_dc of the same without the sign (generalised symmetric eigenproblems).
    """
    return _rates(*_A_lists(ids, edges, a1, a2), np.asarray(X, float))


def _A_lists(ids, edges, a1, a2) -> tuple[list[np.ndarray], list[np.ndarray]]:
    P_c, P_dc = link_subsets(ids, edges)
    return ([A_c(laplacian(ids, p), a1, a2) for p in P_c],
            [A_c(laplacian(ids, p), a1, a2) for p in P_dc])


def _rates(A_pc, A_pd, X) -> tuple[float, float]:
    def top(A):
        return float(eigh(A @ X + X @ A.T, X, eigvals_only=True)[-1])

    return min(-top(A) for A in A_pc), max(top(A) for A in A_pd)


def check_13(
    ids: Sequence[int], edges: Sequence[Edge], a1: float, a2: float, X: np.ndarray,
    lambda_c: float, lambda_d: float, rtol: float = RTOL_13,
) -> bool:
    """True if X > 0 satisfies both inequalities (13) for every link subset (round-off slack)."""
    return _check(*_A_lists(ids, edges, a1, a2), X, lambda_c, lambda_d, rtol)


def _check(A_pc, A_pd, X, lambda_c, lambda_d, rtol) -> bool:
    X = np.asarray(X, float)
    if not (np.allclose(X, X.T, rtol=0, atol=1e-12) and np.linalg.eigvalsh(X)[0] > 0):
        return False
    lc, ld = _rates(A_pc, A_pd, X)
    return (lc >= lambda_c - rtol * (1 + abs(lambda_c))
            and ld <= lambda_d + rtol * (1 + abs(lambda_d)))


def _block_X(n: int, x: float) -> np.ndarray:
    return np.diag(np.r_[np.ones(n - 1), np.full(n, x)])


# ----------------------------------------------------------------------------- eq. (14)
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
    _check_gains(a1, a2)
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
    X = _block_X(len(sp.ids), x)
    lc_X, ld_X = certified_rates(sp.ids, sp.edges, a1, a2, X)
    valid = check_13(sp.ids, sp.edges, a1, a2, X, lambda_c, lambda_d)
    why = "" if valid else f"(13) fails with these numbers (X certifies only lambda_c = {lc_X:.3g})"
    return Eq14(lambda_c, lambda_d, x, lam_p, bool(valid), lc_X, ld_X, why)


# ----------------------------------------------------------------------------- Lemma 4
def lemma4_bound(lambda_c: float, lambda_d: float) -> float:
    """The largest connectivity-loss rate alpha Lemma 4 allows: lambda_c / (lambda_c + lambda_d)."""
    return lambda_c / (lambda_c + lambda_d)


def lemma4_rate(lambda_c: float, lambda_d: float, alpha: float) -> float:
    """lambda = (1 - alpha) lambda_c - alpha lambda_d [1/s]: V's decay rate (||x_c||: lambda/2)."""
    return (1 - alpha) * lambda_c - alpha * lambda_d


# ----------------------------------------------------------------------------- LMIs (13)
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
    _check_gains(a1, a2)
    if not full_X:
        return _lmi_block(ids, edges, a1, a2)
    return _lmi_full(ids, edges, a1, a2, lambda_d_grid)


def _lmi_block(ids, edges, a1, a2) -> LmiResult:
    n = len(ids)
    A_pc, A_pd = _A_lists(ids, edges, a1, a2)

    def rates(u):
        return _rates(A_pc, A_pd, _block_X(n, math.exp(u)))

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
    X = _block_X(n, x)
    lc, ld = rates(u)
    ok = lc > 0 and check_13(ids, edges, a1, a2, X, lc, ld)
    return LmiResult(lc, ld, X, False, lemma4_bound(lc, ld) if lc > 0 else float("nan"),
                     bool(ok), "eigenvalues", 0, x)


def _lmi_full(ids, edges, a1, a2, lambda_d_grid) -> LmiResult:
    import cvxpy as cp

    n = len(ids)
    m = 2 * n - 1
    A_pc, A_pd = _A_lists(ids, edges, a1, a2)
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
        return Xv if _check(A_pc, A_pd, Xv, lc_v, ld_v, 0.0) else None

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
        lc_X, ld_X = _rates(A_pc, A_pd, X_lo)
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


# ----------------------------------------------------------------------------- certificate
@dataclass(frozen=True, eq=False)
class Certificate:
    """Everything `cpf gains` reports for one graph and gain pair.

    lemma4_* are None when alpha is not given; lmi / lemma4_lmi are None without lmi.
    lemma4_*: holds = certificate valid and alpha < bound; rate_V = lemma4_rate [1/s].
    """

    ids: tuple[int, ...]
    edges: tuple[Edge, ...]
    a1: float
    a2: float
    spectra: Spectra
    n_connected: int
    n_disconnected: int
    eq14: Eq14
    bound_eq14: float
    alpha: float | None
    lemma4_eq14: dict | None
    lmi: LmiResult | None
    lemma4_lmi: dict | None

    def to_dict(self) -> dict:
        """JSON-ready dict; NaN becomes None. Keys (stable)::

            ids, edges ([[i, j], ...]), a1, a2,
            spectra: {lam_c_max, lam_c_min, lam_d_max},
            subsets: {connected, disconnected},
            eq14: {lambda_c, lambda_d, x, lambda_p, valid, lambda_c_X, lambda_d_X, lemma4_bound},
            alpha,
            lemma4_eq14: null | {holds, lemma4_bound, rate_V, rate_xc},
            lmi: null | {full_X, lambda_c, lambda_d, lemma4_bound, verified, solver, n_solves,
                         x, X},
            lemma4_lmi: null | {holds, lemma4_bound, rate_V, rate_xc}

        lemma4_bound = lambda_c / (lambda_c + lambda_d) [-] (null in lemma4_* when the
        certificate is not valid); rate_V = lemma4_rate [1/s], rate_xc = rate_V / 2 [1/s];
        X is a nested list (2n-1 rows); x is null for a full X.
        """
        e = self.eq14
        out = {
            "ids": list(self.ids),
            "edges": [list(ed) for ed in self.edges],
            "a1": self.a1,
            "a2": self.a2,
            "spectra": {"lam_c_max": self.spectra.lam_c_max, "lam_c_min": self.spectra.lam_c_min,
                        "lam_d_max": self.spectra.lam_d_max},
            "subsets": {"connected": self.n_connected, "disconnected": self.n_disconnected},
            "eq14": {"lambda_c": e.lambda_c, "lambda_d": e.lambda_d, "x": e.x,
                     "lambda_p": e.lambda_p, "valid": e.valid, "lambda_c_X": e.lambda_c_X,
                     "lambda_d_X": e.lambda_d_X,
                     "lemma4_bound": self.bound_eq14 if e.valid else None, "why_not": e.why or None},
            "alpha": self.alpha,
            "lemma4_eq14": self.lemma4_eq14,
            "lmi": None,
            "lemma4_lmi": self.lemma4_lmi,
            "verdict": self.verdict(),
        }
        if self.lmi is not None:
            r = self.lmi
            out["lmi"] = {"full_X": r.full_X, "lambda_c": r.lambda_c, "lambda_d": r.lambda_d,
                          "lemma4_bound": r.bound, "verified": r.verified, "solver": r.solver,
                          "n_solves": r.n_solves, "x": r.x, "X": r.X.tolist()}
        return _json_clean(out)

    def to_text(self) -> str:
        """Readable multi-line report (3 significant digits)."""
        sp, e = self.spectra, self.eq14
        lines = [
            f"graph: vehicles {', '.join(map(str, self.ids))}; links "
            f"{', '.join(f'{i}-{j}' for i, j in self.edges)} "
            f"({self.n_connected} connected, {self.n_disconnected} disconnected link subsets)",
            f"gains: a1 = {_g(self.a1)}, a2 = {_g(self.a2)}",
            f"spectra: lam_c_max = {_g(sp.lam_c_max)}, lam_c_min = {_g(sp.lam_c_min)}, "
            f"lam_d_max = {_g(sp.lam_d_max)}",
            "eq. (14), X = diag(I, x I):",
            f"  x = {_g(e.x)}, lambda_p = {_g(e.lambda_p)}",
            f"  lambda_c = {_g(e.lambda_c)}",
            f"  lambda_d = {_g(e.lambda_d)}",
        ]
        if e.valid:
            lines.append(f"  certificate valid (X certifies lambda_c >= {_g(e.lambda_c_X)}, "
                         f"lambda_d <= {_g(e.lambda_d_X)})")
        else:
            lines.append(f"  no certificate: {e.why}")
        lines += _lemma4_lines(self.bound_eq14, e.valid, self.alpha, self.lemma4_eq14)
        if self.lmi is not None:
            r = self.lmi
            kind = "full X (SDP)" if r.full_X else f"X = diag(I, x I), x = {_g(r.x)}"
            lines += [
                f"LMI (13), {kind}, solver {r.solver}, {r.n_solves} solves:",
                f"  lambda_c = {_g(r.lambda_c)}",
                f"  lambda_d = {_g(r.lambda_d)}",
                f"  X verified by eigenvalues: {'yes' if r.verified else 'NO'}",
            ]
            lines += _lemma4_lines(r.bound, r.verified, self.alpha, self.lemma4_lmi)
        lines.append(self.verdict_line())
        return "\n".join(lines)

    def verdict(self) -> dict:
        """{certificate: "eq14" | "lmi" | None, lemma4_bound, holds (None without alpha or
        certificate), text}."""
        back = self.backing()
        bound = None if back is None else lemma4_bound(back[1], back[2])
        holds = None if back is None or self.alpha is None else bool(self.alpha < bound)
        return {"certificate": None if back is None else back[0], "lemma4_bound": bound,
                "holds": holds, "text": self.verdict_line()}

    def backing(self) -> tuple[str, float, float] | None:
        """The certificate the verdict rests on: ("eq14" | "lmi", lambda_c, lambda_d) [1/s],
        eq. (14) when it is valid, else the LMIs (13) when they were solved and verified."""
        if self.eq14.valid:
            return "eq14", self.eq14.lambda_c, self.eq14.lambda_d
        if self.lmi is not None and self.lmi.verified:
            return "lmi", self.lmi.lambda_c, self.lmi.lambda_d
        return None

    def verdict_line(self) -> str:
        """One verdict for the graph and gains (Lemma 4 is sufficient, not necessary)."""
        back = self.backing()
        if back is None:
            tried = "eq. (14)" + (" and the LMIs (13)" if self.lmi is not None else
                                  " (try --lmi for the LMIs (13))")
            return f"verdict: no certificate from {tried}: Lemma 4 says nothing about this graph"
        name = CERTIFICATE_NAMES[back[0]]
        bound = lemma4_bound(back[1], back[2])
        if self.alpha is None:
            return f"verdict ({name}): Lemma 4 guarantees convergence for alpha < {bound:.3g}"
        if self.alpha < bound:
            return (f"verdict ({name}): alpha = {self.alpha:.3g} < {bound:.3g}: Lemma 4 "
                    f"guarantees exponential convergence")
        return (f"verdict ({name}): alpha = {self.alpha:.3g} >= {bound:.3g}: Lemma 4 gives no "
                f"guarantee (it is sufficient, not necessary: the fleet may still converge)")


CERTIFICATE_NAMES = {"eq14": "eq. (14)", "lmi": "LMIs (13)"}


def mission_certificate(edges, a1: float, a2: float, ids=None) -> Certificate:
    """The certificate of a mission's graph and gains: eq. (14), and the LMIs (13) only when
    eq. (14) gives none (they cost SDP solves)."""
    cert = certify(edges, a1, a2, ids=ids)
    return cert if cert.eq14.valid else certify(edges, a1, a2, ids=ids, lmi=True)


def _g(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.3g}"


def _lemma4_lines(bound, valid, alpha, verdict) -> list[str]:
    lines = [f"  Lemma 4 bound: lambda_c/(lambda_c+lambda_d) = {_g(bound) if valid else 'n/a (no certificate)'}"]
    if verdict is None:
        return lines
    if verdict["holds"]:
        lines.append(f"  Lemma 4 holds: alpha = {_g(alpha)} < {_g(bound)}; V decays at "
                     f"{_g(verdict['rate_V'])}/s, |x_c| at {_g(verdict['rate_xc'])}/s")
    elif not valid:
        lines.append(f"  Lemma 4 not certified: no valid certificate (alpha = {_g(alpha)})")
    else:
        lines.append(f"  Lemma 4 fails: alpha = {_g(alpha)} >= {_g(bound)}")
    return lines


def _json_clean(v):
    if isinstance(v, dict):
        return {k: _json_clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_clean(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _verdict(lambda_c: float, lambda_d: float, valid: bool, alpha: float | None) -> dict | None:
    if alpha is None:
        return None
    bound = lemma4_bound(lambda_c, lambda_d) if valid else float("nan")
    rate = lemma4_rate(lambda_c, lambda_d, alpha) if valid else float("nan")
    return {"holds": bool(valid and alpha < bound), "lemma4_bound": bound, "rate_V": rate,
            "rate_xc": rate / 2}


def certify(
    edges: Iterable[Sequence[int]] | str, a1: float, a2: float, alpha: float | None = None,
    lmi: bool = False, ids: Sequence[int] | None = None, full_X: bool = True,
) -> Certificate:
    """Certify gains a1, a2 [1/s] of law (10) on a graph whose links can fail.

    alpha in [0, 1): asymptotic connectivity-loss rate of (5), checked against Lemma 4.
    lmi: also search the LMIs (13) (Remark 1), full X unless full_X=False.
    Raises GraphError for an unusable graph, ConfigError for bad gains or alpha.
    """
    _check_gains(a1, a2)
    if alpha is not None and not (0.0 <= alpha < 1.0):
        raise ConfigError(f"alpha (connectivity loss rate) must be in [0, 1), got {alpha}")
    ids, edges = check_graph(edges, ids)
    sp = spectra(ids, edges)
    P_c, P_dc = link_subsets(ids, edges)
    e = eq14(sp, a1, a2)
    bound14 = lemma4_bound(e.lambda_c, e.lambda_d)
    res = lmi_best(ids, edges, a1, a2, full_X=full_X) if lmi else None
    return Certificate(
        ids=ids, edges=edges, a1=float(a1), a2=float(a2), spectra=sp,
        n_connected=len(P_c), n_disconnected=len(P_dc), eq14=e, bound_eq14=bound14,
        alpha=None if alpha is None else float(alpha),
        lemma4_eq14=_verdict(e.lambda_c, e.lambda_d, e.valid, alpha),
        lmi=res,
        lemma4_lmi=None if res is None else _verdict(res.lambda_c, res.lambda_d, res.verified,
                                                     alpha),
    )
