"""Closed-loop evaluation of the plausibility monitor (``hil.monitor``), independent of the
run loop: the plant port, an optional stuck sensor, the control pipeline, the monitor.

The tick sequence is ``hil.simulate``'s (and a device's, ``docs/protocol.md``): at tick ``k``
the plant is read, a stuck sensor's count is replaced by the one it had at the first tick at
or after ``stuck_at_s`` (as ``trms_link/fake.py`` does it), the pipeline computes the command
answering sample ``k``, the monitor folds in the sample, and the plant advances one tick with
the command that answered sample ``k - 1``. The true plant may have other parameters than the
config the controller, the estimator and the monitor are built from (:func:`perturbed_params`).

Everything is measured on the true plant state: how far the truth is from the frozen reading
(degrees for an encoder; percent of the rotor's full-scale speed, the nominal
``speed_full_scale_rad_s * input_limit_v / full_scale_v``, for a tacho), when the monitor
fired, and when the truth first reached the bound (15° / 30 %). The monitor's alarm does not
stop the run here, so the time the bound would be reached without it is measured too.
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass, field, replace

from hil import build
from hil.config import Config
from hil.monitor import SENSOR_NAMES
from hil.pipeline import ControlPipeline
from hil.plant import TrmsParams
from hil.sensors import mv_to_volts
from hil.sim_device import TrmsPlantPort

__all__ = ["PLANT_SCALARS", "ROTOR_KEYS", "BOUND_DEG", "BOUND_FS", "CaseResult",
           "perturbed_params", "run_case"]

PLANT_SCALARS = ("l_m", "l_t", "l_b", "l_cb", "r_ms", "r_ts", "m_mr", "m_m", "m_tr", "m_t",
                 "m_cb", "m_b", "m_ms", "m_ts", "f_v", "f_h", "g")
"""The 17 scalar plant parameters that :func:`perturbed_params` varies."""
ROTOR_KEYS = ("a", "b_pos", "b_neg", "speed_full_scale_rad_s", "time_constant_s",
              "inertia_kg_m2")
"""The rotor parameters that :func:`perturbed_params` varies, on both rotors."""

BOUND_DEG = 15.0
"""An encoder must be found stuck before the true angle is this far from its reading (deg)."""
BOUND_FS = 0.30
"""A tacho must be found stuck before the true speed is this far from its reading (fraction
of the rotor's full-scale speed)."""


def perturbed_params(p: TrmsParams, seed: int, fraction: float = 0.2
                     ) -> tuple[TrmsParams, dict[str, float]]:
    """``p`` with every parameter of :data:`PLANT_SCALARS` and :data:`ROTOR_KEYS` (both
    rotors) multiplied by its own factor drawn uniformly from ``[1 - fraction, 1 + fraction]``
    by ``random.Random(seed)``, in that order. Returns the parameters and the factors by name
    (``"tail.a"`` for a rotor's). No check: a perturbed thrust map may lose its monotonicity
    (the true plant needs none; the controller keeps the nominal map)."""
    rng = random.Random(seed)
    factors: dict[str, float] = {}
    changes = {}
    for name in PLANT_SCALARS:
        factors[name] = rng.uniform(1.0 - fraction, 1.0 + fraction)
        changes[name] = getattr(p, name) * factors[name]
    for which in ("tail", "main"):
        rotor = getattr(p, which)
        rc = {}
        for name in ROTOR_KEYS:
            factors[f"{which}.{name}"] = f = rng.uniform(1.0 - fraction, 1.0 + fraction)
            rc[name] = getattr(rotor, name) * f
        changes[which] = replace(rotor, **rc)
    return replace(p, **changes), factors


@dataclass
class CaseResult:
    """One closed-loop run (times in s from the start of the run unless said).

    Attributes
    ----------
    scenario : str
        Config name.
    sensor : str or None
        The stuck sensor (``None``: all healthy).
    stuck_at_s : float or None
        When it stuck.
    ticks : int
        Ticks run.
    alarm_s : float or None
        When the monitor first returned a reason.
    alarm : str or None
        That reason.
    alarm_sensor : str or None
        The sensor the reason names first.
    dist_at_alarm : float or None
        How far the truth was from the frozen reading when the monitor fired (deg or % FS).
    bound_s : float or None
        When the truth first was :data:`BOUND_DEG` / :data:`BOUND_FS` away from the frozen
        reading (``None``: never within the run).
    max_dist : float or None
        Largest distance of the truth from the frozen reading over the run (deg or % FS).
    unit : str
        ``"deg"`` or ``"%FS"``.
    failed : str or None
        Why the run ended early (a soft limit, divergence), else ``None``.
    failed_s : float or None
        When.
    peak : dict
        Per sensor, the monitor's closest approach to an alarm before it fired (fraction of
        its threshold, ``MonitorState.peak``); how much margin a healthy run had.
    """

    scenario: str
    sensor: str | None
    stuck_at_s: float | None
    ticks: int = 0
    alarm_s: float | None = None
    alarm: str | None = None
    alarm_sensor: str | None = None
    dist_at_alarm: float | None = None
    bound_s: float | None = None
    max_dist: float | None = None
    unit: str = ""
    failed: str | None = None
    failed_s: float | None = None
    peak: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def _named_sensor(reason: str | None) -> str | None:
    if reason is None:
        return None
    hits = [(reason.find(n), n) for n in SENSOR_NAMES if n in reason]
    return min(hits)[1] if hits else None


def run_case(cfg: Config, *, true_params: TrmsParams | None = None, stuck: str | None = None,
             stuck_at_s: float = 0.0, duration_s: float | None = None, monitor=None,
             on_tick=None) -> CaseResult:
    """Run ``cfg`` closed loop with the monitor and report what happened on the true plant.

    Parameters
    ----------
    cfg : Config
        The controller's, the estimator's and (unless ``monitor`` is given) the monitor's
        config; also the scenario (reference, disturbances, initial state, noise seed).
    true_params : TrmsParams, optional
        The true plant's parameters (default: the config's). Its tachos measure the true
        rotor speed (true speed gains).
    stuck : str, optional
        ``enc_yaw``, ``enc_pitch``, ``tacho_tail`` or ``tacho_main``: from ``stuck_at_s`` on it
        keeps the count it had then.
    duration_s : float, optional
        Shorter than the scenario (s).
    monitor : PlausibilityMonitor, optional
        Default ``build.monitor(cfg)``.
    on_tick : callable, optional
        ``on_tick(k, plant, pipe, counts, u_in_effect, reason)`` after each tick's monitor
        update (for plots and debugging).
    """
    Ts = cfg.sample_time_s
    ticks = cfg.ticks if duration_s is None else int(round(duration_s / Ts))
    nominal = build.plant_params(cfg, check=False)
    p_true = true_params if true_params is not None else nominal
    sensors = build.sensor_model(cfg)
    sensors.k_tail, sensors.k_main = p_true.tail.speed_gain, p_true.main.speed_gain
    plant = TrmsPlantPort(p_true, sensors, build.schedule(cfg), build.initial_state(cfg), Ts,
                          cfg["plant.rk4_substeps"])
    pipe = ControlPipeline(cfg)
    mon = monitor if monitor is not None else build.monitor(cfg)
    mst = mon.initial_state() if mon is not None else None
    yaw_lim = [math.radians(v) for v in cfg["limits.yaw_deg"]]
    pitch_lim = [math.radians(v) for v in cfg["limits.pitch_deg"]]
    rate_lim = math.radians(cfg["limits.rate_deg_s"])

    idx = SENSOR_NAMES.index(stuck) if stuck is not None else None
    res = CaseResult(cfg.name, stuck, stuck_at_s if stuck is not None else None)
    if idx is not None:
        lim = nominal.input_limit_v
        fs = (nominal.tail.speed_gain * lim, nominal.main.speed_gain * lim)
        res.unit = "deg" if idx < 2 else "%FS"
        bound = BOUND_DEG if idx < 2 else 100.0 * BOUND_FS
        k_true = (p_true.tail.speed_gain, p_true.main.speed_gain)
    # The wire's millivolts in the model's convention (the rig map's output signs, where the
    # pipeline has one), as the pipeline reads them.
    rig = getattr(pipe, "rig", None)
    if rig is not None and hasattr(rig, "volts_from_wire"):
        def model_volts(mv):
            return tuple(rig.volts_from_wire(mv[0], mv[1]))
    else:
        def model_volts(mv):
            return (mv_to_volts(mv[0]), mv_to_volts(mv[1]))
    frozen = None
    frozen_si = None
    max_dist = 0.0
    mv_eff = (0, 0)
    for k in range(ticks):
        counts = plant.read()
        dist = None
        stuck_now = idx is not None and k * Ts >= stuck_at_s - 1e-9
        if stuck_now:
            if frozen is None:
                frozen = counts[idx]
            c = list(counts)
            c[idx] = frozen
            counts = (c[0], c[1], c[2], c[3])
        pipe.tick(k, counts, mv_eff)
        mv = pipe.mv
        u_eff = model_volts(mv_eff)
        si, xh = pipe.si, pipe.x_hat
        if stuck_now:
            if frozen_si is None:
                frozen_si = si[idx]  # the frozen reading in the model's units
            x = plant.x
            if idx < 2:
                dist = abs(math.degrees(x[idx] - frozen_si))
            else:
                r = idx - 2
                dist = 100.0 * abs(k_true[r] * x[4 + r] - frozen_si) / fs[r]
            if dist > max_dist:
                max_dist = dist
            if res.bound_s is None and dist >= bound:
                res.bound_s = k * Ts
        reason = mon.update(mst, k, si, u_eff, xh) if mon is not None else None
        if reason is not None and res.alarm_s is None:
            res.alarm_s, res.alarm = k * Ts, reason
            res.alarm_sensor = _named_sensor(reason)
            res.dist_at_alarm = dist
        if on_tick is not None:
            on_tick(k, plant, pipe, counts, u_eff, reason)
        res.ticks = k + 1
        fail = None
        if not (yaw_lim[0] <= si[0] <= yaw_lim[1] and pitch_lim[0] <= si[1] <= pitch_lim[1]):
            fail = (f"soft limit: measured yaw/pitch {math.degrees(si[0]):.1f}/"
                    f"{math.degrees(si[1]):.1f} deg")
        elif not (abs(xh[2]) <= rate_lim and abs(xh[3]) <= rate_lim):
            fail = "soft limit: estimated beam rate beyond limits.rate_deg_s"
        elif not math.isfinite(sum(plant.x)):
            fail = "diverged: the plant state is no longer finite"
        if fail is not None:
            res.failed, res.failed_s = fail, k * Ts
            break
        plant.advance(mv_to_volts(mv_eff[0]), mv_to_volts(mv_eff[1]))
        mv_eff = mv
    if idx is not None:
        res.max_dist = max_dist
    if mst is not None:
        res.peak = {n: round(q, 3) for n, q in zip(SENSOR_NAMES, mst.peak, strict=True)}
    return res
