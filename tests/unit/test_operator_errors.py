"""Issue 25, defects 1-3: what an operator hit gives one line naming the option (or the
variable) and exit code 2, never a traceback or a Rust source path, and nothing is left behind."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import app
from cpf.errors import ConfigError

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "deploy" / "scenarios" / "paper.yaml"


def _one_line(res, *needles: str) -> str:
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and ".rs:" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


CLIENTS = [["gs", "status", "--once"], ["gs", "links", "show"],
           ["gs", "disturb", "1", "push", "impulse_ned_n_s=[0,300,0]"],
           ["agent", str(PAPER), "--vehicle", "1"], ["plant", str(PAPER), "--vehicle", "1"],
           ["netem", str(PAPER)]]


@pytest.mark.parametrize("argv", CLIENTS, ids=lambda a: " ".join(a[:2]))
@pytest.mark.parametrize("env, needle", [
    ("localhost", "expected <protocol>/<address>"),
    ("tcp/127.0.0.1:7447x", "expected tcp/<host>:<port>"),
    ("tcp/127.0.0.1:7447,bogus", "'bogus'"),
])
def test_a_bad_endpoint_in_the_environment_names_the_variable(argv, env, needle):
    res = runner.invoke(app, argv, env={"CPF_ZENOH_CONNECT": env})
    _one_line(res, "CPF_ZENOH_CONNECT", needle)


@pytest.mark.parametrize("argv", CLIENTS + [["router"], ["gs", "record", "--out", "{tmp}/rec"]],
                         ids=lambda a: " ".join(a[:2]))
@pytest.mark.parametrize("config, needle", [
    ("{tmp}/missing.json5", "no such file"),
    ("{tmp}", "not a file"),
    ("{tmp}/plain.txt", "refused by Zenoh"),
])
def test_a_bad_zenoh_config_names_the_option(tmp_path, argv, config, needle):
    (tmp_path / "plain.txt").write_text("{}")
    args = [a.format(tmp=tmp_path) for a in argv] + ["--zenoh-config", config.format(tmp=tmp_path)]
    _one_line(runner.invoke(app, args), "--zenoh-config", needle)
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize("argv, option", [
    (["gs", "layout", str(PAPER), "--out", "{out}"], "--out"),
    (["secure", "init", "{out}", "--scenario", str(PAPER)], "DIR"),
    (["sweep", str(PAPER.parents[1] / "sweeps" / "loss.yaml"), "--out", "{out}"], "--out"),
    (["channel", str(PAPER), "--out", "{out}"], "--out"),
    (["gs", "links", "export", "{file}", "--out", "{out}/trace.csv"], "--out"),
])
@pytest.mark.parametrize("where", ["{file}", "{file}/sub"])
def test_an_output_directory_that_is_a_file_is_one_line(tmp_path, argv, option, where):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = where.format(file=afile)
    args = [a.format(out=out, file=afile) for a in argv]
    _one_line(runner.invoke(app, args), option, "not a directory")
    assert afile.read_text() == "x"


def test_links_export_to_a_directory_is_one_line(tmp_path):
    _one_line(runner.invoke(app, ["gs", "links", "export", str(tmp_path / "run.mcap"),
                                  "--out", str(tmp_path)]), "--out", "is a directory")


@pytest.fixture
def held_port():
    """A TCP port something else listens on."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def test_router_on_a_port_in_use_is_one_line(held_port):
    endpoint = f"tcp/127.0.0.1:{held_port}"
    _one_line(runner.invoke(app, ["router", "--listen", endpoint]),
              f"--listen {endpoint}", f"port {held_port} is in use")


def test_launch_on_a_port_in_use_is_one_line_and_starts_nothing(tmp_path, held_port):
    endpoint = f"tcp/127.0.0.1:{held_port}"
    out = tmp_path / "launch"
    _one_line(runner.invoke(app, ["launch", str(PAPER), "--duration", "1", "--listen", endpoint,
                                  "--out", str(out)]),
              f"--listen {endpoint}", f"port {held_port} is in use")
    assert not out.exists()


def test_zenohs_own_refusal_of_a_busy_port_has_no_rust_path(held_port):
    """Should the port be taken between the check and the router's start, Zenoh's error is
    still one line naming the endpoint, without its source paths."""
    import threading

    from cpf.router import serve

    endpoint = f"tcp/127.0.0.1:{held_port}"
    with pytest.raises(ConfigError) as err:
        serve([endpoint], stop=threading.Event())
    msg = str(err.value)
    assert endpoint in msg and "in use" in msg and ".rs:" not in msg and "\n" not in msg, msg


@pytest.mark.parametrize("command", ["simulate", "launch"])
@pytest.mark.parametrize("args, needle", [
    (["--duration", "0.2"], "--duration 0.2: duration_s: 0.2 s is fewer than"),
    (["--seed", "-1"], "--seed -1: seed:"),
    (["--duration", "nan"], "--duration nan:"),
])
def test_a_bad_override_names_the_option_and_writes_nothing(tmp_path, command, args, needle):
    out = tmp_path / "run"
    err = _one_line(runner.invoke(app, [command, str(PAPER), *args, "--out", str(out)]), needle)
    assert "override.yaml" not in err
    assert not out.exists()


def test_a_bad_scenario_under_an_override_still_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {PAPER}\nseed: -3\n")
    err = _one_line(runner.invoke(app, ["simulate", str(bad), "--duration", "5", "--quiet",
                                        "--out", str(tmp_path / "run")]), str(bad), "seed")
    assert "--duration" not in err
    assert not (tmp_path / "run").exists()
