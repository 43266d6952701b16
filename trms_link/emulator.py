"""Serve a sans-I/O device (emulator or fake) on a pseudo-terminal or on TCP 127.0.0.1.

The host opens the pty's path as a serial port (``serial.Serial(path)``) or the TCP port as
pyserial's ``socket://127.0.0.1:PORT``. :func:`serve` is the device's main loop: it sleeps in
``select`` until bytes arrive or the device's next deadline, feeds the device the bytes and
the monotonic clock in µs, and writes back what it returns. A full output buffer (no host
reading) drops bytes like a full USB FIFO; the next write starts with a delimiter so the host
loses only the truncated frame.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
import tty
from collections.abc import Callable
from typing import Protocol

__all__ = ["Endpoint", "PtyLink", "TcpLink", "serve", "monotonic_us"]


class Endpoint(Protocol):
    """The sans-I/O device interface (:class:`~trms_link.device.DeviceCore`, the fake)."""

    def boot(self, now_us: int) -> bytes:
        """Power on; bytes to send."""
        ...

    def receive(self, data: bytes, now_us: int) -> bytes:
        """Bytes received at ``now_us``; bytes to send."""
        ...

    def poll(self, now_us: int) -> bytes:
        """Time passes; bytes to send."""
        ...

    def next_deadline_us(self) -> int | None:
        """When :meth:`poll` must next be called (µs), ``None``: only on input."""
        ...

    def settle(self) -> None:
        """Finish deferred work (the plant's integration) after the bytes went out."""
        ...


def monotonic_us() -> int:
    """The monotonic clock in integer µs."""
    return time.monotonic_ns() // 1000


class _Link:
    """What :func:`serve` needs from a transport: fds to watch, read, write."""

    dropped_bytes: int
    _need_delimiter: bool

    def fds(self) -> list[int]:
        raise NotImplementedError

    def read(self, fd: int) -> bytes:
        raise NotImplementedError

    def _send(self, data: bytes) -> int:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        """Send ``data``; whatever does not fit is dropped (and counted)."""
        if self._need_delimiter:
            data = b"\0" + data
        try:
            sent = self._send(data)
        except (BlockingIOError, BrokenPipeError, ConnectionError):
            sent = 0
        self._need_delimiter = sent < len(data)
        self.dropped_bytes += len(data) - sent

    def close(self) -> None:
        raise NotImplementedError


class PtyLink(_Link):
    """The device end of a pseudo-terminal pair; a host opens :attr:`path` as a serial port.

    The emulator keeps the host end open too, so reads never fail while no host is attached.
    """

    def __init__(self, master: int, slave: int):
        self.master = master
        self.slave = slave
        self.path = os.ttyname(slave)
        self.dropped_bytes = 0
        self._need_delimiter = False

    @classmethod
    def open(cls) -> PtyLink:
        """A new raw pty pair (no echo, no line discipline)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        return cls(master, slave)

    def fds(self) -> list[int]:
        return [self.master]

    def read(self, fd: int) -> bytes:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO: the host end went away (cannot happen while we hold it)
            if exc.errno == errno.EIO:
                return b""
            raise

    def _send(self, data: bytes) -> int:
        return os.write(self.master, data)

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


class TcpLink(_Link):
    """A listening TCP socket on 127.0.0.1 serving one host at a time.

    The device keeps running between connections, as a rig does when its cable is pulled.
    """

    def __init__(self, listener: socket.socket):
        self.listener = listener
        self.port = listener.getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        self.client: socket.socket | None = None
        self.dropped_bytes = 0
        self._need_delimiter = False

    @classmethod
    def open(cls, port: int) -> TcpLink:
        """Listen on 127.0.0.1:``port`` (0: any free port)."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind(("127.0.0.1", port))
        except OSError:
            listener.close()
            raise
        listener.listen(1)
        listener.setblocking(False)
        return cls(listener)

    def fds(self) -> list[int]:
        return [self.listener.fileno()] + ([self.client.fileno()] if self.client else [])

    def read(self, fd: int) -> bytes:
        if fd == self.listener.fileno():
            try:
                client, _ = self.listener.accept()
            except BlockingIOError:
                return b""
            if self.client is not None:
                self.client.close()  # the newest host wins, as when a port is reopened
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.client = client
            return b""
        if self.client is None:
            return b""
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return b""
        except ConnectionError:
            data = b""
        if not data:
            self.client.close()
            self.client = None
        return data

    def _send(self, data: bytes) -> int:
        return self.client.send(data) if self.client is not None else 0

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.listener.close()


def _spin_read(link: _Link, spin_s: float, deadline: int | None,
               clock: Callable[[], int]) -> bytes:
    """Poll the link without sleeping for up to ``spin_s`` (or until ``deadline``, µs)."""
    fd = link.fds()[0]
    end = time.perf_counter() + spin_s
    while True:
        data = link.read(fd)
        if data or time.perf_counter() >= end or (deadline is not None and clock() >= deadline):
            return data


def serve(device: Endpoint, link: _Link, stop_fd: int,
          clock: Callable[[], int] = monotonic_us, spin_s: float = 0.0,
          deadline_spin_us: int = 0) -> None:
    """Run ``device`` on ``link`` until ``stop_fd`` becomes readable.

    Parameters
    ----------
    device : Endpoint
        The device; booted here.
    link : PtyLink or TcpLink
        The transport (left open: the caller closes it).
    stop_fd : int
        A file descriptor (a pipe's read end) that becomes readable to stop the loop.
    clock : callable
        Monotonic time in integer µs.
    spin_s : float
        Before sleeping in ``select``, poll a single-descriptor link (a pty) without sleeping
        for up to this long (s). A lockstep emulator answers within microseconds instead of a
        wake-up later, at the cost of a busy core while the host computes; 0: never spin.
    deadline_spin_us : int
        Sleep only until this long before the next tick deadline (µs), then poll without
        sleeping until it: a free-run emulator then ticks on time instead of one wake-up of a
        possibly halted virtual CPU later (hundreds of µs on a VM); 0: sleep to the deadline.
    """
    link.write(device.boot(clock()))
    spin = spin_s > 0 and len(link.fds()) == 1
    while True:
        deadline = device.next_deadline_us()
        if spin:
            data = _spin_read(link, spin_s, deadline, clock)
            if data:
                out = device.receive(data, clock())
                if out:
                    link.write(out)
                device.settle()
                if select.select([stop_fd], [], [], 0)[0]:
                    return
                continue
        now = clock()
        if deadline_spin_us and deadline is not None and len(link.fds()) == 1 \
                and deadline - now <= deadline_spin_us:
            data = _spin_read(link, (deadline - now) / 1e6, deadline, clock)
            out = device.receive(data, clock()) if data else device.poll(clock())
            if out:
                link.write(out)
            device.settle()
            continue
        timeout = None if deadline is None else max(
            0.0, (deadline - now - deadline_spin_us) / 1e6)
        readable, _, _ = select.select([stop_fd, *link.fds()], [], [], timeout)
        now = clock()
        for fd in readable:
            if fd == stop_fd:
                return
            data = link.read(fd)
            if data:
                out = device.receive(data, now)
                if out:
                    link.write(out)
        out = device.poll(now)
        if out:
            link.write(out)
        device.settle()
