"""What the rig measures: quadrature encoders on yaw and pitch, tachos on the rotors.

Raw values are integers, as on the wire (``trms_link.codec``): encoder counts (int32) and tacho
counts (int16). ``SensorModel.read`` turns a true plant state into counts, with the tacho
noise drawn from one seeded generator; ``hil.rig.RigMap.to_si`` turns counts back into SI
units on the host side. Commands travel as int16 millivolts: ``volts_to_mv`` / ``mv_to_volts`` are
the one place where a command is quantised, used by the in-process plant and the devices alike,
which is what makes an in-process run and an emulator run produce the same samples.
"""

from __future__ import annotations

import random

from hil.rig import RigMap

__all__ = ["SensorModel", "volts_to_mv", "mv_to_volts", "INT16_MAX", "DIVERGED_COUNTS"]

INT16_MAX = 32767

DIVERGED_COUNTS = (1 << 31, 1 << 31, INT16_MAX, INT16_MAX)
"""What the sensors read of a state that is no longer finite: encoder counts beyond int32 (a
device flags SENSOR_RANGE; in-process, the angle is far outside any soft limit) and tachos at
their clamp, instead of an exception from rounding a NaN."""


def volts_to_mv(u: float, limit_v: float) -> int:
    """Command voltage (V) to the int16 millivolts sent on the wire, clamped to ``±limit_v``."""
    if u != u:  # NaN never reaches a motor driver
        return 0
    lim = int(limit_v * 1000.0)
    mv = int(round(u * 1000.0))
    return lim if mv > lim else (-lim if mv < -lim else mv)


def mv_to_volts(mv: int) -> float:
    """Wire millivolts to volts, exactly as the device applies them."""
    return mv / 1000.0


class SensorModel:
    """Turns the true plant state into the integer readings the bridge reports.

    The encoders and tachos read as the rig map says (``hil.rig``; by default zeroed at yaw 0
    and pitch 0, beam horizontal) and quantise by rounding to the nearest count; tachos read
    ``omega + N(0, sigma)`` rounded to counts and clamped to int16. All randomness comes from
    ``seed``.
    """

    def __init__(self, rig: RigMap, tacho_noise_rad_s: float, speed_gain_tail: float,
                 speed_gain_main: float, seed: int):
        self.rig = rig
        self.noise = tacho_noise_rad_s
        self.k_tail, self.k_main = speed_gain_tail, speed_gain_main
        self.seed = seed
        self._rng = random.Random(seed)
        self._counts = rig.counts

    def reset(self) -> None:
        """Back to the power-on state: the noise sequence starts again from the seed."""
        self._rng = random.Random(self.seed)

    def read(self, x) -> tuple[int, int, int, int]:
        """``(enc_yaw, enc_pitch, tacho_tail, tacho_main)`` counts for true state ``x``."""
        g = self._rng.gauss
        n = self.noise
        wt = self.k_tail * x[4] + (g(0.0, n) if n > 0.0 else 0.0)
        wm = self.k_main * x[5] + (g(0.0, n) if n > 0.0 else 0.0)
        try:
            yaw, pitch, tail, main = self._counts(x[0], x[1], wt, wm)
        except (ValueError, OverflowError):  # round() of a NaN or an infinity: diverged
            return DIVERGED_COUNTS
        return yaw, pitch, _clamp16(tail), _clamp16(main)


def _clamp16(v: int) -> int:
    return INT16_MAX if v > INT16_MAX else (-INT16_MAX if v < -INT16_MAX else v)
