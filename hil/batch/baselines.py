"""The baselines over many points at once, with the scalar arithmetic: :class:`PidArrays` is
:class:`hil.baselines.pid.PidController`'s tick and :class:`LqrArrays`
:class:`hil.baselines.lqr.LqrController`'s, for every point of a batch.

Each is built from the points' own scalar controllers (``hil.build.controller``), so the
constants (the filter and tracking factors, the LQR's gain from its Riccati equation) are the
very doubles the scalar tick multiplies by; the tick is the scalar one's expressions, term by
term and associated as they are (``a * b + c * d`` is ``(a * b) + (c * d)``, a sum of
products is summed left to right), on ``(2, n)`` arrays of the two channels (yaw / tail, pitch
/ main). The saturation is ``numpy.maximum``/``minimum``, which pass a NaN as the scalar
``if`` chain does. Like :class:`hil.batch.control.ControllerArrays`, each has ``step(x, xd,
xd_dot)``, ``u`` (the saturated input, V) and ``v2`` (the requested one, V).

The gravity hold of the reference pitch (:func:`hil.baselines.pid.hold_voltage`) is
vectorised for split-quadratic main rotors (the closed-form inverse, its branches as
``numpy.where``) and evaluated per point by the scalar function for polynomial ones
(bisection); either way only when some point's reference pitch changed, as the scalar
controller recomputes it only then.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.baselines.lqr import LqrController
from hil.baselines.pid import PidController
from hil.batch.model import PerPoint, pair, per_point
from hil.plant import TrmsParams

__all__ = ["PidArrays", "LqrArrays", "HoldArrays", "baseline_arrays"]

_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide


class HoldArrays(PerPoint):
    """``hold(pitch_d)`` of every point: :func:`hil.baselines.pid.hold_voltage`'s
    ``inverse(g (C sin(pitch) - (A - B) cos(pitch)) / l_m)``, elementwise.

    Parameters
    ----------
    params : sequence of TrmsParams
        Each point's nominal plant.
    scalar : sequence of callable
        Each point's scalar hold (the controller's ``hold``): evaluated per point when a main
        rotor map is not split-quadratic.
    """

    def __init__(self, params: Sequence[TrmsParams], scalar: Sequence):
        self.n = n = len(params)
        self.scalar = list(scalar)
        self.vector = all(p.main.kind == "split_quadratic" for p in params)
        mains = [p.main for p in params]
        lims = [p.input_limit_v for p in params]
        self.G = per_point([p.g for p in params])
        self.C = per_point([p.C for p in params])
        self.A_B = per_point([p.A - p.B for p in params])
        self.LM = per_point([p.l_m for p in params])
        self.LIM = per_point(lims)
        self.NLIM = per_point([-v for v in lims])
        self.F_HI = per_point([r.thrust(v) for r, v in zip(mains, lims)])
        self.F_LO = per_point([r.thrust(-v) for r, v in zip(mains, lims)])
        self.SC = per_point([r.thrust_scale for r in mains])
        self.FS = per_point([r.full_scale_v for r in mains])
        self.A = per_point([r.a for r in mains])
        self.AA = per_point([r.a * r.a for r in mains])
        self.C4P = per_point([4.0 * r.b_pos for r in mains])        # 4.0 * c, c = b_pos
        self.C4N = per_point([4.0 * -r.b_neg for r in mains])       # 4.0 * c, c = -b_neg
        self.value = np.zeros(n)
        self.last = np.full(n, np.nan)
        self.started = False
        for name in ("S", "T", "F", "Q", "C4"):
            setattr(self, name, np.zeros(n))
        self.M = np.zeros(n, dtype=bool)

    def compact(self, keep: np.ndarray) -> None:
        self.scalar = [f for f, k in zip(self.scalar, keep) if k]
        super().compact(keep)

    def at(self, pitch: np.ndarray) -> np.ndarray:
        """``self.value``: the hold of each point's ``pitch`` (rad, ``(n,)``)."""
        if self.started and np.array_equal(pitch.view(np.int64), self.last.view(np.int64)):
            return self.value
        self.started = True
        np.copyto(self.last, pitch)
        v = self.value
        if not self.vector:
            for p, f in enumerate(self.scalar):
                v[p] = f(float(pitch[p]))
            return v
        S, T, F, Q, C4, M = self.S, self.T, self.F, self.Q, self.C4, self.M
        np.sin(pitch, S)
        _mul(self.C, S, S)                   # C sin
        np.cos(pitch, T)
        _mul(self.A_B, T, T)                 # (A - B) cos
        _sub(S, T, F)
        _mul(self.G, F, F)
        _div(F, self.LM, F)                  # f = g (..) / l_m
        _div(F, self.SC, S)                  # g' = f / scale
        np.greater_equal(S, 0.0, M)
        np.copyto(C4, np.broadcast_to(self.C4N, C4.shape))
        np.copyto(C4, np.broadcast_to(self.C4P, C4.shape), where=M)
        _mul(C4, S, Q)                       # (4.0 c) g'
        _add(self.AA, Q, Q)                  # a a + ..
        np.sqrt(Q, Q)
        _add(self.A, Q, Q)                   # a + sqrt(..)
        _mul(S, 2.0, T)                      # 2.0 g'
        _div(T, Q, T)
        _mul(self.FS, T, v)                  # fs (..)
        np.copyto(v, np.broadcast_to(self.LIM, v.shape), where=v > self.LIM)
        np.copyto(v, np.broadcast_to(self.NLIM, v.shape), where=v < self.NLIM)
        np.copyto(v, np.broadcast_to(self.NLIM, v.shape), where=F <= self.F_LO)
        np.copyto(v, np.broadcast_to(self.LIM, v.shape), where=F >= self.F_HI)
        return v


def _limits(controllers) -> tuple[np.ndarray, np.ndarray]:
    lims = [c.limit for c in controllers]
    return pair([-v for v in lims], [-v for v in lims]), pair(lims, lims)


class PidArrays(PerPoint):
    """:class:`hil.baselines.pid.PidController` of every point.

    Parameters
    ----------
    controllers : sequence of PidController
        Each point's controller (``hil.build.controller``).
    """

    def __init__(self, controllers: Sequence[PidController]):
        self.n = n = len(controllers)
        cs = list(controllers)

        def two(attr: str) -> np.ndarray:
            return pair([getattr(c, attr)[0] for c in cs], [getattr(c, attr)[1] for c in cs])

        self.KP, self.KD = two("kp"), two("kd")
        self.AF, self.BF = two("_af"), two("_bf")
        self.TI, self.BT = two("_ti"), two("_bt")
        self.FF_ON = np.array([bool(c.feedforward) for c in cs])
        self.all_ff = bool(self.FF_ON.all())
        self.LO, self.HI = _limits(cs)
        self.hold = HoldArrays([c.params for c in cs], [c.hold for c in cs])
        self.started = False
        self.rf = np.zeros((2, n))
        self.integral = np.zeros((2, n))
        self.u = np.zeros((2, n))
        """The saturated input of the last tick (V)."""
        self.v2 = np.zeros((2, n))
        """The requested (unsaturated) input of the last tick (V)."""
        for name in ("e", "fb", "t", "w"):
            setattr(self, name, np.zeros((2, n)))
        self.ff = np.zeros(n)

    def step(self, x: np.ndarray, xd: np.ndarray, xd_dot: np.ndarray) -> None:
        """One tick at the estimates ``x`` (6, n) and the reference ``xd``, ``xd_dot``
        (2, n; rad, rad/s): ``PidController.step`` of every point."""
        rf, e, fb, t, w, u, v = self.rf, self.e, self.fb, self.t, self.w, self.u, self.v2
        rate = x[2:4]
        if self.started:
            _mul(self.AF, rf, rf)
            _mul(self.BF, rate, t)
            _add(rf, t, rf)                  # af rf + bf rate
        else:
            np.copyto(rf, rate)
        _sub(xd, x[0:2], e)                  # e = xd - angle
        _mul(self.KP, e, fb)
        _add(fb, self.integral, fb)          # kp e + I
        _sub(xd_dot, rf, t)
        _mul(self.KD, t, t)
        _add(fb, t, fb)                      # + kd (xd_dot - rf)
        ff = self.ff
        if self.all_ff:
            np.copyto(ff, self.hold.at(xd[1]))
        else:
            ff.fill(0.0)
            if self.FF_ON.any():
                np.copyto(ff, self.hold.at(xd[1]), where=self.FF_ON)
        np.copyto(v[0], fb[0])               # v0 = fb0
        _add(fb[1], ff, v[1])                # v1 = fb1 + ff1
        np.maximum(v, self.LO, out=u)
        np.minimum(u, self.HI, out=u)
        # The update: I + ti e + bt (u - v), the filters kept.
        _sub(u, v, w)
        _mul(self.TI, e, t)
        _add(self.integral, t, self.integral)
        _mul(self.BT, w, t)
        _add(self.integral, t, self.integral)
        self.started = True


class LqrArrays(PerPoint):
    """:class:`hil.baselines.lqr.LqrController` of every point.

    Parameters
    ----------
    controllers : sequence of LqrController
        Each point's controller (``hil.build.controller``: its design, per point).
    """

    def __init__(self, controllers: Sequence[LqrController]):
        self.n = n = len(controllers)
        cs = list(controllers)
        Ts = {c.Ts for c in cs}
        if len(Ts) != 1:
            raise ValueError("the points of a batch share one tick")
        self.Ts = Ts.pop()
        # Column j of K as a (2, n) pair K<j>: row 0 the tail's gain, row 1 the main's (each
        # an attribute of its own, so that a compaction drops the stopped points from it).
        for j in range(8):
            setattr(self, f"K{j}", pair([c.K[0][j] for c in cs], [c.K[1][j] for c in cs]))
        self.NK6 = pair([-c.K[0][6] for c in cs], [-c.K[1][6] for c in cs])
        self.NK7 = pair([-c.K[0][7] for c in cs], [-c.K[1][7] for c in cs])
        self.LO, self.HI = _limits(cs)
        self.hold = HoldArrays([c.params for c in cs], [c.hold for c in cs])
        self.integral = np.zeros((2, n))
        self.u = np.zeros((2, n))
        """The saturated input of the last tick (V)."""
        self.v2 = np.zeros((2, n))
        """The requested (unsaturated) input of the last tick (V)."""
        for name in ("e", "r", "m", "fb", "t", "over", "d", "p"):
            setattr(self, name, np.zeros((2, n)))
        self.stop = np.zeros((2, n), dtype=bool)
        self.hit = np.zeros((2, n), dtype=bool)
        self.cond = np.zeros((2, n), dtype=bool)
        self.moved = np.zeros(n)

    def step(self, x: np.ndarray, xd: np.ndarray, xd_dot: np.ndarray) -> None:
        """One tick at the estimates ``x`` (6, n) and the reference ``xd``, ``xd_dot``
        (2, n; rad, rad/s): ``LqrController.step`` of every point."""
        e, r, m, fb, t, u, v = self.e, self.r, self.m, self.fb, self.t, self.u, self.v2
        trim = self.hold.at(xd[1])
        _sub(xd, x[0:2], e)                  # e = xd - angle
        _sub(xd_dot, x[2:4], r)              # r = xd_dot - rate
        _sub(0.0, x[4], m[0])                # m0 = 0.0 - u_tail
        _sub(trim, x[5], m[1])               # m1 = trim - u_main
        K = (self.K0, self.K1, self.K2, self.K3, self.K4, self.K5, self.K6, self.K7)
        i = self.integral
        # fb_i = k0 e0 + k1 e1 + k2 r0 + k3 r1 + k4 m0 + k5 m1 - k6 i0 - k7 i1, left to right.
        _mul(K[0], e[0], fb)
        for j, d in ((1, e[1]), (2, r[0]), (3, r[1]), (4, m[0]), (5, m[1])):
            _mul(K[j], d, t)
            _add(fb, t, fb)
        _mul(K[6], i[0], t)
        _sub(fb, t, fb)
        _mul(K[7], i[1], t)
        _sub(fb, t, fb)
        np.copyto(v[0], fb[0])               # v0 = fb0
        _add(fb[1], trim, v[1])              # v1 = fb1 + trim
        np.maximum(v, self.LO, out=u)
        np.minimum(u, self.HI, out=u)
        # The update: xi_j += Ts e_j unless it deepens a saturated input.
        over, dd, p = self.over, self.d, self.p
        _sub(v, u, over)
        _mul(e, self.Ts, dd)                 # d = Ts e (IEEE: Ts e = e Ts)
        stop, hit, cond = self.stop, self.hit, self.cond
        for j, NK in ((0, self.NK6), (1, self.NK7)):
            _mul(NK, dd[j], p)               # (-K[i, 6 + j]) d_j, both inputs i
            np.greater(over, 0.0, hit)
            np.greater(p, 0.0, cond)
            hit &= cond                      # over_i > 0 and it pushes up
            np.less(over, 0.0, stop)
            np.less(p, 0.0, cond)
            stop &= cond                     # over_i < 0 and it pushes down
            stop |= hit
            held = stop[0] | stop[1]
            _add(i[j], dd[j], self.moved)
            np.copyto(i[j], self.moved, where=~held)


def _check(cs, kind) -> None:
    if not all(isinstance(c, kind) for c in cs):
        raise ValueError(f"every point's controller must be a {kind.__name__}")


def baseline_arrays(controllers: Sequence) -> PidArrays | LqrArrays:
    """The batch controller of the points' scalar controllers (all pid or all lqr)."""
    cs = list(controllers)
    if isinstance(cs[0], PidController):
        _check(cs, PidController)
        return PidArrays(cs)
    _check(cs, LqrController)
    return LqrArrays(cs)

