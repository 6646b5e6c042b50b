"""The paper's three helices flown by autopilot-stabilised vehicles as processes (issue 26,
done-when's first line): ``cpf launch --plant autopilot`` runs each vehicle as our MAVLink
vehicle in velocity mode (a kinematic vehicle file) and each agent flies it with the kinematic
law's velocity + yaw-rate targets, realtime (the autopilot backend takes no lockstep).

Thresholds from the theory: law (10) over the paper's outage brings |gamma_12| to ~1e-2 by
50 s (controller note), and the kinematic law leaves each centre 0.159 m off the helix
(README: sqrt(a^2 + (b cos theta)^2) with eps1 = 1 m) plus what the tracker's lag adds."""

from __future__ import annotations

from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

from .conftest import SCENARIOS, write_scenario


def test_three_helices_with_velocity_targets_in_realtime(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper_kinematic", "autopilot-rt", duration_s=100,
                        clock={"mode": "realtime", "time_scale": 5})
    run_ = launch(sc, "autopilot-rt", "--plant", "autopilot", "--no-views")
    assert run_.wait(180) == 0, run_.log()[-3000:]
    log = run_.log()
    assert "disarmed itself" not in log and "refused to arm" not in log
    m = run_.metrics()
    assert m["coordination_error"] < 1e-2
    assert max(v["path_distance"] for v in m["vehicles"].values()) < 1.0
    # and where the in-process run (the tracker stepped with the law, no link) puts them
    setup = MissionSetup.build(load_scenario(sc))
    sim = write_outputs(setup, run_mission(setup).series, tmp_path / "sim")
    for vid, v in m["vehicles"].items():
        assert abs(v["path_distance"] - sim["vehicles"][vid]["path_distance"]) < 0.01


def test_lockstep_is_refused_in_one_line(tmp_path, launch):
    run_ = launch(SCENARIOS / "paper_kinematic.yaml", "autopilot-ls", "--plant", "autopilot",
                  "--clock", "lockstep")
    assert run_.wait(60) == 2
    assert "--plant autopilot: realtime only" in run_.log()
    assert len(run_.log().strip().splitlines()) == 1
