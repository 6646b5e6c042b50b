"""The delay certificate (analysis/delay_certificate.py) against the real in-process mission:
``mission.simulate.run_mission`` on deploy/scenarios/paper.yaml with links always up and every
packet delayed by a fixed time (the plant, the PF law, the wire packet with its float32 rate,
the relay's delay, the agents' NeighbourTables: everything but the matrix).

- Measured decay: the coordination error ||theta|| = ||gamma - mean gamma|| fitted along its
  peaks from 1e-1 to 1e-6 of its start (above the float32 rate's floor near 1e-9). The
  certificate is the asymptotic rate of the slowest mode; a short mission from the paper's
  start also sees faster modes, so the measured decay lies in [0.98, 1.5] x the certificate's
  (the metrics' own fit from t = 0, ``decay_rate_measured``, in [0.98, 2] x).
- Divergence where the margin says (reported_rate: 6 ticks = 0.6 s): one tick below it the
  mission converges; at it the error grows; one tick past it the mission leaves its envelope.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.delay_certificate import delay_certificate
from analysis.metrics import decay_rate, disagreement_norm
from cpf.scenario import load_scenario
from mission.simulate import MissionSetup, run_mission

from .conftest import write_scenario

PAPER = ((1, 2), (2, 3))


def _mission(tmp_path, estimator: str, delay_s: float, duration_s: float):
    path = write_scenario(tmp_path, "paper", f"{estimator}-{delay_s}", duration_s=duration_s,
                          coordination={"v_L": 0.5, "a1": 1.0, "a2": 1.6, "estimator": estimator},
                          link={"model": "always", "delay": {"fixed_s": delay_s}})
    return run_mission(MissionSetup.build(load_scenario(path)))


def _peak_fit_per_s(err: np.ndarray, hz: float = 10.0, window=(1e-1, 1e-6)) -> float:
    """Decay rate [1/s] of err along its upper envelope where it is within ``window`` of its
    start."""
    logs = np.log(err)
    env = np.maximum.accumulate(logs[::-1])[::-1]
    rel = env - env[0]
    ticks = np.flatnonzero((rel < math.log(window[0])) & (rel > math.log(window[1])))
    assert ticks.size > 100
    return float(-np.polyfit(ticks, env[ticks], 1)[0] * hz)


@pytest.mark.parametrize("estimator,delay_s,duration_s", [
    ("symmetric", 0.0, 40.0), ("symmetric", 1.0, 60.0), ("symmetric", 3.0, 120.0),
    ("reference_rate", 2.0, 80.0), ("reported_rate", 0.5, 100.0),
])
def test_measured_decay_follows_the_certificate(tmp_path, estimator, delay_s, duration_s):
    cert = delay_certificate(PAPER, 1.0, 1.6, estimator, delay_s, 10.0, 0.5, margin_search_s=0)
    out = _mission(tmp_path, estimator, delay_s, duration_s)
    assert out.diverged is None and cert.converges
    err = disagreement_norm(np.asarray(out.series.gamma))
    measured = _peak_fit_per_s(err)
    assert 0.98 * cert.decay_rate_per_s <= measured <= 1.5 * cert.decay_rate_per_s
    from_t0 = decay_rate(err, np.asarray(out.series.t_s))
    assert 0.98 * cert.decay_rate_per_s <= from_t0 <= 2.0 * cert.decay_rate_per_s


def test_divergence_where_the_margin_says(tmp_path):
    cert = delay_certificate(PAPER, 1.0, 1.6, "reported_rate", 0.0, 10.0, 0.5)
    assert cert.delay_margin_ticks == 6
    below = _mission(tmp_path, "reported_rate", 0.5, 100.0)          # margin - 1 tick
    assert below.diverged is None
    err = disagreement_norm(np.asarray(below.series.gamma))
    assert err[-1] < 1e-5 * err[0]
    at = _mission(tmp_path, "reported_rate", 0.6, 120.0)             # the margin
    err = disagreement_norm(np.asarray(at.series.gamma))
    peaks = np.maximum.accumulate(np.log(err[len(err) // 2:]))       # last half, growing
    growth = float(np.polyfit(np.arange(peaks.size), peaks, 1)[0] * 10.0)
    at_cert = delay_certificate(PAPER, 1.0, 1.6, "reported_rate", 0.6, 10.0, 0.5, 0.0)
    assert err[-1] > err[len(err) // 2] and 0.5 < growth / -at_cert.decay_rate_per_s < 2.0
    past = _mission(tmp_path, "reported_rate", 0.7, 60.0)            # margin + 1 tick
    assert past.diverged is not None and "gamma" in past.diverged.what
