"""The Sirene plant and its integrator against theory: RK4 order, SO(3), energy, steady speed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpf.model import quat_to_rot, rpy_to_quat, skew
from cpf.vehicle import load_vehicle_file
from sim_backend import kernel, plant
from sim_backend.plant import P, Q, V, W

PARAMS = load_vehicle_file()
# 35 kg of net buoyancy: the restoring force R'(0, 0, W - B)' is nonzero.
BUOYANT = dataclasses.replace(PARAMS, B_N=3435.0 * 9.81)


def random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    return plant.make_state(
        rng.normal(size=(n, 3)) * 10.0, rng.normal(size=(n, 4)),
        rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 0.5,
    )


def kinetic_energy(x: np.ndarray, params) -> np.ndarray:
    """0.5 v'Mv + 0.5 w'Jw [J], per vehicle."""
    v, omega = x[:, V], x[:, W]
    return 0.5 * (np.sum(params.M_kg * v**2, axis=1) + np.sum(params.J_kg_m2 * omega**2, axis=1))


def potential_energy(x: np.ndarray, params) -> np.ndarray:
    """Weight at the CM, buoyancy at p + R r_B, NED (z down) [J]: (B - W) z + B e3'R r_B."""
    R = quat_to_rot(x[:, Q])
    return (params.B_N - params.W_N) * x[:, 2] + params.B_N * (R[:, 2, :] @ params.r_B_m)


def test_make_state_unpack_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4, 4))
    x = plant.make_state(np.ones((4, 3)), q, 2 * np.ones((4, 3)), 3 * np.ones((4, 3)))
    assert x.shape == (4, 13)
    p, R, v, omega = plant.unpack(x)
    assert np.allclose(np.linalg.norm(x[:, Q], axis=1), 1.0, atol=1e-15)
    assert np.array_equal(p, np.ones((4, 3))) and np.array_equal(v, 2 * np.ones((4, 3)))
    assert np.array_equal(omega, 3 * np.ones((4, 3)))
    assert np.allclose(R, quat_to_rot(q / np.linalg.norm(q, axis=1, keepdims=True)), atol=1e-15)


def test_kinematics_p_dot_is_Rv_and_R_dot_is_R_S_omega():
    """q_dot = q ⊗ (0, w)/2 with w in {B} must give R_dot = R S(w) (eq. 1)."""
    rng = np.random.default_rng(1)
    x = random_state(rng, 4)
    x_dot = plant.plant_rhs(x, np.zeros((4, 3)), PARAMS)
    _, R, v, omega = plant.unpack(x)
    assert np.allclose(x_dot[:, P], np.einsum("nij,nj->ni", R, v), rtol=0, atol=1e-14)
    eps = 1e-6
    q, q_dot = x[:, Q], x_dot[:, Q]
    R_dot_fd = (quat_to_rot(q + eps * q_dot) - quat_to_rot(q - eps * q_dot)) / (2 * eps)
    assert np.allclose(R_dot_fd, R @ skew(omega), rtol=0, atol=1e-9)
    # |q| is a first integral of the quaternion kinematics
    assert np.allclose(np.sum(q * q_dot, axis=1), 0.0, atol=1e-15)


def test_power_identity_munk_and_coriolis_do_no_work():
    """d/dt KE = -v'D_v v - w'D_w w + (W-B) e3'Rv - B w'(r_B x R'e3) + (v1, w2, w3)'u.

    The Coriolis terms -S(w)Mv, -S(w)Jw and the Munk moment -S(v)Mv drop out (with the seed's
    -S(v)Jw they would not).
    """
    rng = np.random.default_rng(2)
    n = 8
    x = random_state(rng, n)
    u = rng.normal(size=(n, 3)) * np.array([1000.0, 5000.0, 5000.0])
    params = dataclasses.replace(BUOYANT, r_B_m=np.array([0.02, -0.03, -0.05]))
    x_dot = plant.plant_rhs(x, u, params)
    _, R, v, omega = plant.unpack(x)
    ke_dot = (np.sum(params.M_kg * v * x_dot[:, V], axis=1)
              + np.sum(params.J_kg_m2 * omega * x_dot[:, W], axis=1))
    damping = (np.sum((params.D_lin + params.D_quad * np.abs(v)) * v**2, axis=1)
               + np.sum((params.Dw_lin + params.Dw_quad * np.abs(omega)) * omega**2, axis=1))
    gravity = (params.W_N - params.B_N) * np.einsum("nj,nj->n", R[:, 2, :], v)
    buoyancy = -params.B_N * np.einsum("nj,nj->n", omega, np.cross(params.r_B_m, R[:, 2, :]))
    actuation = v[:, 0] * u[:, 0] + omega[:, 1] * u[:, 1] + omega[:, 2] * u[:, 2]
    expected = -damping + gravity + buoyancy + actuation
    scale = np.abs(damping) + np.abs(actuation) + np.abs(gravity) + np.abs(buoyancy)
    assert np.all(np.abs(ke_dot - expected) <= 1e-12 * scale)
    # and the total energy rate is exactly the power of damping and actuators
    e_dot = ke_dot + (params.B_N - params.W_N) * x_dot[:, 2] + params.B_N * np.einsum(
        "nj,j->n", (R @ skew(omega))[:, 2, :], params.r_B_m)
    assert np.all(np.abs(e_dot - (actuation - damping)) <= 1e-12 * scale)


def test_rk4_fourth_order_convergence():
    """Error at T = 2 s vs a fine reference, at dt, dt/2, dt/4: observed order in [3.6, 4.4].

    Non-neutral buoyancy, constant command, nonzero v and omega. The trajectories are chosen so
    that no velocity component crosses zero (|v|v is only C1 there, which would cost an order).
    """
    rpy = np.array([[0.25, -0.49, -0.42], [-0.44, -0.22, 0.37]])
    x0 = plant.make_state(
        np.array([[1.0, -2.0, 3.0], [0.0, 5.0, -1.0]]),
        rpy_to_quat(rpy[:, 0], rpy[:, 1], rpy[:, 2]),
        np.array([[1.03, 0.13, 0.17], [0.40, 0.33, 0.44]]),
        np.array([[-0.24, 0.23, -0.43], [0.06, 0.18, 0.24]]),
    )
    u = np.array([[799.0, -801.0, -1595.0], [309.0, -908.0, 1822.0]])
    T = 2.0

    def run(n_steps: int, record: bool = False):
        x, traj = x0, [x0]
        for _ in range(n_steps):
            x = plant.rk4_step(x, u, T / n_steps, BUOYANT)
            traj.append(x)
        return x, np.array(traj)

    x_ref, traj = run(640, record=True)
    vel = traj[:, :, 7:13]
    assert np.all(np.sign(vel) == np.sign(vel[0])), "reference crosses a kink of |v|v"
    errors = []
    for n_steps in (10, 20, 40):
        e = run(n_steps)[0] - x_ref
        errors.append(np.abs(np.concatenate([e[:, P], e[:, V], e[:, W]], axis=1)).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] > 1e-9, "errors too small to measure an order"
    assert np.all((orders > 3.6) & (orders < 4.4)), (errors, orders)


def test_numba_kernel_matches_numpy_step():
    rng = np.random.default_rng(3)
    x = random_state(rng, 5)
    u = rng.normal(size=(5, 3)) * np.array([2500.0, 15000.0, 15000.0])   # some saturate
    for params in (PARAMS, BUOYANT):
        x_np, u_np = plant.step(x, u, 0.1, 10, params)
        x_nb, u_nb = kernel.step_kernel(x, u, 0.1, 10, *kernel.kernel_args(params))
        assert np.array_equal(u_np, u_nb)
        for sl in (P, Q, V, W):
            scale = np.abs(x_np[:, sl]).max()
            assert np.abs(x_nb[:, sl] - x_np[:, sl]).max() <= 1e-12 * scale
        x_fast, u_fast = plant.fast_step(x, u, 0.1, 10, params)
        assert np.array_equal(x_fast, x_nb) and np.array_equal(u_fast, u_nb)


def test_kernel_args_cached_per_params():
    assert kernel.kernel_args(PARAMS) is kernel.kernel_args(PARAMS)
    assert kernel.kernel_args(BUOYANT)[8] == BUOYANT.B_N != PARAMS.B_N


def test_saturation_clips_to_vehicle_file_limits():
    u_max = np.array([PARAMS.tau_u_max_N, PARAMS.tau_q_max_N_m, PARAMS.tau_r_max_N_m])
    assert np.array_equal(u_max, [2000.0, 20000.0, 20000.0])   # deploy/vehicles/sirene.yaml
    u_cmd = np.array([[5000.0, -3e4, 1e5], [-2500.0, 100.0, -20000.000001], [10.0, -20.0, 30.0]])
    clipped = np.array([[2000.0, -2e4, 2e4], [-2000.0, 100.0, -2e4], [10.0, -20.0, 30.0]])
    assert np.array_equal(plant.saturate(u_cmd, PARAMS), clipped)
    rng = np.random.default_rng(4)
    x = random_state(rng, 3)
    for step in (plant.step, plant.fast_step):
        x_next, u_applied = step(x, u_cmd, 0.1, 10, PARAMS)
        assert np.array_equal(u_applied, clipped)
        x_clipped, _ = step(x, clipped, 0.1, 10, PARAMS)
        assert np.array_equal(x_next, x_clipped)           # the clipped command is what acts
        x_raw = x
        for _ in range(10):                                 # the unclipped one would differ
            x_raw = plant.rk4_step(x_raw, u_cmd, 0.01, PARAMS)
        assert np.abs(x_raw - x_next).max() > 1e-3


def test_rest_is_an_equilibrium_with_neutral_buoyancy():
    yaw = np.array([0.0, 0.7, -2.5])
    x = plant.make_state(
        np.array([[0.0, 0.0, 0.0], [5.0, -10.0, -5.0], [1.0, 2.0, 3.0]]),
        rpy_to_quat(np.zeros(3), np.zeros(3), yaw), np.zeros((3, 3)), np.zeros((3, 3)),
    )
    for step in (plant.step, plant.fast_step):
        x_next, _ = step(x, np.zeros((3, 3)), 0.1, 10, PARAMS)
        for sl in (P, V, W):
            assert np.array_equal(x_next[:, sl], x[:, sl])
        assert np.array_equal(x_next[0], x[0])              # R = I: bit for bit
        assert np.abs(x_next[:, Q] - x[:, Q]).max() <= 2e-16


def test_unforced_energy_is_non_increasing():
    """Zero command. W = B, r_B = 0: KE never grows. W != B, r_B != 0: KE + U never grows."""
    rng = np.random.default_rng(5)
    x0 = random_state(rng, 4)
    u = np.zeros((4, 3))
    cases = (
        (dataclasses.replace(PARAMS, r_B_m=np.zeros(3)), kinetic_energy),
        (BUOYANT, lambda x, p: kinetic_energy(x, p) + potential_energy(x, p)),
    )
    for params, energy in cases:
        x, E = x0, [energy(x0, params)]
        for _ in range(300):                               # 30 s at 100 Hz
            x, _ = plant.fast_step(x, u, 0.1, 10, params)
            E.append(energy(x, params))
        E = np.array(E)
        dE = np.diff(E, axis=0)
        assert np.all(dE <= 1e-9 * np.abs(E[:-1])), dE.max()
        assert np.all(E[0] - E[-1] > 0.5 * kinetic_energy(x0, params))   # it did dissipate


def test_constant_surge_force_reaches_steady_speed():
    """X_u u + X_|u|u u|u| = tau_u at steady state (R = I, no torque: pure surge)."""
    tau_u = np.array([1000.0, -1500.0])
    X_u, X_uu = PARAMS.D_lin[0], PARAMS.D_quad[0]
    u_ss = np.sign(tau_u) * (-X_u + np.sqrt(X_u**2 + 4 * X_uu * np.abs(tau_u))) / (2 * X_uu)
    assert np.allclose(X_u * u_ss + X_uu * u_ss * np.abs(u_ss), tau_u, rtol=1e-13)
    x = plant.make_state(np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)),
                         np.zeros((2, 3)), np.zeros((2, 3)))
    u = np.column_stack([tau_u, np.zeros(2), np.zeros(2)])
    for _ in range(2000):                                  # 200 s, time constant ~5 s
        x, _ = plant.fast_step(x, u, 0.1, 10, PARAMS)
    assert np.allclose(x[:, 7], u_ss, rtol=1e-10, atol=0)
    assert np.all(x[:, 8:13] == 0.0) and np.all(x[:, 1:3] == 0.0)
    assert np.allclose(x[:, Q], [1.0, 0, 0, 0], rtol=0, atol=0)


def test_rotation_stays_on_SO3_over_1e5_steps():
    """1e4 control periods of 10 RK4 sub-steps, spinning at ~1 rad/s: R'R = I, det R = 1."""
    x = plant.make_state(np.zeros((3, 3)), rpy_to_quat(np.zeros(3), np.zeros(3), np.zeros(3)),
                         np.array([[1.0, 0, 0]] * 3),
                         np.array([[0.5, 1.0, -1.0], [2.0, 0.3, 0.8], [-1.0, -1.0, 1.0]]))
    u = np.array([[800.0, 15000.0, -15000.0], [-500.0, 5000.0, 12000.0],
                  [0.0, -20000.0, 20000.0]])
    turned_rad = np.zeros(3)
    for _ in range(10_000):
        x, _ = plant.fast_step(x, u, 0.1, 10, PARAMS)
        turned_rad += 0.1 * np.linalg.norm(x[:, W], axis=1)
    assert np.all(turned_rad > 1e3)                        # it really rotated
    R = quat_to_rot(x[:, Q])
    assert np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.det(R) - 1.0).max() < 1e-12


def test_step_rejects_bad_shapes():
    x = plant.make_state(np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)),
                         np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        plant.fast_step(x, np.zeros((3, 3)), 0.1, 10, PARAMS)
    with pytest.raises(ValueError):
        plant.step(x[:, :12], np.zeros((2, 3)), 0.1, 10, PARAMS)
    with pytest.raises(ValueError):
        plant.fast_step(x, np.zeros((2, 3)), 0.1, 0, PARAMS)


def test_quat_to_rot_of_small_fleets_is_the_fleet_formula_bit_for_bit():
    """Up to SMALL_FLEET vehicles the rotation is computed on Python floats: the same bits as
    the numpy formula of a large fleet, for every size (and an empty fleet keeps its shape)."""
    from cpf.model import SMALL_FLEET, quat_to_rot

    rng = np.random.default_rng(7)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    fleet = quat_to_rot(q)
    for n in range(1, SMALL_FLEET + 3):
        for i in range(0, len(q) - n, 17):
            small = quat_to_rot(q[i:i + n])
            assert small.shape == (n, 3, 3) and small.dtype == np.float64
            assert np.array_equal(small, fleet[i:i + n])
    assert quat_to_rot(q[:0]).shape == (0, 3, 3)
    R = fleet[0]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
