"""The Zenoh plant backend ("zenoh" in ``vehicle_agent.backend``): ``cpf plant`` (the simulated
Sirene) over the bus.

States arrive as ``cpf.wire.StateMsg`` on ``cpf/<fleet>/v/<id>/state`` (decoded and counted by
a ``SealedDecoder``; the last few are kept by tick); commands go out as ``CommandMsg`` on
``…/cmd``. The vehicle link is alive while the plant's liveliness token is.
"""

from __future__ import annotations

import threading

import numpy as np

from cpf import keys
from cpf.wire import CommandMsg, SealedDecoder, StateMsg
from cpf.state import PlantState

KEEP_STATES = 4


class ZenohPlant:
    """``PlantBackend`` of one vehicle over a bus (the agent owns the bus and closes it)."""

    def __init__(self, bus, fleet: str, vehicle: int, dt_plant_s: float = 0.01) -> None:
        self.bus, self.vehicle, self.dt_plant_s = bus, vehicle, dt_plant_s
        self.decoder = SealedDecoder("state", vehicle)
        self._states: dict[int, StateMsg] = {}
        self._cmd_key = keys.cmd(fleet, vehicle)
        self._alive_key = keys.alive(fleet, "plant", vehicle)
        bus.watch_alive(self._alive_key)
        bus.subscribe(keys.state(fleet, vehicle), self._on_state)

    def __enter__(self) -> "ZenohPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _on_state(self, _key: str, payload: bytes) -> None:
        msg = self.decoder.decode(payload)
        if msg is not None:
            self._states[msg.k] = msg
            if len(self._states) > KEEP_STATES:
                del self._states[min(self._states)]

    @staticmethod
    def _plant_state(msg: StateMsg) -> PlantState:
        return PlantState(msg.k, msg.t_s, np.array(msg.x, dtype=float)[None, :],
                          np.array(msg.u_applied, dtype=float)[None, :])

    def expect(self, k: int | None, now_s: float | None = None) -> None:
        if k is not None:
            self.decoder.expect_exactly(k)       # only the state of the tick it waits for
        else:
            self.decoder.expect_realtime(now_s, self.dt_plant_s)

    def wait_state(self, k: int, timeout_s: float, stop: threading.Event) -> PlantState | None:
        if not self.bus.wait_until(lambda: k in self._states, timeout_s, stop):
            return None
        return self._plant_state(self._states[k])

    def first_state(self, timeout_s: float, stop: threading.Event) -> PlantState | None:
        """The oldest state kept, once one has arrived (the plant's tick-0 state at start)."""
        if not self.bus.wait_until(lambda: bool(self._states), timeout_s, stop):
            return None
        return self._plant_state(self._states[min(self._states)])

    def latest_state(self) -> PlantState | None:
        return self._plant_state(self._states[max(self._states)]) if self._states else None

    def send_command(self, k: int, t_s: float, u: np.ndarray) -> None:
        self.bus.publish(self._cmd_key, CommandMsg(
            self.vehicle, k, t_s, tuple(float(c) for c in np.asarray(u).reshape(3))).encode())

    def alive(self) -> bool:
        return self._alive_key in self.bus.alive(self._alive_key)

    def refused(self) -> dict[str, int]:
        return dict(self.decoder.rejected)

    def link_stats(self) -> None:
        return None

    def close(self) -> None:
        """Nothing to release: the bus is the agent's."""


def open_backend(ctx) -> ZenohPlant:
    """The "zenoh" backend kind: the agent's vehicle (one) on the agent's bus."""
    (vehicle,) = ctx.vehicles
    return ZenohPlant(ctx.bus, ctx.runtime.fleet, vehicle, 1.0 / ctx.scenario.rates.plant_hz)
