"""Machine probes: what this computer does to a loop's timing, apart from the loop's code.

Run them next to the runtime benchmarks: on a shared VM, their figures move by 2× within
minutes, and a real-time dry run's missed ticks follow them.

- ``wake_latency_us``: a process at SCHED_FIFO (where allowed) sleeps in ``select`` to 300 µs
  before each 1 ms deadline, 3000 times: how late it wakes (p50/p99/p99.9, µs), without and
  with the CPU latency request the loop holds (``runtime.cpu_latency_us = 0``; ``null`` where
  the OS refuses it).
- ``cpu_gaps``: a thread spinning on ``monotonic_ns`` for 10 s, without and with the request:
  the gaps of more than 1 ms between two readings (its virtual CPU was not run: the
  hypervisor's preemption and CPU quota), their count and their total (ms).
"""

from __future__ import annotations

import select
import time

import numpy as np

from hil.runtime.rt import realtime, set_timer_slack_ns

PERIOD_S = 0.001
MARGIN_S = 0.0003


def wake_lateness(n: int = 3000) -> dict:
    set_timer_slack_ns(1)
    late = np.empty(n)
    t0 = time.perf_counter() + 0.01
    for k in range(n):
        target = t0 + k * PERIOD_S - MARGIN_S
        wait = target - time.perf_counter()
        if wait > 0:
            select.select([], [], [], wait)
        late[k] = (time.perf_counter() - target) * 1e6
        while time.perf_counter() < target + MARGIN_S:  # the loop's poll to the deadline
            pass
    return {f"p{q:g}": round(float(np.percentile(late, q)), 1) for q in (50, 99, 99.9)}


def spin_gaps(seconds: float = 10.0, threshold_ns: int = 1_000_000) -> dict:
    clock = time.monotonic_ns
    end = clock() + int(seconds * 1e9)
    last = clock()
    gaps = []
    while last < end:
        t = clock()
        if t - last > threshold_ns:
            gaps.append(t - last)
        last = t
    return {"gaps_over_1ms": len(gaps), "total_ms": round(sum(gaps) / 1e6, 1)}


def _both(probe, priority: int) -> dict:
    out = {}
    for label, latency in (("no_request", None), ("request_0us", 0)):
        with realtime(priority, lock_memory=False, cpu_latency_us=latency) as what:
            out[f"{label}_scheduling"] = str(what)
            refused = latency is not None and what.cpu_latency_us is None
            out[label] = None if refused else probe()  # refused (not root): nothing to measure
    return out


def wake_latency_us() -> dict:
    return _both(wake_lateness, 50)


def cpu_gaps() -> dict:
    # The normal scheduler: a SCHED_FIFO thread spinning for 10 s would be throttled by the
    # kernel's real-time bandwidth limit (50 ms of each second), which is not what we measure.
    return _both(spin_gaps, 0)


BENCHMARKS = {
    "wake_latency_us": wake_latency_us,
    "cpu_gaps": cpu_gaps,
}
