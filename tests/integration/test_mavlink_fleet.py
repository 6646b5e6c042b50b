"""The whole fleet over MAVLink: ``cpf launch --plant mavlink`` runs each plant as a MAVLink 2
vehicle on its own UDP port and each agent flies its vehicle (the HIL path), in lockstep and
in realtime; the recording holds the MAVLink state with schemas and each vehicle's .tlog."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

from .conftest import ROOT, SCENARIOS, write_scenario


def _simulate(sc, tmp_path) -> dict:
    setup = MissionSetup.build(load_scenario(sc))
    return write_outputs(setup, run_mission(setup).series, tmp_path / "sim")


def test_paper_mission_over_mavlink_in_lockstep_agrees_with_the_zenoh_plant(tmp_path, launch):
    """ODOMETRY carries float32 positions and quaternions (~1e-6 relative at tens of metres:
    micrometres), so the MAVLink run agrees with the float64 in-process one far inside the
    issue's tolerances: coordination error < 1e-3, path distance within 1 cm."""
    from mcap.reader import make_reader

    run_ = launch(SCENARIOS / "paper.yaml", "mav", "--plant", "mavlink")
    assert run_.wait(600) == 0, run_.log()[-3000:]
    m = run_.metrics()
    sim = _simulate(SCENARIOS / "paper.yaml", tmp_path)
    assert m["coordination_error"] < 1e-3
    for vid, v in m["vehicles"].items():
        assert abs(v["path_distance"] - sim["vehicles"][vid]["path_distance"]) < 0.01
        assert abs(v["e_norm"] - sim["vehicles"][vid]["e_norm"]) < 0.01
    with open(run_.out / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    for vid in (1, 2, 3):
        assert names[f"cpf/paper/v/{vid}/mavlink/ODOMETRY"] == "mavlink.common.ODOMETRY"
        assert names[f"cpf/paper/v/{vid}/state"] == "cpf.PlantState"       # relayed by the agent
        tlog = run_.out / f"vehicle-{vid}.tlog"
        dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                               "ODOMETRY", str(tlog)], capture_output=True, text=True, cwd=ROOT,
                              timeout=120)
        assert dump.returncode == 0 and dump.stdout.count("ODOMETRY {") >= 4000, dump.stderr[-500:]


def test_fleet_over_mavlink_in_realtime_converges(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", "mav-rt", duration_s=100,
                        clock={"mode": "realtime", "time_scale": 5})
    run_ = launch(sc, "mav-rt", "--plant", "mavlink")
    assert run_.wait(180) == 0, run_.log()[-3000:]
    m = run_.metrics()
    assert m["coordination_error"] < 1e-2
    assert max(v["path_distance"] for v in m["vehicles"].values()) < 0.5
