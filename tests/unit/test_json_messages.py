"""The JSON message classes of cpf.wire: the bytes they encode are the bytes the processes put on
the bus before they were types (recordings and lockstep runs unchanged), their decoder counts
what it refuses, and their schemas come from their fields."""

import orjson
import pytest

from cpf import jsonmsg
from cpf.jsonmsg import JsonDecoder
from cpf.wire import (CLOCK_SCHEMA, TELEMETRY_SCHEMA, AcousticIdle, ClockTick, LinkEvent, Telemetry,
                      VehicleEvent, schema_problem)

TELEMETRY = {   # the agent's dict, in its order (lockstep: no late_ms, no mavlink)
    "vehicle": 2, "k": 17, "t_s": 1.7, "gamma": 80.25, "gamma_dot": 0.5, "z": -0.001,
    "p_ned_m": [1.0, -2.5, 3.0], "rpy_rad": [0.0, 0.01, 1.5], "v_body_m_s": [1.5, 0.0, 0.01],
    "omega_body_rad_s": [0.0, 0.0, 0.02], "e_body_m": [0.1, 0.2, 0.3], "e_norm_m": 0.374,
    "phi": [0.0, 0.1, 0.2], "z2": [0.01, 0.02], "V": 0.5, "u_cmd": [10.0, 0.5, -0.25],
    "heard": [1, 3], "ages_s": {"1": 0.1, "3": 0.2}, "overruns": 0, "compute_ms": 0.25,
    "published": 18, "rejected": {"crc": 1}, "estimator": "symmetric",
    "transmit_mode": "periodic", "sent": True, "packets_sent": 18, "packets_refused": {},
    "plant_alive": True}


def test_telemetry_bytes_are_the_agents_dict():
    assert jsonmsg.encode(Telemetry(**TELEMETRY)) == orjson.dumps(TELEMETRY)
    realtime = {**TELEMETRY}
    realtime.pop("plant_alive")
    realtime.update(late_ms=0.4, plant_alive=False, mavlink={"sent": 3})
    assert jsonmsg.encode(Telemetry(**realtime)) == orjson.dumps(realtime)


@pytest.mark.parametrize("msg, wire", [
    (LinkEvent(t_s=0.1, event="delivered", src=1, dst=2, reason="", delay_s=0.25),
     {"t_s": 0.1, "event": "delivered", "src": 1, "dst": 2, "reason": "", "delay_s": 0.25}),
    (LinkEvent(t_s=0.2, event="edge_down", src=1, dst=2),
     {"t_s": 0.2, "event": "edge_down", "src": 1, "dst": 2}),
    (LinkEvent(t_s=0.3, event="control", detail='{"op": "cut"}'),
     {"t_s": 0.3, "event": "control", "detail": '{"op": "cut"}'}),
    (ClockTick(k=3, t_s=0.30000000000000004, delivered={"1": 2}),
     {"k": 3, "t_s": 0.30000000000000004, "delivered": {"1": 2}}),
    (ClockTick(k=0, t_s=0.0, epoch_unix_s=1.7e9), {"k": 0, "t_s": 0.0, "epoch_unix_s": 1.7e9}),
    (VehicleEvent(event="finished", t_s=400.0, vehicle=1, what="4000 ticks"),
     {"event": "finished", "t_s": 400.0, "vehicle": 1, "what": "4000 ticks"}),
    (AcousticIdle(k=5), {"k": 5}),
])
def test_message_bytes_are_the_processes_dicts(msg, wire):
    assert jsonmsg.encode(msg) == orjson.dumps(wire)
    assert jsonmsg.from_obj(type(msg), orjson.loads(jsonmsg.encode(msg))) == msg


def test_the_decoder_counts_what_it_refuses_and_never_raises():
    dec = JsonDecoder(Telemetry)
    good = orjson.dumps(TELEMETRY)
    bad = [b"\xff", b"[1]", b"{}", orjson.dumps({**TELEMETRY, "heard": 5}),
           orjson.dumps({**TELEMETRY, "k": True}), orjson.dumps({**TELEMETRY, "p_ned_m": [1.0, 2.0]}),
           orjson.dumps({**TELEMETRY, "estimator": "psychic"}), b'{"vehicle": NaN}']
    assert dec.decode(good) == Telemetry(**TELEMETRY)
    assert all(dec.decode(b) is None for b in bad)
    assert dec.accepted == 1 and dec.rejected == {"not_json_object": 3, "unfit": 5}
    extra = dec.decode(orjson.dumps({**TELEMETRY, "forged": True}))   # extra keys are ignored
    assert extra == Telemetry(**TELEMETRY)


def test_schemas_come_from_the_fields():
    assert TELEMETRY_SCHEMA["title"] == "cpf.Telemetry"
    assert TELEMETRY_SCHEMA["required"] == ["vehicle", "k", "t_s", "gamma", "gamma_dot", "z",
                                            "p_ned_m", "e_norm_m", "heard"]
    assert TELEMETRY_SCHEMA["properties"]["p_ned_m"] == {
        "type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
        "description": "position, NED [m]"}
    assert CLOCK_SCHEMA["properties"]["delivered"]["additionalProperties"] == {"type": "integer"}
    assert schema_problem(TELEMETRY, TELEMETRY_SCHEMA) is None
    assert jsonmsg.problem(Telemetry, {**TELEMETRY, "heard": 5}) == "heard: expected an array of integers"
