"""Killed recordings: kill -9 at 1 kHz real time, truncated files, recover."""

import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from test_recording import TICKS, record_reference

from hil.errors import ConfigError
from hil.recording import TruncatedRecordingWarning, open_recording, recover

CHILD = Path(__file__).with_name("recording_child.py")
RECORD_S = 3.0


def run_child_until_killed(path: Path, kill_group: bool) -> int:
    """Run the 1 kHz recording child for RECORD_S s, kill -9 it; the wall-clock ns of the kill.

    ``kill_group`` kills the writer process too (as a power cut or an OOM kill of the whole
    service would); otherwise only the loop's process dies and the writer outlives it.
    """
    child = subprocess.Popen(
        [sys.executable, str(CHILD), str(path)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=CHILD.parent.parent,
    )
    assert child.stdout is not None
    try:
        assert child.stdout.readline().startswith("ready")
        first_tick_ns = None
        for line in child.stdout:
            tick, now = map(int, line.split())
            first_tick_ns = first_tick_ns or now
            if now - first_tick_ns > RECORD_S * 1e9:
                break
        killed_ns = time.time_ns()
        if kill_group:
            os.killpg(child.pid, signal.SIGKILL)
        else:
            os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return killed_ns


def assert_ticks_contiguous_from_zero(columns) -> None:
    np.testing.assert_array_equal(columns["tick"], np.arange(len(columns["tick"])))


def test_kill_9_of_the_loop_leaves_a_finalised_file(tmp_path):
    path = tmp_path / "killed_loop.mcap"
    killed_ns = run_child_until_killed(path, kill_group=False)
    deadline = time.monotonic() + 20
    while not path.read_bytes().endswith(b"\x89MCAP0\r\n"):  # the writer finishes the file
        assert time.monotonic() < deadline, "the writer did not finalise the file"
        time.sleep(0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recording = open_recording(path)
    assert recording.metadata["hil.recording.end"]["end_reason"].startswith("recorder vanished")
    columns = recording.columns("/tick")
    assert_ticks_contiguous_from_zero(columns)
    assert len(columns["tick"]) > 0.9 * RECORD_S * 1000
    # Everything handed off is kept: at most a hand-off period (50 ms) is lost, plus slack.
    assert columns["log_time_ns"][-1] > killed_ns - 0.3e9
    with open(path, "rb") as f:
        assert make_reader(f).get_summary() is not None


def test_kill_9_of_everything_then_recover_keeps_all_but_the_last_second(tmp_path):
    broken, fixed = tmp_path / "killed_all.mcap", tmp_path / "fixed.mcap"
    killed_ns = run_child_until_killed(broken, kill_group=True)
    with pytest.warns(TruncatedRecordingWarning, match="truncated at byte"):
        truncated = open_recording(broken)
    stats = recover(broken, fixed)
    assert stats.truncated_at is not None
    assert stats.per_topic["/tick"] == truncated.topics["/tick"].message_count
    assert stats.metadata >= 2 and stats.attachments == 0

    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recovered = open_recording(fixed)
    columns = recovered.columns("/tick")
    assert_ticks_contiguous_from_zero(columns)
    # every tick logged more than one second before the kill is there
    assert columns["log_time_ns"][-1] >= killed_ns - 1e9
    assert recovered.metadata["test"] == {"role": "kill -9 child"}
    assert recovered.metadata["hil.recover"]["truncated_at"] == str(stats.truncated_at)
    assert [e.message for e in recovered.events] == ["started"]


@pytest.fixture(scope="module")
def reference_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("cut") / "reference.mcap"
    record_reference(path)
    return path.read_bytes()


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0))
def test_a_file_cut_anywhere_reads_its_complete_records_and_recovers(reference_bytes, fraction):
    cut = int(len(reference_bytes) * fraction)
    with tempfile.TemporaryDirectory() as tmp:
        broken, fixed = Path(tmp) / "cut.mcap", Path(tmp) / "fixed.mcap"
        broken.write_bytes(reference_bytes[:cut])
        if cut < 8:
            with pytest.raises(ConfigError, match="not an MCAP file"):
                open_recording(broken)
            return
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            recording = open_recording(broken)
        assert recording.truncated == (cut < len(reference_bytes) - 8)
        assert any(issubclass(w.category, TruncatedRecordingWarning) for w in caught) == (
            recording.truncated
        )
        counts = {}
        for topic in ("/all", "/padded"):
            if topic in recording.topics:
                columns = recording.columns(topic)
                counts[topic] = len(columns["log_time_ns"])
                assert counts[topic] <= TICKS
                # a prefix of what was logged, in order
                np.testing.assert_array_equal(
                    np.diff(columns["log_time_ns"]), np.full(max(counts[topic] - 1, 0), 1_000_000)
                )
        stats = recover(broken, fixed)
        assert {t: n for t, n in stats.per_topic.items() if t != "/events"} == counts
        with open(fixed, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == stats.messages
