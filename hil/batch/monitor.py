"""The stuck-sensor monitor over many points: :meth:`hil.monitor.PlausibilityMonitor.update`
(one sample per tick) on arrays, with its arithmetic and its messages.

Every point starts at tick 0 and samples every tick, so the model step's phase is common to
the batch (``monitor.decimation`` is in the batch key); which sensors re-anchor, which
predictors advance and which alarm are masks over the points. The scalar monitor counts, per
sensor, the ticks its reading has stood still and the ticks since its predictor last
advanced; here each is the distance to a tick (the reading's last change; that change or the
last model step, whichever is later), which is the same count. The first alarm of a point is
formatted exactly as the scalar monitor formats it (the sensor order yaw, pitch, tail, main
decides which one, as there).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hil.batch.model import PerPoint, PlantArrays, at, pair, per_point
from hil.monitor import SENSOR_NAMES, PlausibilityMonitor

__all__ = ["MonitorArrays"]

_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide


class MonitorArrays(PerPoint):
    """The plausibility monitor of every point.

    Parameters
    ----------
    monitors : sequence of PlausibilityMonitor
        Each point's monitor (``hil.build.monitor``), all with the same decimation.
    model : PlantArrays
        Eq. 69 of each point's nominal plant (the monitor's ``make_rhs(params)``).
    """

    def __init__(self, monitors: Sequence[PlausibilityMonitor], model: PlantArrays):
        self.n = n = len(monitors)
        m0 = monitors[0]
        self.model = model
        self.Ts = Ts = m0.Ts
        self.decimation = m0._n
        self.dt = dt = self.decimation * Ts
        self.LP = per_point([1.0 - math.exp(-dt / m._tau) for m in monitors])
        self.AR = pair([m._ar[0] for m in monitors], [m._ar[1] for m in monitors])
        self.OAR = pair([1.0 - m._ar[0] for m in monitors], [1.0 - m._ar[1] for m in monitors])
        self.KS = pair([m._k[0] for m in monitors], [m._k[1] for m in monitors])
        self.ENC = per_point([m._enc_th for m in monitors])
        self.TACHO = pair([m._tacho_th[0] for m in monitors], [m._tacho_th[1] for m in monitors])
        self.FULL = pair([m.full_scale_rad_s[0] for m in monitors],
                         [m.full_scale_rad_s[1] for m in monitors])
        self.MF = np.array([m._min_frozen for m in monitors], dtype=np.int64)
        self.phase = 0
        self.last = np.zeros((4, n))
        self.changed_at = np.zeros((4, n), dtype=np.int64)  # tick of each reading's change
        self.stepped_at = 0                                 # tick of the last model step
        self.frozen = np.zeros((4, n), dtype=np.int64)
        self.pending = np.zeros((4, n), dtype=np.int64)
        for name in ("pa", "pr", "held_d", "po", "u_model", "u_prev", "d", "bias", "rate_prev",
                     "accel_prev", "T", "T2", "A"):
            setattr(self, name, np.zeros((2, n)))
        self.XT = np.zeros((6, n))
        self.changed = np.zeros((4, n), dtype=bool)
        self.M = np.zeros((2, n), dtype=bool)
        self.C = np.zeros((2, n), dtype=bool)

    def _accel(self, yaw, pitch, yaw_rate, pitch_rate, out: np.ndarray,
               same_rotors: bool = False) -> None:
        """The monitor's ``_accel``: eq. 69's beam accelerations at the given angles and rates
        with the rotor model's voltages, driven by the input in effect (``same_rotors``:
        neither changed since the last call)."""
        XT = self.XT
        np.copyto(XT[0], yaw)
        np.copyto(XT[1], pitch)
        np.copyto(XT[2], yaw_rate)
        np.copyto(XT[3], pitch_rate)
        if not same_rotors:
            np.copyto(XT[4:6], self.u_model)
        self.model.beam(XT, self.u_prev, None, None, out, same_rotors)

    def start(self, si: np.ndarray, u: np.ndarray, x_hat: np.ndarray) -> None:
        """The first sample (``_start``): the rotor model from the tachos, every anchor set."""
        np.copyto(self.last, si)
        _div(si[2:4], self.KS, self.u_model)
        np.copyto(self.u_prev, u)
        np.copyto(self.rate_prev, x_hat[2:4])
        self._accel(x_hat[0], x_hat[1], x_hat[2], x_hat[3], self.accel_prev)
        np.copyto(self.pa, x_hat[0:2])
        np.copyto(self.pr, x_hat[2:4])
        np.copyto(self.held_d, self.d)
        np.copyto(self.po, self.bias)

    def update(self, k: int, si: np.ndarray, u: np.ndarray,
               x_hat: np.ndarray) -> list[tuple[int, str]]:
        """Fold in the sample of tick ``k`` (``si`` 4 x n, ``u`` the input in effect 2 x n,
        ``x_hat`` the estimate 6 x n); returns ``(point, reason)`` of the points that alarm."""
        T, T2 = self.T, self.T2
        um, up = self.u_model, self.u_prev
        _mul(self.AR, um, T)
        _mul(self.OAR, up, T2)
        _add(T, T2, um)                      # at um + (1 - at) up
        np.copyto(up, u)
        ch, last = self.changed, self.last
        np.not_equal(si, last, ch)
        np.copyto(last, si, where=ch)
        np.copyto(self.changed_at, k, where=ch)
        enc = ch[0:2]
        np.copyto(self.pa, x_hat[0:2], where=enc)
        np.copyto(self.pr, x_hat[2:4], where=enc)
        np.copyto(self.held_d, self.d, where=enc)
        np.copyto(self.po, self.bias, where=ch[2:4])
        self.phase += 1
        if self.phase < self.decimation:
            return []
        self.phase = 0
        return self._model_step(k, x_hat)

    def _model_step(self, k: int, x_hat: np.ndarray) -> list[tuple[int, str]]:
        T, T2, A, M, C = self.T, self.T2, self.A, self.M, self.C
        dt, Ts, LP = self.dt, self.Ts, self.LP
        d, rp, ap, b, um = self.d, self.rate_prev, self.accel_prev, self.bias, self.u_model
        last = self.last
        _sub(x_hat[2:4], rp, T)
        _div(T, dt, T)
        _sub(T, ap, T)
        _sub(T, d, T)
        _mul(LP, T, T)
        _add(d, T, d)                        # d += lp ((x' - rp)/dt - ap - d)
        np.copyto(rp, x_hat[2:4])
        self._accel(x_hat[0], x_hat[1], x_hat[2], x_hat[3], ap)
        _mul(self.KS, um, T)
        _sub(last[2:4], T, T)
        _sub(T, b, T)
        _mul(LP, T, T)
        _add(b, T, b)                        # b += lp (last - k um - b)
        frozen, pending, ca = self.frozen, self.pending, self.changed_at
        _sub(k, ca, frozen)                  # ticks the reading has stood still
        np.maximum(ca, self.stepped_at, out=pending)
        _sub(k, pending, pending)            # ticks since its predictor moved (0: it moved now)
        self.stepped_at = k
        mf = self.MF
        alarms: dict[int, str] = {}
        # Encoders: the predictors of readings that stood still since the last model step.
        np.not_equal(pending[0:2], 0, M)
        H = pending[0:2] * Ts                # h = n Ts
        pa, pr = self.pa, self.pr
        self._accel(pa[0], x_hat[1], pr[0], x_hat[3], A, same_rotors=True)
        yaw_a = A[0].copy()
        self._accel(x_hat[0], pa[1], x_hat[2], pr[1], A, same_rotors=True)
        A[0] = yaw_a
        _add(A, self.held_d, A)
        _mul(H, A, A)
        _add(pr, A, T)
        np.copyto(pr, T, where=M)            # p' += h (a + held_d)
        _mul(H, pr, T)
        _add(pa, T, T)
        np.copyto(pa, T, where=M)            # p += h p'
        _sub(pa, last[0:2], T)               # off
        np.greater_equal(frozen[0:2], mf, C)
        C &= M
        _div(np.abs(T), self.ENC, T2)
        C &= T2 > 1.0
        if C.any():
            for i in (0, 1):
                for p in np.flatnonzero(C[i]):
                    p = int(p)
                    if p not in alarms:
                        alarms[p] = self._encoder_reason(i, p, float(T[i, p]), k)
        # Tachos: the rotor model's speed plus the anchored offset, against the reading.
        np.not_equal(pending[2:4], 0, M)
        _mul(self.KS, um, T)
        _add(T, self.po, T)
        _sub(T, last[2:4], T)                # off = k um + p - last
        np.greater_equal(frozen[2:4], mf, C)
        C &= M
        _div(np.abs(T), self.TACHO, T2)
        C &= T2 > 1.0
        if C.any():
            for r in (0, 1):
                for p in np.flatnonzero(C[r]):
                    p = int(p)
                    if p not in alarms:
                        alarms[p] = self._tacho_reason(r, p, float(T[r, p]), k)
        return sorted(alarms.items())

    def _encoder_reason(self, i: int, p: int, off: float, k: int) -> str:
        Ts = self.Ts
        fro = int(self.frozen[i, p])
        axis = ("yaw", "pitch")[i]
        return (f"{SENSOR_NAMES[i]} looks stuck: the reading has stayed at "
                f"{math.degrees(float(self.last[i, p])):.1f}° for {fro * Ts:.1f} s while the "
                f"applied input, the tachos and the model put the {axis} "
                f"{math.degrees(off):+.1f}° away (t = {k * Ts:.3f} s)")

    def _tacho_reason(self, r: int, p: int, off: float, k: int) -> str:
        Ts = self.Ts
        i = 2 + r
        fro = int(self.frozen[i, p])
        rotor = ("tail", "main")[r]
        fs = at(self.FULL, r, p)
        return (f"{SENSOR_NAMES[i]} looks stuck: the reading has stayed at "
                f"{float(self.last[i, p]):.1f} rad/s for {fro * Ts:.1f} s while the applied "
                f"input and the {rotor} rotor's lag put the rotor "
                f"{off:+.1f} rad/s ({100 * off / fs:+.0f} % of full scale) away "
                f"(t = {k * Ts:.3f} s)")
