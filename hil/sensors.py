"""What the rig measures: quadrature encoders on yaw and pitch, tachos on the rotors.

Raw values are integers, as on the wire (``drivers.codec``): encoder counts (int32) and tacho
counts (int16). ``SensorModel.read`` turns a true plant state into counts, with the tacho
noise drawn from one seeded generator; ``SensorScales.to_si`` turns counts back into SI units
on the host side. Commands travel as int16 millivolts: ``volts_to_mv`` / ``mv_to_volts`` are
the one place where a command is quantised, used by the in-process plant and the devices alike,
which is what makes an in-process run and an emulator run produce the same samples.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

__all__ = ["SensorScales", "SensorModel", "volts_to_mv", "mv_to_volts", "INT16_MAX"]

INT16_MAX = 32767
TWO_PI = 2.0 * math.pi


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


@dataclass(frozen=True)
class SensorScales:
    """Scale factors (sent once by the device in its config report).

    Parameters
    ----------
    encoder_counts_per_rev : int
        Counts per revolution of both angle encoders (4096 on Inteco's rig).
    tacho_rad_s_per_count : float
        Rotor speed per tacho count (rad/s).
    """

    encoder_counts_per_rev: int = 4096
    tacho_rad_s_per_count: float = 0.1

    @property
    def rad_per_count(self) -> float:
        return TWO_PI / self.encoder_counts_per_rev

    def to_si(self, enc_yaw: int, enc_pitch: int, tacho_tail: int, tacho_main: int):
        """Counts to ``(yaw rad, pitch rad, omega_tail rad/s, omega_main rad/s)``."""
        r, k = self.rad_per_count, self.tacho_rad_s_per_count
        return enc_yaw * r, enc_pitch * r, tacho_tail * k, tacho_main * k


class SensorModel:
    """Turns the true plant state into the integer readings the bridge reports.

    The encoders are zeroed at yaw 0 and pitch 0 (beam horizontal) and quantise by rounding
    to the nearest count; tachos read ``omega + N(0, sigma)`` rounded to counts and clamped to
    int16. All randomness comes from ``seed``.
    """

    def __init__(self, scales: SensorScales, tacho_noise_rad_s: float, speed_gain_tail: float,
                 speed_gain_main: float, seed: int):
        self.scales = scales
        self.noise = tacho_noise_rad_s
        self.k_tail, self.k_main = speed_gain_tail, speed_gain_main
        self.seed = seed
        self._rng = random.Random(seed)
        self._counts_per_rad = scales.encoder_counts_per_rev / TWO_PI
        self._per_tacho = 1.0 / scales.tacho_rad_s_per_count

    def reset(self) -> None:
        """Back to the power-on state: the noise sequence starts again from the seed."""
        self._rng = random.Random(self.seed)

    def read(self, x) -> tuple[int, int, int, int]:
        """``(enc_yaw, enc_pitch, tacho_tail, tacho_main)`` counts for true state ``x``."""
        g = self._rng.gauss
        n = self.noise
        wt = self.k_tail * x[4] + (g(0.0, n) if n > 0.0 else 0.0)
        wm = self.k_main * x[5] + (g(0.0, n) if n > 0.0 else 0.0)
        return (
            round(x[0] * self._counts_per_rad),
            round(x[1] * self._counts_per_rad),
            _clamp16(round(wt * self._per_tacho)),
            _clamp16(round(wm * self._per_tacho)),
        )


def _clamp16(v: int) -> int:
    return INT16_MAX if v > INT16_MAX else (-INT16_MAX if v < -INT16_MAX else v)
