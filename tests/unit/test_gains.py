"""Gain certification (the analysis package) against the paper's numbers and identities, and
its rendering for `cpf gains` (ground_station/gains.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import cholesky, solve_triangular

from cpf.errors import ConfigError, GraphError
from cpf.graph import M_bar, laplacian
from analysis.certify import certify, mission_certificate
from analysis.eq14 import eq14, spectra
from analysis.graph_checks import link_subsets
from analysis.lemma4 import lemma4_bound, lemma4_rate
from analysis.lmi import lmi_best
from analysis.lpv import A_c, C_c, certified_rates, check_13, coordination_state
from ground_station.gains import certificate_dict, certificate_text
from vehicle_agent.cc_law import CCGains, cc_rates

PATH = ((1, 2), (2, 3))  # section V.B: vehicle 2 talks to 1 and 3


def _max_lmi_eig(A, X, lam):
    """lambda_max of R^-1 (A X + X A' + lam X) R^-T with X = R R' (independent of analysis.lpv)."""
    R = cholesky(X, lower=True)
    S = A @ X + X @ A.T + lam * X
    W = solve_triangular(R, solve_triangular(R, S, lower=True).T, lower=True)
    return np.linalg.eigvalsh(0.5 * (W + W.T))[-1]


def _satisfies_13(edges, a1, a2, X, lambda_c, lambda_d, tol=1e-9):
    ids = sorted({v for e in edges for v in e})
    P_c, P_dc = link_subsets(ids, edges)
    ok_c = all(_max_lmi_eig(A_c(laplacian(ids, p), a1, a2), X, lambda_c) <= tol for p in P_c)
    ok_d = all(_max_lmi_eig(A_c(laplacian(ids, p), a1, a2), X, -lambda_d) <= tol for p in P_dc)
    return ok_c and ok_d


# ----------------------------------------------------------------------------- graphs
def test_spectra_of_the_paper_path_graph():
    sp = spectra([1, 2, 3], PATH)
    assert sp.lam_c_max == pytest.approx(3.0, abs=1e-12)
    assert sp.lam_c_min == pytest.approx(1.0, abs=1e-12)
    assert sp.lam_d_max == pytest.approx(2.0, abs=1e-12)
    P_c, P_dc = link_subsets(sp.ids, sp.edges)
    assert P_c == (PATH,)
    assert set(P_dc) == {(), ((1, 2),), ((2, 3),)}


def test_spectra_of_the_triangle():
    # P_c: the triangle (sigma {3, 3}) and three 2-edge paths ({1, 3}); P_dc: single edges (2).
    sp = spectra(None, "1-2,2-3,1-3")
    assert (sp.lam_c_max, sp.lam_c_min, sp.lam_d_max) == pytest.approx((3, 1, 2), abs=1e-12)


def test_lemma1_spectrum_identity_on_random_subsets():
    rng = np.random.default_rng(0)
    ids = list(range(1, 6))
    all_edges = [(i, j) for i in ids for j in ids if i < j]
    Mb = M_bar(5)
    for _ in range(20):
        p = [e for e in all_edges if rng.random() < 0.5]
        L = laplacian(ids, p)
        ev_L = np.sort(np.linalg.eigvalsh(L))[1:]  # drop one zero
        assert np.allclose(np.sort(np.linalg.eigvalsh(Mb.T @ L @ Mb)), ev_L, atol=1e-12)


@pytest.mark.parametrize(
    "edges, ids, match",
    [
        ("1-2,3-4", None, "disconnected"),
        ("1-2,2-3", [1, 2, 3, 4], "disconnected"),
        ("1-2,2-5", [1, 2, 3], r"not in ids"),
        ([], None, "at least 2 vehicles"),
    ],
)
def test_unusable_graphs_are_refused(edges, ids, match):
    with pytest.raises(GraphError, match=match):
        certify(edges, 1.0, 1.6, ids=ids)


def test_the_lmis_over_every_subset_refuse_past_16_links_eq14_does_not():
    k7 = [(i, j) for i in range(1, 8) for j in range(i + 1, 8)]       # 21 links
    assert certify(k7, 1.0, 1.6).eq14.lambda_p > 0
    with pytest.raises(GraphError, match=r"21 links.*2\^21.*16"):
        certify(k7, 1.0, 1.6, lmi=True)


@pytest.mark.parametrize("a1, a2", [(0.0, 1.6), (1.0, -1.0), (float("nan"), 1.0)])
def test_non_positive_gains_are_refused(a1, a2):
    with pytest.raises(ConfigError, match="positive"):
        certify(PATH, a1, a2)
    with pytest.raises(ValueError):
        eq14(spectra(None, PATH), a1, a2)


@pytest.mark.parametrize("alpha", [1.0, -0.1, 1.5])
def test_alpha_outside_unit_interval_is_refused(alpha):
    with pytest.raises(ConfigError, match=r"alpha.*\[0, 1\)"):
        certify(PATH, 1.0, 1.6, alpha=alpha)


# ----------------------------------------------------------------------------- LPV model
def test_A_c_and_C_c_match_law_10_on_random_states():
    rng = np.random.default_rng(1)
    ids = [1, 2, 3, 4]
    all_edges = [(1, 2), (2, 3), (3, 4), (1, 4), (1, 3)]
    gains = CCGains(a1=0.7, a2=2.3)
    Mb = M_bar(4)
    for _ in range(25):
        p = [e for e in all_edges if rng.random() < 0.6]
        L = laplacian(ids, p)
        gamma, z = rng.normal(size=4) * 10, rng.normal(size=4)
        v_L = 0.5
        gamma_dot, z_dot = cc_rates(gamma, z, L @ gamma, v_L, gains)
        x_c = coordination_state(gamma, z)
        x_c_dot = np.concatenate([Mb.T @ gamma_dot, z_dot])
        assert np.allclose(A_c(L, gains.a1, gains.a2) @ x_c, x_c_dot, atol=1e-12)
        assert np.allclose(C_c(L, gains.a1) @ x_c, gamma_dot - v_L, atol=1e-12)


def test_A_c_with_per_vehicle_gains_matches_decentralised_law():
    rng = np.random.default_rng(2)
    ids = [1, 2, 3]
    L = laplacian(ids, PATH)
    a1, a2 = np.array([0.5, 1.0, 2.0]), np.array([1.0, 3.0, 0.2])
    gamma, z = rng.normal(size=3), rng.normal(size=3)
    gamma_dot = 0.3 + z - (L @ gamma) / a1
    z_dot = -(a1 + a2) * z + L @ gamma
    expected = np.concatenate([M_bar(3).T @ gamma_dot, z_dot])
    assert np.allclose(A_c(L, a1, a2) @ coordination_state(gamma, z), expected, atol=1e-12)


def test_A_c_spectrum_is_the_full_law_minus_the_consensus_mode():
    a1, a2 = 1.0, 1.6
    L = laplacian([1, 2, 3], PATH)
    full = np.block([[-L / a1, np.eye(3)], [L, -(a1 + a2) * np.eye(3)]])
    ev_full = np.sort_complex(np.linalg.eigvals(full))
    ev_c = np.sort_complex(np.r_[np.linalg.eigvals(A_c(L, a1, a2)), 0.0])
    assert np.allclose(ev_full, ev_c, atol=1e-10)


# ----------------------------------------------------------------------------- eq. (14)
def test_eq14_paper_numbers_a2_1_6():
    e = eq14(spectra(None, PATH), 1.0, 1.6)
    assert round(e.lambda_c, 4) == 0.9844
    assert round(e.lambda_d, 4) == 0.1170
    assert round(e.x, 3) == 0.622
    assert e.lambda_p == pytest.approx(0.75, abs=1e-12)
    assert e.valid
    # lambda_d of (14) is tight (the empty link set); X certifies a slightly larger lambda_c
    assert e.lambda_d_X == pytest.approx(e.lambda_d, rel=1e-9)
    assert e.lambda_c_X >= e.lambda_c
    X = np.diag([1, 1, e.x, e.x, e.x])
    assert _satisfies_13(PATH, 1.0, 1.6, X, e.lambda_c, e.lambda_d)
    assert round(lemma4_bound(e.lambda_c, e.lambda_d), 3) == 0.894
    assert round(lemma4_rate(e.lambda_c, e.lambda_d, 0.75), 3) == 0.158


def test_eq14_paper_numbers_a2_5():
    e = eq14(spectra(None, PATH), 1.0, 5.0)
    assert round(e.lambda_c, 3) == 0.825
    assert round(e.lambda_d, 4) == 0.0164
    assert e.valid


@pytest.mark.parametrize("a2, valid", [(1.0, False), (1.5, False), (1.575, False),
                                       (1.576, True), (1.6, True), (5.0, True)])
def test_eq14_is_a_valid_certificate_only_from_a2_1_576(a2, valid):
    e = eq14(spectra(None, PATH), 1.0, a2)
    assert e.valid is valid
    X = np.diag([1, 1, e.x, e.x, e.x])
    assert _satisfies_13(PATH, 1.0, a2, X, e.lambda_c, e.lambda_d) is valid


def test_eq14_undefined_when_2a1a2_below_lambda_p():
    e = eq14(spectra(None, PATH), 1.0, 0.3)  # 2 a1 a2 = 0.6 < lambda_p = 0.75
    assert not e.valid and np.isnan(e.x) and np.isnan(e.lambda_d)


# ----------------------------------------------------------------------------- LMIs (13)
@pytest.mark.parametrize("a2, lambda_c", [(1.0, 0.76), (1.6, 1.04), (5.0, 1.61)])
def test_lmi_full_X_certifies_lambda_d_near_zero(a2, lambda_c):
    r = lmi_best(None, PATH, 1.0, a2)
    assert r.full_X and r.verified
    assert round(r.lambda_c, 2) == lambda_c
    assert 0 < r.lambda_d < 1e-5
    assert np.all(np.linalg.eigvalsh(r.X) >= 1 - 1e-7)  # normalised X >= I
    assert _satisfies_13(PATH, 1.0, a2, r.X, r.lambda_c, r.lambda_d)
    assert check_13([1, 2, 3], PATH, 1.0, a2, r.X, r.lambda_c, r.lambda_d)
    # lambda_c cannot exceed -2 max Re sigma(A_c) of the connected graph
    abscissa = np.linalg.eigvals(A_c(laplacian([1, 2, 3], PATH), 1.0, a2)).real.max()
    assert r.lambda_c <= -2 * abscissa + 1e-12
    assert r.lambda_c >= -2 * abscissa * (1 - 1e-5)


@pytest.mark.parametrize("a2, lambda_c, lambda_d", [(1.5, 0.965, 0.129), (1.0, 0.761, 0.212)])
def test_lmi_block_X_below_the_eq14_threshold(a2, lambda_c, lambda_d):
    r = lmi_best(None, PATH, 1.0, a2, full_X=False)
    assert r.verified and not r.full_X
    assert r.lambda_c == pytest.approx(lambda_c, abs=1e-3)  # the controller note's numbers
    assert r.lambda_d == pytest.approx(lambda_d, abs=1e-3)
    assert np.allclose(r.X, np.diag([1, 1, r.x, r.x, r.x]))
    assert _satisfies_13(PATH, 1.0, a2, r.X, r.lambda_c, r.lambda_d)
    # x really is optimal: neighbours give a smaller Lemma 4 bound
    for f in (0.95, 1.05):
        lc, ld = certified_rates([1, 2, 3], PATH, 1.0, a2, np.diag([1, 1] + [r.x * f] * 3))
        assert lemma4_bound(lc, ld) < r.bound


@pytest.mark.parametrize("full_X", [True, False])
@pytest.mark.parametrize("a2", [1.6, 5.0])
def test_lmi_certifies_at_least_as_much_as_eq14(a2, full_X):
    e = eq14(spectra(None, PATH), 1.0, a2)
    r = lmi_best(None, PATH, 1.0, a2, full_X=full_X)
    assert r.bound >= lemma4_bound(e.lambda_c, e.lambda_d) - 1e-6


def test_lmi_on_a_four_cycle_is_verified():
    edges = ((1, 2), (2, 3), (3, 4), (1, 4))
    r = lmi_best(None, edges, 1.0, 1.6)
    e = eq14(spectra(None, edges), 1.0, 1.6)
    assert r.verified and not e.valid  # (14) fails here, the LMIs do not
    assert _satisfies_13(edges, 1.0, 1.6, r.X, r.lambda_c, r.lambda_d)


# ----------------------------------------------------------------------------- certificate
def test_certificate_text_and_dict_for_the_paper_case():
    c = certify("1-2,2-3", 1.0, 1.6, alpha=0.75)
    text = certificate_text(c)
    assert "lambda_c = 0.984" in text
    assert "lambda_d = 0.117" in text
    assert "Lemma 4 holds: alpha = 0.75 < 0.894" in text
    d = json.loads(json.dumps(certificate_dict(c), allow_nan=False))
    assert set(d) == {"ids", "edges", "a1", "a2", "spectra", "subsets", "eq14", "alpha",
                      "lemma4_eq14", "lmi", "lemma4_lmi", "verdict", "outcome"}
    assert d["outcome"] == "eq. (14): covers every link subset (2^2)"
    assert "outcome: eq. (14): covers every link subset (2^2)" in text
    assert d["verdict"]["certificate"] == "eq14" and d["verdict"]["holds"] is True
    assert d["edges"] == [[1, 2], [2, 3]]
    assert d["subsets"] == {"connected": 1, "disconnected": 3}
    assert d["eq14"]["valid"] is True
    assert d["lemma4_eq14"]["holds"] is True
    assert d["lemma4_eq14"]["rate_V"] == pytest.approx(
        0.25 * d["eq14"]["lambda_c"] - 0.75 * d["eq14"]["lambda_d"], rel=1e-12)
    assert d["lmi"] is None and d["lemma4_lmi"] is None


def test_certificate_alpha_above_the_bound_fails():
    c = certify(PATH, 1.0, 1.6, alpha=0.95)
    assert not c.lemma4_eq14.holds
    assert "Lemma 4 fails: alpha = 0.95 >= 0.894" in certificate_text(c)


def test_certificate_lmi_rescues_gains_eq14_cannot_certify():
    c = certify(PATH, 1.0, 1.0, alpha=0.75, lmi=True)
    assert not c.eq14.valid and not c.lemma4_eq14.holds
    assert c.lmi.verified and c.lemma4_lmi.holds
    d = json.loads(json.dumps(certificate_dict(c), allow_nan=False))
    assert d["lmi"]["full_X"] is True and len(d["lmi"]["X"]) == 5
    assert d["lemma4_eq14"]["lemma4_bound"] is None  # no valid certificate: no bound
    assert d["lmi"]["lemma4_bound"] >= 0.999
    assert "no certificate: (13) fails" in certificate_text(c)
    assert d["verdict"]["certificate"] == "lmi" and d["verdict"]["holds"] is True


def test_a_numerically_meaningless_eq14_certificate_is_no_certificate():
    """Two vehicles, a1 = 1, a2 = 0.5: 2 a1 a2 - lambda_p is rounding noise, x ~ 9e15."""
    cert = certify("1-2", 1.0, 0.5, alpha=0.75)
    assert not cert.eq14.valid and "numerically singular" in cert.eq14.why
    v = cert.verdict
    assert v.certificate is None and v.holds is None and v.lambda_c is None
    assert v.lemma4_bound is None
    d = certificate_dict(cert)["verdict"]
    assert d["certificate"] is None and d["holds"] is None and "no certificate" in d["text"]
    assert certificate_dict(cert)["eq14"]["lemma4_bound"] is None
    assert "n/a (no certificate)" in certificate_text(cert)


def test_one_verdict_backed_by_the_lmis_when_eq14_gives_none():
    """Path graph, a2 = 0.5: eq. (14) is not valid, the LMIs certify with a bound near 1;
    the mission's certificate (what metrics and reports use) is the LMIs'."""
    plain = certify("1-2,2-3", 1.0, 0.5, alpha=0.75)
    assert not plain.eq14.valid and plain.verdict.certificate is None
    cert = mission_certificate("1-2,2-3", 1.0, 0.5)
    v = cert.verdict
    assert v.certificate == "lmi" and lemma4_bound(v.lambda_c, v.lambda_d) > 0.99
    assert (v.lambda_c, v.lambda_d) == (cert.lmi.lambda_c, cert.lmi.lambda_d)
    assert v.lemma4_bound == lemma4_bound(v.lambda_c, v.lambda_d) and v.holds is None
    paper = mission_certificate("1-2,2-3", 1.0, 1.6)
    assert paper.verdict.certificate == "eq14" and paper.lmi is None  # no SDP when (14) suffices
    assert (paper.verdict.lambda_c, paper.verdict.lambda_d) == (paper.eq14.lambda_c,
                                                                 paper.eq14.lambda_d)
