"""The report's metrics over many points, folded tick by tick in bounded memory.

:class:`FastMetrics` keeps, per point, the running sums of :class:`hil.report.RunMetrics`
(squared, absolute and largest error per axis, saturated ticks, the command's energy and
variation; overall and per window) as arrays, adds one tick at a time and fills a
``RunMetrics`` per point at the end, so the report is ``RunMetrics.report``'s own. Its sums run
tick by tick where ``RunMetrics`` sums blocks of rows with numpy's reductions: the floating
point sums may differ in their last bits (relative 1e-13), the largest error and the
saturation counts cannot. The largest error is taken per block of ``hil.simulate.BLOCK_TICKS``
ticks as ``RunMetrics`` takes it (a block whose errors hold a NaN leaves it unchanged there).

:class:`ExactMetrics` instead keeps the last block of rows of every point and hands each
point's rows to its own ``RunMetrics`` in the blocks ``hil simulate`` hands over: the same
rows in the same blocks give the same report, bit for bit. It holds 9 doubles per point and
tick of a block (74 MB per 1000 points) and costs some 20 % more time (a
``RunMetrics.add`` per point and block).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.batch.model import PerPoint, at, per_point
from hil.report import RunMetrics
from hil.simulate import BLOCK_TICKS

__all__ = ["FastMetrics", "ExactMetrics"]

_mul, _add, _sub = np.multiply, np.add, np.subtract


class _SumArrays(PerPoint):
    """One selection of ticks (the run, or a window): the sums of ``hil.report._Sums``."""

    def __init__(self, n: int):
        self.n = n
        self.count = 0
        self.has_last = False
        for name in ("sq", "ab", "mx", "bm", "u2", "tv"):
            setattr(self, name, np.zeros((2, n)))
        self.sat = np.zeros((2, n), dtype=np.int64)

    def add(self, e2: np.ndarray, ae: np.ndarray, sat: np.ndarray, uu: np.ndarray,
            du: np.ndarray) -> None:
        self.count += 1
        _add(self.sq, e2, self.sq)
        _add(self.ab, ae, self.ab)
        np.maximum(self.bm, ae, out=self.bm)    # NaN-propagating, as ndarray.max of a block
        _add(self.sat, sat, self.sat)
        _add(self.u2, uu, self.u2)
        if self.has_last:
            _add(self.tv, du, self.tv)
        self.has_last = True

    def end_block(self) -> None:
        """Fold the block's largest error in as ``max(mx, block max)`` does (NaN: no change)."""
        np.copyto(self.mx, self.bm, where=self.bm > self.mx)
        self.bm[...] = 0.0

    def fill(self, sums, p: int) -> None:
        """Write point ``p``'s sums into a ``hil.report._Sums`` (its partial block's largest
        error folded in, as the last ``RunMetrics.add`` does)."""
        sums.n = self.count
        sums.sq = [float(self.sq[0, p]), float(self.sq[1, p])]
        sums.ab = [float(self.ab[0, p]), float(self.ab[1, p])]
        sums.mx = [max(float(self.mx[j, p]), float(self.bm[j, p])) for j in (0, 1)]
        sums.sat = [int(self.sat[0, p]), int(self.sat[1, p])]
        sums.u2 = [float(self.u2[0, p]), float(self.u2[1, p])]
        sums.tv = [float(self.tv[0, p]), float(self.tv[1, p])]


class FastMetrics(PerPoint):
    """Running sums of every point's metrics, overall and per window.

    Parameters
    ----------
    rate_hz : float
        The control rate (common to the batch).
    windows : sequence of (float, float)
        Report windows ``[from, to)`` (s).
    limits_v : sequence of float
        ``plant.input_limit_v`` of each point (V): a tick is saturated at
        ``|u_requested| >= limit - 1e-12``.
    """

    def __init__(self, rate_hz: float, windows: Sequence[tuple[float, float]],
                 limits_v: Sequence[float]):
        self.n = n = len(limits_v)
        self.rate_hz = rate_hz
        self.windows = list(windows)  # as given: the report shows them so, as RunMetrics
        self.limits_v = per_point(limits_v)
        self.SATLIM = self.limits_v - 1e-12
        self.all = _SumArrays(n)
        self.win = [_SumArrays(n) for _ in self.windows]
        for name in ("E", "AE", "E2", "UU", "DU", "ULAST", "V"):
            setattr(self, name, np.zeros((2, n)))
        self.SAT = np.zeros((2, n), dtype=bool)
        self.in_block = 0

    def compact(self, keep: np.ndarray) -> None:
        super().compact(keep)
        for w in self.win:
            w.compact(keep)

    def add(self, k: int, t: float, ref: np.ndarray, meas: np.ndarray, u_req: np.ndarray,
            u_cmd: np.ndarray) -> None:
        """Fold in tick ``k`` at time ``t``: reference and measured angles (rad), requested
        and commanded input (V), each (2, n) (the reference may be (2, 1))."""
        E, AE, E2, UU, DU, SAT = self.E, self.AE, self.E2, self.UU, self.DU, self.SAT
        _sub(ref, meas, E)
        np.degrees(E, E)
        np.abs(E, AE)
        _mul(E, E, E2)
        np.abs(u_req, UU)
        np.greater_equal(UU, self.SATLIM, SAT)
        _mul(u_cmd, u_cmd, UU)
        _sub(u_cmd, self.ULAST, DU)
        np.abs(DU, DU)
        np.copyto(self.ULAST, u_cmd)
        self.all.add(E2, AE, SAT, UU, DU)
        for (lo, hi), w in zip(self.windows, self.win):
            if lo <= t < hi:
                w.add(E2, AE, SAT, UU, DU)
        self.in_block += 1
        if self.in_block == BLOCK_TICKS:
            self.end_block()

    def end_block(self) -> None:
        self.all.end_block()
        for w in self.win:
            w.end_block()
        self.in_block = 0

    def report(self, p: int, k_last: int, scenario: str) -> dict:
        """Point ``p``'s ``RunMetrics.report`` after its last row, at tick ``k_last``."""
        m = RunMetrics(self.rate_hz, self.windows, at(self.limits_v, p))
        self.all.fill(m._all, p)
        for w, sums in zip(self.win, m._win):
            w.fill(sums, p)
        m.ticks = int(round(k_last * (1.0 / self.rate_hz) * self.rate_hz)) + 1
        return m.report(scenario)


class ExactMetrics(PerPoint):
    """Every point's own ``RunMetrics``, fed the rows ``hil simulate`` would feed it.

    Parameters
    ----------
    rate_hz, windows, limits_v
        As :class:`FastMetrics`.
    """

    def __init__(self, rate_hz: float, windows: Sequence[tuple[float, float]],
                 limits_v: Sequence[float]):
        self.n = n = len(limits_v)
        self.metrics = [RunMetrics(rate_hz, list(windows), float(v)) for v in limits_v]
        self.rows = np.zeros((BLOCK_TICKS, 9, n))
        self.in_block = 0

    def compact(self, keep: np.ndarray) -> None:
        self.metrics = [m for m, k in zip(self.metrics, keep) if k]
        super().compact(keep)

    def add(self, k: int, t: float, ref: np.ndarray, meas: np.ndarray, u_req: np.ndarray,
            u_cmd: np.ndarray) -> None:
        """Write tick ``k``'s row (``hil.pipeline.ControlPipeline.trace_row``'s columns)."""
        row = self.rows[self.in_block]
        row[0] = t
        np.copyto(row[1:3], ref)
        np.copyto(row[3:5], meas)
        np.copyto(row[5:7], u_req)
        np.copyto(row[7:9], u_cmd)
        self.in_block += 1
        if self.in_block == BLOCK_TICKS:
            for p0 in range(0, self.n, 64):  # each point's rows C-contiguous, as simulate's
                chunk = np.ascontiguousarray(self.rows[:, :, p0:p0 + 64].transpose(2, 0, 1))
                for m, rows in zip(self.metrics[p0:p0 + 64], chunk):
                    m.add(rows)
            self.in_block = 0

    def report(self, p: int, k_last: int, scenario: str) -> dict:
        """Point ``p``'s report after its last row: its partial block handed over first."""
        m = self.metrics[p]
        if self.in_block:
            m.add(np.ascontiguousarray(self.rows[:self.in_block, :, p]))
        return m.report(scenario)
