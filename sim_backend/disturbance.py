"""Disturbances the plant applies and the controller does not know (``disturbances:`` in the
scenario, or sent live with ``cpf gs disturb``), as a pure function around the plant step.

- ``current``: water moving at v_c [m/s, NED]. With an irrotational, constant current the
  hydrodynamics act on the velocity relative to the water (what ``x`` holds) and only the
  kinematics change, p_dot = R v_r + v_c: over a control period the position moves on by
  v_c dt on top of the plant's own step (exact for a current constant over the period).
- ``thrust_loss``: the surge force the vehicle produces is (1 - fraction) of its saturated
  command; ``u_applied`` stays the saturated command (what the actuators were asked to do), so
  the saturation metric keeps its meaning.
- ``push``: an impulse J [N s, NED] at t_s: the body velocity jumps by R^T J / M (M the
  diagonal of rigid-body plus added mass), once, in the control period holding t_s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cpf.model import quat_to_rot
from cpf.state import P, Q, V
from cpf.vehicle import VehicleParams
from sim_backend.velocity_tracker import track_command_step
from sim_backend.plant import fast_step, saturate


def disturbed_step(x: np.ndarray, u_cmd: np.ndarray, t_s: float, dt_s: float, n_substeps: int,
                   params: VehicleParams, ids: Sequence[int],
                   disturbances: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """``fast_step`` over the period [t_s, t_s + dt_s) of vehicles ``ids`` (rows of x, u_cmd)
    with the disturbances active then: (x_next (N, 13), u_applied (N, 3)). A kinematic vehicle
    file (``control: kinematic``): u_cmd is the kinematic law's (u, w, r), tracked by the
    autopilot's stand-in (``sim_backend.velocity_tracker.track_command_step``; no
    disturbances), u_applied the command within the autopilot's limits."""
    if params.kinematic is not None:
        cmd_max = params.kinematic.cmd_max
        return (track_command_step(x, np.asarray(u_cmd, dtype=float), dt_s, params.kinematic),
                np.clip(np.asarray(u_cmd, dtype=float), -cmd_max, cmd_max))
    if not disturbances:
        return fast_step(x, u_cmd, dt_s, n_substeps, params)
    row = {vid: i for i, vid in enumerate(ids)}
    u_eff = np.array(u_cmd, dtype=float, copy=True)
    drift = np.zeros((len(ids), 3))
    kicks = []
    for d in disturbances:
        if d.type == "thrust_loss" and d.vehicle in row and d.active(t_s):
            u_eff[row[d.vehicle], 0] *= 1.0 - d.fraction
        elif d.type == "current" and d.active(t_s):
            for vid in (d.vehicles or ids):
                if vid in row:
                    drift[row[vid]] += d.v_ned_m_s
        elif d.type == "push" and d.vehicle in row and t_s <= d.t_s < t_s + dt_s:
            kicks.append((row[d.vehicle], np.asarray(d.impulse_ned_n_s, dtype=float)))
    x_next, _ = fast_step(x, u_eff, dt_s, n_substeps, params)
    x_next[:, P] += drift * dt_s
    for i, impulse in kicks:
        R = quat_to_rot(x_next[i:i + 1, Q])[0]
        x_next[i, V] += (R.T @ impulse) / params.M_kg
    return x_next, saturate(u_cmd, params)
