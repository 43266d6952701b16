"""The grey-box fit: output error over segments, variable projection, scipy's least squares.

The unknowns are the plant parameters (normalised by their starting values) and each fitted
segment's initial beam state. For given parameters the best initial states are found segment
by segment (Gauss-Newton on four unknowns each, vectorised over the segments); the outer
problem in the parameters alone is then solved by ``scipy.optimize.least_squares`` (trust
region reflective, bounds keeping physical parameters positive) on the residuals at those
states, with the Jacobian projected onto the complement of the states' (variable projection,
Kaufman's form). Its normal matrix is the Schur complement of the full problem's, so the
parameters' covariance comes from it directly.

Residuals: the angles over the segments, each over the encoder's rounding (a count over
sqrt 12), and the tachos over the ticks of the same segments, each over its noise (estimated
from the recording's own sample-to-sample differences). Both at every ``step``-th tick.

What the data cannot tell: a parameter whose Jacobian column is zero at the start (its
input range never visited: a branch of a rotor map, say) is *not excited*. After the fit, a
near-null direction of the normal matrix (a combination the data does not see) holds one of
its members, the largest part of it, so that the others are found relative to it; without
such a direction, a parameter whose 95 % interval is wider than ``max_relative_ci`` of its
value is *not determined*. None of these is returned as a number: each is held at its
starting value, and the rest is fitted again without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hil.errors import RunError
from hil.identify.data import Experiment, Segment, segments
from hil.identify.model import SegmentGrid, lag_factor, rotor_lag
from hil.identify.params import FitKey, get, with_values
from hil.plant import TrmsParams

__all__ = ["FitOptions", "FitResult", "ParameterResult", "Validation", "fit", "validate"]

_STATE_STEPS = (1e-6, 1e-6, 1e-6, 1e-6)  # rad, rad, rad/s, rad/s
_PARAM_STEP = 1e-6                          # relative to the starting value
_NULL_RATIO = 1e-6                          # eigenvalue ratio of the correlation matrix
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class FitOptions:
    """How to fit; the command line's defaults."""

    segment_s: float = 2.0
    step: int = 10
    holdout_every: int = 4
    max_relative_ci: float = 0.05
    max_evaluations: int = 60


@dataclass
class ParameterResult:
    """One parameter: start and fitted value, the 95 % interval's half width, and ``status``:
    ``fitted``, ``not excited`` (its column is zero), ``not determined`` (interval too wide or
    in a near-null direction; ``reason`` says which)."""

    key: str
    start: float
    value: float
    ci95: float = math.nan
    status: str = "fitted"
    reason: str = ""

    @property
    def fitted(self) -> bool:
        return self.status == "fitted"


@dataclass
class Validation:
    """Simulation error on held-out segments, each from its best initial state: RMS of the
    yaw and pitch errors (rad) and of the tacho errors (rad/s), and how many segments."""

    rms: tuple[float, float, float, float]
    segments: int
    traces: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"yaw_deg": math.degrees(self.rms[0]), "pitch_deg": math.degrees(self.rms[1]),
                "tail_rad_s": self.rms[2], "main_rad_s": self.rms[3], "segments": self.segments}


@dataclass
class FitResult:
    """Everything ``hil identify`` reports."""

    parameters: list[ParameterResult]
    params: TrmsParams
    start: TrmsParams
    groups: list[list[str]] = field(default_factory=list)
    correlations: list[tuple[str, str, float]] = field(default_factory=list)
    fit_rms: float = math.nan
    evaluations: int = 0
    validation: Validation | None = None
    validation_start: Validation | None = None
    segments_fit: int = 0
    held_out: list[Segment] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


class _Problem:
    """The residuals and projected Jacobian of one set of parameters to fit."""

    def __init__(self, experiments: Sequence[Experiment], fit_segs: Sequence[Segment],
                 keys: Sequence[FitKey], base: TrmsParams, step: int):
        self.exps = list(experiments)
        self.keys = list(keys)
        self.base = base
        self.grid = SegmentGrid(self.exps, fit_segs, step)
        self.scale = np.array([abs(get(base, k)) or 1.0 for k in keys])
        self.p0 = np.array([get(base, k) for k in keys]) / self.scale
        e0 = self.exps[0]
        q = [2.0 * math.pi / c / math.sqrt(12.0) for c in e0.counts_per_rev]
        self.sig_angle = np.array(q)[:, None, None]
        # Tacho residual ticks: every step-th tick inside a fitted segment, where sampled.
        self.tacho_idx: list[np.ndarray] = []
        for e_i, e in enumerate(self.exps):
            ticks = [np.arange(s.start, s.start + s.length, step)
                     for s in fit_segs if s.experiment == e_i]
            t = np.concatenate(ticks) if ticks else np.zeros(0, dtype=np.int64)
            self.tacho_idx.append(t[e.have[t]])
        self.sig_tacho = np.array([tacho_noise(self.exps, r) for r in (0, 1)])
        self.tacho_meas = [e.y[2:4, t] for e, t in zip(self.exps, self.tacho_idx)]
        self.states = self.grid.initial_states()
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_residuals = int(self.grid.mask.sum()) + 2 * sum(len(t) for t in self.tacho_idx)

    # -- the model at one parameter vector ------------------------------------------------

    def params(self, p: np.ndarray) -> TrmsParams:
        return with_values(self.base, self.keys, p * self.scale)

    def _lags(self, params: Sequence[TrmsParams]) -> tuple[np.ndarray, list[np.ndarray]]:
        """Per member: the lagged voltages at each segment's start ``(2, M, S)``, and the
        tachos' predictions at the tacho ticks (a ``(M, 2, n_e)`` array per experiment)."""
        g = self.grid
        M = len(params)
        lag0 = np.empty((2, M, g.S))
        tach = [np.empty((M, 2, len(t))) for t in self.tacho_idx]
        memo: dict[tuple, tuple] = {}
        for m, p in enumerate(params):
            key = (p.tail.time_constant_s, p.main.time_constant_s)
            if key not in memo:
                lags = []
                for e in self.exps:
                    lags.append([rotor_lag(e.u[r], e.u0[r], lag_factor(
                        e.Ts, (p.tail, p.main)[r].time_constant_s, e.substeps)) for r in (0, 1)])
                memo[key] = lags
            lags = memo[key]
            for i, s in enumerate(g.segs):
                lag0[0, m, i] = lags[s.experiment][0][s.start]
                lag0[1, m, i] = lags[s.experiment][1][s.start]
            for e_i, t in enumerate(self.tacho_idx):
                tach[e_i][m, 0] = p.tail.speed_gain * lags[e_i][0][t]
                tach[e_i][m, 1] = p.main.speed_gain * lags[e_i][1][t]
        return lag0, tach

    def _beam_residual(self, sim: np.ndarray) -> np.ndarray:
        """``(2, S, J)`` weighted angle residuals of one member's simulation."""
        g = self.grid
        return np.where(g.mask, (g.y - sim) / self.sig_angle, 0.0)

    def _tacho_residual(self, tach: list[np.ndarray], m: int) -> np.ndarray:
        parts = [((meas - pred[m]) / self.sig_tacho[:, None]).ravel()
                 for meas, pred in zip(self.tacho_meas, tach)]
        return np.concatenate(parts) if parts else np.zeros(0)

    def solve_states(self, params: TrmsParams, states: np.ndarray, lag0: np.ndarray,
                     iterations: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Best initial states for fixed parameters: ``(states, beam residual, J_states)``,
        the last ``(2, S, J, 4)`` at the returned states."""
        g = self.grid
        s = states.copy()
        h = np.array(_STATE_STEPS)
        lag5 = np.repeat(lag0[:, :1], 5, axis=1)
        for it in range(iterations + 1):
            st = np.repeat(s[:, None, :], 5, axis=1)
            for d in range(4):
                st[d, 1 + d] += h[d]
            sim = g.simulate([params] * 5, st, lag5)
            r = self._beam_residual(sim[:, 0])
            Js = np.stack([np.where(g.mask, -(sim[:, 1 + d] - sim[:, 0]) / h[d]
                                    / self.sig_angle, 0.0) for d in range(4)], axis=-1)
            A = np.einsum("asjd,asje->sde", Js, Js)
            b = np.einsum("asjd,asj->sd", Js, r)
            A += np.eye(4)[None] * (1e-12 * np.trace(A, axis1=1, axis2=2)[:, None, None]
                                    + 1e-30)
            delta = -np.linalg.solve(A, b[..., None])[..., 0].T
            if it == iterations or np.all(np.abs(delta) < 1e-9):
                return s, r, Js
            s += delta
        raise AssertionError("unreachable")  # pragma: no cover

    def residual(self, p: np.ndarray) -> np.ndarray:
        params = self.params(p)
        lag0, tach = self._lags([params])
        s, r, Js = self.solve_states(params, self.states, lag0)
        self.states = s
        self._cache = (p.copy(), s, r, Js)
        return np.concatenate([r.ravel(), self._tacho_residual(tach, 0)])

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        """Projected Jacobian ``(N, P)`` at ``p`` (residual's derivative, states optimal)."""
        if self._cache is None or not np.array_equal(self._cache[0], p):
            self.residual(p)
        _, s, r, Js = self._cache
        g, P = self.grid, len(self.keys)
        members = [self.params(p)]
        steps = _PARAM_STEP * np.maximum(np.abs(p), 1e-3)
        for i in range(P):
            q = p.copy()
            q[i] += steps[i]
            members.append(self.params(q))
        M = len(members)
        lag0, tach = self._lags(members)
        sim = g.simulate(members, np.repeat(s[:, None, :], M, axis=1), lag0)
        beam = [self._beam_residual(sim[:, m]) for m in range(M)]
        Jb = np.stack([(beam[1 + i] - beam[0]) / steps[i] for i in range(P)], axis=-1)
        # Project out the states, segment by segment: Jb - Js (Js'Js)^-1 Js' Jb.
        A = np.einsum("asjd,asje->sde", Js, Js)
        A += np.eye(4)[None] * (1e-12 * np.trace(A, axis1=1, axis2=2)[:, None, None] + 1e-30)
        B = np.einsum("asjd,asjp->sdp", Js, Jb)
        C = np.linalg.solve(A, B)                              # (S, 4, P)
        Jb = Jb - np.einsum("asjd,sdp->asjp", Js, C)
        t0 = self._tacho_residual(tach, 0)
        Jt = np.stack([(self._tacho_residual(tach, 1 + i) - t0) / steps[i] for i in range(P)],
                      axis=-1)
        return np.concatenate([Jb.reshape(-1, P), Jt], axis=0)


def tacho_noise(experiments: Sequence[Experiment], rotor: int) -> float:
    """The tacho's noise (rad/s, one standard deviation) from its sample-to-sample changes
    (robust: median absolute deviation), at least its rounding (a count over sqrt 12)."""
    diffs = []
    for e in experiments:
        both = e.have[1:] & e.have[:-1]
        d = np.diff(e.y[2 + rotor])[both]
        diffs.append(d)
    d = np.concatenate(diffs) if diffs else np.zeros(0)
    floor = experiments[0].rad_s_per_count[rotor] / math.sqrt(12.0)
    if len(d) < 10:
        return floor
    mad = float(np.median(np.abs(d - np.median(d))))
    return max(1.4826 * mad / math.sqrt(2.0), floor)


def _split(experiments: Sequence[Experiment], opts: FitOptions,
           validate_only: Sequence[int]) -> tuple[list[Segment], list[Segment]]:
    fit_segs, val_segs = [], []
    for i, s in enumerate(segments(list(experiments), opts.segment_s)):
        held = s.experiment in validate_only or (
            opts.holdout_every > 1 and i % opts.holdout_every == opts.holdout_every - 1)
        (val_segs if held else fit_segs).append(s)
    return fit_segs, val_segs


def fit(experiments: Sequence[Experiment], keys: Sequence[FitKey], start: TrmsParams,
        opts: FitOptions = FitOptions(), validate_only: Sequence[int] = (),
        progress: Callable[[str], None] | None = None) -> FitResult:
    """Fit ``keys`` of ``start`` to ``experiments``; see the module docstring.

    Raises
    ------
    RunError
        The optimiser did not converge (exit 1), or there is no segment to fit.
    """
    from scipy.optimize import least_squares

    say = progress or (lambda _msg: None)
    fit_segs, val_segs = _split(experiments, opts, validate_only)
    if not fit_segs:
        raise RunError("no segment to fit: every recording is held out for validation")
    results = {k.key: ParameterResult(k.key, get(start, k), get(start, k)) for k in keys}
    active = list(keys)
    notes: list[str] = []
    groups: list[list[str]] = []
    correlations: list[tuple[str, str, float]] = []
    evaluations = 0
    fit_rms = math.nan
    for round_ in range(len(keys) + 1):
        if not active:
            break
        prob = _Problem(experiments, fit_segs, active, start, opts.step)
        if round_ == 0:
            J0 = prob.jacobian(prob.p0)
            norms = np.linalg.norm(J0, axis=0)
            dead = [k for k, nrm in zip(active, norms) if not nrm > 1e-9 * norms.max()]
            for k in dead:
                res = results[k.key]
                res.status, res.reason = "not excited", ("the data never moves it: its "
                                                         "residuals' derivative is zero")
            if dead:
                active = [k for k in active if k not in dead]
                continue
        say(f"fitting {len(active)} parameters on {len(fit_segs)} segments "
            f"({prob.n_residuals} residuals)")
        lb = np.array([1e-3 if k.positive else -np.inf for k in active])
        x0 = np.clip(prob.p0, lb, np.inf)
        sol = least_squares(prob.residual, x0, jac=prob.jacobian, bounds=(lb, np.inf),
                            method="trf", x_scale="jac", ftol=1e-10, xtol=1e-10, gtol=1e-10,
                            max_nfev=opts.max_evaluations)
        evaluations += int(sol.nfev)
        if sol.status == 0:
            raise RunError(f"the fit did not converge in {sol.nfev} evaluations (cost "
                           f"{sol.cost:.4g}); try fewer parameters (--fit), more excitation, "
                           "or shorter segments (--segment-s)")
        J = prob.jacobian(sol.x)
        r = prob.residual(sol.x)
        dof = max(prob.n_residuals - len(active) - 4 * prob.grid.S, 1)
        s2 = float(r @ r) / dof
        fit_rms = math.sqrt(s2)
        H = J.T @ J
        cov = np.linalg.pinv(H) * s2
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * prob.scale
        values = sol.x * prob.scale
        d = np.sqrt(np.clip(np.diag(H), 1e-300, None))
        R = H / np.outer(d, d)
        w, V = np.linalg.eigh(R)
        null = np.nonzero(w < _NULL_RATIO * w.max())[0]
        corr = cov / np.outer(np.sqrt(np.diag(cov)) + 1e-300, np.sqrt(np.diag(cov)) + 1e-300)
        correlations = [(active[i].key, active[j].key, float(corr[i, j]))
                        for i in range(len(active)) for j in range(i + 1, len(active))
                        if abs(corr[i, j]) > 0.95]
        for i, k in enumerate(active):
            res = results[k.key]
            res.value, res.ci95 = float(values[i]), float(_Z95 * sd[i])
            res.status, res.reason = "fitted", ""
        undetermined = []
        if len(null):
            # A direction the data does not see: its members scale together. Hold one (the
            # largest part of it) at its starting value; the others are then found relative
            # to it in the next round. The intervals mean nothing until then.
            for j in null:
                v = np.abs(V[:, j])
                members = [i for i in np.nonzero(v >= 0.3 * v.max())[0]]
                hold = max((i for i in members if active[i] not in undetermined),
                           key=lambda i: v[i], default=None)
                if hold is None:
                    continue
                groups.append([active[i].key for i in members])
                res = results[active[hold].key]
                res.status = "not determined"
                res.reason = ("only a combination with " + ", ".join(
                    active[i].key for i in members if i != hold) + " shows in the data: held "
                    "at its starting value, the others found relative to it")
                undetermined.append(active[hold])
        else:
            for k in active:
                res = results[k.key]
                rel = res.ci95 / max(abs(res.value), 1e-300)
                if not rel <= opts.max_relative_ci:
                    res.status, res.reason = "not determined", (
                        f"its 95 % interval is ±{100 * rel:.1f} % of the value (above "
                        f"{100 * opts.max_relative_ci:g} %)")
                    undetermined.append(k)
        if not undetermined:
            break
        for k in undetermined:
            results[k.key].value = results[k.key].start
        active = [k for k in active if k not in undetermined]
        notes.append("held at their starting values and fitted again without them: "
                     + ", ".join(k.key for k in undetermined))
    fitted = [k for k in keys if results[k.key].fitted]
    params = with_values(start, fitted, [results[k.key].value for k in fitted])
    out = FitResult(parameters=[results[k.key] for k in keys], params=params, start=start,
                    groups=groups, correlations=correlations, fit_rms=fit_rms,
                    evaluations=evaluations, segments_fit=len(fit_segs), held_out=val_segs,
                    notes=notes)
    if val_segs:
        out.validation = validate(experiments, val_segs, params, opts.step)
        out.validation_start = validate(experiments, val_segs, start, opts.step)
    return out


def validate(experiments: Sequence[Experiment], segs: Sequence[Segment], params: TrmsParams,
             step: int, traces: bool = False) -> Validation:
    """The simulation error of ``params`` on ``segs``, each from its best initial state
    (found with the parameters held: the model's prediction, not a fit). With ``traces``,
    ``Validation.traces`` holds, per segment, its times (s) and the measured and simulated
    ``(yaw, pitch, omega_tail, omega_main)`` on the residual grid (NaN where no sample)."""
    prob = _Problem(experiments, segs, [], params, step)
    lag0, tach = prob._lags([params])
    _, r, _ = prob.solve_states(params, prob.states, lag0, iterations=8)
    g = prob.grid
    err = r * prob.sig_angle                      # rad, zero where masked
    n = g.mask.reshape(2, -1).sum(axis=1)
    rms_a = np.sqrt((err.reshape(2, -1) ** 2).sum(axis=1) / np.maximum(n, 1))
    err_t = [meas - pred[0] for meas, pred in zip(prob.tacho_meas, tach)]
    tt = np.concatenate(err_t, axis=1) if err_t else np.zeros((2, 0))
    rms_t = np.sqrt(np.mean(tt**2, axis=1)) if tt.shape[1] else np.full(2, math.nan)
    out = Validation((float(rms_a[0]), float(rms_a[1]), float(rms_t[0]), float(rms_t[1])),
                     len(segs))
    if traces:
        sim_angles = np.where(g.mask, g.y - err, np.nan)
        for i, s in enumerate(segs):
            e = experiments[s.experiment]
            ticks = s.start + step * np.arange(g.J)
            ok = ticks < s.start + s.length
            ticks = ticks[ok]
            lags = [rotor_lag(e.u[r_], e.u0[r_], lag_factor(
                e.Ts, (params.tail, params.main)[r_].time_constant_s, e.substeps))[ticks]
                for r_ in (0, 1)]
            meas = e.y[:, ticks].copy()
            meas[:, ~e.have[ticks]] = np.nan
            sim = np.vstack([sim_angles[:, i, ok], params.tail.speed_gain * lags[0],
                             params.main.speed_gain * lags[1]])
            out.traces.append((s.experiment, ticks * e.Ts, meas, sim))
    return out
