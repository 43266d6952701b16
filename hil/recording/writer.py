"""The writer process: turns the loop's ring-buffer batches into an MCAP file.

Started by :meth:`hil.recording.recorder.Recorder.open` as
``python -m hil.recording.writer RING_FD NOTIFY_FD ACK_FD OUT_FD`` with a pickled setup on
stdin. It runs at a lower priority (nice +10) in its own process, so its Python work and zstd
compression never hold the control loop's GIL.

For each batch announced on the notify pipe it copies the records out of the ring, acks the
batch (freeing that ring space), and keeps the messages in memory grouped by channel. At most
``chunk_period_s`` after the first of them arrived, or once they span ``chunk_period_s`` of log
time (so a loop running faster than real time gets the same chunks), it writes them as one zstd
chunk, channel by channel (same-channel messages side by side compress ~2 % smaller than
tick-interleaved ones; readers order by the message indexes, not by position), flushes the
file and fsyncs it.

It finalises the file (summary, chunk indexes, statistics) when the loop closes the recorder, and
also when the loop's process dies (end of file on the pipe), so a ``kill -9`` of the loop leaves a
valid file. It ignores SIGINT and SIGTERM: a Ctrl-C in the terminal reaches the whole process
group, and the loop, not the writer, decides when the recording ends.
"""

from __future__ import annotations

import json
import mmap
import os
import pickle
import select
import signal
import sys
import time
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer

from hil.recording.recorder import (
    ACK,
    CLOSE_MARK,
    EVENT_HEAD,
    NOTIFY,
    RECORDING_END_METADATA,
)
from hil.recording.schema import EVENTS_TOPIC, RING_HEADER, TopicLayout

__all__ = ["FOXGLOVE_LOG_SCHEMA", "main"]

#: JSON Schema of the /events channel: the fields of Foxglove's foxglove.Log message.
FOXGLOVE_LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0, "maximum": 4294967295},
    },
}

# Chunks never get this large: the chunk period decides, this only guards memory.
MAX_PENDING_BYTES = 64 * 1024 * 1024


def event_json(log_time_ns: int, payload: bytes | memoryview) -> bytes:
    """foxglove.Log JSON of an event's ring payload (see ``Recorder.event``)."""
    level, line, n_name, n_message, n_file = EVENT_HEAD.unpack_from(payload)
    start = EVENT_HEAD.size
    texts = []
    for n in (n_name, n_message, n_file):
        texts.append(bytes(payload[start : start + n]).decode("utf-8", "replace"))
        start += n
    sec, nsec = divmod(log_time_ns, 1_000_000_000)
    return json.dumps(
        {
            "timestamp": {"sec": sec, "nsec": nsec},
            "level": level,
            "message": texts[1],
            "name": texts[0],
            "file": texts[2],
            "line": line,
        },
        separators=(",", ":"),
    ).encode()


class _FileWriter:
    """The MCAP side: channels, grouped pending messages, timed chunk flushes."""

    def __init__(self, out: BinaryIO, setup: dict[str, Any]):
        self.out = out
        self.fsync = bool(setup["fsync"])
        self.chunk_period_s = float(setup["chunk_period_s"])
        self.chunk_period_ns = round(self.chunk_period_s * 1e9)
        # Chunks are cut by flush(), never by size inside add_message.
        self.mcap = Writer(out, chunk_size=2**62, compression=CompressionType.ZSTD)
        self.mcap.start(profile="", library=setup["library"])
        self.channel_ids: list[int] = []
        for topic, fields in setup["topics"]:
            layout = TopicLayout.build(topic, fields)
            schema_id = self.mcap.register_schema(
                layout.schema_name, "ros2msg", layout.schema_text.encode()
            )
            self.channel_ids.append(self.mcap.register_channel(topic, "cdr", schema_id))
        log_schema = self.mcap.register_schema(
            "foxglove.Log", "jsonschema", json.dumps(FOXGLOVE_LOG_SCHEMA).encode()
        )
        self.event_index = len(self.channel_ids)
        self.channel_ids.append(self.mcap.register_channel(EVENTS_TOPIC, "json", log_schema))
        for name, data in setup["metadata"].items():
            self.mcap.add_metadata(name, data)
        for name, media_type, data, log_time, create_time in setup["attachments"]:
            self.mcap.add_attachment(create_time, log_time, name, media_type, data)
        self.sync()
        self.pending: list[list[tuple[int, bytes]]] = [[] for _ in self.channel_ids]
        self.pending_bytes = 0
        self.flush_due = float("inf")
        self.first_log_time = 0
        self.messages = 0

    def add_batch(self, batch: bytes) -> None:
        """Parse ring records and keep their messages; flush if they span a chunk period."""
        offset = 0
        end = len(batch)
        unpack = RING_HEADER.unpack_from
        head = RING_HEADER.size
        pending = self.pending
        if not self.pending_bytes:
            self.flush_due = time.monotonic() + self.chunk_period_s
            self.first_log_time = unpack(batch, 0)[0]
        log_time = self.first_log_time
        while offset < end:
            log_time, index, size = unpack(batch, offset)
            if index == self.event_index:
                data = event_json(log_time, memoryview(batch)[offset + head : offset + size])
            else:
                data = batch[offset + head : offset + size]
            pending[index].append((log_time, data))
            offset += size
        self.pending_bytes += end
        if log_time - self.first_log_time >= self.chunk_period_ns:
            self.flush()

    def flush(self) -> None:
        """Write the pending messages as one chunk, channel by channel, and sync the file."""
        add = self.mcap.add_message
        for channel_id, messages in zip(self.channel_ids, self.pending, strict=True):
            for log_time, data in messages:
                add(channel_id, log_time, data, log_time)
            self.messages += len(messages)
            messages.clear()
        self.pending_bytes = 0
        self.flush_due = float("inf")
        self.mcap.flush()
        self.sync()

    def sync(self) -> None:
        self.out.flush()
        if self.fsync:
            os.fsync(self.out.fileno())

    def finish(self, end: dict[str, str]) -> None:
        self.flush()
        self.mcap.add_metadata(RECORDING_END_METADATA, {**end, "messages": str(self.messages)})
        self.mcap.finish()
        self.sync()
        self.out.close()


def run(ring_fd: int, notify_fd: int, ack_fd: int, out: BinaryIO, setup: dict[str, Any]) -> None:
    """Serve one recording until the loop closes it or goes away, then finalise the file."""
    ring = mmap.mmap(ring_fd, 0, flags=mmap.MAP_SHARED)
    size = len(ring)
    file = _FileWriter(out, setup)
    os.set_blocking(ack_fd, False)
    acks_open = _ack(ack_fd, 0)  # ready
    end = {"end_reason": "recorder vanished (its process died?)", "dropped_messages": "unknown"}
    leftover = b""
    running = True
    while running:
        timeout = max(0.0, file.flush_due - time.monotonic()) if file.pending_bytes else None
        readable, _, _ = select.select([notify_fd], [], [], timeout)
        if readable:
            data = os.read(notify_fd, 64 * NOTIFY.size)
            if not data:
                break
            data = leftover + data
            whole = len(data) - len(data) % NOTIFY.size
            leftover = data[whole:]
            for start, stop in NOTIFY.iter_unpack(data[:whole]):
                if start == CLOSE_MARK:
                    end = {"end_reason": "closed", "dropped_messages": str(stop)}
                    running = False
                    break
                begin = start % size
                file.add_batch(ring[begin : begin + stop - start])
                if acks_open:
                    acks_open = _ack(ack_fd, stop)
        if file.pending_bytes and (
            time.monotonic() >= file.flush_due or file.pending_bytes >= MAX_PENDING_BYTES
        ):
            file.flush()
    file.finish(end)
    ring.close()


def _ack(fd: int, offset: int) -> bool:
    """Send an ack; False once the loop's end is gone (it died: keep writing what we have)."""
    try:
        os.write(fd, ACK.pack(offset))
    except BlockingIOError:
        pass  # a later ack carries a larger offset; losing this one only delays ring reuse
    except BrokenPipeError:
        return False
    return True


def main(argv: list[str]) -> int:
    """Entry point of ``python -m hil.recording.writer RING NOTIFY ACK OUT`` (fd numbers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.nice(10)
    ring_fd, notify_fd, ack_fd, out_fd = (int(a) for a in argv)
    setup = pickle.load(sys.stdin.buffer)
    with os.fdopen(out_fd, "wb") as out:
        run(ring_fd, notify_fd, ack_fd, out, setup)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
