"""Assemble a MissionSeries from per-tick samples: one code path for the in-process
simulation and for a recording (so both give the same numbers)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cpf.graph import connected_rows
from cpf.paths import FleetPaths
from cpf.timeseries.format import MissionSeries


def path_distance(paths: FleetPaths, p_ned_m: np.ndarray, gamma: np.ndarray,
                  e_norm_m: np.ndarray) -> np.ndarray:
    """Distance [m] from each sample's position (K, N, 3) to its vehicle's path curve, searched
    over a gamma window around the current gamma wide enough for the along-track lag."""
    K, n = gamma.shape
    speed = np.maximum(paths.max_speed(), 1e-9)
    window = (e_norm_m + 10.0) / speed
    dist = np.zeros((K, n))
    for i in range(n):
        path = paths.paths[i]
        g = path.closest_gamma(p_ned_m[:, i], gamma[:, i] - window[:, i], gamma[:, i] + window[:, i])
        dist[:, i] = np.linalg.norm(p_ned_m[:, i] - path.eval(g).p, axis=1)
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


def assemble(*, scenario_name: str, ids: Sequence[int], edges: Sequence[tuple[int, int]],
             paths: FleetPaths, control_hz: float, v_L: float, a1: float, a2: float,
             t_s: np.ndarray, gamma: np.ndarray, gamma_dot: np.ndarray, z: np.ndarray,
             p_ned_m: np.ndarray, rpy_rad: np.ndarray, v_body_m_s: np.ndarray,
             omega_body_rad_s: np.ndarray, e_body_m: np.ndarray, V: np.ndarray,
             u_cmd: np.ndarray, u_applied: np.ndarray, hears: np.ndarray,
             sent: np.ndarray | None = None) -> MissionSeries:
    """A MissionSeries from arrays of K ticks of N vehicles (see cpf.timeseries.format); ``sent``
    (K, N) bool, default every tick (periodic transmission)."""
    index = {vid: i for i, vid in enumerate(ids)}
    edge_index = [(index[i], index[j]) for i, j in edges]
    e_norm = np.linalg.norm(e_body_m, axis=2)
    edge_up, connected = link_state(hears, edge_index)
    g_lo, g_hi = gamma.min(axis=0), gamma.max(axis=0)
    path_xyz = np.stack([paths.paths[i].eval(np.linspace(g_lo[i], g_hi[i], 600)).p
                         for i in range(len(ids))])
    return MissionSeries(
        t_s=t_s, ids=np.array(ids), gamma=gamma, gamma_dot=gamma_dot, z=z, p_ned_m=p_ned_m,
        rpy_rad=rpy_rad, v_body_m_s=v_body_m_s, omega_body_rad_s=omega_body_rad_s,
        e_body_m=e_body_m, e_norm_m=e_norm,
        path_distance_m=path_distance(paths, p_ned_m, gamma, e_norm), V=V, u_cmd=u_cmd,
        u_applied=u_applied, saturated=saturated_ticks(u_cmd, u_applied),
        neighbours_heard=hears.sum(axis=2),
        sent=np.ones(gamma.shape, dtype=bool) if sent is None else np.asarray(sent, dtype=bool),
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        edge_up=edge_up, connected=connected, path_xyz_m=path_xyz, control_hz=float(control_hz),
        v_L=float(v_L), a1=float(a1), a2=float(a2), scenario_name=scenario_name)
