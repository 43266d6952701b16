"""Reference trajectories for yaw and pitch, with exact time derivatives (paper Assumption 3).

Each reference is an immutable object with ``at(t) -> (yaw, pitch, yaw_dot, pitch_dot)`` in
rad and rad/s. Kinds: constant, steps (piecewise constant, derivative 0 between steps),
sinusoid (``offset + amplitude sin(2 pi t / period + phase)`` per axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Constant", "Steps", "Sinusoid", "AxisSine"]


@dataclass(frozen=True)
class Constant:
    yaw: float = 0.0
    pitch: float = 0.0

    def at(self, t: float) -> tuple[float, float, float, float]:
        return self.yaw, self.pitch, 0.0, 0.0


@dataclass(frozen=True)
class Steps:
    """``points``: ``((t0, yaw0, pitch0), (t1, yaw1, pitch1), ...)``, sorted by time; before
    the first time the first value holds."""

    points: tuple[tuple[float, float, float], ...]

    def at(self, t: float) -> tuple[float, float, float, float]:
        yaw, pitch = self.points[0][1], self.points[0][2]
        for t_i, y_i, p_i in self.points:
            if t >= t_i:
                yaw, pitch = y_i, p_i
            else:
                break
        return yaw, pitch, 0.0, 0.0


@dataclass(frozen=True)
class AxisSine:
    amplitude: float = 0.0
    period_s: float = 1.0
    offset: float = 0.0
    phase: float = 0.0

    def at(self, t: float) -> tuple[float, float]:
        w = 2.0 * math.pi / self.period_s
        a = w * t + self.phase
        return self.offset + self.amplitude * math.sin(a), self.amplitude * w * math.cos(a)


@dataclass(frozen=True)
class Sinusoid:
    yaw: AxisSine = AxisSine()
    pitch: AxisSine = AxisSine()

    def at(self, t: float) -> tuple[float, float, float, float]:
        y, yd = self.yaw.at(t)
        p, pd = self.pitch.at(t)
        return y, p, yd, pd
