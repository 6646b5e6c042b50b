"""``cpf gs record``: the recorder's loop. Every sample under ``cpf/<fleet>/**`` is taken in
by the Zenoh callback (bounded: ``Intake``), written by the owner thread into the MCAP file
(``McapSink``) and, with views, fed to the views (``Views``); queries on
``cpf/<fleet>/ctl/recorder`` are answered from the same thread, after the puts before them.
"""

from __future__ import annotations

import collections
import json
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from cpf import keys
from cpf.errors import ScenarioError
from cpf.proc import limit_malloc_arenas
from cpf.scenario import Scenario, load_scenario
from cpf.wire import max_payload_bytes
from cpf.zbus import open_client
from ground_station.recorder.mcap_file import RECORDING_NAME, RERUN_NAME, McapSink
from ground_station.recorder.views import Views

MAX_BACKLOG_BYTES = 64 * 1024**2
"""Payload bytes waiting to be written beyond which new samples are dropped (counted)."""
MAX_BACKLOG_MESSAGES = 200_000
"""Samples waiting to be written beyond which new samples are dropped (counted)."""
MALLOC_ARENAS = 2
"""glibc malloc arenas of the recorder (``cpf.proc.limit_malloc_arenas``): its payloads are
allocated on Zenoh's callback thread and freed on the loop; with one arena per thread its RSS
grew 2-4 % in 30 min of a x20 soak, with two 0.3 %."""


@dataclass(frozen=True)
class RecordSummary:
    path: Path
    messages_by_channel: dict[str, int]
    total: int
    views_by_channel: dict[str, int] = field(default_factory=dict)   # Foxglove channels
    rrd_path: Path | None = None
    views_skipped: int = 0          # messages recorded without their views (recorder behind)
    dropped: dict[str, int] = field(default_factory=dict)   # samples not recorded, by reason


class Intake:
    """What the recorder takes in while its loop writes: payloads up to their key kind's size
    (``cpf.wire.max_payload_bytes``), and at most MAX_BACKLOG_BYTES / MAX_BACKLOG_MESSAGES
    waiting. The rest is dropped and counted, so a flood bounds the recorder's memory and never
    blocks the Zenoh callback (hence never the publishers)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.pending_bytes = 0
        self.pending = 0
        self.dropped: collections.Counter = collections.Counter()

    def admit(self, key: str, size: int) -> bool:
        with self._lock:
            if size > max_payload_bytes(key):
                self.dropped["oversize"] += 1
                return False
            if self.pending >= MAX_BACKLOG_MESSAGES or self.pending_bytes + size > MAX_BACKLOG_BYTES:
                self.dropped["backlog"] += 1
                return False
            self.pending += 1
            self.pending_bytes += size
            return True

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.dropped)

    def release(self, size: int) -> None:
        with self._lock:
            self.pending -= 1
            self.pending_bytes -= size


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


def _counts_reply(sink: McapSink, intake: Intake | None = None) -> bytes:
    dropped = collections.Counter(sink.dropped)
    if intake is not None:
        dropped.update(intake.snapshot())
    return json.dumps({"total": sum(sink.counts.values()),
                       "messages_by_channel": dict(sink.counts),
                       "views_total": sum(sink.view_counts.values()),
                       "dropped": dict(dropped)}).encode()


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
    limit_malloc_arenas(MALLOC_ARENAS)        # before the session's threads allocate
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RECORDING_NAME
    rrd_path = out / RERUN_NAME if views else None
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    intake = Intake()

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if intake.admit(key, len(sample.payload)):
            inbox.put((time.time_ns(), key, sample.payload.to_bytes()))

    def on_query(q: zenoh.Query) -> None:
        inbox.put((0, None, q))

    def drain(sink: McapSink, lens: Views | None, timeout_s: float | None) -> None:
        try:
            item = inbox.get(timeout=timeout_s) if timeout_s else inbox.get_nowait()
            while True:
                t_ns, key, payload = item
                if key is None:
                    try:
                        payload.reply(payload.key_expr, _counts_reply(sink, intake))
                    finally:
                        payload.drop()
                else:
                    intake.release(len(payload))
                    written = sink.write(t_ns, key, payload)
                    if written is not None and lens is not None and lens.keep_up(inbox.qsize()):
                        kind, vehicle, data, obj, log_ns = written
                        lens.on_record(sink, log_ns, key, kind, vehicle, data, obj)
                item = inbox.get_nowait()
        except queue.Empty:
            return

    lens = None
    if views or rerun_serve or foxglove_ws_port is not None:
        lens = Views(fleet, scenario, rrd_path=rrd_path, foxglove_channels=views,
                      rerun_grpc_port=rerun_grpc_port if rerun_serve else None,
                      foxglove_ws_port=foxglove_ws_port, foxglove_ws_host=foxglove_ws_host)
    try:
        sink = McapSink(path, fleet, chunk_size)
        try:
            started_ns = time.time_ns()
            sink.header(fleet, scenario_path, text, resolved, started_ns)
            if lens is not None:
                lens.start(sink, started_ns)
                sink.sync(True)     # the paths scene is on disk before anything else
            with open_client(connect, zenoh_config_file, stop=stop) as session:
                handles = [session.declare_subscriber(f"cpf/{fleet}/**", on_sample),
                           session.declare_queryable(keys.ctl(fleet, "recorder"), on_query,
                                                     complete=True)]
                handles.append(session.liveliness().declare_token(keys.alive(fleet, "recorder")))
                if ready is not None:
                    ready.set()
                while not stop.is_set():
                    drain(sink, lens, 0.05)
                    if lens is not None:
                        lens.tick()
                    if sink.dirty:
                        sink.sync(time.monotonic() - sink.chunk_opened >= flush_interval_s)
                for h in reversed(handles):
                    h.undeclare()
                drain(sink, lens, None)   # what arrived before the subscriber was undeclared
        finally:
            sink.dropped.update(intake.dropped)
            sink.finish()
    finally:
        if lens is not None:
            lens.close()
    if sink.dropped:
        print(f"recorder: dropped (not recorded): {dict(sink.dropped)}", flush=True)
    return RecordSummary(path, dict(sink.counts), sum(sink.counts.values()),
                         dict(sink.view_counts), rrd_path, lens.skipped if lens else 0,
                         dict(sink.dropped))
