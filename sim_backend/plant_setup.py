"""Initial plant state of a mission from its scenario."""

from __future__ import annotations

import numpy as np

from cpf.model import rpy_to_quat
from cpf.scenario import Scenario
from sim_backend.plant import make_state


def initial_state(scenario: Scenario) -> np.ndarray:
    """x(0) of every vehicle, shape (N, 13), in the order of scenario.vehicles."""
    init = [v.initial for v in scenario.vehicles]
    rpy = np.radians(np.array([i.rpy_deg for i in init], dtype=float))
    q = rpy_to_quat(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    return make_state(np.array([i.p_ned_m for i in init], dtype=float), q,
                      np.array([i.v_body_m_s for i in init], dtype=float),
                      np.array([i.omega_body_rad_s for i in init], dtype=float))
