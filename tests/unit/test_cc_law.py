"""Law (10) and its one-period step ``cc_step`` against the closed-form solution of the linear
system (issue 13 item 5).

In the frame moving with the reference (g = gamma - v_L t 1, L 1 = 0) law (10) over a fixed
graph with Laplacian L is linear and autonomous::

    d/dt [g; z] = M [g; z],   M = [[-L/a1, I], [L, -(a1 + a2) I]]

so [g; z](t) = expm(M t) [g; z](0). ``cc_step`` integrates each vehicle separately with its
neighbours' gamma_j given at the RK4 nodes (start, middle, end of the period); fed the exact
neighbour trajectory it must follow the closed form to RK4's fourth order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from cpf.graph import laplacian
from vehicle_agent.cc_law import RK4_NODES, CCGains, cc_rates, cc_step, disagreement

GAINS = CCGains(a1=2.0, a2=0.5)
V_L = 0.5
IDS = (1, 2, 3)
PATH_GRAPH = ((1, 2), (2, 3))            # 1 - 2 - 3: not complete, so rows differ
GAMMA0 = np.array([3.0, 0.0, -1.0])
Z0 = np.array([0.1, -0.2, 0.05])


def system_matrix(lap: np.ndarray, gains: CCGains) -> np.ndarray:
    n = lap.shape[0]
    eye = np.eye(n)
    return np.block([[-lap / gains.a1, eye], [lap, -(gains.a1 + gains.a2) * eye]])


def closed_form(t_s: float, lap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gamma(t), z(t)) of law (10) with exact neighbour states, from (GAMMA0, Z0)."""
    n = lap.shape[0]
    x = expm(system_matrix(lap, GAINS) * t_s) @ np.concatenate([GAMMA0, Z0])
    return x[:n] + V_L * t_s, x[n:]


def run_cc_step(lap: np.ndarray, t_end_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """cc_step over [0, t_end] with each vehicle's neighbour sum taken from the closed form at
    t_k + RK4_NODES * dt (what a perfect estimator would predict)."""
    adjacency = np.diag(np.diag(lap)) - lap
    n_nbr = np.diag(lap).copy()
    gamma, z = GAMMA0.copy(), Z0.copy()
    steps = round(t_end_s / dt_s)
    for k in range(steps):
        t = k * dt_s
        nbr = np.column_stack([adjacency @ closed_form(t + s * dt_s, lap)[0] for s in RK4_NODES])
        _, gamma, z = cc_step(gamma, z, nbr, n_nbr, V_L, GAINS, dt_s)
    return gamma, z


def test_gains_must_be_positive():
    for a1, a2 in ((0.0, 1.0), (1.0, -0.1)):
        with pytest.raises(ValueError, match="a1 and a2 must be positive"):
            CCGains(a1, a2)


def test_rates_are_law_10():
    g_dot, z_dot = cc_rates(np.array([1.0]), np.array([0.3]), np.array([2.0]), V_L, GAINS)
    assert g_dot[0] == pytest.approx(V_L + 0.3 - 2.0 / GAINS.a1, abs=1e-15)
    assert z_dot[0] == pytest.approx(-(GAINS.a1 + GAINS.a2) * 0.3 + 2.0, abs=1e-15)


def test_disagreement_is_the_sum_of_differences():
    assert disagreement(2.0, np.array([1.0, 0.5, 3.0])) == pytest.approx(1.0 + 1.5 - 1.0)
    assert disagreement(2.0, np.array([])) == 0.0


def test_lonely_vehicle_follows_the_exponential():
    """No neighbours: z = z0 exp(-c t), gamma = gamma0 + v_L t + z0 (1 - exp(-c t)) / c,
    c = a1 + a2; RK4's error after one step of dt is below (c dt)^5 / 120 of z0 / c."""
    c, dt, z0 = GAINS.a1 + GAINS.a2, 0.1, 0.4
    g_dot0, gamma, z = cc_step(np.array([1.0]), np.array([z0]), np.zeros((1, 3)), np.zeros(1),
                               V_L, GAINS, dt)
    assert g_dot0[0] == pytest.approx(V_L + z0, abs=1e-15)
    decay = math.exp(-c * dt)
    assert z[0] == pytest.approx(z0 * decay, abs=z0 * (c * dt) ** 5 / 120)
    assert gamma[0] == pytest.approx(1.0 + V_L * dt + z0 * (1 - decay) / c,
                                     abs=z0 / c * (c * dt) ** 5 / 120)


def test_consensus_moving_at_v_L_is_an_equilibrium():
    """Equal gammas, z = 0, neighbours predicted at gamma + v_L s: every vehicle runs at v_L
    and the step is exact."""
    lap = laplacian(IDS, PATH_GRAPH)
    n_nbr = np.diag(lap)
    gamma = np.full(3, 7.0)
    dt = 0.1
    nbr = np.outer(n_nbr, [7.0 + V_L * s * dt for s in RK4_NODES])
    g_dot0, g_next, z_next = cc_step(gamma, np.zeros(3), nbr, n_nbr, V_L, GAINS, dt)
    np.testing.assert_allclose(g_dot0, V_L, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g_next, 7.0 + V_L * dt, rtol=0, atol=1e-14)
    np.testing.assert_allclose(z_next, 0.0, rtol=0, atol=1e-15)


def test_rate_at_start_is_law_10_at_t_k():
    lap = laplacian(IDS, PATH_GRAPH)
    adjacency = np.diag(np.diag(lap)) - lap
    nbr = np.column_stack([adjacency @ closed_form(s * 0.1, lap)[0] for s in RK4_NODES])
    g_dot0, _, _ = cc_step(GAMMA0, Z0, nbr, np.diag(lap), V_L, GAINS, 0.1)
    expected = V_L + Z0 - lap @ GAMMA0 / GAINS.a1
    np.testing.assert_allclose(g_dot0, expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("edges", [PATH_GRAPH, ((1, 2), (1, 3), (2, 3))])
def test_step_matches_the_closed_form_to_fourth_order(edges):
    """10 s of law (10) on a 3-vehicle graph: close to expm, and halving dt divides the error
    by about 2^4 = 16 (a step that held gamma_j over the period, or read it at the wrong nodes,
    would be first or second order)."""
    lap = laplacian(IDS, edges)
    gamma_exact, z_exact = closed_form(10.0, lap)
    errors = []
    for dt in (0.2, 0.1):
        gamma, z = run_cc_step(lap, 10.0, dt)
        errors.append(max(np.abs(gamma - gamma_exact).max(), np.abs(z - z_exact).max()))
    assert errors[1] < 1e-7
    assert 16 / 1.5 < errors[0] / errors[1] < 16 * 1.5


def test_coordination_error_decays_at_the_slowest_mode():
    """gamma_i - gamma_j decays like the slowest eigenvalue of M on the disagreement subspace
    (the consensus mode g = 1 c, z = 0 does not decay): after 20 s the spread is within a
    factor 2 of spread(0) exp(-rate t) (a rate off by a factor 2 would be e^1.7 away)."""
    lap = laplacian(IDS, PATH_GRAPH)
    eig = np.linalg.eigvals(system_matrix(lap, GAINS))
    decaying = eig[np.abs(eig) > 1e-9]
    rate = -decaying.real.max()
    gamma, _ = run_cc_step(lap, 20.0, 0.1)
    spread0 = np.ptp(GAMMA0)
    predicted = spread0 * math.exp(-rate * 20.0)
    assert predicted / 2 < np.ptp(gamma) < 2 * predicted


def rk4_with_cc_rates(gamma, z, nbr, count, v_L, gains, dt):
    """The step written over arrays with ``cc_rates``: what the compiled kernel must equal."""
    def rates(node, g, zz):
        return cc_rates(g, zz, count * g - nbr[:, node], v_L, gains)

    h = 0.5 * dt
    k1g, k1z = rates(0, gamma, z)
    k2g, k2z = rates(1, gamma + h * k1g, z + h * k1z)
    k3g, k3z = rates(1, gamma + h * k2g, z + h * k2z)
    k4g, k4z = rates(2, gamma + dt * k3g, z + dt * k3z)
    return (k1g, gamma + dt / 6.0 * (k1g + 2 * k2g + 2 * k3g + k4g),
            z + dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z))


@pytest.mark.parametrize("n", [1, 3, 50])
def test_the_compiled_step_is_law_10_by_rk4_to_the_bit(n):
    """cc_step's kernel against RK4 of ``cc_rates`` over arrays: the same bits, for random
    states, gains, neighbour counts and periods (a swapped node or sign would differ at once)."""
    rng = np.random.default_rng(n)
    for _ in range(20):
        gains = CCGains(*rng.uniform(0.05, 3.0, 2))
        gamma, z = rng.normal(size=n), rng.normal(size=n)
        nbr, count = rng.normal(size=(n, 3)), rng.integers(0, 5, n).astype(float)
        v_L, dt = rng.uniform(0.1, 1.0), rng.uniform(0.01, 1.0)
        got = cc_step(gamma, z, nbr, count, v_L, gains, dt)
        for a, b in zip(got, rk4_with_cc_rates(gamma, z, nbr, count, v_L, gains, dt)):
            assert np.array_equal(a, b)


def test_a_step_with_mismatched_shapes_names_them():
    with pytest.raises(ValueError, match="gamma_neighbours_at"):
        cc_step(np.zeros(3), np.zeros(3), np.zeros((3, 2)), np.zeros(3), V_L, GAINS, 0.1)
