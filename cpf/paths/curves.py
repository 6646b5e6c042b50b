"""Analytic curves whose parameters stack: Helix (the paper's), Line, Arc."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpf.paths.base import (
    StackedPath, Vec3, check_positive, check_real, check_turn, check_vec3, set_fields, stack3,
)


@dataclass(frozen=True)
class Helix(StackedPath):
    """The paper's helix (section V.C)::

        p_d(gamma) = [cx + c1 cos(2 pi gamma / T + phi), cy + c1 sin(2 pi gamma / T + phi),
                      cz + c2 gamma]

    radius_m = c1 [m], climb_m = c2 [m per unit gamma; positive = deeper in NED], period = T
    [gamma per turn], phase_rad = phi [rad], center_m = (cx, cy, cz) [m, NED]; gamma is
    dimensionless. The paper: c1 = 20, c2 = 0.05, T = 400, phi = -3 pi / 4, cz = z0_i.
    """

    radius_m: float
    climb_m: float
    period: float
    phase_rad: float
    center_m: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        c1 = check_positive(self.radius_m, "radius_m")
        c2 = check_real(self.climb_m, "climb_m")
        period = check_positive(self.period, "period")
        phase = check_real(self.phase_rad, "phase_rad")
        center = check_vec3(self.center_m, "center_m")
        set_fields(self, radius_m=c1, climb_m=c2, period=period, phase_rad=phase,
                   center_m=center,
                   _prm=np.array([*center, c1, c2, 2.0 * math.pi / period, phase]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        cx, cy, cz, c1, c2, w, phi = (prm[..., i] for i in range(7))
        th = w * gamma + phi
        c, s = np.cos(th), np.sin(th)
        shape = th.shape
        out = [stack3(shape, cx + c1 * c, cy + c1 * s, cz + c2 * gamma)]
        if n_deriv >= 1:
            rw = c1 * w
            out.append(stack3(shape, -rw * s, rw * c, c2))
        if n_deriv >= 2:
            rw2 = rw * w
            out.append(stack3(shape, -rw2 * c, -rw2 * s, 0.0))
        if n_deriv >= 3:
            rw3 = rw2 * w
            out.append(stack3(shape, rw3 * s, -rw3 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        """|p_d'| = sqrt((2 pi c1 / T)^2 + c2^2), constant along the helix."""
        return math.hypot(2.0 * math.pi * self.radius_m / self.period, self.climb_m)


@dataclass(frozen=True)
class Line(StackedPath):
    """p_d(gamma) = start_m + gamma * direction; gamma = arc length [m] (direction normalised)."""

    start_m: Vec3
    direction: Vec3

    def __post_init__(self) -> None:
        start = check_vec3(self.start_m, "start_m")
        u = np.array(check_vec3(self.direction, "direction"))
        norm = float(np.linalg.norm(u))
        if norm == 0.0:
            raise ValueError("direction must be a non-zero vector")
        u = u / norm
        set_fields(self, start_m=start, direction=(float(u[0]), float(u[1]), float(u[2])),
                   _prm=np.array([*start, *u]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        sx, sy, sz, ux, uy, uz = (prm[..., i] for i in range(6))
        shape = np.broadcast_shapes(np.shape(gamma), np.shape(sx))
        out = [stack3(shape, sx + gamma * ux, sy + gamma * uy, sz + gamma * uz)]
        if n_deriv >= 1:
            out.append(stack3(shape, ux, uy, uz))
        out.extend(np.zeros(shape + (3,)) for _ in range(min(n_deriv, 3) - 1))
        return tuple(out)

    def max_speed(self) -> float:
        return 1.0


@dataclass(frozen=True)
class Arc(StackedPath):
    """Horizontal circle about center_m of radius_m [m], optionally climbing::

        theta = start_angle_rad + turn * gamma / radius_m
        p_d   = [cx + r cos theta, cy + r sin theta, cz + climb_per_m * gamma]

    theta is measured from North towards East; turn = +1 runs North -> East (clockwise seen from
    above in NED), -1 the other way. gamma = horizontal arc length [m] (so |p_d'| =
    sqrt(1 + climb_per_m^2)); gamma is unbounded, a full circle is periodic in 2 pi r.

    ``reference_radius_m`` = rho normalises the parameter: theta = start_angle_rad + turn *
    gamma / rho, so gamma is arc length on a circle of radius rho and every arc that shares rho
    turns through the same angle for the same gamma (a formation on concentric arcs does not
    shear); |p_d'| = (r / rho) sqrt(1 + climb_per_m^2), the depth still climbs climb_per_m per
    metre of the vehicle's own arc.
    """

    center_m: Vec3
    radius_m: float
    start_angle_rad: float = 0.0
    turn: int = 1
    climb_per_m: float = 0.0
    reference_radius_m: float | None = None

    def __post_init__(self) -> None:
        center = check_vec3(self.center_m, "center_m")
        r = check_positive(self.radius_m, "radius_m")
        th0 = check_real(self.start_angle_rad, "start_angle_rad")
        turn = check_turn(self.turn)
        k = check_real(self.climb_per_m, "climb_per_m")
        rho = r if self.reference_radius_m is None else check_positive(self.reference_radius_m,
                                                                  "reference_radius_m")
        set_fields(self, center_m=center, radius_m=r, start_angle_rad=th0, turn=turn,
                   climb_per_m=k, _prm=np.array([*center, r, th0, float(turn), k, rho]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        cx, cy, cz, r, th0, sigma, k, rho = (prm[..., i] for i in range(8))
        th = th0 + sigma * gamma / rho
        c, s = np.cos(th), np.sin(th)
        shape = th.shape
        q = r / rho                                    # own arc length per unit gamma
        out = [stack3(shape, cx + r * c, cy + r * s, cz + k * q * gamma)]
        if n_deriv >= 1:
            out.append(stack3(shape, -sigma * q * s, sigma * q * c, k * q))
        if n_deriv >= 2:
            q2 = q / rho
            out.append(stack3(shape, -q2 * c, -q2 * s, 0.0))
        if n_deriv >= 3:
            q3 = sigma * q / (rho * rho)
            out.append(stack3(shape, q3 * s, -q3 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        rho = self.reference_radius_m or self.radius_m
        return self.radius_m / rho * math.hypot(1.0, self.climb_per_m)
