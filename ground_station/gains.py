"""`cpf gains`: the text and JSON of a gain certificate (analysis.certify) and of the delay
certificate (analysis.delay_certificate), for the operator.

Certification itself (eq. (14), the LMIs (13), Lemma 4 and the one verdict) is pure code in
the analysis package; this module only renders it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import TextIO

import numpy as np

from analysis.certify import Certificate, Lemma4Check, Verdict
from analysis.delay_certificate import DelayCertificate
from analysis.lmi import Progress

CERTIFICATE_NAMES = {"eq14": "eq. (14)", "lmi": "LMIs (13)"}


def certificate_dict(cert: Certificate) -> dict:
    """JSON-ready dict; NaN becomes None. Keys (stable)::

        ids, edges ([[i, j], ...]), a1, a2,
        spectra: {lam_c_max, lam_c_min, lam_d_max, lam_c_min_exact},
        subsets: {connected, disconnected} (null past 16 links unless enumerated),
        eq14: {lambda_c, lambda_d, x, lambda_p, valid, lambda_c_X, lambda_d_X, lemma4_bound,
               why_not},
        alpha,
        lemma4_eq14: null | {holds, lemma4_bound, rate_V, rate_xc},
        lmi: null | {full_X, lambda_c, lambda_d, lemma4_bound, verified, solver, n_solves,
                     n_topologies, visited, timed_out, elapsed_s, x, X},
        lemma4_lmi: null | {holds, lemma4_bound, rate_V, rate_xc},
        verdict: {certificate, lemma4_bound, holds, visited, text},
        outcome (one line: the certificate and the topologies it covers)

    lemma4_bound = lambda_c / (lambda_c + lambda_d) [-] (null in lemma4_* when the
    certificate is not valid); rate_V = lemma4_rate [1/s], rate_xc = rate_V / 2 [1/s];
    X is a nested list (2n-1 rows); x is null for a full X.
    """
    e, v = cert.eq14, cert.verdict
    out = {
        "ids": list(cert.ids),
        "edges": [list(ed) for ed in cert.edges],
        "a1": cert.a1,
        "a2": cert.a2,
        "spectra": {"lam_c_max": cert.spectra.lam_c_max, "lam_c_min": cert.spectra.lam_c_min,
                    "lam_d_max": cert.spectra.lam_d_max,
                    "lam_c_min_exact": cert.spectra.lam_c_min_exact},
        "subsets": {"connected": cert.n_connected, "disconnected": cert.n_disconnected},
        "eq14": {"lambda_c": e.lambda_c, "lambda_d": e.lambda_d, "x": e.x,
                 "lambda_p": e.lambda_p, "valid": e.valid, "lambda_c_X": e.lambda_c_X,
                 "lambda_d_X": e.lambda_d_X,
                 "lemma4_bound": cert.bound_eq14 if e.valid else None, "why_not": e.why or None},
        "alpha": cert.alpha,
        "lemma4_eq14": _check_dict(cert.lemma4_eq14),
        "lmi": None,
        "lemma4_lmi": _check_dict(cert.lemma4_lmi),
        "verdict": {"certificate": v.certificate, "lemma4_bound": v.lemma4_bound,
                    "holds": v.holds, "visited": v.visited, "text": verdict_line(v)},
        "outcome": cert.outcome,
    }
    if cert.lmi is not None:
        r = cert.lmi
        out["lmi"] = {"full_X": r.full_X, "lambda_c": r.lambda_c, "lambda_d": r.lambda_d,
                      "lemma4_bound": r.bound, "verified": r.verified, "solver": r.solver,
                      "n_solves": r.n_solves, "n_topologies": r.n_topologies,
                      "visited": r.visited, "timed_out": r.timed_out, "elapsed_s": r.elapsed_s,
                      "x": r.x, "X": r.X.tolist()}
    return _json_clean(out)


def certificate_text(cert: Certificate) -> str:
    """Readable multi-line report (3 significant digits)."""
    sp, e = cert.spectra, cert.eq14
    subsets = (f"{cert.n_connected} connected, {cert.n_disconnected} disconnected link subsets"
               if cert.n_connected is not None else f"2^{len(cert.edges)} link subsets")
    lines = [
        f"graph: vehicles {', '.join(map(str, cert.ids))}; links "
        f"{', '.join(f'{i}-{j}' for i, j in cert.edges)} ({subsets})",
        f"gains: a1 = {_g(cert.a1)}, a2 = {_g(cert.a2)}",
        f"spectra: lam_c_max = {_g(sp.lam_c_max)}, lam_c_min = {_g(sp.lam_c_min)}"
        f"{'' if sp.lam_c_min_exact else ' (a lower bound: no Hamiltonian path found)'}, "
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
    lines += _lemma4_lines(cert.bound_eq14, e.valid, cert.alpha, cert.lemma4_eq14)
    if cert.lmi is not None:
        r = cert.lmi
        kind = "full X (SDP)" if r.full_X else f"X = diag(I, x I), x = {_g(r.x)}"
        over = (f"the {r.n_topologies} visited topologies" if r.visited
                else f"{r.n_topologies} link subsets")
        lines += [
            f"LMI (13), {kind}, over {over}, solver {r.solver}, {r.n_solves} solves"
            f"{', TIMED OUT' if r.timed_out else ''}:",
            f"  lambda_c = {_g(r.lambda_c)}",
            f"  lambda_d = {_g(r.lambda_d)}",
            f"  X verified by eigenvalues: {'yes' if r.verified else 'NO'}",
        ]
        lines += _lemma4_lines(r.bound, r.verified, cert.alpha, cert.lemma4_lmi)
    lines.append(f"outcome: {cert.outcome}")
    lines.append(verdict_line(cert.verdict))
    return "\n".join(lines)


def delay_certificate_dict(dc: DelayCertificate) -> dict:
    """JSON-ready dict of the delay certificate (analysis.delay_certificate). Keys (stable)::

        decay_rate_per_s [1/s] (negative: diverges), delay_margin_s [s] (null: no margin up to
        margin_search_s), delay_margin_ticks, margin_search_s [s], converges, rho, rho_all,
        rho_coordination, delay_ticks, state_size, estimator, delay_s [s], control_hz [Hz],
        v_L [1/s]
    """
    keys = ("decay_rate_per_s", "delay_margin_s", "delay_margin_ticks", "margin_search_s",
            "rho", "rho_all", "rho_coordination", "delay_ticks", "state_size", "estimator",
            "delay_s", "control_hz", "v_L")
    out = {k: getattr(dc, k) for k in keys}
    out["converges"] = dc.converges
    return _json_clean(out)


def delay_certificate_text(dc: DelayCertificate) -> str:
    """Readable lines of the delay certificate (3 significant digits)."""
    lines = [f"delay certificate: law (10) with {dc.estimator}, packets {_g(dc.delay_s)} s old "
             f"({dc.delay_ticks} ticks at {_g(dc.control_hz)} Hz), one tick a linear map on "
             f"{dc.state_size} entries:"]
    if dc.converges:
        lines.append(f"  coordination error decays at {_g(dc.decay_rate_per_s)}/s "
                     f"(rho = {dc.rho:.6g} per tick)")
    else:
        lines.append(f"  DIVERGES: grows at {_g(-dc.decay_rate_per_s)}/s "
                     f"(rho = {dc.rho:.6g} per tick)")
    if dc.delay_margin_s is None:
        lines.append(f"  delay margin: none up to {_g(dc.margin_search_s)} s (searched tick by tick)")
    else:
        lines.append(f"  delay margin = {_g(dc.delay_margin_s)} s ({dc.delay_margin_ticks} ticks: "
                     f"rho reaches 1 there; every delay of fewer ticks converges)")
    return "\n".join(lines)


def verdict_line(v: Verdict) -> str:
    """One verdict line for the graph and gains (Lemma 4 is sufficient, not necessary)."""
    if v.certificate is None:
        tried = "eq. (14)" + (" and the LMIs (13)" if v.lmi_tried else
                              " (try --lmi for the LMIs (13))")
        return f"verdict: no certificate from {tried}: Lemma 4 says nothing about this graph"
    name = CERTIFICATE_NAMES[v.certificate]
    bound = v.lemma4_bound
    if v.alpha is None:
        return f"verdict ({name}): Lemma 4 guarantees convergence for alpha < {bound:.3g}"
    if v.holds:
        return (f"verdict ({name}): alpha = {v.alpha:.3g} < {bound:.3g}: Lemma 4 "
                f"guarantees exponential convergence")
    return (f"verdict ({name}): alpha = {v.alpha:.3g} >= {bound:.3g}: Lemma 4 gives no "
            f"guarantee (it is sufficient, not necessary: the fleet may still converge)")


def lmi_announce(n_vehicles: int, n_edges: int, out: TextIO | None = None) -> Progress:
    """Before the LMIs (13) over every link subset: one line on ``out`` (stderr) with their size and the
    time they will take (analysis.lmi.lmi_size's estimate, at most ``max_solves`` solves, about
    25 usually); returns the progress callback that reports each solve on ``out``, the
    estimate remade from the solves so far."""
    from analysis.lmi import lmi_size

    out = out or sys.stderr
    size = lmi_size(n_vehicles, 2 ** n_edges)
    out.write(f"LMIs (13) over all {size.blocks} link subsets: {size.blocks} blocks of "
              f"{size.block_dim} x {size.block_dim}, X with {size.unknowns} unknowns; about "
              f"{_duration(25 * size.solve_s)} (25 solves of ~{size.solve_s:.2g} s), at most "
              f"{_duration(size.max_solves * size.solve_s)} ({size.max_solves} solves)\n")
    out.flush()
    tty = out.isatty()

    def progress(done: int, most: int, elapsed_s: float) -> None:
        end = "\r" if tty and done < most else "\n"
        out.write(f"  solve {done} (at most {most}): {elapsed_s:.1f} s, "
                  f"{elapsed_s / done:.2g} s a solve, at most "
                  f"{_duration((most - done) * elapsed_s / done)} left{end}")
        out.flush()

    return progress


def _duration(s: float) -> str:
    return f"{s:.2g} s" if s < 120 else f"{s / 60:.2g} min" if s < 7200 else f"{s / 3600:.2g} h"


def _g(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.3g}"


def _lemma4_lines(bound, valid, alpha, check: Lemma4Check | None) -> list[str]:
    lines = [f"  Lemma 4 bound: lambda_c/(lambda_c+lambda_d) = {_g(bound) if valid else 'n/a (no certificate)'}"]
    if check is None:
        return lines
    if check.holds:
        lines.append(f"  Lemma 4 holds: alpha = {_g(alpha)} < {_g(bound)}; V decays at "
                     f"{_g(check.rate_V)}/s, |x_c| at {_g(check.rate_xc)}/s")
    elif not valid:
        lines.append(f"  Lemma 4 not certified: no valid certificate (alpha = {_g(alpha)})")
    else:
        lines.append(f"  Lemma 4 fails: alpha = {_g(alpha)} >= {_g(bound)}")
    return lines


def _check_dict(check: Lemma4Check | None) -> dict | None:
    return None if check is None else dataclasses.asdict(check)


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
