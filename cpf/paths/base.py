"""The path interface: PathPoint, PathBase (eval / max_speed / closest_gamma on top of one
``_eval_nd``), StackedPath (a parameter vector FleetPaths can stack), Translated, and the argument
checks every path type uses (each error names the field and the value)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cpf.paths.closest import DEFAULT_GRID, DEFAULT_NEWTON, closest_gamma_rows

Vec3 = tuple[float, float, float]


class PathPoint(NamedTuple):
    """p_d(gamma) [m, NED] and its derivatives d^k p_d / d gamma^k, each (K, 3)."""

    p: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray


# --- validation ---------------------------------------------------------------------------------

def check_vec3(value, name: str) -> Vec3:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


def check_real(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def check_positive(value, name: str) -> float:
    v = check_real(value, name)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def check_turn(value, name: str = "turn") -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"{name} must be +1 or -1, got {value!r}")
    return int(value)


def gamma_array(gamma) -> np.ndarray:
    g = np.asarray(gamma, dtype=float)
    return g.reshape(1) if g.ndim == 0 else g


def set_fields(obj, **values) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def stack3(shape: tuple[int, ...], x, y, z) -> np.ndarray:
    out = np.empty(shape + (3,))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = z
    return out


# --- interface ----------------------------------------------------------------------------------

class PathBase:
    """Public eval / closest_gamma on top of ``_eval_nd(gamma, n_deriv)`` (any gamma shape)."""

    def _eval_nd(self, gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def eval(self, gamma) -> PathPoint:
        """PathPoint at gamma (K,) (a scalar gives K=1); arrays (K, 3)."""
        return PathPoint(*self._eval_nd(gamma_array(gamma), 3))

    def max_speed(self) -> float:
        """sup over gamma of |p_d'(gamma)| [m per unit gamma]."""
        raise NotImplementedError

    def closest_gamma(self, p, gamma_lo, gamma_hi, grid: int = DEFAULT_GRID,
                      newton: int = DEFAULT_NEWTON) -> np.ndarray:
        """gamma in [gamma_lo, gamma_hi] (scalars or (K,)) closest to each row of p (K, 3) [m]."""
        return closest_gamma_rows(self._eval_nd, p, gamma_lo, gamma_hi, grid, newton)


class StackedPath(PathBase):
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
class Translated(PathBase):
    """template shifted by offset_m [m, NED]: p = template.p + offset, derivatives unchanged."""

    template: PathBase
    offset_m: Vec3

    def __post_init__(self) -> None:
        if not isinstance(self.template, PathBase):
            raise TypeError(f"template must be a path, got {type(self.template).__name__}")
        offset = check_vec3(self.offset_m, "offset_m")
        set_fields(self, offset_m=offset, _offset=np.array(offset))

    def _eval_nd(self, gamma, n_deriv):
        out = self.template._eval_nd(gamma, n_deriv)
        return (out[0] + self._offset,) + tuple(out[1:])

    def max_speed(self) -> float:
        return self.template.max_speed()


def unwrap(path: PathBase) -> tuple[PathBase, np.ndarray]:
    """(innermost template, summed offset [m]) of nested Translated."""
    offset = np.zeros(3)
    while isinstance(path, Translated):
        offset = offset + path._offset
        path = path.template
    return path, offset
