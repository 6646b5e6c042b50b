"""``cpf agent SCENARIO --vehicle ID``: one vehicle's PF and CC loop over Zenoh.

Per control tick k it reads its plant's state (through a ``PlantBackend``: the Zenoh plant of
``cpf plant``) and what netem delivered, runs ``control_tick`` (N = 1) around its
``VehicleCoordinator`` (the same per-vehicle step the in-process run uses), sends the command
to its plant, broadcasts its coordination packet (gamma at t_{k+1}, stamped t_{k+1}) when its
transmit policy says so, and publishes telemetry. A neighbour counts in N_i,p only while its
last packet is fresh (``NeighbourTable``).
- lockstep: tick k starts when the plant's state of tick k and netem's clock message of tick k
  (with how many packets it delivered to this vehicle) are both in; a tick without a
  transmission (event mode) is announced on ``acoustic/idle`` so netem can close it;
- realtime: deadlines t0 + k dt on the mission clock; overruns are counted and published.
Malformed states and packets are counted and dropped. If the vehicle leaves the mission's
envelope (``vehicle_agent.envelope``) it publishes a ``diverged`` event, says so in one line
and exits with code 3.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from contextlib import ExitStack

import numpy as np

from cpf import jsonmsg, keys
from cpf.bus import InMemoryBus
from cpf.clock import WALL, Clock, RealtimeClock, Ticker
from cpf.graph import normalize_edges
from cpf.paths import FleetPaths, build_paths
from cpf.proc import EpochListener, Runtime, open_bus, settle_heap, wait_alive, wait_reporting
from cpf.scenario import load_scenario
from cpf.state import unpack
from cpf.vehicle import load_vehicle_file
from cpf.wire import (AcousticIdle, SealedDecoder, StateMsg, Telemetry, VehicleEvent, decode_json,
                      encode_json, realtime_limit)
from vehicle_agent.backend_zenoh import ZenohPlant
from vehicle_agent.control import control_tick, warm_up
from vehicle_agent.coordinator import VehicleCoordinator
from vehicle_agent.mission_setup import cc_gains, check_mission, initial_gamma, mission_envelope, pf_gains

EXIT_DIVERGED = 3


def _rpy(R) -> list[float]:
    """ZYX roll, pitch, yaw [rad] of one rotation matrix (as cpf.model.rot_to_rpy, for N = 1)."""
    (r00, _, _), (r10, _, _), (r20, r21, r22) = R.tolist()
    return [math.atan2(r21, r22), -math.asin(min(1.0, max(-1.0, r20))), math.atan2(r10, r00)]


def _telemetry(vid, k, t, gamma, z, res, p, R, v, omega, coord: VehicleCoordinator,
               ticker_overruns, compute_ms, published, rejected, late_ms, plant_alive,
               mavlink) -> Telemetry:
    """The telemetry message of tick k."""
    out = res.pf
    table = coord.table
    return Telemetry(
        vehicle=vid, k=k, t_s=t, gamma=float(gamma), gamma_dot=float(res.gamma_dot[0]),
        z=float(z), p_ned_m=p[0].tolist(), rpy_rad=_rpy(R[0]),
        v_body_m_s=v[0].tolist(), omega_body_rad_s=omega[0].tolist(),
        e_body_m=np.asarray(out.e)[0].tolist(), e_norm_m=float(np.linalg.norm(out.e[0])),
        phi=np.asarray(out.phi)[0].tolist(), z2=np.asarray(out.z2)[0].tolist(),
        V=float(out.V[0]), u_cmd=res.u_cmd[0].tolist(), heard=list(table.heard(t)),
        ages_s={str(j): a for j, a in table.ages_s(t).items()}, overruns=ticker_overruns,
        compute_ms=compute_ms, published=published, rejected=rejected,
        estimator=table.estimator.kind, transmit_mode=coord.transmitter.policy.mode,
        sent=coord.sent_last, packets_sent=coord.packets_sent,
        packets_refused=dict(coord.refused), late_ms=late_ms, plant_alive=plant_alive,
        mavlink=mavlink)


def _open_plant(stack: ExitStack, bus, rt: Runtime, sc, params, vehicle: int, mavlink: dict | None):
    """The vehicle's plant backend: the Zenoh plant, or (``mavlink``: endpoint, signing key
    file, tlog file) a MAVLink vehicle, whose every message is also put on the bus as JSON
    (``keys.mavlink``) for the recorder, from the agent's own loop."""
    if mavlink is None:
        return ZenohPlant(bus, rt.fleet, vehicle), None
    from cpf import mavlink as cm
    from vehicle_agent.backend_mavlink import open_mavlink_backend

    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def on_message(msg) -> None:              # the backend's receiver thread: hand over only
        if inbox.qsize() < MAVLINK_INBOX_MAX:
            inbox.put(msg)

    plant = stack.enter_context(open_mavlink_backend(
        sc, params, vehicle, mavlink["endpoint"], clock=rt.clock, time_scale=rt.time_scale,
        signing_key_path=mavlink.get("signing_key"), tlog_path=mavlink.get("tlog"),
        on_message=on_message))

    def forward() -> None:
        """Publish what the vehicle said since the last call (agent thread)."""
        while True:
            try:
                msg = inbox.get_nowait()
            except queue.Empty:
                return
            if msg.get_type() != "BAD_DATA":
                bus.publish(keys.mavlink(rt.fleet, vehicle, msg.get_type()), encode_json(cm.to_json(msg)))

    return plant, forward


MAVLINK_INBOX_MAX = 10_000


def run_agent(scenario_path: str, vehicle: int, rt: Runtime, stop: threading.Event,
              mavlink: dict | None = None, *, bus: InMemoryBus | None = None,
              wall: Clock = WALL) -> int:
    """The agent of ``vehicle``; ``mavlink``: {"endpoint", "signing_key", "tlog"} to fly a
    MAVLink vehicle instead of the Zenoh plant. ``bus``: an in-memory bus instead of a Zenoh
    session (a test); ``wall``: the wall clock of the realtime mission clock."""
    sc = load_scenario(scenario_path)
    if vehicle not in sc.ids:
        raise ValueError(f"--vehicle {vehicle}: not in the scenario (ids {list(sc.ids)})")
    params = load_vehicle_file(sc.vehicle_path)
    fleet_paths = build_paths(sc)
    check_mission(sc, params, fleet_paths)
    i = sc.ids.index(vehicle)
    own_path = FleetPaths((fleet_paths.paths[i],))
    gains_pf, gains_cc = pf_gains(sc, params), cc_gains(sc)
    dt = 1.0 / sc.rates.control_hz
    K = int(round(sc.duration_s * sc.rates.control_hz))
    v_L = sc.coordination.v_L
    fleet = rt.fleet
    edges = normalize_edges(sc.graph.edges)

    gamma0_all = initial_gamma(sc, fleet_paths, np.array([v.initial.p_ned_m for v in sc.vehicles]))
    envelope = mission_envelope(sc, params, fleet_paths, gamma0_all)
    given = sc.vehicles[i].initial.gamma

    warm_up(own_path, params, gains_pf, gains_cc)
    with open_bus(rt, stop, bus) as bus, ExitStack() as stack:
        plant, forward = _open_plant(stack, bus, rt, sc, params, vehicle, mavlink)
        coord = VehicleCoordinator.build(sc, vehicle, edges, gamma0_all[i])
        table = coord.table
        # acceptance windows (cpf.wire) until the first tick: lockstep tick 0; realtime 1 s
        lockstep = rt.clock == "lockstep"
        states_in = plant.decoder if isinstance(plant.decoder, SealedDecoder) else None  # Zenoh plant
        if states_in is not None:
            states_in.expect(0, 0 if lockstep else realtime_limit(0.0, 1.0 / sc.rates.plant_hz))
        table.decoder.expect(None, 0 if lockstep else realtime_limit(0.0, dt) + 1)
        clock_delivered: dict[int, int] = {}

        def on_clock(_key: str, payload: bytes) -> None:
            msg = decode_json(payload)
            if msg and isinstance(msg.get("k"), int) and isinstance(msg.get("delivered"), dict):
                k_, n = msg["k"], msg["delivered"].get(str(vehicle), 0)
                # a tick of the mission, and no more packets than the neighbours can have sent
                if (0 <= k_ <= K and isinstance(n, int) and not isinstance(n, bool)
                        and 0 <= n <= (k_ + 1) * len(table.neighbours)):
                    clock_delivered[k_] = n

        bus.subscribe(keys.acoustic_rx(fleet, vehicle, "*"), lambda key, p: table.receive(p, keys.sender_id(key)))
        epoch = EpochListener(bus, fleet, wall_clock=wall.now) if rt.clock == "realtime" else None
        if rt.clock == "lockstep":
            bus.subscribe(keys.clock(fleet), on_clock)
        needs = [keys.alive(fleet, "netem")] + ([keys.alive(fleet, "plant", vehicle)] if mavlink is None else [])
        wait_alive(bus, needs, stop)          # a MAVLink vehicle is not on the bus: first_state waits
        bus.declare_token(keys.alive(fleet, "agent", vehicle))
        state_key = keys.state(fleet, vehicle)

        def relay_state(state) -> None:
            """MAVLink: the vehicle's state on the fleet bus, as a Zenoh plant would put it
            (netem's propagation delays and the recorder read it there)."""
            bus.publish(state_key, StateMsg(vehicle, state.k, state.t_s, tuple(state.x),
                                            tuple(state.u_applied)).encode())
            forward()

        tx_key, idle_key = keys.acoustic_tx(fleet, vehicle), keys.acoustic_idle(fleet, vehicle)
        tel_key = keys.telemetry(fleet, vehicle)
        published = 0

        first = plant.first_state(60.0, stop)
        if first is None:
            return 0 if stop.is_set() else _fail(vehicle, "no state from the plant")
        if forward is not None:
            relay_state(first)
        if given is None:        # gamma(0) from where the plant says the vehicle is
            coord.gamma = float(initial_gamma(sc, fleet_paths, np.repeat(first.x[None, :3], len(sc.ids), 0))[i])
        opening = coord.opening_packet()
        if opening is not None:
            bus.publish(tx_key, opening)

        settle_heap()                       # set up: the loop's collections skip all of it
        ticker, late_ms = None, 0.0
        if rt.clock == "realtime":
            if not bus.wait_until(lambda: epoch.epoch_unix_s is not None, 120.0, stop):
                return 0 if stop.is_set() else _fail(vehicle, "no mission epoch from netem")
            ticker = Ticker(RealtimeClock(rt.time_scale, epoch.epoch_unix_s, wall), dt, stop=stop)

        for k in range(K):
            if stop.is_set():
                break
            t = k * dt
            if ticker is None:
                if states_in is not None:
                    states_in.expect_exactly(k)    # only the state of the tick it waits for
                table.decoder.expect(None, k)      # a packet delivered by tick k has seq <= k
                state = wait_reporting(lambda t_s: plant.wait_state(k, t_s, stop), stop,
                                       f"agent {vehicle}: tick {k}: the plant's state")
                if state is None:
                    return 0
                if forward is not None and k > 0:
                    relay_state(state)
                ready = lambda: k in clock_delivered and table.decoder.accepted >= clock_delivered[k]
                if not wait_reporting(lambda t_s: bus.wait_until(ready, t_s, stop), stop,
                                      f"agent {vehicle}: tick {k}: netem's clock and packets"):
                    return 0
            else:
                ticker.wait_next()
                if stop.is_set():
                    break
                late_ms = ticker.late_s / rt.time_scale * 1e3
                if states_in is not None:
                    states_in.expect_realtime(ticker.clock.now(), 1.0 / sc.rates.plant_hz)
                table.decoder.expect_realtime(ticker.clock.now(), dt, lead=1)
                bus.drain()
                state = plant.latest_state()
                if forward is not None and state is not None:
                    relay_state(state)
            t0 = time.perf_counter()
            p, R, v, omega = unpack(state.x[None, :])
            nbr_at, nbr_count = coord.neighbour_input(t)
            gamma, z = coord.gamma, coord.z
            res = control_tick(p, R, v, omega, np.array([gamma]), np.array([z]), nbr_at[None, :],
                               np.array([float(nbr_count)]), own_path, v_L, params, gains_pf,
                               gains_cc, dt)
            e_norm = float(np.linalg.norm(res.pf.e[0]))
            diverged = envelope.check_vehicle(
                t, vehicle, gamma, {"gamma_dot": res.gamma_dot, "z": z, "p_ned_m": p, "u_cmd": res.u_cmd},
                e_norm, {j: table.estimate(j, t) for j in table.heard(t)})
            if diverged is not None:
                bus.publish(keys.events(fleet, vehicle), jsonmsg.encode(VehicleEvent(
                    event="diverged", t_s=diverged.t_s, vehicle=diverged.vehicle, what=diverged.what)))
                print(f"agent {vehicle}: {diverged.line()}", flush=True)
                return EXIT_DIVERGED
            plant.send_command(k, t, res.u_cmd[0])
            packet = coord.advance(k, float(res.gamma_dot[0]), float(res.gamma_next[0]), float(res.z_next[0]))
            if packet is not None:
                bus.publish(tx_key, packet)
            elif ticker is None:
                bus.publish(idle_key, jsonmsg.encode(AcousticIdle(k=k + 1)))
            compute_ms = (time.perf_counter() - t0) * 1e3
            published += 1
            rejected = dict(table.decoder.rejected)
            rejected.update({f"state_{r}": c for r, c in plant.decoder.rejected.items()})
            tel = _telemetry(vehicle, k, t, gamma, z, res, p, R, v, omega, coord,
                             ticker.overruns if ticker else 0, compute_ms, published, rejected,
                             late_ms if ticker is not None else None,   # wall-clock lateness
                             plant.alive(),
                             {k_: int(v_) for k_, v_ in plant.stats.items()} if mavlink is not None else None)
            bus.publish(tel_key, jsonmsg.encode(tel))
        if not stop.is_set():
            bus.publish(keys.events(fleet, vehicle), jsonmsg.encode(VehicleEvent(
                event="finished", t_s=K * dt, vehicle=vehicle, what=f"{K} ticks")))
    return 0


def _fail(vehicle: int, msg: str) -> int:
    print(f"agent {vehicle}: {msg}", flush=True)
    return 1
