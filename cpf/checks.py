"""Checks of command-line options, shared by every ``cpf`` subcommand and the launcher, so a bad
option is one line naming it (``ConfigError``, exit code 2) before anything starts."""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path

from cpf.errors import ConfigError

CLOCKS = ("lockstep", "realtime")
MIN_TIME_SCALE = 1e-3           # mission seconds per wall second
MAX_TIME_SCALE = 10_000.0
MAX_FLEET_NAME_CHARS = 128      # a scenario's name, --fleet: one chunk of every key expression
# The gains a1, a2 of law (10) [1/s]: far beyond any mission either way, near enough that the
# products of eq. (14) (a1^2 a2, 2 a1 a2) neither overflow nor vanish.
CC_GAIN_RANGE = (1e-9, 1e9)

# Zenoh locators: <protocol>/<address>[?<metadata>][#<config>] (only what cpf uses is checked:
# an IP or host name and a port for the IP transports).
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_ENDPOINT = re.compile(r"^(?P<proto>[a-z0-9-]+)/(?P<addr>[^?#]+)(?P<rest>[?#].*)?$")
_HOST_PORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(?P<port>\d{1,5})$")


def check_runtime(clock: str, time_scale: float) -> None:
    """--clock and --time-scale."""
    if clock not in CLOCKS:
        raise ConfigError(f"--clock {clock!r}: expected {' or '.join(CLOCKS)}")
    if not (MIN_TIME_SCALE <= time_scale <= MAX_TIME_SCALE):      # also refuses NaN
        raise ConfigError(f"--time-scale {time_scale}: must be at least {MIN_TIME_SCALE:g} and "
                          f"at most {MAX_TIME_SCALE:g}")


def check_fleet_name(name: str | None, option: str = "--fleet") -> None:
    """A fleet name (``--fleet``), which every key expression of the fleet carries."""
    if name is not None and len(name) > MAX_FLEET_NAME_CHARS:
        raise ConfigError(f"{option}: a name of {len(name)} characters (at most "
                          f"{MAX_FLEET_NAME_CHARS})")


RT_PRIORITY_RANGE = (1, 99)     # SCHED_FIFO's priorities on Linux


def check_rt_priority(priority: int | None) -> None:
    """--rt-priority: a SCHED_FIFO priority, or None (the default scheduler)."""
    lo, hi = RT_PRIORITY_RANGE
    if priority is not None and not lo <= priority <= hi:
        raise ConfigError(f"--rt-priority {priority}: a SCHED_FIFO priority is {lo}-{hi}")


def check_port(port: int | None, option: str) -> None:
    if port is not None and not 1 <= port <= 65535:
        raise ConfigError(f"{option} {port}: not a TCP port (1-65535)")


def check_endpoint(endpoint: str, option: str, *, listen: bool = False) -> str:
    """A Zenoh endpoint such as ``tcp/127.0.0.1:7447``; ConfigError naming the option."""
    m = _ENDPOINT.match(endpoint.strip()) if isinstance(endpoint, str) else None
    if m is None:
        raise ConfigError(f"{option} {endpoint!r}: expected <protocol>/<address>, "
                          f"e.g. tcp/127.0.0.1:7447")
    proto, addr = m["proto"], m["addr"]
    if proto in _IP_PROTOCOLS:
        hp = _HOST_PORT.match(addr)
        if hp is None:
            raise ConfigError(f"{option} {endpoint!r}: expected {proto}/<host>:<port>")
        port = int(hp["port"])
        if not (0 if listen else 1) <= port <= 65535:
            raise ConfigError(f"{option} {endpoint!r}: port {port} out of range")
    elif proto != "unixsock-stream":
        raise ConfigError(f"{option} {endpoint!r}: unknown protocol {proto!r} "
                          f"({', '.join(_IP_PROTOCOLS)}, unixsock-stream)")
    return endpoint.strip()


def check_endpoints(endpoints: Iterable[str] | None, option: str, *, listen: bool = False) -> None:
    for e in endpoints or ():
        check_endpoint(e, option, listen=listen)


def check_out_dir(path: str | Path, option: str = "--out") -> Path:
    """An output directory that exists or can be made, and can be written; not created here."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ConfigError(f"{option} {path}: exists and is not a directory")
        if not os.access(p, os.W_OK | os.X_OK):
            raise ConfigError(f"{option} {path}: directory is not writable")
        return p
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: cannot be created ({parent} is not writable)")
    return p


def make_out_dir(path: str | Path, option: str = "--out") -> Path:
    """check_out_dir, then create it and prove it takes a file (read-only file systems, root)."""
    p = check_out_dir(path, option)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise ConfigError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    return p
