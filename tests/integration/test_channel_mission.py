"""The in-process paper mission over modems: TDMA and the physical channel (issue 10)."""

from pathlib import Path

import numpy as np

import mission.simulate as simulate
from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def _run(name, tmp_path, monkeypatch):
    relays = []
    real = simulate.AcousticRelay

    def capture(*args, **kwargs):
        relays.append(real(*args, **kwargs))
        return relays[-1]

    monkeypatch.setattr(simulate, "AcousticRelay", capture)
    setup = MissionSetup.build(load_scenario(SCENARIOS / f"{name}.yaml"))
    ts = run_mission(setup).series
    return setup, ts, write_outputs(setup, ts, tmp_path / name), relays[0]


def _windows(err, control_hz, window_s):
    n = int(window_s * control_hz)
    return [float(err[a:a + n].max()) for a in range(0, len(err) - n + 1, n)]


def test_paper_mission_under_tdma_with_the_range_model_converges(tmp_path, monkeypatch):
    """Three 2 s slots, half-duplex, Micro-Modem class channel at tens of metres: every slot gets
    through (no SNR, collision or half-duplex loss), and the coordination error decays in every
    50 s window (until it reaches the numerical floor, 1e-10) to under 3 % of where it started;
    the vehicles follow their paths."""
    setup, ts, m, relay = _run("paper_tdma", tmp_path, monkeypatch)
    stats = relay.stats
    assert stats["dropped_collision"] == stats["dropped_half_duplex"] == 0
    assert stats["dropped_snr"] == stats["dropped_range"] == 0
    cycles = 400 // 6 + 1
    # 2 edges both ways every cycle; vehicle 3's slot at t = 400 s is still in the air at the end
    assert stats["delivered"] == 4 * cycles - 1
    g = ts.gamma
    err = np.abs(g[:, :-1] - g[:, 1:]).max(axis=1)
    w = _windows(err, 10, 50.0)
    above_floor = [x for x in w if x > 1e-10]
    assert all(b < a for a, b in zip(above_floor, above_floor[1:])), w
    assert w[-1] < 0.03 * w[0]
    assert m["decay_rate_measured"] > 0.005
    for v in m["vehicles"].values():
        assert v["path_distance"] < 0.2


def test_a_vehicle_out_of_range_loses_its_links_and_the_others_keep_coordinating(tmp_path, monkeypatch):
    """Vehicle 3 runs off along a line past max_range_m: its links are lost to 'range', alpha_hat
    counts the disconnection (T0 and Lemma 4: not certified, the loss is not brief), vehicles 1 and 2 converge, 3 keeps gamma_dot = v_L."""
    setup, ts, m, relay = _run("paper_out_of_range", tmp_path, monkeypatch)
    assert relay.stats["dropped_range"] > 0
    d13 = np.linalg.norm(ts.p_ned_m[:, 0] - ts.p_ned_m[:, 2], axis=1)
    gone = d13 > 60.0 + 20.0
    assert gone[-1] and gone.mean() > 0.5
    assert m["alpha_measured"] > 0.5
    # one outage spans most of the run: (5) and Lemma 4 are not certified (issue 22, 5 (a))
    assert m["T0_measured"] is None and "more than half of the run" in m["connectivity_reason"]
    assert m["lemma4_holds"] is None and m["decay_rate_guaranteed"] is None
    late = ts.t_s > 0.75 * ts.t_s[-1]
    assert np.abs(ts.gamma[late, 0] - ts.gamma[late, 1]).max() < 0.01
    assert np.abs(ts.gamma_dot[late, 2] - 0.5).max() < 1e-9
    assert [tuple(e) for e in setup.edges] == [(1, 2), (1, 3), (2, 3)]
    assert ts.edge_up[late, 0].all() and not ts.edge_up[late, 1:].any()
