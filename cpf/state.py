"""The vehicle state layout every process shares (plant, agent, MAVLink vehicle, recorder).

State of N vehicles: one float array ``x`` of shape (N, 13)::

    x[:, P] = p_ned_m            position of the centre of mass in {I} (NED) [m]
    x[:, Q] = q_wxyz             unit quaternion (w, x, y, z), {B} -> {I}
    x[:, V] = v_body_m_s         linear velocity in {B} (forward, right, down) [m/s]
    x[:, W] = omega_body_rad_s   angular velocity in {B} [rad/s]

Command ``u`` of shape (N, 3): (tau_u [N], tau_q [N m], tau_r [N m]); roll is unactuated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpf.model import quat_to_rot

P = slice(0, 3)     # p_ned_m
Q = slice(3, 7)     # q_wxyz, body -> NED
V = slice(7, 10)    # v_body_m_s
W = slice(10, 13)   # omega_body_rad_s
STATE_DIM = 13
INPUT_DIM = 3


def make_state(
    p_ned_m: np.ndarray, q_wxyz: np.ndarray, v_body_m_s: np.ndarray,
    omega_body_rad_s: np.ndarray,
) -> np.ndarray:
    """Stack (N, 3), (N, 4), (N, 3), (N, 3) into x (N, 13); the quaternion is normalised."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=float))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    parts = [np.atleast_2d(np.asarray(a, dtype=float)) for a in (p_ned_m, v_body_m_s,
                                                                 omega_body_rad_s)]
    n = max(q.shape[0], *(a.shape[0] for a in parts))
    x = np.empty((n, STATE_DIM))
    x[:, P] = parts[0]
    x[:, Q] = q
    x[:, V] = parts[1]
    x[:, W] = parts[2]
    return x


def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """x (N, 13) -> (p_ned_m (N, 3), R (N, 3, 3) {B}->{I}, v_body_m_s (N, 3), omega (N, 3))."""
    return x[:, P], quat_to_rot(x[:, Q]), x[:, V], x[:, W]


@dataclass(frozen=True)
class PlantState:
    """The states of a plant backend's N vehicles at one time (``vehicle_agent.backend``)."""

    k: int                  # control tick this state starts (lockstep) or the sample count
    t_s: float              # mission time of the state [s]
    x: np.ndarray           # (N, 13) the layout above
    u_applied: np.ndarray   # (N, 3) what acted since the previous state, after saturation
