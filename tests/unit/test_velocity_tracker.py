"""Our MAVLink vehicle's velocity mode (sim_backend/velocity_tracker.py, issue 26 item 2): the
first-order tracker in closed form against a fine Euler integration of its ODE, its step response
against e^(-t/tau), and the core's refusal of setpoints it does not take."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpf import mavlink as cm
from cpf.model import rpy_to_quat
from cpf.vehicle import load_vehicle_file
from sim_backend.mavlink_vehicle import VehicleCore
from sim_backend.velocity_tracker import track_step

ROOT = Path(__file__).resolve().parents[2]
PARAMS = load_vehicle_file(ROOT / "deploy" / "vehicles" / "kinematic_auv.yaml")
G = PARAMS.kinematic
mav = cm.mavlink


def start(psi: float = 0.3) -> np.ndarray:
    q = rpy_to_quat(np.zeros(1), np.zeros(1), np.array([psi]))[0]
    return np.concatenate([[1.0, 2.0, 3.0], q, [0.2, 0.0, 0.0], [0.0, 0.0, 0.05]])[None, :]


def test_closed_form_equals_the_ode():
    x0, vt, rt = start(), np.array([[0.4, -0.3, 0.1]]), np.array([0.2])
    x = track_step(x0, vt, rt, 2.0, G)
    # Euler on p, v (NED), psi, r with a 1e-5 s step
    c, s = np.cos(0.3), np.sin(0.3)
    v = np.array([c * 0.2, s * 0.2, 0.0])
    p, psi, r = x0[0, :3].copy(), 0.3, 0.05
    h = 1e-5
    for _ in range(int(2.0 / h)):
        p += h * v
        psi += h * r
        v += h * (vt[0] - v) / G.tau_v_s
        r += h * (rt[0] - r) / G.tau_r_s
    np.testing.assert_allclose(x[0, :3], p, atol=1e-5)
    psi_x = np.arctan2(2 * (x[0, 3] * x[0, 6]), 1 - 2 * x[0, 6] ** 2)
    np.testing.assert_allclose(psi_x, psi, atol=1e-5)
    np.testing.assert_allclose(x[0, 12], r, atol=1e-5)
    c2, s2 = np.cos(psi), np.sin(psi)
    np.testing.assert_allclose(x[0, 7:10], [c2 * v[0] + s2 * v[1], -s2 * v[0] + c2 * v[1], v[2]],
                               atol=1e-5)


def test_step_response_is_first_order():
    x0 = start(0.0)
    x0[0, 7:13] = 0.0
    t = G.tau_v_s
    x = track_step(x0, np.array([[0.5, 0.0, 0.0]]), np.array([0.0]), t, G)
    np.testing.assert_allclose(x[0, 7], 0.5 * (1 - np.exp(-1.0)), rtol=1e-12)


def core() -> VehicleCore:
    c = VehicleCore(1, start()[0], PARAMS, dt_control_s=0.1, substeps=10, lockstep=False)
    c.armed = True
    return c


def test_velocity_mode_takes_0x5c7_and_refuses_the_rest():
    c = core()
    mav_enc = cm.new_mav(255, cm.CONTROLLER_COMPID, None)

    def decoded(msg):
        return cm.Receiver(None).feed(msg.pack(mav_enc))[0]

    c.handle(decoded(cm.velocity_target(0, 1, [3.0, 0.0, 2.0], 9.0)), 0.0)
    np.testing.assert_allclose(c.target, [G.u_max_m_s, 0.0, G.w_max_m_s, G.r_max_rad_s])
    bad = cm.velocity_target(0, 1, [0.1, 0.0, 0.0], 0.0)
    bad.type_mask = 0x0FF8                       # a position target
    c.handle(decoded(bad), 0.0)
    assert c.rejected["unsupported_setpoint"] == 1
    c.handle(decoded(mav.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0.0] * 8)), 0.0)
    assert c.rejected["unsupported_setpoint"] == 2
    np.testing.assert_allclose(c.target, [G.u_max_m_s, 0.0, G.w_max_m_s, G.r_max_rad_s])
