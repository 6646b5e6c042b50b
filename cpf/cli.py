"""The ``cpf`` command: a thin shell over typed functions that tests call directly.

Errors of cpf (``cpf.errors.CpfError``) and bad arguments become one line on stderr and exit
code 2.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import threading
from pathlib import Path
from typing import Optional

import typer

from cpf.errors import CpfError

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  pretty_exceptions_enable=False,
                  help="Coordinated path following of AUVs over failing acoustic links.")


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"cpf {version('cpf')}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit")) -> None:
    """Coordinated path following of AUVs over failing acoustic links."""


def _fail(exc: Exception) -> None:
    typer.echo(f"cpf: error: {exc}", err=True)
    raise typer.Exit(code=2)


QuietOpt = typer.Option(False, "--quiet", help="errors only: nothing on stdout (status lines, "
                                                "confirmations, the children's output); the "
                                                "exit code says how it went")


@contextlib.contextmanager
def quiet_stdout(quiet: bool):
    """With ``--quiet``, standard output (Python's and file descriptor 1, which the processes
    a command starts inherit) goes to the null device until the command returns; errors stay
    on stderr."""
    if not quiet:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


SeedOpt = typer.Option(None, "--seed", help="override the scenario's seed (link models, [int >= 0])")
DurationOpt = typer.Option(None, "--duration", help="override the scenario's duration_s [s]")
NameOpt = typer.Option(None, "--fleet", help="override the scenario's name (the fleet's name in the keys)")


def with_overrides(scenario: Path, out: Path, *, seed: int | None, duration_s: float | None,
                   name: str | None) -> Path:
    """The scenario file a run uses: ``scenario`` itself, or with --seed/--duration/--fleet a
    file ``OUT/<stem>.override.yaml`` that extends it (every process of a launch reads it, and
    the recording embeds it); validated here, before anything runs."""
    import yaml

    from cpf.scenario import load_scenario

    keys_ = {k: v for k, v in (("seed", seed), ("duration_s", duration_s), ("name", name)) if v is not None}
    if not keys_:
        return scenario
    derived = Path(out) / f"{Path(scenario).stem}.override.yaml"
    try:
        derived.parent.mkdir(parents=True, exist_ok=True)
        derived.write_text(yaml.safe_dump({"extends": str(Path(scenario).resolve()), **keys_}))
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write the overridden scenario ({exc.strerror})") from None
    load_scenario(derived)             # refuse a bad override now, naming its key
    return derived


@app.command()
def simulate(
    scenario: Path = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file"),
    out: Path = typer.Option(Path("out/run"), "--out", help="output directory"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    seed: Optional[int] = SeedOpt, duration: Optional[float] = DurationOpt,
    fleet: Optional[str] = NameOpt,
) -> None:
    """Run a mission in one process; write metrics.json, timeseries.npz and the figures."""
    from mission.simulate import simulate as run_simulation

    try:
        scenario = with_overrides(scenario, out, seed=seed, duration_s=duration, name=fleet)
        if quiet or not sys.stdout.isatty():      # a bar only where someone watches it
            metrics = run_simulation(scenario, out)
        else:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            with Progress(TextColumn("[bold]simulating[/] {task.description}"), BarColumn(),
                          TextColumn("{task.completed}/{task.total} ticks"), TimeRemainingColumn(),
                          transient=True) as bar:
                task = bar.add_task(scenario.name, total=None)
                metrics = run_simulation(
                    scenario, out, lambda k, K: bar.update(task, completed=k, total=K))
    except (CpfError, ValueError) as exc:
        _fail(exc)
    typer.echo(f"coordination_error = {_g(metrics['coordination_error'])}, "
               f"speed_error = {_g(metrics['speed_error'])}, "
               f"packets saved = {_g(metrics['packets_saved_fraction'])}")
    for vid, m in metrics["vehicles"].items():
        typer.echo(f"vehicle {vid}: e_norm = {_g(m['e_norm'], '.4f')} m, "
                   f"path_distance = {_g(m['path_distance'], '.4f')} m, "
                   f"packets sent = {m['packets_sent']}")
    typer.echo(f"wrote {out}/metrics.json, {out}/timeseries.npz, "
               f"{out}/trajectories.png, {out}/errors.png")
    _done.set()                       # every output written and closed
    _exit_if_diverged(metrics)


def _g(x, fmt: str = ".3g") -> str:
    """A metric for a one-line summary (None: not finite, e.g. after a divergence)."""
    return "n/a" if x is None else format(x, fmt)


EXIT_DIVERGED = 3


def _exit_if_diverged(metrics: dict) -> None:
    """A mission that left its envelope: one line on stderr naming vehicle, time and
    quantity, exit code 3 (its outputs are written)."""
    d = metrics.get("diverged")
    if d:
        typer.echo(f"cpf: diverged at t = {d['t_s']:.2f} s: vehicle {d['vehicle']}: {d['what']}",
                   err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


@app.command()
def gains(
    edges: str = typer.Option(..., "--edges", help="communication graph, e.g. 1-2,2-3"),
    a1: float = typer.Option(..., "--a1", help="gain a1 of law (10)"),
    a2: float = typer.Option(..., "--a2", help="gain a2 of law (10)"),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="connectivity loss rate to check"),
    lmi: bool = typer.Option(False, "--lmi", help="also solve the LMIs (13) (Remark 1)"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Certify coordination gains: spectra of Lemma 3, eq. (14), the Lemma 4 bound."""
    from analysis.certify import certify
    from analysis.graph_checks import check_enumerable, check_graph
    from ground_station.gains import certificate_dict, certificate_text, lmi_announce

    try:
        ids, graph = check_graph(edges)
        progress = None
        if lmi:               # every link subset: say how big and how long, then show progress
            check_enumerable(graph)
            progress = lmi_announce(len(ids), len(graph))
        cert = certify(graph, a1, a2, alpha=alpha, lmi=lmi, progress=progress)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    typer.echo(json.dumps(certificate_dict(cert), indent=2) if as_json else certificate_text(cert))


RtOpt = typer.Option(None, "--rt-priority", help="run the process under SCHED_FIFO at this priority (1-99; needs root or CAP_SYS_NICE): realtime ticks start on time on a busy machine; lockstep ticks do not wait for a core at each hop")


def _realtime_priority(priority: int | None, who: str) -> None:
    """--rt-priority, checked (exit 2) and applied before the process opens its session."""
    from cpf.checks import check_rt_priority
    from cpf.proc import set_rt_priority

    try:
        check_rt_priority(priority)
    except CpfError as exc:
        _fail(exc)
    set_rt_priority(priority, who)


@app.command()
def router(
    listen: Optional[list[str]] = typer.Option(None, "--listen", help="endpoint(s) to listen on (default: the --config file's, else tcp/127.0.0.1:7447)"),
    config: Optional[Path] = typer.Option(None, "--zenoh-config", "--config", help="Zenoh JSON5 configuration file"),
    connect: Optional[list[str]] = typer.Option(None, "--connect", help="other routers to link to (a router per host)"),
    rt_priority: Optional[int] = RtOpt, quiet: bool = QuietOpt,
) -> None:
    """Run the Zenoh router every other process connects to."""
    from cpf.checks import check_endpoints
    from cpf.proc import stop_on_signals
    from cpf.router import serve

    _realtime_priority(rt_priority, "router")
    try:
        check_endpoints(listen, "--listen", listen=True)
        check_endpoints(connect, "--connect")
    except CpfError as exc:
        _fail(exc)
    try:
        with quiet_stdout(quiet):
            serve(list(listen) if listen else None, str(config) if config else None,
                  stop_on_signals(), connect=list(connect) if connect else None)
    except Exception as exc:  # zenoh raises ZError for a bad endpoint or a busy port
        _fail(f"router: {exc}")


ClockOpt = typer.Option(None, "--clock", help="lockstep | realtime (default: the scenario's clock.mode)")
ScaleOpt = typer.Option(None, "--time-scale", help="realtime: mission seconds per wall second (default: the scenario's clock.time_scale)")


ScenarioArg = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file")


def clock_choice(scenario, clock: str | None, time_scale: float | None) -> tuple[str, float]:
    """The clock of a run: the command line's, else the scenario file's ``clock:`` block;
    ConfigError naming the option if it is not usable."""
    from cpf.errors import ConfigError

    import math

    clock = scenario.clock.mode if clock is None else clock
    time_scale = scenario.clock.time_scale if time_scale is None else time_scale
    if clock not in ("lockstep", "realtime"):
        raise ConfigError(f"--clock {clock!r}: expected lockstep or realtime")
    if not (math.isfinite(time_scale) and time_scale > 0):
        raise ConfigError(f"--time-scale {time_scale}: must be a finite number > 0")
    return clock, float(time_scale)
ConnectOpt = typer.Option(None, "--connect", help="router endpoint(s) (default $CPF_ZENOH_CONNECT or tcp/127.0.0.1:7447)")
ZConfigOpt = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 configuration file")
FleetOpt = typer.Option(None, "--fleet", help="fleet name in the key expressions (default: the scenario name)")


def _runtime(scenario: Path | None, clock: str, time_scale: float, connect, zenoh_config, fleet):
    from cpf import keys
    from cpf.proc import Runtime
    from cpf.scenario import load_scenario

    from cpf.checks import check_endpoints, check_runtime
    from cpf.zbus import default_endpoints

    sc = load_scenario(scenario) if scenario else None
    if sc is not None:
        clock, time_scale = clock_choice(sc, clock, time_scale)
    elif clock is None or time_scale is None:
        clock, time_scale = clock or "lockstep", time_scale or 1.0
    check_runtime(clock, time_scale)
    if connect:
        check_endpoints(connect, "--connect")
    else:
        check_endpoints(default_endpoints(), "CPF_ZENOH_CONNECT")
    name = fleet or (sc.name if sc else "fleet")
    return Runtime(keys.fleet_name(name), clock, float(time_scale),
                   tuple(connect) if connect else None, str(zenoh_config) if zenoh_config else None)


def _serve(run, quiet: bool = False, fast_exit: bool = False) -> None:
    """Run a process body with SIGINT/SIGTERM handling; errors become one line, exit 2/1;
    ``quiet``: nothing on stdout (``--quiet``); ``fast_exit``: a body that publishes nothing
    the others need at its end and has closed its files (the recorder, the launcher) lets the
    program leave without the interpreter's teardown. (Not the agents, plants and netem: the
    teardown is also the time their Zenoh runtime takes to send their last messages, such as an
    agent's last telemetry and its ``finished`` event.)"""
    from cpf.proc import stop_on_signals

    stop = stop_on_signals()
    try:
        with quiet_stdout(quiet):
            code = run(stop)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    except KeyboardInterrupt:
        code = 0
    except RuntimeError as exc:
        typer.echo(f"cpf: error: {exc}", err=True)
        raise typer.Exit(code=1)
    if fast_exit:
        _done.set()      # its files written and closed: no interpreter teardown needed
    raise typer.Exit(code=code)


@app.command()
def plant(scenario: Path = ScenarioArg, vehicle: int = typer.Option(..., "--vehicle", help="vehicle id (in the scenario)"), clock: str = ClockOpt,
          time_scale: float = ScaleOpt, connect: Optional[list[str]] = ConnectOpt,
          zenoh_config: Optional[Path] = ZConfigOpt, fleet: Optional[str] = FleetOpt,
          mavlink: Optional[str] = typer.Option(None, "--mavlink", help="serve it as a MAVLink 2 vehicle on ENDPOINT (udpin:HOST:PORT, udpout:HOST:PORT, tcp:..., serial) instead of Zenoh"),
          signing_key: Optional[Path] = typer.Option(None, "--signing-key", help="MAVLink: 32-byte signing key file"),
          controller_sysid: int = typer.Option(255, "--controller-sysid", help="MAVLink: the system id whose commands are taken"),
          origin: Optional[str] = typer.Option(None, "--origin", help="MAVLink: LAT,LON,ALT of the NED origin [deg, deg, m]"),
          tlog: Optional[Path] = typer.Option(None, "--tlog", help="MAVLink: append every frame sent and received to FILE"),
          rt_priority: Optional[int] = RtOpt, quiet: bool = QuietOpt) -> None:
    """Serve one vehicle's Sirene plant over Zenoh (or, with --mavlink, over MAVLink 2)."""
    from sim_backend.process import run_plant

    _realtime_priority(rt_priority, f"plant {vehicle}")
    if mavlink:
        from cpf.scenario import load_scenario
        from sim_backend.mavlink_process import run_mavlink_plant

        try:
            clock, time_scale = clock_choice(load_scenario(scenario), clock, time_scale)
        except (CpfError, ValueError) as exc:
            _fail(exc)
        return _serve(lambda stop: run_mavlink_plant(
            str(scenario), vehicle, mavlink, clock=clock, time_scale=time_scale, stop=stop,
            signing_key=str(signing_key) if signing_key else None, controller_sysid=controller_sysid,
            origin=origin, tlog=str(tlog) if tlog else None), quiet)
    _serve(lambda stop: run_plant(str(scenario), vehicle,
                                  _runtime(scenario, clock, time_scale, connect, zenoh_config, fleet), stop),
           quiet)


@app.command()
def agent(scenario: Path = ScenarioArg, vehicle: int = typer.Option(..., "--vehicle", help="vehicle id (in the scenario)"), clock: str = ClockOpt,
          time_scale: float = ScaleOpt, connect: Optional[list[str]] = ConnectOpt,
          zenoh_config: Optional[Path] = ZConfigOpt, fleet: Optional[str] = FleetOpt,
          mavlink: Optional[str] = typer.Option(None, "--mavlink", help="fly a MAVLink 2 vehicle on ENDPOINT (udpout:HOST:PORT, udpin:..., tcp:..., serial) instead of the Zenoh plant"),
          signing_key: Optional[Path] = typer.Option(None, "--signing-key", help="MAVLink: 32-byte signing key file"),
          tlog: Optional[Path] = typer.Option(None, "--tlog", help="MAVLink: append every frame sent and received to FILE"),
          rt_priority: Optional[int] = RtOpt, quiet: bool = QuietOpt) -> None:
    """Run one vehicle's PF and CC loop against its plant (Zenoh, or a MAVLink vehicle)."""
    from vehicle_agent.process import run_agent

    _realtime_priority(rt_priority, f"agent {vehicle}")
    link = None if not mavlink else {"endpoint": mavlink, "signing_key": str(signing_key) if signing_key else None,
                                     "tlog": str(tlog) if tlog else None}
    _serve(lambda stop: run_agent(str(scenario), vehicle,
                                  _runtime(scenario, clock, time_scale, connect, zenoh_config, fleet), stop,
                                  mavlink=link), quiet)


@app.command()
def netem(scenario: Path = ScenarioArg, clock: str = ClockOpt, time_scale: float = ScaleOpt,
          connect: Optional[list[str]] = ConnectOpt, zenoh_config: Optional[Path] = ZConfigOpt,
          fleet: Optional[str] = FleetOpt, rt_priority: Optional[int] = RtOpt,
          quiet: bool = QuietOpt) -> None:
    """Run the acoustic-link emulator (and, in lockstep, the mission clock)."""
    from netem.process import run_netem

    _realtime_priority(rt_priority, "netem")
    _serve(lambda stop: run_netem(str(scenario),
                                  _runtime(scenario, clock, time_scale, connect, zenoh_config, fleet), stop),
           quiet)


sweep_app = typer.Typer(no_args_is_help=True, help="Parameter sweeps of in-process missions.")
app.add_typer(sweep_app, name="sweep")


@sweep_app.command("delay")
def sweep_delay(
    scenario: Path = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file (links always up to see the delay alone)"),
    out: Path = typer.Option(Path("out/delay_sweep"), "--out", help="output directory"),
    delays: str = typer.Option("0:8:0.5", "--delays", help="START:STOP:STEP or a comma list [s]"),
    estimators: str = typer.Option("symmetric,reference_rate,reported_rate,hold", "--estimators",
                                   help="comma list of coordination.estimator values"),
) -> None:
    """Coordination error against a fixed acoustic delay, one curve per estimator:
    DIR/delay_sweep.png and DIR/delay_sweep.json."""
    from mission.sweep import delay_sweep

    try:
        values = _parse_delays(delays)
        rows = delay_sweep(scenario, out, delays_s=values,
                           estimators=tuple(e.strip() for e in estimators.split(",") if e.strip()))
    except (CpfError, ValueError) as exc:
        _fail(exc)
    for r in rows:
        verdict = (f"diverged at {r['diverged']['t_s']:.1f} s" if r["diverged"]
                   else f"coordination_error = {_g(r['coordination_error'])}")
        typer.echo(f"{r['estimator']:>15}  delay {r['delay_s']:5.2f} s: {verdict}")
    typer.echo(f"wrote {out}/delay_sweep.png, {out}/delay_sweep.json")


def _parse_delays(text: str) -> tuple[float, ...]:
    """``0:8:0.5`` (inclusive of STOP) or ``0,1,3``; ValueError naming --delays otherwise."""
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not step > 0 or stop < start or (stop - start) / step > 1000:
                raise ValueError
            import numpy as np
            return tuple(float(v) for v in np.arange(start, stop + step / 2, step))
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--delays {text!r}: expected START:STOP:STEP (at most 1000 steps) "
                         f"or a comma list of seconds") from None


gs_app = typer.Typer(no_args_is_help=True, help="Ground station: recording, status, links, reports.")
app.add_typer(gs_app, name="gs")


@gs_app.command("record")
def gs_record(out: Path = typer.Option(..., "--out", help="output directory (run.mcap, run.rrd)"),
              scenario: Optional[Path] = typer.Option(None, "--scenario", help="scenario to embed"),
              views: bool = typer.Option(True, "--views/--no-views",
                                         help="Foxglove channels in run.mcap and DIR/run.rrd"),
              rerun_serve: bool = typer.Option(False, "--rerun-serve", help="serve the Rerun view over gRPC"),
              rerun_port: int = typer.Option(9876, "--rerun-port", help="Rerun gRPC port"),
              foxglove_ws: Optional[int] = typer.Option(None, "--foxglove-ws", help="Foxglove WebSocket port"),
              foxglove_host: str = typer.Option("127.0.0.1", "--foxglove-host", help="Foxglove WebSocket host"),
              connect: Optional[list[str]] = ConnectOpt, zenoh_config: Optional[Path] = ZConfigOpt,
              fleet: Optional[str] = FleetOpt, quiet: bool = QuietOpt) -> None:
    """Record everything the fleet publishes to DIR/run.mcap (and its views)."""
    from ground_station.recorder import record

    def run(stop) -> int:
        from cpf.checks import check_out_dir, check_port

        check_port(foxglove_ws, "--foxglove-ws")
        check_port(rerun_port, "--rerun-port")
        check_out_dir(out)
        rt = _runtime(scenario, "lockstep", 1.0, connect, zenoh_config, fleet)
        summary = record(out, fleet=rt.fleet, scenario_path=str(scenario) if scenario else None,
                         connect=list(rt.connect) if rt.connect else None,
                         zenoh_config_file=rt.zenoh_config, stop=stop, views=views,
                         rerun_serve=rerun_serve, rerun_grpc_port=rerun_port,
                         foxglove_ws_port=foxglove_ws, foxglove_ws_host=foxglove_host)
        typer.echo(f"recorded {summary.total} messages to {summary.path}")
        return 0

    _serve(run, quiet, fast_exit=True)


@gs_app.command("replay")
def gs_replay(recording: Path = typer.Argument(..., metavar="RUN.mcap", help="a recording (run.mcap)"),
              rrd: Optional[Path] = typer.Option(None, "--rrd", help="output .rrd (default: DIR/replay.rrd)"),
              serve: bool = typer.Option(False, "--serve", help="serve over gRPC until Ctrl-C"),
              port: int = typer.Option(9876, "--port", help="Rerun gRPC port")) -> None:
    """Replay a recording into Rerun."""
    from ground_station.replay import replay

    def run(stop) -> int:
        from cpf.checks import check_out_dir, check_port

        check_port(port, "--port")
        if rrd is not None:
            check_out_dir(Path(rrd).parent, "--rrd")
        written = replay(recording, rrd_out=rrd, serve=serve, grpc_port=port, stop=stop)
        if written is not None:
            typer.echo(f"wrote {written}")
        return 0

    _serve(run)


@gs_app.command("status")
def gs_status(once: bool = typer.Option(False, "--once", help="one snapshot, then exit"),
              as_json: bool = typer.Option(False, "--json", help="JSON instead of a table"),
              fleet: Optional[str] = FleetOpt, connect: Optional[list[str]] = ConnectOpt,
              refresh_s: float = typer.Option(0.5, "--refresh", help="refresh period [s]"),
              zenoh_config: Optional[Path] = ZConfigOpt, quiet: bool = QuietOpt) -> None:
    """The fleet: gamma, gamma_dot, |e|, neighbours heard and their age, overruns, alive/lost."""
    from cpf import keys
    from cpf.proc import stop_on_signals
    from ground_station.status import status

    from cpf.checks import check_endpoints

    try:
        check_endpoints(connect, "--connect")
        if not refresh_s > 0:
            raise CpfError(f"--refresh {refresh_s}: must be > 0")
        with quiet_stdout(quiet):           # --once --quiet: the exit code says if it runs
            code = status(keys.fleet_name(fleet) if fleet else None, connect=connect, once=once,
                          as_json=as_json, refresh_s=refresh_s, stop=stop_on_signals(),
                          zenoh_config=str(zenoh_config) if zenoh_config else None)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    raise typer.Exit(code)


@gs_app.command("layout")
def gs_layout(scenario: Path = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file (the fleet's names)"),
              out: Path = typer.Option(Path("ground_station/layouts"), "--out", help="output directory")) -> None:
    """Write a Foxglove layout (cpf.json) and a Rerun blueprint (cpf.rbl) for a fleet's recordings."""
    from cpf.scenario import load_scenario
    from ground_station.layout_files import write_layouts

    try:
        fox, rbl = write_layouts(load_scenario(scenario), out)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    typer.echo(f"wrote {fox} (Foxglove: Layouts > Import from file) and {rbl} (rerun run.rrd {rbl.name})")


@gs_app.command("disturb")
def gs_disturb(vehicle: int = typer.Argument(..., metavar="VEHICLE", help="vehicle id"),
               kind: str = typer.Argument(..., metavar="TYPE", help="current | thrust_loss | push"),
               params: Optional[list[str]] = typer.Argument(None, metavar="KEY=VALUE...", help="KEY=VALUE: v_ned_m_s=[0.2,0,0], fraction=0.5, impulse_ned_n_s=[0,300,0], duration_s=30, ..."),
               fleet: Optional[str] = FleetOpt, connect: Optional[list[str]] = ConnectOpt,
               zenoh_config: Optional[Path] = ZConfigOpt, quiet: bool = QuietOpt) -> None:
    """Apply a disturbance to a running vehicle's plant, from now (or start_s=/t_s=)."""
    from ground_station.disturb import disturb_command

    with quiet_stdout(quiet):
        code = disturb_command(fleet, vehicle, kind, params or [], connect=connect,
                               zenoh_config=str(zenoh_config) if zenoh_config else None)
    raise typer.Exit(code)


@gs_app.command("links")
def gs_links(op: str = typer.Argument(..., metavar="OP", help="show | down I-J | up I-J | set MODEL [KEY=VALUE ...] | partition 1,2/3 | heal"),
             args: Optional[list[str]] = typer.Argument(None, metavar="ARGS...", help="the edge, groups, or MODEL KEY=VALUE ... of OP"),
             fleet: Optional[str] = FleetOpt, connect: Optional[list[str]] = ConnectOpt,
             as_json: bool = typer.Option(False, "--json", help="print netem's JSON reply"),
             out: Optional[Path] = typer.Option(None, "--out", help="export: the trace CSV to write"),
             zenoh_config: Optional[Path] = ZConfigOpt, quiet: bool = QuietOpt) -> None:
    """Change the emulated acoustic channel live (through netem's query interface), or
    ``export RUN.mcap --out trace.csv``: a recording's packet fates as a replayable link trace."""
    from cpf import keys
    from ground_station.links import links_command

    from cpf.checks import check_endpoints

    a = list(args or [])
    if op == "export":
        from ground_station.trace_export import export_trace

        if len(a) != 1 or out is None:
            _fail(ValueError("export: usage: cpf gs links export RUN.mcap --out trace.csv"))
        try:
            n, timeout_s = export_trace(a[0], out)
        except (CpfError, ValueError) as exc:
            _fail(exc)
        typer.echo(f"wrote {n} rows to {out}; replay with link: {{model: trace, file: {out.name}}} "
                   f"and coordination.neighbour_timeout_s: {timeout_s!r} (the run's)")
        raise typer.Exit(0)
    try:
        check_endpoints(connect, "--connect")
        with quiet_stdout(quiet):
            code = links_command(
                keys.fleet_name(fleet) if fleet else None, op, connect=connect,
                edge=a[0] if op in ("down", "up") and a else None,
                model=a[0] if op == "set" and a else None, params=a[1:] if op == "set" else [],
                groups=a[0] if op == "partition" and a else None, as_json=as_json,
                zenoh_config=str(zenoh_config) if zenoh_config else None)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    raise typer.Exit(code)


@gs_app.command("report")
def gs_report(recording: Path = typer.Argument(..., metavar="RUN.mcap", help="a recording (run.mcap)"),
              out: Path = typer.Option(..., "--out", help="output directory"),
              allow_truncated: bool = typer.Option(
                  False, "--allow-truncated",
                  help="report on what a truncated recording (e.g. of a killed recorder) holds")) -> None:
    """Report of a recorded mission: metrics.json, timeseries.npz, figures, report.md."""
    from ground_station.report import report_main

    from cpf.checks import check_out_dir

    try:
        check_out_dir(out)
        code = report_main(recording, out, allow_truncated=allow_truncated)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def channel(scenario: Path = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file"),
            out: Path = typer.Option(Path("out/channel"), "--out", help="output directory")) -> None:
    """The link budget of the scenario's acoustic channel: TL, noise, SNR, PER against range
    (figure and table), with the ranges where the PER crosses 10 % and 90 %."""
    from ground_station.budget import channel_main

    try:
        b, paths, has = channel_main(scenario, out)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    if not has:
        typer.echo("the scenario has no link.channel: the budget of the default channel")
    fmt = lambda r: "not reached" if r is None else f"{r:.0f} m"  # noqa: E731
    typer.echo(f"PER 10 % at {fmt(b.per10_range_m)}, PER 90 % at {fmt(b.per90_range_m)} "
               f"({b.bits}-bit packet, {b.air_time_s:.3g} s of air time)")
    typer.echo("wrote " + ", ".join(str(p) for p in paths))


@app.command()
def launch(scenario: Path = ScenarioArg, clock: str = ClockOpt, time_scale: float = ScaleOpt,
           out: Path = typer.Option(Path("out/launch"), "--out", help="output directory"),
           listen: Optional[str] = typer.Option(
               None, "--listen", help="router endpoint (default tcp/127.0.0.1:7447; with --secure "
                                      "the one `cpf secure init` wrote)"),
           views: bool = typer.Option(True, "--views/--no-views",
                                      help="recorder views: Foxglove channels in run.mcap, run.rrd"),
           plant: str = typer.Option("zenoh", "--plant", help="zenoh | mavlink: the plants as Zenoh processes, or MAVLink 2 vehicles each agent flies over UDP"),
           secure: Optional[Path] = typer.Option(
               None, "--secure", help="a `cpf secure init` directory: mutual TLS and access "
                                      "control, each service with its own certificate"),
           hosts: Optional[Path] = typer.Option(
               None, "--hosts", help="hosts file: a router per host and which services run where"),
           host: Optional[str] = typer.Option(
               None, "--host", help="with --hosts: start this host's router and services only"),
           seed: Optional[int] = SeedOpt, duration: Optional[float] = DurationOpt,
           fleet: Optional[str] = NameOpt,
           rt_priority: Optional[int] = typer.Option(
               None, "--rt-priority", help="SCHED_FIFO at this priority (1-99; needs root or "
                                           "CAP_SYS_NICE) for the agents, and in lockstep for the "
                                           "whole tick chain: router, netem, plants, agents"),
           quiet: bool = QuietOpt) -> None:
    """Start router, netem, recorder, plants and agents as supervised processes; write the
    recording, metrics.json and the figures."""
    from cpf.checks import check_rt_priority
    from cpf.scenario import load_scenario
    from deploy.launch import launch_mission

    try:        # the clock is checked before anything starts
        check_rt_priority(rt_priority)
        scenario = with_overrides(scenario, out, seed=seed, duration_s=duration, name=fleet)
        clock, time_scale = clock_choice(load_scenario(scenario), clock, time_scale)
        if plant not in ("zenoh", "mavlink"):
            raise ValueError(f"--plant {plant!r}: expected zenoh or mavlink")
    except (CpfError, ValueError) as exc:
        _fail(exc)
    _serve(lambda stop: launch_mission(
        scenario, out, clock=clock, time_scale=time_scale, stop=stop, views=views, plant=plant,
        listen=listen or (None if secure else "tcp/127.0.0.1:7447"), secure_dir=secure,
        hosts_file=hosts, host=host, rt_priority=rt_priority), quiet, fast_exit=True)


secure_app = typer.Typer(no_args_is_help=True,
                         help="Mutual TLS and access control for a fleet (Zenoh's own).")
app.add_typer(secure_app, name="secure")


@secure_app.command("init")
def secure_init(
    directory: Path = typer.Argument(..., metavar="DIR", help="output directory (certificates, keys, Zenoh configurations)"),
    scenario: Path = typer.Option(..., "--scenario", help="the mission whose services get an identity"),
    listen: str = typer.Option("tls/127.0.0.1:7447", "--listen", help="the router's TLS endpoint"),
    router_host: Optional[list[str]] = typer.Option(
        None, "--router-host", help="another address or name the router is reached at (its certificate names it)"),
    force: bool = typer.Option(False, "--force", help="replace a CA already in DIR (and every key)"),
    hosts: Optional[Path] = typer.Option(None, "--hosts", help="hosts file: also a router identity per host (router-<host>)"),
    paths_root: Optional[str] = typer.Option(
        None, "--paths-root", help="configs name the files under this folder (where DIR is mounted, e.g. /run/cpf-secure in containers)"),
    plant: str = typer.Option("zenoh", "--plant", help="zenoh | mavlink: for `cpf launch --plant mavlink` the agents may relay their vehicle's state, and each vehicle gets a MAVLink signing key"),
) -> None:
    """A CA, a certificate and key per service (CN = service name) and a Zenoh configuration
    per service: TLS only, mutual TLS, and for the router an access-control policy that denies
    by default and grants each service exactly its keys."""
    from deploy.secure_configs import secure_init as init

    try:
        manifest = init(directory, scenario, listen=listen, router_hosts=tuple(router_host or ()),
                        force=force, hosts_file=hosts, paths_root=paths_root, plant=plant)
    except (CpfError, ValueError) as exc:
        _fail(exc)
    names = list(manifest["services"])
    typer.echo(f"fleet {manifest['fleet']}: CA and {len(names)} identities ({', '.join(names)}); "
               f"router on {manifest['listen']}")
    typer.echo(f"wrote {Path(directory).resolve()}/ (manifest.json, ca.pem, <service>/cert.pem, "
               f"key.pem, zenoh.json5); keep ca-key.pem off the fleet")


class PlainUsageCommand(typer.core.TyperCommand):
    """Usage lines name a required argument ``SCENARIO`` as the help does, not typer's
    ``{SCENARIO}``; optional ones keep their brackets."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        return [re.sub(r"^\{(.+)\}((?:\.\.\.)?)$", r"\1\2", piece)
                for piece in super().collect_usage_pieces(ctx)]


def _plain_usage(typer_app: typer.Typer) -> None:
    """Every command of ``typer_app`` and of its sub-apps uses PlainUsageCommand."""
    for info in typer_app.registered_commands:
        if info.cls in (None, typer.core.TyperCommand):
            info.cls = PlainUsageCommand
    for group in typer_app.registered_groups:
        _plain_usage(group.typer_instance)


_plain_usage(app)


# set by a command whose outputs are all written and closed and that holds no session or child
# process (cpf simulate, the recorder, the launcher): the program may then leave
# without the interpreter's teardown (clearing numba, llvmlite and numpy: 0.3-0.6 s a process)
_done = threading.Event()


def main(argv: list[str] | None = None) -> int:
    """The ``cpf`` console entry: usage errors too are one line on stderr and exit code 2.

    ``CPF_PROFILE_DIR=<dir>`` in the environment runs the command under cProfile and writes
    ``<dir>/<command>-<pid>.prof`` at exit (every process of a launch profiles itself)."""
    profile_dir = os.environ.get("CPF_PROFILE_DIR")
    if not profile_dir:
        code = _main(argv)
        if argv is None and _done.is_set():      # the program, not a test calling main([...])
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        return code
    import cProfile

    args = sys.argv[1:] if argv is None else argv
    name = "-".join(a for a in args[:2] if not a.startswith("-")) or "cpf"
    profiler = cProfile.Profile()
    try:
        return profiler.runcall(_main, argv)
    finally:
        Path(profile_dir).mkdir(parents=True, exist_ok=True)
        profiler.dump_stats(str(Path(profile_dir) / f"{name.replace('/', '_')}-{os.getpid()}.prof"))


def _main(argv: list[str] | None) -> int:
    from typer.exceptions import TyperException

    try:
        code = app(args=argv, prog_name="cpf", standalone_mode=False)
    except typer.Abort:
        return 130
    except TyperException as exc:          # typer's usage errors (its own click)
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":
            typer.echo(exc.format_message())
            return 2
        where = ctx.command_path if ctx is not None else "cpf"
        message = " ".join(exc.format_message().split())
        hint = f" (see '{where} --help')" if ctx is not None else ""
        typer.echo(f"cpf: error: {message}{hint}", err=True)
        return 2 if ctx is not None else exc.exit_code
    return code if isinstance(code, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
