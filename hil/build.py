"""The construction layer: a scenario loaded with every check, and the runtime objects of a
run built from it (plant parameters, the controller, the estimator, the sensor model, the
reference and the disturbance schedule). The one place where config keys meet constructors.

``load_config`` is the loader every command, the replay, the probe, the emulator, the tests
and the benchmarks call: the schema layer's ``hil.config.resolve_config`` (each key on its
own), then :func:`check` — the model's checks (the gains of paper §3.4, gain times sample
time, the rotor maps of Assumption 2), then the schema's checks between keys
(``hil.config.check_cross_fields``), in the order the first error has always been reported.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from hil.config import Config, check_cross_fields, resolve_config
from hil.disturbances import ExternalTorque, LossOfEffectiveness, Schedule
from hil.dobc import DobcController, gain_problems
from hil.errors import ConfigError
from hil.estimator import TrmsEstimator
from hil.plant import NO_DISTURBANCE, RotorMap, TrmsParams, make_rhs
from hil.references import AxisSine, Constant, Sinusoid, Steps
from hil.rig import RigMap
from hil.sensors import SensorModel
from hil.trms_control import TrmsGains, build_trms_controller, nominal_beam_accel, trms_steps

__all__ = ["load_config", "check", "plant_params", "trms_gains", "controller", "estimator",
           "rig_map", "sensor_model", "reference", "schedule", "initial_state", "monitor"]


def load_config(path: str | Path | None = None, overrides: Iterable[str] = (),
                data: dict | None = None) -> Config:
    """Load a scenario and refuse it unless every check passes: the loader to call.

    Parameters
    ----------
    path : str or Path or None
        A scenario YAML file; ``None`` loads the embedded default (``paper_sim1``).
    overrides : iterable of str
        ``dotted.key=value`` strings, applied last.
    data : dict, optional
        An already resolved config (from a recording) to validate instead of a file.

    Raises
    ------
    ConfigError
        On any problem, naming the key or file.
    """
    cfg = resolve_config(path, overrides, data)
    check(cfg)
    return cfg


def check(cfg: Config) -> None:
    """The checks of a config whose every key is valid on its own: the model's, then the
    schema's between keys (``load_config`` runs them; a ``Config`` from elsewhere too).

    In this order, the first failure raised: the gains (paper §3.4: each ``J_i`` Hurwitz,
    ``mu > 0``, ``gamma > 0``); ``controller.gamma``, ``controller.mu`` and
    ``estimator.bandwidth_rad_s`` times the sample time at most 0.5; the rotor maps
    (Assumption 2, :func:`plant_params`); then ``hil.config.check_cross_fields``.

    Raises
    ------
    ConfigError
        The first check that fails, naming its key.
    """
    gains = trms_gains(cfg)
    steps = trms_steps(plant_params(cfg, check=False), gains,
                       observer=cfg["controller.disturbance_observer"],
                       integrator=cfg["controller.integrator"])
    for name, problem in gain_problems(steps, gains.gamma):
        key = {"gamma": "controller.gamma", "mu2": "controller.mu"}.get(
            name, "controller." + name.replace("/", " / controller."))
        raise ConfigError(key, problem)
    Ts = cfg.sample_time_s
    for key in ("controller.gamma", "controller.mu", "estimator.bandwidth_rad_s"):
        if cfg[key] * Ts > 0.5:
            raise ConfigError(key, f"{cfg[key]} times the sample time {Ts:g} s is "
                              f"{cfg[key] * Ts:.3g}; keep it <= 0.5 so the sampled loop behaves "
                              "like the analysed continuous one (raise scenario.rate_hz or lower "
                              "the gain)")
    plant_params(cfg, check=True)
    check_cross_fields(cfg)


def _rotor(cfg: Config, which: str) -> RotorMap:
    r = cfg[f"plant.{which}"]
    return RotorMap(which, kind=r["kind"], full_scale_v=r["full_scale_v"], a=r["a"],
                    b_pos=r["b_pos"], b_neg=r["b_neg"], coeffs=tuple(r["coeffs"]),
                    thrust_scale=r["thrust_scale"],
                    speed_full_scale_rad_s=r["speed_full_scale_rad_s"],
                    time_constant_s=r["time_constant_s"], inertia_kg_m2=r["inertia_kg_m2"])


def plant_params(cfg: Config, check: bool = True) -> TrmsParams:
    """The plant's parameters; with ``check``, refuse a rotor map that violates Assumption 2
    (slope below ``plant.rotor_slope_min_n_per_v`` somewhere in the input range)."""
    pl = cfg["plant"]
    scalars = {k: pl[k] for k in ("l_m", "l_t", "l_b", "l_cb", "r_ms", "r_ts", "m_mr", "m_m",
                                  "m_tr", "m_t", "m_cb", "m_b", "m_ms", "m_ts", "f_v", "f_h",
                                  "g")}
    p = TrmsParams(**scalars, input_limit_v=pl["input_limit_v"],
                   centrifugal_term=pl["centrifugal_term"], tail=_rotor(cfg, "tail"),
                   main=_rotor(cfg, "main"))
    if check:
        s_min, lim = pl["rotor_slope_min_n_per_v"], pl["input_limit_v"]
        for which in ("tail", "main"):
            rotor = getattr(p, which)
            if rotor.kind == "polynomial" and len(rotor.coeffs) < 2:
                raise ConfigError(f"plant.{which}.coeffs", "a polynomial map needs at least "
                                  "two coefficients")
            u_bad = rotor.first_slope_below(s_min, lim)
            if u_bad is not None:
                raise ConfigError(
                    f"plant.{which}", f"the {which} rotor's thrust map is not monotone with "
                    f"slope >= {s_min} N/V over the input range ±{lim} V: at u = {u_bad:.3f} V "
                    f"dF/du = {rotor.thrust_slope(u_bad):.4g} N/V. The controller inverts this "
                    "slope every tick (paper Assumption 2, eq. 80)")
        if p.J_v <= 0 or p.E + p.F <= 0:
            raise ConfigError("plant", "the masses and lengths give no positive inertia")
    return p


def trms_gains(cfg: Config) -> TrmsGains:
    c = cfg["controller"]
    return TrmsGains(A1=tuple(c["A1"]), A2=tuple(c["A2"]), A3=tuple(c["A3"]),
                     Lambda2=tuple(c["Lambda2"]), mu=c["mu"], gamma=c["gamma"])


def controller(cfg: Config) -> DobcController:
    c = cfg["controller"]
    return build_trms_controller(
        plant_params(cfg, check=False), trms_gains(cfg), cfg.sample_time_s,
        observer=c["disturbance_observer"], integrator=c["integrator"],
        observer_input=c["observer_input"], saturation_compensation=c["saturation_compensation"])


def estimator(cfg: Config) -> TrmsEstimator:
    p = plant_params(cfg, check=False)
    e = cfg["estimator"]
    if e["model"] == "full":
        rhs = make_rhs(p)

        def accel(x, u):
            d = rhs(x, u[0], u[1], NO_DISTURBANCE)
            return d[2], d[3]
    else:
        nominal = nominal_beam_accel(p)

        def accel(x, u):
            return nominal(x)
    return TrmsEstimator(accel, cfg.sample_time_s, e["bandwidth_rad_s"],
                         e["tacho_blend_per_s"],
                         (p.tail.time_constant_s, p.main.time_constant_s),
                         (p.tail.speed_gain, p.main.speed_gain),
                         deadband_rad=e["deadband_counts"] * 2 * math.pi
                         / cfg["sensors.encoder_counts_per_rev"])


def rig_map(cfg: Config) -> RigMap:
    """Scales (``sensors.*``), signs and encoder zeros (``rig.*``) of the rig's channels."""
    rig = cfg["rig"]
    zeros = []
    for ch in ("enc_yaw", "enc_pitch"):
        z = rig[ch]["zero"]
        if z["kind"] == "counts":
            zeros.append((z["counts"], 0.0))
        elif z["kind"] == "power_on":
            zeros.append((0, math.radians(z["angle_deg"])))
        else:  # rest: the beam hangs at the preset's rest pitch when the bridge powers up
            zeros.append((0, plant_params(cfg, check=False).rest_pitch()))
    cpr, k = cfg["sensors.encoder_counts_per_rev"], cfg["sensors.tacho_rad_s_per_count"]
    return RigMap(counts_per_rev=(cpr, cpr), rad_s_per_count=(k, k),
                  enc_sign=(rig["enc_yaw"]["sign"], rig["enc_pitch"]["sign"]),
                  tacho_sign=(rig["tacho_tail"]["sign"], rig["tacho_main"]["sign"]),
                  out_sign=(rig["out_tail"]["sign"], rig["out_main"]["sign"]),
                  zero_counts=(zeros[0][0], zeros[1][0]),
                  zero_angle_rad=(zeros[0][1], zeros[1][1]))


def sensor_model(cfg: Config) -> SensorModel:
    p = plant_params(cfg, check=False)
    return SensorModel(rig_map(cfg), cfg["sensors.tacho_noise_rad_s"], p.tail.speed_gain,
                       p.main.speed_gain, cfg["scenario.seed"])


def reference(cfg: Config):
    r = cfg["scenario.reference"]
    if r["kind"] == "constant":
        return Constant(math.radians(r["yaw_deg"]), math.radians(r["pitch_deg"]))
    if r["kind"] == "steps":
        return Steps(tuple((t, math.radians(y), math.radians(p)) for t, y, p in r["points"]))
    return Sinusoid(*(AxisSine(r[a]["amplitude_rad"], r[a]["period_s"], r[a]["offset_rad"],
                               r[a]["phase_rad"]) for a in ("yaw", "pitch")))


def schedule(cfg: Config) -> Schedule:
    events = []
    for d in cfg["scenario.disturbances"]:
        if d["kind"] == "loss_of_effectiveness":
            events.append(LossOfEffectiveness(d["rotor"], d["from_s"], d["fraction"]))
        else:
            events.append(ExternalTorque(d["axis"], d["from_s"], d["torque_nm"]))
    return Schedule(tuple(events))


def initial_state(cfg: Config) -> tuple[float, ...]:
    i = cfg["scenario.initial"]
    return (math.radians(i["yaw_deg"]), math.radians(i["pitch_deg"]),
            math.radians(i["yaw_rate_deg_s"]), math.radians(i["pitch_rate_deg_s"]),
            i["u_tail_v"], i["u_main_v"])


def monitor(cfg: Config):
    """The stuck-sensor plausibility monitor (``monitor.*``) on the nominal model, or ``None``
    when ``monitor.enabled`` is false."""
    from hil.monitor import MonitorSettings, PlausibilityMonitor

    m = cfg["monitor"]
    if not m["enabled"]:
        return None
    return PlausibilityMonitor(
        plant_params(cfg, check=False), cfg.sample_time_s,
        MonitorSettings(encoder_threshold_deg=m["encoder_threshold_deg"],
                        tacho_threshold_fraction=m["tacho_threshold_fraction"],
                        min_frozen_s=m["min_frozen_s"],
                        disturbance_time_constant_s=m["disturbance_time_constant_s"],
                        decimation=m["decimation"]))
