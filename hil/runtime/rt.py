"""Process settings that make a Python loop keep time on a stock Linux kernel.

Measured on the 2-core VM this project is developed on (runtime_notes.md): the default 50 µs
timer slack adds about 50 µs to every wake-up from ``select``/``sleep``; a slack of 1 ns
removes it. A full garbage collection with many objects takes 130–180 ms: collect and freeze
before the loop and keep the collector off while it runs (the loop allocates no cycles).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import sys

__all__ = ["set_timer_slack_ns", "exit_with_parent", "quiet_gc"]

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
