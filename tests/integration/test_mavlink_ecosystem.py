"""The MAVLink vehicle with the ecosystem's clients over UDP on 127.0.0.1 (issue 24): mavloss.py
on a clean run's .tlog files, MAVSDK with its default ground station identity, the failsafe
with a second ground station attached, a flood of garbage, strangers on the link, a signed
peer with a clock far ahead, a ground station that comes before the mission starts, and the
CLI's refusals.

Every vehicle runs in a thread (``serve_vehicle``) or a child process that the test stops on
every path. Rates are measured over windows of wall time on the receiving side (the flood
test's rates are the behaviour asked for).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from cpf import mavlink as cm
from cpf.vehicle import load_vehicle_file
from sim_backend.mavlink_process import serve_vehicle
from vehicle_agent.backend_mavlink import MavlinkBackend

from .test_mavlink_hil import WAIT_S, udp_port, wait_for

mav = cm.mavlink
ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "deploy" / "scenarios" / "paper.yaml")
PARAMS = load_vehicle_file(ROOT / "deploy" / "vehicles" / "sirene.yaml")
DT = 0.1
FLOOD = """
import os, random, socket, sys, time
port, rate = int(sys.argv[1]), float(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rnd = random.Random(24)
pool = [os.urandom(rnd.randint(1, 279)) for _ in range(4096)]
t0, n = time.monotonic(), 0
while True:
    due = int((time.monotonic() - t0) * rate)
    while n < due:
        s.sendto(pool[n % 4096], ("127.0.0.1", port))
        n += 1
    time.sleep(0.001)
"""


class Gcs:
    """A pymavlink ground station on its own UDP socket: sends a heartbeat a second from
    (sysid, compid), counts what it receives by type, in a thread the context owns."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 230, key: bytes | None = None,
                 heartbeat_hz: float = 1.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.addr = ("127.0.0.1", port)
        self.mav = cm.new_mav(sysid, compid, key)
        self.rx = cm.Receiver(key)
        self.heartbeat_hz = heartbeat_hz
        self.received: list[tuple[float, object]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Gcs:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    def send(self, msg) -> None:
        with self._lock:                    # packed and sent in order: signing timestamps rise
            self.sock.sendto(cm.pack(msg, self.mav), self.addr)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeat_hz > 0 and now >= next_hb:
                next_hb = now + 1.0 / self.heartbeat_hz
                self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                        0, 0, 4, 3))
            try:
                data = self.sock.recv(65535)
            except (socket.timeout, OSError):
                continue
            t = time.monotonic()
            with self._lock:
                self.received += [(t, m) for m in self.rx.feed(data)]

    def counts(self, t0: float, t1: float) -> Counter:
        with self._lock:
            return Counter(m.get_type() for t, m in self.received if t0 <= t < t1)

    def first(self, pred, timeout_s: float = WAIT_S):
        found = []

        def look():
            with self._lock:
                found[:] = [m for _, m in self.received if pred(m)]
            return bool(found)

        return found[0] if wait_for(look, timeout_s) else None


@pytest.fixture
def stop():
    ev = threading.Event()
    yield ev
    ev.set()


def _mavloss(tlog: Path) -> tuple[int, int]:
    out = subprocess.run([sys.executable, str(Path(sys.executable).parent / "mavloss.py"), str(tlog)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    found = re.search(r"(\d+) packets, (\d+) lost", out.stdout)
    assert found, out.stdout
    return int(found.group(1)), int(found.group(2))


def test_a_clean_lockstep_run_logs_no_loss_and_sequences_advance_by_one(stop, tmp_path):
    """Both sides' .tlog of a clean run: mavloss.py (what MAVProxy's ``link`` counts too)
    reports 0 lost; per (system, component) each frame's sequence is the last one + 1."""
    from pymavlink import mavutil

    port = udp_port()
    vehicle_log, agent_log = tmp_path / "vehicle.tlog", tmp_path / "agent.tlog"
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=True, tlog_path=str(vehicle_log)), \
            MavlinkBackend(f"udpout:127.0.0.1:{port}", 1, PARAMS.u_max, DT, lockstep=True,
                           tlog=cm.TlogWriter(agent_log)) as be:
        be.connect(WAIT_S, stop)
        for k in range(300):                        # more than 256 frames each way: seq wraps
            st = be.wait_state(k, WAIT_S, stop)
            assert st is not None
            be.send_command(k, st.t_s, np.array([1000.0, 100.0, -100.0]))
        assert be.wait_state(300, WAIT_S, stop) is not None
    for log in (vehicle_log, agent_log):
        packets, lost = _mavloss(log)
        assert packets > 600 and lost == 0, (log.name, packets, lost)
    seqs: dict[tuple[int, int], list[int]] = {}
    conn = mavutil.mavlink_connection(str(vehicle_log), dialect="common")
    while (m := conn.recv_match()) is not None:
        seqs.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(m.get_seq())
    assert set(seqs) == {(1, 1), (255, 191)}
    for stream, s in seqs.items():
        assert all((b - a) % 256 == 1 for a, b in zip(s, s[1:])), stream


def test_mavsdk_with_its_default_identity_reads_and_sets_every_parameter_and_arms():
    """MAVSDK as a ground station out of the box (system 245, component 190): every int and
    float parameter read and set, arm, hold (a PX4 mode), disarm; the telemetry it shows is
    the vehicle's (attitude, battery, home). A system outside the ground stations' ids is
    answered DENIED."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    port = udp_port()
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=False, run_to_end=False) as server:
        core = server.core
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        assert (cfg.system_id, cfg.component_id) == (245, 190)
        sdk = mavsdk.Mavsdk(cfg)
        try:
            assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(WAIT_S)
            assert system is not None
            tel, act, par = Telemetry(system), Action(system), Param(system)
            every = par.get_all_params()
            ints = {p.name: p.value for p in every.int_params}
            floats = {p.name: p.value for p in every.float_params}
            assert ints == {"FS_GCS_ENABLE": 2, "SYSID_MYGCS": 255, "GCS_SYSID_LO": 245, "GCS_SYSID_HI": 255}
            assert floats == pytest.approx({"COM_OF_LOSS_T": 1.0, "FS_GCS_TIMEOUT": 5.0})
            assert par.get_param_int("FS_GCS_ENABLE") == 2
            par.set_param_int("FS_GCS_ENABLE", 1)
            par.set_param_int("GCS_SYSID_LO", 240)
            par.set_param_float("COM_OF_LOSS_T", 0.5)
            par.set_param_float("FS_GCS_TIMEOUT", 3.0)
            assert par.get_param_int("FS_GCS_ENABLE") == 1 and par.get_param_float("COM_OF_LOSS_T") == 0.5
            assert (core.values["FS_GCS_ENABLE"], core.values["GCS_SYSID_LO"], core.values["COM_OF_LOSS_T"],
                    core.values["FS_GCS_TIMEOUT"]) == (1, 240, 0.5, 3.0)
            assert wait_for(lambda: np.isfinite(tel.attitude_euler().yaw_deg) and tel.home().latitude_deg != 0
                            and np.isfinite(tel.battery().voltage_v))
            assert tel.battery().voltage_v == pytest.approx(48.0)
            assert tel.flight_mode() == FlightMode.OFFBOARD
            act.arm()
            assert core.armed and core.owner == (245, 190)
            act.hold()
            assert wait_for(lambda: tel.flight_mode() == FlightMode.HOLD)
            act.disarm()
            assert not core.armed
        finally:
            sdk.destroy()
            cfg.destroy()
        with Gcs(port, sysid=77, compid=1) as stranger:
            stranger.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                           1, 0, 0, 0, 0, 0, 0))
            ack = stranger.first(lambda m: m.get_type() == "COMMAND_ACK")
            assert ack is not None and ack.result == mav.MAV_RESULT_DENIED and not core.armed


def test_the_failsafe_disarms_on_time_with_another_ground_station_attached(stop):
    """The agent (255/191) arms and dies while MAVProxy's identity (255/230) keeps sending
    heartbeats: the vehicle disarms within FS_GCS_TIMEOUT + 1 s of vehicle time."""
    port = udp_port()
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=False, run_to_end=False) as server, \
            Gcs(port, 255, 230, heartbeat_hz=2.0) as gcs:
        core = server.core
        be = MavlinkBackend(f"udpout:127.0.0.1:{port}", 1, PARAMS.u_max, DT, lockstep=False)
        try:
            be.connect(WAIT_S, stop)
            timeout = 2.0
            assert be.set_param("FS_GCS_TIMEOUT", timeout) == timeout and core.armed
            time.sleep(1.0)
        finally:
            be.close(disarm=False)                      # gone like a killed agent
            t_dead = core.t_s
        assert wait_for(lambda: not core.armed, timeout + 5.0)
        assert core.t_s - t_dead <= timeout + 1.0 + 0.05
        assert gcs.counts(0, time.monotonic())["HEARTBEAT"] > 0
        assert any("no controller heartbeat" in s for s in core.statustexts)


def test_a_flood_of_garbage_leaves_the_heartbeat_and_the_streams_at_their_rates(tmp_path):
    """``cpf plant --mavlink`` (realtime) under 10,000 datagrams of random bytes a second
    from another process: over 10 s a ground station gets HEARTBEAT at 1 Hz +- 10 % and every
    stream at >= 90 % of its rate; the garbage is counted, the vehicle goes on."""
    port = udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "cli", "plant", PAPER, "--vehicle", "1",
                              "--clock", "realtime", "--mavlink", f"udpin:127.0.0.1:{port}"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
    flood = None
    try:
        with Gcs(port, 255, 230) as gcs:
            assert gcs.first(lambda m: m.get_type() == "ODOMETRY", 60.0) is not None, "no vehicle"
            flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(port), "10000"],
                                     start_new_session=True)
            time.sleep(1.0)
            t0 = time.monotonic()
            time.sleep(10.0)
            got = gcs.counts(t0, t0 + 10.0)
        expected_hz = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "ATTITUDE": 10.0, "ATTITUDE_QUATERNION": 10.0,
                       "LOCAL_POSITION_NED": 10.0, "GLOBAL_POSITION_INT": 5.0, "VFR_HUD": 4.0,
                       "SCALED_PRESSURE": 2.0, "ODOMETRY": 10.0, "ACTUATOR_CONTROL_TARGET": 10.0}
        assert 9 <= got["HEARTBEAT"] <= 11, got
        for kind, hz in expected_hz.items():
            assert got[kind] >= 0.9 * hz * 10.0, (kind, got)
    finally:
        for p in (flood, plant):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        out, _ = plant.communicate(timeout=20)
        if flood is not None:
            flood.wait(10)
    refused = re.search(r"refused (\{.*?\})", out)
    assert refused, out
    counts = eval(refused.group(1))                      # the plant's own summary line
    assert sum(counts.get(k, 0) for k in ("bad_frame", "truncated", "bad_crc", "unknown_id",
                                          "parse_error", "overload")) >= 90_000, counts


def test_eight_strangers_do_not_push_the_ground_station_off_the_link():
    """Eight unsigned peers (other system ids) talk to the vehicle: the ground station keeps
    getting what it got alone (>= 90 %)."""
    port = udp_port()
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=False, run_to_end=False) as server, \
            Gcs(port, 255, 230) as gcs:
        assert gcs.first(lambda m: m.get_type() == "ODOMETRY") is not None
        t0 = time.monotonic()
        time.sleep(3.0)
        alone = sum(gcs.counts(t0, t0 + 3.0).values())
        strangers = [Gcs(port, 100 + i, 1, heartbeat_hz=10.0) for i in range(8)]
        try:
            for s in strangers:
                s.__enter__()
            time.sleep(1.0)
            t1 = time.monotonic()
            time.sleep(3.0)
            crowded = sum(gcs.counts(t1, t1 + 3.0).values())
        finally:
            for s in strangers:
                s.__exit__()
        assert alone > 100 and crowded >= 0.9 * alone, (alone, crowded)
        assert server.link.peer_refusals["peer_evicted"] + server.link.peer_refusals["peer_refused"] > 0


def test_a_signed_peer_with_a_clock_an_hour_ahead_is_said_and_shuts_no_one_out():
    key = os.urandom(32)
    port = udp_port()
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=False, run_to_end=False,
                       key=key) as server:
        fast = Gcs(port, 255, 230, key=key)
        fast.mav.signing.timestamp = cm.signing_timestamp(time.time() + 3600.0)
        with fast:
            said = fast.first(lambda m: m.get_type() == "STATUSTEXT" and "ahead" in str(m.text))
            assert said is not None and "3600 s ahead" in str(said.text)
        with Gcs(port, 245, 190, key=key) as restarted:         # a new stream, a right clock
            restarted.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                            1, 0, 0, 0, 0, 0, 0))
            ack = restarted.first(lambda m: m.get_type() == "COMMAND_ACK")
            assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED and server.core.armed
        assert server.core.rejected["replay"] == 0


def test_a_ground_station_before_the_mission_sees_the_streams_and_sets_their_rates():
    """Lockstep, no controller yet: a ground station that connects first gets every stream at
    its rate (on wall time) and SET_MESSAGE_INTERVAL takes effect at once."""
    port = udp_port()
    with serve_vehicle(PAPER, 1, f"udpin:127.0.0.1:{port}", lockstep=True) as server, \
            Gcs(port, 255, 230) as gcs:
        assert gcs.first(lambda m: m.get_type() == "HEARTBEAT") is not None
        time.sleep(0.5)
        t0 = time.monotonic()
        time.sleep(3.0)
        got = gcs.counts(t0, t0 + 3.0)
        for kind, hz in {"ATTITUDE": 10, "GLOBAL_POSITION_INT": 5, "SYS_STATUS": 1, "VFR_HUD": 4,
                         "BATTERY_STATUS": 1, "LOCAL_POSITION_NED": 10}.items():
            assert got[kind] >= 0.8 * hz * 3.0, (kind, got)
        gcs.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                  mav.MAVLINK_MSG_ID_ATTITUDE, 25_000, 0, 0, 0, 0, 0))
        ack = gcs.first(lambda m: m.get_type() == "COMMAND_ACK")
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        time.sleep(0.3)
        t1 = time.monotonic()
        time.sleep(2.0)
        assert gcs.counts(t1, t1 + 2.0)["ATTITUDE"] >= 0.8 * 40 * 2.0
        assert server.core.k == 0                        # nothing stepped the vehicle


def test_cli_refuses_bad_mavlink_ids_and_ports_in_one_line(tmp_path):
    port = udp_port()
    runs = [["plant", PAPER, "--vehicle", "1", "--mavlink", f"udpin:127.0.0.1:{port}", "--gcs-sysids", "9-3"],
            ["launch", PAPER, "--plant", "mavlink", "--mavlink-base-port", "65534", "--out", str(tmp_path / "o")],
            ["launch", PAPER, "--mavlink-base-port", "20000", "--out", str(tmp_path / "p")]]
    for args, why in zip(runs, ("--gcs-sysids", "--mavlink-base-port", "--mavlink-base-port")):
        r = subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2 and why in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
