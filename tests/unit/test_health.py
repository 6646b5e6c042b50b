"""Issue 8, defect 9: a run that degraded says so (metrics' run section, last line, exit code)."""

from __future__ import annotations

from pathlib import Path

from cpf.scenario import load_scenario
from ground_station.health import DEGRADED_EXIT_CODE, run_health, summary_line
from ground_station.recording import Recording

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def _rec(telemetry: dict[int, list[dict]]) -> Recording:
    """A recording of these telemetry messages (each completed into a valid cpf.Telemetry of
    its vehicle: the health reads them typed)."""
    base = {"t_s": 0.0, "gamma": 0.0, "gamma_dot": 0.5, "z": 0.0, "p_ned_m": [0.0, 0.0, 0.0],
            "e_norm_m": 1.0, "heard": []}
    return Recording(path=Path("x.mcap"), fleet="f", scenario_path=None, scenario_text=None,
                     scenario_resolved=None, started_unix=None, schemas={},
                     messages={f"cpf/f/v/{vid}/telemetry": [{**base, "vehicle": vid, **m} for m in msgs]
                               for vid, msgs in telemetry.items()},
                     log_time_ns={}, truncated=False)


def _tel(K, overrun_every=0, late_ms=1.0, rejected=None):
    return [{"k": k, "t_s": 0.1 * k, "overruns": (k // overrun_every if overrun_every else 0),
             "late_ms": late_ms, "rejected": rejected or {}} for k in range(K)]


def test_a_sound_run_is_ok():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    K = int(sc.duration_s * sc.rates.control_hz)
    run = run_health(_rec({v: _tel(K) for v in sc.ids}), sc, "f", K, clock="realtime")
    assert run["degraded"] == [] and run["complete"]
    assert summary_line(run).startswith("cpf launch: run ok (4000/4000 ticks")
    assert DEGRADED_EXIT_CODE not in (0, 1, 2, 3, 130)      # 3: diverged


def test_overruns_partial_coverage_and_lost_processes_degrade_the_run():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    K = int(sc.duration_s * sc.rates.control_hz)
    tel = {1: _tel(K, overrun_every=1, late_ms=8000.0, rejected={"state_future_seq": 3}),
           2: _tel(K), 3: _tel(K // 2)}
    run = run_health(_rec(tel), sc, "f", K // 2, clock="realtime", lost=["agent-3"])
    assert not run["complete"] and run["ticks_covered"] == K // 2
    assert run["vehicles"]["1"]["overrun_fraction"] > 0.9
    assert run["vehicles"]["1"]["late_ms_max"] == 8000.0
    assert run["vehicles"]["1"]["rejected"] == {"state_future_seq": 3}
    assert run["vehicles"]["3"]["ticks_reported"] == K // 2
    text = " | ".join(run["degraded"])
    assert "vehicle 1 overran" in text and "covers 2000 of 4000" in text and "agent-3 lost" in text
    line = summary_line(run)
    assert line.startswith("cpf launch: run DEGRADED") and "8000 ms" in line


def test_the_operators_commands_are_named_in_the_last_line():
    """Issue 25 item 10: an aborted run says so (it is not degraded for it)."""
    sc = load_scenario(SCENARIOS / "paper.yaml")
    K = int(sc.duration_s * sc.rates.control_hz)
    rec = _rec({v: _tel(K) for v in sc.ids})
    for vid in sc.ids:
        rec.messages[f"cpf/f/v/{vid}/event"] = [
            {"event": "abort", "t_s": 20.1 + vid / 10, "vehicle": vid, "what": "tick 201: aborted"}]
    rec.messages["cpf/f/v/2/event"].insert(0, {"event": "hold", "t_s": 5.0, "vehicle": 2,
                                                "what": "tick 50: holding"})
    run = run_health(rec, sc, "f", K, clock="realtime")
    assert run["degraded"] == [] and [e["event"] for e in run["operator"]] == [
        "hold", "abort", "abort", "abort"]
    assert summary_line(run).endswith(
        "; the operator: hold of 2 from t = 5 s, abort of 1, 2, 3 from t = 20.2 s)")
