"""The MAVLink vehicle's behaviour without I/O (``VehicleCore`` on injected times) and the
shared conventions of ``cpf.mavlink``: failsafe windows, arming, parameters, refusals by
reason, the lockstep handshake, signing, geodesy."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cpf import mavlink as cm
from sim_backend.mavlink_process import build_vehicle
from sim_backend.mavlink_vehicle import (GeodeticOrigin, HANDSHAKE, VehicleCore, ned_to_geodetic,
                                         pressure_hpa)
from sim_backend.plant import fast_step

mav = cm.mavlink
ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "deploy" / "scenarios" / "paper.yaml")
CTRL = cm.DEFAULT_CONTROLLER_SYSID


def wire(msg, sysid: int = CTRL, key: bytes | None = None):
    """msg as the vehicle receives it: packed by a sender of system id sysid, parsed back."""
    rx = cm.Receiver()
    out = rx.feed(msg.pack(cm.new_mav(sysid, cm.CONTROLLER_COMPID, key)))
    assert len(out) == 1, rx.rejected
    return out[0]


def arm(on: int = 1, target: int = 1):
    return mav.MAVLink_command_long_message(target, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            on, 0, 0, 0, 0, 0, 0)


def setpoint(controls, t_s: float = 0.0, target: int = 1):
    return mav.MAVLink_set_actuator_control_target_message(cm.usec(t_s), 0, target, 1,
                                                           list(controls) + [0.0] * (8 - len(controls)))


def texts(msgs) -> list[str]:
    return [m.text.decode() if isinstance(m.text, bytes) else m.text
            for m in msgs if m.get_type() == "STATUSTEXT"]


def types(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


@pytest.fixture
def realtime_core() -> VehicleCore:
    core, _ = build_vehicle(PAPER, 1, lockstep=False)
    return core


@pytest.fixture
def lockstep_core() -> VehicleCore:
    core, _ = build_vehicle(PAPER, 1, lockstep=True)
    return core


def fly(core: VehicleCore, t0: float, t1: float, dt: float, feed=None) -> list:
    """Run the realtime vehicle's tick sequence (handle, failsafes, streams, step) from t0 to
    t1 [s] with plant period dt; feed(t) gives the messages arriving at t. Returns every
    (t, message) the vehicle sent."""
    sent = []
    n = int(round((t1 - t0) / dt))
    for j in range(n):
        t = t0 + j * dt
        for m in (feed(t) if feed else []):
            sent += [(t, r) for r in core.handle(m, t)]
        sent += [(t, r) for r in core.failsafes(t)]
        sent += [(t, r) for r in core.due(t)]
        core.step(dt)
    return sent


def test_setpoint_failsafe_window_statustext_and_resume(realtime_core):
    """ArduPilot-autotest style: after the last setpoint, thrust and torque are zero within
    COM_OF_LOSS_T plus one control period and not before half of it; a STATUSTEXT says why;
    the next setpoint resumes."""
    core, dt = realtime_core, 0.01
    timeout = core.values["COM_OF_LOSS_T"]
    assert timeout == 1.0
    assert core.handle(wire(arm()), 0.0)[0].result == mav.MAV_RESULT_ACCEPTED
    t_stop = 2.0

    def feed(t):
        tick = abs(t / 0.1 - round(t / 0.1)) < 1e-6                  # 10 Hz setpoints
        out = [wire(setpoint([0, 0.1, -0.1, 0.5]))] if tick and t < t_stop - 1e-9 else []
        if abs(t - round(t)) < 1e-6:                                    # 1 Hz heartbeats
            out.append(wire(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)))
        return out

    sent = []
    applied = []
    for j in range(int(round(4.0 / dt))):
        t = j * dt
        for m in feed(t):
            sent += core.handle(m, t)
        sent += core.failsafes(t)
        core.step(dt)
        applied.append((t, core.u_applied.copy()))
    t_last = max(t for t, u in applied if np.any(u != 0))     # the last period with thrust
    t_zero = min(t for t, u in applied if t > 1.0 and np.all(u == 0))
    last_setpoint = t_stop - 0.1
    assert t_zero - last_setpoint <= timeout + 0.1 + 1e-9
    assert t_zero - last_setpoint >= 0.5 * timeout
    assert t_last < t_zero
    assert any("no setpoint" in s for s in texts(sent))
    assert core.status() == mav.MAV_STATE_CRITICAL and core.armed
    back = core.handle(wire(setpoint([0, 0, 0, 0.25])), 4.0)
    assert "setpoints resumed" in texts(back)
    core.step(dt)
    assert core.u_applied[0] == pytest.approx(0.25 * core.u_max[0], rel=1e-6)
    assert core.status() == mav.MAV_STATE_ACTIVE


def test_failsafe_not_early_and_on_time_exactly(realtime_core):
    core = realtime_core
    core.handle(wire(arm()), 0.0)
    core.handle(wire(setpoint([0, 0, 0, 0.5])), 0.0)
    assert core.failsafes(0.999) == [] and core.u_hold[0] > 0
    assert texts(core.failsafes(1.001)) and np.all(core.u_hold == 0)


def test_gcs_heartbeat_loss_disarms(realtime_core):
    core = realtime_core
    core.handle(wire(arm()), 0.0)
    for t in np.linspace(0.0, 5.0, 51):   # setpoints keep coming, no heartbeat after arming
        core.handle(wire(setpoint([0, 0, 0, 0.1], t)), t)
        assert core.failsafes(t) == [] and core.armed
    msgs = core.failsafes(5.01)
    assert not core.armed and any("disarmed" in s for s in texts(msgs))
    assert core.handle(wire(setpoint([0, 0, 0, 0.1])), 5.1) == []
    assert core.rejected["not_armed"] == 1


def test_params_list_set_and_refuse(realtime_core):
    core = realtime_core
    values = core.handle(wire(mav.MAVLink_param_request_list_message(1, 1)), 0.0)
    names = {m.param_id for m in values}
    assert names == {"COM_OF_LOSS_T", "FS_GCS_TIMEOUT", "FS_GCS_ENABLE", "SYSID_MYGCS",
                     "GCS_SYSID_LO", "GCS_SYSID_HI"}
    ok = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.4,
                                                        mav.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert ok[0].param_value == pytest.approx(0.4) and core.values["COM_OF_LOSS_T"] == pytest.approx(0.4)
    bad = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"FS_GCS_TIMEOUT", -3,
                                                         mav.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert bad[0].param_value == 5.0 and core.rejected["bad_param_value"] == 1
    refused = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 9, 9), sysid=77), 0.0)
    assert refused[0].param_value == pytest.approx(0.4)            # the spec: the value held
    assert core.rejected["wrong_sysid"] == 1 and core.values["COM_OF_LOSS_T"] == pytest.approx(0.4)
    read = core.handle(wire(mav.MAVLink_param_request_read_message(1, 1, b"FS_GCS_ENABLE", -1)), 0.0)
    assert cm.param_from_wire(read[0].param_value, read[0].param_type) == 2.0


def test_refusals_counted_and_dropped(realtime_core):
    core = realtime_core
    assert core.handle(wire(setpoint([0, 0, 0, 0.5])), 0.0) == []          # not armed
    denied = core.handle(wire(arm(), sysid=77), 0.0)                        # wrong system id
    assert denied[0].result == mav.MAV_RESULT_DENIED and not core.armed
    core.handle(wire(arm()), 0.0)
    for bad in ([0, float("nan"), 0, 0.1], [0, 0, 0, 1.5], [0, 0, float("inf"), 0]):
        assert core.handle(wire(setpoint(bad)), 0.1) == []
    assert core.handle(wire(setpoint([0, 0, 0, 0.5]), sysid=77), 0.1) == []
    assert core.handle(wire(setpoint([0, 0, 0, 0.5], target=2)), 0.1) == []
    manual = mav.MAVLink_manual_control_message(1, 1500, 0, 500, 0, 0)
    assert core.handle(wire(manual), 0.1) == []
    assert dict(core.rejected) == {"not_armed": 1, "wrong_sysid": 2, "non_finite_setpoint": 2,
                                   "out_of_range_setpoint": 2, "other_target": 1}
    assert np.all(core.u_hold == 0) and core.setpoints == 0
    assert core.message(mav.MAVLINK_MSG_ID_SYS_STATUS).errors_comm == 8


def test_manual_control_ardusub_convention(realtime_core):
    core = realtime_core
    core.handle(wire(arm()), 0.0)
    core.handle(wire(mav.MAVLink_manual_control_message(1, 500, 0, 500, -250, 0, 0, 1, 1000)), 0.0)
    np.testing.assert_allclose(core.u_hold, [0.5 * core.u_max[0], core.u_max[1], -0.25 * core.u_max[2]])
    core.handle(wire(mav.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0, 0, 0, 1000)), 0.1)
    assert core.u_hold[1] == 0.0            # pitch only with bit 0 of enabled_extensions


def test_commands_intervals_and_requests(realtime_core):
    core = realtime_core
    odo = mav.MAVLINK_MSG_ID_ODOMETRY
    set_iv = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, odo,
                                              50_000, 0, 0, 0, 0, 0)
    assert core.handle(wire(set_iv), 0.0)[0].result == mav.MAV_RESULT_ACCEPTED
    sent = fly(core, 0.0, 1.0, 0.01)
    assert sum(m.get_msgId() == odo for _, m in sent) == 20                  # 20 Hz now
    assert sum(m.get_type() == "HEARTBEAT" for _, m in sent) == 1
    off = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                           mav.MAVLINK_MSG_ID_HEARTBEAT, -1, 0, 0, 0, 0, 0)
    core.handle(wire(off), 1.0)
    assert not any(m.get_type() == "HEARTBEAT" for _, m in fly(core, 1.0, 3.0, 0.01))
    huge = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, odo,
                                            3e38, 0, 0, 0, 0, 0)
    assert core.handle(wire(huge), 3.0)[0].result == mav.MAV_RESULT_DENIED
    req = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    assert types(core.handle(wire(req, sysid=42), 3.0)) == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    unknown = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0)
    assert core.handle(wire(unknown), 3.0)[0].result == mav.MAV_RESULT_UNSUPPORTED
    hb = core.message(mav.MAVLINK_MSG_ID_HEARTBEAT)
    assert hb.type == mav.MAV_TYPE_SUBMARINE and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    core.handle(wire(arm()), 3.0)
    assert core.message(mav.MAVLINK_MSG_ID_HEARTBEAT).base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_lockstep_handshake(lockstep_core):
    """A setpoint for tick k steps the plant once (fast_step over the control period) and the
    answer ends with ACTUATOR_CONTROL_TARGET and ODOMETRY of tick k+1; a repeat of tick k-1
    repeats the answer without stepping; any other tick is refused."""
    core = lockstep_core
    core.handle(wire(arm()), 0.0)
    x_ref = core.x.copy()
    for k in range(5):
        c = [0.0, 0.01 * k, -0.02, 0.3]
        out = core.handle(wire(setpoint(c, k * core.dt)), 0.0)
        u = cm.u_from_controls(np.float32(c + [0.0] * 4), core.u_max)
        x_ref, _ = fast_step(x_ref, u[None, :], core.dt, core.substeps, core.params)
        assert types(out)[-2:] == ["ACTUATOR_CONTROL_TARGET", "ODOMETRY"]
        assert out[-1].time_usec == cm.usec((k + 1) * core.dt) and core.k == k + 1
    np.testing.assert_array_equal(core.x, x_ref)
    again = core.handle(wire(setpoint([0, 0, 0, 0.3], 4 * core.dt)), 0.0)
    assert [m.get_msgId() for m in again] == list(HANDSHAKE) and core.k == 5
    assert core.handle(wire(setpoint([0, 0, 0, 0.3], 9 * core.dt)), 0.0) == []
    assert core.rejected == {"repeated_tick": 1, "wrong_tick": 1}
    first = core.handle(wire(setpoint([0, 0, 0, 0.3], 5 * core.dt)), 0.0)
    assert first[-1].time_usec == cm.usec(6 * core.dt)
    streams = [m.get_type() for m in first[:-2]]
    assert "HEARTBEAT" not in streams and "ATTITUDE_QUATERNION" in streams   # 10 Hz, 1 Hz
    manual = core.handle(wire(mav.MAVLink_manual_control_message(1, 200, 0, 500, 0, 0)), 0.0)
    assert core.k == 7 and manual[-1].time_usec == cm.usec(7 * core.dt)  # the current tick


def test_state_fields_and_geodesy(realtime_core):
    core = realtime_core
    x = core.x[0]
    odo = wire(core.message(mav.MAVLINK_MSG_ID_ODOMETRY), sysid=1)
    np.testing.assert_array_equal(cm.x_from_odometry(odo), np.float32(x))
    o = GeodeticOrigin(38.66, -9.33, -50.0)
    lat, lon, alt = ned_to_geodetic(np.array([1000.0, 0.0, 10.0]), o)
    assert (lat - 38.66) * 111_000 == pytest.approx(1000.0, rel=2e-3) and lon == -9.33
    assert alt == -60.0
    assert pressure_hpa(10.0, 9.81) == pytest.approx(1013.25 + 1005.5, rel=1e-4)
    assert pressure_hpa(-5.0, 9.81) == 1013.25
    gpi = core.message(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert gpi.relative_alt == int(round(-x[2] * 1000))
    sp = core.message(mav.MAVLINK_MSG_ID_SCALED_PRESSURE)
    assert sp.press_abs == pytest.approx(pressure_hpa(50.0 + x[2], 9.81))
    with pytest.raises(ValueError):
        GeodeticOrigin.parse("1,2")


def test_signature_gate():
    key, other = bytes(range(32)), bytes(32)
    gate = cm.SignatureGate(key)
    good = arm().pack(cm.new_mav(CTRL, 191, key))
    parse = lambda buf: cm.Receiver().feed(buf)[0]        # noqa: E731
    assert gate.check(parse(arm().pack(cm.new_mav(CTRL, 191)))) == "unsigned"
    assert gate.check(parse(arm().pack(cm.new_mav(CTRL, 191, other)))) == "bad_signature"
    assert gate.check(parse(good)) is None
    assert gate.check(parse(good)) == "replay"
    old = cm.new_mav(CTRL, 192, key)
    old.signing.timestamp = cm.signing_timestamp() - 10 * 60 * 100_000
    assert gate.check(parse(arm().pack(old))) == "replay"
    rx = cm.Receiver(key)
    assert rx.feed(arm().pack(cm.new_mav(CTRL, 191))) == [] and rx.rejected == {"unsigned": 1}


def test_receiver_counts_garbage_never_raises():
    rng = np.random.default_rng(7)
    rx = cm.Receiver()
    for _ in range(2000):
        rx.feed(rng.bytes(int(rng.integers(0, 300))))
    frame = bytearray(arm().pack(cm.new_mav(CTRL, 191)))
    frame[-1] ^= 0xFF
    assert rx.feed(bytes(frame)) == []
    assert rx.rejected["bad_crc"] >= 1 and rx.accepted == 0
    assert sum(rx.rejected.values()) >= 2000


def test_controls_convention_and_key_file(tmp_path):
    u_max = np.array([2000.0, 20000.0, 20000.0])
    c = cm.controls_from_u(np.array([1000.0, -40000.0, 5000.0]), u_max)
    assert c == [0.0, -1.0, 0.25, 0.5, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(cm.u_from_controls(c, u_max), [1000.0, -20000.0, 5000.0])
    (tmp_path / "k").write_bytes(b"x" * 32)
    assert cm.load_signing_key(tmp_path / "k") == b"x" * 32
    (tmp_path / "short").write_bytes(b"x" * 31)
    with pytest.raises(cm.SigningKeyError, match="32 bytes"):
        cm.load_signing_key(tmp_path / "short")
    assert math.isclose(cm.signing_timestamp(1420070401.0), 100_000)


def _conforms(doc, schema) -> bool:
    """The subset of JSON Schema that ``cm.json_schema`` uses."""
    kinds = schema.get("type")
    kinds = kinds if isinstance(kinds, list) else [kinds]
    checks = {"object": lambda d: isinstance(d, dict), "array": lambda d: isinstance(d, list),
              "string": lambda d: isinstance(d, str), "null": lambda d: d is None,
              "integer": lambda d: isinstance(d, int) and not isinstance(d, bool),
              "number": lambda d: isinstance(d, (int, float)) and not isinstance(d, bool)}
    if not any(checks[k](doc) for k in kinds):
        return False
    if isinstance(doc, dict):
        props = schema["properties"]
        return (set(doc) == set(schema["required"]) == set(props)
                and all(_conforms(doc[k], props[k]) for k in doc))
    if isinstance(doc, list):
        return (schema["minItems"] <= len(doc) <= schema["maxItems"]
                and all(_conforms(d, schema["items"]) for d in doc))
    if isinstance(doc, str):
        return len(doc) <= schema["maxLength"]
    if isinstance(doc, int) and "minimum" in schema:
        return schema["minimum"] <= doc <= schema["maximum"]
    return True


def test_json_of_every_message_the_vehicle_sends_matches_its_schema(realtime_core):
    import orjson

    core = realtime_core
    core.handle(wire(arm()), 0.0)
    sent = [core.message(m) for m in list(core.interval_s) + [mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION]]
    sent += core.failsafes(2.0) + core.handle(wire(mav.MAVLink_param_request_list_message(1, 1)), 2.0)
    for msg in sent:
        msg = wire(msg, sysid=1)
        doc = orjson.loads(orjson.dumps(cm.to_json(msg)))
        assert _conforms(doc, cm.json_schema(msg.get_type())), msg.get_type()
    assert not _conforms({"x": 1}, cm.json_schema("ODOMETRY"))
    odo = cm.to_json(wire(core.message(mav.MAVLINK_MSG_ID_ODOMETRY), sysid=1))
    assert odo["pose_covariance"][0] is None and odo["src_system"] == 1
    assert "unit: m" in cm.json_schema("ODOMETRY")["properties"]["x"]["description"]
