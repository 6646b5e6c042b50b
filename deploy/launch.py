"""``cpf launch``: the whole mission as supervised processes, then its metrics and figures.

Validates the scenario first (nothing starts on a bad one), starts router, netem, recorder,
plants and agents in order (each waiting for the previous one's liveliness), waits for the
agents to finish the mission, stops everything, and turns the recording into
``DIR/metrics.json`` and the two figures (the same code as ``cpf simulate``), with a ``run``
section saying how the run went (ground_station.health: coverage, overruns, lateness, inputs
refused, failed and lost processes). Its last line says "run ok" or "run DEGRADED" and why;
exit code 1 if a child failed or was lost, 3 if the run degraded otherwise, else 0.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

from cpf import keys
from cpf.checks import check_endpoint, check_runtime, make_out_dir
from cpf.scenario import load_scenario
from deploy.launcher import LaunchError, Supervisor, describe_returncode
from deploy.services import mission_services
from ground_station.health import DEGRADED_EXIT_CODE, run_health, summary_line

SETTLE_S = 0.5


def launch_mission(scenario_path: str | Path, out_dir: str | Path, *, clock: str = "lockstep",
                   time_scale: float = 1.0, listen: str = "tcp/127.0.0.1:7447",
                   stop: threading.Event, on_failure: str = "continue", views: bool = True,
                   log=sys.stdout) -> int:
    from mission.outputs import write_outputs
    from mission.simulate import MissionSetup
    from ground_station.recording import read_recording, series_from_recording

    # one validation, the one cpf simulate does, before anything starts
    check_runtime(clock, time_scale)
    check_endpoint(listen, "--listen", listen=True)
    scenario_path = Path(scenario_path).resolve()
    scenario = load_scenario(scenario_path)
    setup = MissionSetup.build(scenario)            # refuses a bad mission before anything runs
    out_dir = make_out_dir(Path(out_dir).resolve())
    services = mission_services(scenario_path, scenario, out_dir=out_dir, clock=clock,
                                time_scale=time_scale, listen=listen, views=views)
    connect = [listen.replace("0.0.0.0", "127.0.0.1")]
    agents = [s.name for s in services if s.role == "agent"]
    vehicles = agents + [s.name for s in services if s.role == "plant"]
    with Supervisor(services, connect=connect, log=log) as sup:
        try:
            if not sup.start(stop):
                return 130
        except LaunchError as exc:
            sup.note(str(exc).splitlines()[0])
            print(str(exc), file=sys.stderr)
            return 1
        sup.note(f"all {len(services)} services up; mission of {scenario.duration_s:g} s ({clock})")
        outcome = sup.wait(stop, until_exit=vehicles, on_failure=on_failure)
        if not outcome.stopped_by_signal:
            time.sleep(SETTLE_S)                    # let the recorder take the last messages
        sup.stop_all()
    # a service whose token went just before it exited 0 at the end of the mission is not lost
    final = sup.returncodes()
    outcome.lost = [name for name in outcome.lost if final.get(name) != 0]
    for name, rc in outcome.failed:
        print(f"cpf launch: {name} failed: {describe_returncode(rc)}", file=sys.stderr)
    for name in outcome.lost:
        print(f"cpf launch: {name} lost (liveliness gone)", file=sys.stderr)
    if outcome.stopped_by_signal:
        print("cpf launch: stopped; every child stopped", file=sys.stderr)
        return 130
    mcap_path = out_dir / "run.mcap"
    if not mcap_path.exists():
        print(f"cpf launch: no recording at {mcap_path}", file=sys.stderr)
        return 1
    rec = read_recording(mcap_path)
    notes: list[str] = []
    ts = series_from_recording(rec, scenario=scenario, notes=notes)
    run = run_health(rec, scenario, rec.fleet or keys.fleet_name(scenario.name),
                     int(np.asarray(ts.t_s).size), clock=clock,
                     failed=[name for name, _ in outcome.failed], lost=list(outcome.lost))
    run["notes"] = notes
    metrics = write_outputs(setup, ts, out_dir, extra={"run": run})
    print(f"coordination_error = {metrics['coordination_error']:.3g}, "
          f"speed_error = {metrics['speed_error']:.3g}")
    print(f"wrote {mcap_path}, {out_dir}/metrics.json, {out_dir}/trajectories.png, "
          f"{out_dir}/errors.png")
    print(summary_line(run), file=sys.stderr if run["degraded"] else sys.stdout, flush=True)
    code = outcome.exit_code()
    return code if code else (DEGRADED_EXIT_CODE if run["degraded"] else 0)
