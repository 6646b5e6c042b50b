"""Lemma 4 on law (10): exact simulation over outage schedules with brief connectivity losses.

The paper's 3-vehicle path graph 1-2-3, a1 = 1, a2 = 1.6, certificate X = diag(I, x I) from
eq. (14). Schedules are piecewise constant in p; on each segment law (10) is linear, so the
state (gamma, z, 1) is advanced exactly by expm. The brief-loss constants (alpha, T0) of (5)
are computed exactly (Fractions) from the segment list.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import eigh, expm

from cpf.graph import M_bar, laplacian
from analysis.eq14 import eq14, spectra
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.lpv import A_c, coordination_state
from vehicle_agent.cc_law import CCGains, cc_rates

IDS = (1, 2, 3)
GAINS = CCGains(a1=1.0, a2=1.6)
V_L = 0.5  # [1/s]
H = Fraction(1, 8)  # [s] sample period; every segment lasts a whole number of samples
LINKS = {"up": ((1, 2), (2, 3)), "none": (), "12": ((1, 2),), "23": ((2, 3),)}
DOWN = ("none", "12", "23")  # the disconnected link subsets P_dc

EQ14 = eq14(spectra(IDS, LINKS["up"]), GAINS.a1, GAINS.a2)
LAMBDA_C, LAMBDA_D = EQ14.lambda_c, EQ14.lambda_d
BOUND = lemma4_bound(LAMBDA_C, LAMBDA_D)  # 0.894
X = np.diag(np.r_[1.0, 1.0, EQ14.x, EQ14.x, EQ14.x])
X_INV = np.linalg.inv(X)


def law10_matrix(links) -> np.ndarray:
    """F (7, 7) with d/dt (gamma, z, 1) = F (gamma, z, 1), built column by column from cc_rates."""
    L = laplacian(IDS, links)
    F = np.zeros((7, 7))
    for k in range(7):
        s = np.eye(7)[k]
        gamma, z = s[:3], s[3:6]
        gamma_dot, z_dot = cc_rates(gamma, z, L @ gamma, V_L * s[6], GAINS)  # linear in (s, 1)
        F[:6, k] = np.r_[gamma_dot, z_dot]
    return F


def step_matrices(h: float) -> dict[str, np.ndarray]:
    return {kind: expm(law10_matrix(links) * h) for kind, links in LINKS.items()}


PHI = step_matrices(float(H))


def V(s: np.ndarray) -> float:
    x_c = coordination_state(s[:3], s[3:6])
    return float(x_c @ X_INV @ x_c)


def loss_constants(segments: list[tuple[str, Fraction]]) -> tuple[Fraction, Fraction | None]:
    """(alpha, T0) of (5) over the schedule's span, exactly.

    alpha = T_p(0, T) / T (the realised loss rate); T0 = max over tau <= t of
    (T_p(tau, t) - alpha (t - tau)) / (1 - alpha), the max of the piecewise-linear
    f(t) - f(tau), f(s) = T_p(0, s) - alpha s, taken over segment ends. T0 is None if
    the links are never up (alpha = 1).
    """
    total = sum((d for _, d in segments), Fraction(0))
    down = sum((d for k, d in segments if k in DOWN), Fraction(0))
    alpha = down / total
    f, f_min, worst = Fraction(0), Fraction(0), Fraction(0)
    for kind, d in segments:
        f += (d if kind in DOWN else 0) - alpha * d
        f_min, worst = min(f_min, f), max(worst, f - f_min)
    return alpha, (worst / (1 - alpha) if alpha < 1 else None)


def simulate(s0: np.ndarray, segments) -> list[tuple[Fraction, Fraction, np.ndarray]]:
    """[(t, T_p(0, t), state)] at every sample, law (10) integrated exactly."""
    out, s, t, Tp = [(Fraction(0), Fraction(0), s0)], s0, Fraction(0), Fraction(0)
    for kind, d in segments:
        for _ in range(int(d / H)):
            s, t = PHI[kind] @ s, t + H
            Tp += H if kind in DOWN else 0
            out.append((t, Tp, s))
    return out


def worst_start(kind: str) -> np.ndarray:
    """(gamma, z) where V grows fastest (decays slowest) under link set ``kind``.

    dV/dt = y'(A X + X A')y with x_c = X y: the top generalised eigenvector of (A X + X A', X).
    """
    A = A_c(laplacian(IDS, LINKS[kind]), GAINS.a1, GAINS.a2)
    y = eigh(A @ X + X @ A.T, X)[1][:, -1]
    x_c = X @ y
    return np.r_[M_bar(3) @ x_c[:2], x_c[2:]]


WORST = {kind: worst_start(kind) for kind in LINKS}

segment = st.tuples(  # (link set, duration [s] in quarter seconds); links up 2/5 of segments
    st.sampled_from(("up", "up") + DOWN), st.integers(1, 24).map(lambda k: Fraction(k, 4))
)
random_state = st.lists(st.floats(-10, 10, allow_nan=False), min_size=6, max_size=6)
adversarial = st.tuples(st.floats(0.1, 10), st.floats(-100, 100))  # scale, common gamma shift


@settings(max_examples=200, deadline=None)
@given(segments=st.lists(segment, min_size=2, max_size=16),
       start=st.one_of(random_state, adversarial))
def test_V_decays_as_lemma4_says(segments, start):
    alpha, T0 = loss_constants(segments)
    assume(alpha < BOUND)  # only schedules that Lemma 4 covers
    if len(start) == 2:  # worst direction for the first segment, scaled, consensus-shifted
        scale, shift = start
        s0 = np.r_[scale * WORST[segments[0][0]] + shift * np.r_[1, 1, 1, 0, 0, 0], 1.0]
    else:
        s0 = np.r_[np.asarray(start), 1.0]
    V0 = V(s0)
    assume(V0 > 1e-12)
    a = float(alpha)
    lam = lemma4_rate(LAMBDA_C, LAMBDA_D, a)
    assert lam > 0
    for t, Tp, s in simulate(s0, segments):
        t, Tp = float(t), float(Tp)
        # proof of Lemma 4, before (5) is used, then the statement with (alpha, T0)
        direct = V0 * math.exp(-LAMBDA_C * (t - Tp) + LAMBDA_D * Tp)
        lemma4 = V0 * math.exp(-lam * t) * math.exp((1 - a) * (LAMBDA_C + LAMBDA_D) * float(T0))
        assert V(s) <= direct * (1 + 1e-9)
        assert V(s) <= lemma4 * (1 + 1e-9)
        assert direct <= lemma4 * (1 + 1e-9)


def test_loss_constants_of_the_paper_outage():
    period_down_first = [("none", Fraction(15, 2)), ("up", Fraction(5, 2))]
    period_up_first = [("up", Fraction(5, 2)), ("none", Fraction(15, 2))]
    for period in (period_down_first, period_up_first):
        assert loss_constants(period * 10) == (Fraction(3, 4), Fraction(15, 2))
    assert loss_constants([("up", Fraction(1)), ("12", Fraction(1))]) == (Fraction(1, 2), 1)


def _paper_run(up_first: bool):
    """gamma(0) = (10, 0, -10), z(0) = 0; both links down 7.5 s of every 10 s, for 100 s."""
    period = [("up", Fraction(5, 2)), ("none", Fraction(15, 2))]
    if not up_first:
        period = period[::-1]
    s0 = np.r_[10.0, 0.0, -10.0, 0.0, 0.0, 0.0, 1.0]
    return {float(t): (Tp, s) for t, Tp, s in simulate(s0, period * 10)}


def test_paper_outage_links_up_first_reproduces_the_controller_note():
    run = _paper_run(up_first=True)
    d50, d100 = (abs(run[t][1][0] - run[t][1][1]) for t in (50.0, 100.0))
    assert round(d50, 4) == 0.0125  # 1.2521e-2
    assert round(d100, 6) == 0.000016  # 1.568e-5
    # the other phase does not reproduce it: 1.057e-2, 1.324e-5
    other = _paper_run(up_first=False)
    assert round(abs(other[50.0][1][0] - other[50.0][1][1]), 4) == 0.0106
    assert round(abs(other[100.0][1][0] - other[100.0][1][1]), 6) == 0.000013


def test_paper_outage_decay_rate_beats_lemma4():
    lam = lemma4_rate(LAMBDA_C, LAMBDA_D, 0.75)
    assert round(lam / 2, 3) == 0.079
    for up_first in (True, False):
        run = _paper_run(up_first)
        x0 = np.linalg.norm(coordination_state(run[0.0][1][:3], run[0.0][1][3:6]))
        x100 = np.linalg.norm(coordination_state(run[100.0][1][:3], run[100.0][1][3:6]))
        rate = -math.log(x100 / x0) / 100.0
        assert rate >= lam / 2
        assert round(rate, 3) == 0.134  # controller note: 0.134/s
        # and V stays under the Lemma 4 envelope with the paper's alpha = 0.75, T0 = 7.5 s
        V0 = V(run[0.0][1])
        for t, (_, s) in run.items():
            assert V(s) <= V0 * math.exp(-lam * t) * math.exp(0.25 * (LAMBDA_C + LAMBDA_D) * 7.5)
        # gamma_dot -> v_L: the formation moves at the reference rate
        s = run[100.0][1]
        gamma_dot, _ = cc_rates(s[:3], s[3:6], laplacian(IDS, LINKS["up"]) @ s[:3], V_L, GAINS)
        assert np.allclose(gamma_dot, V_L, atol=1e-4)
