"""Replay a recording (``run.mcap``) into Rerun: the same content the recorder's live RerunLog
writes (ground_station.rerun_out), to an .rrd file and/or a gRPC server.

The cpf channels of the file are fed to RerunLog in mission-time order (log_time, ties in file
order); undecodable records and the Foxglove channels are skipped. A file cut short replays what
it holds (read_recording). A file that is empty, missing or not MCAP raises ConfigError.
"""

from __future__ import annotations

import threading
from pathlib import Path

from cpf import keys
from cpf.errors import ConfigError
from ground_station.recorder import VIEW_POSE_HZ, classify
from ground_station.recorder.schemas import typed_message
from ground_station.recording import Recording, read_recording, recording_scenario
from ground_station.rerun_out import RerunLog

REPLAY_NAME = "replay.rrd"


def replay_messages(rec: Recording, fleet: str):
    """(kind, vehicle, message) of every valid cpf message of a recording, in log-time order
    (telemetry typed: ``cpf.wire.Telemetry``; the others decoded objects)."""
    prefix = f"cpf/{fleet}/"
    rows = []
    for order, (topic, msgs) in enumerate(rec.messages.items()):
        if not topic.startswith(prefix):
            continue
        kind, vehicle = classify(fleet, topic)
        times = rec.log_time_ns.get(topic, [])
        for i, (t_ns, m) in enumerate(zip(times, msgs)):
            if m.get("valid") is False:
                continue
            rows.append((t_ns, order, i, kind, vehicle, m))
    rows.sort(key=lambda r: r[:3])
    for _, _, _, kind, vehicle, m in rows:
        yield kind, vehicle, typed_message(kind, m)


def replay(mcap_path: str | Path, *, rrd_out: str | Path | None = None, serve: bool = False,
           grpc_port: int = 9876, stop: threading.Event | None = None) -> Path | None:
    """Write the Rerun view of a recording to ``rrd_out`` (default: ``replay.rrd`` next to the
    recording, unless ``serve`` without ``rrd_out``) and/or serve it over gRPC on ``grpc_port``.

    With ``serve``, the server keeps running after the replay until ``stop`` is set (None: until
    KeyboardInterrupt). Returns the .rrd path written, or None. Raises ConfigError for a file
    that is not a readable recording.
    """
    mcap_path = Path(mcap_path)
    rec = read_recording(mcap_path)
    try:
        scenario = recording_scenario(rec)
    except ConfigError:
        scenario = None
    fleet = rec.fleet or (keys.fleet_name(scenario.name) if scenario is not None else None)
    if fleet is None:
        raise ConfigError(f"recording {mcap_path}: names no fleet and holds no scenario")
    if rrd_out is None and not serve:
        rrd_out = mcap_path.parent / REPLAY_NAME
    rrd_path = Path(rrd_out) if rrd_out is not None else None
    name = f"{fleet} {scenario.name} (replay)" if scenario is not None else f"{fleet} (replay)"
    log = RerunLog(scenario, rrd_path=rrd_path, grpc_port=grpc_port if serve else None,
                   recording_name=name, pose_hz=VIEW_POSE_HZ)
    try:
        for kind, vehicle, m in replay_messages(rec, fleet):
            log.on_message(kind, vehicle, m)
        if serve:
            if rrd_path is not None:
                log.finalize_file()
            print(f"replay: Rerun gRPC server at {log.url}", flush=True)
            waiter = stop if stop is not None else threading.Event()
            try:
                while not waiter.wait(0.2):
                    pass
            except KeyboardInterrupt:
                pass
    finally:
        log.close()
    return rrd_path
