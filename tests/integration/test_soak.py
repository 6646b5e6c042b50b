"""``make soak`` on a one-minute mission: the report and its figure are written from a real
realtime run (the 2 h soak itself is run by hand only)."""

from __future__ import annotations

from tests.bench.soak import run_soak, shared_stalls

from .conftest import SCENARIOS


def test_short_soak_writes_the_report_and_the_figure(tmp_path):
    out = tmp_path / "SOAK.md"
    r = run_soak(SCENARIOS / "paper.yaml", mission_s=60, time_scale=20, sample_s=0.5, out=out,
                 work=tmp_path / "work", rt_priority=10)
    names = {row["process"] for row in r["rows"]}
    assert names == {"router", "netem", "recorder", "plant-1", "plant-2", "plant-3",
                     "agent-1", "agent-2", "agent-3"}
    for row in r["rows"]:                   # every process was sampled while it ran
        assert 5.0 < row["rss_warm_mib"] <= row["rss_max_mib"] < 4096, row
        assert row["cpu_mean"] >= 0.0
    assert sum(r["recorder_drops"].values()) == 0, r["recorder_drops"]
    assert set(r["agent_overruns"]) == {1, 2, 3} and min(r["agent_overruns"].values()) >= 0
    # the ticks named are the overruns counted, tick by tick
    assert {v: len(t) for v, t in r["overrun_ticks"].items()} == r["agent_overruns"]
    assert 0 <= r["shared_stalls"] <= r["agent_overruns"][1]
    text = out.read_text()
    assert "SCHED_FIFO at priority 10" in text
    assert text.count("\n| agent-") == 3 and "Recorder drops: 0" in text
    assert (tmp_path / "soak.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_shared_stalls_counts_overruns_every_agent_had_at_once():
    ticks = {1: [5, 100, 200], 2: [6, 100, 300], 3: [4, 102, 200]}
    assert shared_stalls(ticks, window=3) == 2          # 5 (4..6) and 100 (100, 102); not 200
    assert shared_stalls(ticks, window=0) == 0
    assert shared_stalls({1: [3]}) == 0
