"""Identification trials against a hidden plant: the acceptance check of ``hil identify``.

A trial draws a seeded perturbation of the preset (every parameter of :data:`DEFAULT_FIT`
times its own factor, uniform in ``1 ± spread``; a draw whose thrust maps violate the
preset check or on which an experiment is infeasible is drawn again), records the
identification experiments (``configs/identify_*.yaml``) against it as a simulated rig
(``truth.*``, which identification never reads), fits, and compares: each parameter's error,
and the held-out simulation error of the fit against that of the true parameters.
``hil simulate`` and ``hil dry-run`` record the same samples for the same config and seed
(tests/test_determinism.py), so an in-process trial stands for a dry run.

    python -m benchmarks identify_recovery     # 10 seeds

A harness, not part of the package: it records through the command line (``hil simulate``),
as a lab would. tests/test_identify.py runs one trial; benchmarks/bench_identify.py ten.
"""

from __future__ import annotations

import contextlib
import io
import math
import random
from collections.abc import Sequence
from pathlib import Path

from hil import build
from hil.config import configs_dir
from hil.errors import ConfigError
from hil.identify.params import DEFAULT_FIT, fit_keys, get, with_values

__all__ = ["EXPERIMENTS", "perturbation", "record", "trial"]

EXPERIMENTS = ("identify_pitch.yaml", "identify_yaw.yaml", "identify_rotors.yaml")
"""The identification experiments, in the order a lab runs them."""


def _config(name: str) -> str:
    return str(configs_dir() / name)


def perturbation(seed: int, spread: float = 0.30, keys: Sequence[str] = DEFAULT_FIT,
                 experiments: Sequence[str] = EXPERIMENTS) -> dict[str, float]:
    """``{truth key: value}``: a hidden plant around the experiments' preset."""
    from hil.sweep.feasibility import feasible

    cfg = build.load_config(_config(experiments[0]))
    base = build.plant_params(cfg)
    fk = fit_keys(keys, base)
    rng = random.Random(seed)
    s_min, lim = cfg["plant.rotor_slope_min_n_per_v"], cfg["plant.input_limit_v"]
    for _ in range(1000):
        values = [get(base, k) * rng.uniform(1.0 - spread, 1.0 + spread) for k in fk]
        p = with_values(base, fk, values)
        if any(getattr(p, w).first_slope_below(s_min, lim) is not None
               for w in ("tail", "main")):
            continue
        overrides = {f"truth.{k.key}": v for k, v in zip(fk, values)}
        sets = [f"{k}={v!r}" for k, v in overrides.items()]
        try:
            if all(feasible(build.load_config(_config(e), sets))[0] for e in experiments):
                return overrides
        except ConfigError:
            continue
    raise RuntimeError(f"seed {seed}: no admissible perturbation in 1000 draws")


def record(overrides: dict[str, float], folder: Path,
           experiments: Sequence[str] = EXPERIMENTS, extra: Sequence[str] = ()) -> list[str]:
    """Record each experiment with ``hil simulate`` against the hidden plant ``overrides``
    into ``folder``; returns the paths. Raises ``RuntimeError`` if a run fails."""
    from hil.cli import main

    paths = []
    for e in experiments:
        out = folder / (Path(e).stem + ".mcap")
        argv = ["simulate", _config(e), "-o", str(out)]
        for k, v in overrides.items():
            argv += ["--set", f"{k}={v!r}"]
        for s in extra:
            argv += ["--set", s]
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            code = main(argv)
        if code != 0:
            raise RuntimeError(f"hil simulate {e} failed ({code}): {buf.getvalue()[-500:]}")
        paths.append(str(out))
    return paths


def trial(seed: int, folder: Path, spread: float = 0.30) -> dict:
    """One trial: ``{"seed", "errors_percent": {key: %}, "not_fitted": [...],
    "heldout_ratio": (yaw, pitch), "heldout_deg": ..., "true_heldout_deg": ..., "seconds"}``."""
    import time

    from hil.identify.data import load_experiment
    from hil.identify.fit import FitOptions, fit, validate

    truth = perturbation(seed, spread)
    paths = record(truth, folder)
    exps = [load_experiment(p) for p in paths]
    start = exps[0].model
    keys = fit_keys(DEFAULT_FIT, start)
    t0 = time.perf_counter()
    res = fit(exps, keys, start, FitOptions())
    seconds = time.perf_counter() - t0
    true_p = with_values(start, keys, [truth[f"truth.{k.key}"] for k in keys])
    errors = {r.key: 100.0 * (r.value / truth[f"truth.{r.key}"] - 1.0)
              for r in res.parameters if r.fitted}
    v = res.validation
    vt = validate(exps, res.held_out, true_p, FitOptions().step)
    return {
        "seed": seed, "errors_percent": errors,
        "not_fitted": [r.key for r in res.parameters if not r.fitted],
        "heldout_deg": [math.degrees(v.rms[0]), math.degrees(v.rms[1])],
        "true_heldout_deg": [math.degrees(vt.rms[0]), math.degrees(vt.rms[1])],
        "heldout_ratio": [v.rms[0] / vt.rms[0], v.rms[1] / vt.rms[1]],
        "heldout_tacho_ratio": [v.rms[2] / vt.rms[2], v.rms[3] / vt.rms[3]],
        "fit_rms": res.fit_rms, "evaluations": res.evaluations, "seconds": seconds,
    }
