"""The lockstep scheduler's stall bound and the conflicts an agent's clock inputs can show
(issue 23, items 1 and 2)."""

from __future__ import annotations

import json
import threading

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.proc import EpochListener
from cpf.schedule import Ended, run_lockstep
from vehicle_agent.node import ClockGate


class Starved:
    """A node whose inputs of tick ``from_k`` on never come."""

    name = "starved"

    def __init__(self, from_k: int) -> None:
        self.from_k, self.stepped = from_k, []

    def wait(self, k: int, timeout_s: float, stop: threading.Event) -> bool:
        if k < self.from_k:
            return True
        stop.wait(timeout_s)
        return False

    def awaiting(self, k: int) -> str:
        return "the moon"

    def step(self, k: int, t_s: float) -> Ended | None:
        self.stepped.append(k)
        return None


def test_a_tick_whose_inputs_never_come_ends_the_loop_as_stalled():
    lines: list[str] = []
    node = Starved(3)
    ended = run_lockstep(node, range(10), 0.1, threading.Event(), guard_s=0.05, stall_s=0.2,
                         start_s=0.0, say=lines.append)
    assert ended.why == "stalled" and ended.k == 3
    assert node.stepped == [0, 1, 2]
    assert ended.detail.startswith("starved: stalled at tick 3: the moon for 0.2")
    # reported every guard_s until the bound: 0.05, 0.10, 0.15
    assert len(lines) == 3 and all("still waiting" in line for line in lines)


def test_the_first_tick_may_wait_longer_while_the_fleet_starts():
    lines: list[str] = []
    ended = run_lockstep(Starved(0), range(10), 0.1, threading.Event(), guard_s=0.05,
                         stall_s=0.1, start_s=0.2, say=lines.append)
    assert ended.why == "stalled" and ended.k == 0 and "for 0.3" in ended.detail
    assert len(lines) == 5


def test_without_a_stall_bound_the_loop_waits_on_until_stopped():
    stop = threading.Event()
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        if len(lines) == 4:
            stop.set()

    ended = run_lockstep(Starved(0), range(10), 0.1, stop, guard_s=0.02, say=say)
    assert ended.why == "stopped" and len(lines) == 4


def _clock(k: int, delivered: dict) -> bytes:
    return json.dumps({"k": k, "t_s": k * 0.1, "delivered": delivered}).encode()


def test_two_different_clock_messages_for_a_tick_are_a_conflict_and_the_larger_count_holds():
    bus = InMemoryBus()
    gate = ClockGate(bus, "f", vehicle=2, ticks=100, neighbours=2)
    bus.publish(keys.clock("f"), _clock(5, {"1": 0, "2": 0, "3": 0}))     # forged: nothing
    bus.publish(keys.clock("f"), _clock(5, {"1": 0, "2": 0, "3": 0}))     # a repeat: no conflict
    assert gate.conflict is None and gate.ready(5, 0)
    bus.publish(keys.clock("f"), _clock(5, {"1": 4, "2": 7, "3": 3}))     # netem's own
    assert gate.refused["clock_conflict"] == 1
    assert gate.conflict == ("two clock messages for tick 5: delivered {'1': 0, '2': 0, '3': 0} "
                             "and {'1': 4, '2': 7, '3': 3}")
    assert not gate.ready(5, 6) and gate.ready(5, 7)       # waits for what netem delivered
    bus.publish(keys.clock("f"), _clock(5, {"1": 0, "2": 1, "3": 0}))
    assert gate.refused["clock_conflict"] == 2 and gate.ready(5, 7)     # never lowered


def test_a_second_different_epoch_is_described_as_a_conflict():
    bus = InMemoryBus()
    listener = EpochListener(bus, "f", wall_clock=lambda: 1_000_000.0)
    bus.publish(keys.clock("f"), json.dumps({"k": 0, "t_s": 0.0, "epoch_unix_s": 1_000_005.0}).encode())
    bus.publish(keys.clock("f"), json.dumps({"k": 0, "t_s": 0.0, "epoch_unix_s": 1_000_005.0}).encode())
    assert listener.conflict is None
    bus.publish(keys.clock("f"), json.dumps({"k": 0, "t_s": 0.0, "epoch_unix_s": 1_000_000.5}).encode())
    assert listener.epoch_unix_s == 1_000_005.0 and listener.rejected["epoch_conflict"] == 1
    assert listener.conflict == ("two mission epochs: 1000005.000 and 1000000.500 (Unix s); "
                                 "the first is followed")
