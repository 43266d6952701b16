"""Kill -9 a real-time dry run after 10 s: `hil recover` restores every tick older than one
second before the kill, and the emulator the dry run spawned does not outlive it."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.recording import TruncatedRecordingWarning, open_recording

ROOT = Path(__file__).resolve().parent.parent


def _processes_with(marker: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if marker in cmdline:
                found.append(int(entry.name))
    return found


def _recorded_ticks(path) -> int:
    """Ticks of the file as it stands (a recording being written reads as truncated)."""
    if not path.exists():
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ticks = open_recording(path).columns("/trms/sample")["tick"]
        except Exception:  # noqa: BLE001 - the header may be half written this instant
            return 0
    return int(ticks[-1]) if len(ticks) else 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux process model")
def test_kill_9_of_a_realtime_dry_run_is_recovered_up_to_one_second_before(tmp_path):
    broken, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    seed = secrets.randbelow(10**9)  # marks this run's processes (the emulator gets --set)
    marker = f"scenario.seed={seed}"
    # A generous watchdog and loss limit: this test is about the recording, not about a
    # loaded machine (with stray real-time processes competing, the dry run was stalled for
    # 83 ms at t = 2.6 s, and a limit of 50 lost samples ended it before the kill).
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "dry-run", str(ROOT / "configs" / "paper_sim1.yaml"),
         "--set", marker, "--set", "runtime.watchdog_ms=500",
         "--set", "runtime.max_consecutive_lost_samples=1000", "-o", str(broken), "--json"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True, cwd=tmp_path)
    try:
        # Until the file on disk holds ten seconds of ticks (the writer flushes a chunk at
        # least every 0.75 s): then the kill, about a second later than the last tick there.
        wait_until = time.monotonic() + 60
        while _recorded_ticks(broken) < 10_000:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < wait_until, "the dry run recorded no 10 s in 60 s"
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read().decode()
        killed_at_ns = time.time_ns()
        os.killpg(proc.pid, signal.SIGKILL)  # the host and its recording writer, at once
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while _processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_with(marker) == [], "the dry run's emulator outlived its host"

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        open_recording(broken)
    assert any(issubclass(w.category, TruncatedRecordingWarning) for w in caught)

    assert main(["recover", str(broken), "-o", str(fixed)]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the recovered file is complete: no warning
        rec = open_recording(fixed)
    sample = rec.columns("/trms/sample")
    control = rec.columns("/trms/control")
    ticks = sample["tick"]
    assert len(ticks) == len(control["cmd_main_mv"])
    assert np.all(np.diff(ticks.astype(np.int64)) > 0)
    # No hole: every tick from the first to the last recovered one is there, but for the
    # ones the host itself counted as missed.
    missed = sample["missed_ticks"].astype(np.int64)
    assert len(ticks) + missed[-1] - missed[0] == int(ticks[-1]) - int(ticks[0]) + 1
    # The host ran about 10 s of wall time before the kill (fewer ticks where the
    # emulator's clock slipped).
    assert int(sample["t_host_us"][-1]) / 1e6 > 9.0
    # Every tick the host received more than 1 s before the kill must be there. Tick k is
    # logged at t0 + k ms (scenario time, which falls behind the wall clock when the
    # emulator's clock slips); t_host_us is when the host received it, counted from t0.
    t0_ns = int(sample["log_time_ns"][0]) - int(ticks[0]) * 1_000_000
    received_ns = t0_ns + int(sample["t_host_us"][-1]) * 1000
    assert (killed_at_ns - received_ns) / 1e9 < 1.0
    # And the config came along: a replay of the recovered file reproduces its commands.
    assert main(["replay", str(fixed), "--verify"]) == 0
