"""The root of the ``cpf`` command and what every subcommand shares.

Errors of cpf (``cpf.errors.CpfError``) and bad arguments (``ValueError``) become one line on
stderr and exit code 2: ``command`` registers a function as a subcommand with that handling
(the one place it is written), ``fail`` does it by hand. ``main`` is the console entry.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import sys
import threading
from collections.abc import Callable
from pathlib import Path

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


def fail(exc: Exception | str) -> None:
    """One line on stderr (``cpf: error: ...``) and exit code 2."""
    typer.echo(f"cpf: error: {exc}", err=True)
    raise typer.Exit(code=2)


def command(group: typer.Typer = app, name: str | None = None) -> Callable:
    """Register ``fn`` as a subcommand of ``group``; a CpfError or ValueError out of it is one
    line and exit code 2 (typer reads the signature through ``functools.wraps``)."""

    def register(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def run(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except (CpfError, ValueError) as exc:
                fail(exc)

        group.command(name)(run)
        return fn

    return register


def subgroup(name: str, help_text: str, cls: type | None = None) -> typer.Typer:
    """A group of subcommands (``cpf NAME ...``); ``cls``: its click group class (a
    ``typer.core.TyperGroup`` subclass, e.g. one with a default subcommand)."""
    group = typer.Typer(no_args_is_help=True, help=help_text, cls=cls)
    app.add_typer(group, name=name)
    return group


QuietOpt = typer.Option(False, "--quiet", help="errors only: nothing on stdout (status lines, "
                                                "confirmations, the children's output); the "
                                                "exit code says how it went")
ConnectOpt = typer.Option(None, "--connect", help="router endpoint(s) (default $CPF_ZENOH_CONNECT or tcp/127.0.0.1:7447)")
ZConfigOpt = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 configuration file")
FleetOpt = typer.Option(None, "--fleet", help="fleet name in the key expressions (default: the scenario name)")
ClockOpt = typer.Option(None, "--clock", help="lockstep | realtime (default: the scenario's clock.mode)")
ScaleOpt = typer.Option(None, "--time-scale", help="realtime: mission seconds per wall second (default: the scenario's clock.time_scale)")
ScenarioArg = typer.Argument(..., metavar="SCENARIO", help="scenario YAML file")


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


def serve(run: Callable[[threading.Event], int], quiet: bool = False,
          fast_exit: bool = False) -> None:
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
        fail(exc)
    except KeyboardInterrupt:
        code = 0
    except RuntimeError as exc:
        typer.echo(f"cpf: error: {exc}", err=True)
        raise typer.Exit(code=1)
    if fast_exit:
        done.set()      # its files written and closed: no interpreter teardown needed
    raise typer.Exit(code=code)


class PlainUsageCommand(typer.core.TyperCommand):
    """Usage lines name a required argument ``SCENARIO`` as the help does, not typer's
    ``{SCENARIO}``; optional ones keep their brackets."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        return [re.sub(r"^\{(.+)\}((?:\.\.\.)?)$", r"\1\2", piece)
                for piece in super().collect_usage_pieces(ctx)]


def plain_usage(typer_app: typer.Typer) -> None:
    """Every command of ``typer_app`` and of its sub-apps uses PlainUsageCommand."""
    for info in typer_app.registered_commands:
        if info.cls in (None, typer.core.TyperCommand):
            info.cls = PlainUsageCommand
    for group in typer_app.registered_groups:
        plain_usage(group.typer_instance)


# set by a command whose outputs are all written and closed and that holds no session or child
# process (cpf simulate, the recorder, the launcher): the program may then leave
# without the interpreter's teardown (clearing numba, llvmlite and numpy: 0.3-0.6 s a process)
done = threading.Event()


def main(argv: list[str] | None = None) -> int:
    """The ``cpf`` console entry: usage errors too are one line on stderr and exit code 2.

    ``CPF_PROFILE_DIR=<dir>`` in the environment runs the command under cProfile and writes
    ``<dir>/<command>-<pid>.prof`` at exit (every process of a launch profiles itself)."""
    from cpf.launched import die_with_launcher

    die_with_launcher()                  # a child of cpf launch ends with it, however it ends
    profile_dir = os.environ.get("CPF_PROFILE_DIR")
    if not profile_dir:
        code = _main(argv)
        if argv is None and done.is_set():      # the program, not a test calling main([...])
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


#: options that name a file or directory: an empty value would be the current directory
PATH_OPTIONS = ("--out", "--secure", "--ca-dir", "--zenoh-config", "--hosts", "--scenario")


def _empty_path_option(args: list[str]) -> str | None:
    """The first path option of ``args`` given an empty value (``--out ''``, ``--out=``)."""
    for n, arg in enumerate(args):
        name, eq, value = arg.partition("=")
        if name in PATH_OPTIONS and ((eq and not value.strip())
                                     or (not eq and n + 1 < len(args) and not args[n + 1].strip())):
            return name
    return None


def _main(argv: list[str] | None) -> int:
    from typer.exceptions import TyperException

    empty = _empty_path_option(sys.argv[1:] if argv is None else argv)
    if empty is not None:
        typer.echo(f"cpf: error: {empty} '': an empty path (it would be the current directory)",
                   err=True)
        return 2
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
