"""``cpf router``: a Zenoh session in router mode (there is no zenohd binary here).

Every other process is a client of it. Once listening it prints its Zenoh id
(``router listening on ENDPOINTS (zid ZID)``): the launcher checks that the router its session
reaches has that id, so it never runs a mission on another launch's router. It runs until ``stop`` is set (the CLI sets it on
SIGINT/SIGTERM with ``cpf.proc.stop_on_signals``).
"""

from __future__ import annotations

import threading

import zenoh

from cpf.zbus import zenoh_config


def serve(listen: list[str], config_file: str | None = None,
          stop: threading.Event | None = None, ready: threading.Event | None = None) -> None:
    """Open the router session on ``listen`` endpoints and hold it until ``stop`` is set."""
    stop = stop or threading.Event()
    with zenoh.open(zenoh_config("router", listen=listen, config_file=config_file)) as session:
        if ready is not None:
            ready.set()
        # the zid lets a launcher check that the router answering is the one it started
        print(f"router listening on {', '.join(listen)} (zid {session.info.zid()})", flush=True)
        while not stop.wait(0.2):
            pass
