"""Outages of a realised connectivity signal: maximal runs of disconnection, their time
intervals, and the period of a periodic outage pattern.

Tick k covers [t_k, t_k + dt); a run [start, stop) of ticks covers [t_start, t_{stop-1} + dt).
"""

from __future__ import annotations

import numpy as np


def true_runs(mask: np.ndarray) -> np.ndarray:
    """(R, 2) int [start, stop) sample indices of the maximal runs of ``mask`` (K,) True."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 1:
        raise ValueError(f"mask: expected a 1-D signal, got shape {mask.shape}")
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return np.stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)], axis=1)


def outage_runs(chi: np.ndarray) -> np.ndarray:
    """(R, 2) int [start, stop) sample indices of the maximal runs of chi == 1 (disconnected)."""
    chi = np.asarray(chi)
    if not np.all((chi == 0) | (chi == 1)):
        raise ValueError("chi: values must be 0 (connected) or 1 (disconnected)")
    return true_runs(chi == 1)


def true_intervals(t_s: np.ndarray, mask: np.ndarray, dt_s: float) -> list[tuple[float, float]]:
    """Merged intervals [t_start, t_end) [s] over which ``mask`` (K,) is True; sample k
    (at ``t_s[k]``) covers [t_k, t_k + dt_s)."""
    t_s = np.asarray(t_s, dtype=float)
    return [(float(t_s[a]), float(t_s[b - 1] + dt_s)) for a, b in true_runs(mask)]


def outage_intervals(t_s: np.ndarray, connected: np.ndarray, dt_s: float) -> list[tuple[float, float]]:
    """Merged intervals [t_start, t_end) [s] over which the graph is disconnected."""
    return true_intervals(t_s, ~np.asarray(connected, dtype=bool), dt_s)


def outage_period_ticks(connected: np.ndarray) -> int | None:
    """Period [ticks] of a periodic outage pattern, or None.

    Periodic means ≥ 2 outage onsets (connected → disconnected, or disconnected at k = 0) whose
    spacings all agree within one tick; the period is their median spacing.
    """
    onsets = true_runs(~np.asarray(connected, dtype=bool))[:, 0]
    if onsets.size < 2:
        return None
    spacing = np.diff(onsets)
    period = int(round(float(np.median(spacing))))
    if period < 1 or np.max(np.abs(spacing - period)) > 1:
        return None
    return period
