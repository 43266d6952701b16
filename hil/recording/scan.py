"""One linear pass over an MCAP file, record by record, that survives cut and damaged files.

:class:`RecordScan` yields the complete records of a file in file order, the records of each
chunk in place of the chunk, as raw bodies; :func:`read_record` decodes a body with the
``mcap.records`` classes and notes a damaged one instead of raising. The reader
(:mod:`hil.recording.reader`) and :func:`hil.recording.repair.recover` are its two consumers.

Why not ``mcap.stream_reader.StreamReader``, which also reads a file linearly: it was tried in
its place (``emit_chunks=True`` and each chunk broken up with ``breakup_chunk`` in a ``try``,
so that a damaged chunk costs only itself; with the default options the first chunk that fails
its CRC ends the iteration and every chunk after it is lost), and measured against this scan:

* speed: reading a 1-hour recording (3.6 M ticks of both per-tick topics of paper_sim1,
  767 MB) into columns took 23.4 s of CPU with this scan, 49.9 s with ``StreamReader``
  (median of 3 each, on a 2 vCPU VM): it builds a ``Message`` object and copies its data per
  message, where this scan keeps a slice of the decompressed chunk and the reader decodes a
  topic with one ``np.frombuffer``. (Its peak memory was lower, 3.5 GB against 4.4 GB.)
* damage: ``StreamReader`` is a generator, so a record that fails to decode outside a chunk
  ends it, and the rest of the file is lost; this scan frames records by their lengths and
  skips the one that is damaged. In the seeded campaign of
  ``tests/test_damaged_recordings.py`` (400 files with 1-3 bit flips) ``StreamReader`` kept
  fewer messages in 16 files (200 in all, against 2000) and never more; flipping the lowest
  bit of each of the 7344 bytes before the first chunk of the same recording, one file per
  byte, it kept fewer in 390 files and more in 29 (a flipped length of a record whose fields
  delimit themselves, which it reads by its fields). A damaged chunk, a cut anywhere: the
  same records either way.

After iteration, ``truncated_at`` is the offset of the first incomplete record (``None`` when
the footer was reached) and ``problems`` lists the damaged chunks skipped.
"""

from __future__ import annotations

import mmap
import os
import stat
import struct
import zlib
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode

from hil.errors import ConfigError
from hil.recording.mcap_out import MAGIC

__all__ = ["MESSAGE", "RecordScan", "read_record"]

_RECORD = struct.Struct("<BQ")  # opcode, body length
#: Message record body up to its data: channel id, sequence, log time, publish time.
MESSAGE = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length

_DAMAGE = (UnicodeDecodeError, EndOfFile, struct.error, ValueError, IndexError, OverflowError)
"""What a damaged record raises while it is decoded (mcap's records and ``struct``)."""


class RecordScan:
    """The complete records of an MCAP file, in file order, chunk contents in place.

    Opening checks the file (it exists, is a regular file, starts with the MCAP magic) and
    maps it; :meth:`records` makes the pass; :meth:`close` unmaps it.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.

    Raises
    ------
    ConfigError
        The file is missing, a folder or a special file, unreadable, or not MCAP.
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
        """Unmap the file (the bodies yielded are copies and stay valid)."""
        self.data.close()

    def records(self) -> Iterator[tuple[int, memoryview]]:
        """``(opcode, body)`` of each complete Header, Schema, Channel, Message, Metadata and
        Attachment record, chunk contents expanded; index and summary-only records skipped."""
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


def read_record(record_type: Any, body: memoryview, problems: list[str]) -> Any:
    """A record body decoded, or ``None`` (noted in ``problems``) when its bytes are damaged.

    Parameters
    ----------
    record_type : type
        An ``mcap.records`` class (``Schema``, ``Channel``, ``Metadata``...).
    body : memoryview
        The record's body, as :meth:`RecordScan.records` yields it.
    problems : list of str
        Where a damaged record is noted.
    """
    try:
        return record_type.read(ReadDataStream(BytesIO(body)))
    except _DAMAGE as exc:
        problems.append(f"a damaged {record_type.__name__} record skipped "
                        f"({type(exc).__name__})")
        return None
