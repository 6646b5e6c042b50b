"""What every cpf process shares: its Zenoh session and bus, its stop signal, its clock, and
waiting for the processes it needs.

Mission time: in ``lockstep`` time is the tick count (t_k = k dt), advanced by the data itself
(netem's clock message closes each tick); in ``realtime`` netem publishes the mission epoch
(a Unix time) once every agent is up, and every process runs a ``cpf.clock.RealtimeClock``
from it.
"""

from __future__ import annotations

import faulthandler
import math
import signal
import threading

from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypeVar

from cpf import keys
from cpf.bus import Bus, InMemoryBus
from cpf.clock import WALL
from cpf.wire import decode_json
from cpf.zbus import ZenohBus, open_client

T = TypeVar("T")
START_TIMEOUT_S = 60.0
LIVENESS_S = 30.0     # lockstep: a wait on data this long is reported (and goes on)


@dataclass(frozen=True)
class Runtime:
    """Options shared by the processes of a mission."""

    fleet: str
    clock: str = "lockstep"          # lockstep | realtime
    time_scale: float = 1.0
    connect: tuple[str, ...] | None = None
    zenoh_config: str | None = None
    connect_retry_s: float | None = None       # how long to wait for the router at start [s]
                                               # (None: $CPF_CONNECT_RETRY_S, else 10)


def set_rt_priority(priority: int | None, who: str) -> bool:
    """Run the calling thread, and every thread it starts from now on (Zenoh's, the callbacks'),
    under SCHED_FIFO at ``priority`` (1-99, ``cpf.checks.check_rt_priority``): a realtime loop
    then starts its ticks on time while the machine is busy with the rest of the fleet, as a
    vehicle's control loop is run. Call it before the Zenoh session opens. None: nothing.
    Without the permission (root or CAP_SYS_NICE) or on a system without SCHED_FIFO it says so
    in one line and returns False: the process runs on, under the default scheduler."""
    if priority is None:
        return False
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, AttributeError, OSError) as exc:
        why = "not permitted (needs root or CAP_SYS_NICE)" if isinstance(exc, PermissionError) \
            else f"not available here ({exc})"
        print(f"{who}: --rt-priority {priority}: {why}; running under the default scheduler",
              flush=True)
        return False


def settle_heap() -> None:
    """Collect once, then put every object alive now (modules, the scenario, numba's kernels,
    the session) out of the cyclic collector's reach (``gc.freeze``); call it when a process's
    set-up is done and its loop begins. Its later collections then traverse only what the loop
    allocated since: a full collection of a set-up agent's heap stops every thread for 20-100 ms
    (the GIL is held), a realtime loop's overrun each time."""
    import gc

    gc.collect()
    gc.freeze()


_M_ARENA_MAX, _M_MMAP_THRESHOLD = -8, -3      # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD_BYTES = 128 * 1024


def tame_malloc(arenas: int) -> bool:
    """For a long-running process whose bytes are allocated on one thread (Zenoh's)
    and freed on another (its loop), with large buffers coming and going (MCAP chunks, their
    compression): at most ``arenas`` glibc malloc arenas from now on (``M_ARENA_MAX``; otherwise
    a heap per thread whose freed memory the others do not reuse), and allocations from
    MMAP_THRESHOLD_BYTES up always mapped on their own and returned on free (``M_MMAP_THRESHOLD``
    fixed; glibc otherwise raises it after the first large free, and the large buffers then
    leave holes in the heap). Without these the RSS creeps up over hours. False where the C
    library is not glibc (nothing done)."""
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(_M_ARENA_MAX, int(arenas))) and \
            bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))
    except (OSError, AttributeError):
        return False


STACKS_SIGNAL = signal.SIGUSR1
"""On this signal a cpf process writes the Python stack of every thread to stderr and goes on
(``faulthandler``: it works while the main thread is blocked in native code, where a Python
signal handler, and so SIGTERM, waits). The launcher sends it to a child that ignored SIGTERM
for its grace, before SIGKILL, so the log says where it hung."""


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (the process then leaves its loops and closes); also
    the thread stacks on STACKS_SIGNAL."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        faulthandler.register(STACKS_SIGNAL, all_threads=True)
    except (AttributeError, ValueError, OSError):     # stderr is no file (a test's capture)
        pass
    return stop


@contextmanager
def interrupt_on_signals(stop: threading.Event | None = None) -> Iterator[None]:
    """Within it SIGINT and SIGTERM raise KeyboardInterrupt in the main thread (and set
    ``stop``), for a stage that does not look at a stop event (a mission's outputs: metrics,
    certificate, figures); a stop already set on entry raises at once. The previous handlers
    are back on the way out. Work in native code the handler would wait for runs where the
    signal can end it (``cpf.forked``)."""
    from cpf.forked import INTERRUPTED, raise_if_interrupted

    def interrupt(*_) -> None:
        INTERRUPTED.set()                 # kept: a raise Python ignores is raised again later
        if stop is not None:
            stop.set()
        raise KeyboardInterrupt

    INTERRUPTED.clear()
    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if stop is not None and stop.is_set():
            raise KeyboardInterrupt
        yield
        raise_if_interrupted()            # one that was swallowed inside the stage
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def open_bus(rt: Runtime, stop: threading.Event | None = None,
             bus: InMemoryBus | None = None) -> Iterator[Bus]:
    """A client session to the router and its bus; both closed on every path out. The router
    is retried for ``rt.connect_retry_s`` (RouterUnreachable naming the endpoints after that);
    ``stop`` set meanwhile ends the wait (KeyboardInterrupt: the process exits 0).

    ``bus``: run on this in-memory bus instead (a process loop in a test); on the way out the
    loop's liveliness tokens are withdrawn, as closing its session would."""
    if bus is not None:
        try:
            yield bus
        finally:
            bus.close()
        return
    with open_client(rt.connect, rt.zenoh_config, rt.connect_retry_s, stop) as session:
        bus = ZenohBus(session)
        try:
            yield bus
        finally:
            bus.close()


def wait_alive(bus: Bus, tokens: Iterable[str], stop: threading.Event,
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


def wait_reporting(attempt: Callable[[float], T | None], stop: threading.Event, what: str,
                   guard_s: float = LIVENESS_S) -> T | None:
    """Lockstep: ``attempt(timeout_s)`` until it gives what the loop waits for (data ends the
    wait, not a timer); every ``guard_s`` without it, one line says what is still awaited
    (a liveness guard, not a deadline: the mission cannot go on without it). None on stop."""
    while True:
        got = attempt(guard_s)
        if got is not None and got is not False:
            return got
        if stop.is_set():
            return None
        print(f"{what}: still waiting after {guard_s:g} s", flush=True)


EPOCH_SKEW_S = 10.0   # an announced epoch further than this from the local wall clock is refused


class EpochListener:
    """Realtime: receives the mission epoch from netem's clock key.

    netem announces the epoch (its wall clock plus half a second) once every agent is up, and
    again every second; every process waits for it before its first tick. An epoch is taken
    only when it is a finite Unix time within ``EPOCH_SKEW_S`` of this process's wall clock
    (every process of a mission starts within seconds of the others, on synchronised clocks),
    and only the first one: a forged epoch 10**6 s ahead is refused (``rejected["epoch_far"]``),
    a later different one counted (``rejected["epoch_conflict"]``) and described in ``conflict``
    (two sources of the epoch: the run reports it)."""

    def __init__(self, bus: Bus, fleet: str, skew_s: float = EPOCH_SKEW_S,
                 wall_clock=WALL.now) -> None:
        self.epoch_unix_s: float | None = None
        self.conflict: str | None = None         # the first conflict, in one line
        self.skew_s, self._wall = skew_s, wall_clock
        self.rejected: Counter = Counter()
        bus.subscribe(keys.clock(fleet), self._on_clock)

    def _on_clock(self, _key: str, payload: bytes) -> None:
        msg = decode_json(payload)
        if msg is None or "epoch_unix_s" not in msg:
            return                               # a lockstep clock message, or garbage
        epoch = msg["epoch_unix_s"]
        if isinstance(epoch, bool) or not isinstance(epoch, (int, float)) or not math.isfinite(epoch):
            self.rejected["epoch_malformed"] += 1
        elif abs(float(epoch) - self._wall()) > self.skew_s:
            self.rejected["epoch_far"] += 1
        elif self.epoch_unix_s is None:
            self.epoch_unix_s = float(epoch)
        elif float(epoch) != self.epoch_unix_s:
            self.rejected["epoch_conflict"] += 1
            if self.conflict is None:
                self.conflict = (f"two mission epochs: {self.epoch_unix_s:.3f} and "
                                 f"{float(epoch):.3f} (Unix s); the first is followed")
