"""One control tick (vehicle_agent/control.py) = law (10) over the period, then the PF law with
v_r = v_L and eta = gamma_dot - v_L (issue 13 item 5).

Checked against the theory, not against itself: the PF Lyapunov identity (eq. 7 of the controller
note) holds at the tick with the eta the CC step produced (so the PF law moves the path point at
the coordination's rate, not at v_L); a formation in consensus on the reference is left on it;
rows are independent (an agent's N = 1 tick equals its row of the in-process N = 3 tick, which
the lockstep-equality test relies on).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from cpf.model import body_accel, skew
from cpf.paths import FleetPaths, Helix, Translated
from cpf.vehicle import load_vehicle_file
from vehicle_agent.cc_law import RK4_NODES, CCGains, cc_step
from vehicle_agent.control import Body, TickLaws, TickResult, control_tick
from vehicle_agent.pf_law import PFGains, pf_control, vdot_formula

PARAMS = load_vehicle_file()
PF_GAINS = PFGains.from_scales(PARAMS)
CC_GAINS = CCGains(a1=2.0, a2=0.5)
V_L, DT = 0.5, 0.1
LAWS = TickLaws(PARAMS, PF_GAINS, CC_GAINS, V_L, DT)
HELIX = Helix(radius_m=20.0, climb_m=0.05, period=400.0, phase_rad=-0.75 * np.pi)
PATHS = FleetPaths(tuple(Translated(HELIX, (0.0, 0.0, z)) for z in (-10.0, -5.0, 0.0)))


def state(rng: np.random.Generator, gamma: np.ndarray):
    """Vehicles a few metres off their paths, yawed along the tangent +- 0.3 rad, moving."""
    n = gamma.size
    pt = PATHS.eval(gamma)
    p = pt.p + rng.normal(0.0, 2.0, (n, 3))
    R = np.empty((n, 3, 3))
    for i in range(n):
        yaw = np.arctan2(pt.d1[i, 1], pt.d1[i, 0]) + rng.uniform(-0.3, 0.3)
        R[i] = expm(skew(np.array([0.0, rng.uniform(-0.1, 0.1), yaw])))
    v = np.column_stack([rng.uniform(0.8, 1.5, n), rng.normal(0, 0.05, n), rng.normal(0, 0.05, n)])
    omega = rng.normal(0.0, 0.02, (n, 3))
    return p, R, v, omega


def tick(p, R, v, omega, gamma, z, nbr, count) -> TickResult:
    return control_tick(Body(p, R, v, omega), gamma, z, nbr, count, PATHS, LAWS)


def disagreeing_case(seed: int = 3):
    """Graph 1 - 2 - 3 with vehicle 1 ahead, 3 behind; neighbours predicted at the RK4 nodes."""
    rng = np.random.default_rng(seed)
    gamma = np.array([81.0, 80.0, 78.5])
    z = np.array([0.02, -0.01, 0.0])
    adjacency = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=float)
    nbr = np.column_stack([adjacency @ (gamma + V_L * s * DT) for s in RK4_NODES])
    return (*state(rng, gamma), gamma, z, nbr, adjacency.sum(1))


def test_coordination_part_is_one_cc_step():
    p, R, v, omega, gamma, z, nbr, count = disagreeing_case()
    out = tick(p, R, v, omega, gamma, z, nbr, count)
    g_dot, g_next, z_next = cc_step(gamma, z, nbr, count, V_L, CC_GAINS, DT)
    np.testing.assert_array_equal(out.gamma_dot, g_dot)
    np.testing.assert_array_equal(out.gamma_next, g_next)
    np.testing.assert_array_equal(out.z_next, z_next)
    # law (10) at t_k: sum_j (gamma_i - gamma_j) = 1, -1 + 1.5, -1.5
    np.testing.assert_allclose(out.gamma_dot, V_L + z - np.array([1.0, 0.5, -1.5]) / CC_GAINS.a1,
                               rtol=0, atol=1e-12)


def test_command_is_the_pf_law_at_gamma_with_eta_from_the_cc_step():
    p, R, v, omega, gamma, z, nbr, count = disagreeing_case()
    out = tick(p, R, v, omega, gamma, z, nbr, count)
    ref = pf_control(p, R, v, omega, PATHS.eval(gamma), V_L, 0.0, 0.0, out.gamma_dot, PARAMS,
                     PF_GAINS)
    assert out.u_cmd.shape == (3, 3)
    np.testing.assert_allclose(out.u_cmd[:, 0], ref.u1, rtol=1e-12)
    np.testing.assert_allclose(out.u_cmd[:, 1:], ref.u2, rtol=1e-12)
    np.testing.assert_allclose(out.pf.V, ref.V, rtol=1e-12)


def test_lyapunov_identity_holds_with_the_ticks_eta():
    """dV/dt along the plant under the tick's command, the path point moving at the tick's
    gamma_dot, equals -k_e e'M^-1 e + e'delta - phi'K_phi phi - kappa z2'K_z z2 + mu eta with
    eta = gamma_dot - v_L (central difference, h = 1e-4 s). Dropping mu eta misses by far more
    than the tolerance: the case's eta is of order 0.5."""
    p, R, v, omega, gamma, z, nbr, count = disagreeing_case()
    out = tick(p, R, v, omega, gamma, z, nbr, count)
    eta = out.gamma_dot - V_L
    v_dot, omega_dot = body_accel(v, omega, R, out.u_cmd[:, 0], out.u_cmd[:, 1:], PARAMS)

    def V_at(h: float) -> np.ndarray:
        R_h = np.stack([R[i] @ expm(h * skew(omega[i])) for i in range(3)])
        p_h = p + h * np.einsum("nij,nj->ni", R, v)
        g_h = gamma + h * out.gamma_dot
        return pf_control(p_h, R_h, v + h * v_dot, omega + h * omega_dot, PATHS.eval(g_h),
                          V_L, 0.0, 0.0, out.gamma_dot, PARAMS, PF_GAINS).V

    h = 1e-4
    v_dot_fd = (V_at(h) - V_at(-h)) / (2 * h)
    predicted = vdot_formula(out.pf, eta, PF_GAINS, PARAMS)
    mu_eta = out.pf.mu * eta
    assert np.all(np.abs(mu_eta) > 1e3 * np.abs(v_dot_fd - predicted))
    np.testing.assert_allclose(v_dot_fd, predicted, rtol=1e-5, atol=1e-6 * np.abs(mu_eta).max())


def test_consensus_on_the_reference_stays_there():
    rng = np.random.default_rng(5)
    gamma = np.full(3, 80.0)
    count = np.array([1.0, 2.0, 1.0])
    nbr = np.column_stack([count * (80.0 + V_L * s * DT) for s in RK4_NODES])
    out = tick(*state(rng, gamma), gamma, np.zeros(3), nbr, count)
    np.testing.assert_allclose(out.gamma_dot, V_L, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.gamma_next, 80.0 + V_L * DT, rtol=0, atol=1e-13)
    np.testing.assert_allclose(out.z_next, 0.0, rtol=0, atol=1e-15)


def test_each_row_is_the_tick_of_one_vehicle():
    """An agent runs the tick with N = 1 on its own row: the same numbers as the fleet tick."""
    p, R, v, omega, gamma, z, nbr, count = disagreeing_case(seed=11)
    fleet = tick(p, R, v, omega, gamma, z, nbr, count)
    for i in range(3):
        one = control_tick(Body(p[i:i + 1], R[i:i + 1], v[i:i + 1], omega[i:i + 1]),
                           gamma[i:i + 1], z[i:i + 1], nbr[i:i + 1], count[i:i + 1],
                           FleetPaths((PATHS.paths[i],)), LAWS)
        np.testing.assert_allclose(one.u_cmd[0], fleet.u_cmd[i], rtol=1e-13, atol=0)
        for name in ("gamma_dot", "gamma_next", "z_next"):
            assert getattr(one, name)[0] == getattr(fleet, name)[i]


@pytest.mark.parametrize("bad", ["gamma", "p"])
def test_shapes_must_agree(bad):
    p, R, v, omega, gamma, z, nbr, count = disagreeing_case()
    if bad == "gamma":
        gamma = gamma[:2]
    else:
        p = p[:2]
    with pytest.raises(ValueError):
        tick(p, R, v, omega, gamma, z, nbr, count)
