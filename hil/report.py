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

__all__ = ["RunTrace", "make_report", "parse_window", "format_report"]


@dataclass
class RunTrace:
    """Per-tick arrays of a run (``n`` ticks filled out of the preallocated length).

    ``rows`` is one ``(ticks, 9)`` array, written a row per tick in one assignment (the loop's
    bookkeeping); ``t``, ``ref``, ``meas``, ``u_req`` and ``u_cmd`` are views of its columns.
    """

    rate_hz: float
    rows: np.ndarray      # (ticks, 9): t, ref (2), meas (2), u_req (2), u_cmd (2)
    n: int = 0

    @classmethod
    def allocate(cls, ticks: int, rate_hz: float) -> RunTrace:
        return cls(rate_hz, np.zeros((ticks, 9)))

    @property
    def t(self) -> np.ndarray:
        return self.rows[:, 0]

    @property
    def ref(self) -> np.ndarray:      # rad
        return self.rows[:, 1:3]

    @property
    def meas(self) -> np.ndarray:     # rad, measured angles
        return self.rows[:, 3:5]

    @property
    def u_req(self) -> np.ndarray:    # V, controller output before saturation
        return self.rows[:, 5:7]

    @property
    def u_cmd(self) -> np.ndarray:    # V, command sent (saturated, mV-quantised)
        return self.rows[:, 7:9]


def parse_window(text: str) -> tuple[float, float]:
    """``"15:30"`` → ``(15.0, 30.0)`` seconds; raises ``ValueError`` with what is expected."""
    a, sep, b = text.partition(":")
    try:
        lo, hi = float(a), float(b)
    except ValueError:
        raise ValueError(f"a window is FROM:TO in seconds, e.g. 15:30; got {text!r}") from None
    if not sep or not lo < hi:
        raise ValueError(f"a window is FROM:TO in seconds with FROM < TO; got {text!r}")
    return lo, hi


def _axis_stats(err_deg: np.ndarray, dt: float) -> dict:
    if err_deg.size == 0:
        return {"rmse_deg": None, "max_abs_err_deg": None, "iae_deg_s": None}
    a = np.abs(err_deg)
    return {"rmse_deg": float(np.sqrt(np.mean(err_deg**2))), "max_abs_err_deg": float(a.max()),
            "iae_deg_s": float(a.sum() * dt)}


def _stats(tr: RunTrace, sel: slice | np.ndarray) -> dict:
    err = np.degrees(tr.ref[: tr.n] - tr.meas[: tr.n])[sel]
    dt = 1.0 / tr.rate_hz
    return {"yaw": _axis_stats(err[:, 0], dt), "pitch": _axis_stats(err[:, 1], dt)}


def make_report(tr: RunTrace, windows: list[tuple[float, float]], limit_v: float,
                scenario: str = "") -> dict:
    """The report contract of ``hil simulate --json`` (see docs/cli.md)."""
    n = tr.n
    t = tr.t[:n]
    out_windows = []
    for lo, hi in windows:
        sel = (t >= lo) & (t < hi)
        out_windows.append({"from_s": lo, "to_s": hi, "ticks": int(sel.sum()), **_stats(tr, sel)})
    u = tr.u_cmd[:n]
    sat = np.abs(tr.u_req[:n]) >= limit_v - 1e-12
    effort = {}
    for j, name in enumerate(("tail", "main")):
        effort[f"{name}_rms_v"] = float(np.sqrt(np.mean(u[:, j] ** 2))) if n else 0.0
        effort[f"{name}_total_variation_v"] = float(np.abs(np.diff(u[:, j])).sum()) if n else 0.0
    return {
        "scenario": scenario,
        "ticks": int(n),
        "rate_hz": tr.rate_hz,
        "duration_s": n / tr.rate_hz,
        "windows": out_windows,
        "overall": _stats(tr, slice(None)),
        "saturation_fraction": {"tail": float(sat[:, 0].mean()) if n else 0.0,
                                "main": float(sat[:, 1].mean()) if n else 0.0},
        "control_effort": effort,
    }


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
