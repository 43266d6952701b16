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

__all__ = ["set_timer_slack_ns", "quiet_gc"]

_PR_SET_TIMERSLACK = 29


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Set this thread's timer slack (Linux ``prctl``); ``False`` where it is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except OSError:
        return False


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
