"""Issue 23, item 5: a plant stopped for 5 s (SIGSTOP) in a realtime run leaves a gap in its
states; the run must say the plant stalled (verdict DEGRADED with the reason), not "run ok"."""

from __future__ import annotations

import os
import signal
import time

from .conftest import write_scenario


def test_a_plant_stopped_for_five_seconds_is_reported_as_a_stall(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", "sigstop", duration_s=40,
                        clock={"mode": "realtime", "time_scale": 2})
    run_ = launch(sc, "sigstop", "--no-views")
    run_.wait_for_line(r"all \d+ services up", 90)
    pid = run_.child_pids()["plant-2"]
    time.sleep(3.0)
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(5.0)                       # 5 s of wall time: 10 s of mission time at x2
    finally:
        os.kill(pid, signal.SIGCONT)
    code = run_.wait(120)
    log = run_.log()
    assert code != 0 and "run ok" not in log, log[-3000:]
    run = run_.run_section()
    stalls = [r for r in run["degraded"] if r.startswith("plant 2 stalled: nothing for ")]
    assert len(stalls) == 1, run["degraded"]
    gap_s = float(stalls[0].split("nothing for ")[1].split(" s")[0])
    assert 8.0 <= gap_s <= 14.0, stalls                # 10 s of mission time, give or take
    assert not any(r.startswith(("plant 1 stalled", "plant 3 stalled")) for r in run["degraded"])
