"""A model-based plausibility monitor that detects a stuck sensor and names it.

A stuck sensor keeps reporting the value it had when it stuck (the bridge has no status bit
for it, ``trms_link/fake.py``'s ``stuck`` switch models it). Neither a frozen count nor the
estimator's disturbance estimate is evidence on its own: a regulated beam can sit inside one
encoder count for 20 s and more (docs/monitor.md), and the estimator explains a missing
motion away as a disturbance. What a stuck sensor cannot fake is the *motion that the other
evidence implies while its reading stands still*. Per sensor the monitor keeps a predictor
anchored at the last tick the reading changed:

- **Encoders** (yaw, pitch): the axis's angle and rate, from the estimator's values at the
  anchor, propagated with the rig model's acceleration (eq. 69 with the reaction torques,
  ``hil.plant.make_rhs``) driven by the rotor voltages that the applied input implies through
  the rotor lag, the other axis's estimate, and the axis's own disturbance acceleration as it
  was at the anchor (a slow residual of the estimate, so the model's error at that operating
  point is carried along, not mistaken for motion).
- **Tachos** (tail, main): the rotor speed that the applied input implies through the rotor
  lag and the linear speed map, plus the tacho's offset from that model as it was at the
  anchor (which absorbs an error of the speed gain or of the lag).

While a reading has not changed for at least ``min_frozen_s`` and its predictor is more than
a threshold away from it (degrees for an encoder, a fraction of the full-scale rotor speed for
a tacho), :meth:`PlausibilityMonitor.update` returns a one-line reason naming the sensor. A
reading that changes re-anchors its predictor, so a healthy sensor is never compared with a
long open-loop prediction: the only open-loop stretch is the one the reading itself claims.

Pure: no I/O, no clock, no globals. All that changes lives in the :class:`MonitorState`
record. The per-tick part is a comparison of four readings and the exact rotor-lag step; the
model part runs every ``decimation`` ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil.plant import NO_DISTURBANCE, TrmsParams, make_rhs

__all__ = ["MonitorSettings", "MonitorState", "PlausibilityMonitor", "SENSOR_NAMES"]

SENSOR_NAMES = ("enc_yaw", "enc_pitch", "tacho_tail", "tacho_main")
"""The sensors in the order of a sample (and of ``si``), as ``trms_link.fake.SENSORS``."""


@dataclass(frozen=True)
class MonitorSettings:
    """Thresholds of the monitor (config section ``monitor``, docs/monitor.md says why).

    Parameters
    ----------
    encoder_threshold_deg : float
        Alarm when an encoder's predictor is this far from its frozen reading (deg).
    tacho_threshold_fraction : float
        Alarm when a tacho's predictor is this far from its frozen reading, as a fraction of
        the rotor's full-scale speed (the speed at the full input ``input_limit_v``).
    min_frozen_s : float
        A reading must have stood still at least this long (s) before it can be suspected.
    disturbance_time_constant_s : float
        Time constant (s) of the low-pass residual that gives each axis's disturbance
        acceleration (rad/s^2) and each tacho's offset from the rotor model (rad/s).
    decimation : int
        The model part runs every this many ticks.
    """

    encoder_threshold_deg: float = 5.0
    tacho_threshold_fraction: float = 0.1
    min_frozen_s: float = 0.2
    disturbance_time_constant_s: float = 1.0
    decimation: int = 10


@dataclass
class MonitorState:
    """Everything the monitor changes, one record per run (copy with :meth:`copy`).

    Attributes
    ----------
    started : bool
        False until the first sample.
    last : list of float
        The previous reading of each sensor, SI (rad, rad, rad/s, rad/s).
    frozen_ticks : list of int
        Ticks each reading has stood still since it last changed.
    pending_ticks : list of int
        Ticks since each predictor was last advanced.
    pred : list of float
        Predictors: ``[yaw, yaw_rate, pitch, pitch_rate, omega_tail, omega_main]`` (rad,
        rad/s, rad/s). For a tacho the entry is the anchored offset (rad/s), added to the
        rotor model's speed.
    held_d : list of float
        Disturbance accelerations (rad/s^2) held at each encoder's anchor.
    u_model : list of float
        The rotor model's lagged voltages ``(u_tail, u_main)`` (V).
    u_prev : list of float
        The input in effect over the last interval (V).
    d : list of float
        Low-pass disturbance accelerations of the axes (rad/s^2), from the estimate.
    bias : list of float
        Low-pass offsets ``omega_tacho - k u_model`` of the tachos (rad/s).
    rate_prev : list of float
        The estimated beam rates at the last model step (rad/s).
    accel_prev : list of float
        The model's beam accelerations at the last model step (rad/s^2).
    phase : int
        Ticks since the last model step.
    peak : list of float
        Per sensor, the largest distance of its predictor from its reading seen while the
        reading stood still for ``min_frozen_s`` or more, as a fraction of its threshold
        (an alarm at 1): how close a healthy run came.
    alarm : str or None
        The first reason returned (the monitor keeps returning it).
    """

    started: bool = False
    last: list[float] = field(default_factory=lambda: [0.0] * 4)
    frozen_ticks: list[int] = field(default_factory=lambda: [0] * 4)
    pending_ticks: list[int] = field(default_factory=lambda: [0] * 4)
    pred: list[float] = field(default_factory=lambda: [0.0] * 6)
    held_d: list[float] = field(default_factory=lambda: [0.0, 0.0])
    u_model: list[float] = field(default_factory=lambda: [0.0, 0.0])
    u_prev: list[float] = field(default_factory=lambda: [0.0, 0.0])
    d: list[float] = field(default_factory=lambda: [0.0, 0.0])
    bias: list[float] = field(default_factory=lambda: [0.0, 0.0])
    rate_prev: list[float] = field(default_factory=lambda: [0.0, 0.0])
    accel_prev: list[float] = field(default_factory=lambda: [0.0, 0.0])
    phase: int = 0
    peak: list[float] = field(default_factory=lambda: [0.0] * 4)
    alarm: str | None = None

    def copy(self) -> MonitorState:
        return MonitorState(self.started, list(self.last), list(self.frozen_ticks),
                            list(self.pending_ticks), list(self.pred), list(self.held_d),
                            list(self.u_model), list(self.u_prev), list(self.d),
                            list(self.bias), list(self.rate_prev), list(self.accel_prev),
                            self.phase, list(self.peak), self.alarm)


class PlausibilityMonitor:
    """Stuck-sensor monitor for the TRMS (see the module docstring for what it checks).

    Parameters
    ----------
    params : TrmsParams
        The nominal model (the controller's and the estimator's).
    sample_time_s : float
        Tick period (s).
    settings : MonitorSettings
        Thresholds.
    """

    def __init__(self, params: TrmsParams, sample_time_s: float,
                 settings: MonitorSettings | None = None):
        s = settings if settings is not None else MonitorSettings()
        if not (s.encoder_threshold_deg > 0 and s.tacho_threshold_fraction > 0
                and s.min_frozen_s >= 0 and s.disturbance_time_constant_s > 0
                and s.decimation >= 1):
            raise ValueError(f"invalid monitor settings: {s}")
        self.params = params
        self.settings = s
        self.Ts = sample_time_s
        self._rhs = make_rhs(params)
        self._ar = (math.exp(-sample_time_s / params.tail.time_constant_s),
                    math.exp(-sample_time_s / params.main.time_constant_s))
        self._k = (params.tail.speed_gain, params.main.speed_gain)
        lim = params.input_limit_v
        self.full_scale_rad_s = (params.tail.speed_gain * lim, params.main.speed_gain * lim)
        """Rotor speeds at the full input (rad/s), the tachos' 100 %."""
        self._enc_th = math.radians(s.encoder_threshold_deg)
        self._tacho_th = tuple(s.tacho_threshold_fraction * f for f in self.full_scale_rad_s)
        self._min_frozen = max(1, int(math.ceil(s.min_frozen_s / sample_time_s - 1e-9)))
        self._n = s.decimation
        self._tau = s.disturbance_time_constant_s

    def initial_state(self) -> MonitorState:
        return MonitorState()

    def update(self, st: MonitorState, k: int, si: tuple[float, float, float, float],
               u_in_effect: tuple[float, float], x_hat: list[float],
               steps: int = 1) -> str | None:
        """Fold in one sample; returns ``None`` or a one-line reason naming the stuck sensor.

        Parameters
        ----------
        st : MonitorState
            The record to update.
        k : int
            Tick index of the sample (only used in messages).
        si : (float, float, float, float)
            ``(yaw rad, pitch rad, omega_tail rad/s, omega_main rad/s)`` as measured now.
        u_in_effect : (float, float)
            The voltages on the outputs from this sample on (V), as the device reports them.
        x_hat : list of float
            The estimator's 6-state estimate after this sample (``hil.plant`` order).
        steps : int
            Ticks since the previous call (more than one when samples were lost).

        Returns
        -------
        str or None
            Once a sensor is suspected, the same reason on every later call.
        """
        if st.alarm is not None:
            return st.alarm
        if not st.started:
            self._start(st, si, u_in_effect, x_hat)
            return None
        # The rotor lag, exact for a held input: the input in effect before this sample for
        # the first tick, the one this sample reports for the lost ones (as the estimator).
        um = st.u_model
        up = st.u_prev
        at, am = self._ar
        um[0] = at * um[0] + (1.0 - at) * up[0]
        um[1] = am * um[1] + (1.0 - am) * up[1]
        if steps > 1:
            bt, bm = at ** (steps - 1), am ** (steps - 1)
            um[0] = bt * um[0] + (1.0 - bt) * u_in_effect[0]
            um[1] = bm * um[1] + (1.0 - bm) * u_in_effect[1]
        up[0] = u_in_effect[0]
        up[1] = u_in_effect[1]
        last, fro, pend = st.last, st.frozen_ticks, st.pending_ticks
        for i in range(4):
            v = si[i]
            if v != last[i]:
                last[i] = v
                fro[i] = 0
                pend[i] = 0
                self._anchor(st, i, x_hat)
            else:
                fro[i] += steps
                pend[i] += steps
        st.phase += steps
        if st.phase < self._n:
            return None
        dt = st.phase * self.Ts
        st.phase = 0
        return self._model_step(st, k, dt, x_hat)

    # --- internals ---------------------------------------------------------------------------

    def _start(self, st: MonitorState, si, u, x_hat) -> None:
        st.started = True
        st.last[:] = si
        kt, km = self._k
        # The rotor model starts where the tachos put the rotors.
        st.u_model[:] = [si[2] / kt, si[3] / km]
        st.u_prev[:] = [u[0], u[1]]
        st.rate_prev[:] = [x_hat[2], x_hat[3]]
        a = self._accel(x_hat[0], x_hat[1], x_hat[2], x_hat[3], st.u_model, u)
        st.accel_prev[:] = a
        for i in range(4):
            self._anchor(st, i, x_hat)

    def _anchor(self, st: MonitorState, i: int, x_hat) -> None:
        """Restart sensor ``i``'s predictor from the current estimate (its reading moved)."""
        p = st.pred
        if i < 2:
            p[2 * i] = x_hat[i]
            p[2 * i + 1] = x_hat[2 + i]
            st.held_d[i] = st.d[i]
        else:
            p[2 + i] = st.bias[i - 2]

    def _accel(self, yaw, pitch, yaw_rate, pitch_rate, u_model, u) -> tuple[float, float]:
        d = self._rhs((yaw, pitch, yaw_rate, pitch_rate, u_model[0], u_model[1]),
                      u[0], u[1], NO_DISTURBANCE)
        return d[2], d[3]

    def _model_step(self, st: MonitorState, k: int, dt: float, x_hat) -> str | None:
        Ts = self.Ts
        um, u = st.u_model, st.u_prev
        # Slow residuals: the axes' disturbance accelerations and the tachos' offsets.
        lp = 1.0 - math.exp(-dt / self._tau)
        ap = st.accel_prev
        rp = st.rate_prev
        d = st.d
        d[0] += lp * ((x_hat[2] - rp[0]) / dt - ap[0] - d[0])
        d[1] += lp * ((x_hat[3] - rp[1]) / dt - ap[1] - d[1])
        rp[0], rp[1] = x_hat[2], x_hat[3]
        ap[0], ap[1] = self._accel(x_hat[0], x_hat[1], x_hat[2], x_hat[3], um, u)
        kt, km = self._k
        last = st.last
        b = st.bias
        b[0] += lp * (last[2] - kt * um[0] - b[0])
        b[1] += lp * (last[3] - km * um[1] - b[1])
        # Predictors of the readings that stood still since the last model step.
        pend, fro, p = st.pending_ticks, st.frozen_ticks, st.pred
        mf = self._min_frozen
        reason = None
        for i in (0, 1):
            n = pend[i]
            if n == 0:
                continue
            pend[i] = 0
            h = n * Ts
            j = 2 * i
            # Semi-implicit Euler over the interval: the other axis from the estimate.
            if i == 0:
                a = self._accel(p[0], x_hat[1], p[1], x_hat[3], um, u)[0]
            else:
                a = self._accel(x_hat[0], p[2], x_hat[2], p[3], um, u)[1]
            p[j + 1] += h * (a + st.held_d[i])
            p[j] += h * p[j + 1]
            off = p[j] - last[i]
            if fro[i] < mf:
                continue
            q = abs(off) / self._enc_th
            if q > st.peak[i]:
                st.peak[i] = q
            if reason is None and q > 1.0:
                axis = ("yaw", "pitch")[i]
                reason = (f"{SENSOR_NAMES[i]} looks stuck: the reading has stayed at "
                          f"{math.degrees(last[i]):.1f}° for {fro[i] * Ts:.1f} s while the "
                          f"applied input, the tachos and the model put the {axis} "
                          f"{math.degrees(off):+.1f}° away (t = {k * Ts:.3f} s)")
        for i in (2, 3):
            if pend[i] == 0:
                continue
            pend[i] = 0
            r = i - 2
            off = self._k[r] * um[r] + p[2 + i] - last[i]
            if fro[i] < mf:
                continue
            q = abs(off) / self._tacho_th[r]
            if q > st.peak[i]:
                st.peak[i] = q
            if reason is None and q > 1.0:
                rotor = ("tail", "main")[r]
                fs = self.full_scale_rad_s[r]
                reason = (f"{SENSOR_NAMES[i]} looks stuck: the reading has stayed at "
                          f"{last[i]:.1f} rad/s for {fro[i] * Ts:.1f} s while the applied "
                          f"input and the {rotor} rotor's lag put the rotor "
                          f"{off:+.1f} rad/s ({100 * off / fs:+.0f} % of full scale) away "
                          f"(t = {k * Ts:.3f} s)")
        if reason is not None:
            st.alarm = reason
        return reason
