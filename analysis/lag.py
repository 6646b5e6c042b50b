"""The along-track lag the PF law is designed with (controller note).

The PF law drives the body-frame error e = R'(p - p_d(gamma)) to the equilibrium where
k_e M^-1 e = delta, delta = (delta_1, 0, 0): the vehicle trails its virtual target by
||M delta|| / k_e along the path. It is the law's design, not a steady-state error.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cpf.scenario import Scenario
    from cpf.vehicle import VehicleParams


def designed_lag_m(M_surge_kg: float, delta1_m_s: float, k_e: float) -> float:
    """||M delta|| / k_e = |M_11 delta_1| / k_e [m]: M_surge_kg [kg] the surge mass (with added
    mass), delta1_m_s [m/s] the PF law's delta_1, k_e [kg/s] its error gain."""
    return float(abs(M_surge_kg * delta1_m_s) / k_e)


def expected_lag_m(scenario: Scenario, params: VehicleParams) -> float:
    """The designed along-track lag [m] of a mission's vehicles (steady ‖e‖ of every vehicle):
    the kinematic law's look-ahead ε1 for an autopilot-stabilised vehicle."""
    if params.kinematic is not None:
        return float(params.kinematic.lookahead_m)
    c = scenario.controller
    return designed_lag_m(params.M_kg[0], c.delta1_m_s, c.k_e)
