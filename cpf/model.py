"""The vehicle's force model (eqs. 1-2 and section V.A, as corrected in the controller note).

Pure functions over arrays with a leading vehicle axis: vectors are (N, 3), rotations (N, 3, 3),
parameters broadcast from (3,). Shared by the plant and by the PF law, which uses the same
model. Frames: v, omega in {B}; R maps {B} to {I} (NED, z down).
"""

from __future__ import annotations

import numpy as np

from cpf.vehicle import VehicleParams


def skew(x: np.ndarray) -> np.ndarray:
    """S(x) of eq. (1): S(x) y = x × y. x (..., 3) -> (..., 3, 3)."""
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape + (3,))
    out[..., 0, 1] = -x[..., 2]
    out[..., 0, 2] = x[..., 1]
    out[..., 1, 0] = x[..., 2]
    out[..., 1, 2] = -x[..., 0]
    out[..., 2, 0] = -x[..., 1]
    out[..., 2, 1] = x[..., 0]
    return out


def rotT(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R' x for each vehicle: R (N, 3, 3), x (N, 3) -> (N, 3) (inertial to body)."""
    return np.einsum("nji,nj->ni", R, x)


def rot(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R x for each vehicle (body to inertial)."""
    return np.einsum("nij,nj->ni", R, x)


SMALL_FLEET = 8
"""Up to this many vehicles quat_to_rot computes on Python floats (faster than numpy there)."""


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), shape (N, 4), to R (N, 3, 3) mapping {B} to {I}.
    (Up to SMALL_FLEET vehicles, an agent's or a small fleet's every tick: the same operations
    on Python floats, the same bits, without two dozen numpy calls on tiny arrays: 3-5 us
    instead of 17 us for N = 1..3.)"""
    if q.shape[0] <= SMALL_FLEET:
        return np.array([[[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                          [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                          [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
                         for w, x, y, z in q.tolist()], dtype=float).reshape(q.shape[0], 3, 3)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rpy_to_quat(roll_rad: np.ndarray, pitch_rad: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) [rad], each (N,), to quaternions (N, 4)."""
    cr, sr = np.cos(np.asarray(roll_rad) / 2), np.sin(np.asarray(roll_rad) / 2)
    cp, sp = np.cos(np.asarray(pitch_rad) / 2), np.sin(np.asarray(pitch_rad) / 2)
    cy, sy = np.cos(np.asarray(yaw_rad) / 2), np.sin(np.asarray(yaw_rad) / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def rot_to_rpy(R: np.ndarray) -> np.ndarray:
    """R (N, 3, 3) to ZYX Euler angles (roll, pitch, yaw) [rad], shape (N, 3)."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def restoring_force_body(R: np.ndarray, params: VehicleParams) -> np.ndarray:
    """R'(0, 0, W - B)': net weight in {B} [N] (NED: positive W - B pulls down)."""
    return (params.W_N - params.B_N) * R[:, 2, :]


def f_v(v: np.ndarray, R: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Damping and restoring force in {B} [N]: f_v = -D_v(v) v + R'(0, 0, W - B)'."""
    D = params.D_lin + params.D_quad * np.abs(v)
    return -D * v + restoring_force_body(R, params)


def f_omega(omega: np.ndarray, R: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Damping and restoring torque in {B} [N m]: -D_w(w) w - S(r_B) R'(0, 0, B)'."""
    D = params.Dw_lin + params.Dw_quad * np.abs(omega)
    buoy_body = params.B_N * R[:, 2, :]                # R'(0, 0, B)'
    return -D * omega - np.cross(params.r_B_m, buoy_body)


def tau0(v: np.ndarray, omega: np.ndarray, R: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Torque without control [N m]: -S(v) M v - S(w) J w + f_w (Munk moment corrected)."""
    Mv = params.M_kg * v
    Jw = params.J_kg_m2 * omega
    return -np.cross(v, Mv) - np.cross(omega, Jw) + f_omega(omega, R, params)


def body_accel(
    v: np.ndarray, omega: np.ndarray, R: np.ndarray, u1: np.ndarray, u2: np.ndarray,
    params: VehicleParams,
) -> tuple[np.ndarray, np.ndarray]:
    """(v_dot [m/s^2], omega_dot [rad/s^2]) in {B} from eq. (2).

    u1 (N,) surge force tau_u [N] along g1 = e1; u2 (N, 2) torques (tau_q, tau_r) [N m]
    along G2 = [e2 e3]. Roll is unactuated.
    """
    Mv = params.M_kg * v
    force = -np.cross(omega, Mv) + f_v(v, R, params)
    force[:, 0] += u1
    torque = tau0(v, omega, R, params)
    torque[:, 1:] += u2
    return force / params.M_kg, torque / params.J_kg_m2


def velocity_targets_ned(u_cmd: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic law's command (N, 3) (surge u [m/s], vertical w [m/s, down], yaw rate r
    [rad/s]) as an autopilot takes it (SET_POSITION_TARGET_LOCAL_NED, velocities + yaw rate):
    the NED velocity (N, 3) [m/s] of (u, w) at headings psi (N,) [rad], and the yaw rate (N,)."""
    u_cmd = np.asarray(u_cmd, dtype=float)
    v = np.column_stack([u_cmd[:, 0] * np.cos(psi), u_cmd[:, 0] * np.sin(psi), u_cmd[:, 1]])
    return v, u_cmd[:, 2].copy()
