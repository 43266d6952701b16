"""Recording benchmarks, on the project's own runs of paper_sim1 (60 s at 1 kHz).

- ``record_bytes_per_tick``: file size over ticks of a ``hil simulate`` and of a
  ``hil dry-run --fast`` recording (the whole file: summary, indexes, metadata, attachment);
  the value is the larger of the two.
- ``record_us_per_tick``: what recording adds to a tick, measured at the call site of
  ``TickLogger.log`` (two ``pack_into`` calls into shared memory, and the hand-off to the
  writer process every 50 ms), in a real-time loop: a free-run in-process emulator paced by
  the wall clock, 20 s. Median, p99, p99.9 (µs).
- ``record_us_per_tick_unpaced``: the same call in ``hil simulate``'s loop, ticks back to back
  (hot caches): the code's own cost.
- ``record_read_s``: seconds to open a 60 s recording and decode both per-tick topics.
- ``record_writer_cpu_us_per_tick``: CPU time (user + sys) of the writer process, from its
  start to its exit, over ticks, for a 60 000-tick recording of both per-tick topics opened as
  the runtime opens it (``open_run_recording``). The values are those of a ``simulate`` run of
  paper_sim1, captured once and then logged back to back at 1 ms log-time spacing. Median of 3;
  ``no_ticks_cpu_s`` is the CPU time of a writer that records no tick (start-up, finalising).
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.build import load_config
from hil.recording import open_recording
from hil.runtime.backends import open_backend
from hil.runtime.runner import Runner
from hil.simulate import simulate
from hil.tick_topics import SAMPLE as TOPICS_SAMPLE
from hil.tick_topics import TOPICS, TickLogger, open_run_recording

CONFIG = "configs/paper_sim1.yaml"


def _percentiles_us(spent_ns) -> dict[str, float]:
    spent = np.asarray(spent_ns) / 1000
    return {"median": round(float(np.median(spent)), 2),
            "p99": round(float(np.percentile(spent, 99)), 2),
            "p999": round(float(np.percentile(spent, 99.9)), 2)}


def record_bytes_per_tick() -> dict:
    sizes = {}
    with tempfile.TemporaryDirectory() as d:
        for name, args in (("simulate", ["simulate", CONFIG]),
                           ("dry_run_fast", ["dry-run", CONFIG, "--fast"])):
            path = Path(d) / f"{name}.mcap"
            subprocess.run([sys.executable, "-m", "hil", *args, "-o", str(path), "--json"],
                           check=True, capture_output=True, timeout=600)
            with open_recording(path) as rec:
                ticks = rec.topics["/trms/sample"].message_count
            sizes[name] = round(path.stat().st_size / ticks, 1)
    return {"value": max(sizes.values()), **sizes}


def timed_hook_run(cfg, rec) -> list[int]:
    """Run ``cfg`` against the in-process free-running emulator, recording to ``rec``; the
    ns the recording hook took at each tick. Raises ``RuntimeError`` if the run failed."""
    spent: list[int] = []
    clock = time.perf_counter_ns
    hook = TickLogger(rec, time.time_ns(), round(cfg.sample_time_s * 1e9)).runner_hook(clock())

    def on_tick(*args):
        t0 = clock()
        hook(*args)
        spent.append(clock() - t0)

    backend = open_backend("inproc://emulator?mode=free-run", cfg)
    try:
        res = Runner(cfg, backend.transport, on_tick=on_tick).run()
    finally:
        backend.close()
    if res.failure is not None:
        raise RuntimeError(f"the benchmark run failed: {res.failure}")
    return spent


def record_us_per_tick() -> dict:
    cfg = load_config(CONFIG, ["scenario.duration_s=20"])
    with tempfile.TemporaryDirectory() as d:
        rec, _ = open_run_recording(cfg, "bench", "inproc free-run", Path(d) / "rt.mcap")
        try:
            spent = timed_hook_run(cfg, rec)
        finally:
            rec.close()
    return {**_percentiles_us(spent), "ticks": len(spent)}


def record_us_per_tick_unpaced() -> dict:
    cfg = load_config(CONFIG)
    spent: list[int] = []
    with tempfile.TemporaryDirectory() as d:
        rec, _ = open_run_recording(cfg, "bench", "inproc", Path(d) / "sim.mcap")
        logger = TickLogger(rec, time.time_ns(), round(cfg.sample_time_s * 1e9))
        clock = time.perf_counter_ns

        def on_tick(k, pipe, counts, mv_eff, plant):
            t0 = clock()
            logger.log(k, pipe, (*counts, *mv_eff), k * 1000, k & 0xFFFF, 2)
            spent.append(clock() - t0)

        try:
            simulate(cfg, on_tick)
        finally:
            rec.close()
    return {**_percentiles_us(spent), "ticks": len(spent)}


def record_read_s() -> dict:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "sim.mcap"
        subprocess.run([sys.executable, "-m", "hil", "simulate", CONFIG, "-o", str(path),
                        "--json"], check=True, capture_output=True, timeout=600)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            with open_recording(path) as rec:
                for topic in TOPICS:
                    rec.columns(topic)
            times.append(time.perf_counter() - t0)
    return {"seconds": round(float(np.median(times)), 3), "ticks": 60_000}


def _captured_ticks() -> tuple[object, list[tuple[str, int, tuple]]]:
    """The config and every ``log`` call (topic, log time, values) of a simulate run."""
    cfg = load_config(CONFIG)
    calls: list[tuple[str, int, tuple]] = []

    class Capture:
        def topic(self, name):
            return name

        def log(self, topic, log_time_ns, values):
            calls.append((topic, log_time_ns, values))

        def storage_failure(self):  # a capture in memory never fills a disk
            return None

    logger = TickLogger(Capture(), time.time_ns(), round(cfg.sample_time_s * 1e9))
    simulate(cfg, lambda k, pipe, counts, mv_eff, plant: logger.log(
        k, pipe, (*counts, *mv_eff), k * 1000, k & 0xFFFF, 2))
    return cfg, calls


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def record_writer_cpu_us_per_tick() -> dict:
    cfg, calls = _captured_ticks()
    ticks = sum(1 for topic, _, _ in calls if topic == TOPICS_SAMPLE)
    runs = []
    with tempfile.TemporaryDirectory() as d:
        for n in range(3):
            rec, _ = open_run_recording(cfg, "bench", "inproc", Path(d) / f"w{n}.mcap")
            # The writer is still running here, so RUSAGE_CHILDREN (reaped children only) does
            # not hold it yet; after close() it holds it, start-up included, and nothing else.
            before = _children_cpu_s()
            topics = {name: rec.topic(name) for name in TOPICS}
            log = rec.log
            try:
                for topic, log_time_ns, values in calls:
                    log(topics[topic], log_time_ns, values)
            finally:
                rec.close()
            runs.append((_children_cpu_s() - before) / ticks * 1e6)
        # The part of it that does not depend on the ticks: a writer that records none.
        rec, _ = open_run_recording(cfg, "bench", "inproc", Path(d) / "empty.mcap")
        before = _children_cpu_s()
        rec.close()
        start_s = _children_cpu_s() - before
    return {"value": round(float(np.median(runs)), 2), "runs": [round(r, 2) for r in runs],
            "ticks": ticks, "no_ticks_cpu_s": round(start_s, 3)}


BENCHMARKS = {
    "record_bytes_per_tick": record_bytes_per_tick,
    "record_us_per_tick": record_us_per_tick,
    "record_us_per_tick_unpaced": record_us_per_tick_unpaced,
    "record_read_s": record_read_s,
    "record_writer_cpu_us_per_tick": record_writer_cpu_us_per_tick,
}
