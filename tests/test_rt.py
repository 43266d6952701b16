"""Process settings for real-time runs: SCHED_FIFO and locked memory, and their undoing."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hil.runtime.rt import realtime

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduler")


@linux
def test_priority_zero_keeps_the_normal_scheduler():
    before = os.sched_getscheduler(0)
    with realtime(0, lock_memory=False) as what:
        assert what == "normal"
        assert os.sched_getscheduler(0) == before


@linux
def test_fifo_is_in_force_inside_and_undone_after_or_the_refusal_is_named():
    with realtime(30, lock_memory=False) as what:
        policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        if what.startswith("SCHED_FIFO"):
            assert policy == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 30
            # A child (the recording's writer) starts under the normal scheduler.
            out = subprocess.run([sys.executable, "-c", "import os; print(os."
                                  "sched_getscheduler(0))"], capture_output=True, text=True)
            assert int(out.stdout) == os.SCHED_OTHER
        else:
            assert "refused" in what and policy == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@linux
def test_memory_lock_is_reported_and_released():
    with realtime(0, lock_memory=True) as what:
        locked = "memory locked" in what
        assert locked or "memory not locked" in what
        vmlck = _vm_locked_kb()
        assert (vmlck > 0) == locked
    assert _vm_locked_kb() == 0


def _vm_locked_kb() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0
