"""The sans-I/O device core: the bridge firmware's state machine, fed bytes and time.

:class:`DeviceCore` is what ``docs/protocol.md`` specifies for the DAQ bridge, around any
object with the :class:`PlantPort` interface. It does no I/O and reads no clock: a transport
(``trms_link.emulator``), the fake device (``trms_link.fake``) or a test feeds it received bytes
and the current time in µs, and writes out the bytes it returns.

At tick k the device (1) checks the watchdog, (2) makes the latest valid command the output in
effect (clamped, or 0 V when not armed), (3) reads the sensors and sends SAMPLE k, (4) advances
the plant by one tick with that output held. In free-run mode ticks follow the clock; in
lockstep mode an armed device runs tick k+1 as soon as the COMMAND answering SAMPLE k
arrives, and a device that is not armed ticks on the clock.
"""

from __future__ import annotations

from typing import Protocol

from trms_link.codec import (
    ARM_CLEAR_FAULTS,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    SCHEMA_HASH,
    TO_DEVICE,
    TYPE_IDS,
    Ack,
    Arm,
    Command,
    ConfigReport,
    Configure,
    Deframer,
    DeviceState,
    DeviceStatus,
    Disarm,
    ErrorCode,
    ErrorCounters,
    Fault,
    GetStatus,
    Hello,
    Identify,
    Message,
    Mode,
    Nack,
    Ping,
    Pong,
    ResetCause,
    Status,
    encode,
    encode_sample,
    seq_newer,
)

__all__ = [
    "PlantPort",
    "DeviceCore",
    "DEFAULT_TICK_PERIOD_US",
    "MAX_TICK_PERIOD_US",
    "MAX_WATCHDOG_US",
    "FIRMWARE_VERSION",
    "DELAY_TICKS",
    "default_watchdog_us",
]

DEFAULT_TICK_PERIOD_US = 1000
"""Tick period applied when CONFIGURE asks for 0 (µs): 1 kHz, or the nearest the device has."""
MAX_TICK_PERIOD_US = 1_000_000
"""Longest tick period a device accepts (µs)."""
MIN_WATCHDOG_TICKS = 2
"""Shortest watchdog timeout a device accepts, in ticks."""
MAX_WATCHDOG_US = 10_000_000
"""Longest watchdog timeout a device accepts (µs)."""
FIRMWARE_VERSION = (0 << 16) | (1 << 8) | 0
"""Firmware version of the emulated bridge, ``major << 16 | minor << 8 | patch``."""
DELAY_TICKS = 1
"""Fixed loop delay: a command answering SAMPLE k takes effect at tick k + 1."""

_INT32_MAX = 0x7FFF_FFFF
_INT16_MAX = 0x7FFF
# Plain ints for the per-tick path: an IntFlag operation costs about a microsecond.
_BASE_STATUS = int(Status.CONFIGURED)
_S_ARMED, _S_FAULT, _S_WATCHDOG, _S_LOCKSTEP = (int(Status.ARMED), int(Status.FAULT),
                                                 int(Status.WATCHDOG), int(Status.LOCKSTEP))
_S_CLAMPED, _S_STALE, _S_SENSOR_RANGE = (int(Status.CLAMPED), int(Status.STALE),
                                          int(Status.SENSOR_RANGE))
_F_WATCHDOG = int(Fault.WATCHDOG)


def default_watchdog_us(tick_period_us: int) -> int:
    """Watchdog timeout applied when CONFIGURE asks for 0: max(5 ticks, 20 ms), in µs."""
    return max(5 * tick_period_us, 20_000)


class PlantPort(Protocol):
    """What the device core drives: the real TRMS model or a test stand-in.

    Attributes
    ----------
    encoder_counts_per_rev : int
        Counts per revolution of both angle encoders (for the config report).
    tacho_rad_s_per_count : float
        Rotor speed per tacho count (rad/s).
    voltage_limit_v : float
        The device clamps its outputs to ± this (V).
    """

    encoder_counts_per_rev: int
    tacho_rad_s_per_count: float
    voltage_limit_v: float

    def reset(self) -> None:
        """Back to the initial state (power-on or reboot)."""

    def read(self) -> tuple[int, int, int, int]:
        """``(enc_yaw, enc_pitch, tacho_tail, tacho_main)`` counts at the current time."""
        ...

    def advance(self, u_tail_v: float, u_main_v: float) -> None:
        """Integrate one tick with these voltages (V) held."""

    def start(self) -> None:
        """The outputs went live (a successful ARM). An emulated rig starts its scenario here
        (initial state, scenario time 0), so that a run's samples do not depend on how long
        the host took between CONFIGURE and ARM; a real rig has nothing to do."""


class DeviceCore:
    """The bridge's protocol state machine around a plant (sans-I/O).

    Times are integers in µs on any monotonic clock of the caller's; the device reports
    them relative to its last boot. Call :meth:`boot` first and write out what it returns,
    then :meth:`receive` for every chunk read and :meth:`poll` whenever
    :meth:`next_deadline_us` is reached.

    Parameters
    ----------
    plant : PlantPort
        The plant the outputs drive and the sensors read.
    lockstep : bool
        Lockstep timing (the next sample only after the command answering the previous one,
        while armed) instead of free-run (ticks on the clock).
    device_uid : int
        Unique device id (u64) reported in IDENTIFY.
    min_tick_period_us, max_tick_period_us : int
        Tick periods accepted in CONFIGURE (µs). The emulator, whose plant integrates fixed
        steps, gives both as its plant's step.
    proto_major, proto_minor, schema_hash : int
        What the device claims and checks in the handshake (the fake device lies here).
    slip_when_late : bool
        Free-run only, for an emulator in its own process: when it runs half a tick period
        or more behind its clock (its process was not scheduled), its clock slips: it ticks
        once, now, and the next tick is a whole period later, instead of sending the overdue
        ticks in a burst (or two ticks a few µs apart), and its plant (which
        advances one tick per tick) loses no step. ``slips`` and ``slipped_us`` count it; a
        host sees it as a device-time jump between consecutive samples. A rig's timer does
        not slip, so the fake device and the in-process device never do.
    """

    def __init__(self, plant: PlantPort, *, lockstep: bool = False,
                 device_uid: int = 0x454D_554C_4154_4F52, min_tick_period_us: int = 100,
                 max_tick_period_us: int = MAX_TICK_PERIOD_US,
                 proto_major: int = PROTOCOL_MAJOR, proto_minor: int = PROTOCOL_MINOR,
                 schema_hash: int = SCHEMA_HASH, slip_when_late: bool = False):
        counts = int(plant.encoder_counts_per_rev)
        tacho_nrad = round(plant.tacho_rad_s_per_count * 1e9)
        if not 0 < counts <= 0xFFFF_FFFF:
            raise ValueError(f"encoder_counts_per_rev {counts} does not fit a u32")
        if not 0 < tacho_nrad <= 0xFFFF_FFFF:
            raise ValueError(f"tacho_rad_s_per_count {plant.tacho_rad_s_per_count} is not in "
                             "(0, 4.29] rad/s (the report carries nrad/s as a u32)")
        if not 0 < min_tick_period_us <= max_tick_period_us <= MAX_TICK_PERIOD_US:
            raise ValueError(f"tick periods {min_tick_period_us}..{max_tick_period_us} µs are "
                             f"not within 1..{MAX_TICK_PERIOD_US} µs")
        if not plant.voltage_limit_v > 0.0:
            raise ValueError(f"voltage_limit_v {plant.voltage_limit_v} must be > 0")
        self.plant = plant
        self.lockstep = lockstep
        self.slip_when_late = slip_when_late
        self.slips = 0
        self.slipped_us = 0
        self.device_uid = device_uid
        self.min_tick_period_us = min_tick_period_us
        self.max_tick_period_us = max_tick_period_us
        self.default_tick_period_us = min(max(DEFAULT_TICK_PERIOD_US, min_tick_period_us),
                                          max_tick_period_us)
        self.proto_major = proto_major
        self.proto_minor = proto_minor
        self.schema_hash = schema_hash
        self._counts_per_rev = counts
        self._tacho_nrad = tacho_nrad
        self._max_mv = min(_INT16_MAX, round(plant.voltage_limit_v * 1000.0))
        self._booted = False
        self._handlers = {
            Hello: self._on_hello, Configure: self._on_configure, Arm: self._on_arm,
            Disarm: self._on_disarm, Ping: self._on_ping, GetStatus: self._on_get_status,
        }

    # --- the transport's interface ---------------------------------------------------------

    def boot(self, now_us: int, reset_cause: ResetCause = ResetCause.POWER_ON) -> bytes:
        """Power on (or reboot): everything back to its initial state, session lost.

        Returns
        -------
        bytes
            A ``0x00`` (ends whatever partial frame the host holds) and the unsolicited
            IDENTIFY boot announcement (session 0).
        """
        self._booted = True
        self._unsettled = None
        self._boot_us = now_us
        self._now = 0
        self._reset_cause = reset_cause
        self.plant.reset()
        self._deframer = Deframer(TO_DEVICE)
        self._tx_seq = 0
        self._session = 0
        self._state = DeviceState.IDLE
        self._faults = 0
        self._nacks = 0
        self._stale_ticks = 0
        self._period_us = self.default_tick_period_us
        self._watchdog_us = default_watchdog_us(self._period_us)
        self._limit_mv = self._max_mv
        self._t_next_us = 0
        self._close_session(0)
        return b"\0" + self._identify(ErrorCode.OK, 0)

    def receive(self, data: bytes, now_us: int) -> bytes:
        """Ticks due by ``now_us`` first, then the frames completed by ``data``; bytes to send."""
        now = self._clock(now_us)
        out = bytearray()
        self._run_due(now, out)
        for msg in self._deframer.feed(data):
            if type(msg) is Command:
                self._on_command(msg, now, out)
            else:
                self._handlers[type(msg)](msg, now, out)
        return bytes(out)

    def poll(self, now_us: int) -> bytes:
        """Run the ticks (and watchdog expiry) due by ``now_us``; bytes to send."""
        now = self._clock(now_us)
        out = bytearray()
        self._run_due(now, out)
        return bytes(out)

    def settle(self) -> None:
        """Finish the last tick: integrate the plant over it with its outputs held.

        A tick's SAMPLE goes out before the plant is integrated to the next tick, so a
        transport that calls ``settle()`` after writing the bytes keeps the integration off
        the host's round trip. The next tick settles first if the transport did not.
        """
        u = self._unsettled
        if u is not None:
            self._unsettled = None
            self.plant.advance(u[0], u[1])

    def next_deadline_us(self) -> int | None:
        """Caller's time at which :meth:`poll` must next be called, or ``None`` (no ticks)."""
        if not self._streaming:
            return None
        if not self.lockstep:
            due = self._t_next_us
        elif self._armed:
            due = self._last_feed_us + self._watchdog_us
        else:
            due = self._wall_next_us
        return self._boot_us + due

    # --- what a test may look at -----------------------------------------------------------

    @property
    def state(self) -> DeviceState:
        """Session state."""
        return self._state

    @property
    def faults(self) -> int:
        """Latched :class:`~trms_link.codec.Fault` bits."""
        return self._faults

    @property
    def session(self) -> int:
        """Open session id, 0 if none."""
        return self._session

    @property
    def outputs_mv(self) -> tuple[int, int]:
        """``(tail, main)`` voltages (mV) applied during the current tick."""
        return self._out_tail_mv, self._out_main_mv

    @property
    def tick(self) -> int:
        """Ticks run in this session (the next SAMPLE's number, before the mod 2^16)."""
        return self._tick

    @property
    def counters(self) -> ErrorCounters:
        """Receive counters of the device's deframer."""
        return self._deframer.counters

    # --- internals -------------------------------------------------------------------------

    def _clock(self, now_us: int) -> int:
        if not self._booted:
            raise RuntimeError("DeviceCore.boot() must be called first")
        now = now_us - self._boot_us
        if now > self._now:
            self._now = now
        return self._now

    def _close_session(self, session: int) -> None:
        """Open ``session`` (0: none) unconfigured and disarmed; streaming stops."""
        self._session = session
        self._state = DeviceState.OPEN if session else DeviceState.IDLE
        self._armed = False
        self._streaming = False
        self._tick = 0
        self._t_next_us = max(self._t_next_us, self._now)
        self._wall_next_us = self._now
        self._last_feed_us = self._now
        self._last_sample_seq = -1
        self._cmd_seq = 0
        self._cmd_tail = self._cmd_main = 0
        self._new_cmd = False
        self._out_tail_mv = self._out_main_mv = 0

    def _disarm(self, now: int) -> None:
        self._armed = False
        self._cmd_tail = self._cmd_main = 0
        if self._state == DeviceState.ARMED:
            self._state = DeviceState.READY
        self._wall_next_us = now + self._period_us

    def _next_seq(self) -> int:
        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFFFF
        return seq

    def _status_bits(self) -> int:
        bits = _BASE_STATUS if self._streaming else 0
        if self._armed:
            bits |= _S_ARMED
        if self._faults:
            bits |= _S_FAULT
            if self._faults & _F_WATCHDOG:
                bits |= _S_WATCHDOG
        if self.lockstep:
            bits |= _S_LOCKSTEP
        return bits

    def _identify(self, result: ErrorCode, session: int) -> bytes:
        return encode(Identify(
            self._next_seq(), result, self.proto_major, self.proto_minor, self.schema_hash,
            FIRMWARE_VERSION, self.device_uid, self._reset_cause, self._state, self._faults,
            self.min_tick_period_us, self.max_tick_period_us, session))

    def _status_frame(self) -> bytes:
        c = self._deframer.counters
        m = 0xFFFF_FFFF  # every counter is a u32 that wraps, as a firmware's does
        return encode(DeviceStatus(
            self._next_seq(), self._state, self._faults, self._status_bits(), self._session,
            self._tick & m, c.frames & m, c.cobs & m, c.length & m, c.crc & m, c.unknown & m,
            c.overflow & m, self._nacks & m, self._stale_ticks & m))

    def _ack(self, msg: Message, out: bytearray) -> None:
        out += encode(Ack(self._next_seq(), TYPE_IDS[type(msg)], msg.seq))

    def _nack(self, msg: Message, code: ErrorCode, out: bytearray) -> None:
        self._nacks += 1
        out += encode(Nack(self._next_seq(), TYPE_IDS[type(msg)], msg.seq, code))

    def _session_ok(self, session: int) -> bool:
        return self._session != 0 and session == self._session

    # --- ticks -----------------------------------------------------------------------------

    def _run_due(self, now: int, out: bytearray) -> None:
        if not self._streaming:
            return
        if not self.lockstep:
            if self.slip_when_late and now - self._t_next_us >= self._period_us // 2:
                self.slips += 1
                self.slipped_us += now - self._t_next_us
                self._t_next_us = now
            while self._t_next_us <= now:
                if self._armed and self._t_next_us - self._last_feed_us >= self._watchdog_us:
                    self._expire(self._t_next_us, out)
                self._tick_once(out)
        elif self._armed:
            if now - self._last_feed_us >= self._watchdog_us:
                self._expire(now, out)
                self._tick_once(out)
        else:
            while self._wall_next_us <= now:
                self._tick_once(out)
                self._wall_next_us += self._period_us

    def _expire(self, now: int, out: bytearray) -> None:
        """Watchdog expiry: fault latched, disarmed, reported once in a STATUS."""
        self._faults |= Fault.WATCHDOG
        self._disarm(now)
        out += self._status_frame()

    def _tick_once(self, out: bytearray) -> None:
        self.settle()
        t = self._t_next_us
        status = self._status_bits()
        if self._armed:
            lim = self._limit_mv
            ut, um = self._cmd_tail, self._cmd_main
            if ut > lim or ut < -lim or um > lim or um < -lim:
                status |= _S_CLAMPED
                ut = lim if ut > lim else (-lim if ut < -lim else ut)
                um = lim if um > lim else (-lim if um < -lim else um)
            if not self._new_cmd:
                status |= _S_STALE
                self._stale_ticks += 1
        else:
            ut = um = 0
        self._new_cmd = False
        self._out_tail_mv, self._out_main_mv = ut, um
        yaw, pitch, tail, main = self.plant.read()
        if (yaw > _INT32_MAX or yaw < -_INT32_MAX or pitch > _INT32_MAX or pitch < -_INT32_MAX
                or tail > _INT16_MAX or tail < -_INT16_MAX or main > _INT16_MAX
                or main < -_INT16_MAX):
            status |= _S_SENSOR_RANGE
            yaw, pitch = _sat(yaw, _INT32_MAX), _sat(pitch, _INT32_MAX)
            tail, main = _sat(tail, _INT16_MAX), _sat(main, _INT16_MAX)
        seq = self._tick & 0xFFFF
        out += encode_sample(seq, t, self._cmd_seq, ut, um, yaw, pitch, tail, main, status)
        self._last_sample_seq = seq
        self._unsettled = (ut / 1000.0, um / 1000.0)  # integrated by settle()
        self._tick += 1
        self._t_next_us = t + self._period_us

    # --- messages --------------------------------------------------------------------------

    def _on_command(self, msg: Command, now: int, out: bytearray) -> None:
        if not self._session_ok(msg.session):
            self._nack(msg, ErrorCode.BAD_SESSION, out)
        elif not self._armed:
            code = ErrorCode.FAULT_LATCHED if self._faults else ErrorCode.BAD_STATE
            self._nack(msg, code, out)
        elif not seq_newer(msg.seq, self._cmd_seq):
            self._nack(msg, ErrorCode.STALE_SEQ, out)
        else:
            self._cmd_seq = msg.seq
            self._cmd_tail, self._cmd_main = msg.u_tail_mv, msg.u_main_mv
            self._new_cmd = True
            self._last_feed_us = now
            if self.lockstep and msg.sample_ref == self._last_sample_seq:
                self._tick_once(out)
                self._wall_next_us = now + self._period_us

    def _on_hello(self, msg: Hello, now: int, out: bytearray) -> None:
        if msg.proto_major != self.proto_major:
            result = ErrorCode.VERSION_MISMATCH
        elif msg.proto_minor == self.proto_minor and msg.schema_hash != self.schema_hash:
            result = ErrorCode.SCHEMA_MISMATCH
        elif msg.session == 0:
            result = ErrorCode.BAD_VALUE
        else:
            result = ErrorCode.OK
            self._close_session(msg.session)
        out += self._identify(result, msg.session if result == ErrorCode.OK else 0)

    def _on_configure(self, msg: Configure, now: int, out: bytearray) -> None:
        if not self._session_ok(msg.session):
            self._nack(msg, ErrorCode.BAD_SESSION, out)
            return
        if self._armed:
            self._nack(msg, ErrorCode.BAD_STATE, out)
            return
        period = msg.tick_period_us or self.default_tick_period_us
        watchdog = msg.watchdog_us or default_watchdog_us(period)
        if (not self.min_tick_period_us <= period <= self.max_tick_period_us
                or not MIN_WATCHDOG_TICKS * period <= watchdog <= MAX_WATCHDOG_US):
            self._nack(msg, ErrorCode.BAD_VALUE, out)
            return
        self._period_us = period
        self._watchdog_us = watchdog
        self._limit_mv = min(msg.voltage_limit_mv or self._max_mv, self._max_mv)
        self._state = DeviceState.READY
        out += encode(ConfigReport(
            self._next_seq(), self._session, period, watchdog, self._limit_mv,
            Mode.LOCKSTEP if self.lockstep else Mode.FREE_RUN, DELAY_TICKS,
            self._counts_per_rev, self._counts_per_rev, self._tacho_nrad, self._tacho_nrad))
        # The tick clock (re)starts now; a lockstep device's simulated time never goes back.
        self._t_next_us = max(now, self._t_next_us) if self.lockstep else now
        self._wall_next_us = now + period
        self._streaming = True
        self._tick_once(out)

    def _on_arm(self, msg: Arm, now: int, out: bytearray) -> None:
        if not self._session_ok(msg.session):
            self._nack(msg, ErrorCode.BAD_SESSION, out)
        elif self._state == DeviceState.OPEN:
            self._nack(msg, ErrorCode.NOT_CONFIGURED, out)
        elif self._armed:
            self._ack(msg, out)
        elif self._faults and not msg.flags & ARM_CLEAR_FAULTS:
            self._nack(msg, ErrorCode.FAULT_LATCHED, out)
        else:
            if msg.flags & ARM_CLEAR_FAULTS:
                self._faults = 0
            self._armed = True
            self._state = DeviceState.ARMED
            self.settle()
            self.plant.start()
            self._cmd_seq = msg.seq
            self._cmd_tail = self._cmd_main = 0
            self._new_cmd = False
            self._last_feed_us = now
            self._ack(msg, out)

    def _on_disarm(self, msg: Disarm, now: int, out: bytearray) -> None:
        self._disarm(now)
        self._ack(msg, out)

    def _on_ping(self, msg: Ping, now: int, out: bytearray) -> None:
        out += encode(Pong(self._next_seq(), msg.nonce, now))

    def _on_get_status(self, msg: GetStatus, now: int, out: bytearray) -> None:
        out += self._status_frame()


def _sat(v: int, lim: int) -> int:
    return lim if v > lim else (-lim if v < -lim else v)
