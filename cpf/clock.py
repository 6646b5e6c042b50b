"""Injected clocks. Loops ask a clock for the time and wait on it; physics never reads time.

- ``WallClock``: this host's Unix time [s]; ``sleep_until`` really waits. ``WALL`` is the one
  every process gets unless it is given another (a test gives a ``SimClock``); ``MONOTONIC``
  the one their timeouts and graces run on.
- ``SimClock``: time advanced by its owner; ``sleep_until`` returns at once, having moved the
  time forward (trio's ``MockClock`` with autojump). The in-process run's mission time, and
  the wall clock a test gives a realtime loop so that it runs instantly.
- ``RealtimeClock``: scaled mission time [s] since a Unix epoch on a wall clock (by default
  ``WALL`` and its construction; in a distributed mission, the epoch netem publishes),
  ``time_scale`` > 1 running faster than real time.

Fixed-rate loops schedule deadlines as ``t0 + k*dt`` (``Ticker``), count overruns and say how
late each tick started. A wait is interruptible: given the process's stop event (SIGINT /
SIGTERM), ``sleep_until`` returns as soon as it is set, however far the deadline (a forged
epoch can no longer make a process deaf). In lockstep a process's time is its tick count,
advanced by the data (netem's clock message closes each tick), not by a clock.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None: ...


class SystemClock:
    """One of this host's clocks [s]; ``sleep_until`` really waits for it."""

    def __init__(self, read=time.time) -> None:
        self._read = read

    def now(self) -> float:
        return self._read()

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        """Wait until this clock reads t_s, or until ``stop`` is set."""
        delay = t_s - self._read()
        if delay > 0:
            if stop is None:
                time.sleep(delay)
            else:
                stop.wait(delay)


class WallClock(SystemClock):
    """This host's Unix time [s] (``time.time``)."""

    def __init__(self) -> None:
        super().__init__(time.time)


WALL = WallClock()
MONOTONIC = SystemClock(time.monotonic)
"""This host's monotonic time [s]: the loops' timeouts and graces, which must not jump with the
wall clock."""
perf_s = time.perf_counter
unix_ns = time.time_ns
"""This host's Unix time [ns] (recording stamps)."""
"""A stopwatch [s] for measuring how long a computation took (telemetry's compute_ms)."""


@dataclass
class SimClock:
    """Simulated time [s], advanced by its owner or by waiting on it."""

    t_s: float = 0.0

    def now(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        self.t_s = max(self.t_s, t_s)


@dataclass
class RealtimeClock:
    """Scaled mission time [s] since ``epoch_unix_s`` on ``wall`` (None: the wall's now)."""

    time_scale: float = 1.0
    epoch_unix_s: float | None = None
    wall: Clock = WALL

    def __post_init__(self) -> None:
        if self.epoch_unix_s is None:
            self.epoch_unix_s = self.wall.now()

    def now(self) -> float:
        return (self.wall.now() - self.epoch_unix_s) * self.time_scale

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        """Wait until mission time t_s, or until ``stop`` is set."""
        self.wall.sleep_until(self.epoch_unix_s + t_s / self.time_scale, stop)


@dataclass
class Ticker:
    """Deadlines t0 + k dt on a clock; counts ticks started late (overruns: more than half a
    period after their deadline) and says how late the last one started (``late_s``)."""

    clock: Clock
    dt_s: float
    t0_s: float = 0.0
    k: int = 0
    overruns: int = 0
    stop: threading.Event | None = None   # set: the wait returns at once (check it after)
    late_s: float = 0.0                   # clock time from the last deadline to its start [s]

    def wait_next(self) -> float:
        """Wait for the next deadline and return it (the tick's nominal time); returns early
        when ``stop`` is set (the caller checks ``stop`` and leaves its loop)."""
        deadline = self.t0_s + self.k * self.dt_s
        if self.clock.now() > deadline + 0.5 * self.dt_s:
            self.overruns += 1
        self.clock.sleep_until(deadline, self.stop)
        self.late_s = self.clock.now() - deadline
        self.k += 1
        return deadline
