"""Benchmarks of the bridge firmware in C (``firmware/``): its work per tick, and round trips
through a pty against its host build next to the Python emulator's.

- ``firmware_tick_us``: ``firmware/build/bench_tick`` (``make -C firmware bench-tick``, the core
  built as the host build builds it): a free-running, armed device on an injected clock; per
  tick it receives the COMMAND answering the last SAMPLE (deframe, CRC, decode, checks, the
  watchdog fed) and runs the tick boundary (the watchdog checked, the clamp, the readings, the
  SAMPLE built, framed and queued). ``{"median", "p99"}`` of 10^5 ticks each timed on its own
  (one clock read included: ``clock``), ``mean`` over a whole run without per-tick clock reads.
  Target: median <= 2 µs.
- ``firmware_pty_roundtrips_per_s``: SAMPLE -> COMMAND -> next SAMPLE round trips per second
  through a pty against a lockstep device, ``trms-bridge-host --lockstep --plant integrator``
  (``"c"``) and ``hil emulate --lockstep --plant integrator`` (``"python"``), by the method of
  ``bench_protocol.pty_roundtrips_per_s``: the host's ``HostSession`` on the port's descriptor,
  the median over windows. The two devices alternate, two sessions each, so that a change of
  load during the run weighs on both; each figure is the median of its windows.

Both build what they need with make and return ``{"skipped": why}`` where there is no make or
no C compiler.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

from benchmarks.bench_protocol import roundtrip_rates

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"


def _make(target: str) -> str | None:
    """Build ``target`` under firmware/; None when built, else why not (a skip)."""
    cc = os.environ.get("CC", "cc")
    if shutil.which("make") is None or shutil.which(cc) is None:
        return f"no make or no C compiler ({cc}) on this machine: the firmware cannot be built"
    proc = subprocess.run(["make", "-C", str(FIRMWARE), target], capture_output=True, text=True,
                          timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"make -C firmware {target} failed:\n{proc.stdout}{proc.stderr}")
    return None


def firmware_tick_us(ticks: int = 100_000) -> dict:
    """µs of device work per tick (C): median and 99th percentile, mean of a whole run."""
    why = _make("bench-tick")
    if why:
        return {"skipped": why}
    proc = subprocess.run([str(BUILD / "bench_tick"), str(ticks)], capture_output=True,
                          text=True, timeout=120, check=True)
    got = json.loads(proc.stdout)
    return {"median": got["median_us"], "p99": got["p99_us"], "mean": got["mean_us"],
            "clock": got["clock_us"], "ticks": got["ticks"]}


def firmware_pty_roundtrips_per_s(windows: int = 4, per_window: int = 3000,
                                  sessions: int = 2) -> dict:
    """Median round trips per second against the C and the Python lockstep device."""
    why = _make("host")
    if why:
        return {"skipped": why}
    devices = {
        "c": [str(BUILD / "trms-bridge-host"), "--lockstep", "--plant", "integrator"],
        "python": [sys.executable, "-m", "hil.cli", "emulate", "--pty", "--lockstep",
                   "--plant", "integrator"],
    }
    rates: dict[str, list[float]] = {name: [] for name in devices}
    for _ in range(sessions):
        for name, argv in devices.items():
            rates[name] += roundtrip_rates(argv, windows, per_window)
    c, py = (round(statistics.median(rates[n]), 1) for n in ("c", "python"))
    return {"c": c, "python": py, "c_over_python": round(c / py, 2)}


BENCHMARKS = {
    "firmware_tick_us": firmware_tick_us,
    "firmware_pty_roundtrips_per_s": firmware_pty_roundtrips_per_s,
}
