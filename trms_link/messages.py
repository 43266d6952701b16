"""The message table: protocol version, codes and bits, records, wire layout, schema hash.

The one definition of the protocol's messages: ``docs/protocol.md`` writes these tables out,
the bridge's C header is generated from them, and :mod:`trms_link.codec` builds its packers from
:data:`SPECS`. Messages are ``NamedTuple`` records whose first field is the frame's ``seq``;
field order is wire order and every value is an integer. Importing this module checks the
table (each row against its record class, its type byte and the frame size limit).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import NamedTuple

from trms_link.framing import _CRC_LEN, _HEADER_LEN, MAX_FRAME

__all__ = [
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
]

PROTOCOL_MAJOR = 1
"""Incompatible changes bump this; a device refuses a HELLO of another major version."""
PROTOCOL_MINOR = 0
"""Compatible additions (appended fields, new types, new bits) bump this."""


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
