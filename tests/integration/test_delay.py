"""Coordination over slow acoustic links (delays of seconds), divergence as an outcome, and
event-triggered transmission: in-process and as processes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cpf.scenario import load_scenario
from cpf.timeseries import MissionSeries
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

from .conftest import ROOT, SCENARIOS, pid_alive, write_scenario
from .test_distributed import _assert_close


def sweep_scenario(path, estimator: str, delay_s: float):
    """The scenario at ``path`` with the given estimator and fixed delay (as deploy/sweeps/delay.yaml
    varies them)."""
    from cpf.scenario import load_scenario_with
    from mission.sweep.spec import scenario_raw

    return load_scenario_with(path, scenario_raw({}, {"coordination.estimator": estimator,
                                                      "link.delay.fixed_s": float(delay_s)}, None),
                              source=f"{path} {estimator} {delay_s}")


def _cli(*args: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout_s, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})


def _tail_error(series: MissionSeries) -> float:
    g = np.asarray(series.gamma)
    tail = g[int(np.floor(0.75 * len(g))):]
    return float(np.max(tail.max(axis=1) - tail.min(axis=1)))


@pytest.mark.parametrize("delay_s", [0.5, 1.0, 3.0, 6.0])
def test_paper_mission_converges_under_seconds_of_delay(delay_s):
    """Links always up, every packet delayed: the default estimator converges (< 1e-3)."""
    sc = sweep_scenario(SCENARIOS / "paper_noloss.yaml", "symmetric", delay_s)
    assert load_scenario(SCENARIOS / "paper_noloss.yaml").coordination.estimator == "symmetric"
    outcome = run_mission(MissionSetup.build(sc))
    assert outcome.diverged is None
    assert len(outcome.series.t_s) == 4000
    assert _tail_error(outcome.series) < 1e-3


def test_reference_rate_converges_and_hold_is_biased_at_1_s():
    """The linear analysis of the issue: extrapolating at v_L converges without bias, holding
    gamma_j as received leaves a bias of the order of v_L * delay / (graph degree)."""
    ref = run_mission(MissionSetup.build(sweep_scenario(SCENARIOS / "paper_noloss.yaml", "reference_rate", 1.0)))
    hold = run_mission(MissionSetup.build(sweep_scenario(SCENARIOS / "paper_noloss.yaml", "hold", 1.0)))
    assert ref.diverged is None and _tail_error(ref.series) < 1e-9
    assert hold.diverged is None and 0.02 < _tail_error(hold.series) < 0.5


def test_reported_rate_with_1_s_delay_diverges_with_exit_3_and_outputs(tmp_path):
    sc = write_scenario(tmp_path, "paper_noloss", "rr1",
                        coordination={"v_L": 0.5, "a1": 1.0, "a2": 1.6, "estimator": "reported_rate"},
                        link={"model": "always", "delay": {"fixed_s": 1.0}})
    out = tmp_path / "out"
    r = _cli("simulate", str(sc), "--out", str(out), "--quiet")
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cpf: diverged at t = ") and "vehicle" in lines[0]
    m = json.loads((out / "metrics.json").read_text())
    d = m["diverged"]
    assert 5.0 < d["t_s"] < 60.0 and d["vehicle"] in (1, 2, 3) and "gamma" in d["what"]
    ts = MissionSeries.load(out / "timeseries.npz")
    assert ts.t_s[-1] < d["t_s"] and len(ts.t_s) == round(d["t_s"] * 10)
    assert np.isfinite(ts.gamma).all()
    assert (out / "errors.png").exists() and (out / "trajectories.png").exists()


def test_bad_coordination_values_are_one_line_and_exit_2(tmp_path):
    cases = {
        "estimator": {"coordination": {"v_L": 0.5, "a1": 1, "a2": 1.6, "estimator": "magic"}},
        "c0": {"coordination": {"v_L": 0.5, "a1": 1, "a2": 1.6, "transmit": {"mode": "event", "c0": -1}}},
        "fixed_s": {"link": {"model": "always", "delay": {"fixed_s": -1}}},
        "max_silence_s": {"coordination": {"v_L": 0.5, "a1": 1, "a2": 1.6,
                                           "transmit": {"mode": "event", "max_silence_s": 0}}},
    }
    for key, override in cases.items():
        sc = write_scenario(tmp_path, "paper", f"bad-{key}", **override)
        r = _cli("simulate", str(sc), "--out", str(tmp_path / key), "--quiet", timeout_s=60)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and key in lines[0], (key, r.stderr)


def _event_scenario(tmp_path, **transmit):
    return write_scenario(tmp_path, "paper", "event", coordination={
        "v_L": 0.5, "a1": 1.0, "a2": 1.6, "transmit": {"mode": "event", **transmit}})


def test_event_mode_saves_80_percent_and_still_coordinates_under_the_75_percent_outage(tmp_path):
    setup = MissionSetup.build(load_scenario(_event_scenario(tmp_path)))
    outcome = run_mission(setup)
    m = write_outputs(setup, outcome.series, tmp_path / "out")
    periodic = run_mission(MissionSetup.build(load_scenario(SCENARIOS / "paper.yaml"))).series
    assert np.asarray(periodic.sent).all()
    assert m["packets_saved_fraction"] >= 0.8
    assert m["packets_sent_total"] <= 0.2 * np.asarray(periodic.sent).sum()
    assert m["coordination_error"] < 1e-2
    assert m["alpha_measured"] > 0.7                    # the outage was on
    assert m["transmit"]["mode"] == "event" and m["estimator"] == "symmetric"
    assert sum(v["packets_sent"] for v in m["vehicles"].values()) == m["packets_sent_total"]


def test_max_silence_is_honoured(tmp_path):
    """A large threshold leaves only max_silence_s to trigger: the gaps are exactly it."""
    sc = _event_scenario(tmp_path, c0=100.0, c1=0.0, max_silence_s=1.5)
    ts = run_mission(MissionSetup.build(load_scenario(sc))).series
    for n in range(len(ts.ids)):
        k_sent = np.flatnonzero(ts.sent[:, n])
        gaps = np.diff(np.concatenate([[-1], k_sent]))     # the opening packet is at t_0
        assert gaps.max() == 15 and gaps.min() == 15, gaps


def test_ring_of_five_with_bursts_propagation_and_air_time_converges(tmp_path):
    """5 vehicles on a ring, Gilbert-Elliott loss, air time at 256 bit/s and propagation."""
    sc = load_scenario(SCENARIOS / "ring5_gilbert.yaml")
    assert sc.link.delay.bit_rate_bps == 256 and sc.link.delay.propagation
    setup = MissionSetup.build(sc)
    outcome = run_mission(setup)
    m = write_outputs(setup, outcome.series, tmp_path / "ring5")
    assert outcome.diverged is None
    assert m["coordination_error"] < 0.05
    assert max(v["path_distance"] for v in m["vehicles"].values()) < 0.5
    assert m["alpha_measured"] > 0.05                   # the bursts did cut the ring


def test_processes_in_lockstep_equal_simulate_with_delay_and_event_mode(tmp_path, launch):
    """3 s of delay, the symmetric estimator and event-triggered transmission: the 9
    processes give the in-process numbers to 1e-9 (agents announce silent ticks to netem)."""
    sc = write_scenario(tmp_path, "paper", "delay-event", duration_s=60,
                        coordination={"v_L": 0.5, "a1": 1.0, "a2": 1.6,
                                      "transmit": {"mode": "event", "max_silence_s": 1.0}},
                        link={"model": "periodic", "period_s": 10, "down_fraction": 0.75,
                              "phase_s": 2.5, "delay": {"fixed_s": 3.0}})
    run_ = launch(sc, "delay-event", "--no-views")
    assert run_.wait(180) == 0, run_.log()[-3000:]
    setup = MissionSetup.build(load_scenario(sc))
    sim = write_outputs(setup, run_mission(setup).series, tmp_path / "sim")
    _assert_close(sim, run_.metrics())
    assert sim["packets_saved_fraction"] > 0.5


def test_divergence_as_processes_stops_every_process(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper_noloss", "rr1-dist", duration_s=120,
                        coordination={"v_L": 0.5, "a1": 1.0, "a2": 1.6, "estimator": "reported_rate"},
                        link={"model": "always", "delay": {"fixed_s": 1.0}})
    run_ = launch(sc, "rr1-dist")
    assert run_.wait(180) == 3, run_.log()[-3000:]
    log = run_.log()
    assert "Traceback" not in log
    assert "cpf launch: diverged: vehicle " in log and "every process stopped" in log
    assert not any(pid_alive(pid) for pid in run_.child_pids().values())
    m = run_.metrics()
    assert m["diverged"] and 5.0 < m["diverged"]["t_s"] < 60.0
    assert (run_.out / "errors.png").exists()


def test_six_second_delay_as_processes_equals_simulate_and_converges(tmp_path, launch):
    """The paper mission with links always up and 6 s of delay, as 9 processes, equals the
    in-process run (whose full 400 s reach < 1e-3: test above)."""
    sc = write_scenario(tmp_path, "paper_noloss", "delay6", duration_s=150,
                        link={"model": "always", "delay": {"fixed_s": 6.0}})
    run_ = launch(sc, "delay6", "--no-views")
    assert run_.wait(300) == 0, run_.log()[-3000:]
    setup = MissionSetup.build(load_scenario(sc))
    sim = write_outputs(setup, run_mission(setup).series, tmp_path / "sim")
    _assert_close(sim, run_.metrics())
    assert sim["diverged"] is None
