"""A session with a device over a transport: handshake, configure, arm, and the safe stop.

:class:`DeviceSession` drives the sans-I/O :class:`trms_link.host.HostSession` over a byte
transport: it writes the requests, feeds what it reads, resends a request whose reply was lost
(protocol.md §13), and raises :class:`~hil.errors.RunError` (or
:class:`~hil.runtime.transport.LinkLost`) with the device's reason when the session is refused,
lost or faulted. The run loop (``hil.runtime.runner``) and ``hil probe`` share it, so both
bring a device up and leave it at 0 V the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from hil.errors import RunError
from hil.runtime.transport import LinkLost
from trms_link.codec import Ack, ConfigReport, Mode
from trms_link.host import HostSession, LinkState

__all__ = ["DeviceSession", "fault_text"]


class DeviceSession:
    """One session with the device behind ``transport``.

    Parameters
    ----------
    transport : SerialTransport or DeviceTransport
        An open byte pipe to the device.
    session_id : int
        The session's id (random in production; fixed in tests for reproducible bytes).
    timeout_s : float
        How long to wait for each handshake answer (s).
    event : callable
        ``event(level, name, message)`` for warnings and state changes.
    """

    def __init__(self, transport, session_id: int, timeout_s: float,
                 event: Callable[[str, str, str], None]):
        self.transport = transport
        self.host = HostSession(session_id)
        self.timeout_s = timeout_s
        self._event = event
        self.device: dict = {}
        """What the device said of itself (identity, then the applied configuration)."""
        self.report: ConfigReport | None = None
        self.lockstep = False
        self.last_ref: int | None = None
        """The seq of the sample the last COMMAND answered (the safe stop answers it too)."""
        self.stopped = False
        self.safe_stop_outcome = ""

    # --- requests and their answers --------------------------------------------------------

    def exchange_until(self, ok: Callable[[], bool], what: str,
                       resend: Callable[[], bytes] | None = None) -> None:
        """Read and feed until ``ok()`` or the session is refused/lost, or the timeout.

        ``resend``: the request again (a lost reply leaves it unanswered, protocol.md §13),
        sent each quarter of the timeout without an answer.
        """
        timeout_s = self.timeout_s
        end = time.monotonic() + timeout_s
        again = time.monotonic() + timeout_s / 4
        s = self.host
        while not ok():
            if s.state in (LinkState.REFUSED, LinkState.LOST, LinkState.FAULTED):
                raise RunError(f"{what}: {s.reason}")
            if s.last_nack is not None and s.state in (LinkState.OPEN, LinkState.READY) \
                    and s.reason:
                raise RunError(f"{what}: {s.reason}")
            if resend is not None and time.monotonic() >= again:
                again = time.monotonic() + timeout_s / 4
                self.transport.write(resend())
            left = end - time.monotonic()
            if left <= 0:
                raise LinkLost(f"{what}: no answer from the device within "
                               f"{timeout_s * 1000:.0f} ms")
            s.feed(self.transport.read(min(left, 0.05)))

    def open(self) -> dict:
        """HELLO until IDENTIFY; returns (and keeps in ``device``) the device's identity."""
        s, tr = self.host, self.transport
        tr.write(s.hello())
        self.exchange_until(lambda: s.state is LinkState.OPEN, "handshake",
                            resend=lambda: s.hello() if s.identity is None else b"")
        ident = s.identity
        self.device = {
            "proto": f"{ident.proto_major}.{ident.proto_minor}",
            "firmware": f"{ident.firmware_version >> 16}."
                        f"{(ident.firmware_version >> 8) & 0xFF}.{ident.firmware_version & 0xFF}",
            "device_uid": f"0x{ident.device_uid:016x}", "reset_cause": int(ident.reset_cause),
            "faults": int(ident.faults),
            "tick_period_range_us": [int(ident.min_tick_period_us),
                                     int(ident.max_tick_period_us)],
            **getattr(tr, "describe", dict)(),
        }
        latency = self.device.get("ftdi_latency_timer_ms")
        if latency is not None and latency > 1:
            self._event("warning", "ftdi", f"the FTDI latency timer is {latency} ms: samples "
                        "arrive in bursts. Set it to 1 ms (echo 1 > /sys/bus/usb-serial/"
                        "devices/ttyUSBn/latency_timer, or a udev rule)")
        return self.device

    def configure(self, period_us: int, watchdog_us: int, limit_mv: int,
                  asked_by: str = "") -> ConfigReport:
        """CONFIGURE until CONFIG_REPORT; refuses a device that runs at another period
        (``asked_by``: the config key behind the period, for the message)."""
        s, tr = self.host, self.transport
        tr.write(s.configure(period_us, watchdog_us, limit_mv))
        self.exchange_until(lambda: s.state is LinkState.READY, "configure",
                            resend=lambda: s.configure(period_us, watchdog_us, limit_mv))
        rep = s.config
        if rep.tick_period_us != period_us:
            raise RunError(f"configure: the device runs at {rep.tick_period_us} µs per tick, "
                           f"the config asks {period_us} µs"
                           + (f" ({asked_by})" if asked_by else ""))
        self.report = rep
        self.lockstep = rep.mode == Mode.LOCKSTEP
        self.device.update({
            "tick_period_us": rep.tick_period_us, "watchdog_us": rep.watchdog_us,
            "voltage_limit_mv": rep.voltage_limit_mv, "mode": int(rep.mode),
            "delay_ticks": rep.delay_ticks,
            "encoder_counts_per_rev": [rep.enc_yaw_counts_per_rev,
                                       rep.enc_pitch_counts_per_rev],
            "tacho_nrad_s_per_count": [rep.tacho_tail_nrad_s_per_count,
                                       rep.tacho_main_nrad_s_per_count]})
        return rep

    def adopt_scales(self, rig):
        """The rig map with the scale factors of the config report (the device is the
        authority on its encoders and tachos); a difference from the config's is a warning."""
        rep = self.report
        cpr = (rep.enc_yaw_counts_per_rev, rep.enc_pitch_counts_per_rev)
        tacho = (rep.tacho_tail_nrad_s_per_count / 1e9, rep.tacho_main_nrad_s_per_count / 1e9)
        if cpr == rig.counts_per_rev and tacho == rig.rad_s_per_count:
            return rig
        self._event("warning", "scales", (
            f"the device's scale factors differ from the config's: encoders {cpr[0]}, "
            f"{cpr[1]} counts/rev (config sensors.encoder_counts_per_rev "
            f"{rig.counts_per_rev[0]}), tachos {tacho[0]:g}, {tacho[1]:g} rad/s per count "
            f"(config sensors.tacho_rad_s_per_count {rig.rad_s_per_count[0]:g}); using the "
            "device's"))
        return rig.with_scales(cpr, tacho)

    def arm(self, clear_faults: bool = False) -> None:
        """ARM until acknowledged, then a 0 V COMMAND answering the last sample: a lockstep
        device ticks on it, and a free-running one starts its first armed tick with a fresh
        command, not STALE (the ARM is not a command, protocol.md §8.3)."""
        s, tr = self.host, self.transport
        if clear_faults and s.identity is not None and s.identity.faults:
            self._event("warning", "clear_faults", f"clearing the device's latched faults "
                        f"0x{s.identity.faults:04x} as asked (--clear-faults)")
        tr.write(s.arm(clear_faults=clear_faults))
        self.exchange_until(lambda: s.state is LinkState.ARMED, "arm",
                            resend=lambda: s.arm(clear_faults=clear_faults))
        if s.last_sample is not None:
            tr.write(s.command(s.last_sample.seq, 0, 0))
            self.last_ref = s.last_sample.seq

    def command(self, sample_ref: int, u_tail_mv: int, u_main_mv: int) -> None:
        """One COMMAND answering SAMPLE ``sample_ref`` (wire millivolts)."""
        self.transport.write(self.host.command(sample_ref, u_tail_mv, u_main_mv))
        self.last_ref = sample_ref

    # --- the way out -----------------------------------------------------------------------

    def safe_stop(self) -> str:
        """0 V and DISARM while the link is open, then close it. Never raises; once only.

        Returns what happened (also kept in ``safe_stop_outcome``).
        """
        if self.stopped:
            return self.safe_stop_outcome
        self.stopped = True
        s, tr = self.host, self.transport
        outcome = "nothing to stop: the device was never armed"
        try:
            if s.state not in (LinkState.CLOSED, LinkState.REFUSED):
                ref = self.last_ref if self.last_ref is not None else (
                    s.last_sample.seq if s.last_sample is not None else 0)
                tr.write(s.command(ref, 0, 0))
                tr.write(s.disarm())
                disarm_seqs = {s.last_seq}
                outcome = "commanded 0 V and DISARM; no acknowledgement"
                end = time.monotonic() + 0.2
                again = time.monotonic() + 0.05
                while time.monotonic() < end:
                    # The ACK of a DISARM we sent, not a state: a lost session (a reboot, a
                    # loopback port) is not armed either, and acknowledged nothing.
                    if any(type(m) is Ack and m.ref_seq in disarm_seqs
                           for m in s.feed(tr.read(0.02))):
                        outcome = "commanded 0 V and DISARM; the device acknowledged"
                        break
                    if time.monotonic() >= again:  # a lost frame either way: again
                        again = time.monotonic() + 0.05
                        tr.write(s.disarm())
                        disarm_seqs.add(s.last_seq)
        except Exception as exc:  # the link is gone: the device watchdog takes over
            outcome = (f"commanded 0 V and DISARM as far as the link allowed ({exc}); the "
                       "device's watchdog zeroes the outputs")
        finally:
            tr.close()
        self.safe_stop_outcome = outcome
        self._event("info", "safe_stop", outcome)
        return outcome


def fault_text(s: HostSession, status: int | None = None) -> str:
    """What a latched fault is, from the status bits (the last sample's by default)."""
    from trms_link.codec import Status

    bits = []
    st = status if status is not None else (s.last_sample.status if s.last_sample else 0)
    if st & Status.WATCHDOG:
        bits.append("watchdog expired")
    if st & Status.FAULT and not bits:
        bits.append("fault latched")
    return ", ".join(bits) or s.reason or "device reported a fault"
