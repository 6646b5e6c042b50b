"""A mission's outputs for ``cpf simulate`` and ``cpf launch``: metrics.json
(analysis.metrics.mission_metrics), timeseries.npz and the figures, as ``ground_station.outputs``
defines them (``cpf gs report`` writes the same through it)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from analysis.lag import expected_lag_m
from analysis.metrics import mission_metrics
from cpf.timeseries import MissionSeries
from ground_station.outputs import draw_here, mission_figure_jobs, write_metrics
from vehicle_agent.envelope import Divergence

if TYPE_CHECKING:
    from mission.figure_worker import FigureWorker
    from mission.simulate import MissionSetup


def write_outputs(setup: MissionSetup, ts: MissionSeries, out_dir: Path,
                  diverged: Divergence | None = None, refused: dict | None = None,
                  extra: dict | None = None, figures: FigureWorker | None = None) -> dict:
    """metrics.json, timeseries.npz, trajectories.png, errors.png in out_dir; returns metrics.
    ``refused``: packets the wire could not carry, per vehicle; ``extra``: keys added to
    metrics.json (the launcher's ``run`` section); ``figures``: a worker started before the
    mission that draws the figures (``mission.figure_worker``), else they are drawn here."""
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = mission_figure_jobs(ts, out_dir, expected_lag_m(setup.scenario, setup.params))
    if figures is not None:
        figures.start(jobs)                 # drawn in the worker while the rest is written
    ts.save(out_dir / "timeseries.npz")       # first: kept if the metrics' solver is stopped
    metrics = mission_metrics(ts, setup.scenario, setup.params,
                              None if diverged is None else diverged.as_dict())
    if refused:
        metrics["packets_refused"] = {str(v): r for v, r in refused.items()}
    metrics.update(extra or {})
    write_metrics(metrics, out_dir / "metrics.json")
    if figures is not None:
        figures.finish()
    else:
        draw_here(jobs)
    return metrics
