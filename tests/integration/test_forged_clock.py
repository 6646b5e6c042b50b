"""Issue 23, items 1 and 2: an outside Zenoh client (no cpf wire code) forges netem's lockstep
clock. With inflated packet counts the agents wait for packets that never come: the mission
must end by itself within the scenario's ``clock.stall_s`` (exit 1, who waited for what in one
line and in metrics.json, the series up to there written). With ``delivered = 0`` for every
tick the agents would run ahead of netem uncoordinated: two clock messages for one tick are a
conflict, reported (event, run DEGRADED with the reason), never "run ok"."""

from __future__ import annotations

import json
import threading

import zenoh

from cpf import keys

from .conftest import write_scenario

STALL_S = 4.0
DURATION_S = 30.0
NEIGHBOURS = {"1": 1, "2": 2, "3": 1}          # the paper's graph 1-2, 2-3
FROM_K = 20          # forged from tick 20 on (the first tick's bound allows for the start-up)


class ClockForger:
    """Publishes a forged clock message for every tick from FROM_K on, again and again."""

    def __init__(self, endpoint: str, fleet: str, delivered) -> None:
        self.endpoint, self.fleet, self.delivered = endpoint, fleet, delivered
        self.stop = threading.Event()
        self.sent = 0
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "ClockForger":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(30)

    def _run(self) -> None:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        try:
            with zenoh.open(cfg) as session:
                K = int(DURATION_S * 10)
                while not self.stop.is_set():
                    for k in range(FROM_K, K + 1):
                        session.put(f"cpf/{self.fleet}/clock", json.dumps(
                            {"k": k, "t_s": k * 0.1, "delivered": self.delivered(k)}))
                        self.sent += 1
                    self.stop.wait(0.05)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc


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
