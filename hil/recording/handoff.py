"""What the loop's recorder and the writer process say to each other, in one place both import.

The recorder (:mod:`hil.recording.recorder`, in the loop's process) and the writer
(:mod:`hil.recording.writer`, its own process) share a ring buffer in shared memory and three
pipes. All offsets are *virtual*: they only grow; the ring position is ``v % size``.

* ring record = ``<qII`` header (:data:`~hil.recording.schema.RING_HEADER`: log time [ns],
  channel index, record length) + payload: the CDR message of a topic, or an event
  (:data:`EVENT_HEAD` and its three texts);
* loop -> writer, notify pipe: :data:`NOTIFY` ``<qq`` = ``(batch_start, batch_end)``; a batch
  never crosses the end of the ring; ``(CLOSE_MARK, dropped)`` asks the writer to finish;
* writer -> loop, ack pipe: :data:`ACK` ``<q`` = the offset up to which the writer has copied
  records out; the first ack (0) says the file is open and the writer ready;
* writer -> loop, its stdout: one JSON object a line: ``{"storage_failure": {"errno",
  "error", "lost_from_ns", "file_bytes"}}`` once, when the file cannot be written (a full
  disk), and ``{"written": {topic: messages}}`` when it has finished (what the file holds);
  with a live view, ``{"live": {"host", "port", "url"}}`` before it is ready, or
  ``{"live_failure": "why"}`` and exit code 4 when the server cannot start.

The setup (topics, metadata, attachments, periods) goes to the writer pickled on its stdin.
The reader needs none of this but :class:`Attachment` and the metadata names.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["NOTIFY", "ACK", "CLOSE_MARK", "EVENT_HEAD", "EVENT_TEXT_LIMIT",
           "RECORDING_METADATA", "RECORDING_END_METADATA", "LogLevel", "Attachment",
           "STORAGE_FAILURE", "WRITTEN", "LIVE", "LIVE_FAILURE"]

NOTIFY = struct.Struct("<qq")
ACK = struct.Struct("<q")
CLOSE_MARK = -1
# Event payload after the ring header: level, line, then the byte lengths of name, message, file.
EVENT_HEAD = struct.Struct("<BIIII")
EVENT_TEXT_LIMIT = 16 * 1024  # bytes kept of an event's message

#: Metadata names the recorder writes itself (a caller's metadata may not use them).
RECORDING_METADATA = "hil.recording"
RECORDING_END_METADATA = "hil.recording.end"


class LogLevel(IntEnum):
    """Event severity, numbered as foxglove.Log's ``level``."""

    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


@dataclass(frozen=True)
class Attachment:
    """A file stored whole in the recording, e.g. the run's config.

    Attributes
    ----------
    name : str
        File name shown by Foxglove, e.g. ``config.yaml``.
    media_type : str
        MIME type, e.g. ``application/yaml``.
    data : bytes
        Content.
    log_time_ns, create_time_ns : int
        Times [ns since the Unix epoch]; 0 when writing means "the time the recording opened".
    """

    name: str
    media_type: str
    data: bytes
    log_time_ns: int = 0
    create_time_ns: int = 0



STORAGE_FAILURE = "storage_failure"
"""Key of the writer's status line when the file could not be written."""
WRITTEN = "written"
"""Key of the writer's last status line: the messages per topic in the file."""
LIVE = "live"
"""Key of the writer's status line saying where the live view serves (before it is ready)."""
LIVE_FAILURE = "live_failure"
"""Key of the writer's status line when the live view's server could not start."""
