"""Sweeps at scale: the batch simulator (``hil.batch``) on paper_sim1 points.

The points are a random sweep of paper_sim1 (60 s at 1 kHz, realistic sensing, the stuck-
sensor monitor on): the command-filter cut-off ``gamma`` in [5, 40] rad/s, the observer gain
``mu`` in [5, 80] 1/s, the estimator's bandwidth in [3, 8] rad/s and a seed per point, drawn
from a fixed generator. The configs are loaded before the clock starts (``load_s`` says what
that took); a point that crosses a limit stops there, as in ``hil simulate`` (``failed``).

- ``sweep_runs_per_min``: 1000 such points in one batch, run to the end in this process;
  points per minute of wall-clock time, median of 3 runs (and per minute of this process's
  CPU time, which the other work on the machine disturbs less).
- ``batch_speedup``: in the same run, one scalar ``hil.simulate.simulate`` per point for the
  first 12 of those points, against the batch's time per point.
- ``batch_mib_per_1000``: what a batch of 1000 points holds, in MiB: the peak of the memory
  traced by ``tracemalloc`` (numpy's arrays included) while ``simulate_batch`` runs, above what
  was held before, with the default metrics and with ``exact_metrics``. Runs of 3 s and 12 s
  hold the same: memory does not grow with the duration.
- ``batch_runs_per_min_by_size``: the same rate for batches of 64 to 4000 points, to choose
  the size of a sweep's chunks: runs of 10 s, their ticks' time scaled to 60 s plus the
  batch's setup (timed on its own), median of 3.
"""

from __future__ import annotations

import functools
import os
import statistics
import time
import tracemalloc

import numpy as np

from hil.batch.run import _Batch, simulate_batch
from hil.build import load_config
from hil.config import Config
from hil.errors import RunError
from hil.report import RunMetrics
from hil.simulate import simulate

CONFIG = "configs/paper_sim1.yaml"
POINTS = 1000
REPEATS = 3
SCALAR_POINTS = 12
WINDOWS = [(50.0, 60.0)]


def sweep_points(n: int, duration_s: float | None = None, seed: int = 14) -> list[Config]:
    """``n`` random paper_sim1 points (gains, bandwidth, seed), as the module docstring says."""
    rng = np.random.default_rng(seed)
    extra = [] if duration_s is None else [f"scenario.duration_s={duration_s:g}"]
    return [load_config(CONFIG, [*extra, f"controller.gamma={rng.uniform(5, 40):.4g}",
                                 f"controller.mu={rng.uniform(5, 80):.4g}",
                                 f"estimator.bandwidth_rad_s={rng.uniform(3, 8):.4g}",
                                 f"scenario.seed={i + 1}"])
            for i in range(n)]


def _timed_batch(cfgs: list[Config]) -> tuple[float, float, list[dict]]:
    c0, w0 = time.process_time(), time.perf_counter()
    results = simulate_batch(cfgs, WINDOWS)
    return time.perf_counter() - w0, time.process_time() - c0, results


@functools.cache
def _sweep() -> dict:
    """The 1000-point runs and the scalar sample, once for both benchmarks that use them."""
    t0 = time.perf_counter()
    cfgs = sweep_points(POINTS)
    load_s = time.perf_counter() - t0
    runs = [_timed_batch(cfgs) for _ in range(REPEATS)]
    results = runs[0][2]
    scalar_s = []
    for cfg in cfgs[:SCALAR_POINTS]:
        metrics = RunMetrics(cfg["scenario.rate_hz"], WINDOWS, cfg["plant.input_limit_v"])
        w0 = time.perf_counter()
        try:
            simulate(cfg, metrics=metrics)
        except RunError:
            pass
        scalar_s.append(time.perf_counter() - w0)
    return {"load_s": load_s, "wall_s": [r[0] for r in runs], "cpu_s": [r[1] for r in runs],
            "failed": sum(r["failed"] is not None for r in results),
            "ticks": sum(r["ticks"] for r in results), "scalar_s": scalar_s}


def sweep_runs_per_min() -> dict:
    s = _sweep()
    wall, cpu = statistics.median(s["wall_s"]), statistics.median(s["cpu_s"])
    return {"runs_per_min": round(POINTS * 60.0 / wall), "runs_per_cpu_min": round(
        POINTS * 60.0 / cpu), "points": POINTS, "wall_s": [round(w, 1) for w in s["wall_s"]],
        "cpu_s": [round(c, 1) for c in s["cpu_s"]], "failed": s["failed"],
        "ticks": s["ticks"], "load_s": round(s["load_s"], 1),
        "loadavg_1min": round(os.getloadavg()[0], 2)}


def batch_speedup() -> dict:
    s = _sweep()
    scalar = statistics.median(s["scalar_s"])
    batch = statistics.median(s["wall_s"]) / POINTS
    return {"speedup": round(scalar / batch, 1), "scalar_s_per_point": round(scalar, 3),
            "batch_s_per_point": round(batch, 4), "scalar_points": len(s["scalar_s"])}


def _held_mib(cfgs: list[Config], exact: bool) -> float:
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    simulate_batch(cfgs, WINDOWS, exact_metrics=exact)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return (peak - base) / 2**20


def batch_mib_per_1000() -> dict:
    out = {}
    for duration in (3.0, 12.0):
        cfgs = sweep_points(1000, duration)
        out[f"{duration:g}s"] = round(_held_mib(cfgs, False), 1)
        out[f"{duration:g}s_exact_metrics"] = round(_held_mib(cfgs, True), 1)
    return {"mib": out["12s"], "by_run": out, "method": "tracemalloc peak above the start"}


def batch_runs_per_min_by_size() -> dict:
    out = {}
    for n in (64, 256, 1000, 4000):
        cfgs = sweep_points(n, 10.0)
        estimates = []
        for _ in range(3):
            w0 = time.perf_counter()
            _Batch(cfgs, WINDOWS, False)
            setup = time.perf_counter() - w0
            wall = _timed_batch(cfgs)[0]
            estimates.append(setup + 6.0 * (wall - setup))
        out[str(n)] = round(n * 60.0 / statistics.median(estimates))
    return out


BENCHMARKS = {
    "sweep_runs_per_min": sweep_runs_per_min,
    "batch_speedup": batch_speedup,
    "batch_mib_per_1000": batch_mib_per_1000,
    "batch_runs_per_min_by_size": batch_runs_per_min_by_size,
}
