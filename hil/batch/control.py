"""The estimator and the controller over many points at once, with the scalar arithmetic.

:class:`EstimatorArrays` is :meth:`hil.estimator.TrmsEstimator.update` (one sample per tick,
as ``hil simulate`` calls it) and :class:`ControllerArrays` is the tick that
:class:`hil.dobc.DobcController` generates for the TRMS's three steps (``hil.trms_control``):
the same expressions, term by term and in the same order, with the constants the scalar
objects computed (``_af``, ``_kf``, ``_ae``, ``_be``, ``_ao``, ``_co`` of each point's
controller; ``K``, ``_ar``, ``_lr``, ``_inv_k`` of its estimator) laid out as arrays. The two
channels of a step (yaw/pitch, tail/main) are one ``(2, n)`` array. A term the generated code
multiplies by the kinematic step's ``g = 1.0`` or from which it subtracts its ``f = 0.0`` is
the operand itself, bit for bit, and is not computed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hil.batch.model import NominalArrays, PerPoint, PlantArrays, pair, per_point
from hil.dobc import DobcController, Step
from hil.estimator import TrmsEstimator

__all__ = ["EstimatorArrays", "ControllerArrays", "DobcConstants"]

_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide


class EstimatorArrays(PerPoint):
    """The state estimator of every point (``hil.estimator``), one sample per tick.

    Parameters
    ----------
    estimators : sequence of TrmsEstimator
        Each point's estimator (``hil.build.estimator``): its gains and constants.
    accel : PlantArrays or NominalArrays
        The prediction model: eq. 69 of the nominal plant (``estimator.model: full``) or the
        controller's nominal model (``nominal``).
    sample_time_s : float
        The tick (s), common to the batch.
    thrust : NominalArrays, optional
        The nominal model of every point, for the thrust accelerations ``g1 rho1`` the
        thrust-gain estimate scales; needed when the points adapt it (``thrust_gain_rate``:
        the batch key says whether they do, all or none).
    """

    def __init__(self, estimators: Sequence[TrmsEstimator], accel: PlantArrays | NominalArrays,
                 sample_time_s: float, thrust: NominalArrays | None = None):
        self.n = n = len(estimators)
        e = estimators
        self.model = accel
        self.Ts = Ts = sample_time_s
        self.C2 = 0.5 * Ts * Ts
        self.K0 = per_point([q.K[0] for q in e])
        self.K1 = per_point([q.K[1] for q in e])
        self.K2 = per_point([q.K[2] for q in e])
        self.AR = pair([q._ar[0] for q in e], [q._ar[1] for q in e])
        self.OAR = pair([1.0 - q._ar[0] for q in e], [1.0 - q._ar[1] for q in e])
        self.LR = per_point([q._lr for q in e])
        self.IK = pair([q._inv_k[0] for q in e], [q._inv_k[1] for q in e])
        self.deadband = bool(e[0].deadband)
        self.DB = per_point([q.deadband for q in e])
        self.NDB = -self.DB
        self.x = np.zeros((6, n))
        self.d = np.zeros((2, n))
        self.u_prev = np.zeros((2, n))
        self.adapt = bool(e[0].adapt)
        if self.adapt:
            if thrust is None:
                raise ValueError("points that adapt the thrust gain need the thrust model")
            self.thrust = thrust
            self.GRTS = pair([q._grts[0] for q in e], [q._grts[1] for q in e])
            self.TLO = pair([q._theta_lo for q in e], [q._theta_lo for q in e])
            self.THI = pair([q._theta_hi for q in e], [q._theta_hi for q in e])
            self.theta = np.zeros((2, n))
            self.B = np.zeros((2, n))
            # The regressor's filter: the observer's error dynamics driven by B.
            for name in ("FA", "FR", "FD", "FW", "FP", "FT", "BF"):
                setattr(self, name, np.zeros((2, n)))
        for name in ("ACC", "PA", "PR", "PU", "NU", "T2", "F1", "G1", "RHO", "F3", "G3"):
            setattr(self, name, np.zeros((2, n)))

    def first(self, si: np.ndarray, u_in_effect: np.ndarray) -> None:
        """The first sample: angles as measured, rates 0, rotor voltages from the tachos."""
        x = self.x
        np.copyto(x[0:2], si[0:2])
        x[2:4] = 0.0
        _mul(si[2:4], self.IK, x[4:6])
        np.copyto(self.u_prev, u_in_effect)

    def update(self, si: np.ndarray, u_in_effect: np.ndarray) -> None:
        """Fold in one sample ``si`` (4, n: yaw, pitch rad; tacho speeds rad/s) with the input
        in effect from it on (2, n, V); ``self.x`` is the new estimate."""
        x, d, up, Ts = self.x, self.d, self.u_prev, self.Ts
        ACC, PA, PR, PU, NU, T2 = self.ACC, self.PA, self.PR, self.PU, self.NU, self.T2
        model = self.model
        if isinstance(model, PlantArrays):
            model.beam(x, up, None, None, ACC)
        else:
            model.evaluate(x, self.F1, self.G1, self.RHO, self.F3, self.G3)
            _mul(self.G1, self.RHO, ACC)
            _add(self.F1, ACC, ACC)          # f + g rho
        if self.adapt:
            B = self.B
            self.thrust.evaluate(x, self.F1, self.G1, self.RHO, self.F3, self.G3)
            _mul(self.G1, self.RHO, B)       # b = g1 rho1
            _mul(self.theta, B, T2)
            _add(ACC, T2, ACC)               # a + theta b
        _add(ACC, d, ACC)                    # tot = a + d
        _mul(x[2:4], Ts, PA)
        _add(x[0:2], PA, PA)
        _mul(ACC, self.C2, T2)
        _add(PA, T2, PA)                     # x + Ts x' + 0.5 Ts Ts tot
        _mul(ACC, Ts, PR)
        _add(x[2:4], PR, PR)                 # x' + Ts tot
        _mul(self.AR, x[4:6], PU)
        _mul(self.OAR, up, T2)
        _add(PU, T2, PU)                     # ar u + (1 - ar) U
        _mul(si[2:4], self.IK, T2)
        _sub(T2, PU, T2)
        _mul(self.LR, T2, T2)
        _add(PU, T2, x[4:6])                 # u + lr (w / k - u)
        _sub(si[0:2], PA, NU)
        if self.deadband:
            # nu - db above db, nu + db below -db, else 0.0: nu minus nu clipped to [-db, db]
            # is each of these exactly (x - x = +0.0; x - (-db) = x + db), infinities too.
            # Only a NaN innovation differs (the scalar makes it 0.0): from a NaN estimate
            # the estimate is NaN either way; a NaN sample the scalar sensor cannot produce
            # (round(nan) raises), and here it stops the point at its angle limit.
            np.maximum(NU, self.NDB, out=T2)
            np.minimum(T2, self.DB, out=T2)
            _sub(NU, T2, NU)
        _mul(self.K0, NU, T2)
        _add(PA, T2, x[0:2])
        _mul(self.K1, NU, T2)
        _add(PR, T2, x[2:4])
        _mul(self.K2, NU, T2)
        _add(d, T2, d)
        if self.adapt:
            # The filtered regressor: w = b - dv, pa = ea + Ts er + 0.5 Ts Ts w,
            # pr = er + Ts w, dv += K2 pa, (ea, er) = (pa - K0 pa, pr - K1 pa),
            # bf = dv + K1 pa / Ts.
            FA, FR, FD, FW, FP, FT, BF = (self.FA, self.FR, self.FD, self.FW, self.FP, self.FT,
                                          self.BF)
            _sub(self.B, FD, FW)
            _mul(FR, Ts, FP)
            _add(FA, FP, FP)
            _mul(FW, self.C2, FT)
            _add(FP, FT, FP)                 # pa
            _mul(FW, Ts, FW)
            _add(FR, FW, FW)                 # pr
            _mul(self.K2, FP, FT)
            _add(FD, FT, FD)                 # dv + K2 pa
            _mul(self.K0, FP, FT)
            _sub(FP, FT, FA)                 # pa - K0 pa
            _mul(self.K1, FP, FT)
            _sub(FW, FT, FR)                 # pr - K1 pa
            _div(FT, Ts, FT)
            _add(FD, FT, BF)                 # dv + K1 pa / Ts
            # theta + grts bf (d + K1 nu / Ts), projected on [lo, hi] (scalar order: the
            # products left to right, the clip as its two comparisons).
            _mul(self.K1, NU, T2)
            _div(T2, Ts, T2)
            _add(d, T2, T2)
            _mul(self.GRTS, BF, PA)
            _mul(PA, T2, PA)
            _add(self.theta, PA, PA)
            np.copyto(self.theta, PA)
            np.copyto(self.theta, self.TLO, where=PA < self.TLO)
            np.copyto(self.theta, self.THI, where=PA > self.THI)
        np.copyto(up, u_in_effect)


class DobcConstants:
    """The constants a :class:`hil.dobc.DobcController` computes from its steps and gains
    (``_af``, ``_kf``, ``_ae``, ``_be``, ``_ao``, ``_co``), by the same expressions, without
    generating and compiling its tick (which costs milliseconds per point); the attributes
    the batch reads have the controller's names (``tests/test_batch.py`` compares them).

    Parameters
    ----------
    steps : sequence of Step
        ``hil.trms_control.trms_steps(...)``.
    gamma : float
        Command-filter cut-off (rad/s).
    sample_time_s : float
        The tick (s).
    u_min, u_max : sequence of float
        Input saturation (V).
    observer_input : str
        ``"realised"`` or ``"virtual"``.
    saturation_compensation : bool
        Whether ``eps_N`` absorbs the saturation deficit.
    """

    def __init__(self, steps: Sequence[Step], gamma: float, sample_time_s: float,
                 u_min: Sequence[float], u_max: Sequence[float], observer_input: str,
                 saturation_compensation: bool):
        self.steps = tuple(steps)
        self.N = len(self.steps)
        self.Ts = Ts = sample_time_s
        self.u_min, self.u_max = list(u_min), list(u_max)
        self.virtual_observer = observer_input == "virtual"
        self.saturation_compensation = saturation_compensation
        # hil.dobc.DobcController.__init__, expression for expression.
        self._af = math.exp(-gamma * Ts)
        self._kf = (1.0 - self._af) / Ts
        self._ae = [[math.exp(-a * Ts) for a in s.A] for s in self.steps]
        self._be = [[(1.0 - math.exp(-a * Ts)) / a for a in s.A] for s in self.steps]
        self._ao = [[math.exp(-m * Ts) for m in s.mus()] if s.mus() is not None else [0.0] * s.n
                    for s in self.steps]
        self._co = [[(1.0 - ao) / Ts for ao in aos] for aos in self._ao]


class ControllerArrays(PerPoint):
    """The §5.3 controller of every point: :class:`hil.dobc.DobcController`'s generated tick
    for the three TRMS steps, with each point's gains.

    Parameters
    ----------
    controllers : sequence of DobcController or DobcConstants
        Each point's controller (``hil.build.controller``), or its constants; all with the
        same structure (observer, integrator, observer input, saturation compensation: the
        batch key).
    model : NominalArrays
        The nominal model of each point (``f1, g1, rho1, f3, g3``).
    """

    def __init__(self, controllers: Sequence[DobcController | DobcConstants],
                 model: NominalArrays):
        self.n = n = len(controllers)
        c0 = controllers[0]
        if c0.N != 3 or any(s.n != 2 or not s.diagonal_g for s in c0.steps):
            raise ValueError("the batch controller is the TRMS's: three diagonal steps of two")
        s1, s2, s3 = c0.steps
        if s1.mus() or s1.Lambda is not None or s3.mus() or s3.Lambda is not None:
            raise ValueError("the batch controller has an observer and an integrator in step "
                             "2 only, as hil.trms_control")
        self.model = model
        self.observer = s2.mus() is not None
        self.integrator = s2.Lambda is not None
        self.virtual = c0.virtual_observer
        self.satcomp = c0.saturation_compensation
        self.Ts = c0.Ts
        cs = controllers

        def gain(step: int, attr: str) -> np.ndarray:
            return pair(*([getattr(c.steps[step], attr)[j] for c in cs] for j in (0, 1)))

        def per_step(attr: str, step: int) -> np.ndarray:
            return pair(*([getattr(c, attr)[step][j] for c in cs] for j in (0, 1)))

        self.A1, self.A2, self.A3 = gain(0, "A"), gain(1, "A"), gain(2, "A")
        self.L2 = gain(1, "Lambda") if self.integrator else np.zeros((2, n))
        self.KF = per_point([c._kf for c in cs])
        self.BF = per_point([1.0 - c._af for c in cs])
        self.AE0, self.AE1, self.AE2 = (per_step("_ae", i) for i in range(3))
        self.BE0, self.BE1, self.BE2 = (per_step("_be", i) for i in range(3))
        self.CO = pair(*([c._co[1][j] for c in cs] for j in (0, 1)))
        self.NCO = pair(*([-c._co[1][j] for c in cs] for j in (0, 1)))
        self.AO = pair(*([c._ao[1][j] for c in cs] for j in (0, 1)))
        self.OAO = pair(*([1.0 - c._ao[1][j] for c in cs] for j in (0, 1)))
        self.LO = pair([c.u_min[0] for c in cs], [c.u_min[1] for c in cs])
        self.HI = pair([c.u_max[0] for c in cs], [c.u_max[1] for c in cs])
        self.started = False
        self.eps0, self.eps1, self.eps2 = (np.zeros((2, n)) for _ in range(3))
        self.xi1 = np.zeros((2, n))
        self.delta1 = np.zeros((2, n))
        self.vf0, self.vf1 = np.zeros((2, n)), np.zeros((2, n))
        self.u = np.zeros((2, n))
        """The saturated input of the last tick (V)."""
        self.v2 = np.zeros((2, n))
        """The last step's virtual control, before saturation: ``u_requested`` (V)."""
        for name in ("F1", "G1", "RHO", "F3", "G3", "z", "zb0", "zb1", "v0", "v1", "dv0", "dv1",
                     "rhs", "t", "coy", "ne0", "ne1", "ne2"):
            setattr(self, name, np.zeros((2, n)))

    def step(self, x: np.ndarray, xd: np.ndarray, xd_dot: np.ndarray) -> None:
        """One tick at the estimates ``x`` (6, n) and the reference ``xd``, ``xd_dot``
        (2, n or 2, 1; rad, rad/s): ``self.u`` and ``self.v2`` are this tick's, the filters,
        compensators, integrator and observer advance (``DobcController.step``)."""
        F1, G1, RHO, F3, G3 = self.F1, self.G1, self.RHO, self.F3, self.G3
        self.model.evaluate(x, F1, G1, RHO, F3, G3)
        z, zb0, zb1, v0, v1, dv0, dv1 = (self.z, self.zb0, self.zb1, self.v0, self.v1, self.dv0,
                                         self.dv1)
        rhs, t, coy = self.rhs, self.t, self.coy
        eps0, eps1, eps2, vf0, vf1 = self.eps0, self.eps1, self.eps2, self.vf0, self.vf1
        first = not self.started
        y1 = x[2:4]
        if first and self.observer:  # delta_0 = -c y_0 so that dhat_0 = 0
            _mul(self.NCO, y1, self.delta1)
        # Step 1: z0 = xd - y0, v0 = xd_dot - 0.0 + A1 z0 (f0 = 0, g0 = 1: exact).
        _sub(xd, x[0:2], z)
        _sub(z, eps0, zb0)
        _mul(self.A1, z, v0)
        _add(xd_dot, v0, v0)
        if first:
            np.copyto(vf0, v0)
        # Step 2: the beam rates.
        _sub(vf0, y1, z)
        _sub(z, eps1, zb1)
        _sub(v0, vf0, dv0)
        _mul(self.KF, dv0, rhs)               # KF (v0 - vf0)
        _sub(rhs, F1, rhs)                    # - f1
        _mul(self.A2, z, t)
        _add(rhs, t, rhs)                     # + A2 z1
        if self.observer:
            _mul(self.CO, y1, coy)
            _add(self.delta1, coy, t)         # dhat = delta + c y
            _sub(rhs, t, rhs)                 # - dhat
        if self.integrator:
            _mul(self.L2, self.xi1, t)
            _add(rhs, t, rhs)                 # + Lambda2 xi
        _add(rhs, zb0, rhs)                   # + g0 zbar0 (g0 = 1.0)
        _div(rhs, G1, v1)
        if first:
            np.copyto(vf1, v1)
        # Step 3: the rotor thrusts.
        # (zbar2 = z2 - eps2 is only recorded by the scalar controller: not computed here.)
        _sub(vf1, RHO, z)
        _sub(v1, vf1, dv1)
        _mul(self.KF, dv1, rhs)
        _sub(rhs, F3, rhs)
        _mul(self.A3, z, t)
        _add(rhs, t, rhs)                     # + A3 z2
        _mul(G1, zb1, t)
        _add(rhs, t, rhs)                     # + g1 zbar1
        v2, u = self.v2, self.u
        _div(rhs, G3, v2)
        np.maximum(v2, self.LO, out=u)           # -lim if u < -lim: NaN passes, as the scalar
        np.minimum(u, self.HI, out=u)
        # The advance: compensators, integrator, filters, observer.
        ne0, ne1, ne2 = self.ne0, self.ne1, self.ne2
        _add(dv0, eps1, t)
        _mul(self.BE0, t, t)                  # be (g0 (v0 - vf0 + eps1)), g0 = 1.0
        _mul(self.AE0, eps0, ne0)
        _add(ne0, t, ne0)
        _mul(self.BF, dv0, t)
        _add(vf0, t, vf0)                     # vf0 + bf (v0 - vf0)
        _add(dv1, eps2, t)
        _mul(G1, t, t)
        _mul(self.BE1, t, t)
        _mul(self.AE1, eps1, ne1)
        _add(ne1, t, ne1)
        if self.integrator:
            _mul(zb1, self.Ts, t)
            _add(self.xi1, t, self.xi1)       # xi + Ts zbar1
        _mul(self.BF, dv1, t)
        _add(vf1, t, vf1)
        if self.observer:
            delta1 = self.delta1
            _add(coy, F1, coy)                # c y + f1
            _mul(G1, v1 if self.virtual else RHO, t)
            _add(coy, t, coy)                 # + g1 w
            _mul(self.OAO, coy, coy)
            _mul(self.AO, delta1, delta1)
            _sub(delta1, coy, delta1)         # a delta - (1 - a)(...)
        if self.satcomp:
            _sub(v2, u, t)
            _mul(G3, t, t)
            _mul(self.BE2, t, t)
            _mul(self.AE2, eps2, ne2)
            _add(ne2, t, ne2)
        else:
            ne2[...] = 0.0
        self.eps0, self.ne0 = ne0, eps0
        self.eps1, self.ne1 = ne1, eps1
        self.eps2, self.ne2 = ne2, eps2
        self.started = True
