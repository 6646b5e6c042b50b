"""What the recorder derives from the messages it records, besides the recording: Foxglove
channels in the same MCAP file, the Rerun recording (``run.rrd``), the live servers (Rerun gRPC,
Foxglove WebSocket). Best effort: while the recorder is behind (SHED_BACKLOG samples waiting) it
records without deriving them, and a view that fails is reported once and skipped.
"""

from __future__ import annotations

import json
from pathlib import Path

from cpf.scenario import Scenario
from ground_station.recorder.mcap_file import McapSink
from ground_station.recorder.schemas import channel_schema, schema_of, typed_message

SHED_BACKLOG = 5000
"""Samples waiting beyond which the recorder skips the views (recording first)."""
SHED_RESUME = 500
"""Samples waiting below which it derives the views again."""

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
