"""The layout is a map of the architecture: the dependency arrows point one way.

cpf/ (the core: schemas, wire, bus, clock, paths, models) imports nothing above itself; the
process packages (vehicle_agent, sim_backend, netem, ground_station) import the core and
analysis but never each other; mission (the in-process composition) and deploy (the launcher)
compose them; cli (the composition root, the ``cpf`` command) is the only package free to
import every other one, and none imports it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("cpf", "analysis", "vehicle_agent", "sim_backend", "netem", "ground_station",
            "mission", "deploy", "cli")
ALLOWED = {
    "cpf": {"cpf"},
    "analysis": {"cpf", "analysis"},
    "vehicle_agent": {"cpf", "analysis", "vehicle_agent"},
    "sim_backend": {"cpf", "sim_backend"},
    "netem": {"cpf", "netem"},
    "ground_station": {"cpf", "analysis", "ground_station"},
    "mission": {"cpf", "analysis", "vehicle_agent", "sim_backend", "netem", "ground_station", "mission"},
    "deploy": {"cpf", "analysis", "vehicle_agent", "sim_backend", "netem", "ground_station", "mission", "deploy"},
    "cli": set(PACKAGES),
}


def _imports(path: Path) -> set[str]:
    """Top-level packages of ours that a module imports (at module level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_what_is_below_it(package):
    wrong = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = _imports(path) - ALLOWED[package]
        if bad:
            wrong[str(path.relative_to(ROOT))] = sorted(bad)
    assert not wrong, f"imports against the layers: {wrong}"


def test_the_check_sees_a_wrong_arrow(tmp_path):
    """The test can fail: a core module importing the launcher is caught."""
    bad = tmp_path / "m.py"
    bad.write_text("def f():\n    from deploy.launch import launch_mission\n")
    assert _imports(bad) - ALLOWED["cpf"] == {"deploy"}
