"""The report's text where the run does not certify eq. (5) (issue 22 item 5 (a)): T0 and
Lemma 4 read "not certified" with the reason, never a number or "holds"."""

import json
from pathlib import Path

from ground_station.report import render_markdown

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"


def _metrics(name: str) -> dict:
    m = json.loads((GOLDEN / name).read_text())
    m["report"] = {
        "alpha_measured": m["alpha_measured"], "T0_measured": m["T0_measured"],
        "connectivity_reason": m.get("connectivity_reason"),
        "lemma4_bound": m["lemma4_bound"], "lemma4_holds": m["lemma4_holds"],
        "decay_rate_measured": m["decay_rate_measured"],
        "decay_rate_guaranteed": m["decay_rate_guaranteed"], "decay_meets_guarantee": None,
        "ticks_in_series": 3000, "ticks_planned": 3000, "truncated": False,
        "recording": {"path": "run.mcap", "bytes": 1, "fleet": "sim", "started_unix": None,
                      "scenario_path": "s.yaml", "truncated": False, "messages_total": 0,
                      "messages_by_channel": {}, "invalid_messages": {},
                      "not_decoded_channels": {}},
        "link_events": {"delivered": 0, "dropped": 0, "dropped_by_reason": {},
                        "other_events": {}},
        "events": [], "notes": [], "vehicle_file": "sirene.yaml", "vehicle_file_source": "file",
    }
    return m


def test_a_vehicle_gone_for_good_reads_not_certified():
    md = render_markdown(_metrics("paper_out_of_range.json"))
    assert "- T0: not certified: T0 = 210.9 s is more than half of the run (300 s)" in md
    assert "- Lemma 4: not certified: T0 = 210.9 s" in md
    assert "HOLDS" not in md and "T0 = n/a" not in md


def test_the_papers_run_keeps_its_numbers():
    md = render_markdown(_metrics("paper.json"))
    assert "- T0 = 7.5 s (smallest T0 for which eq. (5) holds with α = α̂)" in md
    assert "HOLDS: exponential convergence is guaranteed" in md
