"""One control tick of the on-board stack, for N vehicles at once (N = 1 in an agent process).

Law (10) over the period gives gamma_dot (and gamma, z at the next tick); the PF law, with
v_r = v_L and eta = gamma_dot - v_L, gives the command held over the period. A vehicle file
with ``control: kinematic`` swaps the PF law for the kinematic one
(``vehicle_agent.kinematic_law``: gamma_dot fed forward; surge speed, vertical speed and yaw
rate to an autopilot). Pure.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cpf.paths import FleetPaths
from cpf.vehicle import VehicleParams
from vehicle_agent.cc_law import CCGains, cc_step
from vehicle_agent.kinematic_law import KinematicOutput, heading_rad, kinematic_control
from vehicle_agent.pf_kernel import pf_control_fast
from vehicle_agent.pf_law import PFGains, PFOutput


class TickResult(NamedTuple):
    u_cmd: np.ndarray        # (N, 3) tau_u [N], tau_q, tau_r [N m]; kinematic: u, w [m/s], r [rad/s]
    gamma_dot: np.ndarray    # (N,) [1/s] over the period
    gamma_next: np.ndarray   # (N,) gamma at the next tick
    z_next: np.ndarray       # (N,)
    pf: PFOutput | KinematicOutput


class Body(NamedTuple):
    """The vehicles' rigid-body state (``cpf.state.unpack``): N rows."""

    p: np.ndarray            # (N, 3) position, NED [m]
    R: np.ndarray            # (N, 3, 3) attitude, body -> NED
    v: np.ndarray            # (N, 3) velocity, body [m/s]
    omega: np.ndarray        # (N, 3) angular velocity, body [rad/s]


@dataclass(frozen=True, eq=False)
class TickLaws:
    """What a tick's laws need besides the state: the vehicle model, the PF and CC gains, the
    formation reference rate v_L [1/s] and the control period dt_s [s]."""

    params: VehicleParams
    gains_pf: PFGains
    gains_cc: CCGains
    v_L: float
    dt_s: float


def control_tick(body: Body, gamma: np.ndarray, z: np.ndarray, nbr_gamma_at: np.ndarray,
                 nbr_count: np.ndarray, paths: FleetPaths, laws: TickLaws) -> TickResult:
    """``gamma``, ``z`` (N,) law (10)'s states; ``nbr_gamma_at`` (N, 3): each vehicle's sum of
    predicted neighbour gamma_j at the CC step's RK4 nodes (``VehicleCoordinator.
    neighbour_input``); ``nbr_count`` (N,) |N_i,p|; ``paths`` row i vehicle i's path."""
    gamma_dot, gamma_next, z_next = cc_step(gamma, z, nbr_gamma_at, nbr_count, laws.v_L,
                                            laws.gains_cc, laws.dt_s)
    p, R, v, omega = body
    if laws.params.kinematic is not None:
        out = kinematic_control(p, heading_rad(R), paths.eval(gamma), gamma_dot,
                                laws.params.kinematic)
        return TickResult(out.u_cmd, gamma_dot, gamma_next, z_next, out)
    out = pf_control_fast(p, R, v, omega, paths.eval(gamma), laws.v_L, 0.0, 0.0, gamma_dot,
                          laws.params, laws.gains_pf)
    return TickResult(np.column_stack([out.u1, out.u2]), gamma_dot, gamma_next, z_next, out)


def warm_up(paths: FleetPaths, laws: TickLaws) -> None:
    """Run one tick on a dummy state so the compiled kernels are loaded before the loop starts
    (the first call costs a few hundred ms: a realtime loop would start late)."""
    n = paths.n
    R = np.tile(np.eye(3), (n, 1, 1))
    zeros, ones = np.zeros((n, 3)), np.ones(n)
    control_tick(Body(zeros, R, zeros, zeros), ones, 0 * ones, np.ones((n, 3)), ones, paths,
                 laws)
