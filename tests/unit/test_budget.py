"""``cpf channel``: the link budget table, figure and the PER 10 % / 90 % ranges."""

import csv
import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cli import app
from cpf import acoustics as ch
from ground_station.budget import channel_main

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def test_budget_of_the_tdma_scenario(tmp_path):
    b, paths, has = channel_main(SCENARIOS / "paper_tdma.yaml", tmp_path)
    assert has and [p.name for p in paths] == ["link_budget.csv", "link_budget.json", "link_budget.png"]
    assert b.params.modulation == "bpsk" and b.params.bit_rate_bps == 256 and b.bits == 248
    rows = list(csv.DictReader(open(tmp_path / "link_budget.csv")))
    assert len(rows) == 400
    for row in rows[::50]:
        d = float(row["range_m"])
        assert float(row["snr_db"]) == pytest.approx(float(ch.snr_db(d, b.params)), rel=1e-5)
        assert float(row["snr_db"]) == pytest.approx(
            185.0 - float(row["transmission_loss_db"]) - float(row["noise_db"]), abs=1e-3)
    meta = json.loads((tmp_path / "link_budget.json").read_text())
    assert 0.099 < float(ch.packet_error_rate(meta["per10_range_m"], 248, b.params)) < 0.101
    assert 0.899 < float(ch.packet_error_rate(meta["per90_range_m"], 248, b.params)) < 0.901
    assert meta["per10_range_m"] < meta["per90_range_m"] < float(rows[-1]["range_m"])
    assert (tmp_path / "link_budget.png").stat().st_size > 20_000


def test_cli_prints_the_ranges_and_refuses_a_bad_channel(tmp_path):
    r = CliRunner().invoke(app, ["channel", str(SCENARIOS / "paper.yaml"), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0 and "no link.channel" in r.output and "PER 10 % at" in r.output
    sc = tmp_path / "bad.yaml"
    sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"),
                                  "link": {"model": "always", "channel": {"bandwidth_hz": 0}}}))
    r = CliRunner().invoke(app, ["channel", str(sc), "--out", str(tmp_path / "b")])
    assert r.exit_code == 2
