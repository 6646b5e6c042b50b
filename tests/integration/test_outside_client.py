"""Issue 8: a plain Zenoh client of its own (no cpf wire code: the messages are packed here with
struct and zlib) sends poisoned sequence numbers, forged epochs and bad queries to a running
mission; the mission ends normally with the metrics of a clean run."""

from __future__ import annotations

import json
import struct
import threading
import time
import zlib

import zenoh

from cpf import keys
from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

from .conftest import OutsideClient, write_scenario

POISON = 2**32 - 1


def _sealed(fmt: str, *fields) -> bytes:
    body = struct.pack(fmt, *fields)
    return body + struct.pack("<I", zlib.crc32(body))


def _poisoned(fleet: str) -> list[tuple[str, bytes]]:
    """Well-formed messages (right layout, CRC, vehicle) with k or seq = 2**32 - 1."""
    command = _sealed("<BHId3d", 1, 1, POISON, 0.0, 500.0, 0.0, 0.0)
    state = _sealed("<BHId13d3d", 1, 2, POISON, 0.0, *([1000.0, 0, 0, 1.0] + [0.0] * 9), 0.0, 0.0, 0.0)
    packet = _sealed("<BHIddf", 1, 3, POISON, 0.0, 1e3, 0.5)
    inbox = _sealed("<BHIddf", 1, 1, POISON, 0.0, -1e3, 0.5)
    return [(f"cpf/{fleet}/v/1/cmd", command), (f"cpf/{fleet}/v/2/state", state),
            (f"cpf/{fleet}/acoustic/tx/3", packet), (f"cpf/{fleet}/acoustic/rx/2/1", inbox)]


BAD_QUERIES = [b"null", b"1", b'"x"', b"[1]", b'{"op": "down", "edge": [1]}', b"1e400",
               b"[" * 5000, b'{"op": "down", "edge": [1, 1e400]}', b"\xff", b'{"op": 7}']


class Outsider(OutsideClient):
    """A thread that keeps sending poison to the fleet until stopped; counts what it sent."""

    def __init__(self, endpoint: str, fleet: str, epochs: bool, queries: bool,
                 clock_ticks: int = 0) -> None:
        super().__init__(endpoint)
        self.fleet, self.epochs, self.queries = fleet, epochs, queries
        self.clock_ticks = clock_ticks       # > 0: forged lockstep clock messages for ticks < it
        self.replies: list[dict] = []
        self.n = 0

    def send(self, session) -> None:
        n = self.n
        for key, payload in _poisoned(self.fleet):
            session.put(key, payload)
            self.sent += 1
        if self.epochs:
            for epoch in (time.time() + 1e6, time.time() - 1e6, "x", None):
                session.put(f"cpf/{self.fleet}/clock",
                            json.dumps({"k": 0, "t_s": 0.0, "epoch_unix_s": epoch}))
                self.sent += 1
        if self.clock_ticks:
            for k in range(n % 7, self.clock_ticks, 7):     # impossible counts
                session.put(f"cpf/{self.fleet}/clock", json.dumps(
                    {"k": k, "t_s": k * 0.1, "delivered": {"1": 10**9, "2": "x", "3": -5}}))
                self.sent += 1
        if self.queries and n % 5 == 0:
            q = BAD_QUERIES[(n // 5) % len(BAD_QUERIES)]
            for reply in session.get(f"cpf/{self.fleet}/ctl/links", payload=q, timeout=2.0):
                if reply.ok is not None:
                    self.replies.append(json.loads(reply.ok.payload.to_bytes()))
        self.n += 1
        self.stop.wait(0.02)


def _simulate(scenario_path, tmp_path) -> dict:
    setup = MissionSetup.build(load_scenario(scenario_path))
    return write_outputs(setup, run_mission(setup).series, tmp_path / "sim")


def test_lockstep_mission_is_not_poisoned_by_one_message(tmp_path, launch):
    """Defect 1: a command, a state and packets with k = 2**32 - 1 (today: the plant holds the
    forged command and refuses every real one; the mission freezes), and clock messages with
    impossible packet counts. In lockstep the run must still equal cpf simulate exactly."""
    sc = write_scenario(tmp_path, "paper", "poison", duration_s=60)
    fleet = keys.fleet_name("poison")
    run_ = launch(sc, "poison", "--no-views")
    run_.wait_for_line(r"started netem", 60)
    with Outsider(run_.endpoint, fleet, epochs=False, queries=False, clock_ticks=600) as outsider:
        code = run_.wait(180)
    assert outsider.error is None, outsider.error
    assert outsider.sent > 0
    assert code == 0, run_.log()[-3000:]
    sim = _simulate(sc, tmp_path)
    got = run_.metrics()
    for vid, m in sim["vehicles"].items():
        assert abs(got["vehicles"][vid]["e_norm"] - m["e_norm"]) <= 1e-9 * max(1.0, m["e_norm"])
    assert abs(got["coordination_error"] - sim["coordination_error"]) <= 1e-9
    from ground_station.recording import read_recording
    rec = read_recording(run_.out / "run.mcap")
    last = rec.messages[keys.telemetry(fleet, 2)][-1]
    assert last["rejected"].get("state_future_seq", 0) > 0     # counted, not taken
    assert run_.run_section()["vehicles"]["2"]["rejected"]["state_future_seq"] > 0
    assert run_.run_section()["degraded"] == []


def test_realtime_mission_survives_an_outside_client(tmp_path, launch):
    """Poisoned sequence numbers, forged epochs (10**6 s ahead and behind) and bad queries all
    through a realtime mission: it ends by itself, exit 0, with a clean run's metrics within
    the tolerance of a realtime run; netem answered every query ok: false."""
    sc = write_scenario(tmp_path, "paper", "outside", duration_s=150, rates={"state_hz": 20})   # tail past the transient: a realtime run's timing then moves it little
    fleet = keys.fleet_name("outside")
    run_ = launch(sc, "outside", "--clock", "realtime", "--time-scale", "10")
    run_.wait_for_line(r"started netem", 60)
    with Outsider(run_.endpoint, fleet, epochs=True, queries=True) as outsider:
        code = run_.wait(180)
    assert outsider.error is None, outsider.error
    assert code == 0, run_.log()[-3000:]
    assert outsider.replies and all(r["ok"] is False and r["error"] for r in outsider.replies)
    sim = _simulate(sc, tmp_path)
    got = run_.metrics()
    assert got["coordination_error"] < 1e-2 + sim["coordination_error"], got["coordination_error"]
    for vid, m in sim["vehicles"].items():
        g = got["vehicles"][vid]
        assert abs(g["e_norm"] - m["e_norm"]) < 0.05 * m["e_norm"] + 0.05, (vid, g, m)
        assert abs(g["path_distance"] - m["path_distance"]) < 0.1, (vid, g, m)


def test_a_realtime_run_that_cannot_keep_up_says_so(tmp_path, launch):
    """Defect 9: realtime at 1000 Hz (here x10: 10 kHz of wall clock) overruns nearly every
    tick; the run must not exit 0 silently: metrics' run section, the last line and the exit
    code (4) say it degraded."""
    sc = write_scenario(tmp_path, "paper", "fast", duration_s=2,
                        rates={"control_hz": 1000, "plant_hz": 1000, "state_hz": 1000})
    run_ = launch(sc, "fast", "--clock", "realtime", "--time-scale", "10", "--no-views")
    code = run_.wait(180)
    log = run_.log()
    assert code == 4, log[-3000:]
    assert "run DEGRADED" in log.strip().splitlines()[-1]
    run = run_.run_section()
    assert any("overran" in reason for reason in run["degraded"])
    assert max(v["overrun_fraction"] for v in run["vehicles"].values()) > 0.25


def test_a_queryable_whose_handler_raises_still_answers(router):
    """Defect 2, the guard in cpf.zbus: a handler that raises (or a payload too large to read)
    is answered ok: false with the reason, and the owner's loop goes on."""
    from cpf.zbus import MAX_QUERY_BYTES, ZenohBus, client_config

    with zenoh.open(client_config([router])) as served, zenoh.open(client_config([router])) as client:
        bus = ZenohBus(served)
        calls = []

        def answer(_key, payload):
            calls.append(payload)
            return json.dumps({"ok": True, "n": 1 / (len(payload) - 4)}).encode()   # raises on 4 bytes

        bus.queryable("cpf/qt/ctl/x", answer)
        stop = threading.Event()
        loop = threading.Thread(target=lambda: bus.wait_until(stop.is_set, 60.0), daemon=True)
        loop.start()
        try:
            def ask(payload):
                replies = [json.loads(r.ok.payload.to_bytes()) for r in
                           client.get("cpf/qt/ctl/x", payload=payload, timeout=5.0) if r.ok is not None]
                assert len(replies) == 1, replies
                return replies[0]

            bad = ask(b"null")
            assert bad["ok"] is False and "ZeroDivisionError" in bad["error"]
            big = ask(b"x" * (MAX_QUERY_BYTES + 1))
            assert big["ok"] is False and "at most" in big["error"]
            assert ask(b"12345") == {"ok": True, "n": 1.0}          # and it still serves
        finally:
            stop.set()
            loop.join(10)
        assert bus.handler_errors["cpf/qt/ctl/x: ZeroDivisionError"] == 1
        assert len(calls) == 2                                      # the big one was never read
        bus.close()
