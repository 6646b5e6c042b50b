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

Modules: ``base`` (PathPoint, the path interface, Translated, argument checks), ``closest``
(closest-point search over a gamma window), ``curves`` (Helix, Line, Arc), ``lawnmower``,
``fleet`` (FleetPaths: batched evaluation of N paths), ``from_scenario`` (paths from scenario
specs). Every public name is re-exported here.

FleetPaths folds Translated copies of Helix, Line and Arc into stacked parameter arrays, so a
fleet costs one vectorised call per path type, whatever N; other templates (Lawnmower) are
grouped by equal value and evaluated once per group.
"""

from cpf.paths.base import PathBase, PathPoint, StackedPath, Translated
from cpf.paths.closest import DEFAULT_GRID, DEFAULT_NEWTON, closest_gamma_rows
from cpf.paths.curves import Arc, Helix, Line
from cpf.paths.fleet import FleetPaths
from cpf.paths.from_scenario import build_paths, path_from_spec
from cpf.paths.lawnmower import Lawnmower

__all__ = [
    "DEFAULT_GRID", "DEFAULT_NEWTON", "Arc", "FleetPaths", "Helix", "Lawnmower", "Line",
    "PathBase", "PathPoint", "StackedPath", "Translated", "build_paths", "closest_gamma_rows",
    "path_from_spec",
]
