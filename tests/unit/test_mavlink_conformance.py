"""MAVLink as the ecosystem speaks it (issue 24), without I/O: the vehicle's answers
(``VehicleCore`` on injected times) and the shared conventions of ``cpf.mavlink``, each against
what MAVSDK, MAVProxy and QGroundControl do with them: sequence numbers, the parameter
encoding, who may command and what a refusal looks like, broadcast targets, the failsafe's
controller, the messages a ground station sends and expects, the signing gate, the peer
table, saturation."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from cpf import mavlink as cm
from cpf.model import quat_to_rot, rot_to_rpy
from cpf.timeseries.assembly import saturated_ticks
from sim_backend.mavlink_process import build_vehicle, parse_gcs_sysids
from sim_backend.mavlink_vehicle import MODE_HOLD, MODE_OFFBOARD, VehicleCore

mav = cm.mavlink
PAPER = str(Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml")
MAVSDK_GCS = (245, 190)          # MAVSDK's default ground station identity
MAVPROXY = (255, 230)            # MAVProxy's
AGENT = (255, 191)               # our agent: the controller


def wire(msg, sender=AGENT, key: bytes | None = None):
    """msg as the vehicle receives it from sender (system, component)."""
    rx = cm.Receiver()
    out = rx.feed(msg.pack(cm.new_mav(*sender, key)))
    assert len(out) == 1, rx.rejected
    return out[0]


def cmd(command: int, *p: float, target=(1, 1)):
    p = list(p) + [0.0] * (7 - len(p))
    return mav.MAVLink_command_long_message(*target, command, 0, *p)


def arm(on: int = 1, target=(1, 1)):
    return cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, on, target=target)


def heartbeat():
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)


def acks(msgs) -> list[int]:
    return [m.result for m in msgs if m.get_type() == "COMMAND_ACK"]


def texts(msgs) -> list[str]:
    return [m.text.decode() if isinstance(m.text, bytes) else m.text
            for m in msgs if m.get_type() == "STATUSTEXT"]


def int_as_mavsdk_reads_it(raw: float) -> int:
    """A PARAM_VALUE float field of an INT32 parameter as MAVSDK and QGroundControl read it for
    any autopilot but ArduPilot, and MAVProxy for PX4: the field's bytes are the integer."""
    return struct.unpack("<i", struct.pack("<f", raw))[0]


def int_as_mavsdk_sends_it(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


@pytest.fixture
def core() -> VehicleCore:
    return build_vehicle(PAPER, 1, lockstep=False)[0]


@pytest.fixture
def lockstep_core() -> VehicleCore:
    return build_vehicle(PAPER, 1, lockstep=True)[0]


# -- 1: sequence numbers -------------------------------------------------------------------------

def test_sequence_numbers_advance_by_one_per_stream_and_wrap():
    vehicle, agent = cm.new_mav(1, 1), cm.new_mav(*AGENT)
    rx = cm.Receiver()
    seen: dict[tuple[int, int], list[int]] = {}
    for i in range(300):
        enc = vehicle if i % 3 else agent
        for m in rx.feed(cm.pack(heartbeat(), enc)):
            seen.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(m.get_seq())
    for stream, seqs in seen.items():
        assert seqs == [i % 256 for i in range(len(seqs))], stream
    assert len(seen[(1, 1)]) == 200 and len(seen[AGENT]) == 100


# -- 2: parameters ---------------------------------------------------------------------------------

def test_one_parameter_encoding_advertised_consistently(core):
    """HEARTBEAT's autopilot is the one by which MAVSDK, QGroundControl and MAVProxy all read
    integers bytewise (PX4), and AUTOPILOT_VERSION advertises bytewise, not C cast."""
    hb = core.message(mav.MAVLINK_MSG_ID_HEARTBEAT)
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_SUBMARINE
    caps = core.message(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION).capabilities
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    values = {m.param_id: m for m in core.handle(wire(mav.MAVLink_param_request_list_message(1, 1)), 0.0)}
    ints = {n: m for n, m in values.items() if m.param_type == mav.MAV_PARAM_TYPE_INT32}
    floats = {n: m for n, m in values.items() if m.param_type == mav.MAV_PARAM_TYPE_REAL32}
    assert set(ints) == {"FS_GCS_ENABLE", "SYSID_MYGCS", "GCS_SYSID_LO", "GCS_SYSID_HI"}
    assert set(floats) == {"COM_OF_LOSS_T", "FS_GCS_TIMEOUT"}
    for name, m in ints.items():
        assert int_as_mavsdk_reads_it(m.param_value) == core.values[name], name
    assert floats["COM_OF_LOSS_T"].param_value == 1.0


def test_parameters_set_bytewise_or_as_a_float_as_the_sender_types_them(core):
    gcs = MAVSDK_GCS
    out = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", int_as_mavsdk_sends_it(1),
                                                         mav.MAV_PARAM_TYPE_INT32), gcs), 0.0)
    assert core.values["FS_GCS_ENABLE"] == 1 and int_as_mavsdk_reads_it(out[0].param_value) == 1
    # a client that sends the value itself types it REAL32 (MAVProxy for other autopilots)
    core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", 2.0,
                                                   mav.MAV_PARAM_TYPE_REAL32), MAVPROXY), 0.0)
    assert core.values["FS_GCS_ENABLE"] == 2
    out = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.25,
                                                         mav.MAV_PARAM_TYPE_REAL32), gcs), 0.0)
    assert core.values["COM_OF_LOSS_T"] == 0.25 and out[0].param_value == 0.25
    # MAVSDK's refusal of set_param_int(2) was a C cast read bytewise: 2.8e-45
    bad = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", int_as_mavsdk_sends_it(3),
                                                         mav.MAV_PARAM_TYPE_INT32), gcs), 0.0)
    assert int_as_mavsdk_reads_it(bad[0].param_value) == 2 and "FS_GCS_ENABLE: 3 outside" in texts(bad)[0]
    core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"GCS_SYSID_LO", 250.0, mav.MAV_PARAM_TYPE_REAL32), gcs), 0.0)
    refused = core.handle(wire(mav.MAVLink_param_set_message(
        1, 1, b"GCS_SYSID_HI", int_as_mavsdk_sends_it(249), mav.MAV_PARAM_TYPE_INT32), (250, 1)), 0.0)
    assert core.values["GCS_SYSID_HI"] == 255 and texts(refused)        # LO <= HI holds
    assert core.rejected["bad_param_value"] == 2


# -- 3, 4: who may command, the answers, broadcast -----------------------------------------------

def test_a_ground_station_commands_and_a_stranger_is_answered_denied(core):
    assert acks(core.handle(wire(arm(), MAVSDK_GCS), 0.0)) == [mav.MAV_RESULT_ACCEPTED] and core.armed
    assert core.owner == MAVSDK_GCS
    stranger = (77, 190)
    out = core.handle(wire(arm(0), stranger), 0.1)
    assert acks(out) == [mav.MAV_RESULT_DENIED] and core.armed
    assert "system 77 refused" in texts(out)[0]
    hold = cmd(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    assert acks(core.handle(wire(hold, stranger), 0.2)) == [mav.MAV_RESULT_DENIED]
    set_iv = cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ODOMETRY, 1e6)
    assert acks(core.handle(wire(set_iv, stranger), 0.2)) == [mav.MAV_RESULT_DENIED]
    held = core.handle(wire(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 9.0, 9), stranger), 0.2)
    assert held[0].param_value == 1.0 and core.values["COM_OF_LOSS_T"] == 1.0   # PARAM_VALUE: held
    assert acks(core.handle(wire(cmd(mav.MAV_CMD_NAV_TAKEOFF), MAVSDK_GCS), 0.3)) == [mav.MAV_RESULT_UNSUPPORTED]
    # anyone reads
    req = cmd(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert acks(core.handle(wire(req, stranger), 0.3)) == [mav.MAV_RESULT_ACCEPTED]
    assert acks(core.handle(wire(hold, MAVSDK_GCS), 0.4)) == [mav.MAV_RESULT_ACCEPTED]
    assert acks(core.handle(wire(arm(0), MAVPROXY), 0.5)) == [mav.MAV_RESULT_ACCEPTED] and not core.armed
    assert core.rejected["wrong_sysid"] == 4


def test_ground_station_ids_are_settable(core):
    narrow = build_vehicle(PAPER, 1, lockstep=False, gcs_sysids=parse_gcs_sysids("250-252"))[0]
    assert acks(narrow.handle(wire(arm(), MAVSDK_GCS), 0.0)) == [mav.MAV_RESULT_DENIED]
    assert acks(narrow.handle(wire(arm(), (251, 1)), 0.0)) == [mav.MAV_RESULT_ACCEPTED]
    assert acks(narrow.handle(wire(arm(0), AGENT), 0.1)) == [mav.MAV_RESULT_ACCEPTED]   # the controller
    assert parse_gcs_sysids("200") == (200, 200)
    for bad in ("9-3", "0-10", "x", "250-256"):
        with pytest.raises(ValueError, match="--gcs-sysids"):
            parse_gcs_sysids(bad)


def test_target_zero_is_a_broadcast(core):
    listed = core.handle(wire(mav.MAVLink_param_request_list_message(0, 0), MAVSDK_GCS), 0.0)
    assert [m.get_type() for m in listed] == ["PARAM_VALUE"] * 6
    assert acks(core.handle(wire(arm(target=(0, 0))), 0.0)) == [mav.MAV_RESULT_ACCEPTED] and core.armed
    assert acks(core.handle(wire(arm(0, target=(1, 0))), 0.1)) == [mav.MAV_RESULT_ACCEPTED]
    core.handle(wire(arm()), 0.2)
    core.handle(wire(mav.MAVLink_manual_control_message(0, 500, 0, 500, 0, 0)), 0.2)
    assert core.u_hold[0] == pytest.approx(0.5 * core.u_max[0])
    for other in ((2, 0), (2, 1), (1, 5)):
        assert core.handle(wire(arm(0, target=other)), 0.3) == [] and core.armed
    assert core.rejected == {"other_target": 3}


# -- 5: the failsafe watches the controller that armed ------------------------------------------

def test_failsafe_watches_the_system_and_component_that_armed(core):
    """The agent (255/191) arms and dies; MAVProxy (255/230) keeps sending heartbeats: the
    vehicle disarms FS_GCS_TIMEOUT after the agent's last heartbeat, not never."""
    core.handle(wire(arm(), AGENT), 0.0)
    timeout = core.values["FS_GCS_TIMEOUT"]
    t_last = 2.0
    disarmed_at = None
    for j in range(1, 100):
        t = 0.1 * j
        if t <= t_last + 1e-9 and j % 10 == 0:
            core.handle(wire(heartbeat(), AGENT), t)
        if j % 10 == 5:
            core.handle(wire(heartbeat(), MAVPROXY), t)
        core.failsafes(t)
        if not core.armed and disarmed_at is None:
            disarmed_at = t
    assert disarmed_at is not None and t_last + timeout < disarmed_at <= t_last + timeout + 0.1 + 1e-9
    assert any("no controller heartbeat" in s for s in core.statustexts)


def test_failsafe_follows_a_ground_station_that_armed(core):
    core.handle(wire(arm(), MAVSDK_GCS), 0.0)
    for t in np.arange(1.0, 12.0, 1.0):
        core.handle(wire(heartbeat(), MAVSDK_GCS), t)
        core.handle(wire(heartbeat(), AGENT), t)
        core.failsafes(t)
        assert core.armed, t
    core.failsafes(11.0 + core.values["FS_GCS_TIMEOUT"] + 0.01)
    assert not core.armed


# -- 9: what a ground station sends and expects --------------------------------------------------

def test_modes_in_px4_layout_set_by_command_or_set_mode(core, lockstep_core):
    hb = core.message(mav.MAVLINK_MSG_ID_HEARTBEAT)
    assert hb.custom_mode == MODE_OFFBOARD != 0 and hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    core.handle(wire(arm()), 0.0)
    core.handle(wire(mav.MAVLink_manual_control_message(1, 500, 0, 500, 0, 0)), 0.0)
    assert core.u_hold[0] > 0
    out = core.handle(wire(mav.MAVLink_set_mode_message(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_HOLD),
                           MAVPROXY), 0.1)
    assert [(m.command, m.result) for m in out if m.get_type() == "COMMAND_ACK"] == [
        (mav.MAVLINK_MSG_ID_SET_MODE, mav.MAV_RESULT_ACCEPTED)]
    assert texts(out) == ["mode HOLD"] and np.all(core.u_hold == 0)
    assert core.message(mav.MAVLINK_MSG_ID_HEARTBEAT).custom_mode == MODE_HOLD
    core.handle(wire(mav.MAVLink_manual_control_message(1, 500, 0, 500, 0, 0)), 0.2)
    assert np.all(core.u_hold == 0) and core.rejected["hold_mode"] == 1
    bad = cmd(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9, 0)
    assert acks(core.handle(wire(bad, MAVSDK_GCS), 0.3)) == [mav.MAV_RESULT_DENIED]
    back = cmd(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert acks(core.handle(wire(back, MAVSDK_GCS), 0.3)) == [mav.MAV_RESULT_ACCEPTED]
    assert core.mode == MODE_OFFBOARD
    # lockstep: held, time goes on (the handshake does), with zero thrust
    ls = lockstep_core
    ls.handle(wire(arm()), 0.0)
    ls.handle(wire(cmd(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3), MAVSDK_GCS), 0.0)
    sp = mav.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0, 0, 0, 0.5, 0, 0, 0, 0])
    out = ls.handle(wire(sp), 0.0)
    assert ls.k == 1 and out[-1].get_type() == "ODOMETRY" and np.all(ls.u_applied == 0)


def test_command_int_ping_timesync_and_the_mission_protocol_answered(core):
    ci = mav.MAVLink_command_int_message(1, 1, 0, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    assert acks(core.handle(wire(ci, MAVSDK_GCS), 0.0)) == [mav.MAV_RESULT_ACCEPTED] and core.armed
    ping = core.handle(wire(mav.MAVLink_ping_message(123456, 7, 0, 0), MAVSDK_GCS), 1.5)
    assert [(m.time_usec, m.seq, m.target_system, m.target_component) for m in ping] == [(123456, 7, 245, 190)]
    ts = core.handle(wire(mav.MAVLink_timesync_message(0, 987654321), MAVSDK_GCS), 1.5)
    assert [(m.tc1, m.ts1) for m in ts] == [(1_500_000_000, 987654321)]
    assert core.handle(wire(mav.MAVLink_timesync_message(5, 6), MAVSDK_GCS), 1.5) == []
    for mtype in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY):
        out = core.handle(wire(mav.MAVLink_mission_request_list_message(0, 0, mtype), MAVSDK_GCS), 2.0)
        assert [(m.get_type(), m.count, m.mission_type, m.target_system) for m in out] == [
            ("MISSION_COUNT", 0, mtype, 245)]
    upload = core.handle(wire(mav.MAVLink_mission_count_message(1, 1, 3, 0), MAVSDK_GCS), 2.0)
    assert [m.type for m in upload] == [mav.MAV_MISSION_UNSUPPORTED]
    clear = core.handle(wire(mav.MAVLink_mission_clear_all_message(1, 1, 0), MAVSDK_GCS), 2.0)
    assert [m.type for m in clear] == [mav.MAV_MISSION_ACCEPTED]
    item = core.handle(wire(mav.MAVLink_mission_request_int_message(1, 1, 0, 0), MAVSDK_GCS), 2.0)
    assert [m.type for m in item] == [mav.MAV_MISSION_INVALID_SEQUENCE]
    denied = core.handle(wire(mav.MAVLink_mission_count_message(1, 1, 3, 0), (77, 1)), 2.0)
    assert [m.type for m in denied] == [mav.MAV_MISSION_DENIED]


def test_setpoints_the_vehicle_does_not_take_are_counted_and_said_once(core):
    core.handle(wire(arm()), 0.0)
    unsupported = [mav.MAVLink_rc_channels_override_message(1, 1, *([1500] * 8)),
                   mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0),
                   mav.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)]
    said = []
    for _ in range(2):
        for m in unsupported:
            said += texts(core.handle(wire(m), 0.1))
    assert core.rejected["unsupported_setpoint"] == 6 and len(said) == 3
    assert all("unsupported" in s for s in said) and np.all(core.u_hold == 0)
    core.handle(wire(mav.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 9), (2, 1)), 0.1)
    core.handle(wire(mav.MAVLink_request_data_stream_message(1, 1, 0, 4, 1), MAVPROXY), 0.1)
    assert core.ignored == {"GPS_RAW_INT": 1, "REQUEST_DATA_STREAM": 1}


def test_ftp_answered_nak_so_a_ground_station_falls_back(core):
    req = struct.pack("<HBBBBBBI", 41, 3, 4, 13, 0, 0, 0, 0) + b"@PARAM/param.pck"
    out = core.handle(wire(mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req.ljust(251, b"\0"))),
                           MAVPROXY), 0.0)
    reply = bytes(out[0].payload)
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", reply)
    assert (seq, session, opcode, size, req_opcode, reply[12]) == (42, 3, 129, 1, 4, 10)   # NAK FileNotFound
    assert (out[0].target_system, out[0].target_component) == MAVPROXY


def test_the_telemetry_a_ground_station_shows(core):
    core.x[0, 3:7] = [math.cos(0.3), 0.0, 0.0, math.sin(0.3)]         # yawed 0.6 rad
    core.x[0, 7:10] = [1.5, 0.0, 0.1]
    att = core.message(mav.MAVLINK_MSG_ID_ATTITUDE)
    np.testing.assert_allclose([att.roll, att.pitch, att.yaw],
                               rot_to_rpy(quat_to_rot(core.x[:, 3:7]))[0], atol=1e-12)
    assert att.yaw == pytest.approx(0.6)
    hud = core.message(mav.MAVLINK_MSG_ID_VFR_HUD)
    assert hud.airspeed == pytest.approx(np.linalg.norm([1.5, 0, 0.1]))
    assert hud.heading == int(math.degrees(0.6)) and hud.climb == pytest.approx(-0.1)
    home = core.message(mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert (home.x, home.y, home.z) == tuple(core.home_ned_m) and home.latitude != 0
    bat = core.message(mav.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert bat.voltages[0] == 48_000 and bat.battery_remaining == -1
    sys_status = core.message(mav.MAVLINK_MSG_ID_SYS_STATUS)
    assert sys_status.voltage_battery == 48_000                       # not 65535: "65.535 V"
    streamed = {m.get_type() for m in core.due(0.0)}
    assert {"ATTITUDE", "VFR_HUD", "HOME_POSITION", "BATTERY_STATUS"} <= streamed
    for msgid in core.interval_s:
        core.message(msgid).pack(cm.new_mav(1, 1))


def test_sys_status_counters_wrap_and_drop_rate_reports_the_share_refused(core):
    core.rejected["bad_crc"] = 70_000
    core.rejected["unsigned"] = 10
    s = core.message(mav.MAVLINK_MSG_ID_SYS_STATUS)
    assert s.errors_count1 == 70_000 - 65_536 and s.errors_count2 == 10
    assert s.errors_comm == (70_010) % 65_536 and s.drop_rate_comm == 10_000
    for _ in range(30):
        core.handle(wire(heartbeat()), 0.0)
    core.rejected["bad_crc"] += 10
    assert core.message(mav.MAVLINK_MSG_ID_SYS_STATUS).drop_rate_comm == 2500      # 10 of 40


# -- 8: signing gate and peers --------------------------------------------------------------------

def test_a_signed_frame_far_ahead_is_noted_and_moves_the_gate_a_bounded_way():
    key = bytes(range(32))
    now = 1.9e9
    gate = cm.SignatureGate(key, unix_time=lambda: now)
    parse = lambda buf: cm.Receiver().feed(buf)[0]          # noqa: E731
    ahead = cm.new_mav(*MAVPROXY, key)
    ahead.signing.timestamp = cm.signing_timestamp(now + 3600.0)
    assert gate.check(parse(cm.pack(heartbeat(), ahead, unix_time=lambda: now))) is None
    assert gate.check(parse(cm.pack(heartbeat(), ahead, unix_time=lambda: now))) is None  # its stream goes on
    assert len(gate.notices) == 1 and "3600 s ahead" in gate.notices[0]
    assert gate.timestamp <= cm.signing_timestamp(now + cm.MAX_AHEAD_S)
    restarted = cm.new_mav(*AGENT, key)                      # a new stream on a right clock
    restarted.signing.timestamp = cm.signing_timestamp(now)
    assert gate.check(parse(cm.pack(heartbeat(), restarted, unix_time=lambda: now))) is None
    old = cm.new_mav(*MAVSDK_GCS, key)
    old.signing.timestamp = cm.signing_timestamp(now - 120.0)
    assert gate.check(parse(heartbeat().pack(old))) == "replay"


def test_strangers_do_not_push_a_ground_station_out_of_the_peer_table():
    wall = [0.0]
    link = cm.UdpLink("udpin:127.0.0.1:0", wall=lambda: wall[0])
    try:
        assert link.heard_from(("127.0.0.1", 5000), priority=1)
        for i in range(20):
            wall[0] += 0.1
            link.heard_from(("127.0.0.1", 6000 + i), priority=0)
        assert ("127.0.0.1", 5000) in link.peers and len(link.peers) == link.MAX_PEERS
        assert link.peer_refusals["peer_evicted"] == 20 - (link.MAX_PEERS - 1)
        full = [("127.0.0.1", 7000 + i) for i in range(link.MAX_PEERS)]
        for a in full:                                          # ground stations fill it
            link.heard_from(a, priority=1)
        assert ("127.0.0.1", 6019) not in link.peers and not link.heard_from(("127.0.0.1", 9999), 0)
        assert link.peer_refusals["peer_refused"] == 1
        wall[0] += link.PEER_TIMEOUT_S + 1                      # silent peers expire
        assert link.heard_from(("127.0.0.1", 9999), 0) and link.peers == [("127.0.0.1", 9999)]
    finally:
        link.close()


def test_garbage_is_told_apart_without_the_parser():
    rng = np.random.default_rng(24)
    good = cm.pack(heartbeat(), cm.new_mav(*AGENT))
    assert cm.datagram_precheck(good) is None
    assert cm.datagram_precheck(good[:-1]) == "truncated"
    assert cm.datagram_precheck(b"") == "bad_frame" and cm.datagram_precheck(b"\x00" + good) == "bad_frame"
    rx = cm.Receiver()
    for _ in range(3000):
        rx.feed(rng.bytes(int(rng.integers(1, 280))))
    assert rx.accepted == 0 and rx.rejected["bad_frame"] > 2800
    assert rx.feed(good)[0].get_type() == "HEARTBEAT"


# -- 6: saturation ---------------------------------------------------------------------------------

def test_saturation_is_the_command_beyond_the_limit_not_a_float32_difference():
    """What the Zenoh plant applies (the command clipped to the limits) and what a MAVLink
    vehicle applies (normalised, float32 on the wire, clipped, scaled back) give the same
    saturated ticks."""
    rng = np.random.default_rng(6)
    u_max = np.array([2000.0, 20000.0, 20000.0])
    u_cmd = rng.normal(size=(400, 3, 3)) * u_max * 0.6            # some beyond the limits
    u_cmd[:10] = u_max * np.array([1.0, -1.0, 0.999999])          # at the limit: not saturated
    zenoh = np.clip(u_cmd, -u_max, u_max)
    mavlink = np.stack([[cm.u_from_controls(np.float32(cm.controls_from_u(u, u_max)), u_max)
                         for u in row] for row in u_cmd])
    assert np.any(mavlink != u_cmd)                               # the float32 round trip
    beyond = np.any(np.abs(u_cmd) > u_max, axis=2)
    assert 0 < beyond.sum() < beyond.size
    np.testing.assert_array_equal(saturated_ticks(u_cmd, zenoh), beyond)
    np.testing.assert_array_equal(saturated_ticks(u_cmd, mavlink), beyond)
