"""The kinematic PF law (vehicle_agent/kinematic_law.py, issue 26 item 1) against its theory.

With an ideal velocity-tracking vehicle (ṗ = R_ψ(u, 0, w), ψ̇ = r, integrated exactly with the
command held over each period): V = ½‖ε‖² never grows, saturated or not (the Lyapunov argument
of the module, L_min > |p_d'γ̇|); unsaturated, ‖ε‖ decays at the designed rate k; the centre
ends on the helix within ρ − √(ρ² − ε1²) and trails its target by ε1, heading along the tangent;
with law (10) in the loop (the paper's three helices) the formation coordinates. Batched equals
N single calls; the vehicle file chooses the law and refuses a half-given one.
"""

from __future__ import annotations

import numpy as np
import pytest

from cpf.errors import VehicleFileError
from cpf.paths import FleetPaths, Helix, Translated
from cpf.vehicle import KinematicGains, load_vehicle_file
from vehicle_agent.cc_law import RK4_NODES, CCGains
from vehicle_agent.control import Body, TickLaws, control_tick
from vehicle_agent.kinematic_law import (heading_rad, ideal_vehicle_step, kinematic_control,
                                         velocity_targets_ned)
from vehicle_agent.pf_law import PFGains

GAINS = KinematicGains(k_1_s=0.2, lookahead_m=1.0, u_max_m_s=1.0, w_max_m_s=0.5, r_max_rad_s=0.5)
RADIUS_M = 20.0
HELIX = Helix(radius_m=RADIUS_M, climb_m=0.05, period=400.0, phase_rad=-0.75 * np.pi)
PATHS = FleetPaths(tuple(Translated(HELIX, (0.0, 0.0, z)) for z in (-10.0, -5.0, 0.0)))
P0 = np.array([[5.0, -10.0, -5.0], [5.0, -15.0, 0.0], [5.0, -20.0, 5.0]])   # the paper's starts
DT, V_L = 0.1, 0.5


def fly_single_rate(gamma0: np.ndarray, psi0: np.ndarray, t_end_s: float):
    """The closed loop with gamma_dot = v_L: (t, ‖ε‖, V, scale, p, ψ, γ) per tick."""
    p, psi, gamma = P0.copy(), psi0.copy(), gamma0.copy()
    rows = []
    for k in range(int(round(t_end_s / DT))):
        out = kinematic_control(p, psi, PATHS.eval(gamma), np.full(3, V_L), GAINS)
        rows.append((k * DT, np.linalg.norm(out.eps, axis=1), out.V, out.scale, p, psi, gamma))
        p, psi = ideal_vehicle_step(p, psi, out.u_cmd, DT)
        gamma = gamma + V_L * DT
    return rows


def test_V_never_grows_and_unsaturated_decay_is_at_rate_k():
    rows = fly_single_rate(np.array([80.4, 71.4, 66.4]), np.zeros(3), 120.0)
    V = np.array([r[2] for r in rows])
    scale = np.array([r[3] for r in rows])
    assert scale[0].min() < 1.0                       # the start saturates the autopilot
    assert np.all(np.diff(V, axis=0) <= 1e-12)        # saturated or not, V never grows
    # the unsaturated stretch: ‖ε‖ decays like exp(-k t) (the ZOH over 0.1 s costs < 1 %)
    eps = np.array([r[1] for r in rows])
    i0 = int(np.argmax(scale.min(axis=1) == 1.0)) + 5
    span = 50
    rate = np.log(eps[i0] / eps[i0 + span]) / (span * DT)
    np.testing.assert_allclose(rate, GAINS.k_1_s, rtol=0.02)


def test_centre_ends_on_the_helix_trailing_by_the_lookahead_heading_along_the_tangent():
    rows = fly_single_rate(np.array([80.4, 71.4, 66.4]), np.zeros(3), 200.0)
    _, eps, _, scale, p, psi, gamma = rows[-1]
    assert eps.max() < 1e-6
    # distance to the path: the centre runs the circle of radius sqrt(rho^2 - eps1^2), at its
    # target's depth, asin(eps1/rho) of a turn behind it (the helix climbs meanwhile)
    a = RADIUS_M - np.sqrt(RADIUS_M ** 2 - GAINS.lookahead_m ** 2)
    climb_per_rad = HELIX.climb_m * HELIX.period / (2 * np.pi)
    b = climb_per_rad * np.arcsin(GAINS.lookahead_m / RADIUS_M)
    expected = np.hypot(a, b * np.cos(np.arctan(climb_per_rad / RADIUS_M)))
    pts = PATHS.eval(gamma)
    closest = PATHS.closest_gamma(p, gamma - 5.0, gamma + 5.0, grid=20001)
    dist = np.linalg.norm(PATHS.eval(closest).p - p, axis=1)
    np.testing.assert_allclose(dist, expected, rtol=0.05)
    np.testing.assert_allclose(np.linalg.norm(p - pts.p, axis=1), GAINS.lookahead_m, rtol=0.01)
    course = np.arctan2(pts.d1[:, 1], pts.d1[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (psi - course))), 0.0,
                               atol=np.arcsin(GAINS.lookahead_m / RADIUS_M) + 1e-3)


def test_three_helices_with_law_10_coordinate_and_follow():
    """control_tick with a kinematic vehicle file: law (10) over the path graph 1-2-3 (links up),
    the kinematic law with its gamma_dot, the ideal vehicle."""
    params = load_vehicle_file("deploy/vehicles/kinematic_auv.yaml")
    laws = TickLaws(params, PFGains.from_scales(params), CCGains(a1=1.0, a2=1.6), V_L, DT)
    adjacency = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=float)
    p, psi = P0.copy(), np.zeros(3)
    gamma, z = np.array([80.4, 71.4, 66.4]), np.zeros(3)
    for _ in range(int(150 / DT)):
        nbr = np.column_stack([adjacency @ (gamma + V_L * s * DT) for s in RK4_NODES])
        R = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
                      for a in psi])
        res = control_tick(Body(p, R, np.zeros((3, 3)), np.zeros((3, 3))), gamma, z, nbr,
                           adjacency.sum(1), PATHS, laws)
        p, psi = ideal_vehicle_step(p, psi, res.u_cmd, DT)
        gamma, z = res.gamma_next, res.z_next
    assert np.max(np.abs(np.diff(gamma))) < 1e-2
    np.testing.assert_allclose(res.gamma_dot, V_L, atol=1e-3)
    assert np.linalg.norm(res.pf.eps, axis=1).max() < 0.05


def test_batched_law_equals_single_calls():
    rng = np.random.default_rng(7)
    n = 6
    paths = FleetPaths(tuple(Translated(HELIX, (0.0, 0.0, float(z))) for z in range(n)))
    gamma = rng.uniform(0, 100, n)
    pts = paths.eval(gamma)
    p = pts.p + rng.normal(0, 5, (n, 3))
    psi = rng.uniform(-np.pi, np.pi, n)
    gd = rng.uniform(0.2, 0.8, n)
    out = kinematic_control(p, psi, pts, gd, GAINS)
    for i in range(n):
        one = kinematic_control(p[i:i + 1], psi[i:i + 1],
                                FleetPaths((paths.paths[i],)).eval(gamma[i:i + 1]), gd[i:i + 1],
                                GAINS)
        for name in ("u_cmd", "eps", "e", "V", "scale"):
            np.testing.assert_allclose(getattr(out, name)[i], getattr(one, name)[0], rtol=1e-14,
                                       atol=1e-14, err_msg=name)


def test_commands_stay_within_the_autopilot_limits_and_map_to_ned():
    rng = np.random.default_rng(2)
    gamma = rng.uniform(0, 100, 3)
    out = kinematic_control(P0 + rng.normal(0, 30, (3, 3)), rng.uniform(-3, 3, 3),
                            PATHS.eval(gamma), np.full(3, 3.0), GAINS)
    assert np.all(np.abs(out.u_cmd) <= GAINS.cmd_max * (1 + 1e-12))
    psi = np.array([0.0, np.pi / 2, np.pi])
    v, r = velocity_targets_ned(np.array([[1.0, 0.2, 0.1]] * 3), psi)
    np.testing.assert_allclose(v, [[1, 0, 0.2], [0, 1, 0.2], [-1, 0, 0.2]], atol=1e-15)
    np.testing.assert_array_equal(r, [0.1] * 3)
    R = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]] for a in psi])
    np.testing.assert_allclose(heading_rad(R), psi)


def test_vehicle_file_chooses_the_law_and_refuses_half_of_it(tmp_path):
    assert load_vehicle_file().kinematic is None
    assert load_vehicle_file("deploy/vehicles/kinematic_auv.yaml").is_kinematic
    text = open("deploy/vehicles/kinematic_auv.yaml").read()
    (tmp_path / "a.yaml").write_text(text.split("kinematic:\n", 1)[0])
    with pytest.raises(VehicleFileError, match="kinematic: required"):
        load_vehicle_file(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text(text.replace("lookahead_m: 1.0", "lookahead_m: -1"))
    with pytest.raises(VehicleFileError, match="lookahead_m"):
        load_vehicle_file(tmp_path / "b.yaml")
    (tmp_path / "c.yaml").write_text(text.replace("control: kinematic", "control: warp"))
    with pytest.raises(VehicleFileError, match="control"):
        load_vehicle_file(tmp_path / "c.yaml")
