"""The run loop: session lifecycle, the per-tick path, and the safe state on every way out.

Lifecycle (``Runner.phase``)::

    connect -> handshake -> configure -> arm -> running -> stopping -> done
                                   \\____________\\__________\\-> fault (after stopping)

Per tick, paced by the device's sample stream (the device owns the tick):

    wait for bytes (select) -> deframe -> newest SAMPLE k -> estimate -> control
    -> COMMAND k out -> bookkeeping into preallocated arrays

Older samples found in the same read are skipped and counted as missed (never burst).
Nothing in the tick blocks except the wait for the next sample, allocates beyond small
tuples, or touches the disk; recording hands packed bytes to another process.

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

from drivers.codec import Ack, Mode, Sample, Status, seq_diff
from drivers.host import HostSession, LinkState
from hil.config import Config
from hil.errors import RunError
from hil.pipeline import ControlPipeline
from hil.report import RunTrace, make_report
from hil.runtime.rt import cpu_latency_setting, quiet_gc, realtime, set_timer_slack_ns
from hil.runtime.transport import LinkLost
from hil.sensors import SensorScales, mv_to_volts
from hil.simulate import SafetyLimits

__all__ = ["Runner", "RunResult", "Interrupted"]

WAKE_MARGIN_S = 0.0003
"""A free-run host sleeps until this long before the next sample is due, then polls (s),
where idle CPUs may halt; where they poll (the CPU latency request) it just sleeps."""

# Plain ints: an IntFlag operation costs a microsecond in the per-tick path.
_ARMED, _FAULT, _STALE = int(Status.ARMED), int(Status.FAULT), int(Status.STALE)
_SENSOR_RANGE = int(Status.SENSOR_RANGE)


class Interrupted(RunError):
    """Ctrl-C or SIGTERM: stopped safely on request."""

    exit_code = 130


@dataclass
class RunResult:
    """What a run leaves: the trace, timing arrays, counters, events, and how it ended."""

    trace: RunTrace
    lateness_us: np.ndarray
    compute_us: np.ndarray
    missed_ticks: int = 0
    stale_commands: int = 0
    device_slips: int = 0
    device_slip_us: int = 0
    samples_lost: int = 0
    link: dict = field(default_factory=dict)
    device: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    failure: RunError | None = None
    phase: str = "done"
    safe_stop: str = ""
    scheduling: str = "normal"

    def report(self, windows, limit_v: float, scenario: str) -> dict:
        rep = make_report(self.trace, windows, limit_v, scenario)
        n = self.trace.n
        late = self.lateness_us[:n]
        rep["timing"] = {
            "lateness_us_p50": _pct(late, 50), "lateness_us_p99": _pct(late, 99),
            "lateness_us_p999": _pct(late, 99.9),
            "compute_us_p50": _pct(self.compute_us[:n], 50),
            "compute_us_p99": _pct(self.compute_us[:n], 99),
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


def _pct(a: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(a, q)), 1) if a.size else None


class Runner:
    """One run of ``cfg`` against a device behind ``transport``.

    Parameters
    ----------
    cfg : Config
        The resolved config; ``runtime.*`` keys set the link timeout, watchdog and limits.
    transport : SerialTransport or DeviceTransport
        An open byte pipe to the device.
    on_tick : callable, optional
        ``on_tick(k, pipeline, sample, timing, counters)`` after each tick's command went out
        (recording). ``timing`` is ``(t_rx_ns, compute_ns, lateness_ns, missed_ticks,
        stale_commands)`` (the last two running totals), ``counters`` is ``(frames,
        bad_frames, samples_lost)``.
    on_event : callable, optional
        ``on_event(level, name, message)`` for state changes, warnings and faults.
    progress : callable, optional
        ``progress(k, result)`` about four times a second, for a live line on a terminal.
    session_id : int
        The session's id (random in production; fixed in tests for reproducible bytes).
    clear_faults : bool
        ARM with clear_faults: re-arm a device whose watchdog (or another fault) latched in
        an earlier run. Never automatic: the user asks for it (``hil run --clear-faults``).
    """

    def __init__(self, cfg: Config, transport, *, on_tick: Callable | None = None,
                 on_event: Callable | None = None, progress: Callable | None = None,
                 session_id: int = 1, clear_faults: bool = False):
        self.cfg = cfg
        self.transport = transport
        self.on_tick = on_tick
        self.on_event = on_event
        self.progress = progress
        self.session = HostSession(session_id)
        self.pipe = ControlPipeline(cfg)
        self.limits = SafetyLimits(cfg)
        rt = cfg["runtime"]
        self.link_timeout_s = rt["link_timeout_ms"] / 1000.0
        self.handshake_timeout_s = rt["handshake_timeout_ms"] / 1000.0
        self.watchdog_us = int(rt["watchdog_ms"] * 1000)
        self.max_lost = rt["max_consecutive_lost_samples"]
        self.max_bad_fraction = rt["max_bad_frame_fraction"]
        self.warn_bad_fraction = rt["warn_bad_frame_fraction"]
        self.clear_faults = clear_faults
        self.phase = "connect"
        self._last_ref = None
        self._stopped = False
        self._ended_in: str | None = None
        self._spin_before_sample = True

    # --- events ----------------------------------------------------------------------------

    def _event(self, level: str, name: str, message: str) -> None:
        self.result.events.append((time.time_ns(), level, name, message))
        if self.on_event is not None:
            self.on_event(level, name, message)

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        self._event("info", "phase", phase)

    # --- the session -----------------------------------------------------------------------

    def _exchange_until(self, ok: Callable[[], bool], what: str, timeout_s: float,
                        resend: Callable[[], bytes] | None = None) -> None:
        """Read and feed until ``ok()`` or the session is refused/lost, or ``timeout_s``.

        ``resend``: the request again (a lost reply leaves it unanswered, protocol.md §13),
        sent each quarter of ``timeout_s`` without an answer.
        """
        end = time.monotonic() + timeout_s
        again = time.monotonic() + timeout_s / 4
        s = self.session
        while not ok():
            if s.state in (LinkState.REFUSED, LinkState.LOST, LinkState.FAULTED):
                raise RunError(f"{what}: {s.reason}")
            if s.last_nack is not None and s.state in (LinkState.OPEN, LinkState.READY) \
                    and s.reason:
                raise RunError(f"{what}: {s.reason}")
            if resend is not None and time.monotonic() >= again:
                again = time.monotonic() + timeout_s / 4
                self.transport.write(resend())
            left = end - time.monotonic()
            if left <= 0:
                raise LinkLost(f"{what}: no answer from the device within "
                               f"{timeout_s * 1000:.0f} ms")
            s.feed(self.transport.read(min(left, 0.05)))

    def _open(self) -> None:
        s, tr = self.session, self.transport
        self._set_phase("handshake")
        tr.write(s.hello())
        self._exchange_until(lambda: s.state is LinkState.OPEN, "handshake",
                             self.handshake_timeout_s,
                             resend=lambda: s.hello() if s.identity is None else b"")
        ident = s.identity
        self.result.device = {
            "proto": f"{ident.proto_major}.{ident.proto_minor}",
            "firmware": f"{ident.firmware_version >> 16}."
                        f"{(ident.firmware_version >> 8) & 0xFF}.{ident.firmware_version & 0xFF}",
            "device_uid": f"0x{ident.device_uid:016x}", "reset_cause": int(ident.reset_cause),
            **getattr(tr, "describe", dict)(),
        }
        latency = self.result.device.get("ftdi_latency_timer_ms")
        if latency is not None and latency > 1:
            self._event("warning", "ftdi", f"the FTDI latency timer is {latency} ms: samples "
                        "arrive in bursts. Set it to 1 ms (echo 1 > /sys/bus/usb-serial/"
                        "devices/ttyUSBn/latency_timer, or a udev rule)")
        self._set_phase("configure")
        rate = self.cfg["scenario.rate_hz"]
        period_us = int(round(1e6 / rate))
        limit_mv = int(round(self.cfg["plant.input_limit_v"] * 1000))
        tr.write(s.configure(period_us, self.watchdog_us, limit_mv))
        self._exchange_until(lambda: s.state is LinkState.READY, "configure",
                             self.handshake_timeout_s,
                             resend=lambda: s.configure(period_us, self.watchdog_us, limit_mv))
        rep = s.config
        if rep.tick_period_us != period_us:
            raise RunError(f"configure: the device runs at {rep.tick_period_us} µs per tick, "
                           f"the config asks {period_us} µs (scenario.rate_hz = {rate:g})")
        # Scale factors travel once, in the config report: the device is the authority.
        scales = SensorScales(rep.enc_yaw_counts_per_rev, rep.tacho_tail_nrad_s_per_count / 1e9)
        if scales != self.pipe.scales:
            self._event("warning", "scales", f"device scale factors {scales} differ from the "
                        f"config's {self.pipe.scales}; using the device's")
            self.pipe.scales = scales
        self.result.device.update({
            "tick_period_us": rep.tick_period_us, "watchdog_us": rep.watchdog_us,
            "voltage_limit_mv": rep.voltage_limit_mv, "mode": int(rep.mode),
            "delay_ticks": rep.delay_ticks})
        self._lockstep = rep.mode == Mode.LOCKSTEP

    def _arm(self) -> None:
        s, tr = self.session, self.transport
        self._set_phase("arm")
        if self.clear_faults and s.identity is not None and s.identity.faults:
            self._event("warning", "clear_faults", f"clearing the device's latched faults "
                        f"0x{s.identity.faults:04x} as asked (--clear-faults)")
        tr.write(s.arm(clear_faults=self.clear_faults))
        self._exchange_until(lambda: s.state is LinkState.ARMED, "arm", self.handshake_timeout_s,
                             resend=lambda: s.arm(clear_faults=self.clear_faults))
        if self._lockstep and s.last_sample is not None:
            # A lockstep device ticks on the command answering its last sample.
            tr.write(s.command(s.last_sample.seq, 0, 0))
            self._last_ref = s.last_sample.seq

    def _safe_stop(self) -> None:
        """0 V and DISARM while the link is open, then close it. Never raises; once only."""
        if self._stopped:
            return
        self._stopped = True
        s, tr = self.session, self.transport
        self.phase = "stopping"
        outcome = "nothing to stop: the device was never armed"
        try:
            if s.state not in (LinkState.CLOSED, LinkState.REFUSED):
                ref = self._last_ref if self._last_ref is not None else (
                    s.last_sample.seq if s.last_sample is not None else 0)
                tr.write(s.command(ref, 0, 0))
                tr.write(s.disarm())
                disarm_seqs = {s.last_seq}
                outcome = "commanded 0 V and DISARM; no acknowledgement"
                end = time.monotonic() + 0.2
                again = time.monotonic() + 0.05
                while time.monotonic() < end:
                    # The ACK of a DISARM we sent, not a state: a lost session (a reboot, a
                    # loopback port) is not armed either, and acknowledged nothing.
                    if any(type(m) is Ack and m.ref_seq in disarm_seqs
                           for m in s.feed(tr.read(0.02))):
                        outcome = "commanded 0 V and DISARM; the device acknowledged"
                        break
                    if time.monotonic() >= again:  # a lost frame either way: again
                        again = time.monotonic() + 0.05
                        tr.write(s.disarm())
                        disarm_seqs.add(s.last_seq)
        except Exception as exc:  # the link is gone: the device watchdog takes over
            outcome = (f"commanded 0 V and DISARM as far as the link allowed ({exc}); the "
                       "device's watchdog zeroes the outputs")
        finally:
            tr.close()
        self.result.safe_stop = outcome
        self._event("info", "safe_stop", outcome)

    # --- the loop --------------------------------------------------------------------------

    def run(self) -> RunResult:
        """Run the scenario; returns the result (``result.failure`` set if it failed)."""
        cfg = self.cfg
        ticks = cfg.ticks
        self.result = RunResult(RunTrace.allocate(ticks, cfg["scenario.rate_hz"]),
                                np.zeros(ticks), np.zeros(ticks))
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
                        self._loop(ticks)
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
        self.result.link = {"frames": c.frames, "bad_frames": c.errors, "cobs": c.cobs,
                            "length": c.length, "crc": c.crc, "unknown": c.unknown,
                            "overflow": c.overflow, "samples_lost": self.session.samples_lost,
                            "samples_out_of_order": self.session.samples_out_of_order}

    def _loop(self, ticks: int) -> None:
        s, tr, pipe, res = self.session, self.transport, self.pipe, self.result
        tr_arr = res.trace
        rows = tr_arr.rows
        late_arr, comp_arr = res.lateness_us, res.compute_us
        Ts = self.cfg.sample_time_s
        clock = time.perf_counter_ns
        limits = self.limits
        timeout = self.link_timeout_s
        last_k = -1
        last_seq = 0
        min_offset = None
        next_progress = 0
        progress_every = max(1, int(0.25 / Ts))
        check_every = max(1, int(1.0 / Ts))
        next_check = check_every
        frames_mark = errors_mark = 0
        last_rx = time.monotonic()
        lockstep = self._lockstep
        period_ns = round(Ts * 1e9)
        period_us = round(Ts * 1e6)
        slip_us = period_us  # a device's ticks are exactly one period apart unless it slips
        last_t_us = None
        wake = None  # free-run: when the next sample is due, less a margin (s from now)
        spin = self._spin_before_sample
        while True:
            data = tr.read(timeout, wake)
            t_rx = clock()
            if not data:
                if time.monotonic() - last_rx > timeout:
                    raise LinkLost(f"no sample for {timeout * 1000:.0f} ms "
                                   f"(runtime.link_timeout_ms): the link is lost")
                continue
            msgs = s.feed(data)
            state = s.state
            if state is not LinkState.ARMED:
                if state is LinkState.FAULTED:
                    raise RunError(f"device fault: {_fault_text(s)}")
                if state is LinkState.LOST:
                    raise LinkLost(f"device lost: {s.reason}")
            sample = None
            for m in msgs:
                if type(m) is Sample:
                    sample = m
            if sample is None:
                continue
            last_rx = time.monotonic()
            status = sample.status
            if not status & _ARMED:
                if status & _FAULT:
                    raise RunError(f"device fault: {_fault_text(s, sample.status)}")
                continue  # samples streamed before the ARM took effect
            if last_k < 0:
                k = 0
            else:
                k = last_k + seq_diff(sample.seq, last_seq)
                if k <= last_k:
                    continue
            last_seq = sample.seq
            missed = (k - last_k - 1) if last_k >= 0 else 0
            if missed:
                res.missed_ticks += missed
                if missed > self.max_lost:
                    raise RunError(f"{missed} consecutive samples lost (limit "
                                   f"runtime.max_consecutive_lost_samples = {self.max_lost})")
            if k >= ticks:
                return
            if status & _STALE:
                res.stale_commands += 1
            if status & _SENSOR_RANGE:
                raise RunError(f"sensor out of range at t = {k * Ts:.3f} s (the device clamped "
                               f"a reading: encoders {sample.enc_yaw}, {sample.enc_pitch}, "
                               f"tachos {sample.tacho_tail}, {sample.tacho_main} counts)")
            counts = (sample.enc_yaw, sample.enc_pitch, sample.tacho_tail, sample.tacho_main)
            mv_eff = (sample.u_tail_mv, sample.u_main_mv)
            mv = pipe.tick(k, counts, mv_eff, advance=False)
            tr.write(s.command(sample.seq, mv[0], mv[1]))
            self._last_ref = sample.seq
            t_done = clock()
            # While the device works: the controller's state advance and the estimator's
            # prediction for the next sample (the same arithmetic as a plain tick).
            pipe.prepare()
            # Lateness: arrival delay relative to the best one seen (device clock aligned).
            # A lockstep device's clock is virtual: nothing can be late.
            if lockstep:
                late_ns = 0
            else:
                if not missed and last_t_us is not None and \
                        sample.t_us - last_t_us > slip_us:
                    # The device's clock slipped (an emulator scheduled late ticks once, late,
                    # instead of bursting): its lateness, not the host's.
                    res.device_slips += 1
                    res.device_slip_us += sample.t_us - last_t_us - period_us
                last_t_us = sample.t_us
                offset = t_rx - sample.t_us * 1000
                if min_offset is None or offset < min_offset:
                    min_offset = offset
                late_ns = offset - min_offset
                # The next sample leaves the device one period after this one.
                if spin:
                    wake = (sample.t_us * 1000 + period_ns + min_offset - clock()) / 1e9 \
                        - WAKE_MARGIN_S
            si, ref, ureq = pipe.si, pipe.ref, pipe.ctl_state.u_requested
            rows[k] = (k * Ts, ref[0], ref[1], si[0], si[1], ureq[0], ureq[1],
                       mv_to_volts(mv[0]), mv_to_volts(mv[1]))
            late_arr[k] = late_ns / 1000.0
            comp_arr[k] = (t_done - t_rx) / 1000.0
            tr_arr.n = k + 1
            if missed:  # fill the skipped rows: hold the last values
                rows[last_k + 1:k] = rows[last_k]
                rows[last_k + 1:k, 0] = np.arange(last_k + 1, k) * Ts
            last_k = k
            if self.on_tick is not None:
                c = s.counters
                self.on_tick(k, pipe, sample, (t_rx, t_done - t_rx, late_ns, res.missed_ticks,
                                               res.stale_commands),
                             (c.frames, c.errors, s.samples_lost))
            xh = pipe.x_hat
            reason = limits.check(si[0], si[1], xh[2], xh[3])
            if reason is not None:
                raise RunError(f"limit exceeded at t = {k * Ts:.3f} s: {reason}")
            if k >= next_check:
                next_check = k + check_every
                c = s.counters
                frames, errors = c.frames - frames_mark, c.errors - errors_mark
                frames_mark, errors_mark = c.frames, c.errors
                total = frames + errors
                if total and errors / total > self.max_bad_fraction:
                    raise RunError(f"{errors} of {total} frames bad in the last second "
                                   f"(limit runtime.max_bad_frame_fraction = "
                                   f"{self.max_bad_fraction:g})")
                if total and errors / total > self.warn_bad_fraction:
                    self._event("warning", "link", f"{errors} of {total} frames bad in the "
                                "last second")
            if self.progress is not None and k >= next_progress:
                next_progress = k + progress_every
                self.progress(k, res)


def _fault_text(s: HostSession, status: int | None = None) -> str:
    bits = []
    st = status if status is not None else (s.last_sample.status if s.last_sample else 0)
    if st & Status.WATCHDOG:
        bits.append("watchdog expired")
    if st & Status.FAULT and not bits:
        bits.append("fault latched")
    return ", ".join(bits) or s.reason or "device reported a fault"
