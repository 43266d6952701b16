"""The points of a sweep: grids, seeded random draws and plant perturbations, as ``--set``
overrides, and every point checked by ``hil.build.load_config`` before anything runs.

A point is a tuple of ``(key, value text)`` pairs, the very strings ``hil simulate --set
KEY=VALUE`` takes; its identity (:attr:`Point.id`, how a resumed sweep knows a finished point)
is those pairs joined. The points of a definition are the Cartesian product of the grids
(``--grid KEY=V1,V2,...``, in the order given) with ``n`` draws (``--random KEY=LO:HI``
uniform in ``[LO, HI]``, whole numbers for an integer key; ``--vary KEY=±P%``: the true
plant's ``KEY`` uniform within ``±P %`` of the config's value, through ``truth.KEY``), drawn
once from ``seed``: every grid point meets the same draws. With ``--plants FILE``
(``hil.sweep.plants``) each plant of the file comes first: plant × grid × draws, the plant's
``truth.*`` overrides before the grid's.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from hil.config import Config, iter_schema
from hil.config.fields import Number, Vector
from hil.config.schema import AsPlant
from hil.errors import ConfigError, UsageError

__all__ = ["Point", "SweepSpec", "parse_grid", "parse_random", "parse_vary", "make_points",
           "load_points", "sweep_id", "rerun_command", "window_text", "MAX_POINTS",
           "DEFINITION_VERSION"]

MAX_POINTS = 1_000_000
"""Most points one sweep defines (a larger product is a typo more often than a plan)."""

DEFINITION_VERSION = 1
"""Part of :func:`sweep_id`: bump it when the same flags come to mean other points."""


@dataclass(frozen=True)
class Point:
    """One point: its place in the definition and its overrides.

    Parameters
    ----------
    index : int
        Position in the definition's order (0-based).
    overrides : tuple of (str, str)
        ``(dotted key, value text)`` pairs, as ``--set KEY=VALUE`` takes them.
    """

    index: int
    overrides: tuple[tuple[str, str], ...]
    plant: int | None = None
    """The plant of a ``--plants`` file (its place in the file, from 0), or ``None``."""

    @property
    def id(self) -> str:
        """The point's identity: its overrides, ``KEY=VALUE`` joined by spaces."""
        return " ".join(f"{k}={v}" for k, v in self.overrides)

    @property
    def sets(self) -> list[str]:
        """The ``KEY=VALUE`` strings of ``--set``."""
        return [f"{k}={v}" for k, v in self.overrides]


@dataclass(frozen=True)
class SweepSpec:
    """A sweep's definition as parsed from its flags.

    Parameters
    ----------
    grids : tuple of (str, tuple of str)
        Each grid key with its value texts, in order.
    randoms : tuple of (str, float, float)
        Each ``--random`` key with its bounds.
    varies : tuple of (str, float)
        Each ``--vary`` plant key (without ``truth.`` or ``plant.``) with its relative
        half-width (0.2 for ±20 %).
    n : int
        Draws of the random and perturbed keys (1 when there are none).
    seed : int
        Seed of the draws.
    plants : tuple of tuple of (str, str)
        The plants of a ``--plants`` file (``hil.sweep.plants.PlantSet.plants``): each its
        ``truth.*`` overrides; empty without one.
    """

    grids: tuple[tuple[str, tuple[str, ...]], ...] = ()
    randoms: tuple[tuple[str, float, float], ...] = ()
    varies: tuple[tuple[str, float], ...] = ()
    n: int = 1
    seed: int = 0
    plants: tuple[tuple[tuple[str, str], ...], ...] = ()

    @property
    def plant_keys(self) -> list[str]:
        """Every key a plant of ``plants`` sets, in the order first met."""
        out: list[str] = []
        for plant in self.plants:
            out += [k for k, _ in plant if k not in out]
        return out

    @property
    def keys(self) -> list[str]:
        """Every key a point sets, in the order of its overrides."""
        return (self.plant_keys + [k for k, _ in self.grids] + [k for k, _, _ in self.randoms]
                + [f"truth.{k}" for k, _ in self.varies])


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and braces (``[4,4],[5,5]``: two)."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def _key_value(text: str, option: str, form: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise UsageError(f"{option} {text!r}: expected {form}")
    return key, value.strip()


def parse_grid(text: str) -> tuple[str, tuple[str, ...]]:
    """``"controller.gamma=5,10,20"`` → ``("controller.gamma", ("5", "10", "20"))``.

    Lists and mappings are one value each: ``controller.A2=[4,4],[5,5]``.

    Raises
    ------
    UsageError
        No key, no value, an empty value or a value given twice.
    """
    key, value = _key_value(text, "--grid", "KEY=V1,V2,... e.g. controller.gamma=5,10,20")
    values = _split_top(value)
    if any(not v for v in values):
        raise UsageError(f"--grid {text!r}: an empty value (two commas in a row?)")
    seen = set()
    for v in values:
        if v in seen:
            raise UsageError(f"--grid {key}: the value {v} is given twice")
        seen.add(v)
    return key, tuple(values)


def _number(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise UsageError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise UsageError(f"{what}: expected a finite number, got {text!r}")
    return x


def parse_random(text: str) -> tuple[str, float, float]:
    """``"controller.mu=10:40"`` → ``("controller.mu", 10.0, 40.0)``.

    Raises
    ------
    UsageError
        Not ``KEY=LO:HI`` with finite ``LO < HI``.
    """
    key, value = _key_value(text, "--random", "KEY=LO:HI e.g. controller.mu=10:40")
    lo_text, sep, hi_text = value.partition(":")
    if not sep:
        raise UsageError(f"--random {text!r}: expected KEY=LO:HI e.g. controller.mu=10:40")
    lo = _number(lo_text, f"--random {key} low bound")
    hi = _number(hi_text, f"--random {key} high bound")
    if not lo < hi:
        raise UsageError(f"--random {key}: expected LO < HI, got {value}")
    return key, lo, hi


def parse_vary(text: str) -> tuple[str, float]:
    """``"main.a=±20%"`` (or ``+-20%``, ``20%``) → ``("main.a", 0.2)``; the key may be written
    ``plant.main.a`` or ``truth.main.a`` too: it names the true plant's key either way.

    Raises
    ------
    UsageError
        Not ``KEY=±P%`` with ``0 < P``, or a key that is not a numeric plant key.
    """
    key, value = _key_value(text, "--vary", "KEY=±P% e.g. main.a=±20%")
    for prefix in ("truth.", "plant."):
        if key.startswith(prefix):
            key = key[len(prefix):]
            break
    v = value.replace(" ", "")
    for sign in ("±", "+-", "+/-"):
        if v.startswith(sign):
            v = v[len(sign):]
            break
    if not v.endswith("%"):
        raise UsageError(f"--vary {text!r}: expected KEY=±P% e.g. main.a=±20%")
    frac = _number(v[:-1], f"--vary {key}") / 100.0
    if not frac > 0:
        raise UsageError(f"--vary {key}: expected a spread P > 0 %, got {value}")
    field = _fields().get(f"truth.{key}")
    if not isinstance(field, AsPlant) or not isinstance(field.inner, Number):
        numeric = sorted(k[len("truth."):] for k, f in _fields().items()
                         if isinstance(f, AsPlant) and isinstance(f.inner, Number))
        raise UsageError(f"--vary {key}: not a numeric key of the plant; --vary takes one of "
                         f"{', '.join(numeric)}")
    return key, frac


def _fields() -> dict:
    return dict(iter_schema())


def make_points(spec: SweepSpec, base: Config) -> list[Point]:
    """Every point of ``spec``, in order: the grids' product (the first grid varies
    slowest), each with the ``n`` draws.

    Parameters
    ----------
    spec : SweepSpec
        The definition.
    base : Config
        The config every point starts from (CONFIG with its ``--set``): ``--vary`` perturbs
        its true plant's values.

    Raises
    ------
    UsageError
        A key given twice, a perturbed key that a grid or a draw also sets, a perturbed value
        that is not a number, too many points.
    """
    keys = spec.keys
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise UsageError(f"{dup[0]}: swept twice (by two of --plants, --grid, --random, "
                         "--vary)")
    for key, _ in spec.varies:
        for other in keys:
            if other in (f"plant.{key}", "plant.preset", "truth.preset"):
                raise UsageError(f"--vary {key} perturbs the config's value, and {other} "
                                 "changes it per point: sweep one or the other")
    size = math.prod(len(v) for _, v in spec.grids) * spec.n * max(1, len(spec.plants))
    if size > MAX_POINTS:
        raise UsageError(f"the sweep defines {size} points; at most {MAX_POINTS} are taken")

    fields = _fields()
    rng = random.Random(spec.seed)
    draws: list[tuple[tuple[str, str], ...]] = []
    bases = {}
    for key, _ in spec.varies:
        value = base[f"truth.{key}"]
        bases[key] = base[f"plant.{key}"] if value is None else value
    for _ in range(spec.n if spec.randoms or spec.varies else 1):
        one = []
        for key, lo, hi in spec.randoms:
            f = fields.get(key)
            if isinstance(f, Number) and f.integer:
                lo_i, hi_i = math.ceil(lo), math.floor(hi)
                if lo_i > hi_i:
                    raise UsageError(f"--random {key}: an integer key, and no whole number "
                                     f"lies in [{lo:g}, {hi:g}]")
                one.append((key, str(rng.randint(lo_i, hi_i))))
            elif f is None or isinstance(f, Number | Vector):
                one.append((key, repr(rng.uniform(lo, hi))))
            else:
                raise UsageError(f"--random {key}: not a number key ({f.kind()})")
        for key, frac in spec.varies:
            one.append((f"truth.{key}", repr(bases[key] * (1.0 + rng.uniform(-frac, frac)))))
        draws.append(tuple(one))
    grid_points = list(product(*[[(k, v) for v in values] for k, values in spec.grids]))
    plants: list[tuple[int | None, tuple[tuple[str, str], ...]]] = (
        list(enumerate(spec.plants)) if spec.plants else [(None, ())])
    points = []
    for i, ((pi, plant), g, d) in enumerate(product(plants, grid_points, draws)):
        points.append(Point(i, plant + tuple(g) + d, pi))
    return points


def load_points(config: str | Path, base_overrides: Sequence[str], points: Sequence[Point],
                loader=None) -> list[Config]:
    """Every point's config, through the one checked loader, before anything runs.

    Parameters
    ----------
    config : str or Path
        The scenario file.
    base_overrides : sequence of str
        The ``--set`` of the command, applied before each point's own.
    points : sequence of Point
        The points.
    loader : callable, optional
        ``loader(config, overrides) -> Config``; ``hil.build.load_config`` by default.

    Raises
    ------
    UsageError
        The first point that fails, with its index, its overrides and the config's message
        (the key, the value and what was expected).
    """
    if loader is None:
        from hil.build import load_config as loader
    out = []
    for p in points:
        try:
            out.append(loader(config, [*base_overrides, *p.sets]))
        except ConfigError as exc:
            raise UsageError(f"point {p.index + 1} of {len(points)} ({p.id}): {exc}") from None
    return out


def sweep_id(base: Config, points: Sequence[Point], windows: Sequence[tuple[float, float]]
             ) -> str:
    """What identifies a sweep's definition (12 hex digits): the base config's resolved values,
    every point's overrides in order, the windows. A results file of another id is another
    sweep's."""
    text = json.dumps({"version": DEFINITION_VERSION, "config": base.data,
                       "points": [p.id for p in points], "windows": [list(w) for w in windows]},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def rerun_command(config: str, base_overrides: Sequence[str], point: Point,
                  windows: Sequence[tuple[float, float]]) -> str:
    """The ``hil simulate`` command line that runs ``point`` alone (shell-quoted)."""
    argv = ["hil", "simulate", str(config)]
    for o in [*base_overrides, *point.sets]:
        argv += ["--set", o]
    for lo, hi in windows:
        argv += ["--window", window_text(lo, hi)]
    return shlex.join(argv)


def window_text(lo: float, hi: float) -> str:
    """``A:B`` of a window (s), as short as reads back exactly: ``15:30``, ``0.1:2.25``."""

    def num(x: float) -> str:
        short = f"{x:g}"
        return short if float(short) == x else repr(x)

    return f"{num(lo)}:{num(hi)}"
