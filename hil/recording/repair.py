"""Rewriting a cut or damaged recording as a valid, finalised MCAP file (``hil recover``).

:func:`recover` takes every complete record that :class:`~hil.recording.scan.RecordScan`
finds (the damaged parts skipped and listed) and writes them again with ``mcap.writer.Writer``,
which adds what a cut file lacks: the summary, the chunk and message indexes, the statistics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.opcode import Opcode
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

from hil.errors import ConfigError
from hil.recording.scan import MESSAGE, RecordScan, read_record

__all__ = ["RecoverStats", "recover"]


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
    scan = RecordScan(broken_path)  # a missing, special or unreadable input is refused first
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
                header = read_record(Header, body, stats.problems)
                if header is not None and not started:
                    writer.start(header.profile, header.library)
                    started = True
                continue
            if not started:
                writer.start("", "")
                started = True
            if opcode == Opcode.MESSAGE:
                if len(body) < MESSAGE.size:
                    stats.problems.append("a damaged Message record skipped (too short)")
                    continue
                channel_id, sequence, log_time, publish_time = MESSAGE.unpack_from(body)
                target = channels.get(channel_id)
                if target is None:
                    unknown.add(channel_id)
                    continue
                writer.add_message(
                    target[0], log_time, bytes(body[MESSAGE.size:]), publish_time, sequence
                )
                stats.messages += 1
                stats.per_topic[target[1]] += 1
            elif opcode == Opcode.SCHEMA:
                schema = read_record(Schema, body, stats.problems)
                if schema is not None:
                    schemas.setdefault(schema.id, schema)
            elif opcode == Opcode.CHANNEL:
                channel = read_record(Channel, body, stats.problems)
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
                meta = read_record(Metadata, body, stats.problems)
                if meta is None:
                    continue
                writer.add_metadata(meta.name, dict(meta.metadata))
                stats.metadata += 1
            elif opcode == Opcode.ATTACHMENT:
                att = read_record(McapAttachment, body, stats.problems)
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
