"""The whole fleet over MAVLink: ``cpf launch --plant mavlink`` runs each plant as a MAVLink 2
vehicle on its own UDP port and each agent flies its vehicle (the HIL path), in lockstep and
in realtime; the recording holds the MAVLink state with schemas and each vehicle's .tlog."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cpf.scenario import load_scenario
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission

from .conftest import ROOT, SCENARIOS, write_scenario


def _simulate(sc, tmp_path) -> dict:
    setup = MissionSetup.build(load_scenario(sc))
    return write_outputs(setup, run_mission(setup).series, tmp_path / "sim")


def _free_port_block(n: int) -> int:
    """A base port b with UDP ports b + 1 .. b + n free on 127.0.0.1."""
    import socket

    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1] - 1
        socks = []
        try:
            for i in range(1, n + 1):
                socks.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                socks[-1].bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no block of free UDP ports")


def test_paper_mission_over_mavlink_in_lockstep_agrees_with_the_zenoh_plant(tmp_path, launch):
    """ODOMETRY carries float32 positions and quaternions (~1e-6 relative at tens of metres:
    micrometres), so the MAVLink run agrees with the float64 in-process one (which a Zenoh
    plant run in lockstep equals) far inside the issue's tolerances: coordination error < 1e-3,
    path distance within 1 cm; and every per-vehicle metric agrees, saturation time exactly
    (saturation is a command beyond the limit, not the float32 rounding of the command).
    The vehicles listen on the ports asked for (``--mavlink-base-port``)."""
    from mcap.reader import make_reader

    base = _free_port_block(3)
    run_ = launch(SCENARIOS / "paper.yaml", "mav", "--plant", "mavlink", "--no-views",
                  "--mavlink-base-port", str(base))
    assert run_.wait(600) == 0, run_.log()[-3000:]
    for vid in (1, 2, 3):
        assert f"MAVLink vehicle on udpin:127.0.0.1:{base + vid} " in run_.log()
    m = run_.metrics()
    sim = _simulate(SCENARIOS / "paper.yaml", tmp_path)
    assert m["coordination_error"] < 1e-3
    for vid, v in m["vehicles"].items():
        assert abs(v["path_distance"] - sim["vehicles"][vid]["path_distance"]) < 0.01
        assert abs(v["e_norm"] - sim["vehicles"][vid]["e_norm"]) < 0.01
        assert v["saturation_time_s"] == sim["vehicles"][vid]["saturation_time_s"], (vid, v)
        for key, value in sim["vehicles"][vid].items():
            if isinstance(value, (int, float)) and key != "saturation_time_s":
                assert v[key] == pytest.approx(value, rel=1e-3, abs=1e-2), (vid, key)
    with open(run_.out / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    for vid in (1, 2, 3):
        assert names[f"cpf/paper/v/{vid}/mavlink/ODOMETRY"] == "mavlink.common.ODOMETRY"
        assert names[f"cpf/paper/v/{vid}/state"] == "cpf.PlantState"       # relayed by the agent
        assert counts[f"cpf/paper/v/{vid}/mavlink/ODOMETRY"] >= 4000
        assert (run_.out / f"vehicle-{vid}.tlog").stat().st_size > 4000 * 100
    # a third-party reader takes the telemetry log (one vehicle's: they are written alike)
    dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                           "ODOMETRY", str(run_.out / "vehicle-2.tlog")], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert dump.returncode == 0 and dump.stdout.count("ODOMETRY {") >= 4000, dump.stderr[-500:]


def test_fleet_over_mavlink_in_realtime_converges(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", "mav-rt", duration_s=100,
                        clock={"mode": "realtime", "time_scale": 5})
    run_ = launch(sc, "mav-rt", "--plant", "mavlink", "--no-views")
    assert run_.wait(180) == 0, run_.log()[-3000:]
    m = run_.metrics()
    assert m["coordination_error"] < 1e-2
    assert max(v["path_distance"] for v in m["vehicles"].values()) < 0.5


def test_secure_fleet_over_signed_mavlink_in_lockstep(tmp_path, launch):
    """``cpf secure init --plant mavlink`` then ``cpf launch --secure DIR --plant mavlink``:
    mutual TLS and access control on the bus, where each agent may relay its own vehicle's state
    and MAVLink messages (the recorder has them all), and every frame between an agent and its
    vehicle signed with that vehicle's key (the .tlog read back with the key: every message
    signed, none unsigned); the mission agrees with cpf simulate as the plain MAVLink run does."""
    from pymavlink import mavutil

    from cpf import keys
    from deploy.secure_configs import secure_init
    from ground_station.recording import read_recording

    from .conftest import free_port

    sc = write_scenario(tmp_path, "paper", "secure-mav", duration_s=40)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    pki_dir = tmp_path / "pki"
    secure_init(pki_dir, sc, listen=endpoint, plant="mavlink")
    run_ = launch(sc, "smav", "--plant", "mavlink", "--secure", str(pki_dir), "--listen", endpoint,
                  "--no-views")
    assert run_.wait(300) == 0, run_.log()[-3000:]
    assert "--signing-key" in run_.log()
    K = 400
    rec = read_recording(run_.out / "run.mcap")
    fleet = keys.fleet_name("secure-mav")
    for vid in (1, 2, 3):
        states = rec.messages[keys.state(fleet, vid)]                   # relayed by agent vid
        assert len(states) >= K and all(m.get("valid", True) for m in states), vid
        assert len(rec.messages[keys.mavlink(fleet, vid, "ODOMETRY")]) >= K, vid
        key = (pki_dir / f"plant-{vid}" / "mavlink.key").read_bytes()
        log = mavutil.mavlink_connection(str(run_.out / f"vehicle-{vid}.tlog"))
        log.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=lambda *_: False)
        signed = unsigned = 0
        while (msg := log.recv_msg()) is not None:
            if msg.get_type() != "BAD_DATA":
                signed += msg.get_signed()
                unsigned += not msg.get_signed()
        assert signed >= 2 * K and unsigned == 0, (vid, signed, unsigned)
    m, sim = run_.metrics(), _simulate(sc, tmp_path)
    assert abs(m["coordination_error"] - sim["coordination_error"]) < 1e-3   # 40 s: not yet converged
    for vid, v in m["vehicles"].items():
        assert abs(v["path_distance"] - sim["vehicles"][vid]["path_distance"]) < 0.01
