"""The one certifier of coordination gains (Lemmas 3-4, Remark 1) and its verdict.

``certify`` evaluates eq. (14) and, when asked, the LMIs (13) for a graph whose links can fail;
each certificate gets a Lemma 4 check against a given alpha, and the certification one
``Verdict``: the certificate it rests on (eq. (14) when valid, else the LMIs when solved and
verified) and what Lemma 4 says with it. Eq. (14) covers every link subset at the cost of a few
eigenvalue problems (analysis.eq14); the LMIs cost one SDP block per topology.

``mission_certificate`` is what a mission's metrics use: eq. (14); only where it does not
decide, the LMIs (13) over the topologies the mission visited (its edge_up rows), and only
when that SDP is small enough (``MissionBudget.max_work``: about 0.5 s a solve, 25 solves), in
at most ``MissionBudget.time_s`` seconds (MISSION_LMI_TIME_S = 20 s, each solve told the time
left): a mission's metrics never wait on a solver longer. Past the size bound the LMIs are not
attempted, past the time bound they give no certificate, and the outcome says so. The solve
runs in a forked child (``cpf.forked``), so a signal ends it at once. Both are cached in
this process, keyed on (ids, edges, a1, a2, topologies, budget) (``certify``: on its
arguments, alpha included), so a sweep of runs pays once.
Rendering is the operator's (ground_station.gains).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.eq14 import Eq14, Spectra, eq14, spectra
from analysis.graph_checks import (MAX_EDGES, Topologies, all_topologies, check_graph,
                                   visited_topologies)
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.lmi import LmiResult, Progress, lmi_best, lmi_size
from analysis.lpv import check_gains
from cpf.errors import ConfigError
from cpf.forked import run_forked
from cpf.graph import Edge


@dataclass(frozen=True)
class Lemma4Check:
    """Lemma 4 for one certificate at a given alpha: holds = certificate valid and
    alpha < lemma4_bound; rate_V = lemma4_rate [1/s], rate_xc = rate_V / 2 [1/s] (NaN, and the
    bound NaN, when the certificate is not valid)."""

    holds: bool
    lemma4_bound: float
    rate_V: float
    rate_xc: float


def lemma4_check(lambda_c: float, lambda_d: float, valid: bool,
                 alpha: float | None) -> Lemma4Check | None:
    """Lemma 4 for rates (lambda_c, lambda_d) [1/s] at alpha; None without alpha."""
    if alpha is None:
        return None
    bound = lemma4_bound(lambda_c, lambda_d) if valid else float("nan")
    rate = lemma4_rate(lambda_c, lambda_d, alpha) if valid else float("nan")
    return Lemma4Check(bool(valid and alpha < bound), bound, rate, rate / 2)


@dataclass(frozen=True)
class Verdict:
    """The one verdict of a certification (Lemma 4 is sufficient, not necessary).

    certificate: "eq14" | "lmi" | None (no certificate); lambda_c, lambda_d [1/s] and
    lemma4_bound = lambda_c / (lambda_c + lambda_d) [-] of that certificate (None without one);
    holds: alpha < lemma4_bound (None without alpha or certificate); lmi_tried: the LMIs (13)
    were solved; visited: the certificate covers switching among a mission's visited
    topologies only (eq. (14), and LMIs over every link subset, cover any switching).
    """

    certificate: str | None
    lambda_c: float | None
    lambda_d: float | None
    lemma4_bound: float | None
    alpha: float | None
    holds: bool | None
    lmi_tried: bool
    visited: bool = False


def verdict_of(e: Eq14, lmi: LmiResult | None, alpha: float | None) -> Verdict:
    """The verdict rests on eq. (14) when it is valid, else on the LMIs (13) when they were
    solved and verified, else on nothing."""
    if e.valid:
        back = ("eq14", e.lambda_c, e.lambda_d)
    elif lmi is not None and lmi.verified:
        back = ("lmi", lmi.lambda_c, lmi.lambda_d)
    else:
        return Verdict(None, None, None, None, alpha, None, lmi is not None)
    bound = lemma4_bound(back[1], back[2])
    holds = None if alpha is None else bool(alpha < bound)
    visited = back[0] == "lmi" and lmi.visited
    return Verdict(back[0], back[1], back[2], bound, alpha, holds, lmi is not None, visited)


@dataclass(frozen=True, eq=False)
class Certificate:
    """Everything certified for one graph and gain pair.

    lemma4_* are None when alpha is not given; lmi / lemma4_lmi are None without lmi.
    bound_eq14 = lemma4_bound of eq. (14)'s rates (meaningful only when eq14.valid).
    topologies: what the LMIs were posed over (None when they were not); outcome: one line
    saying what was certified over which topologies, or why the LMIs were not attempted.
    """

    ids: tuple[int, ...]
    edges: tuple[Edge, ...]
    a1: float
    a2: float
    spectra: Spectra
    n_connected: int | None
    n_disconnected: int | None
    eq14: Eq14
    bound_eq14: float
    alpha: float | None
    lemma4_eq14: Lemma4Check | None
    lmi: LmiResult | None
    lemma4_lmi: Lemma4Check | None
    verdict: Verdict
    topologies: Topologies | None = None
    outcome: str = ""


def certify(
    edges: Iterable[Sequence[int]] | str, a1: float, a2: float, alpha: float | None = None,
    lmi: bool = False, ids: Sequence[int] | None = None, full_X: bool = True,
    topologies: Topologies | None = None, budget_s: float | None = None,
    progress: Progress | None = None,
) -> Certificate:
    """Certify scalar gains a1, a2 [1/s] of law (10) on a graph whose links can fail.

    alpha in [0, 1): asymptotic connectivity-loss rate of (5), checked against Lemma 4.
    lmi: also search the LMIs (13) (Remark 1), full X unless full_X=False, over
    ``topologies`` (default every link subset: at most MAX_EDGES links for a full X), in at
    most ``budget_s`` seconds, calling ``progress`` after each SDP solve.
    Cached on its arguments when neither ``budget_s`` nor ``progress`` is given.
    Raises GraphError for an unusable graph, ConfigError for bad gains or alpha.
    """
    check_gains(a1, a2)
    if alpha is not None and not (0.0 <= alpha < 1.0):
        raise ConfigError(f"alpha (connectivity loss rate) must be in [0, 1), got {alpha}")
    ids, edges = check_graph(edges, ids)
    alpha = None if alpha is None else float(alpha)
    if budget_s is None and progress is None:
        return _certify_cached(ids, edges, float(a1), float(a2), alpha, lmi, full_X, topologies)
    return _certify(ids, edges, float(a1), float(a2), alpha, lmi, full_X, topologies, budget_s,
                    progress)


@functools.lru_cache(maxsize=256)
def _certify_cached(ids, edges, a1, a2, alpha, lmi, full_X, topologies) -> Certificate:
    return _certify(ids, edges, a1, a2, alpha, lmi, full_X, topologies, None, None)


def _certify(ids, edges, a1, a2, alpha, lmi, full_X, topologies, budget_s, progress):
    sp = _spectra_cached(ids, edges)
    e = eq14(sp, a1, a2)
    if lmi and full_X and topologies is None:
        topologies = all_topologies(ids, edges)
    res = lmi_best(ids, edges, a1, a2, full_X=full_X, topologies=topologies, budget_s=budget_s,
                   progress=progress) if lmi else None
    counts = _subset_counts(ids, edges, topologies)
    cert = Certificate(
        ids=ids, edges=edges, a1=a1, a2=a2, spectra=sp,
        n_connected=counts[0], n_disconnected=counts[1], eq14=e,
        bound_eq14=lemma4_bound(e.lambda_c, e.lambda_d), alpha=alpha,
        lemma4_eq14=lemma4_check(e.lambda_c, e.lambda_d, e.valid, alpha),
        lmi=res,
        lemma4_lmi=None if res is None else lemma4_check(res.lambda_c, res.lambda_d,
                                                         res.verified, alpha),
        verdict=verdict_of(e, res, alpha), topologies=topologies if lmi else None,
    )
    return _with_outcome(cert, outcome_line(cert))


@functools.lru_cache(maxsize=256)
def _spectra_cached(ids, edges) -> Spectra:
    return spectra(ids, edges)


def _subset_counts(ids, edges, topologies) -> tuple[int | None, int | None]:
    """(|P_c|, |P_dc|) of every link subset: known without enumeration only when the LMIs
    enumerated them, or for a graph small enough (at most MAX_EDGES links)."""
    if topologies is not None and not topologies.visited:
        return len(topologies.P_c), len(topologies.P_dc)
    if len(edges) <= MAX_EDGES:
        t = all_topologies(ids, edges)
        return len(t.P_c), len(t.P_dc)
    return None, None


def _with_outcome(cert: Certificate, outcome: str) -> Certificate:
    return dataclasses.replace(cert, outcome=outcome)


def _scope(t: Topologies) -> str:
    if t.visited and not t.covers_all:
        return (f"the {t.count} topologies the mission visited (of 2^{t.n_edges} link subsets; "
                f"it covers switching among those only)")
    if t.visited:
        return f"the {t.count} topologies the mission visited: every link subset"
    return f"every link subset ({t.count})"


def outcome_line(cert: Certificate) -> str:
    """One line: which certificate, over which topologies (eq. (14) covers every link
    subset), or why there is none."""
    if cert.eq14.valid:
        return f"eq. (14): covers every link subset (2^{len(cert.edges)})"
    r, t = cert.lmi, cert.topologies
    if r is None:
        return f"no certificate: eq. (14) undecided ({cert.eq14.why}); LMIs (13) not solved"
    kind = "LMIs (13)" if r.full_X else "LMIs (13) with X = diag(I, x I)"
    over = _scope(t) if t is not None else f"every link subset (2^{len(cert.edges)})"
    if r.timed_out:
        return (f"no certificate: {kind} over {over} timed out after {r.elapsed_s:.3g} s "
                f"({r.n_solves} solves); eq. (14) undecided")
    if not r.verified:
        return f"no certificate: eq. (14) undecided, {kind} over {over} found none"
    return f"{kind} over {over}"


@dataclass(frozen=True)
class MissionBudget:
    """How much solving a mission's metrics may do: the LMIs (13) over the visited topologies
    only when their SDP's ``LmiSize.work`` (topologies * unknowns of X squared) is at most
    ``max_work`` (every one of 5 vehicles' 32 link subsets is 65k; 64 of 6 vehicles' 279k), in
    at most ``time_s`` [s] of solving."""

    max_work: int = 150_000
    time_s: float = 20.0


MISSION_BUDGET = MissionBudget()
MISSION_LMI_TIME_S = MISSION_BUDGET.time_s


def mission_certificate(edges, a1: float, a2: float, ids=None, *, columns=None, edge_up=None,
                        budget: MissionBudget = MISSION_BUDGET) -> Certificate:
    """The certificate of a mission's graph and gains: eq. (14); where it gives none, the LMIs
    (13) over the topologies of ``edge_up`` (K, E') bool, column e for edge ``columns[e]``
    (default every link subset), within ``budget``; cached (module docstring)."""
    ids, edges = check_graph(edges, ids)
    topologies = None
    if edge_up is not None:
        topologies = visited_topologies(ids, edges, columns if columns is not None else edges,
                                        np.asarray(edge_up, dtype=bool))
    return _mission_certificate(ids, edges, float(a1), float(a2), topologies, budget)


@functools.lru_cache(maxsize=64)
def _mission_certificate(ids, edges, a1, a2, topologies, budget) -> Certificate:
    cert = certify(edges, a1, a2, ids=ids)
    if cert.eq14.valid:
        return cert
    t = topologies
    size = (lmi_size(len(ids), 2 ** len(edges)) if t is None
            else lmi_size(len(ids), t.count, bool(t.P_dc)))
    if size.work > budget.max_work or (t is None and len(edges) > MAX_EDGES):
        what = (f"2^{len(edges)} link subsets" if t is None
                else f"the {t.count} topologies the mission visited")
        return _with_outcome(cert, (
            f"not attempted: LMIs (13) over {what} ({size.blocks} blocks of "
            f"{size.block_dim} x {size.block_dim}, work {size.work:.3g} past the bound "
            f"{budget.max_work:.3g}, about {size.solve_s:.2g} s a solve); eq. (14) undecided"))
    # in a child a signal ends at once (the solver's native calls hold a signal handler)
    return run_forked(functools.partial(
        certify, edges, a1, a2, ids=ids, lmi=True, topologies=t or all_topologies(ids, edges),
        budget_s=budget.time_s))
