"""Issue 21's done-when for ``cpf launch``: a lockstep launch of a scenario over 30 s gives the
numbers of before the fleet step and the schedulers, to 1e-9: with Zenoh plants those of ``cpf
simulate`` at e5a499f (tests/data/golden/short30), with MAVLink vehicles (``--plant mavlink``:
states in float32 fields, so not simulate's to 1e-9) those of the same launch at 18d7d7c
(tests/data/golden/short30_mavlink).
A few scenarios here; every one of deploy/scenarios with ``CPF_GOLDEN_ALL=1`` (``make
golden-launch``: about a minute a scenario on two cores)."""

from __future__ import annotations

import json
import os

import pytest
import yaml

from .conftest import SCENARIOS, write_scenario
from .test_golden_metrics import GOLDEN, assert_metrics_equal

EVERY = os.environ.get("CPF_GOLDEN_ALL") == "1"
CASES = ([(p.stem, "zenoh") for p in sorted(SCENARIOS.glob("*.yaml"))]
         + [("paper", "mavlink")]) if EVERY else \
    [("paper", "zenoh"), ("paper_tdma", "zenoh"), ("paper", "mavlink")]


@pytest.mark.parametrize("base,plant", CASES, ids=[f"{b}-{p}" for b, p in CASES])
def test_lockstep_launch_gives_the_numbers_of_before(base, plant, tmp_path, launch):
    name = yaml.safe_load((SCENARIOS / f"{base}.yaml").read_text())["name"]
    sc = write_scenario(tmp_path, base, name, duration_s=30)
    run_ = launch(sc, f"{base}-{plant}", "--no-views", "--plant", plant)
    code = run_.wait(600)
    assert code == 0, run_.log()[-3000:]
    folder = "short30" if plant == "zenoh" else f"short30_{plant}"
    want = json.loads((GOLDEN / folder / f"{base}.json").read_text())
    assert_metrics_equal(run_.metrics(), want, f"{base} ({plant})")
