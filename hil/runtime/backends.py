"""Backends chosen by a URL-like string: one factory, ``open_backend``.

| string | backend |
|---|---|
| ``serial:///dev/ttyUSB0?baud=921600`` | the rig (or any device) on a serial port |
| ``/dev/ttyUSB0``, ``/dev/pts/7`` | the same, default baud 921600 |
| ``socket://127.0.0.1:PORT``, ``loop://``, ``rfc2217://…`` | any pyserial URL |
| ``emulator://?mode=lockstep`` / ``free-run`` | ``hil emulate`` spawned as a child on a pty |
| ``inproc://emulator?mode=lockstep`` / ``free-run`` | the emulator's device core in this process |
| ``inproc://fake?corrupt=0.05&…`` | the fake device in this process, with fault switches |

Every backend speaks the wire protocol through the same codec; ``hil simulate`` is the one
path that skips it.
"""

from __future__ import annotations

import os
import selectors
import subprocess
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from urllib.parse import parse_qsl, urlsplit

from hil.errors import UsageError
from hil.runtime.transport import DeviceTransport, LinkLost, SerialTransport

if TYPE_CHECKING:
    from hil.config import Config

__all__ = ["Backend", "open_backend", "begin_backend", "EMULATOR_START_TIMEOUT_S"]

EMULATOR_START_TIMEOUT_S = 15.0
LOCKSTEP_SPIN_S = 0.002
"""How long the host polls a lockstep emulator's pty before it sleeps (s)."""


@dataclass
class Backend:
    """An open transport and what to clean up after it."""

    url: str
    transport: object
    child: subprocess.Popen | None = None
    info: dict = field(default_factory=dict)

    def close(self, wait: bool = True) -> None:
        """Close the transport and stop the child, if any; ``wait=False`` only asks the child
        to stop (SIGTERM), and :meth:`wait` reaps it later."""
        try:
            self.transport.close()
        finally:
            if self.child is not None:
                if wait:
                    _stop_child(self.child)
                elif self.child.poll() is None:
                    self.child.terminate()

    def wait(self) -> None:
        """Reap the child that :meth:`close` asked to stop (killed if it takes 3 s)."""
        if self.child is not None:
            _stop_child(self.child)


def _stop_child(child: subprocess.Popen) -> None:
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(timeout=3)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _mode(query: dict, url: str) -> bool:
    mode = query.pop("mode", "lockstep")
    if mode not in ("lockstep", "free-run"):
        raise UsageError(f"{url}: mode is lockstep or free-run, got {mode!r}")
    return mode == "lockstep"


def start_emulator(source: str | None, overrides, lockstep: bool) -> subprocess.Popen:
    """Start ``hil emulate --pty`` on config ``source`` (``None``: the embedded default) with
    ``overrides``; :func:`emulator_path` waits for it.

    Call this from the main thread: the child's exit-with-parent signal fires when the thread
    that started it ends (``PR_SET_PDEATHSIG``), not only when this process does.
    """
    cmd = [sys.executable, "-m", "hil", "emulate", "--pty",
           "--lockstep" if lockstep else "--free-run", "--exit-with-parent", str(os.getpid())]
    if source is not None:
        cmd.append(str(source))
    for o in overrides:
        cmd += ["--set", o]
    # Its own process group: a Ctrl-C at the terminal (SIGINT to the foreground group) must
    # reach only the host, which then stops the run safely through the emulator and closes it.
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, process_group=0)


def emulator_path(child: subprocess.Popen) -> str:
    """The pty path the emulator prints once it serves (any thread may wait for it)."""
    sel = selectors.DefaultSelector()
    sel.register(child.stdout, selectors.EVENT_READ)
    ready = sel.select(EMULATOR_START_TIMEOUT_S)
    sel.close()
    line = child.stdout.readline().strip() if ready else ""
    if not line:
        _stop_child(child)
        err = child.stderr.read().strip().splitlines()
        raise LinkLost("the emulator did not start: " + (err[-1] if err else "no output within "
                       f"{EMULATOR_START_TIMEOUT_S:g} s"))
    return line


def _emulator_backend(url: str, child: subprocess.Popen, lockstep: bool) -> Backend:
    path = emulator_path(child)
    try:
        transport = SerialTransport(path, spin_s=LOCKSTEP_SPIN_S if lockstep else 0.0)
    except LinkLost:
        _stop_child(child)
        raise
    return Backend(url, transport, child, {"emulator_pid": child.pid, "pty": path})


class Opening:
    """A backend whose opening has begun (:func:`begin_backend`)."""

    def __init__(self, url: str, child: subprocess.Popen | None, lockstep: bool):
        self.url = url
        self._child = child
        self._lockstep = lockstep

    def open(self, cfg: Config) -> Backend:
        """Finish opening for a run of ``cfg`` (any thread may call this)."""
        if self._child is None:
            return open_backend(self.url, cfg)
        return _emulator_backend(self.url, self._child, self._lockstep)

    def cancel(self) -> None:
        """Give up before :meth:`open` (a bad config): stop the child, if any."""
        if self._child is not None:
            _stop_child(self._child)


def begin_backend(url: str, source: str | None, overrides) -> Opening:
    """Begin opening the backend named by ``url`` before the run's config is loaded.

    An emulator child (the config ``source`` and ``overrides`` are passed on to it) starts
    now, in the calling thread, so that its start-up overlaps the host's; ``open(cfg)``
    finishes any backend. Raises ``UsageError`` for a bad emulator URL now.
    """
    parts = urlsplit(url)
    if parts.scheme == "emulator":
        lockstep = _mode(dict(parse_qsl(parts.query)), url)
        return Opening(url, start_emulator(source, overrides, lockstep), lockstep)
    return Opening(url, None, False)


def open_backend(url: str, cfg: Config) -> Backend:
    """Open the backend named by ``url`` for a run of ``cfg``; raises ``UsageError`` for a
    string it does not understand and ``LinkLost`` when the port cannot be opened."""
    parts = urlsplit(url)
    query = dict(parse_qsl(parts.query))
    if parts.scheme == "serial":
        path = parts.path or parts.netloc
        baud = query.get("baud", "921600")
        if not baud.isdigit():
            raise UsageError(f"{url}: baud must be a number, got {baud!r}")
        return Backend(url, SerialTransport(path, int(baud)))
    if parts.scheme in ("socket", "loop", "rfc2217", "spy", "hwgrep", "alt"):
        return Backend(url, SerialTransport(url))
    if parts.scheme == "" and url.startswith("/"):
        return Backend(url, SerialTransport(url))
    if parts.scheme == "emulator":
        lockstep = _mode(query, url)
        return _emulator_backend(url, start_emulator(cfg.source, cfg.overrides, lockstep),
                                 lockstep)
    if parts.scheme == "inproc":
        from hil.sim_device import TrmsPlantPort
        from trms_link.device import DeviceCore

        lockstep = _mode(query, url)
        plant = TrmsPlantPort.from_config(cfg)
        tick_us = round(cfg.sample_time_s * 1e6)
        options = dict(lockstep=lockstep, min_tick_period_us=tick_us, max_tick_period_us=tick_us)
        if parts.netloc == "emulator":
            device = DeviceCore(plant, **options)
        elif parts.netloc == "fake":
            from trms_link.fake import FakeDevice, parse_faults

            try:
                faults = parse_faults([f"{k}={v}" for k, v in query.items()])
            except ValueError as exc:
                raise UsageError(f"{url}: {exc}") from None
            device = FakeDevice(plant, faults, **options)
        else:
            raise UsageError(f"{url}: inproc:// takes emulator or fake")
        return Backend(url, DeviceTransport(device, virtual=lockstep, tick_us=tick_us))
    raise UsageError(f"unknown backend {url!r}: expected a serial port path, serial://PATH?baud=N, "
                     "a pyserial URL (socket://HOST:PORT), emulator://?mode=lockstep|free-run or "
                     "inproc://emulator|fake")
