"""A recording whose disk fills up (issue "nothing lost", item 6): the run keeps its loop and
its safe stop, ends with exit 1 and "recording disk full at t = …", and leaves a file that is
readable up to there. The disk is a small tmpfs (mounting one needs root; where it cannot be
mounted the tests say so and skip); the run's own check of the free space passes, and another
program fills the disk while the run records, as happens on a shared lab PC. A file-size limit
(RLIMIT_FSIZE) cannot stand in for it: it also limits the recorder's shared memory."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import pytest
from runtime_support import ROOT, SIM1

from hil.recording import TruncatedRecordingWarning, open_recording, recover


@contextlib.contextmanager
def _small_tmpfs(tmp_path, size: str = "1m"):
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}); the file-size "
                    "limit case covers the same path")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _hil(*args: str, timeout: float = 120):
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


class _Filler(threading.Thread):
    """Another program: once the recording has grown past ``after`` bytes, it takes every
    byte left on the disk."""

    def __init__(self, out: Path, after: int):
        super().__init__(daemon=True)
        self.out, self.after = out, after
        self.stop = threading.Event()
        self.filled = False

    def run(self) -> None:
        while not self.stop.is_set():
            if self.out.exists() and self.out.stat().st_size > self.after:
                with open(self.out.parent / "filler", "wb", buffering=0) as f:
                    try:
                        while f.write(b"\0" * 65536):
                            pass
                    except OSError:  # no space left: the disk is full
                        self.filled = True
                return
            self.stop.wait(0.002)


@pytest.mark.parametrize("command", [("simulate",), ("dry-run", "--fast")])
def test_a_full_disk_ends_the_run_cleanly_and_the_file_reads_up_to_there(tmp_path, command):
    with _small_tmpfs(tmp_path, "16m") as folder:
        _full_disk_run(tmp_path, folder, command)


def _full_disk_run(tmp_path, folder, command) -> None:
    needle = "recording disk full at t = "
    out = folder / "full.mcap"
    filler = _Filler(out, after=200_000)
    filler.start()
    try:
        done = _hil(*command, SIM1, "--set", "scenario.duration_s=30", "-o", str(out),
                    "--json")
    finally:
        filler.stop.set()
        filler.join()
    assert filler.filled
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert f"run failed: {needle}" in done.stderr
    assert "holds every tick before that (hil recover finalises it)" in done.stderr
    t_fail = float(re.search(r"at t = ([0-9.]+) s", done.stderr).group(1))
    assert 0 < t_fail < 30
    rep = json.loads(done.stdout)
    # It stopped long before its end: at its first check (once a second of ticks) after the
    # writer reported; how many ticks that is depends on how far the writer, a chunk at a
    # time, lags a loop that runs faster than real time.
    assert t_fail * 1000 < rep["ticks"] < 30_000
    if command[0] == "dry-run":
        assert rep["safe_stop"] == "commanded 0 V and DISARM; the device acknowledged"
    held = int(re.search(r"recorded (\d+) ticks to", done.stderr).group(1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        rec = open_recording(out)
    assert rec.truncated and caught
    ticks = rec.columns("/trms/sample")["tick"]
    assert len(ticks) == held > 0 and ticks[-1] / 1000 < t_fail + 1e-9
    assert list(ticks) == list(range(held))  # every tick before the failure, none lost
    fixed = tmp_path / "fixed.mcap"
    stats = recover(out, fixed)
    assert stats.per_topic["/trms/sample"] == held
    assert not open_recording(fixed).truncated


def test_a_recording_that_would_not_fit_is_refused_before_the_run(tmp_path):
    with _small_tmpfs(tmp_path) as folder:
        done = _hil("simulate", SIM1, "-o", str(folder / "x.mcap"))
        assert not (folder / "x.mcap").exists()
    assert done.returncode == 2, done.stderr
    assert "records about 16.0 MB" in done.stderr and "1.0 MB free" in done.stderr
    assert "Traceback" not in done.stderr
