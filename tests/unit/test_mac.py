"""Medium access in netem's relay: TDMA slots, ALOHA collisions, half-duplex modems, capture."""

import pytest

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.errors import ConfigError
from cpf.scenario import DelaySpec
from cpf.wire import PACKET_SIZE, CoordinationPacket
from cpf.acoustics import ChannelParams
from cpf.links import AlwaysUp
from netem.links import LinkPlan
from netem.mac import MacParams, latest_slot_start_s, overlaps
from netem.relay import AcousticRelay

DT = 0.1
ALL = ((1, 2), (1, 3), (2, 3))


def _relay(mac, edges=ALL, bit_rate_bps=248.0, physical=None):
    """Air time 1 s (31 bytes at 248 bit/s) unless a physical channel sets it."""
    bus = InMemoryBus()
    got = []
    bus.subscribe("cpf/f/acoustic/rx/*/*",
                  lambda k, p: got.append((keys.parse(k).src, keys.parse(k).dst, p)))
    delay = DelaySpec(bit_rate_bps=bit_rate_bps) if physical is None else DelaySpec()
    relay = AcousticRelay(bus, "f", edges, LinkPlan(AlwaysUp(), {}, 0, physical=physical, mac=mac),
                          DT, delay=delay)
    return bus, relay, got


def _send(bus, src, k):
    bus.publish(keys.acoustic_tx("f", src), CoordinationPacket(src, k, k * DT, 0.1 * k, 0.5).encode())


def _decode_t(payload):
    import struct
    return struct.unpack_from("<d", payload, 7)[0]


def _run(relay, bus, senders, K, positions=None):
    decisions = []
    for k in range(K):
        decisions += relay.deliver(k)
        for src in senders(k):
            _send(bus, src, k)
        decisions += relay.route(k, positions)
    decisions += relay.deliver(K + 100)
    return decisions


def test_slot_starts():
    assert latest_slot_start_s(0.0, 0, 3, 2.0) == 0.0
    assert latest_slot_start_s(1.9, 1, 3, 2.0) is None
    assert latest_slot_start_s(2.0 - 1e-12, 1, 3, 2.0) == 2.0
    assert latest_slot_start_s(13.9, 2, 3, 2.0) == 10.0
    assert overlaps(0, 1, 0.5, 2) and not overlaps(0, 1, 1, 2) and not overlaps(0, 0, 0, 0)


def test_tdma_delivers_only_packets_sent_at_the_senders_slot_start_and_no_collisions():
    """Three vehicles, 2 s slots, every agent sends every tick: each delivered packet was sent
    at its sender's slot start (its stamp is that instant), it is the newest the agent had, and
    nothing collides or is lost to half-duplex."""
    bus, relay, got = _relay(MacParams(type="tdma", slot_s=2.0, guard_s=0.5))
    K = 600                                                    # 60 s: 10 cycles of 6 s
    decisions = _run(relay, bus, lambda k: (1, 2, 3), K)
    assert got, "nothing delivered"
    for src, dst, payload in got:
        t = _decode_t(payload)
        slot = (t - 2.0 * (src - 1)) / 6.0
        assert abs(slot - round(slot)) < 1e-9, (src, t)
    # every slot of every sender was used, to both neighbours
    assert len(got) == 3 * 2 * 10
    stats = relay.stats
    assert stats["dropped_collision"] == 0 and stats["dropped_half_duplex"] == 0
    # every other packet was superseded in the modem (the last one each holds is still there)
    assert stats["dropped_outside_slot"] == 3 * 2 * (K - 10 - 1)
    lost = [d for d in decisions if not d.ok]
    assert {d.reason for d in lost} == {"outside_slot"}
    assert stats["sent"] == stats["delivered"] + stats["dropped_outside_slot"]
    assert sorted(relay._held) == [1, 2, 3]


def test_tdma_sends_the_newest_state_held_at_the_slot_start():
    """An agent that sends only now and then: at its slot start the modem sends the newest
    packet it holds, even one sent long before."""
    bus, relay, got = _relay(MacParams(type="tdma", slot_s=2.0), edges=((1, 2),))
    _run(relay, bus, lambda k: (1,) if k in (5, 7) else (2,) if k == 3 else (), 70)
    # vehicle 1's slot starts at 0, 4, 8 s (two vehicles): the packet of tick 7 goes at 4 s
    assert [(src, _decode_t(p)) for src, _, p in got if src == 1] == [(1, pytest.approx(0.7))]
    assert relay.stats["dropped_outside_slot"] == 1                       # tick 5's, superseded
    assert [(src, _decode_t(p)) for src, _, p in got if src == 2] == [(2, pytest.approx(0.3))]


def test_aloha_overlapping_transmissions_collide_and_are_counted():
    """Graph 1-2-3: 1 and 3 send at the same instants; at 2 their 1 s arrivals overlap."""
    bus, relay, got = _relay(MacParams(type="aloha"), edges=((1, 2), (2, 3)))
    decisions = _run(relay, bus, lambda k: (1, 3) if k % 20 == 0 else (), 200)
    at_2 = [d for d in decisions if d.dst == 2 and d.reason != "outside_slot"]
    assert len(at_2) == 20 and all(d.reason == "collision" for d in at_2)
    assert relay.stats["dropped_collision"] == 20 and got == []
    # staggered by half the air time: still overlapping; by more than the air time: clean
    bus, relay, got = _relay(MacParams(type="aloha"), edges=((1, 2), (2, 3)))
    _run(relay, bus, lambda k: (1,) if k % 30 == 0 else (3,) if k % 30 == 5 else (), 300)
    assert relay.stats["dropped_collision"] == 20 and got == []
    bus, relay, got = _relay(MacParams(type="aloha"), edges=((1, 2), (2, 3)))
    _run(relay, bus, lambda k: (1,) if k % 30 == 0 else (3,) if k % 30 == 15 else (), 300)
    assert relay.stats["dropped_collision"] == 0 and len(got) == 20


def test_aloha_modem_busy_holds_the_newest_packet():
    bus, relay, got = _relay(MacParams(type="aloha"), edges=((1, 2),))
    decisions = _run(relay, bus, lambda k: (1,), 100)                # 10 Hz, 1 s air time
    sent_by_1 = [_decode_t(p) for src, _, p in got if src == 1]
    assert sent_by_1 == pytest.approx([float(s) for s in range(10)])  # once per air time
    assert relay.stats["dropped_outside_slot"] == 89            # and the last one is held


def test_half_duplex_losses_are_counted_when_the_receiver_transmits_during_an_arrival():
    bus, relay, got = _relay(MacParams(type="aloha"), edges=((1, 2),))
    decisions = _run(relay, bus, lambda k: (1,) if k == 0 else (2,) if k == 5 else (), 50)
    assert sorted(d.reason for d in decisions) == ["half_duplex", "half_duplex"]
    assert relay.stats["dropped_half_duplex"] == 2 and got == []
    bus, relay, got = _relay(MacParams(type="aloha", half_duplex=False), edges=((1, 2),))
    decisions = _run(relay, bus, lambda k: (1,) if k == 0 else (2,) if k == 5 else (), 50)
    assert all(d.ok for d in decisions) and len(got) == 2


def test_capture_the_stronger_arrival_survives_by_the_capture_threshold():
    """1 is 100 m from 2, 3 is 5 km away: 1's SNR exceeds 3's by more than 10 dB at 2."""
    phys = ChannelParams(bit_rate_bps=248.0)
    positions = {1: (0.0, 0.0, 0.0), 2: (100.0, 0.0, 0.0), 3: (5100.0, 0.0, 0.0)}
    bus, relay, got = _relay(MacParams(type="aloha", capture_db=10.0), edges=((1, 2), (2, 3)),
                             physical=phys)
    decisions = _run(relay, bus, lambda k: (1, 3) if k % 20 == 0 else (), 200, positions)
    at_2 = [d for d in decisions if d.dst == 2]
    assert {(d.src, d.ok, d.reason) for d in at_2} == {(1, True, ""), (3, False, "collision")}
    bus, relay, got = _relay(MacParams(type="aloha", capture_db=200.0), edges=((1, 2), (2, 3)),
                             physical=phys)
    decisions = _run(relay, bus, lambda k: (1, 3) if k % 20 == 0 else (), 200, positions)
    assert all(not d.ok for d in decisions if d.dst == 2)


def test_bad_mac_parameters_are_refused():
    with pytest.raises(ConfigError, match="type"):
        MacParams(type="csma")
    with pytest.raises(ConfigError, match="guard_s"):
        MacParams(type="tdma", slot_s=1.0, guard_s=1.0)
    with pytest.raises(ConfigError, match="order"):
        MacParams(type="tdma", order=(1, 2)).slot_order([1, 2, 3])
    assert MacParams(type="tdma", order=(3, 1, 2)).slot_order([1, 2, 3]) == (3, 1, 2)


def test_no_medium_model_is_todays_relay():
    bus, relay, got = _relay(MacParams(), edges=((1, 2),))
    _run(relay, bus, lambda k: (1, 2), 50)
    assert relay.stats["delivered"] == 100 and relay.stats["sent"] == 100
    assert PACKET_SIZE == 31


def _relay_prop(mac, bit_rate_bps):
    bus = InMemoryBus()
    got = []
    bus.subscribe("cpf/f/acoustic/rx/*/*", lambda k, p: got.append(k))
    relay = AcousticRelay(bus, "f", ALL, LinkPlan(AlwaysUp(), {}, 0, mac=mac), DT,
                          delay=DelaySpec(bit_rate_bps=bit_rate_bps, propagation=True))
    return bus, relay, got


def test_the_guard_time_absorbs_propagation_and_a_full_slot_does_not():
    """Vehicles 600 m apart (0.4 s of sound): 1 s packets in 2 s slots never overlap; 1.9 s
    packets spill into the next slot and collide or meet a transmitting modem."""
    positions = {1: (0.0, 0.0, 0.0), 2: (600.0, 0.0, 0.0), 3: (300.0, 519.6152422706632, 0.0)}
    bus, relay, got = _relay_prop(MacParams(type="tdma", slot_s=2.0, guard_s=0.5), 248.0)
    _run(relay, bus, lambda k: (1, 2, 3), 300, positions)
    assert relay.stats["dropped_collision"] == relay.stats["dropped_half_duplex"] == 0
    assert relay.stats["delivered"] == 3 * 2 * 5
    bus, relay, got = _relay_prop(MacParams(type="tdma", slot_s=2.0), 248.0 / 1.9)
    _run(relay, bus, lambda k: (1, 2, 3), 300, positions)
    assert relay.stats["dropped_half_duplex"] > 0 and relay.stats["delivered"] < 3 * 2 * 5


def test_realtime_tdma_sends_at_the_first_route_after_the_slot_start():
    bus, relay, got = _relay(MacParams(type="tdma", slot_s=2.0), edges=((1, 2),))
    relay.quantize = False
    for t in (0.013, 0.517, 1.9, 2.004, 2.3, 3.999, 4.001):
        _send(bus, 1, int(t * 10))
        _send(bus, 2, int(t * 10))
        relay.route(t / DT)
        relay.deliver(t / DT)
    relay.deliver(100.0)
    sent = sorted((src, round(_decode_t(p), 1)) for src, _, p in got)
    # 1's slots start at 0 and 4 s: sent at 0.013 (the first route in it) and 4.001;
    # 2's at 2 s: sent at 2.004; the packets in between are superseded
    assert sent == [(1, 0.0), (1, 4.0), (2, 2.0)]
