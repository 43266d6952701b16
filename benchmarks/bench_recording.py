"""Recording benchmarks: bytes per tick on disk, µs per tick added to the loop, read speed.

The "realistic tick" is three per-tick topics, 61 fields, as a closed-loop TRMS run logs them:

* ``/trms/measurement`` - raw encoder counts, ADC counts and their float64 SI values;
* ``/trms/command`` - the float64 rotor voltages (before and after saturation), references;
* ``/trms/controller`` - 31 float32 controller internals (estimates, filter states, errors).

Signals are slowly varying sinusoids plus small noise; encoder counts are quantised, so their SI
values repeat between ticks like real ones, while commands and controller internals carry the
noise of the measurements they are computed from (their low mantissa bits are random, which is
what makes float data hard to compress).
"""

from __future__ import annotations

import gc
import math
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hil.recording import Recorder, open_recording

ENCODER_RAD_PER_COUNT = 2 * math.pi / 4096
TACHO_RAD_S_PER_COUNT = 0.05
CURRENT_A_PER_COUNT = 1e-3

REALISTIC_TOPICS: dict[str, list[tuple[str, str]]] = {
    "/trms/measurement": [
        ("tick", "uint32"),
        ("enc_yaw", "int32"),
        ("enc_pitch", "int32"),
        ("yaw_rad", "float64"),
        ("pitch_rad", "float64"),
        ("yaw_rate_rad_s", "float64"),
        ("pitch_rate_rad_s", "float64"),
        ("main_tacho", "int16"),
        ("tail_tacho", "int16"),
        ("main_rotor_rad_s", "float64"),
        ("tail_rotor_rad_s", "float64"),
        ("main_current_raw", "int16"),
        ("tail_current_raw", "int16"),
        ("main_current_a", "float64"),
        ("tail_current_a", "float64"),
        ("status", "uint8"),
        ("fault", "bool"),
        ("limit_switch", "bool"),
        ("read_us", "uint32"),
    ],
    "/trms/command": [
        ("u_main_v", "float64"),
        ("u_tail_v", "float64"),
        ("u_main_sat_v", "float64"),
        ("u_tail_sat_v", "float64"),
        ("yaw_ref_rad", "float64"),
        ("pitch_ref_rad", "float64"),
        ("yaw_ref_rate_rad_s", "float64"),
        ("pitch_ref_rate_rad_s", "float64"),
        ("main_saturated", "bool"),
        ("tail_saturated", "bool"),
        ("mode", "uint8"),
    ],
    "/trms/controller": [(f"internal_{i:02d}", "float32") for i in range(31)],
}

TICK_NS = 1_000_000  # 1 kHz
BLOCK = 1000  # ticks generated at once


def _yaw(t: np.ndarray) -> np.ndarray:
    """Yaw angle [rad] of the synthetic run at times ``t`` [s]."""
    return 0.8 * np.sin(2 * np.pi * 0.05 * t) + 0.1 * np.sin(2 * np.pi * 0.3 * t)


def _pitch(t: np.ndarray) -> np.ndarray:
    """Pitch angle [rad] of the synthetic run at times ``t`` [s]."""
    return 0.3 * np.sin(2 * np.pi * 0.07 * t + 1) + 0.05 * np.sin(2 * np.pi * 0.4 * t)


Tick = tuple[int, tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]


def realistic_ticks(n: int, seed: int = 0, start_ns: int = 0) -> Iterator[Tick]:
    """``(log_time_ns, measurement, command, controller)`` value tuples of ``n`` ticks."""
    rng = np.random.default_rng(seed)
    freqs = 0.05 + 0.01 * np.arange(31)
    for first in range(0, n, BLOCK):
        count = min(BLOCK, n - first)
        i = np.arange(first, first + count)
        t = i * 1e-3
        enc_yaw = np.round(_yaw(t) / ENCODER_RAD_PER_COUNT)
        enc_pitch = np.round(_pitch(t) / ENCODER_RAD_PER_COUNT)
        # Finite differences of the quantised angles: steps of whole counts per tick.
        yaw_rate = (enc_yaw - np.round(_yaw(t - 1e-3) / ENCODER_RAD_PER_COUNT)) * (
            ENCODER_RAD_PER_COUNT / 1e-3
        )
        pitch_rate = (enc_pitch - np.round(_pitch(t - 1e-3) / ENCODER_RAD_PER_COUNT)) * (
            ENCODER_RAD_PER_COUNT / 1e-3
        )
        main_tacho = np.round(
            2000 + 300 * np.sin(2 * np.pi * 0.1 * t) + 3 * rng.standard_normal(count)
        )
        tail_tacho = np.round(
            1500 + 200 * np.sin(2 * np.pi * 0.13 * t) + 3 * rng.standard_normal(count)
        )
        main_cur = np.round(
            800 + 100 * np.sin(2 * np.pi * 0.1 * t) + 2 * rng.standard_normal(count)
        )
        tail_cur = np.round(
            600 + 80 * np.sin(2 * np.pi * 0.13 * t) + 2 * rng.standard_normal(count)
        )
        read_us = rng.integers(150, 260, count)
        u_main = 1.5 * np.sin(2 * np.pi * 0.1 * t) + 0.05 * rng.standard_normal(count)
        u_tail = 1.0 * np.sin(2 * np.pi * 0.13 * t) + 0.05 * rng.standard_normal(count)
        yaw_ref = 0.8 * np.sin(2 * np.pi * 0.05 * t)
        pitch_ref = 0.3 * np.sin(2 * np.pi * 0.07 * t + 1)
        yaw_ref_rate = 0.8 * 2 * np.pi * 0.05 * np.cos(2 * np.pi * 0.05 * t)
        pitch_ref_rate = 0.3 * 2 * np.pi * 0.07 * np.cos(2 * np.pi * 0.07 * t + 1)
        internals = (
            0.5 * np.sin(2 * np.pi * freqs[:, None] * t + np.arange(31)[:, None])
            + 1e-3 * rng.standard_normal((31, count))
        ).astype(np.float32)
        measurement = zip(
            i.tolist(),
            enc_yaw.astype(int).tolist(),
            enc_pitch.astype(int).tolist(),
            (enc_yaw * ENCODER_RAD_PER_COUNT).tolist(),
            (enc_pitch * ENCODER_RAD_PER_COUNT).tolist(),
            yaw_rate.tolist(),
            pitch_rate.tolist(),
            main_tacho.astype(int).tolist(),
            tail_tacho.astype(int).tolist(),
            (main_tacho * TACHO_RAD_S_PER_COUNT).tolist(),
            (tail_tacho * TACHO_RAD_S_PER_COUNT).tolist(),
            main_cur.astype(int).tolist(),
            tail_cur.astype(int).tolist(),
            (main_cur * CURRENT_A_PER_COUNT).tolist(),
            (tail_cur * CURRENT_A_PER_COUNT).tolist(),
            [1] * count,
            [False] * count,
            [False] * count,
            read_us.tolist(),
            strict=True,
        )
        command = zip(
            u_main.tolist(),
            u_tail.tolist(),
            np.clip(u_main, -2.4, 2.4).tolist(),
            np.clip(u_tail, -2.4, 2.4).tolist(),
            yaw_ref.tolist(),
            pitch_ref.tolist(),
            yaw_ref_rate.tolist(),
            pitch_ref_rate.tolist(),
            (np.abs(u_main) > 2.4).tolist(),
            (np.abs(u_tail) > 2.4).tolist(),
            [2] * count,
            strict=True,
        )
        controller = zip(*internals.tolist(), strict=True)
        times = (start_ns + i * TICK_NS).tolist()
        yield from zip(times, measurement, command, controller, strict=True)


def _record(path: Path, n: int, paced: bool) -> np.ndarray:
    """Record ``n`` realistic ticks; per-tick ns spent in the three log calls."""
    spent = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    # Unpaced, the loop outruns the writer: a ring that holds all n ticks keeps every one.
    ring = 16 * 1024 * 1024 if paced else 512 * n
    with Recorder.open(
        path, REALISTIC_TOPICS, {"bench": {"ticks": str(n)}}, ring_bytes=ring
    ) as rec:
        log = rec.log
        meas, cmd, ctrl = (rec.topic(name) for name in REALISTIC_TOPICS)
        gc.collect()
        gc.freeze()
        deadline = clock() + TICK_NS
        for k, (t, m, c, x) in enumerate(realistic_ticks(n, start_ns=time.time_ns())):
            if paced:  # sleep until 200 µs before the deadline, then spin, as the loop does
                remaining = deadline - clock()
                if remaining > 200_000:
                    time.sleep((remaining - 200_000) * 1e-9)
                while clock() < deadline:
                    pass
                deadline += TICK_NS
            t0 = clock()
            log(meas, t, m)
            log(cmd, t, c)
            log(ctrl, t, x)
            spent[k] = clock() - t0
        gc.unfreeze()
        if rec.dropped:
            raise RuntimeError(f"{rec.dropped} messages dropped: the figures would be wrong")
    return spent


def record_bytes_per_tick(n: int = 60_000) -> float:
    """Bytes per tick on disk: the whole file (summary, indexes, metadata) over ``n`` ticks.

    Logged as fast as possible: the writer cuts chunks by log time too, so the chunks are the
    ones a real-time run gets.
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        _record(path, n, paced=False)
        return round(path.stat().st_size / n, 1)


def _percentiles_us(spent_ns: np.ndarray) -> dict[str, float]:
    spent = spent_ns / 1000
    return {
        "median": round(float(np.median(spent)), 2),
        "p99": round(float(np.percentile(spent, 99)), 2),
        "p999": round(float(np.percentile(spent, 99.9)), 2),
    }


def record_us_per_tick(n: int = 20_000) -> dict[str, float]:
    """µs added per tick by the three log calls, in a loop paced at 1 kHz for ``n`` ticks.

    Measured at the call site, hand-offs to the writer included (they happen inside log()).
    The loop sleeps between ticks, as the real one does, so caches are cold at each tick.
    """
    with tempfile.TemporaryDirectory() as tmp:
        return _percentiles_us(_record(Path(tmp) / "bench.mcap", n, paced=True))


def record_us_per_tick_unpaced(n: int = 60_000) -> dict[str, float]:
    """The same as ``record_us_per_tick`` with ticks back to back (hot caches): the code's cost."""
    with tempfile.TemporaryDirectory() as tmp:
        return _percentiles_us(_record(Path(tmp) / "bench.mcap", n, paced=False))


def record_read_s(n: int = 60_000) -> dict[str, Any]:
    """Seconds to open a ``n``-tick recording and decode every topic into columns (median of 3)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        _record(path, n, paced=False)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            recording = open_recording(path)
            for topic in REALISTIC_TOPICS:
                recording.columns(topic)
            times.append(time.perf_counter() - t0)
        return {"seconds": round(float(np.median(times)), 3), "ticks": n}


BENCHMARKS = {
    "record_bytes_per_tick": record_bytes_per_tick,
    "record_us_per_tick": record_us_per_tick,
    "record_us_per_tick_unpaced": record_us_per_tick_unpaced,
    "record_read_s": record_read_s,
}
