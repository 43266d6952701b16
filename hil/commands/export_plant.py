"""``hil export-plant CONFIG -o FILE``: a resolved config's plant for the C plant.

Writes what ``hil.sim_device.TrmsPlantPort.from_config`` builds — the simulated plant's
parameters (``plant.*`` with the config's ``truth.*`` laid over it: the rig as it is, not as
the controller models it), the initial state, the rig's sensor and output mapping, the tacho
noise and its seed, the disturbance schedule — as the params file
``firmware/plant/trms_plant.c`` loads (``--format text``, one ``key value…`` line each), or
as the C initializer of its built-in preset (``--format c``,
``firmware/plant/default_preset.h``). Floats are written as Python's ``repr``, the shortest
decimal that reads back as the same double, so the C plant computes with exactly the numbers
the Python one does.
"""

from __future__ import annotations

import argparse
import shlex

from hil.commands.common import add_config_args, load_from_args
from hil.config import Config
from hil.disturbances import LossOfEffectiveness
from hil.errors import ConfigError, RunError
from hil.outputs import claim_output
from hil.sim_device import TrmsPlantPort

__all__ = ["add_parser", "run", "plant_entries", "render_text", "render_c_header",
           "FORMAT_VERSION"]

FORMAT_VERSION = 2
"""The ``trms_plant N`` line; ``TRMS_PLANT_FORMAT_VERSION`` in trms_plant.h. 2: the keys
``yaw_inertia_scale`` and ``pitch_inertia_scale`` (a version-1 file has neither and is
refused by name: export it again)."""

MAX_COEFFS, MAX_EVENTS = 16, 32
"""What the C plant's fixed arrays hold (``TRMS_PLANT_MAX_*`` in trms_plant.h)."""

INT32_MAX = 2**31 - 1
MAX_SUBSTEPS = 1_000_000

_SCALARS = ("l_m", "l_t", "l_b", "l_cb", "r_ms", "r_ts", "m_mr", "m_m", "m_tr", "m_t", "m_cb",
            "m_b", "m_ms", "m_ts", "f_v", "f_h", "g", "input_limit_v", "yaw_inertia_scale",
            "pitch_inertia_scale")
_ROTOR = ("full_scale_v", "a", "b_pos", "b_neg", "coeffs", "thrust_scale",
          "speed_full_scale_rad_s", "time_constant_s", "inertia_kg_m2")
_C_NAMES = {"split_quadratic": "TRMS_ROTOR_SPLIT_QUADRATIC", "polynomial": "TRMS_ROTOR_POLYNOMIAL",
            "paper": "TRMS_CENTRIFUGAL_PAPER", "lagrangian": "TRMS_CENTRIFUGAL_LAGRANGIAN",
            "loss_of_effectiveness": "TRMS_EVENT_LOSS_OF_EFFECTIVENESS",
            "external_torque": "TRMS_EVENT_EXTERNAL_TORQUE", "tail": "TRMS_TAIL",
            "main": "TRMS_MAIN", "yaw": "TRMS_YAW", "pitch": "TRMS_PITCH"}

Value = str | int | float
Entry = tuple[str, tuple[Value, ...]]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``export-plant`` sub-command."""
    p = sub.add_parser(
        "export-plant", help="write a config's plant, rig and disturbances for the C plant",
        description="Resolve CONFIG (preset, overrides) and write its simulated plant's "
        "parameters (plant.* with truth.* laid over it), "
        "initial state, sensor and rig mapping, tacho noise seed and disturbance schedule as "
        "the params file the C plant (firmware/plant/) loads, or with --format c as the C "
        "header of its built-in preset. Floats round-trip exactly.")
    add_config_args(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="the file to write, a new regular file")
    p.add_argument("--force", action="store_true", help="replace FILE if it exists")
    p.add_argument("--format", choices=("text", "c"), default="text",
                   help="text: the params file for trms_plant_load (default); c: the "
                   "initializer of default_preset.h")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Write the export of ``args.config`` to ``args.output``. Returns 0."""
    cfg = load_from_args(args)
    command = shlex.join(["hil", "export-plant", args.config,
                          *(f"--set={o}" for o in args.overrides),
                          *(["--format", "c"] if args.format == "c" else []),
                          "-o", args.output])
    entries = plant_entries(cfg)
    text = (render_c_header if args.format == "c" else render_text)(entries, command)
    claim = claim_output(args.output, "-o", args.force)
    try:
        with open(claim.path, "w", encoding="ascii") as f:
            f.write(text)
    except OSError as exc:
        claim.discard()
        raise RunError(f"-o {claim.path}: cannot write: {exc.strerror}") from None
    print(f"wrote {claim.path}: the plant of {cfg.name} ({len(entries)} entries)")
    return 0


def plant_entries(cfg: Config) -> list[Entry]:
    """Every key of the params file with its values, from ``TrmsPlantPort.from_config(cfg)``.

    Parameters
    ----------
    cfg : Config
        A resolved config.

    Returns
    -------
    list of (str, tuple)
        ``(key, values)`` in file order; values are names (str), integers or floats in the
        units of ``hil.plant`` and ``hil.rig`` (m, kg, s, V, rad, N, N m). ``event`` repeats,
        once per disturbance in the schedule's order.

    Raises
    ------
    ConfigError
        A value the C plant's fixed-size types cannot hold, naming its config key.
    """
    port = TrmsPlantPort.from_config(cfg)
    p, rig, sensors = port.params, port.sensors.rig, port.sensors
    out: list[Entry] = [("trms_plant", (FORMAT_VERSION,)), ("sample_time_s", (port.Ts,)),
                        ("rk4_substeps", (port.substeps,))]
    out += [(k, (getattr(p, k),)) for k in _SCALARS]
    out.append(("centrifugal_term", (p.centrifugal_term,)))
    for which in ("tail", "main"):
        r = getattr(p, which)
        if len(r.coeffs) > MAX_COEFFS:
            raise ConfigError(f"plant.{which}.coeffs", f"{len(r.coeffs)} coefficients; the C "
                              f"plant takes at most {MAX_COEFFS}")
        out.append((f"{which}.kind", (r.kind,)))
        out += [(f"{which}.{k}", tuple(v) if k == "coeffs" else (v,))
                for k, v in ((k, getattr(r, k)) for k in _ROTOR)]
    out.append(("x0", tuple(port.x0)))
    for key, v in (("sensors.encoder_counts_per_rev", rig.counts_per_rev[0]),
                   ("rig.enc_yaw.zero.counts", rig.zero_counts[0]),
                   ("rig.enc_pitch.zero.counts", rig.zero_counts[1])):
        if abs(v) > INT32_MAX:
            raise ConfigError(key, f"{v} does not fit the C plant's int32 (|value| <= "
                              f"{INT32_MAX})")
    if port.substeps > MAX_SUBSTEPS:
        raise ConfigError("plant.rk4_substeps", f"{port.substeps}; the C plant takes at most "
                          f"{MAX_SUBSTEPS}")
    out += [("counts_per_rev", rig.counts_per_rev), ("rad_s_per_count", rig.rad_s_per_count),
            ("enc_sign", rig.enc_sign), ("tacho_sign", rig.tacho_sign),
            ("out_sign", rig.out_sign), ("zero_counts", rig.zero_counts),
            ("zero_angle_rad", rig.zero_angle_rad), ("tacho_noise_rad_s", (sensors.noise,))]
    if not 0 <= sensors.seed < 2**64:
        raise ConfigError("scenario.seed", f"{sensors.seed}; the C plant's noise generator "
                          "takes a seed 0 .. 2**64 - 1")
    out.append(("seed", (sensors.seed,)))
    events = port.schedule.events
    if len(events) > MAX_EVENTS:
        raise ConfigError("scenario.disturbances", f"{len(events)} events; the C plant takes "
                          f"at most {MAX_EVENTS}")
    for e in events:
        if isinstance(e, LossOfEffectiveness):
            out.append(("event", ("loss_of_effectiveness", e.rotor, e.from_s, e.fraction)))
        else:
            out.append(("event", ("external_torque", e.axis, e.from_s, e.torque_nm)))
    return out


def _number(v: Value) -> str:
    """An int as digits, a float as its round-tripping repr (``30.0``, ``1.6543e-05``)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeError(f"not a number: {v!r}")
    return repr(float(v)) if isinstance(v, float) else str(v)


def _comment_safe(text: str) -> str:
    """``text`` on one ASCII line that cannot end a C comment, at most 200 characters."""
    text = text.encode("unicode_escape").decode("ascii").replace("*/", "*\\/")
    return text if len(text) <= 200 else text[:197] + "..."


def render_text(entries: list[Entry], command: str) -> str:
    """The params file that ``trms_plant_load`` reads.

    Parameters
    ----------
    entries : list of (str, tuple)
        From :func:`plant_entries`.
    command : str
        The command line that wrote it, for the file's comment.

    Returns
    -------
    str
        One ``key value…`` line per entry after three comment lines; floats as ``repr``.
    """
    lines = ["# The TRMS plant for firmware/plant/trms_plant.c, written by",
             f"# {_comment_safe(command)}",
             "# Floats are Python's repr: each reads back as the same double."]
    lines += [" ".join([key, *(v if isinstance(v, str) else _number(v) for v in values)])
              for key, values in entries]
    return "\n".join(lines) + "\n"


def render_c_header(entries: list[Entry], command: str) -> str:
    """``default_preset.h``: the built-in preset as a ``trms_plant_params`` initializer.

    Parameters
    ----------
    entries : list of (str, tuple)
        From :func:`plant_entries`.
    command : str
        The command line that regenerates the header (``--force`` is appended), for its
        comment.

    Returns
    -------
    str
        The header's text: designated initializers named as the params file's keys.
    """
    body: list[str] = []
    events: list[str] = []
    for key, values in entries:
        if key == "trms_plant":
            continue
        if key == "event":
            kind, channel, from_s, value = values
            events.append(f"{{.kind = {_C_NAMES[str(kind)]}, .channel = "
                          f"{_C_NAMES[str(channel)]}, .from_s = {_number(from_s)}, "
                          f".value = {_number(value)}}}")
        elif key.endswith(".coeffs"):
            body.append(f".{key[:-len('coeffs')]}n_coeffs = {len(values)}")
            if values:
                body.append(f".{key} = {{{', '.join(_number(v) for v in values)}}}")
        elif key == "seed":
            body.append(f".seed = UINT64_C({_number(values[0])})")
        elif isinstance(values[0], str):
            body.append(f".{key} = {_C_NAMES[values[0]]}")
        elif len(values) > 1:
            body.append(f".{key} = {{{', '.join(_number(v) for v in values)}}}")
        else:
            body.append(f".{key} = {_number(values[0])}")
    body.append(f".n_events = {len(events)}")
    if events:
        body.append(".events = {\n        " + ",\n        ".join(events) + "\n    }")
    return "\n".join([
        "/* The built-in preset of the C plant: trms_plant_load(p, NULL) loads it.",
        " * Generated; do not edit. Regenerate it with (from the project's root)",
        f" *     {_comment_safe(command)} --force",
        " * tests/test_firmware_plant.py fails when this file differs from that output. */",
        "#ifndef TRMS_PLANT_DEFAULT_PRESET_H",
        "#define TRMS_PLANT_DEFAULT_PRESET_H",
        "",
        '#include "trms_plant.h"',
        "",
        "static const trms_plant_params trms_plant_default_preset = {",
        *(f"    {b}," for b in body),
        "};",
        "",
        "#endif /* TRMS_PLANT_DEFAULT_PRESET_H */",
        "",
    ])
