"""The plant-backend registry: a backend is named once and found by name; a new one, a few
lines in a test, flies a whole lockstep mission through the schedulers on the in-memory bus."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cpf.scenario import load_scenario
from mission.simulate import MissionSetup, run_mission
from vehicle_agent.backend import BackendKind, PlantState, backend_kind, launchable, register

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


class HoldingPlant:
    """A plant that holds its state: commands change nothing (what acted: nothing)."""

    def __init__(self, ctx) -> None:
        self.x, self.k, self.dt = ctx.options["x0"].copy(), 0, 1.0 / ctx.scenario.rates.control_hz
        self.on_applied = ctx.on_applied
        self.positions_at = lambda k: dict(zip(ctx.vehicles, self.x[:, :3]))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def first_state(self, timeout_s, stop):
        return PlantState(self.k, self.k * self.dt, self.x, np.zeros((len(self.x), 3)))

    latest_state = lambda self: self.first_state(0, None)                      # noqa: E731
    wait_state = lambda self, k, timeout_s, stop: self.first_state(0, None)   # noqa: E731
    expect = lambda self, k, now_s=None: None                                  # noqa: E731

    def send_command(self, k, t_s, u):
        self.on_applied(k, np.zeros_like(u))
        self.k = k + 1

    alive = lambda self: True           # noqa: E731
    refused = lambda self: {}           # noqa: E731
    link_stats = lambda self: None      # noqa: E731
    close = lambda self: None           # noqa: E731


def test_a_plant_backend_of_a_few_lines_flies_a_lockstep_mission(tmp_path):
    register(BackendKind("hold", "holds its state", HoldingPlant, launchable=False))
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper_noloss.yaml"),
                                    "name": "short", "duration_s": 20.0}))
    setup = MissionSetup.build(load_scenario(path))
    held = run_mission(setup, plant="hold")
    moved = run_mission(setup)
    K = 200
    assert held.diverged is None and len(held.series.t_s) == K
    # the vehicles stayed where they were, and nothing acted on them
    assert np.array_equal(held.series.p_ned_m, np.broadcast_to(setup.x0[:, :3], (K, 3, 3)))
    assert not np.asarray(held.series.u_applied).any()
    # law (10) still ran over the links: the same coordination as with the real plant
    # (it depends on the plant only through the PF law's eta, which law (10) does not see)
    np.testing.assert_allclose(held.series.gamma, moved.series.gamma, rtol=0, atol=1e-12)
    assert not np.allclose(held.series.u_cmd, moved.series.u_cmd)


def test_the_shipped_kinds_and_a_name_that_is_none():
    assert {"zenoh", "mavlink"} <= set(launchable()) and "inprocess" not in launchable()
    assert backend_kind("zenoh").plant_on_bus and not backend_kind("mavlink").plant_on_bus
    assert backend_kind("mavlink").agent_relays and backend_kind("mavlink").signing_keys
    with pytest.raises(ValueError, match="--plant 'mavlnk': expected one of zenoh, mavlink"):
        backend_kind("mavlnk")
