"""The delay certificate (analysis/delay_certificate.py, issue 22 item 5 (b)): law (10) with
packets d ticks old as one linear map per tick.

Checked against what it claims to model and against the numbers already known:
- one tick of ``step`` is the implementation's tick (``NeighbourTable`` estimates fed to
  ``cc_step``, packets stamped t_{k+1} with the rate of tick k) to 1e-12;
- the decay rate is what a direct simulation of the delayed law (the implementation's own
  ``NeighbourTable`` and ``cc_step``, packets in a FIFO, no matrix) gives, fitted;
- the argument-principle test of rho >= 1 agrees with the eigenvalues;
- ``../shared/design/controller.md``'s table (path graph and ring of 5, a1 = 1, a2 = 1.6,
  v_L = 0.5, dt = 0.1): converges / diverges per estimator and delay;
- the paper's graph and gains: ``reported_rate`` converges at 0.5 s, diverges at 1 s, so its
  margin lies in (0.5, 1.0] s (0.6 s: 6 ticks); ``reference_rate`` has none on an undirected
  graph; nor has ``symmetric`` up to the 10 s searched.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict

import numpy as np
import pytest

from analysis.delay_certificate import (
    ESTIMATORS, delay_certificate, delay_model, delay_ticks_of, formation_direction,
    reaches_one, spectral_radius, step, tick_matrix,
)
from cpf.errors import GraphError
from cpf.wire import CoordinationPacket
from vehicle_agent.cc_law import RK4_NODES, CCGains, cc_step
from vehicle_agent.neighbours import EstimatorSpec, NeighbourTable

PATH = ((1, 2), (2, 3))
RING5 = ((1, 2), (2, 3), (3, 4), (4, 5), (1, 5))
A1, A2, V_L, HZ = 1.0, 1.6, 0.5, 10.0


def _neighbours(edges, v):
    return tuple(sorted({j for i, j in edges if i == v} | {i for i, j in edges if j == v}))


def simulate_delayed_law(edges, estimator, d, K, gamma0, a1=A1, a2=A2, v_L=V_L, hz=HZ,
                         log_spread=False):
    """gamma (K + 1, N) of law (10) run by the implementation's parts: each vehicle's
    NeighbourTable (estimator, own history for ``symmetric``) and cc_step, every packet
    delivered d ticks after its stamp, links always up. No matrix.

    ``log_spread`` (v_L = 0 only): return instead log(max - min gamma) (K + 1,), the run
    renormalised whenever the spread falls below 1e-6: every gamma it holds (its own, the
    tables', the packets in flight) shifted by the mean and all of it scaled by 1/spread (the
    law is then linear and homogeneous and a uniform shift is invariant), so the spread can be
    followed over hundreds of decades past float64's rounding of the consensus value."""
    dt = 1.0 / hz
    ids = sorted({v for e in edges for v in e})
    spec = EstimatorSpec(estimator, v_L, dt)
    tables = [NeighbourTable(v, _neighbours(edges, v), dt / 2 + d * dt, spec) for v in ids]
    gains = CCGains(a1, a2)
    gamma, z = np.array(gamma0, dtype=float), np.zeros(len(ids))
    due = defaultdict(list)                     # tick -> packets delivered before it
    for v, g in zip(ids, gamma):                # the opening packets: gamma(0), v_L
        due[d].append(CoordinationPacket(v, 0, 0.0, float(g), v_L))
    out, log_scale, logs = [gamma.copy()], 0.0, [math.log(np.ptp(gamma))]
    for k in range(K):
        t = k * dt
        for p in due.pop(k, []):
            for tab in tables:
                if p.sender in tab.neighbours:
                    tab.accept(p)
        sums, counts = [], []
        for tab, g in zip(tables, gamma):
            tab.remember_own(t, float(g))
            s, n = tab.gamma_sums(t, tuple(f * dt for f in RK4_NODES))
            sums.append(s)
            counts.append(n)
        gd, gamma, z = cc_step(gamma, z, np.array(sums), np.array(counts, float), v_L, gains, dt)
        for v, g, r in zip(ids, gamma, gd):
            due[k + 1 + d].append(CoordinationPacket(v, k + 1, (k + 1) * dt, float(g), float(r)))
        scale = max(np.ptp(gamma), np.max(np.abs(z)), np.max(np.abs(gd)))
        if log_spread and 0 < scale < 1e-6:         # the spread, or an unseen mode's size
            c = float(gamma.mean())
            gamma, z = (gamma - c) / scale, z / scale
            for tab in tables:
                tab.last_gamma = {j: (g - c) / scale for j, g in tab.last_gamma.items()}
                tab.last_gamma_dot = {j: r / scale for j, r in tab.last_gamma_dot.items()}
                tab.own_gamma = {t_us: (g - c) / scale for t_us, g in tab.own_gamma.items()}
            for tick, packets in due.items():
                due[tick] = [dataclasses.replace(p, gamma=(p.gamma - c) / scale,
                                                 gamma_dot=p.gamma_dot / scale) for p in packets]
            log_scale += math.log(scale)
        out.append(gamma.copy())
        with np.errstate(divide="ignore"):        # a spread rounded to 0 is -inf, past the fit
            logs.append(np.log(np.ptp(gamma)) + log_scale if log_spread else 0.0)
    return np.array(logs) if log_spread else np.array(out)


def fitted_rate_per_s(signal, hz=HZ, window=(1e-20, 1e-90), log=False):
    """Exponential rate [1/s] of |signal| (decay > 0; ``log``: signal is already log|.|):
    least squares on the log of its upper envelope (max over the future, so oscillating modes
    are followed along their peaks) where it is between window[0] and window[1] of its start
    (for a growing one: its own peaks, over the last half)."""
    logs = np.asarray(signal, float) if log else np.log(np.abs(signal))
    env = np.maximum.accumulate(logs[::-1])[::-1]
    if logs[-1] > logs[0]:
        env = np.maximum.accumulate(logs)
        ticks = np.arange(logs.size // 2, logs.size)
    else:
        rel = env - env[0]
        ticks = np.flatnonzero((rel < math.log(window[0])) & (rel > math.log(window[1])))
    assert ticks.size > 100, "too few samples in the fit window"
    return -np.polyfit(ticks, env[ticks], 1)[0] * hz


def spread(gamma):
    return gamma.max(axis=1) - gamma.min(axis=1)


# ---- the model is the implementation's tick ------------------------------------------------

@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("d", [0, 1, 4])
def test_step_is_the_implementations_tick(estimator, d):
    """A random augmented state put into NeighbourTables (packets stamped t_{k-d}) and cc_step:
    the next gamma, z and the new packet's rate equal ``step``'s."""
    rng = np.random.default_rng(7 + d)
    model = delay_model(PATH, A1, A2, estimator, d, HZ, V_L)
    x = rng.normal(size=model.size)
    x[model.gamma_index(0)] += 40.0
    dt, k = 1.0 / HZ, 37
    t = k * dt
    spec = EstimatorSpec(estimator, V_L, dt)
    g_now = x[model.gamma_index(0)]
    g_old, r_old = x[model.gamma_index(d)], x[model.rate_index(d)]
    sums, counts = [], []
    for i, v in enumerate(model.ids):
        tab = NeighbourTable(v, _neighbours(PATH, v), dt / 2 + d * dt, spec)
        tab.remember_own(t - d * dt, float(g_old[i]))
        for j in tab.neighbours:
            jj = model.ids.index(j)
            tab.accept(CoordinationPacket(j, 1, t - d * dt, float(g_old[jj]), float(r_old[jj])))
        tab.remember_own(t, float(g_now[i]))
        s, n = tab.gamma_sums(t, tuple(f * dt for f in RK4_NODES))
        sums.append(s)
        counts.append(n)
    gd, gn, zn = cc_step(g_now, x[:model.n], np.array(sums), np.array(counts, float), V_L,
                         CCGains(A1, A2), dt)
    nxt = step(model, x)
    np.testing.assert_allclose(nxt[model.gamma_index(0)], gn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nxt[:model.n], zn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nxt[model.rate_index(0)], gd, rtol=0, atol=1e-12)
    if d:
        np.testing.assert_array_equal(nxt[model.gamma_index(1)], g_now)


def test_the_formation_direction_is_invariant_and_the_step_affine():
    model = delay_model(RING5, A1, A2, "symmetric", 3, HZ, V_L)
    A, s = tick_matrix(model), formation_direction(model)
    np.testing.assert_allclose(A @ s, s, atol=1e-13)
    x = np.random.default_rng(1).normal(size=model.size)
    b = step(model, np.zeros(model.size))
    np.testing.assert_allclose(step(model, x), A @ x + b, atol=1e-12)


# ---- the decay rate against simulations of the delayed law --------------------------------

START = 10.0 * np.random.default_rng(3).uniform(-1.0, 1.0, 5)      # every mode in it


@pytest.mark.parametrize("edges,estimator,delay_s", [
    (PATH, "symmetric", 0.0), (PATH, "symmetric", 0.5), (PATH, "symmetric", 3.0),
    (PATH, "reported_rate", 0.5), (PATH, "hold", 0.3), (PATH, "reference_rate", 3.0),
    (RING5, "reference_rate", 0.5), (RING5, "symmetric", 1.0), (RING5, "hold", 2.0),
    (RING5, "reported_rate", 0.3),
])
def test_decay_rate_is_the_simulated_one(edges, estimator, delay_s):
    """The delayed law run with v_L = 0 (then b = 0: the homogeneous part alone, so the spread
    can fall 200 decades and the slowest modes separate) decays at the certificate's rate
    to 3 % (fitted from 20 to 90 decades below the start). On the ring with reported_rate at 0.3 s the slowest mode
    (rho_all) is the formation's common speed, which the spread does not see: the spread
    decays at rho_coordination."""
    cert = delay_certificate(edges, A1, A2, estimator, delay_s, HZ, V_L, margin_search_s=0.0)
    assert cert.converges
    K = int(math.ceil(220.0 / cert.decay_rate_per_s * HZ))       # e^-220 of the start
    logs = simulate_delayed_law(edges, estimator, cert.delay_ticks, K, START[:len(cert.ids)],
                                v_L=0.0, log_spread=True)
    assert fitted_rate_per_s(logs, log=True) == pytest.approx(cert.decay_rate_per_s, rel=0.03)


def test_the_rate_does_not_depend_on_v_L():
    """At v_L = 0.5 (gamma ~ 100, so only ~25 decades before rounding) the same rate, to 5 %;
    and ``hold`` settles to its bias, not to 0."""
    for estimator, delay_s in (("symmetric", 1.0), ("reported_rate", 0.3)):
        cert = delay_certificate(PATH, A1, A2, estimator, delay_s, HZ, V_L, margin_search_s=0)
        K = int(math.ceil(28.0 / cert.decay_rate_per_s * HZ))
        gamma = simulate_delayed_law(PATH, estimator, cert.delay_ticks, K, START[:3])
        assert fitted_rate_per_s(spread(gamma), window=(1e-3, 1e-11)) == pytest.approx(
            cert.decay_rate_per_s, rel=0.05)
    gamma = simulate_delayed_law(PATH, "hold", 10, 600, START[:3])
    assert spread(gamma)[-1] > 0.05                                # biased, for good
    assert spread(gamma)[-1] == pytest.approx(spread(gamma)[-100], rel=1e-6)


def test_a_common_mode_the_spread_does_not_see_still_diverges():
    """Ring of 5, reported_rate at 0.4 s: rho_all > 1 from the formation's common speed while
    rho_coordination < 1; the fleet's mean gamma (v_L = 0: still at consensus) moves away,
    its steps growing at -ln(rho_all) hz, as simulated."""
    cert = delay_certificate(RING5, A1, A2, "reported_rate", 0.4, HZ, V_L, margin_search_s=0)
    assert cert.rho_coordination < 1.0 < cert.rho_all and not cert.converges
    assert cert.decay_rate_per_s == pytest.approx(-math.log(cert.rho_all) * HZ)
    gamma = simulate_delayed_law(RING5, "reported_rate", cert.delay_ticks, 4000, START, v_L=0.0)
    steps = np.diff(gamma.mean(axis=1))
    assert fitted_rate_per_s(steps) == pytest.approx(cert.decay_rate_per_s, rel=0.05)


def test_a_diverging_certificate_is_a_growing_simulation():
    cert = delay_certificate(PATH, A1, A2, "reported_rate", 1.0, HZ, V_L, margin_search_s=0.0)
    assert cert.decay_rate_per_s < 0 and not cert.converges
    gamma = simulate_delayed_law(PATH, "reported_rate", cert.delay_ticks, 2000, START[:3],
                                 v_L=0.0)
    assert fitted_rate_per_s(spread(gamma)) == pytest.approx(cert.decay_rate_per_s, rel=0.05)


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("d", [0, 3, 6, 9, 15])
def test_the_winding_test_agrees_with_the_eigenvalues(estimator, d):
    for edges in (PATH, RING5):
        model = delay_model(edges, A1, A2, estimator, d, HZ, V_L)
        assert reaches_one(model) == (spectral_radius(model) >= 1.0)
        assert spectral_radius(model) == pytest.approx(
            delay_certificate(edges, A1, A2, estimator, d / HZ, HZ, V_L, 0.0).rho_all, abs=1e-12)


# ---- the design note's table, the paper's graph ------------------------------------------

TABLE = [   # (graph, estimator, delay [s], converges) from controller.md
    (PATH, "reported_rate", 0.3, True), (RING5, "reported_rate", 0.3, True),
    (PATH, "reported_rate", 0.5, True), (RING5, "reported_rate", 0.5, False),
    (PATH, "reported_rate", 0.9, False), (RING5, "reported_rate", 0.9, False),
    (PATH, "reported_rate", 3.0, False), (RING5, "reported_rate", 3.0, False),
    (PATH, "reported_rate", 6.0, False),
    (PATH, "hold", 0.3, True), (PATH, "hold", 0.5, True), (PATH, "hold", 0.9, True),
    (PATH, "hold", 3.0, True), (RING5, "hold", 3.0, True),
    (PATH, "reference_rate", 0.3, True), (PATH, "reference_rate", 0.9, True),
    (PATH, "reference_rate", 3.0, True), (PATH, "reference_rate", 6.0, True),
    (RING5, "reference_rate", 6.0, True), (RING5, "reference_rate", 0.5, True),
]


@pytest.mark.parametrize("edges,estimator,delay_s,converges", TABLE)
def test_the_design_notes_table(edges, estimator, delay_s, converges):
    cert = delay_certificate(edges, A1, A2, estimator, delay_s, HZ, V_L, margin_search_s=0.0)
    assert cert.converges == converges
    assert (cert.decay_rate_per_s > 0) == converges


def test_reported_rate_margin_on_the_papers_graph_lies_between_half_and_one_second():
    cert = delay_certificate(PATH, A1, A2, "reported_rate", 0.5, HZ, V_L)
    assert cert.converges
    assert cert.delay_margin_ticks == 6 and cert.delay_margin_s == pytest.approx(0.6)
    assert 0.5 < cert.delay_margin_s <= 1.0
    assert delay_certificate(PATH, A1, A2, "reported_rate", 0.6, HZ, V_L,
                             margin_search_s=0.0).decay_rate_per_s < 0
    ring = delay_certificate(RING5, A1, A2, "reported_rate", 0.0, HZ, V_L, margin_search_s=1.0)
    assert ring.delay_margin_s == pytest.approx(0.4)       # the ring diverges at 0.5 s


@pytest.mark.parametrize("estimator", ["reference_rate", "symmetric"])
def test_no_margin_for_reference_rate_and_symmetric_up_to_the_search_bound(estimator):
    """On the paper's graph and gains neither reaches rho = 1 for any delay up to 10 s
    (reference_rate: none on an undirected graph; symmetric: none found up to the bound)."""
    cert = delay_certificate(PATH, A1, A2, estimator, 8.0, HZ, V_L, margin_search_s=10.0)
    assert cert.delay_margin_s is None and cert.delay_margin_ticks is None
    assert cert.margin_search_s == 10.0
    assert 0 < cert.decay_rate_per_s < 0.1         # slow at 8 s, but converging


def test_delay_rounds_up_to_whole_ticks_like_the_relay():
    assert delay_ticks_of(0.0, 10) == 0
    assert delay_ticks_of(0.5, 10) == 5
    assert delay_ticks_of(0.51, 10) == 6
    assert delay_certificate(PATH, A1, A2, "hold", 0.25, HZ, V_L,
                             margin_search_s=0).state_size == 3 * (2 * 3 + 3)


@pytest.mark.parametrize("kwargs,match", [
    ({"estimator": "telepathy"}, "estimator"),
    ({"a1": 0.0}, "a1"),
    ({"a2": -1.0}, "a2"),
    ({"delay_s": -0.1}, "delay"),
    ({"delay_s": float("nan")}, "delay"),
    ({"control_hz": 0.0}, "control_hz"),
    ({"v_L": float("inf")}, "v_L"),
])
def test_bad_inputs_name_the_key(kwargs, match):
    args = dict(edges=PATH, a1=A1, a2=A2, estimator="symmetric", delay_s=0.5, control_hz=HZ,
                v_L=V_L)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        delay_certificate(**args)


def test_a_disconnected_graph_is_refused():
    with pytest.raises(GraphError, match="disconnected"):
        delay_certificate(((1, 2), (3, 4)), A1, A2, "symmetric", 0.5, HZ, V_L)
