"""An autopilot's stabilisation, as our MAVLink vehicle does it in velocity mode (a vehicle file
with ``control: kinematic``): GUIDED-style NED velocity and yaw-rate targets tracked to first
order, roll and pitch held level. Pure.

Model (targets held over the step, time constants from the vehicle file's ``kinematic`` block)::

    v̇_ned = (v_target − v_ned) / τ_v      ṗ = v_ned
    ṙ     = (r_target − r) / τ_r          ψ̇ = r

integrated exactly: ``v(dt) = v_t + (v0 − v_t) e^(−dt/τ)``, ``p(dt) = p0 + v_t dt + (v0 − v_t)
τ (1 − e^(−dt/τ))`` and the same for (r, ψ). The state stays in the 13-number layout of
``cpf.state`` (attitude a pure yaw, v_body = R' v_ned, omega = (0, 0, r)). A settled step to
v_target reaches it to 1 % in 4.6 τ_v (ArduSub measured: 0.50/0.28 m/s for 0.5/0.3 commanded).
No current and no dynamics of the hull: this is what the autopilot makes of the vehicle, not
the vehicle.
"""

from __future__ import annotations

import numpy as np

from cpf.model import quat_to_rot, rpy_to_quat, velocity_targets_ned
from cpf.vehicle import KinematicGains


def _first_order(x0, target, dt_s: float, tau_s: float):
    """(value, integral increment) of a first-order lag from x0 towards target over dt_s."""
    decay = np.exp(-dt_s / tau_s)
    value = target + (x0 - target) * decay
    return value, target * dt_s + (x0 - target) * tau_s * (1.0 - decay)


def track_step(x: np.ndarray, v_target_ned: np.ndarray, r_target: np.ndarray, dt_s: float,
               gains: KinematicGains) -> np.ndarray:
    """States x (N, 13) after dt_s [s] tracking v_target_ned (N, 3) [m/s] and r_target (N,)
    [rad/s] (the module's model)."""
    x = np.asarray(x, dtype=float)
    R = quat_to_rot(x[:, 3:7])
    psi = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    v0 = np.einsum("nij,nj->ni", R, x[:, 7:10])
    v, dp = _first_order(v0, np.asarray(v_target_ned, dtype=float), dt_s, gains.tau_v_s)
    r, dpsi = _first_order(x[:, 12], np.asarray(r_target, dtype=float), dt_s, gains.tau_r_s)
    psi = np.angle(np.exp(1j * (psi + dpsi)))
    zeros = np.zeros_like(psi)
    q = rpy_to_quat(zeros, zeros, psi)
    c, s = np.cos(psi), np.sin(psi)
    v_body = np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])
    return np.column_stack([x[:, 0:3] + dp, q, v_body, zeros, zeros, r])


def track_command_step(x: np.ndarray, u_cmd: np.ndarray, dt_s: float,
                       gains: KinematicGains) -> np.ndarray:
    """The kinematic law's command u_cmd (N, 3) (u, w [m/s], r [rad/s]) sent as NED velocity +
    yaw-rate targets at each vehicle's current heading (as the autopilot backend sends it),
    tracked over dt_s [s]: the in-process stand-in for backend + autopilot."""
    R = quat_to_rot(np.asarray(x, dtype=float)[:, 3:7])
    v_ned, r = velocity_targets_ned(u_cmd, np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    return track_step(x, v_ned, r, dt_s, gains)
