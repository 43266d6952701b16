"""Helpers of the host-runtime tests (tests/test_runtime*.py): the CLI in-process under a
deadline, in-process runs against the fake device, the device's safe state afterwards, child
processes that are always reaped, and what a recording says.

Not a test module (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

from hil.build import load_config
from hil.cli import main
from hil.recording import open_recording
from hil.runtime.backends import open_backend
from hil.runtime.runner import Runner, RunResult
from trms_link.codec import TO_HOST, Deframer, DeviceState, Sample, Status

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")

ACKED = "commanded 0 V and DISARM; the device acknowledged"
"""``RunResult.safe_stop`` (and the ``safe_stop`` event) when the device confirmed the stop."""

# A free-running device ticks on the wall clock and trips its watchdog (20 ms by default) when
# the host is descheduled that long; a longer stall is also a run of "consecutive samples
# lost" (50 by default). On a loaded 2-core machine both happen (observed here: real-time
# dry-runs ending at 20 ms and 54-tick host stalls while other test suites ran). Real-time
# runs whose subject is neither give the device a watchdog (and, where the subject is not
# sample loss either, a lost-sample limit) that no scheduler hiccup reaches. No test using
# them expects the outcome they prevent.
WATCHDOG_SLACK = ("runtime.watchdog_ms=500",)
LOSS_SLACK = ("runtime.max_consecutive_lost_samples=500",)
# A lockstep device in another process (QEMU emulating the Cortex-M4F, the C host build) waits
# for the host and the host for it: a stall of either one on a loaded machine is silence on
# the link, and the host's link timeout (100 ms) ends the run. Observed: a clean-clone CI run
# whose 20 s lockstep run on QEMU lost its link after 19 023 ticks (about 2 ms a round trip
# there, so 50 round trips' worth of stall). Lockstep runs through another process whose
# subject is neither the watchdog nor the link timeout give both the same slack.
STALL_SLACK = (*WATCHDOG_SLACK, "runtime.link_timeout_ms=500")

TRACKING_TARGETS = (((15.0, 30.0), 1.0), ((50.0, 60.0), 0.5))
"""The paper_sim1 tracking targets: ((from_s, to_s), bound in degrees) that the largest yaw and
pitch error over each window must stay below. ``hil dry-run`` meets them (test_runtime); a
device in its place must meet them too."""


def rt_privileges() -> bool:
    """Whether this machine lets a process use SCHED_FIFO, lock its memory and hold the CPU
    latency request (root, as in this project's CI): tests of the settings in force need it;
    the refusals are tested apart (tests/test_rt.py)."""
    from hil.runtime.rt import CPU_LATENCY_DEVICE, cpu_latency_in_force

    if not sys.platform.startswith("linux") or not os.access(CPU_LATENCY_DEVICE, os.W_OK) \
            or cpu_latency_in_force() is None:
        return False
    out = subprocess.run([sys.executable, "-c", "import os\ntry:\n os.sched_setscheduler(0, "
                          "os.SCHED_FIFO, os.sched_param(1)); print(1)\nexcept OSError: "
                          "print(0)"], capture_output=True, text=True)
    return out.stdout.strip() == "1"


def sets(*overrides: str) -> list[str]:
    """``--set A --set B ...``"""
    return [arg for o in overrides for arg in ("--set", o)]


def ran_to_the_end(n: int, ticks: int, max_lost: int = 50) -> bool:
    """A free-run run that reached its end recorded ``n`` ticks of ``ticks``: it stops at the
    first sample numbered ``ticks`` or later, so the last ticks before it may have been
    skipped (a burst after a stall, a lost sample) — never more than the lost-sample limit
    (runtime.max_consecutive_lost_samples), which is checked first."""
    return ticks - max_lost <= n <= ticks


class Hang(BaseException):
    """Raised by :func:`deadline`: a BaseException, so the runner's ``except Exception``
    cannot swallow it (its ``finally`` still stops the device)."""


@contextlib.contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Fail with :class:`Hang` if the block is still running after ``seconds`` (SIGALRM)."""

    def expire(signum, frame):
        raise Hang(f"still running after {seconds:g} s: hung")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def cli(*args: str, timeout_s: float = 120.0) -> tuple[int, str, str]:
    """``hil ARGS`` in this process: ``(exit code, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    with deadline(timeout_s), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


class InProcessRun:
    """A Runner against an ``inproc://`` backend, with every byte the device sent kept.

    Attributes after :meth:`run`: ``result`` (RunResult), ``device`` (the FakeDevice or
    DeviceCore), ``core`` (its DeviceCore), ``received`` (all messages the device sent, in
    order, decoded by a plain deframer), ``tick_times`` (monotonic time of each on_tick).
    """

    def __init__(self, url: str, overrides: list[str] | tuple[str, ...] = (), duration_s=2.0):
        self.cfg = load_config(SIM1, [f"scenario.duration_s={duration_s}", *overrides])
        self.backend = open_backend(url, self.cfg)
        self.transport = self.backend.transport
        self.device = self.transport.device
        self.core = getattr(self.device, "core", self.device)
        self._deframer = Deframer(TO_HOST)
        self.received: list = []
        self.tick_times: list[float] = []
        read = self.transport.read

        def tapped_read(timeout_s: float, wake_s: float | None = None) -> bytes:
            data = read(timeout_s, wake_s)
            self.received += self._deframer.feed(data)
            return data

        self.transport.read = tapped_read
        self.runner = Runner(self.cfg, self.transport, on_tick=self._on_tick)

    def _on_tick(self, k, pipe, sample, timing, counters) -> None:
        self.tick_times.append(time.monotonic())

    def on_tick_k(self, k_at: int, action: Callable[[], None]) -> None:
        """Call ``action()`` once, inside the pipeline's computation of the first tick from
        ``k_at`` on (a free-run host may skip tick ``k_at`` itself); ``fired_at`` is that
        tick."""
        tick = self.runner.pipe.tick
        self.fired_at = None

        def wrapped(k, *args, **kwargs):
            if k >= k_at and self.fired_at is None:
                self.fired_at = k
                action()
            return tick(k, *args, **kwargs)

        self.runner.pipe.tick = wrapped

    def run(self, timeout_s: float = 30.0) -> RunResult:
        with deadline(timeout_s):
            self.result = self.runner.run()
        return self.result

    def armed_samples(self) -> list[Sample]:
        return [m for m in self.received if type(m) is Sample and m.status & Status.ARMED]

    def next_tick(self) -> Sample | None:
        """Run the device's next tick (the stop takes effect at a tick boundary); its SAMPLE,
        or None if the device has nothing due (no session, or hung)."""
        due = self.device.next_deadline_us()
        if due is None:
            return None
        samples = [m for m in Deframer(TO_HOST).feed(self.device.poll(due)) if type(m) is Sample]
        return samples[-1] if samples else None


def assert_device_safe(run: InProcessRun) -> None:
    """The device is disarmed and drives 0 V, from the next tick on at the latest."""
    assert run.core.state is not DeviceState.ARMED, run.core.state
    sample = run.next_tick()
    if sample is not None:
        assert not sample.status & Status.ARMED, f"status 0x{sample.status:x}"
        assert (sample.u_tail_mv, sample.u_main_mv) == (0, 0)
    assert run.core.outputs_mv == (0, 0)


def events(path: Path | str) -> list[tuple[str, str]]:
    """``(name, message)`` of every event of a complete recording (a truncated one fails)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # TruncatedRecordingWarning: not finalised
        rec = open_recording(path)
    assert not rec.truncated
    return [(e.name, e.message) for e in rec.events]


def safe_stops(path: Path | str) -> list[str]:
    return [message for name, message in events(path) if name == "safe_stop"]


def faults(path: Path | str) -> list[str]:
    return [message for name, message in events(path) if name == "fault"]


class Child:
    """A ``python -m hil ...`` child in its own session (so signals to its group reach only
    its tree), always reaped."""

    def __init__(self, *args: str, cwd: Path | str | None = None):
        self.args = args
        self.proc = subprocess.Popen([sys.executable, "-m", "hil", *args], cwd=cwd or ROOT,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)

    def first_line(self, timeout_s: float = 15.0) -> str:
        import select

        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            self.kill()
            raise AssertionError(f"hil {' '.join(self.args)} printed nothing in {timeout_s} s")
        line = self.proc.stdout.readline().strip()
        if not line:
            _, err = self.proc.communicate(timeout=5)
            raise AssertionError(f"hil {' '.join(self.args)} exited: {err}")
        return line

    def wait(self, timeout_s: float) -> tuple[int, str, str]:
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"hil {' '.join(self.args)} still running after "
                                 f"{timeout_s} s") from None
        return self.proc.returncode, out, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            self.proc.communicate(timeout=5)


def wait_for_recorded_ticks(path: Path, child: Child, timeout_s: float = 20.0) -> None:
    """Wait until the run records ticks: the file grew past its header (the writer writes a
    chunk at least once a second), i.e. the run is in its running phase."""
    end = time.monotonic() + timeout_s
    first = None
    while time.monotonic() < end:
        if child.proc.poll() is not None:
            _, err = child.proc.communicate()
            raise AssertionError(f"the run ended before it was signalled: {err}")
        size = path.stat().st_size if path.exists() else 0
        if size and first is None:
            first = size
        elif first is not None and size > first:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} recorded no ticks within {timeout_s} s")
