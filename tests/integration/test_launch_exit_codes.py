"""Issue 23 item 10: the launcher's exit codes as the README states them. An error once the
children have started (a mission that ran, whose outputs could not be made: the random
telemetry case, ``closest_gamma needs finite gamma_lo <= gamma_hi``) is exit 1 in one line,
not the usage error's 2 it was."""

from __future__ import annotations

import os
import sys

from tests.integration.conftest import LaunchedGroup, free_port, write_scenario

# the launcher itself with the recording's analysis failing as on garbage telemetry; its
# children are ordinary ``python -m cli`` processes
FAILING_LAUNCHER = """
import sys
import ground_station.recording as recording

def refuse(*args, **kwargs):
    raise ValueError("closest_gamma needs finite gamma_lo <= gamma_hi")

recording.series_from_recording = refuse
from cli.app import main
sys.exit(main(sys.argv[1:]))
"""


def test_an_error_after_the_children_started_is_exit_1_in_one_line(tmp_path):
    scenario = write_scenario(tmp_path, "paper", "exit1", duration_s=1.0)
    out = tmp_path / "run"
    run = LaunchedGroup()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run._start([sys.executable, "-c", FAILING_LAUNCHER, "launch", str(scenario), "--out", str(out),
                "--listen", endpoint, "--no-views"], out, tmp_path / "run.log",
               {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"})
    try:
        code = run.wait(180)
        log = run.log()
    finally:
        run.stop()
    assert code == 1, log[-3000:]
    assert "cpf launch: the mission's processes ran, then: closest_gamma needs finite" in log, log[-3000:]
    assert "Traceback" not in log, log[-3000:]
    assert (out / "run.mcap").exists()             # the mission did run
