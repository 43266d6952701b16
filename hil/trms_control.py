"""The TRMS controller of paper §5.3 (eqs. 77–82), built on the general ``hil.dobc`` library.

The three steps of eq. 72, each a ``hil.dobc.Step``:

1. ``y1 = (yaw, pitch)``,    ``y1' = y2``                       no integrator, no observer
2. ``y2 = (yaw_rate, pitch_rate)``, ``y2' = f1 + g1 rho1 + d1``   integrator and observer
3. ``y3 = rho1(x3)`` (rotor thrusts, N), ``y3' = J1 f2 + J1 g2 u``  neither (lag modelled)

Step 3 uses the thrust ``rho1`` as its coordinate, so the library's ``u = g^-1(...)`` with
``g = J1 g2`` is exactly eq. 77's ``u = g2^-1[-f2 + J1^-1(v2f' + g1^T zbar2 + A3 z3)]``
(eq. 80's Jacobian ``J1`` is the rotor maps' slope, which Assumption 2 needs bounded away
from zero: ``hil.build.load_config`` refuses a map that is not). Corrections to the printed
equations:

- eq. 77 ``v1 = x1d' - A1 z1`` → ``+ A1 z1`` (sign; see ``hil.dobc``);
- eq. 82 ``-A2 chi2`` → ``-Lambda2 chi2`` (Greek/Latin swap), realised here by integrating
  ``zbar2`` (same compensated-error dynamics, no wind-up);
- eq. 73 ``x12^2`` in the pitch centrifugal term → ``x21^2`` (yaw rate squared, as eq. 69);
- eq. 78 observer input ``g1 v2`` → ``g1 rho1(x3)`` by default (``observer_input``).

The nominal model leaves out the reaction torques of eq. 76; the observer absorbs them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.dobc import DobcController, Step
from hil.plant import TrmsParams

__all__ = ["TrmsGains", "build_trms_controller", "nominal_beam_accel", "trms_steps"]


@dataclass(frozen=True)
class TrmsGains:
    """Gains of eqs. 77–82, per axis ``(yaw, pitch)``.

    ``A1``, ``A2``, ``A3`` (1/s), ``Lambda2`` (1/s^2), observer gain ``mu`` (1/s, eq. 78;
    one number for both axes or a pair) and command-filter cut-off ``gamma`` (rad/s, eq. 79).
    """

    A1: tuple[float, float] = (1.5, 1.5)
    A2: tuple[float, float] = (4.0, 4.0)
    A3: tuple[float, float] = (10.0, 10.0)
    Lambda2: tuple[float, float] = (1.0, 1.0)
    mu: float | tuple[float, float] = 20.0
    gamma: float = 10.0


def trms_steps(p: TrmsParams, gains: TrmsGains, observer: bool = True,
               integrator: bool = True) -> list[Step]:
    """The three ``hil.dobc.Step`` of the TRMS for parameters ``p`` (the nominal model)."""
    A_B, K_cent, C = p.A - p.B, p.K_cent, p.C
    D, E, F, D_E = p.D, p.E, p.F, p.D - p.E
    Jv, g, lm, lt, fh, fv = p.J_v, p.g, p.l_m, p.l_t, p.f_h, p.f_v
    tail, main = p.tail, p.main
    Ttr, Tmr = tail.time_constant_s, main.time_constant_s
    Jmr_kv = main.inertia_kg_m2 * main.speed_gain
    thrust_t, thrust_m = tail.thrust, main.thrust
    slope_t, slope_m = tail.thrust_slope, main.thrust_slope

    zeros = (0.0, 0.0)
    ones = (1.0, 1.0)

    def f_kin(t, x, u, params):
        return zeros

    def g_kin(t, x, u, params):
        return ones

    def f1(t, x, u, params):
        # eq. 73 with x21^2 (yaw rate) in the pitch centrifugal term, as in eq. 69.
        av, wh, wv = x[1], x[2], x[3]
        s, c = math.sin(av), math.cos(av)
        jh = D * s * s + E * c * c + F
        fh_ = (-fh * wh - Jmr_kv * x[5] * wv * s - wh * wv * D_E * 2.0 * s * c) / jh
        fv_ = (-fv * wv + g * (A_B * c - C * s) - wh * wh * K_cent * c * s) / Jv
        return (fh_, fv_)

    def g1(t, x, u, params):
        s, c = math.sin(x[1]), math.cos(x[1])
        return (lt * c / (D * s * s + E * c * c + F), lm / Jv)

    def rho1(x):
        return (thrust_t(x[4]), thrust_m(x[5]))

    def f3(t, x, u, params):  # J1 f2
        return (slope_t(x[4]) * (-x[4] / Ttr), slope_m(x[5]) * (-x[5] / Tmr))

    def g3(t, x, u, params):  # J1 g2
        return (slope_t(x[4]) / Ttr, slope_m(x[5]) / Tmr)

    return [
        Step(n=2, f=f_kin, g=g_kin, A=tuple(gains.A1), offset=0),
        Step(n=2, f=f1, g=g1, A=tuple(gains.A2),
             Lambda=tuple(gains.Lambda2) if integrator else None,
             mu=(gains.mu if isinstance(gains.mu, int | float) else tuple(gains.mu))
             if observer else None, offset=2),
        Step(n=2, f=f3, g=g3, A=tuple(gains.A3), y=rho1),
    ]


def build_trms_controller(p: TrmsParams, gains: TrmsGains, sample_time_s: float,
                          observer: bool = True, integrator: bool = True,
                          observer_input: str = "realised",
                          saturation_compensation: bool = True) -> DobcController:
    """The §5.3 controller, saturating at the rig's input range ``±p.input_limit_v``."""
    lim = p.input_limit_v
    return DobcController(
        trms_steps(p, gains, observer, integrator), gains.gamma, sample_time_s,
        u_min=(-lim, -lim), u_max=(lim, lim), params=p,
        observer_input=observer_input, saturation_compensation=saturation_compensation,
    )


def nominal_beam_accel(p: TrmsParams):
    """``x -> f1(x) + g1(x) rho1(x3)``: the beam accelerations (rad/s^2) of the nominal model
    (eq. 72 without ``d1``), for the state estimator."""
    _, s2, s3 = trms_steps(p, TrmsGains())
    f1, g1, rho1 = s2.f, s2.g, s3.y

    def accel(x):
        f = f1(0.0, x, None, p)
        g = g1(0.0, x, None, p)
        r = rho1(x)
        return f[0] + g[0] * r[0], f[1] + g[1] * r[1]

    return accel
