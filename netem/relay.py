"""The acoustic relay: takes every coordination packet a vehicle sends and, per directed edge
of the communication graph, decides with the link model whether and when it arrives.

Pure logic on a bus and an injected tick count (the same class runs in-process and inside the
netem process). Tick semantics: at the end of tick k-1 every agent broadcasts gamma(t_k), the
state it has just integrated to; ``route(k)`` decides each packet's fate with the link model at
t_k and schedules it for the start of tick ``k + delay_ticks``; ``deliver(k)`` publishes what is
due into the receivers' inboxes before they compute tick k.

A packet must survive the link model (per edge, ``netem.links``), the physical channel if the
plan has one (``netem.channel``: range and SNR from the distance at send time) and the medium
(``netem.mac``). With a medium model (aloha, tdma) each modem holds the newest packet its agent
gave it and transmits it when the medium lets it (a superseded one is an ``outside_slot`` loss);
an arrival's half-duplex and collision fate is decided in ``deliver``, when it is due and every
transmission that could overlap it has been made. Every decision is a ``Decision`` with the
reason of a loss, and ``stats`` counts them (``dropped_link`` is the link model's).
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

from cpf import keys

from cpf.bus import Bus
from cpf.scenario import DelaySpec
from cpf.wire import PacketDecoder
from netem.channel import make_physical_channel
from netem.links import LinkPlan
from netem.mac import MAC_EPS_S, MacParams, latest_slot_start_s, overlaps


class Decision(NamedTuple):
    """The fate of one packet on directed edge src -> dst: ``reason`` of a loss is one of
    cut, model (the link model), range, snr (the physical channel), outside_slot (the modem
    never sent it: superseded by a newer packet before its turn), half_duplex, collision."""

    src: int
    dst: int
    ok: bool
    reason: str = ""
    t_s: float = 0.0          # when it was sent [s]
    delay_s: float = 0.0      # delay it had or would have had [s]


@dataclass
class _Arrival:
    """A packet on the medium at receiver dst during [start_s, end_s)."""

    src: int
    dst: int
    t_tx_s: float
    start_s: float
    end_s: float
    snr_db: float | None
    delay_s: float


@dataclass
class AcousticRelay:
    bus: Bus
    fleet: str
    edges: tuple[tuple[int, int], ...]
    plan: LinkPlan
    dt_s: float
    delay: DelaySpec = field(default_factory=DelaySpec)
    quantize: bool = True
    stats: Counter = field(default_factory=Counter)
    _outbox: list = field(default_factory=list)       # heap of (tick, order, dst, src, payload, arrival)
    _sent: list = field(default_factory=list)         # (src, payload) of the current tick
    _order: int = 0
    cut: set = field(default_factory=set)             # directed edges cut by link control
    delivered_to: Counter = field(default_factory=Counter)   # packets delivered, per receiver

    def __post_init__(self) -> None:
        self._neighbours: dict[int, list[int]] = {}
        for i, j in self.edges:
            self._neighbours.setdefault(i, []).append(j)
            self._neighbours.setdefault(j, []).append(i)
        self._channels = {(s, d): self.plan.channel(s, d)
                          for s, ds in self._neighbours.items() for d in ds}
        # The physical channel and the medium stay what the scenario says when the link model
        # is changed live; the channel's generators are independent of the model's.
        self.physical = self.plan.physical
        self.mac = self.plan.mac or MacParams()
        self._physical = ({(s, d): make_physical_channel(self.physical, self.plan.seed, s, d)
                           for s, d in self._channels} if self.physical is not None else {})
        self._slot_index = {vid: i for i, vid in enumerate(self.mac.slot_order(list(self._neighbours)))}
        self._held: dict[int, tuple] = {}               # newest (packet, t_s given) each modem holds
        self._busy_until: dict[int, float] = {}         # aloha: end of the current transmission
        self._last_slot: dict[int, float] = {}          # tdma: start of the last slot used
        self._transmissions: dict[int, list] = {}       # src -> [(start, end)] it transmitted
        self._arrivals: dict[int, list] = {}            # dst -> [_Arrival] on its medium
        self._max_delay_s = 0.0                         # longest delay routed so far [s]
        # Only valid packets reach the link model: garbage must not consume its random draws.
        self.decoder = PacketDecoder.for_senders(self._neighbours)
        self.last_seq: dict[int, int] = {}
        self.bus.subscribe(keys.acoustic_tx(self.fleet, "*"), self._on_tx)

    def _on_tx(self, key: str, payload: bytes) -> None:
        src = keys.sender_id(key)
        if src is None:
            self.stats["dropped_bad_key"] += 1
            return
        before = self.decoder.rejected["sender_mismatch"]
        packet = self.decoder.decode(payload, expected_sender=src)
        if packet is None:
            mismatch = self.decoder.rejected["sender_mismatch"] > before
            self.stats["dropped_sender_mismatch" if mismatch else "dropped_malformed"] += 1
            return
        self.last_seq[src] = packet.seq
        self._sent.append((src, payload))

    def deliver(self, k: float) -> list[Decision]:
        """Start of tick k (a float in realtime): publish every packet due by then. With a
        medium model (mac aloha/tdma) an arrival's fate is decided here, when every
        transmission that could overlap it is known; returns those decisions."""
        decisions = []
        while self._outbox and self._outbox[0][0] <= k:
            _, _, dst, src, payload, rx = heapq.heappop(self._outbox)
            if rx is not None:
                reason = self._medium_loss(rx)
                decisions.append(Decision(src, dst, not reason, reason, rx.t_tx_s, rx.delay_s))
                if reason:
                    self.stats["dropped_" + reason] += 1
                    continue
            self.stats["delivered"] += 1
            self.delivered_to[dst] += 1
            self.bus.publish(keys.acoustic_rx(self.fleet, dst, src), payload)
        if self._arrivals:
            self._prune(k * self.dt_s)
        return decisions

    def air_time_s(self, size: int) -> float:
        """Air time [s] of a ``size``-byte packet: the delay's bit rate, else the channel's."""
        if self.delay.bit_rate_bps or self.physical is None:
            return self.delay.air_time_s(size)
        return 8.0 * size / self.physical.bit_rate_bps

    def distance_m(self, src: int, dst: int, positions) -> float:
        if positions is None or src not in positions or dst not in positions:
            raise ValueError("propagation delay and the physical channel need both vehicles' positions")
        return math.dist(positions[src], positions[dst])

    def delay_s(self, src: int, dst: int, size: int, positions, distance_m: float | None = None) -> float:
        """Delay of one packet [s]; positions: vehicle id -> NED position [m] (propagation)."""
        d = self.delay.fixed_s + self.air_time_s(size)
        if self.delay.propagation:
            if distance_m is None:
                distance_m = self.distance_m(src, dst, positions)
            d += distance_m / self.delay.sound_speed_m_s
        return d

    @property
    def needs_positions(self) -> bool:
        return self.delay.propagation or self.physical is not None

    def route(self, k: float, positions=None) -> list[Decision]:
        """Decide, with the links at t_k, the fate of each packet sent since the last call;
        returns the decisions made now, in order (with a medium model, the fate of packets
        that passed the link model and the channel is decided by ``deliver``)."""
        t_s = k * self.dt_s
        if not self.mac.active:
            out = []
            for src, payload in self._sent:
                out += self._transmit(k, t_s, src, payload, positions)
            self._sent.clear()
            return out
        out = []
        for src, payload in self._sent:          # the modem holds the newest packet
            if src in self._held:
                out += self._lose_all(src, "outside_slot", self._held[src][1])
            self._held[src] = (payload, t_s)
        self._sent.clear()
        for src in sorted(self._held):
            if self._may_transmit(src, t_s, len(self._held[src][0])):
                out += self._transmit(k, t_s, src, self._held.pop(src)[0], positions)
        return out

    def _lose_all(self, src: int, reason: str, t_s: float) -> list[Decision]:
        """Every neighbour loses the packet ``src`` was given at t_s."""
        out = []
        for dst in self._neighbours[src]:
            self.stats["sent"] += 1
            self.stats["dropped_" + reason] += 1
            out.append(Decision(src, dst, False, reason, t_s, 0.0))
        return out

    def _may_transmit(self, src: int, t_s: float, size: int) -> bool:
        mac = self.mac
        if mac.type == "aloha":
            return t_s + MAC_EPS_S >= self._busy_until.get(src, -math.inf)
        start = latest_slot_start_s(t_s, self._slot_index[src], len(self._slot_index), mac.slot_s)
        if start is None or start <= self._last_slot.get(src, -math.inf) + MAC_EPS_S:
            return False
        self._last_slot[src] = start
        return t_s - start < self.dt_s - MAC_EPS_S or t_s - start < MAC_EPS_S

    def _transmit(self, k: float, t_s: float, src: int, payload: bytes, positions) -> list[Decision]:
        """The modem of ``src`` sends ``payload`` at t_s to every neighbour."""
        size = len(payload)
        air_s = self.air_time_s(size)
        medium = self.mac.active
        needs_distance = self.needs_positions
        if medium:
            self._busy_until[src] = t_s + air_s
            self._transmissions.setdefault(src, []).append((t_s, t_s + air_s))
        out = []
        for dst in self._neighbours[src]:
            self.stats["sent"] += 1
            reason, snr = "", None
            dist = self.distance_m(src, dst, positions) if needs_distance else None
            if (src, dst) in self.cut:
                reason = "cut"
            else:
                if not self._channels[(src, dst)].transmit(t_s):
                    reason = "model"
                if self.physical is not None:
                    _, why, snr = self._physical[(src, dst)].transmit(dist, 8 * size)
                    reason = reason or why
            delay = self._channels[(src, dst)].trace_delay_s(t_s)      # a trace: its delay
            if delay is None:
                delay = self.delay_s(src, dst, size, positions, dist)
            self._max_delay_s = max(self._max_delay_s, delay)
            ticks = delay / self.dt_s
            due = k + (math.ceil(ticks - 1e-9) if self.quantize else ticks)
            if medium and reason not in ("cut", "range"):
                prop = max(delay - self.delay.fixed_s - air_s, 0.0)
                rx = _Arrival(src, dst, t_s, t_s + prop, t_s + prop + air_s, snr, delay)
                self._arrivals.setdefault(dst, []).append(rx)     # it occupies the medium
                if not reason:
                    self._order += 1
                    heapq.heappush(self._outbox, (due, self._order, dst, src, payload, rx))
                    continue
            if reason:
                self.stats["dropped_link" if reason == "model" else "dropped_" + reason] += 1
                out.append(Decision(src, dst, False, reason, t_s, delay))
                continue
            self._order += 1
            heapq.heappush(self._outbox, (due, self._order, dst, src, payload, None))
            out.append(Decision(src, dst, True, "", t_s, delay))
        return out

    def _medium_loss(self, rx: "_Arrival") -> str:
        """'half_duplex', 'collision' or '' for an arrival whose overlapping transmissions
        have all been made."""
        if self.mac.half_duplex and any(overlaps(rx.start_s, rx.end_s, a, b)
                                        for a, b in self._transmissions.get(rx.dst, ())):
            return "half_duplex"
        for other in self._arrivals.get(rx.dst, ()):
            if other is rx or not overlaps(rx.start_s, rx.end_s, other.start_s, other.end_s):
                continue
            if rx.snr_db is None or other.snr_db is None or rx.snr_db < other.snr_db + self.mac.capture_db:
                return "collision"
        return ""

    def _prune(self, t_s: float) -> None:
        """Forget arrivals and transmissions that can no longer overlap anything undecided."""
        horizon = t_s - self._max_delay_s - 2.0 * self.dt_s - 1.0   # undecided ones were sent after it
        for dst, rxs in self._arrivals.items():
            if rxs and rxs[0].end_s < horizon:
                self._arrivals[dst] = [r for r in rxs if r.end_s >= horizon]
        for src, txs in self._transmissions.items():
            if txs and txs[0][1] < horizon:
                self._transmissions[src] = [x for x in txs if x[1] >= horizon]

    # -- live link control (netem's query interface) ----------------------------------------
    def cut_edge(self, i: int, j: int) -> None:
        """Cut edge i-j both ways until restored (packets dropped, reason 'cut')."""
        self.cut |= {(i, j), (j, i)}

    def restore_edge(self, i: int, j: int) -> None:
        self.cut -= {(i, j), (j, i)}

    def set_plan(self, plan: LinkPlan) -> None:
        """Replace the link model (new channels, seeded as the plan says); the physical channel
        and the medium access stay the scenario's."""
        if plan.physical is None and plan.mac is None:
            plan = dataclasses.replace(plan, physical=self.physical, mac=self.mac)
        channels = {(s, d): plan.channel(s, d) for s, ds in self._neighbours.items() for d in ds}
        self.plan, self._channels = plan, channels

    @property
    def neighbours(self) -> dict[int, list[int]]:
        return self._neighbours
