"""The survey lawnmower: straight legs joined by semicircles, C1 at the joints."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpf.paths.base import (
    PathBase, Vec3, check_positive, check_real, check_turn, check_vec3, set_fields, stack3,
)


@dataclass(frozen=True)
class Lawnmower(PathBase):
    """Survey pattern at depth origin_m[2]: n_legs straight legs of leg_length_m [m], leg 0
    from origin_m along heading_rad (from North towards East), each next leg spacing_m [m]
    further to starboard of leg 0 (turn = +1) or to port (turn = -1), flown back and forth and
    joined by semicircles of radius spacing_m / 2 whose turn direction alternates (the first
    is ``turn`` in the Arc sense). gamma = arc length [m] from origin_m, ending at
    ``gamma_end`` (= ``length_m``); outside [0, gamma_end] the path continues straight along
    the first / last leg. p and d1 are continuous (C1); d2 and d3 are those of the segment
    containing gamma and jump at joints.

    ``reference_leg_length_m`` = L_ref and ``reference_turn_radius_m`` = rho_ref normalise the
    parameter, as ``reference_radius_m`` does for an Arc: gamma is then arc length along the
    reference pattern (legs of L_ref, semicircles of radius rho_ref), each leg and each turn of
    this pattern mapped linearly onto its reference segment. Lawnmowers that share the
    reference are, for equal gamma, on the same leg at the same fraction of it, or in the same
    turn at the same angle: parallel lawnmowers with different turn radii stay abreast through
    every turn (without it the one with the wider turns falls back pi (rho_2 - rho_1) metres per
    turn). |p_d'| is then L / L_ref on legs and rho / rho_ref in turns (the outer vehicle runs
    faster through a turn); its magnitude steps at the joints, its direction stays continuous.
    Either reference alone defaults to the path's own leg length or turn radius.
    """

    origin_m: Vec3
    heading_rad: float
    leg_length_m: float
    spacing_m: float
    n_legs: int
    turn: int = 1
    reference_leg_length_m: float | None = None
    reference_turn_radius_m: float | None = None

    def __post_init__(self) -> None:
        origin = check_vec3(self.origin_m, "origin_m")
        psi = check_real(self.heading_rad, "heading_rad")
        leg = check_positive(self.leg_length_m, "leg_length_m")
        spacing = check_positive(self.spacing_m, "spacing_m")
        n = self.n_legs
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_legs must be an integer >= 1, got {n!r}")
        n = int(n)
        turn = check_turn(self.turn)
        rho = 0.5 * spacing
        leg_ref = leg if self.reference_leg_length_m is None else check_positive(
            self.reference_leg_length_m, "reference_leg_length_m")
        rho_ref = rho if self.reference_turn_radius_m is None else check_positive(
            self.reference_turn_radius_m, "reference_turn_radius_m")
        u = np.array([math.cos(psi), math.sin(psi), 0.0])              # leg 0 direction
        lat = turn * np.array([-math.sin(psi), math.cos(psi), 0.0])    # towards the next leg
        o = np.array(origin)
        n_seg = 2 * n - 1
        seg_start = np.empty(n_seg)
        anchor = np.empty((n_seg, 3))      # leg: start point; arc: centre
        direction = np.zeros((n_seg, 3))   # leg: unit direction; arc: 0
        sigma = np.zeros(n_seg)            # arc: turn sign; leg: 0
        is_arc = np.zeros(n_seg)
        scale = np.full(n_seg, leg / leg_ref)   # own arc length per unit gamma, per segment
        scale[1::2] = rho / rho_ref
        for j in range(n_seg):
            k = j // 2
            seg_start[j] = k * (leg_ref + math.pi * rho_ref) + (j % 2) * leg_ref
            base = o + k * spacing * lat
            if j % 2 == 0:
                anchor[j] = base + (k % 2) * leg * u
                direction[j] = (-1) ** k * u
            else:
                anchor[j] = base + ((k + 1) % 2) * leg * u + rho * lat
                sigma[j] = turn * (-1) ** k
                is_arc[j] = 1.0
        set_fields(self, origin_m=origin, heading_rad=psi, leg_length_m=leg, spacing_m=spacing,
                   n_legs=n, turn=turn, _rho=rho, _theta0=math.atan2(-lat[1], -lat[0]),
                   _seg_start=seg_start, _anchor=anchor, _direction=direction, _sigma=sigma,
                   _is_arc=is_arc, _scale=scale,
                   _gamma_end=n * leg_ref + (n - 1) * math.pi * rho_ref)

    @property
    def length_m(self) -> float:
        """Arc length of the pattern [m]: n L + (n - 1) pi spacing / 2."""
        return self.n_legs * self.leg_length_m + (self.n_legs - 1) * math.pi * self._rho

    @property
    def gamma_end(self) -> float:
        """gamma at the end of the last leg: ``length_m``, or the reference pattern's length."""
        return self._gamma_end

    @property
    def joints_gamma(self) -> np.ndarray:
        """gamma at the 2 (n_legs - 1) leg/arc joints [m]."""
        return self._seg_start[1:].copy()

    def _eval_nd(self, gamma, n_deriv):
        j = np.clip(np.searchsorted(self._seg_start, gamma, side="right") - 1,
                    0, self._seg_start.size - 1)
        q = self._scale[j]
        loc = q * (gamma - self._seg_start[j])         # own arc length into the segment [m]
        rho, sigma, arc = self._rho, self._sigma[j], self._is_arc[j]
        th = self._theta0 + sigma * loc / rho
        c, s = np.cos(th), np.sin(th)
        shape = np.shape(gamma)
        p = self._anchor[j] + loc[..., None] * self._direction[j]
        p += stack3(shape, arc * rho * c, arc * rho * s, 0.0)
        out = [p]
        qv = q[..., None]
        if n_deriv >= 1:
            out.append(qv * (self._direction[j] + stack3(shape, -sigma * s, sigma * c, 0.0)))
        if n_deriv >= 2:
            q2 = q * q                                  # 1 without a reference: same numbers
            out.append(stack3(shape, -arc * q2 * c / rho, -arc * q2 * s / rho, 0.0))
        if n_deriv >= 3:
            sr2 = sigma * q * q * q / (rho * rho)
            out.append(stack3(shape, sr2 * s, -sr2 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        """max over the segments of own arc length per unit gamma (1 without a reference)."""
        return float(self._scale.max())
