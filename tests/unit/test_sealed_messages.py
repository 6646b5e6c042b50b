"""Plant state and command messages through their public API (StateMsg, CommandMsg,
SealedDecoder in cpf/wire.py; issue 13 item 5): exact round trip, the documented sizes, and one
count per refusal reason, never an exception. Corruptions follow the layout in the module's
comment (version u8 first, CRC-32 of the body last)."""

from __future__ import annotations

import math
import struct
import zlib

import pytest

from cpf.wire import CommandMsg, SealedDecoder, StateMsg

# every number a distinct non-round double: a field swapped or truncated to float32 shows
X = tuple(0.1 * (i + 1) + 1e-9 * i for i in range(13))
U = (12.5, -0.375, 3.0e-7)


def state(k: int = 7, vehicle: int = 2, x=X, u=U) -> StateMsg:
    return StateMsg(vehicle, k, k * 0.1, tuple(x), tuple(u))


def command(k: int = 7, vehicle: int = 2, u=U) -> CommandMsg:
    return CommandMsg(vehicle, k, k * 0.1, tuple(u))


def reseal(data: bytes, body_edit) -> bytes:
    """A message with its body changed and a valid CRC (so only the edit is wrong)."""
    body = bytearray(data[:-4])
    body_edit(body)
    return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))


def test_state_round_trip_is_exact_and_147_bytes():
    msg = state()
    data = msg.encode()
    assert len(data) == 147
    dec = SealedDecoder("state", 2)
    got = dec.decode(data)
    assert got == msg
    assert got.x == X and got.u_applied == U and got.t_s == 7 * 0.1
    assert dec.accepted == 1 and not dec.rejected


def test_command_round_trip_is_exact_and_43_bytes():
    msg = command()
    data = msg.encode()
    assert len(data) == 43
    got = SealedDecoder("command", 2).decode(data)
    assert got == msg and got.u == U


def test_a_decoder_takes_only_its_kind():
    assert SealedDecoder("command", 2).decode(state().encode()) is None
    assert SealedDecoder("state", 2).decode(command().encode()) is None


def corruptions():
    good = state().encode()
    return {
        "length": [good[:-1], good + b"\0", b""],
        "crc": [good[:10] + bytes([good[10] ^ 0x01]) + good[11:]],
        "version": [reseal(good, lambda b: b.__setitem__(0, 2))],
        "wrong_vehicle": [state(vehicle=3).encode()],
        "not_finite": [state(x=(math.nan,) + X[1:]).encode(),
                       state(u=(0.0, math.inf, 0.0)).encode(),
                       reseal(good, lambda b: b.__setitem__(slice(7, 15),       # t_s
                                                            struct.pack("<d", -math.inf)))],
    }


@pytest.mark.parametrize("reason", ["length", "crc", "version", "wrong_vehicle", "not_finite"])
def test_each_corruption_is_counted_under_its_reason(reason):
    dec = SealedDecoder("state", 2)
    bad = corruptions()[reason]
    for data in bad:
        assert dec.decode(data) is None
    assert dict(dec.rejected) == {reason: len(bad)}
    assert dec.accepted == 0
    assert dec.decode(state().encode()) == state()       # and a good one still goes through


def test_ticks_must_increase():
    dec = SealedDecoder("state", 2)
    assert dec.decode(state(k=5).encode()).k == 5
    assert dec.decode(state(k=5).encode()) is None
    assert dec.decode(state(k=4).encode()) is None
    assert dec.decode(state(k=9).encode()).k == 9            # gaps are allowed
    assert dict(dec.rejected) == {"replayed_seq": 2}


def test_window_refuses_stale_and_future_ticks():
    dec = SealedDecoder("command", 2)
    dec.expect(10, 12)
    assert dec.decode(command(k=9).encode()) is None
    assert dec.decode(command(k=13).encode()) is None
    assert dec.decode(command(k=12).encode()).k == 12
    assert dict(dec.rejected) == {"stale_seq": 1, "future_seq": 1}


@pytest.mark.parametrize("data", [b"\xff" * 147, b"\x00" * 43, bytes(range(147)), b"x"])
def test_garbage_never_raises(data):
    for kind in ("state", "command"):
        dec = SealedDecoder(kind, 1)
        assert dec.decode(data) is None
        assert sum(dec.rejected.values()) == 1
