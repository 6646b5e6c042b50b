"""NeighbourTable (vehicle_agent/neighbours.py): which neighbours are in N_i,p (freshness), what
each estimator predicts of gamma_j at the CC step's RK4 nodes, and what the table keeps
(issue 13 item 5). Expected numbers are the module docstring's formulas."""

from __future__ import annotations

import pytest

from cpf.wire import CoordinationPacket
from vehicle_agent.cc_law import RK4_NODES
from vehicle_agent.neighbours import ESTIMATORS, EstimatorSpec, NeighbourTable

V_L, DT = 0.5, 0.1
NODES_S = tuple(s * DT for s in RK4_NODES)       # offsets of the RK4 nodes [s]


def packet(sender: int, seq: int, t_s: float, gamma: float, gamma_dot: float) -> bytes:
    return CoordinationPacket(sender, seq, t_s, gamma, gamma_dot).encode()


def table(kind: str = "reference_rate", timeout_s: float = 2.0) -> NeighbourTable:
    return NeighbourTable(1, (2, 3), timeout_s=timeout_s, estimator=EstimatorSpec(kind, V_L, DT))


# ---- freshness --------------------------------------------------------------------------

def test_nobody_is_heard_before_a_packet():
    t = table()
    assert t.heard(0.0) == () and t.ages_s(0.0) == {}
    assert t.gamma_sums(0.0, NODES_S) == ([0.0, 0.0, 0.0], 0)


def test_fresh_while_age_is_at_most_the_timeout_on_both_sides():
    """|t - t_j| <= timeout_s: a packet stamped slightly in the receiver's future counts too."""
    t = table(timeout_s=2.0)
    assert t.receive(packet(2, 1, 10.0, 5.0, V_L), sender=2)
    assert t.heard(12.0) == (2,)                    # age = timeout: still fresh
    assert t.heard(12.0 + 1e-6) == ()               # just older
    assert t.heard(8.0) == (2,)                     # stamped 2 s in the future
    assert t.heard(8.0 - 1e-6) == ()
    assert t.ages_s(12.5) == {2: pytest.approx(2.5)}    # ages are kept for the stale ones


def test_stale_neighbours_leave_the_sum_and_the_count():
    t = table("hold", timeout_s=1.0)
    t.receive(packet(2, 1, 0.0, 4.0, V_L), sender=2)
    t.receive(packet(3, 1, 2.0, 6.0, V_L), sender=3)
    assert t.gamma_sums(2.5, (0.0,)) == ([6.0], 1)     # 2 is 2.5 s old, 3 is 0.5 s old
    assert t.gamma_sums(1.0, (0.0,)) == ([10.0], 2)


def test_a_newer_packet_replaces_the_last_and_a_replayed_one_is_dropped():
    t = table("hold")
    assert t.receive(packet(2, 5, 1.0, 3.0, V_L), sender=2)
    assert t.receive(packet(2, 6, 1.1, 3.2, V_L), sender=2)
    assert not t.receive(packet(2, 6, 1.2, 99.0, V_L), sender=2)     # same seq again
    assert not t.receive(packet(2, 4, 1.3, 99.0, V_L), sender=2)     # older seq
    assert t.last_gamma[2] == 3.2 and t.last_t_s[2] == 1.1
    assert t.decoder.rejected["replayed_seq"] == 2


def test_malformed_or_foreign_packets_are_counted_and_do_not_count_as_heard():
    t = table()
    good = packet(2, 1, 0.0, 1.0, V_L)
    assert not t.receive(good[:-1], sender=2)                        # truncated
    assert not t.receive(good[:5] + bytes([good[5] ^ 0xFF]) + good[6:], sender=2)   # CRC
    assert not t.receive(packet(4, 1, 0.0, 1.0, V_L), sender=4)       # not a graph neighbour
    assert t.heard(0.0) == ()
    assert dict(t.decoder.rejected) == {"length": 1, "crc": 1, "unknown_sender": 1}


# ---- extrapolation, per estimator -----------------------------------------------------------

# neighbour 2: gamma 4.0 at t = 9.0 with rate 0.75; neighbour 3: gamma 6.0 at t = 9.95, rate
# 0.25 (rates exact in the packet's float32); asked at t = 10.0 for the nodes 10.0, 10.05, 10.1.
T_NOW = 10.0
AGES = {2: [1.0, 1.05, 1.1], 3: [0.05, 0.1, 0.15]}
LAST = {2: (4.0, 0.75), 3: (6.0, 0.25)}


def expected_sum(kind: str) -> list[float]:
    """sum_j gamma_hat_j at each node, from the formulas of the module docstring."""
    sums = []
    for node in range(3):
        total = 0.0
        for j, (g, gd) in LAST.items():
            tau = AGES[j][node]
            if kind in ("reference_rate", "symmetric"):
                total += g + gd * min(tau, DT) + V_L * max(0.0, tau - DT)
            elif kind == "reported_rate":
                total += g + gd * tau
            else:
                total += g
        sums.append(total)
    return sums


@pytest.mark.parametrize("kind", ESTIMATORS)
def test_gamma_sums_at_the_rk4_nodes(kind):
    """symmetric without an own history has nothing to mirror: its reference_rate part."""
    t = table(kind)
    t.receive(packet(2, 90, 9.0, *LAST[2]), sender=2)
    t.receive(packet(3, 99, 9.95, *LAST[3]), sender=3)
    sums, n = t.gamma_sums(T_NOW, NODES_S)
    assert n == 2
    assert sums == pytest.approx(expected_sum(kind), abs=1e-12)


def test_symmetric_subtracts_the_receivers_own_departure_shared_among_the_heard():
    """gamma_hat_j = reference_rate - (1/n) (gamma_i(t) - gamma_i(t_j) - v_L tau) for each
    packet whose time stamp is in the own history (a packet without history adds 0)."""
    t = table("symmetric")
    t.remember_own(9.0, 20.0)
    t.remember_own(T_NOW, 20.0 + V_L * 1.0 + 0.4)       # i ran 0.4 ahead of v_L since 9.0
    t.receive(packet(2, 90, 9.0, *LAST[2]), sender=2)
    t.receive(packet(3, 99, 9.95, *LAST[3]), sender=3)  # no own gamma at 9.95: adds 0
    sums, n = t.gamma_sums(T_NOW, NODES_S)
    assert n == 2
    assert sums == pytest.approx([v - 0.4 / 2 for v in expected_sum("symmetric")], abs=1e-12)


def test_own_history_is_kept_for_symmetric_only_and_pruned_past_the_timeout():
    t = table("symmetric", timeout_s=2.0)
    for k in range(100):
        t.remember_own(k * DT, float(k))
    oldest_us = min(t.own_gamma)
    assert oldest_us >= round((9.9 - 2.0 - 1.0) * 1e6)      # older than timeout + 1 s: gone
    assert round(9.9 * 1e6) in t.own_gamma
    other = table("reference_rate")
    other.remember_own(1.0, 1.0)
    assert other.own_gamma == {}
