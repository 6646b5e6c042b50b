"""Issue 8: arbitrary bytes and arbitrary JSON into every decoder and every queryable handler
never raise (they refuse, count, and answer ok: false), and the scenario parser raises nothing
but ScenarioError."""

from __future__ import annotations

import json
import struct
import zlib
from collections import OrderedDict

import orjson
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpf.bus import InMemoryBus
from cpf.errors import ScenarioError
from cpf.proc import EpochListener
from cpf.scenario import _eval_angle, parse_scenario
from cpf.wire import (CLOCK_SCHEMA, LINK_EVENT_SCHEMA, STATE_SCHEMA, TELEMETRY_SCHEMA,
                      PacketDecoder, SealedDecoder, decode_json, schema_problem)
from cpf.zbus import ZenohBus
from ground_station.recorder import SCHEMAS, to_message
from cpf import jsonmsg
from ground_station.recorder.schemas import CLASS_BY_TITLE, MESSAGE_CLASSES
from ground_station.recording import _decode
from ground_station.status import FleetModel
from cpf.links import AlwaysUp
from netem.links import LinkPlan
from netem.control import LinkControl
from netem.relay import AcousticRelay
from vehicle_agent.neighbours import EstimatorSpec, NeighbourTable

SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-2**70, max_value=2**70)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=30)

# JSON objects shaped like our messages, with arbitrary values under the real keys
_KEYS = sorted({k for s in SCHEMAS.values() for k in s["properties"]} | {"op", "edge", "groups", "model", "epoch_unix_s", "delivered"})
message_like = st.dictionaries(st.sampled_from(_KEYS), json_values, max_size=12)
any_json = json_values | message_like


def _json_bytes(value) -> bytes:
    return json.dumps(value).encode()


def _sealed(fmt: str, values) -> bytes:
    body = struct.pack(fmt, *values)
    return body + struct.pack("<I", zlib.crc32(body))


# well-formed (right length and CRC) binary messages with arbitrary fields
u32 = st.integers(0, 2**32 - 1)
f64 = st.floats(allow_nan=True, allow_infinity=True, width=64)
packets = st.tuples(st.integers(0, 255), st.integers(0, 65535), u32, f64, f64,
                    st.floats(width=32)).map(lambda v: _sealed("<BHIddf", v))
states = st.tuples(st.integers(0, 255), st.integers(0, 65535), u32,
                   *([f64] * 17)).map(lambda v: _sealed("<BHId13d3d", v))
commands = st.tuples(st.integers(0, 255), st.integers(0, 65535), u32,
                     *([f64] * 4)).map(lambda v: _sealed("<BHId3d", v))
payloads = st.binary(max_size=200) | packets | states | commands | any_json.map(_json_bytes)
windows = st.tuples(st.none() | st.integers(-5, 2**33), st.none() | st.integers(-5, 2**33))


@SETTINGS
@given(st.lists(payloads, max_size=20), windows)
def test_binary_decoders_never_raise(items, window):
    pkt = PacketDecoder.for_senders([1, 2, 3])
    pkt.expect(*window)
    decs = [SealedDecoder("state", 1), SealedDecoder("command", 1), SealedDecoder("state", None)]
    for d in decs:
        d.expect(*window)
    table = NeighbourTable(1, (2, 3), 0.1, EstimatorSpec("symmetric", 0.5, 0.1))
    for data in items:
        got = pkt.decode(data, expected_sender=2)
        assert got is None or (got.sender == 2 and (window[1] is None or got.seq <= window[1]))
        for d in decs:
            msg = d.decode(data)
            assert msg is None or (window[0] is None or msg.k >= window[0])
        table.receive(data, 3)
    n = len(items)
    assert pkt.accepted + sum(pkt.rejected.values()) == n
    for d in decs:
        assert d.accepted + sum(d.rejected.values()) == n


@SETTINGS
@given(payloads)
def test_json_decoding_and_schema_checks_never_raise(data):
    obj = decode_json(data)
    assert obj is None or isinstance(obj, dict)
    for schema in (TELEMETRY_SCHEMA, LINK_EVENT_SCHEMA, CLOCK_SCHEMA, STATE_SCHEMA, *SCHEMAS.values()):
        problem = schema_problem(obj, schema)
        assert problem is None or isinstance(problem, str)
    for name in (*CLASS_BY_TITLE, "foxglove.PoseInFrame"):
        rec = _decode(data, CLASS_BY_TITLE.get(name))
        assert isinstance(rec, dict)
        if rec.get("valid") is not False and name in CLASS_BY_TITLE:
            assert schema_problem(rec, jsonmsg.json_schema(CLASS_BY_TITLE[name])) is None


@SETTINGS
@given(st.sampled_from(sorted(MESSAGE_CLASSES)), any_json)
def test_a_message_class_and_its_schema_agree(kind, obj):
    """The compiled checks of a message class accept exactly what its generated schema does."""
    cls = MESSAGE_CLASSES[kind]
    assert (jsonmsg.problem(cls, obj) is None) == (schema_problem(obj, SCHEMAS[kind]) is None)


@SETTINGS
@given(st.sampled_from(sorted(SCHEMAS)), st.none() | st.integers(0, 70000), payloads)
def test_recorder_conversion_never_raises(kind, vehicle, data):
    out, obj = to_message(kind, vehicle, data)
    assert isinstance(orjson.loads(out), dict)
    if obj is not None and kind in ("telemetry", "links", "clock"):
        assert schema_problem(obj, SCHEMAS[kind]) is None


def _control() -> LinkControl:
    relay = AcousticRelay(InMemoryBus(), "f", ((1, 2), (2, 3)), LinkPlan(AlwaysUp(), {}, 0), 0.1)
    return LinkControl(relay, 0, [])


requests = st.fixed_dictionaries({"op": st.sampled_from(["show", "down", "up", "partition", "heal", "set", "x"])},
                                 optional={"edge": json_values, "groups": json_values,
                                           "model": json_values | st.dictionaries(
                                               st.sampled_from(["model", "period_s", "down_fraction",
                                                                "loss_prob", "overrides", "delay"]),
                                               json_values | st.sampled_from(["periodic", "bernoulli", "always"]))})


@SETTINGS
@given(st.lists(payloads | requests.map(_json_bytes), max_size=5))
def test_link_control_answers_everything(items):
    control = _control()
    for data in items:
        reply = json.loads(control.answer("cpf/f/ctl/links", data))
        assert isinstance(reply["ok"], bool)
        assert reply["ok"] or isinstance(reply["error"], str)


@SETTINGS
@given(st.lists(payloads, max_size=10))
def test_queryable_and_subscriber_handlers_never_escape_the_bus(items):
    """The bus's own guard: whatever a handler raises stays in drain (counted)."""
    bus = ZenohBus(session=None)

    def fragile(_key, payload):
        json.loads(payload)["op"].upper()          # raises on most inputs

    bus._handlers.append(fragile)
    for data in items:
        bus._inbox.put((0, "cpf/f/ctl/links", data))
    assert bus.drain() == len(items)


@SETTINGS
@given(st.lists(payloads, max_size=10))
def test_clock_and_telemetry_listeners_never_raise(items):
    bus = InMemoryBus()
    epoch = EpochListener(bus, "f")
    model = FleetModel("f")
    for data in items:
        bus.publish("cpf/f/clock", data)
        model.on_telemetry("cpf/f/v/1/telemetry", data, 0.0)
        model.on_event("cpf/f/v/1/event", data)
    assert epoch.epoch_unix_s is None or isinstance(epoch.epoch_unix_s, float)
    assert all(isinstance(h, OrderedDict) for h in model.gamma.values())
    assert model.decoder.accepted + model.decoder.rejected.total() == len(items)
    model.vehicles(set(), set(), 1.0)      # a snapshot of whatever was taken in


@SETTINGS
@given(st.text(max_size=300))
def test_angle_expressions_are_a_number_or_a_value_error(text):
    try:
        value = _eval_angle(text)
    except ValueError:
        return
    assert isinstance(value, float)


@SETTINGS
@given(any_json)
def test_scenario_parser_raises_only_scenario_errors(raw):
    try:
        parse_scenario(raw)
    except ScenarioError:
        pass


def _leaf_paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaf_paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaf_paths(v, prefix + (i,))
    yield prefix


def _paper_raw() -> dict:
    from pathlib import Path

    from cpf.scenario import _read_raw
    return _read_raw((Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml"))


_PAPER = _paper_raw()
_PATHS = [p for p in _leaf_paths(_PAPER) if p]


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(_PATHS), any_json
                          | st.sampled_from([float("inf"), float("nan"), -1, 0, 1e308, "1/0"])),
                min_size=1, max_size=3))
def test_a_scenario_with_any_value_anywhere_is_valid_or_a_scenario_error(changes):
    import copy

    raw = copy.deepcopy(_PAPER)
    for path, value in changes:
        node = raw
        try:
            for part in path[:-1]:
                node = node[part]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        sc = parse_scenario(raw)
    except ScenarioError:
        return
    from cpf.errors import CpfError
    from mission.simulate import MissionSetup
    try:
        MissionSetup.build(sc)                  # the physics checks: CpfError or ValueError only
    except (CpfError, ValueError):
        pass
