"""The soft limits of a run (``limits.*``): the one check every way of running applies, before
the tick's command reaches the plant or the wire.

Pure: the check takes the measured angles and the estimated rates and returns a reason or
``None``. ``simulate``, the run loop and replay all apply it the same way: a tick that
crosses a limit commands 0 V, and the run ends there.
"""

from __future__ import annotations

import math

from hil.config import Config

__all__ = ["SafetyLimits"]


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

    def guard(self, pipe) -> str | None:
        """Check a ``ControlPipeline`` tick before its command goes out; on a crossing,
        replace the command by 0 V (``pipe.mv``) and return the reason."""
        yaw, pitch, _w_tail, _w_main = pipe.si  # measured: rad, rad, rotor speeds rad/s
        _yaw, _pitch, yaw_rate, pitch_rate, _u_tail, _u_main = pipe.x_hat  # estimated (hil.plant)
        reason = self.check(yaw, pitch, yaw_rate, pitch_rate)
        if reason is not None:
            pipe.mv = (0, 0)
        return reason
