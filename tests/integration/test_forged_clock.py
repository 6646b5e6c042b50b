"""Issue 23, items 1 and 2: an outside Zenoh client (no cpf wire code) forges netem's lockstep
clock. With inflated packet counts the agents wait for packets that never come: the mission
must end by itself within the scenario's ``clock.stall_s`` (exit 1, who waited for what in one
line and in metrics.json, the series up to there written). With ``delivered = 0`` for every
tick the agents would run ahead of netem uncoordinated: two clock messages for one tick are a
conflict, reported (event, run DEGRADED with the reason), never "run ok"."""

from __future__ import annotations

import json
import struct
import zlib

from cpf import keys

from .conftest import OutsideClient, write_scenario

STALL_S = 4.0
DURATION_S = 30.0
NEIGHBOURS = {"1": 1, "2": 2, "3": 1}          # the paper's graph 1-2, 2-3
FROM_K = 20          # forged from tick 20 on (the first tick's bound allows for the start-up)


class ClockForger(OutsideClient):
    """Publishes a forged clock message for every tick from FROM_K on, again and again."""

    def __init__(self, endpoint: str, fleet: str, delivered) -> None:
        super().__init__(endpoint)
        self.fleet, self.delivered = fleet, delivered

    def send(self, session) -> None:
        for k in range(FROM_K, int(DURATION_S * 10) + 1):
            session.put(f"cpf/{self.fleet}/clock", json.dumps(
                {"k": k, "t_s": k * 0.1, "delivered": self.delivered(k)}))
            self.sent += 1
        self.stop.wait(0.05)


def _forged_run(tmp_path, launch, name: str, delivered):
    sc = write_scenario(tmp_path, "paper", name, duration_s=DURATION_S,
                        clock={"mode": "lockstep", "stall_s": STALL_S})
    run_ = launch(sc, name, "--no-views")
    run_.wait_for_line(r"started netem", 60)
    with ClockForger(run_.endpoint, keys.fleet_name(name), delivered) as forger:
        code = run_.wait(120)            # ends by itself: nobody stops it
    assert forger.error is None, forger.error
    assert forger.sent > 0
    return run_, code


def test_inflated_clock_counts_end_the_mission_within_the_stall_bound(tmp_path, launch):
    """Counts as high as the neighbours could have sent (accepted by range): every agent waits
    for packets that never come, stalls after stall_s and exits 1; the launch exits 1 with the
    agents' stall in metrics.json (run not complete, degraded with who waited for what)."""
    run_, code = _forged_run(tmp_path, launch, "inflated",
                             lambda k: {v: (k + 1) * n for v, n in NEIGHBOURS.items()})
    log = run_.log()
    assert code == 1, log[-3000:]
    assert "stalled at tick" in log and f"for {STALL_S:g} s" in log, log[-3000:]
    run = run_.run_section()
    assert not run["complete"] and run["ticks_covered"] < run["ticks_planned"]
    stalls = [e for e in run["events"] if e["event"] == "failed"]
    assert stalls and all("stalled at tick" in e["what"] and "netem's clock" in e["what"]
                          for e in stalls), run["events"]
    assert any("stalled at tick" in reason for reason in run["degraded"]), run["degraded"]
    assert (run_.out / "timeseries.npz").exists()


def test_clock_with_nothing_delivered_is_a_conflict_not_run_ok(tmp_path, launch):
    """delivered = 0 for every tick: netem's own clock messages differ from the forged ones;
    the agents report the conflict, the run is DEGRADED (or fails) with the reason, exit != 0."""
    run_, code = _forged_run(tmp_path, launch, "zeros", lambda k: {v: 0 for v in NEIGHBOURS})
    log = run_.log()
    assert code != 0, log[-3000:]
    assert "run ok" not in log
    assert "two clock messages for tick" in log, log[-3000:]
    run = run_.run_section()
    conflicts = [e for e in run["events"] if e["event"] == "conflict"]
    assert conflicts and all("two clock messages for tick" in e["what"] for e in conflicts)
    assert any("conflict" in reason for reason in run["degraded"]), run["degraded"]


class CommandForger(OutsideClient):
    """Follows netem's clock and puts, for vehicle 1, well-formed commands of the next two
    ticks (inside the plant's window) with full reverse thrust, before its agent does."""

    def __init__(self, endpoint: str, fleet: str) -> None:
        super().__init__(endpoint)
        self.fleet, self.k = fleet, -1

    def _on_clock(self, sample) -> None:
        try:
            k = json.loads(sample.payload.to_bytes()).get("k")
        except ValueError:
            return
        if isinstance(k, int):
            self.k = max(self.k, k)

    def send(self, session) -> None:
        if not hasattr(self, "_sub"):
            self._sub = session.declare_subscriber(f"cpf/{self.fleet}/clock", self._on_clock)
        k = self.k
        for j in (k + 1, k + 2):
            body = struct.pack("<BHId3d", 1, 1, j, j * 0.1, -500.0, 0.0, 0.0)
            session.put(f"cpf/{self.fleet}/v/1/cmd", body + struct.pack("<I", zlib.crc32(body)))
            self.sent += 1
        self.stop.wait(0.002)


def test_forged_commands_inside_the_window_end_the_run_by_itself_with_the_reason(tmp_path, launch):
    """Issue 23's done-when: commands forged inside the plant's window either leave the run as
    without them or end it by itself (within the stall bound) non-zero, the reason in one line
    and in metrics.json: never a freeze, never "run ok" for a fleet that did not coordinate."""
    sc = write_scenario(tmp_path, "paper", "cmdforge", duration_s=DURATION_S,
                        clock={"mode": "lockstep", "stall_s": STALL_S})
    run_ = launch(sc, "cmdforge", "--no-views")
    run_.wait_for_line(r"started netem", 60)
    with CommandForger(run_.endpoint, keys.fleet_name("cmdforge")) as forger:
        code = run_.wait(150)
    assert forger.error is None, forger.error
    assert forger.sent > 0
    log = run_.log()
    run = run_.run_section()
    if code == 0:
        assert "run ok" in log and run["degraded"] == []
        assert run_.metrics()["coordination_error"] < 1.0
    else:
        assert run["degraded"], log[-3000:]
        assert "run ok" not in log


class EpochForger(OutsideClient):
    """Puts a realtime mission epoch 5 s ahead of the wall clock, again and again (within the
    10 s an epoch may be off the receiver's clock, so only a second source can tell)."""

    def __init__(self, endpoint: str, fleet: str) -> None:
        super().__init__(endpoint)
        self.fleet = fleet

    def send(self, session) -> None:
        import time

        session.put(f"cpf/{self.fleet}/clock",
                    json.dumps({"k": 0, "t_s": 0.0, "epoch_unix_s": time.time() + 5.0}))
        self.sent += 1
        self.stop.wait(0.05)


def test_a_forged_epoch_near_the_wall_clock_is_a_conflict_not_run_ok(tmp_path, launch):
    """Realtime: an epoch 5 s ahead from anyone but netem gave coordination_error 13.98 and
    "run ok"; the agents now report two epochs as a conflict and the run is not "run ok"."""
    sc = write_scenario(tmp_path, "paper", "epochforge", duration_s=40,
                        clock={"mode": "realtime", "time_scale": 4})
    run_ = launch(sc, "epochforge", "--no-views")
    run_.wait_for_line(r"started netem", 60)         # the router is up; the agents are not yet
    with EpochForger(run_.endpoint, keys.fleet_name("epochforge")) as forger:
        code = run_.wait(150)
    assert forger.error is None, forger.error
    log = run_.log()
    assert code != 0 and "run ok" not in log, log[-3000:]
    run = run_.run_section()
    conflicts = [e for e in run["events"] if e["event"] == "conflict"]
    assert conflicts and all(e["what"].startswith("two mission epochs") for e in conflicts)
