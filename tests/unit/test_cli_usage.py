"""The cpf command's own conventions: --version, usage errors in one line with exit code 2,
SCENARIO in usage, flags without type noise, --seed/--duration/--fleet overrides."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import main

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
    usage = out.split("\n", 1)[0]
    assert usage == "Usage: cpf simulate [OPTIONS] SCENARIO"        # not typer's {SCENARIO}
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


COMMANDS = [["simulate"], ["gains"], ["router"], ["plant"], ["agent"], ["netem"], ["launch"],
            ["channel"], ["sweep", "run"], ["sweep", "report"], ["secure", "init"], ["gs", "record"],
            ["gs", "replay"], ["gs", "status"], ["gs", "layout"], ["gs", "disturb"],
            ["gs", "links"], ["gs", "report"]]


def _help(capsys, command: list[str]) -> str:
    assert main([*command, "--help"]) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_usage_names_arguments_without_braces(capsys, command):
    usage = _help(capsys, command).split("\n", 1)[0]
    assert usage.startswith(f"Usage: cpf {' '.join(command)} [OPTIONS]") and "{" not in usage, usage
    if command[-1] in ("simulate", "plant", "agent", "netem", "launch", "channel", "delay", "layout"):
        assert usage.endswith(" SCENARIO"), usage


ZENOH_COMMANDS = [["router"], ["plant"], ["agent"], ["netem"], ["launch"], ["gs", "record"],
                  ["gs", "status"], ["gs", "disturb"], ["gs", "links"]]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_that_talks_to_zenoh_has_quiet_and_zenoh_config(capsys, command):
    """launch starts its own router (--listen); the others name the one they use."""
    text = _help(capsys, command)
    if command not in ZENOH_COMMANDS:
        assert "--connect" not in text and "--zenoh-config" not in text    # the list is complete
        return
    assert "--quiet" in text
    if command != ["launch"]:
        assert "--connect" in text and "--zenoh-config" in text


def test_quiet_leaves_only_the_error(capfd):
    """No router at the endpoint: exit 2 either way; without --quiet a JSON consumer gets JSON on
    stdout, with --quiet stdout stays empty and stderr has the one line."""
    endpoint = "tcp/127.0.0.1:9"                     # discard port: nothing listens
    assert main(["gs", "status", "--once", "--json", "--connect", endpoint]) == 2
    loud = capfd.readouterr()
    assert json.loads(loud.out)["running"] is False and loud.err.count("\n") == 1
    assert main(["gs", "status", "--once", "--json", "--quiet", "--connect", endpoint]) == 2
    quiet = capfd.readouterr()
    assert quiet.out == "" and quiet.err == loud.err
    print("stdout restored")
    assert capfd.readouterr().out == "stdout restored\n"
