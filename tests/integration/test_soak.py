"""``make soak`` on a one-minute mission: the report and its figure are written from a real
realtime run (the 2 h soak itself is run by hand only)."""

from __future__ import annotations

from tests.bench.soak import run_soak

from .conftest import SCENARIOS


def test_short_soak_writes_the_report_and_the_figure(tmp_path):
    out = tmp_path / "SOAK.md"
    r = run_soak(SCENARIOS / "paper.yaml", mission_s=60, time_scale=20, sample_s=0.5, out=out,
                 work=tmp_path / "work")
    names = {row["process"] for row in r["rows"]}
    assert names == {"router", "netem", "recorder", "plant-1", "plant-2", "plant-3",
                     "agent-1", "agent-2", "agent-3"}
    for row in r["rows"]:                   # every process was sampled while it ran
        assert 5.0 < row["rss_warm_mib"] <= row["rss_max_mib"] < 4096, row
        assert row["cpu_mean"] >= 0.0
    assert sum(r["recorder_drops"].values()) == 0, r["recorder_drops"]
    assert set(r["agent_overruns"]) == {1, 2, 3} and min(r["agent_overruns"].values()) >= 0
    text = out.read_text()
    assert text.count("\n| agent-") == 3 and "Recorder drops: 0" in text
    assert (tmp_path / "soak.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
