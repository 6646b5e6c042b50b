"""The mission time series: what a run records at the control rate, and its file format.

Written by ``cpf simulate`` (and, from a recording, by the ground station) as
``DIR/timeseries.npz`` (numpy's documented zip-of-.npy format, readable with ``numpy.load``
without cpf). Sample k is taken at t_k = k / control_hz, before the control of tick k is
applied. N vehicles (order of ``ids``), E undirected edges of the communication graph.

=====================  ==========  =====================================================
key                    shape       meaning [unit, frame]
=====================  ==========  =====================================================
t_s                    (K,)        time [s]
ids                    (N,)        vehicle ids
gamma                  (K, N)      coordination state γ_i [-]
gamma_dot              (K, N)      γ̇_i from law (10) over tick k [1/s]
z                      (K, N)      auxiliary state z_i of law (10) [1/s]
p_ned_m                (K, N, 3)   position in {I} (NED) [m]
rpy_rad                (K, N, 3)   roll, pitch, yaw (ZYX) [rad]
v_body_m_s             (K, N, 3)   linear velocity in {B} [m/s]
omega_body_rad_s       (K, N, 3)   angular velocity in {B} [rad/s]
e_body_m               (K, N, 3)   PF error e = R'(p - p_d(γ)) in {B} [m]
e_norm_m               (K, N)      ‖e‖ [m]
path_distance_m        (K, N)      distance from p to the path curve [m]
V                      (K, N)      PF Lyapunov function V_i [m^2]
u_cmd                  (K, N, 3)   commanded (τ_u [N], τ_q [N m], τ_r [N m])
u_applied              (K, N, 3)   after actuator saturation
saturated              (K, N)      bool: some actuator saturated over tick k
neighbours_heard       (K, N)      number of neighbours in N_i,p at tick k
sent                   (K, N)      bool: vehicle i broadcast its packet of γ_i(t_{k+1}) at tick k
edges                  (E, 2)      undirected edges (ids)
edge_up                (K, E)      bool: edge heard both ways at tick k
connected              (K,)        bool: graph of up edges connected (χ = 1 - connected)
path_xyz_m             (N, S, 3)   each vehicle's path sampled over the run's γ range
control_hz, v_L, a1, a2  ()        scalars of the run
scenario_name          ()          str
known_ticks            (N,)        optional: vehicle i's samples are known for k < known_ticks[i]
                                   (a vehicle lost on the way: NaN after); absent: all known
=====================  ==========  =====================================================
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np


@dataclass(frozen=True, eq=False)
class MissionSeries:
    """Arrays of one run (see the module docstring for shapes and units)."""

    t_s: np.ndarray
    ids: np.ndarray
    gamma: np.ndarray
    gamma_dot: np.ndarray
    z: np.ndarray
    p_ned_m: np.ndarray
    rpy_rad: np.ndarray
    v_body_m_s: np.ndarray
    omega_body_rad_s: np.ndarray
    e_body_m: np.ndarray
    e_norm_m: np.ndarray
    path_distance_m: np.ndarray
    V: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    saturated: np.ndarray
    neighbours_heard: np.ndarray
    sent: np.ndarray
    edges: np.ndarray
    edge_up: np.ndarray
    connected: np.ndarray
    path_xyz_m: np.ndarray
    control_hz: float
    v_L: float
    a1: float
    a2: float
    scenario_name: str
    known_ticks: np.ndarray | None = None   # (N,) int; None: every vehicle's K samples known

    def lost_at(self) -> dict[int, int]:
        """{column n: K_n} of the vehicles lost on the way (known for k < K_n < K only)."""
        if self.known_ticks is None:
            return {}
        K = len(self.t_s)
        return {n: int(k) for n, k in enumerate(np.asarray(self.known_ticks).tolist()) if k < K}

    @property
    def dt_s(self) -> float:
        """Control period [s]."""
        return 1.0 / float(self.control_hz)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        # stored, not deflated: the signals are floats that deflate by a quarter only, at
        # 0.1 s of CPU for the paper mission (2.8 MB instead of 2.1 MB)
        # whole or not at all: written aside, then renamed (a run stopped meanwhile leaves none)
        partial = path.with_name(path.name + ".partial")
        try:
            with open(partial, "wb") as out:
                np.savez(out, **{f.name: np.asarray(getattr(self, f.name)) for f in fields(self)
                                 if getattr(self, f.name) is not None})
            os.replace(partial, path)
        finally:
            partial.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "MissionSeries":
        with np.load(Path(path), allow_pickle=False) as data:
            values = {}
            for f in fields(cls):
                if f.name == "known_ticks":     # optional: absent when every tick is known
                    values[f.name] = data[f.name] if f.name in data else None
                    continue
                if f.name == "sent" and "sent" not in data:    # files from before event mode
                    values["sent"] = np.ones(data["gamma"].shape, dtype=bool)
                    continue
                arr = data[f.name]
                if f.name in ("control_hz", "v_L", "a1", "a2"):
                    values[f.name] = float(arr)
                elif f.name == "scenario_name":
                    values[f.name] = str(arr)
                else:
                    values[f.name] = arr
        return cls(**values)
