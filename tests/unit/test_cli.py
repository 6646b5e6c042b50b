"""The CLI is a thin shell: numbers from the typed functions, one-line errors with exit code 2."""

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cli import app

runner = CliRunner()
SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def test_gains_prints_the_papers_numbers():
    res = runner.invoke(app, ["gains", "--edges", "1-2,2-3", "--a1", "1", "--a2", "1.6",
                              "--alpha", "0.75"])
    assert res.exit_code == 0, res.output
    assert "lambda_c = 0.984" in res.output and "lambda_d = 0.117" in res.output
    assert "Lemma 4 holds" in res.output


def test_gains_json_and_lmi_certify_at_least_as_much():
    res = runner.invoke(app, ["gains", "--edges", "1-2,2-3", "--a1", "1", "--a2", "1.6",
                              "--alpha", "0.75", "--lmi", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["lmi"]["lemma4_bound"] >= data["eq14"]["lemma4_bound"] - 1e-6
    # before solving: the size of the full set (4 link subsets of 5 x 5 blocks), then progress
    first, *solves = res.stderr.splitlines()
    assert first.startswith("LMIs (13) over all 4 link subsets: 4 blocks of 5 x 5")
    assert len(solves) == data["lmi"]["n_solves"] and solves[-1].startswith(
        f"  solve {data['lmi']['n_solves']} (at most 198)")


@pytest.mark.parametrize("args, needle", [
    (["--edges", "1-2,3-4", "--a1", "1", "--a2", "1.6"], "disconnected"),
    (["--edges", "1-2,2-3", "--a1", "0", "--a2", "1.6"], "a1"),
    (["--edges", "1-2,2-3", "--a1", "1", "--a2", "-1"], "a2"),
    (["--edges", "1-x", "--a1", "1", "--a2", "1"], "1-x"),
])
def test_gains_refuses_bad_input_in_one_line(args, needle):
    res = runner.invoke(app, ["gains", *args])
    assert res.exit_code == 2
    err = res.stderr.strip()
    assert needle in err and len(err.splitlines()) == 1


def _bad(tmp_path, mutate):
    raw = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    raw["vehicle_file"] = str(SCENARIOS.parent / "vehicles" / "sirene.yaml")
    mutate(raw)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("mutate, needle", [
    (lambda r: r.update(speed=1), "speed: unknown key"),
    (lambda r: r["coordination"].update(a1="one"), "coordination.a1"),
    (lambda r: r["rates"].update(plant_hz=-1), "rates.plant_hz"),
    (lambda r: r["graph"].update(edges=[[1, 4]]), "vehicle 4"),
    # delta too small for the non-singularity condition: refused with the numbers
    (lambda r: r["controller"].update(delta1_m_s=-0.05), "controller.delta1_m_s"),
])
def test_simulate_refuses_bad_scenarios_before_running(tmp_path, mutate, needle):
    out = tmp_path / "out"
    res = runner.invoke(app, ["simulate", str(_bad(tmp_path, mutate)), "--out", str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()
