"""``cpf router``: a Zenoh session in router mode (there is no zenohd binary here).

Every other process is a client of it. Once listening it prints its Zenoh id
(``router listening on ENDPOINTS (zid ZID)``): the launcher checks that the router its session
reaches has that id, so it never runs a mission on another launch's router. It runs until ``stop`` is set (the CLI sets it on
SIGINT/SIGTERM with ``cpf.proc.stop_on_signals``).
"""

from __future__ import annotations

import faulthandler
import threading

import zenoh

from cpf.errors import ConfigError
from cpf.zbus import DEFAULT_ENDPOINT, config_endpoints, zenoh_config, zenoh_reason


CLOSE_GRACE_S = 3.0   # how long closing the router's session may take once stopped [s]


def serve(listen: list[str] | None, config_file: str | None = None,
          stop: threading.Event | None = None, ready: threading.Event | None = None,
          connect: list[str] | None = None, exit_grace_s: float | None = None) -> None:
    """Open the router session on ``listen`` endpoints and hold it until ``stop`` is set.
    ``listen`` None: the configuration file's listen endpoints (a ``cpf secure init`` router
    file has them), else ``tcp/127.0.0.1:7447``. ``connect``: other routers to link to (a
    router per host, ``deploy.hosts``). ConfigError naming the endpoints when Zenoh cannot
    listen there (a port in use, an address not of this host), in one line."""
    stop = stop or threading.Event()
    if not listen and not config_file:
        listen = [DEFAULT_ENDPOINT]
    cfg = zenoh_config("router", connect=connect or None, listen=listen, config_file=config_file)
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        where = ", ".join(config_endpoints(cfg, ("listen",))) or "(no endpoint)"
        raise ConfigError(f"router: cannot listen on {where}: {zenoh_reason(exc)}") from None
    with session:
        if ready is not None:
            ready.set()
        # the zid lets a launcher check that the router answering is the one it started
        print(f"router listening on {', '.join(config_endpoints(cfg, ('listen',)))} "
              f"(zid {session.info.zid()})", flush=True)
        while not stop.wait(0.2):
            pass
        # closing the session can hang in Zenoh's native code (seen once in tens of launches:
        # a router left on its port after its launcher died): in a router process
        # (``exit_grace_s``, ``cpf router``) a C-level watchdog, which needs no GIL, ends it
        # that long after the stop, its threads' stacks on stderr
        if exit_grace_s is not None:
            faulthandler.dump_traceback_later(exit_grace_s, exit=True)
