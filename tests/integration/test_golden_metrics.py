"""The numbers of every scenario stay what they were: ``cpf simulate``'s metrics of each
scenario in deploy/scenarios (and of a few variants: seconds of delay, a divergence,
event-triggered transmission, disturbances) equal those recorded at commit e5a499f, before the
fleet step and the schedulers replaced the two copies of the vehicle tick, to 1e-9
(tests/data/golden/README.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from analysis.metrics import mission_metrics
from cpf.scenario import load_scenario
from mission.simulate import MissionSetup, run_mission

from .conftest import ROOT, SCENARIOS

GOLDEN = ROOT / "tests" / "data" / "golden"
TOL = 1e-9


def assert_metrics_equal(got, want, where: str = "") -> None:
    """Every key of ``want`` in ``got``, numbers to TOL (absolute, or relative above 1)."""
    if isinstance(want, dict):
        assert isinstance(got, dict), f"{where}: {got!r} is not an object"
        assert set(got) >= set(want), f"{where}: missing {sorted(set(want) - set(got))}"
        for key, value in want.items():
            assert_metrics_equal(got[key], value, f"{where}.{key}")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert isinstance(got, (int, float)) and not isinstance(got, bool), f"{where}: {got!r}"
        assert math.isclose(got, want, rel_tol=TOL, abs_tol=TOL), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: {got!r} != {want!r}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_metrics_equal(g, w, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def simulated_metrics(scenario_path: Path) -> dict:
    setup = MissionSetup.build(load_scenario(scenario_path))
    outcome = run_mission(setup)
    return mission_metrics(outcome.series, setup.scenario, setup.params,
                           None if outcome.diverged is None else outcome.diverged.as_dict())


CASES = sorted([(p.stem, SCENARIOS / f"{p.stem}.yaml", p) for p in GOLDEN.glob("*.json")
                if not p.stem.startswith("variant_")]
               + [(p.stem, GOLDEN / "variants" / f"{p.stem[len('variant_'):]}.yaml", p)
                  for p in GOLDEN.glob("variant_*.json")])


# The rings of 10 to 50 vehicles (400 s) came with the fleet-scale work, based on e5a499f too:
# their numbers are those of that code (e46ac9e), over 30 s only (a full ring50 takes a minute).
SHORT_ONLY = sorted(p.stem for p in (GOLDEN / "short30").glob("ring*.json")
                    if not (GOLDEN / f"{p.stem}.json").exists())


def test_every_scenario_has_its_numbers():
    assert {p.stem for p in SCENARIOS.glob("*.yaml")} <= {c[0] for c in CASES} | set(SHORT_ONLY)


@pytest.mark.parametrize("name", SHORT_ONLY)
def test_simulate_of_30_s_gives_the_numbers_of_before(name, tmp_path):
    import yaml

    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    raw["duration_s"] = 30
    vehicle_file = raw.get("vehicle_file")
    if vehicle_file is not None and not Path(vehicle_file).is_absolute():
        raw["vehicle_file"] = str((SCENARIOS / vehicle_file).resolve())
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(yaml.safe_dump(raw))
    want = json.loads((GOLDEN / "short30" / f"{name}.json").read_text())
    assert_metrics_equal(simulated_metrics(scenario), want, name)


@pytest.mark.parametrize("name,scenario,golden", CASES, ids=[c[0] for c in CASES])
def test_simulate_gives_the_numbers_of_before(name, scenario, golden):
    assert_metrics_equal(simulated_metrics(scenario), json.loads(golden.read_text()), name)


def test_the_comparison_can_fail():
    want = json.loads((GOLDEN / "paper.json").read_text())
    got = json.loads(json.dumps(want))
    got["vehicles"]["2"]["e_norm"] *= 1 + 1e-7
    with pytest.raises(AssertionError, match="vehicles.2.e_norm"):
        assert_metrics_equal(got, want)
