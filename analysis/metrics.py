"""Metrics of one mission, computed from its MissionSeries only (no simulation, no I/O).

Conventions (t_k = k·dt, K samples, N vehicles in the order of ``ts.ids``):

- "Tail" = the last 25 % of the run: samples k ≥ ⌊0.75·K⌋.
- Tick k is disconnected when ``connected[k]`` is False: χ_k = 1 over [t_k, t_k + dt).
- Durations count ticks: ``duration_s = K·dt``, ``saturation_time_s = (saturated ticks)·dt``.
- The disagreement is ‖θ‖ = ‖M̄ᵀγ‖ = ‖γ − mean(γ)·1‖₂ (M̄ has orthonormal columns spanning
  1-perp, Lemma 1), so the measured decay rate is that of the paper's θ, not of x_c = (θ, z).

α̂ and T0 of eq. (5) come from analysis.connectivity, outage patterns from analysis.outages,
Lemma 4 from analysis.lemma4. :func:`mission_metrics` is the one metrics dict of a mission
(``cpf simulate``, ``cpf launch`` and ``cpf gs report`` all write it).
"""

from __future__ import annotations

import math

from typing import TYPE_CHECKING

import numpy as np

from analysis.connectivity import brief_losses
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.outages import outage_period_ticks
from cpf.timeseries import MissionSeries

if TYPE_CHECKING:
    from cpf.scenario import Scenario
    from cpf.vehicle import VehicleParams

TAIL_FRACTION = 0.25
"""Fraction of the run (its end) over which steady-state metrics are taken."""


# ----------------------------------------------------------------------------- helpers


def _f(x) -> float | None:
    """A plain Python float, or None when not finite (keeps the dict strict-JSON ready)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _tail_start(K: int) -> int:
    """First sample index of the tail (last 25 % of the run)."""
    return int(math.floor((1.0 - TAIL_FRACTION) * K))


def _index_of(ts: MissionSeries, vid) -> int:
    """Position of vehicle id ``vid`` in ``ts.ids`` (ids compared as strings)."""
    ids = [str(v) for v in np.asarray(ts.ids).tolist()]
    try:
        return ids.index(str(vid))
    except ValueError:
        raise KeyError(f"vehicle {vid!r} not in ids {ids}") from None


def gamma_ij(ts: MissionSeries, i, j) -> np.ndarray:
    """Coordination error γ_ij = γ_i − γ_j (K,) [-] of vehicles with ids ``i`` and ``j``."""
    gamma = np.asarray(ts.gamma, dtype=float)
    return gamma[:, _index_of(ts, i)] - gamma[:, _index_of(ts, j)]


def _drop_lost(gamma: np.ndarray, known_ticks) -> tuple[np.ndarray, np.ndarray]:
    """γ (K, N) as floats and the (K, N) mask of the samples known (``known_ticks``:
    ``MissionSeries.known_ticks``); a NaN where a sample is known stays a NaN of the data."""
    gamma = np.asarray(gamma, dtype=float)
    return gamma, np.arange(len(gamma))[:, None] < np.asarray(known_ticks)[None, :]


def disagreement_norm(gamma: np.ndarray, known_ticks=None) -> np.ndarray:
    """‖θ‖ = ‖γ − mean(γ)‖₂ per sample (K,) for γ of shape (K, N) [-], over the vehicles known
    at each sample (``known_ticks``: a vehicle lost on the way leaves the samples after it)."""
    if known_ticks is None:
        gamma = np.asarray(gamma, dtype=float)
        return np.linalg.norm(gamma - gamma.mean(axis=1, keepdims=True), axis=1)
    gamma, known = _drop_lost(gamma, known_ticks)
    g = np.where(known, gamma, 0.0)
    mean = g.sum(axis=1, keepdims=True) / np.maximum(known.sum(axis=1, keepdims=True), 1)
    return np.sqrt(np.where(known, (gamma - mean) ** 2, 0.0).sum(axis=1))


def coordination_error(gamma: np.ndarray, known_ticks=None) -> float | None:
    """max over the tail of max_ij |γ_i − γ_j| [-] for γ of shape (K, N), over the vehicles
    known at each sample (``known_ticks``, as ``disagreement_norm``); None if not finite."""
    if known_ticks is None:
        g_tail = np.asarray(gamma, dtype=float)[_tail_start(len(gamma)):]
        return _f(np.max(g_tail.max(axis=1) - g_tail.min(axis=1)))
    gamma, known = _drop_lost(gamma, known_ticks)
    tail = slice(_tail_start(len(gamma)), len(gamma))
    g, kn = gamma[tail], known[tail]
    hi = np.where(kn, g, -np.inf).max(axis=1)
    lo = np.where(kn, g, np.inf).min(axis=1)
    return _f(np.max(hi - lo))


def decay_rate(err: np.ndarray, t_s: np.ndarray, period_ticks: int | None = None) -> float | None:
    """Exponential decay rate [1/s] of a positive error signal ``err`` (K,) sampled at ``t_s``.

    Least-squares slope of log(err) vs t (rate = −slope) over samples from k = 0 up to (not
    including) the first one below max(1e-9, 1e-7·err(0)), so the numerical floor is excluded.
    With ``period_ticks`` the fit uses only k = 0, P, 2P, … (same phase of a periodic outage),
    falling back to all samples of the interval if that gives fewer than 3 points.
    None when err(0) ≈ 0 (< 1e-12) or fewer than 2 samples lie above the floor.
    """
    err = np.asarray(err, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    if err.size < 2 or not np.isfinite(err[0]) or err[0] < 1e-12:
        return None
    floor = max(1e-9, 1e-7 * err[0])
    below = np.flatnonzero(~(err >= floor))  # NaN counts as below
    k_end = int(below[0]) if below.size else err.size
    idx = np.arange(k_end)
    if period_ticks:
        periodic = idx[:: int(period_ticks)]
        if periodic.size >= 3:
            idx = periodic
    if idx.size < 2:
        return None
    slope = np.polyfit(t_s[idx], np.log(err[idx]), 1)[0]
    return float(-slope)


# ----------------------------------------------------------------------------- metrics


def compute_metrics(
    ts: MissionSeries,
    *,
    lambda_c: float | None,
    lambda_d: float | None,
    e_norm_expected_m: float | None = None,
    diverged: dict | None = None,
    certificate: str | None = "eq14",
) -> dict:
    """Metrics of a mission as a JSON-ready dict (plain floats, bools, str, lists, None).

    ``lambda_c``, ``lambda_d`` [1/s] are the Lemma 3 certificate rates of the run's gains, and
    ``certificate`` which certificate gives them ("eq14" or "lmi"); None for both when neither
    certifies the graph (then ``lemma4_*`` and ``decay_rate_guaranteed`` are None: Lemma 4 is
    sufficient, not necessary, and says nothing);
    ``e_norm_expected_m`` [m] is the theoretical steady ‖e‖ (e.g. |Mδ|/k_e), if known.

    Keys: ``vehicles`` {id: e_norm, e_norm_final, path_distance [m], saturation_time_s,
    speed_error [1/s]}, ``coordination_error`` (max_ij |γ_i − γ_j| over the tail),
    ``speed_error`` (max over vehicles of max |γ̇_i − v_L| over the tail), ``alpha_measured``,
    ``T0_measured`` [s], ``outage_period_s`` (None if not periodic), ``decay_rate_measured``
    [1/s] (of ‖θ‖ = ‖γ − mean γ‖, see :func:`decay_rate`), ``decay_rate_guaranteed`` [1/s]
    (Lemma 4: λ/2, λ = (1−α)λ_c − αλ_d), ``lemma4_bound`` (λ_c/(λ_c+λ_d)), ``lemma4_holds``
    (α < bound); ``connectivity_certified``, ``connectivity_reason``: whether the run backs
    (5) (analysis.connectivity.brief_losses: not when the graph was never connected or T0 is
    more than half the run); when it does not, ``T0_measured``, ``lemma4_holds`` and
    ``decay_rate_guaranteed`` are None and the reason says "not certified: ..." (``alpha_measured``
    stays the measured fraction); ``lambda_c``, ``lambda_d``, ``e_norm_expected``, ``e_norm_rel_error``
    (max_i |e_norm_i − expected|/expected, None if not given), ``duration_s``, ``control_hz``,
    ``n_vehicles``, ``scenario``; ``packets_sent`` per vehicle and ``packets_sent_total``
    (broadcasts during the K ticks, the one before tick 0 not counted), ``packets_saved_fraction``
    (1 - total / (N K): against one packet per control period); ``diverged`` (``{t_s, vehicle,
    what}`` of a mission that left its envelope, else None).
    """
    t_s = np.asarray(ts.t_s, dtype=float)
    gamma = np.asarray(ts.gamma, dtype=float)
    gamma_dot = np.asarray(ts.gamma_dot, dtype=float)
    e_norm = np.asarray(ts.e_norm_m, dtype=float)
    path_distance = np.asarray(ts.path_distance_m, dtype=float)
    saturated = np.asarray(ts.saturated, dtype=bool)
    connected = np.asarray(ts.connected, dtype=bool)
    K, N = gamma.shape
    dt = ts.dt_s
    tail = slice(_tail_start(K), K)
    ids = [str(v) for v in np.asarray(ts.ids).tolist()]

    speed_err = np.abs(gamma_dot[tail] - float(ts.v_L))  # (K_tail, N)
    sent = np.asarray(ts.sent, dtype=bool).sum(axis=0)
    lost = ts.lost_at()
    vehicles = {}
    for n, vid in enumerate(ids):
        K_n = lost.get(n, K)        # a lost vehicle: measured over its ticks, up to its loss
        own = slice(_tail_start(K_n), K_n)
        vehicles[vid] = {
            "e_norm": _f(np.max(e_norm[own, n])),
            "e_norm_final": _f(e_norm[K_n - 1, n]),
            "path_distance": _f(np.max(path_distance[own, n])),
            "saturation_time_s": _f(np.count_nonzero(saturated[:K_n, n]) * dt),
            "speed_error": _f(np.max(np.abs(gamma_dot[own, n] - float(ts.v_L)))),
            "packets_sent": int(sent[n]),
        }
        if n in lost:
            vehicles[vid]["lost_at_s"] = _f(K_n / float(ts.control_hz))
    if lost:        # the fleet that ran on, to the end
        speed_err = speed_err[:, [n for n in range(N) if n not in lost]]

    losses = brief_losses(~connected, dt)
    alpha = losses.alpha_hat
    period = outage_period_ticks(connected)
    rate = decay_rate(disagreement_norm(gamma, ts.known_ticks), t_s, period) if N >= 2 else None

    certified = lambda_c is not None and lambda_d is not None
    applies = certified and losses.certified          # Lemma 4 needs (5) backed by the run
    lam = lemma4_rate(lambda_c, lambda_d, alpha) if applies else math.nan
    bound = lemma4_bound(lambda_c, lambda_d) if certified else math.nan

    rel_error = None
    if e_norm_expected_m is not None:
        e_tail = np.array([vehicles[v]["e_norm"] for v in ids], dtype=float)
        rel_error = _f(np.max(np.abs(e_tail - e_norm_expected_m)) / e_norm_expected_m)

    return {
        "scenario": str(ts.scenario_name),
        "n_vehicles": int(N),
        "control_hz": _f(ts.control_hz),
        "duration_s": _f(K * dt),
        "vehicles": vehicles,
        "coordination_error": coordination_error(gamma, ts.known_ticks),
        "speed_error": _f(np.max(speed_err)),
        "alpha_measured": _f(alpha),
        "T0_measured": None if losses.T0_s is None else _f(losses.T0_s),
        "connectivity_certified": losses.certified,
        "connectivity_reason": losses.reason,
        "outage_period_s": _f(period * dt) if period else None,
        "decay_rate_measured": None if rate is None else _f(rate),
        "decay_rate_guaranteed": _f(lam / 2.0),
        "lemma4_bound": _f(bound),
        "lemma4_holds": bool(alpha < bound) if applies else None,
        "lemma4_certificate": certificate if certified else None,
        "lambda_c": _f(lambda_c) if certified else None,
        "lambda_d": _f(lambda_d) if certified else None,
        "e_norm_expected": None if e_norm_expected_m is None else _f(e_norm_expected_m),
        "e_norm_rel_error": rel_error,
        "packets_sent_total": int(sent.sum()),
        "packets_saved_fraction": _f(1.0 - sent.sum() / sum(lost.get(n, K) for n in range(N))),
        "diverged": diverged,
    } | ({"lost": {ids[n]: _f(K_n / float(ts.control_hz)) for n, K_n in lost.items()}}
         if lost else {})


def mission_metrics(ts: MissionSeries, scenario: Scenario, params: VehicleParams,
                    diverged: dict | None = None) -> dict:
    """The metrics of a mission run from ``scenario`` with vehicles ``params``: compute_metrics
    with the rates of the mission's certificate (analysis.certify.mission_certificate over the
    scenario's graph and gains and the topologies the run visited, ``ts.edge_up``), the
    designed along-track lag (analysis.lag) as the expected ‖e‖, and how the fleet
    coordinated (``estimator``, ``transmit``). ``diverged``: where the run left its envelope
    (``{t_s, vehicle, what}``), else None.

    Added keys: ``certificate_outcome`` (one line: the certificate and the topologies it
    covers, or why there is none, e.g. the LMIs not attempted past their size bound),
    ``certificate_visited_only`` (True: it covers switching among the visited topologies only;
    False: among every link subset; None without a certificate). The solver is bounded
    (analysis.certify.MISSION_LMI_TIME_S)."""
    from analysis.certify import mission_certificate
    from analysis.lag import expected_lag_m
    from cpf.graph import normalize_edges

    c = scenario.coordination
    cert = mission_certificate(normalize_edges(scenario.graph.edges), c.a1, c.a2,
                               ids=scenario.ids, columns=[tuple(e) for e in np.asarray(ts.edges)],
                               edge_up=ts.edge_up)
    v = cert.verdict
    metrics = compute_metrics(ts, lambda_c=v.lambda_c, lambda_d=v.lambda_d,
                              certificate=v.certificate,
                              e_norm_expected_m=expected_lag_m(scenario, params),
                              diverged=diverged)
    metrics["certificate_outcome"] = cert.outcome
    metrics["certificate_visited_only"] = None if v.certificate is None else v.visited
    metrics.update(coordination_config(scenario))
    return metrics


def coordination_config(scenario: Scenario) -> dict:
    """How the fleet coordinated: ``estimator`` and ``transmit`` (its settings when
    event-triggered, else ``{mode: periodic}``)."""
    tx = scenario.coordination.transmit
    return {"estimator": scenario.coordination.estimator, "transmit": tx.model_dump()
            if tx.mode == "event" else {"mode": "periodic"}}
