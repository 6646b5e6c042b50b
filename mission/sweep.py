"""``cpf sweep delay``: coordination against a fixed acoustic delay, one curve per estimator.

Runs the scenario in-process (``mission.simulate.run_mission``) for every (estimator, delay)
pair, with ``link.delay.fixed_s`` = the delay and ``coordination.estimator`` = the estimator,
everything else as the file says (use a scenario whose links are always up, e.g.
``deploy/scenarios/paper_noloss.yaml``, to see the delay alone). Writes:

- ``DIR/delay_sweep.json``: one row per run: estimator, delay_s, coordination_error (max
  |gamma_i - gamma_j| over the last 25 %), diverged (t_s, vehicle, what, or null);
- ``DIR/delay_sweep.png``: coordination error (log) against delay, one curve per estimator,
  diverged runs marked at the top, and the air time of the 31-byte packet at 80, 256 and 1000
  bit/s marked (8 * 31 bytes / bit rate: 3.1, 0.97, 0.25 s).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from cpf.scenario import _merge, _read_raw, parse_scenario
from cpf.wire import PACKET_SIZE
from vehicle_agent.neighbours import ESTIMATORS

MARKED_BIT_RATES_BPS = (80.0, 256.0, 1000.0)
DEFAULT_DELAYS_S = tuple(float(d) for d in np.arange(0.0, 8.01, 0.5))


def sweep_scenario(path: str | Path, estimator: str, delay_s: float):
    """The scenario at ``path`` with the given estimator and fixed delay (validated)."""
    path = Path(path).resolve()
    raw = _merge(_read_raw(path), {"coordination": {"estimator": estimator},
                                   "link": {"delay": {"fixed_s": float(delay_s)}}})
    return parse_scenario(raw, source=str(path), base_dir=path.parent)


def _run_one(args: tuple[str, str, float]) -> dict:
    from analysis.metrics import coordination_error
    from mission.simulate import MissionSetup, run_mission

    path, estimator, delay_s = args
    outcome = run_mission(MissionSetup.build(sweep_scenario(path, estimator, delay_s)))
    return {"estimator": estimator, "delay_s": delay_s,
            "coordination_error": coordination_error(outcome.series.gamma),
            "diverged": None if outcome.diverged is None else outcome.diverged.as_dict()}


def delay_sweep(scenario_path: str | Path, out_dir: str | Path, *,
                delays_s=DEFAULT_DELAYS_S, estimators=ESTIMATORS, workers: int | None = None) -> list[dict]:
    """Run the sweep, write the JSON and the figure; returns the rows."""
    for e in estimators:
        sweep_scenario(scenario_path, e, 0.0)          # refuse a bad file or estimator first
    for d in delays_s:
        if not (np.isfinite(d) and d >= 0):
            raise ValueError(f"--delays: {d}: a delay must be a finite number of seconds >= 0")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(str(scenario_path), e, float(d)) for e in estimators for d in delays_s]
    with ProcessPoolExecutor(max_workers=workers or min(len(jobs), os.cpu_count() or 1)) as pool:
        rows = list(pool.map(_run_one, jobs))
    (out_dir / "delay_sweep.json").write_text(json.dumps(rows, indent=1) + "\n")
    name = sweep_scenario(scenario_path, estimators[0], 0.0).name
    plot_delay_sweep(rows, out_dir / "delay_sweep.png", title=f"Coordination against delay — {name}")
    return rows


def plot_delay_sweep(rows: list[dict], path: Path, title: str) -> Path:
    from ground_station.figures import save_figure

    return save_figure(delay_sweep_figure(rows, title), path)


def delay_sweep_figure(rows: list[dict], title: str):
    """Coordination error against delay per estimator, the air times marked; the legend sits
    beside the axes so that it hides no air-time label."""
    from ground_station.figures import new_figure

    fig = new_figure((9.5, 5.0))
    fig.set_layout_engine("constrained")
    ax = fig.subplots()
    finite = [r["coordination_error"] for r in rows if r["coordination_error"] and not r["diverged"]]
    top = max(finite + [1.0]) * 10
    floor = 1e-15
    for n, est in enumerate(dict.fromkeys(r["estimator"] for r in rows)):
        mine = [r for r in rows if r["estimator"] == est]
        ok = [r for r in mine if not r["diverged"]]
        bad = [r for r in mine if r["diverged"]]
        ax.plot([r["delay_s"] for r in ok], [max(r["coordination_error"], floor) for r in ok],
                marker="o", ms=4, color=f"C{n}", label=est)
        if bad:
            ax.plot([r["delay_s"] for r in bad], [top] * len(bad), ls="none", marker="x", ms=8,
                    color=f"C{n}", label=f"{est}: diverged")
    for bps in MARKED_BIT_RATES_BPS:
        air = 8.0 * PACKET_SIZE / bps
        ax.axvline(air, color="0.5", ls="--", lw=0.8)
        ax.text(air, 0.02, f" air time at {bps:g} bit/s", rotation=90, fontsize="small",
                color="0.35", transform=ax.get_xaxis_transform(), va="bottom")
    ax.set_yscale("log")
    ax.set_xlabel("fixed acoustic delay [s]")
    ax.set_ylabel("coordination error, last 25 % (max |γ_i − γ_j|) [-]")
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig
