"""``cpf netem SCENARIO``: the acoustic-link emulator process, and the mission's clock master.

It receives every coordination packet (``acoustic/tx/<src>``), drops malformed ones (counted),
decides per directed edge with the scenario's link model whether it arrives, delivers it to
``acoustic/rx/<dst>/<src>`` and publishes link events (``net/links``). It answers queries on
``ctl/links`` to cut and restore edges, partition, heal or change the link model live.

- lockstep: tick k closes when every live agent's packet for tick k is in (or its word, on
  ``acoustic/idle``, that it does not transmit at this tick: event mode): netem routes them,
  delivers what is due and publishes the clock message of tick k (with the number of packets
  delivered to each vehicle so far), which lets the agents start tick k. An agent whose
  liveliness goes is no longer waited for.
- realtime: once every agent is up it publishes the mission epoch (again every second), then
  routes each packet as it comes and delivers it at once.
"""

from __future__ import annotations

import json
import math
import threading
import time

from pydantic import ValidationError

from cpf import keys
from cpf.bus import DEPARTURE_GRACE_S, InMemoryBus
from cpf.clock import WALL, Clock, RealtimeClock
from cpf.graph import normalize_edges
from cpf.proc import Runtime, open_bus, settle_heap
from cpf.scenario import LinkSpec, load_scenario
from cpf.vehicle import format_validation_error
from cpf.jsonmsg import encode
from cpf.wire import ClockTick, LinkEvent, SealedDecoder, decode_json
from netem.plan import link_plan, plan_from_scenario
from netem.relay import AcousticRelay


MAX_QUERY_BYTES = 64 * 1024     # a link-control request is a few hundred bytes
LIVENESS_S = 30.0   # lockstep: a tick waiting this long for live agents is reported (and waits on)
OPS = ("show", "down", "up", "partition", "heal", "set")


class LinkControl:
    """The ``ctl/links`` query interface over a relay (JSON in, JSON out).

    Every payload gets an answer: ``{"ok": true, ...}`` for a valid request, otherwise
    ``{"ok": false, "error": <what is wrong>}`` (not JSON, not an object, unknown op, an edge
    that is not two vehicle ids of the graph, ...); nothing a client sends raises out of
    ``answer``. ``refused`` counts the refusals by reason."""

    def __init__(self, relay: AcousticRelay, seed: int, events: list) -> None:
        self.relay, self.seed, self.events = relay, seed, events
        self.edges = {tuple(sorted(e)) for e in relay.edges}
        self.vehicles = {v for e in self.edges for v in e}
        self.refused: dict[str, int] = {}

    def answer(self, _key: str, payload: bytes) -> bytes:
        try:
            req = self._parse(payload)
            reply = self._apply(req) if isinstance(req, dict) else {"ok": False, "error": req}
        except (ValueError, KeyError, TypeError, OverflowError) as exc:
            reply = {"ok": False, "error": str(exc) or type(exc).__name__}
        except Exception as exc:  # noqa: BLE001 - a query never takes netem down
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        if not reply.get("ok"):
            reason = str(reply["error"]).split(":")[0][:60]
            self.refused[reason] = self.refused.get(reason, 0) + 1
        return json.dumps(reply).encode()

    @staticmethod
    def _parse(payload: bytes) -> dict | str:
        """The request object, or why there is none."""
        if not payload:
            return {"op": "show"}
        if len(payload) > MAX_QUERY_BYTES:
            return f"request too long ({len(payload)} bytes > {MAX_QUERY_BYTES})"
        req = decode_json(payload)      # None for non-UTF-8, non-JSON, NaN, deep nesting, non-object
        if req is None:
            return "request is not a JSON object (expected e.g. {\"op\": \"show\"})"
        return req

    def _vehicle(self, value) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value not in self.vehicles:
            raise ValueError(f"bad vehicle {value!r}: expected one of {sorted(self.vehicles)}")
        return value

    def _edge(self, value) -> tuple[int, int]:
        if not isinstance(value, list) or len(value) != 2:
            raise ValueError(f"bad edge {value!r}: expected [i, j], two vehicle ids")
        i, j = self._vehicle(value[0]), self._vehicle(value[1])
        edge = (min(i, j), max(i, j))
        if edge not in self.edges:
            raise ValueError(f"edge {i}-{j} is not in the communication graph")
        return edge

    def _apply(self, req: dict) -> dict:
        op = req.get("op", "show")
        if not isinstance(op, str) or op not in OPS:
            raise ValueError(f"unknown op {op!r} ({', '.join(OPS)})")
        if op in ("down", "up") and "edge" not in req:
            raise ValueError(f"op {op}: needs an edge [i, j]")
        if op == "down":
            self.relay.cut_edge(*self._edge(req["edge"]))
        elif op == "up":
            self.relay.restore_edge(*self._edge(req["edge"]))
        elif op == "partition":
            groups = req.get("groups")
            if not isinstance(groups, list) or len(groups) < 2 or not all(
                    isinstance(g, list) and g for g in groups):
                raise ValueError(f"bad groups {groups!r}: expected [[i, ...], [j, ...], ...]")
            groups = [set(self._vehicle(v) for v in g) for g in groups]
            for i, j in self.edges:
                if not any(i in g and j in g for g in groups):
                    self.relay.cut_edge(i, j)
        elif op == "heal":
            self.relay.cut.clear()
        elif op == "set":
            if not isinstance(req.get("model"), dict):
                raise ValueError("op set: needs a model object, e.g. {\"model\": \"always\"}")
            try:
                spec = LinkSpec.model_validate(req["model"])
            except ValidationError as exc:
                raise ValueError(f"bad model: {format_validation_error(exc)}") from None
            self.relay.set_plan(link_plan(spec, self.seed))
        if op != "show":
            self.events.append({"event": "control", "detail": json.dumps(req)})
        cut = sorted({tuple(sorted(e)) for e in self.relay.cut})
        return {"ok": True, "op": op, "cut": [list(e) for e in cut],
                "model": self.relay.plan.describe(), "stats": dict(self.relay.stats)}


def run_netem(scenario_path: str, rt: Runtime, stop: threading.Event, *,
              bus: InMemoryBus | None = None, wall: Clock = WALL) -> int:
    """netem until the mission is over (lockstep: its last tick closed and every agent gone;
    realtime: past its duration with every agent gone) or ``stop``. ``bus``: an in-memory bus
    instead of a Zenoh session (a test); ``wall``: the wall clock realtime mission time is
    read on (and the epoch it announces)."""
    sc = load_scenario(scenario_path)
    dt = 1.0 / sc.rates.control_hz
    K = int(round(sc.duration_s * sc.rates.control_hz))
    fleet = rt.fleet
    edges = normalize_edges(sc.graph.edges)
    agents = {vid: keys.alive(fleet, "agent", vid) for vid in sc.ids}

    with open_bus(rt, stop, bus) as bus:
        relay = AcousticRelay(bus, fleet, edges, plan_from_scenario(sc), dt, delay=sc.link.delay,
                              quantize=rt.clock == "lockstep")
        relay.decoder.expect(None, 0)               # until the first tick: each agent's first packet
        positions = _Positions(bus, fleet, sc.ids) if relay.needs_positions else None
        if positions is not None:
            positions.expect(0)
        pending_events: list[dict] = []
        control = LinkControl(relay, sc.seed, pending_events)
        bus.queryable(keys.ctl(fleet, "links"), control.answer)
        bus.watch_alive(keys.alive(fleet, "agent", "*"))
        seen_alive: set[int] = set()
        last_up: dict[int, float] = {}      # when each agent's token was last seen [s, monotonic]
        links_key, clock_key = keys.links(fleet), keys.clock(fleet)
        bus.declare_token(keys.alive(fleet, "netem"))

        def agents_up() -> set[int]:
            """The agents whose token is up now."""
            alive = bus.alive(keys.alive(fleet, "agent", "*"))
            now = {vid for vid, key in agents.items() if key in alive}
            seen_alive.update(now)
            t = time.monotonic()
            last_up.update((vid, t) for vid in now)
            return now

        def live_agents() -> set[int]:
            """The agents whose packets are still counted on: up, not yet seen, or gone for
            less than DEPARTURE_GRACE_S (their last packets may still be on the way)."""
            agents_up()
            t = time.monotonic()
            return {vid for vid in sc.ids
                    if vid not in seen_alive or t - last_up[vid] < DEPARTURE_GRACE_S}

        last_ok: dict[tuple[int, int], bool] = {}
        edge_state: dict[tuple[int, int], bool] = {}

        def flush_events(t_s: float, decisions) -> None:
            """Link events: every packet's fate, then edge_up / edge_down when an edge's state
            (its last packets delivered both ways) changes."""
            for d in decisions:      # netem.relay.Decision: reason of a loss, send time, delay
                bus.publish(links_key, encode(LinkEvent(t_s=d.t_s, event="delivered" if d.ok else "dropped",
                                                        src=d.src, dst=d.dst, reason=d.reason,
                                                        delay_s=d.delay_s)))
                if d.reason != "outside_slot":       # the modem never sent it: not the edge's state
                    last_ok[(d.src, d.dst)] = d.ok
            for i, j in edges:
                if (i, j) in last_ok and (j, i) in last_ok:
                    up = last_ok[(i, j)] and last_ok[(j, i)]
                    if edge_state.get((i, j)) != up:
                        edge_state[(i, j)] = up
                        bus.publish(links_key, encode(LinkEvent(t_s=t_s, event="edge_up" if up else "edge_down",
                                                                src=i, dst=j)))
            while pending_events:
                bus.publish(links_key, encode(LinkEvent(t_s=t_s, **pending_events.pop(0))))

        settle_heap()                       # set up: the loop's collections skip all of it
        if rt.clock == "lockstep":
            k = 0
            everyone_gone = False            # every agent has been seen and has left
            idle_k: dict[int, int] = {}      # event mode: the last tick an agent said it skips

            def on_idle(key: str, payload: bytes) -> None:
                src, msg = keys.sender_id(key), decode_json(payload)
                tick = msg.get("k") if msg else None
                if src in agents and isinstance(tick, int) and not isinstance(tick, bool) \
                        and k <= tick <= k + 1:
                    idle_k[src] = max(idle_k.get(src, -1), tick)
                else:
                    relay.stats["dropped_bad_idle"] += 1

            bus.subscribe(keys.acoustic_idle(fleet, "*"), on_idle)
            while k <= K and not stop.is_set():
                relay.decoder.expect_exactly(k)   # only the packets of the tick it waits for
                if positions is not None:
                    positions.expect(k)

                def ready() -> bool:
                    nonlocal everyone_gone
                    waiting = live_agents()
                    everyone_gone = not waiting and bool(seen_alive)
                    return everyone_gone or (
                        all(max(relay.last_seq.get(vid, -1), idle_k.get(vid, -1)) >= k
                            for vid in waiting)
                        and (positions is None or positions.have(waiting, max(k - 1, 0))))

                if not bus.wait_until(ready, LIVENESS_S, stop):
                    if not stop.is_set():
                        late = sorted(v for v in live_agents()
                                      if max(relay.last_seq.get(v, -1), idle_k.get(v, -1)) < k)
                        print(f"netem: tick {k} has waited {LIVENESS_S:g} s for agents {late} "
                              "(alive, silent); still waiting", flush=True)
                    continue
                where = positions.at(max(k - 1, 0)) if positions else None
                decisions = relay.route(k, where)
                flush_events(k * dt, decisions + relay.deliver(k))
                bus.publish(clock_key, encode(ClockTick(k=k, t_s=k * dt,
                                                    delivered={str(v): relay.delivered_to[v] for v in sc.ids})))
                k += 1
                if everyone_gone:          # this tick closed with what they sent: no more
                    break
            # mission over: stay up (answering queries) until every agent has left
            if not bus.wait_until(lambda: not agents_up(), LIVENESS_S, stop) \
                    and not stop.is_set():
                print(f"netem: agents {sorted(agents_up())} still up "
                      f"{LIVENESS_S:g} s after the last tick; leaving", flush=True)
        else:
            bus.wait_until(lambda: live_agents() and seen_alive >= set(sc.ids), 120.0, stop)
            clock = RealtimeClock(rt.time_scale, wall.now() + 0.5, wall)
            last_announce = -math.inf       # mission time of the last epoch announcement [s]
            while not stop.is_set():
                t_now = clock.now()
                if t_now - last_announce > rt.time_scale:      # every second of wall time
                    bus.publish(clock_key, encode(ClockTick(k=0, t_s=0.0, epoch_unix_s=clock.epoch_unix_s)))
                    last_announce = t_now
                relay.decoder.expect_realtime(t_now, dt, lead=1)   # seq k+1 is sent in tick k
                if positions is not None:
                    positions.expect_realtime(t_now, 1.0 / sc.rates.plant_hz)
                bus.drain(0.002)
                t_mission = clock.now()
                # route as packets come, with the links now; deliver after the delay alone
                where = positions.latest() if positions else None
                if positions is None or positions.have(live_agents(), 0):
                    flush_events(t_mission, relay.route(max(t_mission, 0.0) / dt, where))
                late = relay.deliver(t_mission / dt)       # medium losses are decided on arrival
                if late:
                    flush_events(t_mission, late)
                if t_mission > sc.duration_s + 1.0 and not agents_up():
                    break
        print(f"netem: {dict(relay.stats)}", flush=True)
    return 0


class _Positions:
    """Vehicle positions from the plants' state messages, by tick (for propagation delays)."""

    def __init__(self, bus, fleet: str, ids) -> None:
        self._by_vehicle: dict[int, dict[int, tuple]] = {vid: {} for vid in ids}
        self.rejected = 0
        self._decoders: list[SealedDecoder] = []
        for vid in ids:
            decoder = SealedDecoder("state", vid)
            self._decoders.append(decoder)

            def on_state(_key, payload, vid=vid, decoder=decoder):
                msg = decoder.decode(payload)
                if msg is None:
                    self.rejected += 1
                    return
                ticks = self._by_vehicle[vid]
                ticks[msg.k] = msg.x[:3]
                if len(ticks) > 64:
                    del ticks[min(ticks)]

            bus.subscribe(keys.state(fleet, vid), on_state)

    def expect(self, k: int) -> None:
        """Lockstep: states up to tick k + 1 (the plants run at most one tick ahead)."""
        for decoder in self._decoders:
            decoder.expect(None, k + 1)

    def expect_realtime(self, now_s: float, dt_plant_s: float) -> None:
        for decoder in self._decoders:
            decoder.expect_realtime(now_s, dt_plant_s)

    def have(self, vehicles, k: int) -> bool:
        return all(any(t >= k for t in self._by_vehicle[v]) for v in vehicles)

    def at(self, k: int) -> dict[int, tuple]:
        """Each vehicle's position at tick k (its latest before k if it has stopped)."""
        out = {}
        for vid, ticks in self._by_vehicle.items():
            known = [t for t in ticks if t <= k]
            if known:
                out[vid] = ticks[max(known)]
        return out

    def latest(self) -> dict[int, tuple]:
        return {vid: ticks[max(ticks)] for vid, ticks in self._by_vehicle.items() if ticks}
