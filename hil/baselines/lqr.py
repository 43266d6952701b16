"""LQI on the model linearised at hover: the baseline ``controller.kind: lqr``
(docs/controller.md, Baselines).

**Design** (at construction, from the nominal plant ``plant.*``):

1. Linearise eq. 69 *with* the reaction torques (``hil.plant.make_rhs``, the rig's model and
   the estimator's default) at hover: pitch ``hover_pitch_deg``, rates 0, the tail at 0 V
   (no thrust holds any yaw) and the main rotor at the voltage that holds the hover pitch
   (:func:`hil.baselines.pid.hold_voltage`), yaw anywhere (it appears nowhere). The full
   model rather than the controller's nominal one: its input enters the beam accelerations
   directly through the reaction torques (``rxn_h (U_main - u_vv)`` on yaw, ``rxn_v (U_tail -
   u_hh)`` on pitch), a coupling a multivariable design can use instead of fighting, and a
   linear design has no observer to absorb what its model leaves out. The Jacobian is
   analytic (:func:`linearise`; the tests check it against central differences of
   ``make_rhs``).
2. Augment with the integrals of the errors ``xi' = xd - angle`` (yaw, pitch): 8 states
   ``(yaw, pitch, yaw_rate, pitch_rate, u_tail, u_main, xi_yaw, xi_pitch)``, 2 inputs.
3. Discretise exactly for the tick (zero-order hold: :func:`hil.baselines.linear.zoh`, the
   exponential of ``[[A, B], [0, 0]] Ts``).
4. Solve the discrete algebraic Riccati equation (structure-preserving doubling,
   :func:`hil.baselines.linear.dare`) with ``Q = diag(q_angle, q_rate, q_rotor,
   q_integral)`` (each a pair, in the state order above) and ``R = diag(r)``;
   ``K = (R + Gamma^T P Gamma)^-1 Gamma^T P Phi``.

A design that cannot work raises :class:`~hil.baselines.DesignError` naming the weight (and
``hil.build.check`` turns it into a ``ConfigError`` naming ``controller.lqr.<weight>``): a
hover the main rotor cannot hold, or a linearisation whose modes the inputs cannot all move
(``hover_pitch_deg``), an integral or another mode on the imaginary axis the cost does not
see (``q_integral``: an integral of weight 0 is a pure integrator no other state depends on,
so no Riccati solution stabilises it; likewise the weight of the state an undetectable mode
lives in), a doubling iteration that does not settle, a closed loop that is not stable or a
residual that is not small (``q_angle``).

**Control** per tick, with the trim and the reference state of the reference pitch (the
nonlinear gravity hold of :mod:`hil.baselines.pid`, not the hover's):

    u = u_trim - K [x - x_ref; xi],    u_trim = (0, hold(pitch_d)),
    x_ref = (yaw_d, pitch_d, yaw_d', pitch_d', 0, hold(pitch_d)),    u = sat(u) at ±limit
    xi_{k+1} = xi_k + Ts (xd - angle)_k        unless that deepens a saturation (below)

The integral is the rectangle rule of the sampled error (the design's exact row adds terms
in ``Ts^2`` times the rates: a relative difference of order ``Ts`` per tick).

**Anti-windup: conditional integration** (clamping). On a tick where an input saturates, an
integral whose increment would push that input further past its limit (through the input's
gain ``-K[i, 6 + j]`` on it) does not advance; otherwise it does. Back-calculation would need
a tracking gain per integral and input pair for a coupled ``K``; stopping the integrator
needs none, and an integral never moves against the limit it is held at.

Per tick the law is unrolled scalar Python (no numpy): a tick costs 1.7 µs
(:class:`LqrController` says how it was measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.baselines import Baseline, ControlRecord, DesignError
from hil.baselines.linear import (
    dare,
    dare_residual,
    uncontrollable_modes,
    undetectable_modes,
    zoh,
)
from hil.baselines.pid import hold_thrust, hold_voltage
from hil.plant import TrmsParams

__all__ = ["LqrWeights", "LqrState", "LqrController", "LqrDesign", "linearise", "design",
           "bryson_weights", "STATES"]

STATES = ("yaw", "pitch", "yaw_rate", "pitch_rate", "u_tail", "u_main", "xi_yaw", "xi_pitch")
"""The augmented state of the design, in order."""
_WEIGHT_OF_STATE = ("q_angle", "q_angle", "q_rate", "q_rate", "q_rotor", "q_rotor",
                    "q_integral", "q_integral")


def _pair(name: str, value) -> tuple[float, float]:
    v = tuple(float(x) for x in value)
    if len(v) != 2:
        raise DesignError(name, f"needs two values, got {len(v)}")
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class LqrWeights:
    """Weights of the LQI's cost, each a pair (yaw, pitch; tail, main for the rotors and the
    inputs), and the hover it is designed at.

    ``q_angle`` (1/rad^2), ``q_rate`` (s^2/rad^2), ``q_rotor`` (1/V^2), ``q_integral``
    (1/(rad^2 s^2)), ``r`` (1/V^2), ``hover_pitch_deg`` (deg).
    """

    q_angle: tuple[float, float] = (1.0, 1.0)
    q_rate: tuple[float, float] = (0.0, 0.0)
    q_rotor: tuple[float, float] = (0.0, 0.0)
    q_integral: tuple[float, float] = (1.0, 1.0)
    r: tuple[float, float] = (1.0, 1.0)
    hover_pitch_deg: float = 0.0

    @classmethod
    def from_section(cls, section: dict) -> LqrWeights:
        """The weights of a resolved ``controller.lqr`` mapping."""
        return cls(**{k: _pair(k, section[k]) for k in ("q_angle", "q_rate", "q_rotor",
                                                        "q_integral", "r")},
                   hover_pitch_deg=float(section["hover_pitch_deg"]))

    def q_diagonal(self) -> list[float]:
        """``diag(Q)`` in the order of :data:`STATES`."""
        return [*self.q_angle, *self.q_rate, *self.q_rotor, *self.q_integral]


def bryson_weights(p: TrmsParams, angle_rad: float = math.radians(5.0)) -> LqrWeights:
    """The design rule of the ``controller.lqr`` defaults: Bryson's rule, each weight one
    over the square of the largest acceptable value of what it weighs.

    - angles: ``angle_rad`` (5 deg) on either axis: ``q_angle = 1 / angle^2``;
    - integrals: that angle held for the main rotor's settling time (to 2 %, ``4 T_mr``,
      5.7 s: the slowest actuator, which the integral cannot outrun without fighting its
      lag): ``q_integral = 1 / (angle 4 T_mr)^2``;
    - rates and rotor voltages: not weighed (0): they have no acceptable size of their own,
      the angles and the inputs bound them;
    - inputs: the room each rotor has from its hover voltage to the limit it meets first,
      ``r = 1 / room^2``: the tail (at 0 V) 2.5 V, the main rotor (holding the level beam at
      2.00 V of 2.5) 0.50 V, so the main rotor is weighed 25 times the tail.
    """
    lim = p.input_limit_v
    room = (lim, lim - abs(hold_voltage(p)(0.0)))
    q_a = 1.0 / angle_rad ** 2
    q_i = 1.0 / (angle_rad * 4.0 * p.main.time_constant_s) ** 2
    return LqrWeights(q_angle=(q_a, q_a), q_rate=(0.0, 0.0), q_rotor=(0.0, 0.0),
                      q_integral=(q_i, q_i), r=(1.0 / room[0] ** 2, 1.0 / room[1] ** 2),
                      hover_pitch_deg=0.0)


def linearise(p: TrmsParams, pitch: float) -> tuple[np.ndarray, np.ndarray, float]:
    """``(A, B, u_main_trim)`` of eq. 69 with the reaction torques (``hil.plant.make_rhs``)
    at rest at ``pitch`` (rad): rates 0, the tail at 0 V, the main rotor at the voltage that
    holds ``pitch``; the 6 states of ``hil.plant``, the inputs ``(U_tail, U_main)``.

    At rest the numerators of both beam accelerations vanish, so the derivative of each
    quotient is that of its numerator over the inertia (``J_h(pitch)``, ``J_v``); every
    product with a rate, with ``U - u`` or with the tail thrust (0 at 0 V) drops.

    Raises
    ------
    DesignError
        ``hover_pitch_deg``: the main rotor cannot hold ``pitch`` within ``±input_limit_v``.
    """
    lim = p.input_limit_v
    need = hold_thrust(p, pitch)
    lo, hi = p.main.thrust(-lim), p.main.thrust(lim)
    if not lo < need < hi:
        raise DesignError("hover_pitch_deg", f"holding the beam at {math.degrees(pitch):g} deg "
                          f"takes {need:.3f} N of main-rotor thrust; within ±{lim:g} V the "
                          f"model's main rotor gives {lo:.3f} to {hi:.3f} N")
    uv = hold_voltage(p)(pitch)
    s, c = math.sin(pitch), math.cos(pitch)
    jh, jv = p.J_h(pitch), p.J_v
    tail, main = p.tail, p.main
    rxn_h = main.inertia_kg_m2 / main.time_constant_s * main.speed_gain
    rxn_v = tail.inertia_kg_m2 / tail.time_constant_s * tail.speed_gain
    jmr_kv = main.inertia_kg_m2 * main.speed_gain
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 2] = -p.f_h / jh
    A[2, 3] = -jmr_kv * uv * s / jh                    # gyroscopic: -J_mr k_v u_vv w_v s
    A[2, 4] = tail.thrust_slope(0.0) * p.l_t * c / jh
    A[2, 5] = -rxn_h * c / jh                          # reaction torque rxn_h (U_m - u_vv) c
    B[2, 1] = rxn_h * c / jh
    A[3, 1] = p.g * (-(p.A - p.B) * s - p.C * c) / jv  # gravity's stiffness
    A[3, 3] = -p.f_v / jv
    A[3, 4] = -rxn_v / jv                              # reaction torque rxn_v (U_t - u_hh)
    A[3, 5] = main.thrust_slope(uv) * p.l_m / jv
    B[3, 0] = rxn_v / jv
    A[4, 4] = -1.0 / tail.time_constant_s
    B[4, 0] = 1.0 / tail.time_constant_s
    A[5, 5] = -1.0 / main.time_constant_s
    B[5, 1] = 1.0 / main.time_constant_s
    return A, B, uv


def _augmented(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The LQI model: ``xi' = xd - angle`` appended (8 states)."""
    Aa = np.zeros((8, 8))
    Aa[:6, :6] = A
    Aa[6, 0] = Aa[7, 1] = -1.0
    Ba = np.zeros((8, 2))
    Ba[:6] = B
    return Aa, Ba


@dataclass(frozen=True)
class LqrDesign:
    """What :func:`design` computed: the continuous augmented model ``A``, ``B``, its
    discretisation ``Phi``, ``Gamma``, the weights ``Q``, ``R``, the Riccati solution ``P``,
    the gain ``K`` (2 x 8), the doubling iterations and the hover's main-rotor trim (V)."""

    A: np.ndarray
    B: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray
    iterations: int
    u_main_trim: float


def _mode_weight(vec: np.ndarray) -> str:
    """The weight of the state group a mode's eigenvector lives in most."""
    mag = np.abs(vec)
    return _WEIGHT_OF_STATE[int(np.argmax(mag))]


def design(p: TrmsParams, w: LqrWeights, sample_time_s: float) -> LqrDesign:
    """The LQI of the module docstring for plant ``p``, weights ``w``, tick
    ``sample_time_s``.

    Raises
    ------
    DesignError
        Naming the weight to blame (module docstring).
    """
    for name in ("q_angle", "r"):
        if not all(v > 0.0 for v in getattr(w, name)):
            raise DesignError(name, f"must be > 0, got {list(getattr(w, name))}")
    for name in ("q_rate", "q_rotor", "q_integral"):
        if not all(v >= 0.0 for v in getattr(w, name)):
            raise DesignError(name, f"must be >= 0, got {list(getattr(w, name))}")
    for j, axis in enumerate(("yaw", "pitch")):
        if w.q_integral[j] == 0.0:
            raise DesignError("q_integral", f"the {axis} error's integral has weight 0: it is "
                              "a pure integrator no other state depends on, a mode at 0 the "
                              "cost does not see, and no Riccati solution stabilises it; give "
                              "it a positive weight")
    A, B, uv = linearise(p, math.radians(w.hover_pitch_deg))
    Aa, Ba = _augmented(A, B)
    Q = np.diag(w.q_diagonal())
    R = np.diag(list(w.r))
    stuck = uncontrollable_modes(Aa, Ba)
    if stuck:
        lam, vec = stuck[0]
        raise DesignError("hover_pitch_deg", f"the model linearised at "
                          f"{w.hover_pitch_deg:g} deg has a mode at {lam.real:.3g}"
                          f"{lam.imag:+.3g}j (mostly {STATES[int(np.argmax(np.abs(vec)))]}) "
                          "that neither input moves: no weight makes it stabilisable")
    unseen = undetectable_modes(Aa, np.sqrt(Q))
    if unseen:
        lam, vec = unseen[0]
        name = _mode_weight(vec)
        raise DesignError(name, f"the mode at {lam.real:.3g}{lam.imag:+.3g}j (mostly "
                          f"{STATES[int(np.argmax(np.abs(vec)))]}) does not decay by itself "
                          "and the cost does not see it: no stabilising Riccati solution; "
                          f"give {name} a positive weight")
    Phi, Gamma = zoh(Aa, Ba, sample_time_s)
    try:
        P, iterations = dare(Phi, Gamma, Q, R)
    except (ArithmeticError, np.linalg.LinAlgError) as exc:
        raise DesignError("q_angle", f"the Riccati equation was not solved ({exc}); the "
                          "weights may be too far apart") from None
    K = np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
    rho = float(np.abs(np.linalg.eigvals(Phi - Gamma @ K)).max())
    residual = float(np.abs(dare_residual(Phi, Gamma, Q, R, P)).max())
    if not rho < 1.0 or not residual <= 1e-8 * float(np.abs(P).max()):
        raise DesignError("q_angle", f"the design is not a stabilising solution (closed-loop "
                          f"spectral radius {rho:.9f}, Riccati residual {residual:.3g}); the "
                          "weights may be too far apart")
    return LqrDesign(A=Aa, B=Ba, Phi=Phi, Gamma=Gamma, Q=Q, R=R, P=P, K=K,
                     iterations=iterations, u_main_trim=uv)


@dataclass
class LqrState(ControlRecord):
    """The LQI's state (the error integrals, rad s) and its record (:class:`LqrController`
    says what the record fields hold)."""

    integral: list[float] | None = None

    def __post_init__(self):
        if self.integral is None:
            self.integral = [0.0, 0.0]

    def copy(self) -> LqrState:
        return LqrState(z=[list(r) for r in self.z], zbar=[list(r) for r in self.zbar],
                        eps=[list(r) for r in self.eps], xi=[list(r) for r in self.xi],
                        v=[list(r) for r in self.v], vf=[list(r) for r in self.vf],
                        dhat=[list(r) for r in self.dhat], u_requested=list(self.u_requested),
                        pending=self.pending, integral=list(self.integral))


class LqrController(Baseline):
    """LQI at hover (module docstring), saturating at ``±params.input_limit_v``.

    What the recording's control fields hold (yaw / tail first):

    - ``z[0]`` the angle errors ``xd - angle`` (rad), ``z[1]`` the rate errors
      ``xd_dot - rate`` (rad/s), ``z[2]`` the rotor-voltage errors ``u_ref - u`` (V: the tail
      against 0, the main against the hold of the reference pitch);
    - ``xi[1]`` the error integrals (rad s);
    - ``v[0]`` the feedback ``-K [x - x_ref; xi]`` (V), ``v[1]`` the trim ``(0,
      hold(pitch_d))`` (V);
    - ``u_requested`` their sum, the unsaturated input (V);
    - ``zbar``, ``eps``, ``v[2]``, ``vf``, ``dhat`` 0.

    A tick (``step``) costs 1.7 µs on the machine this was written on (``timeit`` of
    ``step`` with a pitch reference that changes every tick, so the hold is computed each
    time; 1.5 µs for the PID the same way); the design at construction 1.7 ms.

    Parameters
    ----------
    params : TrmsParams
        The nominal plant.
    weights : LqrWeights
        The cost and the hover.
    sample_time_s : float
        The tick ``Ts`` (s).

    Raises
    ------
    DesignError
        When the design fails (:func:`design`).
    """

    def __init__(self, params: TrmsParams, weights: LqrWeights, sample_time_s: float):
        self.params = params
        self.weights = weights
        self.Ts = sample_time_s
        self.limit = params.input_limit_v
        self.design = d = design(params, weights, sample_time_s)
        self.K = tuple(tuple(float(v) for v in row) for row in d.K)
        self.hold = hold_voltage(params)

    def initial_state(self) -> LqrState:
        """A fresh state: the integrals at 0."""
        return LqrState()

    def output(self, st: LqrState, t: float, x, xd, xd_dot, u_applied) -> list[float]:
        """This tick's saturated input ``[u_tail, u_main]`` (V) without the state advance
        (arguments as :meth:`step`); ``st.pending`` holds what :meth:`update` needs."""
        if st.pending is not None:
            self.update(st)
        (k00, k01, k02, k03, k04, k05, k06, k07), (k10, k11, k12, k13, k14, k15, k16, k17) = \
            self.K
        lim = self.limit
        trim = self.hold(xd[1])
        e0 = xd[0] - x[0]
        e1 = xd[1] - x[1]
        r0 = xd_dot[0] - x[2]
        r1 = xd_dot[1] - x[3]
        m0 = 0.0 - x[4]
        m1 = trim - x[5]
        i0, i1 = st.integral
        # -K [x - x_ref; xi] with x - x_ref = -(e, r, m): K's products on the errors.
        fb0 = k00 * e0 + k01 * e1 + k02 * r0 + k03 * r1 + k04 * m0 + k05 * m1 \
            - k06 * i0 - k07 * i1
        fb1 = k10 * e0 + k11 * e1 + k12 * r0 + k13 * r1 + k14 * m0 + k15 * m1 \
            - k16 * i0 - k17 * i1
        v0 = fb0
        v1 = fb1 + trim
        u0 = -lim if v0 < -lim else (lim if v0 > lim else v0)
        u1 = -lim if v1 < -lim else (lim if v1 > lim else v1)
        st.z[0] = [e0, e1]
        st.z[1] = [r0, r1]
        st.z[2] = [m0, m1]
        st.xi[1] = [i0, i1]
        st.v[0] = [fb0, fb1]
        st.v[1] = [0.0, trim]
        st.u_requested = [v0, v1]
        st.pending = (e0, e1, v0 - u0, v1 - u1)
        return [u0, u1]

    def update(self, st: LqrState) -> None:
        """Advance ``st`` past the tick :meth:`output` computed (nothing if none is pending):
        the integrals, each unless its increment deepens a saturated input."""
        if st.pending is None:
            return
        e0, e1, over0, over1 = st.pending
        (_, _, _, _, _, _, k06, k07), (_, _, _, _, _, _, k16, k17) = self.K
        Ts = self.Ts
        d0 = Ts * e0
        d1 = Ts * e1
        # An increment d of xi_j moves input i by -K[i, 6 + j] d; "over" is how far input i
        # is past its limit (> 0 above, < 0 below, 0 inside).
        i0, i1 = st.integral
        if not ((over0 > 0.0 and -k06 * d0 > 0.0) or (over0 < 0.0 and -k06 * d0 < 0.0)
                or (over1 > 0.0 and -k16 * d0 > 0.0) or (over1 < 0.0 and -k16 * d0 < 0.0)):
            i0 = i0 + d0
        if not ((over0 > 0.0 and -k07 * d1 > 0.0) or (over0 < 0.0 and -k07 * d1 < 0.0)
                or (over1 > 0.0 and -k17 * d1 > 0.0) or (over1 < 0.0 and -k17 * d1 < 0.0)):
            i1 = i1 + d1
        st.integral = [i0, i1]
        st.pending = None
