"""The physical acoustic channel: the published numbers of its models, and the relay's measured
loss against the model's packet error rate."""

import numpy as np
import pytest
from scipy.stats import binom

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.errors import ConfigError
from cpf.scenario import ChannelSpec
from cpf.wire import PACKET_SIZE, CoordinationPacket
from cpf import acoustics as ch
from cpf.links import AlwaysUp, Bernoulli
from netem.links import LinkPlan
from netem.relay import AcousticRelay

BITS = 8 * PACKET_SIZE          # 248


def test_thorp_absorption_at_25_khz():
    assert float(ch.thorp_absorption_db_km(25.0)) == pytest.approx(6.105, abs=5e-4)


def test_transmission_loss_at_1_km():
    assert float(ch.transmission_loss_db(1000.0, 25.0, 1.5)) == pytest.approx(51.10, abs=0.006)
    # spherical spreading, no absorption term at 1 m: 0 dB
    assert float(ch.transmission_loss_db(1.0, 25.0, 2.0)) == pytest.approx(
        float(ch.thorp_absorption_db_km(25.0)) / 1000.0)


def test_stojanovic_noise_at_25_khz_wind_1_no_shipping():
    assert float(ch.noise_psd_db(25.0, wind_m_s=1.0, shipping=0.0)) == pytest.approx(29.37, abs=0.005)
    # more wind, more shipping: more noise; the band adds 10 log10(B)
    assert ch.noise_psd_db(25.0, 10.0, 0.0) > ch.noise_psd_db(25.0, 1.0, 0.0)
    assert ch.noise_psd_db(1.0, 1.0, 1.0) > ch.noise_psd_db(1.0, 1.0, 0.0)
    assert float(ch.noise_db(25.0, 5000.0)) == pytest.approx(29.366 + 36.990, abs=1e-3)


@pytest.mark.parametrize("modulation, snr_db, expected", [("bpsk", 8.0, 0.046), ("bfsk", 12.0, 0.044)])
def test_packet_error_rate_of_a_248_bit_packet(modulation, snr_db, expected):
    assert BITS == 248
    assert float(ch.per(ch.ber(snr_db, modulation), BITS)) == pytest.approx(expected, abs=5e-4)


def test_snr_is_source_level_minus_loss_minus_noise_over_the_band():
    p = ch.ChannelParams(source_level_db=185.0, frequency_khz=25.0, bandwidth_hz=5000.0)
    d = np.array([100.0, 1000.0, 5000.0])
    expected = 185.0 - ch.transmission_loss_db(d, 25.0, 1.5) - ch.noise_db(25.0, 5000.0, 1.0, 0.0)
    np.testing.assert_allclose(ch.snr_db(d, p), expected)
    per = ch.packet_error_rate(d, BITS, p)
    assert np.all(np.diff(per) >= 0)                                   # worse with range
    capped = ch.packet_error_rate(d, BITS, ch.ChannelParams(max_range_m=2000.0))
    assert capped[-1] == 1.0 and capped[0] == per[0]


def test_range_at_per_brackets_the_crossing():
    p = ch.ChannelParams()
    r10, r90 = ch.range_at_per_m(0.1, BITS, p), ch.range_at_per_m(0.9, BITS, p)
    assert 1000.0 < r10 < r90
    assert float(ch.packet_error_rate(r10, BITS, p)) == pytest.approx(0.1, abs=1e-6)
    assert float(ch.packet_error_rate(r90, BITS, p)) == pytest.approx(0.9, abs=1e-6)


def test_scenario_defaults_are_the_channel_defaults():
    assert ch.ChannelParams(**ChannelSpec().model_dump()) == ch.ChannelParams()


@pytest.mark.parametrize("key", ["frequency_khz", "bandwidth_hz", "bit_rate_bps"])
def test_non_positive_frequency_bandwidth_or_rate_is_refused(key):
    with pytest.raises(ConfigError, match=key):
        ch.ChannelParams(**{key: 0.0})


def _relay(plan):
    bus = InMemoryBus()
    relay = AcousticRelay(bus, "f", ((1, 2),), plan, 0.1)
    return bus, relay


def _run(plan, n, distance_m):
    """n packets 1 -> 2 at a fixed range; the list of decisions on edge 1 -> 2."""
    bus, relay = _relay(plan)
    positions = {1: (0.0, 0.0, 0.0), 2: (distance_m, 0.0, 0.0)}
    out = []
    for k in range(n):
        bus.publish(keys.acoustic_tx("f", 1), CoordinationPacket(1, k, k * 0.1, 1.0, 0.5).encode())
        out += relay.route(k, positions)
        relay.deliver(k)
    relay.deliver(n + 100)            # what is still in the air (3.1 s at 80 bit/s)
    return out, relay


def test_measured_loss_of_10000_packets_is_within_the_binomial_99_percent_interval():
    params = ch.ChannelParams()
    distance_m = 8100.0
    p_loss = float(ch.packet_error_rate(distance_m, BITS, params))
    assert 0.2 < p_loss < 0.8
    decisions, relay = _run(LinkPlan(AlwaysUp(), {}, 3, physical=params), 10_000, distance_m)
    lost = sum(not d.ok for d in decisions)
    lo, hi = binom.interval(0.99, 10_000, p_loss)
    assert lo <= lost <= hi
    assert relay.stats["dropped_snr"] == lost and relay.stats["delivered"] == 10_000 - lost
    assert {d.reason for d in decisions if not d.ok} == {"snr"}


def test_the_channel_is_seeded_replayable_and_composes_with_the_model():
    """Same seed: same outcomes. The link model draws what it drew without the channel: a
    packet must survive both, and the channel leaves the model's outcomes unchanged."""
    params = ch.ChannelParams()
    with_channel, _ = _run(LinkPlan(Bernoulli(loss_prob=0.3), {}, 5, physical=params), 2000, 8100.0)
    again, _ = _run(LinkPlan(Bernoulli(loss_prob=0.3), {}, 5, physical=params), 2000, 8100.0)
    model_only, _ = _run(LinkPlan(Bernoulli(loss_prob=0.3), {}, 5), 2000, 8100.0)
    assert with_channel == again
    assert [d.reason == "model" for d in with_channel] == [not d.ok for d in model_only]
    ok = [d.ok for d in with_channel]
    assert sum(ok) < sum(d.ok for d in model_only)
    assert all(not a or b.ok for a, b in zip(ok, model_only))     # survivors survived the model


def test_max_range_cuts_and_is_counted_as_range():
    decisions, relay = _run(LinkPlan(AlwaysUp(), {}, 0, physical=ch.ChannelParams(max_range_m=500.0)),
                            20, 600.0)
    assert not any(d.ok for d in decisions) and {d.reason for d in decisions} == {"range"}
    assert relay.stats["dropped_range"] == 20
    decisions, _ = _run(LinkPlan(AlwaysUp(), {}, 0, physical=ch.ChannelParams(max_range_m=500.0)),
                        20, 400.0)
    assert all(d.ok for d in decisions)


def test_the_channel_bit_rate_sets_the_air_time():
    _, relay = _relay(LinkPlan(AlwaysUp(), {}, 0, physical=ch.ChannelParams(bit_rate_bps=248.0)))
    assert relay.air_time_s(PACKET_SIZE) == pytest.approx(1.0)
    assert relay.needs_positions
