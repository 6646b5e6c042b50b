"""Well-formed MAVLink messages with arbitrary field values (NaN, infinities, extremes, any
system id) never make the vehicle raise, never put a non-finite or out-of-limit command on
the plant, and never step it except on a setpoint it accepted.

Random bytes almost never pass the CRC (tests/integration/test_mavlink_hil.py sends 10,000);
these messages do, so they reach ``VehicleCore.handle``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cpf import mavlink as cm
from sim_backend.mavlink_process import build_vehicle

mav = cm.mavlink
PAPER = str(Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml")
KINDS = [mav.MAVLink_heartbeat_message, mav.MAVLink_command_long_message,
         mav.MAVLink_set_actuator_control_target_message, mav.MAVLink_manual_control_message,
         mav.MAVLink_param_set_message, mav.MAVLink_param_request_read_message,
         mav.MAVLink_param_request_list_message]
INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
              "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
              "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1)}
COMMANDS = [mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
            mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 65535]


def _field(name: str, ftype: str, length: int):
    if ftype == "char":
        return st.sampled_from([b"COM_OF_LOSS_T", b"FS_GCS_TIMEOUT", b"FS_GCS_ENABLE",
                                b"SYSID_MYGCS", b"", b"\xff\xfe", b"X" * 16])
    if ftype in ("float", "double"):
        one = st.one_of(st.floats(width=32), st.sampled_from([0.0, 1.0, -1.0, 0.5, 1.0000001]))
    elif name == "command":
        one = st.sampled_from(COMMANDS)
    elif name in ("target_system", "target", "target_component"):
        one = st.sampled_from([0, 1, 2, 255])
    else:
        lo, hi = INT_RANGES[ftype]
        one = st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0, 1]))
    return st.lists(one, min_size=length, max_size=length) if length else one


def _message(cls):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    fields = [_field(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return st.tuples(*fields).map(lambda values: cls(*values))


MESSAGE = st.one_of(*[_message(c) for c in KINDS])
SENDER = st.sampled_from([cm.DEFAULT_CONTROLLER_SYSID, 1, 77])


@settings(max_examples=120, deadline=None)
@given(st.booleans(), st.lists(st.tuples(SENDER, MESSAGE), min_size=1, max_size=40))
def test_any_well_formed_message_is_handled_or_counted(lockstep, traffic):
    core, _ = build_vehicle(PAPER, 1, lockstep=lockstep)
    arm = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                           0, 0, 0, 0, 0, 0)
    encoders = {s: cm.new_mav(s, cm.CONTROLLER_COMPID) for s in (cm.DEFAULT_CONTROLLER_SYSID, 1, 77)}
    out = cm.new_mav(1, 1)
    rx = cm.Receiver()
    t = 0.0
    for sender, msg in [(cm.DEFAULT_CONTROLLER_SYSID, arm)] + traffic:
        try:
            frame = msg.pack(encoders[sender])
        except Exception:  # noqa: BLE001 - pymavlink refuses to pack it: nothing to send
            continue
        k_before, setpoints_before = core.k, core.setpoints
        for m in rx.feed(frame):
            for reply in core.handle(m, t) + core.failsafes(t):
                reply.pack(out)                     # every answer can be sent
        if not lockstep:
            core.step(0.01)
        assert core.k - k_before == (core.setpoints - setpoints_before if lockstep else 0)
        assert np.all(np.isfinite(core.u_hold)) and np.all(np.abs(core.u_hold) <= core.u_max + 1e-9)
        assert np.all(np.isfinite(core.x))
        t += 0.01
    for msgid in list(core.interval_s):
        core.message(msgid).pack(out)
    assert rx.rejected == {}
