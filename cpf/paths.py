"""Desired paths p_d(gamma) in the inertial NED frame {I} (x North, y East, z Down) [m].

Every path is a frozen dataclass whose fields are the scenario file's keys. It gives, for a path
parameter gamma, the point and its first three derivatives with respect to gamma
(``PathPoint(p, d1, d2, d3)``, each (K, 3)), the analytic sup of |p_d'| (``max_speed``, m per
unit gamma) and the closest point to a position over a gamma window (``closest_gamma``).

    Helix       the paper's path (section V.C), gamma dimensionless
    Line        straight line, gamma = arc length [m]
    Arc         horizontal circle (optionally climbing), gamma = horizontal arc length [m]
    Lawnmower   survey pattern of legs joined by semicircles, gamma = arc length [m]; C1 at joints
    Translated  a template path plus a constant offset (how a formation is written)
    FleetPaths  N paths evaluated at N gammas in one call (what the PF law consumes every tick)

FleetPaths folds Translated copies of Helix, Line and Arc into stacked parameter arrays, so a
fleet costs one vectorised call per path type, whatever N; other templates (Lawnmower) are
grouped by equal value and evaluated once per group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

Vec3 = tuple[float, float, float]
EvalND = Callable[[np.ndarray, int], tuple[np.ndarray, ...]]

DEFAULT_GRID = 32
"""Grid points of closest_gamma's search over [gamma_lo, gamma_hi]."""
DEFAULT_NEWTON = 6
"""Maximum safeguarded Newton steps of closest_gamma after the grid search."""


class PathPoint(NamedTuple):
    """p_d(gamma) [m, NED] and its derivatives d^k p_d / d gamma^k, each (K, 3)."""

    p: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray


# --- validation ---------------------------------------------------------------------------------

def _vec3(value, name: str) -> Vec3:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


def _real(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _positive(value, name: str) -> float:
    v = _real(value, name)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def _turn(value, name: str = "turn") -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"{name} must be +1 or -1, got {value!r}")
    return int(value)


def _gamma_array(gamma) -> np.ndarray:
    g = np.asarray(gamma, dtype=float)
    return g.reshape(1) if g.ndim == 0 else g


def _setfields(obj, **values) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def _stack3(shape: tuple[int, ...], x, y, z) -> np.ndarray:
    out = np.empty(shape + (3,))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = z
    return out


# --- closest point ------------------------------------------------------------------------------

def closest_gamma_rows(
    eval_nd: EvalND, p, gamma_lo, gamma_hi, grid: int = DEFAULT_GRID,
    newton: int = DEFAULT_NEWTON,
) -> np.ndarray:
    """Row-wise argmin over gamma in [lo_k, hi_k] of |p_k - p_d,k(gamma)| (K,).

    ``eval_nd(gamma, n)`` returns (p, d1, ..., d_n) for gamma of shape (K,) or (K, G), row k of
    gamma belonging to row k of p. A grid of ``grid`` points per row finds the best sample; then
    at most ``newton`` safeguarded Newton steps on f = -(p - p_d)·d1 (half of d/dgamma |p - p_d|^2,
    f' = |d1|^2 - (p - p_d)·d2) inside the bracket of the neighbouring grid points, bisecting
    whenever Newton leaves the bracket or f' <= 0; it stops once every step is below
    1e-10 (1 + |gamma|) (Newton then has converged to ~1e-20). The result is never farther than
    the best grid sample.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"p must be (K, 3) [m], got shape {p.shape}")
    if int(grid) < 2:
        raise ValueError(f"grid must be >= 2, got {grid!r}")
    k = p.shape[0]
    lo = np.asarray(gamma_lo, dtype=float) + np.zeros(k)
    hi = np.asarray(gamma_hi, dtype=float) + np.zeros(k)
    if lo.shape != (k,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()
                                and (hi >= lo).all()):
        raise ValueError("closest_gamma needs finite gamma_lo <= gamma_hi, scalars or (K,)")
    spacing = (hi - lo) / (int(grid) - 1)
    g = lo[:, None] + spacing[:, None] * np.arange(int(grid))
    (pg,) = eval_nd(g, 0)
    dist2 = ((pg - p[:, None, :]) ** 2).sum(-1)
    i_best = dist2.argmin(1)
    rows = np.arange(k)
    gamma_grid = g[rows, i_best]
    dist2_grid = dist2[rows, i_best]
    a = np.maximum(lo, gamma_grid - spacing)
    b = np.minimum(hi, gamma_grid + spacing)
    gamma = gamma_grid
    for _ in range(int(newton)):
        pd, d1, d2 = eval_nd(gamma, 2)
        r = p - pd
        f = -(r * d1).sum(-1)
        fp = (d1 * d1 - r * d2).sum(-1)
        b = np.where(f > 0, gamma, b)
        a = np.where(f < 0, gamma, a)
        convex = fp > 0
        g_newton = gamma - f / np.where(convex, fp, np.inf)
        ok = convex & (g_newton >= a) & (g_newton <= b)
        g_next = np.where(ok, g_newton, 0.5 * (a + b))
        converged = (np.abs(g_next - gamma) <= 1e-10 * (1.0 + np.abs(gamma))).all()
        gamma = g_next
        if converged:
            break
    (pf,) = eval_nd(gamma, 0)
    dist2_final = ((pf - p) ** 2).sum(-1)
    return np.where(dist2_final <= dist2_grid, gamma, gamma_grid)


# --- path types ---------------------------------------------------------------------------------

class _Path:
    """Public eval / closest_gamma on top of ``_eval_nd(gamma, n_deriv)`` (any gamma shape)."""

    def _eval_nd(self, gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def eval(self, gamma) -> PathPoint:
        """PathPoint at gamma (K,) (a scalar gives K=1); arrays (K, 3)."""
        return PathPoint(*self._eval_nd(_gamma_array(gamma), 3))

    def max_speed(self) -> float:
        """sup over gamma of |p_d'(gamma)| [m per unit gamma]."""
        raise NotImplementedError

    def closest_gamma(self, p, gamma_lo, gamma_hi, grid: int = DEFAULT_GRID,
                      newton: int = DEFAULT_NEWTON) -> np.ndarray:
        """gamma in [gamma_lo, gamma_hi] (scalars or (K,)) closest to each row of p (K, 3) [m]."""
        return closest_gamma_rows(self._eval_nd, p, gamma_lo, gamma_hi, grid, newton)


class _StackedPath(_Path):
    """A path given by a parameter vector ``_prm`` whose first three entries are a point [m]
    that a translation shifts; ``_eval_prm`` broadcasts parameter columns against gamma, so
    FleetPaths evaluates many such paths of one type in one call."""

    _prm: np.ndarray

    @staticmethod
    def _eval_prm(prm: np.ndarray, gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def _eval_nd(self, gamma, n_deriv):
        return self._eval_prm(self._prm, gamma, n_deriv)

    def _prm_shifted(self, offset_m: np.ndarray) -> np.ndarray:
        prm = self._prm.copy()
        prm[:3] += offset_m
        return prm


@dataclass(frozen=True)
class Helix(_StackedPath):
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
        c1 = _positive(self.radius_m, "radius_m")
        c2 = _real(self.climb_m, "climb_m")
        period = _positive(self.period, "period")
        phase = _real(self.phase_rad, "phase_rad")
        center = _vec3(self.center_m, "center_m")
        _setfields(self, radius_m=c1, climb_m=c2, period=period, phase_rad=phase,
                   center_m=center,
                   _prm=np.array([*center, c1, c2, 2.0 * math.pi / period, phase]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        cx, cy, cz, c1, c2, w, phi = (prm[..., i] for i in range(7))
        th = w * gamma + phi
        c, s = np.cos(th), np.sin(th)
        shape = th.shape
        out = [_stack3(shape, cx + c1 * c, cy + c1 * s, cz + c2 * gamma)]
        if n_deriv >= 1:
            rw = c1 * w
            out.append(_stack3(shape, -rw * s, rw * c, c2))
        if n_deriv >= 2:
            rw2 = rw * w
            out.append(_stack3(shape, -rw2 * c, -rw2 * s, 0.0))
        if n_deriv >= 3:
            rw3 = rw2 * w
            out.append(_stack3(shape, rw3 * s, -rw3 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        """|p_d'| = sqrt((2 pi c1 / T)^2 + c2^2), constant along the helix."""
        return math.hypot(2.0 * math.pi * self.radius_m / self.period, self.climb_m)


@dataclass(frozen=True)
class Line(_StackedPath):
    """p_d(gamma) = start_m + gamma * direction; gamma = arc length [m] (direction normalised)."""

    start_m: Vec3
    direction: Vec3

    def __post_init__(self) -> None:
        start = _vec3(self.start_m, "start_m")
        u = np.array(_vec3(self.direction, "direction"))
        norm = float(np.linalg.norm(u))
        if norm == 0.0:
            raise ValueError("direction must be a non-zero vector")
        u = u / norm
        _setfields(self, start_m=start, direction=(float(u[0]), float(u[1]), float(u[2])),
                   _prm=np.array([*start, *u]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        sx, sy, sz, ux, uy, uz = (prm[..., i] for i in range(6))
        shape = np.broadcast_shapes(np.shape(gamma), np.shape(sx))
        out = [_stack3(shape, sx + gamma * ux, sy + gamma * uy, sz + gamma * uz)]
        if n_deriv >= 1:
            out.append(_stack3(shape, ux, uy, uz))
        out.extend(np.zeros(shape + (3,)) for _ in range(min(n_deriv, 3) - 1))
        return tuple(out)

    def max_speed(self) -> float:
        return 1.0


@dataclass(frozen=True)
class Arc(_StackedPath):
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
        center = _vec3(self.center_m, "center_m")
        r = _positive(self.radius_m, "radius_m")
        th0 = _real(self.start_angle_rad, "start_angle_rad")
        turn = _turn(self.turn)
        k = _real(self.climb_per_m, "climb_per_m")
        rho = r if self.reference_radius_m is None else _positive(self.reference_radius_m,
                                                                  "reference_radius_m")
        _setfields(self, center_m=center, radius_m=r, start_angle_rad=th0, turn=turn,
                   climb_per_m=k, _prm=np.array([*center, r, th0, float(turn), k, rho]))

    @staticmethod
    def _eval_prm(prm, gamma, n_deriv):
        cx, cy, cz, r, th0, sigma, k, rho = (prm[..., i] for i in range(8))
        th = th0 + sigma * gamma / rho
        c, s = np.cos(th), np.sin(th)
        shape = th.shape
        q = r / rho                                    # own arc length per unit gamma
        out = [_stack3(shape, cx + r * c, cy + r * s, cz + k * q * gamma)]
        if n_deriv >= 1:
            out.append(_stack3(shape, -sigma * q * s, sigma * q * c, k * q))
        if n_deriv >= 2:
            q2 = q / rho
            out.append(_stack3(shape, -q2 * c, -q2 * s, 0.0))
        if n_deriv >= 3:
            q3 = sigma * q / (rho * rho)
            out.append(_stack3(shape, q3 * s, -q3 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        rho = self.reference_radius_m or self.radius_m
        return self.radius_m / rho * math.hypot(1.0, self.climb_per_m)


@dataclass(frozen=True)
class Lawnmower(_Path):
    """Survey pattern at depth origin_m[2]: n_legs straight legs of leg_length_m [m], leg 0
    from origin_m along heading_rad (from North towards East), each next leg spacing_m [m]
    further to starboard of leg 0 (turn = +1) or to port (turn = -1), flown back and forth and
    joined by semicircles of radius spacing_m / 2 whose turn direction alternates (the first
    is ``turn`` in the Arc sense). gamma = arc length [m] from origin_m, total ``length_m``;
    outside [0, length_m] the path continues straight along the first / last leg. p and d1 are
    continuous (C1); d2 and d3 are those of the segment containing gamma and jump at joints.
    """

    origin_m: Vec3
    heading_rad: float
    leg_length_m: float
    spacing_m: float
    n_legs: int
    turn: int = 1

    def __post_init__(self) -> None:
        origin = _vec3(self.origin_m, "origin_m")
        psi = _real(self.heading_rad, "heading_rad")
        leg = _positive(self.leg_length_m, "leg_length_m")
        spacing = _positive(self.spacing_m, "spacing_m")
        n = self.n_legs
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_legs must be an integer >= 1, got {n!r}")
        n = int(n)
        turn = _turn(self.turn)
        rho = 0.5 * spacing
        u = np.array([math.cos(psi), math.sin(psi), 0.0])              # leg 0 direction
        lat = turn * np.array([-math.sin(psi), math.cos(psi), 0.0])    # towards the next leg
        o = np.array(origin)
        n_seg = 2 * n - 1
        seg_start = np.empty(n_seg)
        anchor = np.empty((n_seg, 3))      # leg: start point; arc: centre
        direction = np.zeros((n_seg, 3))   # leg: unit direction; arc: 0
        sigma = np.zeros(n_seg)            # arc: turn sign; leg: 0
        is_arc = np.zeros(n_seg)
        for j in range(n_seg):
            k = j // 2
            seg_start[j] = k * (leg + math.pi * rho) + (j % 2) * leg
            base = o + k * spacing * lat
            if j % 2 == 0:
                anchor[j] = base + (k % 2) * leg * u
                direction[j] = (-1) ** k * u
            else:
                anchor[j] = base + ((k + 1) % 2) * leg * u + rho * lat
                sigma[j] = turn * (-1) ** k
                is_arc[j] = 1.0
        _setfields(self, origin_m=origin, heading_rad=psi, leg_length_m=leg, spacing_m=spacing,
                   n_legs=n, turn=turn, _rho=rho, _theta0=math.atan2(-lat[1], -lat[0]),
                   _seg_start=seg_start, _anchor=anchor, _direction=direction, _sigma=sigma,
                   _is_arc=is_arc)

    @property
    def length_m(self) -> float:
        """Arc length of the pattern [m]: n L + (n - 1) pi spacing / 2."""
        return self.n_legs * self.leg_length_m + (self.n_legs - 1) * math.pi * self._rho

    @property
    def joints_gamma(self) -> np.ndarray:
        """gamma at the 2 (n_legs - 1) leg/arc joints [m]."""
        return self._seg_start[1:].copy()

    def _eval_nd(self, gamma, n_deriv):
        j = np.clip(np.searchsorted(self._seg_start, gamma, side="right") - 1,
                    0, self._seg_start.size - 1)
        loc = gamma - self._seg_start[j]
        rho, sigma, arc = self._rho, self._sigma[j], self._is_arc[j]
        th = self._theta0 + sigma * loc / rho
        c, s = np.cos(th), np.sin(th)
        shape = np.shape(gamma)
        p = self._anchor[j] + loc[..., None] * self._direction[j]
        p += _stack3(shape, arc * rho * c, arc * rho * s, 0.0)
        out = [p]
        if n_deriv >= 1:
            out.append(self._direction[j] + _stack3(shape, -sigma * s, sigma * c, 0.0))
        if n_deriv >= 2:
            out.append(_stack3(shape, -arc * c / rho, -arc * s / rho, 0.0))
        if n_deriv >= 3:
            sr2 = sigma / (rho * rho)
            out.append(_stack3(shape, sr2 * s, -sr2 * c, 0.0))
        return tuple(out)

    def max_speed(self) -> float:
        return 1.0


@dataclass(frozen=True)
class Translated(_Path):
    """template shifted by offset_m [m, NED]: p = template.p + offset, derivatives unchanged."""

    template: _Path
    offset_m: Vec3

    def __post_init__(self) -> None:
        if not isinstance(self.template, _Path):
            raise TypeError(f"template must be a path, got {type(self.template).__name__}")
        offset = _vec3(self.offset_m, "offset_m")
        _setfields(self, offset_m=offset, _offset=np.array(offset))

    def _eval_nd(self, gamma, n_deriv):
        out = self.template._eval_nd(gamma, n_deriv)
        return (out[0] + self._offset,) + tuple(out[1:])

    def max_speed(self) -> float:
        return self.template.max_speed()


def _unwrap(path: _Path) -> tuple[_Path, np.ndarray]:
    """(innermost template, summed offset [m]) of nested Translated."""
    offset = np.zeros(3)
    while isinstance(path, Translated):
        offset = offset + path._offset
        path = path.template
    return path, offset


# --- fleet --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FleetPaths:
    """Paths of N vehicles; row i of every result is path i at gamma_i.

    Groups are precomputed: Helix / Line / Arc (translated or not) are stacked per type into a
    (k, P) parameter array and evaluated in one call; other templates are grouped by equal
    value, evaluated once per group, and shifted by each member's offset.
    """

    paths: tuple

    def __post_init__(self) -> None:
        paths = tuple(self.paths)
        if not paths:
            raise ValueError("paths must hold at least one path")
        stacked: dict[type, tuple[list[int], list[np.ndarray]]] = {}
        shared: dict[_Path, tuple[list[int], list[np.ndarray]]] = {}
        for i, path in enumerate(paths):
            if not isinstance(path, _Path):
                raise TypeError(f"paths[{i}] is not a path: {type(path).__name__}")
            base, offset = _unwrap(path)
            if isinstance(base, _StackedPath):
                rows, prms = stacked.setdefault(type(base), ([], []))
                rows.append(i)
                prms.append(base._prm_shifted(offset))
            else:
                rows, offs = shared.setdefault(base, ([], []))
                rows.append(i)
                offs.append(offset)
        groups: list[tuple[np.ndarray, EvalND]] = []
        for cls, (rows, prms) in stacked.items():
            groups.append((np.array(rows), _stacked_evaluator(cls, np.array(prms))))
        for base, (rows, offs) in shared.items():
            groups.append((np.array(rows), _shared_evaluator(base, np.array(offs))))
        n = len(paths)
        single = len(groups) == 1 and np.array_equal(groups[0][0], np.arange(n))
        _setfields(self, paths=paths, _groups=tuple(groups), _single=single,
                   _max_speed=np.array([pth.max_speed() for pth in paths]))

    @property
    def n(self) -> int:
        """Number of vehicles N."""
        return len(self.paths)

    @property
    def n_groups(self) -> int:
        """Number of vectorised evaluations one eval makes."""
        return len(self._groups)

    def _eval_rows(self, gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        if self._single:
            return self._groups[0][1](gamma, n_deriv)
        out = [np.empty(gamma.shape + (3,)) for _ in range(n_deriv + 1)]
        for rows, evaluate in self._groups:
            for o, part in zip(out, evaluate(gamma[rows], n_deriv)):
                o[rows] = part
        return tuple(out)

    def eval(self, gamma) -> PathPoint:
        """PathPoint with row i = path i at gamma[i]; gamma (N,), arrays (N, 3)."""
        gamma = np.asarray(gamma, dtype=float)
        if gamma.shape != (len(self.paths),):
            raise ValueError(f"gamma must be ({len(self.paths)},), got shape {gamma.shape}")
        return PathPoint(*self._eval_rows(gamma, 3))

    def max_speed(self) -> np.ndarray:
        """sup_gamma |p_d,i'| per vehicle (N,) [m per unit gamma]."""
        return self._max_speed.copy()

    def closest_gamma(self, p, gamma_lo, gamma_hi, grid: int = DEFAULT_GRID,
                      newton: int = DEFAULT_NEWTON) -> np.ndarray:
        """Per vehicle, the gamma in [gamma_lo_i, gamma_hi_i] closest to p[i] (N, 3) [m]."""
        p = np.asarray(p, dtype=float)
        if p.shape != (len(self.paths), 3):
            raise ValueError(f"p must be ({len(self.paths)}, 3), got shape {p.shape}")
        return closest_gamma_rows(self._eval_rows, p, gamma_lo, gamma_hi, grid, newton)


def _stacked_evaluator(cls: type, prm: np.ndarray) -> EvalND:
    k, n_prm = prm.shape
    by_ndim = {1: prm, 2: prm.reshape(k, 1, n_prm)}

    def evaluate(gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        rows_prm = by_ndim.get(gamma.ndim)
        if rows_prm is None:
            rows_prm = prm.reshape((k,) + (1,) * (gamma.ndim - 1) + (n_prm,))
        return cls._eval_prm(rows_prm, gamma, n_deriv)

    return evaluate


def _shared_evaluator(base: _Path, offsets: np.ndarray) -> EvalND:
    k = offsets.shape[0]

    def evaluate(gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        out = base._eval_nd(gamma, n_deriv)
        off = offsets.reshape((k,) + (1,) * (gamma.ndim - 1) + (3,))
        return (out[0] + off,) + tuple(out[1:])

    return evaluate


# ---- from scenario specs ------------------------------------------------------------------

def _spec_types():
    from cpf.scenario import ArcSpec, HelixSpec, LawnmowerSpec, LineSpec
    return {HelixSpec: Helix, LineSpec: Line, ArcSpec: Arc, LawnmowerSpec: Lawnmower}


def path_from_spec(spec):
    """A path object from its scenario spec (cpf.scenario)."""
    return _spec_types()[type(spec)](**spec.model_dump(exclude={"type"}))


def build_paths(scenario) -> FleetPaths:
    """Every vehicle's path of a scenario, in vehicle order; template references become
    Translated copies of one template object (evaluated together)."""
    from cpf.scenario import TemplateRef

    templates = {name: path_from_spec(spec) for name, spec in scenario.path_templates.items()}
    paths = []
    for v in scenario.vehicles:
        if isinstance(v.path, TemplateRef):
            paths.append(Translated(templates[v.path.template], tuple(v.path.offset_m)))
        else:
            paths.append(path_from_spec(v.path))
    return FleetPaths(tuple(paths))
