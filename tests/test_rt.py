"""Process settings for real-time runs: SCHED_FIFO, locked memory and the CPU latency request,
and their undoing."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hil.runtime import rt
from hil.runtime.rt import CPU_LATENCY_DEVICE, cpu_latency_in_force, cpu_latency_request, realtime

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduler")


@linux
def test_priority_zero_keeps_the_normal_scheduler():
    before = os.sched_getscheduler(0)
    with realtime(0, lock_memory=False) as what:
        assert str(what) == "normal" and not what.fifo and not what.refused
        assert what.cpu_latency_us is None and not what.idle_polls
        assert os.sched_getscheduler(0) == before


def _fifo_allowed() -> bool:
    """Whether this process may switch to SCHED_FIFO (root, or an rtprio limit)."""
    if not sys.platform.startswith("linux"):
        return False
    out = subprocess.run([sys.executable, "-c", "import os\ntry:\n os.sched_setscheduler(0, "
                          "os.SCHED_FIFO, os.sched_param(1)); print(1)\nexcept OSError: "
                          "print(0)"], capture_output=True, text=True)
    return out.stdout.strip() == "1"


FIFO_ALLOWED = _fifo_allowed()
needs_fifo = pytest.mark.skipif(not FIFO_ALLOWED, reason="SCHED_FIFO not allowed here (no "
                                "root, no rtprio limit): the refusal is tested instead")


def _refuse_fifo(monkeypatch) -> None:
    """The OS's answer to an unprivileged process: SCHED_FIFO is EPERM (the normal scheduler
    stays allowed)."""
    real = rt.os.sched_setscheduler

    def setscheduler(pid, policy, param):
        if policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")
        return real(pid, policy, param)

    monkeypatch.setattr(rt.os, "sched_setscheduler", setscheduler)


@needs_fifo
@linux
def test_fifo_is_in_force_inside_and_undone_after():
    with realtime(30, lock_memory=False) as what:
        policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        assert what.fifo and str(what).startswith("SCHED_FIFO 30") and not what.refused
        assert policy == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 30
        # A child (the recording's writer) starts under the normal scheduler.
        out = subprocess.run([sys.executable, "-c", "import os; print(os."
                              "sched_getscheduler(0))"], capture_output=True, text=True)
        assert int(out.stdout) == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@linux
def test_a_refused_fifo_is_named_and_the_run_goes_on_normally(monkeypatch):
    _refuse_fifo(monkeypatch)
    with realtime(30, lock_memory=False) as what:
        assert not what.fifo and what.refused
        assert str(what) == "normal (SCHED_FIFO refused: Operation not permitted)", str(what)
        assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@linux
def test_memory_lock_is_reported_and_released():
    with realtime(0, lock_memory=True) as what:
        locked = "memory locked" in str(what)
        assert locked == what.memory_locked
        assert locked or "memory not locked" in str(what)
        vmlck = _vm_locked_kb()
        assert (vmlck > 0) == locked
    assert _vm_locked_kb() == 0


def _vm_locked_kb() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0


def _latency_request_allowed() -> bool:
    return os.access(CPU_LATENCY_DEVICE, os.W_OK) and cpu_latency_in_force() is not None


needs_latency_device = pytest.mark.skipif(
    not sys.platform.startswith("linux") or not _latency_request_allowed(),
    reason=f"needs write access to {CPU_LATENCY_DEVICE} (root)")


@needs_latency_device
def test_the_cpu_latency_request_holds_inside_and_is_dropped_after():
    before = cpu_latency_in_force()
    with realtime(0, lock_memory=False, cpu_latency_us=0) as what:
        assert what.cpu_latency_us == 0 and str(what) == "normal, CPU latency 0 µs"
        assert what.idle_polls and not what.refused
        assert cpu_latency_in_force() == 0  # the kernel keeps to it while we hold it
    assert cpu_latency_in_force() == before


@linux
def test_a_refused_cpu_latency_request_is_named(monkeypatch, tmp_path):
    denied = tmp_path / "cpu_dma_latency"
    denied.write_bytes(b"")
    denied.chmod(0o400)  # read-only: what a non-root user meets
    real = rt.cpu_latency_request
    monkeypatch.setattr(rt, "cpu_latency_request", lambda us: real(
        us, str(denied if os.geteuid() else tmp_path / "absent")))
    with realtime(0, lock_memory=False, cpu_latency_us=0) as what:
        assert what.refused and not what.idle_polls and what.cpu_latency_us is None
        assert "CPU latency request refused" in str(what)


@needs_latency_device
def test_a_latency_request_above_zero_is_held_but_idle_cpus_may_still_halt():
    # Another process (an emulator still exiting) may hold a request: the kernel keeps to
    # the smallest.
    before = cpu_latency_in_force()
    with realtime(0, lock_memory=False, cpu_latency_us=20) as what:
        assert what.cpu_latency_us == 20 and not what.idle_polls
        assert cpu_latency_in_force() == min(before, 20)
    assert cpu_latency_in_force() == before


@needs_latency_device
def test_a_killed_process_drops_its_latency_request():
    """The request lives in an open file: SIGKILL closes it, so nothing is left behind."""
    before = cpu_latency_in_force()
    child = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                              "from hil.runtime.rt import realtime\n"
                              "with realtime(0, False, 0) as w:\n"
                              "    print(w.cpu_latency_us, flush=True); time.sleep(60)"],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "0"
        assert cpu_latency_in_force() == 0
    finally:
        child.kill()
        child.wait()
    assert cpu_latency_in_force() == before


def test_a_latency_device_that_cannot_be_opened_is_a_named_refusal(tmp_path):
    fd, what = cpu_latency_request(0, str(tmp_path / "no-such-device"))
    assert fd is None
    assert what == "CPU latency request refused (No such file or directory)"
