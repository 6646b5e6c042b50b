"""Injected clocks. Loops ask a clock for the time and wait on it; physics never reads time.

- ``SimClock``: simulated time advanced by its owner (the in-process simulation, or the
  lockstep master); ``sleep_until`` returns at once, having moved the time forward.
- ``RealtimeClock``: scaled wall-clock time since a Unix epoch (by default its construction;
  in a distributed mission, the epoch netem publishes), ``time_scale`` > 1 running faster than
  real time; ``sleep_until`` really waits.

Fixed-rate loops schedule deadlines as ``t0 + k*dt`` (``Ticker``) and count overruns. A wait
is interruptible: given the process's stop event (SIGINT/SIGTERM), ``sleep_until`` returns as
soon as it is set, however far the deadline (a forged epoch can no longer make a process deaf).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None: ...


@dataclass
class SimClock:
    """Simulated mission time [s]."""

    t_s: float = 0.0

    def now(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        self.t_s = max(self.t_s, t_s)


@dataclass
class RealtimeClock:
    """Scaled wall-clock mission time [s] since ``epoch_unix_s``."""

    time_scale: float = 1.0
    epoch_unix_s: float = field(default_factory=time.time)

    def now(self) -> float:
        return (time.time() - self.epoch_unix_s) * self.time_scale

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        """Wait until mission time t_s, or until ``stop`` is set."""
        delay = (t_s - self.now()) / self.time_scale
        if delay > 0:
            if stop is None:
                time.sleep(delay)
            else:
                stop.wait(delay)


@dataclass
class Ticker:
    """Deadlines t0 + k dt on a clock; counts ticks started late (overruns)."""

    clock: Clock
    dt_s: float
    t0_s: float = 0.0
    k: int = 0
    overruns: int = 0
    stop: threading.Event | None = None   # set: the wait returns at once (check it after)

    def wait_next(self) -> float:
        """Wait for the next deadline and return it (the tick's nominal time); returns early
        when ``stop`` is set (the caller checks ``stop`` and leaves its loop)."""
        deadline = self.t0_s + self.k * self.dt_s
        if self.clock.now() > deadline + 0.5 * self.dt_s:
            self.overruns += 1
        self.clock.sleep_until(deadline, self.stop)
        self.k += 1
        return deadline
