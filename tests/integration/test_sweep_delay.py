"""Measured decay against the delay certificate (analysis.delay_certificate) on the paper's
graph and gains with links always up: the runs of a delay x estimator sweep (each run as a
sweep worker runs it, mission.sweep.runner) decay at the certificate's rate within a stated
factor, and stop converging where its margin says, within one control tick; the report's
panel (b) draws both from the dataset."""

from __future__ import annotations

import pytest
import yaml

from analysis.delay_certificate import delay_certificate
from mission.sweep.dataset import open_results, read_rows, write_part
from mission.sweep.engine import base_numbers, make_chunks
from mission.sweep.report import CERTIFICATE_CACHE, write_report
from mission.sweep.runner import run_chunk
from mission.sweep.spec import load_sweep

from .conftest import SCENARIOS

FACTOR = 1.1            # measured decay within [1/FACTOR, FACTOR] x the certificate's
DT_S = 0.1              # the paper's control period


@pytest.fixture(scope="module")
def delay_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("delay")
    path = tmp / "delay.yaml"
    path.write_text(yaml.safe_dump({
        "scenario": str(SCENARIOS / "paper_noloss.yaml"),
        "vary": {"coordination.estimator": ["symmetric", "reported_rate"],
                 "link.delay.fixed_s": [0.0, 0.4, 0.7, 1.0, 2.0], "duration_s": [60]},
        "seeds": 1}, sort_keys=False))
    spec = load_sweep(path)
    out = tmp / "out"
    open_results(out, {"digest": spec.digest, "sweep": str(path), "keys": list(spec.keys),
                       "points": len(spec.points), "seeds": 1, "runs": spec.n_runs,
                       "base": base_numbers(spec)})
    for chunk in make_chunks(spec, spec.runs(), 5):
        write_part(out, run_chunk(chunk))
    return spec, out


def _cert(est: str, delay_s: float):
    return delay_certificate([(1, 2), (2, 3)], 1.0, 1.6, est, delay_s, 10.0, 0.5,
                             margin_search_s=2.0)


def test_measured_decay_follows_the_delay_certificate(delay_sweep):
    _, out = delay_sweep
    rows = read_rows(out)
    assert len(rows) == 10
    checked = 0
    for r in rows:
        est, d = r["vary.coordination.estimator"], r["vary.link.delay.fixed_s"]
        cert = _cert(est, d)
        if cert.decay_rate_per_s > 0:
            assert r["status"] == "ok", r
            ratio = r["decay_rate_per_s"] / cert.decay_rate_per_s
            assert 1 / FACTOR <= ratio <= FACTOR, (est, d, r["decay_rate_per_s"], cert.decay_rate_per_s)
            checked += 1
        else:           # the certificate says it grows: it diverged, or its error grew
            assert r["status"] == "diverged" or r["decay_rate_per_s"] < 0, (est, d, r)
    assert checked >= 6


def test_divergence_where_the_margin_says_within_one_tick(delay_sweep):
    _, out = delay_sweep
    margin = _cert("reported_rate", 0.0).delay_margin_s
    assert margin is not None and 0.5 <= margin <= 1.0          # the paper: 0.5 s converges, 1 s not
    assert _cert("symmetric", 0.0).delay_margin_s is None        # none found up to 2 s
    for r in read_rows(out):
        if r["vary.coordination.estimator"] != "reported_rate":
            continue
        d = r["vary.link.delay.fixed_s"]
        grew = r["status"] == "diverged" or r["decay_rate_per_s"] < 0
        if d <= margin - DT_S - 1e-9:
            assert not grew, r
        elif d >= margin + DT_S - 1e-9:
            assert grew, r


def test_panel_b_from_the_dataset(delay_sweep):
    _, out = delay_sweep
    paths = write_report(out)
    assert (out / "summary.png").stat().st_size > 10_000 and (out / "delay_sweep.png").exists()
    assert (out / CERTIFICATE_CACHE).exists()
    assert any(p.name == "summary.md" for p in paths)
