"""The plant-backend seam: what a vehicle agent needs of the vehicle it flies.

The agent runs the same PF and CC code whatever answers on the other side: the simulated
Sirene over Zenoh (``cpf plant``) or a MAVLink-speaking vehicle (``cpf plant --mavlink`` or a
real autopilot). A backend gives the agent the vehicle's state with its time and takes the
force/torque command; it says whether the vehicle link is alive, and it closes cleanly.

State layout (``x``, 13 numbers): p_ned_m (3, NED [m]), q_wxyz (4, body -> NED), v_body_m_s
(3, body FRD [m/s]), omega_body_rad_s (3, body [rad/s]); the layout of ``cpf.state``.
Command ``u`` (3 numbers): tau_u [N], tau_q [N m], tau_r [N m].
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class PlantState:
    """One state of the vehicle as the backend received it."""

    k: int                  # control tick this state starts (lockstep) or the sample count
    t_s: float              # mission time of the state [s]
    x: np.ndarray           # (13,) see the module docstring
    u_applied: np.ndarray   # (3,) what acted since the previous state, after saturation


class PlantBackend(Protocol):
    """What the agent calls; implementations: Zenoh plant, MAVLink vehicle."""

    def wait_state(self, k: int, timeout_s: float, stop: threading.Event) -> PlantState | None:
        """Lockstep: the state of tick k, or None after timeout_s [s] of wall time or on stop."""

    def latest_state(self) -> PlantState | None:
        """Realtime: the newest state received so far (None before the first)."""

    def send_command(self, k: int, t_s: float, u: np.ndarray) -> None:
        """Command of tick k (held by the vehicle over the control period)."""

    def alive(self) -> bool:
        """True while the vehicle link is alive (fresh states / heartbeats)."""

    def close(self) -> None:
        """Stop commanding and release the link."""
