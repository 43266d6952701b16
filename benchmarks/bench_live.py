"""The live view (docs/live.md): latency to a client, and what a client costs the loop.

* ``live_latency_ms``: a paced ``hil simulate --live`` (20 s at 1 kHz) watched by a client in
  its own process subscribed to ``/trms/sample`` and ``/trms/control``: from each message's
  log time (the time its tick was due, when the sample is taken) to its arrival at the
  client, on the same machine's wall clock. The first second (start-up) is left out.
* ``live_loop_impact``: the same measures with and without a client, in one run of the
  benchmark: ``record_us_per_tick`` (µs the recording hook adds to a real-time loop, as
  ``bench_recording.record_us_per_tick``, here with the live server in the writer process)
  and a real-time ``hil dry-run --live``'s missed ticks and lateness; and the same without a
  client with ``--allow-live-changes`` (``changes``: the loop polls the changes' pipe every
  10 ms), and what applying a change costs the loop (``apply_us``: a reference, a gain).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.bench_recording import _percentiles_us, timed_hook_run
from hil.build import load_config
from hil.tick_topics import CONTROL, SAMPLE, open_run_recording

ROOT = Path(__file__).resolve().parents[1]
CLIENT = Path(__file__).with_name("foxglove_client.py")
CONFIG = str(ROOT / "configs" / "paper_sim1.yaml")


CLIENT_NICE = 10
"""The benchmark's viewer runs at nice +10, as the writer process does: on the 2 vCPUs a
Python client decoding 2000 messages a second at nice 0 takes CPU time from the emulator and
the loop (measured: missed ticks up 2x); the server side costs the loop nothing measurable."""


def _client(url: str) -> subprocess.Popen:
    """A viewer in its own process (never in the loop's: it would share the GIL)."""
    return subprocess.Popen(["nice", "-n", str(CLIENT_NICE), sys.executable, str(CLIENT), url,
                             SAMPLE, CONTROL],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _subscribed(client: subprocess.Popen) -> None:
    """Wait for the client's ``subscribed`` line (its stderr)."""
    line = client.stderr.readline()
    if "subscribed" not in line:
        raise RuntimeError(f"the client did not subscribe: {line}{client.stderr.read()}")


def _url_from(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        if " on ws://" in line:
            return line.split(" on ", 1)[1].split()[0]
    raise RuntimeError(f"no live URL: {''.join(seen)}")


def _hil(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hil", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _watched_run(args: list[str], watch: bool) -> tuple[dict, dict | None]:
    """Run ``hil ARGS --live 127.0.0.1:0 --json``; with ``watch``, a client watches it.
    Returns the run's report and the client's figures."""
    run = _hil(*args, "--live", "127.0.0.1:0", "--json")
    client = None
    try:
        url = _url_from(run)
        client = _client(url) if watch else None
        out, err = run.communicate(timeout=600)
        if run.returncode != 0:
            raise RuntimeError(f"hil {' '.join(args)} failed: {err}")
        seen = json.loads(client.communicate(timeout=60)[0]) if client else None
        return json.loads(out), seen
    finally:
        for p in (run, client):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()


def live_latency_ms() -> dict:
    with tempfile.TemporaryDirectory() as d:
        report, seen = _watched_run(["simulate", CONFIG, "--set", "scenario.duration_s=20",
                                     "-o", f"{d}/live.mcap"], watch=True)
    assert seen is not None
    return {"p50": seen.get("latency_ms_p50"), "p99": seen.get("latency_ms_p99"),
            "max": seen.get("latency_ms_max"), "messages": seen["messages"],
            "realtime_factor": round(report["realtime_factor"], 3)}


def _record_us_per_tick(watch: bool, seconds: int = 15, changes: bool = False) -> dict:
    # The dry run's watchdog and lost-sample limit (hil/commands/dry_run.py): on the shared VM
    # the rig's 20 ms ends a rehearsal at random.
    cfg = load_config(CONFIG, [f"scenario.duration_s={seconds}", "runtime.watchdog_ms=100",
                               "runtime.max_consecutive_lost_samples=100"])
    client = None
    with tempfile.TemporaryDirectory() as d:
        rec, _ = open_run_recording(cfg, "bench", "inproc free-run", Path(d) / "rt.mcap",
                                    live=("127.0.0.1", 0), live_changes=changes)
        try:
            if watch:
                client = _client(rec.live_url)
                _subscribed(client)  # before the loop starts
            spent = timed_hook_run(cfg, rec)
        finally:
            rec.close()
            if client is not None:
                seen = json.loads(client.communicate(timeout=60)[0])
    out = {**_percentiles_us(spent), "ticks": len(spent)}
    if client is not None:
        out["client_messages"] = seen["messages"]
    return out


def _dry_run(watch: bool, seconds: int = 15, changes: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as d:
        report, seen = _watched_run(["dry-run", CONFIG, "--set",
                                     f"scenario.duration_s={seconds}", "-o", f"{d}/dry.mcap",
                                     *(["--allow-live-changes"] if changes else [])], watch)
    t = report["timing"]
    out = {k: t[k] for k in ("missed_ticks", "lateness_us_p50", "lateness_us_p99",
                             "lateness_us_p999", "compute_us_p50", "compute_us_p99")}
    out["ticks"] = report["ticks"]
    if seen is not None:
        out["client_messages"] = seen["messages"]
        out["client_cpu_s"] = seen["cpu_s"]
    return out


def _apply_us(n: int = 200) -> dict:
    """µs the loop spends applying one change (``hil.live_changes.apply_change``), median of
    ``n``: a reference (a new Constant) and a gain (the controller's tick function built with
    it, its state kept)."""
    import statistics

    from hil.live_changes import apply_change
    from hil.pipeline import ControlPipeline

    pipe = ControlPipeline(load_config(CONFIG))
    out = {}
    for key, values in (("scenario.reference.yaw_deg", (10.0, 20.0)),
                        ("controller.gamma", (50.0, 60.0))):
        spent = []
        for i in range(n):
            t0 = time.perf_counter_ns()
            apply_change(pipe, key, values[i % 2])
            spent.append(time.perf_counter_ns() - t0)
        out[key] = round(statistics.median(spent) / 1e3, 1)
    return out


def live_loop_impact(repeats: int = 2) -> dict:
    """Without and with a client, and with live changes allowed (no client), alternating,
    ``repeats`` times each: the shared machine's load drifts over a minute, so one pair alone
    says little."""
    variants = (("no_client", False, False), ("client", True, False), ("changes", False, True))
    out: dict = {"record_us_per_tick": {k: [] for k, _, _ in variants},
                 "dry_run": {k: [] for k, _, _ in variants}, "apply_us": _apply_us()}
    for _ in range(repeats):
        for key, watch, changes in variants:
            out["record_us_per_tick"][key].append(_record_us_per_tick(watch, changes=changes))
            out["dry_run"][key].append(_dry_run(watch, changes=changes))
    return out


BENCHMARKS = {
    "live_latency_ms": live_latency_ms,
    "live_loop_impact": live_loop_impact,
}
