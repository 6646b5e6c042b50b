"""The recorder's MCAP file: the writer, its channels (one per key, registered on first sight),
counts and log times; and the names of what a recording holds besides its messages.

``RecordingWriter`` is ``mcap.writer.Writer`` whose ``add_message`` writes the Message record
with one ``struct.pack`` instead of field by field, at about half the cost per message, and
which keeps its chunk indexes (written in the summary at the end) as their serialized records:
about 100 bytes a chunk instead of a ``ChunkIndex`` and its dict, ~1.1 KB a chunk with 17
channels, which over a 2 h realtime mission (~5,000 chunks) was most of the recorder's memory
growth. The same file bytes (tests/unit/test_mcap_fast_message.py). It reads the Writer's own
statistics, chunk builder and index list, so it is tied to the mcap version pinned in
requirements.lock; nothing of the library is changed for anyone else.
"""

from __future__ import annotations

import collections
import json
import struct
import time
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, MessageIndex
from mcap.writer import CompressionType, Writer

from ground_station.recorder.schemas import channel_schema, classify, schema_of, to_message
from cpf.clock import MONOTONIC, unix_ns

RECORDING_NAME = "run.mcap"
RERUN_NAME = "run.rrd"
SCENARIO_ATTACHMENT = "scenario.yaml"
RESOLVED_ATTACHMENT = "scenario.resolved.json"
METADATA_NAME = "cpf"
DROPPED_METADATA = "cpf.dropped"
VIEWS_METADATA = "cpf.views"
"""The views' account (``views.Views.report``): ``deferred`` (messages whose views were derived
late, the recorder having been behind) and ``dropped_<kind>`` (messages recorded without them)."""
MAX_CHANNELS = 4096
"""Distinct keys recorded; samples on further keys are dropped (counted)."""
MAX_INVALID_PER_KEY = 10_000
"""Undecodable payloads (or payloads on keys that are not cpf's) recorded per key; further ones
are only counted, so junk cannot fill the disk."""
MAX_MISSION_S = 1e7     # a t_s past this is not a mission time (the message keeps it; its log time does not)

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")    # opcode, record length, channel, sequence, times
_OPCODE_MESSAGE = int(Opcode.MESSAGE)


def _widen(span, first: bool, log_time: int) -> None:
    """Widen [message_start_time, message_end_time] of the file's statistics or of a chunk."""
    if first or log_time < span.message_start_time:
        span.message_start_time = log_time
    if log_time > span.message_end_time:
        span.message_end_time = log_time


class _RawRecords:
    """Serialized records, written as they are (``.write(builder)``, as a record writes itself)."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.data)


class PackedChunkIndexes:
    """Stands in for the Writer's list of ``ChunkIndex``: each one appended is serialized at
    once (the bytes the Writer writes for it at ``finish``), and iterating yields them all as
    one raw block."""

    def __init__(self) -> None:
        self._records = bytearray()
        self._count = 0
        self._builder = RecordBuilder()

    def append(self, index: ChunkIndex) -> None:
        index.write(self._builder)
        self._records += self._builder.end()
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self):
        if self._count:
            yield _RawRecords(bytes(self._records))


class RecordingWriter(Writer):
    """``mcap.writer.Writer`` with a cheaper ``add_message`` and compact chunk indexes (module
    docstring); chunked writing only (the recorder's)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._Writer__chunk_indices = PackedChunkIndexes()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        stats = self._Writer__statistics
        chunk = self._Writer__chunk_builder
        _widen(stats, stats.message_count == 0, log_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        # mcap._chunk_builder.ChunkBuilder.add_message, with the record packed at once
        _widen(chunk, chunk.num_messages == 0, log_time)
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buffer = chunk.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(_OPCODE_MESSAGE, 22 + len(data), channel_id, sequence,
                                        log_time, publish_time))
        buffer.write(data)
        if buffer.tell() > self._Writer__chunk_size:
            self._Writer__finalize_chunk()


def _compression() -> CompressionType:
    for name, kind in (("zstandard", CompressionType.ZSTD), ("lz4.frame", CompressionType.LZ4)):
        try:
            __import__(name)
            return kind
        except ImportError:
            continue
    return CompressionType.NONE


class McapSink:
    """The MCAP writer, its channels and counts (owner thread only)."""

    def __init__(self, path: Path, fleet: str, chunk_size: int) -> None:
        self.fleet = fleet
        self.stream = open(path, "wb")
        self.writer = RecordingWriter(self.stream, chunk_size=chunk_size, compression=_compression())
        self.writer.start(profile="", library="cpf-recorder")
        self.schema_ids: dict[str, int] = {}
        self.channels: dict[str, tuple[int, str, int | None]] = {}
        self.counts: dict[str, int] = {}
        self.view_channels: dict[str, int] = {}
        self.view_counts: dict[str, int] = {}
        self.dirty = False          # messages not handed to the OS yet
        self.chunk_opened = 0.0     # monotonic time of the first of them [s]
        self.invalid: dict[str, int] = {}     # undecodable payloads recorded, per key
        self.dropped: collections.Counter = collections.Counter()   # not recorded, by reason
        self.mission_epoch_ns = unix_ns()   # log time of mission time 0 (set by header)
        self.mission_ns = 0         # the latest mission time seen [ns since the epoch]

    def log_time_ns(self, obj: dict | None) -> int:
        """The MCAP log time of a message: its mission time t_s (from the mission epoch, the
        recording's start), or for a message without one the latest mission time seen; the
        wall time of receipt is the publish time."""
        t_s = obj.get("t_s") if obj is not None else None
        if isinstance(t_s, (int, float)) and not isinstance(t_s, bool) and 0.0 <= t_s <= MAX_MISSION_S:
            t_ns = int(round(t_s * 1e9))
            self.mission_ns = max(self.mission_ns, t_ns)
            return self.mission_epoch_ns + t_ns
        return self.mission_epoch_ns + self.mission_ns

    def header(self, fleet: str, scenario_path: str | None, text: str | None,
               resolved: dict | None, started_ns: int) -> None:
        self.mission_epoch_ns = started_ns
        if text is not None:
            self.writer.add_attachment(started_ns, started_ns, SCENARIO_ATTACHMENT,
                                       "application/yaml", text.encode())
        if resolved is not None:
            self.writer.add_attachment(started_ns, started_ns, RESOLVED_ATTACHMENT,
                                       "application/json", json.dumps(resolved).encode())
        where = str(Path(scenario_path).resolve()) if scenario_path else ""
        self.writer.add_metadata(METADATA_NAME, {
            "fleet": fleet, "scenario_path": where,
            "scenario_name": (resolved or {}).get("name", ""),
            "started_unix": repr(started_ns / 1e9), "recorder": "ground_station.recorder"})
        self.stream.flush()

    def write(self, t_ns: int, key: str,
              payload: bytes) -> tuple[str, int | None, bytes, dict | None, int] | None:
        """Record one sample received at wall time t_ns; returns (kind, vehicle, recorded
        JSON, decoded object or None, its log time [ns]), or None when it is dropped (counted
        in ``dropped``): a key beyond MAX_CHANNELS, or an undecodable payload beyond
        MAX_INVALID_PER_KEY on its key (a flood of junk)."""
        chan = self.channels.get(key)
        if chan is None and len(self.channels) >= MAX_CHANNELS:
            self.dropped["too_many_keys"] += 1
            return None
        if chan is None:
            kind, vehicle = classify(self.fleet, key)
            sid = self.schema_ids.get(kind)
            if sid is None:
                schema = channel_schema(schema_of(kind))
                sid = self.writer.register_schema(schema["title"], "jsonschema",
                                                  json.dumps(schema).encode())
                self.schema_ids[kind] = sid
            cid = self.writer.register_channel(key, "json", sid, {"kind": kind})
            chan = self.channels[key] = (cid, kind, vehicle)
            self.counts[key] = 0
        cid, kind, vehicle = chan
        data, obj = to_message(kind, vehicle, payload)
        if obj is None or kind == "raw":
            n = self.invalid[key] = self.invalid.get(key, 0) + 1
            if n > MAX_INVALID_PER_KEY:
                self.dropped["junk_beyond_cap"] += 1
                return None
        self.counts[key] += 1
        log_ns = self.log_time_ns(obj)
        self.writer.add_message(cid, log_ns, data, t_ns, sequence=self.counts[key])
        self._touched()
        return kind, vehicle, data, obj, log_ns

    def write_view(self, msg) -> None:
        """Record one Foxglove message (foxglove_out.FoxgloveMessage) on its own channel."""
        cid = self.view_channels.get(msg.topic)
        if cid is None:
            name = "foxglove:" + msg.schema.name
            sid = self.schema_ids.get(name)
            if sid is None:
                sid = self.schema_ids[name] = self.writer.register_schema(
                    msg.schema.name, msg.schema.encoding, bytes(msg.schema.data))
            cid = self.view_channels[msg.topic] = self.writer.register_channel(
                msg.topic, msg.message_encoding, sid, {"kind": "foxglove"})
            self.view_counts[msg.topic] = 0
        self.view_counts[msg.topic] += 1
        self.writer.add_message(cid, msg.log_time_ns, msg.data, msg.log_time_ns,
                                sequence=self.view_counts[msg.topic])
        self._touched()

    def _touched(self) -> None:
        if not self.dirty:
            self.dirty, self.chunk_opened = True, MONOTONIC.now()

    def sync(self, close_chunk: bool) -> None:
        """Hand the file's bytes to the OS; with close_chunk, the chunk in progress too (until
        then its messages are only in memory)."""
        self.stream.flush()
        if close_chunk:
            self.writer.flush()
            self.dirty = False

    def finish(self, views: dict[str, int] | None = None) -> None:
        """Close the file; ``views``: the views' account (VIEWS_METADATA), if views were made."""
        try:
            if self.dropped:
                self.writer.add_metadata(DROPPED_METADATA, {k: str(v) for k, v in self.dropped.items()})
            if views is not None:
                self.writer.add_metadata(VIEWS_METADATA, {k: str(v) for k, v in views.items()})
            self.writer.finish()
        finally:
            self.stream.close()
