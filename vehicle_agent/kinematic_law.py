"""Kinematic path-following law for autopilot-stabilised vehicles (``control: kinematic``).

An autopilot (ArduSub's GUIDED mode, our MAVLink vehicle's velocity mode) stabilises attitude
and tracks velocity targets itself; the agent commands, per vehicle, a surge speed u [m/s], a
vertical speed w [m/s] (NED, positive down) and a yaw rate r [rad/s]. Pure functions over a
leading vehicle axis N; frames as everywhere: {I} NED, heading ψ the yaw of the body.

Model (the autopilot tracks its targets; roll and pitch held level)::

    ṗ = R_ψ (u, 0, w),   ψ̇ = r          R_ψ the rotation by ψ about the down axis

Control point ahead of the vehicle's centre, ``ℓ = R_ψ (ε1, 0, 0)``, ε1 = ``lookahead_m`` > 0:
its velocity ``d/dt (p + ℓ) = R_ψ (u, ε1 r, w)`` is fully actuated. With the error of the
control point from the virtual target ``ε = p + ℓ − p_d(γ)`` and law (10)'s γ̇ as the target's
speed along the path::

    b = R_ψ' (p_d'(γ) γ̇ − k ε)                       body-frame velocity wanted of the point
    s = min(1, min_i L_i / |b_i|),   L = (u_max, ε1 r_max, w_max)
    (u, r, w) = s (b_1, b_2 / ε1, b_3)

so that ``ε̇ = s (p_d' γ̇ − k ε) − p_d' γ̇``. With ``V = ½ ε'ε``:

    unsaturated (s = 1):  V̇ = −2k V                (exponential, rate k for ‖ε‖; no η term:
                                                     γ̇ itself is fed forward, not v_L)
    saturated   (s < 1):  V̇ = −s k‖ε‖² − (1 − s) ε'p_d'γ̇ < 0  whenever  L_min > |p_d'| |γ̇|

(``s ‖b‖ ≥ L_min`` because ``s ≥ L_min / ‖b‖_∞``, and ``‖b‖ ≤ k‖ε‖ + |p_d'γ̇|``). So ε → 0
from any start while the path's own speed stays below the smallest limit L_min =
min(u_max, w_max, ε1 r_max) (``KinematicGains.speed_limit_m_s``). Assumptions: the autopilot
tracks (u, w, r) (its lag, τ_v of our vehicle's tracker, is a perturbation the exponential
margin k absorbs for k τ_v ≪ 1); the heading is the body's yaw (pitch well inside ±90°); no
current.

Internal dynamics (ψ): with ε = 0 the point moves at p_d'γ̇ and ``ε1 ψ̇ = |p_d'_xy γ̇| sin(χ − ψ)``
(χ the path's course): the heading converges to the tangent for γ̇ > 0 (the vehicle leads with
its nose; ψ = χ + π is the unstable equilibrium). In steady state the centre trails its target
by ε1 (the designed along-track lag, ``‖e‖ → ε1``), at its depth; on a circle of radius ρ it
runs on the circle of radius √(ρ² − ε1²), a = ρ − √(ρ² − ε1²) ≈ ε1²/(2ρ) off it, and on a helix
climbing c per radian also b = c·asin(ε1/ρ) off in depth: a distance to the path of
√(a² + (b cos θ)²), θ = atan(c/ρ) the slope (0.159 m for the paper's helix with ε1 = 1 m;
a smaller ε1 shrinks it, at the price of yaw rates ∝ 1/ε1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cpf.model import velocity_targets_ned  # noqa: F401 - the command's convention, re-exported
from cpf.vehicle import KinematicGains
from vehicle_agent.pf_law import PathSample


class KinematicOutput(NamedTuple):
    """Commands and errors of the kinematic law, one row per vehicle.

    u_cmd (N, 3) (u [m/s], w [m/s] down, r [rad/s]): surge, vertical speed, yaw rate, in the
    slots of the dynamic law's (τ_u, τ_q, τ_r); eps (N, 3) control-point error ε in {I} [m];
    e (N, 3) the centre's error R_ψ'(p − p_d) [m] (heading frame: along, across, down); V (N,)
    ½‖ε‖² [m²]; scale (N,) s, the saturation scaling (1: unsaturated); phi (N, 3), z2 (N, 2)
    zeros (no velocity or rate error at this level: the autopilot's own), in the rows' layout.
    """

    u_cmd: np.ndarray
    eps: np.ndarray
    e: np.ndarray
    V: np.ndarray
    scale: np.ndarray
    phi: np.ndarray
    z2: np.ndarray


def heading_rad(R: np.ndarray) -> np.ndarray:
    """ψ (N,) [rad]: the yaw of body -> NED rotations R (N, 3, 3) (ZYX Euler)."""
    return np.arctan2(R[:, 1, 0], R[:, 0, 0])


def kinematic_control(p: np.ndarray, psi: np.ndarray, path: PathSample, gamma_dot: np.ndarray,
                      gains: KinematicGains) -> KinematicOutput:
    """The law of the module docstring. ``p`` (N, 3) NED [m]; ``psi`` (N,) heading [rad];
    ``path`` sampled at each vehicle's γ; ``gamma_dot`` (N,) law (10)'s rate [1/s]."""
    p = np.asarray(p, dtype=float)
    c, s_ = np.cos(psi), np.sin(psi)
    eps1 = gains.lookahead_m
    ahead = np.column_stack([eps1 * c, eps1 * s_, np.zeros_like(c)])
    eps = p + ahead - path.p
    v_I = path.d1 * np.asarray(gamma_dot, dtype=float)[:, None] - gains.k_1_s * eps
    b = np.column_stack([c * v_I[:, 0] + s_ * v_I[:, 1], -s_ * v_I[:, 0] + c * v_I[:, 1], v_I[:, 2]])
    limit = np.array([gains.u_max_m_s, eps1 * gains.r_max_rad_s, gains.w_max_m_s])
    with np.errstate(divide="ignore"):
        ratio = np.where(np.abs(b) > 0, limit / np.abs(b), np.inf)
    scale = np.minimum(1.0, ratio.min(axis=1))
    b = b * scale[:, None]
    u_cmd = np.column_stack([b[:, 0], b[:, 2], b[:, 1] / eps1])
    d = p - path.p
    e = np.column_stack([c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1], d[:, 2]])
    n = p.shape[0]
    return KinematicOutput(u_cmd, eps, e, 0.5 * np.einsum("ij,ij->i", eps, eps), scale,
                           np.zeros((n, 3)), np.zeros((n, 2)))


def ideal_vehicle_step(p: np.ndarray, psi: np.ndarray, u_cmd: np.ndarray,
                       dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic model ṗ = R_ψ(u, 0, w), ψ̇ = r of (N,) vehicles over dt_s [s] with the
    command held (exact: a circular arc in the horizontal plane). Returns (p, ψ) at t + dt."""
    u, w, r = u_cmd[:, 0], u_cmd[:, 1], u_cmd[:, 2]
    turn = r * dt_s
    small = np.abs(turn) < 1e-9
    safe_r = np.where(small, 1.0, r)
    dn = np.where(small, u * dt_s * np.cos(psi), u / safe_r * (np.sin(psi + turn) - np.sin(psi)))
    de = np.where(small, u * dt_s * np.sin(psi), -u / safe_r * (np.cos(psi + turn) - np.cos(psi)))
    return p + np.column_stack([dn, de, w * dt_s]), psi + turn
