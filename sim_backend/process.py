"""``cpf plant SCENARIO --vehicle ID``: the Sirene model of one vehicle served over Zenoh.

Publishes its state, holds the last command (zero thrust before the first), steps on the
injected clock:
- lockstep: on the command of tick k it integrates over the control period (RK4 sub-steps at
  the plant rate) and publishes the state of tick k+1; it publishes the state of tick 0 at
  start and again when its agent is up (the agent may start after it, and subscribes to the
  state before it declares its liveliness token); it stops when its agent has gone;
- realtime: every plant period it integrates one sub-step with the held command on the
  mission clock netem starts, publishing the state first at ``rates.state_hz`` (default: every
  sub-step).
Malformed commands are counted and dropped (``SealedDecoder``), and so are commands of a tick
the plant does not expect (lockstep: any but the one it waits for; realtime: one from more than
``cpf.wire.REALTIME_AHEAD_S`` ahead of its clock), so a forged k = 2**32 - 1 cannot lock it.
"""

from __future__ import annotations

import threading

import numpy as np

from cpf import keys
from cpf.bus import DEPARTURE_GRACE_S, InMemoryBus
from cpf.clock import WALL, Clock, RealtimeClock, Ticker
from cpf.errors import CpfError
from cpf.proc import EpochListener, Runtime, open_bus, settle_heap, wait_reporting
from cpf.scenario import load_scenario, parse_disturbance
from cpf.vehicle import load_vehicle_file
from cpf.wire import CommandMsg, SealedDecoder, StateMsg, decode_json, realtime_limit
from sim_backend.disturbance import disturbed_step
from sim_backend.plant import fast_step
from sim_backend.plant_setup import initial_state


def run_plant(scenario_path: str, vehicle: int, rt: Runtime, stop: threading.Event, *,
              bus: InMemoryBus | None = None, wall: Clock = WALL) -> int:
    """The plant of ``vehicle`` until the mission's last tick, its agent's leaving (lockstep:
    no command DEPARTURE_GRACE_S after its token went), or ``stop``.
    ``bus``: an in-memory bus instead of a Zenoh session (a test); ``wall``: the wall clock of
    the realtime mission clock."""
    sc = load_scenario(scenario_path)
    if vehicle not in sc.ids:
        raise ValueError(f"--vehicle {vehicle}: not in the scenario (ids {list(sc.ids)})")
    params = load_vehicle_file(sc.vehicle_path)
    i = sc.ids.index(vehicle)
    x = initial_state(sc)[i:i + 1]
    dt = 1.0 / sc.rates.control_hz
    K = int(round(sc.duration_s * sc.rates.control_hz))
    fleet = rt.fleet
    state_key = keys.state(fleet, vehicle)

    fast_step(x.copy(), np.zeros((1, 3)), dt, 1, params)     # load the compiled kernel now
    with open_bus(rt, stop, bus) as bus:
        decoder = SealedDecoder("command", vehicle)
        decoder.expect(0, 0 if rt.clock == "lockstep" else realtime_limit(0.0, dt))
        commands: dict[int, CommandMsg] = {}

        disturbances = list(sc.disturbances)
        disturb_refused = 0
        now_s = lambda: 0.0          # mission time [s] of this plant (set by its clock below)

        def on_disturb(_key: str, payload: bytes) -> None:
            """A live disturbance: from this plant's current mission time unless it says."""
            nonlocal disturb_refused
            msg = decode_json(payload)
            try:
                d = parse_disturbance(msg, now_s(), source=f"plant {vehicle}: disturbance")
            except CpfError as exc:
                disturb_refused += 1
                print(str(exc), flush=True)
                return
            if getattr(d, "vehicle", vehicle) == vehicle and (not getattr(d, "vehicles", ()) or vehicle in d.vehicles):
                disturbances.append(d)
                print(f"plant {vehicle}: disturbance from now on: {d.model_dump()}", flush=True)

        bus.subscribe(keys.disturb(fleet, vehicle), on_disturb)

        def on_cmd(_key: str, payload: bytes) -> None:
            msg = decoder.decode(payload)
            if msg is not None:
                commands[msg.k] = msg

        bus.subscribe(keys.cmd(fleet, vehicle), on_cmd)
        epoch = EpochListener(bus, fleet, wall_clock=wall.now) if rt.clock == "realtime" else None
        agent_key = keys.alive(fleet, "agent", vehicle)
        bus.watch_alive(agent_key)

        def agent_up() -> bool:
            return agent_key in bus.alive(agent_key)

        bus.declare_token(keys.alive(fleet, "plant", vehicle))

        def publish(k: int, t_s: float, u_applied: np.ndarray) -> None:
            bus.publish(state_key, StateMsg(vehicle, k, t_s, tuple(x[0]), tuple(u_applied)).encode())

        settle_heap()                       # set up: the loop's collections skip all of it
        if rt.clock == "lockstep":
            k, u_applied = 0, np.zeros(3)
            now_s = lambda: k * dt
            publish(0, 0.0, u_applied)            # for netem and the recorder
            if not wait_reporting(lambda t_s: bus.wait_until(agent_up, t_s, stop), stop,
                                  f"plant {vehicle}: its agent"):
                return 0
            publish(0, 0.0, u_applied)            # for the agent, now subscribed
            while k < K and not stop.is_set():
                decoder.expect_exactly(k)         # only the command of the tick it waits for
                if not wait_reporting(lambda t_s: bus.wait_until(
                        lambda: k in commands or not agent_up(), t_s, stop), stop,
                        f"plant {vehicle}: tick {k}: its agent's command"):
                    break
                if k not in commands and not bus.wait_until(lambda: k in commands,
                                                            DEPARTURE_GRACE_S, stop):
                    print(f"plant {vehicle}: agent gone at tick {k}; stopping", flush=True)
                    break
                u = np.array(commands.pop(k).u, dtype=float)[None, :]
                x, u_app = disturbed_step(x, u, k * dt, dt, sc.rates.substeps, params, (vehicle,),
                                          disturbances)
                k += 1
                publish(k, k * dt, u_app[0])
        else:
            # its pose before the mission starts, once its agent listens (as a vehicle reports
            # its pose before a mission): the agent's first tick, at the epoch, then has it
            announced = bus.wait_until(lambda: agent_up() or epoch.epoch_unix_s is not None,
                                       120.0, stop) and agent_up()
            if announced:
                publish(0, 0.0, np.zeros(3))     # tick 0's state: not published again below
            if not bus.wait_until(lambda: epoch.epoch_unix_s is not None, 120.0, stop):
                return 0 if stop.is_set() else _fail("no mission epoch from netem")
            clock = RealtimeClock(rt.time_scale, epoch.epoch_unix_s, wall)
            now_s = clock.now
            dt_plant = 1.0 / sc.rates.plant_hz
            ticker = Ticker(clock, dt_plant, stop=stop)
            u, u_app = np.zeros((1, 3)), np.zeros((1, 3))
            latest = -1
            while not stop.is_set():
                t = ticker.wait_next()
                if t >= sc.duration_s or stop.is_set():
                    break
                decoder.expect_realtime(clock.now(), dt)   # no command from the future
                bus.drain()
                if commands:
                    newest = max(commands)
                    if newest > latest:
                        latest = newest
                        u = np.array(commands[newest].u, dtype=float)[None, :]
                    commands.clear()
                if (ticker.k - 1) % sc.rates.state_every == 0 and not (announced and ticker.k == 1):
                    publish(ticker.k - 1, t, u_app[0])
                x, u_app = disturbed_step(x, u, t, dt_plant, 1, params, (vehicle,), disturbances)
        if decoder.rejected:
            print(f"plant {vehicle}: dropped malformed commands: {dict(decoder.rejected)}", flush=True)
    return 0


def _fail(msg: str) -> int:
    print(f"plant: {msg}", flush=True)
    return 1
