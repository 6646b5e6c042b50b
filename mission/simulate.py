"""The in-process reference simulation: N vehicles' PF and CC laws, their plants and the
acoustic link wired in one process through the same components the distributed runtime uses
(the wire packet, each vehicle's NeighbourTable, netem's AcousticRelay, on an in-memory bus).

Mission time is a ``SimClock`` the run advances tick by tick (a ``Ticker``: t_k = k dt).
One tick k (dt the control period):
  1. the relay delivers packets due at tick k into the receivers' inboxes;
  2. every agent reads its plant's state and the neighbours it hears (fresh packets),
     runs law (10) over the period and the PF law with gamma_dot from it;
  3. every agent whose transmit policy says so broadcasts its packet: gamma_i(t_{k+1}), the
     state it just integrated to, stamped t_{k+1}; the relay routes it with the links at t_{k+1};
  4. every plant integrates its held command over the period (RK4 sub-steps).
Before tick 0 every agent broadcasts gamma_i(0).
The laws are evaluated for all vehicles at once (they are the same pure functions the agent
process calls with N = 1); what each vehicle does around them (neighbour estimates, controller
memory, transmit decisions) is the agent's own ``VehicleCoordinator``. Every tick the fleet is
checked against its envelope (``vehicle_agent.envelope``): a mission that diverges stops there.

``run_mission`` is the in-process run; ``simulate`` is ``cpf simulate`` (scenario file in,
outputs written by ``mission.outputs.write_outputs``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.checks import make_out_dir
from cpf.clock import SimClock, Ticker
from cpf.graph import normalize_edges
from cpf.model import rot_to_rpy
from cpf.paths import build_paths
from cpf.scenario import Scenario, load_scenario
from cpf.timeseries.assembly import assemble
from cpf.timeseries import MissionSeries
from cpf.vehicle import VehicleParams, load_vehicle_file
from netem.plan import plan_from_scenario
from netem.relay import AcousticRelay
from cpf.state import unpack
from sim_backend.disturbance import disturbed_step
from sim_backend.plant_setup import initial_state
from vehicle_agent.control import control_tick
from vehicle_agent.coordinator import VehicleCoordinator
from vehicle_agent.envelope import Divergence
from vehicle_agent.mission_setup import cc_gains, check_mission, initial_gamma, mission_envelope

FLEET = "sim"


@dataclass(frozen=True, eq=False)
class MissionSetup:
    """Everything a run needs, built and checked from a scenario before anything runs."""

    scenario: Scenario
    params: VehicleParams
    paths: object
    x0: np.ndarray
    gamma0: np.ndarray
    edges: tuple[tuple[int, int], ...]

    @classmethod
    def build(cls, scenario: Scenario) -> "MissionSetup":
        params = load_vehicle_file(scenario.vehicle_path)
        paths = build_paths(scenario)
        check_mission(scenario, params, paths)
        x0 = initial_state(scenario)
        gamma0 = initial_gamma(scenario, paths, x0[:, 0:3])
        return cls(scenario, params, paths, x0, gamma0, normalize_edges(scenario.graph.edges))


class MissionOutcome(NamedTuple):
    """A run's time series, and where it left its envelope (None if it did not)."""

    series: MissionSeries
    diverged: Divergence | None
    refused: dict[int, dict[str, int]]      # packets the wire could not carry, per vehicle


def simulate(scenario_path: str | Path, out_dir: str | Path,
             progress: Callable[[int, int], None] | None = None) -> dict:
    """``cpf simulate``: validate, run (``run_mission``) and write a mission
    (``mission.outputs.write_outputs``); returns its metrics. Raises ConfigError before running
    on bad input. A mission that diverges still writes everything up to the divergence
    (``metrics["diverged"]``)."""
    from mission.figure_worker import FigureWorker
    from mission.outputs import write_outputs

    setup = MissionSetup.build(load_scenario(scenario_path))
    make_out_dir(out_dir)                    # --out is usable, before the mission runs
    with FigureWorker() as figures:          # imports matplotlib while the mission runs
        outcome = run_mission(setup, progress)
        return write_outputs(setup, outcome.series, Path(out_dir), outcome.diverged,
                             outcome.refused, figures=figures)


def run_mission(setup: MissionSetup,
                progress: Callable[[int, int], None] | None = None) -> MissionOutcome:
    """Run the mission in this process (the one entry point); ``progress(k, K)`` is called now
    and then. A mission that leaves its envelope stops there: the series holds the ticks before
    it."""
    from vehicle_agent.mission_setup import pf_gains

    sc = setup.scenario
    ids = sc.ids
    n = len(ids)
    dt = 1.0 / sc.rates.control_hz
    K = int(round(sc.duration_s * sc.rates.control_hz))
    v_L = sc.coordination.v_L
    gains_pf = pf_gains(sc, setup.params)
    gains_cc = cc_gains(sc)
    envelope = mission_envelope(sc, setup.params, setup.paths, setup.gamma0)

    bus = InMemoryBus()
    relay = AcousticRelay(bus, FLEET, setup.edges, plan_from_scenario(sc), dt, delay=sc.link.delay)
    agents = [VehicleCoordinator.build(sc, vid, setup.edges, g0)
              for vid, g0 in zip(ids, setup.gamma0)]
    for agent in agents:
        bus.subscribe(keys.acoustic_rx(FLEET, agent.vid, "*"),
                      lambda key, data, t=agent.table: t.receive(data, keys.sender_id(key)))

    x = setup.x0.copy()
    rec = _Recorder(K, n)
    pos = {vid: i for i, vid in enumerate(ids)}

    def broadcast(k: int, packets: list[bytes | None], p_ned_m: np.ndarray) -> None:
        """The agents' packets of gamma(t_k) (None: not sent); the relay routes with the links
        at t_k and, for the propagation delay, the positions the senders had when they sent
        (tick k - 1)."""
        for agent, packet in zip(agents, packets):
            if packet is not None:
                bus.publish(keys.acoustic_tx(FLEET, agent.vid), packet)
        relay.route(k, dict(zip(ids, p_ned_m)) if relay.needs_positions else None)

    broadcast(0, [a.opening_packet() for a in agents], x[:, 0:3])

    diverged = None
    ticker = Ticker(SimClock(), dt)
    for k in range(K):
        t = ticker.wait_next()                   # k dt
        relay.deliver(k)
        heard = [a.table.heard(t) for a in agents]
        inputs = [a.neighbour_input(t) for a in agents]
        nbr_at = np.array([s for s, _ in inputs])
        nbr_count = np.array([c for _, c in inputs], dtype=float)
        gamma = np.array([a.gamma for a in agents])
        z = np.array([a.z for a in agents])
        p, R, v, omega = unpack(x)
        u_cmd, gamma_dot, gamma_next, z_next, out = control_tick(
            p, R, v, omega, gamma, z, nbr_at, nbr_count, setup.paths, v_L,
            setup.params, gains_pf, gains_cc, dt)
        diverged = envelope.check_fleet(
            t, ids, gamma, {"gamma_dot": gamma_dot, "z": z, "p_ned_m": p, "u_cmd": u_cmd},
            np.linalg.norm(out.e, axis=1))
        if diverged is not None:
            rec.truncate(max(k, 1))
            break

        packets = [a.advance(k, gd, gn, zn)
                   for a, gd, gn, zn in zip(agents, gamma_dot, gamma_next, z_next)]
        broadcast(k + 1, packets, p)

        hears = np.zeros((n, n), dtype=bool)     # by index, linear in the links heard
        hears[[i for i, h in enumerate(heard) for _ in h], [pos[j] for h in heard for j in h]] = True
        sent = np.array([a.sent_last for a in agents])
        x_next, u_applied = disturbed_step(x, u_cmd, t, dt, sc.rates.substeps, setup.params,
                                           ids, sc.disturbances)
        rec.sample(k, t, gamma, gamma_dot, z, p, R, v, omega, out, u_cmd, u_applied, hears, sent)
        x = x_next
        if progress is not None and (k % 100 == 0 or k == K - 1):
            progress(k + 1, K)

    refused = {a.vid: dict(a.refused) for a in agents if a.refused}
    return MissionOutcome(rec.finish(sc, setup), diverged, refused)


class _Recorder:
    """Preallocated per-tick arrays, assembled into a MissionSeries at the end."""

    def __init__(self, K: int, n: int) -> None:
        self.t = np.zeros(K)
        self.gamma, self.gamma_dot, self.z, self.V = (np.zeros((K, n)) for _ in range(4))
        self.p, self.v, self.omega, self.e = (np.zeros((K, n, 3)) for _ in range(4))
        self.R = np.zeros((K, n, 3, 3))          # attitudes; roll, pitch, yaw at the end
        self.u_cmd, self.u_applied = np.zeros((K, n, 3)), np.zeros((K, n, 3))
        self.hears = np.zeros((K, n, n), dtype=bool)
        self.sent = np.zeros((K, n), dtype=bool)

    def truncate(self, K: int) -> None:
        """Keep ticks 0..K-1 only (a mission that stopped early)."""
        for name, arr in vars(self).items():
            setattr(self, name, arr[:K])

    def sample(self, k, t, gamma, gamma_dot, z, p, R, v, omega, out, u_cmd, u_applied,
               hears, sent) -> None:
        self.t[k] = t
        self.gamma[k], self.gamma_dot[k], self.z[k] = gamma, gamma_dot, z
        self.p[k], self.R[k], self.v[k], self.omega[k] = p, R, v, omega
        self.e[k], self.V[k] = out.e, out.V
        self.u_cmd[k], self.u_applied[k], self.hears[k] = u_cmd, u_applied, hears
        self.sent[k] = sent

    def finish(self, sc: Scenario, setup: MissionSetup) -> MissionSeries:
        K, n = self.R.shape[:2]
        rpy = rot_to_rpy(self.R.reshape(K * n, 3, 3)).reshape(K, n, 3)     # one pass, not K
        return assemble(
            scenario_name=sc.name, ids=sc.ids, edges=setup.edges, paths=setup.paths,
            control_hz=sc.rates.control_hz, v_L=sc.coordination.v_L, a1=sc.coordination.a1,
            a2=sc.coordination.a2, t_s=self.t, gamma=self.gamma, gamma_dot=self.gamma_dot,
            z=self.z, p_ned_m=self.p, rpy_rad=rpy, v_body_m_s=self.v,
            omega_body_rad_s=self.omega, e_body_m=self.e, V=self.V, u_cmd=self.u_cmd,
            u_applied=self.u_applied, hears=self.hears, sent=self.sent)
