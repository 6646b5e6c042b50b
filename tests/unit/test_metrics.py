"""Mission metrics against a synthetic MissionSeries whose every metric is known by construction.

The synthetic run (``make_series``): 3 vehicles, 10 Hz, 200 s; the graph is disconnected for the
first 7.5 s of every 10 s (α = 0.75, T0 = 7.5 s, the paper's section V.B); the coordination
offsets decay as exp(−R(t)) with R growing at −0.1/s during outages and 1.1/s otherwise, so
R(10 m) = 0.2·10 m exactly: the disagreement decays at 0.2/s on average but not monotonically.
Spikes are planted just before the tail (must be ignored) and inside it (must be found).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cpf.timeseries import MissionSeries
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.metrics import compute_metrics, coordination_error, disagreement_norm, gamma_ij

HZ = 10.0
DT = 0.1
K = 2000  # 200 s
IDS = np.array([1, 2, 3])
V_L = 0.5
OFFSETS = np.array([10.0, 0.0, -10.0])
RATE_MEAN = 0.2  # [1/s] average over one 10 s period
RATE_DOWN = -0.1  # [1/s] the disagreement grows while links are down
RATE_UP = (RATE_MEAN * 10.0 - RATE_DOWN * 7.5) / 2.5  # 1.1 /s
E_EXPECTED = 2.364  # [m], |M delta| / k_e of the paper mission
LAMBDA_C, LAMBDA_D = 0.9844, 0.1170
TAIL = 1500  # floor(0.75 K)
SAT_TICKS_V2 = [3, 77, 500, 501, 502, 1234, 1999]


def paper_connected(k: np.ndarray) -> np.ndarray:
    """Connected except the first 75 ticks (7.5 s) of every 100 ticks (10 s)."""
    return (k % 100) >= 75


def helix(gamma: np.ndarray, z0: float) -> np.ndarray:
    """The paper's path p_d(γ) [m, NED] for γ of any shape -> (..., 3)."""
    phase = 2 * np.pi / 400.0 * gamma - 3 * np.pi / 4
    return np.stack([20 * np.cos(phase), 20 * np.sin(phase), 0.05 * gamma + z0], axis=-1)


def make_series(connected: np.ndarray | None = None, K: int = K, offsets=OFFSETS) -> MissionSeries:
    k = np.arange(K)
    t = k * DT
    if connected is None:
        connected = paper_connected(k)
    connected = np.asarray(connected, dtype=bool)
    rate = np.where(connected, RATE_UP, RATE_DOWN)  # (K,)
    R = np.concatenate(([0.0], np.cumsum(rate * DT)[:-1]))  # R(t_k) = sum_{m<k} r_m dt
    decay = np.exp(-R)
    offsets = np.asarray(offsets, dtype=float)
    N = offsets.size
    gamma = V_L * t[:, None] + offsets[None, :] * decay[:, None]
    gamma_dot = V_L - rate[:, None] * offsets[None, :] * decay[:, None]

    e_norm = E_EXPECTED + (8.0 - E_EXPECTED) * np.exp(-0.05 * t)[:, None] * (1 + 0.1 * np.arange(N))
    dist = 0.5 * np.exp(-0.05 * t)[:, None] * np.ones(N)
    saturated = np.zeros((K, N), dtype=bool)
    if K > 1500:
        # spikes just before the tail: must be ignored
        e_norm[TAIL - 1, :] = 50.0
        dist[TAIL - 1, :] = 9.0
        gamma_dot[TAIL - 1, 0] = V_L + 5.0
        gamma[TAIL - 1, 2] += 3.0
        # spikes inside the tail: must be found
        e_norm[1900, 1] = 2.6
        dist[1600, 2] = 0.3
        gamma_dot[1700, 2] = V_L - 0.03
        gamma[1800, 0] += 0.004
        saturated[:50, 0] = True
        saturated[SAT_TICKS_V2, 1] = True

    z0 = np.array([-10.0, -5.0, 0.0, 5.0, 10.0][:N])
    p = helix(gamma, z0[None, :]) + np.array([1.0, -1.0, 0.5]) * np.exp(-0.05 * t)[:, None, None]
    g_path = np.linspace(gamma.min(), gamma.max(), 200)
    path_xyz = np.stack([helix(g_path, z0[n]) for n in range(N)])
    zeros3 = np.zeros((K, N, 3))
    edges = np.array([[IDS[n], IDS[n + 1]] for n in range(N - 1)]).reshape(-1, 2)
    return MissionSeries(
        t_s=t, ids=np.arange(1, N + 1), gamma=gamma, gamma_dot=gamma_dot,
        z=np.zeros((K, N)), p_ned_m=p, rpy_rad=zeros3, v_body_m_s=zeros3,
        omega_body_rad_s=zeros3, e_body_m=zeros3, e_norm_m=e_norm, path_distance_m=dist,
        V=np.zeros((K, N)), u_cmd=zeros3, u_applied=zeros3, saturated=saturated,
        neighbours_heard=np.zeros((K, N), dtype=int), sent=np.ones((K, N), dtype=bool), edges=edges,
        edge_up=np.repeat(connected[:, None], len(edges), axis=1), connected=connected,
        path_xyz_m=path_xyz, control_hz=HZ, v_L=V_L, a1=1.0, a2=1.6, scenario_name="synthetic",
    )


@pytest.fixture(scope="module")
def series() -> MissionSeries:
    return make_series()


@pytest.fixture(scope="module")
def metrics(series) -> dict:
    return compute_metrics(series, lambda_c=LAMBDA_C, lambda_d=LAMBDA_D, e_norm_expected_m=E_EXPECTED)


def test_connectivity_matches_paper_section_VB(metrics):
    assert metrics["alpha_measured"] == pytest.approx(0.75, abs=1e-12)
    assert metrics["T0_measured"] == pytest.approx(7.5, abs=1e-9)
    assert metrics["outage_period_s"] == pytest.approx(10.0)


@pytest.mark.parametrize(
    "blocks, alpha, T0",
    [
        ([(200, 230)], 0.03, 3.0),  # one outage of L seconds: T0 = L
        ([(100, 130), (140, 190)], 0.08, (8 * 0.92 - 1 * 0.08) / 0.92),  # two outages, 1 s apart
        ([], 0.0, 0.0),  # never down
    ],
)
def test_T0_is_the_smallest_satisfying_eq5(blocks, alpha, T0):
    connected = np.ones(1000, dtype=bool)  # 100 s
    for a, b in blocks:
        connected[a:b] = False
    m = compute_metrics(make_series(connected, K=1000), lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["alpha_measured"] == pytest.approx(alpha, abs=1e-12)
    assert m["T0_measured"] == pytest.approx(T0, abs=1e-9)
    # the definition itself: T_p(tau, t) <= alpha (t - tau) + (1 - alpha) T0 on every window
    chi = (~connected).astype(float)
    S = np.concatenate(([0.0], np.cumsum((chi - alpha) * DT)))
    worst = max(S[k] - S[:k + 1].min() for k in range(S.size))
    assert worst <= (1 - alpha) * m["T0_measured"] + 1e-9
    if 0 < alpha < 1:
        assert worst == pytest.approx((1 - alpha) * m["T0_measured"], abs=1e-9)


@pytest.mark.parametrize("blocks, alpha, why", [
    ([(0, 1000)], 1.0, "never connected"),              # always down: (5) with alpha = 1 bounds nothing
    ([(0, 300), (301, 1000)], 0.999, "more than half of the run"),   # one connected tick
    ([(300, 1000)], 0.7, "more than half of the run"),  # gone for good after 30 s (T0 = 70 s)
])
def test_T0_and_lemma4_are_not_certified_where_the_graph_is_almost_never_connected(
        blocks, alpha, why):
    """Issue 22 item 5 (a): T0 is null with a reason, not 0.0 (nor the length of the run);
    Lemma 4's verdict and guarantee are null too; alpha_hat stays the measured fraction."""
    connected = np.ones(1000, dtype=bool)  # 100 s
    for a, b in blocks:
        connected[a:b] = False
    m = compute_metrics(make_series(connected, K=1000), lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["alpha_measured"] == pytest.approx(alpha, abs=1e-12)
    assert m["T0_measured"] is None and m["connectivity_certified"] is False
    assert m["connectivity_reason"].startswith("not certified: ") and why in m["connectivity_reason"]
    assert m["lemma4_holds"] is None and m["decay_rate_guaranteed"] is None
    assert m["lemma4_bound"] == pytest.approx(lemma4_bound(LAMBDA_C, LAMBDA_D))
    json.dumps(m, allow_nan=False)


def test_T0_at_half_the_run_is_still_certified():
    connected = np.ones(1000, dtype=bool)
    connected[500:1000] = False                        # T0 = 50 s of 100 s: the boundary
    m = compute_metrics(make_series(connected, K=1000), lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["T0_measured"] == pytest.approx(50.0, abs=1e-9)
    assert m["connectivity_certified"] is True and m["connectivity_reason"] is None
    assert m["lemma4_holds"] is True


def test_decay_rate_measured_through_outages(series, metrics):
    err = disagreement_norm(series.gamma)
    assert err[0] == pytest.approx(math.sqrt(200.0))
    # the disagreement is not monotone (grows during outages) and reaches the numerical floor,
    # so a naive fit over all samples would not give the rate
    assert np.any(np.diff(err[:800]) > 0)
    assert err[1400] < 1e-7 * err[0]
    assert metrics["decay_rate_measured"] == pytest.approx(RATE_MEAN, rel=0.02)
    # sampled at whole outage periods the construction is exactly exp(-0.2 t)
    assert metrics["decay_rate_measured"] == pytest.approx(RATE_MEAN, rel=1e-6)
    assert metrics["decay_rate_measured"] >= metrics["decay_rate_guaranteed"]


def test_decay_rate_without_outages_uses_all_samples():
    m = compute_metrics(make_series(np.ones(1000, dtype=bool), K=1000),
                        lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["outage_period_s"] is None
    assert m["decay_rate_measured"] == pytest.approx(RATE_UP, rel=1e-6)


def test_decay_rate_none_when_already_coordinated():
    m = compute_metrics(make_series(K=1000, offsets=[0.0, 0.0, 0.0]),
                        lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["decay_rate_measured"] is None
    assert m["coordination_error"] == pytest.approx(0.0, abs=1e-12)


def test_tail_errors_exact(series, metrics):
    assert metrics["coordination_error"] == pytest.approx(0.004, abs=1e-10)
    assert metrics["speed_error"] == pytest.approx(0.03, abs=1e-12)
    v = metrics["vehicles"]
    assert set(v) == {"1", "2", "3"}
    assert v["3"]["speed_error"] == pytest.approx(0.03, abs=1e-12)
    assert v["1"]["speed_error"] < 1e-9 and v["2"]["speed_error"] < 1e-9
    e_tail_start = series.e_norm_m[TAIL]
    assert v["1"]["e_norm"] == pytest.approx(e_tail_start[0], abs=1e-12)
    assert v["2"]["e_norm"] == pytest.approx(2.6, abs=1e-12)
    assert v["3"]["e_norm"] == pytest.approx(e_tail_start[2], abs=1e-12)
    for n, vid in enumerate("123"):
        assert v[vid]["e_norm_final"] == pytest.approx(series.e_norm_m[-1, n], abs=1e-12)
    d_tail_start = 0.5 * math.exp(-0.05 * TAIL * DT)
    assert v["1"]["path_distance"] == pytest.approx(d_tail_start, rel=1e-12)
    assert v["2"]["path_distance"] == pytest.approx(d_tail_start, rel=1e-12)
    assert v["3"]["path_distance"] == pytest.approx(0.3, abs=1e-12)
    assert v["1"]["saturation_time_s"] == pytest.approx(5.0, abs=1e-12)
    assert v["2"]["saturation_time_s"] == pytest.approx(0.7, abs=1e-12)
    assert v["3"]["saturation_time_s"] == 0.0
    assert metrics["e_norm_expected"] == E_EXPECTED
    assert metrics["e_norm_rel_error"] == pytest.approx((2.6 - E_EXPECTED) / E_EXPECTED, rel=1e-12)


def test_lemma4_certificate_paper_gains(metrics):
    assert metrics["lambda_c"] == LAMBDA_C and metrics["lambda_d"] == LAMBDA_D
    assert metrics["lemma4_bound"] == pytest.approx(0.894, abs=5e-4)
    assert metrics["lemma4_holds"] is True
    lam = 0.25 * LAMBDA_C - 0.75 * LAMBDA_D
    assert metrics["decay_rate_guaranteed"] == pytest.approx(lam / 2, rel=1e-9)
    assert metrics["decay_rate_guaranteed"] == pytest.approx(0.0792, abs=1e-4)


def test_lemma4_fails_above_bound():
    connected = np.arange(1000) % 20 == 0  # alpha = 0.95 > 0.894, brief losses (1.9 s)
    m = compute_metrics(make_series(connected, K=1000), lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["alpha_measured"] == pytest.approx(0.95)
    assert m["lemma4_holds"] is False and m["connectivity_certified"] is True
    assert m["decay_rate_guaranteed"] < 0


def test_run_description(metrics):
    assert metrics["duration_s"] == pytest.approx(200.0)
    assert metrics["control_hz"] == 10.0
    assert metrics["n_vehicles"] == 3
    assert metrics["scenario"] == "synthetic"
    assert metrics["e_norm_rel_error"] is not None


def _plain(x) -> bool:
    if isinstance(x, dict):
        return all(type(k) is str and _plain(v) for k, v in x.items())
    if isinstance(x, list):
        return all(_plain(v) for v in x)
    return x is None or type(x) in (bool, int, float, str)


def test_json_ready_and_survives_file_round_trip(series, metrics, tmp_path):
    assert _plain(metrics)
    json.dumps(metrics, allow_nan=False)
    loaded = MissionSeries.load(series.save(tmp_path / "timeseries.npz"))
    again = compute_metrics(loaded, lambda_c=LAMBDA_C, lambda_d=LAMBDA_D, e_norm_expected_m=E_EXPECTED)
    assert again == metrics


def test_no_expected_e_norm_gives_none(series):
    m = compute_metrics(series, lambda_c=LAMBDA_C, lambda_d=LAMBDA_D)
    assert m["e_norm_expected"] is None and m["e_norm_rel_error"] is None


def test_gamma_ij_by_vehicle_id(series):
    g12 = gamma_ij(series, 1, 2)
    assert g12.shape == (K,)
    np.testing.assert_allclose(g12, series.gamma[:, 0] - series.gamma[:, 1])
    np.testing.assert_allclose(gamma_ij(series, 3, 1), -gamma_ij(series, 1, 3))
    assert g12[0] == pytest.approx(10.0)
    with pytest.raises(KeyError):
        gamma_ij(series, 1, 7)


def test_coordination_error_alone_is_the_metric(series, metrics):
    """The sweep's coordination error is the metric's, from the same function."""
    assert coordination_error(series.gamma) == metrics["coordination_error"]
    gamma = np.array(series.gamma, dtype=float)
    gamma[-1, 0] = np.nan
    assert coordination_error(gamma) is None


def test_lemma4_keys_are_lemma4s(metrics):
    a = metrics["alpha_measured"]
    assert metrics["lemma4_bound"] == lemma4_bound(LAMBDA_C, LAMBDA_D)
    assert metrics["decay_rate_guaranteed"] == lemma4_rate(LAMBDA_C, LAMBDA_D, a) / 2

