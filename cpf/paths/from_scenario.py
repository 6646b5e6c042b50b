"""Paths of a scenario: one path object per spec, template references as Translated copies."""

from __future__ import annotations

from cpf.paths.base import Translated
from cpf.paths.curves import Arc, Helix, Line
from cpf.paths.fleet import FleetPaths
from cpf.paths.lawnmower import Lawnmower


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
