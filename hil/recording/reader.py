"""Reading recordings back: column arrays per topic, events, metadata, attachments.

:func:`open_recording` makes one linear pass over the file (:mod:`hil.recording.scan`; it does
not need the summary), so a file cut short by a killed process reads too: it warns with
:class:`TruncatedRecordingWarning` and keeps every complete record before the cut.
:func:`hil.recording.repair.recover` rewrites those records as a valid, finalised MCAP file
(``hil recover BROKEN -o FIXED``).

Flat ros2msg/CDR topics (all primitive fields, as the recorder writes) decode into numpy columns
in one ``np.frombuffer`` per topic; JSON topics (``/events``) decode per message.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Header, Metadata, Schema

from hil.recording.handoff import Attachment
from hil.recording.scan import RecordScan, read_record
from hil.recording.schema import EVENTS_TOPIC, RESERVED_FIELD, cdr_dtype, parse_ros2msg

__all__ = [
    "Event",
    "Recording",
    "TopicInfo",
    "TruncatedRecordingWarning",
    "DamagedRecordingWarning",
    "open_recording",
]

# Prefix of each message kept per channel: log time and publish time, then the data.
_TIMES = 16


class DamagedRecordingWarning(UserWarning):
    """A recording had damaged parts (a chunk that fails its CRC, a record that does not
    decode): they were skipped, and the warning lists them; the rest was read."""


class TruncatedRecordingWarning(UserWarning):
    """The file ends before its footer (the recording process was killed); see ``recover``."""


@dataclass(frozen=True)
class Event:
    """One ``/events`` message (foxglove.Log).

    Attributes
    ----------
    log_time_ns : int
        Time of the event [ns].
    level : int
        1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL.
    name, message, file : str
        Reporter, text, and the source file that called ``Recorder.event``.
    line : int
        Line in ``file``.
    """

    log_time_ns: int
    level: int
    name: str
    message: str
    file: str
    line: int


@dataclass
class TopicInfo:
    """What the file says about one channel.

    Attributes
    ----------
    topic, message_encoding, schema_name, schema_encoding : str
        As in the Channel and Schema records.
    schema_text : str
        The schema data as text (ros2msg text or JSON Schema).
    fields : list of (str, str) or None
        ``(field_name, type)`` pairs for a flat ros2msg/CDR topic, None otherwise.
    message_count : int
        Complete messages read.
    """

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_text: str
    fields: list[tuple[str, str]] | None
    message_count: int = 0



class Recording:
    """A recording read into memory: topics, column arrays, events, metadata, attachments.

    Get one from :func:`open_recording`. Attributes: ``path``, ``profile`` and ``library`` (from
    the MCAP header), ``metadata`` (name -> dict), ``attachments`` (list of
    :class:`~hil.recording.handoff.Attachment`), ``topics`` (topic -> :class:`TopicInfo`),
    ``truncated`` and ``truncated_at`` (byte offset of the cut), ``problems`` (damaged parts).
    """

    def __init__(self, path: Path):
        self.path = path
        self.profile = ""
        self.library = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[Attachment] = []
        self.topics: dict[str, TopicInfo] = {}
        self.truncated_at: int | None = None
        self.problems: list[str] = []
        # Per channel: slices of (log time, publish time, data) in file order.
        self._parts: dict[str, list[memoryview]] = {}
        self._columns: dict[str, dict[str, np.ndarray]] = {}

    @property
    def truncated(self) -> bool:
        """True if the file ended before its footer."""
        return self.truncated_at is not None

    def _load(self, scan: RecordScan) -> None:
        schemas: dict[int, Schema] = {}
        channel_parts: dict[int, list[memoryview]] = {}
        for opcode, body in scan.records():
            if opcode == Opcode.MESSAGE:
                if len(body) < 6 + _TIMES:
                    self.problems.append("a damaged Message record skipped (too short)")
                    continue
                channel_id = body[0] | body[1] << 8
                parts = channel_parts.get(channel_id)
                if parts is None:
                    self.problems.append(f"message on unknown channel {channel_id} skipped")
                    channel_parts[channel_id] = parts = []
                parts.append(body[6:])
            elif opcode == Opcode.SCHEMA:
                schema = read_record(Schema, body, self.problems)
                if schema is not None:
                    schemas.setdefault(schema.id, schema)
            elif opcode == Opcode.CHANNEL:
                channel = read_record(Channel, body, self.problems)
                if channel is None:
                    continue
                if channel.id not in channel_parts:
                    channel_parts[channel.id] = parts = []
                    self._add_topic(channel, schemas.get(channel.schema_id), parts)
            elif opcode == Opcode.METADATA:
                meta = read_record(Metadata, body, self.problems)
                if meta is not None:
                    self.metadata[meta.name] = dict(meta.metadata)
            elif opcode == Opcode.ATTACHMENT:
                att = read_record(McapAttachment, body, self.problems)
                if att is None:
                    continue
                self.attachments.append(
                    Attachment(
                        att.name, att.media_type, bytes(att.data), att.log_time, att.create_time
                    )
                )
            elif opcode == Opcode.HEADER:
                header = read_record(Header, body, self.problems)
                if header is not None:
                    self.profile, self.library = header.profile, header.library
        self.truncated_at = scan.truncated_at
        self.problems.extend(scan.problems)
        for topic, parts in self._parts.items():
            self.topics[topic].message_count = len(parts)

    def _add_topic(self, channel: Channel, schema: Schema | None, parts: list[memoryview]) -> None:
        text = bytes(schema.data).decode("utf-8", "replace") if schema else ""
        fields = None
        if schema and schema.encoding == "ros2msg" and channel.message_encoding == "cdr":
            fields = parse_ros2msg(text)
            if fields and any(name == RESERVED_FIELD for name, _ in fields):
                fields = None
        self.topics[channel.topic] = TopicInfo(
            topic=channel.topic,
            message_encoding=channel.message_encoding,
            schema_name=schema.name if schema else "",
            schema_encoding=schema.encoding if schema else "",
            schema_text=text,
            fields=fields,
        )
        self._parts[channel.topic] = parts

    def _info(self, topic: str) -> TopicInfo:
        try:
            return self.topics[topic]
        except KeyError:
            raise KeyError(
                f"no topic {topic!r} in {self.path}; topics: {list(self.topics)}"
            ) from None

    def columns(self, topic: str) -> dict[str, np.ndarray]:
        """One numpy array per field of a flat CDR topic, plus ``log_time_ns`` [ns, int64].

        Arrays are in file order (the order the loop logged them); the result is cached.
        Raises ValueError for a topic whose schema is not a flat list of primitives.
        """
        cached = self._columns.get(topic)
        if cached is not None:
            return cached
        info = self._info(topic)
        if info.fields is None:
            raise ValueError(
                f"{topic}: not a flat ros2msg/CDR topic ({info.schema_encoding}/"
                f"{info.message_encoding}); use messages()"
            )
        message = cdr_dtype(info.fields, _TIMES)
        assert message.names is not None and message.fields is not None
        dtype = np.dtype(
            {
                "names": [RESERVED_FIELD, *message.names],  # log time first, as stored
                "formats": ["<i8", *(message.fields[n][0] for n in message.names)],
                "offsets": [0, *(message.fields[n][1] for n in message.names)],
                "itemsize": message.itemsize,
            }
        )
        parts = self._parts[topic]
        blob = b"".join(parts)
        if len(blob) != len(parts) * dtype.itemsize:
            if any(len(p) < dtype.itemsize for p in parts):
                raise ValueError(f"{topic}: a message is shorter than its schema's fields")
            blob = b"".join(p[: dtype.itemsize] for p in parts)  # trailing bytes, e.g. padding
        table = np.frombuffer(blob, dtype=dtype)
        names = [RESERVED_FIELD, *message.names]
        result = {name: np.ascontiguousarray(table[name]) for name in names}
        self._columns[topic] = result
        return result

    def raw_messages(self, topic: str) -> Iterator[tuple[int, memoryview]]:
        """Each message of a topic as stored, ``(log_time_ns, data)``, in file order (what
        ``hil view`` serves)."""
        self._info(topic)
        for part in self._parts[topic]:
            yield int.from_bytes(part[:8], "little"), part[_TIMES:]

    def messages(self, topic: str) -> Iterator[dict[str, Any]]:
        """Each message of a topic as a dict (fields plus ``log_time_ns``), in file order.

        Flat CDR topics decode through :meth:`columns`; JSON topics through :func:`json.loads`.
        """
        info = self._info(topic)
        if info.fields is not None:
            cols = self.columns(topic)
            names = list(cols)
            for row in zip(*(cols[n].tolist() for n in names), strict=True):
                yield dict(zip(names, row, strict=True))
        elif info.message_encoding == "json":
            for part in self._parts[topic]:
                try:
                    message = json.loads(bytes(part[_TIMES:]))
                except ValueError:  # UnicodeDecodeError is one
                    self.problems.append(f"{topic}: a damaged JSON message skipped")
                    continue
                if not isinstance(message, dict):
                    self.problems.append(f"{topic}: a message that is not an object skipped")
                    continue
                message[RESERVED_FIELD] = int.from_bytes(part[:8], "little")
                yield message
        else:
            raise ValueError(f"{topic}: cannot decode {info.message_encoding} messages")

    @property
    def events(self) -> list[Event]:
        """The ``/events`` messages (empty if the topic is absent)."""
        if EVENTS_TOPIC not in self.topics:
            return []
        out = []
        for m in self.messages(EVENTS_TOPIC):
            try:
                out.append(Event(m[RESERVED_FIELD], int(m.get("level", 0)),
                                 str(m.get("name", "")), str(m.get("message", "")),
                                 str(m.get("file", "")), int(m.get("line", 0))))
            except (TypeError, ValueError):
                self.problems.append(f"{EVENTS_TOPIC}: an event with damaged fields skipped")
        return out

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._parts.clear()
        self._columns.clear()


def open_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording; warns :class:`TruncatedRecordingWarning` if it was cut short.

    Raises ConfigError if the file is missing or not an MCAP file.
    """
    scan = RecordScan(path)
    recording = Recording(scan.path)
    try:
        recording._load(scan)
    finally:
        scan.close()
    if recording.truncated:
        counts = ", ".join(f"{t} {i.message_count}" for t, i in recording.topics.items())
        warnings.warn(
            f"{scan.path}: truncated at byte {recording.truncated_at} of {scan.size} "
            f"(recording interrupted?); read the complete records before the cut ({counts}). "
            f"`hil recover {scan.path} -o FIXED` writes a finalised copy.",
            TruncatedRecordingWarning,
            stacklevel=2,
        )
    if recording.problems:
        shown = "; ".join(recording.problems[:5])
        more = f" (and {len(recording.problems) - 5} more)" if len(recording.problems) > 5 else ""
        warnings.warn(f"{scan.path}: damaged parts skipped: {shown}{more}",
                      DamagedRecordingWarning, stacklevel=2)
    return recording

