"""The schema: every config key, its type, default and meaning, and the rules between keys.

``SCHEMA`` is the table (a nested mapping of the leaf types of ``hil.config.fields``; the
``truth`` section mirrors ``plant`` with :class:`AsPlant` leaves, unset by default);
``iter_schema`` walks it and ``schema_markdown`` renders it for ``docs/config.md`` (a test
keeps the doc in sync). ``check_cross_fields`` refuses combinations of keys that are each valid
but not together, where no model is needed to tell (limits, timing, the probe's voltage).
The checks that need the plant and controller model are the construction layer's
(``hil.build.check``); ``hil.build.load_config`` runs every check, in order.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from hil.config.fields import (
    Bool,
    Choice,
    Coeffs,
    Field,
    ListOf,
    Number,
    Points,
    Sign,
    Tagged,
    Text,
    Vector,
)
from hil.errors import ConfigError

if TYPE_CHECKING:
    from hil.config.record import Config

__all__ = ["SCHEMA", "AsPlant", "TRUTH_EXCLUDED", "KINDS", "BACKSTEPPING_KINDS",
           "iter_schema", "schema_markdown", "check_cross_fields"]

KINDS = ("dobc", "integral-backstepping", "backstepping", "pid", "lqr")
"""The values of ``controller.kind``: the paper's law and the baselines of docs/controller.md."""
BACKSTEPPING_KINDS = {"dobc": (True, True), "integral-backstepping": (False, True),
                      "backstepping": (False, False)}
"""The kinds built by ``hil.trms_control``: ``(observer, integrator)`` each one has (the
``controller.disturbance_observer`` and ``controller.integrator`` flags turn a part off)."""


def _rotor(name: str) -> dict:
    return {
        "kind": Choice("split_quadratic", f"{name} thrust map form: F = a s + b s|s| split by "
                       "sign, or a polynomial in s = U/full_scale_v", ("split_quadratic",
                                                                       "polynomial")),
        "a": Number(0.0, "split-quadratic linear coefficient (N)"),
        "b_pos": Number(0.0, "split-quadratic coefficient for s >= 0 (N)"),
        "b_neg": Number(0.0, "split-quadratic coefficient for s < 0 (N); F(s) = a s - b_neg s^2"),
        "coeffs": Coeffs([], "polynomial coefficients, highest power first (N)"),
        "full_scale_v": Number(2.5, "voltage that maps to s = 1 (V)", lo=0, lo_open=True),
        "thrust_scale": Number(1.0, "multiplies the thrust map (1 = real rig)", lo=0,
                               lo_open=True),
        "speed_full_scale_rad_s": Number(300.0, "rotor speed at s = 1 (rad/s)", lo=0,
                                         lo_open=True),
        "time_constant_s": Number(1.0, "motor voltage lag T (s)", lo=0, lo_open=True),
        "inertia_kg_m2": Number(0.0, "rotor inertia (kg m^2)", lo=0),
    }


_PLANT_SCALARS = {
    "l_m": "main part of the beam (m)", "l_t": "tail part of the beam (m)",
    "l_b": "counterweight beam (m)", "l_cb": "counterweight to pivot (m)",
    "r_ms": "main shield radius (m)", "r_ts": "tail shield radius (m)",
    "m_mr": "main motor + rotor (kg)", "m_m": "main beam part (kg)",
    "m_tr": "tail motor + rotor (kg)", "m_t": "tail beam part (kg)",
    "m_cb": "counterweight (kg)", "m_b": "counterweight beam (kg)",
    "m_ms": "main shield (kg)", "m_ts": "tail shield (kg)",
    "f_v": "pitch viscous friction (N m s/rad)", "f_h": "yaw viscous friction (N m s/rad)",
    "g": "gravity (m/s^2)",
}

class AsPlant(Field):
    """A leaf of the ``truth`` section: unset (``None``, the default) it is the nominal
    ``plant.*`` value; set, ``inner`` checks it.

    Parameters
    ----------
    inner : Field
        The ``plant.*`` field this key mirrors (its type, range and unit).
    plant_key : str or None
        The dotted ``plant.*`` key it stands for; ``None`` for a key with no nominal
        counterpart (``truth.preset``).
    doc : str
        One line for ``docs/config.md``.
    """

    def __init__(self, inner: Field, plant_key: str | None, doc: str):
        super().__init__(None, doc)
        self.inner = inner
        self.plant_key = plant_key

    def check(self, value: Any) -> Any:
        return None if value is None else self.inner.check(value)

    def kind(self) -> str:
        return self.inner.kind()

    def default_text(self) -> str:
        """The default column of ``docs/config.md``."""
        return f"as `{self.plant_key}`" if self.plant_key else "unset"


TRUTH_EXCLUDED = ("preset", "description", "input_limit_v", "rotor_slope_min_n_per_v",
                  "rk4_substeps")
"""``plant.*`` keys without a ``truth.*`` twin: names, the input range both ends of the link
agree on (the device clamps to it), the bound of Assumption 2 (a check of the model, not a
property of the rig) and the integrator's step count (numerics; it already concerns only the
simulated plant)."""


def _truth_of(node: dict, prefix: str) -> dict:
    """The ``truth`` mirror of the plant sub-schema ``node`` (dotted key ``prefix``)."""
    out: dict = {}
    for k, v in node.items():
        if not prefix and k in TRUTH_EXCLUDED:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out[k] = _truth_of(v, key + ".")
        else:
            out[k] = AsPlant(v, f"plant.{key}", f"the true plant's {key}: {v.doc}")
    return out


SCHEMA: dict = {
    "plant": {
        "preset": Text("feedback-33-220", "plant preset: a name in configs/presets/ or a path"),
        "description": Text("", "what this plant is (presets say where the numbers come from)"),
        **{k: Number(None, doc, lo=0) for k, doc in _PLANT_SCALARS.items()},
        "input_limit_v": Number(2.5, "input range of both rotors, ± (V)", lo=0, lo_open=True),
        "centrifugal_term": Choice("paper", "pitch centrifugal torque: eq. 69's (A+B+C) "
                                   "or the energy-conserving Lagrangian (E-D) (docs/plant.md)",
                                   ("paper", "lagrangian")),
        "yaw_inertia_scale": Number(1.0, "the beam's yaw inertia relative to what the masses "
                                    "and lengths give (unmodelled shapes, cables): multiplies "
                                    "D, E, F; the gravity torque stays the masses' (1)",
                                    lo=0, lo_open=True),
        "pitch_inertia_scale": Number(1.0, "the beam's pitch inertia relative to what the "
                                      "masses and lengths give (unmodelled shapes, cables): "
                                      "multiplies J_v; the gravity torque stays the masses' (1)",
                                      lo=0, lo_open=True),
        "rotor_slope_min_n_per_v": Number(
            0.01, "smallest thrust slope dF/du allowed over the input range (N/V): "
            "Assumption 2", lo=0, lo_open=True),
        "rk4_substeps": Number(1, "RK4 steps per control tick", lo=1, integer=True),
        "tail": _rotor("tail"),
        "main": _rotor("main"),
    },
    "truth": {},  # filled below: the plant's keys, each unset
    "scenario": {
        "name": Text("", "a short name for reports and recordings (in recording file names)",
                     max_len=100, name=True),
        "description": Text("", "what the scenario reproduces"),
        "duration_s": Number(60.0, "length of the run (s); a week at most. A run that records "
                             "checks first that its recording fits the free space (about "
                             "0.8 GB an hour at 1 kHz)", lo=0, lo_open=True, hi=604800),
        "rate_hz": Number(1000.0, "control rate (Hz)", lo=1, hi=20000),
        "seed": Number(0, "seed of every random draw (tacho noise)", lo=0, integer=True),
        "initial": {
            "yaw_deg": Number(0.0, "initial yaw (deg)"),
            "pitch_deg": Number(0.0, "initial pitch (deg)", lo=-90, hi=90),
            "yaw_rate_deg_s": Number(0.0, "initial yaw rate (deg/s)"),
            "pitch_rate_deg_s": Number(0.0, "initial pitch rate (deg/s)"),
            "u_tail_v": Number(0.0, "initial lagged tail voltage (V)"),
            "u_main_v": Number(0.0, "initial lagged main voltage (V)"),
        },
        "reference": Tagged("the reference trajectory for yaw and pitch", {
            "constant": {"yaw_deg": Number(0.0, "yaw (deg)"),
                         "pitch_deg": Number(0.0, "pitch (deg)")},
            "steps": {"points": Points([[0.0, 0.0, 0.0]],
                                       "piecewise-constant [t_s, yaw_deg, pitch_deg]")},
            "sinusoid": {
                axis: {"amplitude_rad": Number(0.0, f"{axis} amplitude (rad)"),
                       "period_s": Number(20.0, f"{axis} period (s)", lo=0, lo_open=True),
                       "offset_rad": Number(0.0, f"{axis} offset (rad)"),
                       "phase_rad": Number(0.0, f"{axis} phase (rad)")}
                for axis in ("yaw", "pitch")
            },
            "chirp": {
                axis: {"amplitude_deg": Number(0.0, f"{axis} amplitude (deg)"),
                       "offset_deg": Number(0.0, f"{axis} offset (deg): the value before the "
                                            "window"),
                       "f0_hz": Number(0.02, f"{axis} frequency at the window's start (Hz)",
                                       lo=0, hi=10),
                       "f1_hz": Number(0.2, f"{axis} frequency at the window's end (Hz), "
                                       "reached linearly", lo=0, hi=10),
                       "start_s": Number(0.0, f"{axis} window start (s): offset before it",
                                         lo=0),
                       "duration_s": Number(60.0, f"{axis} window length (s); after it the "
                                            "end value holds (it is the offset when "
                                            "duration_s (f0_hz + f1_hz) is a whole number)",
                                            lo=0, lo_open=True)}
                for axis in ("yaw", "pitch")
            },
        }, "constant"),
        "disturbances": ListOf("disturbance events, each switched on at from_s", {
            "loss_of_effectiveness": {
                "rotor": Choice("main", "which rotor loses thrust", ("tail", "main")),
                "from_s": Number(0.0, "switch-on time (s)", lo=0),
                "fraction": Number(0.0, "fraction of thrust lost (0..1)", lo=0, hi=1),
            },
            "external_torque": {
                "axis": Choice("pitch", "axis the torque acts on", ("yaw", "pitch")),
                "from_s": Number(0.0, "switch-on time (s)", lo=0),
                "torque_nm": Number(0.0, "torque (N m); a load hung on the beam is negative "
                                         "on pitch"),
            },
        }),
    },
    "controller": {
        "kind": Choice("dobc", "the control law (docs/controller.md): dobc, the paper's; "
                       "integral-backstepping, the same without the observer; backstepping, "
                       "without observer and integrator; pid, decoupled PID per axis with "
                       "gravity feed-forward; lqr, LQI on the model linearised at hover",
                       KINDS),
        "disturbance_observer": Bool(True, "the step-2 disturbance observer on (eq. 78), where "
                                     "the kind has one (dobc); false turns it off"),
        "integrator": Bool(True, "the step-2 integral action on (xi_2), where the kind has one "
                           "(dobc, integral-backstepping); false turns it off"),
        "observer_input": Choice("realised", "what the observer sees as step 2's input: the "
                                 "realised thrust rho1(x3), or the paper's v2 (eq. 78)",
                                 ("realised", "virtual")),
        "saturation_compensation": Bool(True, "eps_3 absorbs the saturation deficit (anti-windup)"),
        "A1": Vector([1.5, 1.5], "A1 (1/s), yaw and pitch", positive=False),
        "A2": Vector([4.0, 4.0], "A2 (1/s), yaw and pitch", positive=False),
        "A3": Vector([10.0, 10.0], "A3 (1/s), yaw and pitch", positive=False),
        "Lambda2": Vector([1.0, 1.0], "Lambda2 (1/s^2), yaw and pitch", positive=False),
        "mu": Vector([0.1, 20.0], "observer gain mu of eq. 78 (1/s), yaw and pitch (one number "
                     "for both); the paper's is 20 on both, the yaw's is kept below its crossover "
                     "(docs/controller.md, the tail-map case)", positive=False),
        "gamma": Number(10.0, "command-filter cut-off (rad/s), eq. 79"),
        "pid": {
            "kp": Vector([1.08, 0.0], "kind pid: proportional gain (V/rad), yaw and pitch; "
                         "the defaults place the poles of each axis's linearised loop "
                         "(hil.baselines.pid.pole_placement_gains)", positive=False, lo=0.0),
            "ki": Vector([0.249, 0.233], "kind pid: integral gain (V/(rad s)), yaw and pitch",
                         positive=False, lo=0.0),
            "kd": Vector([1.57, 2.70], "kind pid: derivative gain (V s/rad) on the measured "
                         "rate, yaw and pitch", positive=False, lo=0.0),
            "derivative_filter_s": Vector([0.02, 0.02], "kind pid: time constant of the "
                                          "derivative's first-order filter (s)", positive=True),
            "tracking_s": Vector([1.44, 5.06], "kind pid: anti-windup back-calculation time "
                                 "constant (s)", positive=True),
            "feedforward": Bool(True, "kind pid: add the main-rotor voltage that holds the "
                                "reference pitch against gravity (the model's thrust map "
                                "inverted)"),
        },
        "lqr": {
            "q_angle": Vector([131.0, 131.0], "kind lqr: weight of the yaw and pitch errors "
                              "(1/rad^2); the defaults are Bryson's rule "
                              "(hil.baselines.lqr.bryson_weights)", positive=True),
            "q_rate": Vector([0.0, 0.0], "kind lqr: weight of the yaw and pitch rates "
                             "(s^2/rad^2)", positive=False, lo=0.0),
            "q_rotor": Vector([0.0, 0.0], "kind lqr: weight of the tail and main rotors' lagged "
                              "voltages (1/V^2)", positive=False, lo=0.0),
            "q_integral": Vector([4.0, 4.0], "kind lqr: weight of the integrals of the yaw and "
                                 "pitch errors (1/(rad^2 s^2)); 0 has no stabilising design",
                                 positive=False, lo=0.0),
            "r": Vector([0.16, 3.97], "kind lqr: weight of the tail and main inputs (1/V^2)",
                        positive=True),
            "hover_pitch_deg": Number(0.0, "kind lqr: the pitch (deg) of the hover the model is "
                                      "linearised at"),
        },
    },
    "estimator": {
        "bandwidth_rad_s": Number(5.0, "pole location of the beam-axis observers (rad/s)",
                                  lo=0, lo_open=True),
        "model": Choice("full", "prediction model: the rig model of eq. 69 (with reaction "
                        "torques) or the controller's nominal model", ("full", "nominal")),
        "deadband_counts": Number(0.5, "innovation dead band (encoder counts): the part of the "
                                  "innovation inside it is quantisation, not news", lo=0),
        "tacho_blend_per_s": Number(1.0, "pull of the rotor-voltage estimate towards the "
                                    "tacho reading (1/s); 0 = model only", lo=0),
        "thrust_gain_rate": Vector([2.0, 0.0], "adaptation rate (s^3/rad^2) of the estimated "
                                   "thrust-gain ratio of the tail and main rotor maps "
                                   "(docs/controller.md, the tail-map case); 0 = the model's map",
                                   lo=0),
    },
    "sensors": {
        "ideal": Bool(False, "hand the controller the true plant state (simulate only)"),
        "encoder_counts_per_rev": Number(4096, "encoder counts per revolution", lo=16,
                                         integer=True),
        "tacho_rad_s_per_count": Number(0.1, "rotor speed per tacho count (rad/s)", lo=0,
                                        lo_open=True),
        "tacho_noise_rad_s": Number(2.0, "tacho noise, standard deviation (rad/s)", lo=0),
    },
    "rig": {
        **{ch: {
            "sign": Sign(1, f"{what}: 1 if it counts the model's way ({pos}), -1 if the rig "
                         "counts the other way"),
            "zero": Tagged(f"where the {axis} encoder reads zero: kind counts (the counts it "
                           f"reads at {axis} 0), power_on (the {axis} angle at which the bridge "
                           "powered up, where it reads 0)"
                           + (", or rest (the preset's rest pitch, atan2(A - B, C))"
                              if axis == "pitch" else ""), {
                "counts": {"counts": Number(0, f"counts the {axis} encoder reads at {axis} 0",
                                            integer=True)},
                "power_on": {"angle_deg": Number(0.0, f"{axis} angle at power-on (deg)")},
                "rest": {},
            }, "counts"),
        } for ch, axis, what, pos in (
            ("enc_yaw", "yaw", "yaw encoder", "up towards +yaw, where positive tail thrust "
             "turns the beam"),
            ("enc_pitch", "pitch", "pitch encoder", "up towards +pitch, main-rotor end up"))},
        **{ch: {"sign": Sign(1, f"{what}: 1 if {pos}, -1 if the rig is wired the other way")}
           for ch, what, pos in (
               ("tacho_tail", "tail tacho", "it reads positive at positive tail voltage"),
               ("tacho_main", "main tacho", "it reads positive at positive main voltage"),
               ("out_tail", "tail output", "a positive command gives positive tail thrust "
                "(+yaw)"),
               ("out_main", "main output", "a positive command gives positive main thrust "
                "(+pitch)"))},
    },
    "probe": {
        "bump_v": Number(0.5, "hil probe --bump: the pulse voltage, and the device's voltage "
                         "limit while it bumps (V)", lo=0, lo_open=True, hi=2.5),
        "pulse_s": Number(0.8, "hil probe --bump: how long each rotor is driven at +bump_v (s)",
                          lo=0.05, hi=5),
        "tail_brake_s": Number(0.6, "hil probe --bump: then the tail at -bump_v this long, "
                               "which stops the yaw the pulse started (s; 0: none)", lo=0,
                               hi=5),
        "settle_s": Number(1.5, "hil probe --bump: 0 V this long after each rotor (s)", lo=0.2,
                           hi=30),
        "min_speed_rad_s": Number(5.0, "hil probe --bump: a tacho must move at least this much "
                                  "during a pulse (rad/s)", lo=0, lo_open=True),
        "min_angle_deg": Number(0.5, "hil probe --bump: the beam must move at least this much "
                                "by the end of a pulse (deg)", lo=0, lo_open=True),
        "still_deg": Number(0.5, "hil probe --bump: the beam counts as still when both angles "
                            "stay within this over half a second (deg)", lo=0, lo_open=True),
        "still_timeout_s": Number(15.0, "hil probe --bump: how long to wait for a still beam "
                                  "before arming (s)", lo=0.5),
    },
    "runtime": {
        "link_timeout_ms": Number(100.0, "no sample for this long: the link is lost (ms)", lo=1),
        "handshake_timeout_ms": Number(1000.0, "wait for each handshake answer (ms)", lo=1),
        "watchdog_ms": Number(20.0, "device watchdog: no valid command for this long and "
                              "the outputs go to 0 V, latched (ms)", lo=0, lo_open=True),
        "max_consecutive_lost_samples": Number(50, "abort after this many samples in a row "
                                               "lost or skipped", lo=1, integer=True),
        "max_bad_frame_fraction": Number(0.01, "abort when more than this fraction of the "
                                         "frames of one second are bad", lo=0, hi=1),
        "warn_bad_frame_fraction": Number(0.001, "warn above this fraction of bad frames per "
                                          "second", lo=0, hi=1),
        "rt_priority": Number(50, "SCHED_FIFO priority (1-99) of the control loop and of "
                              "a free-running emulator (real-time runs; lockstep runs keep "
                              "the normal scheduler); 0: the normal scheduler. Where the OS "
                              "refuses it the run goes on, with a warning",
                              lo=0, hi=99, integer=True),
        "lock_memory": Bool(True, "lock the loop's memory (mlockall) while it runs, where "
                            "the OS allows it: no page faults in a tick"),
        "cpu_latency_us": Number(0, "CPU latency request (PM QoS, /dev/cpu_dma_latency) "
                                 "held while the loop or an emulator runs: idle CPUs poll "
                                 "instead of halting, so a sample's wake-ups are not late "
                                 "(a halted virtual CPU wakes up to ms late); -1: make no "
                                 "request. Where the OS refuses it the run goes on, with a "
                                 "warning", lo=-1, integer=True),
    },
    "limits": {
        "yaw_deg": Vector([-170.0, 170.0], "soft limits of yaw (deg): outside, the run aborts"),
        "pitch_deg": Vector([-70.0, 70.0], "soft limits of pitch (deg)"),
        "rate_deg_s": Number(400.0, "largest beam rate on either axis (deg/s)", lo=0,
                             lo_open=True),
    },
    "monitor": {
        "enabled": Bool(True, "the stuck-sensor plausibility monitor (docs/monitor.md): a "
                        "reading that stands still while the model says it should move ends "
                        "the run, naming the sensor"),
        "encoder_threshold_deg": Number(5.0, "alarm when an encoder's reading has stood "
                                        "still while the model, driven by the applied input "
                                        "and the tachos, puts the axis this far from it (deg)",
                                        lo=0, lo_open=True, hi=90),
        "tacho_threshold_fraction": Number(0.1, "alarm when a tacho's reading has stood still "
                                           "while the applied input and the rotor lag put the "
                                           "rotor this far from it, as a fraction of the "
                                           "rotor's speed at the full input (1)", lo=0,
                                           lo_open=True, hi=1),
        "min_frozen_s": Number(0.2, "a reading must have stood still at least this long "
                               "before it can be suspected (s)", lo=0, hi=10),
        "disturbance_time_constant_s": Number(1.0, "time constant of the slow residuals the "
                                              "predictors start from: each axis's disturbance "
                                              "acceleration, each tacho's offset from the "
                                              "rotor model (s)", lo=0, lo_open=True, hi=60),
        "decimation": Number(10, "the monitor's model part runs every this many ticks",
                             lo=1, hi=1000, integer=True),
    },
}

SCHEMA["truth"] = {
    "preset": AsPlant(Text("", "preset"), None, "the true plant starts from this plant preset "
                      "(a name in configs/presets/ or a path) instead of the nominal plant; the "
                      "truth keys set here apply on top. The truth section changes only the "
                      "simulated plant (hil simulate, the emulator, the in-process devices, hil "
                      "export-plant): controller, estimator, monitor and the probe keep plant.*"),
    **_truth_of(SCHEMA["plant"], ""),
}


def iter_schema(node: dict = SCHEMA, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Yield ``(dotted key, field)`` for every leaf (tagged/list nodes yield per kind).

    Parameters
    ----------
    node : dict
        A (sub-)schema; the whole ``SCHEMA`` by default.
    prefix : str
        Dotted key of ``node``, with its trailing dot.
    """
    for k, v in node.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from iter_schema(v, key + ".")
        elif isinstance(v, Tagged | ListOf):
            yield key, v
            for kind, sub in v.kinds.items():
                yield from iter_schema(sub, f"{key}[{kind}].")
        else:
            yield key, v


def schema_markdown() -> str:
    """The table of every config key for ``docs/config.md`` (a test keeps the doc in sync)."""
    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]

    def esc(text: str) -> str:
        return text.replace("|", "\\|")

    for key, f in iter_schema():
        if isinstance(f, Tagged):
            rows.append(f"| `{key}.kind` | one of {', '.join(f.kinds)} | `{f.default_kind}` | "
                        f"{esc(f.doc)} |")
        elif isinstance(f, ListOf):
            rows.append(f"| `{key}` | list; each item has `kind`: {', '.join(f.kinds)} | `[]` | "
                        f"{esc(f.doc)} |")
        elif isinstance(f, AsPlant):
            rows.append(f"| `{key}` | {esc(f.kind())} | {f.default_text()} | {esc(f.doc)} |")
        else:
            default = "required" if f.default is None else f"`{f.default!r}`"
            rows.append(f"| `{key}` | {esc(f.kind())} | {default} | {esc(f.doc)} |")
    return "\n".join(rows) + "\n"


def check_cross_fields(cfg: Config) -> None:
    """Refuse keys that are valid one by one but not together, where no model is needed:
    the yaw encoder's zero kind, the probe's bump against the input limit, the soft limits'
    order, a run of at least one tick.

    Parameters
    ----------
    cfg : Config
        A config whose every key passed its own field's check.

    Raises
    ------
    ConfigError
        The first combination that fails, naming its key.
    """
    if cfg["rig.enc_yaw.zero.kind"] == "rest":
        raise ConfigError("rig.enc_yaw.zero.kind", "rest is the pitch encoder's zero (the beam "
                          "hangs at its rest pitch at power-on); the yaw has no rest position: "
                          "use counts or power_on")
    if cfg["probe.bump_v"] > cfg["plant.input_limit_v"]:
        raise ConfigError("probe.bump_v", f"{cfg['probe.bump_v']} V is above the input limit "
                          f"plant.input_limit_v = {cfg['plant.input_limit_v']} V")
    for key in ("limits.yaw_deg", "limits.pitch_deg"):
        lo, hi = cfg[key]
        if not lo < hi:
            raise ConfigError(key, f"expected [low, high] with low < high, got {[lo, hi]}")
    if cfg.ticks < 1:
        raise ConfigError("scenario.duration_s", "shorter than one tick")
