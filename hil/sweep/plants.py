"""Sets of true plants for ``hil sweep --plants FILE``: generated, seeded, checked in.

A plants file is YAML: ``plants``, a list of mappings of ``truth.*`` overrides (absolute
values of numeric true-plant keys), and what it was made from (``preset``, ``seed``,
``spread_percent``; informative). ``hil sweep CONFIG --plants FILE`` runs each plant as a
point, its overrides applied as ``--set`` applies them (:func:`load_plants`).

:func:`generate` makes one: each of :data:`ROBUSTNESS_KEYS` of a preset times its own factor,
uniform in ``[1 - spread, 1 + spread]``, drawn by ``random.Random(seed)`` plant by plant in
the order of the keys; :func:`render` writes it with a header that says how. Deterministic:
the same arguments give the same file, byte for byte. From the project's root::

    python -m hil.sweep.plants --n 400 --seed 15 --spread 30 \\
        -o configs/robustness/plants_30.yaml --force

writes the checked-in ``configs/robustness/plants_30.yaml`` (tests/test_sweep_plants.py
regenerates it and compares).
"""

from __future__ import annotations

import argparse
import math
import random
import shlex
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from hil.errors import ConfigError, HilError, RunError, UsageError

__all__ = ["ROBUSTNESS_KEYS", "DEFAULT_PRESET", "PlantSet", "generate", "render",
           "value_text", "load_plants", "main"]

ROBUSTNESS_KEYS = ("tail.a", "tail.b_pos", "tail.b_neg", "main.a", "main.b_pos", "main.b_neg",
                   "f_h", "f_v", "tail.time_constant_s", "main.time_constant_s",
                   "tail.inertia_kg_m2", "main.inertia_kg_m2", "yaw_inertia_scale",
                   "pitch_inertia_scale")
"""The plant keys a robustness set perturbs: every rotor-map coefficient, the friction, the
rotor time constants and inertias, the beam's inertias (without moving its gravity)."""

DEFAULT_PRESET = "feedback-33-220"
_META = ("preset", "seed", "spread_percent")


@dataclass(frozen=True)
class PlantSet:
    """A plants file as read: each plant's overrides, ``(truth key, value text)`` pairs.

    Attributes
    ----------
    path : str
        The file, as given.
    preset : str or None
        The preset it says it perturbs.
    plants : tuple of tuple of (str, str)
        Per plant, its overrides in the file's order, each value the text ``--set`` takes
        (reads back as the file's number exactly).
    """

    path: str
    preset: str | None
    plants: tuple[tuple[tuple[str, str], ...], ...]

    @property
    def keys(self) -> list[str]:
        """Every key some plant sets, in the order first met."""
        out: list[str] = []
        for plant in self.plants:
            out += [k for k, _ in plant if k not in out]
        return out


def value_text(x: float) -> str:
    """``repr(x)``, with a ``.0`` where YAML 1.1 would read it as a string (``2e-05``): the
    shortest text that reads back, in YAML and in ``--set``, as the same double."""
    text = repr(float(x))
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def _base_values(preset: str, keys: Sequence[str]) -> dict[str, float]:
    from hil.build import load_config

    try:
        cfg = load_config(None, [f"plant.preset={preset}"])
    except ConfigError as exc:
        raise UsageError(f"--preset {preset}: {exc}") from None
    return {k: float(cfg[f"plant.{k}"]) for k in keys}


def generate(preset: str = DEFAULT_PRESET, n: int = 400, seed: int = 15, spread: float = 30.0,
             keys: Sequence[str] = ROBUSTNESS_KEYS) -> list[dict[str, float]]:
    """``n`` plants around ``preset``: per plant, per key in order, the preset's value times
    ``random.Random(seed).uniform(1 - spread / 100, 1 + spread / 100)``.

    Returns
    -------
    list of dict
        ``{"truth.KEY": value}`` per plant.
    """
    base = _base_values(preset, keys)
    rng = random.Random(seed)
    lo, hi = 1.0 - spread / 100.0, 1.0 + spread / 100.0
    return [{f"truth.{k}": base[k] * rng.uniform(lo, hi) for k in keys} for _ in range(n)]


def _command(preset: str, n: int, seed: int, spread: float, output: str) -> str:
    return shlex.join(["python", "-m", "hil.sweep.plants", "--preset", preset, "--n", str(n),
                       "--seed", str(seed), "--spread", f"{spread:g}", "-o", output])


def render(plants: Sequence[dict[str, float]], preset: str, seed: int, spread: float,
           output: str) -> str:
    """The plants file's text: a header (what the plants are, the command that regenerates
    the file, what "feasible" means), the metadata and one flow mapping a plant a line."""
    from hil.sweep.feasibility import VOLTAGE_FRACTION

    keys = list(plants[0]) if plants else []
    lo, hi = 1.0 - spread / 100.0, 1.0 + spread / 100.0
    def para(text: str) -> list[str]:
        return textwrap.wrap(text, 93, initial_indent="# ", subsequent_indent="# ",
                             break_on_hyphens=False)

    header = [
        *para(f"A robustness set for hil sweep --plants: {len(plants)} true plants around the "
              f"{preset} preset. Each plant is a mapping of truth.* overrides (absolute "
              f"values): the preset's value of each key times its own factor uniform in "
              f"[{lo:g}, {hi:g}] (±{spread:g} %), drawn by random.Random({seed}) plant by plant "
              "in this order: " + ", ".join(k[len("truth."):] for k in keys) + "."),
        "# Generated; do not edit. Regenerate it with (from the project's root)",
        f"#     {_command(preset, len(plants), seed, spread, output)} --force",
        "# tests/test_sweep_plants.py fails when this file differs from that output.",
        "#",
        *para("Feasible (hil.sweep.feasibility; the sweep's feasible column, per scenario): "
              f"the true main rotor's thrust within {VOLTAGE_FRACTION:.0%} of "
              "±plant.input_limit_v holds every pitch of the scenario's reference against "
              "gravity and the pitch torques, after its losses of effectiveness; the tail "
              "likewise any external yaw torque (a yaw reference needs no static thrust). An "
              "infeasible plant is one no controller can track; hil sweep's percentiles are "
              "over the feasible points."),
        f"preset: {preset}",
        f"seed: {seed}",
        f"spread_percent: {spread:g}",
        "plants:",
    ]
    lines = ["- {" + ", ".join(f"{k}: {value_text(v)}" for k, v in p.items()) + "}"
             for p in plants]
    return "\n".join(header + lines) + "\n"


def _numeric_truth_fields() -> dict:
    from hil.config import iter_schema
    from hil.config.fields import Number
    from hil.config.schema import AsPlant

    return {k: f for k, f in iter_schema()
            if isinstance(f, AsPlant) and isinstance(f.inner, Number)}


def load_plants(path: str | Path) -> PlantSet:
    """Read and check a plants file: every entry a mapping of numeric ``truth.*`` keys to
    numbers in their key's range.

    Raises
    ------
    UsageError
        Naming the file, the entry (``plants[3]``, from 0) and the key: a file that cannot be
        read or is not YAML, a missing or empty ``plants`` list, an entry that is no mapping,
        a key that is not a numeric true-plant key, a value that is not a number or is out of
        its key's range.
    """
    where = f"--plants {path}"
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{where}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{where}: not a text file (expected YAML)") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise UsageError(f"{where}: not valid YAML{at}") from None
    if not isinstance(data, dict) or "plants" not in data:
        raise UsageError(f"{where}: expected a mapping with a 'plants' list (a file of "
                         "python -m hil.sweep.plants)")
    for k in data:
        if k != "plants" and k not in _META:
            raise UsageError(f"{where}: {k}: not a key of a plants file (expected plants, "
                             f"{', '.join(_META)})")
    preset = data.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise UsageError(f"{where}: preset: expected a preset name, got {preset!r}")
    entries = data["plants"]
    if not isinstance(entries, list) or not entries:
        raise UsageError(f"{where}: plants: expected a non-empty list of mappings of truth.* "
                         "keys to numbers")
    fields = _numeric_truth_fields()
    plants = []
    for i, entry in enumerate(entries):
        at = f"{where}: plants[{i}]"
        if not isinstance(entry, dict) or not entry:
            raise UsageError(f"{at}: expected a mapping of truth.* keys to numbers, got "
                             f"{entry!r}"[:300])
        pairs = []
        for key, value in entry.items():
            field = fields.get(key) if isinstance(key, str) else None
            if field is None:
                hint = (f" (write truth.{key[len('plant.'):]}: a plants file sets the true "
                        "plant)" if isinstance(key, str) and key.startswith("plant.") else "")
                raise UsageError(f"{at}: {key}: not a numeric key of the true plant{hint}; "
                                 f"expected one of {', '.join(sorted(fields))}")
            try:
                x = field.check(value)
            except ValueError as exc:
                raise UsageError(f"{at}: {key}: {exc}") from None
            if x is None or isinstance(x, bool) or not math.isfinite(x):
                raise UsageError(f"{at}: {key}: expected a number, got {value!r}")
            pairs.append((key, value_text(x) if isinstance(x, float) else str(x)))
        plants.append(tuple(pairs))
    return PlantSet(str(path), preset, tuple(plants))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.sweep.plants``: write a robustness set. Exit 0 written, 2 bad usage
    (the file exists without --force, a bad preset), 1 the file could not be written."""
    ap = argparse.ArgumentParser(
        prog="python -m hil.sweep.plants",
        description="Write a robustness set for hil sweep --plants: N true plants, each the "
        f"preset's {', '.join(ROBUSTNESS_KEYS)} times factors uniform within ±SPREAD %, "
        "drawn from SEED. The same arguments write the same file.")
    ap.add_argument("-o", "--output", required=True, metavar="FILE", help="the YAML file")
    ap.add_argument("--n", type=int, default=400, help="plants (default 400)")
    ap.add_argument("--seed", type=int, default=15, help="seed of the draws (default 15)")
    ap.add_argument("--spread", type=float, default=30.0, metavar="PERCENT",
                    help="half-width of the factors' range, %% (default 30: [0.7, 1.3])")
    ap.add_argument("--preset", default=DEFAULT_PRESET,
                    help=f"the plant preset perturbed (default {DEFAULT_PRESET})")
    ap.add_argument("--force", action="store_true", help="replace FILE if it exists")
    args = ap.parse_args(argv)
    from hil.outputs import claim_output

    try:
        if args.n < 1:
            raise UsageError(f"--n {args.n}: expected at least 1")
        if args.seed < 0:
            raise UsageError(f"--seed {args.seed}: expected a whole number >= 0")
        if not 0.0 < args.spread < 100.0:
            raise UsageError(f"--spread {args.spread:g}: expected 0 < PERCENT < 100")
        text = render(generate(args.preset, args.n, args.seed, args.spread), args.preset,
                      args.seed, args.spread, args.output)
        claim = claim_output(args.output, "-o", args.force)
        try:
            with open(claim.path, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as exc:
            claim.discard()
            raise RunError(f"-o {claim.path}: cannot write: {exc.strerror}") from None
    except HilError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(f"wrote {args.output}: {args.n} plants around {args.preset}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
