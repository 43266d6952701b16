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
from typing import Any

from hil.config import Config, check_cross_fields, resolve_config
from hil.config.schema import BACKSTEPPING_KINDS
from hil.disturbances import ExternalTorque, LossOfEffectiveness, Schedule
from hil.dobc import gain_problems
from hil.errors import ConfigError
from hil.estimator import TrmsEstimator
from hil.plant import NO_DISTURBANCE, RotorMap, TrmsParams, make_rhs
from hil.references import AxisChirp, AxisSine, Chirp, Constant, Sinusoid, Steps
from hil.rig import RigMap
from hil.sensors import SensorModel
from hil.trms_control import TrmsGains, build_trms_controller, nominal_beam_accel, trms_steps

__all__ = ["load_config", "check", "backstepping_structure", "plant_params", "truth_params",
           "truth_changes", "trms_gains", "controller", "estimator", "rig_map", "sensor_model",
           "reference", "schedule", "initial_state", "monitor"]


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
    (Assumption 2, :func:`plant_params`); the true plant (``truth.*``, :func:`truth_params`);
    then ``hil.config.check_cross_fields``.

    Raises
    ------
    ConfigError
        The first check that fails, naming its key.
    """
    structure = backstepping_structure(cfg)
    Ts = cfg.sample_time_s
    if structure is not None:
        gains = trms_gains(cfg)
        steps = trms_steps(plant_params(cfg, check=False), gains, observer=structure[0],
                           integrator=structure[1])
        for name, problem in gain_problems(steps, gains.gamma):
            key = {"gamma": "controller.gamma", "mu2": "controller.mu"}.get(
                name, "controller." + name.replace("/", " / controller."))
            raise ConfigError(key, problem)
        timed = ("controller.gamma", "controller.mu", "estimator.bandwidth_rad_s")
    else:
        timed = ("estimator.bandwidth_rad_s",)
    for key in timed:
        value = max(cfg[key]) if isinstance(cfg[key], list) else cfg[key]
        if value * Ts > 0.5:
            raise ConfigError(key, f"{value} times the sample time {Ts:g} s is "
                              f"{value * Ts:.3g}; keep it <= 0.5 so the sampled loop behaves "
                              "like the analysed continuous one (raise scenario.rate_hz or lower "
                              "the gain)")
    plant_params(cfg, check=True)
    truth_params(cfg, check=True)
    if structure is None:
        controller(cfg)  # a baseline's design (the LQR's Riccati equation) fails here
    check_cross_fields(cfg)


def backstepping_structure(cfg: Config) -> tuple[bool, bool] | None:
    """``(observer, integrator)`` of a kind built by ``hil.trms_control`` (dobc,
    integral-backstepping, backstepping: what the kind has, less what the
    ``controller.disturbance_observer`` and ``controller.integrator`` flags turn off), or
    ``None`` for a baseline of ``hil.baselines`` (pid, lqr)."""
    has = BACKSTEPPING_KINDS.get(cfg["controller.kind"])
    if has is None:
        return None
    c = cfg["controller"]
    return has[0] and bool(c["disturbance_observer"]), has[1] and bool(c["integrator"])


def _rotor(pl: dict, which: str) -> RotorMap:
    r = pl[which]
    return RotorMap(which, kind=r["kind"], full_scale_v=r["full_scale_v"], a=r["a"],
                    b_pos=r["b_pos"], b_neg=r["b_neg"], coeffs=tuple(r["coeffs"]),
                    thrust_scale=r["thrust_scale"],
                    speed_full_scale_rad_s=r["speed_full_scale_rad_s"],
                    time_constant_s=r["time_constant_s"], inertia_kg_m2=r["inertia_kg_m2"])


def _params(pl: dict) -> TrmsParams:
    """``TrmsParams`` of a resolved ``plant`` mapping."""
    scalars = {k: pl[k] for k in ("l_m", "l_t", "l_b", "l_cb", "r_ms", "r_ts", "m_mr", "m_m",
                                  "m_tr", "m_t", "m_cb", "m_b", "m_ms", "m_ts", "f_v", "f_h",
                                  "g", "yaw_inertia_scale", "pitch_inertia_scale")}
    return TrmsParams(**scalars, input_limit_v=pl["input_limit_v"],
                      centrifugal_term=pl["centrifugal_term"], tail=_rotor(pl, "tail"),
                      main=_rotor(pl, "main"))


def _check_shape(p: TrmsParams, section: str) -> None:
    """What any plant needs to be integrable: polynomial maps with a slope, positive inertia."""
    for which in ("tail", "main"):
        rotor = getattr(p, which)
        if rotor.kind == "polynomial" and len(rotor.coeffs) < 2:
            raise ConfigError(f"{section}.{which}.coeffs", "a polynomial map needs at least "
                              "two coefficients")
    if p.J_v <= 0 or p.E + p.F <= 0:
        raise ConfigError(section, "the masses and lengths give no positive inertia")


def plant_params(cfg: Config, check: bool = True) -> TrmsParams:
    """The plant model's parameters (``plant.*``: what the controller, the estimator, the
    monitor and the probe assume); with ``check``, refuse a rotor map that violates
    Assumption 2 (slope below ``plant.rotor_slope_min_n_per_v`` somewhere in the input range).
    """
    p = _params(cfg["plant"])
    if check:
        s_min, lim = cfg["plant.rotor_slope_min_n_per_v"], cfg["plant.input_limit_v"]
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
        _check_shape(p, "plant")
    return p


def _truth_plant(cfg: Config) -> dict:
    """The resolved ``plant`` mapping with every set ``truth.*`` key laid over it."""

    def over(nominal: dict, truth: dict) -> dict:
        out = dict(nominal)
        for k, v in truth.items():
            if isinstance(v, dict):
                out[k] = over(nominal[k], v)
            elif v is not None and k != "preset":
                out[k] = v
        return out

    return over(cfg["plant"], cfg.data.get("truth") or {})


def truth_params(cfg: Config, check: bool = True) -> TrmsParams:
    """The simulated (true) plant's parameters: ``plant.*`` with every set ``truth.*`` key
    laid over it; without truth keys, equal to :func:`plant_params`.

    Only the simulated plant uses them (``hil.sim_device.TrmsPlantPort.from_config``: ``hil
    simulate``, the emulator, the in-process devices, ``hil export-plant``, the sweeps);
    everything that models the plant keeps :func:`plant_params`.

    Parameters
    ----------
    cfg : Config
        A resolved config.
    check : bool
        Refuse a true plant that cannot be integrated: a polynomial map with fewer than two
        coefficients, masses and lengths without positive inertia (the true rotors need not
        satisfy Assumption 2: that is the model's, which the controller inverts).

    Raises
    ------
    ConfigError
        With ``check``, naming the ``truth.*`` key.
    """
    p = _params(_truth_plant(cfg))
    if check:
        _check_shape(p, "truth")
    return p


def truth_changes(cfg: Config) -> list[tuple[str, Any, Any]]:
    """``(plant key, nominal value, true value)`` of each plant value the truth changes, in
    schema order (``hil check`` prints them); empty when the simulated plant is the model."""
    out: list[tuple[str, Any, Any]] = []

    def walk(nominal: dict, true: dict, prefix: str) -> None:
        for k, v in nominal.items():
            if isinstance(v, dict):
                walk(v, true[k], f"{prefix}{k}.")
            elif k in true and true[k] != v:
                out.append((f"plant.{prefix}{k}", v, true[k]))

    walk(cfg["plant"], _truth_plant(cfg), "")
    return out


def trms_gains(cfg: Config) -> TrmsGains:
    c = cfg["controller"]
    return TrmsGains(A1=tuple(c["A1"]), A2=tuple(c["A2"]), A3=tuple(c["A3"]),
                     Lambda2=tuple(c["Lambda2"]), mu=tuple(c["mu"]), gamma=c["gamma"])


def controller(cfg: Config):
    """The control law of ``controller.kind`` on the nominal plant (``plant.*``): a
    ``hil.dobc.DobcController`` for the backstepping kinds, a ``hil.baselines`` controller
    for pid and lqr. Each has ``initial_state``, ``step``, ``output`` and ``update`` with
    the same arguments, and a state with the fields the recording reads
    (``hil.baselines.ControlRecord``).

    Raises
    ------
    ConfigError
        A baseline whose design fails (the LQR's), naming the key.
    """
    c = cfg["controller"]
    p = plant_params(cfg, check=False)
    structure = backstepping_structure(cfg)
    if structure is not None:
        return build_trms_controller(
            p, trms_gains(cfg), cfg.sample_time_s, observer=structure[0],
            integrator=structure[1], observer_input=c["observer_input"],
            saturation_compensation=c["saturation_compensation"])
    from hil import baselines

    return baselines.build(c["kind"], p, c[c["kind"]], cfg.sample_time_s)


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
                         / cfg["sensors.encoder_counts_per_rev"],
                         thrust_accel=thrust_accel(p),
                         thrust_gain_rate=tuple(e["thrust_gain_rate"]))


def thrust_accel(p):
    """``x -> (g1 rho1)``: the beam accelerations (rad/s^2) the nominal model's rotor thrusts
    give (eq. 72's ``g1(x) rho1(x3)``), which the estimator's thrust-gain estimate scales.
    The arithmetic of ``hil.trms_control.trms_steps``' ``g1`` and ``rho1`` in one call (it runs
    every tick)."""
    D, E, F = p.D, p.E, p.F
    lt, g_pitch = p.l_t, p.l_m / p.J_v
    thrust_t, thrust_m = p.tail.thrust, p.main.thrust
    sin, cos = math.sin, math.cos

    def b(x):
        s, c = sin(x[1]), cos(x[1])
        return (lt * c / (D * s * s + E * c * c + F)) * thrust_t(x[4]), g_pitch * thrust_m(x[5])

    return b


def rig_map(cfg: Config, truth: bool = False) -> RigMap:
    """Scales (``sensors.*``), signs and encoder zeros (``rig.*``) of the rig's channels.

    The host's map assumes the model (a ``rest`` zero at the model's rest pitch); with
    ``truth``, the simulated rig's own: its pitch encoder is zeroed where the true beam rests.
    """
    rig = cfg["rig"]
    zeros = []
    for ch in ("enc_yaw", "enc_pitch"):
        z = rig[ch]["zero"]
        if z["kind"] == "counts":
            zeros.append((z["counts"], 0.0))
        elif z["kind"] == "power_on":
            zeros.append((0, math.radians(z["angle_deg"])))
        else:  # rest: the beam hangs at the preset's rest pitch when the bridge powers up
            p = truth_params(cfg, check=False) if truth else plant_params(cfg, check=False)
            zeros.append((0, p.rest_pitch()))
    cpr, k = cfg["sensors.encoder_counts_per_rev"], cfg["sensors.tacho_rad_s_per_count"]
    return RigMap(counts_per_rev=(cpr, cpr), rad_s_per_count=(k, k),
                  enc_sign=(rig["enc_yaw"]["sign"], rig["enc_pitch"]["sign"]),
                  tacho_sign=(rig["tacho_tail"]["sign"], rig["tacho_main"]["sign"]),
                  out_sign=(rig["out_tail"]["sign"], rig["out_main"]["sign"]),
                  zero_counts=(zeros[0][0], zeros[1][0]),
                  zero_angle_rad=(zeros[0][1], zeros[1][1]))


def sensor_model(cfg: Config, truth: bool = False) -> SensorModel:
    """The rig's encoders and tachos (``sensors.*``, ``rig.*``, the noise seed); with
    ``truth``, of the simulated rig: the tachos read the true rotors' speeds and the pitch
    encoder's ``rest`` zero is the true rest pitch (:func:`truth_params`)."""
    p = truth_params(cfg, check=False) if truth else plant_params(cfg, check=False)
    return SensorModel(rig_map(cfg, truth), cfg["sensors.tacho_noise_rad_s"], p.tail.speed_gain,
                       p.main.speed_gain, cfg["scenario.seed"])


def reference(cfg: Config):
    r = cfg["scenario.reference"]
    if r["kind"] == "constant":
        return Constant(math.radians(r["yaw_deg"]), math.radians(r["pitch_deg"]))
    if r["kind"] == "steps":
        return Steps(tuple((t, math.radians(y), math.radians(p)) for t, y, p in r["points"]))
    if r["kind"] == "chirp":
        return Chirp(*(AxisChirp(math.radians(r[a]["amplitude_deg"]),
                                 math.radians(r[a]["offset_deg"]), r[a]["f0_hz"], r[a]["f1_hz"],
                                 r[a]["start_s"], r[a]["duration_s"]) for a in ("yaw", "pitch")))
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
