"""What every run's outputs are, defined once: the files a mission writes (``MISSION_FILES``),
metrics.json's form (``write_metrics``) and the figures drawn for every mission
(``mission_figure_jobs``). ``mission.outputs.write_outputs`` (``cpf simulate``, ``cpf launch``)
and ``ground_station.report.make_report`` (``cpf gs report``, which adds its own figures) both
write through these."""

from __future__ import annotations

import json
from pathlib import Path

from cpf.timeseries import MissionSeries

MISSION_FILES = ("metrics.json", "timeseries.npz", "trajectories.png", "errors.png")


def write_metrics(metrics: dict, path: Path) -> Path:
    """metrics.json: the metrics as indented JSON, one trailing newline."""
    path.write_text(json.dumps(metrics, indent=2) + "\n")
    return path


def mission_figure_jobs(ts: MissionSeries, out_dir: Path, e_expected_m: float | None) -> list:
    """The figures of every mission as jobs ``(plot function name of ground_station.figures,
    series, path, kwargs)`` (``mission.figure_worker`` draws them in a worker, or here)."""
    return [("plot_errors", ts, out_dir / "errors.png", {"e_expected_m": e_expected_m}),
            ("plot_trajectories", ts, out_dir / "trajectories.png", {})]


def draw_here(jobs) -> list[Path]:
    """Draw the jobs in this process, one after the other (no worker); the paths written."""
    import ground_station.figures as figures

    return [Path(getattr(figures, name)(ts, path, **kw)) for name, ts, path, kw in jobs]
