"""Issue 8, hardening: whatever arrives on the bus never poisons, crashes or hangs a process.

Defect 1 (poisoned sequence numbers), 2 (queries and handlers that raise), 3 (a fake epoch).
"""

from __future__ import annotations

import json
import math
import threading
import time

import pytest

from cpf import keys
from cpf.bus import InMemoryBus
from cpf.clock import RealtimeClock, Ticker
from cpf.proc import EpochListener
from cpf.wire import (CommandMsg, CoordinationPacket, PacketDecoder, SealedDecoder, StateMsg,
                      encode_json, realtime_limit)
from cpf.zbus import ZenohBus
from cpf.links import AlwaysUp
from netem.links import LinkPlan
from netem.control import LinkControl
from netem.relay import AcousticRelay

POISON = 2**32 - 1


def _cmd(k, vehicle=1):
    return CommandMsg(vehicle, k, k * 0.1, (1.0, 0.0, 0.0)).encode()


def _state(k, vehicle=1):
    return StateMsg(vehicle, k, k * 0.1, (0.0,) * 13, (0.0,) * 3).encode()


# ---- defect 1: acceptance windows --------------------------------------------------------

def test_lockstep_plant_takes_only_the_tick_it_waits_for():
    dec = SealedDecoder("command", 1)
    for k in range(5):
        dec.expect_exactly(k)
        assert dec.decode(_cmd(POISON)) is None          # the forged one, before the real one
        assert dec.decode(_cmd(k + 1)) is None           # not yet
        assert dec.decode(_cmd(k)).k == k
        assert dec.decode(_cmd(k)) is None               # a duplicate
    assert dec.accepted == 5
    assert dec.rejected == {"future_seq": 10, "replayed_seq": 5}


def test_realtime_window_follows_the_receivers_clock_not_the_messages():
    dt = 0.1
    dec = SealedDecoder("state", 2)
    dec.expect_realtime(now_s=3.0, dt_s=dt)
    hi = realtime_limit(3.0, dt)
    assert 30 < hi <= 30 + math.ceil(1.0 / dt) + 1
    assert dec.decode(_state(POISON, 2)) is None and dec.rejected["future_seq"] == 1
    assert dec.decode(_state(hi + 1, 2)) is None
    assert dec.decode(_state(30, 2)).k == 30             # real states still flow
    assert dec.decode(_state(31, 2)).k == 31
    # a forged state inside the window moves the last k at most to the window's edge
    assert dec.decode(_state(hi, 2)).k == hi
    dec.expect_realtime(now_s=3.0 + (hi - 30) * dt + dt, dt_s=dt)
    assert dec.decode(_state(hi + 1, 2)).k == hi + 1     # and real ones resume right after
    assert realtime_limit(math.inf, dt) == -1            # a broken clock accepts nothing


def test_packet_decoder_window_per_sender():
    dec = PacketDecoder.for_senders([1, 2])
    dec.expect(None, 3)
    assert dec.decode(CoordinationPacket(1, POISON, 0.0, 1.0, 0.5).encode()) is None
    assert dec.decode(CoordinationPacket(1, 2, 0.2, 1.0, 0.5).encode()).seq == 2
    assert dec.decode(CoordinationPacket(2, 3, 0.3, 1.0, 0.5).encode()).seq == 3
    dec.expect(5, None)
    assert dec.decode(CoordinationPacket(1, 4, 0.4, 1.0, 0.5).encode()) is None
    assert dec.rejected == {"future_seq": 1, "stale_seq": 1}


def test_one_forged_packet_does_not_lock_a_sender_out_of_netem():
    bus = InMemoryBus()
    relay = AcousticRelay(bus, "f", ((1, 2),), LinkPlan(AlwaysUp(), {}, 0), 0.1)
    relay.decoder.expect_exactly(0)                      # what netem's lockstep loop does
    bus.publish(keys.acoustic_tx("f", 1), CoordinationPacket(1, POISON, 0.0, 9.0, 0.5).encode())
    for k in range(3):
        relay.decoder.expect_exactly(k)
        bus.publish(keys.acoustic_tx("f", 1), CoordinationPacket(1, k, k * 0.1, 1.0, 0.5).encode())
        assert relay.last_seq[1] == k
    assert relay.stats["dropped_malformed"] == 1


# ---- defect 2: every query answered, no handler exception leaves a callback -----------------

def _control():
    relay = AcousticRelay(InMemoryBus(), "f", ((1, 2), (2, 3)), LinkPlan(AlwaysUp(), {}, 0), 0.1)
    return LinkControl(relay, 0, [])


@pytest.mark.parametrize("payload", [
    b"null", b"1", b'"x"', b"[1]", b"true", b"\xff\xfe", b"{", b"[" * 100_000, b"1e400",
    b"[" * 5000, b"{\"a\":" * 3000,
    b'{"op": null}', b'{"op": ["down"]}', b'{"op": "down"}', b'{"op": "down", "edge": [1]}',
    b'{"op": "down", "edge": 1}', b'{"op": "down", "edge": [1, 1e400]}',
    b'{"op": "down", "edge": [1, 2.5]}', b'{"op": "down", "edge": [1, 3]}',
    b'{"op": "down", "edge": [true, 2]}', b'{"op": "up", "edge": ["a", "b"]}',
    b'{"op": "down", "edge": [1, 99999999999999999999999]}',
    b'{"op": "partition"}', b'{"op": "partition", "groups": 5}',
    b'{"op": "partition", "groups": [[1], 2]}', b'{"op": "partition", "groups": [[1, "x"], [2]]}',
    b'{"op": "set"}', b'{"op": "set", "model": "periodic"}', b'{"op": "set", "model": null}',
    b'{"op": "set", "model": {"model": "periodic", "period_s": -1}}',
    b'{"op": "set", "model": {"model": "nope"}}', b'{"op": "explode"}',
    b"x" * 1_000_000,
])
def test_link_control_answers_every_payload(payload):
    control = _control()
    reply = json.loads(control.answer("cpf/f/ctl/links", payload))
    assert reply["ok"] is False and isinstance(reply["error"], str) and reply["error"]
    assert control.relay.cut == set()
    assert sum(control.refused.values()) == 1


def test_link_control_still_does_its_job():
    control = _control()
    reply = json.loads(control.answer("k", b'{"op": "down", "edge": [2, 1]}'))
    assert reply["ok"] and reply["cut"] == [[1, 2]]
    reply = json.loads(control.answer("k", b'{"op": "partition", "groups": [[1, 2], [3]]}'))
    assert reply["cut"] == [[1, 2], [2, 3]]
    assert json.loads(control.answer("k", b'{"op": "heal"}'))["cut"] == []
    assert json.loads(control.answer("k", b""))["op"] == "show"


def test_a_raising_handler_never_leaves_drain():
    bus = ZenohBus(session=None)
    got = []

    def bad(_key, payload):
        raise AttributeError("'NoneType' object has no attribute 'get'")

    bus._handlers.extend([bad, lambda k, p: got.append(p)])
    for n in range(3):
        bus._inbox.put((0, "cpf/f/ctl/links", b"null"))
        bus._inbox.put((1, "cpf/f/x", bytes([n])))
    assert bus.drain() == 6
    assert got == [b"\0", b"\1", b"\2"]
    assert bus.handler_errors == {"cpf/f/ctl/links: AttributeError": 3}


# ---- defect 3: a fake epoch ----------------------------------------------------------------

def test_epoch_far_from_now_is_refused_and_the_first_good_one_kept():
    bus = InMemoryBus()
    listener = EpochListener(bus, "f", wall_clock=lambda: 1_000_000.0)
    for epoch in (1_000_000.0 + 1e6, math.nan, "soon", True, 1.0):
        bus.publish(keys.clock("f"), encode_json({"k": 0, "t_s": 0.0, "epoch_unix_s": epoch})
                    if not (isinstance(epoch, float) and math.isnan(epoch))
                    else b'{"epoch_unix_s": NaN}')
    bus.publish(keys.clock("f"), b"\x00garbage")
    bus.publish(keys.clock("f"), encode_json({"k": 3, "t_s": 0.3}))     # a lockstep message
    assert listener.epoch_unix_s is None
    bus.publish(keys.clock("f"), encode_json({"k": 0, "t_s": 0.0, "epoch_unix_s": 1_000_000.5}))
    bus.publish(keys.clock("f"), encode_json({"k": 0, "t_s": 0.0, "epoch_unix_s": 1_000_003.0}))
    assert listener.epoch_unix_s == 1_000_000.5
    assert listener.rejected == {"epoch_far": 2, "epoch_malformed": 2, "epoch_conflict": 1}


def test_ticker_wait_is_interrupted_by_the_stop_event():
    stop = threading.Event()
    ticker = Ticker(RealtimeClock(1.0, time.time() + 1e6), 0.01, stop=stop)
    done = threading.Event()

    def run():
        ticker.wait_next()
        done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    stop.set()
    thread.join(30.0)
    assert done.is_set()


# ---- defect 10: payload caps before anything is queued ----------------------------------------

def test_payload_caps_per_key_kind():
    from cpf.wire import (CMD_SIZE, MAX_ACOUSTIC_FRAME_BYTES, MAX_JSON_BYTES, STATE_SIZE,
                          max_payload_bytes)
    assert max_payload_bytes(keys.state("f", 1)) == STATE_SIZE
    assert max_payload_bytes(keys.cmd("f", 1)) == CMD_SIZE
    assert max_payload_bytes(keys.acoustic_tx("f", 1)) == MAX_ACOUSTIC_FRAME_BYTES
    assert max_payload_bytes(keys.acoustic_rx("f", 2, 1)) == MAX_ACOUSTIC_FRAME_BYTES
    assert max_payload_bytes(keys.telemetry("f", 1)) == MAX_JSON_BYTES
    assert max_payload_bytes("cpf/f/anything/else") == MAX_JSON_BYTES


def test_the_zenoh_bus_drops_oversize_payloads_before_queueing():
    import zenoh
    from types import SimpleNamespace

    class Session:
        def declare_subscriber(self, pattern, callback):
            self.callback = callback
            return SimpleNamespace(undeclare=lambda: None)

    session = Session()
    bus = ZenohBus(session=session)
    got = []
    bus.subscribe("cpf/f/v/1/state", lambda k, p: got.append(p))
    key = keys.state("f", 1)
    session.callback(SimpleNamespace(key_expr=key, payload=zenoh.ZBytes(b"x" * 1_000_000)))
    session.callback(SimpleNamespace(key_expr=key, payload=zenoh.ZBytes(_state(0))))
    assert bus.drain() == 1 and got == [_state(0)]
    assert bus.dropped == {"oversize": 1}


@pytest.mark.parametrize("value, expected", [("2.5", 2.5), ("", 10.0), ("soon", 10.0), ("0", 10.0),
                                             ("-3", 10.0), ("nan", 10.0), ("inf", 10.0)])
def test_connect_retry_from_the_environment_takes_only_a_positive_number(monkeypatch, value, expected):
    from cpf.zbus import connect_retry_s

    monkeypatch.setenv("CPF_CONNECT_RETRY_S", value)
    assert connect_retry_s() == expected
