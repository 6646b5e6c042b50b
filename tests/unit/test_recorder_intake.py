"""The recorder's intake (``ground_station.recorder.loop.Intake``): what it takes from Zenoh's FIFO
channel per pass, in order, with the router's timestamps, and what it drops (oversize payloads,
counted)."""

from __future__ import annotations

import time

from cpf import keys
from cpf.wire import MAX_JSON_BYTES, STATE_SIZE
from ground_station.recorder import loop
from ground_station.recorder.loop import Intake


class _Ntp:
    def __init__(self, ns: int) -> None:
        self.ns = ns

    def as_nanos(self) -> int:
        return self.ns


class _Stamp:
    def __init__(self, ns: int) -> None:
        self.ns = ns

    def get_time_as_ntp64(self) -> _Ntp:
        return _Ntp(self.ns)


class _Payload(bytes):
    def to_bytes(self) -> bytes:
        return bytes(self)


class _Sample:
    def __init__(self, key: str, payload: bytes, stamp_ns: int | None) -> None:
        self.key_expr, self.payload = key, _Payload(payload)
        self.timestamp = _Stamp(stamp_ns) if stamp_ns is not None else None


class _Channel:
    """try_recv as zenoh's FIFO handler has it: the oldest sample, or None when empty."""

    def __init__(self, samples) -> None:
        self.samples = list(samples)

    def try_recv(self):
        return self.samples.pop(0) if self.samples else None


def test_a_pass_takes_the_samples_in_order_with_the_router_s_timestamps():
    tel, state = keys.telemetry("f", 1), keys.state("f", 1)
    before = time.time_ns()
    intake = Intake(_Channel([_Sample(tel, b"{}", 111), _Sample(state, b"s" * STATE_SIZE, None),
                              _Sample(tel, b"[]", 333)]))
    taken = intake.take()
    assert [(k, p) for _, k, p in taken] == [(tel, b"{}"), (state, b"s" * STATE_SIZE), (tel, b"[]")]
    assert taken[0][0] == 111 and taken[2][0] == 333
    assert before <= taken[1][0] <= time.time_ns()      # no timestamp: the time it was taken
    assert intake.take() == [] and intake.snapshot() == {}


def test_oversize_payloads_are_dropped_and_counted_not_taken():
    tel, state = keys.telemetry("f", 1), keys.state("f", 1)
    intake = Intake(_Channel([_Sample(tel, b"x" * (MAX_JSON_BYTES + 1), 1),
                              _Sample(state, b"s" * (STATE_SIZE + 1), 2), _Sample(tel, b"{}", 3)]))
    assert [k for _, k, _ in intake.take()] == [tel]
    assert intake.snapshot() == {"oversize": 2}


def test_a_pass_takes_at_most_pass_samples(monkeypatch):
    monkeypatch.setattr(loop, "PASS_SAMPLES", 5)
    intake = Intake(_Channel(_Sample(keys.telemetry("f", 1), b"{}", n) for n in range(12)))
    assert [len(intake.take()) for _ in range(4)] == [5, 5, 2, 0]


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def test_samples_of_vehicles_the_scenario_lacks_are_dropped_and_counted():
    intake = Intake(_Channel([_Sample(keys.telemetry("f", 9), b"{}", 1),
                              _Sample(keys.acoustic_tx("f", 7), b"p", 2),
                              _Sample(keys.telemetry("f", 2), b"{}", 3)]), vehicles=(1, 2, 3))
    assert [k for _, k, _ in intake.take()] == [keys.telemetry("f", 2)]
    assert intake.snapshot() == {"unknown_vehicle": 2}


def test_a_key_flooded_beyond_its_byte_rate_is_cut_to_it_and_counted():
    """Issue 23 item 4: valid 60 kB telemetry at any rate is recorded up to KEY_BURST_BYTES and
    then KEY_BYTES_PER_S; another key is not affected."""
    clock = _Clock()
    tel = keys.telemetry("f", 1)
    size = 60_000
    n_burst = int(loop.KEY_BURST_BYTES // size)
    flood = [_Sample(tel, b"x" * size, n) for n in range(n_burst + 50)]
    intake = Intake(_Channel(flood + [_Sample(keys.state("f", 1), b"s" * STATE_SIZE, 0)]),
                    clock=clock)
    taken = intake.take()
    assert sum(k == tel for _, k, _ in taken) == n_burst
    assert taken[-1][1] == keys.state("f", 1)
    assert intake.snapshot() == {"key_rate": 50}
    clock.t = 1.0                                   # a second later: one second's worth more
    intake._subscriber.samples = [_Sample(tel, b"x" * size, n) for n in range(1000)]
    assert len(intake.take()) == int(loop.KEY_BYTES_PER_S // size)
