"""Starting the writer process from the loop's process: what it is sent, and its process.

:meth:`hil.recording.recorder.Recorder.open` calls these in turn: :func:`check_metadata` and
:func:`check_attachments` refuse what the caller passed before any file exists;
:func:`writer_setup` builds the setup the writer is sent (pickled on its stdin, see
:mod:`hil.recording.handoff`), with the recorder's own metadata record ``hil.recording``
(:func:`recording_metadata`); :func:`start_writer` creates the shared ring and the pipes and
starts ``python -m hil.recording.writer`` with them.
"""

from __future__ import annotations

import contextlib
import fcntl
import mmap
import os
import pickle
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mcap

import hil
from hil.errors import RunError
from hil.recording.handoff import RECORDING_END_METADATA, RECORDING_METADATA, Attachment
from hil.recording.schema import TopicLayout

__all__ = [
    "WriterLink",
    "check_attachments",
    "check_metadata",
    "recording_metadata",
    "start_writer",
    "writer_setup",
]


@dataclass(frozen=True)
class WriterLink:
    """The loop's side of a started writer process.

    Attributes
    ----------
    ring : mmap.mmap
        The shared ring buffer the loop packs records into.
    notify_fd : int
        Write end of the notify pipe (non-blocking).
    ack_fd : int
        Read end of the ack pipe (non-blocking).
    process : subprocess.Popen
        The writer; its stdout (the status lines) is non-blocking.
    changes_fd : int or None
        Read end of the live changes' pipe (non-blocking), with live changes allowed.
    """

    ring: mmap.mmap
    notify_fd: int
    ack_fd: int
    process: subprocess.Popen[bytes]
    changes_fd: int | None = None


def check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    """A copy of the caller's metadata records; ValueError for a malformed or reserved one.

    Parameters
    ----------
    metadata : mapping
        Record name -> {key: value}, all strings; the recorder's own names are refused.
    """
    checked = {}
    for name, record in metadata.items():
        if not isinstance(name, str) or not isinstance(record, Mapping):
            raise ValueError(f"metadata must map a name to a dict of str -> str: {name!r}")
        if name in (RECORDING_METADATA, RECORDING_END_METADATA):
            raise ValueError(f"metadata name {name!r} is reserved for the recorder")
        for key, value in record.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"metadata {name!r}: {key!r}: keys and values must be str")
        checked[name] = dict(record)
    return checked


def check_attachments(attachments: Sequence[Attachment]) -> None:
    """ValueError unless every item is an :class:`Attachment` whose data is bytes."""
    for att in attachments:
        if not isinstance(att, Attachment) or not isinstance(att.data, bytes | bytearray):
            raise ValueError(f"attachments must be Attachment(name, media_type, data): {att!r}")


def recording_metadata(
    layouts: Sequence[TopicLayout], chunk_period_s: float, handoff_period_s: float,
    ring_bytes: int,
) -> dict[str, str]:
    """The ``hil.recording`` metadata record: versions, topics and the recorder's options.

    Parameters
    ----------
    layouts : sequence of TopicLayout
        The per-tick topics, in declaration order.
    chunk_period_s, handoff_period_s : float
        The chunk and hand-off periods [s].
    ring_bytes : int
        Size of the shared ring [bytes].
    """
    return {
        "hil_version": hil.__version__,
        "mcap_version": getattr(mcap, "__version__", "unknown"),
        "python": sys.version.split()[0],
        "topics": ",".join(layout.topic for layout in layouts),
        "chunk_period_s": repr(chunk_period_s),
        "handoff_period_s": repr(handoff_period_s),
        "ring_bytes": str(ring_bytes),
    }


def writer_setup(
    layouts: Sequence[TopicLayout],
    metadata: Mapping[str, Mapping[str, str]],
    attachments: Sequence[Attachment],
    *,
    chunk_period_s: float,
    handoff_period_s: float,
    ring_bytes: int,
    fsync: bool,
    live: tuple[str, int] | None = None,
    live_changes: Any = None,
) -> dict[str, Any]:
    """What the writer process is sent: topics, metadata, attachments, chunk period, fsync,
    and the live view's address.

    Parameters
    ----------
    layouts : sequence of TopicLayout
        The per-tick topics, in declaration order.
    metadata : mapping
        The caller's metadata records, checked (:func:`check_metadata`).
    attachments : sequence of Attachment
        Checked (:func:`check_attachments`); a time of 0 becomes now [ns since the epoch].
    chunk_period_s, handoff_period_s : float
        The chunk and hand-off periods [s].
    ring_bytes : int
        Size of the shared ring [bytes].
    fsync : bool
        Whether the writer fsyncs the file after each chunk.
    live : (str, int), optional
        ``(host, port)``: the writer also serves the ticks to Foxglove there
        (:mod:`hil.recording.live`); ``None``: no live view.
    live_changes : object, optional
        With ``live``: the validator of live changes the writer's server takes
        (``hil.live_changes.ChangeValidator``, pickled; :class:`hil.recording.live.LiveInputs`
        says what it must do); ``None``: the server refuses changes.
    """
    open_ns = time.time_ns()
    return {
        "topics": [(layout.topic, list(layout.fields)) for layout in layouts],
        "metadata": {
            **metadata,
            RECORDING_METADATA: recording_metadata(
                layouts, chunk_period_s, handoff_period_s, ring_bytes
            ),
        },
        "attachments": [
            (
                a.name,
                a.media_type,
                bytes(a.data),
                a.log_time_ns or open_ns,
                a.create_time_ns or open_ns,
            )
            for a in attachments
        ],
        "chunk_period_s": chunk_period_s,
        "fsync": fsync,
        "library": f"trms-hil/{hil.__version__}",
        "live": {"host": live[0], "port": int(live[1]), "rate_hz": 0.0,
                 "changes": live_changes} if live else None,
    }


def start_writer(out_fd: int, ring_bytes: int, setup: dict[str, Any]) -> WriterLink:
    """Create the ring and the pipes, start the writer on them and ``out_fd``, send the setup.

    The writer has its own copy of ``out_fd``: the caller closes its own. The writer says it is
    ready with its first ack (see :mod:`hil.recording.handoff`); this does not wait for it.

    Parameters
    ----------
    out_fd : int
        The recording file, open for writing.
    ring_bytes : int
        Size of the shared ring [bytes].
    setup : dict
        From :func:`writer_setup`.

    Raises
    ------
    RunError
        The ring cannot be set up or the process cannot be started.
    """
    ring_fd = os.memfd_create("hil-recording-ring")
    notify_r, notify_w = os.pipe()
    ack_r, ack_w = os.pipe()
    child_fds: tuple[int, ...] = (ring_fd, notify_r, ack_w, out_fd)
    changes_r = None
    if (setup.get("live") or {}).get("changes") is not None:
        changes_r, changes_w = os.pipe()
        with contextlib.suppress(OSError):  # the smallest pipe: a flood waits in 4 KiB
            fcntl.fcntl(changes_w, fcntl.F_SETPIPE_SZ, CHANGES_PIPE_BYTES)
        child_fds += (changes_w,)
    try:
        try:
            os.ftruncate(ring_fd, ring_bytes)
            # MAP_POPULATE: the pages exist before the loop touches them (no page faults).
            ring = mmap.mmap(ring_fd, ring_bytes, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE)
        except OSError as exc:
            raise RunError(f"cannot set up the recording's shared ring of {ring_bytes} "
                           f"bytes: {exc.strerror}") from None
        try:
            process = _spawn(child_fds, setup)
        except BaseException:
            ring.close()
            raise
    except BaseException:
        os.close(notify_w)
        os.close(ack_r)
        if changes_r is not None:
            os.close(changes_r)
        raise
    finally:
        for fd in (*child_fds[:3], *child_fds[4:]):
            os.close(fd)
    os.set_blocking(notify_w, False)
    os.set_blocking(ack_r, False)
    if changes_r is not None:
        os.set_blocking(changes_r, False)
    assert process.stdout is not None
    os.set_blocking(process.stdout.fileno(), False)
    return WriterLink(ring, notify_w, ack_r, process, changes_r)


CHANGES_PIPE_BYTES = 4096
"""Capacity of the live changes' pipe (writer -> loop): about 40 changes."""


def _spawn(fds: tuple[int, ...], setup: dict[str, Any]) -> subprocess.Popen[bytes]:
    """Start ``python -m hil.recording.writer`` with our fds and send it the setup."""
    env = dict(os.environ)
    root = str(Path(hil.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "hil.recording.writer", *map(str, fds)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,  # the status lines (handoff: storage_failure, written)
            pass_fds=fds,
            env=env,
        )
    except OSError as exc:
        raise RunError(f"cannot start the recording writer: {exc}") from None
    assert process.stdin is not None
    try:
        pickle.dump(setup, process.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        process.stdin.close()
    except BrokenPipeError:
        pass  # it died at start; Recorder._wait_ready reports its exit code
    return process
