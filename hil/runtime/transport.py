"""Byte transports between the host and a device.

A transport moves bytes and knows nothing of frames: ``write(data)``, ``read(timeout_s)``
(whatever arrived, ``b""`` after the timeout), ``close()``. Two kinds:

- ``SerialTransport``: any pyserial port or URL (``/dev/ttyUSB0``, a pty path,
  ``socket://127.0.0.1:PORT``, ``loop://``). Reads wait in ``select`` on the port's file
  descriptor, so the loop sleeps until the device's sample arrives.
- ``DeviceTransport``: a sans-I/O ``trms_link.device.DeviceCore`` (the emulator core or the
  fake device) in this process, on a *virtual* clock (lockstep: time jumps to the device's
  next deadline, nothing sleeps) or the *wall* clock (monotonic, the device ticks in real time).

A link that dies raises ``LinkLost``.
"""

from __future__ import annotations

import os
import select
import time

from hil.errors import RunError

__all__ = ["LinkLost", "SerialTransport", "DeviceTransport", "ftdi_latency_ms",
           "DEADLINE_SPIN_S"]

DEADLINE_SPIN_S = 0.0005
"""How long a read that expects data polls without sleeping around the expected time (s)."""


class LinkLost(RunError):
    """The port closed, was unplugged, or stopped answering."""


class SerialTransport:
    """A pyserial port, opened non-blocking.

    Parameters
    ----------
    url : str
        A device path or any pyserial URL.
    baud : int
        Baud rate (ignored by ptys and sockets).
    spin_s : float
        Poll the port without sleeping for up to this long (s) before waiting in ``select``:
        a lockstep device answers within tens of µs, and a sleeping process wakes later and
        with cold caches (measured: 11× instead of 8.7× real time for a fast dry run). Costs
        a busy core; 0 (the default, for real devices) never spins.
    """

    def __init__(self, url: str, baud: int = 921600, spin_s: float = 0.0):
        self.spin_s = spin_s
        import serial  # pyserial; imported here so the core never needs it

        self.url = url
        try:
            self._port = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=1.0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkLost(f"cannot open {url}: {exc}") from None
        self._serial_exc = serial.SerialException
        try:
            self._fd = self._port.fileno()
        except Exception:  # loop:// and a few URL handlers have no descriptor
            self._fd = None
        try:
            self._port.reset_input_buffer()
        except Exception:
            pass

    def write(self, data: bytes) -> None:
        try:
            if self._fd is None:
                self._port.write(data)
                return
            # One write(2) on the descriptor: pyserial's write adds two selects per call.
            try:
                n = os.write(self._fd, data)
            except BlockingIOError:
                n = 0
            if n == len(data):
                return
            view = memoryview(data)[n:]  # the rest, once the port takes it
            while view:
                try:
                    view = view[os.write(self._fd, view):]
                except BlockingIOError:
                    if not select.select([], [self._fd], [], 1.0)[1]:
                        raise LinkLost(f"{self.url}: write blocked for 1 s") from None
        except (self._serial_exc, OSError) as exc:
            raise LinkLost(f"{self.url}: write failed: {exc}") from None

    def read(self, timeout_s: float, wake_s: float | None = None) -> bytes:
        """Bytes that arrived within ``timeout_s`` (``b""`` if none).

        ``wake_s``: the caller expects data in about this long; sleep only that long, then
        poll without sleeping for up to ``DEADLINE_SPIN_S`` before sleeping for the rest (a
        virtual CPU that halted in a long sleep wakes hundreds of µs late on a VM).
        """
        try:
            if self._fd is not None:
                if wake_s is not None and wake_s < timeout_s:
                    if wake_s > 0 and select.select([self._fd], [], [], wake_s)[0]:
                        return self._read_ready()
                    data = self._spin(DEADLINE_SPIN_S)
                    if data:
                        return data
                    timeout_s -= max(wake_s, 0.0) + DEADLINE_SPIN_S
                if self.spin_s:
                    data = self._spin(min(self.spin_s, timeout_s))
                    if data:
                        return data
                ready, _, _ = select.select([self._fd], [], [], max(timeout_s, 0.0))
                if not ready:
                    return b""
                return self._read_ready()
            deadline = time.monotonic() + timeout_s
            while True:
                data = self._port.read(65536)
                if data or time.monotonic() >= deadline:
                    return data
                time.sleep(0.0002)
        except (self._serial_exc, OSError) as exc:
            raise LinkLost(f"{self.url}: {exc}") from None

    def _read_ready(self) -> bytes:
        """Read after select said readable: no data then means the other end hung up."""
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return b""
        if not data:
            raise LinkLost(f"{self.url}: the device reports readiness to read but returned no "
                           "data (unplugged or closed)")
        return data

    def _spin(self, seconds: float) -> bytes:
        """Poll without sleeping for up to ``seconds``. A raw tty with VMIN = VTIME = 0 (as
        pyserial sets it) returns b"" when nothing is there; hang-ups show in select."""
        end = time.perf_counter() + seconds
        while True:
            try:
                data = os.read(self._fd, 65536)
            except BlockingIOError:
                data = b""
            if data or time.perf_counter() >= end:
                return data

    def close(self) -> None:
        try:
            self._port.close()
        except Exception:
            pass

    def describe(self) -> dict:
        return {"transport": "serial", "url": self.url,
                "ftdi_latency_timer_ms": ftdi_latency_ms(self.url)}


def ftdi_latency_ms(url: str) -> int | None:
    """The FTDI latency timer (ms) of ``/dev/ttyUSBn``, or ``None`` if it is not an FTDI."""
    name = os.path.basename(os.path.realpath(url)) if url.startswith("/dev/") else ""
    path = f"/sys/bus/usb-serial/devices/{name}/latency_timer"
    try:
        with open(path) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


class DeviceTransport:
    """An in-process device core behind a transport interface.

    Parameters
    ----------
    device : trms_link.device.DeviceCore
        Any object with ``boot(now_us)``, ``receive(data, now_us)``, ``poll(now_us)`` and
        ``next_deadline_us()`` (the emulator core, the fake device).
    virtual : bool
        ``True``: a virtual clock that jumps straight to the device's next deadline (lockstep
        runs as fast as the host goes); ``False``: the monotonic wall clock.
    tick_us : int
        With the virtual clock, the time each host write (one command per tick) moves it on:
        a lockstep device's time then follows its ticks, so time-based faults and the
        watchdog see scenario time.
    """

    def __init__(self, device, virtual: bool = True, tick_us: int = 1000):
        self.device = device
        self.virtual = virtual
        self.tick_us = tick_us
        self._now_us = 0
        self._t0 = time.monotonic_ns()
        self._pending = bytearray(device.boot(self._clock()))
        self.closed = False

    def _clock(self) -> int:
        if self.virtual:
            return self._now_us
        return (time.monotonic_ns() - self._t0) // 1000

    def write(self, data: bytes) -> None:
        if self.closed:
            raise LinkLost("in-process device: the link is closed")
        self._pending += self.device.receive(data, self._clock())
        if self.virtual:
            self._now_us += self.tick_us

    def read(self, timeout_s: float, wake_s: float | None = None) -> bytes:
        if self.closed:
            raise LinkLost("in-process device: the link is closed")
        self.device.settle()
        if not self._pending:
            due = self.device.next_deadline_us()
            if self.virtual:
                limit = self._now_us + int(timeout_s * 1e6)
                if due is not None and due <= limit:
                    self._now_us = max(self._now_us, due)
                else:
                    self._now_us = limit
                self._pending += self.device.poll(self._now_us)
            else:
                end = time.monotonic() + timeout_s
                while not self._pending:
                    now = self._clock()
                    due = self.device.next_deadline_us()
                    self._pending += self.device.poll(now)
                    if self._pending or time.monotonic() >= end:
                        break
                    wait = end - time.monotonic() if due is None else min(
                        end - time.monotonic(), (due - now) / 1e6)
                    if wait > 0:
                        time.sleep(wait)
        data = bytes(self._pending)
        self._pending.clear()
        return data

    def close(self) -> None:
        self.closed = True

    def describe(self) -> dict:
        return {"transport": "in-process device", "clock": "virtual" if self.virtual else "wall"}
