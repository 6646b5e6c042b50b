"""Scenario files: the paper's is section V exactly; bad ones are refused with key and reason."""

import math
from pathlib import Path

import pytest
import yaml

from cpf.errors import ScenarioError
from cpf.scenario import TemplateRef, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def test_paper_scenario_is_section_V():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    assert sc.ids == (1, 2, 3)
    assert sc.graph.edges == ((1, 2), (2, 3))
    assert (sc.coordination.v_L, sc.coordination.a1, sc.coordination.a2) == (0.5, 1.0, 1.6)
    link = sc.link.default
    assert (link.model, link.period_s, link.down_fraction) == ("periodic", 10.0, 0.75)
    helix = sc.path_templates["helix"]
    assert (helix.radius_m, helix.climb_m, helix.period) == (20.0, 0.05, 400.0)
    assert helix.phase_rad == pytest.approx(-3 * math.pi / 4)
    assert [v.path.offset_m[2] for v in sc.vehicles] == [-10.0, -5.0, 0.0]
    assert all(isinstance(v.path, TemplateRef) for v in sc.vehicles)
    assert [v.initial.p_ned_m for v in sc.vehicles] == [(5, -10, -5), (5, -15, 0), (5, -20, 5)]
    assert sc.duration_s == 400 and sc.rates.substeps == 10


@pytest.mark.parametrize("name", ["paper_noloss", "paper_bernoulli50", "paper_gilbert",
                                  "paper_blackout60"])
def test_variants_extend_the_paper(name):
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    assert sc.ids == (1, 2, 3) and sc.coordination.a2 == 1.6
    assert sc.link.default.model != "periodic"


def _write(tmp_path, mutate):
    raw = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    mutate(raw)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    (tmp_path / "vehicles").mkdir(exist_ok=True)
    return path


@pytest.mark.parametrize("mutate, key, reason", [
    (lambda r: r.update(colour="blue"), "colour", "unknown key"),
    (lambda r: r["coordination"].update(v_L="fast"), "coordination.v_L", "valid number"),
    (lambda r: r["rates"].update(control_hz=-10), "rates.control_hz", "greater than or equal to 0.001"),
    (lambda r: r["graph"].update(edges=[[1, 2], [2, 7]]), "graph.edges", "vehicle 7"),
    (lambda r: r["link"].update(down_fraction=1.5), "link", "less than or equal to 1"),
    (lambda r: r["vehicles"][0]["initial"].update(speed=3), "vehicles.0.initial.speed", "unknown key"),
    (lambda r: r["controller"].update(delta1_m_s=0), "controller.delta1_m_s", "nonzero"),
    (lambda r: r["vehicles"][1].update(id=1), "vehicles", "duplicate ids"),
])
def test_bad_scenarios_name_key_and_reason(tmp_path, mutate, key, reason):
    path = _write(tmp_path, mutate)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert key in message and reason in message and "\n" not in message


def test_unreadable_and_non_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "x.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)


def _extending(tmp_path, **keys) -> Path:
    path = tmp_path / "child.yaml"
    path.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "name": "child", **keys}))
    return path


def test_extends_merges_link_key_by_key(tmp_path):
    """A delay on top of the paper keeps its periodic model (it used to fail on the tag)."""
    sc = load_scenario(_extending(tmp_path, link={"delay": {"fixed_s": 1.0}}))
    assert (sc.link.default.model, sc.link.default.period_s, sc.link.default.phase_s) == ("periodic", 10.0, 2.5)
    assert sc.link.delay.fixed_s == 1.0
    sc = load_scenario(_extending(tmp_path, link={"period_s": 20}))
    assert (sc.link.default.period_s, sc.link.default.down_fraction) == (20.0, 0.75)


def test_extends_with_another_link_model_drops_the_old_parameters_keeps_the_delay(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "name": "base",
                                    "link": {"delay": {"fixed_s": 0.5}}}))
    child = tmp_path / "child2.yaml"
    child.write_text(yaml.safe_dump({"extends": str(base), "name": "c",
                                     "link": {"model": "bernoulli", "loss_prob": 0.3}}))
    sc = load_scenario(child)
    assert sc.link.default.model == "bernoulli" and sc.link.default.loss_prob == 0.3
    assert sc.link.delay.fixed_s == 0.5


def test_extends_merges_nested_coordination_and_replaces_lists(tmp_path):
    sc = load_scenario(_extending(tmp_path, coordination={"transmit": {"mode": "event"}},
                                  graph={"edges": [[1, 3]]}))
    assert (sc.coordination.v_L, sc.coordination.transmit.mode) == (0.5, "event")
    assert sc.graph.edges == ((1, 3),)


def test_lawnmower_references_load_and_are_checked(tmp_path):
    sc = load_scenario(SCENARIOS / "parallel_lawnmowers.yaml")
    assert [v.path.reference_turn_radius_m for v in sc.vehicles] == [15.0] * 3
    raw = yaml.safe_load((SCENARIOS / "parallel_lawnmowers.yaml").read_text())
    raw["vehicles"][2]["path"]["reference_turn_radius_m"] = -15
    raw["vehicle_file"] = str((SCENARIOS.parent / "vehicles" / "sirene.yaml").resolve())
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(ScenarioError, match=r"vehicles\.2\.path.*reference_turn_radius_m.*greater than or equal to 0.001"):
        load_scenario(bad)
