"""Process settings that make a Python loop keep time on a stock Linux kernel.

Measured on the 2-core VM this project is developed on (runtime_notes.md): the default 50 µs
timer slack adds about 50 µs to every wake-up from ``select``/``sleep``; a slack of 1 ns
removes it. A full garbage collection with many objects takes 130–180 ms: collect and freeze
before the loop and keep the collector off while it runs (the loop allocates no cycles).
SCHED_FIFO lets the loop preempt every normal process the moment its sample arrives (as
ros2_control runs its loop), and locked memory keeps page faults out of it.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import sys
from collections.abc import Iterator

__all__ = ["set_timer_slack_ns", "exit_with_parent", "quiet_gc", "realtime"]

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


@contextlib.contextmanager
def realtime(priority: int, lock_memory: bool = True) -> Iterator[str]:
    """Run the body under SCHED_FIFO at ``priority`` (1-99) with memory locked, where the OS
    allows it; yields what is in force, e.g. ``"SCHED_FIFO 50, memory locked"`` or
    ``"normal (SCHED_FIFO refused: Operation not permitted)"``. Never raises for a refusal.

    Children started inside run under the normal scheduler (``SCHED_RESET_ON_FORK``): the
    recording's writer must not compete with the loop at its priority. On the way out the
    thread goes back to the normal scheduler and the memory is unlocked.
    """
    parts: list[str] = []
    fifo = locked = False
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                  os.sched_param(priority))
            fifo = True
            parts.append(f"SCHED_FIFO {priority}")
        except OSError as exc:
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
                parts.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
        except OSError:
            parts.append("memory not locked (no libc)")
    try:
        yield ", ".join(parts)
    finally:
        if locked:
            _libc().munlockall()
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
