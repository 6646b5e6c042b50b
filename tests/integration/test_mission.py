"""The in-process paper mission against the paper and the controller note's numbers."""

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.lag import expected_lag_m
from analysis.metrics import mission_metrics
from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    setup = MissionSetup.build(load_scenario(SCENARIOS / "paper.yaml"))
    ts = run_mission(setup).series
    out = tmp_path_factory.mktemp("paper")
    metrics = write_outputs(setup, ts, out)
    return setup, ts, metrics, out


def test_paper_mission_meets_the_thresholds(paper):
    setup, ts, m, out = paper
    assert m["coordination_error"] < 1e-3
    assert m["speed_error"] < 1e-3
    expected = expected_lag_m(setup.scenario, setup.params)
    assert expected == pytest.approx(2.364, abs=1e-3)
    for vid, v in m["vehicles"].items():
        assert v["path_distance"] < 0.2, vid
        assert abs(v["e_norm"] - expected) / expected < 0.05, vid
        assert v["saturation_time_s"] == 0.0
    assert json.loads((out / "metrics.json").read_text()) == m
    for name in ("trajectories.png", "errors.png", "timeseries.npz"):
        assert (out / name).stat().st_size > 10_000


def test_paper_connectivity_and_lemma4(paper):
    _, _, m, _ = paper
    assert m["alpha_measured"] == pytest.approx(0.75, abs=1e-9)
    assert m["T0_measured"] == pytest.approx(7.5, abs=1e-6)
    assert m["lemma4_holds"] and m["lemma4_bound"] == pytest.approx(0.894, abs=1e-3)
    assert m["decay_rate_guaranteed"] == pytest.approx(0.0792, abs=1e-4)
    # measured decay of the coordination error (controller note: 0.134/s) beats the guarantee
    assert m["decay_rate_measured"] == pytest.approx(0.134, abs=0.01)
    assert m["decay_rate_measured"] > m["decay_rate_guaranteed"]


def test_paper_coordination_history_matches_the_note(paper):
    """Controller note, full mission: gamma12 9.0 -> 1.95 (10 s) -> 0.127 (25 s) -> 0.009 (50 s)."""
    _, ts, _, _ = paper
    g12 = ts.gamma[:, 0] - ts.gamma[:, 1]
    at = lambda t: abs(g12[int(round(t * ts.control_hz))])
    assert at(0) == pytest.approx(9.0, abs=0.05)
    assert at(10) == pytest.approx(1.95, rel=0.05)
    assert at(25) == pytest.approx(0.127, rel=0.1)
    assert at(50) == pytest.approx(0.009, rel=0.1)
    assert at(100) < 1e-4
    tail = ts.t_s > 300
    assert np.max(np.abs(ts.gamma_dot[tail] - 0.5)) < 1e-6


def test_paper_pf_errors_match_the_note(paper):
    """Note: ||e_1|| 8.9 -> 2.53 (25 s) -> 2.36 from 100 s; heading along the path, pitch
    about -8.9 deg (the helix slope), roll 0; |u2| ~ 8e3 N m at most."""
    _, ts, _, _ = paper
    e1 = ts.e_norm_m[:, 0]
    assert e1[0] == pytest.approx(8.88, abs=0.05)
    assert e1[250] == pytest.approx(2.53, abs=0.1)
    assert np.all(np.abs(ts.e_norm_m[ts.t_s >= 100] - 2.362) < 0.02)
    pitch_deg = np.degrees(ts.rpy_rad[ts.t_s > 300, :, 1])
    roll_deg = np.degrees(ts.rpy_rad[ts.t_s > 300, :, 0])
    assert np.all(np.abs(np.abs(pitch_deg) - 8.9) < 1.0)
    assert np.all(np.abs(roll_deg) < 0.5)
    assert np.max(np.abs(ts.u_cmd[:, :, 1:])) < 2e4


@pytest.mark.parametrize("name", ["paper_noloss", "paper_bernoulli50", "paper_gilbert"])
def test_lossy_variants_converge(name):
    setup = MissionSetup.build(load_scenario(SCENARIOS / f"{name}.yaml"))
    ts = run_mission(setup).series
    m = mission_metrics(ts, setup.scenario, setup.params)   # rates from the certifier
    assert m["lemma4_certificate"] == "eq14"
    assert m["coordination_error"] < 1e-3, m["coordination_error"]
    assert m["speed_error"] < 1e-3
    # an edge counts as up in a tick when its packets got through both ways
    expected_alpha = {"paper_noloss": 0.0, "paper_bernoulli50": 1 - 0.25 ** 2}.get(name)
    if expected_alpha is not None:
        assert m["alpha_measured"] == pytest.approx(expected_alpha, abs=0.015)  # 4 sigma
    else:
        assert 0.3 < m["alpha_measured"] < 0.95


def test_blackout_keeps_following_at_v_L_and_reconverges():
    setup = MissionSetup.build(load_scenario(SCENARIOS / "paper_blackout60.yaml"))
    ts = run_mission(setup).series
    t = ts.t_s
    black = (t >= 60.5) & (t < 120)
    assert not ts.connected[black].any() and ts.connected[(t > 1) & (t < 60)].all()
    assert np.all(ts.neighbours_heard[black] == 0)
    # during the blackout z decays at a1 + a2 and every vehicle runs at v_L on its own path
    assert np.max(np.abs(ts.gamma_dot[(t > 80) & (t < 120)] - 0.5)) < 1e-6
    assert np.max(ts.path_distance_m[(t > 80) & (t < 120)]) < 0.2
    # and coordination, reached before, holds and stays reached after the links return
    g = ts.gamma - ts.gamma[:, :1]
    assert np.max(np.abs(g[t > 150])) < 1e-3
