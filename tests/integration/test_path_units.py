"""Path parameters: a formation on concentric arcs normalised to one reference radius keeps its
shape (equal gammas are equal angles); without it, equal gammas are equal arc lengths and the
formation shears."""

from __future__ import annotations

import numpy as np
import yaml

from cpf.scenario import load_scenario
from mission.simulate import MissionSetup, run_mission

from .conftest import SCENARIOS


def _angles_deg(ts) -> np.ndarray:
    p = np.asarray(ts.p_ned_m)
    return np.degrees(np.unwrap(np.arctan2(p[:, :, 1], p[:, :, 0]), axis=0))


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

    raw = yaml.safe_load((SCENARIOS / "concentric_arcs.yaml").read_text())
    for v in raw["vehicles"]:
        del v["path"]["reference_radius_m"]
    raw["vehicle_file"] = str((SCENARIOS.parent / "vehicles" / "sirene.yaml").resolve())
    sheared = tmp_path / "sheared.yaml"
    sheared.write_text(yaml.safe_dump(raw))
    a2 = _angles_deg(run_mission(MissionSetup.build(load_scenario(sheared))).series)
    rel2 = a2 - a2[:, 1:2]
    assert abs(rel2[-1, 0] - rel2[1000, 0]) > 10.0             # arc lengths: the inner one runs ahead
