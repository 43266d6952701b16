"""The TRMS plant: paper eq. 69 with the reaction torques, rotor maps, fixed-step RK4.

State ``x = (yaw, pitch, yaw_rate, pitch_rate, u_tail, u_main)`` in rad, rad/s and V (the last
two are the rotors' first-order-lagged voltages ``u_hh``, ``u_vv``); input ``U = (U_tail,
U_main)`` in V, held between control ticks. Pure: no I/O, no hidden state; time and the
active disturbances are passed in.

Sources of the numbers: ``shared/reference/trms_model.md`` (Feedback 33-220, Nguyen-Huu 2007
thesis tables, l_cb = 0.26 m). The rotor maps are not the manual's polynomials (the tail map
is not monotone and both are meaningless outside |u| <= 1): each thrust map is
``F(s) = a s + b s|s|`` with separate ``b`` for each sign of ``s = U / full_scale_v``, fitted to
the manual's values inside its valid range, and checked monotone (paper Assumption 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

__all__ = [
    "make_rhs",
    "RotorMap",
    "TrmsParams",
    "Disturbance",
    "derivative",
    "rk4_step",
    "STATE_NAMES",
]

STATE_NAMES = ("yaw", "pitch", "yaw_rate", "pitch_rate", "u_tail", "u_main")


@dataclass(frozen=True)
class RotorMap:
    """Static maps of one rotor: thrust and speed as functions of its lagged voltage.

    Parameters
    ----------
    name : str
        ``"tail"`` or ``"main"``, used in error messages.
    kind : str
        ``"split_quadratic"``: ``F(s) = a s + b_pos s^2`` for ``s >= 0`` and ``a s - b_neg s^2``
        for ``s < 0``; ``"polynomial"``: ``F(s) = polyval(coeffs, s)`` (highest power first,
        MATLAB order) in newtons.
    full_scale_v : float
        Voltage that maps to ``s = 1`` (V).
    a, b_pos, b_neg : float
        Split-quadratic coefficients (N).
    coeffs : tuple of float
        Polynomial coefficients (N), for ``kind="polynomial"``.
    thrust_scale : float
        Multiplies the thrust map (1.0 for the real rig; ``paper-authority`` uses 2.0 on main).
    speed_full_scale_rad_s : float
        Rotor speed at ``s = 1`` (rad/s); the speed map is linear, ``omega = k s``.
    time_constant_s : float
        First-order lag of the motor voltage (s): ``T_tr`` or ``T_mr``.
    inertia_kg_m2 : float
        Rotor inertia ``J_tr`` or ``J_mr`` (kg m^2), for the reaction torque.
    """

    name: str
    kind: str = "split_quadratic"
    full_scale_v: float = 2.5
    a: float = 0.0
    b_pos: float = 0.0
    b_neg: float = 0.0
    coeffs: tuple[float, ...] = ()
    thrust_scale: float = 1.0
    speed_full_scale_rad_s: float = 1.0
    time_constant_s: float = 1.0
    inertia_kg_m2: float = 0.0

    def thrust(self, u: float) -> float:
        """Thrust (N) at lagged voltage ``u`` (V)."""
        s = u / self.full_scale_v
        if self.kind == "split_quadratic":
            f = self.a * s + (self.b_pos * s * s if s >= 0.0 else -self.b_neg * s * s)
        else:
            f = 0.0
            for c in self.coeffs:
                f = f * s + c
        return self.thrust_scale * f

    def thrust_slope(self, u: float) -> float:
        """dF/du (N/V) at lagged voltage ``u`` (V): the rotor entry of the Jacobian ``J1``."""
        s = u / self.full_scale_v
        if self.kind == "split_quadratic":
            d = self.a + 2.0 * (self.b_pos * s if s >= 0.0 else -self.b_neg * s)
        else:
            d = 0.0
            n = len(self.coeffs) - 1
            for i, c in enumerate(self.coeffs[:-1]):
                d = d * s + (n - i) * c
        return self.thrust_scale * d / self.full_scale_v

    @property
    def speed_gain(self) -> float:
        """d omega / du (rad/s per V) of the linear speed map."""
        return self.speed_full_scale_rad_s / self.full_scale_v

    def first_slope_below(self, s_min: float, u_max: float, points: int = 2001) -> float | None:
        """The first input in ``[-u_max, u_max]`` (V) where ``dF/du < s_min``, or ``None``."""
        for i in range(points):
            u = -u_max + 2.0 * u_max * i / (points - 1)
            if not self.thrust_slope(u) >= s_min:
                return u
        return None


@dataclass(frozen=True)
class TrmsParams:
    """Physical parameters of one TRMS (SI units); see trms_model.md §2 for sources.

    ``yaw_inertia_scale`` and ``pitch_inertia_scale`` (> 0, default 1) are the beam's yaw and
    pitch inertia relative to what the masses and lengths give (unmodelled shapes, cables):
    they multiply ``D``, ``E``, ``F`` (hence ``J_h``, the gyroscopic ``D - E`` and the
    Lagrangian ``K_cent = E - D``) and ``J_v``, and leave the gravity torque (``A``, ``B``,
    ``C``, the paper's ``K_cent = A + B + C``) to the masses. A scale of 1.0 is exact: the
    products are the masses' inertias bit for bit.
    """

    l_m: float = 0.24
    l_t: float = 0.25
    l_b: float = 0.26
    l_cb: float = 0.26
    r_ms: float = 0.155
    r_ts: float = 0.10
    m_mr: float = 0.228
    m_m: float = 0.0145
    m_tr: float = 0.206
    m_t: float = 0.0155
    m_cb: float = 0.068
    m_b: float = 0.022
    m_ms: float = 0.225
    m_ts: float = 0.165
    f_v: float = 0.00545371
    f_h: float = 0.0095
    g: float = 9.81
    input_limit_v: float = 2.5
    centrifugal_term: str = "paper"
    yaw_inertia_scale: float = 1.0
    pitch_inertia_scale: float = 1.0
    tail: RotorMap = field(default_factory=lambda: RotorMap("tail"))
    main: RotorMap = field(default_factory=lambda: RotorMap("main"))

    # Derived geometry (paper §5.1). Properties, so a `replace(...)` never leaves them stale.
    @property
    def A(self) -> float:
        return (self.m_t / 2 + self.m_tr + self.m_ts) * self.l_t

    @property
    def B(self) -> float:
        return (self.m_m / 2 + self.m_mr + self.m_ms) * self.l_m

    @property
    def C(self) -> float:
        return self.m_b / 2 * self.l_b + self.m_cb * self.l_cb

    @property
    def D(self) -> float:
        return self.yaw_inertia_scale * (self.m_b / 3 * self.l_b**2 + self.m_cb * self.l_cb**2)

    @property
    def E(self) -> float:
        return self.yaw_inertia_scale * (
            (self.m_t / 3 + self.m_tr + self.m_ts) * self.l_t**2
            + (self.m_m / 3 + self.m_mr + self.m_ms) * self.l_m**2
        )

    @property
    def F(self) -> float:
        return self.yaw_inertia_scale * (self.m_ms * self.r_ms**2 + self.m_ts / 2 * self.r_ts**2)

    @property
    def J_v(self) -> float:
        """Pitch-axis inertia (kg m^2): the sum of the eight component inertias, times
        ``pitch_inertia_scale``."""
        return self.pitch_inertia_scale * (
            self.m_mr * self.l_m**2
            + self.m_m * self.l_m**2 / 3
            + self.m_cb * self.l_cb**2
            + self.m_b * self.l_b**2 / 3
            + self.m_tr * self.l_t**2
            + self.m_t * self.l_t**2 / 3
            + self.m_ms * (self.r_ms**2 / 2 + self.l_m**2)
            + self.m_ts * (self.r_ts**2 + self.l_t**2)
        )

    def J_h(self, pitch: float) -> float:
        """Yaw-axis inertia (kg m^2) at ``pitch`` (rad), ``yaw_inertia_scale`` included."""
        s, c = math.sin(pitch), math.cos(pitch)
        return self.D * s * s + self.E * c * c + self.F

    @property
    def K_cent(self) -> float:
        """Coefficient of the pitch centrifugal torque ``-K Ω_h² cos α_v sin α_v``.

        ``"paper"``: eq. 69's ``A + B + C`` (kg m; not an inertia, and the model then does not
        conserve energy); ``"lagrangian"``: ``E - D`` (kg m²), i.e. ``+½ dJ_h/dα_v Ω_h²``, the
        term a Lagrangian derivation from the same ``J_h`` gives (docs/plant.md), so it
        scales with ``yaw_inertia_scale`` as ``J_h`` does; the paper's does not.
        """
        return self.A + self.B + self.C if self.centrifugal_term == "paper" else self.E - self.D

    def rest_pitch(self) -> float:
        """Pitch (rad) where gravity balances with zero thrust."""
        return math.atan2(self.A - self.B, self.C)

    def with_rotor(self, which: str, **changes) -> TrmsParams:
        return replace(self, **{which: replace(getattr(self, which), **changes)})


@dataclass(frozen=True)
class Disturbance:
    """Active plant disturbances during one tick (see ``hil.disturbances`` for schedules).

    ``effectiveness_*`` multiply each rotor's thrust (1.0 = healthy; paper simulation 1 uses
    a loss of effectiveness on main); ``torque_*_nm`` are external torques on each axis (N m).
    """

    effectiveness_tail: float = 1.0
    effectiveness_main: float = 1.0
    torque_yaw_nm: float = 0.0
    torque_pitch_nm: float = 0.0


NO_DISTURBANCE = Disturbance()


def _thrust_fn(r: RotorMap):
    """A fast scalar ``u -> F(u)`` (N) for ``r`` (same arithmetic as ``RotorMap.thrust``)."""
    if r.kind != "split_quadratic":
        return r.thrust
    fs, a, bp, bn, sc = r.full_scale_v, r.a, r.b_pos, r.b_neg, r.thrust_scale

    def thrust(u: float) -> float:
        s = u / fs
        return sc * (a * s + (bp * s * s if s >= 0.0 else -bn * s * s))

    return thrust


def make_rhs(p: TrmsParams):
    """``rhs(x, u_tail, u_main, dist)`` of eq. 69 with the constants of ``p`` bound once."""
    A_B, K_cent, C = p.A - p.B, p.K_cent, p.C
    D, E, F, D_E2 = p.D, p.E, p.F, 2.0 * (p.D - p.E)
    Jv, g, lm, lt, fh, fv = p.J_v, p.g, p.l_m, p.l_t, p.f_h, p.f_v
    Ttr, Tmr = p.tail.time_constant_s, p.main.time_constant_s
    # Reaction torque coefficients (J_r / T_r) dP1/du of eq. 69's last terms (N m per V).
    rxn_h = p.main.inertia_kg_m2 / Tmr * p.main.speed_gain
    rxn_v = p.tail.inertia_kg_m2 / Ttr * p.tail.speed_gain
    Jmr_kv = p.main.inertia_kg_m2 * p.main.speed_gain  # gyroscopic: J_mr omega_v = Jmr_kv u_vv
    thrust_t, thrust_m = _thrust_fn(p.tail), _thrust_fn(p.main)
    sin, cos = math.sin, math.cos

    def rhs(x, u_tail: float, u_main: float, dist: Disturbance):
        _, av, wh, wv, uh, uv = x
        s, c = sin(av), cos(av)
        dwh = (
            dist.effectiveness_tail * thrust_t(uh) * lt * c
            - fh * wh
            - Jmr_kv * uv * wv * s
            - wh * wv * D_E2 * s * c
            + rxn_h * (u_main - uv) * c
            + dist.torque_yaw_nm
        ) / (D * s * s + E * c * c + F)
        dwv = (
            dist.effectiveness_main * thrust_m(uv) * lm
            - fv * wv
            + g * (A_B * c - C * s)
            - wh * wh * K_cent * c * s
            + rxn_v * (u_tail - uh)
            + dist.torque_pitch_nm
        ) / Jv
        return (wh, wv, dwh, dwv, (u_tail - uh) / Ttr, (u_main - uv) / Tmr)

    return rhs


def derivative(
    x: tuple[float, ...], u_tail: float, u_main: float, p: TrmsParams,
    dist: Disturbance = NO_DISTURBANCE,
) -> tuple[float, float, float, float, float, float]:
    """Right-hand side of paper eq. 69 (with the yaw rate squared in the pitch equation).

    Includes the reaction-torque terms that the controller's nominal model neglects (eq. 76),
    the gyroscopic term of the main rotor, the external torques and the thrust losses in
    ``dist``. Inputs in V, state as in the module docstring. For repeated calls bind the
    constants once with ``make_rhs(p)``.
    """
    return make_rhs(p)(x, u_tail, u_main, dist)


def rk4_step(
    x: tuple[float, ...], u_tail: float, u_main: float, dt: float, f,
    dist: Disturbance = NO_DISTURBANCE, substeps: int = 1,
) -> tuple[float, ...]:
    """Advance the state by ``dt`` seconds with the input held, in ``substeps`` RK4 steps.

    ``f`` is the right-hand side from ``make_rhs(params)``.
    """
    h = dt / substeps
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(substeps):
        x0, x1, x2, x3, x4, x5 = x
        a0, a1, a2, a3, a4, a5 = f(x, u_tail, u_main, dist)
        b0, b1, b2, b3, b4, b5 = f((x0 + h2 * a0, x1 + h2 * a1, x2 + h2 * a2, x3 + h2 * a3,
                                    x4 + h2 * a4, x5 + h2 * a5), u_tail, u_main, dist)
        c0, c1, c2, c3, c4, c5 = f((x0 + h2 * b0, x1 + h2 * b1, x2 + h2 * b2, x3 + h2 * b3,
                                    x4 + h2 * b4, x5 + h2 * b5), u_tail, u_main, dist)
        d0, d1, d2, d3, d4, d5 = f((x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3,
                                    x4 + h * c4, x5 + h * c5), u_tail, u_main, dist)
        x = (x0 + h6 * (a0 + 2.0 * (b0 + c0) + d0), x1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
             x2 + h6 * (a2 + 2.0 * (b2 + c2) + d2), x3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
             x4 + h6 * (a4 + 2.0 * (b4 + c4) + d4), x5 + h6 * (a5 + 2.0 * (b5 + c5) + d5))
    return x
