"""The ground-station recorder: every sample under ``cpf/<fleet>/**`` into ``DIR/run.mcap``.

Modules: ``schemas`` (the kind and schema of each channel, payload -> recorded JSON),
``mcap_file`` (the MCAP writer and its channels), ``views`` (Foxglove channels, Rerun, live
servers), ``loop`` (``record``: intake, the owner thread, queries).

File layout (MCAP, readable without cpf by any MCAP reader):

- at the start, right after the header (so it survives a killed recorder): attachment
  ``scenario.yaml`` (the scenario file's text, as given), attachment ``scenario.resolved.json``
  (the validated scenario with ``extends`` merged and defaults filled: self-contained), and
  metadata ``cpf`` = {fleet, scenario_path, scenario_name, started_unix, recorder};
- one channel per key expression, registered on first sight, message encoding ``json``, schema
  encoding ``jsonschema`` (generated from the message classes of ``cpf.wire``:
  ``schemas.py``). Binary payloads (plant state, command, coordination packet) are
  decoded and written as JSON. A payload that does not decode is still recorded, on its own
  channel, as ``{"raw_hex", "valid": false, "reason"}``: the recorder loses nothing, and every
  channel's schema admits that form;
- log_time = mission time: the recording's start (the mission epoch) plus the message's own
  ``t_s`` [ns since the Unix epoch] (a message without one: the latest mission time seen), so
  Foxglove, Rerun and mcap tools replay a lockstep mission at mission pace; publish_time = the
  router's timestamp of the sample (Zenoh's, on its wall clock), else the recorder's wall clock at
  receipt; sequence = per-channel message counter from 1.

Chunks are zstd-compressed (lz4, then none, if unavailable), closed when they exceed
``chunk_size`` bytes or are ``flush_interval_s`` old, and written through to the OS at once, so a
SIGKILL loses at most the chunk in progress. While running, the recorder answers queries on
``cpf/<fleet>/ctl/recorder`` with its counts (JSON {"total", "messages_by_channel",
"views_total"}); a query sent after some puts from the same session is answered after those
puts are counted.

Views (``views=True``): the same file also holds Foxglove-schema channels (protobuf, topics
starting with "/", see ground_station.foxglove_out: per vehicle a FrameTransform and a PoseInFrame
per plant state, the paths and the link graph as SceneUpdates), written through the same chunks;
and ``DIR/run.rrd`` is the Rerun view of the run (ground_station.rerun_out.RerunLog), written
incrementally and finalized on stop. They are not counted in ``messages_by_channel`` / ``total``
(``views_by_channel`` counts them). While the recorder is behind (SHED_BACKLOG samples
waiting) it defers the views and derives them once it has caught up, at the latest before the
file is closed, so they cover the whole mission; only beyond PENDING_MAX_BYTES deferred are
they dropped (``views_skipped``), and metadata ``cpf.views`` says how many, by kind. Live:
``rerun_serve`` serves the Rerun view over gRPC on ``rerun_grpc_port``; ``foxglove_ws_port`` runs
a Foxglove WebSocket server streaming every channel (cpf JSON channels and Foxglove ones).
"""

from ground_station.recorder.loop import INTAKE_SAMPLES, Intake, RecordSummary, record
from ground_station.recorder.mcap_file import (DROPPED_METADATA, MAX_CHANNELS, MAX_INVALID_PER_KEY,
                                               METADATA_NAME, RECORDING_NAME, RERUN_NAME,
                                               RESOLVED_ATTACHMENT, SCENARIO_ATTACHMENT, McapSink,
                                               RecordingWriter)
from ground_station.recorder.schemas import (SCHEMAS, channel_schema, classify, schema_of, to_json,
                                             to_message)
from ground_station.recorder.views import SHED_BACKLOG, SHED_RESUME, VIEW_POSE_HZ, Views

__all__ = ["DROPPED_METADATA", "INTAKE_SAMPLES", "MAX_CHANNELS",
           "MAX_INVALID_PER_KEY", "METADATA_NAME", "RECORDING_NAME", "RERUN_NAME",
           "RESOLVED_ATTACHMENT", "SCENARIO_ATTACHMENT", "SCHEMAS", "SHED_BACKLOG", "SHED_RESUME",
           "VIEW_POSE_HZ", "Intake", "McapSink", "RecordSummary", "RecordingWriter", "Views",
           "channel_schema", "classify", "record", "schema_of", "to_json", "to_message"]
