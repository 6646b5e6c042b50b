"""``cpf netem SCENARIO``: the acoustic-link emulator process, and the mission's clock master.

It receives every coordination packet (``acoustic/tx/<src>``), drops malformed ones (counted),
decides per directed edge with the scenario's link model whether it arrives, delivers it to
``acoustic/rx/<dst>/<src>`` and publishes link events (``net/links``). It answers queries on
``ctl/links`` to cut and restore edges, partition, heal or change the link model live
(``netem.control``). Its tick is a scheduler node (``netem.node``):

- lockstep (``NetemNode`` under ``cpf.schedule.run_lockstep``): tick k closes when every live
  agent's packet for tick k is in (or its word, on ``acoustic/idle``, that it does not transmit
  at this tick: event mode): netem routes them, delivers what is due and publishes the clock
  message of tick k (with the number of packets delivered to each vehicle so far), which lets
  the agents start tick k. An agent whose liveliness goes is no longer waited for.
- realtime (``NetemRealtime``): once every agent is up it publishes the mission epoch (again
  every second), then routes each packet as it comes and delivers it at once.
"""

from __future__ import annotations

import threading

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.clock import MONOTONIC, WALL, Clock, RealtimeClock
from cpf.graph import normalize_edges
from cpf.proc import Runtime, open_bus, settle_heap
from cpf.scenario import load_scenario
from cpf.schedule import GUARD_S, run_lockstep
from netem.control import LinkControl
from netem.node import AgentPresence, IdleWords, LinkEvents, NetemNode, NetemRealtime, Positions
from netem.plan import plan_from_scenario
from netem.relay import AcousticRelay

START_TIMEOUT_S = 120.0     # realtime: every agent up before the epoch
POLL_S = 0.002              # realtime: how long a pass waits for packets [s]


def run_netem(scenario_path: str, rt: Runtime, stop: threading.Event, *,
              bus: InMemoryBus | None = None, wall: Clock = WALL,
              timer: Clock = MONOTONIC) -> int:
    """netem until the mission is over (lockstep: its last tick closed and every agent gone;
    realtime: past its duration with every agent gone) or ``stop``. ``bus``: an in-memory bus
    instead of a Zenoh session (a test); ``wall``: the wall clock realtime mission time is
    read on (and the epoch it announces); ``timer``: the clock of the waits and graces."""
    sc = load_scenario(scenario_path)
    dt = 1.0 / sc.rates.control_hz
    K = int(round(sc.duration_s * sc.rates.control_hz))
    edges = normalize_edges(sc.graph.edges)
    with open_bus(rt, stop, bus) as bus:
        relay = AcousticRelay(bus, rt.fleet, edges, plan_from_scenario(sc), dt, delay=sc.link.delay,
                              quantize=rt.clock == "lockstep")
        relay.decoder.expect(None, 0)               # until the first tick: each agent's first packet
        positions = Positions(bus, rt.fleet, sc.ids) if relay.needs_positions else None
        if positions is not None:
            positions.expect(0)
        events = LinkEvents(bus, rt.fleet, edges)
        bus.queryable(keys.ctl(rt.fleet, "links"), LinkControl(relay, sc.seed, events.pending).answer)
        presence = AgentPresence(bus, rt.fleet, sc.ids, timer)
        bus.declare_token(keys.alive(rt.fleet, "netem"))
        settle_heap()                       # set up: the loop's collections skip all of it
        if rt.clock == "lockstep":
            node = NetemNode(relay, bus, sc.ids, positions, presence=presence, events=events,
                             idle=IdleWords(bus, rt.fleet, sc.ids, relay),
                             clock_key=keys.clock(rt.fleet))
            ended = run_lockstep(node, range(K + 1), dt, stop, stall_s=sc.clock.stall_s)
            if ended.why == "stalled":
                print(f"{ended.detail}; {dict(relay.stats)}", flush=True)
                return 1
            # mission over: stay up (answering queries) until every agent has left
            if not bus.wait_until(lambda: not presence.up(), GUARD_S, stop) and not stop.is_set():
                print(f"netem: agents {sorted(presence.up())} still up "
                      f"{GUARD_S:g} s after the last tick; leaving", flush=True)
        else:
            bus.wait_until(lambda: presence.live() and presence.seen >= set(sc.ids),
                           START_TIMEOUT_S, stop)
            node = NetemRealtime(relay, bus, RealtimeClock(rt.time_scale, wall.now() + 0.5, wall),
                                 sc, positions, presence, events, keys.clock(rt.fleet))
            while not stop.is_set() and node.poll(POLL_S) is None:
                pass
        print(f"netem: {dict(relay.stats)}", flush=True)
    return 0
