"""``cpf simulate``: run a scenario in-process and write the time series, metrics and figures."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpf.checks import make_out_dir
from cpf.scenario import load_scenario
from cpf.timeseries import MissionSeries
from ground_station.figures import plot_errors, plot_trajectories
from ground_station.gains import certify
from ground_station.metrics import compute_metrics
from mission.simulate import MissionSetup, run


def expected_e_norm_m(setup: MissionSetup) -> float:
    """Steady-state ‖e‖ ≈ ‖M δ‖ / k_e [m] (controller note)."""
    c = setup.scenario.controller
    return float(np.abs(setup.params.M_kg[0] * c.delta1_m_s) / c.k_e)


def write_outputs(setup: MissionSetup, ts: MissionSeries, out_dir: Path,
                  extra: dict | None = None) -> dict:
    """metrics.json, timeseries.npz, trajectories.png, errors.png in out_dir; returns metrics.
    ``extra``: keys added to metrics.json (the launcher's ``run`` section)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    sc = setup.scenario
    cert = certify(setup.edges, sc.coordination.a1, sc.coordination.a2, ids=sc.ids)
    metrics = compute_metrics(ts, lambda_c=cert.eq14.lambda_c, lambda_d=cert.eq14.lambda_d,
                              e_norm_expected_m=expected_e_norm_m(setup))
    metrics.update(extra or {})
    ts.save(out_dir / "timeseries.npz")
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_trajectories(ts, out_dir / "trajectories.png")
    plot_errors(ts, out_dir / "errors.png")
    return metrics


def simulate(scenario_path: str | Path, out_dir: str | Path,
             progress: Callable[[int, int], None] | None = None) -> dict:
    """Validate, run and write a mission; raises ConfigError before running on bad input."""
    setup = MissionSetup.build(load_scenario(scenario_path))
    make_out_dir(out_dir)                    # --out is usable, before the mission runs
    ts = run(setup, progress)
    return write_outputs(setup, ts, Path(out_dir))
