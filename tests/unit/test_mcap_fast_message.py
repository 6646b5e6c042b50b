"""The recorder's MCAP writer (one struct.pack per Message record, chunk indexes kept packed)
writes exactly the library's file, and leaves the library itself as it is."""

import io

import mcap.writer
from mcap.records import Message
from mcap.writer import CompressionType, Writer

from ground_station.recorder.mcap_file import RecordingWriter


def _file(cls, chunk_size: int) -> bytes:
    out = io.BytesIO()
    w = cls(out, chunk_size=chunk_size, compression=CompressionType.NONE)
    w.start(profile="", library="test")
    sid = w.register_schema("s", "jsonschema", b"{}")
    channels = [w.register_channel(f"t{c}", "json", sid) for c in range(3)]
    for n, data in enumerate([b"", b"x", b'{"vehicle":1,"k":3}' * 40] * 50):
        w.add_message(channels[n % 3], 1_700_000_000_123_456_789 - (n % 7) * 1000, data,
                      1_700_000_000_123_456_999 + n, sequence=4_000_000_000 - n)
    w.finish()
    return out.getvalue()


def test_recording_writer_bytes_equal_the_library():
    for chunk_size in (256, 1024 * 1024):        # many chunks, and one
        assert _file(RecordingWriter, chunk_size) == _file(Writer, chunk_size)


def test_the_chunk_indexes_are_kept_packed_and_read_back():
    from mcap.reader import make_reader
    from ground_station.recorder.mcap_file import PackedChunkIndexes

    out = io.BytesIO()
    w = RecordingWriter(out, chunk_size=256, compression=CompressionType.NONE)
    w.start(profile="", library="test")
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("t", "json", sid)
    for n in range(200):
        w.add_message(cid, n, b"x" * 100, n)
    kept = w._Writer__chunk_indices
    w.add_message(cid, 200, b"y", 200)        # a chunk still open at finish
    assert isinstance(kept, PackedChunkIndexes) and len(kept) == 100
    w.finish()
    out.seek(0)
    summary = make_reader(out).get_summary()
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count == len(kept) == 101
    out.seek(0)
    assert [m.log_time for _, _, m in make_reader(out).iter_messages()] == list(range(201))


def test_the_library_is_not_patched():
    assert mcap.writer.Message is Message
    assert RecordingWriter.add_message is not Writer.add_message
