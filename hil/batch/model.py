"""The model's arithmetic over many points at once: eq. 69, its RK4 step, the rotor maps and
the controller's nominal model functions, on numpy arrays whose last axis is the point.

Each function here is the scalar one it names (``hil.plant.make_rhs``, ``hil.plant.rk4_step``,
``hil.plant.RotorMap.thrust`` / ``thrust_slope``, ``hil.trms_control.trms_steps``' ``f1``,
``g1``, ``rho1``, ``f3``, ``g3``) evaluated elementwise with the same float64 operations in
the same order: products and sums associate as the scalar expressions do, only their operands
are arrays (IEEE addition and multiplication are commutative, so ``a * b`` and ``b * a`` give
the same bits; association is never changed). Pairs of like quantities (the two rotors, the two
axes) are stacked as ``(2, n)`` arrays so that one ufunc call serves both where the scalar code
applies the same operation to each. ``numpy.sin`` and ``numpy.cos`` give the bits of
``math.sin`` and ``math.cos`` (checked by ``tests/test_batch.py``); ``numpy.log`` does not,
and is not used here.

Every per-point array is an attribute of a :class:`PerPoint` object, so that
:meth:`PerPoint.compact` can drop the points that stopped (a limit, divergence) from all of
them at once. Scratch buffers are preallocated; the per-tick methods allocate only where numpy
must (``numpy.where``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.plant import RotorMap, TrmsParams

__all__ = ["PerPoint", "RotorArrays", "PlantArrays", "NominalArrays", "per_point", "pair",
           "constant", "at"]

_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide
_sin, _cos = np.sin, np.cos


def constant(a: np.ndarray) -> np.ndarray:
    """A per-point constant: as it is, or, when every point has the same bits, one column
    (``(..., 1)``), which broadcasts to the same elementwise results and moves no memory."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape[-1] > 1 and (a.view(np.int64) == a[..., :1].view(np.int64)).all():
        return np.ascontiguousarray(a[..., :1])
    return a


def per_point(values: Sequence[float]) -> np.ndarray:
    """A constant of one value per point: ``(n,)``, or ``(1,)`` when all are equal."""
    return constant(np.array(values, dtype=np.float64))


def pair(first: Sequence[float], second: Sequence[float]) -> np.ndarray:
    """A constant pair per point: row 0 ``first``, row 1 ``second``; ``(2, n)``, or
    ``(2, 1)`` when every point has the same pair."""
    return constant(np.array([first, second], dtype=np.float64))


def at(a: np.ndarray, *index: int) -> float:
    """``a[index]`` for the point ``index[-1]``, whether ``a`` is per point or one column."""
    p = index[-1] if a.shape[-1] > 1 else 0
    return float(a[(*index[:-1], p)])


class PerPoint:
    """A holder of per-point arrays (last axis: the ``n`` points) that can drop points.

    Attributes that are arrays with ``n`` along their last axis, and nested ``PerPoint``
    objects, are compacted by :meth:`compact`; anything else is left as it is. Views between
    attributes do not survive a compaction, so none is kept as an attribute.
    """

    n: int

    def compact(self, keep: np.ndarray) -> None:
        """Keep only the points where ``keep`` (a boolean ``(n,)`` array) is true."""
        n = self.n
        for name, value in list(vars(self).items()):
            if isinstance(value, PerPoint):
                value.compact(keep)
            elif isinstance(value, np.ndarray) and value.ndim and value.shape[-1] == n:
                setattr(self, name, np.ascontiguousarray(value[..., keep]))
        self.n = int(np.count_nonzero(keep))


class RotorArrays(PerPoint):
    """Tail and main rotor maps of every point (row 0 tail, row 1 main), with the arithmetic of
    :meth:`hil.plant.RotorMap.thrust` and :meth:`~hil.plant.RotorMap.thrust_slope`.

    Parameters
    ----------
    rotors : sequence of (RotorMap, RotorMap)
        ``(tail, main)`` of each point; every point has the same kinds (and polynomial
        lengths): the batch key says so.
    """

    def __init__(self, rotors: Sequence[tuple[RotorMap, RotorMap]]):
        self.n = n = len(rotors)
        rows = ([r[0] for r in rotors], [r[1] for r in rotors])
        self.kinds = (rows[0][0].kind, rows[1][0].kind)
        self.split = self.kinds == ("split_quadratic", "split_quadratic")
        self.FS = pair(*([r.full_scale_v for r in row] for row in rows))
        self.A = pair(*([r.a for r in row] for row in rows))
        self.BP = pair(*([r.b_pos for r in row] for row in rows))
        self.NBN = pair(*([-r.b_neg for r in row] for row in rows))  # -b_neg: exact
        self.SC = pair(*([r.thrust_scale for r in row] for row in rows))
        self.unit_scale = bool(np.all(self.SC == 1.0))  # 1.0 * f is f: the multiply is skipped
        # Polynomial maps: coefficients (highest power first) and the slope's (n - i) c.
        self.PC0, self.PC1 = (np.array([list(r.coeffs) for r in row], dtype=np.float64).T
                              .reshape(-1, n) for row in rows)
        self.PD0, self.PD1 = (np.array([[(len(r.coeffs) - 1 - i) * c
                                         for i, c in enumerate(r.coeffs[:-1])] for r in row],
                                       dtype=np.float64).T.reshape(-1, n) for row in rows)
        self.S = np.zeros((2, n))
        self.Q = np.zeros((2, n))
        self.B = np.zeros((2, n))
        self.M = np.zeros((2, n), dtype=bool)

    def _select(self, rows: slice) -> np.ndarray:
        """``b_pos`` where ``s >= 0`` else ``-b_neg`` (the scalar ``if``), on ``self.S``: in
        ``self.B``, which it returns."""
        M, B = self.M[rows], self.B[rows]
        np.greater_equal(self.S[rows], 0.0, M)
        np.copyto(B, self.NBN[rows])
        np.copyto(B, self.BP[rows], where=M)
        return B

    def thrust(self, u: np.ndarray, out: np.ndarray) -> None:
        """``out = F(u)`` (N) of both rotors; ``u`` the lagged voltages ``(2, n)`` (V)."""
        S = self.S
        _div(u, self.FS, S)
        if self.split:
            sel = self._select(slice(None))
            _mul(sel, S, sel)
            _mul(sel, S, sel)                 # (b s) s
            _mul(self.A, S, out)
            _add(out, sel, out)               # a s + b s s
            if not self.unit_scale:
                _mul(self.SC, out, out)       # scale * f
            return
        for r in (0, 1):
            self._thrust_row(r, out[r])

    def _thrust_row(self, r: int, out: np.ndarray) -> None:
        s = self.S[r]
        if self.kinds[r] == "split_quadratic":
            sel = self._select(slice(r, r + 1))[0]
            _mul(sel, s, sel)
            _mul(sel, s, sel)
            _mul(self.A[r], s, out)
            _add(out, sel, out)
        else:  # Horner from 0.0, as RotorMap.thrust
            out.fill(0.0)
            for c in (self.PC0, self.PC1)[r]:
                _mul(out, s, out)
                _add(out, c, out)
        _mul(self.SC[r], out, out)

    def thrust_and_slope(self, u: np.ndarray, thrust: np.ndarray, slope: np.ndarray) -> None:
        """``thrust = F(u)`` (N) and ``slope = dF/du`` (N/V) of both rotors at ``u`` (V)."""
        S = self.S
        _div(u, self.FS, S)
        if self.split:
            bs = self._select(slice(None))
            _mul(bs, S, bs)                   # b s, shared by F and dF/du
            _mul(bs, S, thrust)
            _mul(self.A, S, self.Q)
            _add(self.Q, thrust, thrust)      # a s + (b s) s
            _mul(bs, 2.0, slope)
            _add(self.A, slope, slope)        # a + 2 (b s)
            if not self.unit_scale:
                _mul(self.SC, thrust, thrust)
                _mul(self.SC, slope, slope)
            _div(slope, self.FS, slope)       # scale d / fs
            return
        for r in (0, 1):
            self._thrust_row(r, thrust[r])
            s, d = S[r], slope[r]
            if self.kinds[r] == "split_quadratic":
                sel = self._select(slice(r, r + 1))[0]
                _mul(sel, s, d)
                _mul(d, 2.0, d)
                _add(self.A[r], d, d)
            else:
                d.fill(0.0)
                for c in (self.PD0, self.PD1)[r]:
                    _mul(d, s, d)
                    _add(d, c, d)
            _mul(self.SC[r], d, d)
            _div(d, self.FS[r], d)


class PlantArrays(PerPoint):
    """Eq. 69 of every point: :func:`hil.plant.make_rhs` and :func:`hil.plant.rk4_step`.

    Parameters
    ----------
    params : sequence of TrmsParams
        One plant per point. Its inertias are taken from the properties ``D``, ``E``, ``F``,
        ``J_v``, ``K_cent`` (the inertia scales included, as ``make_rhs`` takes them), so
        the scaled plant's constants are the scalar plant's bits.
    """

    def __init__(self, params: Sequence[TrmsParams]):
        self.n = n = len(params)
        p = params
        self.rotors = RotorArrays([(q.tail, q.main) for q in p])
        self.L = pair([q.l_t for q in p], [q.l_m for q in p])
        self.FR = pair([q.f_h for q in p], [q.f_v for q in p])
        self.JK = per_point([q.main.inertia_kg_m2 * q.main.speed_gain for q in p])
        self.W2K = pair([2.0 * (q.D - q.E) for q in p], [q.K_cent for q in p])
        self.C_AB = pair([q.C for q in p], [q.A - q.B for q in p])
        self.G = per_point([q.g for q in p])
        self.RXN = pair([q.main.inertia_kg_m2 / q.main.time_constant_s * q.main.speed_gain
                         for q in p],
                        [q.tail.inertia_kg_m2 / q.tail.time_constant_s * q.tail.speed_gain
                         for q in p])
        self.DEc = pair([q.D for q in p], [q.E for q in p])
        self.Fc = per_point([q.F for q in p])
        self.T = pair([q.tail.time_constant_s for q in p], [q.main.time_constant_s for q in p])
        self.DEN = np.array([[0.0] * n, [q.J_v for q in p]])  # row 0: J_h per call; 1: J_v
        for name in ("F2", "NUM", "FW", "GT", "W2", "RX", "DD"):
            setattr(self, name, np.zeros((2, n)))
        self.SC3 = np.zeros((3, n))  # (s, c, s): [0:2] is (s, c), [1:3] is (c, s)
        self.LAG = np.zeros((3, n))  # (U_t - u_h, U_m - u_v, U_t - u_h), likewise
        self.t = np.zeros(n)
        self.K = np.zeros((4, 6, n))
        self.XS = np.zeros((6, n))

    def beam(self, x: np.ndarray, u: np.ndarray, eff: np.ndarray | None,
             torque: np.ndarray | None, out: np.ndarray, same_rotors: bool = False) -> None:
        """``out = (d yaw_rate, d pitch_rate)`` (rad/s^2) of eq. 69 at states ``x`` (6, n).

        ``u`` the rotors' inputs (2, n, V); ``eff`` (2, n) the thrust effectiveness of (tail,
        main) and ``torque`` (2, n) the external torques on (yaw, pitch), N m; ``None`` for
        ``hil.plant.NO_DISTURBANCE`` (the factor 1.0 is skipped, exact; the torque adds 0.0).
        ``self.LAG[0:2]`` holds ``u - x[4:6]`` (V) afterwards, which the rotor lags reuse.
        ``same_rotors``: ``x[4:6]`` and ``u`` are the last call's, so are its thrusts and
        reaction torques (not computed again).
        """
        SC3, NUM, t, W2 = self.SC3, self.NUM, self.t, self.W2
        SCa, SCb = SC3[0:2], SC3[1:3]
        s, c = SC3[0], SC3[1]
        _sin(x[1], s)
        _cos(x[1], c)
        np.copyto(SC3[2], s)
        if not same_rotors:
            self.rotors.thrust(x[4:6], self.F2)
        if eff is None:
            _mul(self.F2, self.L, NUM)        # 1.0 * F skipped: exact
        else:
            _mul(eff, self.F2, NUM)
            _mul(NUM, self.L, NUM)            # (eff F) l
        _mul(NUM[0], c, NUM[0])               # ((eff F_t) l_t) c
        _mul(self.FR, x[2:4], self.FW)
        _sub(NUM, self.FW, NUM)               # - f_h w_h ; - f_v w_v
        _mul(self.JK, x[5], t)
        _mul(t, x[3], t)
        _mul(t, s, t)
        _sub(NUM[0], t, NUM[0])               # - ((J_mr k_v u_v) w_v) s
        GT = self.GT
        _mul(self.C_AB, SCa, GT)              # (C s, (A - B) c)
        _sub(GT[1], GT[0], t)
        _mul(self.G, t, t)
        _add(NUM[1], t, NUM[1])               # + g ((A - B) c - C s)
        _mul(x[2], x[3], W2[0])
        _mul(x[2], x[2], W2[1])               # (w_h w_v, w_h w_h)
        _mul(W2, self.W2K, W2)                # (.. 2(D - E), .. K)
        _mul(W2, SCa, W2)                     # (.. s, .. c)
        _mul(W2, SCb, W2)                     # (.. c, .. s)
        _sub(NUM, W2, NUM)
        LAG, RX = self.LAG, self.RX
        if not same_rotors:
            _sub(u, x[4:6], LAG[0:2])         # (U_t - u_h, U_m - u_v)
            np.copyto(LAG[2], LAG[0])
            _mul(self.RXN, LAG[1:3], RX)      # (rxn_h (U_m - u_v), rxn_v (U_t - u_h))
        _mul(RX[0], c, t)
        _add(NUM[0], t, NUM[0])               # + rxn_h (U_m - u_v) c
        _add(NUM[1], RX[1], NUM[1])           # + rxn_v (U_t - u_h)
        if torque is None:
            _add(NUM, 0.0, NUM)
        else:
            _add(NUM, torque, NUM)
        DD, DEN = self.DD, self.DEN
        _mul(self.DEc, SCa, DD)
        _mul(DD, SCa, DD)                     # (D s s, E c c)
        _add(DD[0], DD[1], DEN[0])
        _add(DEN[0], self.Fc, DEN[0])         # J_h
        _div(NUM, DEN, out)                   # (/ J_h, / J_v)

    def derivative(self, x: np.ndarray, u: np.ndarray, eff: np.ndarray | None,
                   torque: np.ndarray | None, out: np.ndarray) -> None:
        """``out`` (6, n) = ``make_rhs(p)(x, u[0], u[1], dist)`` of every point."""
        self.beam(x, u, eff, torque, out[2:4])
        np.copyto(out[0:2], x[2:4])
        _div(self.LAG[0:2], self.T, out[4:6])  # (U - u) / T

    def rk4(self, x: np.ndarray, u: np.ndarray, eff: np.ndarray | None,
            torque: np.ndarray | None, dt: float, substeps: int = 1) -> None:
        """Advance ``x`` (6, n) in place by ``dt`` seconds (``substeps`` RK4 steps) with the
        rotor inputs ``u`` (2, n, V) held and the disturbance of :meth:`beam`, as
        ``hil.plant.rk4_step``."""
        h = dt / substeps
        h2, h6 = 0.5 * h, h / 6.0
        K1, K2, K3, K4 = self.K
        XS = self.XS
        f = self.derivative
        for _ in range(substeps):
            f(x, u, eff, torque, K1)
            _mul(K1, h2, XS)
            _add(x, XS, XS)                   # x + h2 a
            f(XS, u, eff, torque, K2)
            _mul(K2, h2, XS)
            _add(x, XS, XS)
            f(XS, u, eff, torque, K3)
            _mul(K3, h, XS)
            _add(x, XS, XS)
            f(XS, u, eff, torque, K4)
            _add(K2, K3, K2)
            _mul(K2, 2.0, K2)
            _add(K1, K2, K1)                  # a + 2 (b + c)
            _add(K1, K4, K1)                  # ... + d
            _mul(K1, h6, K1)
            _add(x, K1, x)                    # x + h6 (...)


class NominalArrays(PerPoint):
    """The controller's nominal model of every point (``hil.trms_control.trms_steps``):
    ``f1``, ``g1`` (step 2), ``rho1`` (step 3's coordinate), ``f3 = J1 f2``, ``g3 = J1 g2``.

    Parameters
    ----------
    params : sequence of TrmsParams
        The nominal plant of each point (``hil.build.plant_params``).
    """

    def __init__(self, params: Sequence[TrmsParams]):
        self.n = n = len(params)
        p = params
        self.rotors = RotorArrays([(q.tail, q.main) for q in p])
        self.DEc = pair([q.D for q in p], [q.E for q in p])
        self.Fc = per_point([q.F for q in p])
        self.NFR = pair([-q.f_h for q in p], [-q.f_v for q in p])
        self.JK = per_point([q.main.inertia_kg_m2 * q.main.speed_gain for q in p])
        self.C_AB = pair([q.C for q in p], [q.A - q.B for q in p])
        self.G = per_point([q.g for q in p])
        self.W2K = pair([q.D - q.E for q in p], [q.K_cent for q in p])
        self.LT = per_point([q.l_t for q in p])
        self.DEN = np.array([[0.0] * n, [q.J_v for q in p]])
        self.T = pair([q.tail.time_constant_s for q in p], [q.main.time_constant_s for q in p])
        self.LMJV = per_point([q.l_m / q.J_v for q in p])
        for name in ("DD", "GT", "W2", "SL"):
            setattr(self, name, np.zeros((2, n)))
        self.SC3 = np.zeros((3, n))  # (s, c, s)
        self.t = np.zeros(n)

    def evaluate(self, x: np.ndarray, f1: np.ndarray, g1: np.ndarray, rho: np.ndarray,
                 f3: np.ndarray, g3: np.ndarray) -> None:
        """Fill ``f1, g1`` (rad/s^2, rad/s^2/N), ``rho`` (N), ``f3`` (N/s) and ``g3`` (N/s/V),
        each ``(2, n)`` (yaw/tail, pitch/main), at the estimates ``x`` (6, n)."""
        SC3, DD, DEN, t, W2 = self.SC3, self.DD, self.DEN, self.t, self.W2
        SCa, SCb = SC3[0:2], SC3[1:3]
        s, c = SC3[0], SC3[1]
        _sin(x[1], s)
        _cos(x[1], c)
        np.copyto(SC3[2], s)
        _mul(self.DEc, SCa, DD)
        _mul(DD, SCa, DD)
        _add(DD[0], DD[1], DEN[0])
        _add(DEN[0], self.Fc, DEN[0])         # jh = D s s + E c c + F
        _mul(self.NFR, x[2:4], f1)            # (-f_h w_h, -f_v w_v)
        _mul(self.JK, x[5], t)
        _mul(t, x[3], t)
        _mul(t, s, t)
        _sub(f1[0], t, f1[0])                 # - J_mr k_v x5 w_v s
        GT = self.GT
        _mul(self.C_AB, SCa, GT)
        _sub(GT[1], GT[0], t)
        _mul(self.G, t, t)
        _add(f1[1], t, f1[1])                 # + g (A_B c - C s)
        _mul(x[2], x[3], W2[0])
        _mul(x[2], x[2], W2[1])               # (w_h w_v, w_h w_h)
        _mul(W2, self.W2K, W2)                # (.. (D - E), .. K)
        _mul(W2[0], 2.0, W2[0])               # .. 2.0
        _mul(W2, SCa, W2)                     # (.. s, .. c)
        _mul(W2, SCb, W2)                     # (.. c, .. s)
        _sub(f1, W2, f1)
        _div(f1, DEN, f1)                     # (/ jh, / J_v)
        _mul(self.LT, c, g1[0])
        _div(g1[0], DEN[0], g1[0])            # l_t c / jh
        np.copyto(g1[1], self.LMJV)           # l_m / J_v
        self.rotors.thrust_and_slope(x[4:6], rho, self.SL)
        np.negative(x[4:6], f3)
        _div(f3, self.T, f3)
        _mul(self.SL, f3, f3)                 # slope (-u / T)
        _div(self.SL, self.T, g3)             # slope / T
