"""Recordings as identification data: the applied inputs, the angles and the tachos per tick.

A sample's ``u_*_in_effect_mv`` is what the device applied over the interval that starts at
that sample: ``x[k+1] = step(x[k], u_in_effect[k])`` (the device applies a command a tick
after the sample it answers). Ticks missing from a recording (a late host, a damaged part)
keep the last input in effect, as the device did, and give no residual.

Only the recorded measurements and the recorded config's *model* (``plant.*``) are used:
``truth.*`` keys (a simulated rig's hidden plant) are never read. A scenario's scripted
disturbances exist only in a simulated plant, so a recording is used up to the first one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil import build
from hil.config import Config
from hil.errors import ConfigError
from hil.plant import TrmsParams
from hil.replay import load_recording, paired_columns

__all__ = ["Experiment", "Segment", "load_experiment", "segments", "SAMPLE_FIELDS"]

SAMPLE_FIELDS = ("tick", "yaw_rad", "pitch_rad", "omega_tail_rad_s", "omega_main_rad_s",
                 "u_tail_in_effect_mv", "u_main_in_effect_mv")
"""The ``/trms/sample`` fields identification reads."""


@dataclass(frozen=True)
class Experiment:
    """One recording's data, on the device's tick grid from its first recorded sample.

    Attributes
    ----------
    path : str
        The recording.
    cfg : Config
        Its recorded config (the model, ``plant.*``, is the fit's starting point).
    model : TrmsParams
        ``plant.*`` of the recorded config.
    Ts : float
        Tick (s).
    substeps : int
        RK4 steps per tick of the recorded config's plant.
    u : ndarray, shape (2, n)
        Rotor voltages (tail, main) in effect from tick ``i`` to ``i + 1`` (V, the rig's
        output signs applied: what the rotors got).
    have : ndarray of bool, shape (n,)
        Whether tick ``i`` has a recorded sample.
    y : ndarray, shape (4, n)
        Yaw, pitch (rad), tail and main rotor speeds (rad/s) at tick ``i`` (NaN where absent).
    u0 : tuple of float
        The rotors' lagged voltages at the first tick (the scenario's initial state).
    counts_per_rev : (int, int)
        Encoder resolution (yaw, pitch), for the angle residuals' weights.
    rad_s_per_count : (float, float)
        Tacho resolution (tail, main).
    notes : list of str
        What was cut or skipped, to show the user.
    """

    path: str
    cfg: Config
    model: TrmsParams
    Ts: float
    substeps: int
    u: np.ndarray
    have: np.ndarray
    y: np.ndarray
    u0: tuple[float, float]
    counts_per_rev: tuple[int, int]
    rad_s_per_count: tuple[float, float]
    notes: tuple[str, ...]

    @property
    def n(self) -> int:
        return self.u.shape[1]

    @property
    def duration_s(self) -> float:
        return self.n * self.Ts


@dataclass(frozen=True)
class Segment:
    """A stretch of experiment ``experiment`` simulated from its own initial state: ticks
    ``start`` to ``start + length - 1``; ``start`` has a recorded sample."""

    experiment: int
    start: int
    length: int


def load_experiment(path: str) -> Experiment:
    """Read ``path`` for identification.

    Raises
    ------
    ConfigError
        Not a trms-hil recording, a topic or field missing, or too little data (exit 2).
    """
    rec, cfg, notes = load_recording(path)
    s, _ = paired_columns(rec)  # load_recording checked the topics' fields
    tick = s["tick"].astype(np.int64)
    if len(tick) < 2:
        raise ConfigError(str(path), f"{len(tick)} samples: nothing to identify from")
    order = np.argsort(tick, kind="stable")
    tick = tick[order]
    keep = np.concatenate(([True], np.diff(tick) > 0))  # a repeated tick: the first
    order, tick = order[keep], tick[keep]
    Ts = cfg.sample_time_s
    first = int(tick[0])
    n = int(tick[-1]) - first + 1
    cut = _first_disturbance_tick(cfg)
    if cut is not None and cut - first < n:
        n = max(cut - first, 0)
        notes.append(f"{path}: used up to t = {cut * Ts:g} s, where the scenario's first "
                     "scripted disturbance starts (only a simulated plant has it)")
    if n < 2:
        raise ConfigError(str(path), "no samples before the scenario's first disturbance")
    idx = tick - first
    inside = idx < n
    order, idx = order[inside], idx[inside]
    have = np.zeros(n, dtype=bool)
    have[idx] = True
    y = np.full((4, n), np.nan)
    for row, name in enumerate(SAMPLE_FIELDS[1:5]):
        y[row, idx] = s[name][order]
    rig = build.rig_map(cfg)
    st, sm = rig.out_sign
    u = np.empty((2, n))
    for row, name, sign in ((0, "u_tail_in_effect_mv", st), (1, "u_main_in_effect_mv", sm)):
        mv = np.full(n, np.nan)
        mv[idx] = s[name][order].astype(np.float64)
        u[row] = _hold(mv) * (sign / 1000.0)
    missing = n - int(have.sum())
    if missing:
        notes.append(f"{path}: {missing} of {n} ticks have no sample (the last input is held "
                     "over them, as the device held it)")
    init = cfg["scenario.initial"]
    u0 = (init["u_tail_v"], init["u_main_v"]) if first == 0 else (float(u[0, 0]),
                                                                  float(u[1, 0]))
    if first != 0:
        notes.append(f"{path}: the first sample is tick {first}, not 0: the rotors are taken "
                     "as settled at the first input in effect")
    return Experiment(path=str(path), cfg=cfg, model=build.plant_params(cfg, check=False),
                      Ts=Ts, substeps=int(cfg["plant.rk4_substeps"]), u=u, have=have, y=y,
                      u0=u0, counts_per_rev=tuple(rig.counts_per_rev),
                      rad_s_per_count=tuple(rig.rad_s_per_count), notes=tuple(notes))


def _first_disturbance_tick(cfg: Config) -> int | None:
    times = [d["from_s"] for d in cfg["scenario.disturbances"]]
    if not times:
        return None
    return max(int(math.ceil(min(times) / cfg.sample_time_s - 1e-9)), 0)


def _hold(v: np.ndarray) -> np.ndarray:
    """NaNs replaced by the last value before them (0 before the first)."""
    ok = ~np.isnan(v)
    pos = np.where(ok, np.arange(len(v)), 0)
    np.maximum.accumulate(pos, out=pos)
    out = v[pos]
    if not ok[0]:
        first = int(np.argmax(ok)) if ok.any() else len(v)
        out[:first] = 0.0
    return out


def segments(experiments: list[Experiment], length_s: float) -> list[Segment]:
    """Cut every experiment into segments of ``length_s`` (the last one of each at least half
    as long, else merged into the one before it); each starts on a recorded sample."""
    out: list[Segment] = []
    for e_i, e in enumerate(experiments):
        L = max(int(round(length_s / e.Ts)), 2)
        starts = list(range(0, e.n - 1, L))
        if len(starts) > 1 and e.n - starts[-1] < L // 2:
            starts.pop()
        for j, a in enumerate(starts):
            b = starts[j + 1] if j + 1 < len(starts) else e.n
            while a < b - 1 and not e.have[a]:
                a += 1
            if b - a >= 2 and e.have[a]:
                out.append(Segment(e_i, a, b - a))
    return out
