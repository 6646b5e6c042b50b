"""Medium access of the acoustic modems: when may a vehicle transmit, and which arrivals does a
receiver lose to the medium (its own transmission, another arrival)?

- ``none``: no medium model (every packet the agent sends goes out at once; no collisions, no
  half-duplex). What netem did before it knew modems.
- ``aloha``: the modem transmits when the agent sends, unless it is still transmitting the
  previous packet; then it holds the newest and sends it as soon as it is free.
- ``tdma``: a cycle of ``len(order) * slot_s``; vehicle ``order[i]`` may transmit only at the
  start of slot i (``t = c * cycle_s + i * slot_s``), and sends the newest packet it holds.
  ``guard_s`` is the part of a slot left silent for propagation: air time + guard <= slot.

A modem that is transmitting cannot receive (``half_duplex``); two arrivals that overlap at a
receiver are both lost unless one's SNR exceeds the other's by ``capture_db`` (then that one
survives). Without a physical channel every SNR is equal: overlaps are always collisions.

Pure functions of time; the state (held packets, last slot used, arrivals) lives in the relay.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from cpf.errors import ConfigError

MAC_TYPES = ("none", "aloha", "tdma")

#: Time resolution [s]: a slot start within this much after t counts as reached at t.
MAC_EPS_S = 1e-9


@dataclass(frozen=True)
class MacParams:
    """The scenario's ``link.mac``."""

    type: str = "none"
    slot_s: float = 2.0                  # tdma: slot length [s]
    guard_s: float = 0.0                 # tdma: silent tail of each slot [s]
    order: tuple[int, ...] = ()          # tdma: slot order (vehicle ids); default ascending id
    half_duplex: bool = True             # aloha/tdma: a transmitting modem cannot receive
    capture_db: float = 10.0             # aloha/tdma: SNR margin that survives an overlap [dB]

    def __post_init__(self) -> None:
        if self.type not in MAC_TYPES:
            raise ConfigError(f"type = {self.type!r}: must be one of {list(MAC_TYPES)}")
        if not (math.isfinite(self.slot_s) and self.slot_s > 0):
            raise ConfigError(f"slot_s = {self.slot_s!r}: must be > 0")
        if not (0 <= self.guard_s < self.slot_s):
            raise ConfigError(f"guard_s = {self.guard_s!r}: must be in [0, slot_s)")
        if len(set(self.order)) != len(self.order):
            raise ConfigError(f"order = {list(self.order)}: a vehicle appears twice")
        if not self.capture_db >= 0:
            raise ConfigError(f"capture_db = {self.capture_db!r}: must be >= 0")

    @property
    def active(self) -> bool:
        """Does the medium matter (holding, half-duplex, collisions)?"""
        return self.type != "none"

    def slot_order(self, ids: Sequence[int]) -> tuple[int, ...]:
        """The vehicles in slot order: ``order`` if given (it must name every vehicle of
        ``ids``), else ascending id."""
        if not self.order:
            return tuple(sorted(ids))
        missing = set(ids) - set(self.order)
        if missing:
            raise ConfigError(f"order = {list(self.order)}: must list every vehicle "
                              f"(missing {sorted(missing)})")
        return tuple(self.order)

    def cycle_s(self, n_vehicles: int) -> float:
        return self.slot_s * n_vehicles

    def describe(self) -> str:
        if self.type == "none":
            return "mac: none"
        hd = "half-duplex" if self.half_duplex else "full-duplex"
        if self.type == "aloha":
            return f"mac: aloha, {hd}, capture {self.capture_db:g} dB"
        return (f"mac: tdma, {self.slot_s:g} s slots (guard {self.guard_s:g} s), {hd},"
                f" capture {self.capture_db:g} dB")


def latest_slot_start_s(t_s: float, index: int, n_slots: int, slot_s: float) -> float | None:
    """The latest start [s] at or before t_s (within MAC_EPS_S) of slot ``index`` of a cycle of
    ``n_slots`` slots of ``slot_s``; None before the first one."""
    cycle_s = n_slots * slot_s
    first = index * slot_s
    if t_s + MAC_EPS_S < first:
        return None
    c = math.floor((t_s + MAC_EPS_S - first) / cycle_s)
    return first + c * cycle_s


def overlaps(a0: float, a1: float, b0: float, b1: float) -> bool:
    """Do the half-open intervals [a0, a1) and [b0, b1) overlap by more than MAC_EPS_S (empty
    ones never do)?"""
    return a0 < b1 - MAC_EPS_S and b0 < a1 - MAC_EPS_S
