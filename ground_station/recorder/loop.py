"""``cpf gs record``: the recorder's loop. Every sample under ``cpf/<fleet>/**`` waits in
Zenoh's FIFO channel (bounded: ``Intake``) until the owner thread writes it into the MCAP file
(``McapSink``) and, with views, feeds it to the views (``Views``); queries on
``cpf/<fleet>/ctl/recorder`` are answered from the same thread, after the puts before them.
"""

from __future__ import annotations

import collections
import json
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from cpf.clock import MONOTONIC, unix_ns
from cpf import keys
from cpf.errors import ScenarioError
from cpf.proc import settle_heap, tame_malloc
from cpf.scenario import Scenario, load_scenario
from cpf.jsonmsg import from_obj, to_obj
from cpf.wire import Telemetry, VehicleEvent, encode_json, max_payload_bytes
from cpf.zbus import open_client
from ground_station.alarms import AlarmRules, AlarmState, Liveliness
from ground_station.alarms import step as alarm_step
from ground_station.recorder.mcap_file import RECORDING_NAME, RERUN_NAME, McapSink
from ground_station.recorder.views import CATCH_UP_MESSAGES, SHED_RESUME, Views

INTAKE_SAMPLES = 20_000
"""Samples the intake channel holds (``Intake``): 2-4 s of a paper fleet in realtime at x20."""
PASS_SAMPLES = INTAKE_SAMPLES
"""Samples the loop takes per pass before it answers queries and flushes (those still to write
in a pass are the backlog by which the views shed: ``Views.keep_up``)."""
POLL_S = 0.005
"""How long the loop sleeps after a pass that found fewer than IDLE_PASS samples [s]: the
samples of a paper fleet then come in dozens a pass, not one by one."""
IDLE_PASS = 64
KEY_BYTES_PER_S = 8e6
"""The sustained bytes a second the recorder takes on one key (``Intake``): a lockstep paper
run's busiest key carries about 0.3 MB/s, a 50-vehicle ring's link events about 1 MB/s."""
KEY_BURST_BYTES = 32e6
MALLOC_ARENAS = 2
"""glibc malloc arenas of the recorder (``cpf.proc.tame_malloc``): its samples are allocated on
Zenoh's threads and freed on the loop. 1.8 million soak messages fed to a recorder
process at 30,000/s: RSS +4-5 % with glibc's defaults (8 arenas: +5.3 %), +0.9 % with two arenas
and a fixed mmap threshold."""


LIVELINESS_SAMPLES = 4096
"""Liveliness changes waiting for the loop (for the alarms)."""


def _take_liveliness(subscriber) -> list[Liveliness]:
    """The liveliness changes waiting on ``subscriber`` (None: none watched)."""
    out = []
    while subscriber is not None and (sample := subscriber.try_recv()) is not None:
        out.append(Liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))
    return out


@dataclass(frozen=True)
class RecordSummary:
    path: Path
    messages_by_channel: dict[str, int]
    total: int
    views_by_channel: dict[str, int] = field(default_factory=dict)   # Foxglove channels
    rrd_path: Path | None = None
    views_skipped: int = 0          # messages recorded whose views were dropped (Views.dropped)
    dropped: dict[str, int] = field(default_factory=dict)   # samples not recorded, by reason


class Intake:
    """What the recorder takes in while its loop writes. Zenoh's own thread puts every sample
    under ``cpf/<fleet>/**`` in a FIFO channel (``zenoh.handlers.FifoChannel``: no Python, no
    GIL on that path) of INTAKE_SAMPLES; the loop takes them out in passes of at most PASS_SAMPLES
    and drops (counted) the payloads larger than their key kind allows
    (``cpf.wire.max_payload_bytes``), those of vehicles the scenario does not have, and those
    beyond a key's byte rate (``KEY_BYTES_PER_S``). While the channel is full Zenoh stops reading the
    recorder's link, so the router holds the publishers (congestion control BLOCK): a recorder
    that falls that far behind slows the fleet rather than losing what it published."""

    def __init__(self, subscriber, vehicles=None, clock=MONOTONIC) -> None:
        self._subscriber = subscriber
        self.vehicles = None if vehicles is None else {int(v) for v in vehicles}
        self._clock = clock
        self._budget: dict[str, list[float]] = {}      # key -> [bytes left, last refill time]
        self.dropped: collections.Counter = collections.Counter()

    def _admit(self, key: str, size: int) -> str | None:
        """Why a sample of ``size`` bytes on ``key`` is not recorded, or None: a vehicle the
        scenario does not have, or more than KEY_BYTES_PER_S on one key (a token bucket of
        KEY_BURST_BYTES: a forger flooding valid messages gets that much, not the disk)."""
        if self.vehicles is not None:
            parsed = keys.parse(key)
            if parsed is not None and any(v is not None and v not in self.vehicles
                                          for v in (parsed.vehicle, parsed.src, parsed.dst)):
                return "unknown_vehicle"
        now = self._clock.now()
        bucket = self._budget.get(key)
        if bucket is None:
            bucket = self._budget[key] = [KEY_BURST_BYTES, now]
        bucket[0] = min(KEY_BURST_BYTES, bucket[0] + (now - bucket[1]) * KEY_BYTES_PER_S)
        bucket[1] = now
        if size > bucket[0]:
            return "key_rate"
        bucket[0] -= size
        return None

    def take(self) -> list[tuple[int, str, bytes]]:
        """(receive time [ns since the Unix epoch: the router's timestamp, else now], key,
        payload) of the samples waiting, at most PASS_SAMPLES, oldest first."""
        out = []
        try_recv = self._subscriber.try_recv
        while len(out) < PASS_SAMPLES:
            sample = try_recv()
            if sample is None:
                break
            key = str(sample.key_expr)
            payload = sample.payload
            if len(payload) > max_payload_bytes(key):
                self.dropped["oversize"] += 1
                continue
            refused = self._admit(key, len(payload))
            if refused is not None:
                self.dropped[refused] += 1
                continue
            stamp = sample.timestamp
            out.append((stamp.get_time_as_ntp64().as_nanos() if stamp is not None else unix_ns(),
                        key, payload.to_bytes()))
        return out

    def snapshot(self) -> dict[str, int]:
        return dict(self.dropped)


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


class AlarmWatch:
    """The recorder's alarms (``ground_station.alarms``): every telemetry and vehicle event it
    records, and every liveliness change of the fleet, through the evaluator; each alarm raised
    or cleared is written on ``keys.alarms`` (owner thread only)."""

    def __init__(self, rules: AlarmRules, fleet: str) -> None:
        self.rules, self.fleet = rules, fleet
        self.state = AlarmState()
        self.topic = keys.alarms(fleet)

    def observe(self, sink: McapSink, obs) -> None:
        self.state, events = alarm_step(self.rules, self.state, obs)
        for event in events:
            sink.write(unix_ns(), self.topic, encode_json(to_obj(event)))

    def on_record(self, sink: McapSink, kind: str, obj: dict | None) -> None:
        """A message just recorded (its kind and decoded object: checked against its class)."""
        if obj is None:
            return
        if kind == "telemetry":
            self.observe(sink, from_obj(Telemetry, obj))
        elif kind == "event":
            self.observe(sink, from_obj(VehicleEvent, obj))


def _query_op(q: zenoh.Query) -> str | None:
    """The ``op`` of a query to ctl/recorder (None: a plain counts query)."""
    try:
        body = json.loads(q.payload.to_bytes()) if q.payload else None
    except ValueError:
        return None
    return body.get("op") if isinstance(body, dict) else None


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
           foxglove_ws_host: str = "127.0.0.1",
           alarm_rules: AlarmRules | None = None) -> RecordSummary:
    """Record every sample under ``cpf/<fleet>/**`` into ``out_dir/run.mcap`` until ``stop``.

    ``ready`` is set once the subscriber and then the liveliness token
    ``cpf/<fleet>/alive/recorder`` are declared. A scenario that does not validate raises
    ScenarioError before anything is opened. Returns within about 0.1 s of ``stop`` plus the
    time to finish the file and close the session.

    ``views``: also the Foxglove channels in run.mcap and ``out_dir/run.rrd`` (module
    docstring). ``rerun_serve``: serve the Rerun view on ``rerun_grpc_port`` (all interfaces);
    ``foxglove_ws_port``: a Foxglove WebSocket server on ``foxglove_ws_host:port`` (0: any free
    port). Both servers print their address on stdout and stop before this returns.

    ``alarm_rules``: the alarms evaluated on what is recorded (``AlarmWatch``; the fleet's
    liveliness changes too), written on ``keys.alarms``; a query ``{"op": "alarm_rules"}`` on
    ctl/recorder is answered with them (``cpf gs status`` evaluates the same ones).
    """
    text, resolved, scenario = _scenario_header(scenario_path)
    tame_malloc(MALLOC_ARENAS)        # before the session's threads allocate
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RECORDING_NAME
    rrd_path = out / RERUN_NAME if views else None
    queries: queue.SimpleQueue = queue.SimpleQueue()
    intake: Intake | None = None

    def on_query(q: zenoh.Query) -> None:
        queries.put(q)

    held: list[zenoh.Query] = []       # queries waiting for the puts that came before them
    alarms = AlarmWatch(alarm_rules, fleet) if alarm_rules is not None and alarm_rules.enabled else None
    liveliness = None                  # the fleet's liveliness changes (for the alarms)
    rules_reply = json.dumps({"alarm_rules": alarm_rules.to_dict() if alarm_rules else None}).encode()

    def drain(sink: McapSink, lens: Views | None) -> int:
        """One pass: the samples waiting (written, then their views), then the queries that had
        come before the pass began, once the pass has emptied the channel: Zenoh puts a sample
        in the channel before it hands over a query that came after it, so each is answered
        after the puts before it. Returns the samples taken."""
        while True:
            try:
                held.append(queries.get_nowait())
            except queue.Empty:
                break
        changes = _take_liveliness(liveliness)   # before the samples: those came first
        batch = intake.take()
        waiting = len(batch)
        for t_ns, key, payload in batch:
            waiting -= 1
            if alarms is not None and key == alarms.topic:
                sink.dropped["reserved_key"] += 1       # the recorder's own alarms only
                continue
            written = sink.write(t_ns, key, payload)
            if written is None:
                continue
            if alarms is not None:
                alarms.on_record(sink, written[0], written[3])
            if lens is not None:
                kind, vehicle, data, obj, log_ns = written
                lens.offer(sink, log_ns, key, kind, vehicle, data, obj, waiting)
        for change in changes:
            alarms.observe(sink, change)
        if len(batch) < PASS_SAMPLES:          # the channel was emptied after they came
            while held:
                q = held.pop(0)
                try:
                    q.reply(q.key_expr, rules_reply if _query_op(q) == "alarm_rules"
                            else _counts_reply(sink, intake))
                finally:
                    q.drop()
        return len(batch)

    lens = None
    if views or rerun_serve or foxglove_ws_port is not None:
        lens = Views(fleet, scenario, rrd_path=rrd_path, foxglove_channels=views,
                      rerun_grpc_port=rerun_grpc_port if rerun_serve else None,
                      foxglove_ws_port=foxglove_ws_port, foxglove_ws_host=foxglove_ws_host)
    try:
        sink = McapSink(path, fleet, chunk_size)
        try:
            started_ns = unix_ns()
            sink.header(fleet, scenario_path, text, resolved, started_ns)
            if lens is not None:
                lens.start(sink, started_ns)
                sink.sync(True)     # the paths scene is on disk before anything else
            with open_client(connect, zenoh_config_file, stop=stop) as session:
                subscriber = session.declare_subscriber(
                    f"cpf/{fleet}/**", zenoh.handlers.FifoChannel(INTAKE_SAMPLES))
                intake = Intake(subscriber, None if scenario is None else scenario.ids)
                handles = [subscriber, session.declare_queryable(
                    keys.ctl(fleet, "recorder"), on_query, complete=True)]
                handles.append(session.liveliness().declare_token(keys.alive(fleet, "recorder")))
                if alarms is not None:
                    liveliness = session.liveliness().declare_subscriber(
                        keys.alive(fleet, "**"), zenoh.handlers.FifoChannel(LIVELINESS_SAMPLES),
                        history=True)
                    handles.insert(1, liveliness)
                settle_heap()       # set up: the loop's collections skip all of it
                if ready is not None:
                    ready.set()
                while not stop.is_set():
                    taken = drain(sink, lens)
                    if lens is not None and taken < SHED_RESUME:    # caught up: the views too
                        lens.catch_up(sink, CATCH_UP_MESSAGES)
                    if taken < IDLE_PASS and not (lens is not None and lens.pending):
                        stop.wait(POLL_S)       # nearly idle: let samples gather
                    if lens is not None:
                        lens.tick()
                    if sink.dirty:
                        sink.sync(MONOTONIC.now() - sink.chunk_opened >= flush_interval_s)
                for h in reversed(handles[1:]):     # the token, the queryable (the liveliness)
                    h.undeclare()
                liveliness = None
                while drain(sink, lens) == PASS_SAMPLES:   # what arrived before the stop
                    pass
                subscriber.undeclare()       # (its channel goes with it)
                if lens is not None:
                    if lens.pending:
                        print(f"recorder: deriving the views of {len(lens.pending)} deferred "
                              f"messages", flush=True)
                    lens.catch_up(sink, None)   # every view covers the whole mission
        finally:
            if intake is not None:
                sink.dropped.update(intake.dropped)
            sink.finish(views=lens.report() if lens is not None else None)
    finally:
        if lens is not None:
            lens.close()
    if sink.dropped:
        print(f"recorder: dropped (not recorded): {dict(sink.dropped)}", flush=True)
    return RecordSummary(path, dict(sink.counts), sum(sink.counts.values()),
                         dict(sink.view_counts), rrd_path, lens.skipped if lens else 0,
                         dict(sink.dropped))
