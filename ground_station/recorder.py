"""The ground-station recorder: every sample under ``cpf/<fleet>/**`` into ``DIR/run.mcap``.

File layout (MCAP, readable without cpf by any MCAP reader):

- at the start, right after the header (so it survives a killed recorder): attachment
  ``scenario.yaml`` (the scenario file's text, as given), attachment ``scenario.resolved.json``
  (the validated scenario with ``extends`` merged and defaults filled: self-contained), and
  metadata ``cpf`` = {fleet, scenario_path, scenario_name, started_unix, recorder};
- one channel per key expression, registered on first sight, message encoding ``json``, schema
  encoding ``jsonschema`` (the schemas of ``cpf.wire`` plus the command, acoustic-packet and
  generic schemas below). Binary payloads (plant state, command, coordination packet) are
  decoded and written as JSON. A payload that does not decode is still recorded, on its own
  channel, as ``{"raw_hex", "valid": false, "reason"}``: the recorder loses nothing, and every
  channel's schema admits that form;
- log_time = publish_time = wall clock at receipt [ns since the Unix epoch]; the mission time
  ``t_s`` is in the message itself; sequence = per-channel message counter from 1.

Chunks are zstd-compressed (lz4, then none, if unavailable), closed when they exceed
``chunk_size`` bytes or are ``flush_interval_s`` old, and written through to the OS at once, so a
SIGKILL loses at most the chunk in progress. While running, the recorder answers queries on
``cpf/<fleet>/ctl/recorder`` with its counts (JSON {"total", "messages_by_channel",
"views_total"}); a query sent after some puts from the same session is answered after those
puts are counted.

Views (``views=True``): the same file also holds Foxglove-schema channels (protobuf, topics
starting with "/", see ground_station.foxglove_out: per vehicle a FrameTransform and a PoseInFrame
per plant state, the paths and the link graph as SceneUpdates), written through the same chunks;
and ``DIR/run.rrd`` is the Rerun view of the run (ground_station.rerun_out.RerunLog), written
incrementally and finalized on stop. They are not counted in ``messages_by_channel`` / ``total``
(``views_by_channel`` counts them). The views are best effort: while the recorder is behind
(SHED_BACKLOG samples waiting) it records without deriving them (``views_skipped``). Live:
``rerun_serve`` serves the Rerun view over gRPC on ``rerun_grpc_port``; ``foxglove_ws_port`` runs
a Foxglove WebSocket server streaming every channel (cpf JSON channels and Foxglove ones).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import struct

import mcap.writer
import zenoh
from mcap.opcode import Opcode
from mcap.records import Message
from mcap.writer import CompressionType, Writer

from cpf import keys
from cpf.errors import ScenarioError
from cpf.scenario import Scenario, load_scenario
from cpf.wire import (CLOCK_SCHEMA, EVENT_SCHEMA, LINK_EVENT_SCHEMA, STATE_SCHEMA, TELEMETRY_SCHEMA,
                      PacketDecoder, SealedDecoder, decode_json, encode_json)
from cpf.zbus import client_config, open_session

RECORDING_NAME = "run.mcap"
RERUN_NAME = "run.rrd"
SHED_BACKLOG = 5000
"""Samples waiting beyond which the recorder skips the views (recording first)."""
SHED_RESUME = 500
"""Samples waiting below which it derives the views again."""
SCENARIO_ATTACHMENT = "scenario.yaml"
RESOLVED_ATTACHMENT = "scenario.resolved.json"
METADATA_NAME = "cpf"

CMD_SCHEMA = {
    "title": "cpf.Command",
    "description": "Agent command to its plant (decoded from the binary command message).",
    "type": "object",
    "properties": {"vehicle": {"type": "integer"}, "k": {"type": "integer"},
                   "t_s": {"type": "number", "description": "mission time [s]"},
                   "u": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
                         "description": "tau_u [N], tau_q [N m], tau_r [N m]"}},
    "required": ["vehicle", "k", "t_s", "u"],
}

ACOUSTIC_SCHEMA = {
    "title": "cpf.CoordinationPacket",
    "description": "Acoustic coordination packet (tx: as sent by the agent; rx: as delivered by "
                   "netem), decoded from its bytes (raw_hex).",
    "type": "object",
    "properties": {"sender": {"type": "integer"}, "seq": {"type": "integer"},
                   "t_s": {"type": "number", "description": "sender's mission time [s]"},
                   "gamma": {"type": "number", "description": "coordination state [-]"},
                   "gamma_dot": {"type": "number", "description": "gamma rate [1/s]"}},
    "required": ["sender", "seq", "t_s", "gamma", "gamma_dot", "raw_hex", "valid"],
}

RAW_SCHEMA = {
    "title": "cpf.Raw",
    "description": "A payload on a key the recorder has no schema for, as hex.",
    "type": "object",
    "properties": {},
    "required": ["raw_hex"],
}

_INVALID_PROPERTIES = {
    "raw_hex": {"type": "string", "description": "the payload bytes, hex"},
    "valid": {"type": "boolean", "description": "false: the payload did not decode"},
    "reason": {"type": "string", "description": "why it did not decode"},
}


def channel_schema(schema: dict) -> dict:
    """A channel's schema: the message as specified, or an undecodable payload kept as
    {"raw_hex", "valid": false, "reason"}."""
    out = {k: v for k, v in schema.items() if k != "required"}
    out["properties"] = {**schema["properties"], **_INVALID_PROPERTIES}
    out["anyOf"] = [{"required": list(schema["required"])}, {"required": ["raw_hex", "valid"]}]
    return out


SCHEMAS = {"telemetry": TELEMETRY_SCHEMA, "event": EVENT_SCHEMA, "links": LINK_EVENT_SCHEMA, "clock": CLOCK_SCHEMA,
           "state": STATE_SCHEMA, "cmd": CMD_SCHEMA, "acoustic": ACOUSTIC_SCHEMA, "raw": RAW_SCHEMA}


@dataclass(frozen=True)
class RecordSummary:
    path: Path
    messages_by_channel: dict[str, int]
    total: int
    views_by_channel: dict[str, int] = field(default_factory=dict)   # Foxglove channels
    rrd_path: Path | None = None
    views_skipped: int = 0          # messages recorded without their views (recorder behind)


# ---- payload -> JSON ---------------------------------------------------------------------

def classify(fleet: str, key: str) -> tuple[str, int | None]:
    """The kind of a key (a key of SCHEMAS) and the vehicle id it names, if any."""
    prefix = f"cpf/{fleet}/"
    parts = key[len(prefix):].split("/") if key.startswith(prefix) else []
    if len(parts) == 3 and parts[0] == "v" and parts[2] in ("telemetry", "event", "state", "cmd"):
        try:
            return parts[2], int(parts[1])
        except ValueError:
            return "raw", None
    if (parts[:2] == ["acoustic", "tx"] and len(parts) == 3) or \
            (parts[:2] == ["acoustic", "rx"] and len(parts) == 4):
        return "acoustic", None
    if parts == ["net", "links"]:
        return "links", None
    if parts == ["clock"]:
        return "clock", None
    return "raw", None


_ANY_SENDER = frozenset(range(1 << 16))

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")    # opcode, record length, channel, sequence, times


class _PackedMessage(Message):
    """An MCAP Message record written with one struct.pack (the library writes it field by
    field, seeking back for the length): the same bytes, a third of the cost. The writer
    builds its records through the name ``mcap.writer.Message``, which points here once this
    module is imported (tests/unit/test_mcap_fast_message.py checks the bytes are the same)."""

    def write(self, stream) -> None:
        stream.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(self.data), self.channel_id,
                                        self.sequence, self.log_time, self.publish_time))
        stream.write(self.data)


mcap.writer.Message = _PackedMessage



def _invalid(payload: bytes, reason: str) -> bytes:
    return encode_json({"raw_hex": payload.hex(), "valid": False, "reason": reason})


def to_message(kind: str, vehicle: int | None, payload: bytes) -> tuple[bytes, dict | None]:
    """The JSON message recorded for one payload, and its decoded object (None when the payload
    did not decode and the record is the {"raw_hex", "valid": false} form); never raises."""
    if kind in ("telemetry", "event", "links", "clock"):
        obj = decode_json(payload)      # refuses NaN/Infinity, which JSON does not have
        if obj is None:
            return _invalid(payload, "not_json_object"), None
        missing = [k for k in SCHEMAS[kind]["required"] if k not in obj]
        if missing:
            return _invalid(payload, "missing " + ",".join(missing)), None
        return payload, obj
    if kind in ("state", "cmd"):
        dec = SealedDecoder("state" if kind == "state" else "command", vehicle)
        msg = dec.decode(payload)
        if msg is None:
            return _invalid(payload, next(iter(dec.rejected))), None
        if kind == "state":
            obj = {"vehicle": msg.vehicle, "k": msg.k, "t_s": msg.t_s,
                   "x": list(msg.x), "u_applied": list(msg.u_applied)}
        else:
            obj = {"vehicle": msg.vehicle, "k": msg.k, "t_s": msg.t_s, "u": list(msg.u)}
        return encode_json(obj), obj
    if kind == "acoustic":
        dec = PacketDecoder(_ANY_SENDER)
        pkt = dec.decode(payload)
        if pkt is None:
            return _invalid(payload, next(iter(dec.rejected))), None
        obj = {"sender": pkt.sender, "seq": pkt.seq, "t_s": pkt.t_s, "gamma": pkt.gamma,
               "gamma_dot": pkt.gamma_dot, "raw_hex": payload.hex(), "valid": True}
        return encode_json(obj), obj
    obj = {"raw_hex": payload.hex()}
    return encode_json(obj), obj


def to_json(kind: str, vehicle: int | None, payload: bytes) -> bytes:
    """The JSON message recorded for one payload (never raises)."""
    return to_message(kind, vehicle, payload)[0]


# ---- the MCAP file -----------------------------------------------------------------------

def _compression() -> CompressionType:
    for name, kind in (("zstandard", CompressionType.ZSTD), ("lz4.frame", CompressionType.LZ4)):
        try:
            __import__(name)
            return kind
        except ImportError:
            continue
    return CompressionType.NONE


class _Sink:
    """The MCAP writer, its channels and counts (owner thread only)."""

    def __init__(self, path: Path, fleet: str, chunk_size: int) -> None:
        self.fleet = fleet
        self.stream = open(path, "wb")
        self.writer = Writer(self.stream, chunk_size=chunk_size, compression=_compression())
        self.writer.start(profile="", library="cpf-recorder")
        self.schema_ids: dict[str, int] = {}
        self.channels: dict[str, tuple[int, str, int | None]] = {}
        self.counts: dict[str, int] = {}
        self.view_channels: dict[str, int] = {}
        self.view_counts: dict[str, int] = {}
        self.dirty = False          # messages not handed to the OS yet
        self.chunk_opened = 0.0     # monotonic time of the first of them [s]

    def header(self, fleet: str, scenario_path: str | None, text: str | None,
               resolved: dict | None, started_ns: int) -> None:
        if text is not None:
            self.writer.add_attachment(started_ns, started_ns, SCENARIO_ATTACHMENT,
                                       "application/yaml", text.encode())
        if resolved is not None:
            self.writer.add_attachment(started_ns, started_ns, RESOLVED_ATTACHMENT,
                                       "application/json", json.dumps(resolved).encode())
        where = str(Path(scenario_path).resolve()) if scenario_path else ""
        self.writer.add_metadata(METADATA_NAME, {
            "fleet": fleet, "scenario_path": where,
            "scenario_name": (resolved or {}).get("name", ""),
            "started_unix": repr(started_ns / 1e9), "recorder": "ground_station.recorder"})
        self.stream.flush()

    def write(self, t_ns: int, key: str,
              payload: bytes) -> tuple[str, int | None, bytes, dict | None]:
        """Record one sample; returns (kind, vehicle, recorded JSON, decoded object or None)."""
        chan = self.channels.get(key)
        if chan is None:
            kind, vehicle = classify(self.fleet, key)
            sid = self.schema_ids.get(kind)
            if sid is None:
                schema = channel_schema(SCHEMAS[kind])
                sid = self.writer.register_schema(schema["title"], "jsonschema",
                                                  json.dumps(schema).encode())
                self.schema_ids[kind] = sid
            cid = self.writer.register_channel(key, "json", sid, {"kind": kind})
            chan = self.channels[key] = (cid, kind, vehicle)
            self.counts[key] = 0
        cid, kind, vehicle = chan
        self.counts[key] += 1
        data, obj = to_message(kind, vehicle, payload)
        self.writer.add_message(cid, t_ns, data, t_ns, sequence=self.counts[key])
        self._touched()
        return kind, vehicle, data, obj

    def write_view(self, msg) -> None:
        """Record one Foxglove message (foxglove_out.FoxgloveMessage) on its own channel."""
        cid = self.view_channels.get(msg.topic)
        if cid is None:
            name = "foxglove:" + msg.schema.name
            sid = self.schema_ids.get(name)
            if sid is None:
                sid = self.schema_ids[name] = self.writer.register_schema(
                    msg.schema.name, msg.schema.encoding, bytes(msg.schema.data))
            cid = self.view_channels[msg.topic] = self.writer.register_channel(
                msg.topic, msg.message_encoding, sid, {"kind": "foxglove"})
            self.view_counts[msg.topic] = 0
        self.view_counts[msg.topic] += 1
        self.writer.add_message(cid, msg.log_time_ns, msg.data, msg.log_time_ns,
                                sequence=self.view_counts[msg.topic])
        self._touched()

    def _touched(self) -> None:
        if not self.dirty:
            self.dirty, self.chunk_opened = True, time.monotonic()

    def sync(self, close_chunk: bool) -> None:
        """Hand the file's bytes to the OS; with close_chunk, the chunk in progress too (until
        then its messages are only in memory)."""
        self.stream.flush()
        if close_chunk:
            self.writer.flush()
            self.dirty = False

    def finish(self) -> None:
        try:
            self.writer.finish()
        finally:
            self.stream.close()


def _scenario_header(scenario_path: str | None) -> tuple[str | None, dict | None, Scenario | None]:
    """The scenario file's text, its resolved, validated form and the Scenario (raises
    ScenarioError)."""
    if scenario_path is None:
        return None, None, None
    try:
        text = Path(scenario_path).read_text()
    except OSError as exc:
        raise ScenarioError(f"scenario {scenario_path}: cannot read ({exc.strerror})") from None
    scenario = load_scenario(scenario_path)
    resolved = scenario.model_dump(mode="json")
    resolved["vehicle_file"] = str(scenario.vehicle_path.resolve())
    return text, resolved, scenario


def _counts_reply(sink: _Sink) -> bytes:
    return json.dumps({"total": sum(sink.counts.values()),
                       "messages_by_channel": dict(sink.counts),
                       "views_total": sum(sink.view_counts.values())}).encode()


VIEW_POSE_HZ = 2.0
"""Vehicle poses in the views (Foxglove channels, Rerun) per second of mission time: enough to
watch a vehicle move, and cheap enough that the views do not slow a lockstep mission (the
recording itself keeps every state)."""


class _Views:
    """What the recorder derives from the decoded messages: Foxglove channels in the MCAP file,
    the Rerun recording, the live servers (owner thread only; every part optional)."""

    def __init__(self, fleet: str, scenario: Scenario | None, *, rrd_path: Path | None,
                 foxglove_channels: bool, rerun_grpc_port: int | None,
                 foxglove_ws_port: int | None, foxglove_ws_host: str) -> None:
        from ground_station.foxglove_out import FoxgloveLive, FoxgloveScene

        self.scene = FoxgloveScene(fleet, scenario, pose_hz=VIEW_POSE_HZ) \
            if foxglove_channels or foxglove_ws_port is not None else None
        self.write_channels = foxglove_channels
        self.rerun = None
        self.live = None
        self.json_schemas: dict[str, object] = {}
        self.failures = 0
        self.shedding, self.shed_episodes, self.skipped = False, 0, 0
        try:
            if foxglove_ws_port is not None:
                self.live = FoxgloveLive(foxglove_ws_port, host=foxglove_ws_host)
            if rrd_path is not None or rerun_grpc_port is not None:
                from ground_station.rerun_out import RerunLog

                name = f"{fleet} {scenario.name}" if scenario is not None else fleet
                self.rerun = RerunLog(scenario, rrd_path=rrd_path, grpc_port=rerun_grpc_port,
                                      recording_name=name, pose_hz=VIEW_POSE_HZ)
                if self.rerun.url:
                    print(f"recorder: Rerun gRPC server at {self.rerun.url}", flush=True)
            if self.live is not None:
                print(f"recorder: Foxglove WebSocket server at "
                      f"ws://{foxglove_ws_host}:{self.live.port}", flush=True)
        except BaseException:
            self.close()
            raise

    def keep_up(self, backlog: int) -> bool:
        """False while the recorder is behind (more than SHED_BACKLOG samples waiting, until
        fewer than SHED_RESUME): the views of those messages are skipped, the messages are
        recorded."""
        if self.shedding:
            self.shedding = backlog > SHED_RESUME
        elif backlog > SHED_BACKLOG:
            self.shedding = True
            self.shed_episodes += 1
            if self.shed_episodes == 1:
                print(f"recorder: {backlog} samples waiting: views skipped until it catches up",
                      flush=True)
        if self.shedding:
            self.skipped += 1
        return not self.shedding

    def _views(self, sink: _Sink, msgs) -> None:
        for m in msgs:
            if self.write_channels:
                sink.write_view(m)
            if self.live is not None:
                self.live.publish(m.topic, m.schema, m.message_encoding, m.data, m.log_time_ns)

    def start(self, sink: _Sink, t_ns: int) -> None:
        if self.scene is not None:
            self._views(sink, self.scene.start(t_ns))

    def on_record(self, sink: _Sink, t_ns: int, key: str, kind: str, vehicle: int | None,
                  data: bytes, obj: dict | None) -> None:
        """Derive the views of one recorded message. A view that fails is reported once and
        skipped: the recording itself goes on."""
        try:
            if self.live is not None:
                self.live.publish(key, self._json_schema(kind), "json", data, t_ns)
            if obj is None:
                return
            if self.scene is not None:
                self._views(sink, self.scene.on_message(kind, vehicle, obj, t_ns))
            if self.rerun is not None:
                self.rerun.on_message(kind, vehicle, obj)
        except Exception as exc:  # noqa: BLE001 - the views never stop the recording
            self.failures += 1
            if self.failures == 1:
                print(f"recorder: a view failed on {key} ({type(exc).__name__}: {exc}); "
                      f"messages it fails on are recorded without their views", flush=True)

    def _json_schema(self, kind: str):
        schema = self.json_schemas.get(kind)
        if schema is None:
            import foxglove

            body = channel_schema(SCHEMAS[kind])
            schema = self.json_schemas[kind] = foxglove.Schema(
                name=body["title"], encoding="jsonschema", data=json.dumps(body).encode())
        return schema

    def close(self) -> None:
        try:
            if self.rerun is not None:
                self.rerun.close()
        finally:
            if self.live is not None:
                self.live.close()


def record(out_dir: str | Path, *, fleet: str, scenario_path: str | None,
           connect: list[str] | None = None, zenoh_config_file: str | None = None,
           stop: threading.Event, ready: threading.Event | None = None,
           chunk_size: int = 256 * 1024, flush_interval_s: float = 1.0,
           views: bool = False, rerun_serve: bool = False, rerun_grpc_port: int = 9876,
           foxglove_ws_port: int | None = None,
           foxglove_ws_host: str = "127.0.0.1") -> RecordSummary:
    """Record every sample under ``cpf/<fleet>/**`` into ``out_dir/run.mcap`` until ``stop``.

    ``ready`` is set once the subscriber and then the liveliness token
    ``cpf/<fleet>/alive/recorder`` are declared. A scenario that does not validate raises
    ScenarioError before anything is opened. Returns within about 0.1 s of ``stop`` plus the
    time to finish the file and close the session.

    ``views``: also the Foxglove channels in run.mcap and ``out_dir/run.rrd`` (module
    docstring). ``rerun_serve``: serve the Rerun view on ``rerun_grpc_port`` (all interfaces);
    ``foxglove_ws_port``: a Foxglove WebSocket server on ``foxglove_ws_host:port`` (0: any free
    port). Both servers print their address on stdout and stop before this returns.
    """
    text, resolved, scenario = _scenario_header(scenario_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RECORDING_NAME
    rrd_path = out / RERUN_NAME if views else None
    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put((time.time_ns(), str(sample.key_expr), sample.payload.to_bytes()))

    def on_query(q: zenoh.Query) -> None:
        inbox.put((0, None, q))

    def drain(sink: _Sink, lens: _Views | None, timeout_s: float | None) -> None:
        try:
            item = inbox.get(timeout=timeout_s) if timeout_s else inbox.get_nowait()
            while True:
                t_ns, key, payload = item
                if key is None:
                    try:
                        payload.reply(payload.key_expr, _counts_reply(sink))
                    finally:
                        payload.drop()
                else:
                    kind, vehicle, data, obj = sink.write(t_ns, key, payload)
                    if lens is not None and lens.keep_up(inbox.qsize()):
                        lens.on_record(sink, t_ns, key, kind, vehicle, data, obj)
                item = inbox.get_nowait()
        except queue.Empty:
            return

    lens = None
    if views or rerun_serve or foxglove_ws_port is not None:
        lens = _Views(fleet, scenario, rrd_path=rrd_path, foxglove_channels=views,
                      rerun_grpc_port=rerun_grpc_port if rerun_serve else None,
                      foxglove_ws_port=foxglove_ws_port, foxglove_ws_host=foxglove_ws_host)
    try:
        sink = _Sink(path, fleet, chunk_size)
        try:
            started_ns = time.time_ns()
            sink.header(fleet, scenario_path, text, resolved, started_ns)
            if lens is not None:
                lens.start(sink, started_ns)
                sink.sync(True)     # the paths scene is on disk before anything else
            with open_session(client_config(connect, zenoh_config_file)) as session:
                handles = [session.declare_subscriber(f"cpf/{fleet}/**", on_sample),
                           session.declare_queryable(keys.ctl(fleet, "recorder"), on_query,
                                                     complete=True)]
                handles.append(session.liveliness().declare_token(keys.alive(fleet, "recorder")))
                if ready is not None:
                    ready.set()
                while not stop.is_set():
                    drain(sink, lens, 0.05)
                    if sink.dirty:
                        sink.sync(time.monotonic() - sink.chunk_opened >= flush_interval_s)
                for h in reversed(handles):
                    h.undeclare()
                drain(sink, lens, None)   # what arrived before the subscriber was undeclared
        finally:
            sink.finish()
    finally:
        if lens is not None:
            lens.close()
    return RecordSummary(path, dict(sink.counts), sum(sink.counts.values()),
                         dict(sink.view_counts), rrd_path, lens.skipped if lens else 0)
