"""The one certifier of coordination gains (Lemmas 3-4, Remark 1) and its verdict.

``certify`` evaluates eq. (14) and, when asked, the LMIs (13) for a graph whose links can fail;
each certificate gets a Lemma 4 check against a given alpha, and the certification one
``Verdict``: the certificate it rests on (eq. (14) when valid, else the LMIs when solved and
verified) and what Lemma 4 says with it. ``mission_certificate`` is what a mission's metrics use:
the LMIs are solved only when eq. (14) gives no certificate. Rendering is the operator's
(ground_station.gains).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from analysis.eq14 import Eq14, Spectra, eq14, spectra
from analysis.graph_checks import check_graph, link_subsets
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.lmi import LmiResult, lmi_best
from analysis.lpv import check_gains
from cpf.errors import ConfigError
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
    were solved.
    """

    certificate: str | None
    lambda_c: float | None
    lambda_d: float | None
    lemma4_bound: float | None
    alpha: float | None
    holds: bool | None
    lmi_tried: bool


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
    return Verdict(back[0], back[1], back[2], bound, alpha, holds, lmi is not None)


@dataclass(frozen=True, eq=False)
class Certificate:
    """Everything certified for one graph and gain pair.

    lemma4_* are None when alpha is not given; lmi / lemma4_lmi are None without lmi.
    bound_eq14 = lemma4_bound of eq. (14)'s rates (meaningful only when eq14.valid).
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
    lemma4_eq14: Lemma4Check | None
    lmi: LmiResult | None
    lemma4_lmi: Lemma4Check | None
    verdict: Verdict


def certify(
    edges: Iterable[Sequence[int]] | str, a1: float, a2: float, alpha: float | None = None,
    lmi: bool = False, ids: Sequence[int] | None = None, full_X: bool = True,
) -> Certificate:
    """Certify gains a1, a2 [1/s] of law (10) on a graph whose links can fail.

    alpha in [0, 1): asymptotic connectivity-loss rate of (5), checked against Lemma 4.
    lmi: also search the LMIs (13) (Remark 1), full X unless full_X=False.
    Raises GraphError for an unusable graph, ConfigError for bad gains or alpha.
    """
    check_gains(a1, a2)
    if alpha is not None and not (0.0 <= alpha < 1.0):
        raise ConfigError(f"alpha (connectivity loss rate) must be in [0, 1), got {alpha}")
    ids, edges = check_graph(edges, ids)
    sp = spectra(ids, edges)
    P_c, P_dc = link_subsets(ids, edges)
    e = eq14(sp, a1, a2)
    res = lmi_best(ids, edges, a1, a2, full_X=full_X) if lmi else None
    alpha = None if alpha is None else float(alpha)
    return Certificate(
        ids=ids, edges=edges, a1=float(a1), a2=float(a2), spectra=sp,
        n_connected=len(P_c), n_disconnected=len(P_dc), eq14=e,
        bound_eq14=lemma4_bound(e.lambda_c, e.lambda_d), alpha=alpha,
        lemma4_eq14=lemma4_check(e.lambda_c, e.lambda_d, e.valid, alpha),
        lmi=res,
        lemma4_lmi=None if res is None else lemma4_check(res.lambda_c, res.lambda_d,
                                                         res.verified, alpha),
        verdict=verdict_of(e, res, alpha),
    )


def mission_certificate(edges, a1: float, a2: float, ids=None) -> Certificate:
    """The certificate of a mission's graph and gains: eq. (14), and the LMIs (13) only when
    eq. (14) gives none (they cost SDP solves)."""
    cert = certify(edges, a1, a2, ids=ids)
    return cert if cert.eq14.valid else certify(edges, a1, a2, ids=ids, lmi=True)
