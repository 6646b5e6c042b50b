"""The relay's every decision stays what it was: a set of runs that exercise each link model,
per-edge overrides, delays, the physical channel, TDMA, ALOHA, cuts, a live model change and
realtime routing (fractional ticks, two packets of one sender in one call) is held to the
digests of the relay as of 18d7d7c (tests/data/relay_golden.json): every fate (src, dst,
delivered, reason, send time, delay), every delivery (tick, key, payload) in order, and the
counters. ``python -m tests.unit.test_relay_golden`` writes the file again; a change that means
to change a fate does so in the same commit and says why."""

from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.linktrace import write_trace
from cpf.scenario import parse_scenario
from cpf.wire import CoordinationPacket
from netem.plan import plan_from_scenario
from netem.control import LinkControl
from netem.relay import AcousticRelay

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "relay_golden.json"
DT = 0.1

# name: (vehicles, link block, ticks, realtime)
CASES = {
    "bernoulli_all_to_all": (6, {"model": "bernoulli", "loss_prob": 0.3}, 300, False),
    "gilbert_overrides_delays": (5, {
        "model": "gilbert_elliott", "p_good_to_bad": 0.1, "p_bad_to_good": 0.3,
        "loss_good": 0.05, "loss_bad": 0.9,
        "overrides": [{"edge": [1, 2], "model": "periodic", "period_s": 3.0, "down_fraction": 0.4},
                      {"edge": [4, 3], "model": "bernoulli", "loss_prob": 0.5},
                      {"edge": [2, 5], "model": "always"}],
        "delay": {"fixed_s": 0.05, "bit_rate_bps": 2000, "propagation": True}}, 400, False),
    "scripted_realtime": (4, {
        "model": "scripted", "windows": [{"start_s": 2.0, "end_s": 5.0, "edges": [[2, 1], [3, 4]]},
                                         {"start_s": 8.0, "end_s": 9.5}],
        "delay": {"fixed_s": 0.033, "propagation": True}}, 150, True),
    "channel_bernoulli": (5, {"model": "bernoulli", "loss_prob": 0.1,
                              "channel": {"max_range_m": 9000.0},
                              "delay": {"propagation": True}}, 300, False),
    "channel_tdma": (4, {"model": "always", "channel": {"modulation": "bpsk", "bit_rate_bps": 256},
                         "mac": {"type": "tdma", "slot_s": 2.0, "guard_s": 0.5},
                         "delay": {"propagation": True}}, 400, False),
    "aloha_capture": (4, {"model": "gilbert_elliott", "p_good_to_bad": 0.05, "p_bad_to_good": 0.5,
                          "channel": {"modulation": "bpsk", "bit_rate_bps": 512},
                          "mac": {"type": "aloha", "capture_db": 3.0},
                          "delay": {"propagation": True}}, 300, False),
    "trace_replay": (3, {"model": "trace", "file": "TRACE"}, 200, False),
}
FAR = {"channel_bernoulli", "aloha_capture"}      # kilometres apart: the PER is between 0 and 1


def _scenario(n: int, link: dict, trace: Path):
    link = json.loads(json.dumps(link).replace('"TRACE"', json.dumps(str(trace))))
    vehicles = [{"id": v, "path": {"type": "line", "start_m": [0, 10.0 * v, 0], "direction": [1, 0, 0]},
                 "initial": {"p_ned_m": [0, 10.0 * v, 0]}} for v in range(1, n + 1)]
    return parse_scenario({"name": "g", "duration_s": 100, "seed": 3,
                           "coordination": {"v_L": 0.5, "a1": 1.0, "a2": 1.6},
                           "graph": {"edges": [list(e) for e in itertools.combinations(range(1, n + 1), 2)]},
                           "link": link, "vehicles": vehicles})


def _write_trace(path: Path, n: int) -> None:
    rng = np.random.default_rng(5)
    rows = [(round(float(t), 3), s, d, bool(rng.random() < 0.7), float(rng.uniform(0.0, 0.6)))
            for t in np.sort(rng.uniform(0.0, 20.0, 300))
            for s, d in [tuple(rng.choice(np.arange(1, n + 1), 2, replace=False))]]
    write_trace(path, [(t, int(s), int(d), ok, dl) for t, s, d, ok, dl in rows])


def run_case(name: str, tmp: Path) -> dict:
    n, link, ticks, realtime = CASES[name]
    trace = tmp / "trace.csv"
    _write_trace(trace, n)
    sc = _scenario(n, link, trace)
    bus = InMemoryBus()
    deliveries = []
    bus.subscribe("cpf/g/acoustic/rx/*/*",
                  lambda key, p: deliveries.append((now[0], key, hashlib.sha256(p).hexdigest()[:12])))
    relay = AcousticRelay(bus, "g", sc.graph.edges, plan_from_scenario(sc), DT, delay=sc.link.delay,
                          quantize=not realtime)
    rng = np.random.default_rng(11)
    spread = 8000.0 if name in FAR else 300.0
    p = rng.uniform(-spread, spread, (n, 3))
    decisions = []
    now = [0.0]
    seq = dict.fromkeys(range(1, n + 1), 0)
    for step in range(ticks):
        k = step + (rng.uniform(0.0, 0.9) if realtime else 0.0)
        now[0] = k
        decisions += relay.deliver(k)
        senders = [v for v in range(1, n + 1) if rng.random() < 0.9]
        if realtime and step % 7 == 3:
            senders += senders[:2]                       # two packets of one sender in one call
        for v in senders:
            seq[v] += 1
            bus.publish(keys.acoustic_tx("g", v),
                        CoordinationPacket(v, seq[v], k * DT, 0.05 * seq[v], 0.5).encode())
        if step == 50:
            relay.cut_edge(1, 2)
        if step == 90:
            relay.restore_edge(2, 1)
        if step == 120 and name == "bernoulli_all_to_all":
            relay.set_plan(plan_from_scenario(_scenario(n, {"model": "periodic", "period_s": 4.0,
                                                            "down_fraction": 0.5}, trace)))
            reply = LinkControl(relay, 9, []).answer("", json.dumps(
                {"op": "set", "model": {"model": "bernoulli", "loss_prob": 0.6,
                                        "overrides": [{"edge": [2, 3], "model": "always"}]}}).encode())
            assert json.loads(reply)["ok"]
        p += rng.normal(0.0, 2.0, p.shape)
        positions = {v: tuple(float(c) for c in p[v - 1]) for v in range(1, n + 1)}
        decisions += relay.route(k, positions if relay.needs_positions else None)
    now[0] = ticks + 1000.0
    decisions += relay.deliver(ticks + 1000.0)
    fates = [(int(d.src), int(d.dst), bool(d.ok), str(d.reason), repr(float(d.t_s)), repr(float(d.delay_s)))
             for d in decisions]
    return {"fates": hashlib.sha256(repr(fates).encode()).hexdigest(),
            "deliveries": hashlib.sha256(repr(deliveries).encode()).hexdigest(),
            "n_fates": len(fates), "n_delivered": len(deliveries),
            "stats": dict(sorted(relay.stats.items())),
            "delivered_to": {str(v): c for v, c in sorted(relay.delivered_to.items())}}


@pytest.mark.parametrize("name", sorted(CASES))
def test_relay_decides_as_it_did(name, tmp_path):
    want = json.loads(GOLDEN.read_text())[name]
    got = run_case(name, tmp_path)
    assert got["stats"] == want["stats"] and got["delivered_to"] == want["delivered_to"]
    assert (got["n_fates"], got["n_delivered"]) == (want["n_fates"], want["n_delivered"])
    assert got["fates"] == want["fates"] and got["deliveries"] == want["deliveries"]


def test_the_cases_exercise_every_fate():
    """The golden runs between them lose packets for every reason the relay knows."""
    reasons = set()
    for case in json.loads(GOLDEN.read_text()).values():
        reasons |= {k for k, v in case["stats"].items() if v > 0}
    assert reasons >= {"delivered", "sent", "dropped_link", "dropped_cut", "dropped_range",
                       "dropped_snr", "dropped_outside_slot", "dropped_half_duplex",
                       "dropped_collision"}


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = {name: run_case(name, Path(tmp)) for name in sorted(CASES)}
    GOLDEN.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v["stats"] for k, v in out.items()}, indent=1))
