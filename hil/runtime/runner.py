"""The run loop: session lifecycle, the per-tick path, and the safe state on every way out.

Lifecycle (``Runner.phase``)::

    connect -> handshake -> configure -> arm -> running -> stopping -> done
                                   \\____________\\__________\\-> fault (after stopping)

Per tick, paced by the device's sample stream (the device owns the tick):

    wait for bytes (select) -> deframe -> newest SAMPLE k -> estimate -> control
    -> soft limits -> COMMAND k out -> bookkeeping into a fixed block -> stuck-sensor check

Older samples found in the same read are skipped and counted as missed (never burst). The
link timeout and the bad-frame rate are checked by the clock on every pass, with or without a
sample. Nothing in the tick blocks except the wait for the next sample, allocates beyond
small tuples, writes to a terminal or touches the disk: recording hands packed bytes to
another process, and a full block of bookkeeping (1024 ticks) is folded into the run's
metrics after that tick's command is out, so memory stays bounded whatever the duration.

On every way out — normal end, a fault bit, a soft limit, too many lost samples or bad
frames, link loss, an exception, Ctrl-C, SIGTERM — ``_safe_stop`` commands 0 V and DISARMs
while the link is still open, then closes it. The device's watchdog is the second line: if the
host dies outright the outputs go to 0 V within the watchdog time.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil import build
from hil.config import Config
from hil.errors import RunError
from hil.pipeline import ControlPipeline
from hil.report import TRACE_COLUMNS, LatencyHistogram, RunMetrics
from hil.runtime.rt import cpu_latency_setting, quiet_gc, realtime, set_timer_slack_ns
from hil.runtime.session import DeviceSession, fault_text
from hil.runtime.transport import LinkLost
from hil.safety import SafetyLimits
from trms_link.codec import Sample, Status, seq_diff
from trms_link.host import LinkState

__all__ = ["Runner", "RunResult", "Interrupted", "BLOCK_TICKS", "clock_ns"]

WAKE_MARGIN_S = 0.0003
"""A free-run host sleeps until this long before the next sample is due, then polls (s),
where idle CPUs may halt; where they poll (the CPU latency request) it just sleeps."""

BLOCK_TICKS = 1024
"""Ticks of bookkeeping the loop holds before it folds them into the run's metrics and
timing histograms: the loop's memory is this block, whatever the run's length."""

CHECK_EVERY_S = 1.0
"""How often the loop checks the link's bad-frame rate, by the clock (s)."""
CHECK_EVERY_NS = round(CHECK_EVERY_S * 1e9)

clock_ns = time.monotonic_ns
"""The loop's one clock (ns): arrival and compute times, the link timeout, the checks. The
recording's host times (``TickLogger.runner_hook``) count from it too."""

MAX_EVENTS = 10_000
"""Events kept in the result (the recording gets every one)."""

# Plain ints: an IntFlag operation costs a microsecond in the per-tick path.
_ARMED, _FAULT, _STALE = int(Status.ARMED), int(Status.FAULT), int(Status.STALE)
_SENSOR_RANGE = int(Status.SENSOR_RANGE)
_ATTENTION = _STALE | _SENSOR_RANGE


class Interrupted(RunError):
    """Ctrl-C or SIGTERM: stopped safely on request."""

    exit_code = 130


@dataclass
class RunResult:
    """What a run leaves: its metrics and timing (accumulated as it ran, in bounded memory),
    counters, events, and how it ended. Every tick is in the recording."""

    metrics: RunMetrics
    lateness_us: LatencyHistogram = field(default_factory=LatencyHistogram)
    compute_us: LatencyHistogram = field(default_factory=LatencyHistogram)
    ticks: int = 0
    """Ticks the run reached (the last sample's tick + 1; skipped ticks included)."""
    missed_ticks: int = 0
    stale_commands: int = 0
    device_slips: int = 0
    device_slip_us: int = 0
    samples_lost: int = 0
    link: dict = field(default_factory=dict)
    device: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    events_dropped: int = 0
    failure: RunError | None = None
    phase: str = "done"
    safe_stop: str = ""
    scheduling: str = "normal"

    def report(self, scenario: str) -> dict:
        rep = self.metrics.report(scenario)
        late, comp = self.lateness_us, self.compute_us
        rep["timing"] = {
            "lateness_us_p50": late.percentile(50), "lateness_us_p99": late.percentile(99),
            "lateness_us_p999": late.percentile(99.9),
            "compute_us_p50": comp.percentile(50), "compute_us_p99": comp.percentile(99),
            "missed_ticks": self.missed_ticks, "stale_commands": self.stale_commands,
            "device_slips": self.device_slips,
            "device_slip_ms": round(self.device_slip_us / 1000, 1),
            "scheduling": self.scheduling,
        }
        rep["link"] = dict(self.link)
        if self.failure is not None:
            rep["failed"] = str(self.failure)
        rep["phase"] = self.phase
        rep["safe_stop"] = self.safe_stop
        return rep


class Runner:
    """One run of ``cfg`` against a device behind ``transport``.

    Parameters
    ----------
    cfg : Config
        The resolved config; ``runtime.*`` keys set the link timeout, watchdog and limits.
    transport : SerialTransport or DeviceTransport
        An open byte pipe to the device.
    windows : list of (float, float)
        The report's extra windows (s); the metrics accumulate as the run goes.
    on_tick : callable, optional
        ``on_tick(k, pipeline, sample, timing, counters)`` after each tick's command went out
        (recording). ``timing`` is ``(t_rx_ns, compute_ns, lateness_ns, missed_ticks,
        stale_commands)`` (the last two running totals), ``counters`` is ``(frames,
        bad_frames, samples_lost)``.
    on_event : callable, optional
        ``on_event(level, name, message)`` for state changes, warnings and faults. Called
        from the loop: it must not block (queue the message; ``hil.commands.running`` prints
        from another thread).
    session_id : int
        The session's id (random in production; fixed in tests for reproducible bytes).
    clear_faults : bool
        ARM with clear_faults: re-arm a device whose watchdog (or another fault) latched in
        an earlier run. Never automatic: the user asks for it (``hil run --clear-faults``).

    ``live`` is ``[k, yaw error rad, pitch error rad, largest lateness µs since it was last
    reset]``, updated every tick for a progress line that another thread prints.
    """

    def __init__(self, cfg: Config, transport, *, windows=(), on_tick: Callable | None = None,
                 on_event: Callable | None = None, session_id: int = 1,
                 clear_faults: bool = False):
        self.cfg = cfg
        self.transport = transport
        self.on_tick = on_tick
        self.on_event = on_event
        rt = cfg["runtime"]
        self.link = DeviceSession(transport, session_id, rt["handshake_timeout_ms"] / 1000.0,
                                  self._event)
        self.session = self.link.host
        self.pipe = ControlPipeline(cfg)
        self.limits = SafetyLimits(cfg)
        self.monitor = build.monitor(cfg)  # the stuck-sensor check (docs/monitor.md), or None
        self.link_timeout_s = rt["link_timeout_ms"] / 1000.0
        self.watchdog_us = int(rt["watchdog_ms"] * 1000)
        self.max_lost = rt["max_consecutive_lost_samples"]
        self.max_bad_fraction = rt["max_bad_frame_fraction"]
        self.warn_bad_fraction = rt["warn_bad_frame_fraction"]
        self.clear_faults = clear_faults
        self.phase = "connect"
        self.live = [0, 0.0, 0.0, 0.0]
        self.result = RunResult(RunMetrics(cfg["scenario.rate_hz"], list(windows),
                                           cfg["plant.input_limit_v"]))
        self._ended_in: str | None = None
        self._spin_before_sample = True
        self._lockstep = False

    # --- events ----------------------------------------------------------------------------

    def _event(self, level: str, name: str, message: str) -> None:
        res = self.result
        if len(res.events) < MAX_EVENTS:
            res.events.append((time.time_ns(), level, name, message))
        else:
            res.events_dropped += 1
        if self.on_event is not None:
            self.on_event(level, name, message)

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        self._event("info", "phase", phase)

    # --- the session -----------------------------------------------------------------------

    def _open(self) -> None:
        link = self.link
        self._set_phase("handshake")
        self.result.device = link.open()
        self._set_phase("configure")
        rate = self.cfg["scenario.rate_hz"]
        period_us = int(round(1e6 / rate))
        limit_mv = int(round(self.cfg["plant.input_limit_v"] * 1000))
        link.configure(period_us, self.watchdog_us, limit_mv,
                       asked_by=f"scenario.rate_hz = {rate:g}")
        # Scale factors travel once, in the config report: the device is the authority.
        self.pipe.rig = link.adopt_scales(self.pipe.rig)
        self.result.device = link.device
        self._lockstep = link.lockstep

    def _arm(self) -> None:
        self._set_phase("arm")
        self.link.arm(clear_faults=self.clear_faults)

    def _safe_stop(self) -> None:
        """0 V and DISARM while the link is open, then close it. Never raises; once only."""
        if not self.link.stopped:
            self.phase = "stopping"
        self.result.safe_stop = self.link.safe_stop()

    # --- the loop --------------------------------------------------------------------------

    def run(self) -> RunResult:
        """Run the scenario; returns the result (``result.failure`` set if it failed)."""
        set_timer_slack_ns(1)
        try:
            # Collect before ARM: a full collection (tens of ms on a loaded machine) right
            # after it would outlast the device's watchdog before the first command.
            with quiet_gc():
                self._open()
                # Real-time scheduling and locked memory before ARM: locking the memory
                # takes about 50 ms, more than a 20 ms device watchdog allows once armed.
                # The safe stop runs before they are undone, for the same reason.
                with self._scheduling():
                    try:
                        self._arm()
                        self._set_phase("running")
                        self._loop(self.cfg.ticks)
                    finally:
                        self._ended_in = self.phase  # what a failure message names
                        self._safe_stop()
            self.result.phase = "done"
        except KeyboardInterrupt as exc:
            self.result.failure = Interrupted(f"interrupted ({exc or 'Ctrl-C'}) at phase "
                                              f"{self._ended_in or self.phase}; motors "
                                              "commanded to 0 V")
            self.result.phase = "interrupted"
        except RunError as exc:
            self.result.failure = exc
            self.result.phase = "fault"
        except Exception as exc:  # a bug: still leave the rig safe, then report it
            phase = self._ended_in or self.phase
            self.result.failure = RunError(f"internal error at phase {phase}: "
                                           f"{type(exc).__name__}: {exc}")
            self.result.failure.__cause__ = exc
            self.result.phase = "fault"
        finally:
            self._safe_stop()
        if self.result.failure is not None:
            self._event("error", "fault", str(self.result.failure))
        self._finish_counters()
        return self.result

    @contextlib.contextmanager
    def _scheduling(self):
        """SCHED_FIFO and locked memory for the loop when the device keeps real time.

        A lockstep device's time is virtual: nothing is late, and a loop at real-time
        priority would only take the CPU from the recording's writer.
        """
        live = not self._lockstep
        priority = self.cfg["runtime.rt_priority"] if live else 0
        with realtime(priority, live and self.cfg["runtime.lock_memory"],
                      cpu_latency_setting(self.cfg["runtime.cpu_latency_us"])) as what:
            self.result.scheduling = str(what)
            # Idle CPUs that poll wake a sleeping loop at once; a loop that spun before each
            # sample instead would keep the kernel worker that delivers a tty's bytes off
            # its CPU (it runs under the normal scheduler).
            self._spin_before_sample = not what.idle_polls
            if what.refused:
                self._event("warning", "scheduling", str(what))
            yield

    def _finish_counters(self) -> None:
        c = self.session.counters
        self.result.samples_lost = self.session.samples_lost
        self.result.link = {"frames": c.frames, "bad_frames": c.damaged, "cobs": c.cobs,
                            "length": c.length, "crc": c.crc, "overflow": c.overflow,
                            "unknown_types": c.unknown,
                            "samples_lost": self.session.samples_lost,
                            "samples_out_of_order": self.session.samples_out_of_order}

    def _check_link(self, marks: list[int]) -> None:
        """Once a second, by the clock: the damaged frames of the last second against the
        limits, and a first unknown message type (a device of a newer minor version, §11:
        counted apart, warned about once, never an abort)."""
        c = self.session.counters
        frames, damaged, unknown = c.frames, c.damaged, c.unknown
        d_frames, d_damaged = frames - marks[0], damaged - marks[1]
        total = d_frames + d_damaged + (unknown - marks[2])
        if unknown and not marks[3]:
            marks[3] = 1
            self._event("warning", "unknown_types", (
                f"the device sends message types this host does not know ({unknown} frames "
                "so far): a device of a newer protocol minor version? They are ignored "
                "(link.unknown_types)"))
        marks[0], marks[1], marks[2] = frames, damaged, unknown
        if total and d_damaged / total > self.max_bad_fraction:
            raise RunError(f"{d_damaged} of {total} frames bad in the last second (limit "
                           f"runtime.max_bad_frame_fraction = {self.max_bad_fraction:g})")
        if total and d_damaged / total > self.warn_bad_fraction:
            self._event("warning", "link", f"{d_damaged} of {total} frames bad in the last "
                        "second")

    def _fold(self, block: np.ndarray, late: np.ndarray, comp: np.ndarray, n: int) -> None:
        res = self.result
        res.metrics.add(block[:n])
        res.lateness_us.add(late[:n])
        res.compute_us.add(comp[:n])

    def _loop(self, ticks: int) -> None:
        block = np.zeros((BLOCK_TICKS, len(TRACE_COLUMNS)))
        late_blk, comp_blk = np.zeros(BLOCK_TICKS), np.zeros(BLOCK_TICKS)
        monitor = self.monitor
        at = _Pass(clock_ns(), self.link_timeout_s, self.cfg.sample_time_s,
                   monitor.initial_state() if monitor is not None else None)
        try:
            self._ticks(ticks, at, block, late_blk, comp_blk)
        finally:
            self._fold(block, late_blk, comp_blk, at.rows)

    def _ticks(self, ticks: int, at: _Pass, block: np.ndarray, late_blk: np.ndarray,
               comp_blk: np.ndarray) -> None:
        """The loop: receive, number, command, then everything that can wait until the
        command is out (timing, bookkeeping, the checks that end a run)."""
        read, write, command = self.transport.read, self.transport.write, self.session.command
        pipe, link, res, on_tick = self.pipe, self.link, self.result, self.on_tick
        receive, number, account, book = self._receive, self._number, self._account, self._book
        guard = self.limits.guard
        plausible = self.monitor.update if self.monitor is not None else None
        timeout_s = self.link_timeout_s
        lockstep = self._lockstep
        clock = clock_ns
        while True:
            data = read(timeout_s, at.wake)
            t_rx = clock()
            sample = receive(data, at) if data else None
            if t_rx >= at.next_check_ns:
                at.next_check_ns = t_rx + CHECK_EVERY_NS
                self._check_link(at.marks)
            if sample is None:
                # Checked on every pass: a stream of bytes without a valid armed sample (bad
                # frames, other messages, unarmed samples) times out as silence does.
                if t_rx - at.last_rx_ns > at.timeout_ns:
                    what = "armed sample" if at.heard else "sample"
                    raise LinkLost(f"no {what} for {timeout_s * 1000:.0f} ms "
                                   f"(runtime.link_timeout_ms): the link is lost")
                continue
            at.last_rx_ns = t_rx
            at.heard = False
            k = number(sample, at)
            if k < 0:
                continue  # not newer than the last sample
            if k >= ticks:
                return
            if sample.status & _ATTENTION:
                self._check_status(sample, k)
            pipe.tick(k, (sample.enc_yaw, sample.enc_pitch, sample.tacho_tail,
                          sample.tacho_main), (sample.u_tail_mv, sample.u_main_mv),
                      advance=False)
            reason = guard(pipe)  # the soft limits before the write: 0 V on a crossing
            mv_tail, mv_main = pipe.mv
            write(command(sample.seq, mv_tail, mv_main))
            link.last_ref = sample.seq
            t_done = clock()
            # The command is out. While the device works: the controller's state advance and
            # the estimator's prediction for the next sample (the arithmetic of a plain tick),
            # then the timing, the bookkeeping and the checks that end a run.
            pipe.prepare()
            late_ns = 0 if lockstep else account(sample, t_rx, at)
            book(k, at, block, late_blk, comp_blk, late_ns, t_done - t_rx)
            if on_tick is not None:
                c = self.session.counters
                on_tick(k, pipe, sample, (t_rx, t_done - t_rx, late_ns, res.missed_ticks,
                                          res.stale_commands),
                        (c.frames, c.damaged, self.session.samples_lost))
            if reason is not None:
                raise RunError(f"limit exceeded at t = {k * pipe.Ts:.3f} s: {reason}; this "
                               "tick commanded 0 V")
            if plausible is not None:
                why = plausible(at.monitor, k, pipe.si, pipe.u_eff, pipe.x_hat, at.missed + 1)
                if why is not None:
                    raise RunError(f"sensor fault at t = {k * pipe.Ts:.3f} s: {why}")

    # --- the steps of a tick ---------------------------------------------------------------

    def _receive(self, data: bytes, at: _Pass) -> Sample | None:
        """Deframe ``data``; the newest armed sample in it, or ``None``. Raises on a fault,
        a lost link or a device that disarmed on its own."""
        at.heard = True
        s = self.session
        msgs = s.feed(data)
        state = s.state
        if state is not LinkState.ARMED:
            if state is LinkState.FAULTED:
                raise RunError(f"device fault: {fault_text(s)}")
            if state is LinkState.LOST:
                raise LinkLost(f"device lost: {s.reason}")
        sample = None
        for m in msgs:
            if type(m) is Sample:
                sample = m
        if sample is None or sample.status & _ARMED:
            return sample
        if sample.status & _FAULT:
            raise RunError(f"device fault: {fault_text(s, sample.status)}")
        if at.last_k >= 0:  # newer than an armed sample: the device disarmed
            raise RunError(
                f"lost arm: the device sent an unarmed sample (status 0x{sample.status:04x}, "
                f"no fault bit) after {at.last_k + 1} armed ticks; it stopped driving the "
                "motors on its own (a reset of its output stage, a DISARM from elsewhere, or "
                "its firmware)")
        return None  # sent before the ARM took effect

    def _number(self, sample: Sample, at: _Pass) -> int:
        """The tick of ``sample`` (the first armed sample is tick 0; the sequence numbers
        count on from there), or -1 for one not newer than the last. Ticks skipped on the way
        are counted as missed (``at.missed``); too many in a row end the run."""
        last_k = at.last_k
        if last_k < 0:
            k = 0
        else:
            k = last_k + seq_diff(sample.seq, at.last_seq)
            if k <= last_k:
                return -1
        at.last_seq = sample.seq
        at.missed = missed = (k - last_k - 1) if last_k >= 0 else 0
        if missed:
            self.result.missed_ticks += missed
            if missed > self.max_lost:
                raise RunError(f"{missed} consecutive samples lost (limit "
                               f"runtime.max_consecutive_lost_samples = {self.max_lost})")
        return k

    def _check_status(self, sample: Sample, k: int) -> None:
        """The sample's status bits that need attention: a stale command is counted, a
        clamped reading ends the run before it is used."""
        status = sample.status
        if status & _STALE:
            self.result.stale_commands += 1
        if status & _SENSOR_RANGE:
            raise RunError(f"sensor out of range at t = {k * self.pipe.Ts:.3f} s (the device "
                           f"clamped a reading: encoders {sample.enc_yaw}, {sample.enc_pitch}, "
                           f"tachos {sample.tacho_tail}, {sample.tacho_main} counts)")

    def _account(self, sample: Sample, t_rx: int, at: _Pass) -> int:
        """This sample's lateness (ns): its arrival delay relative to the best one seen,
        the device's clock aligned. Counts the device's own clock slips, and sets when the
        next sample is due (``at.wake``). Not for a lockstep device: its clock is virtual, so
        nothing is late."""
        res = self.result
        t_us = sample.t_us
        if not at.missed and at.last_t_us is not None and t_us - at.last_t_us > at.period_us:
            # The device's clock slipped (an emulator scheduled late ticks once, late,
            # instead of bursting): its lateness, not the host's.
            res.device_slips += 1
            res.device_slip_us += t_us - at.last_t_us - at.period_us
        at.last_t_us = t_us
        offset = t_rx - t_us * 1000
        if at.min_offset is None or offset < at.min_offset:
            at.min_offset = offset
        if self._spin_before_sample:  # the next sample leaves the device a period after this
            at.wake = (t_us * 1000 + at.period_ns + at.min_offset - clock_ns()) / 1e9 \
                - WAKE_MARGIN_S
        return offset - at.min_offset

    def _book(self, k: int, at: _Pass, block: np.ndarray, late_blk: np.ndarray,
              comp_blk: np.ndarray, late_ns: int, compute_ns: int) -> None:
        """The tick's row of the block (the report's metrics and timing), the progress line's
        numbers, how far the run got; a full block is folded into the run's metrics."""
        pipe, live = self.pipe, self.live
        i = at.rows
        block[i] = pipe.trace_row(k, pipe.si)
        late_us = late_ns / 1000.0
        late_blk[i] = late_us
        comp_blk[i] = compute_ns / 1000.0
        at.rows = i + 1
        at.last_k = k
        self.result.ticks = k + 1
        ref, si = pipe.ref, pipe.si
        live[0], live[1], live[2] = k, ref[0] - si[0], ref[1] - si[1]
        if late_us > live[3]:
            live[3] = late_us
        if i + 1 == BLOCK_TICKS:
            self._fold(block, late_blk, comp_blk, BLOCK_TICKS)
            at.rows = 0


class _Pass:
    """What the loop carries from one tick to the next, in one record."""

    __slots__ = ("last_k", "last_seq", "missed", "rows", "last_rx_ns", "timeout_ns", "heard",
                 "next_check_ns", "marks", "min_offset", "last_t_us", "wake", "period_ns",
                 "period_us", "monitor")

    def __init__(self, now_ns: int, timeout_s: float, period_s: float, monitor_state):
        self.last_k = -1           # the last tick answered (-1: none yet)
        self.last_seq = 0          # its sample's sequence number
        self.missed = 0            # ticks skipped before this one
        self.rows = 0              # rows of the block filled (a run that ends folds them)
        self.last_rx_ns = now_ns   # when the last armed sample arrived (the link timeout)
        self.timeout_ns = round(timeout_s * 1e9)
        self.heard = False         # bytes since the last armed sample (the timeout's message)
        self.next_check_ns = now_ns + CHECK_EVERY_NS
        self.marks = [0, 0, 0, 0]  # frames, damaged, unknown at the last check; warned once
        self.min_offset: int | None = None  # the best arrival offset seen (ns)
        self.last_t_us: int | None = None   # the last sample's device time
        self.wake: float | None = None      # free-run: when the next sample is due (s)
        self.period_ns = round(period_s * 1e9)  # a device's ticks are this far apart
        self.period_us = round(period_s * 1e6)  # unless its clock slips
        self.monitor = monitor_state  # the stuck-sensor monitor's state, or None
