"""Tracking metrics of a run: the report printed by ``simulate``, ``dry-run``, ``run`` and
``report``, from per-tick arrays (reference, measured angles, requested and applied input).

Errors are ``reference - measured`` in degrees; the measured angle is what the rig's encoders
report (with ``sensors.ideal`` the true angle), so a simulation and a hardware run are judged
the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TRACE_COLUMNS", "RunTrace", "RunMetrics", "LatencyHistogram", "make_report",
           "parse_window", "format_report"]


TRACE_COLUMNS = ("t", "ref_yaw", "ref_pitch", "meas_yaw", "meas_pitch", "u_req_tail",
                 "u_req_main", "u_cmd_tail", "u_cmd_main")
"""The columns of a trace row (s, rad, rad, rad, rad, V, V, V, V): time, the reference, the
measured angles, the controller's requested input and the command sent. A row is built in one
place, :meth:`hil.pipeline.ControlPipeline.trace_row`; the slices below read it by name."""
_T = TRACE_COLUMNS.index("t")
_REF = slice(TRACE_COLUMNS.index("ref_yaw"), TRACE_COLUMNS.index("ref_pitch") + 1)
_MEAS = slice(TRACE_COLUMNS.index("meas_yaw"), TRACE_COLUMNS.index("meas_pitch") + 1)
_U_REQ = slice(TRACE_COLUMNS.index("u_req_tail"), TRACE_COLUMNS.index("u_req_main") + 1)
_U_CMD = slice(TRACE_COLUMNS.index("u_cmd_tail"), TRACE_COLUMNS.index("u_cmd_main") + 1)


@dataclass
class RunTrace:
    """Per-tick arrays of a run (``n`` ticks filled out of the preallocated length).

    ``rows`` is one ``(ticks, 9)`` array, written a row per tick in one assignment (the loop's
    bookkeeping); ``t``, ``ref``, ``meas``, ``u_req`` and ``u_cmd`` are views of its columns.
    """

    rate_hz: float
    rows: np.ndarray      # (ticks, 9): the TRACE_COLUMNS
    n: int = 0

    @classmethod
    def allocate(cls, ticks: int, rate_hz: float) -> RunTrace:
        return cls(rate_hz, np.zeros((ticks, len(TRACE_COLUMNS))))

    @property
    def t(self) -> np.ndarray:
        return self.rows[:, _T]

    @property
    def ref(self) -> np.ndarray:      # rad
        return self.rows[:, _REF]

    @property
    def meas(self) -> np.ndarray:     # rad, measured angles
        return self.rows[:, _MEAS]

    @property
    def u_req(self) -> np.ndarray:    # V, controller output before saturation
        return self.rows[:, _U_REQ]

    @property
    def u_cmd(self) -> np.ndarray:    # V, command sent (saturated, mV-quantised)
        return self.rows[:, _U_CMD]


def parse_window(text: str) -> tuple[float, float]:
    """``"15:30"`` → ``(15.0, 30.0)`` seconds; raises ``ValueError`` with what is expected."""
    a, sep, b = text.partition(":")
    try:
        lo, hi = float(a), float(b)
    except ValueError:
        raise ValueError(f"a window is FROM:TO in seconds, e.g. 15:30; got {text!r}") from None
    if not sep or not lo < hi:
        raise ValueError(f"a window is FROM:TO in seconds with FROM < TO; got {text!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0:
        raise ValueError(f"a window is FROM:TO in finite seconds with 0 <= FROM < TO (a run's "
                         f"time starts at 0); got {text!r}")
    return lo, hi


class _Sums:
    """Exact running sums of one selection of ticks: per axis the squared, absolute and
    largest error (deg), the saturated ticks per rotor, the command's energy and variation."""

    __slots__ = ("n", "sq", "ab", "mx", "sat", "u2", "tv", "u_last")

    def __init__(self):
        self.n = 0
        self.sq = [0.0, 0.0]
        self.ab = [0.0, 0.0]
        self.mx = [0.0, 0.0]
        self.sat = [0, 0]
        self.u2 = [0.0, 0.0]
        self.tv = [0.0, 0.0]
        self.u_last: np.ndarray | None = None

    def add(self, err_deg: np.ndarray, sat: np.ndarray, u: np.ndarray) -> None:
        if not len(err_deg):
            return
        self.n += len(err_deg)
        for j in (0, 1):
            e = err_deg[:, j]
            self.sq[j] += float(np.dot(e, e))
            a = np.abs(e)
            self.ab[j] += float(a.sum())
            self.mx[j] = max(self.mx[j], float(a.max()))
            self.sat[j] += int(sat[:, j].sum())
            self.u2[j] += float(np.dot(u[:, j], u[:, j]))
        steps = np.abs(np.diff(u, axis=0)).sum(axis=0)
        if self.u_last is not None:
            steps = steps + np.abs(u[0] - self.u_last)
        self.tv[0] += float(steps[0])
        self.tv[1] += float(steps[1])
        self.u_last = u[-1].copy()

    def stats(self, dt: float) -> dict:
        def axis(j: int) -> dict:
            if not self.n:
                return {"rmse_deg": None, "max_abs_err_deg": None, "iae_deg_s": None}
            return {"rmse_deg": math.sqrt(self.sq[j] / self.n), "max_abs_err_deg": self.mx[j],
                    "iae_deg_s": self.ab[j] * dt}

        return {"yaw": axis(0), "pitch": axis(1)}


class RunMetrics:
    """The report's tracking metrics of a run, accumulated block by block in bounded memory.

    Feed it rows of ``(t, ref_yaw, ref_pitch, meas_yaw, meas_pitch, u_req_tail, u_req_main,
    u_cmd_tail, u_cmd_main)`` (the :class:`RunTrace` layout, rad and V) with :meth:`add`, in
    tick order and in blocks of any size; :meth:`report` gives what :func:`make_report` gives
    for all the rows at once (up to the order of floating-point summation: the sums run per
    block). A run of any length costs the same memory: the loop keeps one block.
    """

    def __init__(self, rate_hz: float, windows: list[tuple[float, float]], limit_v: float):
        self.rate_hz = rate_hz
        self.windows = list(windows)
        self.limit_v = limit_v
        self.ticks = 0
        """Ticks the run reached (the last row's tick + 1): rows of skipped ticks are absent."""
        self._all = _Sums()
        self._win = [_Sums() for _ in self.windows]

    def add(self, rows: np.ndarray) -> None:
        """Fold ``rows`` (an ``(n, 9)`` array, tick order) into the sums."""
        if not len(rows):
            return
        err = np.degrees(rows[:, _REF] - rows[:, _MEAS])
        sat = np.abs(rows[:, _U_REQ]) >= self.limit_v - 1e-12
        u = rows[:, _U_CMD]
        self._all.add(err, sat, u)
        t = rows[:, _T]
        for (lo, hi), sums in zip(self.windows, self._win):
            if t[0] >= hi or t[-1] < lo:
                continue
            sel = (t >= lo) & (t < hi)
            sums.add(err[sel], sat[sel], u[sel])
        self.ticks = int(round(t[-1] * self.rate_hz)) + 1

    def report(self, scenario: str = "") -> dict:
        """The report contract of ``hil simulate --json``."""
        dt = 1.0 / self.rate_hz
        a = self._all
        n = a.n
        effort = {}
        for j, name in enumerate(("tail", "main")):
            effort[f"{name}_rms_v"] = math.sqrt(a.u2[j] / n) if n else 0.0
            effort[f"{name}_total_variation_v"] = a.tv[j]
        return {
            "scenario": scenario,
            "ticks": int(self.ticks),
            "rate_hz": self.rate_hz,
            "duration_s": self.ticks / self.rate_hz,
            "windows": [{"from_s": lo, "to_s": hi, "ticks": w.n, **w.stats(dt)}
                        for (lo, hi), w in zip(self.windows, self._win)],
            "overall": a.stats(dt),
            "saturation_fraction": {"tail": a.sat[0] / n if n else 0.0,
                                    "main": a.sat[1] / n if n else 0.0},
            "control_effort": effort,
        }


def make_report(tr: RunTrace, windows: list[tuple[float, float]], limit_v: float,
                scenario: str = "") -> dict:
    """The report contract of ``hil simulate --json`` (see docs/cli.md) for a whole trace."""
    metrics = RunMetrics(tr.rate_hz, windows, limit_v)
    metrics.add(tr.rows[: tr.n])
    return metrics.report(scenario)


class LatencyHistogram:
    """Percentiles of a per-tick time (µs) in bounded memory: log-spaced bins 1 % wide from
    0.1 µs to 10 s, a bin below (reported as 0) and one above (reported as 10 s).

    A percentile is the representative (geometric middle) of the bin holding that order
    statistic, so it is within 0.5 % of the exact value (``numpy.percentile`` with
    ``method="lower"``), and exact for 0. 1 853 bins, 15 KB, whatever the run's length.
    """

    LO_US, HI_US, RATIO = 0.1, 1e7, 1.01

    def __init__(self):
        n = int(math.ceil(math.log(self.HI_US / self.LO_US) / math.log(self.RATIO)))
        self.edges = self.LO_US * self.RATIO ** np.arange(n + 1)
        self.counts = np.zeros(n + 2, dtype=np.int64)  # [0, LO), n log bins, [HI, inf)
        mids = np.sqrt(self.edges[:-1] * self.edges[1:])
        self._values = np.concatenate(([0.0], mids, [self.HI_US]))

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def add(self, values_us: np.ndarray) -> None:
        if len(values_us):
            idx = np.searchsorted(self.edges, values_us, side="right")
            self.counts += np.bincount(idx, minlength=len(self.counts))

    def percentile(self, q: float) -> float | None:
        n = self.n
        if not n:
            return None
        rank = int(math.floor(q / 100.0 * (n - 1)))
        i = int(np.searchsorted(np.cumsum(self.counts), rank, side="right"))
        return round(float(self._values[i]), 1)


def _fmt(v) -> str:
    return "   n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:7.3f}"


def format_report(rep: dict) -> str:
    """A short human summary of a report."""
    lines = [f"{rep['scenario'] or 'run'}: {rep['ticks']} ticks at {rep['rate_hz']:g} Hz "
             f"({rep['duration_s']:g} s)",
             "                     yaw rmse   max|e|    pitch rmse   max|e|   (deg)"]

    def row(label, s):
        return (f"  {label:<18} {_fmt(s['yaw']['rmse_deg'])}  {_fmt(s['yaw']['max_abs_err_deg'])}"
                f"      {_fmt(s['pitch']['rmse_deg'])}  {_fmt(s['pitch']['max_abs_err_deg'])}")

    lines.append(row("overall", rep["overall"]))
    for w in rep["windows"]:
        lines.append(row(f"[{w['from_s']:g} s, {w['to_s']:g} s)", w))
    sf, ce = rep["saturation_fraction"], rep["control_effort"]
    lines.append(f"  saturated: tail {100 * sf['tail']:.1f} %, main {100 * sf['main']:.1f} %;"
                 f"  rms input: tail {ce['tail_rms_v']:.3f} V, main {ce['main_rms_v']:.3f} V")
    for key in ("timing", "link"):
        if key in rep:
            lines.append(f"  {key}: " + ", ".join(f"{k} {v}" for k, v in rep[key].items()))
    return "\n".join(lines)
