"""The recorder against a real Zenoh router process: no message lost, every channel decodable by
a plain MCAP reader with its JSON Schema, the MissionSeries read back exactly, and a file cut
short (or a recorder killed) still readable."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from cpf import keys
from cpf.errors import ConfigError
from cpf.wire import CommandMsg, CoordinationPacket, StateMsg, encode_json
from cpf.zbus import client_config
from ground_station.recorder import RECORDING_NAME, record
from ground_station.recording import read_recording, series_from_recording

from .conftest import wait_alive

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "deploy" / "scenarios" / "paper.yaml"
PY = sys.executable
IDS = (1, 2, 3)
EDGES = ((1, 2), (2, 3))
NEIGHBOURS = {1: (2,), 2: (1, 3), 3: (2,)}
K = 20          # duration_s 2 at 10 Hz
DT = 0.1
MISSING_STATE = (2, 5)   # (vehicle, k): the state message not published


def write_scenario(tmp: Path, name: str) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(f"extends: {PAPER}\nname: {name}\nduration_s: 2\n")
    return path


# ---- synthetic run -----------------------------------------------------------------------

def synthetic(seed: int = 7) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = len(IDS)
    a = {key: rng.normal(size=(K, n)) for key in ("gamma", "gamma_dot", "z", "V")}
    for key in ("p_ned_m", "rpy_rad", "v_body_m_s", "omega_body_rad_s", "e_body_m", "u_cmd"):
        a[key] = rng.normal(size=(K, n, 3))
    a["u_state"] = rng.normal(size=(K + 1, n, 3))    # u_applied carried by state k
    a["x"] = rng.normal(size=(K + 1, n, 13))
    hears = np.zeros((K, n, n), dtype=bool)
    for k in range(K):
        for i, vid in enumerate(IDS):
            for j in NEIGHBOURS[vid]:
                hears[k, i, IDS.index(j)] = rng.random() < 0.6
    a["hears"] = hears
    a["t_s"] = np.arange(K) * DT
    return a


def telemetry(a, k: int, i: int) -> dict:
    vid = IDS[i]
    msg = {"vehicle": vid, "k": k, "t_s": float(a["t_s"][k])}
    for key in ("gamma", "gamma_dot", "z", "V"):
        msg[key] = float(a[key][k, i])
    for key in ("p_ned_m", "rpy_rad", "v_body_m_s", "omega_body_rad_s", "e_body_m", "u_cmd"):
        msg[key] = [float(v) for v in a[key][k, i]]
    msg["e_norm_m"] = float(np.linalg.norm(a["e_body_m"][k, i]))
    msg["heard"] = [IDS[j] for j in range(len(IDS)) if a["hears"][k, i, j]]
    msg.update(phi=[0.0, 0.0, 0.0], z2=[0.0, 0.0], ages_s={"2": 0.1}, overruns=0,
               compute_ms=0.3, published=k + 1, rejected={})
    return msg


def publications(fleet: str, a) -> list[tuple[str, bytes]]:
    """Every (key, payload) of the run, in publication order, garbage included."""
    out: list[tuple[str, bytes]] = []
    seq = Counter()
    for k in range(K + 1):
        for i, vid in enumerate(IDS):
            if (vid, k) != MISSING_STATE:
                out.append((keys.state(fleet, vid), StateMsg(
                    vid, k, k * DT, tuple(a["x"][k, i]), tuple(a["u_state"][k, i])).encode()))
        if k == K:
            break
        out.append((keys.clock(fleet), encode_json({"k": k, "t_s": k * DT})))
        for i, vid in enumerate(IDS):
            out.append((keys.telemetry(fleet, vid), encode_json(telemetry(a, k, i))))
            out.append((keys.cmd(fleet, vid), CommandMsg(vid, k, k * DT,
                                                         tuple(a["u_cmd"][k, i])).encode()))
            seq[vid] += 1
            pkt = CoordinationPacket(vid, seq[vid], (k + 1) * DT, float(a["gamma"][k, i]) + 1.0,
                                     float(a["gamma_dot"][k, i])).encode()
            out.append((keys.acoustic_tx(fleet, vid), pkt))
            for dst in NEIGHBOURS[vid]:
                out.append((keys.acoustic_rx(fleet, dst, vid), pkt))
        out.append((keys.links(fleet), encode_json({"t_s": k * DT, "event": "delivered",
                                                    "src": 1, "dst": 2})))
    good = CoordinationPacket(1, 999, 0.0, 0.5, 0.25).encode()
    out += [(keys.acoustic_tx(fleet, 1), b"not a packet"),
            (keys.acoustic_rx(fleet, 2, 1), good[:5] + bytes([good[5] ^ 0xFF]) + good[6:]),
            (keys.acoustic_rx(fleet, 2, 1), good + b"\x00"),
            (keys.state(fleet, 1), b"\x01garbage"),
            (keys.telemetry(fleet, 3), b"{not json"),
            (f"cpf/{fleet}/misc/note", b"\x00\x01free form")]
    return out


# ---- Zenoh helpers -----------------------------------------------------------------------


def recorder_total(session: zenoh.Session, fleet: str) -> int:
    replies = [r.ok.payload.to_bytes() for r in session.get(keys.ctl(fleet, "recorder"),
                                                             timeout=2.0) if r.ok is not None]
    return json.loads(replies[0])["total"] if replies else -1


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def publish_all(session: zenoh.Session, pubs) -> None:
    for key, payload in pubs:
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


# ---- a minimal JSON Schema check (the subset the recorder's schemas use) -----------------

def conforms(value, schema: dict) -> bool:
    t = schema.get("type")
    kinds = {"object": dict, "array": list, "string": str, "boolean": bool}
    if t in ("number", "integer"):
        if isinstance(value, bool) or not isinstance(value, (int, float) if t == "number" else int):
            return False
    elif t is not None and not isinstance(value, kinds[t]):
        return False
    if "enum" in schema and value not in schema["enum"]:
        return False
    if isinstance(value, dict):
        if any(r not in value for r in schema.get("required", ())):
            return False
        for name, sub in schema.get("properties", {}).items():
            if name in value and not conforms(value[name], sub):
                return False
        extra = schema.get("additionalProperties")
        if isinstance(extra, dict) and any(not conforms(v, extra) for v in value.values()):
            return False
    if isinstance(value, list):
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            return False
        if "items" in schema and any(not conforms(v, schema["items"]) for v in value):
            return False
    if "anyOf" in schema and not any(conforms(value, s) for s in schema["anyOf"]):
        return False
    return True


def test_conforms_refuses_what_it_should():
    schema = {"type": "object", "properties": {"x": {"type": "array", "items": {"type": "number"},
                                                     "minItems": 2, "maxItems": 2}},
              "anyOf": [{"required": ["x"]}, {"required": ["raw_hex"]}]}
    assert conforms({"x": [1, 2.5]}, schema) and conforms({"raw_hex": "00"}, schema)
    assert not conforms({"x": [1]}, schema)
    assert not conforms({"x": [1, True]}, schema)
    assert not conforms({"y": 1}, schema)


# ---- the recording -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def recorded(router, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    fleet = keys.fleet_name("rec-test")
    scenario = write_scenario(tmp, "rec-test")
    a = synthetic()
    pubs = publications(fleet, a)
    stop, ready = threading.Event(), threading.Event()
    result: dict = {}

    def run() -> None:
        try:
            result["summary"] = record(tmp / "out", fleet=fleet, scenario_path=str(scenario),
                                       connect=[router], stop=stop, ready=ready, chunk_size=4096)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            result["error"] = exc
            ready.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        assert ready.wait(15) and "error" not in result, result.get("error")
        with zenoh.open(client_config([router])) as session:
            wait_alive(session, keys.alive(fleet, "recorder"))
            publish_all(session, pubs)
            wait_for(lambda: recorder_total(session, fleet) == len(pubs), 15, "the recorder")
    finally:
        stop.set()
        thread.join(10)
    assert not thread.is_alive(), "recorder did not stop"
    assert "error" not in result, result.get("error")
    return result["summary"], pubs, a, scenario, fleet


def test_no_message_is_lost(recorded):
    summary, pubs, *_ = recorded
    assert summary.path.name == RECORDING_NAME
    assert summary.messages_by_channel == dict(Counter(key for key, _ in pubs))
    assert summary.total == len(pubs)


def test_plain_mcap_reader_decodes_every_channel_with_its_schema(recorded):
    summary, pubs, _, scenario, fleet = recorded
    got: dict[str, list[dict]] = {}
    with open(summary.path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            obj = json.loads(message.data)
            assert conforms(obj, json.loads(schema.data)), (channel.topic, obj)
            assert message.publish_time > 0 and message.log_time > 0
            got.setdefault(channel.topic, []).append(obj)
        attachments = {att.name: att.data for att in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {t: len(m) for t, m in got.items()} == dict(Counter(key for key, _ in pubs))
    assert attachments["scenario.yaml"].decode() == scenario.read_text()
    assert json.loads(attachments["scenario.resolved.json"])["duration_s"] == 2.0
    assert meta["cpf"]["fleet"] == fleet and meta["cpf"]["scenario_path"] == str(scenario.resolve())

    # binary payloads were decoded field by field; garbage kept as bytes on its own channel
    rx = got[keys.acoustic_rx(fleet, 2, 1)]
    assert [m["valid"] for m in rx] == [True] * K + [False, False]
    assert rx[0]["sender"] == 1 and rx[0]["seq"] == 1 and rx[0]["t_s"] == DT
    assert [m["reason"] for m in rx[K:]] == ["crc", "length"]
    assert got[keys.acoustic_tx(fleet, 1)][-1] == {"raw_hex": b"not a packet".hex(),
                                                    "valid": False, "reason": "length"}
    assert got[keys.state(fleet, 1)][-1]["valid"] is False
    assert got[keys.telemetry(fleet, 3)][-1]["raw_hex"] == b"{not json".hex()
    assert got[keys.cmd(fleet, 3)][4]["u"] == [float(v) for v in recorded[2]["u_cmd"][4, 2]]
    assert got[f"cpf/{fleet}/misc/note"] == [{"raw_hex": b"\x00\x01free form".hex()}]
    with open(summary.path, "rb") as f:
        first_chunk = next(r for r in StreamReader(f, emit_chunks=True).records
                           if isinstance(r, Chunk))
    assert first_chunk.compression in ("zstd", "lz4")


def expected_edge_up(hears: np.ndarray) -> np.ndarray:
    idx = [(IDS.index(i), IDS.index(j)) for i, j in EDGES]
    return np.stack([hears[:, i, j] & hears[:, j, i] for i, j in idx], axis=1)


def state_ticks(rec, fleet: str) -> dict[int, set[int]]:
    """The ticks k of the valid state messages in a recording, per vehicle."""
    return {vid: {m["k"] for m in rec.messages.get(keys.state(fleet, vid), []) if "k" in m}
            for vid in IDS}


def assert_series_equals(ts, a, n_ticks: int, states: dict[int, set[int]]) -> None:
    s = slice(0, n_ticks)
    for key in ("t_s", "gamma", "gamma_dot", "z", "V", "p_ned_m", "rpy_rad", "v_body_m_s",
                "omega_body_rad_s", "e_body_m", "u_cmd"):
        assert np.array_equal(getattr(ts, key), a[key][s]), key
    u_applied = a["u_state"][1:n_ticks + 1].copy()
    for i, vid in enumerate(IDS):
        for k in range(n_ticks):
            if k + 1 not in states[vid]:
                u_applied[k, i] = a["u_cmd"][k, i]      # the fallback
    assert np.array_equal(ts.u_applied, u_applied)
    assert np.array_equal(ts.neighbours_heard, a["hears"][s].sum(axis=2))
    assert np.array_equal(ts.edge_up, expected_edge_up(a["hears"][s]))
    assert np.array_equal(ts.e_norm_m, np.linalg.norm(a["e_body_m"][s], axis=2))
    assert ts.ids.tolist() == list(IDS) and ts.edges.tolist() == [list(e) for e in EDGES]
    assert ts.scenario_name == "rec-test" and ts.control_hz == 10.0 and ts.a2 == 1.6


def test_series_from_recording_is_the_synthetic_run(recorded):
    summary, pubs, a, scenario, fleet = recorded
    rec = read_recording(summary.path)
    assert not rec.truncated and rec.notes == []
    assert rec.fleet == fleet and rec.scenario_text == scenario.read_text()
    assert rec.counts == summary.messages_by_channel and rec.total == len(pubs)
    notes: list[str] = []
    ts = series_from_recording(rec, notes=notes)
    assert ts.t_s.shape == (K,)
    states = state_ticks(rec, fleet)
    assert states[MISSING_STATE[0]] == set(range(K + 1)) - {MISSING_STATE[1]}
    assert_series_equals(ts, a, K, states)
    assert notes == [f"vehicle {MISSING_STATE[0]}: u_applied missing at 1 ticks (u_cmd used)"]


def chunk_message_counts(path: Path) -> list[tuple[int, int]]:
    """(end offset, messages) of every chunk of a complete file, in file order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        index = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
        f.seek(0)
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == len(index) > 4
    return [(ci.chunk_start_offset + ci.chunk_length,
             sum(isinstance(r, Message) for r in breakup_chunk(c))) for ci, c in zip(index, chunks)]


def test_a_file_cut_in_the_middle_keeps_its_complete_chunks(recorded, tmp_path):
    summary, pubs, a, scenario, fleet = recorded
    data = summary.path.read_bytes()
    cut = len(data) // 2
    short = tmp_path / "cut.mcap"
    short.write_bytes(data[:cut])
    layout = chunk_message_counts(summary.path)
    expected = sum(m for end, m in layout if end <= cut)
    largest = max(m for _, m in layout)

    rec = read_recording(short)
    assert rec.truncated and rec.notes
    assert rec.total == expected >= len(pubs) // 2 - largest
    assert len(pubs) - rec.total <= largest + sum(m for end, m in layout if end > cut)
    full = read_recording(summary.path)
    for topic, msgs in rec.messages.items():
        assert msgs == full.messages[topic][:len(msgs)], topic
    assert rec.scenario_text == scenario.read_text() and rec.fleet == fleet

    notes: list[str] = []
    ts = series_from_recording(rec, notes=notes)
    n_ticks = ts.t_s.shape[0]
    assert 0 < n_ticks < K
    assert_series_equals(ts, a, n_ticks, state_ticks(rec, fleet))
    assert any(f"ticks 0..{n_ticks - 1} of {K}" in note for note in notes)


def test_not_mcap_or_empty_is_a_config_error(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_text("this is not an mcap file")
    with pytest.raises(ConfigError, match="bad.mcap.*not an MCAP file"):
        read_recording(bad)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match="empty.mcap.*empty file"):
        read_recording(empty)
    with pytest.raises(ConfigError, match="cannot read"):
        read_recording(tmp_path / "absent.mcap")


def test_killed_recorder_leaves_a_readable_file(router, tmp_path):
    fleet = keys.fleet_name("rec-kill")
    scenario = write_scenario(tmp_path, "rec-kill")
    out = tmp_path / "out"
    pubs = [(k_, p) for k_, p in publications(fleet, synthetic(3)) if "/telemetry" in k_][:30]
    code = ("import sys, threading; from ground_station.recorder import record; "
            "record(sys.argv[1], fleet=sys.argv[2], scenario_path=sys.argv[3], "
            "connect=[sys.argv[4]], stop=threading.Event(), flush_interval_s=0.2)")
    proc = subprocess.Popen([PY, "-c", code, str(out), fleet, str(scenario), router], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        with zenoh.open(client_config([router])) as session:
            wait_alive(session, keys.alive(fleet, "recorder"), 20)
            publish_all(session, pubs)
            wait_for(lambda: recorder_total(session, fleet) == len(pubs), 15, "the recorder")
        path = out / RECORDING_NAME
        # without being stopped, what it received reaches the file within flush_interval_s
        wait_for(lambda: read_recording(path).total == len(pubs), 10, "the chunk on disk")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
    rec = read_recording(out / RECORDING_NAME)
    assert rec.truncated
    assert rec.total == len(pubs) and rec.scenario_text == scenario.read_text()
    assert rec.messages[keys.telemetry(fleet, 1)][0] == json.loads(pubs[0][1])


RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")


@pytest.mark.skipif(RERUN is None, reason="no rerun binary installed")
def test_rerun_checks_the_file(recorded):
    summary = recorded[0]
    done = subprocess.run([RERUN, "mcap", "check", str(summary.path)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_flood_is_dropped_counted_and_bounded(router, tmp_path):
    """Issue 8, defect 10: 1 MB payloads (on a telemetry key and on a key that is not cpf's)
    and thousands of junk messages on one key. Oversize payloads are dropped before they are
    queued, junk beyond its cap only counted: the file stays small and says what it lost."""
    from ground_station.recorder import MAX_INVALID_PER_KEY

    fleet = keys.fleet_name("flood")
    stop, ready = threading.Event(), threading.Event()
    result: dict = {}

    def run() -> None:
        try:
            result["summary"] = record(tmp_path / "out", fleet=fleet, scenario_path=None,
                                       connect=[router], stop=stop, ready=ready)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            result["error"] = exc
            ready.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    big, n_big, n_junk = os.urandom(1024 * 1024), 40, MAX_INVALID_PER_KEY + 2000
    try:
        assert ready.wait(15) and "error" not in result, result.get("error")
        with zenoh.open(client_config([router])) as session:
            wait_alive(session, keys.alive(fleet, "recorder"))
            for _ in range(n_big):
                for key in (keys.telemetry(fleet, 1), f"cpf/{fleet}/junk"):
                    session.put(key, big, congestion_control=zenoh.CongestionControl.BLOCK)
            junk = session.declare_publisher(f"cpf/{fleet}/v/2/cmd",
                                             congestion_control=zenoh.CongestionControl.BLOCK)
            for n in range(n_junk):
                junk.put(n.to_bytes(4, "little"))
            junk.undeclare()

            def seen() -> int:
                replies = [json.loads(r.ok.payload.to_bytes()) for r in
                           session.get(keys.ctl(fleet, "recorder"), timeout=2.0) if r.ok is not None]
                return replies[0]["total"] + sum(replies[0]["dropped"].values()) if replies else -1

            wait_for(lambda: seen() == 2 * n_big + n_junk, 60, "the recorder to take the flood")
    finally:
        stop.set()
        thread.join(20)
    assert not thread.is_alive() and "error" not in result, result.get("error")
    summary = result["summary"]
    assert summary.dropped == {"oversize": 2 * n_big, "junk_beyond_cap": n_junk - MAX_INVALID_PER_KEY}
    assert summary.total == MAX_INVALID_PER_KEY
    assert summary.path.stat().st_size < 5 * 1024 * 1024      # not 80 MB of junk
    rec = read_recording(summary.path)
    assert any("recorder dropped" in n and "oversize 80" in n for n in rec.notes), rec.notes
