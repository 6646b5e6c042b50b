"""Issue 25 item 11: an alarm of the scenario raised and cleared in a live fleet shows in
``cpf gs status`` (live, with the recorder's rules), in the recording (``keys.alarms``) and in
``cpf gs report``, at the same mission time.

The paper mission starts with vehicle 1 at |e| = 8.9 m, which falls below 5 m at t ~ 9 s: with
``alarms: {e_norm_max_m: 5}`` its alarm is raised at the start and cleared then.
"""

from __future__ import annotations

import io
import json
import threading

from mcap.reader import make_reader
from rich.console import Console

from cpf import keys
from ground_station.recording import read_recording
from ground_station.report import make_report
from ground_station.status import status

from .conftest import write_scenario

FLEET = "alarmed"


def test_a_raised_and_cleared_alarm_is_live_recorded_and_reported(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", FLEET, duration_s=30,
                        clock={"mode": "realtime", "time_scale": 2},
                        alarms={"e_norm_max_m": 5.0, "process_lost": True})
    run_ = launch(sc, "run", "--no-views")
    run_.wait_for_line(r"started recorder", 60)
    console, codes = Console(file=io.StringIO(), width=120, color_system=None), []
    watcher = threading.Thread(target=lambda: codes.append(status(
        FLEET, connect=[run_.endpoint], once=False, as_json=True, refresh_s=0.2,
        console=console, listen_s=20.0)))
    watcher.start()
    assert run_.wait(180) == 0, run_.log()[-3000:]
    watcher.join(30)
    assert not watcher.is_alive() and codes == [0]

    # live: the recorder's rules, the alarm raised in some snapshot and cleared later
    snaps = [json.loads(line) for line in console.file.getvalue().splitlines() if line.strip()]
    assert snaps[-1]["alarms"]["rules"] == "|e| > 5 m, process lost"
    assert any(a["subject"] == "vehicle 1" and a["alarm"] == "e_norm"
               for s in snaps for a in s["alarms"]["active"]), snaps[-1]["alarms"]
    live = [e for e in snaps[-1]["alarms"]["events"] if e["subject"] == "vehicle 1"]
    assert [e["state"] for e in live] == ["raised", "cleared"], live
    assert not snaps[-1]["alarms"]["active"]            # nothing lost at the normal end

    # the recording: the recorder's alarm events, on their channel, readable by mcap's reader
    with open(run_.out / "run.mcap", "rb") as f:
        topics = {channel.topic for _, channel, _ in make_reader(f).iter_messages()}
    assert keys.alarms(FLEET) in topics
    rec = read_recording(run_.out / "run.mcap")
    recorded = [m for m in rec.messages[keys.alarms(FLEET)] if m["subject"] == "vehicle 1"]
    assert [m["state"] for m in recorded] == ["raised", "cleared"]
    assert recorded[0]["t_s"] == 0.0 and 5.0 < recorded[1]["t_s"] < 15.0
    assert recorded[1]["t_s"] == live[1]["t_s"]          # the same telemetry cleared it

    # the report: the alarm with the times raised and cleared
    res = make_report(run_.out / "run.mcap", tmp_path / "report")
    rows = res.metrics["report"]["alarms"]["raised"]
    assert [(r["subject"], r["raised_t_s"], r["cleared_t_s"]) for r in rows] == [
        ("vehicle 1", 0.0, recorded[1]["t_s"])]
    md = res.files["report.md"].read_text()
    assert "## Alarms" in md and "Watched: |e| > 5 m, process lost." in md
    assert f"| 0 | {recorded[1]['t_s']:.4g} | e_norm | vehicle 1 |" in md
    assert any(e["what"].startswith("alarm cleared: |e| of vehicle 1")
               for e in res.metrics["report"]["events"])
