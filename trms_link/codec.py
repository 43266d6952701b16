"""The codec: message records to wire bytes and back, and the incremental deframer.

Shared by the host, the emulator and the fake device; ``docs/protocol.md`` is the specification
and ``docs/protocol_vectors.json`` holds its golden byte vectors. It is built on
:mod:`trms_link.messages` (the message table), :mod:`trms_link.framing` (COBS, CRC, the frame
format) and :mod:`trms_link.seq` (sequence-number arithmetic), and re-exports their public
names: ``from trms_link.codec import ...`` reaches the whole protocol.

The hot pair (:func:`encode_sample`, :func:`encode_command`) packs plain integers with
precompiled ``struct.Struct`` objects; they, :func:`decode_frame` and the :class:`Deframer`
use only this module's globals on the per-frame path.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum

from trms_link.framing import (
    _COBS_ERRORS,
    _CRC_RESIDUE,
    _MIN_FRAME,
    ACCELERATED,
    MAX_ENCODED,
    MAX_FRAME,
    _crc32,
    _unstuff,
    _wire,
    cobs_decode,
    cobs_encode,
    encode_frame,
)
from trms_link.messages import (
    ARM_CLEAR_FAULTS,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    SCHEMA_HASH,
    SCHEMA_TEXT,
    SPECS,
    TO_DEVICE,
    TO_HOST,
    TYPE_IDS,
    Ack,
    Arm,
    Command,
    ConfigReport,
    Configure,
    DeviceState,
    DeviceStatus,
    Disarm,
    ErrorCode,
    Fault,
    GetStatus,
    Hello,
    Identify,
    Message,
    MessageSpec,
    Mode,
    MsgType,
    Nack,
    Ping,
    Pong,
    ResetCause,
    Sample,
    Status,
)
from trms_link.seq import seq_diff, seq_newer

__all__ = [
    # this module
    "encode",
    "encode_command",
    "encode_sample",
    "decode_frame",
    "DecodeError",
    "Deframer",
    "ErrorCounters",
    # trms_link.messages
    "PROTOCOL_MAJOR",
    "PROTOCOL_MINOR",
    "SCHEMA_TEXT",
    "SCHEMA_HASH",
    "MsgType",
    "ErrorCode",
    "Status",
    "Fault",
    "DeviceState",
    "ResetCause",
    "Mode",
    "ARM_CLEAR_FAULTS",
    "Hello",
    "Configure",
    "Arm",
    "Disarm",
    "Command",
    "Ping",
    "GetStatus",
    "Identify",
    "ConfigReport",
    "Ack",
    "Nack",
    "Sample",
    "Pong",
    "DeviceStatus",
    "Message",
    "MessageSpec",
    "SPECS",
    "TYPE_IDS",
    "TO_DEVICE",
    "TO_HOST",
    # trms_link.framing
    "MAX_FRAME",
    "MAX_ENCODED",
    "ACCELERATED",
    "cobs_encode",
    "cobs_decode",
    "encode_frame",
    # trms_link.seq
    "seq_newer",
    "seq_diff",
]

# type byte -> (record class, Struct of seq + payload at offset 1, minimum frame length)
_DECODERS: dict[int, tuple[type, struct.Struct, int]] = {
    s.type_id: (s.cls, struct.Struct("<H" + s.fmt), _MIN_FRAME + s.payload_len) for s in SPECS
}
# record class -> (type byte, Struct of the frame without CRC)
_ENCODERS: dict[type, tuple[int, struct.Struct]] = {
    s.cls: (s.type_id, struct.Struct("<BH" + s.fmt)) for s in SPECS
}
_SAMPLE = _ENCODERS[Sample][1]
_COMMAND = _ENCODERS[Command][1]


# --- encoding ------------------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """Wire bytes (COBS frame and delimiter) of one message record.

    Raises
    ------
    struct.error
        A field is out of its wire type's range.
    """
    type_id, packer = _ENCODERS[type(msg)]
    return _wire(packer.pack(type_id, *msg))


def encode_command(seq: int, session: int, sample_ref: int, u_tail_mv: int,
                   u_main_mv: int) -> bytes:
    """Wire bytes of a COMMAND without building a record (the host's per-tick path).

    Voltages are int16 mV (clamp them first, e.g. with ``hil.sensors.volts_to_mv``).
    """
    return _wire(_COMMAND.pack(0x05, seq, session, sample_ref, u_tail_mv, u_main_mv))


def encode_sample(seq: int, t_us: int, cmd_seq: int, u_tail_mv: int, u_main_mv: int,
                  enc_yaw: int, enc_pitch: int, tacho_tail: int, tacho_main: int,
                  status: int) -> bytes:
    """Wire bytes of a SAMPLE without building a record (the device's per-tick path)."""
    return _wire(_SAMPLE.pack(0x85, seq, t_us, cmd_seq, u_tail_mv, u_main_mv, enc_yaw,
                              enc_pitch, tacho_tail, tacho_main, status))


# --- decoding ------------------------------------------------------------------------------


class DecodeError(IntEnum):
    """Why a received frame was dropped (also the :class:`ErrorCounters` fields)."""

    COBS = 1
    LENGTH = 2
    CRC = 3
    UNKNOWN = 4
    OVERFLOW = 5


_tuple_new = tuple.__new__


def decode_frame(encoded: bytes, accept: frozenset[int] | None = None) -> Message | DecodeError:
    """Decode one COBS-encoded frame (without its delimiter). Never raises.

    Parameters
    ----------
    encoded : bytes
        The bytes between two delimiters.
    accept : frozenset of int, optional
        Type bytes to deliver (:data:`TO_DEVICE` or :data:`TO_HOST`); others count as unknown.
        Default: every type in the table.

    Returns
    -------
    Message or DecodeError
        The record, or why the frame is refused. Payload bytes beyond the known fields (a
        newer minor version) are ignored; a shorter payload is a length error.
    """
    n = len(encoded)
    if n > MAX_ENCODED:
        return DecodeError.OVERFLOW
    if n == 0:
        return DecodeError.COBS
    try:
        frame = _unstuff(encoded)
    except _COBS_ERRORS:
        return DecodeError.COBS
    m = len(frame)
    if m < _MIN_FRAME:
        return DecodeError.LENGTH
    if _crc32(frame) != _CRC_RESIDUE:
        return DecodeError.CRC
    decoder = _DECODERS.get(frame[0])
    if decoder is None or (accept is not None and frame[0] not in accept):
        return DecodeError.UNKNOWN
    cls, unpacker, min_len = decoder
    if m < min_len:
        return DecodeError.LENGTH
    return _tuple_new(cls, unpacker.unpack_from(frame, 1))  # type: ignore[no-any-return]


@dataclass(slots=True)
class ErrorCounters:
    """Frames delivered and frames dropped, by reason."""

    frames: int = 0
    cobs: int = 0
    length: int = 0
    crc: int = 0
    unknown: int = 0
    overflow: int = 0

    @property
    def errors(self) -> int:
        """Frames dropped for any reason."""
        return self.cobs + self.length + self.crc + self.unknown + self.overflow

    @property
    def damaged(self) -> int:
        """Frames dropped because they were damaged on the way (COBS, length, CRC, overflow).
        A frame with a valid CRC and an unknown type is intact (a newer minor version may add
        types, protocol.md §11): it is counted in ``unknown`` only."""
        return self.cobs + self.length + self.crc + self.overflow


class Deframer:
    """Incremental receiver: feed it byte chunks of any size, get whole decoded messages.

    Never raises on input. A bad frame is dropped and counted; reception resynchronises at the
    next ``0x00``, so every intact frame that follows a delimiter is delivered. Empty frames
    (consecutive delimiters) are ignored. Bytes beyond :data:`MAX_ENCODED` without a delimiter
    are discarded up to the next delimiter and counted once as an overflow.

    Parameters
    ----------
    accept : frozenset of int, optional
        Type bytes to deliver (:data:`TO_DEVICE` on a device, :data:`TO_HOST` on a host);
        other types count as unknown. Default: every type in the table.
    """

    def __init__(self, accept: frozenset[int] | None = None):
        self.accept = accept
        self.counters = ErrorCounters()
        self._buf = b""
        self._discarding = False

    def reset(self) -> None:
        """Drop any partial frame (the counters are kept)."""
        self._buf = b""
        self._discarding = False

    def feed(self, data: bytes) -> list[Message]:
        """Consume ``data``; return the messages completed by it, in order."""
        # The common case on a link: exactly one whole frame and its delimiter, nothing held.
        if data.find(0) == len(data) - 1 and len(data) > 1 and not self._buf \
                and not self._discarding:
            msg = decode_frame(data[:-1], self.accept)
            if type(msg) is DecodeError:
                self._count(msg)  # type: ignore[arg-type]
                return []
            self.counters.frames += 1
            return [msg]  # type: ignore[list-item]
        return self._feed(data)

    def _count(self, error: DecodeError) -> None:
        c = self.counters
        if error is DecodeError.COBS:
            c.cobs += 1
        elif error is DecodeError.CRC:
            c.crc += 1
        elif error is DecodeError.LENGTH:
            c.length += 1
        elif error is DecodeError.UNKNOWN:
            c.unknown += 1
        else:
            c.overflow += 1

    def _feed(self, data: bytes) -> list[Message]:
        if 0 not in data:
            if self._discarding:
                return []
            self._buf += data
            if len(self._buf) > MAX_ENCODED:
                self.counters.overflow += 1
                self._buf = b""
                self._discarding = True
            return []
        parts = (self._buf + data).split(b"\0")
        tail = parts.pop()
        if self._discarding:
            parts[0] = b""
        out: list[Message] = []
        c = self.counters
        accept = self.accept
        for part in parts:
            if not part:
                continue
            msg = decode_frame(part, accept)
            if type(msg) is DecodeError:
                self._count(msg)  # type: ignore[arg-type]
            else:
                c.frames += 1
                out.append(msg)  # type: ignore[arg-type]
        if len(tail) > MAX_ENCODED:
            c.overflow += 1
            self._buf = b""
            self._discarding = True
        else:
            self._buf = tail
            self._discarding = False
        return out

    def feed_all(self, chunks: Iterable[bytes]) -> list[Message]:
        """Feed several chunks; return every message completed by them."""
        out: list[Message] = []
        for chunk in chunks:
            out += self.feed(chunk)
        return out
