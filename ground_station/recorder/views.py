"""What the recorder derives from the messages it records, besides the recording: Foxglove
channels in the same MCAP file, the Rerun recording (``run.rrd``), the live servers (Rerun gRPC,
Foxglove WebSocket). While the recorder is behind (SHED_BACKLOG samples waiting) it records
first and defers the views: the messages they need wait, in order, and are derived once it has
caught up (CATCH_UP_MESSAGES a pass) and, at the latest, before the file is closed, so every view
covers the whole mission. Only beyond PENDING_MAX_BYTES waiting (a recorder overloaded for long,
e.g. a fast realtime fleet) are views dropped: counted by kind (``dropped``) and written in the
recording's ``cpf.views`` metadata, which the report and metrics.json show. A view that fails is
reported once and skipped.
"""

from __future__ import annotations

import collections
import json
from pathlib import Path

from cpf.scenario import Scenario
from cpf.wire import decode_json
from ground_station.recorder.mcap_file import McapSink
from ground_station.recorder.schemas import channel_schema, schema_of, typed_message

SHED_BACKLOG = 5000
"""Samples waiting beyond which the recorder defers the views (recording first)."""
SHED_RESUME = 500
"""Samples waiting below which it derives the views again (the deferred ones first)."""
CATCH_UP_MESSAGES = 1000
"""Deferred messages whose views the loop derives per pass once it is not behind."""
PENDING_MAX_BYTES = 256_000_000
"""Recorded bytes of the messages whose views wait, beyond which views are dropped (counted):
a lockstep paper run records about 0.5 MB a second of mission."""
VIEW_KINDS = frozenset({"state", "telemetry"})
"""The kinds of message the Foxglove and Rerun views are derived from (the live WebSocket
server streams every kind)."""

VIEW_POSE_HZ = 2.0
"""Vehicle poses in the views (Foxglove channels, Rerun) per second of mission time: enough to
watch a vehicle move, and cheap enough that the views do not slow a lockstep mission (the
recording itself keeps every state)."""


class Views:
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
        self.shedding, self.shed_episodes = False, 0
        self.pending: collections.deque = collections.deque()   # (t_ns, key, kind, vehicle, data, decoded)
        self.pending_bytes = 0
        self.deferred = 0                          # messages whose views were derived late
        self.dropped: collections.Counter = collections.Counter()   # kind -> views dropped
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
        fewer than SHED_RESUME): the views of those messages wait (``defer``)."""
        if self.shedding:
            self.shedding = backlog > SHED_RESUME
        elif backlog > SHED_BACKLOG:
            self.shedding = True
            self.shed_episodes += 1
            if self.shed_episodes == 1:
                print(f"recorder: {backlog} samples waiting: views deferred until it catches up",
                      flush=True)
        return not self.shedding

    @property
    def skipped(self) -> int:
        """Messages recorded whose views were dropped."""
        return sum(self.dropped.values())

    def offer(self, sink: McapSink, t_ns: int, key: str, kind: str, vehicle: int | None,
              data: bytes, obj: dict | None, backlog: int) -> None:
        """One recorded message (``backlog`` samples still waiting behind it): its views now,
        or, while the recorder is behind or earlier views wait, deferred in order."""
        if self.live is None and kind not in VIEW_KINDS:
            return
        if not self.keep_up(backlog) or self.pending:
            if self.pending_bytes + len(data) > PENDING_MAX_BYTES:
                self.dropped[kind] += 1
                return
            self.pending.append((t_ns, key, kind, vehicle, data, obj is not None))
            self.pending_bytes += len(data)
            return
        self.on_record(sink, t_ns, key, kind, vehicle, data, obj)

    def catch_up(self, sink: McapSink, budget: int | None) -> int:
        """Derive the views of up to ``budget`` deferred messages (None: all of them), oldest
        first (the loop calls it once it is not behind). Returns how many."""
        self.shedding = False
        done = 0
        while self.pending and (budget is None or done < budget):
            t_ns, key, kind, vehicle, data, decoded = self.pending.popleft()
            self.pending_bytes -= len(data)
            self.deferred += 1
            done += 1
            self.on_record(sink, t_ns, key, kind, vehicle, data,
                           decode_json(data) if decoded else None)
        return done

    def report(self) -> dict[str, int]:
        """What the recording's ``cpf.views`` metadata says: messages whose views were derived
        late (``deferred``), and the views dropped by kind (``dropped_<kind>``)."""
        return {"deferred": self.deferred,
                **{f"dropped_{kind}": n for kind, n in sorted(self.dropped.items())}}

    def _views(self, sink: McapSink, msgs) -> None:
        for m in msgs:
            if self.write_channels:
                sink.write_view(m)
            if self.live is not None:
                self.live.publish(m.topic, m.schema, m.message_encoding, m.data, m.log_time_ns)

    def start(self, sink: McapSink, t_ns: int) -> None:
        if self.scene is not None:
            self._views(sink, self.scene.start(t_ns))

    def on_record(self, sink: McapSink, t_ns: int, key: str, kind: str, vehicle: int | None,
                  data: bytes, obj: dict | None) -> None:
        """Derive the views of one recorded message. A view that fails is reported once and
        skipped: the recording itself goes on."""
        try:
            if self.live is not None:
                self.live.publish(key, self._json_schema(kind), "json", data, t_ns)
            if obj is None:
                return
            obj = typed_message(kind, obj)
            if self.scene is not None:
                self._views(sink, self.scene.on_message(kind, vehicle, obj, t_ns))
            if self.rerun is not None:
                self.rerun.on_message(kind, vehicle, obj)
        except Exception as exc:  # noqa: BLE001 - the views never stop the recording
            self.failures += 1
            if self.failures == 1:
                print(f"recorder: a view failed on {key} ({type(exc).__name__}: {exc}); "
                      f"messages it fails on are recorded without their views", flush=True)

    def tick(self) -> None:
        """Send what the Rerun view buffers once it is due (the recorder's loop, every pass)."""
        if self.rerun is not None:
            try:
                self.rerun.tick()
            except Exception as exc:  # noqa: BLE001 - the views never stop the recording
                self.failures += 1
                if self.failures == 1:
                    print(f"recorder: the Rerun view failed ({type(exc).__name__}: {exc})",
                          flush=True)

    def _json_schema(self, kind: str):
        schema = self.json_schemas.get(kind)
        if schema is None:
            import foxglove

            body = channel_schema(schema_of(kind))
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
