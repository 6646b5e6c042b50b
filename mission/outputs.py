"""``cpf simulate``: run a scenario in-process and write the time series, metrics and figures."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpf.checks import make_out_dir
from cpf.scenario import Scenario, load_scenario
from cpf.timeseries import MissionSeries
from ground_station.figures import plot_errors, plot_trajectories
from ground_station.gains import mission_certificate
from ground_station.metrics import compute_metrics
from mission.simulate import MissionSetup, run_mission
from vehicle_agent.envelope import Divergence
from vehicle_agent.mission_setup import expected_lag_m


def expected_e_norm_m(setup: MissionSetup) -> float:
    """Steady-state ‖e‖ ≈ ‖M δ‖ / k_e [m] (controller note)."""
    return expected_lag_m(setup.scenario, setup.params)


def write_outputs(setup: MissionSetup, ts: MissionSeries, out_dir: Path,
                  diverged: Divergence | None = None, refused: dict | None = None,
                  extra: dict | None = None) -> dict:
    """metrics.json, timeseries.npz, trajectories.png, errors.png in out_dir; returns metrics.
    ``extra``: keys added to metrics.json (the launcher's ``run`` section)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    sc = setup.scenario
    back = mission_certificate(setup.edges, sc.coordination.a1, sc.coordination.a2,
                               ids=sc.ids).backing()
    metrics = compute_metrics(ts, lambda_c=back and back[1], lambda_d=back and back[2],
                              certificate=back and back[0],
                              e_norm_expected_m=expected_e_norm_m(setup),
                              diverged=None if diverged is None else diverged.as_dict())
    metrics.update(coordination_config(sc))
    if refused:
        metrics["packets_refused"] = {str(v): r for v, r in refused.items()}
    metrics.update(extra or {})
    ts.save(out_dir / "timeseries.npz")
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_trajectories(ts, out_dir / "trajectories.png")
    plot_errors(ts, out_dir / "errors.png", e_expected_m=metrics["e_norm_expected"])
    return metrics


def coordination_config(sc: Scenario) -> dict:
    """How the fleet coordinated (for metrics.json and the report): estimator, transmit mode."""
    tx = sc.coordination.transmit
    return {"estimator": sc.coordination.estimator, "transmit": tx.model_dump()
            if tx.mode == "event" else {"mode": "periodic"}}


def simulate(scenario_path: str | Path, out_dir: str | Path,
             progress: Callable[[int, int], None] | None = None) -> dict:
    """Validate, run and write a mission; raises ConfigError before running on bad input.
    A mission that diverges still writes everything up to the divergence (``metrics["diverged"]``)."""
    setup = MissionSetup.build(load_scenario(scenario_path))
    make_out_dir(out_dir)                    # --out is usable, before the mission runs
    outcome = run_mission(setup, progress)
    return write_outputs(setup, outcome.series, Path(out_dir), outcome.diverged, outcome.refused)
