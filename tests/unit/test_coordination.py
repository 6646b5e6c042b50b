"""Neighbour estimators, event-triggered transmission, the sender's refusal of what the wire
cannot carry, and the divergence envelope (vehicle_agent: neighbours, transmit, coordinator,
envelope)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpf.wire import CoordinationPacket, PacketDecoder
from vehicle_agent.envelope import Envelope
from vehicle_agent.neighbours import EstimatorSpec, NeighbourTable
from vehicle_agent.transmit import Transmitter, TransmitPolicy

V_L, DT = 0.5, 0.1


def _packet(sender, seq, t_s, gamma, gamma_dot):
    return CoordinationPacket(sender, seq, t_s, gamma, gamma_dot).encode()


@pytest.mark.parametrize("kind, expected", [
    ("reported_rate", 1.0 + 0.8 * 3.0),
    ("reference_rate", 1.0 + 0.8 * DT + V_L * (3.0 - DT)),
    ("symmetric", 1.0 + 0.8 * DT + V_L * (3.0 - DT)),     # its reference part
    ("hold", 1.0),
])
def test_predictions_of_a_packet_3_s_old(kind, expected):
    est = EstimatorSpec(kind, V_L, DT)
    assert est.predict(1.0, 0.8, 3.0) == pytest.approx(expected, abs=1e-12)


def test_fresh_packets_are_the_reported_rate_for_every_rate_estimator():
    """Age 0, over one control period: what the paper's runs always did."""
    for kind in ("reported_rate", "reference_rate", "symmetric"):
        est = EstimatorSpec(kind, V_L, DT)
        for s in (0.0, 0.05, 0.1):
            assert est.predict(2.0, 0.7, s) == pytest.approx(2.0 + 0.7 * s, abs=1e-15)


def test_unknown_estimator_is_refused():
    with pytest.raises(ValueError, match="estimator 'magic'"):
        EstimatorSpec("magic", V_L, DT)


def test_symmetric_estimate_is_exact_for_two_vehicles():
    """Two vehicles whose disagreement has moved them apart: whatever i moved off the
    reference over the packet's age, j moved the other way (law 10 is antisymmetric), so
    the symmetric estimate of gamma_j(t) is exact while reference_rate is off by it."""
    tau = 2.0
    g_i_then, g_j_then, off = 10.0, 9.0, 0.3        # i ran 0.3 ahead of v_L over tau
    g_i_now = g_i_then + V_L * tau + off
    g_j_now_true = g_j_then + V_L * tau - off
    sums = {}
    for kind in ("symmetric", "reference_rate"):
        table = NeighbourTable(1, (2,), timeout_s=5.0, estimator=EstimatorSpec(kind, V_L, 0.0))
        table.remember_own(8.0, g_i_then)
        table.remember_own(8.0 + tau, g_i_now)
        assert table.receive(_packet(2, 80, 8.0, g_j_then, V_L), sender=2)
        sums[kind], n = table.gamma_sums(8.0 + tau, (0.0,))
        assert n == 1
    assert sums["symmetric"][0] == pytest.approx(g_j_now_true, abs=1e-12)
    assert sums["reference_rate"][0] == pytest.approx(g_j_now_true + off, abs=1e-12)


def test_neighbour_heard_only_while_fresh():
    table = NeighbourTable(1, (2, 3), timeout_s=1.05, estimator=EstimatorSpec("hold", V_L, DT))
    table.receive(_packet(2, 10, 1.0, 0.5, V_L), sender=2)
    assert table.heard(2.0) == (2,) and table.heard(2.1) == ()
    assert not table.receive(_packet(3, 10, 1.0, 0.5, V_L), sender=2)     # wrong key
    assert table.decoder.rejected["sender_mismatch"] == 1


def test_periodic_policy_always_transmits():
    tx = Transmitter(TransmitPolicy("periodic"), EstimatorSpec("reference_rate", V_L, DT))
    assert all(tx.due(k * DT, 100.0 * k) for k in range(50))


def test_event_policy_threshold_and_max_silence():
    policy = TransmitPolicy("event", c0=0.01, c1=0.0, alpha_per_s=0.0, max_silence_s=2.0)
    tx = Transmitter(policy, EstimatorSpec("reference_rate", V_L, DT))
    assert tx.due(0.0, 0.0)                     # nothing sent yet
    tx.record(0.0, 0.0, V_L)
    # on the reference trajectory: silent until max_silence_s, then a packet
    assert not any(tx.due(k * DT, V_L * k * DT) for k in range(1, 20))
    assert tx.due(2.0, V_L * 2.0)
    # drift past c0: due at once
    assert not tx.due(0.5, V_L * 0.5 + 0.009)
    assert tx.due(0.5, V_L * 0.5 + 0.011)


def test_event_threshold_decays():
    p = TransmitPolicy("event", c0=0.001, c1=0.1, alpha_per_s=0.5, max_silence_s=5)
    assert p.threshold(0.0) == pytest.approx(0.101)
    assert p.threshold(10.0) == pytest.approx(0.001 + 0.1 * math.exp(-5.0))


@pytest.mark.parametrize("gamma_dot, reason", [
    (1e39, "gamma_dot_exceeds_float32"), (math.inf, "not_finite"), (math.nan, "not_finite")])
def test_a_packet_the_wire_cannot_carry_is_refused_not_raised(gamma_dot, reason):
    from cpf.scenario import load_scenario
    from pathlib import Path
    from vehicle_agent.coordinator import VehicleCoordinator

    sc = load_scenario(Path(__file__).parents[2] / "deploy" / "scenarios" / "paper.yaml")
    coord = VehicleCoordinator.build(sc, 1, ((1, 2), (2, 3)), 0.0)
    assert CoordinationPacket(1, 1, 0.1, 0.0, gamma_dot).wire_problem() == reason
    assert coord.advance(0, gamma_dot, 0.05, 0.0) is None
    assert coord.refused == {reason: 1} and coord.packets_sent == 0
    packet = coord.advance(1, 0.5, 0.1, 0.0)
    assert PacketDecoder.for_senders([1]).decode(packet).gamma == 0.1
    with pytest.raises(ValueError, match="gamma_dot_exceeds_float32"):
        CoordinationPacket(1, 1, 0.1, 0.0, 1e39).encode()


def test_envelope_names_vehicle_time_and_quantity():
    env = Envelope(gamma_spread_max=10.0, e_norm_max_m=50.0)
    ids = (1, 2, 3)
    ok = env.check_fleet(1.0, ids, np.array([0.0, 1.0, 2.0]), {"z": np.zeros(3)}, np.ones(3))
    assert ok is None
    d = env.check_fleet(2.0, ids, np.array([0.0, 11.0, 2.0]), {}, np.ones(3))
    assert (d.t_s, d.vehicle) == (2.0, 2) and "gamma_2 - gamma_1" in d.what and "> 10" in d.what
    d = env.check_fleet(3.0, ids, np.zeros(3), {"u_cmd": np.array([[0, 0, 0], [0, np.inf, 0], [0, 0, 0]])},
                        np.ones(3))
    assert (d.vehicle, d.what) == (2, "u_cmd is not finite")
    d = env.check_fleet(4.0, ids, np.zeros(3), {}, np.array([1.0, 2.0, 51.0]))
    assert d.vehicle == 3 and d.what.startswith("|e| = 51")
    d = env.check_vehicle(5.0, 2, 0.0, {}, 1.0, {1: 0.5, 3: -10.5})
    assert d.vehicle == 2 and "gamma_2 - gamma_3" in d.what


def test_envelope_derived_from_the_initial_condition():
    class Spec:
        gamma_spread_max = None
        e_norm_max_m = None

    env = Envelope.derive(Spec(), V_L, np.array([0.0, 9.0, 14.0]), np.array([3.0, 7.0, 2.0]), 2.36)
    assert env.gamma_spread_max == pytest.approx(3 * 14.0 + V_L * 60.0)
    assert env.e_norm_max_m == pytest.approx(5 * 7.0 + 50.0)
    Spec.gamma_spread_max, Spec.e_norm_max_m = 1.0, 2.0
    assert Envelope.derive(Spec(), V_L, np.zeros(3), np.zeros(3), 2.36) == Envelope(1.0, 2.0)
