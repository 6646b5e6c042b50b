"""Outage runs, intervals and periods (analysis/outages.py): one search for every caller."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.outages import (outage_intervals, outage_period_ticks, outage_runs, true_intervals,
                              true_runs)
from tests.unit.test_metrics import DT, make_series


@pytest.fixture(scope="module")
def series():
    return make_series()


def test_outage_intervals_are_merged_runs():
    t = np.arange(10) * DT
    connected = np.array([0, 0, 1, 1, 0, 1, 1, 0, 0, 0], dtype=bool)
    got = outage_intervals(t, connected, DT)
    np.testing.assert_allclose(got, [(0.0, 0.2), (0.4, 0.5), (0.7, 1.0)], atol=1e-12)
    assert outage_intervals(t, np.ones(10, dtype=bool), DT) == []
    assert outage_intervals(t[:0], connected[:0], DT) == []
    np.testing.assert_array_equal(outage_runs((~connected).astype(int)), [[0, 2], [4, 5], [7, 10]])
    np.testing.assert_allclose(true_intervals(t, connected, DT), [(0.2, 0.4), (0.5, 0.7)], atol=1e-12)


def test_paper_pattern_has_one_interval_per_period(series):
    got = outage_intervals(series.t_s, series.connected, DT)
    assert len(got) == 20  # 200 s, one 7.5 s outage every 10 s
    for m, (a, b) in enumerate(got):
        assert a == pytest.approx(10.0 * m) and b == pytest.approx(10.0 * m + 7.5)
    assert outage_period_ticks(series.connected) == 100


def test_runs_match_a_direct_scan():
    rng = np.random.default_rng(3)
    for _ in range(50):
        mask = rng.random(int(rng.integers(0, 60))) < rng.uniform(0.1, 0.9)
        direct, start = [], None
        for k, m in enumerate(list(mask) + [False]):
            if m and start is None:
                start = k
            elif not m and start is not None:
                direct.append([start, k])
                start = None
        np.testing.assert_array_equal(true_runs(mask).reshape(-1, 2), np.reshape(direct, (-1, 2)))


@pytest.mark.parametrize("connected, period", [
    ([1, 0, 0, 1, 0, 0, 1, 0, 0], 3),          # onsets 1, 4, 7
    ([0, 1, 1, 0, 1, 1, 1, 0], 4),             # onsets 0, 3, 7: spacings 3, 4 agree within a tick
    ([0, 1, 0, 1, 1, 1, 1, 0], None),          # spacings 2, 5
    ([1, 1, 0, 0, 1], None),                   # one onset
    ([], None),
])
def test_outage_period(connected, period):
    assert outage_period_ticks(np.array(connected, dtype=bool)) == period


def test_bad_signals_are_refused():
    with pytest.raises(ValueError, match="chi"):
        outage_runs(np.array([0, 2, 1]))
    with pytest.raises(ValueError, match="1-D"):
        true_runs(np.zeros((2, 2), dtype=bool))
