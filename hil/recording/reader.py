"""Reading recordings back: column arrays per topic, events, metadata, attachments; recovery.

:func:`open_recording` makes one linear pass over the file (it does not need the summary), so a
file cut short by a killed process reads too: it warns with :class:`TruncatedRecordingWarning`
and keeps every complete record before the cut. :func:`recover` rewrites those records as a
valid, finalised MCAP file (``hil recover BROKEN -o FIXED``).

Flat ros2msg/CDR topics (all primitive fields, as the recorder writes) decode into numpy columns
in one ``np.frombuffer`` per topic; JSON topics (``/events``) decode per message.
"""

from __future__ import annotations

import json
import mmap
import os
import stat
import struct
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import Any

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

from hil.errors import ConfigError
from hil.recording.handoff import Attachment
from hil.recording.schema import EVENTS_TOPIC, RESERVED_FIELD, cdr_dtype, parse_ros2msg

__all__ = [
    "Event",
    "Recording",
    "RecoverStats",
    "TopicInfo",
    "TruncatedRecordingWarning",
    "DamagedRecordingWarning",
    "open_recording",
    "recover",
]

MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_HEAD = _MESSAGE.size
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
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


@dataclass
class RecoverStats:
    """What :func:`recover` kept.

    Attributes
    ----------
    messages : int
        Messages written to the fixed file.
    per_topic : dict of str to int
        Messages per topic.
    schemas, channels, metadata, attachments : int
        Records of each kind written.
    truncated_at : int or None
        Byte offset where the broken file stopped being readable, None if it was complete.
    problems : list of str
        Damaged parts skipped (bad chunk CRC, undecodable chunk, unknown channel).
    """

    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    schemas: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    truncated_at: int | None = None
    problems: list[str] = field(default_factory=list)


class _Scan:
    """One linear pass over an MCAP file, yielding complete records in file order.

    Chunks are decompressed and their records yielded in place of the chunk, so a consumer sees
    Schema, Channel and Message records alike wherever they are. Index and summary records are
    skipped. After iteration, ``truncated_at`` is the offset of the first incomplete record (or
    None when the footer was reached) and ``problems`` lists skipped damaged chunks.
    """

    _WANTED = frozenset(
        (
            Opcode.HEADER,
            Opcode.SCHEMA,
            Opcode.CHANNEL,
            Opcode.MESSAGE,
            Opcode.METADATA,
            Opcode.ATTACHMENT,
        )
    )

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        try:
            st = os.stat(self.path)  # before opening: opening a fifo waits for a writer
        except FileNotFoundError:
            raise ConfigError(str(self.path), "no such file") from None
        except OSError as exc:
            raise ConfigError(str(self.path), f"cannot open it: {exc.strerror}") from None
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(str(self.path), "is a folder, not an MCAP file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(str(self.path), "not a regular file (a device, fifo or socket); "
                              "a recording is a regular .mcap file")
        try:
            with open(self.path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if size < len(MAGIC):
                    raise ConfigError(str(self.path), "not an MCAP file (shorter than its magic)")
                self.data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
                self.size = size
        except OSError as exc:
            raise ConfigError(str(self.path), f"cannot read it: {exc.strerror}") from None
        if self.data[: len(MAGIC)] != MAGIC:
            self.data.close()
            raise ConfigError(str(self.path), "not an MCAP file (no MCAP magic at the start)")
        self.truncated_at: int | None = None
        self.problems: list[str] = []

    def close(self) -> None:
        self.data.close()

    def records(self) -> Iterator[tuple[int, memoryview]]:
        """``(opcode, body)`` of each complete wanted record, chunk contents expanded."""
        data = self.data
        end = len(data)
        view = memoryview(data)
        offset = len(MAGIC)
        try:
            while True:
                if offset + _RECORD.size > end:
                    self.truncated_at = offset
                    return
                opcode, length = _RECORD.unpack_from(data, offset)
                body = offset + _RECORD.size
                if body + length > end:
                    self.truncated_at = offset
                    return
                if opcode == Opcode.CHUNK:
                    chunk = self._decompress(view[body : body + length], offset)
                    if chunk is not None:
                        yield from self._chunk_records(chunk, offset)
                elif opcode == Opcode.FOOTER:
                    return
                elif opcode in self._WANTED:
                    # A copy: nothing may keep the mmap busy once the scan is over.
                    yield opcode, memoryview(data[body : body + length])
                offset = body + length
        finally:
            view.release()

    def _decompress(self, body: memoryview, offset: int) -> memoryview | None:
        try:
            start_time, end_time, size, crc, n = _CHUNK_HEAD.unpack_from(body)
            compression = bytes(body[_CHUNK_HEAD.size : _CHUNK_HEAD.size + n]).decode()
        except (struct.error, UnicodeDecodeError):
            self.problems.append(f"chunk at byte {offset}: damaged header, skipped")
            return None
        if size > 1 << 31:
            self.problems.append(f"chunk at byte {offset}: damaged (claims {size} bytes), "
                                 "skipped")
            return None
        records = body[_CHUNK_HEAD.size + n + 8 :]
        try:
            if compression == "zstd":
                raw = zstandard.ZstdDecompressor().decompress(records, max_output_size=size)
            elif compression == "lz4":
                raw = lz4.frame.decompress(records)
            elif compression == "":
                raw = bytes(records)
            else:
                self.problems.append(f"chunk at byte {offset}: unknown compression {compression!r}")
                return None
        except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as exc:
            self.problems.append(f"chunk at byte {offset}: cannot decompress ({exc})")
            return None
        if len(raw) != size or (crc and zlib.crc32(raw) != crc):
            self.problems.append(f"chunk at byte {offset}: damaged (size or CRC mismatch), skipped")
            return None
        return memoryview(raw)

    def _chunk_records(self, chunk: memoryview, offset: int) -> Iterator[tuple[int, memoryview]]:
        end = len(chunk)
        pos = 0
        wanted = self._WANTED
        while pos + _RECORD.size <= end:
            opcode, length = _RECORD.unpack_from(chunk, pos)
            body = pos + _RECORD.size
            pos = body + length
            if pos > end:
                break
            if opcode in wanted:
                yield opcode, chunk[body:pos]
        if pos != end:
            self.problems.append(f"chunk at byte {offset}: records overrun the chunk, rest skipped")


_DAMAGE = (UnicodeDecodeError, EndOfFile, struct.error, ValueError, IndexError, OverflowError)
"""What a damaged record raises while it is decoded (mcap's records and ``struct``)."""


def _read(record_type: Any, body: memoryview, problems: list[str] | None = None) -> Any:
    """A record decoded, or ``None`` (noted in ``problems``) when its bytes are damaged."""
    try:
        return record_type.read(ReadDataStream(BytesIO(body)))
    except _DAMAGE as exc:
        if problems is None:
            raise
        problems.append(f"a damaged {record_type.__name__} record skipped "
                        f"({type(exc).__name__})")
        return None


class Recording:
    """A recording read into memory: topics, column arrays, events, metadata, attachments.

    Get one from :func:`open_recording`. Attributes: ``path``, ``profile`` and ``library`` (from
    the MCAP header), ``metadata`` (name -> dict), ``attachments`` (list of
    :class:`~hil.recording.recorder.Attachment`), ``topics`` (topic -> :class:`TopicInfo`),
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

    def _load(self, scan: _Scan) -> None:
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
                schema = _read(Schema, body, self.problems)
                if schema is not None:
                    schemas.setdefault(schema.id, schema)
            elif opcode == Opcode.CHANNEL:
                channel = _read(Channel, body, self.problems)
                if channel is None:
                    continue
                if channel.id not in channel_parts:
                    channel_parts[channel.id] = parts = []
                    self._add_topic(channel, schemas.get(channel.schema_id), parts)
            elif opcode == Opcode.METADATA:
                meta = _read(Metadata, body, self.problems)
                if meta is not None:
                    self.metadata[meta.name] = dict(meta.metadata)
            elif opcode == Opcode.ATTACHMENT:
                att = _read(McapAttachment, body, self.problems)
                if att is None:
                    continue
                self.attachments.append(
                    Attachment(
                        att.name, att.media_type, bytes(att.data), att.log_time, att.create_time
                    )
                )
            elif opcode == Opcode.HEADER:
                header = _read(Header, body, self.problems)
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
    scan = _Scan(path)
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


def recover(
    broken_path: str | os.PathLike[str], fixed_path: str | os.PathLike[str]
) -> RecoverStats:
    """Rewrite every complete record of a (possibly truncated) MCAP file as a finalised file.

    Schemas, channels, messages (in file order, same times and sequence numbers), metadata and
    attachments are kept; a metadata record ``hil.recover`` says where the file was cut. The
    output gets a fresh summary, chunk and message indexes, and statistics.

    Raises ConfigError if the input is missing or not MCAP, or the output cannot be created.
    """
    fixed = Path(fixed_path)
    scan = _Scan(broken_path)  # a missing, special or unreadable input is refused first
    try:
        same = fixed.exists() and os.path.samefile(fixed, broken_path)
        same = same or fixed.resolve() == Path(broken_path).resolve()
    except (OSError, RuntimeError):  # a loop of links: not the input, which just opened
        same = False
    if same:
        # The same file by any name (a hard link, a symbolic link): writing it would truncate
        # the input it is being read from.
        scan.close()
        raise ConfigError(str(fixed), f"is the same file as {broken_path}; the output must be "
                          "another file")
    # Written beside the output and renamed over it once complete: a recover that fails
    # (or is killed) leaves no partial output, and an existing one is replaced whole or not.
    partial = fixed.with_name(f".{fixed.name}.partial-{os.getpid()}")
    try:
        out = open(partial, "xb")  # noqa: SIM115 - closed in finally
    except OSError as exc:
        scan.close()
        raise ConfigError(str(fixed), f"cannot create: {exc.strerror}") from None
    stats = RecoverStats()
    try:
        writer = Writer(out, compression=CompressionType.ZSTD)
        started = False
        schemas: dict[int, Schema] = {}
        schema_ids: dict[int, int] = {}
        channels: dict[int, tuple[int, str]] = {}  # old id -> (new id, topic)
        unknown: set[int] = set()
        for opcode, body in scan.records():
            if opcode == Opcode.HEADER:
                header = _read(Header, body, stats.problems)
                if header is not None and not started:
                    writer.start(header.profile, header.library)
                    started = True
                continue
            if not started:
                writer.start("", "")
                started = True
            if opcode == Opcode.MESSAGE:
                if len(body) < _MESSAGE_HEAD:
                    stats.problems.append("a damaged Message record skipped (too short)")
                    continue
                channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(body)
                target = channels.get(channel_id)
                if target is None:
                    unknown.add(channel_id)
                    continue
                writer.add_message(
                    target[0], log_time, bytes(body[_MESSAGE_HEAD:]), publish_time, sequence
                )
                stats.messages += 1
                stats.per_topic[target[1]] += 1
            elif opcode == Opcode.SCHEMA:
                schema = _read(Schema, body, stats.problems)
                if schema is not None:
                    schemas.setdefault(schema.id, schema)
            elif opcode == Opcode.CHANNEL:
                channel = _read(Channel, body, stats.problems)
                if channel is None or channel.id in channels:
                    continue
                schema_id = 0
                if channel.schema_id:
                    if channel.schema_id not in schemas:
                        stats.problems.append(f"channel {channel.topic}: its schema is missing")
                        continue
                    if channel.schema_id not in schema_ids:
                        schema = schemas[channel.schema_id]
                        schema_ids[schema.id] = writer.register_schema(
                            schema.name, schema.encoding, bytes(schema.data)
                        )
                        stats.schemas += 1
                    schema_id = schema_ids[channel.schema_id]
                new_id = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )
                channels[channel.id] = (new_id, channel.topic)
                stats.per_topic.setdefault(channel.topic, 0)
                stats.channels += 1
            elif opcode == Opcode.METADATA:
                meta = _read(Metadata, body, stats.problems)
                if meta is None:
                    continue
                writer.add_metadata(meta.name, dict(meta.metadata))
                stats.metadata += 1
            elif opcode == Opcode.ATTACHMENT:
                att = _read(McapAttachment, body, stats.problems)
                if att is None:
                    continue
                writer.add_attachment(
                    att.create_time, att.log_time, att.name, att.media_type, bytes(att.data)
                )
                stats.attachments += 1
        if not started:
            writer.start("", "")
        stats.truncated_at = scan.truncated_at
        stats.problems += scan.problems + [
            f"messages on channel {c} skipped: no Channel record" for c in sorted(unknown)
        ]
        writer.add_metadata(
            "hil.recover",
            {
                "source": str(scan.path),
                "truncated_at": "" if scan.truncated_at is None else str(scan.truncated_at),
                "problems": "; ".join(stats.problems),
            },
        )
        stats.metadata += 1
        writer.finish()
        out.close()
        os.replace(partial, fixed)
    finally:
        out.close()
        scan.close()
        partial.unlink(missing_ok=True)  # gone already when it was renamed
    return stats
