"""FleetPaths: N paths evaluated at N gammas in one call (what the PF law consumes every tick).

Translated copies of stacked paths (Helix, Line, Arc) are folded into one parameter array per
type; other templates (Lawnmower) are grouped by equal value and evaluated once per group."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpf.paths.base import PathBase, PathPoint, StackedPath, set_fields, unwrap
from cpf.paths.closest import DEFAULT_GRID, DEFAULT_NEWTON, EvalND, closest_gamma_rows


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
        shared: dict[PathBase, tuple[list[int], list[np.ndarray]]] = {}
        for i, path in enumerate(paths):
            if not isinstance(path, PathBase):
                raise TypeError(f"paths[{i}] is not a path: {type(path).__name__}")
            base, offset = unwrap(path)
            if isinstance(base, StackedPath):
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
        set_fields(self, paths=paths, _groups=tuple(groups), _single=single,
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


def _shared_evaluator(base: PathBase, offsets: np.ndarray) -> EvalND:
    k = offsets.shape[0]

    def evaluate(gamma: np.ndarray, n_deriv: int) -> tuple[np.ndarray, ...]:
        out = base._eval_nd(gamma, n_deriv)
        off = offsets.reshape((k,) + (1,) * (gamma.ndim - 1) + (3,))
        return (out[0] + off,) + tuple(out[1:])

    return evaluate
