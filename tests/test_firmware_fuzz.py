"""The firmware's receive path fuzzed under AddressSanitizer and UndefinedBehaviorSanitizer.

``make -C firmware fuzz-driver`` builds ``firmware/build/fuzz_device`` (``firmware/fuzz.mk``):
the deframer, the message handlers and the device state machine on an injected clock, fed
random and mutated streams by the firmware's own generator, with the bench's invariants
(outputs 0 V unless armed, no frame out past ``TRMS_MAX_ENCODED``, counters that only grow...)
checked after every operation. Here a short run (2·10^4 streams, a few seconds) so that CI
exercises it; ``make -C firmware fuzz`` runs 10^6, ``fuzz-libfuzzer`` the libFuzzer build.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
DRIVER = FIRMWARE / "build" / "fuzz_device"
LIBFUZZER = FIRMWARE / "build" / "fuzz_device_libfuzzer"
VECTORS = ROOT / "docs" / "protocol_vectors.json"
STREAMS = 20_000
SEED = 13
ENV = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1", "UBSAN_OPTIONS": "print_stacktrace=1"}


@cache
def _make(target: str) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(FIRMWARE), target], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def driver() -> Path:
    if shutil.which("make") is None or shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no make or no C compiler on this machine: the fuzz driver cannot be built")
    proc = _make("fuzz-driver")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return DRIVER


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([str(DRIVER), *args], capture_output=True, text=True, timeout=timeout,
                          env=ENV)


def _figures(text: str) -> dict[str, int]:
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", text)}


def test_a_short_fuzz_finds_nothing_and_reaches_every_corner_of_the_device(driver):
    proc = _run("--streams", str(STREAMS), "--seed", str(SEED))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert proc.stdout.rstrip().endswith("no finding")
    assert f"{STREAMS} streams (seed {SEED})" in proc.stdout
    got = _figures(proc.stdout.replace("nacks by code:", ""))
    # Every kind of stream was made, and the streams reached every behaviour the invariants
    # are about: armed ticks, clamps, stale ticks, out-of-range readings, watchdog expiries,
    # slipped and skipped ticks, reboots, every NACK code and every drop counter.
    for key in ("random", "noise", "lengths", "scenario", "armed_samples", "clamped", "stale",
                "sensor_range", "expiries", "slips", "skipped", "boots", "cobs", "length", "crc",
                "unknown", "overflow"):
        assert got.get(key, 0) > 0, f"{key} never reached:\n{proc.stdout}"
    codes = re.search(r"nacks by code:(.*)", proc.stdout).group(1)
    assert all(int(n) > 0 for _, n in re.findall(r"(\d+)=(\d+)", codes)), codes
    assert len(re.findall(r"(\d+)=(\d+)", codes)) == 6  # BAD_SESSION .. STALE_SEQ
    assert got["boots"] >= STREAMS  # one per stream, and the streams' reboots


@pytest.mark.parametrize("sabotage, report", [
    ("counter", "invariant broken: a receive counter went back"),
    ("output", "invariant broken: the outputs not at 0 V while disarmed"),
    ("asan", "ERROR: AddressSanitizer: heap-buffer-overflow"),
    ("ubsan", "runtime error: signed integer overflow"),
])
def test_a_planted_defect_is_reported_and_stops_the_run(driver, sabotage, report):
    proc = _run("--streams", "2000", "--seed", str(SEED), "--sabotage", sabotage)
    assert proc.returncode != 0
    assert report in proc.stderr, proc.stderr[-4000:]
    assert "no finding" not in proc.stdout


def test_a_broken_invariant_prints_the_input_and_that_input_reproduces_it(driver, tmp_path):
    proc = _run("--streams", "2000", "--seed", str(SEED), "--sabotage", "counter")
    found = re.search(r"input \((\d+) bytes\): ([0-9a-f]*)", proc.stderr)
    assert found, proc.stderr[-2000:]
    data = bytes.fromhex(found.group(2))
    assert len(data) == int(found.group(1)) > 0
    crash = tmp_path / "crash"
    crash.write_bytes(data)
    again = _run("--sabotage", "counter", "--run", str(crash))
    assert again.returncode != 0
    assert "invariant broken: a receive counter went back" in again.stderr
    clean = _run("--run", str(crash))  # the same input against the device as it is
    assert clean.returncode == 0 and "1 inputs run, no finding" in clean.stdout, clean.stderr


def test_the_seed_corpus_holds_every_golden_vector_and_runs_clean(driver, tmp_path):
    vectors = json.loads(VECTORS.read_text())
    entries = [v for group in ("messages", "bad_frames", "extended") for v in vectors[group]]
    expected = 2 * sum(("wire" in v) + ("frame" in v) for v in entries)  # free-run and lockstep
    proc = _run("--seeds", str(tmp_path), str(VECTORS))
    assert proc.returncode == 0, proc.stderr
    assert f"({expected} from the golden vectors)" in proc.stdout
    seeds = sorted(tmp_path.iterdir())
    assert len(seeds) > expected
    # every vector's bytes are in some seed, as the device receives them
    blobs = [s.read_bytes() for s in seeds]
    for v in entries:
        wire = bytes.fromhex(v["wire"])
        assert any(wire in b for b in blobs), v["id"]
    proc = _run("--run", *map(str, seeds))
    assert proc.returncode == 0 and f"{len(seeds)} inputs run, no finding" in proc.stdout


def test_libfuzzer_runs_the_same_target_from_the_seeds(driver, tmp_path):
    clang = _make("build/fuzz_device_libfuzzer")
    if clang.returncode != 0 and "no clang here" in clang.stdout + clang.stderr:
        pytest.skip("no clang on this machine: the libFuzzer build is make's fuzz-libfuzzer")
    assert clang.returncode == 0, clang.stdout + clang.stderr
    seeds = tmp_path / "seeds"
    seeds.mkdir()
    assert _run("--seeds", str(seeds), str(VECTORS)).returncode == 0
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    proc = subprocess.run([str(LIBFUZZER), "-runs=3000", "-seed=1", "-max_len=4096",
                           f"-artifact_prefix={tmp_path}/", str(corpus), str(seeds)],
                          capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert re.search(r"Done 3000 runs", proc.stderr), proc.stderr[-2000:]
    assert not list(tmp_path.glob("crash-*"))
