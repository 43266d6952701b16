"""An MCAP file checked against the specification, independently of the code that wrote it.

:func:`check_mcap` walks the file record by record with the ``mcap`` library's record parsers
and its own offsets, and asserts what the specification promises and readers rely on: the
magic at both ends, the data section CRC in Data End, the summary CRC in the Footer, summary
offsets that point at their groups, chunk indexes that point at real chunks with the sizes,
times and compression they claim, chunk CRCs, message indexes whose every entry lands on a
Message record of its channel with its log time, and statistics that count what is there.
It returns the messages in file order, so a test can compare them with what it wrote.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from io import BytesIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
RECORD = struct.Struct("<BQ")
MESSAGE = struct.Struct("<HIQQ")
index_type_opcode = {
    Opcode.METADATA: Opcode.METADATA_INDEX,
    Opcode.ATTACHMENT: Opcode.ATTACHMENT_INDEX,
}


@dataclass(frozen=True)
class Msg:
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


def _records(data: bytes | memoryview, start: int = 0, end: int | None = None):
    """(offset, opcode, body) of each record in data[start:end]; asserts they tile it."""
    end = len(data) if end is None else end
    pos = start
    while pos < end:
        opcode, length = RECORD.unpack_from(data, pos)
        body = pos + RECORD.size
        assert body + length <= end, f"record at {pos} overruns its section"
        yield pos, opcode, bytes(data[body : body + length])
        pos = body + length
    assert pos == end


def _parse(record_type, body: bytes):
    return record_type.read(ReadDataStream(BytesIO(body)))


@dataclass
class Checked:
    """What :func:`check_mcap` found: messages in file order, and the summary's records."""

    messages: list[Msg]
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    statistics: Statistics
    chunk_indexes: list[ChunkIndex]
    top_level_opcodes: list[int]

    def by_topic(self) -> dict[str, list[Msg]]:
        out: dict[str, list[Msg]] = {c.topic: [] for c in self.channels.values()}
        for m in self.messages:
            out[self.channels[m.channel_id].topic].append(m)
        return out


def check_mcap(data: bytes) -> Checked:
    assert data[:8] == MAGIC and data[-8:] == MAGIC
    footer_at = len(data) - 8 - (RECORD.size + 20)
    opcode, length = RECORD.unpack_from(data, footer_at)
    assert (opcode, length) == (Opcode.FOOTER, 20)
    footer = _parse(Footer, data[footer_at + RECORD.size : footer_at + RECORD.size + 20])
    assert 0 < footer.summary_start < footer.summary_offset_start < footer_at

    # Summary CRC: the summary section and the Footer up to its CRC field.
    covered = data[footer.summary_start : footer_at + RECORD.size + 16]
    assert zlib.crc32(covered) == footer.summary_crc, "summary CRC"

    # Data section: everything after the magic up to the summary; Data End last.
    top = list(_records(data, 8, footer.summary_start))
    data_end_at, opcode, body = top[-1]
    assert opcode == Opcode.DATA_END
    data_end = _parse(DataEnd, body)
    assert data_end.data_section_crc == zlib.crc32(data[:data_end_at]), "data section CRC"
    assert top[0][1] == Opcode.HEADER
    assert all(op != Opcode.DATA_END for _, op, _ in top[:-1])

    # Summary: groups, each pointed at by its summary offset.
    summary = list(_records(data, footer.summary_start, footer.summary_offset_start))
    offsets = [
        _parse(SummaryOffset, body)
        for _, op, body in _records(data, footer.summary_offset_start, footer_at)
        if op == Opcode.SUMMARY_OFFSET
    ]
    groups: dict[int, list[bytes]] = {}
    for so in offsets:
        records = list(_records(data, so.group_start, so.group_start + so.group_length))
        assert all(op == so.group_opcode for _, op, _ in records), so
        groups[so.group_opcode] = [body for _, _, body in records]
    assert sum(len(v) for v in groups.values()) == len(summary)
    schemas = {s.id: s for s in (_parse(Schema, b) for b in groups.get(Opcode.SCHEMA, []))}
    channels = {c.id: c for c in (_parse(Channel, b) for b in groups.get(Opcode.CHANNEL, []))}
    (statistics,) = [_parse(Statistics, b) for b in groups[Opcode.STATISTICS]]
    chunk_indexes = [_parse(ChunkIndex, b) for b in groups.get(Opcode.CHUNK_INDEX, [])]
    for channel in channels.values():
        assert channel.schema_id == 0 or channel.schema_id in schemas

    # Every chunk in the data section is indexed, in order, and the index tells the truth.
    chunk_offsets = [pos for pos, op, _ in top if op == Opcode.CHUNK]
    assert [ci.chunk_start_offset for ci in chunk_indexes] == chunk_offsets
    messages: list[Msg] = []
    for ci in chunk_indexes:
        opcode, length = RECORD.unpack_from(data, ci.chunk_start_offset)
        assert opcode == Opcode.CHUNK and ci.chunk_length == RECORD.size + length
        chunk = _parse(Chunk, data[ci.chunk_start_offset + RECORD.size :][:length])
        assert chunk.compression == ci.compression == "zstd"
        assert len(chunk.data) == ci.compressed_size
        raw = zstandard.ZstdDecompressor().decompress(chunk.data)
        assert len(raw) == chunk.uncompressed_size == ci.uncompressed_size
        assert chunk.uncompressed_crc == zlib.crc32(raw) != 0, "chunk CRC"
        in_chunk: dict[int, tuple[int, Msg]] = {}  # offset -> message
        for pos, opcode, body in _records(raw):
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                continue  # allowed in chunks (mcap.writer.Writer puts them in the first one)
            assert opcode == Opcode.MESSAGE, f"record {opcode} in a chunk"
            channel_id, sequence, log_time, publish_time = MESSAGE.unpack_from(body)
            assert channel_id in channels
            in_chunk[pos] = Msg(channel_id, sequence, log_time, publish_time, body[MESSAGE.size :])
        times = [m.log_time for m in in_chunk.values()]
        assert (chunk.message_start_time, chunk.message_end_time) == (min(times), max(times))
        assert (ci.message_start_time, ci.message_end_time) == (min(times), max(times))
        # Message indexes right after the chunk, one per channel present, each entry on a
        # message of its channel, with its log time, covering every message exactly once.
        index_start = ci.chunk_start_offset + ci.chunk_length
        index_records = list(_records(data, index_start, index_start + ci.message_index_length))
        assert sorted(ci.message_index_offsets.values()) == [p for p, _, _ in index_records]
        covered_offsets = []
        for channel_id, at in ci.message_index_offsets.items():
            ((_, opcode, body),) = [r for r in index_records if r[0] == at]
            assert opcode == Opcode.MESSAGE_INDEX
            index = _parse(MessageIndex, body)
            assert index.channel_id == channel_id
            for log_time, offset in index.records:
                message = in_chunk[offset]
                assert (message.channel_id, message.log_time) == (channel_id, log_time)
                covered_offsets.append(offset)
        assert sorted(covered_offsets) == sorted(in_chunk)
        assert set(ci.message_index_offsets) == {m.channel_id for m in in_chunk.values()}
        messages.extend(in_chunk.values())

    # Statistics count what is there.
    counts: dict[int, int] = {}
    for m in messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
    assert statistics.message_count == len(messages)
    assert dict(statistics.channel_message_counts) == counts
    if messages:
        assert statistics.message_start_time == min(m.log_time for m in messages)
        assert statistics.message_end_time == max(m.log_time for m in messages)
    assert statistics.chunk_count == len(chunk_indexes)
    assert statistics.channel_count == len(channels)
    assert statistics.schema_count == len(schemas)
    top_opcodes = [op for _, op, _ in top]
    assert statistics.metadata_count == top_opcodes.count(Opcode.METADATA)
    assert statistics.attachment_count == top_opcodes.count(Opcode.ATTACHMENT)
    # Metadata and attachment indexes point at their records.
    at = {pos: (op, body) for pos, op, body in top}
    for kind, index_type, record_type in (
        (Opcode.METADATA, MetadataIndex, Metadata),
        (Opcode.ATTACHMENT, AttachmentIndex, Attachment),
    ):
        indexes = [_parse(index_type, b) for b in groups.get(index_type_opcode[kind], [])]
        assert [i.offset for i in indexes] == [pos for pos, op, _ in top if op == kind]
        for index in indexes:
            op, body = at[index.offset]
            assert op == kind and index.length == RECORD.size + len(body)
            assert _parse(record_type, body).name == index.name
    return Checked(messages, channels, schemas, statistics, chunk_indexes, top_opcodes)
