"""``cpf launch``: the whole mission as supervised processes, then its metrics and figures.

Validates the scenario first (nothing starts on a bad one), starts router, netem, recorder,
plants and agents in order (each waiting for the previous one's liveliness), waits for the
agents to finish the mission, stops everything, and turns the recording into
``DIR/metrics.json`` and the two figures (the same code as ``cpf simulate``).
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from cpf.scenario import load_scenario
from deploy.launcher import LaunchError, Supervisor, describe_returncode
from deploy.services import mission_services

SETTLE_S = 0.5
EXIT_DIVERGED = 3       # an agent that left the mission's envelope (vehicle_agent.process)


def launch_mission(scenario_path: str | Path, out_dir: str | Path, *, clock: str = "lockstep",
                   time_scale: float = 1.0, listen: str = "tcp/127.0.0.1:7447",
                   stop: threading.Event, on_failure: str = "continue", views: bool = True,
                   plant: str = "zenoh", log=sys.stdout) -> int:
    from mission.outputs import write_outputs
    from mission.simulate import MissionSetup
    from ground_station.recording import (divergence_from_recording, read_recording,
                                          series_from_recording)
    from vehicle_agent.envelope import Divergence

    scenario_path = Path(scenario_path).resolve()
    scenario = load_scenario(scenario_path)
    setup = MissionSetup.build(scenario)            # refuses a bad mission before anything runs
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    links = None
    if plant == "mavlink":        # one UDP port per vehicle on this host
        ports = {vid: _free_udp_port() for vid in scenario.ids}
        links = {vid: (f"udpin:127.0.0.1:{p}", f"udpout:127.0.0.1:{p}") for vid, p in ports.items()}
    services = mission_services(scenario_path, scenario, out_dir=out_dir, clock=clock,
                                time_scale=time_scale, listen=listen, views=views, plant=plant,
                                mavlink_links=links)
    connect = [listen.replace("0.0.0.0", "127.0.0.1")]
    agents = [s.name for s in services if s.role == "agent"]
    # a realtime MAVLink vehicle runs until it is stopped, as a real one does
    vehicles = agents + [s.name for s in services if s.role == "plant"
                         and not (plant == "mavlink" and clock == "realtime")]
    with Supervisor(services, connect=connect, log=log) as sup:
        try:
            if not sup.start(stop):
                return 130
        except LaunchError as exc:
            sup.note(str(exc).splitlines()[0])
            print(str(exc), file=sys.stderr)
            return 1
        sup.note(f"all {len(services)} services up; mission of {scenario.duration_s:g} s ({clock})")
        outcome = sup.wait(stop, until_exit=vehicles, on_failure=on_failure,
                           ends_mission=(EXIT_DIVERGED,))
        if not outcome.stopped_by_signal:
            time.sleep(SETTLE_S)                    # let the recorder take the last messages
        sup.stop_all()
    # a service whose token went just before it exited 0 at the end of the mission is not lost
    final = sup.returncodes()
    outcome.lost = [name for name in outcome.lost if final.get(name) != 0]
    diverged_agents = [name for name, rc in outcome.failed if rc == EXIT_DIVERGED and name in agents]
    for name, rc in outcome.failed:
        if name not in diverged_agents:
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
    ts = series_from_recording(rec, scenario=scenario, u_max=setup.params.u_max)
    diverged = divergence_from_recording(rec, scenario=scenario)
    metrics = write_outputs(setup, ts, out_dir, None if diverged is None else Divergence(**diverged))
    print(f"coordination_error = {_g(metrics['coordination_error'])}, "
          f"speed_error = {_g(metrics['speed_error'])}, "
          f"packets saved = {_g(metrics['packets_saved_fraction'])}")
    print(f"wrote {mcap_path}, {out_dir}/metrics.json, {out_dir}/trajectories.png, "
          f"{out_dir}/errors.png")
    if diverged is not None or diverged_agents:
        what = (f"vehicle {diverged['vehicle']}: {diverged['what']} at t = {diverged['t_s']:.2f} s"
                if diverged else f"{', '.join(diverged_agents)} left the envelope")
        print(f"cpf launch: diverged: {what}; every process stopped", file=sys.stderr)
        return EXIT_DIVERGED
    return outcome.exit_code()


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _g(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"
