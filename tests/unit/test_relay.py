"""netem's relay: validation before the link model, delays in ticks, live link control."""

import math

import pytest

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.scenario import DelaySpec
from cpf.wire import PACKET_SIZE, CoordinationPacket
from cpf.links import AlwaysUp, Bernoulli
from netem.links import LinkPlan
from netem.relay import AcousticRelay


def _relay(delay=DelaySpec(), plan=LinkPlan(AlwaysUp(), {}, 0), quantize=True):
    bus = InMemoryBus()
    got = []
    bus.subscribe("cpf/f/acoustic/rx/*/*", lambda k, p: got.append((k, p)))
    relay = AcousticRelay(bus, "f", ((1, 2), (2, 3)), plan, 0.1, delay=delay, quantize=quantize)
    return bus, relay, got


def _send(bus, src, seq, gamma=1.0):
    bus.publish(keys.acoustic_tx("f", src), CoordinationPacket(src, seq, seq * 0.1, gamma, 0.5).encode())


def test_delay_is_fixed_plus_air_time_plus_propagation_in_whole_ticks():
    delay = DelaySpec(fixed_s=0.05, bit_rate_bps=1000, propagation=True, sound_speed_m_s=1500)
    bus, relay, got = _relay(delay)
    positions = {1: (0.0, 0.0, 0.0), 2: (300.0, 0.0, 0.0), 3: (300.0, 0.0, 0.0)}
    expected = 0.05 + 8 * PACKET_SIZE / 1000 + 300 / 1500
    assert relay.delay_s(1, 2, PACKET_SIZE, positions) == pytest.approx(expected)
    _send(bus, 1, 0)
    relay.route(0, positions)
    due = math.ceil(expected / 0.1)                    # 0.498 s -> 5 ticks
    for k in range(due):
        relay.deliver(k)
        assert got == []
    relay.deliver(due)
    assert [k for k, _ in got] == ["cpf/f/acoustic/rx/2/1"]


def test_realtime_relay_delivers_at_the_exact_delay():
    bus, relay, got = _relay(DelaySpec(fixed_s=0.03), quantize=False)
    _send(bus, 2, 0)
    relay.route(1.0)
    relay.deliver(1.29)
    assert got == []
    relay.deliver(1.31)
    assert sorted(k for k, _ in got) == ["cpf/f/acoustic/rx/1/2", "cpf/f/acoustic/rx/3/2"]


def test_garbage_never_reaches_the_link_model():
    """Malformed packets are dropped before the channel draws: the random outcomes of the
    valid packets are the same with and without garbage."""
    def outcomes(with_garbage):
        bus, relay, got = _relay(plan=LinkPlan(Bernoulli(loss_prob=0.5), {}, 7))
        for k in range(200):
            _send(bus, 1, k + 1)
            if with_garbage:
                bus.publish(keys.acoustic_tx("f", 1), b"\x01" * 12)
                bus.publish(keys.acoustic_tx("f", 1), CoordinationPacket(1, 0, 0.0, 1.0, 0.5).encode())
                bus.publish(keys.acoustic_tx("f", 2), CoordinationPacket(1, 10**6, 0.0, 1.0, 0.5).encode())
            relay.route(k)
            relay.deliver(k)
        return [k for k, _ in got], relay.stats

    clean, _ = outcomes(False)
    dirty, stats = outcomes(True)
    assert clean == dirty and len(clean) > 50
    assert stats["dropped_malformed"] == 400 and stats["dropped_sender_mismatch"] == 200


def test_cut_and_restore_edges():
    bus, relay, got = _relay()
    relay.cut_edge(2, 1)
    _send(bus, 2, 0)
    decisions = relay.route(0)
    relay.deliver(0)
    assert (2, 1, False, "cut") == decisions[0][:4] and (2, 3, True) == decisions[1][:3]
    assert [k for k, _ in got] == ["cpf/f/acoustic/rx/3/2"]
    relay.restore_edge(1, 2)
    _send(bus, 2, 1)
    relay.route(1)
    relay.deliver(1)
    assert "cpf/f/acoustic/rx/1/2" in [k for k, _ in got]


def test_a_delay_longer_than_the_neighbour_timeout_is_refused(tmp_path):
    import yaml
    from cpf.errors import ScenarioError
    from cpf.scenario import load_scenario
    from tests.integration.conftest import SCENARIOS

    path = tmp_path / "d.yaml"
    path.write_text(yaml.safe_dump({
        "extends": str(SCENARIOS / "paper.yaml"), "coordination": {"neighbour_timeout_s": 0.1},
        "link": {"model": "always", "delay": {"fixed_s": 0.2}}}))
    with pytest.raises(ScenarioError, match="neighbour_timeout_s"):
        load_scenario(path)
    path.write_text(yaml.safe_dump({
        "extends": str(SCENARIOS / "paper.yaml"),
        "link": {"model": "always", "delay": {"fixed_s": 0.2}}}))
    assert load_scenario(path).neighbour_timeout_s == pytest.approx(0.25)
