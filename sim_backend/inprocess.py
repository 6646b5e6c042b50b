"""The in-process plant backend: the Sirene model of N vehicles stepped directly, in the
process that flies them (``cpf simulate``; the "inprocess" kind of ``vehicle_agent.backend``).

``send_command(k, ...)`` integrates every vehicle over the control period with the command
held (RK4 sub-steps at the plant rate, the scenario's disturbances) and makes the state of tick
k + 1 current; ``on_applied(k, u_applied)`` hears what acted (after saturation). It keeps the
positions of the last ticks for the relay's propagation delays (``positions_at``).
"""

from __future__ import annotations

import threading

import numpy as np

from cpf.scenario import Scenario
from cpf.vehicle import VehicleParams
from sim_backend.disturbance import disturbed_step
from sim_backend.plant_setup import initial_state
from cpf.state import PlantState

KEEP_TICKS = 3


class InProcessPlant:
    """PlantBackend of the vehicles ``ids`` (rows of ``x0``) of a scenario."""

    def __init__(self, sc: Scenario, params: VehicleParams, x0: np.ndarray,
                 on_applied=None) -> None:
        self.ids = tuple(sc.ids)
        self.params, self.dt_s = params, 1.0 / sc.rates.control_hz
        self.substeps, self.disturbances = sc.rates.substeps, sc.disturbances
        self.on_applied = on_applied
        self.x = np.array(x0, dtype=float)
        self.k = 0
        self._u_applied = np.zeros((len(self.ids), 3))
        self._positions = {0: self.x[:, 0:3]}

    def __enter__(self) -> "InProcessPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- PlantBackend -------------------------------------------------------------------------
    def first_state(self, timeout_s: float, stop: threading.Event) -> PlantState:
        return self._state()

    def expect(self, k: int | None, now_s: float | None = None) -> None:
        """Nothing to refuse: no link."""

    def wait_state(self, k: int, timeout_s: float, stop: threading.Event) -> PlantState | None:
        return self._state() if k == self.k else None

    def latest_state(self) -> PlantState:
        return self._state()

    def send_command(self, k: int, t_s: float, u: np.ndarray) -> None:
        x_next, u_applied = disturbed_step(self.x, u, t_s, self.dt_s, self.substeps, self.params,
                                           self.ids, self.disturbances)
        if self.on_applied is not None:
            self.on_applied(k, u_applied)
        self.x, self._u_applied, self.k = x_next, u_applied, k + 1
        self._positions[k + 1] = x_next[:, 0:3]
        self._positions.pop(k + 1 - KEEP_TICKS, None)

    def alive(self) -> bool:
        return True

    def refused(self) -> dict[str, int]:
        return {}

    def link_stats(self) -> None:
        return None

    def close(self) -> None:
        """Nothing to release."""

    # -- for the relay ------------------------------------------------------------------------
    def positions_at(self, k: int) -> dict[int, np.ndarray]:
        """Each vehicle's position at tick k [m, NED] (k within the last KEEP_TICKS)."""
        return dict(zip(self.ids, self._positions[k]))

    def _state(self) -> PlantState:
        return PlantState(self.k, self.k * self.dt_s, self.x, self._u_applied)


def open_backend(ctx) -> InProcessPlant:
    """The "inprocess" backend kind: the scenario's initial states (``x0`` in the options
    overrides them)."""
    x0 = ctx.options.get("x0")
    return InProcessPlant(ctx.scenario, ctx.params,
                          initial_state(ctx.scenario) if x0 is None else x0, ctx.on_applied)
