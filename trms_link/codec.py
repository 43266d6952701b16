"""The one wire-protocol codec: COBS framing, CRC-32, the message table, an incremental deframer.

Shared by the host, the emulator and the fake device; ``docs/protocol.md`` is the specification
and ``docs/protocol_vectors.json`` holds its golden byte vectors.

A frame is ``type u8 | seq u16 | payload | crc u32`` (little-endian, CRC-32 of everything before
it, as ``zlib.crc32``), at most :data:`MAX_FRAME` bytes; on the wire it is COBS-encoded and
followed by one ``0x00`` delimiter. Every value is an integer. Messages are ``NamedTuple``
records whose first field is the frame's ``seq``; the hot pair (:func:`encode_sample`,
:func:`encode_command`) packs plain integers with precompiled ``struct.Struct`` objects.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import NamedTuple

try:  # COBS in C when the cobs package built its extension; pure Python otherwise
    from cobs.cobs import DecodeError as _cobs_c_error
    from cobs.cobs import _cobs_ext as _cobs_c
except ImportError:  # pragma: no cover - depends on how cobs was installed
    _cobs_c = None
    _cobs_c_error = ValueError

__all__ = [
    "PROTOCOL_MAJOR",
    "PROTOCOL_MINOR",
    "MAX_FRAME",
    "MAX_ENCODED",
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
    "cobs_encode",
    "cobs_decode",
    "encode",
    "encode_frame",
    "encode_command",
    "encode_sample",
    "decode_frame",
    "DecodeError",
    "Deframer",
    "ErrorCounters",
    "seq_newer",
    "seq_diff",
    "ACCELERATED",
]

PROTOCOL_MAJOR = 1
"""Incompatible changes bump this; a device refuses a HELLO of another major version."""
PROTOCOL_MINOR = 0
"""Compatible additions (appended fields, new types, new bits) bump this."""

MAX_FRAME = 60
"""Largest decoded frame (type, seq, payload and CRC) in bytes."""
MAX_ENCODED = MAX_FRAME + 1
"""Largest COBS-encoded frame without its delimiter; a wire frame is at most 62 bytes."""

_HEADER_LEN = 3
_CRC_LEN = 4
_MIN_FRAME = _HEADER_LEN + _CRC_LEN


class MsgType(IntEnum):
    """Message type byte: below 0x80 host to device, from 0x80 device to host."""

    HELLO = 0x01
    CONFIGURE = 0x02
    ARM = 0x03
    DISARM = 0x04
    COMMAND = 0x05
    PING = 0x06
    GET_STATUS = 0x07
    IDENTIFY = 0x81
    CONFIG_REPORT = 0x82
    ACK = 0x83
    NACK = 0x84
    SAMPLE = 0x85
    PONG = 0x86
    STATUS = 0x87


class ErrorCode(IntEnum):
    """Result codes: ``IDENTIFY.result`` and ``NACK.code``."""

    OK = 0
    VERSION_MISMATCH = 1
    SCHEMA_MISMATCH = 2
    BAD_SESSION = 3
    BAD_STATE = 4
    NOT_CONFIGURED = 5
    FAULT_LATCHED = 6
    BAD_VALUE = 7
    STALE_SEQ = 8


class Status(IntFlag):
    """Status bits of ``SAMPLE.status`` and ``STATUS.status`` (u16)."""

    ARMED = 1 << 0
    FAULT = 1 << 1
    WATCHDOG = 1 << 2
    STALE = 1 << 3
    CLAMPED = 1 << 4
    SENSOR_RANGE = 1 << 5
    LOCKSTEP = 1 << 6
    CONFIGURED = 1 << 7


class Fault(IntFlag):
    """Latched fault bits (u16) of ``IDENTIFY.faults`` and ``STATUS.faults``.

    Bits 1-15 are reserved for hardware faults (E-stop, motor driver); a host treats any
    non-zero value as a fault, known bit or not.
    """

    WATCHDOG = 1 << 0


class DeviceState(IntEnum):
    """Device state (u8) of ``IDENTIFY.state`` and ``STATUS.state``."""

    IDLE = 0
    OPEN = 1
    READY = 2
    ARMED = 3


class ResetCause(IntEnum):
    """Why the device last (re)started (``IDENTIFY.reset_cause``)."""

    POWER_ON = 0
    SOFTWARE = 1
    WATCHDOG = 2
    BROWNOUT = 3
    EXTERNAL = 4


class Mode(IntEnum):
    """Timing mode of the device (``CONFIG_REPORT.mode``)."""

    FREE_RUN = 0
    LOCKSTEP = 1


ARM_CLEAR_FAULTS = 0x01
"""``ARM.flags`` bit: clear latched faults before arming."""


# --- messages ------------------------------------------------------------------------------
# Field order is wire order; the first field of every record is the frame header's seq.


class Hello(NamedTuple):
    """Host opens a session (0x01). ``session`` is a random non-zero u32."""

    seq: int
    proto_major: int
    proto_minor: int
    session: int
    schema_hash: int


class Configure(NamedTuple):
    """Host sets the tick period (µs), watchdog timeout (µs, 0: default) and voltage limit
    (mV, 0: the device maximum) (0x02)."""

    seq: int
    session: int
    tick_period_us: int
    watchdog_us: int
    voltage_limit_mv: int


class Arm(NamedTuple):
    """Host arms the outputs (0x03); ``flags`` bit 0 = :data:`ARM_CLEAR_FAULTS`."""

    seq: int
    session: int
    flags: int


class Disarm(NamedTuple):
    """Host disarms (0x04): outputs to 0 V. Honoured whatever the session."""

    seq: int


class Command(NamedTuple):
    """Output voltages in mV (int16) answering SAMPLE ``sample_ref`` (0x05)."""

    seq: int
    session: int
    sample_ref: int
    u_tail_mv: int
    u_main_mv: int


class Ping(NamedTuple):
    """Link check (0x06); the device echoes ``nonce`` in a PONG. Does not feed the watchdog."""

    seq: int
    nonce: int


class GetStatus(NamedTuple):
    """Host asks for a STATUS (0x07)."""

    seq: int


class Identify(NamedTuple):
    """Device identity (0x81): the answer to HELLO, and sent unsolicited at boot.

    ``result`` is an :class:`ErrorCode` (OK: session ``session`` is open; otherwise the HELLO
    was refused and ``session`` is 0). ``firmware_version`` is ``major << 16 | minor << 8 |
    patch``; ``min_tick_period_us``/``max_tick_period_us`` bound the tick periods (µs) the
    device accepts.
    """

    seq: int
    result: int
    proto_major: int
    proto_minor: int
    schema_hash: int
    firmware_version: int
    device_uid: int
    reset_cause: int
    state: int
    faults: int
    min_tick_period_us: int
    max_tick_period_us: int
    session: int


class ConfigReport(NamedTuple):
    """The configuration the device applied (0x82), with its fixed loop delay and scales.

    Encoder scales are counts per revolution; tacho scales are nano-rad/s per count.
    """

    seq: int
    session: int
    tick_period_us: int
    watchdog_us: int
    voltage_limit_mv: int
    mode: int
    delay_ticks: int
    enc_yaw_counts_per_rev: int
    enc_pitch_counts_per_rev: int
    tacho_tail_nrad_s_per_count: int
    tacho_main_nrad_s_per_count: int


class Ack(NamedTuple):
    """Request ``ref_type``/``ref_seq`` accepted (0x83)."""

    seq: int
    ref_type: int
    ref_seq: int


class Nack(NamedTuple):
    """Request ``ref_type``/``ref_seq`` refused with :class:`ErrorCode` ``code`` (0x84)."""

    seq: int
    ref_type: int
    ref_seq: int
    code: int


class Sample(NamedTuple):
    """One tick (0x85); ``seq`` is the tick number mod 2^16.

    ``t_us`` device time of the tick (µs since boot), ``cmd_seq`` the seq of the command in
    effect, ``u_*_mv`` the voltages on the outputs (mV), encoder counts (int32), tacho counts
    (int16) and :class:`Status` bits.
    """

    seq: int
    t_us: int
    cmd_seq: int
    u_tail_mv: int
    u_main_mv: int
    enc_yaw: int
    enc_pitch: int
    tacho_tail: int
    tacho_main: int
    status: int


class Pong(NamedTuple):
    """Answer to PING (0x86): the nonce and the device clock (µs since boot)."""

    seq: int
    nonce: int
    t_us: int


class DeviceStatus(NamedTuple):
    """Device state, faults and counters (0x87): on GET_STATUS and when a fault latches."""

    seq: int
    state: int
    faults: int
    status: int
    session: int
    ticks: int
    rx_frames: int
    err_cobs: int
    err_length: int
    err_crc: int
    err_unknown: int
    err_overflow: int
    nacks: int
    stale_ticks: int


Message = (
    Hello | Configure | Arm | Disarm | Command | Ping | GetStatus
    | Identify | ConfigReport | Ack | Nack | Sample | Pong | DeviceStatus
)

_WIRE_TYPES = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "i16": "h", "i32": "i"}


@dataclass(frozen=True)
class MessageSpec:
    """One row of the message table: type byte, name, record class and payload field types."""

    type_id: int
    name: str
    cls: type
    field_types: tuple[str, ...]

    def __post_init__(self) -> None:
        # The table is checked once, at import: a mistake here must not reach the wire.
        if len(self.field_types) != len(self.cls._fields) - 1:  # type: ignore[attr-defined]
            raise TypeError(f"{self.name}: field types do not match {self.cls.__name__}")
        if MsgType(self.type_id).name != self.name:
            raise TypeError(f"{self.name}: type byte 0x{self.type_id:02x} is another message")
        if _HEADER_LEN + self.payload_len + _CRC_LEN > MAX_FRAME:
            raise TypeError(f"{self.name} does not fit in {MAX_FRAME} bytes")

    @property
    def payload_len(self) -> int:
        """Payload length in bytes (without header and CRC)."""
        return struct.calcsize("<" + self.fmt)

    @property
    def fmt(self) -> str:
        """``struct`` format of the payload (without the byte order)."""
        return "".join(_WIRE_TYPES[t] for t in self.field_types)

    def canonical(self) -> str:
        """This row of the canonical message table (the input of the schema hash)."""
        fields = zip(self.cls._fields[1:], self.field_types, strict=True)  # type: ignore[attr-defined]
        return " ".join([f"0x{self.type_id:02x}", self.name, *(f"{n}:{t}" for n, t in fields)])


SPECS: tuple[MessageSpec, ...] = (
    MessageSpec(0x01, "HELLO", Hello, ("u8", "u8", "u32", "u32")),
    MessageSpec(0x02, "CONFIGURE", Configure, ("u32", "u32", "u32", "u16")),
    MessageSpec(0x03, "ARM", Arm, ("u32", "u8")),
    MessageSpec(0x04, "DISARM", Disarm, ()),
    MessageSpec(0x05, "COMMAND", Command, ("u32", "u16", "i16", "i16")),
    MessageSpec(0x06, "PING", Ping, ("u32",)),
    MessageSpec(0x07, "GET_STATUS", GetStatus, ()),
    MessageSpec(0x81, "IDENTIFY", Identify,
                ("u8", "u8", "u8", "u32", "u32", "u64", "u8", "u8", "u16", "u32", "u32", "u32")),
    MessageSpec(0x82, "CONFIG_REPORT", ConfigReport,
                ("u32", "u32", "u32", "u16", "u8", "u8", "u32", "u32", "u32", "u32")),
    MessageSpec(0x83, "ACK", Ack, ("u8", "u16")),
    MessageSpec(0x84, "NACK", Nack, ("u8", "u16", "u8")),
    MessageSpec(0x85, "SAMPLE", Sample,
                ("u64", "u16", "i16", "i16", "i32", "i32", "i16", "i16", "u16")),
    MessageSpec(0x86, "PONG", Pong, ("u32", "u64")),
    MessageSpec(0x87, "STATUS", DeviceStatus,
                ("u8", "u16", "u16", "u32", "u32", "u32", "u32", "u32", "u32", "u32", "u32",
                 "u32", "u32")),
)
"""The message table, in type order. The spec's tables are this, written out."""

SCHEMA_TEXT = "".join(spec.canonical() + "\n" for spec in SPECS)
"""Canonical message table: one line per type, ``0xTT NAME field:type ...``, LF-terminated."""
SCHEMA_HASH = zlib.crc32(SCHEMA_TEXT.encode("ascii"))
"""CRC-32 of :data:`SCHEMA_TEXT`, exchanged in HELLO and IDENTIFY."""

TYPE_IDS: dict[type, int] = {s.cls: s.type_id for s in SPECS}
"""Record class to type byte."""
TO_DEVICE = frozenset(s.type_id for s in SPECS if s.type_id < 0x80)
"""Types a device accepts."""
TO_HOST = frozenset(s.type_id for s in SPECS if s.type_id >= 0x80)
"""Types a host accepts."""

# type byte -> (record class, Struct of seq + payload at offset 1, minimum frame length)
_DECODERS: dict[int, tuple[type, struct.Struct, int]] = {
    s.type_id: (s.cls, struct.Struct("<H" + s.fmt), _MIN_FRAME + s.payload_len) for s in SPECS
}
# record class -> (type byte, Struct of the frame without CRC)
_ENCODERS: dict[type, tuple[int, struct.Struct]] = {
    s.cls: (s.type_id, struct.Struct("<BH" + s.fmt)) for s in SPECS
}
_CRC = struct.Struct("<I")
_SAMPLE = _ENCODERS[Sample][1]
_COMMAND = _ENCODERS[Command][1]


# --- COBS ----------------------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (Cheshire & Baker 1999): the result contains no zero byte.

    Parameters
    ----------
    data : bytes
        Any bytes (a frame is at most :data:`MAX_FRAME`; longer input is encoded correctly).

    Returns
    -------
    bytes
        ``len(data) + 1`` bytes for inputs shorter than 254 bytes; no trailing delimiter.
    """
    out = bytearray()
    pieces = data.split(b"\0")
    last = len(pieces) - 1
    for i, piece in enumerate(pieces):
        while len(piece) >= 254:
            out.append(0xFF)
            out += piece[:254]
            piece = piece[254:]
            if not piece and i == last:
                return bytes(out)
        out.append(len(piece) + 1)
        out += piece
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block sequence (without its delimiter), of any length.

    Returns
    -------
    bytes or None
        The decoded bytes, or ``None`` if ``data`` is empty, contains a zero byte, or a code
        byte points past its end. Never raises. (:func:`decode_frame` uses the C extension, or a
        copy of this loop specialised to frames.)
    """
    n = len(data)
    if n == 0 or 0 in data:
        return None
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        j = i + code
        if j > n:
            return None
        out += data[i + 1:j]
        if code != 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)


# --- encoding ------------------------------------------------------------------------------

_crc32 = zlib.crc32
_CRC_RESIDUE = 0x2144DF1C  # crc32(frame) of any frame that ends in its own correct CRC

ACCELERATED = _cobs_c is not None
"""True when frames are stuffed and unstuffed by the ``cobs`` package's C extension (the
pure-Python fallback gives the same bytes, about 3 µs slower per frame)."""


def _wire_py(body: bytes) -> bytes:
    """COBS(body + CRC) + delimiter in pure Python, for bodies shorter than 250 bytes."""
    out = bytearray()
    code = out.append
    for piece in (body + _CRC.pack(_crc32(body))).split(b"\0"):
        code(len(piece) + 1)
        out += piece
    code(0)
    return bytes(out)


def _wire_c(body: bytes) -> bytes:
    """COBS(body + CRC) + delimiter through the ``cobs`` package's C extension."""
    return _cobs_c.encode(body + _CRC.pack(_crc32(body))) + b"\0"


def _unstuff_py(encoded: bytes) -> bytes:
    """COBS-decode a frame (at most :data:`MAX_ENCODED` bytes, no zero byte) in pure Python.

    Every code byte becomes the zero it stands for, then the first is dropped. A 0xFF code
    (no implied zero) would jump 255 bytes, past the end of any frame, so it is refused with
    every other chain that does not end exactly at the end. Raises :class:`ValueError`.
    """
    if 0 in encoded:
        raise ValueError("zero byte in a COBS frame")
    frame = bytearray(encoded)
    n = len(frame)
    i = 0
    while i < n:
        code = frame[i]
        frame[i] = 0
        i += code
    if i != n:
        raise ValueError("COBS code points past the end of the frame")
    del frame[0]
    return frame


if _cobs_c is not None:
    _wire = _wire_c
    _unstuff = _cobs_c.decode
    _COBS_ERRORS: tuple[type[Exception], ...] = (_cobs_c_error, ValueError)
else:  # pragma: no cover - the cobs package was installed without its C extension
    _wire = _wire_py
    _unstuff = _unstuff_py
    _COBS_ERRORS = (ValueError,)


def encode_frame(type_id: int, seq: int, payload: bytes) -> bytes:
    """Wire bytes of a frame with a raw payload: COBS(type, seq, payload, CRC) + ``0x00``.

    For tests and tools that need frames the message table does not describe (unknown types,
    short or extended payloads); messages go through :func:`encode`.
    """
    body = bytes((type_id,)) + seq.to_bytes(2, "little") + payload
    return cobs_encode(body + _CRC.pack(_crc32(body))) + b"\0"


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


# --- sequence numbers ----------------------------------------------------------------------


def seq_newer(a: int, b: int) -> bool:
    """True if u16 sequence number ``a`` is newer than ``b`` (RFC 1982 serial arithmetic).

    Numbers exactly half the space apart (0x8000) are not ordered: neither is newer.
    """
    return a != b and ((a - b) & 0xFFFF) < 0x8000


def seq_diff(a: int, b: int) -> int:
    """Signed distance ``a - b`` of u16 sequence numbers, in ``[-32768, 32767]``."""
    d = (a - b) & 0xFFFF
    return d - 0x10000 if d >= 0x8000 else d
