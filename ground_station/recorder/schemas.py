"""What each channel of a recording holds: the kind of a key, its JSON Schema (from the message
classes of ``cpf.wire``), and the JSON message recorded for a payload.

Kinds: telemetry, event, disturb, links, clock, alarm (JSON messages, checked against their class),
state, cmd, acoustic (binary payloads, decoded and written as JSON), ``mavlink:<NAME>`` (the
MAVLink dialect's schema), raw (a key that is not cpf's: the payload as hex). A payload that does
not decode is recorded as ``{"raw_hex", "valid": false, "reason"}``, a form every channel's schema
admits (``channel_schema``).
"""

from __future__ import annotations

import functools

from cpf import jsonmsg, keys
from cpf.wire import (AlarmEvent, ClockTick, CommandMsg, LinkEvent, OperatorCommand, PacketDecoder,
                      PacketRecord, RawRecord, SealedDecoder, StateMsg, Telemetry, Undecodable, VehicleEvent,
                      decode_json, encode_json, schema_problem)

MESSAGE_CLASSES = {"telemetry": Telemetry, "event": VehicleEvent, "links": LinkEvent,
                   "clock": ClockTick, "state": StateMsg, "cmd": CommandMsg, "acoustic": PacketRecord,
                   "alarm": AlarmEvent, "operator": OperatorCommand, "raw": RawRecord}
"""The message class of each kind of channel cpf defines (disturb and mavlink: see schema_of)."""

SCHEMAS = {kind: jsonmsg.json_schema(cls) for kind, cls in MESSAGE_CLASSES.items()}
CLASS_BY_TITLE = {schema["title"]: MESSAGE_CLASSES[kind] for kind, schema in SCHEMAS.items()}
"""Schema title (as a recording names it) -> message class."""

_INVALID_PROPERTIES = jsonmsg.json_schema(Undecodable)["properties"]
_JSON_KINDS = {"telemetry": Telemetry, "event": VehicleEvent, "links": LinkEvent, "clock": ClockTick,
               "alarm": AlarmEvent, "operator": OperatorCommand}


def channel_schema(schema: dict) -> dict:
    """A channel's schema: the message as specified, or an undecodable payload kept as
    {"raw_hex", "valid": false, "reason"}."""
    out = {k: v for k, v in schema.items() if k != "required"}
    out["properties"] = {**schema["properties"], **_INVALID_PROPERTIES}
    out["anyOf"] = [{"required": list(schema["required"])}, {"required": ["raw_hex", "valid"]}]
    return out


def classify(fleet: str, key: str) -> tuple[str, int | None]:
    """The kind of a key (a key of SCHEMAS, ``disturb`` or ``mavlink:<NAME>``) and the vehicle
    id it names, if any (``cpf.keys.parse``); raw for keys that are not this fleet's."""
    parsed = keys.parse(key)
    if parsed is None or parsed.fleet != fleet:
        return "raw", None
    kind = parsed.kind
    if kind == "mavlink":
        try:
            mavlink_schema(parsed.name)
        except KeyError:
            return "raw", None
        return "mavlink:" + parsed.name, parsed.vehicle
    if kind in keys.VEHICLE_KINDS:
        return kind, parsed.vehicle
    if kind in ("acoustic_tx", "acoustic_rx"):
        return "acoustic", None
    if kind in ("links", "clock"):
        return kind, None
    if kind == "alarms":
        return "alarm", None
    return "raw", None


@functools.lru_cache(maxsize=None)
def mavlink_schema(name: str) -> dict:
    """The JSON Schema of a MAVLink message relayed by an agent (KeyError if not in the dialect)."""
    from cpf.mavlink import json_schema

    return json_schema(name)


@functools.lru_cache(maxsize=None)
def disturbance_schema() -> dict:
    """JSON Schema of a live disturbance (``cpf.scenario.DisturbanceSpec``, from pydantic)."""
    from pydantic import TypeAdapter

    from cpf.scenario import DisturbanceSpec

    schema = TypeAdapter(DisturbanceSpec).json_schema()
    return {"title": "cpf.Disturbance", "description": "A disturbance sent live to a plant "
            "(cpf gs disturb): a disturbances: entry of the scenario; start_s/t_s default to "
            "the plant's time of receipt.", "type": "object", "properties": {"type": {
                "type": "string", "enum": ["current", "thrust_loss", "push"]}},
            "required": ["type"], "$defs": schema.get("$defs", {}), "oneOf": schema.get("oneOf", [])}


def schema_of(kind: str) -> dict:
    """The schema of a kind of channel (``mavlink:<NAME>`` for MAVLink messages)."""
    if kind == "disturb":
        return disturbance_schema()
    if kind.startswith("mavlink:"):
        return mavlink_schema(kind.split(":", 1)[1])
    return SCHEMAS[kind]


# ---- payload -> the recorded JSON -----------------------------------------------------------

_ANY_SENDER = frozenset(range(1 << 16))


def _invalid(payload: bytes, reason: str) -> bytes:
    return encode_json({"raw_hex": payload.hex(), "valid": False, "reason": reason})


def to_message(kind: str, vehicle: int | None, payload: bytes) -> tuple[bytes, dict | None]:
    """The JSON message recorded for one payload, and its decoded object (None when the payload
    did not decode and the record is the {"raw_hex", "valid": false} form); never raises."""
    cls = _JSON_KINDS.get(kind)
    if cls is not None or kind == "disturb" or kind.startswith("mavlink:"):
        obj = decode_json(payload)      # refuses NaN/Infinity, which JSON does not have
        if obj is None:
            return _invalid(payload, "not_json_object"), None
        # "heard": 5 is not a telemetry: cpf's own kinds by their class's compiled checks
        problem = jsonmsg.problem(cls, obj) if cls is not None else schema_problem(obj, schema_of(kind))
        if problem:
            return _invalid(payload, problem), None
        return payload, obj
    if kind in ("state", "cmd"):
        dec = SealedDecoder("state" if kind == "state" else "command", vehicle)
        msg = dec.decode(payload)
        if msg is None:
            return _invalid(payload, next(iter(dec.rejected))), None
        if kind == "state":
            obj = {"vehicle": msg.vehicle, "k": msg.k, "t_s": msg.t_s,
                   "x": list(msg.x), "u_applied": list(msg.u_applied)}
        else:
            obj = {"vehicle": msg.vehicle, "k": msg.k, "t_s": msg.t_s, "u": list(msg.u)}
        return encode_json(obj), obj    # as StateMsg / CommandMsg in field order
    if kind == "acoustic":
        dec = PacketDecoder(_ANY_SENDER)
        pkt = dec.decode(payload)
        if pkt is None:
            return _invalid(payload, next(iter(dec.rejected))), None
        obj = {"sender": pkt.sender, "seq": pkt.seq, "t_s": pkt.t_s, "gamma": pkt.gamma,
               "gamma_dot": pkt.gamma_dot, "raw_hex": payload.hex(), "valid": True}
        return encode_json(obj), obj
    obj = {"raw_hex": payload.hex()}
    return encode_json(obj), obj


def to_json(kind: str, vehicle: int | None, payload: bytes) -> bytes:
    """The JSON message recorded for one payload (never raises)."""
    return to_message(kind, vehicle, payload)[0]


def typed_message(kind: str, obj: dict):
    """A decoded telemetry message (``to_message``'s object, already checked against its
    class) as the typed ``cpf.wire.Telemetry`` every reader uses; other kinds as they are."""
    if kind == "telemetry":
        return jsonmsg.from_obj(Telemetry, obj)
    return obj
