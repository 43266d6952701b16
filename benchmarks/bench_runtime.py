"""Runtime benchmarks: the whole protocol path, as the user runs it.

- ``dryrun_fast_realtime_factor``: ``hil dry-run configs/paper_sim1.yaml --fast`` (60 s at
  1 kHz, the emulator spawned on a pty, recording on), simulated seconds per wall-clock second
  of the whole command, process start-up included. Median of 3.
- ``realtime_dryrun``: one real-time ``hil dry-run configs/paper_sim1.yaml`` (60 s, 1 kHz,
  free-run emulator on a pty): ticks, missed ticks, lateness p50/p99/p99.9 from its report,
  and the emulator's clock slips (its own lateness, counted apart) and the scheduling; and,
  measured just before, the machine's gaps (``cpu_gaps``: how often in 10 s a spinning thread
  lost its CPU for more than 1 ms, without and with the CPU latency request).
- ``replay_realtime_factor``: ``hil replay --verify`` of a 60 s ``hil simulate`` recording,
  simulated seconds per wall-clock second of the replay loop (median of 3), and whether it
  verified.
- ``long_run``: one real-time ``hil dry-run`` of an hour (``TRMS_LONG_RUN_S`` seconds,
  default 3600; recorded), with the resident memory (VmRSS) of the host process, of its
  recording writer and of the emulator sampled every 10 s: at the first sample after the run
  is up, at the end, and the largest; plus the report's ticks and missed ticks. The loop's
  memory must not grow with the run's length.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIG = "configs/paper_sim1.yaml"


def _hil(*args: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "hil", *args, "--json"], capture_output=True,
                         text=True, timeout=600)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"hil {' '.join(args)} failed ({out.returncode}): {out.stderr}")
    return json.loads(out.stdout), wall


def dryrun_fast_realtime_factor() -> float:
    factors = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(3):
            rep, wall = _hil("dry-run", CONFIG, "--fast", "-o", str(Path(d) / f"{i}.mcap"))
            factors.append(rep["duration_s"] / wall)
    return round(statistics.median(factors), 2)


def realtime_dryrun() -> dict:
    from benchmarks.bench_machine import spin_gaps
    from hil.runtime.rt import realtime

    # The machine first: how often this minute a thread that never sleeps lost its CPU for
    # more than 1 ms (on a VM, the hypervisor's doing), without and with the CPU latency
    # request the run holds. Each such gap of the host costs ticks.
    machine = spin_gaps(10.0)
    with realtime(0, lock_memory=False, cpu_latency_us=0) as what:
        polling = spin_gaps(10.0) if what.idle_polls else None
    with tempfile.TemporaryDirectory() as d:
        rep, _ = _hil("dry-run", CONFIG, "-o", str(Path(d) / "rt.mcap"))
    t = rep["timing"]
    return {"machine_cpu_gaps_over_1ms_in_10s": machine["gaps_over_1ms"],
            "machine_cpu_gap_ms_in_10s": machine["total_ms"],
            "machine_cpu_gaps_over_1ms_in_10s_idle_polling":
                polling["gaps_over_1ms"] if polling else None,
            "ticks": rep["ticks"], "missed_ticks": t["missed_ticks"],
            "missed_fraction": round(t["missed_ticks"] / max(rep["ticks"], 1), 5),
            "stale_commands": t["stale_commands"],
            "device_slips": t["device_slips"], "device_slip_ms": t["device_slip_ms"],
            "scheduling": t["scheduling"],
            "lateness_us_p50": t["lateness_us_p50"], "lateness_us_p99": t["lateness_us_p99"],
            "lateness_us_p999": t["lateness_us_p999"]}


def replay_realtime_factor() -> dict:
    with tempfile.TemporaryDirectory() as d:
        path = str(Path(d) / "sim.mcap")
        _hil("simulate", CONFIG, "-o", path)
        runs = [_hil("replay", path, "--verify") for _ in range(3)]
    return {"median": round(statistics.median(r["realtime_factor"] for r, _ in runs), 1),
            "verified": all(r["identical"] for r, _ in runs)}


def _rss_kib(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def long_run() -> dict:
    seconds = float(os.environ.get("TRMS_LONG_RUN_S", "3600"))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "long.mcap"
        proc = subprocess.Popen([sys.executable, "-m", "hil", "dry-run", CONFIG, "--set",
                                 f"scenario.duration_s={seconds:g}", "-o", str(path), "--json"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples: dict[str, list[tuple[float, int]]] = {"host": [], "writer": [],
                                                        "emulator": []}
        t0 = time.monotonic()
        try:
            while proc.poll() is None:
                time.sleep(10.0)
                t = round(time.monotonic() - t0)
                rss = _rss_kib(proc.pid)
                if rss is not None:
                    samples["host"].append((t, rss))
                for child in _children(proc.pid):
                    kind = "emulator" if " emulate " in _cmdline(child) else "writer"
                    rss = _rss_kib(child)
                    if rss is not None:
                        samples[kind].append((t, rss))
            out, err = proc.communicate()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        rep = json.loads(out) if out.strip() else {}
        if not rep:
            raise RuntimeError(f"the long run printed no report ({proc.returncode}): "
                               f"{err.strip()}")
        size = path.stat().st_size if path.exists() else 0
    mem = {}
    for kind, series in samples.items():
        if series:
            # The first sample 10 s in: the run is up and recording; the last: near its end.
            mem[kind] = {"rss_mib_first": round(series[0][1] / 1024, 1),
                         "rss_mib_last": round(series[-1][1] / 1024, 1),
                         "rss_mib_max": round(max(r for _, r in series) / 1024, 1),
                         "first_at_s": series[0][0], "last_at_s": series[-1][0]}
    t = rep["timing"]
    return {"duration_s": seconds, "exit_code": proc.returncode, "failed": rep.get("failed"),
            "wall_s": round(time.monotonic() - t0, 1),
            "ticks": rep["ticks"], "missed_ticks": t["missed_ticks"],
            "missed_fraction": round(t["missed_ticks"] / max(rep["ticks"], 1), 5),
            "device_slips": t["device_slips"], "lateness_us_p50": t["lateness_us_p50"],
            "lateness_us_p99": t["lateness_us_p99"], "scheduling": t["scheduling"],
            "recording_mib": round(size / 2**20, 1), "memory": mem}


BENCHMARKS = {
    "dryrun_fast_realtime_factor": dryrun_fast_realtime_factor,
    "realtime_dryrun": realtime_dryrun,
    "replay_realtime_factor": replay_realtime_factor,
    "long_run": long_run,
}
