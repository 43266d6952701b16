"""A small MCAP writer whose chunks are built from numpy arrays, for the writer process.

``mcap.writer.Writer`` costs a few Python calls per message (``add_message``, then a
``MessageIndex.write`` loop per chunk). The per-tick topics have one fixed message size each, so
a run of N messages of one channel is one packed structured array (:func:`message_dtype`) and
its message index one ``(log time, offset)`` array: a chunk costs a few numpy calls per channel,
whatever its message count.

The rare records (Header, Schema, Channel, Metadata, Attachment, the chunk record itself, and
the whole summary) are written with ``mcap.records`` and ``mcap.data_stream.RecordBuilder``, in
the order and with the options of ``mcap.writer.Writer`` (zstd at ``zstandard.compress``'s
default level, chunk CRCs, schemas and channels repeated in the summary, statistics, chunk,
attachment and metadata indexes, summary offsets, summary CRC), with two differences: Schema
and Channel records go in the data section as they are registered, not into the first chunk
(a reader of a cut file knows the channels before the first chunk ends), and the Data End
record carries the data section's CRC (``Writer`` writes 0, "not computed").
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from typing import BinaryIO, NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

__all__ = [
    "MAGIC",
    "ChannelBlock",
    "McapOut",
    "fixed_block",
    "message_dtype",
    "message_head",
    "message_records",
]

MAGIC = b"\x89MCAP0\r\n"
# Message record up to its data: opcode, record length, channel id, sequence, log time,
# publish time. The record length counts what follows it: 22 bytes + the data.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9  # 22
# Message Index record up to its entries: opcode, record length, channel id, entries length.
_INDEX_HEAD = struct.Struct("<BQHI")
_FOOTER_HEAD = struct.Struct("<BQQQ")  # the part of the Footer the summary CRC covers


def message_dtype(data_size: int) -> np.dtype:
    """Packed numpy dtype of one MCAP Message record carrying ``data_size`` bytes of data.

    Fields: ``head`` (opcode, record length, channel id, sequence: the same for every message
    of a channel, see :func:`message_head`), ``log_time``, ``publish_time``, ``data``.
    """
    return np.dtype(
        {
            "names": ["head", "log_time", "publish_time", "data"],
            "formats": ["V15", "<u8", "<u8", f"V{data_size}"],
            "offsets": [0, 15, 23, 31],
            "itemsize": 31 + data_size,
        }
    )


def message_head(channel_id: int, data_size: int, sequence: int = 0) -> np.void:
    """The ``head`` field of :func:`message_dtype` for a channel's messages."""
    head = _MESSAGE_HEAD.pack(
        Opcode.MESSAGE, _MESSAGE_FIXED + data_size, channel_id, sequence, 0, 0
    )[:15]
    return np.frombuffer(head, dtype="V15")[0]


class ChannelBlock(NamedTuple):
    """One channel's messages in a chunk, already as Message records.

    Attributes
    ----------
    channel_id : int
        The channel all the records belong to.
    parts : sequence of bytes-like
        The Message records, back to back when the parts are joined (bytes, or contiguous
        numpy arrays).
    log_times : numpy.ndarray
        Log time of each record [ns], uint64, in record order.
    offsets : numpy.ndarray
        Byte offset of each record in the joined parts, uint64.
    nbytes : int
        Bytes in all parts.
    """

    channel_id: int
    parts: Sequence[bytes | np.ndarray]
    log_times: np.ndarray
    offsets: np.ndarray
    nbytes: int


def fixed_block(channel_id: int, parts: Sequence[np.ndarray]) -> ChannelBlock:
    """The block of structured arrays of one :func:`message_dtype` (a channel's runs)."""
    itemsize = parts[0].dtype.itemsize
    if len(parts) == 1:
        log_times = parts[0]["log_time"]
    else:
        log_times = np.concatenate([part["log_time"] for part in parts])
    nbytes = len(log_times) * itemsize
    offsets = np.arange(0, nbytes, itemsize, dtype=np.uint64)
    return ChannelBlock(channel_id, list(parts), log_times, offsets, nbytes)


def message_records(channel_id: int, messages: Sequence[tuple[int, bytes]]) -> ChannelBlock:
    """The block of variable-size messages ``(log time, data)``, one Python step each."""
    pack = _MESSAGE_HEAD.pack
    opcode = Opcode.MESSAGE
    parts = []
    offsets = []
    offset = 0
    for log_time, data in messages:
        parts.append(pack(opcode, _MESSAGE_FIXED + len(data), channel_id, 0, log_time, log_time))
        parts.append(data)
        offsets.append(offset)
        offset += _MESSAGE_HEAD.size + len(data)
    return ChannelBlock(
        channel_id,
        parts,
        np.array([t for t, _ in messages], dtype=np.uint64),
        np.array(offsets, dtype=np.uint64),
        offset,
    )


class McapOut:
    """Writes one MCAP file: :meth:`start`, registrations, :meth:`add_chunk`..., :meth:`finish`.

    Nothing is buffered between calls: each call hands its records to ``out.write`` (flushing
    and fsyncing ``out`` is the caller's business).
    """

    def __init__(self, out: BinaryIO):
        self._out = out
        try:
            self._pos = out.tell()
        except OSError:
            self._pos = 0
        self._crc = 0  # of the data section so far
        self._builder = RecordBuilder()
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.channel_message_counts: dict[int, int] = {}
        self.message_count = 0
        self.message_start_time = 0
        self.message_end_time = 0
        self._finished = False

    # ------------------------------------------------------------------ records
    def _write(self, data: bytes | bytearray | memoryview) -> None:
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)
        self._out.write(data)

    def _write_built(self) -> int:
        """Write what the record builder holds; its byte length."""
        data = self._builder.end()
        self._write(data)
        return len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        """Magic and Header record."""
        self._write(MAGIC)
        Header(profile, library).write(self._builder)
        self._write_built()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a Schema record; its id (1, 2, ...)."""
        schema = Schema(id=len(self.schemas) + 1, data=data, encoding=encoding, name=name)
        self.schemas[schema.id] = schema
        schema.write(self._builder)
        self._write_built()
        return schema.id

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Write a Channel record; its id (1, 2, ...)."""
        channel = Channel(
            id=len(self.channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self.channels[channel.id] = channel
        channel.write(self._builder)
        self._write_built()
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (indexed in the summary)."""
        offset = self._pos
        Metadata(name=name, metadata=data).write(self._builder)
        length = self._write_built()
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        """Write an Attachment record (with its CRC; indexed in the summary)."""
        offset = self._pos
        Attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        ).write(self._builder)
        length = self._write_built()
        self.attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def add_chunk(self, blocks: Sequence[ChannelBlock]) -> None:
        """Write one zstd chunk of ``blocks`` (in that order), then its message indexes.

        Blocks without messages are left out; nothing is written if no block has any. Each
        channel may appear in one block only.
        """
        blocks = [b for b in blocks if len(b.log_times)]
        if not blocks:
            return
        entries = []
        base = 0
        start_time = min(int(b.log_times.min()) for b in blocks)
        end_time = max(int(b.log_times.max()) for b in blocks)
        for block in blocks:
            n = len(block.log_times)
            pairs = np.empty((n, 2), dtype="<u8")
            pairs[:, 0] = block.log_times
            pairs[:, 1] = block.offsets
            pairs[:, 1] += base
            entries.append((block.channel_id, pairs))
            base += block.nbytes
            counts = self.channel_message_counts
            counts[block.channel_id] = counts.get(block.channel_id, 0) + n
        if self.message_count == 0:
            self.message_start_time = start_time
        self.message_start_time = min(self.message_start_time, start_time)
        self.message_end_time = max(self.message_end_time, end_time)
        self.message_count += sum(len(b.log_times) for b in blocks)
        raw = b"".join([part for block in blocks for part in block.parts])
        if len(raw) != base:
            raise ValueError(f"blocks hold {len(raw)} bytes, their nbytes say {base}")
        compressed = zstandard.compress(raw)
        chunk_offset = self._pos
        Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=start_time,
            message_end_time=end_time,
            uncompressed_crc=zlib.crc32(raw),
            uncompressed_size=len(raw),
        ).write(self._builder)
        chunk_length = self._write_built()
        index_start = self._pos
        offsets = {}
        parts = []
        position = index_start
        for channel_id, pairs in entries:
            offsets[channel_id] = position
            head = _INDEX_HEAD.pack(
                Opcode.MESSAGE_INDEX, 6 + pairs.nbytes, channel_id, pairs.nbytes
            )
            parts.append(head)
            parts.append(pairs)
            position += len(head) + pairs.nbytes
        self._write(b"".join(parts))
        self.chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_time,
                message_end_time=end_time,
                chunk_start_offset=chunk_offset,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=position - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(raw),
            )
        )

    # ------------------------------------------------------------------ the end
    def finish(self) -> None:
        """Data End, the summary (as ``mcap.writer.Writer.finish`` writes it), Footer, magic."""
        if self._finished:
            return
        self._finished = True
        DataEnd(self._crc).write(self._builder)
        self._write_built()

        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records) -> None:
            start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(opcode, summary_start + start, builder.count - start))

        statistics = Statistics(
            attachment_count=len(self.attachment_indexes),
            channel_count=len(self.channels),
            channel_message_counts=dict(self.channel_message_counts),
            chunk_count=len(self.chunk_indexes),
            message_count=self.message_count,
            message_end_time=self.message_end_time,
            message_start_time=self.message_start_time,
            metadata_count=len(self.metadata_indexes),
            schema_count=len(self.schemas),
        )
        group(Opcode.SCHEMA, self.schemas.values())
        group(Opcode.CHANNEL, self.channels.values())
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self.attachment_indexes)
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        footer = Footer(
            summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=0
        )
        footer.summary_crc = zlib.crc32(
            _FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, summary_offset_start),
            zlib.crc32(summary),
        )
        self._out.write(summary)
        footer.write(self._builder)
        self._out.write(self._builder.end())
        self._out.write(MAGIC)
