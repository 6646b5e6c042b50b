"""The one vehicle tick: a batched step of N vehicles' agents (N = 1 in an agent process, the
whole fleet in ``cpf simulate``). Nothing here knows about Zenoh, MAVLink, wall time or files.

``FleetAgents.step(k, x, received)``, for tick k at t_k = k dt:
  1. every vehicle takes the coordination packets it received (decoded by its inbox) into its
     ``NeighbourTable``;
  2. reads the neighbours it hears (fresh packets) and their predicted gamma_j at the CC step's
     RK4 nodes (``VehicleCoordinator.neighbour_input``);
  3. law (10) over the period and the PF law with gamma_dot from it, for all N at once
     (``control_tick``, the pure functions);
  4. the envelope check: the whole fleet when the step holds the whole mission
     (``Envelope.check_fleet``), else each vehicle against what it knows of its neighbours
     (``Envelope.check_vehicle``): a divergence ends the step with no command;
  5. every vehicle whose transmit policy says so gives its packet of gamma_i(t_{k+1}).
Out: the commands (N, 3) held over the period, the packets to send, the typed telemetry rows
(``cpf.timeseries.rows.TickRows``) and the divergence, if any.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cpf.graph import normalize_edges
from cpf.paths import FleetPaths
from cpf.scenario import Scenario
from cpf.state import unpack
from cpf.timeseries.rows import RowDetail, TickRows
from cpf.vehicle import VehicleParams
from cpf.wire import CoordinationPacket
from vehicle_agent.cc_law import CCGains
from vehicle_agent.control import control_tick
from vehicle_agent.coordinator import VehicleCoordinator
from vehicle_agent.envelope import Divergence, Envelope
from vehicle_agent.mission_setup import cc_gains, mission_envelope, pf_gains
from vehicle_agent.pf_law import PFGains


@dataclass(frozen=True, eq=False)
class FleetLaws:
    """What the agents of a mission share: the vehicle model, the gains, the rates."""

    params: VehicleParams
    gains_pf: PFGains
    gains_cc: CCGains
    v_L: float          # formation reference rate [1/s]
    dt_s: float         # control period [s]
    envelope: Envelope

    @classmethod
    def of(cls, sc: Scenario, params: VehicleParams, fleet_paths: FleetPaths,
           gamma0: np.ndarray) -> "FleetLaws":
        return cls(params, pf_gains(sc, params), cc_gains(sc), sc.coordination.v_L,
                   1.0 / sc.rates.control_hz, mission_envelope(sc, params, fleet_paths, gamma0))


class FleetTick(NamedTuple):
    """What one step gives: commands (N, 3) (None after a divergence), the packets to
    broadcast (bytes, or None: not sent), the telemetry rows, and where it diverged."""

    u_cmd: np.ndarray | None
    packets: list[bytes | None]
    rows: TickRows | None
    diverged: Divergence | None


class FleetAgents:
    """The agents of ``ids`` (all of the mission's, or one), each with its coordinator."""

    def __init__(self, laws: FleetLaws, paths: FleetPaths,
                 agents: Sequence[VehicleCoordinator], whole_fleet: bool) -> None:
        self.laws, self.paths, self.agents = laws, paths, list(agents)
        self.ids = tuple(a.vid for a in self.agents)
        self.whole_fleet = whole_fleet
        self._gamma = np.empty(len(self.agents))

    @classmethod
    def build(cls, sc: Scenario, params: VehicleParams, fleet_paths: FleetPaths,
              gamma0: np.ndarray, vehicles: Sequence[int] | None = None) -> "FleetAgents":
        """The agents of ``vehicles`` (default every vehicle) of a checked scenario;
        ``gamma0`` (N_mission,) the mission's gamma(0)."""
        vehicles = tuple(sc.ids if vehicles is None else vehicles)
        edges = normalize_edges(sc.graph.edges)
        rows = [sc.ids.index(v) for v in vehicles]
        agents = [VehicleCoordinator.build(sc, v, edges, gamma0[i]) for v, i in zip(vehicles, rows)]
        return cls(FleetLaws.of(sc, params, fleet_paths, gamma0),
                   FleetPaths(tuple(fleet_paths.paths[i] for i in rows)), agents,
                   whole_fleet=tuple(vehicles) == tuple(sc.ids))

    def opening_packets(self) -> list[bytes | None]:
        """The broadcasts before tick 0: gamma_i(0) at the reference rate."""
        return [a.opening_packet() for a in self.agents]

    def step(self, k: int, x: np.ndarray, received: Sequence[Sequence[CoordinationPacket]],
             detail: bool = False) -> FleetTick:
        """Tick k from the plant states ``x`` (N, 13) and the packets each vehicle received
        since the last step (module docstring); ``detail``: the rows carry what a telemetry
        message needs beyond the series (``RowDetail``)."""
        laws, agents = self.laws, self.agents
        t = k * laws.dt_s
        for agent, packets in zip(agents, received):
            for packet in packets:
                agent.table.accept(packet)
        heard = tuple(a.table.heard(t) for a in agents)
        inputs = [a.neighbour_input(t) for a in agents]
        nbr_at = np.array([s for s, _ in inputs])
        nbr_count = np.array([c for _, c in inputs], dtype=float)
        gamma = np.array([a.gamma for a in agents])
        z = np.array([a.z for a in agents])
        p, R, v, omega = unpack(x)
        res = control_tick(p, R, v, omega, gamma, z, nbr_at, nbr_count, self.paths, laws.v_L,
                           laws.params, laws.gains_pf, laws.gains_cc, laws.dt_s)
        diverged = self._check(t, gamma, z, p, res)
        if diverged is not None:
            return FleetTick(None, [None] * len(agents), None, diverged)
        packets = [a.advance(k, gd, gn, zn) for a, gd, gn, zn
                   in zip(agents, res.gamma_dot, res.gamma_next, res.z_next)]
        out = res.pf
        rows = TickRows(k=k, t_s=t, gamma=gamma, gamma_dot=res.gamma_dot, z=z, p_ned_m=p,
                        R_body_ned=R, rpy_rad=None, v_body_m_s=v, omega_body_rad_s=omega,
                        e_body_m=out.e, V=out.V, u_cmd=res.u_cmd, heard=heard,
                        sent=np.array([a.sent_last for a in agents]), phi=out.phi, z2=out.z2,
                        detail=self._detail(t) if detail else None)
        return FleetTick(res.u_cmd, packets, rows, None)

    def _check(self, t: float, gamma, z, p, res) -> Divergence | None:
        """The envelope: the fleet's when the step holds the whole mission, else each
        vehicle's own against the neighbours it hears."""
        values = {"gamma_dot": res.gamma_dot, "z": z, "p_ned_m": p, "u_cmd": res.u_cmd}
        e_norm = np.linalg.norm(res.pf.e, axis=1)
        if self.whole_fleet:
            return self.laws.envelope.check_fleet(t, self.ids, gamma, values, e_norm)
        for i, agent in enumerate(self.agents):
            table = agent.table
            diverged = self.laws.envelope.check_vehicle(
                t, agent.vid, float(gamma[i]), {name: arr[i:i + 1] for name, arr in values.items()},
                float(e_norm[i]), {j: table.estimate(j, t) for j in table.heard(t)})
            if diverged is not None:
                return diverged
        return None

    def _detail(self, t: float) -> RowDetail:
        return RowDetail(tuple(a.table.ages_s(t) for a in self.agents),
                         tuple(a.packets_sent for a in self.agents),
                         tuple(dict(a.refused) for a in self.agents))

    @property
    def refused(self) -> dict[int, dict[str, int]]:
        """Packets the wire could not carry, per vehicle (those with any)."""
        return {a.vid: dict(a.refused) for a in self.agents if a.refused}
