"""What ``cpf gs status`` knows of a fleet, without any I/O: the snapshot types
(``VehicleStatus``, ``FleetStatus``) and ``FleetModel``, which takes in liveliness changes,
telemetry (one typed decode: ``cpf.wire.Telemetry``) and vehicle events and gives snapshots.
A malformed message is counted in ``FleetModel.rejected`` and dropped. With alarm rules
(``ground_station.alarms``) the same inputs go through the alarm evaluator: the snapshot has
the alarms raised now and the latest alarm events.
"""

from __future__ import annotations

from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field

from cpf import keys
from cpf.jsonmsg import JsonDecoder, to_obj
from cpf.wire import AlarmEvent, Telemetry, VehicleEvent
from ground_station import alarms as alarm_eval
from ground_station.alarms import Alarm, AlarmRules, AlarmState, Liveliness

GAMMA_HISTORY_TICKS = 256      # per vehicle, to find a tick every vehicle has reported
OUTCOMES = ("finished", "diverged", "failed")   # the events that end a vehicle's mission
ALARM_LOG = 50                 # alarm events a snapshot keeps (the latest)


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
    operator: str | None = None      # "hold" | "abort" acknowledged by the agent (None: runs)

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
                "packets_saved": self.packets_saved, "operator": self.operator}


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
    alarm_rules: str | None = None           # what is watched (None: no alarm rules)
    alarms: tuple[Alarm, ...] = ()           # raised now, oldest first
    alarm_events: tuple[AlarmEvent, ...] = ()  # the latest raised / cleared, in order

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
                "alarms": {"rules": self.alarm_rules,
                           "active": [a.to_dict() for a in self.alarms],
                           "events": [to_obj(e) for e in self.alarm_events]},
                "vehicles": {str(v.vehicle): v.to_dict() for v in self.vehicles}}

    def renderable(self):
        """A rich renderable: one header block and the vehicle table."""
        from ground_station.status.render import renderable

        return renderable(self)


@dataclass(frozen=True)
class _Seen:
    """The last telemetry of a vehicle, as the table shows it."""

    tel: Telemetry
    ages_s: dict[int, float]          # neighbour id -> age [s]
    received_at: float                # monotonic wall time of receipt [s]


def _float(value) -> float | None:
    return None if value is None else float(value)


class FleetModel:
    """The fleet as its messages show it (owner thread only; liveliness through ``on_alive``,
    which the watcher calls under its lock)."""

    def __init__(self, fleet: str, alarm_rules: AlarmRules | None = None) -> None:
        self.fleet = fleet
        self.alarm_rules = alarm_rules
        self.alarm_state = AlarmState()
        self.alarm_log: deque[AlarmEvent] = deque(maxlen=ALARM_LOG)
        self.tokens: set[str] = set()
        self.seen_agents: set[int] = set()
        self.telemetry: dict[int, _Seen] = {}
        self.gamma: dict[int, OrderedDict] = {}
        self.outcome: dict[int, str] = {}
        self.operator: dict[int, str | None] = {}   # the operator's hold / abort, acknowledged
        self.decoder = JsonDecoder(Telemetry)
        self.events = JsonDecoder(VehicleEvent)
        self.rejected: Counter = Counter()   # besides the decoders': key_mismatch, ages_key

    def on_alive(self, key: str, present: bool) -> None:
        if present:
            self.tokens.add(key)
            vid = role_id(key, self.fleet, "agent")
            if vid is not None:
                self.seen_agents.add(vid)
        else:
            self.tokens.discard(key)

    def observe(self, obs: alarm_eval.Observation) -> None:
        """One input of the alarm evaluator (owner thread; liveliness changes after the
        messages that came before them)."""
        if self.alarm_rules is not None:
            self.alarm_state, events = alarm_eval.step(self.alarm_rules, self.alarm_state, obs)
            self.alarm_log.extend(events)

    def on_liveliness(self, key: str, present: bool) -> None:
        """A liveliness change, for the alarms (``on_alive`` keeps the tokens)."""
        self.observe(Liveliness(key, present))

    def alarm_snapshot(self) -> dict:
        """The alarm fields of a FleetStatus."""
        if self.alarm_rules is None:
            return {}
        return {"alarm_rules": self.alarm_rules.describe(), "alarms": self.alarm_state.raised(),
                "alarm_events": tuple(self.alarm_log)}

    def on_telemetry(self, key: str, payload: bytes, now_s: float) -> None:
        """One telemetry payload received at monotonic time now_s [s]."""
        tel = self.decoder.decode(payload)
        if tel is None:
            return
        parsed = keys.parse(key)
        if parsed is None or parsed.kind != "telemetry" or parsed.fleet != self.fleet \
                or parsed.vehicle != tel.vehicle:
            self.rejected["key_mismatch"] += 1
            return
        try:
            ages = {int(j): float(a) for j, a in (tel.ages_s or {}).items()}
        except ValueError:
            self.rejected["ages_key"] += 1
            return
        self.telemetry[tel.vehicle] = _Seen(tel, ages, now_s)
        hist = self.gamma.setdefault(tel.vehicle, OrderedDict())
        hist[tel.k] = (float(tel.t_s), float(tel.gamma), float(tel.gamma_dot))
        while len(hist) > GAMMA_HISTORY_TICKS:
            hist.popitem(last=False)
        self.observe(tel)

    def on_event(self, key: str, payload: bytes) -> None:
        event = self.events.decode(payload)
        parsed = keys.parse(key)
        if event is None:
            return
        if parsed is None or parsed.kind != "event" or parsed.vehicle != event.vehicle:
            self.rejected["key_mismatch"] += 1
            return
        if event.event in OUTCOMES:              # not an operator's acknowledgement
            self.outcome[event.vehicle] = event.event
        elif event.event in ("abort", "hold", "resume") and self.operator.get(event.vehicle) != "abort":
            self.operator[event.vehicle] = None if event.event == "resume" else event.event
        self.observe(event)

    def vehicles(self, tokens: set[str], seen_agents: set[int], now_s: float) -> tuple[VehicleStatus, ...]:
        """Every vehicle a token, a telemetry or a neighbour's table names."""
        agents = {v for t in tokens if (v := role_id(t, self.fleet, "agent")) is not None}
        plants = {v for t in tokens if (v := role_id(t, self.fleet, "plant")) is not None}
        referenced = {j for seen in self.telemetry.values() for j in seen.ages_s}
        seen = seen_agents | set(self.telemetry) | referenced
        out = []
        for vid in sorted(agents | plants | seen):
            last = self.telemetry.get(vid)
            common = dict(vehicle=vid, alive=vid in agents, lost=vid not in agents and vid in seen,
                          plant_alive=vid in plants, outcome=self.outcome.get(vid),
                          operator=self.operator.get(vid))
            if last is None:
                out.append(VehicleStatus(**common))
                continue
            tel = last.tel
            out.append(VehicleStatus(
                **common, k=tel.k, t_s=float(tel.t_s), gamma=float(tel.gamma),
                gamma_dot=float(tel.gamma_dot), e_norm_m=float(tel.e_norm_m), heard=tuple(tel.heard),
                ages_s=dict(last.ages_s), overruns=tel.overruns, late_ms=_float(tel.late_ms),
                telemetry_age_s=now_s - last.received_at, estimator=tel.estimator,
                transmit_mode=tel.transmit_mode,
                packets_sent=tel.packets_sent if (tel.packets_sent or 0) >= 0 else None))
        return tuple(out)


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


def role_id(key: str, fleet: str, role: str) -> int | None:
    """The vehicle id of a token ``cpf/<fleet>/alive/<role>/<id>``, or None."""
    parsed = keys.parse(key)
    if parsed is None or parsed.kind != "alive" or parsed.fleet != fleet or parsed.name != role:
        return None
    return parsed.vehicle
