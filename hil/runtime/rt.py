"""Process settings that make a Python loop keep time on a stock Linux kernel.

Measured on the 2-core VM this project is developed on (runtime_notes.md): the default 50 µs
timer slack adds about 50 µs to every wake-up from ``select``/``sleep``; a slack of 1 ns
removes it. A full garbage collection with many objects takes 130–180 ms: collect and freeze
before the loop and keep the collector off while it runs (the loop allocates no cycles).
SCHED_FIFO lets the loop preempt every normal process the moment its sample arrives (as
ros2_control runs its loop), and locked memory keeps page faults out of it.

A CPU latency request of 0 µs (PM QoS, ``/dev/cpu_dma_latency``, as cyclictest holds one)
keeps idle CPUs polling instead of halting while the run lasts. An idle CPU that halted wakes
late: a C-state exit on a PC, and on a VM the hypervisor's wake-up of the virtual CPU, which
was measured here at a median 80 µs and at 2–4 ms once a thousand times. Every sample crosses
a pty through a kernel worker woken on some CPU, so one such wake-up turns into a missed tick.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
import sys
from collections.abc import Iterator
from dataclasses import dataclass

__all__ = ["set_timer_slack_ns", "exit_with_parent", "quiet_gc", "realtime", "Realtime",
           "cpu_latency_request", "cpu_latency_in_force", "cpu_latency_setting"]

_PR_SET_PDEATHSIG = 1
_PR_SET_TIMERSLACK = 29


def _prctl(option: int, arg: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(option, ctypes.c_ulong(arg), 0, 0, 0) == 0
    except OSError:
        return False


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Set this thread's timer slack (Linux ``prctl``); ``False`` where it is not available."""
    return _prctl(_PR_SET_TIMERSLACK, ns)


def exit_with_parent(parent_pid: int, signum: int) -> bool:
    """Have the kernel send ``signum`` to this process when its parent dies (Linux), so a
    child that the host spawned (the emulator of a dry run) never outlives a host killed
    with SIGKILL. Sends it now if the parent is already gone."""
    import os

    ok = _prctl(_PR_SET_PDEATHSIG, signum)
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signum)
    return ok


@contextlib.contextmanager
def quiet_gc():
    """Collect and freeze everything that exists, then keep the collector off inside."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def cpu_latency_setting(value: int) -> int | None:
    """``runtime.cpu_latency_us`` as :func:`realtime` takes it: ``None`` for -1 (no request)."""
    return value if value >= 0 else None


def cpu_latency_request(latency_us: int,
                        device: str = CPU_LATENCY_DEVICE) -> tuple[int | None, str]:
    """Ask the kernel to keep every CPU's wake-up latency at most ``latency_us`` (PM QoS).

    Returns ``(fd, what)``: the request holds while ``fd`` stays open (close it to drop the
    request; the kernel drops it too when the process dies, however it dies), or ``None``
    and the reason it was refused. The device is root's by default.
    """
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return None, f"CPU latency request refused ({exc.strerror or exc})"
    try:
        os.write(fd, struct.pack("=i", latency_us))
    except OSError as exc:
        os.close(fd)
        return None, f"CPU latency request refused ({exc.strerror or exc})"
    return fd, f"CPU latency {latency_us} µs"


def cpu_latency_in_force(device: str = CPU_LATENCY_DEVICE) -> int | None:
    """The CPU latency the kernel currently keeps to (µs; 2000000000: none), or ``None``
    where it cannot be read."""
    try:
        with open(device, "rb") as f:
            return struct.unpack("=i", f.read(4))[0]
    except (OSError, struct.error):
        return None


@dataclass(frozen=True)
class Realtime:
    """What :func:`realtime` put in force; ``str()`` gives it in words."""

    text: str
    fifo: bool = False
    memory_locked: bool = False
    cpu_latency_us: int | None = None
    """The CPU latency request held (µs), ``None``: none."""
    refused: bool = False
    """Something asked for was refused (worth a warning)."""

    @property
    def idle_polls(self) -> bool:
        """Idle CPUs poll instead of halting (a 0 µs request): a sleeping process wakes
        within tens of µs, so a loop need not spin before its deadline."""
        return self.cpu_latency_us == 0

    def __str__(self) -> str:
        return self.text


@contextlib.contextmanager
def realtime(priority: int, lock_memory: bool = True,
             cpu_latency_us: int | None = None) -> Iterator[Realtime]:
    """Run the body under SCHED_FIFO at ``priority`` (1-99) with memory locked and a CPU
    latency request of ``cpu_latency_us`` (``None``: none), where the OS allows them; yields
    what is in force (:class:`Realtime`, in words e.g. ``"SCHED_FIFO 50, memory locked, CPU
    latency 0 µs"`` or ``"normal (SCHED_FIFO refused: Operation not permitted)"``). Never
    raises for a refusal.

    Children started inside run under the normal scheduler (``SCHED_RESET_ON_FORK``): the
    recording's writer must not compete with the loop at its priority. On the way out the
    thread goes back to the normal scheduler, the memory is unlocked and the latency request
    dropped.
    """
    parts: list[str] = []
    fifo = locked = refused = False
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                  os.sched_param(priority))
            fifo = True
            parts.append(f"SCHED_FIFO {priority}")
        except OSError as exc:
            refused = True
            parts.append(f"normal (SCHED_FIFO refused: {exc.strerror or exc})")
    else:
        parts.append("normal")
    if lock_memory and sys.platform.startswith("linux"):
        try:
            libc = _libc()
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                locked = True
                parts.append("memory locked")
            else:
                refused = True
                parts.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
        except OSError:
            refused = True
            parts.append("memory not locked (no libc)")
    qos_fd = None
    if cpu_latency_us is not None and sys.platform.startswith("linux"):
        qos_fd, what = cpu_latency_request(cpu_latency_us)
        refused = refused or qos_fd is None
        parts.append(what)
    try:
        yield Realtime(", ".join(parts), fifo, locked,
                       cpu_latency_us if qos_fd is not None else None,
                       refused=refused)
    finally:
        if qos_fd is not None:
            os.close(qos_fd)
        if locked:
            _libc().munlockall()
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
