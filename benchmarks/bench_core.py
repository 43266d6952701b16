"""Core benchmarks: the TRMS controller tick (controller + estimator) and in-process
simulation speed.

- ``controller_step_us``: per-tick cost of ``ControlPipeline.tick`` — the
  estimator update, the reference, the controller and the mV quantisation — on the recorded
  samples of a paper_sim1 run, so every branch sees realistic values. Median and p99 over
  20 000 ticks, each timed alone with ``perf_counter_ns``.
- ``simulate_realtime_factor``: simulated seconds per wall-clock second for paper_sim1 (60 s
  at 1 kHz), median of 3 runs.
- ``controller_kinds_step_us``: the same pipeline tick for every ``controller.kind`` (its tuned
  gains, ``configs/tuned/``), each on its own recorded samples, measured in one run so the
  kinds compare as ratios on a noisy machine.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from hil.build import load_config
from hil.pipeline import ControlPipeline
from hil.simulate import simulate


def controller_step_us(overrides: tuple[str, ...] = ()) -> dict:
    cfg = load_config("configs/paper_sim1.yaml", ["scenario.duration_s=20", *overrides])
    samples = []
    simulate(cfg, on_tick=lambda k, pipe, counts, mv_eff, plant: samples.append((counts, mv_eff)))
    pipe = ControlPipeline(cfg)
    times = np.empty(len(samples))
    clock = time.perf_counter_ns
    for k, (counts, mv_eff) in enumerate(samples):
        t0 = clock()
        pipe.tick(k, counts, mv_eff)
        times[k] = clock() - t0
    us = times[1000:] / 1000.0  # skip the start-up transient of the caches
    return {"median": round(float(np.median(us)), 2), "p99": round(float(np.percentile(us, 99)), 2),
            "ticks": int(us.size)}


def simulate_realtime_factor() -> float:
    cfg = load_config("configs/paper_sim1.yaml")
    factors = []
    for _ in range(3):
        t0 = time.perf_counter()
        simulate(cfg)
        factors.append(cfg["scenario.duration_s"] / (time.perf_counter() - t0))
    return round(statistics.median(factors), 1)


def controller_kinds_step_us() -> dict:
    from hil.config.schema import KINDS
    from hil.sweep.tune import tuned_overrides

    return {kind: controller_step_us((*tuned_overrides(kind), f"controller.kind={kind}"))
            for kind in KINDS}


BENCHMARKS = {
    "controller_step_us": controller_step_us,
    "controller_kinds_step_us": controller_kinds_step_us,
    "simulate_realtime_factor": simulate_realtime_factor,
}
