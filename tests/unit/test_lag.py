"""The PF law's designed along-track lag (analysis/lag.py): ‖M δ‖ / k_e."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.lag import designed_lag_m, expected_lag_m
from cpf.scenario import load_scenario
from cpf.vehicle import load_vehicle_file

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def test_paper_mission_lag_is_the_controller_note_value():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    params = load_vehicle_file(sc.vehicle_path)
    lag = expected_lag_m(sc, params)
    assert lag == pytest.approx(2.364, abs=1e-3)        # controller note
    assert lag == abs(params.M_kg[0] * sc.controller.delta1_m_s) / sc.controller.k_e


def test_lag_scales_with_delta_and_against_k_e():
    assert designed_lag_m(4000.0, -0.5, 800.0) == 2.5
    assert designed_lag_m(4000.0, 0.5, 800.0) == 2.5     # a lead is as far as a lag
    assert designed_lag_m(4000.0, -1.0, 800.0) == 2 * designed_lag_m(4000.0, -0.5, 800.0)
    assert designed_lag_m(4000.0, -0.5, 1600.0) == 0.5 * designed_lag_m(4000.0, -0.5, 800.0)
