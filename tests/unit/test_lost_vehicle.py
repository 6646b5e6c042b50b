"""Metrics of a run where one vehicle was lost on the way (issue 25 item 5): the vehicles that
ran on are measured to the end, the lost one up to its loss, marked."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.metrics import compute_metrics, coordination_error
from cpf import keys
from cpf.scenario import load_scenario
from ground_station.recording import Recording, lost_vehicles, series_from_recording

ROOT = Path(__file__).resolve().parents[2]
K, LOST_AT = 100, 30          # ticks of the survivors; vehicle 3's telemetry ends at tick 30


def _telemetry(vid: int, k: int) -> dict:
    offset = 5.0 if vid == 3 else 0.0      # vehicle 3 far from the others while it lasts
    return {"vehicle": vid, "k": k, "t_s": 0.1 * k, "gamma": 0.01 * k + offset,
            "gamma_dot": 0.1, "z": 0.0, "p_ned_m": [5.0, -10.0 - 5 * vid, 0.0],
            "e_body_m": [1.0 + vid, 0.0, 0.0], "e_norm_m": 1.0 + vid, "u_cmd": [0.0, 0.0, 0.0],
            "heard": [j for j in (1, 2, 3) if j != vid and (j != 3 or k < LOST_AT)]}


def _recording(fleet: str) -> Recording:
    messages = {keys.telemetry(fleet, vid): [_telemetry(vid, k)
                                             for k in range(LOST_AT if vid == 3 else K)]
                for vid in (1, 2, 3)}
    return Recording(path=Path("synthetic.mcap"), fleet=fleet, scenario_path=None,
                     scenario_text=None, scenario_resolved=None, started_unix=None, schemas={},
                     messages=messages, log_time_ns={t: [] for t in messages}, truncated=False)


def test_the_others_are_measured_to_the_end_and_the_lost_one_up_to_its_loss():
    sc = load_scenario(ROOT / "deploy" / "scenarios" / "paper.yaml")
    notes: list[str] = []
    ts = series_from_recording(_recording(keys.fleet_name(sc.name)), scenario=sc, notes=notes)
    assert ts.t_s.size == K                                  # not LOST_AT: the others ran on
    assert np.isfinite(ts.gamma[:, :2]).all()
    assert np.isfinite(ts.gamma[:LOST_AT, 2]).all() and np.isnan(ts.gamma[LOST_AT:, 2]).all()
    assert ts.lost_at() == {2: LOST_AT} and ts.known_ticks.tolist() == [K, K, LOST_AT]
    assert any("vehicle 3 lost at tick 30 (t = 3 s)" in n for n in notes), notes
    assert ts.connected[LOST_AT:].all()          # 1 and 2 hear each other: their graph is up
    m = compute_metrics(ts, lambda_c=None, lambda_d=None)
    assert m["coordination_error"] is not None and m["coordination_error"] < 1e-9   # 1 and 2
    assert m["duration_s"] == K * 0.1 and m["lost"] == {"3": LOST_AT / 10}
    v3 = m["vehicles"]["3"]
    assert v3["lost_at_s"] == LOST_AT / 10 and v3["e_norm_final"] == 4.0 and v3["e_norm"] == 4.0
    assert "lost_at_s" not in m["vehicles"]["1"] and m["vehicles"]["1"]["e_norm_final"] == 2.0
    assert math.isfinite(m["speed_error"])
    gamma = np.array(ts.gamma)
    gamma[-1, 0] = np.nan                      # a NaN of the data is not a loss
    assert coordination_error(gamma, ts.known_ticks) is None


def test_known_ticks_survive_the_file(tmp_path):
    from cpf.timeseries import MissionSeries

    sc = load_scenario(ROOT / "deploy" / "scenarios" / "paper.yaml")
    ts = series_from_recording(_recording(keys.fleet_name(sc.name)), scenario=sc)
    back = MissionSeries.load(ts.save(tmp_path / "ts.npz"))
    assert back.lost_at() == {2: LOST_AT}


def test_a_run_that_ends_early_for_all_loses_no_vehicle():
    ticks = [{k: None for k in range(n)} for n in (50, 50, 50)]
    assert lost_vehicles((1, 2, 3), ticks, 100) == {}
    gap = [{k: None for k in range(100) if k != 10}, {k: None for k in range(100)},
           {k: None for k in range(5)}]        # 1 has a gap, then goes on: not lost; 3 is
    assert lost_vehicles((1, 2, 3), gap, 100) == {3: 5}
