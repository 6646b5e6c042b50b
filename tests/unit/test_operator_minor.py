"""Issue 25 item 9, the minor ones: timing.png's panel (c) on a lockstep run, the delay
sweep's legend against its air-time labels, disturbance numbers in words, ``gs disturb 1
tornado``, the report's event log grouping the link model's edge changes, and scenario files
naming their vehicle file relative to themselves."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from cpf.errors import ScenarioError
from ground_station.disturb import build_disturbance
from ground_station.operator_figures import group_edge_changes, spec_words, timing_figure
from cpf.wire import ESTIMATORS
from mission.sweep.report import DELAY_KEY, ESTIMATOR_KEY, MARKED_BIT_RATES_BPS, delay_sweep_figure
from mission.sweep.runner import VARY_PREFIX

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def _timing() -> dict:
    return {"ages": {1: {"2": [(0.0, 0.1), (1.0, 0.2)]}}, "latency": [(0.5, 0.3)],
            "late": {1: [(0.0, 1.5), (1.0, 2.0)]}, "overruns": {1: [(0.0, 0), (1.0, 1)]}}


def test_timing_panel_c_says_what_a_lockstep_run_has():
    fig = timing_figure(_timing(), "paper", "lockstep")
    panel = fig.axes[2]
    assert "realtime" not in panel.get_title() and not panel.lines
    assert any("lockstep" in t.get_text() for t in panel.texts)
    fig = timing_figure(_timing(), "paper", "realtime")
    assert "realtime" not in fig.axes[2].get_title() and fig.axes[2].lines


def test_the_delay_sweep_legend_hides_no_air_time_label():
    def row(est, d, error, status):
        return {VARY_PREFIX + ESTIMATOR_KEY: est, VARY_PREFIX + DELAY_KEY: d,
                "coordination_error": error, "status": status}

    rows = [row(est, d, 1e-3 * (1 + d), "ok") for est in ESTIMATORS for d in (0.0, 1.0, 2.0, 3.0, 4.0)]
    rows += [row(est, 4.5, None, "diverged")
             for est in ESTIMATORS]   # delays 0 .. 4.5: the 80 bit/s line near the right
    fig = delay_sweep_figure(rows, "sweep")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent(renderer)
    labels = [t for t in ax.texts if "bit/s" in t.get_text()]
    assert len(labels) == len(MARKED_BIT_RATES_BPS)
    for t in labels:
        assert not legend.overlaps(t.get_window_extent(renderer)), t.get_text()


def test_disturbance_numbers_read_as_an_operator_reads_them():
    words = spec_words({"t_s": 232.4425458908081, "vehicle": 1, "impulse_ned_n_s": [0.0, 300.0, 0.0],
                        "end_s": None})
    assert words == "t_s=232.4, vehicle=1, impulse_ned_n_s=[0, 300, 0]"


def test_an_unknown_disturbance_type_is_named_with_the_choices():
    with pytest.raises(ScenarioError) as err:
        build_disturbance(1, "tornado", [])
    assert str(err.value) == ("gs disturb tornado: type: 'tornado' is not one of "
                              "current, thrust_loss, push")


def test_the_event_log_groups_the_link_models_edge_changes():
    operator = [{"t_s": t, "what": f"link control: op {n}"} for n, t in enumerate((10.0, 50.0, 90.0))]
    operator += [{"t_s": 120.0, "what": "agent 2 lost (no telemetry)"}, {"t_s": None, "what": "live"}]
    edges = [{"t_s": 2.0 * n, "what": f"edge {e} {'down' if n % 2 == 0 else 'up'}"}
             for e in ("1-2", "2-3") for n in range(80)]
    edges.append({"t_s": 33.0, "what": "edge 1-3 down"})
    rows = group_edge_changes(sorted(operator[:-1] + edges, key=lambda e: e["t_s"]) + operator[-1:])
    assert len(rows) == 5 + 3
    assert {"t_s": 0.0, "what": "edge 1-2: down 40, up 40 times until t = 158 s "
                                "(the link model's changes)"} in rows
    assert {"t_s": 33.0, "what": "edge 1-3 down"} in rows
    assert all(e in rows for e in operator)
    assert rows[0]["t_s"] is None and [r["t_s"] for r in rows[1:]] == sorted(r["t_s"] for r in rows[1:])


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_name_their_vehicle_file_relative_to_themselves(path):
    raw = yaml.safe_load(path.read_text())
    vf = raw.get("vehicle_file")
    if vf is not None:
        assert not Path(vf).is_absolute(), vf
        assert (path.parent / vf).is_file()
