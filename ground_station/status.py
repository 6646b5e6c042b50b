"""``cpf gs status``: what a running fleet is doing, read off the bus by a client session.

A snapshot listens for ``listen_s`` wall seconds to the fleet's liveliness tokens
(``cpf/<fleet>/alive/**``, history included) and telemetry (``cpf/<fleet>/v/*/telemetry``), then
asks netem (``cpf/<fleet>/ctl/links``, ``{"op": "show"}``) for the link model and cut edges.

Per vehicle: the last telemetry (tick k, mission time t_s [s], gamma [-], gamma_dot [1/s],
|e| [m], neighbours heard N_i,p and the age [s, mission time] of each neighbour's last packet,
realtime loop overruns), whether its agent and plant tokens are present, and ``lost``: the agent
token is gone although the agent was seen (its token or its telemetry during the watch, or its
packets in a neighbour's table). Fleet: netem and recorder alive, link model, cut edges and the
coordination error max_ij |gamma_i - gamma_j| of the running vehicles, taken at the latest tick
k all of them have reported (extrapolated with gamma_dot to a common time if there is none).

No fleet (no token within ``listen_s``) or no router at the endpoint: ``FleetNotRunning``;
``status`` prints it as one line on stderr and returns 2.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field

import zenoh

from cpf import keys
from cpf.errors import CpfError
from cpf.wire import decode_json
from cpf.zbus import ZenohBus, client_config, default_endpoints, file_endpoints, query

OPEN_TIMEOUT_MS = 1000         # a half-open endpoint (no Zenoh answering) fails after this long
LINKS_QUERY_TIMEOUT_S = 2.0
GAMMA_HISTORY_TICKS = 256      # per vehicle, to find a tick every vehicle has reported


class FleetNotRunning(CpfError):
    """No fleet answers at the endpoint; the message is the reason (no router there, or no
    liveliness token of the fleet)."""


# ---- sessions and discovery -------------------------------------------------------------

def endpoints(connect: Iterable[str] | None) -> list[str]:
    return list(connect) if connect else default_endpoints()


def open_session(connect: Iterable[str] | None, zenoh_config: str | None = None) -> zenoh.Session:
    """A client session to the router, one connection attempt (as every cpf process):
    FleetNotRunning at once if nothing listens there, after ~1 s if something that is not a
    Zenoh router does."""
    eps = endpoints(connect or file_endpoints(zenoh_config) or None)
    cfg = client_config(eps, zenoh_config)
    cfg.insert_json5("transport/unicast/open_timeout", str(OPEN_TIMEOUT_MS))
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise FleetNotRunning("no router there") from exc


def alive_tokens(session: zenoh.Session, pattern: str, timeout_s: float) -> set[str]:
    """The liveliness tokens present under pattern (a liveliness query)."""
    found = set()
    for reply in session.liveliness().get(pattern, timeout=timeout_s):
        if reply.ok is not None:
            found.add(str(reply.ok.key_expr))
    return found


def discover_fleet(session: zenoh.Session, connect: Iterable[str] | None, timeout_s: float) -> str:
    """The one fleet with liveliness tokens ``cpf/<fleet>/alive/**``; FleetNotRunning if none,
    ValueError listing them if several."""
    fleets = sorted({key.split("/")[1] for key in alive_tokens(session, "cpf/*/alive/**", timeout_s)})
    if not fleets:
        raise FleetNotRunning("no liveliness token under cpf/*/alive/**")
    if len(fleets) > 1:
        raise ValueError(f"several fleets are running at {', '.join(endpoints(connect))}: "
                         f"{', '.join(fleets)}; pick one with --fleet")
    return fleets[0]


def no_fleet_message(fleet: str | None, connect: Iterable[str] | None, reason: object) -> str:
    """The one line: ``no fleet 'paper' is running at tcp/127.0.0.1:7447 (no router there)``."""
    which = "no fleet" if fleet is None else f"no fleet {fleet!r}"
    return f"{which} is running at {', '.join(endpoints(connect))} ({reason})"


def _no_tokens(fleet: str) -> FleetNotRunning:
    return FleetNotRunning(f"no liveliness token under {keys.alive(fleet, '**')}")


# ---- the snapshot -----------------------------------------------------------------------

@dataclass(frozen=True)
class VehicleStatus:
    """One vehicle as its last telemetry and the liveliness tokens show it."""

    vehicle: int
    alive: bool                      # agent token present
    lost: bool                       # agent token gone after the agent was seen
    plant_alive: bool                # plant token present
    k: int | None = None             # last control tick reported
    t_s: float | None = None         # its mission time [s]
    gamma: float | None = None       # coordination state [-]
    gamma_dot: float | None = None   # [1/s]
    e_norm_m: float | None = None    # |e| path-following error [m]
    heard: tuple[int, ...] = ()      # N_i,p at tick k
    ages_s: dict[int, float] = field(default_factory=dict)  # age of each neighbour's last packet [s]
    overruns: int | None = None      # realtime deadlines missed so far
    late_ms: float | None = None     # realtime: wall-clock lateness of tick k's start [ms]
    telemetry_age_s: float | None = None  # wall seconds since the last telemetry arrived
    outcome: str | None = None       # "finished" | "diverged" once the agent said so
    estimator: str | None = None     # coordination.estimator the agent runs
    transmit_mode: str | None = None # periodic | event
    packets_sent: int | None = None  # coordination packets sent up to tick k

    @property
    def packets_saved(self) -> float | None:
        """Fraction of packets not sent against one per control period (ticks 0..k)."""
        if self.packets_sent is None or self.k is None:
            return None
        return max(0.0, 1.0 - self.packets_sent / (self.k + 1))

    def to_dict(self) -> dict:
        return {"vehicle": self.vehicle, "alive": self.alive, "lost": self.lost,
                "plant_alive": self.plant_alive, "k": self.k, "t_s": self.t_s, "gamma": self.gamma,
                "gamma_dot": self.gamma_dot, "e_norm_m": self.e_norm_m, "heard": list(self.heard),
                "ages_s": {str(j): a for j, a in sorted(self.ages_s.items())},
                "overruns": self.overruns, "late_ms": self.late_ms,
                "telemetry_age_s": self.telemetry_age_s, "outcome": self.outcome,
                "estimator": self.estimator,
                "transmit_mode": self.transmit_mode, "packets_sent": self.packets_sent,
                "packets_saved": self.packets_saved}


@dataclass(frozen=True)
class FleetStatus:
    fleet: str
    endpoints: tuple[str, ...]
    vehicles: tuple[VehicleStatus, ...]
    netem_alive: bool
    recorder_alive: bool
    link_model: str | None = None          # netem's description of the link model
    cut: tuple[tuple[int, int], ...] = ()  # edges cut by link control
    link_stats: dict = field(default_factory=dict)
    links_error: str | None = None         # why netem's answer is missing
    coordination_k: int | None = None      # tick the coordination error is taken at
    coordination_t_s: float | None = None  # its mission time [s]
    coordination_gamma: dict[int, float] = field(default_factory=dict)  # gamma_i at that time
    coordination_error: float | None = None  # max_ij |gamma_i - gamma_j| [-]

    def vehicle(self, vid: int) -> VehicleStatus:
        return next(v for v in self.vehicles if v.vehicle == vid)

    @property
    def mission_over(self) -> bool:
        """Every vehicle's agent has ended the mission (finished or diverged) and left."""
        return bool(self.vehicles) and all(v.outcome and not v.alive for v in self.vehicles)

    def to_dict(self) -> dict:
        return {"fleet": self.fleet, "endpoints": list(self.endpoints),
                "netem_alive": self.netem_alive, "recorder_alive": self.recorder_alive,
                "link_model": self.link_model, "cut": [list(e) for e in self.cut],
                "link_stats": dict(self.link_stats), "links_error": self.links_error,
                "coordination": {"k": self.coordination_k, "t_s": self.coordination_t_s,
                                 "gamma": {str(v): g for v, g in sorted(self.coordination_gamma.items())},
                                 "max_abs_gamma_diff": self.coordination_error},
                "mission_over": self.mission_over,
                "vehicles": {str(v.vehicle): v.to_dict() for v in self.vehicles}}

    def renderable(self):
        """A rich renderable: one header block and the vehicle table."""
        from rich.console import Group
        from rich.markup import escape
        from rich.table import Table
        from rich.text import Text

        def yes(flag: bool) -> str:
            return "[green]up[/]" if flag else "[red]down[/]"

        cut = ", ".join(f"{i}-{j}" for i, j in self.cut) or "none"
        model = escape(self.link_model or self.links_error or "link model unknown")
        head = Text.from_markup(
            f"fleet [bold]{escape(self.fleet)}[/] at {escape(', '.join(self.endpoints))}"
            f"   netem {yes(self.netem_alive)}   recorder {yes(self.recorder_alive)}   cut edges: {cut}\n"
            f"{model}\n"
            f"max |gamma_i - gamma_j| = {_fmt(self.coordination_error, '.3g')}"
            + (f" at t = {self.coordination_t_s:.1f} s" if self.coordination_t_s is not None else ""))
        table = Table(show_lines=False)
        for col in ("id", "agent", "plant", "k", "t s", "gamma", "rate 1/s", "|e| m", "heard (age s)",
                    "silent (age s)", "tx (saved)", "overruns"):
            table.add_column(col, no_wrap=True, justify="left" if col in (
                "agent", "plant", "heard (age s)", "silent (age s)") else "right")
        for v in self.vehicles:
            if v.alive:
                agent = "[green]alive[/]"
            elif v.outcome == "finished":
                agent = "[blue]finished[/]"
            elif v.outcome == "diverged":
                agent = "[red]DIVERGED[/]"
            else:
                agent = "[red]LOST[/]" if v.lost else "[yellow]absent[/]"

            def ages(ids) -> str:
                return " ".join(f"{j} ({v.ages_s[j]:.2f})" if j in v.ages_s else str(j) for j in ids) or "-"

            silent = [j for j in sorted(v.ages_s) if j not in v.heard]
            tx = "-" if v.packets_sent is None else (
                f"{v.transmit_mode or '?'} {v.packets_sent} ({_fmt(v.packets_saved, '.0%')})")
            table.add_row(str(v.vehicle), agent, yes(v.plant_alive), _fmt(v.k, "d"), _fmt(v.t_s, ".1f"),
                          _fmt(v.gamma, ".4f"), _fmt(v.gamma_dot, ".4f"), _fmt(v.e_norm_m, ".3f"),
                          ages(v.heard), ages(silent), tx, _fmt(v.overruns, "d"))
        estimators = sorted({v.estimator for v in self.vehicles if v.estimator})
        if estimators:
            head.append(f"\nneighbour estimator: {', '.join(estimators)}")
        return Group(head, table)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


class FleetWatch:
    """Listens to one fleet on an open session and gives snapshots (``snapshot``)."""

    def __init__(self, session: zenoh.Session, fleet: str, connect: Iterable[str] | None = None) -> None:
        self.session, self.fleet = session, fleet
        self.endpoints = tuple(endpoints(connect))
        self.bus = ZenohBus(session)
        self._lock = threading.Lock()
        self._tokens: set[str] = set()
        self._seen_agents: set[int] = set()
        self._telemetry: dict[int, dict] = {}
        self._received_at: dict[int, float] = {}
        self._gamma: dict[int, OrderedDict] = {}
        self._liveliness = session.liveliness().declare_subscriber(
            keys.alive(fleet, "**"), self._on_alive, history=True)
        self._outcome: dict[int, str] = {}
        self.bus.subscribe(keys.telemetry(fleet, "*"), self._on_telemetry)
        self.bus.subscribe(keys.events(fleet, "*"), self._on_event)

    # zenoh thread: record and return
    def _on_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._tokens.add(key)
                vid = _role_id(key, self.fleet, "agent")
                if vid is not None:
                    self._seen_agents.add(vid)
            else:
                self._tokens.discard(key)

    # owner thread (drained by the bus)
    def _on_telemetry(self, key: str, payload: bytes) -> None:
        msg = decode_json(payload)
        if not msg or not isinstance(msg.get("vehicle"), int) or not isinstance(msg.get("k"), int):
            return
        vid = msg["vehicle"]
        if key != keys.telemetry(self.fleet, vid):
            return
        try:                      # what the table shows, read defensively (junk is ignored)
            msg = {"k": msg["k"], "t_s": _num(msg.get("t_s")), "gamma": _num(msg.get("gamma")),
                   "gamma_dot": _num(msg.get("gamma_dot")), "e_norm_m": _num(msg.get("e_norm_m")),
                   "heard": tuple(int(j) for j in msg.get("heard") or ()),
                   "ages_s": {int(j): float(a) for j, a in (msg.get("ages_s") or {}).items()},
                   "overruns": msg.get("overruns") if isinstance(msg.get("overruns"), int) else None,
                   "late_ms": _num(msg.get("late_ms")),
                   "estimator": _str(msg.get("estimator")), "transmit_mode": _str(msg.get("transmit_mode")),
                   "packets_sent": _int(msg.get("packets_sent"))}
        except (TypeError, ValueError, AttributeError):
            return
        self._telemetry[vid] = msg
        self._received_at[vid] = time.monotonic()
        hist = self._gamma.setdefault(vid, OrderedDict())
        if msg["gamma"] is not None and msg["t_s"] is not None:
            hist[msg["k"]] = (msg["t_s"], msg["gamma"], msg["gamma_dot"] or 0.0)
            while len(hist) > GAMMA_HISTORY_TICKS:
                hist.popitem(last=False)

    # owner thread (drained by the bus)
    def _on_event(self, key: str, payload: bytes) -> None:
        msg = decode_json(payload)
        vid = keys.trailing_id(key.rsplit("/", 1)[0])
        if msg and vid is not None and msg.get("event") in ("finished", "diverged"):
            self._outcome[vid] = msg["event"]

    def listen(self, duration_s: float) -> None:
        """Take in what arrives for duration_s wall seconds."""
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            self.bus.drain(min(left, 0.05))

    def tokens(self) -> set[str]:
        with self._lock:
            return set(self._tokens)

    def snapshot(self, query_links: bool = True) -> FleetStatus:
        self.bus.drain()
        tokens = self.tokens()
        with self._lock:
            seen_agents = set(self._seen_agents)
        agents = {v for t in tokens if (v := _role_id(t, self.fleet, "agent")) is not None}
        plants = {v for t in tokens if (v := _role_id(t, self.fleet, "plant")) is not None}
        referenced = {j for msg in self._telemetry.values() for j in msg["ages_s"]}
        seen = seen_agents | set(self._telemetry) | referenced
        now = time.monotonic()
        vehicles = []
        for vid in sorted(agents | plants | seen):
            msg = self._telemetry.get(vid, {})
            vehicles.append(VehicleStatus(
                vehicle=vid, alive=vid in agents, lost=vid not in agents and vid in seen,
                plant_alive=vid in plants, k=msg.get("k"), t_s=msg.get("t_s"), gamma=msg.get("gamma"),
                gamma_dot=msg.get("gamma_dot"), e_norm_m=msg.get("e_norm_m"), heard=msg.get("heard", ()),
                ages_s=dict(msg.get("ages_s", {})), overruns=msg.get("overruns"), late_ms=msg.get("late_ms"),
                telemetry_age_s=(now - self._received_at[vid]) if vid in self._received_at else None,
                outcome=self._outcome.get(vid),
                estimator=msg.get("estimator"), transmit_mode=msg.get("transmit_mode"),
                packets_sent=msg.get("packets_sent")))
        netem = keys.alive(self.fleet, "netem") in tokens
        links: dict = {}
        links_error = None if netem else "netem is not running"
        if netem and query_links:
            links, links_error = ask_links(self.session, self.fleet, {"op": "show"}, LINKS_QUERY_TIMEOUT_S)
        running = [v.vehicle for v in vehicles if v.vehicle in self._gamma and not v.lost]
        k_c, t_c, gammas = coordination_point({v: self._gamma[v] for v in running})
        return FleetStatus(
            fleet=self.fleet, endpoints=self.endpoints, vehicles=tuple(vehicles), netem_alive=netem,
            recorder_alive=keys.alive(self.fleet, "recorder") in tokens,
            link_model=links.get("model"), cut=tuple(tuple(int(x) for x in e) for e in links.get("cut", ())),
            link_stats=dict(links.get("stats", {})), links_error=links_error,
            coordination_k=k_c, coordination_t_s=t_c, coordination_gamma=gammas,
            coordination_error=(max(gammas.values()) - min(gammas.values())) if len(gammas) >= 2 else None)

    def close(self) -> None:
        try:
            self._liveliness.undeclare()
        except Exception:  # noqa: BLE001 - closing anyway
            pass
        self.bus.close()


def coordination_point(history: dict[int, OrderedDict]) -> tuple[int | None, float | None, dict[int, float]]:
    """(k, t_s, {vehicle: gamma}) at the latest tick k every vehicle has reported; without a
    common tick, each vehicle's last gamma extrapolated with its gamma_dot to the latest t_s
    (k is then None)."""
    if not history:
        return None, None, {}
    common = set.intersection(*(set(h) for h in history.values()))
    if common:
        k = max(common)
        t_s = next(iter(history.values()))[k][0]
        return k, t_s, {v: h[k][1] for v, h in history.items()}
    last = {v: h[next(reversed(h))] for v, h in history.items()}
    t_s = max(t for t, _, _ in last.values())
    return None, t_s, {v: g + gd * (t_s - t) for v, (t, g, gd) in last.items()}


def ask_links(session: zenoh.Session, fleet: str, request: dict, timeout_s: float) -> tuple[dict, str | None]:
    """netem's JSON reply to a ctl/links request, or ({}, why there is none)."""
    try:
        replies = query(session, keys.ctl(fleet, "links"), json.dumps(request).encode(), timeout_s)
    except zenoh.ZError as exc:
        return {}, f"query failed: {exc}"
    for payload in replies:
        try:
            reply = json.loads(payload)
        except ValueError:
            continue
        if isinstance(reply, dict):
            return reply, None
    return {}, f"netem did not answer on {keys.ctl(fleet, 'links')} within {timeout_s:g} s"


def _role_id(key: str, fleet: str, role: str) -> int | None:
    """The vehicle id of a token ``cpf/<fleet>/alive/<role>/<id>``, or None."""
    prefix = keys.alive(fleet, role) + "/"
    if key.startswith(prefix) and key[len(prefix):].isdigit():
        return int(key[len(prefix):])
    return None


def _str(value) -> str | None:
    return value if isinstance(value, str) and len(value) <= 32 else None


def _int(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def _num(value) -> float | None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else None


def fleet_status(fleet: str | None, *, connect: Iterable[str] | None, listen_s: float = 1.0,
                 zenoh_config: str | None = None) -> FleetStatus:
    """A snapshot of a running fleet (None: the only one running). FleetNotRunning if there is
    no router at the endpoint or no liveliness token of the fleet within listen_s."""
    with open_session(connect, zenoh_config) as session:
        name = fleet or discover_fleet(session, connect, listen_s)
        watch = FleetWatch(session, name, connect)
        try:
            watch.listen(listen_s)
            if not watch.tokens():
                raise _no_tokens(name)
            return watch.snapshot()
        finally:
            watch.close()


# ---- the command ------------------------------------------------------------------------

def status(fleet: str | None, *, connect: Iterable[str] | None, once: bool, as_json: bool,
           refresh_s: float = 0.5, stop: threading.Event | None = None, console=None,
           listen_s: float = 1.0, zenoh_config: str | None = None) -> int:
    """``cpf gs status``: one snapshot (``once``: a table, or JSON with ``as_json``), or a live
    table refreshed every refresh_s until ``stop`` is set. 0, or 2 with one line on stderr when
    no fleet is running (or, fleet None, when several are)."""
    from rich.console import Console

    console = console or Console()
    stop = stop or threading.Event()
    connect = list(connect or file_endpoints(zenoh_config)) or None
    try:
        if once:
            snap = fleet_status(fleet, connect=connect, listen_s=listen_s, zenoh_config=zenoh_config)
            if as_json:
                console.out(json.dumps(snap.to_dict(), indent=2), highlight=False)
            else:
                console.print(snap.renderable())
            return 0
        return _live(fleet, connect, as_json, refresh_s, stop, console, listen_s, zenoh_config)
    except FleetNotRunning as exc:
        message = no_fleet_message(fleet, connect, exc)
        if as_json:          # a JSON consumer gets JSON, whatever happened
            console.out(json.dumps({"fleet": fleet, "running": False, "error": message}), highlight=False)
        print(f"cpf: {message}", file=sys.stderr, flush=True)
        return 2
    except ValueError as exc:
        print(f"cpf: error: {exc}", file=sys.stderr, flush=True)
        return 2


def _live(fleet, connect, as_json, refresh_s, stop, console, listen_s, zenoh_config=None) -> int:
    from rich.live import Live

    with open_session(connect, zenoh_config) as session:
        name = fleet or discover_fleet(session, connect, listen_s)
        watch = FleetWatch(session, name, connect)
        try:
            watch.listen(min(listen_s, max(refresh_s, 0.1)))
            if not watch.tokens():
                watch.listen(max(0.0, listen_s - refresh_s))
                if not watch.tokens():
                    raise _no_tokens(name)
            if as_json:          # a JSON line per refresh (for piping)
                while not stop.is_set():
                    snap = watch.snapshot()
                    console.out(json.dumps(snap.to_dict()), highlight=False)
                    if snap.mission_over:
                        return 0
                    watch.listen(refresh_s)
                return 0
            with Live(watch.snapshot().renderable(), console=console, auto_refresh=False) as live:
                while not stop.is_set():
                    watch.listen(refresh_s)
                    snap = watch.snapshot()
                    live.update(snap.renderable(), refresh=True)
                    if snap.mission_over:
                        break
            if not stop.is_set():
                console.print("mission over: every agent has ended the mission", highlight=False)
            return 0
        finally:
            watch.close()
