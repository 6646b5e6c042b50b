"""Ten vehicles as 23 processes (router, netem, recorder, 10 plants, 10 agents) in lockstep give
``cpf simulate``'s metrics to 1e-9 (issue 27). How long the launch took beside its mission part
is reported (printed), not asserted: benchmarks assert speed, tests behaviour."""

from __future__ import annotations

import time

from .conftest import write_scenario
from .test_distributed import _assert_close, _simulate


def test_a_ten_vehicle_lockstep_launch_equals_simulate(tmp_path, launch):
    sc = write_scenario(tmp_path, "ring10", "ring10-short", duration_s=20)
    t0 = time.monotonic()
    run = launch(sc, "ring10", "--no-views")
    run.wait_for_line(r"all 23 services up", 240)
    t_up = time.monotonic()
    run.wait_for_line(r"mission ended", 240)
    t_mission = time.monotonic()
    assert run.wait(240) == 0, run.log()[-3000:]
    t_end = time.monotonic()
    mission_s = t_mission - t_up
    print(f"\nring10 launch, 23 processes: start-up {t_up - t0:.1f} s, mission {mission_s:.1f} s, "
          f"report {t_end - t_mission:.1f} s; from services up to exit "
          f"{(t_end - t_up) / mission_s:.2f} x the mission part, from start "
          f"{(t_end - t0) / mission_s:.2f} x")
    m = run.metrics()
    _assert_close(_simulate(sc, tmp_path), m)
    assert len(m["vehicles"]) == 10
