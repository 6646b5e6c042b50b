"""netem's cost per packet: the relay alone (in-memory bus), all-to-all graphs, with and
without the physical channel and TDMA. Measures; asserts nothing."""

from __future__ import annotations

import itertools
import time

import numpy as np

from cpf import keys
from cpf.acoustics import ChannelParams
from cpf.bus import InMemoryBus
from cpf.scenario import DelaySpec
from cpf.wire import CoordinationPacket
from cpf.links import Bernoulli
from netem.links import LinkPlan
from netem.mac import MacParams
from netem.relay import AcousticRelay

DT = 0.1


def _one(n: int, channel: bool, ticks: int) -> dict:
    edges = tuple(itertools.combinations(range(1, n + 1), 2))
    phys = ChannelParams(modulation="bpsk", bit_rate_bps=256.0) if channel else None
    mac = MacParams(type="tdma", slot_s=1.0) if channel else None
    bus = InMemoryBus()
    bus.subscribe("cpf/b/acoustic/rx/*/*", lambda k, p: None)
    relay = AcousticRelay(bus, "b", edges, LinkPlan(Bernoulli(loss_prob=0.1), {}, 0, physical=phys, mac=mac),
                          DT, delay=DelaySpec(propagation=True))
    rng = np.random.default_rng(0)
    positions = {v: tuple(rng.uniform(-500, 500, 3)) for v in range(1, n + 1)}
    packets = [[CoordinationPacket(v, k, k * DT, 0.05 * k, 0.5).encode() for v in range(1, n + 1)]
               for k in range(ticks)]
    t0 = time.perf_counter()
    for k in range(ticks):
        relay.deliver(k)
        for v, payload in enumerate(packets[k], start=1):
            bus.publish(keys.acoustic_tx("b", v), payload)
        relay.route(k, positions)
    relay.deliver(ticks + 1000)
    wall = time.perf_counter() - t0
    decided = relay.stats["sent"]
    on_air = decided - relay.stats["dropped_outside_slot"]
    sent_by_agents = n * ticks
    return {"n": n, "channel_tdma": channel, "ticks": ticks, "decisions": decided,
            "us_per_agent_packet": wall / sent_by_agents * 1e6,
            "us_per_edge_decision": wall / max(decided, 1) * 1e6,
            "us_per_edge_on_air": wall / max(on_air, 1) * 1e6,
            "netem_rtf": ticks * DT / wall}


def bench_relay(ns=(3, 50)) -> list[dict]:
    rows = []
    for n in ns:
        ticks = 3000 if n <= 10 else 300
        for channel in (False, True):
            _one(n, channel, 20)                                   # warm
            rows.append(_one(n, channel, ticks))
    return rows


def relay_section(rows: list[dict]) -> list[str]:
    lines = ["## netem's cost per packet (relay alone, all-to-all graph)", "",
             "Every agent sends every tick at 10 Hz; Bernoulli 10 % loss, propagation delays; with",
             "the physical channel (BPSK 256 bit/s, Micro-Modem class) and TDMA (1 s slots, half-duplex,",
             "collisions) or without. Per agent packet: the relay's wall time per packet an agent",
             "sends; per edge decision: per (packet, neighbour) fate decided; per edge on air: per",
             "(packet, neighbour) the modems actually transmitted (TDMA holds the rest).", "",
             "| vehicles | channel + TDMA | µs per agent packet | µs per edge decision | µs per edge on air | netem alone, × real time |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['n']} | {'on' if r['channel_tdma'] else 'off'} | "
                     f"{r['us_per_agent_packet']:.1f} | {r['us_per_edge_decision']:.2f} | "
                     f"{r['us_per_edge_on_air']:.1f} | "
                     f"{r['netem_rtf']:.0f}× |")
    return lines + [""]


if __name__ == "__main__":
    print("\n".join(relay_section(bench_relay())))
