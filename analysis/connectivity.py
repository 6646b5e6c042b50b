"""Connectivity-loss accounting of section II, eqs. (3)-(5), from a realised signal: the one
implementation of alpha-hat and T0 (the mission metrics, hence simulate, launch and the
report, use it).

The signal is sampled on a uniform grid: chi[k] in {0, 1} (1 = graph disconnected, eq. 3) holds
on [t_k, t_k + dt), t_k = k dt, k = 0..K-1, so it covers [0, K dt]. chi is piecewise constant.

With g(t) := int_0^t (chi(s) - alpha) ds, the bound (5)

    T_p(tau, t) <= alpha (t - tau) + (1 - alpha) T0   for all t >= tau >= 0

reads g(t) - g(tau) <= (1 - alpha) T0, so the smallest T0 is the max draw-up of g divided by
(1 - alpha). g is piecewise linear with kinks only on the grid, so the extremes sit on grid
points: checking sample-aligned (tau, t) is exact for the continuous-time bound too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.outages import outage_runs
from cpf.graph import connected_rows


def _as_chi(chi: np.ndarray) -> np.ndarray:
    chi = np.asarray(chi)
    if chi.ndim != 1 or chi.size == 0:
        raise ValueError(f"chi: expected a non-empty 1-D signal, got shape {chi.shape}")
    if not np.all((chi == 0) | (chi == 1)):
        raise ValueError("chi: values must be 0 (connected) or 1 (disconnected)")
    return chi.astype(np.int64)


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt = {dt!r}: must be > 0 [s]")
    return dt


def _check_alpha(alpha: float) -> float:
    alpha = float(alpha)
    if not (np.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha = {alpha!r}: must be in [0, 1]")
    return alpha


def _cumulative_loss_s(chi: np.ndarray, dt: float, s: float) -> float:
    """int_0^s chi [s], for 0 <= s <= K dt (chi piecewise constant)."""
    counts = np.concatenate(([0], np.cumsum(chi)))
    k = min(int(np.floor(s / dt)), chi.size - 1)
    k = max(k, 0)
    return float(dt * counts[k] + chi[k] * (s - k * dt))


def loss_time(chi: np.ndarray, dt: float, tau_s: float, t_s: float) -> float:
    """Connectivity loss time T_p(tau, t) = int_tau^t chi ds [s] of eq. (4), exact for partial
    samples. Requires 0 <= tau_s <= t_s <= K dt."""
    chi = _as_chi(chi)
    dt = _check_dt(dt)
    horizon_s = chi.size * dt
    if not (0.0 <= tau_s <= t_s <= horizon_s * (1.0 + 1e-12)):
        raise ValueError(
            f"tau_s = {tau_s!r}, t_s = {t_s!r}: need 0 <= tau_s <= t_s <= K dt = {horizon_s!r}"
        )
    t_s = min(t_s, horizon_s)
    return _cumulative_loss_s(chi, dt, t_s) - _cumulative_loss_s(chi, dt, tau_s)


def alpha_hat(chi: np.ndarray) -> float:
    """Measured asymptotic connectivity loss rate alpha-hat [-]: the fraction of time
    disconnected."""
    return float(np.mean(_as_chi(chi)))


def _max_draw_up_s(chi: np.ndarray, dt: float, alpha: float) -> float:
    """max over grid tau <= t of g(t) - g(tau) [s], computed in O(K).

    g_k / dt = C_k - alpha k with C_k the integer count of disconnected samples, so rounding
    does not accumulate along the signal."""
    k = np.arange(chi.size + 1)
    g = np.concatenate(([0], np.cumsum(chi))) - alpha * k
    draw_up = g - np.minimum.accumulate(g)
    return float(dt * np.max(draw_up))


def smallest_T0(chi: np.ndarray, dt: float, alpha: float) -> float:
    """Smallest connectivity loss bound T0 >= 0 [s] for which (5) holds with this alpha.

    For alpha == 1 the bound holds for any T0 (chi <= 1), so the answer is 0.0."""
    chi = _as_chi(chi)
    dt = _check_dt(dt)
    alpha = _check_alpha(alpha)
    if alpha == 1.0:
        return 0.0
    return _max_draw_up_s(chi, dt, alpha) / (1.0 - alpha)


@dataclass(frozen=True)
class BriefLosses:
    """Whether a run backs the brief-connectivity-loss bound (5), and with what.

    alpha_hat [-]: the fraction of the run disconnected (always measured); T0_s [s]: the
    smallest T0 of (5) at alpha = alpha_hat, or None when the run does not certify (5);
    reason: why not (None when it does). Not certified:
    - the graph was never connected (alpha_hat = 1): (5) with alpha = 1 holds for any T0 and
      bounds nothing, and Lemma 4 needs alpha < 1 (the old T0 = 0.0 read as the best case);
    - T0 > half the run (CERTIFIED_T0_FRACTION): the run holds fewer than two windows of
      length T0, one stretch of disconnection spans most of it (a graph almost never
      connected, a vehicle gone for good), so it shows no asymptotic loss rate. (With
      alpha_hat = 1 - 1/K, one connected tick, T0 is about the longest outage.)"""

    alpha_hat: float
    T0_s: float | None
    reason: str | None

    @property
    def certified(self) -> bool:
        return self.reason is None


CERTIFIED_T0_FRACTION = 0.5
"""T0 above this fraction of the run's duration is not certified (``BriefLosses``)."""


def brief_losses(chi: np.ndarray, dt: float) -> BriefLosses:
    """alpha-hat, and T0 of (5) at alpha-hat where the run certifies it (``BriefLosses``)."""
    chi = _as_chi(chi)
    dt = _check_dt(dt)
    a_hat = alpha_hat(chi)
    duration_s = chi.size * dt
    if np.all(chi == 1):
        return BriefLosses(a_hat, None, "not certified: the graph was never connected "
                           f"during the run ({duration_s:.4g} s): no T0 makes (5) a bound")
    T0 = smallest_T0(chi, dt, a_hat)
    if T0 > CERTIFIED_T0_FRACTION * duration_s:
        return BriefLosses(a_hat, None, f"not certified: T0 = {T0:.4g} s is more than half of "
                           f"the run ({duration_s:.4g} s): one outage spans most of it, the "
                           "run shows no asymptotic loss rate")
    return BriefLosses(a_hat, T0, None)


def satisfies_bound(chi: np.ndarray, dt: float, alpha: float, T0: float) -> bool:
    """True if chi has brief connectivity losses (5) with (alpha, T0); tolerance 1e-12 of the
    horizon K dt (at least 1e-12 s), absorbing rounding."""
    chi = _as_chi(chi)
    dt = _check_dt(dt)
    alpha = _check_alpha(alpha)
    tol_s = 1e-12 * max(1.0, chi.size * dt)
    return _max_draw_up_s(chi, dt, alpha) <= (1.0 - alpha) * float(T0) + tol_s


def connectivity_signal(
    n: int, edges_index_pairs: Sequence[tuple[int, int]], edge_up: np.ndarray
) -> np.ndarray:
    """chi (K,) int: 1 where the graph on vertices 0..n-1 with the up edges is disconnected.

    edge_up (K, E) bool, column e for edges_index_pairs[e] (cpf.graph.connected_rows)."""
    return (~connected_rows(n, edges_index_pairs, edge_up)).astype(np.int64)


@dataclass(frozen=True)
class ConnectivityReport:
    """Summary of a realised connectivity signal.

    alpha_hat: fraction of time disconnected; T0_s: smallest T0 [s] of (5) at alpha = alpha_hat;
    longest_outage_s: longest run of disconnection [s]; n_outages: number of such runs;
    duration_s: K dt."""

    alpha_hat: float
    T0_s: float
    longest_outage_s: float
    n_outages: int
    duration_s: float


def report(chi: np.ndarray, dt: float) -> ConnectivityReport:
    """alpha-hat, T0 at alpha-hat, and the outages of chi sampled every dt [s]."""
    chi = _as_chi(chi)
    dt = _check_dt(dt)
    a_hat = alpha_hat(chi)
    runs = outage_runs(chi)
    lengths = runs[:, 1] - runs[:, 0]
    return ConnectivityReport(
        alpha_hat=a_hat,
        T0_s=smallest_T0(chi, dt, a_hat),
        longest_outage_s=float(dt * lengths.max()) if lengths.size else 0.0,
        n_outages=int(lengths.size),
        duration_s=float(chi.size * dt),
    )
