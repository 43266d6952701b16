"""Decoupled PID per axis, "done right" (Åström & Hägglund, *Advanced PID Control*, ch. 3):
the baseline ``controller.kind: pid`` (docs/controller.md, Baselines).

Yaw drives the tail rotor's voltage, pitch the main rotor's; each axis has its own

    u_j = kp e + I + kd (xd_dot - r_f) + u_ff,    e = xd - angle,    u = sat(u_j), ±limit
    r_f' = (rate - r_f) / derivative_filter_s                (the measured rate, filtered)
    I'   = ki e + (sat(u_j) - u_j) / tracking_s               (back-calculation)

- **Derivative on the measurement**: the D term filters the estimator's rate (``x[2]``,
  ``x[3]``), never a difference of the error, so a step of the reference gives no
  derivative kick. The reference enters it only through its own exact derivative
  ``xd_dot`` (``hil.references``: zero at and between steps, so a step passes no impulse),
  i.e. a setpoint weight of 1 on a derivative that needs no differentiating; a sinusoid is
  then tracked without the derivative's lag (paper_sim2's RMSE over [20, 60): yaw 3.2 deg
  and pitch 2.5 deg with it, 11.7 and 4.5 deg with ``-kd r_f`` alone). The rate's
  first-order filter, time constant ``derivative_filter_s``, is discretised exactly:
  ``r_f,k = a r_f,k-1 + (1 - a) rate_k``, ``a = exp(-Ts / derivative_filter_s)`` (the
  current sample enters at once; the filter starts at the first rate, no transient).
- **Anti-windup by back-calculation**: the integral term ``I`` (V) is driven by ``ki e``
  and by the saturation deficit ``sat(u) - u`` (the saturated output minus the unsaturated
  one) over the tracking time ``tracking_s``. Per tick ``I += Ts ki e + (1 - exp(-Ts /
  tracking_s)) (sat(u) - u)``: the integral of the held error is exact, and the deficit is
  removed by the fraction a first-order relaxation of time constant ``tracking_s`` removes
  in one tick, so no tracking time, however short against the tick, overshoots. An axis
  with ``ki = 0`` has no integral term at all (``I`` stays 0: without an integral action
  there is nothing to wind up, and back-calculation would make an integrator of it).
- **Feed-forward** (``feedforward: true``): on the main rotor the voltage whose steady
  thrust holds the *reference* pitch against gravity on the nominal model,
  ``F_m(u_ff) l_m = g (C sin(pitch_d) - (A - B) cos(pitch_d))`` with ``F_m`` the model's
  thrust map inverted on ``[-input_limit_v, input_limit_v]`` (:func:`hold_voltage`; it
  saturates at the limit when the hold is out of reach). On the tail none: in eq. 69 the
  only steady torque on yaw besides the tail thrust is the main rotor's reaction torque,
  proportional to ``u_main - u_vv`` (the command minus its own lagged voltage), which is
  zero in steady state, so holding any yaw takes zero tail thrust, i.e. 0 V.

The defaults of ``controller.pid`` are :func:`pole_placement_gains` of the preset (their
docstring says the rule), rounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.baselines import Baseline, ControlRecord, DesignError
from hil.plant import RotorMap, TrmsParams

__all__ = ["PidGains", "PidState", "PidController", "AxisModel", "axis_models", "hold_voltage",
           "hold_thrust", "pole_placement_gains"]


def _pair(name: str, value) -> tuple[float, float]:
    v = tuple(float(x) for x in value)
    if len(v) != 2:
        raise DesignError(name, f"needs two values (yaw, pitch), got {len(v)}")
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class PidGains:
    """Gains of the decoupled PID, each ``(yaw, pitch)``.

    ``kp`` (V/rad), ``ki`` (V/(rad s)), ``kd`` (V s/rad), ``derivative_filter_s`` and
    ``tracking_s`` (s); ``feedforward`` adds the gravity hold of the reference pitch.
    """

    kp: tuple[float, float] = (0.0, 0.0)
    ki: tuple[float, float] = (0.0, 0.0)
    kd: tuple[float, float] = (0.0, 0.0)
    derivative_filter_s: tuple[float, float] = (0.02, 0.02)
    tracking_s: tuple[float, float] = (1.0, 1.0)
    feedforward: bool = True

    @classmethod
    def from_section(cls, section: dict) -> PidGains:
        """The gains of a resolved ``controller.pid`` mapping."""
        return cls(kp=_pair("kp", section["kp"]), ki=_pair("ki", section["ki"]),
                   kd=_pair("kd", section["kd"]),
                   derivative_filter_s=_pair("derivative_filter_s",
                                             section["derivative_filter_s"]),
                   tracking_s=_pair("tracking_s", section["tracking_s"]),
                   feedforward=bool(section["feedforward"]))


def hold_thrust(p: TrmsParams, pitch: float) -> float:
    """The main-rotor thrust (N) that holds ``pitch`` (rad) at rest against gravity on the
    model of eq. 69: ``g (C sin(pitch) - (A - B) cos(pitch)) / l_m``."""
    return p.g * (p.C * math.sin(pitch) - (p.A - p.B) * math.cos(pitch)) / p.l_m


def _inverse(r: RotorMap, limit: float):
    """``F -> u``: the rotor map ``r`` inverted on ``[-limit, limit]`` (V), saturating at the
    ends. Closed form for ``split_quadratic`` (the root of ``a s + b s|s| = F / scale`` on the
    branch of ``F``'s sign, in the form without cancellation), bisection otherwise (the map is
    monotone there: ``hil.build.plant_params`` checks Assumption 2)."""
    f_lo, f_hi = r.thrust(-limit), r.thrust(limit)
    if r.kind == "split_quadratic":
        fs, a, bp, nbn, sc = r.full_scale_v, r.a, r.b_pos, -r.b_neg, r.thrust_scale

        def inverse(f: float) -> float:
            if f >= f_hi:
                return limit
            if f <= f_lo:
                return -limit
            g = f / sc
            c = bp if g >= 0.0 else nbn
            u = fs * (2.0 * g / (a + math.sqrt(a * a + 4.0 * c * g)))
            return limit if u > limit else (-limit if u < -limit else u)

        return inverse
    thrust = r.thrust

    def bisect(f: float) -> float:
        if f >= f_hi:
            return limit
        if f <= f_lo:
            return -limit
        lo, hi = -limit, limit
        for _ in range(60):  # 5 V / 2^60: far below a double's resolution of the result
            mid = 0.5 * (lo + hi)
            if thrust(mid) < f:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 4e-16 * limit:
                break
        return 0.5 * (lo + hi)

    return bisect


def hold_voltage(p: TrmsParams):
    """``pitch -> u``: the main-rotor voltage (V) whose steady thrust holds ``pitch`` (rad)
    against gravity on the nominal model (:func:`hold_thrust`, the thrust map inverted on
    ``±p.input_limit_v``; at the limit when the hold is out of reach).

    It remembers its last argument and result (a memo of a pure function, not controller
    state): a constant reference inverts the map once, not every tick."""
    inverse = _inverse(p.main, p.input_limit_v)
    g, C, A_B, lm = p.g, p.C, p.A - p.B, p.l_m
    sin, cos = math.sin, math.cos
    last = [math.nan, 0.0]

    def voltage(pitch: float) -> float:
        if pitch != last[0]:
            last[1] = inverse(g * (C * sin(pitch) - A_B * cos(pitch)) / lm)
            last[0] = pitch
        return last[1]

    return voltage


@dataclass(frozen=True)
class AxisModel:
    """One axis of eq. 69 linearised at rest, with its rotor's lag:
    ``angle'' = -a1 angle' - a0 angle + b u_r``, ``T u_r' = U - u_r``.

    ``a1`` (1/s) friction over inertia, ``a0`` (1/s^2) the gravity stiffness over inertia
    (0 on yaw), ``b`` (rad/s^2 per V) the thrust slope at the trim voltage times the arm over
    the inertia, ``T`` (s) the rotor's lag, ``u_trim`` (V) the voltage the axis rests at.
    """

    a1: float
    a0: float
    b: float
    T: float
    u_trim: float


def axis_models(p: TrmsParams, pitch: float = 0.0) -> tuple[AxisModel, AxisModel]:
    """The yaw and pitch :class:`AxisModel` of ``p`` at rest at ``pitch`` (rad): yaw with the
    tail at 0 V (no thrust holds any yaw), pitch with the main rotor at its gravity hold."""
    s, c = math.sin(pitch), math.cos(pitch)
    jh, jv = p.J_h(pitch), p.J_v
    u_hold = hold_voltage(p)(pitch)
    yaw = AxisModel(a1=p.f_h / jh, a0=0.0, b=p.l_t * c * p.tail.thrust_slope(0.0) / jh,
                    T=p.tail.time_constant_s, u_trim=0.0)
    pitch_axis = AxisModel(a1=p.f_v / jv, a0=p.g * ((p.A - p.B) * s + p.C * c) / jv,
                           b=p.l_m * p.main.thrust_slope(u_hold) / jv,
                           T=p.main.time_constant_s, u_trim=u_hold)
    return yaw, pitch_axis


def _placed(m: AxisModel, damping: float) -> tuple[float, float, float, float]:
    """``(kp, ki, kd, sigma)`` of the placement :func:`pole_placement_gains` describes."""
    sigma = (1.0 / m.T + m.a1) / 4.0
    # Closed loop T s^4 + (1 + T a1) s^3 + (a1 + T a0 + b kd) s^2 + (a0 + b kp) s + b ki,
    # monic: s^4 + c3 s^3 + c2 s^2 + c1 s + c0 = (s + sigma)^2 ((s + sigma)^2 + w^2).
    w2 = sigma * sigma * (1.0 / (damping * damping) - 1.0)
    w2 = max(w2, (m.a0 / m.T - 4.0 * sigma ** 3) / (2.0 * sigma))  # kp >= 0
    c2 = 6.0 * sigma * sigma + w2
    c1 = 4.0 * sigma ** 3 + 2.0 * sigma * w2
    c0 = sigma ** 4 + sigma * sigma * w2
    kp = max(0.0, (m.T * c1 - m.a0) / m.b)
    return kp, m.T * c0 / m.b, (m.T * c2 - m.a1 - m.T * m.a0) / m.b, sigma


def pole_placement_gains(p: TrmsParams, damping: float = 1.0 / math.sqrt(2.0),
                         derivative_filter_s: float = 0.02) -> PidGains:
    """The design rule of the ``controller.pid`` defaults: pole placement on each axis's
    model linearised at the level beam (:func:`axis_models`), with the rotor lag.

    With the derivative on the measurement (its filter neglected) the closed loop of an axis
    is ``s^4 + c3 s^3 + c2 s^2 + c1 s + c0`` with ``c3 = 1/T + a1``: the sum of the poles
    is the plant's, and no PID gain moves it. The fastest decay a PID can then give every
    mode is ``sigma = c3 / 4``, and the rule puts all four poles at that real part: a double
    real pole at ``-sigma`` (the integral's and the lag's modes) and a pair
    ``-sigma ± j w`` damped at ``damping`` (1/sqrt 2), or, where that would take a negative
    ``kp``, as well damped as ``kp >= 0`` allows. Yaw (no stiffness, fast tail rotor):
    ``sigma = 0.69`` 1/s, the pair at 1/sqrt 2. Pitch: ``sigma = 0.20`` 1/s (the main rotor's
    lag of 1.43 s), and gravity's stiffness ``g C / J_v`` alone puts the pendulum at
    1.84 rad/s: any proportional gain raises that frequency at the fixed decay rate, i.e.
    lowers the pair's damping, so the rule gives ``kp = 0`` and the pair at damping 0.08
    (what a PID can do on this axis; the LQR, which feeds back the rotor voltage, is not so
    bound).

    ``tracking_s = 1 / sigma`` (the integral unwinds as fast as the designed modes decay);
    ``derivative_filter_s`` 0.02 s: a corner at 50 rad/s, ten times the estimator's
    default bandwidth, which smooths the rate estimate's quantisation steps and adds no lag
    inside the loop's band.
    """
    yaw, pitch = axis_models(p)
    g = [_placed(m, damping) for m in (yaw, pitch)]
    return PidGains(kp=(g[0][0], g[1][0]), ki=(g[0][1], g[1][1]), kd=(g[0][2], g[1][2]),
                    derivative_filter_s=(derivative_filter_s, derivative_filter_s),
                    tracking_s=(1.0 / g[0][3], 1.0 / g[1][3]), feedforward=True)


@dataclass
class PidState(ControlRecord):
    """The PID's state (the integral terms and the rate filters) and its record.

    ``integral`` the integral terms ``I`` (V) and ``rate_f`` the filtered measured rates
    (rad/s) of (yaw, pitch); ``started`` false until the first tick has set the filters.
    The record fields (:class:`~hil.baselines.ControlRecord`) hold what
    :class:`PidController` says.
    """

    integral: list[float] | None = None
    rate_f: list[float] | None = None
    started: bool = False

    def __post_init__(self):
        if self.integral is None:
            self.integral = [0.0, 0.0]
        if self.rate_f is None:
            self.rate_f = [0.0, 0.0]

    def copy(self) -> PidState:
        return PidState(z=[list(r) for r in self.z], zbar=[list(r) for r in self.zbar],
                        eps=[list(r) for r in self.eps], xi=[list(r) for r in self.xi],
                        v=[list(r) for r in self.v], vf=[list(r) for r in self.vf],
                        dhat=[list(r) for r in self.dhat], u_requested=list(self.u_requested),
                        pending=self.pending, integral=list(self.integral),
                        rate_f=list(self.rate_f), started=self.started)


class PidController(Baseline):
    """Decoupled PID per axis (module docstring), saturating at ``±params.input_limit_v``.

    What the recording's control fields hold (per axis, yaw / tail first):

    - ``z[0]`` the angle error ``xd - angle`` (rad), ``z[1]`` the rate error
      ``xd_dot - rate`` (rad/s, recorded only: the D term acts on the filtered rate alone);
    - ``xi[1]`` the integral terms ``I`` (V, the back-calculated ones);
    - ``v[0]`` the feedback part ``kp e + I + kd (xd_dot - r_f)`` (V), ``v[1]`` the
      feed-forward part
      (V: the gravity hold on main, 0 on tail and without ``feedforward``);
    - ``u_requested`` their sum, the unsaturated input (V);
    - everything else (``z[2]``, ``zbar``, ``eps``, ``v[2]``, ``vf``, ``dhat``) 0.

    Parameters
    ----------
    params : TrmsParams
        The nominal plant (the feed-forward inverts its main-rotor map).
    gains : PidGains
        Per axis gains.
    sample_time_s : float
        The tick ``Ts`` (s).

    Raises
    ------
    DesignError
        A gain that is negative or a time constant that is not positive (the schema refuses
        those first; this guards direct construction).
    """

    def __init__(self, params: TrmsParams, gains: PidGains, sample_time_s: float):
        for name in ("kp", "ki", "kd"):
            if not all(v >= 0.0 for v in getattr(gains, name)):
                raise DesignError(name, f"must be >= 0, got {list(getattr(gains, name))}")
        for name in ("derivative_filter_s", "tracking_s"):
            if not all(v > 0.0 for v in getattr(gains, name)):
                raise DesignError(name, f"must be > 0 s, got {list(getattr(gains, name))}")
        self.params = params
        self.gains = gains
        self.Ts = Ts = sample_time_s
        self.limit = params.input_limit_v
        self.kp, self.ki, self.kd = gains.kp, gains.ki, gains.kd
        self.feedforward = gains.feedforward
        self.hold = hold_voltage(params)
        self._af = tuple(math.exp(-Ts / tf) for tf in gains.derivative_filter_s)
        self._bf = tuple(1.0 - a for a in self._af)
        self._ti = tuple(Ts * ki for ki in gains.ki)
        self._bt = tuple(1.0 - math.exp(-Ts / tt) if ki > 0.0 else 0.0
                         for tt, ki in zip(gains.tracking_s, gains.ki))

    def initial_state(self) -> PidState:
        """A fresh state: integral terms 0, the rate filters set by the first tick."""
        return PidState()

    def _feedforward(self, pitch_d: float) -> float:
        return self.hold(pitch_d) if self.feedforward else 0.0

    def output(self, st: PidState, t: float, x, xd, xd_dot, u_applied) -> list[float]:
        """This tick's saturated input ``[u_tail, u_main]`` (V) without the state advance
        (arguments as :meth:`step`); ``st.pending`` holds what :meth:`update` needs."""
        if st.pending is not None:
            self.update(st)
        kp0, kp1 = self.kp
        kd0, kd1 = self.kd
        af0, af1 = self._af
        bf0, bf1 = self._bf
        lim = self.limit
        if st.started:
            rf0, rf1 = st.rate_f
            rf0 = af0 * rf0 + bf0 * x[2]
            rf1 = af1 * rf1 + bf1 * x[3]
        else:
            rf0, rf1 = x[2], x[3]
        e0 = xd[0] - x[0]
        e1 = xd[1] - x[1]
        i0, i1 = st.integral
        fb0 = kp0 * e0 + i0 + kd0 * (xd_dot[0] - rf0)
        fb1 = kp1 * e1 + i1 + kd1 * (xd_dot[1] - rf1)
        ff1 = self._feedforward(xd[1])
        v0 = fb0
        v1 = fb1 + ff1
        u0 = -lim if v0 < -lim else (lim if v0 > lim else v0)
        u1 = -lim if v1 < -lim else (lim if v1 > lim else v1)
        st.z[0] = [e0, e1]
        st.z[1] = [xd_dot[0] - x[2], xd_dot[1] - x[3]]
        st.xi[1] = [i0, i1]
        st.v[0] = [fb0, fb1]
        st.v[1] = [0.0, ff1]
        st.u_requested = [v0, v1]
        st.pending = (rf0, rf1, e0, e1, u0 - v0, u1 - v1)
        return [u0, u1]

    def update(self, st: PidState) -> None:
        """Advance ``st`` past the tick :meth:`output` computed (nothing if none is
        pending): the integral terms and the rate filters."""
        if st.pending is None:
            return
        rf0, rf1, e0, e1, w0, w1 = st.pending
        ti0, ti1 = self._ti
        bt0, bt1 = self._bt
        i0, i1 = st.integral
        st.integral = [i0 + ti0 * e0 + bt0 * w0, i1 + ti1 * e1 + bt1 * w1]
        st.rate_f = [rf0, rf1]
        st.started = True
        st.pending = None
