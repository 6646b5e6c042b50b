"""Path parameters: a formation on concentric arcs normalised to one reference radius, or on
parallel lawnmowers normalised to one reference pattern, keeps its shape (equal gammas are equal
angles, or the same fraction of the same leg); without it, equal gammas are equal arc lengths
and the formation shears."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from cpf.scenario import load_scenario
from mission.simulate import MissionSetup, run_mission

from .conftest import SCENARIOS


def _angles_deg(ts) -> np.ndarray:
    p = np.asarray(ts.p_ned_m)
    return np.degrees(np.unwrap(np.arctan2(p[:, :, 1], p[:, :, 0]), axis=0))


def _without_references(scenario: Path, tmp_path: Path, keys: tuple[str, ...]) -> Path:
    """The scenario with the given path keys removed from every vehicle (plain arc length)."""
    raw = yaml.safe_load(scenario.read_text())
    for v in raw["vehicles"]:
        for key in keys:
            del v["path"][key]
    raw["vehicle_file"] = str((SCENARIOS.parent / "vehicles" / "sirene.yaml").resolve())
    out = tmp_path / f"plain_{scenario.name}"
    out.write_text(yaml.safe_dump(raw))
    return out


def test_concentric_arcs_with_a_reference_radius_do_not_shear(tmp_path):
    ts = run_mission(MissionSetup.build(load_scenario(SCENARIOS / "concentric_arcs.yaml"))).series
    a = _angles_deg(ts)
    rel = a - a[:, 1:2]                             # angles relative to the middle vehicle
    t = np.asarray(ts.t_s)
    settled = t > 150
    assert np.ptp(rel[settled], axis=0).max() < 1e-2          # constant: the line abreast holds
    # what stays is the along-track lag |M delta|/k_e = 2.36 m, an angle of 2.36 m / r each
    lag = np.degrees(2.3615 / np.array([20.0, 25.0, 30.0]))
    assert np.allclose(rel[-1], -(lag - lag[1]), atol=0.02)

    sheared = _without_references(SCENARIOS / "concentric_arcs.yaml", tmp_path,
                                  ("reference_radius_m",))
    a2 = _angles_deg(run_mission(MissionSetup.build(load_scenario(sheared))).series)
    rel2 = a2 - a2[:, 1:2]
    assert abs(rel2[-1, 0] - rel2[1000, 0]) > 10.0             # arc lengths: the inner one runs ahead


def test_parallel_lawnmowers_with_a_reference_pattern_stay_abreast(tmp_path):
    """Turn radii 10, 15, 20 m, reference turn 15 m: back on the southbound leg the three are
    abreast (equal North) within centimetres, through the turn on one radial line up to the
    along-track lag |M delta|/k_e = 2.36 m (an angle of 2.36 m / r each). With plain arc
    length the wider turns fall back pi (r_j - r_i): 15.7 m between neighbours."""
    scenario = SCENARIOS / "parallel_lawnmowers.yaml"
    ts = run_mission(MissionSetup.build(load_scenario(scenario))).series
    p, t = np.asarray(ts.p_ned_m), np.asarray(ts.t_s)
    leg1 = t > 340                                  # past the turn's transient, on leg 1
    assert np.abs(p[leg1, :, 0] - p[leg1, 1:2, 0]).max() < 0.05
    k = np.searchsorted(t, 200.0)                    # mid-turn, about the centre (40, 20)
    bearing = np.degrees(np.arctan2(p[k, :, 1] - 20.0, p[k, :, 0] - 40.0))
    lag = np.degrees(2.3615 / np.array([10.0, 15.0, 20.0]))
    assert np.allclose(bearing - bearing[1], -(lag - lag[1]), atol=0.2)

    plain = _without_references(scenario, tmp_path,
                                ("reference_leg_length_m", "reference_turn_radius_m"))
    p2, t2 = np.asarray(run_mission(MissionSetup.build(load_scenario(plain))).series.p_ned_m), t
    south = p2[(t2 > 340) & (t2 < 365), :, 0]     # the 10 m turner starts its 2nd turn at 371 s
    np.testing.assert_allclose(south[:, 2] - south[:, 1], np.pi * 5.0, atol=0.1)   # sheared
    np.testing.assert_allclose(south[:, 1] - south[:, 0], np.pi * 5.0, atol=0.1)
