"""The batch simulator: many points of one scenario run together, tick by tick, as numpy arrays.

Points that differ only in numeric parameters (gains, the estimator's bandwidth, the true
plant's parameters, seeds, limits, the scenario's disturbance events and reference values)
share one code path; :func:`batch_key` says which points may run together. Each tick is
``hil.simulate.simulate``'s, for every point at once: the plant's sensors read (the counts of
``hil.sensors``), the pipeline (the host's rig map, the estimator, the reference, the
controller, the millivolt quantiser), the soft limits, the divergence check, the stuck-sensor
monitor, and the RK4 advance of the true plant (``truth.*``) with the command in effect. The
arithmetic is the scalar path's, elementwise (``hil.batch.model``, ``hil.batch.control``,
``hil.batch.sensors``, ``hil.batch.monitor`` say how), and the tacho noise of each point is
its own ``random.Random(seed).gauss`` sequence: the commands and the counts of every point
are those of ``hil simulate`` of that point, bit for bit (``tests/test_batch.py``).

A point that crosses a limit, diverges or trips the monitor stops at that tick (its row
included, 0 V on a limit, as ``hil simulate``) and is dropped from the arrays; the others go
on. Memory is bounded: the metrics are folded as the run goes (``hil.batch.metrics``), no
trace is kept.

Why the same arithmetic and not merely close arithmetic: the controller sees the plant only
through counts, so two runs whose doubles differ stay identical until some count rounds the
other way, and from then on they are different runs. Measured on 200 paper_sim1 points of
60 s: an error of one ulp in the pitch rate at every tick, or 1e-12 rad of initial pitch,
changed no count in any point; 1e-9 rad parted 10 % of the points (after 10 to 38 s), and
their pitch metrics over the last 10 s then differed by up to 0.5 deg, fifty times the
0.01 deg a sweep's point must agree to. Identical operations leave nothing to part.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from hil import build
from hil.batch.baselines import baseline_arrays
from hil.batch.control import ControllerArrays, DobcConstants, EstimatorArrays
from hil.batch.metrics import ExactMetrics, FastMetrics
from hil.batch.model import NominalArrays, PerPoint, PlantArrays, pair, per_point
from hil.batch.monitor import MonitorArrays
from hil.batch.sensors import HostRigArrays, NoiseStreams, Quantiser, SensorArrays
from hil.config import Config
from hil.config.schema import BACKSTEPPING_KINDS
from hil.references import TWO_PI, Chirp, Sinusoid
from hil.safety import SafetyLimits
from hil.sim_device import TrmsPlantPort
from hil.trms_control import trms_steps

__all__ = ["simulate_batch", "batch_key"]


def batch_key(cfg: Config) -> tuple:
    """What must be equal for points to run together: what selects a code path or an array
    shape. Numeric parameters may differ.

    The key holds the tick count and rate, the RK4 substeps, ideal sensors, whether there is
    tacho noise, the controller's switches (observer, integrator, observer input, saturation
    compensation), the estimator's model, dead band and thrust-gain estimate on/off (without
    ideal sensors), the monitor's decimation (or off), the reference's code path (piecewise:
    constant or steps; sinusoid; chirp), and the kinds of the nominal and the true rotor maps
    (with a polynomial's length). Disturbance events and the reference's values are per point.

    Parameters
    ----------
    cfg : Config
        A resolved config (``hil.build.load_config``).

    Returns
    -------
    tuple
        Of ``(name, value...)`` pairs; equal keys run in one batch.
    """
    def rotors(p) -> tuple:
        return tuple((r.kind, len(r.coeffs) if r.kind == "polynomial" else 0)
                     for r in (p.tail, p.main))

    c, e, m = cfg["controller"], cfg["estimator"], cfg["monitor"]
    ideal = bool(cfg["sensors.ideal"])
    return (
        ("ticks", cfg.ticks),
        ("rate_hz", float(cfg["scenario.rate_hz"])),
        ("rk4_substeps", int(cfg["plant.rk4_substeps"])),
        ("sensors.ideal", ideal),
        ("tacho_noise", cfg["sensors.tacho_noise_rad_s"] > 0.0),
        # The baselines have neither observer input nor saturation compensation: those keys
        # would split their batches for nothing.
        ("controller", c["kind"], build.backstepping_structure(cfg),
         *((c["observer_input"], bool(c["saturation_compensation"]))
           if c["kind"] in BACKSTEPPING_KINDS else ())),
        ("estimator", None if ideal else (e["model"], e["deadband_counts"] > 0.0,
                                          any(e["thrust_gain_rate"]))),
        ("monitor", int(m["decimation"]) if m["enabled"] and not ideal else None),
        ("reference", _REFERENCE_PATH.get(cfg["scenario.reference.kind"], "piecewise")),
        ("rotors", rotors(build.plant_params(cfg, check=False)),
         rotors(build.truth_params(cfg, check=False))),
    )


_REFERENCE_PATH = {"sinusoid": "sinusoid", "chirp": "chirp"}
"""The ``scenario.reference.kind`` values with a vectorised path of their own; the others
(constant, steps) change only at known instants (``_Piecewise``)."""


BATCH_KINDS = ("dobc", "integral-backstepping", "backstepping", "pid", "lqr")
"""The ``controller.kind`` values the batch simulator runs (the baselines through
``hil.batch.baselines``): every kind today. A kind left out of it would run one point at a
time in a sweep (``hil.sweep.executors.plan``)."""


def supports(cfg: Config) -> bool:
    """Whether :func:`simulate_batch` runs ``cfg`` (its ``controller.kind``)."""
    return cfg["controller.kind"] in BATCH_KINDS


def simulate_batch(cfgs: Sequence[Config], windows: Sequence[tuple[float, float]] = (),
                   *, exact_metrics: bool = False) -> list[dict]:
    """Run every resolved config and return, per point and in order, what ``hil simulate
    --json`` reports for it.

    Parameters
    ----------
    cfgs : sequence of Config
        Resolved configs (``hil.build.load_config``), all with one :func:`batch_key`.
    windows : sequence of (float, float)
        Report windows ``[from, to)`` (s), as ``--window``.
    exact_metrics : bool
        Feed each point's ``RunMetrics`` the very rows and blocks ``hil simulate`` feeds it,
        so that the report equals ``hil simulate``'s exactly (about 80 MB per 1000 points
        more, and some 20 % more time: a ``RunMetrics.add`` per point and block). By
        default the sums run tick by tick: the errors' metrics and the saturation fractions
        still come out the same (for 200 paper_sim1 points of 60 s every one did), the
        control effort's sums differ in their last bits (5e-13 relative); the simulation is
        the same either way.

    Returns
    -------
    list of dict
        Per point ``RunMetrics.report(cfg.name)`` (the overall and per-window metrics,
        ``ticks`` reached) plus ``"failed"``: ``None``, or the reason ``hil simulate`` prints
        (``"t = ... s: ...; motors commanded to 0 V"``).

    Raises
    ------
    ValueError
        When the points do not share one batch key (naming the first point that differs).
    """
    cfgs = list(cfgs)
    if not cfgs:
        return []
    if not supports(cfgs[0]):
        raise ValueError(f"controller.kind {cfgs[0]['controller.kind']}: the batch simulator "
                         f"runs the kinds {', '.join(BATCH_KINDS)} (hil.batch.supports)")
    key = batch_key(cfgs[0])
    for i, cfg in enumerate(cfgs[1:], start=1):
        other = batch_key(cfg)
        if other != key:
            mine, theirs = next((a, b) for a, b in zip(key, other) if a != b)
            raise ValueError(f"point {i} cannot run in a batch with point 0: its {mine[0]} is "
                             f"{theirs[1:]} where point 0's is {mine[1:]} (group the points "
                             "by hil.batch.batch_key)")
    with np.errstate(all="ignore"):  # a diverging point computes inf/NaN until it stops
        return _Batch(cfgs, windows, exact_metrics).run()


class _Piecewise(PerPoint):
    """Per point a value of time that changes only at known instants (a disturbance schedule,
    a constant or stepped reference): evaluated by the scalar objects themselves at time 0
    and again whenever the time passes one of those instants."""

    def __init__(self, funcs: Sequence[Callable[[float], tuple]], times: Sequence[float],
                 width: int):
        self.n = len(funcs)
        self.funcs = list(funcs)
        self.times = sorted(set(times))
        self.next = 0
        self.value = np.zeros((width, self.n))
        self.started = False

    def compact(self, keep: np.ndarray) -> None:
        self.funcs = [f for f, k in zip(self.funcs, keep) if k]
        super().compact(keep)

    def at(self, t: float) -> bool:
        """Bring ``self.value`` to time ``t`` (s); true if it was evaluated again."""
        times = self.times
        if self.started and (self.next == len(times) or t < times[self.next]):
            return False
        self.started = True
        while self.next < len(times) and times[self.next] <= t:
            self.next += 1
        for p, f in enumerate(self.funcs):
            self.value[:, p] = f(t)
        return True


class _Sines(PerPoint):
    """Sinusoidal references (``hil.references.Sinusoid.at``) of every point, vectorised."""

    def __init__(self, refs: Sequence[Sinusoid]):
        self.n = n = len(refs)
        axes = [(r.yaw, r.pitch) for r in refs]
        w = [[2.0 * math.pi / a[j].period_s for a in axes] for j in (0, 1)]
        self.W = pair(*w)
        self.PH = pair(*([a[j].phase for a in axes] for j in (0, 1)))
        self.OFF = pair(*([a[j].offset for a in axes] for j in (0, 1)))
        self.AMP = pair(*([a[j].amplitude for a in axes] for j in (0, 1)))
        self.AW = pair(*([a[j].amplitude * wj for a, wj in zip(axes, w[j])] for j in (0, 1)))
        self.value = np.zeros((4, n))
        self.A = np.zeros((2, n))
        self.S = np.zeros((2, n))

    def at(self, t: float) -> None:
        A, S, v = self.A, self.S, self.value
        np.multiply(self.W, t, A)
        np.add(A, self.PH, A)                # w t + phase
        np.sin(A, S)
        np.multiply(self.AMP, S, S)
        np.add(self.OFF, S, v[0:2])          # offset + amplitude sin
        np.cos(A, S)
        np.multiply(self.AW, S, v[2:4])      # (amplitude w) cos


class _Chirps(PerPoint):
    """Chirp references (``hil.references.AxisChirp.at``) of every point, vectorised: the
    scalar arithmetic operation for operation, so the values are its bits."""

    def __init__(self, refs: Sequence[Chirp]):
        self.n = n = len(refs)
        axes = [(r.yaw, r.pitch) for r in refs]

        def rows(f: Callable) -> np.ndarray:
            return pair(*([f(a[j]) for a in axes] for j in (0, 1)))

        self.START = rows(lambda c: c.start_s)
        self.T = rows(lambda c: c.duration_s)
        self.F0 = rows(lambda c: c.f0_hz)
        self.K = rows(lambda c: c.slope_hz_s)
        self.HK = rows(lambda c: 0.5 * c.slope_hz_s)
        self.OFF = rows(lambda c: c.offset)
        self.AMP = rows(lambda c: c.amplitude)
        self.AW = rows(lambda c: c.amplitude * TWO_PI)
        self.value = np.zeros((4, n))
        self.TAU = np.zeros((2, n))
        self.PH = np.zeros((2, n))
        self.S = np.zeros((2, n))
        self.IN = np.zeros((2, n), dtype=bool)
        self.OUT = np.zeros((2, n), dtype=bool)

    def at(self, t: float) -> None:
        TAU, PH, S, v = self.TAU, self.PH, self.S, self.value
        np.subtract(t, self.START, TAU)      # tau = t - start
        np.greater_equal(TAU, 0.0, self.IN)
        np.less(TAU, self.T, self.OUT)
        np.logical_and(self.IN, self.OUT, self.IN)   # 0 <= tau < T
        np.logical_not(self.IN, self.OUT)
        np.maximum(TAU, 0.0, out=TAU)
        np.minimum(TAU, self.T, out=TAU)     # min(max(tau, 0), T)
        np.multiply(self.HK, TAU, S)
        np.add(self.F0, S, S)                # f0 + (k / 2) tau
        np.multiply(TAU, TWO_PI, PH)
        np.multiply(PH, S, PH)               # phase = (2 pi tau) (f0 + (k / 2) tau)
        np.sin(PH, S)
        np.multiply(self.AMP, S, S)
        np.add(self.OFF, S, v[0:2])          # offset + amplitude sin
        np.multiply(self.K, TAU, S)
        np.add(self.F0, S, S)                # f = f0 + k tau
        np.multiply(self.AW, S, S)           # (amplitude 2 pi) f
        np.cos(PH, PH)
        np.multiply(S, PH, v[2:4])           # ... cos(phase)
        np.copyto(v[2:4], 0.0, where=self.OUT)   # outside the window: 0


class _Loop(PerPoint):
    """The loop's own per-point arrays: state, counts, sample, commands, limits."""

    def __init__(self, ports: Sequence[TrmsPlantPort], limits: Sequence[SafetyLimits]):
        self.n = n = len(ports)
        self.x = np.array([p.x0 for p in ports], dtype=np.float64).T.copy()
        self.counts = np.zeros((4, n))
        self.si = np.zeros((4, n))
        self.u_eff = np.zeros((2, n))
        self.x_true = np.zeros((6, n))
        self.mv_eff = np.zeros((2, n))        # the wire's mV in effect (the last command)
        self.mv = np.zeros((2, n))
        self.mv_wire = np.zeros((2, n))
        self.u_cmd = np.zeros((2, n))
        self.v_out = np.zeros((2, n))
        self.OSD = pair(*([float(p.sensors.rig.out_sign[j]) for p in ports] for j in (0, 1)))
        self.device_unsigned = all(p.sensors.rig.out_sign == (1, 1) for p in ports)
        self.LO = pair([q.yaw[0] for q in limits], [q.pitch[0] for q in limits])
        self.HI = pair([q.yaw[1] for q in limits], [q.pitch[1] for q in limits])
        self.RATE = per_point([q.rate for q in limits])
        self.OK = np.zeros((2, n), dtype=bool)
        self.OK2 = np.zeros((2, n), dtype=bool)
        self.ABS = np.zeros((2, n))
        self.SUM = np.zeros(n)


class _Batch:
    """One batch run: the arrays of every part, the tick, the stopped points' results."""

    def __init__(self, cfgs: list[Config], windows: Sequence[tuple[float, float]],
                 exact_metrics: bool):
        self.cfgs = cfgs
        cfg0 = cfgs[0]
        self.ticks = cfg0.ticks
        self.Ts = cfg0.sample_time_s
        self.substeps = int(cfg0["plant.rk4_substeps"])
        self.ideal = bool(cfg0["sensors.ideal"])
        ports = [TrmsPlantPort.from_config(c) for c in cfgs]
        nominal = [build.plant_params(c, check=False) for c in cfgs]
        self.limits = [SafetyLimits(c) for c in cfgs]
        self.loop = _Loop(ports, self.limits)
        self.plant = PlantArrays([p.params for p in ports])
        self.sensors = SensorArrays([p.sensors for p in ports])
        self.noise = (NoiseStreams([p.sensors.seed for p in ports],
                                   [p.sensors.noise for p in ports])
                      if self.sensors.noisy else None)
        self.host = HostRigArrays([build.rig_map(c) for c in cfgs])
        self.quant = Quantiser([c["plant.input_limit_v"] for c in cfgs])
        if cfg0["controller.kind"] in ("pid", "lqr"):  # each point's own scalar controller
            self.ctl = baseline_arrays([build.controller(c) for c in cfgs])
        else:
            self.ctl = ControllerArrays(_controllers(cfgs, nominal), NominalArrays(nominal))
        self.est = self.monitor = None
        if not self.ideal:
            model = (PlantArrays(nominal) if cfg0["estimator.model"] == "full"
                     else NominalArrays(nominal))
            ests = [build.estimator(c) for c in cfgs]
            self.est = EstimatorArrays(ests, model, self.Ts,
                                       NominalArrays(nominal) if ests[0].adapt else None)
            monitors = [build.monitor(c) for c in cfgs]
            if monitors[0] is not None:
                self.monitor = MonitorArrays(monitors, PlantArrays(nominal))
        self.dist = _Piecewise([_disturbance(p.schedule) for p in ports],
                               [e.from_s for p in ports for e in p.schedule.events], 4)
        refs = [build.reference(c) for c in cfgs]
        if isinstance(refs[0], Sinusoid):
            self.ref = _Sines(refs)
        elif isinstance(refs[0], Chirp):
            self.ref = _Chirps(refs)
        else:
            self.ref = _Piecewise([r.at for r in refs],
                                  [s[0] for r in refs for s in getattr(r, "points", ())], 4)
        metrics = ExactMetrics if exact_metrics else FastMetrics
        self.metrics = metrics(cfg0["scenario.rate_hz"], windows,
                               [c["plant.input_limit_v"] for c in cfgs])
        self.parts = [p for p in (self.loop, self.plant, self.sensors, self.noise, self.host,
                                  self.quant, self.ctl, self.est, self.monitor, self.dist,
                                  self.ref, self.metrics) if p is not None]
        self.eff: np.ndarray | None = None
        self.alive = np.arange(len(cfgs))
        self.results: list[dict | None] = [None] * len(cfgs)

    def run(self, on_tick: Callable[[int, _Batch], None] | None = None,
            before_tick: Callable[[int, _Batch], None] | None = None) -> list[dict]:
        """Run to the end. The hooks are for tests: ``before_tick(k, self)`` is called before
        tick ``k`` reads the plant, ``on_tick(k, self)`` after its command, before the stopped
        points are dropped and the plant advances."""
        k = 0
        while k < self.ticks and len(self.alive):
            if before_tick is not None:
                before_tick(k, self)
            stopped = self._tick(k)
            if on_tick is not None:
                on_tick(k, self)
            if stopped:
                self._stop(stopped, k)
            else:
                self._advance(k)
            k += 1
        for p, i in enumerate(self.alive):
            self._result(int(i), p, self.ticks - 1, None)
        return self.results  # type: ignore[return-value]

    def _tick(self, k: int) -> dict[int, str]:
        """Tick ``k`` up to the command: returns ``{position: reason}`` of the points that
        stop here (their rows are in the metrics)."""
        L, Ts = self.loop, self.Ts
        t = k * Ts
        if self.dist.at(t):  # every thrust healthy: eq. 69's 1.0 * F is F (exact), skipped
            eff = self.dist.value[0:2]
            self.eff = None if bool(np.all(eff == 1.0)) else eff
        self.ref.at(t)
        ref = self.ref.value
        self.sensors.read(L.x, self.noise, L.counts)
        self.host.to_si(L.counts, L.si)
        self.host.volts_from_wire(L.mv_eff, L.u_eff)
        if self.ideal:
            np.copyto(L.x_true, L.x)
            x_hat = L.x_true
        else:
            est = self.est
            if k == 0:
                est.first(L.si, L.u_eff)
            else:
                est.update(L.si, L.u_eff)
            x_hat = est.x
        ctl = self.ctl
        ctl.step(x_hat, ref[0:2], ref[2:4])
        self.quant.volts_to_mv(ctl.u, L.mv)
        self.host.mv_to_wire(L.mv, L.mv_wire)
        stopped: dict[int, str] = {}
        # The soft limits, before the command goes out: 0 V where one is crossed.
        OK, OK2, ABS = L.OK, L.OK2, L.ABS
        ang = L.si[0:2]
        np.less_equal(L.LO, ang, OK)
        np.less_equal(ang, L.HI, OK2)
        OK &= OK2
        np.abs(x_hat[2:4], ABS)
        np.less_equal(ABS, L.RATE, OK2)
        OK &= OK2
        if not OK.all():
            for p in np.flatnonzero(~(OK[0] & OK[1])):
                p = int(p)
                lim = self.limits[int(self.alive[p])]
                stopped[p] = lim.check(float(L.si[0, p]), float(L.si[1, p]),
                                       float(x_hat[2, p]), float(x_hat[3, p]))
                L.mv_wire[:, p] = 0.0
        np.divide(L.mv_wire, 1000.0, L.u_cmd)
        self.metrics.add(k, t, ref[0:2], L.x[0:2] if self.ideal else L.si[0:2], ctl.v2,
                         L.u_cmd)
        np.add.reduce(L.x, axis=0, out=L.SUM)
        if not np.isfinite(L.SUM).all():
            for p in np.flatnonzero(~np.isfinite(L.SUM)):
                stopped.setdefault(int(p), "the plant state is no longer finite (diverged)")
        if self.monitor is not None:
            if k == 0:
                self.monitor.start(L.si, L.u_eff, x_hat)
            else:
                for p, why in self.monitor.update(k, L.si, L.u_eff, x_hat):
                    stopped.setdefault(p, f"sensor fault: {why}")
        return {p: f"t = {t:.3f} s: {why}; motors commanded to 0 V"
                for p, why in stopped.items()}

    def _advance(self, k: int) -> None:
        """The plant advances one tick with the command in effect; the new one takes over."""
        L = self.loop
        np.divide(L.mv_eff, 1000.0, L.v_out)   # mv_to_volts
        if not L.device_unsigned:
            np.multiply(L.OSD, L.v_out, L.v_out)
        self.plant.rk4(L.x, L.v_out, self.eff, self.dist.value[2:4], self.Ts, self.substeps)
        L.mv_eff, L.mv_wire = L.mv_wire, L.mv_eff

    def _stop(self, stopped: dict[int, str], k: int) -> None:
        """Record the stopped points' results, drop them from every array, advance the rest."""
        for p, reason in stopped.items():
            self._result(int(self.alive[p]), p, k, reason)
        keep = np.ones(len(self.alive), dtype=bool)
        keep[list(stopped)] = False
        for part in self.parts:
            part.compact(keep)
        self.alive = self.alive[keep]
        if self.eff is not None:
            self.eff = self.dist.value[0:2]
        if len(self.alive):
            self._advance(k)

    def _result(self, i: int, p: int, k_last: int, failed: str | None) -> None:
        rep = self.metrics.report(p, k_last, self.cfgs[i].name)
        rep["failed"] = failed
        self.results[i] = rep


def _disturbance(schedule) -> Callable[[float], tuple]:
    def at(t: float) -> tuple:
        d = schedule.active(t)
        return (d.effectiveness_tail, d.effectiveness_main, d.torque_yaw_nm, d.torque_pitch_nm)

    return at


def _controllers(cfgs: Sequence[Config], nominal: Sequence) -> list[DobcConstants]:
    """Each point's controller constants: those ``hil.build.controller(cfg)`` computes (the
    steps of ``trms_steps`` on the nominal plant, the gains, the tick, ``±input_limit_v``)."""
    out = []
    for cfg, p in zip(cfgs, nominal):
        c = cfg["controller"]
        gains = build.trms_gains(cfg)
        observer, integrator = build.backstepping_structure(cfg)
        steps = trms_steps(p, gains, observer=observer, integrator=integrator)
        lim = p.input_limit_v
        out.append(DobcConstants(steps, gains.gamma, cfg.sample_time_s, (-lim, -lim),
                                 (lim, lim), c["observer_input"], c["saturation_compensation"]))
    return out
