"""``hil probe``: bring up a new rig — who it is, what its sensors read, which way it turns.

Two parts, both over the same :class:`~hil.runtime.session.DeviceSession` as a run:

- :meth:`Probe.stream`: the device's samples while it is **disarmed** (0 V), as angles,
  speeds, counts, status bits and link counters, so that a person can move the beam by hand
  and watch the encoders count.
- :meth:`Probe.bump`: armed with a low voltage limit (``probe.bump_v``), each rotor in turn
  gets a short positive pulse (the tail then a braking pulse); the tacho must speed up and the
  beam must move the way the conventions of ``docs/protocol.md`` §1 say. :func:`judge` turns
  the two observations of each rotor into a verdict per channel: output, tacho, encoder.

Phase timing is by device time (``SAMPLE.t_us``), so the probe runs the same against a real
rig, a free-running emulator or a lockstep one. The caller brings the device to 0 V and
disarmed on every way out with :meth:`Probe.close` (``DeviceSession.safe_stop``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from hil import build
from hil.config import Config
from hil.errors import RunError
from hil.runtime.rt import quiet_gc
from hil.runtime.session import DeviceSession, fault_text
from hil.runtime.transport import LinkLost
from trms_link.codec import Sample, Status
from trms_link.host import LinkState

__all__ = ["Probe", "judge", "status_names", "model_response"]

_BASELINE_S = 0.25
"""The stretch before a pulse that its response is measured against (s)."""


def status_names(status: int) -> str:
    """Status bits as names: ``ARMED|CONFIGURED``."""
    names = [b.name for b in Status if status & b]
    return "|".join(names) if names else "-"


def judge(speed_change: float, angle_change: float, min_speed: float,
          min_angle: float) -> dict[str, str]:
    """The verdict on one rotor's output, tacho and encoder from its pulse.

    A positive pulse must give a positive speed change (its tacho) and a positive angle
    change (its beam axis). Assuming at most one of the three is reversed: both negative
    means the output drives the rotor backwards; only the speed negative, the tacho reads
    backwards; only the angle, the encoder counts backwards. A change smaller than its
    threshold is ``no motion`` and leaves the other channels ``unknown`` where it matters.
    """
    speed = 0 if abs(speed_change) < min_speed else (1 if speed_change > 0 else -1)
    angle = 0 if abs(angle_change) < min_angle else (1 if angle_change > 0 else -1)
    if speed == angle == 1:
        return {"output": "pass", "tacho": "pass", "encoder": "pass"}
    if speed == angle == -1:
        return {"output": "reversed", "tacho": "pass", "encoder": "pass"}
    if speed == -1 and angle == 1:
        return {"output": "pass", "tacho": "reversed", "encoder": "pass"}
    if speed == 1 and angle == -1:
        return {"output": "pass", "tacho": "pass", "encoder": "reversed"}
    if speed == 0 and angle == 0:
        return {"output": "no motion", "tacho": "unknown", "encoder": "unknown"}
    if speed == 0:  # the beam moved: the output drives; the tacho shows nothing
        return {"output": "pass" if angle == 1 else "unknown", "tacho": "no motion",
                "encoder": "pass" if angle == 1 else "unknown"}
    return {"output": "pass" if speed == 1 else "unknown",
            "tacho": "pass" if speed == 1 else "unknown", "encoder": "no motion"}


@dataclass
class _Schedule:
    """One rotor's pulse: +V for ``pulse_s``, -V for ``brake_s``, 0 V for ``settle_s``."""

    rotor: str  # "tail" or "main"
    volts: float
    pulse_s: float
    brake_s: float
    settle_s: float

    @property
    def total_s(self) -> float:
        return _BASELINE_S + self.pulse_s + self.brake_s + self.settle_s

    def volts_at(self, t: float) -> float:
        """The rotor's voltage ``t`` s after the schedule started (its baseline first)."""
        t -= _BASELINE_S
        if t < 0:
            return 0.0
        if t < self.pulse_s:
            return self.volts
        if t < self.pulse_s + self.brake_s:
            return -self.volts
        return 0.0


def _response(rows: list[tuple], sched: _Schedule, axis: int, rotor: int) -> tuple[float,
                                                                                   float]:
    """``(speed change rad/s, angle change deg)`` of a schedule's rows ``(t, yaw, pitch,
    w_tail, w_main)``: the tacho over the last 40 % of the pulse and the angle over the
    0.2 s after it, each against the baseline before it."""
    t_on, t_off = _BASELINE_S, _BASELINE_S + sched.pulse_s

    def mean(values):
        values = list(values)
        return sum(values) / len(values) if values else float("nan")

    base = [r for r in rows if r[0] < t_on]
    late_pulse = [r for r in rows if t_on + 0.6 * sched.pulse_s <= r[0] < t_off]
    after = [r for r in rows if t_off <= r[0] < t_off + 0.2]
    speed = mean(r[3 + rotor] for r in late_pulse) - mean(r[3 + rotor] for r in base)
    angle = mean(r[1 + axis] for r in after) - mean(r[1 + axis] for r in base)
    return speed, math.degrees(angle)


def model_response(cfg: Config, sched: _Schedule) -> tuple[float, float]:
    """What the config's plant model does with the same pulse from rest (the preset's rest
    pitch, yaw 0): the expected ``(speed change, angle change deg)``, for the report."""
    from hil.plant import NO_DISTURBANCE, make_rhs, rk4_step

    p = build.plant_params(cfg, check=False)
    rhs, Ts = make_rhs(p), cfg.sample_time_s
    x = (0.0, p.rest_pitch(), 0.0, 0.0, 0.0, 0.0)
    rotor = 0 if sched.rotor == "tail" else 1
    rows = []
    for k in range(int(round(sched.total_s / Ts))):
        t = k * Ts
        rows.append((t, x[0], x[1], p.tail.speed_gain * x[4], p.main.speed_gain * x[5]))
        u = sched.volts_at(t)
        x = rk4_step(x, u if rotor == 0 else 0.0, u if rotor == 1 else 0.0, Ts, rhs,
                     NO_DISTURBANCE)
    return _response(rows, sched, rotor, rotor)


class Probe:
    """The probe of one device.

    Parameters
    ----------
    cfg : Config
        The rig's config: its ``rig:`` map, scales, preset and ``probe.*`` settings.
    transport
        An open byte pipe to the device.
    session_id : int
        The session's id.
    event : callable
        ``event(level, name, message)`` for warnings.
    """

    def __init__(self, cfg: Config, transport, session_id: int,
                 event: Callable[[str, str, str], None]):
        self.cfg = cfg
        self.transport = transport
        rt = cfg["runtime"]
        self.link = DeviceSession(transport, session_id, rt["handshake_timeout_ms"] / 1000.0,
                                  event)
        self.host = self.link.host
        self.rig = build.rig_map(cfg)
        self.timeout_s = rt["link_timeout_ms"] / 1000.0
        self._event = event
        self.config_report: dict = {}

    # --- bring-up --------------------------------------------------------------------------

    def connect(self, bump: bool) -> dict:
        """Handshake and configure (the voltage limit ``probe.bump_v`` when bumping).
        Returns the device's identity and applied configuration."""
        cfg = self.cfg
        device = self.link.open()
        period_us = int(round(1e6 / cfg["scenario.rate_hz"]))
        limit_v = cfg["probe.bump_v"] if bump else cfg["plant.input_limit_v"]
        self.link.configure(period_us, int(cfg["runtime.watchdog_ms"] * 1000),
                            int(round(limit_v * 1000)),
                            asked_by=f"scenario.rate_hz = {cfg['scenario.rate_hz']:g}")
        self.rig = self.link.adopt_scales(self.rig)
        return device

    def close(self) -> str:
        """0 V and DISARM (if armed), then close the link: the way out, every time."""
        return self.link.safe_stop()

    # --- samples ---------------------------------------------------------------------------

    def _next_sample(self) -> Sample:
        """The next new SAMPLE; raises on a fault, a lost session or silence."""
        s = self.host
        end = time.monotonic() + self.timeout_s
        while True:
            msgs = s.feed(self.transport.read(min(self.timeout_s, 0.05)))
            if s.state is LinkState.LOST:
                raise LinkLost(f"device lost: {s.reason}")
            if s.state is LinkState.FAULTED:
                raise RunError(f"device fault: {fault_text(s)}")
            samples = [m for m in msgs if type(m) is Sample]
            if samples:
                return samples[-1]
            if time.monotonic() > end:
                raise LinkLost(f"no sample for {self.timeout_s * 1000:.0f} ms "
                               "(runtime.link_timeout_ms): the link is lost")

    def reading(self, sample: Sample) -> dict:
        """One sample as a person reads it: angles (deg) and speeds (rad/s) in the model's
        conventions, the raw counts, the status bits."""
        yaw, pitch, wt, wm = self.rig.to_si(sample.enc_yaw, sample.enc_pitch,
                                            sample.tacho_tail, sample.tacho_main)
        return {"t_s": sample.t_us / 1e6, "yaw_deg": math.degrees(yaw),
                "pitch_deg": math.degrees(pitch), "omega_tail_rad_s": wt,
                "omega_main_rad_s": wm,
                "counts": {"enc_yaw": sample.enc_yaw, "enc_pitch": sample.enc_pitch,
                           "tacho_tail": sample.tacho_tail, "tacho_main": sample.tacho_main},
                "status": status_names(sample.status)}

    def link_counters(self) -> dict:
        c = self.host.counters
        return {"frames": c.frames, "bad_frames": c.damaged, "unknown_types": c.unknown,
                "samples_lost": self.host.samples_lost}

    def stream(self, seconds: float | None, every_s: float,
               show: Callable[[dict], None]) -> dict:
        """Disarmed: ``show(reading)`` every ``every_s`` of device time, for ``seconds``
        (``None``: until Ctrl-C). Returns what was seen: samples and each reading's range."""
        first = last = None
        n = 0
        ranges: dict[str, list[float]] = {}
        next_show = None
        try:
            while True:
                sample = self._next_sample()
                if sample.status & Status.ARMED:
                    raise RunError("the device is armed, though this probe did not arm it")
                r = self.reading(sample)
                n += 1
                first = r["t_s"] if first is None else first
                last = r["t_s"]
                for key in ("yaw_deg", "pitch_deg", "omega_tail_rad_s", "omega_main_rad_s"):
                    lo_hi = ranges.setdefault(key, [r[key], r[key]])
                    lo_hi[0], lo_hi[1] = min(lo_hi[0], r[key]), max(lo_hi[1], r[key])
                if next_show is None or r["t_s"] >= next_show:
                    next_show = r["t_s"] + every_s
                    show({**r, "link": self.link_counters()})
                if seconds is not None and last - first >= seconds:
                    break
        except KeyboardInterrupt:
            pass  # Ctrl-C ends the watch: the normal way out of an open-ended stream
        return {"samples": n, "seconds": (last - first) if n else 0.0,
                "ranges": {k: [round(a, 3), round(b, 3)] for k, (a, b) in ranges.items()},
                "link": self.link_counters()}

    def wait_still(self) -> float:
        """Disarmed, until both angles stay within ``probe.still_deg`` for half a second;
        returns how long it took (s). Raises when the beam does not come to rest in
        ``probe.still_timeout_s``: a moving beam would spoil the direction checks."""
        still, limit = self.cfg["probe.still_deg"], self.cfg["probe.still_timeout_s"]
        window: list[tuple[float, float, float]] = []
        start = None
        while True:
            r = self.reading(self._next_sample())
            start = r["t_s"] if start is None else start
            window.append((r["t_s"], r["yaw_deg"], r["pitch_deg"]))
            while window and window[0][0] < r["t_s"] - 0.5:
                window.pop(0)
            if r["t_s"] - start >= 0.5:
                spread = max(max(w[i] for w in window) - min(w[i] for w in window)
                             for i in (1, 2))
                if spread <= still:
                    return r["t_s"] - start
                if r["t_s"] - start >= limit:
                    raise RunError(f"the beam is not still: it moved {spread:.2f}° in the last "
                                   f"0.5 s after {limit:g} s (probe.still_deg = {still:g}, "
                                   "probe.still_timeout_s): let it hang at rest, then probe "
                                   "again")

    # --- the bump test ---------------------------------------------------------------------

    def bump(self, progress: Callable[[str], None] = lambda line: None) -> dict:
        """Arm, pulse the tail then the main rotor, disarm (the safe stop, which also closes
        the link), and judge each channel (see :func:`judge`). ``progress`` gets a line
        before each rotor; it must not block (the loop answers every sample while armed)."""
        cfg = self.cfg
        v = cfg["probe.bump_v"]
        schedules = [
            _Schedule("tail", v, cfg["probe.pulse_s"], cfg["probe.tail_brake_s"],
                      cfg["probe.settle_s"]),
            _Schedule("main", v, cfg["probe.pulse_s"], 0.0, cfg["probe.settle_s"]),
        ]
        # No collection while armed: a full one (tens of ms with a big heap) outlasts the
        # device's watchdog, as in the run loop (hil.runtime.runner).
        with quiet_gc():
            self.link.arm(clear_faults=False)
            rows: dict[str, list[tuple]] = {sched.rotor: [] for sched in schedules}
            applied = {sched.rotor: 0.0 for sched in schedules}
            ends = []
            total = 0.0
            for sched in schedules:
                total += sched.total_s
                ends.append(total)
            t0 = None
            current = -1
            while True:  # every armed sample is answered (a lockstep device waits for it)
                sample = self._next_sample()
                if not sample.status & Status.ARMED:
                    raise RunError("lost arm: the device stopped being armed during the bump "
                                   f"(status {status_names(sample.status)})")
                t0 = sample.t_us / 1e6 if t0 is None else t0
                t = sample.t_us / 1e6 - t0
                i = next((j for j, end in enumerate(ends) if t < end), None)
                if i is None:
                    break
                sched = schedules[i]
                if i != current:
                    current = i
                    progress(f"{sched.rotor} rotor: +{v:g} V for {sched.pulse_s:g} s"
                             + (f", then -{v:g} V for {sched.brake_s:g} s" if sched.brake_s
                                else ""))
                rotor = 0 if sched.rotor == "tail" else 1
                local = t - (ends[i] - sched.total_s)
                yaw, pitch, wt, wm = self.rig.to_si(sample.enc_yaw, sample.enc_pitch,
                                                    sample.tacho_tail, sample.tacho_main)
                rows[sched.rotor].append((local, yaw, pitch, wt, wm))
                u_in = self.rig.volts_from_wire(sample.u_tail_mv, sample.u_main_mv)
                applied[sched.rotor] = max(applied[sched.rotor], u_in[rotor])
                u = sched.volts_at(local + cfg.sample_time_s)  # in effect from the next tick
                mv = round(u * 1000)
                self.link.command(sample.seq, *self.rig.mv_to_wire(mv if rotor == 0 else 0,
                                                                   mv if rotor == 1 else 0))
            # 0 V and DISARM now, before the analysis: a disarmed device needs no commands (an
            # armed one would trip its watchdog while the model runs).
            self.link.safe_stop()
        channels: dict[str, dict] = {}
        min_speed, min_angle = cfg["probe.min_speed_rad_s"], cfg["probe.min_angle_deg"]
        for sched in schedules:
            rotor = 0 if sched.rotor == "tail" else 1
            axis_name = ("yaw", "pitch")[rotor]
            speed, angle = _response(rows[sched.rotor], sched, rotor, rotor)
            exp_speed, exp_angle = model_response(cfg, sched)
            verdict = judge(speed, angle, min_speed, min_angle)
            if applied[sched.rotor] < 0.5 * v:
                verdict["output"] = "not applied"
            channels[f"out_{sched.rotor}"] = {
                "result": verdict["output"], "unit": "V",
                "measured": round(applied[sched.rotor], 3), "expected": v,
                "check": f"+{v:g} V applied (SAMPLE) gives +{sched.rotor} speed and "
                         f"+{axis_name}"}
            channels[f"tacho_{sched.rotor}"] = {
                "result": verdict["tacho"], "unit": "rad/s", "measured": round(speed, 2),
                "expected": round(exp_speed, 2),
                "check": f"speeds up positive during the {sched.rotor} pulse"}
            channels[f"enc_{axis_name}"] = {
                "result": verdict["encoder"], "unit": "deg", "measured": round(angle, 2),
                "expected": round(exp_angle, 2),
                "check": f"counts up (+{axis_name}) as the {sched.rotor} rotor pushes"}
        order = ("out_tail", "tacho_tail", "enc_yaw", "out_main", "tacho_main", "enc_pitch")
        channels = {name: channels[name] for name in order}
        return {"bump_v": v, "passed": all(c["result"] == "pass" for c in channels.values()),
                "channels": channels}
