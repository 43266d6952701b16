"""Configs: YAML files, plant presets, ``--set`` overrides, validated up front.

A scenario file names a plant preset (``plant.preset``, a file in ``configs/presets/``) and
sets scenario, controller, estimator, sensor and limit values. Resolution order, later wins:
schema defaults < preset < scenario file < ``--set dotted.key=value`` overrides. Every key is
checked against the schema: an unknown key, a value of the wrong type or out of range, a
non-Hurwitz gain set (paper §3.4) or a rotor map that is not monotone with slope bounded
away from zero (Assumption 2) raises ``ConfigError`` naming the key (and the file) and what
was expected. The resolved config is a plain nested dict (``Config.data``), which is what a
recording stores and what replay rebuilds from.

``docs/config.md`` lists every key; a test checks it against ``SCHEMA``.
"""

from __future__ import annotations

import copy
import math
import os
import reprlib
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hil.errors import ConfigError

__all__ = ["Config", "load_config", "parse_override", "SCHEMA", "DEFAULT_SCENARIO",
           "preset_names", "iter_schema", "schema_markdown"]

DEFAULT_SCENARIO = "paper_sim1.yaml"


# --- the schema -----------------------------------------------------------------------------

class Field:
    """A leaf of the schema: default value, documentation, and a ``check`` returning the
    normalised value or raising ``ValueError`` with what was expected."""

    def __init__(self, default: Any, doc: str):
        self.default = default
        self.doc = doc

    def check(self, value: Any) -> Any:  # pragma: no cover - overridden
        return value

    def kind(self) -> str:  # for docs
        return type(self).__name__.lower()


class Number(Field):
    def __init__(self, default, doc, *, lo=None, hi=None, lo_open=False, integer=False):
        super().__init__(default, doc)
        self.lo, self.hi, self.lo_open, self.integer = lo, hi, lo_open, integer

    def check(self, value):
        if value is None:
            raise ValueError(f"missing: expected {'an integer' if self.integer else 'a number'}"
                             " (set it in the preset or the scenario)")
        if isinstance(value, str):  # YAML 1.1 reads 1e12 (no dot) as a string
            try:
                value = float(value.strip().replace("_", ""))
            except ValueError:
                raise ValueError(f"expected {'an integer' if self.integer else 'a number'}, "
                                 f"got {_short(value)}") from None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected {'an integer' if self.integer else 'a number'}, "
                             f"got {_short(value)}")
        if self.integer and not float(value).is_integer():
            raise ValueError(f"expected an integer, got {_short(value)}")
        if not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {_short(value)}")
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise ValueError(f"expected a number {'>' if self.lo_open else '>='} {self.lo}, "
                             f"got {_short(value)}")
        if self.hi is not None and value > self.hi:
            raise ValueError(f"expected a number <= {self.hi}, got {_short(value)}")
        return int(value) if self.integer else float(value)

    def kind(self):
        rng = ""
        if self.lo is not None:
            rng = f" {'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            rng += f" <= {self.hi}"
        return ("integer" if self.integer else "number") + rng


class Bool(Field):
    def check(self, value):
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {_short(value)}")
        return value


class Sign(Field):
    """+1 or -1: the direction a rig's channel counts or drives, against the model's."""

    def check(self, value):
        if isinstance(value, bool) or value not in (1, -1):
            raise ValueError(f"expected 1 or -1, got {_short(value)}")
        return int(value)

    def kind(self):
        return "1 or -1"


class Choice(Field):
    def __init__(self, default, doc, options):
        super().__init__(default, doc)
        self.options = tuple(options)

    def check(self, value):
        if value not in self.options:
            raise ValueError(f"expected one of {', '.join(map(str, self.options))}; "
                             f"got {_short(value)}")
        return value

    def kind(self):
        return "one of " + ", ".join(map(str, self.options))


class Text(Field):
    def __init__(self, default, doc, *, max_len: int = 4096, name: bool = False):
        super().__init__(default, doc)
        self.max_len, self.name = max_len, name

    def check(self, value):
        if not isinstance(value, str):
            raise ValueError(f"expected a string, got {_short(value)}")
        if len(value) > self.max_len:
            raise ValueError(f"expected at most {self.max_len} characters, got "
                             f"{len(value)}: {_short(value, 40)}")
        if "\0" in value or (self.name and not value.isprintable()):
            raise ValueError(f"expected printable text without control characters, got "
                             f"{_short(value, 40)}")
        return value


class Vector(Field):
    """A list of ``n`` numbers (per axis: yaw, pitch / tail, main)."""

    def __init__(self, default, doc, *, n=2, positive=False, lo=None):
        super().__init__(list(default) if default is not None else None, doc)
        self.n, self.positive, self.lo = n, positive, lo

    def check(self, value):
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * self.n
        if not isinstance(value, list | tuple) or len(value) != self.n:
            raise ValueError(f"expected a list of {self.n} numbers, got {_short(value)}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"expected a list of {self.n} numbers, got {_short(value)}")
            if self.positive and not v > 0:
                raise ValueError(f"expected {self.n} positive numbers, got {_short(value)}")
            if self.lo is not None and v < self.lo:
                raise ValueError(f"expected {self.n} numbers >= {self.lo}, got {_short(value)}")
            out.append(float(v))
        return out

    def kind(self):
        return f"list of {self.n} {'positive ' if self.positive else ''}numbers"


class Points(Field):
    """``[[t_s, yaw_deg, pitch_deg], ...]`` with increasing times."""

    def check(self, value):
        if not isinstance(value, list) or not value:
            raise ValueError("expected a non-empty list of [t_s, yaw_deg, pitch_deg], "
                             f"got {_short(value)}")
        out, last = [], -math.inf
        for p in value:
            if (not isinstance(p, list | tuple) or len(p) != 3
                    or any(isinstance(v, bool) or not isinstance(v, int | float) for v in p)):
                raise ValueError(f"expected [t_s, yaw_deg, pitch_deg] entries, got {_short(p)}")
            if p[0] <= last:
                raise ValueError(f"times must increase, got {p[0]} after {last}")
            last = p[0]
            out.append([float(v) for v in p])
        return out

    def kind(self):
        return "list of [t_s, yaw_deg, pitch_deg]"


class Coeffs(Field):
    def check(self, value):
        if not isinstance(value, list) or any(
                isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            raise ValueError(f"expected a list of numbers, got {_short(value)}")
        return [float(v) for v in value]

    def kind(self):
        return "list of numbers"


class ListOf:
    """A list of tagged records (``kind`` selects the sub-schema)."""

    def __init__(self, doc: str, kinds: dict[str, dict]):
        self.doc = doc
        self.kinds = kinds
        self.default: list = []


class Tagged:
    """A dict whose ``kind`` key selects one of several sub-schemas."""

    def __init__(self, doc: str, kinds: dict[str, dict], default_kind: str):
        self.doc = doc
        self.kinds = kinds
        self.default_kind = default_kind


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

SCHEMA: dict = {
    "plant": {
        "preset": Text("feedback-33-220", "plant preset: a name in configs/presets/ or a path"),
        "description": Text("", "what this plant is (presets say where the numbers come from)"),
        **{k: Number(None, doc, lo=0) for k, doc in _PLANT_SCALARS.items()},
        "input_limit_v": Number(2.5, "input range of both rotors, ± (V)", lo=0, lo_open=True),
        "centrifugal_term": Choice("paper", "pitch centrifugal torque: eq. 69's (A+B+C) "
                                   "or the energy-conserving Lagrangian (E-D) (docs/plant.md)",
                                   ("paper", "lagrangian")),
        "rotor_slope_min_n_per_v": Number(
            0.01, "smallest thrust slope dF/du allowed over the input range (N/V): "
            "Assumption 2", lo=0, lo_open=True),
        "rk4_substeps": Number(1, "RK4 steps per control tick", lo=1, integer=True),
        "tail": _rotor("tail"),
        "main": _rotor("main"),
    },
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
        "disturbance_observer": Bool(True, "the step-2 disturbance observer on (eq. 78)"),
        "integrator": Bool(True, "the step-2 integral action on (xi_2)"),
        "observer_input": Choice("realised", "what the observer sees as step 2's input: the "
                                 "realised thrust rho1(x3), or the paper's v2 (eq. 78)",
                                 ("realised", "virtual")),
        "saturation_compensation": Bool(True, "eps_3 absorbs the saturation deficit (anti-windup)"),
        "A1": Vector([1.5, 1.5], "A1 (1/s), yaw and pitch", positive=False),
        "A2": Vector([4.0, 4.0], "A2 (1/s), yaw and pitch", positive=False),
        "A3": Vector([10.0, 10.0], "A3 (1/s), yaw and pitch", positive=False),
        "Lambda2": Vector([1.0, 1.0], "Lambda2 (1/s^2), yaw and pitch", positive=False),
        "mu": Number(20.0, "observer gain mu_1 of eq. 78 (1/s)"),
        "gamma": Number(10.0, "command-filter cut-off (rad/s), eq. 79"),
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


def iter_schema(node=SCHEMA, prefix=""):
    """Yield ``(dotted key, field)`` for every leaf (tagged/list nodes yield per kind)."""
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


# --- resolution -----------------------------------------------------------------------------

def _defaults(node) -> dict:
    out = {}
    for k, v in node.items():
        if isinstance(v, dict):
            out[k] = _defaults(v)
        elif isinstance(v, Tagged):
            out[k] = {"kind": v.default_kind, **_defaults(v.kinds[v.default_kind])}
        elif isinstance(v, ListOf):
            out[k] = []
        else:
            out[k] = copy.deepcopy(v.default)
    return out


def _merge(base: dict, top: dict, schema, where: str, prefix: str = "") -> dict:
    """Merge ``top`` into ``base`` (both raw), refusing keys the schema does not know."""
    if not isinstance(top, dict):
        raise ConfigError(prefix.rstrip(".") or where, f"expected a mapping, got {top!r}")
    for k, v in top.items():
        key = f"{prefix}{k}"
        if not isinstance(k, str) or k not in schema:
            known = ", ".join(sorted(schema))
            raise ConfigError(key, f"unknown key (in {where}); known keys here: {known}")
        node = schema[k]
        if isinstance(node, dict):
            base[k] = _merge(dict(base.get(k) or {}), v, node, where, key + ".")
        elif isinstance(node, Tagged):
            if not isinstance(v, dict):
                raise ConfigError(key, f"expected a mapping with 'kind', got {v!r}")
            kind = v.get("kind", base.get(k, {}).get("kind", node.default_kind))
            if kind not in node.kinds:
                raise ConfigError(f"{key}.kind", f"expected one of {', '.join(node.kinds)}; "
                                  f"got {kind!r}")
            prev = base.get(k) or {}
            # Keys of the same kind carry over (a --set changes one field); another kind
            # starts from its own defaults.
            old = {kk: vv for kk, vv in prev.items() if kk != "kind"} \
                if prev.get("kind") == kind else {}
            sub = {kk: vv for kk, vv in v.items() if kk != "kind"}
            base[k] = {"kind": kind, **_merge(old, sub, node.kinds[kind], where, key + ".")}
        elif isinstance(node, ListOf):
            if not isinstance(v, list):
                raise ConfigError(key, f"expected a list, got {v!r}")
            base[k] = copy.deepcopy(v)
        else:
            base[k] = v
    return base


def _validate(raw: dict, schema, prefix: str = "") -> dict:
    for k in raw:  # what _merge has not seen: list-index overrides (``a.0=...``) land here
        if k not in schema:
            raise ConfigError(f"{prefix}{k}", "unknown key; known keys here: "
                              f"{', '.join(sorted(schema))}")
    out = {}
    for k, node in schema.items():
        key = f"{prefix}{k}"
        v = raw.get(k)
        if isinstance(node, dict):
            out[k] = _validate(v or {}, node, key + ".")
        elif isinstance(node, Tagged):
            kind = (v or {}).get("kind", node.default_kind)
            sub = {kk: vv for kk, vv in (v or {}).items() if kk != "kind"}
            out[k] = {"kind": kind, **_validate(_fill(sub, node.kinds[kind]), node.kinds[kind],
                                                key + ".")}
        elif isinstance(node, ListOf):
            items = []
            for i, item in enumerate(v or []):
                ikey = f"{key}.{i}"
                if not isinstance(item, dict) or item.get("kind") not in node.kinds:
                    raise ConfigError(f"{ikey}.kind", "expected a mapping with kind one of "
                                      f"{', '.join(node.kinds)}; got {item!r}")
                sub_schema = node.kinds[item["kind"]]
                for kk in item:
                    if kk != "kind" and kk not in sub_schema:
                        raise ConfigError(f"{ikey}.{kk}", "unknown key; known keys here: "
                                          f"kind, {', '.join(sub_schema)}")
                sub = {kk: vv for kk, vv in item.items() if kk != "kind"}
                items.append({"kind": item["kind"],
                              **_validate(_fill(sub, sub_schema), sub_schema, ikey + ".")})
            out[k] = items
        else:
            try:
                out[k] = node.check(node.default if v is None and k not in raw else v)
            except ValueError as exc:
                raise ConfigError(key, str(exc)) from None
    return out


def _fill(sub: dict, schema: dict) -> dict:
    filled = _defaults(schema)
    for kk, vv in sub.items():
        if kk not in schema:
            raise ConfigError(kk, f"unknown key; known keys here: {', '.join(schema)}")
        filled[kk] = vv
    return filled


class _NoAliasLoader(yaml.SafeLoader):
    """The safe loader without anchors and aliases: a config has no use for them, and a few
    hundred bytes of nested aliases ("billion laughs") expand to gigabytes."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"YAML aliases (*{event.anchor}) are not accepted in a config",
                event.start_mark)
        return super().compose_node(parent, index)


def _load_yaml(text: str):
    return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader subclass


MAX_CONFIG_BYTES = 1 << 20
"""Largest config or preset file read (a scenario is a few hundred bytes)."""


def parse_override(text: str) -> tuple[str, Any]:
    """``"a.b=1.5"`` → ``("a.b", 1.5)``; the value is read as YAML (numbers, booleans,
    lists)."""
    if "=" not in text:
        raise ConfigError(text, "an override is written KEY=VALUE, e.g. "
                          "scenario.duration_s=10")
    key, _, value = text.partition("=")
    key = key.strip()
    if not key:
        raise ConfigError(text, "an override needs a key before '='")
    try:
        parsed = _load_yaml(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(key, f"cannot read the value {_short(value)}: "
                          f"{_yaml_problem(exc)}") from None
    return key, parsed


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error as one line, what and where (PyYAML's own text spans several lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return where + " ".join(str(problem).split())


def _set_dotted(raw: dict, key: str, value: Any) -> dict:
    """Turn ``a.b.c = v`` into the nested mapping ``{"a": {"b": {"c": v}}}`` (list items by
    index: ``scenario.disturbances.0.fraction``) applied on top of ``raw``."""
    parts = key.split(".")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(".".join(parts[:i + 1]), f"no list item {part}")
            node = node[int(part)]
            continue
        child = node.get(part)
        if child is None:
            child = [] if nxt.isdigit() else {}
            node[part] = child
        node = child
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(key, f"no list item {last}")
        node[int(last)] = value
    else:
        node[last] = value
    return raw


# --- files and presets ----------------------------------------------------------------------

def _configs_dir() -> Path:
    return Path(str(resources.files("hil.configs")))


def preset_names() -> list[str]:
    return sorted(p.stem for p in (_configs_dir() / "presets").glob("*.yaml"))


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters: a message never echoes a huge value."""
    text = reprlib.repr(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


def _read_text(path: Path, key: str) -> str:
    """A config file's text, read once: a regular file (or a pipe the shell opened, as
    ``<(cat C)`` gives), at most :data:`MAX_CONFIG_BYTES`, UTF-8."""
    try:
        st = os.stat(path)  # before opening: opening a fifo would wait for a writer
    except FileNotFoundError:
        raise ConfigError(key, f"file not found: {path}") from None
    except OSError as exc:
        raise ConfigError(key, f"cannot read {path}: {exc.strerror}") from None
    shell_pipe = stat.S_ISFIFO(st.st_mode) and str(path).startswith(("/dev/fd/", "/proc/"))
    if not stat.S_ISREG(st.st_mode) and not shell_pipe:
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a device" if
                stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a fifo" if
                stat.S_ISFIFO(st.st_mode) else "not a regular file")
        raise ConfigError(key, f"{path} is {kind}; a config is a regular YAML file")
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(key, f"cannot read {path}: {exc.strerror}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(key, f"{path} is larger than {MAX_CONFIG_BYTES // 1024} KiB: not a "
                          "config")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        hint = " (an MCAP recording?)" if raw.startswith(b"\x89MCAP") else ""
        raise ConfigError(key, f"{path} is not UTF-8 text{hint}: byte {exc.start} is "
                          f"0x{raw[exc.start]:02x}") from None


def _read_yaml(path: Path, key: str, text: str | None = None) -> dict:
    if text is None:
        text = _read_text(path, key)
    try:
        data = _load_yaml(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f"not valid YAML: {_yaml_problem(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(str(path), "expected a mapping of config sections at the top level")
    return data


def _preset_path(name: str, near: Path | None) -> Path:
    candidates = []
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        candidates += [p] + ([near / p] if near else [])
    else:
        if near:
            candidates.append(near / "presets" / f"{name}.yaml")
        candidates.append(_configs_dir() / "presets" / f"{name}.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError("plant.preset", f"no preset {name!r}; known presets: "
                      f"{', '.join(preset_names())} (or give a path to a .yaml file)")


def _apply_preset(raw: dict, name: str, near: Path | None, seen: tuple[str, ...]) -> dict:
    """Merge preset ``name`` (and, first, the preset it names as its base) into ``raw``."""
    path = _preset_path(name, near)
    if str(path) in seen:
        raise ConfigError("plant.preset", f"presets include each other: {' -> '.join(seen)}")
    praw = _read_yaml(path, "plant.preset")
    extra = sorted(set(praw) - {"plant"})
    if extra:
        raise ConfigError(str(path), f"a preset sets only 'plant' keys; found {', '.join(extra)}")
    base = (praw.get("plant") or {}).get("preset")
    if base and base != name:
        raw = _apply_preset(raw, base, path.parent.parent, seen + (str(path),))
    return _merge(raw, praw, SCHEMA, str(path))


@dataclass
class Config:
    """A resolved, validated config.

    ``data`` is the nested dict of every key; ``source`` the scenario file (``None`` for the
    embedded default); ``text`` the scenario file's text (recorded as an attachment).
    """

    data: dict
    source: str | None
    text: str
    overrides: tuple[str, ...] = ()

    def __getitem__(self, dotted: str) -> Any:
        node: Any = self.data
        for part in dotted.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        return node

    @property
    def sample_time_s(self) -> float:
        return 1.0 / self["scenario.rate_hz"]

    @property
    def ticks(self) -> int:
        return int(round(self["scenario.duration_s"] * self["scenario.rate_hz"]))

    @property
    def name(self) -> str:
        return self["scenario.name"] or (Path(self.source).stem if self.source else "default")


def load_config(path: str | Path | None = None, overrides: Iterable[str] = (),
                data: dict | None = None) -> Config:
    """Load and validate a scenario.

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
    overrides = tuple(overrides)
    if data is not None:
        raw_file, where, text = copy.deepcopy(data), "the recorded config", ""
        near, src = None, None
    else:
        file = Path(path) if path is not None else _configs_dir() / DEFAULT_SCENARIO
        key = str(path) if path is not None else "default scenario"
        text = _read_text(file, key)  # once: a pipe (<(cat C)) can be read only once
        raw_file = _read_yaml(file, key, text)
        where, near, src = str(file), file.parent, (str(path) if path is not None else None)
    parsed_over = [parse_override(o) for o in overrides]

    # The preset can itself be overridden; find its name first.
    file_plant = raw_file.get("plant") if isinstance(raw_file.get("plant"), dict) else {}
    preset = file_plant.get("preset", SCHEMA["plant"]["preset"].default)
    for k, v in parsed_over:
        if k == "plant.preset":
            preset = v
    if not isinstance(preset, str):
        raise ConfigError("plant.preset", f"expected a preset name, got {preset!r}")

    raw = _defaults(SCHEMA)
    if data is None:
        raw = _apply_preset(raw, preset, near, seen=())
        raw["plant"]["preset"] = preset
    raw = _merge(raw, raw_file, SCHEMA, where)
    if data is not None and any(k == "plant.preset" for k, _ in parsed_over):
        # A replay with another preset: its plant values replace the recorded ones (then the
        # other overrides apply), as in a file that names it; an unknown name is refused.
        raw = _apply_preset(raw, preset, None, seen=())
        raw["plant"]["preset"] = preset
    for k, v in parsed_over:
        if any(part.isdigit() for part in k.split(".")):  # into a list item, checked later
            raw = _set_dotted(raw, k, v)
        else:
            raw = _merge(raw, _set_dotted({}, k, v), SCHEMA, f"--set {k}")
    cfg = Config(_validate(raw, SCHEMA), src, text, overrides)
    _check_semantics(cfg)
    return cfg


def _check_semantics(cfg: Config) -> None:
    """Cross-field checks: gains (§3.4), rotor maps (Assumption 2), timing, limits."""
    from hil.build import plant_params, trms_gains  # local: build imports config
    from hil.dobc import gain_problems
    from hil.trms_control import trms_steps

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
        else:
            default = "required" if f.default is None else f"`{f.default!r}`"
            rows.append(f"| `{key}` | {esc(f.kind())} | {default} | {esc(f.doc)} |")
    return "\n".join(rows) + "\n"
