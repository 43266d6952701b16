"""State estimation from what the rig measures: encoder angles and tacho rotor speeds.

The controller needs the beam rates (not measured) and the lagged rotor voltages (not
measured). Design, chosen by measurement (docs/controller.md):

- **Beam axes**: per axis a three-state observer on ``(angle, rate, d)``, driven by the
  *nominal model's* acceleration ``a = f1(x) + g1(x) rho1(x3)`` as a known input and with
  ``d`` a constant-acceleration disturbance state:
  ``angle' = rate``, ``rate' = a + d``, ``d' = 0``. The gain puts all three poles of the
  error dynamics at ``exp(-bandwidth Ts)`` (Ackermann). Using the known input is what keeps
  the rate estimate both quiet and unlagged: a filtered differentiator of the same noise
  level lags by about ``2/bandwidth``, and every millisecond of lag in ``x2`` enters ``u``
  through ``A2``, the observer gain and the command-filter derivative.
- **Rotors**: the first-order lag ``u' = (U - u)/T`` is integrated exactly with the applied
  input (the device reports it in every sample), and corrected towards the tacho reading
  ``omega / k_omega`` with a slow gain ``tacho_blend_per_s`` so that a wrong ``T`` cannot
  make the estimate drift away.
- **Thrust gain** (``thrust_gain_rate``, on for the tail by default): the prediction scales the
  model's thrust acceleration ``b = g1(x) rho1(x3)`` of each rotor by an estimated
  ``1 + theta`` (the true map's slope over the model's, in ``THRUST_GAIN_RANGE``), learnt by a
  gradient step on what the axis observer had to add to the prediction,
  ``theta += rate Ts b_f (d + K1 nu / Ts)``, ``b_f`` the regressor ``b`` through the
  observer's own error dynamics (what ``d + K1 nu / Ts`` would be for an acceleration error
  ``b``). A thrust-map error is a disturbance proportional to the loop's own thrust; the
  constant ``d`` can follow it only at the observer's bandwidth, ``theta`` follows it as fast
  as the rotor state moves (docs/controller.md, *Robustness: the tail-map case*).

Pure: ``update`` takes the measurements and returns the estimate; all that changes is in the
``EstimatorState`` record. ``predict`` may run the model part of the next ``update`` early
(a loop does it after sending its command); the result is the same.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["EstimatorState", "TrmsEstimator", "observer_gain", "THRUST_GAIN_RANGE"]

THRUST_GAIN_RANGE = (0.1, 2.0)
"""The range of the estimated thrust-gain ratio ``1 + theta`` (projection of the gradient)."""


def observer_gain(Ts: float, bandwidth_rad_s: float) -> tuple[float, float, float]:
    """Gain ``K`` of the current-form observer ``x = x- + K (y - H x-)`` for the model
    ``(angle, rate, d)`` sampled at ``Ts``, placing all error poles at ``exp(-bw Ts)``."""
    F = np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    lam = math.exp(-bandwidth_rad_s * Ts)
    C = H @ F
    obs = np.vstack([C, C @ F, C @ F @ F])
    eye = np.eye(3)
    phi = (F - lam * eye) @ (F - lam * eye) @ (F - lam * eye)
    K = phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
    eig = np.linalg.eigvals((eye - np.outer(K, H)) @ F)
    if not np.allclose(eig, lam, atol=1e-3):  # pragma: no cover - a numerical guard
        raise ArithmeticError(f"observer pole placement failed: {eig}")
    return float(K[0]), float(K[1]), float(K[2])


@dataclass
class EstimatorState:
    """The estimate ``x`` (6 states as ``hil.plant``), the disturbance accelerations ``d`` of
    the axis observers (rad/s^2), and the input that was in effect over the last interval."""

    x: list[float] = field(default_factory=lambda: [0.0] * 6)
    d: list[float] = field(default_factory=lambda: [0.0, 0.0])
    u_prev: list[float] = field(default_factory=lambda: [0.0, 0.0])
    started: bool = False
    predicted: tuple[float, ...] | None = None
    """One tick ahead of ``x`` with ``u_prev`` (``TrmsEstimator.predict``), until the next
    sample folds it in: ``(yaw, pitch, yaw_rate, pitch_rate, u_tail, u_main)``."""
    theta: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Estimated relative thrust-gain error of each rotor: the true thrust is ``1 + theta``
    times the model's (``thrust_gain_rate``; 0 where it is off)."""
    filt: list[list[float]] = field(
        default_factory=lambda: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    """Per axis the observer's error dynamics ``(angle, rate, d)`` driven by ``b``: the
    regressor filtered as the observer filters an acceleration error."""
    b: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """The model's thrust accelerations ``g1 rho1`` (rad/s^2) at the state the last
    prediction started from (with ``thrust_gain_rate`` only)."""

    def copy(self) -> EstimatorState:
        return EstimatorState(list(self.x), list(self.d), list(self.u_prev), self.started,
                              self.predicted, list(self.theta), [list(r) for r in self.filt],
                              list(self.b))


class TrmsEstimator:
    """Estimator of the full TRMS state from ``(yaw, pitch, omega_tail, omega_main)``.

    Parameters
    ----------
    accel : callable ``(x) -> (a_yaw, a_pitch)``
        The nominal model's beam accelerations (rad/s^2), without the disturbance.
    sample_time_s : float
        Tick period (s).
    bandwidth_rad_s : float
        Pole location of the axis observers (rad/s).
    tacho_blend_per_s : float
        Rate (1/s) at which the rotor-voltage estimate is pulled towards the tacho reading.
    time_constants_s : (float, float)
        Rotor lags ``(T_tr, T_mr)`` (s).
    speed_gains : (float, float)
        Rotor speed per volt ``(k_tail, k_main)`` (rad/s/V), to read the tacho as a voltage.
    deadband_rad : float
        Innovation dead band (rad).
    thrust_accel : callable ``(x) -> (b_yaw, b_pitch)``, optional
        The model's thrust accelerations ``g1(x) rho1(x3)`` (rad/s^2); needed with a
        ``thrust_gain_rate``.
    thrust_gain_rate : (float, float)
        Adaptation rate of the thrust-gain estimate per rotor (tail, main; s^3/rad^2); 0 off.
    """

    def __init__(self, accel: Callable, sample_time_s: float, bandwidth_rad_s: float,
                 tacho_blend_per_s: float, time_constants_s: tuple[float, float],
                 speed_gains: tuple[float, float], deadband_rad: float = 0.0,
                 thrust_accel: Callable | None = None,
                 thrust_gain_rate: tuple[float, float] = (0.0, 0.0)):
        self.accel = accel
        self.thrust_accel = thrust_accel
        self.adapt = any(thrust_gain_rate)
        if self.adapt and thrust_accel is None:
            raise ValueError("a thrust_gain_rate needs thrust_accel")
        self._grts = tuple(float(g) * sample_time_s for g in thrust_gain_rate)
        self._theta_lo, self._theta_hi = (r - 1.0 for r in THRUST_GAIN_RANGE)
        self.deadband = deadband_rad
        self.Ts = sample_time_s
        self.K = observer_gain(sample_time_s, bandwidth_rad_s)
        self.bandwidth_rad_s = bandwidth_rad_s
        self._ar = tuple(math.exp(-sample_time_s / T) for T in time_constants_s)
        self._lr = 1.0 - math.exp(-tacho_blend_per_s * sample_time_s)
        self._inv_k = tuple(1.0 / k for k in speed_gains)

    def initial_state(self) -> EstimatorState:
        return EstimatorState()

    def predict(self, st: EstimatorState) -> None:
        """Predict the state at the next sample, ahead of it.

        The prediction needs only this estimate and the input in effect, so a loop can run it
        after its command has gone out, off the round trip; :meth:`update` then only corrects.
        Optional: ``update`` predicts itself when this was not called, with the same
        arithmetic, so the estimates are the same either way.
        """
        if st.started and st.predicted is None:
            st.predicted = self._predict(st, st.x, st.u_prev)

    def _predict(self, st: EstimatorState, x: list[float], u) -> tuple[float, ...]:
        a_h, a_v = self.accel(x, u)
        d = st.d
        if self.adapt:
            b = st.b
            b[0], b[1] = self.thrust_accel(x)
            th = st.theta
            a_h += th[0] * b[0]
            a_v += th[1] * b[1]
        Ts = self.Ts
        ar_t, ar_m = self._ar
        tot_h, tot_v = a_h + d[0], a_v + d[1]
        return (x[0] + Ts * x[2] + 0.5 * Ts * Ts * tot_h,
                x[1] + Ts * x[3] + 0.5 * Ts * Ts * tot_v,
                x[2] + Ts * tot_h, x[3] + Ts * tot_v,
                ar_t * x[4] + (1.0 - ar_t) * u[0], ar_m * x[5] + (1.0 - ar_m) * u[1])

    def update(self, st: EstimatorState, yaw: float, pitch: float, w_tail: float,
               w_main: float, u_in_effect: tuple[float, float], steps: int = 1) -> list[float]:
        """Fold in one sample; returns the estimate (a fresh list, safe to keep).

        ``u_in_effect`` is the input applied from this sample on (as the device reports it);
        it is used for the prediction to the next sample. ``steps`` is the number of ticks
        since the previous sample (more than one when samples were lost or skipped): the
        prediction runs that many ticks, the first with the input that was in effect before
        and the later ones with the command that answered the last sample, which this sample
        reports as in effect.
        """
        x = st.x
        it, im = self._inv_k
        if not st.started:
            x[:] = [yaw, pitch, 0.0, 0.0, w_tail * it, w_main * im]
            st.started = True
        else:
            pred = st.predicted
            if pred is None:
                pred = self._predict(st, x, st.u_prev)
            if steps > 1:
                # Open-loop over the lost ticks, then one more prediction to this sample.
                x[:] = pred
                for _ in range(steps - 2):
                    x[:] = self._predict(st, x, u_in_effect)
                pred = self._predict(st, x, u_in_effect)
            k0, k1, k2 = self.K
            d = st.d
            lr = self._lr
            ang_h, ang_v, rate_h, rate_v, ut, um = pred
            x[4] = ut + lr * (w_tail * it - ut)
            x[5] = um + lr * (w_main * im - um)
            db = self.deadband
            nu = yaw - ang_h
            if db:
                nu = nu - db if nu > db else (nu + db if nu < -db else 0.0)
            x[0] = ang_h + k0 * nu
            x[2] = rate_h + k1 * nu
            d[0] += k2 * nu
            nu_h = nu
            nu = pitch - ang_v
            if db:
                nu = nu - db if nu > db else (nu + db if nu < -db else 0.0)
            x[1] = ang_v + k0 * nu
            x[3] = rate_v + k1 * nu
            d[1] += k2 * nu
            if self.adapt:
                # The gradient step on what the observer added to the prediction (its d and
                # this tick's rate correction, as accelerations) against the regressor as the
                # observer sees it (its error dynamics driven by b: the same filter on both,
                # so that their product does not change sign above the bandwidth), projected
                # on the range.
                # A rotor whose rate is 0 keeps theta 0 exactly: its filter is not run.
                th, b, f, Ts = st.theta, st.b, st.filt, self.Ts
                lo, hi = self._theta_lo, self._theta_hi
                for j, grt, nu_j in ((0, self._grts[0], nu_h), (1, self._grts[1], nu)):
                    if not grt:
                        continue
                    fj = f[j]
                    ea, er, dv = fj
                    w = b[j] - dv
                    pa = ea + Ts * er + 0.5 * Ts * Ts * w
                    pr = er + Ts * w
                    dv = dv + k2 * pa
                    fj[0], fj[1], fj[2] = pa - k0 * pa, pr - k1 * pa, dv
                    t = th[j] + grt * (dv + k1 * pa / Ts) * (d[j] + k1 * nu_j / Ts)
                    th[j] = lo if t < lo else (hi if t > hi else t)
        st.predicted = None
        st.u_prev = [u_in_effect[0], u_in_effect[1]]
        return list(x)
