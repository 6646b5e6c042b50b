"""The operator's commands to a vehicle's agent (``cpf gs abort|hold|resume``), issue 25 item 10.

``cpf.wire.OperatorCommand`` on ``v/<id>/operator`` (only the ground station's identity may put
there in secure mode). The agent takes what arrived at the start of each tick, so a command
acts in the first tick after it arrives: within one control period plus the link's latency.

    abort    all-stop: zero thrust from this tick to the end of the mission (final; a vehicle
             positively buoyant rises to the surface)
    hold     zero thrust until ``resume``
    resume   control again after a hold (refused after an abort)

Each command is acknowledged with a ``cpf.wire.VehicleEvent`` of the same name on the
vehicle's event key (recorded, listed in the report): its tick and mission time, and whether
it changed anything. ``apply``: the pure transition; ``hold_commands``: the commands sent.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cpf import keys
from cpf.jsonmsg import JsonDecoder
from cpf.wire import OperatorCommand

RUN, HOLD, ABORT = "run", "hold", "abort"


class Transition(NamedTuple):
    mode: str          # run, hold or abort
    what: str          # the acknowledgement in words


def apply(mode: str, op: str) -> Transition:
    """The mode after ``op`` (abort, hold, resume) in ``mode``, and what the ack says."""
    if mode == ABORT:
        return Transition(ABORT, f"{op} refused: aborted, zero thrust to the end" if op != ABORT
                          else "aborted already: zero thrust to the end")
    if op == ABORT:
        return Transition(ABORT, "aborted: zero thrust to the end of the mission")
    if op == "hold":
        return Transition(HOLD, "holding: zero thrust until resume" if mode == RUN
                          else "holding already")
    return Transition(RUN, "resumed: under control again" if mode == HOLD else "running already")


def hold_commands(u_cmd: np.ndarray, modes: list[str]) -> np.ndarray:
    """The commands to send: vehicle n's zero thrust (tau_u, tau_q, tau_r = 0) unless it runs."""
    stopped = np.array([m != RUN for m in modes])
    if not stopped.any():
        return u_cmd
    out = np.array(u_cmd, dtype=float, copy=True)
    out[stopped] = 0.0
    return out


class OperatorInbox:
    """The operator's commands to each vehicle here, decoded on arrival (a malformed one is
    counted in ``decoder.rejected`` and dropped), held until the next tick takes them."""

    def __init__(self, bus, fleet: str, ids) -> None:
        self.ids = tuple(ids)
        self.modes = [RUN] * len(self.ids)
        self.decoder = JsonDecoder(OperatorCommand)
        self.pending: list[tuple[int, str]] = []
        for n, vid in enumerate(self.ids):
            bus.subscribe(keys.operator(fleet, vid), lambda _key, data, n=n: self._take(n, data))

    def _take(self, n: int, data: bytes) -> None:
        cmd = self.decoder.decode(data)
        if cmd is not None:
            self.pending.append((n, cmd.op))

    def take(self) -> list[tuple[int, str, str]]:
        """The commands that arrived, applied in order: (vehicle index, op, acknowledgement)."""
        acks = []
        for n, op in self.pending:
            self.modes[n], what = apply(self.modes[n], op)
            acks.append((n, op, what))
        self.pending.clear()
        return acks
