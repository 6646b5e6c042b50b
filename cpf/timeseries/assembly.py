"""What a MissionSeries derives from its samples (``cpf.timeseries.rows.SeriesBuilder``, the
one path for the in-process simulation and for a recording, so both give the same numbers):
each sample's distance to its path, and the link state of the graph."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cpf.graph import connected_rows
from cpf.paths import FleetPaths


def path_distance(paths: FleetPaths, p_ned_m: np.ndarray, gamma: np.ndarray,
                  e_norm_m: np.ndarray) -> np.ndarray:
    """Distance [m] from each sample's position (K, N, 3) to its vehicle's path curve, searched
    over a gamma window around the current gamma wide enough for the along-track lag; NaN
    where the sample is not known (a lost vehicle's ticks after its loss)."""
    K, n = gamma.shape
    speed = np.maximum(paths.max_speed(), 1e-9)
    window = (e_norm_m + 10.0) / speed
    dist = np.full((K, n), np.nan)
    for i in range(n):
        path = paths.paths[i]
        rows = np.isfinite(gamma[:, i]) & np.isfinite(window[:, i]) & np.isfinite(p_ned_m[:, i]).all(axis=1)
        if rows.all():
            rows = slice(None)
        g = path.closest_gamma(p_ned_m[rows, i], gamma[rows, i] - window[rows, i],
                               gamma[rows, i] + window[rows, i])
        dist[rows, i] = np.linalg.norm(p_ned_m[rows, i] - path.eval(g).p, axis=1)
    return dist


# The command may reach the plant through a float32 field (MAVLink: the control normalised by
# the limit, rounded to float32: relative error <= 2**-24); a shortfall beyond 4 of those is the
# actuator's limit, not the rounding.
SATURATION_RTOL = 2.0 ** -22


def saturated_ticks(u_cmd: np.ndarray, u_applied: np.ndarray) -> np.ndarray:
    """(K, N) bool: over tick k some actuator delivered less than commanded, i.e. the command
    was beyond its limit (``|u_applied| < |u_cmd|`` by more than float32 rounding)."""
    shortfall = np.abs(u_cmd) - np.abs(u_applied)
    return np.any(shortfall > SATURATION_RTOL * np.abs(u_cmd), axis=2)


def link_state(hears: np.ndarray, edge_index: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """From hears[k, i, j] (vehicle i hears j at tick k): edge_up (K, E), an edge being up when
    heard both ways, and connected (K,)."""
    K, n, _ = hears.shape
    a = np.array([e[0] for e in edge_index], dtype=int)
    b = np.array([e[1] for e in edge_index], dtype=int)
    edge_up = hears[:, a, b] & hears[:, b, a] if len(edge_index) else np.zeros((K, 0), bool)
    return edge_up, connected_rows(n, edge_index, edge_up)
