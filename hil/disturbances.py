"""Disturbance schedules of a scenario: thrust loss and external torques switched on at a time.

A schedule is a tuple of events; ``active(t)`` gives the ``hil.plant.Disturbance`` in force at
time ``t`` (s). Pure and cheap: the in-process plant and the emulator both call it per tick.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.plant import NO_DISTURBANCE, Disturbance

__all__ = ["LossOfEffectiveness", "ExternalTorque", "Schedule"]


@dataclass(frozen=True)
class LossOfEffectiveness:
    """From ``from_s`` on, the rotor's thrust is multiplied by ``1 - fraction`` (paper sim 1)."""

    rotor: str  # "tail" | "main"
    from_s: float
    fraction: float


@dataclass(frozen=True)
class ExternalTorque:
    """From ``from_s`` on, a constant torque ``torque_nm`` (N m) acts on ``axis`` ("yaw"/"pitch").

    The paper's Experiment 1 hangs a load on the pitch axis: a negative pitch torque.
    """

    axis: str
    from_s: float
    torque_nm: float


class Schedule:
    """The disturbance events of one scenario."""

    def __init__(self, events: tuple = ()):
        self.events = tuple(sorted(events, key=lambda e: e.from_s))
        self._switch_times = sorted({e.from_s for e in self.events})
        self._cache: tuple[float, float, Disturbance] = (float("-inf"), self._next(float("-inf")),
                                                         self._compute(float("-inf")))

    def _next(self, t: float) -> float:
        for s in self._switch_times:
            if s > t:
                return s
        return float("inf")

    def _compute(self, t: float) -> Disturbance:
        eff = {"tail": 1.0, "main": 1.0}
        torque = {"yaw": 0.0, "pitch": 0.0}
        for e in self.events:
            if t >= e.from_s:
                if isinstance(e, LossOfEffectiveness):
                    eff[e.rotor] *= 1.0 - e.fraction
                else:
                    torque[e.axis] += e.torque_nm
        if eff == {"tail": 1.0, "main": 1.0} and torque == {"yaw": 0.0, "pitch": 0.0}:
            return NO_DISTURBANCE
        return Disturbance(eff["tail"], eff["main"], torque["yaw"], torque["pitch"])

    def active(self, t: float) -> Disturbance:
        """The disturbance in force at time ``t`` (s); O(1) between switch times."""
        start, end, d = self._cache
        if start <= t < end:
            return d
        d = self._compute(t)
        prev = max((s for s in self._switch_times if s <= t), default=float("-inf"))
        self._cache = (prev, self._next(t), d)
        return d
