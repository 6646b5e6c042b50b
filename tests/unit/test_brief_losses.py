"""analysis.connectivity.brief_losses (issue 22 item 5 (a)): T0 of eq. (5) only where the run
backs it; "not certified" with the reason where the graph is (almost) never connected."""

import numpy as np
import pytest

from analysis.connectivity import CERTIFIED_T0_FRACTION, brief_losses, smallest_T0

DT = 0.1


def test_the_papers_outage_is_certified():
    chi = np.tile(np.r_[np.zeros(25), np.ones(75)], 40).astype(int)     # 75 % of every 10 s
    b = brief_losses(chi, DT)
    assert b.certified and b.reason is None
    assert b.alpha_hat == pytest.approx(0.75) and b.T0_s == pytest.approx(7.5, abs=1e-9)


def test_never_connected_is_not_a_T0_of_zero():
    b = brief_losses(np.ones(400, dtype=int), DT)
    assert smallest_T0(np.ones(400, dtype=int), DT, 1.0) == 0.0        # what was reported
    assert b.alpha_hat == 1.0 and b.T0_s is None and not b.certified
    assert b.reason.startswith("not certified: the graph was never connected")


@pytest.mark.parametrize("connected_ticks", [1, 3])
def test_almost_never_connected_is_not_certified(connected_ticks):
    """A few connected ticks in 400: alpha_hat rounds to 1 and T0 would be about the longest
    outage, more than half the run."""
    chi = np.ones(400, dtype=int)
    chi[200:200 + connected_ticks] = 0
    b = brief_losses(chi, DT)
    T0 = smallest_T0(chi, DT, b.alpha_hat)
    assert T0 > CERTIFIED_T0_FRACTION * 40.0
    assert round(b.alpha_hat, 2) == 0.99 or round(b.alpha_hat, 2) == 1.0
    assert b.T0_s is None and "more than half of the run (40 s)" in b.reason


def test_bernoulli_like_losses_over_a_long_run_are_certified():
    """Connected one tick in 16 (50 % loss per direction, both links): alpha_hat 0.94 but
    losses are brief: certified, T0 a few seconds."""
    rng = np.random.default_rng(0)
    chi = (rng.random(4000) > 1 / 16).astype(int)
    b = brief_losses(chi, DT)
    assert b.certified and 0.9 < b.alpha_hat < 0.97 and 0 < b.T0_s < 40.0
