"""Remark 1: the best certified rates from the LMIs (13), by SDP over a full X or by
eigenvalues over X = diag(I, x I); every X is rechecked by eigenvalues.

The LMIs hold over a set of topologies (analysis.graph_checks.Topologies): every link subset
(2^E of them, at most MAX_EDGES links), or the ones a mission visited. One SDP has a
(2n-1)-square block per topology; ``lmi_size`` says how big it is, and a search given a time
budget stops there (each solve is told the time left) and says so (``timed_out``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.eq14 import block_rates, spectra
from analysis.graph_checks import Topologies, all_topologies, check_graph
from analysis.lemma4 import lemma4_bound
from analysis.lpv import RTOL_13, A_c, block_X, check_gains, rates_of, satisfies_13
from cpf.graph import laplacian

Progress = Callable[[int, int, float], None]
"""progress(solves done, most solves the search can take, seconds since it started)."""


@dataclass(frozen=True, eq=False)
class LmiResult:
    """Best certified pair from the LMIs (13) (Remark 1).

    lambda_c, lambda_d [1/s]: rates X certifies (eigenvalues, so exact for this X); X: the
    (2n-1, 2n-1) certificate, normalised X >= I (full) or X = diag(I, x I) (block, x given);
    bound = lemma4_bound(lambda_c, lambda_d); verified: (13) rechecked by eigenvalues over the
    topologies; solver: 'CLARABEL', 'SCS' or 'eigenvalues' (block X needs no SDP); n_solves:
    SDP solves; n_topologies: blocks of the SDP (connected + disconnected topologies);
    visited: they are a mission's visited topologies and not every link subset (the result
    covers switching among those only); timed_out: the
    time budget ran out first (then not verified); elapsed_s: wall time of the search [s].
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
    n_topologies: int = 0
    visited: bool = False
    timed_out: bool = False
    elapsed_s: float = 0.0


LAMBDA_D_GRID = (0.0, 1e-6, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)  # [1/s]
BISECTION_STEPS = 20          # 0.999 lc_hi down to 1e-6 lc_hi: ceil(log2(0.999e6))


SOLVE_S_PER_WORK = 3e-6
"""Seconds of one CLARABEL solve per unit of ``LmiSize.work`` (measured on a 2-core dev machine:
29 blocks of 9 x 9 take 0.16 s, 52 of 11 x 11 0.8 s, 20 of 19 x 19 2 s)."""


@dataclass(frozen=True)
class LmiSize:
    """How big the full-X SDP over a topology set is: ``blocks`` (2n-1)-square LMI blocks
    (one per topology), ``unknowns`` entries of the symmetric X, ``max_solves`` the most SDP
    solves the search takes (the lambda_d grid times the bisection; about 25 is usual)."""

    blocks: int
    block_dim: int
    unknowns: int
    max_solves: int

    @property
    def work(self) -> int:
        """blocks * unknowns^2: what one solve's time grows with (``SOLVE_S_PER_WORK``)."""
        return self.blocks * self.unknowns ** 2

    @property
    def solve_s(self) -> float:
        """Estimated seconds of one solve [s] (``SOLVE_S_PER_WORK``)."""
        return self.work * SOLVE_S_PER_WORK


def lmi_size(n: int, n_topologies: int, disconnected: bool = True,
             lambda_d_grid: Sequence[float] = LAMBDA_D_GRID) -> LmiSize:
    """The size of the full-X search for n vehicles over ``n_topologies`` topologies (some of
    them ``disconnected``)."""
    m = 2 * n - 1
    grid = len(lambda_d_grid) if disconnected else 1
    return LmiSize(n_topologies, m, m * (m + 1) // 2, grid * (BISECTION_STEPS + 2))


def lmi_best(
    ids: Sequence[int] | None, edges: Iterable[Sequence[int]] | str, a1: float, a2: float,
    full_X: bool = True, lambda_d_grid: Sequence[float] = LAMBDA_D_GRID,
    topologies: Topologies | None = None, budget_s: float | None = None,
    progress: Progress | None = None, clock: Callable[[], float] = time.monotonic,
) -> LmiResult:
    """Best (lambda_c, lambda_d) from (13) over ``topologies`` (default every link subset),
    maximising the Lemma 4 bound (ties: larger lambda_c).

    full_X: X symmetric, I <= X <= 100 I; for each lambda_d in the grid, bisection on
    lambda_c (feasibility is monotone in each) of the SDP "maximise t s.t. (13) with margin
    t I", solved by CLARABEL (SCS if CLARABEL fails); a point counts as feasible only if the
    returned X passes the eigenvalue check. lambda_c is bounded above by -2 max Re sigma(A_c(p)),
    p in P_c. lambda_d = 0 is never strictly feasible (A_c(empty) has zero eigenvalues).
    Without disconnected topologies only lambda_d = 0 is searched. ``budget_s`` [s]: wall time
    the search may take (``clock``), each solve limited to what is left; past it the result
    is ``timed_out`` and not verified. ``progress`` is called after every solve.
    full_X=False: X = diag(I, x I); then (13) reduces to eigenvalues for each x, and x is
    optimised directly (log-scan then bounded refinement); over every link subset this needs
    no enumeration (analysis.eq14.block_rates).
    """
    ids, edges = check_graph(edges, ids)
    check_gains(a1, a2)
    if not full_X:
        return _lmi_block(ids, edges, a1, a2, topologies)
    topologies = topologies or all_topologies(ids, edges)
    A_pc = [A_c(laplacian(ids, p), a1, a2) for p in topologies.P_c]
    A_pd = [A_c(laplacian(ids, p), a1, a2) for p in topologies.P_dc]
    return _lmi_full(len(ids), A_pc, A_pd, lambda_d_grid if A_pd else (0.0,), topologies,
                     budget_s, progress, clock)


def _block_interval(ids, edges, topologies: Topologies | None):
    """((lam_lo, lam_hi) over P_c, lam_d_max over P_dc) of sigma(U_p'U_p) (0 is in P_dc's)."""
    if topologies is None:
        sp = spectra(ids, edges)
        return (sp.lam_c_min, sp.lam_c_max), sp.lam_d_max, True
    ev_c = [np.linalg.eigvalsh(laplacian(ids, p))[1:] for p in topologies.P_c]
    ev_d = [np.linalg.eigvalsh(laplacian(ids, p))[-1] for p in topologies.P_dc]
    if not ev_c:
        return None, 0.0, bool(topologies.P_dc)
    ev_c = np.concatenate(ev_c)
    return (float(ev_c.min()), float(ev_c.max())), max(ev_d, default=0.0), bool(ev_d)


def _lmi_block(ids, edges, a1, a2, topologies) -> LmiResult:
    n = len(ids)
    lam_c, lam_d_max, has_dc = _block_interval(ids, edges, topologies)
    count = 2 ** len(edges) if topologies is None else topologies.count
    visited = topologies is not None and topologies.visited and not topologies.covers_all
    nan = float("nan")
    if lam_c is None:                     # no connected topology: nothing decays
        return LmiResult(nan, nan, np.full((2 * n - 1,) * 2, nan), False, nan, False,
                         "eigenvalues", 0, None, count, visited)

    def rates(u):
        lc, ld = block_rates(lam_c, lam_d_max, a1, a2, math.exp(u))
        return lc, (ld if has_dc else 0.0)

    def cost(u):
        lc, ld = rates(u)
        return -lemma4_bound(lc, ld) if lc > 0 else 1.0 - lc

    grid = np.linspace(-14.0, 8.0, 221)
    k = int(np.argmin([cost(u) for u in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    from scipy.optimize import minimize_scalar   # only when an LMI search runs (0.3 s import)

    u = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}).x
    if cost(grid[k]) < cost(u):
        u = grid[k]
    x = math.exp(u)
    lc, ld = rates(u)
    return LmiResult(lc, ld, block_X(n, x), False,
                     lemma4_bound(lc, ld) if lc > 0 else nan, bool(lc > 0),
                     "eigenvalues", 0, x, count, visited)


def _lmi_full(n, A_pc, A_pd, lambda_d_grid, topologies: Topologies, budget_s, progress,
              clock) -> LmiResult:
    import cvxpy as cp

    m = 2 * n - 1
    t0 = clock()
    nan = float("nan")
    common = {"n_topologies": topologies.count,
              "visited": topologies.visited and not topologies.covers_all}
    if not A_pc:                          # never connected: (13) gives no decay at all
        return LmiResult(nan, nan, np.full((m, m), nan), True, nan, False, "none", 0, **common)
    size = lmi_size(n, topologies.count, bool(A_pd), lambda_d_grid)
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

    class _OutOfTime(Exception):
        pass

    def feasible(lc_v: float, ld_v: float) -> np.ndarray | None:
        nonlocal solves
        left = None if budget_s is None else budget_s - (clock() - t0)
        if left is not None and left <= 0:
            raise _OutOfTime
        lc.value, ld.value = lc_v, ld_v
        solves += 1
        status = _solve(cp, prob, used, left)
        if progress is not None:
            progress(solves, size.max_solves, clock() - t0)
        if budget_s is not None and clock() - t0 >= budget_s and status not in (
                "optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
            raise _OutOfTime
        if status not in ("optimal", "optimal_inaccurate") or t.value is None or t.value <= 0:
            return None
        Xv = 0.5 * (X.value + X.value.T)
        return Xv if satisfies_13(A_pc, A_pd, Xv, lc_v, ld_v, 0.0) else None

    lc_hi = min(-2.0 * float(np.linalg.eigvals(A).real.max()) for A in A_pc)
    best = None  # (bound, lambda_c, lambda_d, X)
    try:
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
    except _OutOfTime:
        return LmiResult(nan, nan, np.full((m, m), nan), True, nan, False, used["solver"],
                         solves, **common, timed_out=True, elapsed_s=clock() - t0)
    elapsed = clock() - t0
    if best is None:
        return LmiResult(nan, nan, np.full((m, m), nan), True, nan, False, used["solver"], solves,
                         **common, elapsed_s=elapsed)
    bound, lc_X, ld_X, X_best = best
    ok = lc_X > 0 and satisfies_13(A_pc, A_pd, X_best, lc_X, ld_X, RTOL_13)
    return LmiResult(lc_X, ld_X, X_best, True, bound, bool(ok), used["solver"], solves,
                     **common, elapsed_s=elapsed)


def _solve(cp, prob, used: dict, time_left_s: float | None = None) -> str:
    """Solve with CLARABEL (tight tolerances); fall back to SCS for good if it fails. A solve
    is stopped after ``time_left_s`` [s] (its status is then not optimal)."""
    limit = {} if time_left_s is None else {"time_limit": max(time_left_s, 1e-3)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "may be inaccurate": every X is checked anyway
        if used["solver"] == "CLARABEL":
            try:
                prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                           tol_feas=1e-10, **limit)
                return prob.status
            except (cp.SolverError, ValueError):
                used["solver"] = "SCS"
        try:
            scs_limit = {} if time_left_s is None else {"time_limit_secs": max(time_left_s, 1e-3)}
            prob.solve(solver="SCS", eps=1e-9, max_iters=20000, **scs_limit)
            return prob.status
        except cp.SolverError:
            return "error"
