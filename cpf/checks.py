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


def check_out_file(path: str | Path, option: str = "--out") -> Path:
    """An output file that can be written: not a directory, in a directory that exists or can
    be made (check_out_dir of its parent); not created here."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{option} {path}: is a directory (give a file name)")
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{option} {path}: file is not writable")
    check_out_dir(p.absolute().parent, option)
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


ENV_CONNECT = "CPF_ZENOH_CONNECT"


def check_connect(connect: Iterable[str] | None, option: str = "--connect") -> None:
    """The endpoints a client will use: ``connect`` (the option), else those of
    ``$CPF_ZENOH_CONNECT`` (named as the variable when it is the one that is wrong)."""
    if connect:
        check_endpoints(connect, option)
        return
    env = os.environ.get(ENV_CONNECT, "")
    check_endpoints([e.strip() for e in env.split(",") if e.strip()], ENV_CONNECT)


def check_zenoh_config(path: str | Path | None, option: str = "--zenoh-config") -> None:
    """A Zenoh configuration file Zenoh accepts (it exists, is a file, reads and parses)."""
    if path is None:
        return
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{option} {path}: no such file")
    if not p.is_file():
        raise ConfigError(f"{option} {path}: not a file")
    if not os.access(p, os.R_OK):
        raise ConfigError(f"{option} {path}: cannot be read (permission denied)")
    import zenoh

    from cpf.zbus import zenoh_reason

    try:
        zenoh.Config.from_file(str(p))
    except zenoh.ZError as exc:
        raise ConfigError(f"{option} {path}: refused by Zenoh ({zenoh_reason(exc)})") from None


def check_client(connect: Iterable[str] | None, zenoh_config: str | Path | None,
                 option: str = "--connect") -> None:
    """Everything a Zenoh client is given: its endpoints and its configuration file."""
    check_connect(connect, option)
    check_zenoh_config(zenoh_config)


def check_listen_free(endpoint: str, option: str = "--listen") -> None:
    """An endpoint to listen on whose port nothing holds (a TCP/UDP bind on the same address
    succeeds now): ConfigError naming the option and the endpoint otherwise. Port 0, Unix
    sockets and names that do not resolve here are left to Zenoh."""
    import errno
    import socket

    m = _ENDPOINT.match(endpoint.strip())
    hp = _HOST_PORT.match(m["addr"]) if m and m["proto"] in _IP_PROTOCOLS else None
    if hp is None or int(hp["port"]) == 0:
        return
    host, port = hp["host"].strip("[]"), int(hp["port"])
    kind = socket.SOCK_DGRAM if m["proto"] in ("udp", "quic") else socket.SOCK_STREAM
    try:
        infos = socket.getaddrinfo(host, port, type=kind)
    except OSError:
        return
    for family, socktype, proto, _, address in infos[:1]:
        with socket.socket(family, socktype, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as Zenoh binds
            try:
                sock.bind(address)
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    raise ConfigError(f"{option} {endpoint}: port {port} is in use (another "
                                      f"router, or another program, listens there)") from None
                if exc.errno == errno.EADDRNOTAVAIL:
                    raise ConfigError(f"{option} {endpoint}: {host} is not an address of "
                                      f"this host") from None
                if exc.errno == errno.EACCES:
                    raise ConfigError(f"{option} {endpoint}: port {port} needs privileges "
                                      f"(use a port above 1023)") from None
                raise ConfigError(f"{option} {endpoint}: cannot listen there "
                                  f"({exc.strerror or exc})") from None
