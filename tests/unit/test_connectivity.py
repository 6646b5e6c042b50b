"""Connectivity accounting of eqs. (4)-(5) against hand values, the paper and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from cpf.graph import is_connected
from analysis.connectivity import (
    alpha_hat,
    connectivity_signal,
    loss_time,
    report,
    satisfies_bound,
    smallest_T0,
)
from analysis.outages import outage_runs
from cpf.links import Periodic, Scripted, Window
from netem.links import LinkPlan

DT = 0.1  # 10 Hz


def blackout(duration_s: float, windows: list[tuple[float, float]], dt: float = DT) -> np.ndarray:
    """chi on [0, duration) with 1 during each [start, end) window (grid-aligned)."""
    t = np.arange(round(duration_s / dt)) * dt
    chi = np.zeros(t.size, dtype=int)
    for start, end in windows:
        chi[round(start / dt) : round(end / dt)] = 1
    return chi


def random_chi(rng: np.random.Generator, K: int) -> np.ndarray:
    """Markov 0/1 signal with random stickiness (so long runs occur)."""
    stay = rng.uniform(0.3, 0.97)
    chi = np.empty(K, dtype=int)
    chi[0] = rng.integers(2)
    flips = rng.random(K) > stay
    for k in range(1, K):
        chi[k] = chi[k - 1] ^ flips[k]
    return chi


def brute_excess(chi: np.ndarray, dt: float, alpha: float) -> np.ndarray:
    """All sample-aligned pairs: T_p(tau, t) - alpha (t - tau), O(K^2), via explicit sums."""
    K = chi.size
    out = np.full((K + 1, K + 1), -np.inf)
    for j in range(K + 1):
        for k in range(j, K + 1):
            out[j, k] = dt * chi[j:k].sum() - alpha * (k - j) * dt
    return out


# --- the paper: Periodic(10 s, 75 %) on both links of the 1-2-3 chain --------------------------


def paper_chi() -> np.ndarray:
    plan = LinkPlan(default_spec=Periodic(period_s=10.0, down_fraction=0.75), seed=0)
    t = np.arange(4000) * DT  # 400 s at 10 Hz
    edge_up = plan.scheduled_edge_up([(1, 2), (2, 3)], t)
    return connectivity_signal(3, [(0, 1), (1, 2)], edge_up)


def test_paper_alpha_and_T0():
    chi = paper_chi()
    assert alpha_hat(chi) == pytest.approx(0.75, abs=1e-12)
    assert smallest_T0(chi, DT, 0.75) == pytest.approx(7.5, abs=1e-9)
    assert satisfies_bound(chi, DT, 0.75, 7.5)
    assert not satisfies_bound(chi, DT, 0.75, 7.5 - DT)
    rep = report(chi, DT)
    assert rep.n_outages == 40
    assert rep.longest_outage_s == pytest.approx(7.5)
    assert rep.T0_s == pytest.approx(7.5, abs=1e-9)
    assert rep.duration_s == pytest.approx(400.0)


def test_paper_alpha_below_rate_needs_growing_T0():
    # alpha < alpha_hat: excess 0.05 s/s accumulates over the whole run, T0 ~ horizon.
    chi = paper_chi()
    # Draw-up from t = 0 to the end of the 40th outage (397.5 s): 40 * 7.5 - 0.7 * 397.5 = 21.75.
    assert smallest_T0(chi, DT, 0.70) == pytest.approx(21.75 / 0.30, abs=1e-9)


# --- hand-computed blackouts ------------------------------------------------------------------


def test_single_60s_blackout():
    chi = blackout(400.0, [(100.0, 160.0)])
    a = alpha_hat(chi)
    assert a == pytest.approx(0.15, abs=1e-12)
    # Draw-up over the blackout: (1 - a) * 60, divided by (1 - a): T0 = 60 s.
    assert smallest_T0(chi, DT, a) == pytest.approx((60 - 0.15 * 60) / 0.85, abs=1e-9)
    assert smallest_T0(chi, DT, a) == pytest.approx(60.0, abs=1e-9)
    # Same for any alpha < 1 with a single outage; alpha = 0: T0 = total loss time.
    assert smallest_T0(chi, DT, 0.0) == pytest.approx(60.0, abs=1e-9)
    assert smallest_T0(chi, DT, 0.9) == pytest.approx(60.0, abs=1e-8)
    rep = report(chi, DT)
    assert (rep.n_outages, rep.longest_outage_s) == (1, pytest.approx(60.0))


def test_two_close_blackouts_merge():
    # 30 s down, 10 s up, 30 s down; alpha = 0.15.
    chi = blackout(400.0, [(100.0, 130.0), (140.0, 170.0)])
    assert alpha_hat(chi) == pytest.approx(0.15)
    merged = (0.85 * 60 - 0.15 * 10) / 0.85  # 58.235... > 30
    assert smallest_T0(chi, DT, 0.15) == pytest.approx(merged, abs=1e-9)
    # With alpha = 0.8 the 10 s gap pays back 8 s > 0.2 * 30 = 6 s gained: T0 = 30.
    assert smallest_T0(chi, DT, 0.8) == pytest.approx(30.0, abs=1e-9)
    np.testing.assert_array_equal(outage_runs(chi), [[1000, 1300], [1400, 1700]])


def test_alpha_one_and_connected_signal():
    chi = blackout(50.0, [(10.0, 20.0)])
    assert smallest_T0(chi, DT, 1.0) == 0.0
    assert satisfies_bound(chi, DT, 1.0, 0.0)
    zeros = np.zeros(100, dtype=int)
    assert smallest_T0(zeros, DT, 0.0) == 0.0 and alpha_hat(zeros) == 0.0
    rep = report(zeros, DT)
    assert (rep.n_outages, rep.longest_outage_s, rep.T0_s) == (0, 0.0, 0.0)
    ones = np.ones(100, dtype=int)
    assert smallest_T0(ones, DT, 0.5) == pytest.approx(10.0)


# --- brute force ------------------------------------------------------------------------------


def test_smallest_T0_is_exact_minimum_brute_force():
    rng = np.random.default_rng(20060101)
    eps = 1e-6
    checked_tight = 0
    for trial in range(150):
        K = int(rng.integers(1, 40))
        dt = float(rng.uniform(0.01, 2.0))
        chi = random_chi(rng, K)
        alpha = float(rng.choice([0.0, alpha_hat(chi), rng.uniform(), 1.0]))
        T0 = smallest_T0(chi, dt, alpha)
        excess = brute_excess(chi, dt, alpha)
        if alpha == 1.0:
            assert T0 == 0.0 and np.all(excess <= 1e-12)
            continue
        expected = max(0.0, excess.max() / (1 - alpha))
        assert T0 == pytest.approx(expected, abs=1e-9), trial
        assert np.all(excess <= (1 - alpha) * T0 + 1e-9)
        assert satisfies_bound(chi, dt, alpha, T0)
        if T0 > eps:
            assert np.any(excess > (1 - alpha) * (T0 - eps))
            assert not satisfies_bound(chi, dt, alpha, T0 - eps)
            checked_tight += 1
    assert checked_tight > 50


def test_loss_time_matches_brute_force_integration():
    rng = np.random.default_rng(4)
    for _ in range(200):
        K = int(rng.integers(1, 30))
        dt = float(rng.uniform(0.05, 3.0))
        chi = random_chi(rng, K)
        tau, t = np.sort(rng.uniform(0.0, K * dt, size=2))
        # Overlap of [tau, t] with each sample interval [k dt, (k + 1) dt).
        lo = np.maximum(np.arange(K) * dt, tau)
        hi = np.minimum(np.arange(1, K + 1) * dt, t)
        expected = float(np.sum(chi * np.clip(hi - lo, 0.0, None)))
        assert loss_time(chi, dt, tau, t) == pytest.approx(expected, abs=1e-12)
        # Fine midpoint rule agrees to its resolution.
        s = np.linspace(tau, t, 20001)
        mid = 0.5 * (s[1:] + s[:-1])
        riemann = np.sum(chi[np.minimum((mid // dt).astype(int), K - 1)] * np.diff(s))
        resolution_s = 2 * (t - tau) / 20000 * K + 1e-12
        assert loss_time(chi, dt, tau, t) == pytest.approx(riemann, abs=resolution_s)


def test_loss_time_identities():
    chi = blackout(40.0, [(5.0, 12.5), (20.0, 21.0)])
    assert loss_time(chi, DT, 0.0, 40.0) == pytest.approx(8.5)
    assert loss_time(chi, DT, 6.0, 6.0) == 0.0
    assert loss_time(chi, DT, 4.95, 5.05) == pytest.approx(0.05)  # partial sample
    assert loss_time(chi, DT, 12.44, 30.0) == pytest.approx(0.06 + 1.0)
    a, b, c = 3.3, 11.17, 25.0
    whole = loss_time(chi, DT, a, c)
    assert loss_time(chi, DT, a, b) + loss_time(chi, DT, b, c) == pytest.approx(whole)
    with pytest.raises(ValueError, match="tau_s"):
        loss_time(chi, DT, 5.0, 4.0)
    with pytest.raises(ValueError, match="tau_s"):
        loss_time(chi, DT, 0.0, 40.5)


# --- connectivity signal from edge states -----------------------------------------------------


def test_connectivity_signal_chain_and_cycle():
    chain = [(0, 1), (1, 2)]
    rows = np.array([[1, 1], [1, 0], [0, 1], [0, 0]], dtype=bool)
    np.testing.assert_array_equal(connectivity_signal(3, chain, rows), [0, 1, 1, 1])
    cycle = [(0, 1), (1, 2), (0, 2)]
    rows = np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 0], [0, 0, 0]], dtype=bool)
    np.testing.assert_array_equal(connectivity_signal(3, cycle, rows), [0, 0, 0, 1, 1])


def test_connectivity_signal_matches_direct_evaluation():
    rng = np.random.default_rng(8)
    n = 5
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]  # E = 10
    edge_up = rng.random((4000, len(pairs))) < 0.35
    chi = connectivity_signal(n, pairs, edge_up)
    direct = [0 if is_connected(n, [p for p, u in zip(pairs, row) if u]) else 1 for row in edge_up]
    np.testing.assert_array_equal(chi, direct)
    assert 0 < chi.sum() < chi.size
    with pytest.raises(ValueError, match="edge_up"):
        connectivity_signal(n, pairs, edge_up[:, :3])


def test_scripted_cut_of_one_chain_edge_disconnects():
    plan = LinkPlan(Scripted(windows=(Window(start_s=10.0, end_s=25.0, edges=((2, 3),)),)), seed=1)
    t = np.arange(600) * DT
    chi = connectivity_signal(3, [(0, 1), (1, 2)], plan.scheduled_edge_up([(1, 2), (2, 3)], t))
    rep = report(chi, DT)
    assert rep.n_outages == 1 and rep.longest_outage_s == pytest.approx(15.0)
    assert rep.alpha_hat == pytest.approx(0.25)


# --- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [-0.01, 1.01, float("nan")])
def test_alpha_out_of_range_rejected(alpha):
    with pytest.raises(ValueError, match="alpha"):
        smallest_T0(np.zeros(10, dtype=int), DT, alpha)
    with pytest.raises(ValueError, match="alpha"):
        satisfies_bound(np.zeros(10, dtype=int), DT, alpha, 1.0)


def test_bad_signals_rejected():
    with pytest.raises(ValueError, match="chi"):
        alpha_hat(np.array([0, 2, 1]))
    with pytest.raises(ValueError, match="chi"):
        alpha_hat(np.array([]))
    with pytest.raises(ValueError, match="dt"):
        smallest_T0(np.zeros(3, dtype=int), 0.0, 0.5)
