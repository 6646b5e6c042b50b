"""When a vehicle broadcasts its coordination state (``coordination.transmit`` in the scenario).

- periodic: every control period, as the paper's vehicles do.
- event: only when the vehicle's own gamma_i has drifted from what its neighbours are
  estimating for it (the last gamma it sent, extrapolated exactly as the receivers' estimator
  does, ``EstimatorSpec.predict``) by more than c0 + c1 exp(-alpha t), and at least every
  ``max_silence_s`` (so a neighbour that missed a packet hears again, and stays in N_i,p).
Pure decision logic; the caller sends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_agent.neighbours import EstimatorSpec


@dataclass(frozen=True)
class TransmitPolicy:
    """mode "periodic" | "event"; c0, c1 [-]; alpha_per_s [1/s]; max_silence_s [s]."""

    mode: str
    c0: float = 0.0
    c1: float = 0.0
    alpha_per_s: float = 0.0
    max_silence_s: float = math.inf

    def threshold(self, t_s: float) -> float:
        """Drift [-] past which event mode transmits at mission time t_s [s]."""
        return self.c0 + self.c1 * math.exp(-self.alpha_per_s * t_s)


@dataclass
class Transmitter:
    """One vehicle's transmit decisions; remembers what it last sent (what receivers know)."""

    policy: TransmitPolicy
    estimator: EstimatorSpec
    last: tuple[float, float, float] | None = None   # (t_s, gamma, gamma_dot) last sent
    sent: int = 0

    def due(self, t_s: float, gamma: float) -> bool:
        """Should the packet of gamma at t_s [s] go out?"""
        if self.policy.mode == "periodic" or self.last is None:
            return True
        t_last, g_last, gd_last = self.last
        if t_s - t_last >= self.policy.max_silence_s - 1e-9:
            return True
        estimate = self.estimator.predict(g_last, gd_last, t_s - t_last)
        return abs(gamma - estimate) > self.policy.threshold(t_s)

    def record(self, t_s: float, gamma: float, gamma_dot: float) -> None:
        """The packet of (gamma, gamma_dot) at t_s went out."""
        self.last = (t_s, gamma, gamma_dot)
        self.sent += 1
