"""Issue 8, defects 5-7: every bad command line or scenario is one line naming the key or the
option, exit code 2, and nothing starts (the same validation for simulate and launch)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cli import app
from cpf.errors import RouterUnreachable, ScenarioError
from cpf.scenario import load_scenario
from cpf.zbus import open_client

runner = CliRunner()
SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def _scenario(tmp_path, mutate, name="bad"):
    raw = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    raw["vehicle_file"] = str(SCENARIOS.parent / "vehicles" / "sirene.yaml")
    mutate(raw)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _one_line(res, needle):
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert needle in err, err
    return err


def _phase(value):
    return lambda r: r["path_templates"]["helix"].update(phase_rad=value)


INF, NAN = float("inf"), float("nan")


@pytest.mark.parametrize("mutate, needle", [
    (_phase("1/0"), "divides by zero"),
    (_phase("9**9**9"), "not a finite real number"),
    (_phase("1+" * 100_000 + "1"), "200001 characters"),
    (_phase("1/"), "not an arithmetic expression"),
    (_phase("(-8)**(1/3)"), "not a finite real number"),
    (_phase("__import__('os')"), "not an arithmetic expression"),
    (lambda r: r["link"].setdefault("delay", {}).update(fixed_s=INF), "link.delay.fixed_s"),
    (lambda r: r.update(duration_s=1e7), "duration_s: 1e+07 s"),
    (lambda r: r.update(duration_s=1e12), "duration_s"),
    (lambda r: r.update(duration_s=1e6), "GiB"),
    # finite but absurd: refused by range, key by key, not deep inside the physics
    (lambda r: r["vehicles"][0]["initial"].update(p_ned_m=[1e300, 0, 0]), "vehicles.0.initial.p_ned_m.0"),
    (lambda r: r["vehicles"][0]["initial"].update(v_body_m_s=[1e300, 0, 0]), "initial.v_body_m_s.0"),
    (lambda r: r["vehicles"][0]["initial"].update(gamma=1e300), "vehicles.0.initial.gamma"),
    (lambda r: r["controller"].update(k_e=1e300), "controller.k_e"),
    (lambda r: r["path_templates"]["helix"].update(radius_m=1e300), "path_templates.helix.radius_m"),
    (lambda r: r.update(duration_s=0.01), "duration_s: 0.01 s is fewer than"),
    (lambda r: r.update(duration_s=INF), "duration_s: Input should be a finite number"),
    (lambda r: r["coordination"].update(a2=INF), "coordination.a2"),
    (lambda r: r["coordination"].update(v_L=INF), "coordination.v_L"),
    (lambda r: r["vehicles"][0]["initial"].update(gamma=INF), "vehicles.0.initial.gamma"),
    (lambda r: r["vehicles"][0]["initial"].update(p_ned_m=[NAN, 0, 0]), "vehicles.0.initial.p_ned_m"),
    (lambda r: r["vehicles"][0].update(path={"type": "lawnmower", "origin_m": [0, 0, 0],
                                             "leg_length_m": 10, "spacing_m": 5, "n_legs": 10**9}),
     "n_legs"),
    # issue 23, item 8: tracebacks (OverflowError) before
    (lambda r: r["coordination"].update(a1=1e308, a2=1e308), "coordination.a1"),
    (lambda r: r["link"].setdefault("delay", {}).update(fixed_s=1e308), "link.delay.fixed_s"),
    (lambda r: r["link"].setdefault("delay", {}).update(bit_rate_bps=1e-300), "link.delay.bit_rate_bps"),
    (lambda r: r["coordination"].update(neighbour_timeout_s=1e308), "coordination.neighbour_timeout_s"),
    (lambda r: r["coordination"].update(a1=1e-308), "coordination.a1"),
    # item 8: refused after the whole mission had run, the figure worker's traceback first
    (lambda r: r["graph"].update(edges=[[1, 2]]), "graph.edges: the graph on vehicles [1, 2, 3]"),
    # item 8: a name of 100,000 characters (127 s to refuse; a panic inside Zenoh in launch)
    (lambda r: r.update(name="x" * 100_000), "name: text of 100000 characters (at most 128)"),
    # item 9: booleans taken as numbers
    (lambda r: r.update(duration_s=True), "duration_s: expected a number, got a boolean"),
    (lambda r: r["path_templates"]["helix"].update(radius_m=True),
     "path_templates.helix.radius_m: expected a number, got a boolean"),
    (lambda r: r["vehicles"][0]["initial"].update(p_ned_m=[5, False, 0]),
     "vehicles.0.initial.p_ned_m.1: expected a number, got a boolean"),
    (lambda r: r["graph"].update(edges=[[True, 2], [2, 3]]), "graph.edges.0.0: expected a number"),
    # item 9: the key out of range is the one blamed (both blamed controller.delta1_m_s)
    (lambda r: r["path_templates"]["helix"].update(period=1e-308), "path_templates.helix.period"),
    (lambda r: r["coordination"].update(v_L=1e308), "coordination.v_L"),
])
def test_bad_scenarios_are_one_line_for_simulate_and_launch(tmp_path, mutate, needle):
    path = _scenario(tmp_path, mutate)
    for cmd in (["simulate", str(path), "--quiet"], ["launch", str(path)]):
        out = tmp_path / f"out-{cmd[0]}"
        _one_line(runner.invoke(app, [*cmd, "--out", str(out)]), needle)
        assert not out.exists()                    # nothing ran


def test_gravity_inf_in_the_vehicle_file_names_the_key(tmp_path):
    vehicle = yaml.safe_load((SCENARIOS.parent / "vehicles" / "sirene.yaml").read_text())
    vehicle["gravity_m_s2"] = INF
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(vehicle))
    path = _scenario(tmp_path, lambda r: r.update(vehicle_file=str(tmp_path / "v.yaml")))
    _one_line(runner.invoke(app, ["simulate", str(path), "--quiet", "--out", str(tmp_path / "o")]),
              "gravity_m_s2")


@pytest.mark.parametrize("content, needle", [
    (b"name: caf\xe9\n", "not UTF-8 text (byte 0xe9 at offset 9)"),
    (b"name: x\nduration_s: [1, 2\nseed: 3\n", "not valid YAML at line 3, column 5"),
    (b"name: x\n  bad: indent\n", "not valid YAML at line 2"),
    (b"name: " + b"[" * 100_000, "not valid YAML"),
    # issue 23, item 9: the last one silently won
    (b"name: x\nseed: 1\nname: y\n", "not valid YAML at line 3, column 1: duplicate key 'name' "
                                    "(first at line 1)"),
    (b"name: x\nrates: {control_hz: 10,\n  control_hz: 20}\n", "duplicate key 'control_hz'"),
])
def test_unreadable_scenario_files_name_the_file(tmp_path, content, needle):
    path = tmp_path / "s.yaml"
    path.write_bytes(content)
    err = _one_line(runner.invoke(app, ["simulate", str(path), "--quiet", "--out", str(tmp_path / "o")]),
                    needle)
    assert str(path) in err
    with pytest.raises(ScenarioError):
        load_scenario(path)


@pytest.fixture
def good(tmp_path):
    return _scenario(tmp_path, lambda r: r.update(duration_s=1.0), "good")


@pytest.mark.parametrize("args, needle", [
    (["launch", "{good}", "--clock", "warp"], "--clock 'warp'"),
    (["launch", "{good}", "--time-scale", "0"], "--time-scale"),
    (["launch", "{good}", "--time-scale", "nan"], "--time-scale"),
    (["launch", "{good}", "--listen", "garbage"], "--listen 'garbage'"),
    (["launch", "{good}", "--listen", "tcp/127.0.0.1:99999"], "port 99999"),
    (["launch", "{good}", "--out", "{file}"], "exists and is not a directory"),
    (["simulate", "{good}", "--quiet", "--out", "{file}"], "exists and is not a directory"),
    (["simulate", "{good}", "--quiet", "--out", "{file}/sub"], "is a file, not a directory"),
    (["router", "--listen", "garbage"], "--listen 'garbage'"),
    (["agent", "{good}", "--vehicle", "1", "--connect", "garbage"], "--connect 'garbage'"),
    (["plant", "{good}", "--vehicle", "1", "--clock", "x"], "--clock 'x'"),
    (["netem", "{good}", "--connect", "tcp/host"], "--connect 'tcp/host'"),
    (["gs", "record", "--out", "{tmp}/rec", "--foxglove-ws", "99999"], "--foxglove-ws 99999"),
    (["gs", "status", "--once", "--connect", "nope"], "--connect 'nope'"),
    (["gs", "report", "{file}", "--out", "{file}"], "--out"),
    # issue 23, item 8: an OverflowError in eq. (14) before; item 9: accepted before
    (["gains", "--edges", "1-2", "--a1", "1e308", "--a2", "1e308", "--lmi"], "gain a1 must be positive, in"),
    (["gains", "--edges", "1-2", "--a1", "1e-308", "--a2", "1"], "gain a1 must be positive, in"),
    (["gains", "--edges", "1-99999999999999999999", "--a1", "1", "--a2", "1"],
     "edge '1-99999999999999999999': vehicle ids are 1-65535"),
    # item 10: usage errors (exit 1 from the router's failure, 31.7 s for port 0, before)
    (["launch", "{good}", "--listen", "tls/127.0.0.1:17931"], "TLS needs the fleet's certificates"),
    (["launch", "{good}", "--listen", "tcp/127.0.0.1:0"], "port 0 out of range"),
])
def test_bad_options_are_one_line_before_anything_starts(tmp_path, good, args, needle):
    afile = tmp_path / "afile"
    afile.write_text("x")
    args = [a.format(good=good, file=afile, tmp=tmp_path) for a in args]
    if "--out" not in args and args[0] == "launch":
        args += ["--out", str(tmp_path / "launch")]
    _one_line(runner.invoke(app, args), needle)
    assert not (tmp_path / "launch").exists()


def test_no_router_names_the_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    with pytest.raises(RouterUnreachable) as err:
        open_client([endpoint], retry_s=0.3)
    assert endpoint in str(err.value) and "\n" not in str(err.value)


def test_waiting_for_the_router_ends_on_stop():
    import threading

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    stop = threading.Event()
    stop.set()
    with pytest.raises(KeyboardInterrupt):          # the CLI turns it into exit code 0
        open_client([f"tcp/127.0.0.1:{port}"], retry_s=600.0, stop=stop)


@pytest.mark.parametrize("args", [["--out", ""], ["--out="], ["--out", " "]])
def test_an_empty_out_is_refused_not_the_current_directory(tmp_path, good, monkeypatch, capsys, args):
    """Issue 23 item 9: ``--out ''`` wrote into the current directory."""
    from cli.app import main

    monkeypatch.chdir(tmp_path)
    before = sorted(tmp_path.iterdir())
    assert main(["simulate", str(good), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "cpf: error: --out '': an empty path (it would be the current directory)"
    assert sorted(tmp_path.iterdir()) == before


def test_a_bad_connect_retry_in_the_environment_is_refused_before_launch(tmp_path, good, monkeypatch):
    """Issue 23 item 9: ``CPF_CONNECT_RETRY_S=abc`` was ignored (10 s)."""
    monkeypatch.setenv("CPF_CONNECT_RETRY_S", "abc")
    res = runner.invoke(app, ["launch", str(good), "--out", str(tmp_path / "launch"),
                              "--listen", "tcp/127.0.0.1:17934"])
    _one_line(res, "CPF_CONNECT_RETRY_S='abc': expected seconds")
    assert not (tmp_path / "launch").exists()
