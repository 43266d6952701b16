"""Reference trajectories for yaw and pitch, with exact time derivatives (paper Assumption 3).

Each reference is an immutable object with ``at(t) -> (yaw, pitch, yaw_dot, pitch_dot)`` in
rad and rad/s. Kinds: constant, steps (piecewise constant, derivative 0 between steps),
sinusoid (``offset + amplitude sin(2 pi t / period + phase)`` per axis), chirp (per axis
``offset + amplitude sin(phase(t))`` whose frequency sweeps linearly from ``f0_hz`` to
``f1_hz`` over ``[start_s, start_s + duration_s)``, holding its value outside that window).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Constant", "Steps", "Sinusoid", "AxisSine", "Chirp", "AxisChirp"]

TWO_PI = 2.0 * math.pi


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


@dataclass(frozen=True)
class AxisChirp:
    """One axis of a linear chirp: with ``tau = t - start_s`` and ``T = duration_s``,

    - before the window (``tau < 0``): ``offset``, derivative 0;
    - inside (``0 <= tau < T``): ``offset + amplitude sin(phase(tau))`` with
      ``phase(tau) = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 T))``, so that the frequency
      ``phase'(tau) / (2 pi) = f0 + (f1 - f0) tau / T`` runs linearly from ``f0_hz`` to
      ``f1_hz``; the derivative is the exact ``amplitude 2 pi f(tau) cos(phase(tau))``;
    - after it (``tau >= T``): the value at the window's end, held, derivative 0.

    The value is continuous everywhere (it starts at ``offset``, the sine's zero, and holds
    where it ends); the derivative steps at the window's two ends (by ``2 pi f0 amplitude``
    and ``2 pi f1 amplitude cos(phase(T))``). The end value is ``offset`` again when
    ``T (f0 + f1)`` is a whole number (the phase ends at a multiple of pi). Angles in rad.
    """

    amplitude: float = 0.0
    offset: float = 0.0
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    start_s: float = 0.0
    duration_s: float = 1.0

    @property
    def slope_hz_s(self) -> float:
        """The frequency's rate of change (Hz/s)."""
        return (self.f1_hz - self.f0_hz) / self.duration_s

    def _tau(self, t: float) -> tuple[float, bool]:
        """Time into the window, clamped to it, and whether ``t`` is inside."""
        tau = t - self.start_s
        inside = 0.0 <= tau < self.duration_s
        return min(max(tau, 0.0), self.duration_s), inside

    def phase(self, t: float) -> float:
        """``phase(t)`` (rad), clamped to the window: 0 before it, its end value after."""
        tau, _ = self._tau(t)
        return TWO_PI * tau * (self.f0_hz + 0.5 * self.slope_hz_s * tau)

    def frequency_hz(self, t: float) -> float:
        """The instantaneous frequency (Hz) at ``t``: 0 outside the window."""
        tau, inside = self._tau(t)
        return self.f0_hz + self.slope_hz_s * tau if inside else 0.0

    def at(self, t: float) -> tuple[float, float]:
        # hil.batch.run._Chirps repeats this arithmetic, operation for operation
        tau, inside = self._tau(t)
        k = self.slope_hz_s
        ph = TWO_PI * tau * (self.f0_hz + 0.5 * k * tau)
        value = self.offset + self.amplitude * math.sin(ph)
        if not inside:
            return value, 0.0
        return value, self.amplitude * TWO_PI * (self.f0_hz + k * tau) * math.cos(ph)


@dataclass(frozen=True)
class Chirp:
    yaw: AxisChirp = AxisChirp()
    pitch: AxisChirp = AxisChirp()

    def at(self, t: float) -> tuple[float, float, float, float]:
        y, yd = self.yaw.at(t)
        p, pd = self.pitch.at(t)
        return y, p, yd, pd
