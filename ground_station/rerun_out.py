"""The Rerun view of a run (``RerunLog``), fed the decoded cpf messages one by one, live by the
recorder or from a recording by ground_station.replay.

Entities (timeline ``mission_time``, a duration in seconds: the t_s of each message)::

    world                       ViewCoordinates RIGHT_HAND_Z_DOWN (NED: x North, y East, z Down)
    world/paths/<id>            LineStrips3D, static: the desired path (foxglove_out.path_polylines)
    world/vehicles/<id>         Transform3D per plant state (at most pose_hz per second of
                                mission time, foxglove_out.PoseDecimator): p_ned_m, q_wxyz
                                ({B} -> {I})
    world/vehicles/<id>/hull    Boxes3D, static: a display box in {B} (foxglove_out.HULL_SIZE_M)
    world/trails/<id>           Points3D with each pose (the default blueprint's 3-D view shows
                                every time up to the cursor, so the points draw the trail)
    plots/gamma_diff/<i>-<j>    Scalars: gamma_i - gamma_j at tick k, per graph edge (i < j) [-]
    plots/e_norm/<id>           Scalars: |e_i| [m] from the agent's telemetry
    plots/link/<i>-<j>          Scalars: 1 if edge i-j was up at tick k, else 0

The scalar series and the poses are buffered and sent as columns (``rr.send_columns``: one
call per entity for up to SERIES_BATCH_ROWS rows instead of one ``rr.log`` per row, a third of
the recorder's time before), at the latest ``flush_tick_s`` of wall time after the last send
(``tick``, which the recorder also calls while no message comes) and on ``flush``/``close``.
The log_time / log_tick timelines are off, so the same messages give the same content live and
in a replay. A file sink writes chunks as they are batched (about every ``flush_tick_s``), so a
killed process leaves a readable prefix (``rerun rrd verify --check-footers false``); ``close``
flushes and writes the footer (then ``rerun rrd verify`` passes).
"""

from __future__ import annotations

import socket
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cpf.clock import MONOTONIC
from cpf.errors import ConfigError
from ground_station.foxglove_out import (HULL_SIZE_M, EdgeTracker, PoseDecimator, path_polylines,
                                         state_pose, vehicle_rgb)

TIMELINE = "mission_time"
SERIES_BATCH_ROWS = 4096
"""Scalar rows buffered before they are sent (flush_tick_s bounds how long one waits)."""
APPLICATION_ID = "cpf"


def _rgb8(rgb) -> list[int]:
    return [int(round(255 * c)) for c in rgb]


def default_blueprint() -> rrb.Blueprint:
    """3-D world on the left (trails: all times up to the cursor), the three plots on the right."""
    trail = rr.VisibleTimeRange(TIMELINE, start=rr.TimeRangeBoundary.infinite(),
                                end=rr.TimeRangeBoundary.cursor_relative())
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="world", name="fleet (NED)", time_ranges=[trail]),
        rrb.Vertical(rrb.TimeSeriesView(origin="plots/gamma_diff", name="gamma_i - gamma_j"),
                     rrb.TimeSeriesView(origin="plots/e_norm", name="|e_i| [m]"),
                     rrb.TimeSeriesView(origin="plots/link", name="link up (1/0)")),
        column_shares=[3, 2]))


def _time_column(times_s: list[float]) -> rr.TimeColumn:
    """The mission_time column of rows at times_s [s], in ns rounded as
    ``rr.set_time(duration=t_s)`` rounds."""
    ns = np.rint(np.asarray(times_s) * 1e9).astype(np.int64).astype("timedelta64[ns]")
    return rr.TimeColumn(TIMELINE, duration=ns)


def _check_port_free(port: int) -> None:
    """ConfigError if the gRPC port cannot be bound (the Rerun SDK only logs that, later)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
        except OSError as exc:
            raise ConfigError(f"Rerun gRPC port {port}: cannot listen ({exc.strerror})") from None


class RerunLog:
    """One Rerun recording of a run, to an .rrd file and/or a gRPC server (owner thread only).

    ``scenario`` (cpf.scenario.Scenario or None) gives the paths, the vehicles and the graph;
    without it only poses, trails and |e_i| are logged. ``grpc_port``: serve on it (all
    interfaces); ``url`` is then the address a viewer opens (``rerun URL``). ``pose_hz``: poses
    kept per vehicle per second of mission time (default: the scenario's control rate).
    """

    def __init__(self, scenario=None, *, rrd_path: str | Path | None = None,
                 grpc_port: int | None = None, recording_name: str | None = None,
                 flush_tick_s: float = 0.5, pose_hz: float | None = None) -> None:
        if rrd_path is None and grpc_port is None:
            raise ValueError("RerunLog needs an rrd_path, a grpc_port or both")
        self.scenario = scenario
        self.decimator = PoseDecimator.for_scenario(scenario, pose_hz)
        self.rrd_path = Path(rrd_path) if rrd_path is not None else None
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(),
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=flush_tick_s))
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        sinks = []
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd_path)))
        self.url: str | None = None
        if grpc_port is not None:
            _check_port_free(int(grpc_port))
            server = rr.GrpcServerSink(port=int(grpc_port))
            self.url = server.uri
            sinks.append(server)
        self.rec.set_sinks(*sinks, default_blueprint=default_blueprint())
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self.index: dict[int, int] = {}
        self.edges = EdgeTracker.for_scenario(scenario) if scenario is not None else None
        self.closed = False
        self.flush_tick_s = flush_tick_s
        self._series: dict[str, tuple[list[float], list[float]]] = {}   # entity -> (t_s, value)
        self._poses: dict[int, tuple[list, list, list]] = {}    # vehicle -> (t_s, p, q_xyzw)
        self._buffered, self._sent_at = 0, MONOTONIC.now()
        self._static()

    def _static(self) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
        if self.scenario is None:
            return
        self.index = {vid: i for i, vid in enumerate(self.scenario.ids)}
        for vid, pts in path_polylines(self.scenario).items():
            self._vehicle_static(vid)
            rec.log(f"world/paths/{vid}", rr.LineStrips3D([pts], colors=[self._color(vid)],
                                                         radii=0.1), static=True)
        for i, j in self.edges.edges:
            rec.log(f"plots/gamma_diff/{i}-{j}", rr.SeriesLines(names=f"gamma_{i} - gamma_{j}"),
                    static=True)
            rec.log(f"plots/link/{i}-{j}", rr.SeriesLines(names=f"link {i}-{j}"), static=True)

    def _color(self, vid: int) -> list[int]:
        if vid not in self.index:
            self.index[vid] = len(self.index)
        return _rgb8(vehicle_rgb(self.index[vid]))

    def _vehicle_static(self, vid: int) -> None:
        color = self._color(vid)
        half = [h / 2 for h in HULL_SIZE_M]
        self.rec.log(f"world/vehicles/{vid}/hull", rr.Boxes3D(half_sizes=[half], colors=[color],
                                                             labels=[str(vid)]), static=True)
        self.rec.log(f"plots/e_norm/{vid}", rr.SeriesLines(names=f"|e_{vid}|", colors=[color]),
                     static=True)

    def on_message(self, kind: str, vehicle: int | None, obj: dict) -> None:
        """Log what one decoded cpf message (recorder.to_message) says; others are ignored."""
        rec = self.rec
        if kind == "state" and vehicle is not None:
            pose = state_pose(obj)
            t_s = obj.get("t_s")
            if pose is None or not isinstance(t_s, (int, float)):
                return
            if self.decimator.accept(vehicle, float(t_s)) is None:
                return
            if vehicle not in self.index:
                self._vehicle_static(vehicle)
            p, q_xyzw = pose
            times, positions, quaternions = self._poses.setdefault(vehicle, ([], [], []))
            times.append(float(t_s))
            positions.append(p)
            quaternions.append(q_xyzw)
            self._buffered += 1
            self.tick()
        elif kind == "telemetry" and vehicle is not None:
            t_s, e = obj.get("t_s"), obj.get("e_norm_m")
            if not isinstance(t_s, (int, float)):
                return
            if vehicle not in self.index:
                self._vehicle_static(vehicle)
            if isinstance(e, (int, float)):
                self._scalar(f"plots/e_norm/{vehicle}", float(t_s), float(e))
            if self.edges is not None:
                for s in self.edges.on_telemetry(obj):
                    i, j = s.edge
                    self._scalar(f"plots/gamma_diff/{i}-{j}", s.t_s, s.gamma_diff)
                    self._scalar(f"plots/link/{i}-{j}", s.t_s, 1.0 if s.up else 0.0)
            self.tick()

    def tick(self) -> None:
        """Send what is buffered once SERIES_BATCH_ROWS rows wait or flush_tick_s of wall time
        has passed since the last send (the recorder calls this also when no message comes)."""
        if self._buffered and (self._buffered >= SERIES_BATCH_ROWS
                               or MONOTONIC.now() - self._sent_at >= self.flush_tick_s):
            self.flush_series()

    def _scalar(self, entity: str, t_s: float, value: float) -> None:
        times, values = self._series.setdefault(entity, ([], []))
        times.append(t_s)
        values.append(value)
        self._buffered += 1

    def flush_series(self) -> None:
        """Send the buffered rows: scalars, one column batch per entity; poses, one batch per
        vehicle for its transform and one for its trail (a point per row)."""
        for entity, (times, values) in self._series.items():
            if times:
                self.rec.send_columns(entity, indexes=[_time_column(times)],
                                      columns=rr.Scalars.columns(scalars=np.asarray(values)))
        for vehicle, (times, positions, quaternions) in self._poses.items():
            n = len(times)
            if not n:
                continue
            index = [_time_column(times)]
            p = np.asarray(positions, dtype=np.float32)
            self.rec.send_columns(f"world/vehicles/{vehicle}", indexes=index,
                                  columns=rr.Transform3D.columns(
                                      translation=p, quaternion=np.asarray(quaternions, dtype=np.float32)))
            self.rec.send_columns(f"world/trails/{vehicle}", indexes=index,
                                  columns=rr.Points3D.columns(
                                      positions=p, radii=np.full(n, 0.15, dtype=np.float32),
                                      colors=np.tile(np.array(self._color(vehicle), dtype=np.uint8), (n, 1))))
        self._series.clear()
        self._poses.clear()
        self._buffered, self._sent_at = 0, MONOTONIC.now()

    def finalize_file(self) -> None:
        """Flush and write the .rrd footer now; a gRPC server, if any, keeps serving."""
        import rerun_bindings

        self.flush_series()
        self.rec.flush(timeout_sec=10.0)
        rerun_bindings.finalize_deferred_sinks(recording=self.rec.to_native())

    def close(self) -> None:
        """Flush, finalize the file (footer) and stop the server; idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self.flush_series()
            self.rec.flush(timeout_sec=10.0)
        finally:
            self.rec.disconnect()

