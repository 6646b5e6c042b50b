"""The two schedulers of a mission's loops, outside the tick itself.

A loop's tick is a ``Node``: an agent (one vehicle, or the whole fleet in one process), a plant,
netem, or a ``Pipeline`` of several run on one thread. A node knows what a tick needs and what
it does; a scheduler decides when it runs:

- ``run_lockstep``: tick k runs when the node's inputs of tick k are in (``wait``): time is the
  tick count, t_k = k dt, advanced by the data itself (a ``SimClock`` the scheduler moves). A
  wait is reported in one line (who waits for what) every ``guard_s`` and goes on; with
  ``stall_s`` (the scenario's ``clock.stall_s``) a tick that waits that long ends the loop as
  ``stalled`` (a forged clock or a lost peer must not freeze a mission forever); the first
  tick may wait ``start_s`` longer, while the fleet starts.
- ``run_realtime``: tick k runs at its deadline t0 + k dt on a mission clock (``Ticker``); the
  node reads the newest of its inputs.
Both leave the loop when a tick says so (``Ended``: the node's reason), when ``stop`` is set,
or after the last tick. In-process (``cpf simulate``), the whole mission is a ``Pipeline`` of
netem and the fleet on the in-memory bus under ``run_lockstep``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from cpf.clock import SimClock, Ticker

GUARD_S = 30.0      # lockstep: a wait this long [s] is reported
START_S = 120.0     # lockstep: the first tick may wait this much longer (the fleet starting up)


@dataclass(frozen=True)
class Ended:
    """Why a loop ended: ``finished`` (its last tick), ``stopped`` (the stop event),
    ``stalled`` (no progress within the bound), or a node's own reason ("diverged",
    "departed", ...); ``k`` the tick it ended at; ``detail`` one line about it."""

    why: str
    k: int
    detail: str = ""


class Node(Protocol):
    name: str

    def wait(self, k: int, timeout_s: float, stop: threading.Event) -> bool:
        """Lockstep: block until the inputs of tick k are in (True), or timeout_s [s] / stop."""

    def awaiting(self, k: int) -> str:
        """What tick k still waits for (the line of a long wait)."""

    def step(self, k: int, t_s: float) -> Ended | None:
        """Run tick k at mission time t_s [s]; an ``Ended`` leaves the loop after it."""


def run_lockstep(node: Node, ticks: Iterable[int], dt_s: float, stop: threading.Event, *,
                 clock: SimClock | None = None, guard_s: float = GUARD_S,
                 stall_s: float | None = None, start_s: float = START_S,
                 say: Callable[[str], None] = lambda line: print(line, flush=True)) -> Ended:
    """Run ``node``'s ticks in lockstep (module docstring); ``clock`` is moved to t_k before
    tick k (the loop's mission time). The first tick's stall bound is ``start_s`` longer: its
    wait includes the other processes starting."""
    clock = clock or SimClock()
    slice_s = guard_s if stall_s is None else min(guard_s, stall_s)
    k = -1
    for n, k in enumerate(ticks):
        waited, next_say = 0.0, guard_s
        bound_s = None if stall_s is None else stall_s + (start_s if n == 0 else 0.0)
        while not node.wait(k, slice_s, stop):
            if stop.is_set():
                return Ended("stopped", k)
            waited += slice_s
            if bound_s is not None and waited >= bound_s - 1e-9:
                return Ended("stalled", k, f"{node.name}: stalled at tick {k}: "
                                           f"{node.awaiting(k)} for {waited:g} s")
            if waited >= next_say - 1e-9:
                say(f"{node.name}: tick {k}: {node.awaiting(k)}: still waiting after {waited:g} s")
                next_say += guard_s
        if stop.is_set():
            return Ended("stopped", k)
        t_s = k * dt_s
        clock.sleep_until(t_s)
        ended = node.step(k, t_s)
        if ended is not None:
            return ended
    return Ended("finished", k + 1)


def run_realtime(node: Node, ticker: Ticker, ticks: int | None, stop: threading.Event) -> Ended:
    """Run ``node``'s ticks at the deadlines of ``ticker`` (t0 + k dt on its mission clock),
    ``ticks`` of them (None: until the node ends the loop)."""
    while ticks is None or ticker.k < ticks:
        t_s = ticker.wait_next()
        if stop.is_set():
            return Ended("stopped", ticker.k - 1)
        ended = node.step(ticker.k - 1, t_s)
        if ended is not None:
            return ended
    return Ended("finished", ticker.k)


class Pipeline:
    """Several nodes as one, run in order on one thread each tick (the in-process mission:
    each node's inputs are there once the nodes before it have run, on the in-memory bus)."""

    def __init__(self, nodes: Sequence[Node]) -> None:
        self.nodes = list(nodes)
        self.name = "+".join(n.name for n in self.nodes)

    def wait(self, k: int, timeout_s: float, stop: threading.Event) -> bool:
        return True

    def awaiting(self, k: int) -> str:
        return "nothing"

    def step(self, k: int, t_s: float) -> Ended | None:
        for node in self.nodes:
            if not node.wait(k, 0.0, _NEVER):
                raise RuntimeError(f"in-process tick {k}: {node.name} lacks {node.awaiting(k)}")
            ended = node.step(k, t_s)
            if ended is not None:
                return ended
        return None


_NEVER = threading.Event()
