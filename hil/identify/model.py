"""The plant model over many segments and parameter sets at once, with recorded inputs.

Output error with multiple shooting: each segment of a recording is simulated from its own
initial beam state ``(yaw, pitch, yaw rate, pitch rate)`` with the inputs the device applied,
by eq. 69 and the RK4 step of the plant itself (:class:`hil.batch.model.PlantArrays`, the
bits of ``hil.plant.rk4_step``), so that with the true parameters the simulated angles are
the emulator's to within the encoder's rounding. The rotors' lagged voltages are not free:
``u' = (U - u)/T`` is linear, so over a whole recording they follow from the inputs and
``T`` alone (:func:`rotor_lag`, the RK4 step of that equation in closed form), which also
gives the tachos' prediction ``omega = k u``.

Every array of simulated points is ordered member-major: point ``m * S + s`` is parameter
set ``m`` on segment ``s``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.batch.model import PlantArrays
from hil.identify.data import Experiment, Segment
from hil.plant import TrmsParams

__all__ = ["SegmentGrid", "rotor_lag", "lag_factor"]


def lag_factor(Ts: float, T: float, substeps: int) -> float:
    """``rho`` of one tick of RK4 on ``u' = (U - u)/T`` with ``U`` held:
    ``u[k+1] - U = rho (u[k] - U)``, ``rho = R(-h/T)^substeps``, ``R(z) = 1 + z + z²/2 +
    z³/6 + z⁴/24`` (RK4's stability polynomial), ``h = Ts/substeps``."""
    z = -Ts / substeps / T
    r = 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))
    return r**substeps


def rotor_lag(U: np.ndarray, u0: float, rho: float) -> np.ndarray:
    """The lagged voltage at every tick: ``u[0] = u0``, ``u[k+1] = rho u[k] + (1 - rho) U[k]``."""
    from scipy.signal import lfilter

    v, _ = lfilter([1.0 - rho], [1.0, -rho], U, zi=[rho * u0])
    out = np.empty_like(U)
    out[0] = u0
    out[1:] = v[:-1]
    return out


class SegmentGrid:
    """Segments, their inputs and measurements on the residual grid (every ``step`` ticks).

    Parameters
    ----------
    experiments : list of Experiment
    segs : list of Segment
    step : int
        Ticks between residuals (the angles are simulated every tick, compared every
        ``step``-th).
    """

    def __init__(self, experiments: Sequence[Experiment], segs: Sequence[Segment], step: int):
        self.experiments = list(experiments)
        self.segs = list(segs)
        self.step = step
        S = self.S = len(segs)
        L = self.L = max(s.length for s in segs)
        self.J = J = (L - 1) // step + 1          # residual points per segment, j = 0 .. J-1
        self.Ts = experiments[0].Ts
        self.substeps = experiments[0].substeps
        self.U = np.empty((L, 2, S))
        self.y = np.full((2, S, J), np.nan)
        for i, sg in enumerate(segs):
            e = experiments[sg.experiment]
            u = e.u[:, sg.start:sg.start + sg.length]
            self.U[:sg.length, :, i] = u.T
            self.U[sg.length:, :, i] = u[:, -1]
            ticks = sg.start + step * np.arange(J)
            ok = ticks < sg.start + sg.length
            ok[ok] &= e.have[ticks[ok]]
            self.y[:, i, ok] = e.y[0:2, ticks[ok]]
        self.mask = ~np.isnan(self.y)             # (2, S, J)
        self.y = np.where(self.mask, self.y, 0.0)

    def initial_states(self) -> np.ndarray:
        """``(4, S)`` first guesses of each segment's beam state: the angles at its first
        sample, the rates of a quadratic through its first 60 ms of samples."""
        out = np.zeros((4, self.S))
        for i, sg in enumerate(self.segs):
            e = self.experiments[sg.experiment]
            n = min(sg.length, max(int(round(0.06 / e.Ts)), 3))
            ticks = np.arange(sg.start, sg.start + n)
            ticks = ticks[e.have[ticks]]
            t = (ticks - sg.start) * e.Ts
            for axis in (0, 1):
                a = e.y[axis, ticks]
                out[axis, i] = e.y[axis, sg.start]
                if len(t) >= 3:
                    out[2 + axis, i] = np.polyfit(t, a, 2)[1]
        return out

    def simulate(self, params: Sequence[TrmsParams], states: np.ndarray,
                 lag0: np.ndarray) -> np.ndarray:
        """Angles ``(2, M, S, J)`` of each member's parameters on each segment.

        ``params``: ``M`` plants; ``states``: ``(4, M, S)`` initial beam states; ``lag0``:
        ``(2, M, S)`` the rotors' lagged voltages at each segment's start (V).
        """
        M, S, J, step = len(params), self.S, self.J, self.step
        n = M * S
        plant = PlantArrays([p for p in params for _ in range(S)])
        x = np.empty((6, n))
        x[0:4] = states.reshape(4, n)
        x[4:6] = lag0.reshape(2, n)
        out = np.empty((2, M, S, J))
        out[:, :, :, 0] = states[0:2]
        u = np.empty((2, M, S))
        uv = u.reshape(2, n)
        Ts, sub = self.Ts, self.substeps
        for k in range(1, (J - 1) * step + 1):
            u[...] = self.U[k - 1][:, None, :]
            plant.rk4(x, uv, None, None, Ts, sub)
            if k % step == 0:
                out[:, :, :, k // step] = x[0:2].reshape(2, M, S)
        return out
