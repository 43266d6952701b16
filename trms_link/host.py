"""The host's side of a session, sans-I/O: the bytes to send and what the replies mean.

:class:`HostSession` produces HELLO, CONFIGURE, ARM, DISARM, COMMAND, PING and GET_STATUS
frames and consumes IDENTIFY, CONFIG_REPORT, ACK, NACK, SAMPLE, PONG and STATUS, keeping the
session state of ``docs/protocol.md`` (§ "What the host checks"). A transport writes what the
methods return and feeds what it reads to :meth:`HostSession.feed`.
"""

from __future__ import annotations

from enum import Enum

from trms_link.codec import (
    ARM_CLEAR_FAULTS,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    SCHEMA_HASH,
    Ack,
    Arm,
    ConfigReport,
    Configure,
    Deframer,
    DeviceStatus,
    Disarm,
    ErrorCode,
    ErrorCounters,
    GetStatus,
    Hello,
    Identify,
    Message,
    Nack,
    Ping,
    Pong,
    Sample,
    Status,
    encode,
    encode_command,
)

__all__ = ["LinkState", "HostSession"]


class LinkState(Enum):
    """Where the host's session stands."""

    CLOSED = "closed"
    """Nothing sent yet."""
    HELLO_SENT = "hello sent"
    OPEN = "open"
    """The device accepted the session; not configured."""
    CONFIGURING = "configuring"
    READY = "ready"
    """Configured and disarmed: samples stream, commands are refused."""
    ARMING = "arming"
    ARMED = "armed"
    FAULTED = "faulted"
    """The device latched a fault; it needs an ARM with clear_faults."""
    REFUSED = "refused"
    """The device refused the HELLO, or the host refused the device (see ``reason``)."""
    LOST = "lost"
    """The session is gone: the device rebooted or forgot it, or the port echoes."""


_LIVE = frozenset({LinkState.OPEN, LinkState.CONFIGURING, LinkState.READY, LinkState.ARMING,
                   LinkState.ARMED, LinkState.FAULTED})


_BEFORE_STREAM = frozenset({LinkState.CLOSED, LinkState.HELLO_SENT, LinkState.OPEN,
                            LinkState.CONFIGURING})
"""States in which a SAMPLE belongs to an earlier session (streaming starts at CONFIGURE)."""
_ARMED = LinkState.ARMED
_FAULT_BIT = int(Status.FAULT)  # a plain int: an IntFlag operator costs a Python call
_ARMED_BIT = int(Status.ARMED)


class HostSession:
    """One session with one device.

    Parameters
    ----------
    session_id : int
        Random non-zero u32 naming this session (``secrets.randbits(32) or 1``).
    proto_major, proto_minor, schema_hash : int
        What the host speaks (defaults: this codec).
    first_seq : int
        Sequence number of the first frame sent. All host frames share one u16 counter, so
        the commands after an ARM are newer than it, as the device requires.
    """

    def __init__(self, session_id: int, *, proto_major: int = PROTOCOL_MAJOR,
                 proto_minor: int = PROTOCOL_MINOR, schema_hash: int = SCHEMA_HASH,
                 first_seq: int = 0):
        if not 0 < session_id <= 0xFFFF_FFFF:
            raise ValueError("session_id must be a non-zero u32")
        self.session_id = session_id
        self.proto_major = proto_major
        self.proto_minor = proto_minor
        self.schema_hash = schema_hash
        self.state = LinkState.CLOSED
        self.reason = ""
        self.identity: Identify | None = None
        self.config: ConfigReport | None = None
        self.last_nack: Nack | None = None
        self.last_status: DeviceStatus | None = None
        self.last_pong: Pong | None = None
        self.last_sample: Sample | None = None
        self.samples_lost = 0
        """Samples never received, from gaps in their sequence numbers."""
        self.samples_out_of_order = 0
        """Samples dropped by :meth:`feed` because they were not newer than the last one."""
        self._deframer = Deframer()
        self._seq = first_seq & 0xFFFF
        self._pending: dict[int, type] = {}

    @property
    def last_seq(self) -> int:
        """Sequence number of the last frame sent (a COMMAND's shows up in SAMPLE.cmd_seq)."""
        return (self._seq - 1) & 0xFFFF

    @property
    def counters(self) -> ErrorCounters:
        """Receive counters (frames delivered, bad frames by reason)."""
        return self._deframer.counters

    # --- frames to send --------------------------------------------------------------------

    def _take_seq(self) -> int:
        seq = self._seq
        self._seq = (seq + 1) & 0xFFFF
        return seq

    def _request(self, msg: Message) -> bytes:
        self._pending[msg.seq] = type(msg)
        return encode(msg)

    def hello(self) -> bytes:
        """HELLO; a ``0x00`` first ends whatever partial frame the device holds."""
        self.state = LinkState.HELLO_SENT
        self.identity = None
        self.config = None
        self.last_sample = None
        return b"\0" + encode(Hello(self._take_seq(), self.proto_major, self.proto_minor,
                                    self.session_id, self.schema_hash))

    def configure(self, tick_period_us: int = 0, watchdog_us: int = 0,
                  voltage_limit_mv: int = 0) -> bytes:
        """CONFIGURE: tick period and watchdog timeout (µs), voltage limit (mV); 0: default."""
        self.state = LinkState.CONFIGURING
        return self._request(Configure(self._take_seq(), self.session_id, tick_period_us,
                                       watchdog_us, voltage_limit_mv))

    def arm(self, clear_faults: bool = False) -> bytes:
        """ARM, optionally clearing latched faults (an explicit decision, never automatic)."""
        self.state = LinkState.ARMING
        return self._request(Arm(self._take_seq(), self.session_id,
                                 ARM_CLEAR_FAULTS if clear_faults else 0))

    def disarm(self) -> bytes:
        """DISARM: outputs to 0 V. Valid in any state; the device honours it always."""
        return self._request(Disarm(self._take_seq()))

    def command(self, sample_ref: int, u_tail_mv: int, u_main_mv: int) -> bytes:
        """COMMAND answering SAMPLE ``sample_ref``, voltages in int16 mV (the per-tick path)."""
        seq = self._seq
        self._seq = (seq + 1) & 0xFFFF
        return encode_command(seq, self.session_id, sample_ref, u_tail_mv, u_main_mv)

    def ping(self, nonce: int) -> bytes:
        """PING with a u32 ``nonce`` (the PONG lands in ``last_pong``)."""
        return encode(Ping(self._take_seq(), nonce))

    def get_status(self) -> bytes:
        """GET_STATUS (the STATUS lands in ``last_status``)."""
        return encode(GetStatus(self._take_seq()))

    # --- frames received -------------------------------------------------------------------

    def feed(self, data: bytes) -> list[Message]:
        """Consume received bytes; update the state; return the messages, in order.

        SAMPLEs not newer than the previous one (duplicates, reordering) are left out and
        counted in ``samples_out_of_order``; everything else is returned.
        """
        msgs = self._deframer.feed(data)
        if len(msgs) == 1 and type(msgs[0]) is Sample:  # the per-tick case
            return msgs if self._on_sample(msgs[0]) else []
        out: list[Message] = []
        for msg in msgs:
            if type(msg) is Sample:
                if self._on_sample(msg):
                    out.append(msg)
                continue
            handler = _HANDLERS.get(type(msg))
            if handler is None:
                self._lose("the port echoes what the host sends (a loopback, not a device)")
                continue
            handler(self, msg)
            out.append(msg)
        return out

    def _lose(self, reason: str) -> None:
        self.state = LinkState.LOST
        self.reason = reason

    def _on_sample(self, msg: Sample) -> bool:
        state = self.state
        if state is not _ARMED and state in _BEFORE_STREAM:
            # A device that stayed powered streams the previous session's samples until our
            # HELLO arrives; they are not this session's and must not become its reference.
            return False
        last = self.last_sample
        if last is not None:
            gap = (msg.seq - last.seq) & 0xFFFF  # seq_diff, inlined
            if gap == 0 or gap >= 0x8000:  # a duplicate, or overtaken by a later one
                self.samples_out_of_order += 1
                return False
            if msg.t_us < last.t_us:
                self._lose(f"device clock went back ({last.t_us} -> {msg.t_us} µs): it reset")
                self.last_sample = msg
                return True
            if gap > 1:
                self.samples_lost += gap - 1
        self.last_sample = msg
        # While ARMING, a sample without the ARMED bit left the device before the ARM: its
        # FAULT bit is the fault the ARM may be clearing, not a new one.
        if msg.status & _FAULT_BIT and (state is _ARMED or (
                state is LinkState.ARMING and msg.status & _ARMED_BIT)):
            self.state = LinkState.FAULTED
            self.reason = "device latched a fault"
        return True

    def _on_identify(self, msg: Identify) -> None:
        if self.identity is None and self.state not in (LinkState.CLOSED, LinkState.REFUSED,
                                                        LinkState.LOST):
            # Awaiting the answer to our HELLO (requests after it may already be in flight).
            if msg.result != ErrorCode.OK:
                self.identity = msg
                self.state = LinkState.REFUSED
                self.reason = (f"device refused the session: {_name(msg.result)} (device "
                               f"protocol {msg.proto_major}.{msg.proto_minor}, schema "
                               f"0x{msg.schema_hash:08x}; host {self.proto_major}."
                               f"{self.proto_minor}, 0x{self.schema_hash:08x})")
            elif msg.session == self.session_id:
                self.identity = msg
                self._check_identity(msg)
            # else: a boot announcement sent before our HELLO arrived; the answer follows.
        elif self.state in _LIVE and msg.result == ErrorCode.OK and msg.session == 0:
            self._lose("device announced a boot: it reset and the session is gone")

    def _check_identity(self, msg: Identify) -> None:
        if msg.proto_major != self.proto_major:
            self.state = LinkState.REFUSED
            self.reason = (f"device speaks protocol {msg.proto_major}.{msg.proto_minor}, "
                           f"host {self.proto_major}.{self.proto_minor}")
        elif msg.proto_minor == self.proto_minor and msg.schema_hash != self.schema_hash:
            self.state = LinkState.REFUSED
            self.reason = (f"schema hash 0x{msg.schema_hash:08x} differs from the host's "
                           f"0x{self.schema_hash:08x}")
        elif self.state is LinkState.HELLO_SENT:
            self.state = LinkState.OPEN

    def _on_config_report(self, msg: ConfigReport) -> None:
        if msg.session == self.session_id and self.state in _LIVE:
            self.config = msg
            if self.state is LinkState.CONFIGURING:
                self.state = LinkState.READY
                # This session's stream starts with the next sample (tick 0).
                self.last_sample = None
                self.samples_lost = self.samples_out_of_order = 0

    def _on_ack(self, msg: Ack) -> None:
        kind = self._pending.pop(msg.ref_seq, None)
        if kind is Arm and self.state is LinkState.ARMING:
            self.state = LinkState.ARMED
        elif kind is Disarm and self.state in (LinkState.ARMED, LinkState.ARMING,
                                               LinkState.FAULTED):
            self.state = LinkState.READY

    def _on_nack(self, msg: Nack) -> None:
        self.last_nack = msg
        kind = self._pending.pop(msg.ref_seq, None)
        code = _code(msg.code)
        if code is ErrorCode.BAD_SESSION:
            self._lose("device does not know this session")
        elif code is ErrorCode.FAULT_LATCHED:
            self.state = LinkState.FAULTED
            self.reason = "device has a latched fault"
        elif kind is Configure and self.state is LinkState.CONFIGURING:
            self.state = LinkState.OPEN
            self.reason = f"CONFIGURE refused: {_name(msg.code)}"
        elif kind is Arm and self.state is LinkState.ARMING:
            self.state = LinkState.READY
            self.reason = f"ARM refused: {_name(msg.code)}"

    def _on_status(self, msg: DeviceStatus) -> None:
        self.last_status = msg

    def _on_pong(self, msg: Pong) -> None:
        self.last_pong = msg


_HANDLERS = {
    Identify: HostSession._on_identify,
    ConfigReport: HostSession._on_config_report,
    Ack: HostSession._on_ack,
    Nack: HostSession._on_nack,
    DeviceStatus: HostSession._on_status,
    Pong: HostSession._on_pong,
}


def _code(value: int) -> ErrorCode | None:
    try:
        return ErrorCode(value)
    except ValueError:
        return None


def _name(value: int) -> str:
    code = _code(value)
    return code.name if code is not None else f"unknown code {value}"
