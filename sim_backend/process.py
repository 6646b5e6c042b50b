"""``cpf plant SCENARIO --vehicle ID``: the Sirene model of one vehicle served over Zenoh.

Publishes its state, holds the last command (zero thrust before the first), steps on the
injected clock; its tick is a scheduler node (``cpf.schedule``):
- lockstep (``LockstepPlant``): on the command of tick k it integrates over the control period
  (RK4 sub-steps at the plant rate) and publishes the state of tick k+1; it publishes the state
  of tick 0 at start and again when its agent is up (the agent may start after it, and
  subscribes to the state before it declares its liveliness token); it stops when its agent
  has gone (no command DEPARTURE_GRACE_S after its token went);
- realtime (``RealtimePlant``): every plant period it integrates one sub-step with the held
  command on the mission clock netem starts, publishing the state first at ``rates.state_hz``
  (default: every sub-step).
Malformed commands are counted and dropped (``SealedDecoder``), and so are commands of a tick
the plant does not expect (lockstep: any but the one it waits for; realtime: one from more than
``cpf.wire.REALTIME_AHEAD_S`` ahead of its clock), so a forged k = 2**32 - 1 cannot lock it.
"""

from __future__ import annotations

import threading

import numpy as np

from cpf import keys
from cpf.bus import DEPARTURE_GRACE_S, InMemoryBus
from cpf.clock import MONOTONIC, WALL, Clock, RealtimeClock, Ticker
from cpf.errors import CpfError
from cpf.proc import EpochListener, Runtime, open_bus, settle_heap, wait_reporting
from cpf.scenario import load_scenario, parse_disturbance
from cpf.schedule import Ended, run_lockstep, run_realtime
from cpf.vehicle import load_vehicle_file
from cpf.wire import CommandMsg, SealedDecoder, StateMsg, decode_json, realtime_limit
from sim_backend.disturbance import disturbed_step
from sim_backend.plant import fast_step
from sim_backend.plant_setup import initial_state

EPOCH_TIMEOUT_S = 120.0


class PlantLink:
    """One vehicle's plant on the bus: its state out, its commands in (decoded, windowed),
    live disturbances in, its agent's liveliness watched."""

    def __init__(self, bus, fleet: str, vehicle: int, sc, lockstep: bool) -> None:
        self.bus, self.vehicle = bus, vehicle
        self.state_key = keys.state(fleet, vehicle)
        self.decoder = SealedDecoder("command", vehicle)
        dt = 1.0 / sc.rates.control_hz
        self.decoder.expect(0, 0 if lockstep else realtime_limit(0.0, dt))
        self.commands: dict[int, CommandMsg] = {}
        self.disturbances = list(sc.disturbances)
        self.now_s = lambda: 0.0          # mission time [s] of this plant (set by its node)
        self.agent_key = keys.alive(fleet, "agent", vehicle)
        bus.subscribe(keys.disturb(fleet, vehicle), self._on_disturb)
        bus.subscribe(keys.cmd(fleet, vehicle), self._on_cmd)
        bus.watch_alive(self.agent_key)

    def _on_cmd(self, _key: str, payload: bytes) -> None:
        msg = self.decoder.decode(payload)
        if msg is not None:
            self.commands[msg.k] = msg

    def _on_disturb(self, _key: str, payload: bytes) -> None:
        """A live disturbance: from this plant's current mission time unless it says."""
        try:
            d = parse_disturbance(decode_json(payload), self.now_s(),
                                  source=f"plant {self.vehicle}: disturbance")
        except CpfError as exc:
            print(str(exc), flush=True)
            return
        vid = self.vehicle
        if getattr(d, "vehicle", vid) == vid and (not getattr(d, "vehicles", ()) or vid in d.vehicles):
            self.disturbances.append(d)
            print(f"plant {vid}: disturbance from now on: {d.model_dump()}", flush=True)

    def agent_up(self) -> bool:
        return self.agent_key in self.bus.alive(self.agent_key)

    def publish(self, k: int, t_s: float, x: np.ndarray, u_applied: np.ndarray) -> None:
        self.bus.publish(self.state_key, StateMsg(self.vehicle, k, t_s, tuple(x[0]),
                                                  tuple(u_applied)).encode())


class LockstepPlant:
    """Tick k: the command of tick k (or the agent gone), then the state of tick k + 1."""

    def __init__(self, link: PlantLink, x: np.ndarray, sc, params, timer: Clock = MONOTONIC) -> None:
        self.link, self.x, self.sc, self.params, self.timer = link, x, sc, params, timer
        self.name = f"plant {link.vehicle}"
        self.dt_s = 1.0 / sc.rates.control_hz
        self._gone_at: float | None = None       # when the agent's token was seen gone [s]
        self.k = 0                               # the tick it is at
        link.now_s = lambda: self.k * self.dt_s

    def _ready(self, k: int) -> bool:
        if k in self.link.commands:
            return True
        if self.link.agent_up():
            self._gone_at = None
            return False
        if self._gone_at is None:
            self._gone_at = self.timer.now()
        return self.timer.now() - self._gone_at >= DEPARTURE_GRACE_S   # its last command late?

    def wait(self, k: int, timeout_s: float, stop: threading.Event) -> bool:
        self.k = k
        self.link.decoder.expect_exactly(k)      # only the command of the tick it waits for
        return self.link.bus.wait_until(lambda: self._ready(k), timeout_s, stop)

    def awaiting(self, k: int) -> str:
        return "its agent's command"

    def step(self, k: int, t_s: float) -> Ended | None:
        command = self.link.commands.pop(k, None)
        if command is None:
            print(f"plant {self.link.vehicle}: agent gone at tick {k}; stopping", flush=True)
            return Ended("departed", k, "its agent has gone")
        u = np.array(command.u, dtype=float)[None, :]
        self.x, u_app = disturbed_step(self.x, u, t_s, self.dt_s, self.sc.rates.substeps,
                                       self.params, (self.link.vehicle,), self.link.disturbances)
        self.link.publish(k + 1, (k + 1) * self.dt_s, self.x, u_app[0])
        return None


class RealtimePlant:
    """Every plant period: windows from the clock, the newest command, the state (every
    ``state_every`` sub-steps), one sub-step; ends at the mission's duration."""

    def __init__(self, link: PlantLink, x: np.ndarray, sc, params, clock: RealtimeClock,
                 announced: bool) -> None:
        self.link, self.x, self.sc, self.params, self.clock = link, x, sc, params, clock
        self.name = f"plant {link.vehicle}"
        self.dt_s, self.dt_plant_s = 1.0 / sc.rates.control_hz, 1.0 / sc.rates.plant_hz
        self.announced = announced      # tick 0's state was published before the epoch
        self.u, self.u_app = np.zeros((1, 3)), np.zeros((1, 3))
        self.latest = -1

    def step(self, k: int, t_s: float) -> Ended | None:
        if t_s >= self.sc.duration_s:
            return Ended("finished", k)
        link = self.link
        link.decoder.expect_realtime(self.clock.now(), self.dt_s)   # no command from the future
        link.bus.drain()
        if link.commands:
            newest = max(link.commands)
            if newest > self.latest:
                self.latest = newest
                self.u = np.array(link.commands[newest].u, dtype=float)[None, :]
            link.commands.clear()
        if k % self.sc.rates.state_every == 0 and not (self.announced and k == 0):
            link.publish(k, t_s, self.x, self.u_app[0])
        self.x, self.u_app = disturbed_step(self.x, self.u, t_s, self.dt_plant_s, 1, self.params,
                                            (link.vehicle,), link.disturbances)
        return None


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
    fast_step(x.copy(), np.zeros((1, 3)), dt, 1, params)     # load the compiled kernel now
    lockstep = rt.clock == "lockstep"
    with open_bus(rt, stop, bus) as bus:
        link = PlantLink(bus, rt.fleet, vehicle, sc, lockstep)
        epoch = None if lockstep else EpochListener(bus, rt.fleet, wall_clock=wall.now)
        bus.declare_token(keys.alive(rt.fleet, "plant", vehicle))
        settle_heap()                       # set up: the loop's collections skip all of it
        if lockstep:
            node = LockstepPlant(link, x, sc, params)
            link.publish(0, 0.0, x, np.zeros(3))          # for netem and the recorder
            if not wait_reporting(lambda t_s: bus.wait_until(link.agent_up, t_s, stop), stop,
                                  f"plant {vehicle}: its agent"):
                return 0
            link.publish(0, 0.0, x, np.zeros(3))          # for the agent, now subscribed
            ended = run_lockstep(node, range(K), dt, stop, stall_s=sc.clock.stall_s)
            if ended.why == "stalled":
                print(ended.detail, flush=True)
                return 1
        else:
            # its pose before the mission starts, once its agent listens (as a vehicle reports
            # its pose before a mission): the agent's first tick, at the epoch, then has it
            announced = bus.wait_until(lambda: link.agent_up() or epoch.epoch_unix_s is not None,
                                       EPOCH_TIMEOUT_S, stop) and link.agent_up()
            if announced:
                link.publish(0, 0.0, x, np.zeros(3))  # tick 0's state: not published again
            if not bus.wait_until(lambda: epoch.epoch_unix_s is not None, EPOCH_TIMEOUT_S, stop):
                return 0 if stop.is_set() else _fail("no mission epoch from netem")
            clock = RealtimeClock(rt.time_scale, epoch.epoch_unix_s, wall)
            link.now_s = clock.now
            node = RealtimePlant(link, x, sc, params, clock, announced)
            run_realtime(node, Ticker(clock, 1.0 / sc.rates.plant_hz, stop=stop), None, stop)
        if link.decoder.rejected:
            print(f"plant {vehicle}: dropped malformed commands: {dict(link.decoder.rejected)}",
                  flush=True)
    return 0


def _fail(msg: str) -> int:
    print(f"plant: {msg}", flush=True)
    return 1
