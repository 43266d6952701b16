"""The loop side of the recorder: pack each tick into shared memory, hand batches to a writer.

The control loop calls :meth:`Recorder.log` once per topic per tick. That call packs the values
with one precompiled :class:`struct.Struct` straight into a shared-memory ring buffer and returns;
every ``handoff_period_s`` (of log time) it also tells the writer process, through a pipe, which
byte range of the ring is ready. The writer process (:mod:`hil.recording.writer`) does all the
MCAP work, compression and disk I/O, so nothing in the loop's process holds the GIL for it and
nothing the disk does can stall the loop. When the ring is full (the writer is stuck for tens of
seconds) records are dropped and counted, never waited for.

:meth:`Recorder.open` checks its arguments, creates the file and starts the writer with
:mod:`hil.recording.spawn`. The hand-off protocol (ring records, the notify, ack and status
pipes) is :mod:`hil.recording.handoff`, which the writer imports too. Both pipes are
non-blocking on the loop side: one pipe write per batch, and the ack pipe is read only when
the ring is getting full, so a tick never waits for the writer.
"""

from __future__ import annotations

import json
import os
import select
import stat
import struct
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from hil.errors import ConfigError, RunError, UsageError
from hil.recording.handoff import (
    ACK,
    CLOSE_MARK,
    EVENT_HEAD,
    EVENT_TEXT_LIMIT,
    LIVE,
    LIVE_FAILURE,
    NOTIFY,
    STORAGE_FAILURE,
    WRITTEN,
    Attachment,
    LogLevel,
)
from hil.recording.schema import CDR_LE_HEADER, RING_HEADER, TopicLayout, TopicSpec, validate_topics
from hil.recording.spawn import (
    WriterLink,
    check_attachments,
    check_metadata,
    start_writer,
    writer_setup,
)

__all__ = ["Attachment", "LogLevel", "Recorder", "Topic"]

class Topic:
    """Handle of one declared per-tick topic: get it from :meth:`Recorder.topic`."""

    __slots__ = ("name", "index", "layout", "size", "pack_into", "dropped")

    def __init__(self, index: int, layout: TopicLayout):
        self.name = layout.topic
        self.index = index
        self.layout = layout
        packer = layout.record_struct
        self.size = packer.size
        self.pack_into = packer.pack_into
        self.dropped = 0

    def __repr__(self) -> str:
        return f"Topic({self.name!r}, {len(self.layout.fields)} fields, {self.size} bytes)"


class Recorder:
    """Records declared per-tick topics and events to an MCAP file without stalling the loop.

    Create it with :meth:`Recorder.open` (which starts the writer process), use it as a context
    manager, call :meth:`log` every tick and :meth:`event` for rare happenings. Leaving the
    ``with`` block, normally or by an exception, finalises the file.
    """

    def __init__(
        self,
        path: Path,
        topics: list[Topic],
        link: WriterLink,
        handoff_period_ns: int,
        batch_bytes: int,
    ):
        self.path = path
        self._topics = {t.name: t for t in topics}
        self._event_index = len(topics)
        self._ring = link.ring
        self._ring_size = len(link.ring)
        self._notify_fd = link.notify_fd
        self._ack_fd = link.ack_fd
        self.changes_fd = link.changes_fd
        """Read end (non-blocking) of the pipe the writer sends accepted live changes on, or
        ``None`` (``hil.live_changes.ChangePoller`` reads it)."""
        self._process = link.process
        self._handoff_period_ns = handoff_period_ns
        self._batch_bytes = batch_bytes
        self._lap_base = 0  # virtual offset of ring byte 0 in the current lap
        self._pos = 0  # ring position of the next record
        self._limit = 0  # records may be written up to here before the next hand-off
        self._batch_start = 0  # virtual offset where the batch not yet handed off starts
        self._acked = 0  # virtual offset the writer has copied out up to
        self._handoff_due_ns = -(2**63)  # forces a hand-off (and a limit) on the first record
        self._dropped_events = 0
        self._closed = False
        self._released = False
        self._failure: dict | None = None
        self._written: dict[str, int] | None = None
        self._live: dict | None = None
        self._live_failure: str | None = None
        self._status = b""

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        topics: Mapping[str, TopicSpec],
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Sequence[Attachment] = (),
        *,
        overwrite: bool = False,
        chunk_period_s: float = 0.75,
        handoff_period_s: float = 0.05,
        ring_bytes: int = 16 * 1024 * 1024,
        fsync: bool = True,
        start_timeout_s: float = 30.0,
        live: tuple[str, int] | None = None,
        live_changes: Any = None,
    ) -> Recorder:
        """Create the MCAP file, start its writer process and return the recorder.

        Parameters
        ----------
        path : path-like
            The ``.mcap`` file to create.
        topics : mapping
            Topic name -> ordered ``(field_name, type)`` pairs (see :mod:`hil.recording.schema`).
        metadata : mapping, optional
            Metadata records: name -> {key: value}, all strings.
        attachments : sequence of Attachment
            Files stored whole, e.g. the config.
        overwrite : bool
            Replace an existing file instead of refusing.
        chunk_period_s : float
            Longest time [s] between two flushes of the file to the OS (and fsyncs): the most
            a crash of both processes can lose, plus ``handoff_period_s``. Must be < 1.
        handoff_period_s : float
            Batch period [s of log time] of the loop-to-writer hand-off: the most a kill of the
            loop's process alone can lose.
        ring_bytes : int
            Shared ring buffer size [bytes]; at ~330 bytes/tick, 16 MiB is ~50 s of writer stall.
        fsync : bool
            fsync the file after each flush (survives power loss, not only process death).
        start_timeout_s : float
            How long [s] to wait for the writer process to open the file.
        live : (str, int), optional
            ``(host, port)``: the writer process also serves every message to Foxglove
            clients there (``docs/live.md``; port 0 lets the system choose, see
            :attr:`live_url`). Needs foxglove-sdk.
        live_changes : object, optional
            With ``live``: the validator of the changes clients may make (pickled to the
            writer, see :class:`hil.recording.live.LiveInputs`); accepted ones arrive on
            :attr:`changes_fd`. ``None``: the server refuses changes.

        Raises
        ------
        ConfigError
            The path cannot be created (exists, missing folder, permission).
        ValueError
            A topic, field, type, metadata or attachment is malformed.
        RunError
            The writer process did not start.
        UsageError
            The live view cannot serve at ``live`` (in use, foxglove-sdk missing).
        """
        layouts = validate_topics(topics)
        meta = check_metadata(metadata or {})
        check_attachments(attachments)
        _check_periods(chunk_period_s, handoff_period_s)
        _check_ring_bytes(ring_bytes, layouts)
        setup = writer_setup(layouts, meta, attachments, chunk_period_s=chunk_period_s,
                             handoff_period_s=handoff_period_s, ring_bytes=ring_bytes,
                             fsync=fsync, live=live,
                             live_changes=live_changes if live else None)
        path = Path(path)
        created = not os.path.lexists(path)
        out = _create_file(path, overwrite)
        try:
            link = start_writer(out.fileno(), ring_bytes, setup)
        except BaseException:
            _discard(path, created)
            raise
        finally:
            out.close()  # the writer has its own copy
        recorder = cls(
            path,
            [Topic(i, layout) for i, layout in enumerate(layouts)],
            link,
            handoff_period_ns=round(handoff_period_s * 1e9),
            batch_bytes=ring_bytes // 4,
        )
        try:
            recorder._wait_ready(start_timeout_s)
        except BaseException:
            recorder._abort()
            _discard(path, created)
            raise
        return recorder

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            ready, _, _ = select.select([self._ack_fd], [], [], 0.05)
            if ready and os.read(self._ack_fd, ACK.size):
                self._read_status()  # the live view's address comes before the ready ack
                return
            if self._process.poll() is not None:
                failure = self.storage_failure()
                if self._live_failure is not None:
                    raise UsageError(self._live_failure)
                if failure is not None:
                    raise RunError(f"cannot write the recording {self.path}: "
                                   f"{failure['error']}")
                raise RunError(
                    f"recording writer exited with code {self._process.returncode} before opening "
                    f"{self.path} (its error is printed above)"
                )
            if time.monotonic() > deadline:
                raise RunError(f"recording writer did not open {self.path} within {timeout_s} s")

    # ------------------------------------------------------------------ per tick
    def topic(self, name: str) -> Topic:
        """Handle of a declared topic, to pass to :meth:`log`; KeyError names the known ones."""
        try:
            return self._topics[name]
        except KeyError:
            raise KeyError(
                f"topic {name!r} was not declared; declared: {list(self._topics)}"
            ) from None

    def log(self, topic: Topic, log_time_ns: int, values: tuple[Any, ...]) -> None:
        """Record one message: the field values of ``topic`` at ``log_time_ns``.

        Costs one ``struct.pack_into`` into shared memory; every ``handoff_period_s`` of log time
        (or when the batch is large) it also hands the batch to the writer (one small pipe
        write). Never blocks: when the ring is full the message is dropped and counted.

        Parameters
        ----------
        topic : Topic
            From :meth:`topic`.
        log_time_ns : int
            Time of the tick [ns]; Unix-epoch based times show as dates in Foxglove.
        values : tuple
            One value per declared field, in declaration order.
        """
        pos = self._pos
        end = pos + topic.size
        if end > self._limit or log_time_ns >= self._handoff_due_ns:
            pos = self._handoff(topic.size, log_time_ns)
            if pos < 0:
                topic.dropped += 1
                return
            end = pos + topic.size
        try:
            topic.pack_into(
                self._ring, pos, log_time_ns, topic.index, topic.size, CDR_LE_HEADER, *values
            )
        except struct.error as exc:
            names = ", ".join(name for name, _ in topic.layout.fields)
            raise ValueError(
                f"{topic.name}: {exc}; expected {len(topic.layout.fields)} values ({names}), "
                f"got {len(values)}"
            ) from None
        self._pos = end

    def event(self, log_time_ns: int, level: int, name: str, message: str) -> None:
        """Record an event on ``/events`` (foxglove.Log): shown in Foxglove's Log panel.

        The caller's file and line are recorded with it. Never blocks; a full ring drops it.

        Parameters
        ----------
        log_time_ns : int
            Time of the event [ns].
        level : int
            :class:`LogLevel` (1 DEBUG ... 5 FATAL).
        name : str
            Who reports it, e.g. ``controller`` or ``watchdog``.
        message : str
            What happened; longer than 16 KiB is cut.
        """
        if level not in LogLevel._value2member_map_:
            raise ValueError(f"event level must be 1..5 (LogLevel), got {level!r}")
        caller = sys._getframe(1)
        texts = [
            s.encode("utf-8", "replace")[:EVENT_TEXT_LIMIT]
            for s in (name, message, caller.f_code.co_filename)
        ]
        payload = EVENT_HEAD.pack(level, caller.f_lineno, *map(len, texts)) + b"".join(texts)
        size = RING_HEADER.size + len(payload)
        pos = self._pos
        if pos + size > self._limit or log_time_ns >= self._handoff_due_ns:
            pos = self._handoff(size, log_time_ns)
            if pos < 0:
                self._dropped_events += 1
                return
        RING_HEADER.pack_into(self._ring, pos, log_time_ns, self._event_index, size)
        self._ring[pos + RING_HEADER.size : pos + size] = payload
        self._pos = pos + size

    @property
    def writer_pid(self) -> int:
        """Process id of the writer process (to watch it, or to stop it in tests)."""
        return self._process.pid

    @property
    def dropped(self) -> int:
        """Messages and events dropped so far because the ring was full."""
        return self._dropped_events + sum(t.dropped for t in self._topics.values())

    def storage_failure(self) -> dict | None:
        """Whether the writer could not write the file (a full disk, an I/O error), as it
        reported: ``{"errno", "error", "lost_from_ns", "file_bytes"}``, or ``None``. One
        non-blocking read of a pipe: cheap enough for a loop to call once a second. From the
        failure on, the file stays cut at its last complete chunk (readable; ``hil recover``
        finalises it) and what is logged is dropped, without blocking the loop."""
        self._read_status()
        return self._failure

    @property
    def live_url(self) -> str | None:
        """``ws://HOST:PORT`` where the writer serves the live view, or ``None`` (no ``live``)."""
        return self._live["url"] if self._live else None

    @property
    def written(self) -> dict[str, int] | None:
        """Once closed: the messages per topic the file holds (complete chunks only), as the
        writer counted them; ``None`` if it did not say (it was killed)."""
        self._read_status()
        return self._written

    def _read_status(self) -> None:
        """Read the writer's status lines (JSON on its stdout), without blocking."""
        if self._process.stdout is None or self._process.stdout.closed:
            return
        try:
            data = os.read(self._process.stdout.fileno(), 65536)
        except (BlockingIOError, OSError, ValueError):
            return
        if not data:
            return
        self._status += data
        *lines, self._status = self._status.split(b"\n")
        for line in lines:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if not isinstance(msg, dict):
                continue
            if isinstance(msg.get(STORAGE_FAILURE), dict) and self._failure is None:
                self._failure = msg[STORAGE_FAILURE]
            if isinstance(msg.get(WRITTEN), dict):
                self._written = msg[WRITTEN]
            if isinstance(msg.get(LIVE), dict):
                self._live = msg[LIVE]
            if isinstance(msg.get(LIVE_FAILURE), str):
                self._live_failure = msg[LIVE_FAILURE]

    # ------------------------------------------------------------------ hand-off
    def _send_batch(self) -> bool:
        """Tell the writer about the records logged since the last hand-off; False if it can't."""
        head = self._lap_base + self._pos
        if head == self._batch_start:
            return True
        try:
            os.write(self._notify_fd, NOTIFY.pack(self._batch_start, head))
        except BlockingIOError:
            return False  # the writer has not read for a long time: keep the batch, retry later
        except BrokenPipeError:
            self._abort()
            raise RunError(
                f"recording writer for {self.path} died (exit code {self._process.poll()}); "
                "its error is printed above"
            ) from None
        self._batch_start = head
        return True

    def _read_acks(self) -> None:
        """Drain the ack pipe, keeping the newest offset (acks are 8-byte atomic pipe writes)."""
        while True:
            try:
                data = os.read(self._ack_fd, 4096)
            except BlockingIOError:
                return
            if len(data) >= ACK.size:
                (self._acked,) = ACK.unpack_from(data, len(data) - ACK.size)
            if len(data) < 4096:
                return

    def _handoff(self, need: int, log_time_ns: int) -> int:
        """Hand off the batch, make room for ``need`` bytes; their ring position, or -1 if full.

        One pipe write per batch; the ack pipe is read only when the space known to be free
        would limit the next batch (about every 3/4 of the ring), not at every hand-off.
        """
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        self._handoff_due_ns = log_time_ns + self._handoff_period_ns
        if not self._send_batch():
            self._limit = self._pos  # the pending batch must go first: drop until it does
            return -1
        pos = self._pos
        if pos + need > self._ring_size:  # wrap: records never straddle the ring's end
            self._lap_base += self._ring_size
            self._pos = pos = 0
            self._batch_start = self._lap_base
        room = min(self._batch_bytes, self._ring_size - pos)
        free = self._acked + self._ring_size - self._lap_base - pos
        if free < room:
            self._read_acks()
            free = self._acked + self._ring_size - self._lap_base - pos
        self._limit = pos + min(free, room)
        return pos if pos + need <= self._limit else -1

    # ------------------------------------------------------------------ closing
    def close(self, timeout_s: float = 60.0) -> None:
        """Hand off the rest, let the writer finalise the file, wait for it (idempotent).

        Raises RunError if the writer failed or did not finish within ``timeout_s`` [s].
        """
        if self._closed:
            return
        self._closed = True
        self._limit = -1
        try:
            os.set_blocking(self._notify_fd, True)
            head = self._lap_base + self._pos
            message = NOTIFY.pack(CLOSE_MARK, self.dropped)
            if head != self._batch_start:
                message = NOTIFY.pack(self._batch_start, head) + message
            os.write(self._notify_fd, message)
        except BrokenPipeError:
            pass  # the writer is gone; its exit code below says how
        finally:
            finished = self._abort(timeout_s)
        if not finished:
            raise RunError(f"recording writer for {self.path} did not finish within {timeout_s} s")
        code = self._process.returncode
        if code != 0:
            raise RunError(f"recording writer for {self.path} failed with exit code {code}")
        # A file that could not be written is the caller's to report (storage_failure());
        # the writer ended well, with the file cut at its last complete chunk.

    def _abort(self, timeout_s: float = 5.0) -> bool:
        """Close our ends (the writer then finalises what it has), wait for it, free the ring.

        Returns False if the writer had to be killed after ``timeout_s`` [s]. Idempotent.
        """
        self._closed = True
        self._limit = -1
        if self._released:
            return True
        self._released = True
        for fd in (self._notify_fd, self._ack_fd, self.changes_fd):
            if fd is None:
                continue
            try:
                os.close(fd)
            except OSError:
                pass
        finished = True
        try:
            self._process.wait(timeout_s)
            for _ in range(3):  # its last words, before the pipe goes
                self._read_status()
        except subprocess.TimeoutExpired:
            finished = False
            self._process.kill()
            self._process.wait()
        self._ring.close()
        return finished

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()



def _check_periods(chunk_period_s: float, handoff_period_s: float) -> None:
    """ValueError unless 0 < handoff period <= chunk period < 1 s."""
    if not 0 < chunk_period_s < 1:
        raise ValueError(f"chunk_period_s must be in (0, 1) s, got {chunk_period_s}")
    if not 0 < handoff_period_s <= chunk_period_s:
        raise ValueError(
            f"handoff_period_s must be in (0, chunk_period_s], got {handoff_period_s}"
        )


def _check_ring_bytes(ring_bytes: int, layouts: list[TopicLayout]) -> None:
    """ValueError unless the ring holds 64 of the largest record (a topic's, or an event's)."""
    largest_record = max(
        RING_HEADER.size + EVENT_HEAD.size + 3 * EVENT_TEXT_LIMIT,
        *(RING_HEADER.size + layout.cdr_size for layout in layouts),
    )
    min_ring = 64 * largest_record  # a batch (a quarter of the ring) holds 16 of any record
    if ring_bytes < min_ring:
        raise ValueError(f"ring_bytes must be at least {min_ring}, got {ring_bytes}")


def _create_file(path: Path, overwrite: bool) -> BinaryIO:
    """The recording file, created (or, with ``overwrite``, truncated) as a regular file."""
    try:
        out = open(path, "wb" if overwrite else "xb")  # noqa: SIM115 - the caller closes it
    except FileExistsError:
        raise ConfigError(str(path), "exists; choose another name or pass overwrite") from None
    except OSError as exc:
        raise ConfigError(str(path), f"cannot create the recording: {exc.strerror}") from None
    if not stat.S_ISREG(os.fstat(out.fileno()).st_mode):  # /dev/null, a fifo...
        out.close()
        raise ConfigError(str(path), "not a regular file: a recording goes to a regular "
                          "file only")
    return out


def _discard(path: Path, created: bool) -> None:
    """Remove a recording that failed to start: only a file ``open`` created, never one that
    was there before."""
    if created:
        path.unlink(missing_ok=True)
