"""The writer process: turns the loop's ring-buffer batches into an MCAP file.

Started by :meth:`hil.recording.recorder.Recorder.open` as
``python -m hil.recording.writer RING_FD NOTIFY_FD ACK_FD OUT_FD`` with a pickled setup on
stdin. It runs at a lower priority (nice +10) in its own process, so its Python work and zstd
compression never hold the control loop's GIL.

For each batch announced on the notify pipe it copies the records out of the ring, acks the
batch (freeing that ring space), and keeps the messages in memory grouped by channel, already
as MCAP Message records built with numpy (a few numpy calls per batch, not Python calls per
message). At most ``chunk_period_s`` after the first of them arrived, or once they span
``chunk_period_s`` of log time (so a loop running faster than real time gets the same chunks),
it writes them as one zstd chunk, channel by channel (same-channel messages side by side
compress ~2 % smaller than tick-interleaved ones; readers order by the message indexes, not by
position), flushes the file and fsyncs it. The MCAP records are written by
:class:`hil.recording.mcap_out.McapOut`.

It finalises the file (summary, chunk indexes, statistics) when the loop closes the recorder, and
also when the loop's process dies (end of file on the pipe), so a ``kill -9`` of the loop leaves a
valid file. It ignores SIGINT and SIGTERM: a Ctrl-C in the terminal reaches the whole process
group, and the loop, not the writer, decides when the recording ends.
"""

from __future__ import annotations

import os

if __name__ == "__main__":
    # The writer does no linear algebra, and numpy's OpenBLAS starts a thread per core at
    # import that spins waiting for work: ~0.1 s of CPU (2 vCPU VM), a fifth of all the
    # writer spends on a 60 s recording. Set before numpy is imported, so only here.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json
import mmap
import pickle
import select
import signal
import sys
import time
from typing import Any

import numpy as np

from hil.recording.handoff import (
    ACK,
    CLOSE_MARK,
    EVENT_HEAD,
    LIVE,
    LIVE_FAILURE,
    NOTIFY,
    RECORDING_END_METADATA,
    STORAGE_FAILURE,
    WRITTEN,
)
from hil.recording.mcap_out import (
    McapOut,
    fixed_block,
    message_dtype,
    message_head,
    message_records,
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
    return log_json(log_time_ns, level, texts[0], texts[1], texts[2], line)


def log_json(log_time_ns: int, level: int, name: str, message: str, file: str = "",
             line: int = 0) -> bytes:
    """One foxglove.Log message as JSON."""
    sec, nsec = divmod(log_time_ns, 1_000_000_000)
    return json.dumps(
        {
            "timestamp": {"sec": sec, "nsec": nsec},
            "level": level,
            "message": message,
            "name": name,
            "file": file,
            "line": line,
        },
        separators=(",", ":"),
    ).encode()


class _RawFile:
    """The output file without a buffer: every write goes to the kernel whole (short writes
    retried), so a failed write (a full disk) leaves nothing queued that a later flush could
    write past a truncation. The MCAP side writes a few large records per chunk."""

    def __init__(self, fd: int):
        self.fd = fd
        self.pos = os.lseek(fd, 0, os.SEEK_CUR)

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        total = len(view)
        while view:
            n = os.write(self.fd, view)
            self.pos += n
            view = view[n:]
        return total

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self.fd

    def truncate(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        os.lseek(self.fd, size, os.SEEK_SET)
        self.pos = size

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)


class _FileWriter:
    """The MCAP side: channels, grouped pending messages, timed chunk flushes.

    Ring records of a per-tick topic all have the topic's size, and the loop logs its topics in
    the same order every tick, so a batch is mostly one pattern of records (one per topic)
    repeated. :meth:`add_batch` reads one period of it in Python and checks the repetitions
    with numpy (:meth:`_run`); anything else (an event, a dropped message, another order) ends
    a run, and events take a Python step each. :meth:`flush` turns each run, across batches,
    into MCAP Message records with a few numpy calls per topic (:meth:`_records`).
    """

    def __init__(self, out: _RawFile, setup: dict[str, Any]):
        self.out = out
        self.fsync = bool(setup["fsync"])
        self.chunk_period_s = float(setup["chunk_period_s"])
        self.chunk_period_ns = round(self.chunk_period_s * 1e9)
        self.mcap = McapOut(out)
        self.mcap.start(profile="", library=setup["library"])
        self.channel_ids: list[int] = []
        # Per per-tick channel index: ring record size, Message dtype and head, and the ring
        # header's (channel index, record length) read as one uint64.
        self.record_sizes: list[int] = []
        self.message_dtypes: list[np.dtype] = []
        self.message_heads: list[np.void] = []
        self.ring_keys: list[int] = []
        for index, (topic, fields) in enumerate(setup["topics"]):
            layout = TopicLayout.build(topic, fields)
            schema_id = self.mcap.register_schema(
                layout.schema_name, "ros2msg", layout.schema_text.encode()
            )
            channel_id = self.mcap.register_channel(topic, "cdr", schema_id)
            self.channel_ids.append(channel_id)
            size = RING_HEADER.size + layout.cdr_size
            self.record_sizes.append(size)
            self.message_dtypes.append(message_dtype(layout.cdr_size))
            self.message_heads.append(message_head(channel_id, layout.cdr_size))
            self.ring_keys.append(index | size << 32)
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
        # Until the next flush: the batches as copied out of the ring, the runs of repeated
        # records found in them (offset in the batches joined, pattern, repetitions), and per
        # channel the events' (log time, JSON) pairs (only the events channel has any).
        self.batches: list[bytes] = []
        self.runs: list[tuple[int, tuple[int, ...], int]] = []
        self.pending: list[list[tuple[int, bytes]]] = [[] for _ in self.channel_ids]
        self._patterns: dict[tuple[int, ...], np.dtype] = {}
        self.pending_bytes = 0
        self.flush_due = float("inf")
        self.first_log_time = 0
        self.messages = 0
        self.failure: dict[str, Any] | None = None
        """Set when the file could not be written (a full disk): from then on batches are
        acknowledged and dropped, and the file stays cut at the last complete chunk."""
        self.good_pos = self.out.tell()
        self.good_counts: dict[int, int] = {}
        """Messages per channel id in the file up to ``good_pos`` (complete chunks only)."""
        self.topic_names = [t for t, _ in setup["topics"]] + [EVENTS_TOPIC]

    def add_batch(self, batch: bytes) -> None:
        """Parse ring records and keep their messages; flush if they span a chunk period."""
        if not batch:
            return
        if not self.pending_bytes:
            self.flush_due = time.monotonic() + self.chunk_period_s
            self.first_log_time = RING_HEADER.unpack_from(batch, 0)[0]
        log_time = self._parse(batch, self.pending_bytes)
        self.batches.append(batch)
        self.pending_bytes += len(batch)
        if log_time - self.first_log_time >= self.chunk_period_ns:
            self.flush()

    def _parse(self, batch: bytes, base: int) -> int:
        """Find the runs and events of a batch that starts at ``base`` in the pending batches;
        the log time of its last record."""
        unpack = RING_HEADER.unpack_from
        sizes = self.record_sizes
        per_tick = len(sizes)
        end = len(batch)
        offset = 0
        last = 0
        while offset < end:
            # One period: per-tick records up to a repeated topic, an event or the end.
            pattern: list[int] = []
            pos = offset
            repeats = False
            while pos < end:
                log_time, index, size = unpack(batch, pos)
                if index >= per_tick:
                    break
                if index in pattern:
                    repeats = True
                    break
                if size != sizes[index]:
                    raise ValueError(
                        f"ring record at {pos}: {size} bytes for channel index {index}, "
                        f"expected {sizes[index]}"
                    )
                pattern.append(index)
                pos += size
            if pattern:
                stride = pos - offset
                key = tuple(pattern)
                reps, last = self._run(
                    batch, offset, key, (end - offset) // stride if repeats else 1
                )
                runs = self.runs
                if (
                    runs
                    and runs[-1][1] == key
                    and runs[-1][0] + runs[-1][2] * stride == base + offset
                ):
                    runs[-1] = (runs[-1][0], key, runs[-1][2] + reps)  # continues the last run
                else:
                    runs.append((base + offset, key, reps))
                offset += reps * stride
                continue
            if index != self.event_index or size < RING_HEADER.size or offset + size > end:
                raise ValueError(f"ring record at {offset}: channel index {index}, {size} bytes")
            head = RING_HEADER.size
            data = event_json(log_time, memoryview(batch)[offset + head : offset + size])
            self.pending[index].append((log_time, data))
            last = log_time
            offset += size
        return last

    def _run(
        self, batch: bytes, offset: int, pattern: tuple[int, ...], reps: int
    ) -> tuple[int, int]:
        """How many repetitions of ``pattern`` follow at ``offset`` (at most ``reps``), and the
        log time of the last record of the last one.

        The first repetition is known to be there; the others are checked (every record's
        channel index and length) up to the first that differs.
        """
        dtype = self._pattern_dtype(pattern)
        view = np.frombuffer(batch, dtype=dtype, count=reps, offset=offset)
        if reps > 1:
            keys = self.ring_keys
            ok = view["k0"] == keys[pattern[0]]
            for k in range(1, len(pattern)):
                ok &= view[f"k{k}"] == keys[pattern[k]]
            if not ok.all():
                reps = int(ok.argmin())
        return reps, int(view[f"t{len(pattern) - 1}"][reps - 1])

    def _pattern_dtype(self, pattern: tuple[int, ...]) -> np.dtype:
        """dtype of one repetition: per record k, ``t{k}`` log time, ``k{k}`` (channel index,
        length) as one uint64, ``d{k}`` the CDR message."""
        dtype = self._patterns.get(pattern)
        if dtype is not None:
            return dtype
        names, formats, offsets = [], [], []
        pos = 0
        for k, index in enumerate(pattern):
            size = self.record_sizes[index]
            names += [f"t{k}", f"k{k}", f"d{k}"]
            formats += ["<u8", "<u8", f"V{size - RING_HEADER.size}"]
            offsets += [pos, pos + 8, pos + RING_HEADER.size]
            pos += size
        dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})
        self._patterns[pattern] = dtype
        return dtype

    def _records(self) -> list[list[np.ndarray]]:
        """The pending runs as Message records: per per-tick channel, arrays in log order.

        One set of numpy calls per run, and runs continue across batches, so a chunk of a
        loop that logs its topics in the same order every tick is one run.
        """
        joined = self.batches[0] if len(self.batches) == 1 else b"".join(self.batches)
        out: list[list[np.ndarray]] = [[] for _ in self.record_sizes]
        for offset, pattern, reps in self.runs:
            view = np.frombuffer(joined, self._pattern_dtype(pattern), count=reps, offset=offset)
            for k, index in enumerate(pattern):
                records = np.empty(reps, self.message_dtypes[index])
                records["head"] = self.message_heads[index]
                times = view[f"t{k}"]
                records["log_time"] = times
                records["publish_time"] = times
                records["data"] = view[f"d{k}"]
                out[index].append(records)
        return out

    def add_event(self, log_time_ns: int, data: bytes) -> None:
        """An event of the writer's own (a refused live change), as foxglove.Log JSON."""
        if not self.pending_bytes and not self.pending[self.event_index]:
            self.flush_due = time.monotonic() + self.chunk_period_s
            self.first_log_time = log_time_ns
        self.pending[self.event_index].append((log_time_ns, data))

    def flush(self) -> None:
        """Write the pending messages as one chunk, channel by channel, and sync the file."""
        records = self._records()
        blocks = []
        for index, channel_id in enumerate(self.channel_ids):
            if index == self.event_index:
                if not self.pending[index]:
                    continue
                block = message_records(channel_id, self.pending[index])
                self.pending[index] = []
            elif records[index]:
                block = fixed_block(channel_id, records[index])
            else:
                continue
            blocks.append(block)
            self.messages += len(block.log_times)
        first_lost = self.first_log_time
        self.batches.clear()
        self.runs.clear()
        self.pending_bytes = 0
        self.flush_due = float("inf")
        if self.failure is not None:
            return  # the disk failed: what arrives after is dropped (and counted)
        try:
            self.mcap.add_chunk(blocks)
            self.sync()
        except OSError as exc:
            self.fail(exc, first_lost)
            return
        self.good_pos = self.out.tell()
        self.good_counts = dict(self.mcap.channel_message_counts)

    def sync(self) -> None:
        self.out.flush()
        if self.fsync:
            os.fsync(self.out.fileno())

    def fail(self, exc: OSError, first_lost_ns: int) -> None:
        """The file cannot be written (ENOSPC, EIO, EFBIG): cut it back to the last complete
        chunk, so it reads like a recording whose process was killed (every earlier tick is
        there; ``hil recover`` finalises it), and tell the loop on stdout, once."""
        if self.failure is not None:
            return
        self.failure = {"errno": exc.errno, "error": exc.strerror or str(exc),
                        "lost_from_ns": int(first_lost_ns), "file_bytes": self.good_pos}
        try:
            self.out.truncate(self.good_pos)
        except (OSError, ValueError):
            pass
        try:
            sys.stdout.write(json.dumps({STORAGE_FAILURE: self.failure}) + "\n")
            sys.stdout.flush()
        except OSError:
            pass

    def finish(self, end: dict[str, str]) -> None:
        self.flush()
        if self.failure is None:
            try:
                self.mcap.add_metadata(RECORDING_END_METADATA,
                                       {**end, "messages": str(self.messages)})
                self.mcap.finish()
                self.sync()
            except OSError as exc:  # the summary did not fit: cut back to the data
                self.fail(exc, 0)
        try:
            self.out.close()
        except OSError as exc:
            self.fail(exc, 0)
        written = {self.topic_names[i]: self.good_counts.get(cid, 0)
                   for i, cid in enumerate(self.channel_ids)}
        try:  # what the file holds, for the loop's "recorded N ticks"
            sys.stdout.write(json.dumps({WRITTEN: written}) + "\n")
            sys.stdout.flush()
        except OSError:
            pass


def run(ring_fd: int, notify_fd: int, ack_fd: int, out: _RawFile, setup: dict[str, Any],
        live: Any = None) -> None:
    """Serve one recording until the loop closes it or goes away, then finalise the file.

    ``live`` (a :class:`hil.recording.live.RingPublisher`, for ``--live``) gets each batch
    before the file does: a client sees a tick as soon as it is handed over. The events of its
    inputs (refused live changes) go to the file and the clients as they come.
    """
    ring = mmap.mmap(ring_fd, 0, flags=mmap.MAP_SHARED)
    size = len(ring)
    file = _FileWriter(out, setup)
    os.set_blocking(ack_fd, False)
    acks_open = _ack(ack_fd, 0)  # ready
    end = {"end_reason": "recorder vanished (its process died?)", "dropped_messages": "unknown"}
    leftover = b""
    running = True
    inputs = getattr(getattr(live, "server", None), "inputs", None)
    while running:
        if inputs is not None and inputs.events:
            live = _own_events(live, file, inputs)
        pending = file.pending_bytes or file.pending[file.event_index]
        timeout = max(0.0, file.flush_due - time.monotonic()) if pending else None
        if inputs is not None:
            timeout = 0.05 if timeout is None else min(timeout, 0.05)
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
                batch = ring[begin : begin + stop - start]
                if live is not None:
                    live = _publish(live, batch)
                file.add_batch(batch)
                if acks_open:
                    acks_open = _ack(ack_fd, stop)
        if (file.pending_bytes or file.pending[file.event_index]) and (
            time.monotonic() >= file.flush_due or file.pending_bytes >= MAX_PENDING_BYTES
        ):
            file.flush()
    if inputs is not None and inputs.events:
        _own_events(live, file, inputs)
    file.finish(end)
    ring.close()


def _own_events(live: Any, file: _FileWriter, inputs: Any) -> Any:
    """The writer's own events (refused live changes): to the file, and to the clients."""
    while inputs.events:
        log_time, level, name, message = inputs.events.popleft()
        data = log_json(log_time, level, name, message, "hil/recording/live.py")
        file.add_event(log_time, data)
        if live is not None:
            try:
                live.server.log(live.event_index, data, log_time)
            except Exception as exc:  # the live view must never cost the recording
                print(f"hil recording writer: live view stopped: {exc!r}", file=sys.stderr)
                live = None
    return live


def _publish(live: Any, batch: bytes) -> Any:
    """Publish a batch live; on an error, say so once and stop publishing (the file goes on)."""
    try:
        live.publish(batch)
    except Exception as exc:  # the live view must never cost the recording
        print(f"hil recording writer: live view stopped: {exc!r}", file=sys.stderr)
        return None
    return live


def start_live(setup: dict[str, Any], changes_fd: int | None = None) -> Any:
    """The live view's server and publisher, if the setup asks for one (``setup["live"]``:
    host, port, rate_hz, and ``changes``: the run's validator of live changes or ``None``);
    ``None`` otherwise. ``changes_fd``: the pipe accepted changes go to the loop on. Raises
    UsageError if it cannot serve."""
    options = setup.get("live")
    if not options:
        return None
    from hil.recording.live import (
        ChannelSpec,
        LiveInputs,
        LiveServer,
        RingPublisher,
        layout_channel,
    )

    specs = [layout_channel(TopicLayout.build(topic, fields)) for topic, fields in setup["topics"]]
    specs.append(ChannelSpec(EVENTS_TOPIC, "foxglove.Log", "jsonschema",
                             json.dumps(FOXGLOVE_LOG_SCHEMA).encode(), "json", per_tick=False))
    validator = options.get("changes")
    if changes_fd is not None:
        os.set_blocking(changes_fd, False)
    inputs = LiveInputs(validator, changes_fd if validator is not None else None)
    server = LiveServer(specs, options["host"], options["port"],
                        rate_hz=options.get("rate_hz", 0.0), inputs=inputs)
    return RingPublisher(server, len(specs) - 1, event_json)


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
    """Entry point of ``python -m hil.recording.writer RING NOTIFY ACK OUT [CHANGES]`` (fd
    numbers; CHANGES: the write end of the live changes' pipe, with ``--allow-live-changes``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.nice(10)
    ring_fd, notify_fd, ack_fd, out_fd, *changes = (int(a) for a in argv)
    setup = pickle.load(sys.stdin.buffer)  # a live changes' validator imports its module
    out = _RawFile(out_fd)
    try:
        live = start_live(setup, changes[0] if changes else None)
    except Exception as exc:  # UsageError: the address is in use, or foxglove-sdk is missing
        out.close()
        sys.stdout.write(json.dumps({LIVE_FAILURE: str(exc)}) + "\n")
        sys.stdout.flush()
        return 4
    if live is not None:  # before the first ack: the loop reads it once the writer is ready
        server = live.server
        sys.stdout.write(json.dumps({LIVE: {"host": server.host, "port": server.port,
                                            "url": server.url}}) + "\n")
        sys.stdout.flush()
    try:
        run(ring_fd, notify_fd, ack_fd, out, setup, live)
    except OSError as exc:  # the file's start could not be written (a full disk at start)
        sys.stdout.write(json.dumps({STORAGE_FAILURE: {
            "errno": exc.errno, "error": exc.strerror or str(exc), "lost_from_ns": 0,
            "file_bytes": 0}}) + "\n")
        sys.stdout.flush()
        return 3
    finally:
        out.close()
        if live is not None:
            _stop_live(live.server)
    return 0


def _stop_live(server: Any, wait_s: float = 1.0) -> None:
    """Stop the live view's server, waiting at most ``wait_s``: the SDK's stop waits for every
    client's close (measured: 50 s for a client that stopped reading), and the recording is
    already finalised; the process's exit closes what is left."""
    import threading

    stopper = threading.Thread(target=server.close, name="live-stop", daemon=True)
    stopper.start()
    stopper.join(wait_s)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
