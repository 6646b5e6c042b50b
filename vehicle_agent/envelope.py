"""The sane envelope of a mission: past it, the fleet has diverged (an outcome, not a crash).

A mission leaves its envelope when a number stops being finite, when two vehicles' path
parameters drift apart by more than ``gamma_spread_max``, or when a vehicle's path-following
error ‖e_i‖ exceeds ``e_norm_max_m``. Limits come from ``coordination.envelope`` or, by
default, from the scenario's own initial condition:

    gamma_spread_max = 3 * (initial max_ij |gamma_i - gamma_j|) + v_L * 60 s
        (three times the worst initial disagreement plus a minute of formation travel: law (10)
        never increases a disagreement it can see, and a blackout only freezes it)
    e_norm_max_m     = 5 * max(initial max_i ‖p_i - p_d,i(gamma_i)‖, ‖M delta‖ / k_e) + 50 m

The in-process run checks the whole fleet (``check_fleet``); an agent process checks itself and
the neighbours it hears (``check_vehicle``), which catches the same divergence a tick or so
later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GAMMA_TRAVEL_S = 60.0
E_NORM_MARGIN_M = 50.0
_add_reduce = np.add.reduce


@dataclass(frozen=True)
class Divergence:
    """Where the mission left its envelope: mission time [s], vehicle id, what and by how much."""

    t_s: float
    vehicle: int
    what: str

    def as_dict(self) -> dict:
        return {"t_s": self.t_s, "vehicle": self.vehicle, "what": self.what}

    def line(self) -> str:
        return f"diverged at t = {self.t_s:.2f} s: vehicle {self.vehicle}: {self.what}"


@dataclass(frozen=True)
class Envelope:
    gamma_spread_max: float    # [-]
    e_norm_max_m: float        # [m]

    @classmethod
    def derive(cls, spec, v_L: float, gamma0: np.ndarray, e0_norm_m: np.ndarray,
               e_expected_m: float) -> "Envelope":
        """From ``coordination.envelope`` (``spec``; None fields derived) and the initial
        condition: gamma0 (N,), e0_norm_m (N,) [m], e_expected_m = ‖M delta‖/k_e [m]."""
        spread0 = float(np.max(gamma0) - np.min(gamma0))
        g_max = spec.gamma_spread_max or 3.0 * spread0 + v_L * GAMMA_TRAVEL_S
        e_max = spec.e_norm_max_m or 5.0 * max(float(np.max(e0_norm_m)), e_expected_m) + E_NORM_MARGIN_M
        return cls(float(g_max), float(e_max))

    def check_fleet(self, t_s: float, ids, gamma: np.ndarray, values: dict[str, np.ndarray],
                    e_norm_m: np.ndarray) -> Divergence | None:
        """Every vehicle at once: gamma (N,), e_norm_m (N,), ``values`` name -> (N, ...) arrays
        that must stay finite."""
        named = (("gamma", gamma), ("e_norm", e_norm_m), *values.items())
        total = 0.0
        for _, arr in named:                        # NaN and inf survive the sum
            total += _add_reduce(np.asarray(arr), None)     # (the ufunc: no wrapper, 1 us)
        if not math.isfinite(total):                # cheap first look
            for name, arr in named:
                bad = ~np.isfinite(np.asarray(arr, dtype=float).reshape(len(ids), -1)).all(axis=1)
                if bad.any():
                    return Divergence(t_s, int(ids[int(np.argmax(bad))]), f"{name} is not finite")
        gamma, e_norm_m = np.asarray(gamma), np.asarray(e_norm_m)
        hi, lo = int(gamma.argmax()), int(gamma.argmin())
        spread = float(gamma[hi] - gamma[lo])
        if spread > self.gamma_spread_max:
            return Divergence(t_s, int(ids[hi]), f"|gamma_{ids[hi]} - gamma_{ids[lo]}| = "
                                                 f"{spread:.4g} > {self.gamma_spread_max:.4g}")
        worst = int(e_norm_m.argmax())
        if e_norm_m[worst] > self.e_norm_max_m:
            return Divergence(t_s, int(ids[worst]), f"|e| = {e_norm_m[worst]:.4g} m > "
                                                    f"{self.e_norm_max_m:.4g} m")
        return None

    def check_vehicle(self, t_s: float, vid: int, gamma: float, values: dict[str, np.ndarray],
                      e_norm_m: float, neighbours: dict[int, float]) -> Divergence | None:
        """One vehicle: its own numbers, and its gamma against the neighbours' it estimates."""
        for name, arr in (("gamma", gamma), ("e_norm", e_norm_m), *values.items()):
            if not np.isfinite(np.asarray(arr, dtype=float)).all():
                return Divergence(t_s, vid, f"{name} is not finite")
        for j, gamma_j in neighbours.items():
            gap = abs(gamma - gamma_j)
            if not math.isfinite(gap) or gap > self.gamma_spread_max:
                return Divergence(t_s, vid, f"|gamma_{vid} - gamma_{j}| = {gap:.4g} > "
                                            f"{self.gamma_spread_max:.4g}")
        if e_norm_m > self.e_norm_max_m:
            return Divergence(t_s, vid, f"|e| = {e_norm_m:.4g} m > {self.e_norm_max_m:.4g} m")
        return None
