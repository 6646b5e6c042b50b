"""The cpf command's own conventions: --version, usage errors in one line with exit code 2,
SCENARIO in usage, flags without type noise, --seed/--duration/--fleet overrides."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cpf.cli import main

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml"


def test_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        raise SystemExit(main(["--version"]))
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"cpf {version('cpf')}"


@pytest.mark.parametrize("argv, names", [
    (["simulate"], "Missing argument 'SCENARIO'"),
    (["simulate", "x.yaml", "--bogus"], "--bogus"),
    (["gs", "links"], "Missing argument 'OP'"),
    (["gains", "--a1", "x"], "--a1"),
    (["launch", "x.yaml", "--time-scale", "fast"], "--time-scale"),
])
def test_usage_errors_are_one_line_and_exit_2(capsys, argv, names):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cpf: error: ") and names in err, err
    assert "--help" in err and "╭" not in err


def test_help_shows_scenario_and_plain_flags(capsys):
    assert main(["simulate", "--help"]) == 0
    out = capsys.readouterr().out
    usage = out.split("\n", 1)[0]          # typer braces a required argument: {SCENARIO}
    assert usage.startswith("Usage: cpf simulate [OPTIONS]") and "SCENARIO" in usage and "{scenario}" not in out
    assert "<bool>" not in out and "--quiet" in out and "--seed" in out and "--duration" in out
    for command in (["plant"], ["agent"], ["netem"], ["launch"], ["gs", "report"], ["gs", "disturb"]):
        assert main([*command, "--help"]) == 0
        text = capsys.readouterr().out
        head = text.split("\n", 1)[0]
        assert head == head.replace("{scenario}", "").replace("{recording}", ""), head


def test_seed_duration_and_fleet_override_the_scenario(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(PAPER), "--duration", "5", "--seed", "7", "--fleet", "short",
                 "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] == 5.0 and m["scenario"] == "short"
    assert "seed: 7" in (out / "paper.override.yaml").read_text()
    assert main(["simulate", str(PAPER), "--duration", "-5", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "duration_s" in err
