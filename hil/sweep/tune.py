"""Tuning a controller kind on the nominal plant: one objective and one budget for every kind.

A baseline tuned badly proves nothing, and one tuned harder than the paper's law proves
little more. So every kind gets the same treatment (``hil tune KIND``):

- **Points**: the kind's current gains (the schema's defaults, point 0) and ``budget`` more,
  seeded, in two halves: a global search (each gain of the kind's space :data:`SPACES`
  log-uniform over its range, each axis of a per-axis gain on its own), then a local one
  around the best point so far (each gain times ``exp(N(0, 0.35))``, kept inside the range).
  A random search alone finds a narrow stable region (the PID's) only by luck.
- **Runs**: every point on paper_sim1 and paper_sim2 as they are (the nominal plant, 60 s,
  the scenario's noise), through the sweep's engines: each row is a ``hil simulate`` of its
  flags.
- **Objective** (:func:`objective`): the sum, over yaw and pitch, of paper_sim1's max |e| over
  [15, 30) s divided by 1.0 deg and over [50, 60) s divided by 0.5 deg, and paper_sim2's RMSE
  over [20, 60) s divided by 1.0 deg (yaw) and 1.5 deg (pitch): each metric over the
  project's target for it, so a point that meets every target scores at most 6. A point that
  fails in either scenario (a limit, divergence) scores infinity.
- **The same actuator budget** (:func:`within_budget`): in each scenario and on each rotor, the
  command's total variation at most :data:`TV_FACTOR` times, and the share of ticks at the
  input limit at most :data:`SAT_EXTRA` more than, the paper's law with the paper's gains
  (``dobc`` at the schema's defaults, run first). A point over it scores infinity. Without
  it the windows alone reward a start-up that bangs the main rotor between its limits for
  18 s (paper_sim2's [20, 60) window does not see it): tracking bought with the actuator.

The lowest score wins; :func:`render` writes it as a config layer (``configs/tuned/``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SPACES", "TARGETS", "TV_FACTOR", "SAT_EXTRA", "Candidate", "objective",
           "within_budget", "robust_term", "tuning_plants", "draw", "refine", "tune", "render",
           "tuned_overrides"]

SPACES: dict[str, dict[str, tuple[float, float, int]]] = {
    # key (under controller.) -> (low, high, axes): 2 draws a yaw and a pitch value.
    "dobc": {"A1": (0.5, 5.0, 2), "A2": (1.0, 15.0, 2), "A3": (3.0, 40.0, 2),
             "Lambda2": (0.1, 5.0, 2), "mu": (1.0, 100.0, 2), "gamma": (5.0, 50.0, 1)},
    "integral-backstepping": {"A1": (0.5, 5.0, 2), "A2": (1.0, 15.0, 2), "A3": (3.0, 40.0, 2),
                              "Lambda2": (0.1, 5.0, 2), "gamma": (5.0, 50.0, 1)},
    "backstepping": {"A1": (0.5, 5.0, 2), "A2": (1.0, 15.0, 2), "A3": (3.0, 40.0, 2),
                     "gamma": (5.0, 50.0, 1)},
    "pid": {"pid.kp": (0.01, 20.0, 2), "pid.ki": (0.02, 20.0, 2), "pid.kd": (0.1, 30.0, 2),
            "pid.derivative_filter_s": (0.005, 0.2, 2), "pid.tracking_s": (0.1, 20.0, 2)},
    "lqr": {"lqr.q_angle": (1.0, 2000.0, 2), "lqr.q_rate": (0.001, 100.0, 2),
            "lqr.q_rotor": (0.0001, 10.0, 2), "lqr.q_integral": (0.1, 5000.0, 2),
            "lqr.r": (0.02, 20.0, 2)},
}
"""Each kind's search space: every gain it has that shapes the loop, ranges about a decade or
more either side of the defaults (the paper's for the backstepping kinds; the pid's and lqr's
design rules, docs/controller.md), reaching close to 0 where a default is 0 (the pitch
``kp``, the lqr's rate and rotor weights): a log-uniform draw cannot reach 0 itself."""

SCENARIOS = (("paper_sim1.yaml", ((15.0, 30.0), (50.0, 60.0))),
             ("paper_sim2.yaml", ((20.0, 60.0),)))

TARGETS = ((0, 0, "max_abs_err_deg", 1.0, 1.0), (0, 1, "max_abs_err_deg", 0.5, 0.5),
           (1, 0, "rmse_deg", 1.0, 1.5))
"""``(scenario, window, metric, yaw target, pitch target)`` of the objective."""


@dataclass
class Candidate:
    """One point of a tuning: its ``--set`` overrides, the two scenarios' reports, its
    score."""

    index: int
    overrides: tuple[str, ...]
    reports: tuple[dict, dict] | None = None
    score: float = math.inf
    plant_reports: tuple[list[dict], list[dict]] | None = None
    """With ``--plants``: per scenario, the reports on each tuning plant."""
    robust: float = 0.0
    """With ``--plants``: the robustness part of :attr:`score` (:func:`robust_term`)."""


TV_FACTOR = 2.0
"""A command's total variation may be this many times the paper's law's."""
SAT_EXTRA = 0.05
"""A rotor's share of ticks at the input limit may exceed the paper's law's by this much."""


def within_budget(reports: Sequence[dict], reference: Sequence[dict]) -> bool:
    """Whether a point's commands stay within the actuator budget set by ``reference`` (the
    paper's law's reports of the same scenarios)."""
    for rep, ref in zip(reports, reference):
        for rotor in ("tail", "main"):
            tv = f"{rotor}_total_variation_v"
            if rep["control_effort"][tv] > TV_FACTOR * ref["control_effort"][tv]:
                return False
            if rep["saturation_fraction"][rotor] > ref["saturation_fraction"][rotor] + SAT_EXTRA:
                return False
    return True


def objective(reports: Sequence[dict], reference: Sequence[dict] | None = None) -> float:
    """The score of a point from its paper_sim1 and paper_sim2 reports (``hil simulate
    --json`` with the windows of :data:`SCENARIOS` and ``failed``): the module's objective;
    with ``reference`` (the paper's law's reports), infinity outside the actuator budget."""
    if any(r.get("failed") for r in reports):
        return math.inf
    if reference is not None and not within_budget(reports, reference):
        return math.inf
    total = 0.0
    for scen, win, metric, t_yaw, t_pitch in TARGETS:
        w = reports[scen]["windows"][win]
        for axis, target in (("yaw", t_yaw), ("pitch", t_pitch)):
            v = w[axis][metric]
            if v is None or not math.isfinite(v):
                return math.inf
            total += v / target
    return total


def robust_term(plant_reports: Sequence[Sequence[dict]]) -> float:
    """The robustness part of a score: for each metric of :data:`TARGETS`, its 95th
    percentile over the tuning plants (a failed run counts as infinity) over its target,
    summed over yaw and pitch: a point that meets every target on 95 % of the plants adds at
    most 6."""
    import numpy as np

    total = 0.0
    for scen, win, metric, t_yaw, t_pitch in TARGETS:
        reps = plant_reports[scen]
        if not reps:
            continue
        for axis, target in (("yaw", t_yaw), ("pitch", t_pitch)):
            vals = []
            for r in reps:
                v = None if r.get("failed") else r["windows"][win][axis][metric]
                vals.append(math.inf if v is None or not math.isfinite(v) else v)
            with np.errstate(invalid="ignore"):  # inf - inf between two failed plants
                p95 = float(np.percentile(np.asarray(vals), 95))
            if not math.isfinite(p95):
                return math.inf
            total += p95 / target
    return total


def tuning_plants(plants_path: str, n: int, configs_dir: Path,
                  base: Sequence[str] = ()) -> list[list[tuple[str, ...]]]:
    """Per scenario of :data:`SCENARIOS`, the ``--set`` overrides of the first ``n`` plants of
    ``plants_path`` (``hil.sweep.plants``) that are feasible for it (``hil.sweep.feasibility``):
    a plant no controller can hold would only add the same infinity to every point."""
    from hil.build import load_config
    from hil.sweep.feasibility import feasible
    from hil.sweep.plants import load_plants

    plant_set = load_plants(plants_path)
    out = []
    for name, _ in SCENARIOS:
        chosen = []
        for plant in plant_set.plants:
            sets = tuple(f"{k}={v}" for k, v in plant)
            if feasible(load_config(configs_dir / name, [*base, *sets]))[0]:
                chosen.append(sets)
                if len(chosen) == n:
                    break
        out.append(chosen)
    return out


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def draw(kind: str, budget: int, seed: int) -> list[tuple[str, ...]]:
    """The global half's overrides: ``()`` (the defaults), then ``budget`` random ones."""
    space = SPACES[kind]
    rng = random.Random(f"hil tune {kind} {seed}")
    points: list[tuple[str, ...]] = [()]
    for _ in range(budget):
        sets = []
        for key, (lo, hi, axes) in space.items():
            vals = [math.exp(rng.uniform(math.log(lo), math.log(hi))) for _ in range(axes)]
            sets.append(f"controller.{key}={_text(vals)}")
        points.append(tuple(sets))
    return points


LOCAL_SIGMA = 0.35
"""Spread of the local half's draws around the best point, in natural-log units (±35 %)."""


def _parse(sets: Sequence[str]) -> dict[str, list[float]]:
    out = {}
    for o in sets:
        key, text = o.split("=", 1)
        key = key[len("controller."):]
        out[key] = [float(v) for v in text.strip("[]").split(",")]
    return out


def _values(kind: str, sets: Sequence[str]) -> dict[str, list[float]]:
    """Each gain of the kind's space at a point: its draws, or the defaults (point 0)."""
    if sets:
        return _parse(sets)
    from hil.build import load_config

    cfg = load_config(None, [f"controller.kind={kind}"])
    out = {}
    for key, (lo, hi, axes) in SPACES[kind].items():
        v = cfg[f"controller.{key}"]
        vals = [float(x) for x in (v if isinstance(v, list) else [v])][:axes]
        out[key] = [min(max(x, lo), hi) for x in vals]  # a default of 0 starts at the floor
    return out


def _text(vals: Sequence[float]) -> str:
    return _fmt(vals[0]) if len(vals) == 1 else "[" + ", ".join(map(_fmt, vals)) + "]"


def refine(kind: str, center: Sequence[str], n: int, seed: int) -> list[tuple[str, ...]]:
    """``n`` points around ``center`` (a point's overrides; ``()``: the defaults): each gain
    times ``exp(N(0, LOCAL_SIGMA))``, clipped to its range."""
    base = _values(kind, center)
    rng = random.Random(f"hil tune {kind} {seed} local")
    points = []
    for _ in range(n):
        sets = []
        for key, (lo, hi, _axes) in SPACES[kind].items():
            vals = [min(max(v * math.exp(rng.gauss(0.0, LOCAL_SIGMA)), lo), hi)
                    for v in base[key]]
            sets.append(f"controller.{key}={_text(vals)}")
        points.append(tuple(sets))
    return points


def tune(kind: str, budget: int, seed: int, executor, configs_dir: Path,
         progress=None, plants: Sequence[Sequence[tuple[str, ...]]] | None = None,
         base: Sequence[str] = ()) -> list[Candidate]:
    """Run every point of :func:`draw` on both scenarios; the candidates best first.

    Parameters
    ----------
    kind : str
        A ``controller.kind`` of :data:`SPACES`.
    budget, seed : int
        Random points and their seed.
    executor : LocalPool or DaskCluster
        Where the chunks run (``hil.sweep.executors``).
    configs_dir : Path
        Where paper_sim1.yaml and paper_sim2.yaml are.
    progress : callable, optional
        ``progress(done, total)`` after each chunk.
    plants : sequence of two sequences of overrides, optional
        Per scenario, the true plants (``truth.*`` overrides, :func:`tuning_plants`) every
        point also runs on; its score then adds :func:`robust_term`.
    base : sequence of str
        ``--set`` overrides of every run, before the point's gains (``plant.preset=MY_RIG``:
        tune on an identified rig's model); the actuator budget's reference runs with them.

    Raises
    ------
    UsageError
        A point whose config is refused (naming it), before anything runs.
    """
    n_global = budget - budget // 2
    per_point = 2 + (sum(len(p) for p in plants) if plants else 0)
    total = per_point * (budget + 1)
    done = [0]

    def step(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    total += 2
    paper = [Candidate(-1, ("controller.kind=dobc",))]  # the actuator budget's reference
    _evaluate(paper, executor, configs_dir, step, None, base=base)
    reference = paper[0].reports
    if paper[0].score == math.inf:
        from hil.errors import RunError

        raise RunError("the paper's law at its default gains fails a scenario: no actuator "
                       "budget to tune against")
    cands = [Candidate(i, (f"controller.kind={kind}", *sets))
             for i, sets in enumerate(draw(kind, n_global, seed))]
    _evaluate(cands, executor, configs_dir, step, reference, plants, base)
    best = min(cands, key=lambda c: (c.score, c.index))
    local = [Candidate(len(cands) + i, (f"controller.kind={kind}", *sets))
             for i, sets in enumerate(refine(kind, best.overrides[1:], budget // 2, seed))]
    _evaluate(local, executor, configs_dir, step, reference, plants, base)
    return sorted(cands + local, key=lambda c: (c.score, c.index))


def _evaluate(cands: list[Candidate], executor, configs_dir: Path, step,
              reference: Sequence[dict] | None, plants=None, base: Sequence[str] = ()) -> None:
    """Run every candidate on both scenarios (and on each scenario's tuning ``plants``);
    fill in its reports and score."""
    from hil.build import load_config
    from hil.errors import ConfigError, UsageError
    from hil.sweep.executors import plan

    if not cands:
        return
    per_scenario = []
    for s_i, (name, windows) in enumerate(SCENARIOS):
        path = configs_dir / name
        cfgs = []
        truths = [()] + [tuple(p) for p in (plants[s_i] if plants else ())]
        for c in cands:
            for truth in truths:
                try:
                    cfgs.append(load_config(path, [*base, *c.overrides, *truth]))
                except ConfigError as exc:  # a draw the model refuses: the space is wrong
                    raise UsageError(f"point {c.index} ({' '.join(c.overrides)}): "
                                     f"{exc}") from None
        per_scenario.append((cfgs, windows, len(truths)))
    results: list[list[list[dict]]] = []
    for cfgs, windows, width in per_scenario:
        out: list = [None] * len(cfgs)
        tasks = plan(cfgs, range(len(cfgs)), executor.workers)
        for idxs, reps in executor.run(cfgs, tasks, list(windows)):
            for i, rep in zip(idxs, reps):
                out[i] = rep
            step(len(idxs))
        results.append([out[j * width:(j + 1) * width] for j in range(len(cands))])
    for j, c in enumerate(cands):
        r1, r2 = results[0][j], results[1][j]
        c.reports = (r1[0], r2[0])
        c.score = objective(c.reports, reference)
        if plants:
            c.plant_reports = (r1[1:], r2[1:])
            c.robust = robust_term(c.plant_reports)
            c.score += c.robust


def render(kind: str, best: Candidate, default: Candidate, budget: int, seed: int,
           command: str, plants_note: str = "") -> str:
    """The winner as a config layer (YAML), with how it was found in its header."""
    lines = [f"# Tuned gains of controller.kind {kind}: hil tune (hil/sweep/tune.py).",
             f"# Written by: {command}",
             f"# Budget: the defaults and {budget} points (seed {seed}; half global, half "
             "around the best of those), each on paper_sim1 and paper_sim2,",
             "# nominal plant. Objective (lower is better; every target met scores <= 6):",
             "#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE "
             "[20,60)/(1.0 yaw, 1.5 pitch) deg,",
             "#   summed over yaw and pitch; a failed run scores infinity, and so does a "
             "command over the actuator budget",
             f"#   (total variation <= {TV_FACTOR:g}x, saturation <= +{100 * SAT_EXTRA:g} "
             "points of the paper's law at its gains, per rotor and scenario).",
             *([f"# {plants_note}"] if plants_note else []),
             f"# Score of the defaults: {default.score:.4g}; of these gains: {best.score:.4g} "
             f"(point {best.index}).",
             "controller:", f"  kind: {kind}"]
    nested: dict[str, list[str]] = {}
    for o in best.overrides[1:]:
        key, value = o.split("=", 1)
        key = key[len("controller."):]
        if "." in key:
            section, name = key.split(".", 1)
            nested.setdefault(section, []).append(f"    {name}: {value}")
        else:
            lines.append(f"  {key}: {value}")
    for section, entries in nested.items():
        lines.append(f"  {section}:")
        lines += entries
    return "\n".join(lines) + "\n"


def tuned_overrides(kind: str, folder: Path | None = None) -> list[str]:
    """The ``--set`` strings of ``configs/tuned/KIND.yaml`` (or of ``folder/KIND.yaml``): the
    config layer :func:`render` writes, its ``controller`` keys other than ``kind``; ``[]``
    when there is none. ``hil compare --gains tuned|robust`` applies them."""
    import yaml

    from hil.config import configs_dir

    path = (folder or configs_dir() / "tuned") / f"{kind}.yaml"
    if not path.is_file():
        return []
    layer = yaml.safe_load(path.read_text()) or {}
    out = []

    def walk(node: dict, prefix: str) -> None:
        for k, v in node.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            elif f"{prefix}{k}" != "controller.kind":
                text = "[" + ", ".join(map(repr, v)) + "]" if isinstance(v, list) else repr(v)
                out.append(f"{prefix}{k}={text}")

    walk(layer, "")
    return out
