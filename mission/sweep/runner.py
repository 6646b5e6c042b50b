"""What a worker does with a chunk of runs: each run's scenario validated, its mission run in
this process (``mission.simulate.run_mission``) and its metrics computed as ``cpf simulate``
computes them (``analysis.metrics.mission_metrics``, no figures, nothing written); one row each.

A chunk is a list of runs that share the sweep's base scenario; ``run_chunk`` runs them one
after the other today. (A chunk whose runs share a shape, vehicle count, rates and duration, is
also the unit a stacked-fleet runner would take whole: ``run_chunk`` is the one seam.)

A row (a flat dict, every value a bool, int, float, str or None): ``run``, ``point``,
``replicate``, ``seed``, the varied values as ``vary.<dotted key>`` (lists and mappings as JSON
text), every metrics.json key flattened with dots (``vehicles.1.e_norm``, ``diverged.t_s``;
lists as JSON text), ``alpha_hat`` (= alpha_measured), ``T0_s`` (= T0_measured [s]),
``decay_rate_per_s`` (= decay_rate_measured [1/s]), ``wall_time_s`` (the run's mission and
metrics [s]), ``status`` (``ok``, ``diverged``, ``error``) and ``error`` (the message of a run
that raised, else None). A run that raises does not stop its chunk.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

from mission.sweep.spec import Run, scenario_raw

# columns every row has, whatever the metrics hold (the dataset's fixed part)
VARY_PREFIX = "vary."        # a varied key's column: vary.link.loss_prob (never a metric's name)
RUN_COLUMNS = ("run", "point", "replicate", "seed", "status", "error", "wall_time_s",
               "alpha_hat", "T0_s", "decay_rate_per_s")


@dataclass(frozen=True)
class Chunk:
    """Runs sent to a worker as one task: the base scenario document (with its directory, to
    resolve relative files) and the runs."""

    base_raw: dict
    base_dir: str
    runs: tuple[Run, ...]


def run_chunk(chunk: Chunk) -> list[dict]:
    """One row per run of the chunk, in its order (a run that raises is an ``error`` row)."""
    return [run_one(chunk.base_raw, chunk.base_dir, run) for run in chunk.runs]


def run_one(base_raw: dict, base_dir: str, run: Run) -> dict:
    """Run one mission of a sweep; its row (see the module docstring)."""
    from analysis.metrics import mission_metrics
    from cpf.scenario import parse_scenario
    from mission.simulate import MissionSetup, run_mission

    row: dict[str, Any] = {"run": run.index, "point": run.point, "replicate": run.replicate,
                           "seed": run.seed}
    row.update({VARY_PREFIX + k: cell(v) for k, v in run.values.items()})
    t0 = time.perf_counter()
    try:
        scenario = parse_scenario(scenario_raw(base_raw, run.values, run.seed),
                                  source=f"run {run.index}", base_dir=base_dir)
        setup = MissionSetup.build(scenario)
        outcome = run_mission(setup)
        diverged = None if outcome.diverged is None else outcome.diverged.as_dict()
        metrics = mission_metrics(outcome.series, setup.scenario, setup.params, diverged)
        if outcome.refused:
            metrics["packets_refused"] = {str(v): r for v, r in outcome.refused.items()}
    except Exception as exc:            # the run's failure is its row; the sweep goes on
        row.update({"status": "error", "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
                    "wall_time_s": time.perf_counter() - t0, "alpha_hat": None, "T0_s": None,
                    "decay_rate_per_s": None})
        return row
    row.update(flatten(metrics))
    row.update({"status": "diverged" if diverged else "ok", "error": None,
                "wall_time_s": time.perf_counter() - t0,
                "alpha_hat": metrics["alpha_measured"], "T0_s": metrics["T0_measured"],
                "decay_rate_per_s": metrics["decay_rate_measured"]})
    return row


def cell(value: Any) -> Any:
    """A value as a dataset cell: scalars as they are, lists and mappings as JSON text."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, sort_keys=True)


def flatten(metrics: dict, prefix: str = "") -> dict:
    """metrics.json's keys flattened with dots: ``{"vehicles": {"1": {"e_norm": x}}}`` ->
    ``{"vehicles.1.e_norm": x}``; a None mapping (``diverged`` of a run that did not) stays
    one column ``diverged`` = None beside ``diverged.t_s`` etc. of the runs that did."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = cell(value)
    return out
