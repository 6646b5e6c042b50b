"""What every cpf process shares: its Zenoh session and bus, its stop signal, its clock, and
waiting for the processes it needs.

Mission time: in ``lockstep`` time is the tick count (t_k = k dt), advanced by the data itself
(netem's clock message closes each tick); in ``realtime`` netem publishes the mission epoch
(a Unix time) once every agent is up, and every process runs a ``cpf.clock.RealtimeClock``
from it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from cpf import keys
from cpf.wire import decode_json
from cpf.zbus import ZenohBus, client_config, open_session

START_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Runtime:
    """Options shared by the processes of a mission."""

    fleet: str
    clock: str = "lockstep"          # lockstep | realtime
    time_scale: float = 1.0
    connect: tuple[str, ...] | None = None
    zenoh_config: str | None = None


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (the process then leaves its loops and closes)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


@contextmanager
def open_bus(rt: Runtime) -> Iterator[ZenohBus]:
    """A client session to the router and its bus; both closed on every path out."""
    with open_session(client_config(rt.connect, rt.zenoh_config)) as session:
        bus = ZenohBus(session)
        try:
            yield bus
        finally:
            bus.close()


def wait_alive(bus: ZenohBus, tokens: Iterable[str], stop: threading.Event,
               timeout_s: float = START_TIMEOUT_S) -> None:
    """Block until every liveliness token is seen; RuntimeError naming the missing ones."""
    tokens = list(tokens)
    pattern = "/".join(tokens[0].split("/")[:3]) + "/**" if tokens else "**"
    bus.watch_alive(pattern)
    if not bus.wait_until(lambda: set(tokens) <= bus.alive(pattern), timeout_s, stop):
        if stop.is_set():
            raise KeyboardInterrupt
        missing = sorted(set(tokens) - bus.alive(pattern))
        raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {', '.join(missing)}")


class EpochListener:
    """Realtime: receives the mission epoch from netem's clock key."""

    def __init__(self, bus: ZenohBus, fleet: str) -> None:
        self.epoch_unix_s: float | None = None
        bus.subscribe(keys.clock(fleet), self._on_clock)

    def _on_clock(self, _key: str, payload: bytes) -> None:
        msg = decode_json(payload)
        if msg and isinstance(msg.get("epoch_unix_s"), (int, float)) and self.epoch_unix_s is None:
            self.epoch_unix_s = float(msg["epoch_unix_s"])
