"""In-process closed loop: the plant port and the control pipeline, as fast as they go.

The same tick sequence as a device run (``docs/protocol.md``, timing model): at tick ``k`` the
command answering sample ``k - 1`` is in effect; the plant is sampled, the pipeline computes
the command for sample ``k``, the plant advances one tick with the command in effect, and the
new command takes effect at tick ``k + 1``. Commands start at 0 V.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from hil.config import Config
from hil.errors import RunError
from hil.pipeline import ControlPipeline
from hil.report import RunTrace
from hil.sensors import mv_to_volts
from hil.sim_device import TrmsPlantPort

__all__ = ["simulate", "SafetyLimits"]


class SafetyLimits:
    """Soft limits of the config (``limits.*``), checked on the measured angles and the
    estimated rates each tick; ``check`` returns a reason string or ``None``."""

    def __init__(self, cfg: Config):
        self.yaw = tuple(math.radians(v) for v in cfg["limits.yaw_deg"])
        self.pitch = tuple(math.radians(v) for v in cfg["limits.pitch_deg"])
        self.rate = math.radians(cfg["limits.rate_deg_s"])

    def check(self, yaw: float, pitch: float, yaw_rate: float, pitch_rate: float) -> str | None:
        if not (self.yaw[0] <= yaw <= self.yaw[1]):
            return f"yaw {math.degrees(yaw):.1f} deg outside limits.yaw_deg " \
                   f"[{math.degrees(self.yaw[0]):g}, {math.degrees(self.yaw[1]):g}]"
        if not (self.pitch[0] <= pitch <= self.pitch[1]):
            return f"pitch {math.degrees(pitch):.1f} deg outside limits.pitch_deg " \
                   f"[{math.degrees(self.pitch[0]):g}, {math.degrees(self.pitch[1]):g}]"
        if not (abs(yaw_rate) <= self.rate and abs(pitch_rate) <= self.rate):
            return (f"beam rate ({math.degrees(yaw_rate):.0f}, {math.degrees(pitch_rate):.0f}) "
                    f"deg/s beyond limits.rate_deg_s {math.degrees(self.rate):g}")
        return None


def simulate(cfg: Config, on_tick: Callable | None = None) -> RunTrace:
    """Run ``cfg`` in-process; returns the per-tick trace.

    ``on_tick(k, pipeline, counts, mv_in_effect, plant)`` is called after each tick's control
    computation (recording hooks in here). Raises ``RunError`` when a soft limit is crossed or
    the loop diverges; the trace up to that tick is attached as ``exc.trace``.
    """
    plant = TrmsPlantPort.from_config(cfg)
    pipe = ControlPipeline(cfg)
    limits = SafetyLimits(cfg)
    ticks = cfg.ticks
    tr = RunTrace.allocate(ticks, cfg["scenario.rate_hz"])
    Ts = cfg.sample_time_s
    mv_eff = (0, 0)
    rows = tr.rows
    ideal = pipe.ideal
    for k in range(ticks):
        counts = plant.read()
        mv = pipe.tick(k, counts, mv_eff, plant.x if ideal else None)
        si, ref, xh, ureq = pipe.si, pipe.ref, pipe.x_hat, pipe.ctl_state.u_requested
        m = plant.x if ideal else si
        rows[k] = (k * Ts, ref[0], ref[1], m[0], m[1], ureq[0], ureq[1], mv_to_volts(mv[0]),
                   mv_to_volts(mv[1]))
        tr.n = k + 1
        if on_tick is not None:
            on_tick(k, pipe, counts, mv_eff, plant)
        reason = limits.check(si[0], si[1], xh[2], xh[3])
        if reason is None and not math.isfinite(sum(plant.x)):
            reason = "the plant state is no longer finite (diverged)"
        if reason is not None:
            exc = RunError(f"t = {k * Ts:.3f} s: {reason}; motors commanded to 0 V")
            exc.trace = tr
            raise exc
        plant.advance(mv_to_volts(mv_eff[0]), mv_to_volts(mv_eff[1]))
        mv_eff = mv
    return tr
