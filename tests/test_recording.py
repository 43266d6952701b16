"""Recorder and reader: round trips, an independent reader's view, events, errors, stalls."""

import argparse
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
from mcap.reader import make_reader

import hil.recording
from hil.commands import recover as recover_command
from hil.errors import ConfigError, RunError, UsageError
from hil.recording import (
    Attachment,
    LogLevel,
    Recorder,
    open_recording,
)

T0 = 1_700_000_000_000_000_000  # log time of tick 0 [ns]
TICK = 1_000_000
TICKS = 3000

# No padding between fields: 4 + 8 + 4 + 4 + 4 + 2 + 1 + 1 = 28 bytes per message.
ALL_TYPES = [
    ("v_float64", "float64"),
    ("v_float32", "float32"),
    ("v_int32", "int32"),
    ("v_uint32", "uint32"),
    ("v_int16", "int16"),
    ("v_uint8", "uint8"),
    ("v_bool", "bool"),
]
# bool, then 7 bytes of CDR padding before the float64: 4 + 1 + 7 + 8 = 20 bytes.
PADDED = [("flag", "bool"), ("x_m", "float64")]
TOPICS = {"/all": ALL_TYPES, "/padded": PADDED}
MESSAGE_SIZES = {"/all": 28, "/padded": 20}
NUMPY = {"float64": "<f8", "float32": "<f4", "int32": "<i4", "uint32": "<u4", "int16": "<i2",
         "uint8": "u1", "bool": "?"}  # fmt: skip

NAN_WITH_PAYLOAD = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_0000_0123))[0]
EXTREMES = [
    (0.0, 0.0, 0, 0, 0, 0, False),
    (-0.0, -0.0, -(2**31), 2**32 - 1, -32768, 255, True),
    (math.inf, math.inf, 2**31 - 1, 1, 32767, 1, True),
    (-math.inf, -math.inf, -1, 2**31, -1, 128, False),
    (NAN_WITH_PAYLOAD, math.nan, 1, 2, 3, 4, True),
    (5e-324, 1.401298464324817e-45, 7, 8, 9, 10, False),
    (1.7976931348623157e308, 3.4028234663852886e38, 11, 12, 13, 14, True),
]
METADATA = {"config": {"controller.gains.a1": "2.5", "note": "ünïcode ✓"}, "device": {}}
ATTACHMENTS = [Attachment("config.yaml", "application/yaml", b"controller:\n  a1: 2.5\n")]
EVENTS = [(level, f"source_{level}", f"message {level.name} ✓") for level in LogLevel]


def all_types_rows(n: int) -> list[tuple]:
    rng = np.random.default_rng(1)
    rows = list(EXTREMES)
    while len(rows) < n:
        rows.append(
            (
                float(rng.normal() * 10.0 ** int(rng.integers(-300, 300))),
                float(np.float32(rng.normal())),
                int(rng.integers(-(2**31), 2**31)),
                int(rng.integers(0, 2**32)),
                int(rng.integers(-(2**15), 2**15)),
                int(rng.integers(0, 256)),
                bool(rng.integers(0, 2)),
            )
        )
    return rows


def padded_rows(n: int) -> list[tuple]:
    return [(i % 3 == 0, i * 0.001 + 1e-17) for i in range(n)]


def expected_columns(fields, rows) -> dict[str, np.ndarray]:
    return {
        name: np.array([row[k] for row in rows], dtype=NUMPY[ftype])
        for k, (name, ftype) in enumerate(fields)
    }


def assert_bit_exact(actual: np.ndarray, expected: np.ndarray) -> None:
    assert actual.dtype == expected.dtype
    if actual.dtype.kind == "f":
        uint = np.uint64 if actual.dtype.itemsize == 8 else np.uint32
        same = actual.view(uint) == expected.view(uint)
        # float32 NaN payloads are the C library's conversion; NaN-ness is what must survive.
        same |= np.isnan(actual) & np.isnan(expected) & (actual.dtype.itemsize == 4)
        assert same.all(), np.flatnonzero(~same)[:5]
    else:
        np.testing.assert_array_equal(actual, expected)


def record_reference(path, ticks: int = TICKS) -> None:
    """The reference recording: both topics every tick, events, metadata, attachments."""
    all_rows, pad_rows = all_types_rows(ticks), padded_rows(ticks)
    with Recorder.open(path, TOPICS, METADATA, ATTACHMENTS) as rec:
        all_topic, padded = rec.topic("/all"), rec.topic("/padded")
        for i in range(ticks):
            t = T0 + i * TICK
            rec.log(all_topic, t, all_rows[i])
            rec.log(padded, t, pad_rows[i])
            if i % 500 == 0:
                level, name, message = EVENTS[(i // 500) % len(EVENTS)]
                rec.event(t, level, name, message)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "reference.mcap"
    record_reference(path)
    return path


# ---------------------------------------------------------------- round trip with our reader
def test_every_field_type_round_trips_bit_exact(reference):
    recording = open_recording(reference)
    assert not recording.truncated
    for topic, rows in (("/all", all_types_rows(TICKS)), ("/padded", padded_rows(TICKS))):
        columns = recording.columns(topic)
        expected = expected_columns(TOPICS[topic], rows)
        assert list(columns) == ["log_time_ns", *expected]
        for name, values in expected.items():
            assert_bit_exact(columns[name], values)
        np.testing.assert_array_equal(columns["log_time_ns"], T0 + np.arange(TICKS) * TICK)


def test_messages_per_topic_equal_ticks_logged(reference):
    recording = open_recording(reference)
    assert {t: i.message_count for t, i in recording.topics.items()} == {
        "/all": TICKS, "/padded": TICKS, "/events": TICKS // 500,
    }  # fmt: skip
    end = recording.metadata["hil.recording.end"]
    assert end["end_reason"] == "closed"
    assert end["dropped_messages"] == "0"
    assert end["messages"] == str(2 * TICKS + TICKS // 500)


def test_messages_as_dicts(reference):
    first = next(open_recording(reference).messages("/padded"))
    assert first == {"log_time_ns": T0, "flag": True, "x_m": 1e-17}


def test_events_metadata_and_attachments_round_trip(reference):
    recording = open_recording(reference)
    assert {k: v for k, v in recording.metadata.items() if not k.startswith("hil.")} == METADATA
    assert recording.metadata["hil.recording"]["topics"] == "/all,/padded"
    assert [(a.name, a.media_type, a.data) for a in recording.attachments] == [
        (a.name, a.media_type, a.data) for a in ATTACHMENTS
    ]
    events = recording.events
    assert [(e.log_time_ns, e.level, e.name, e.message) for e in events] == [
        (T0 + i * TICK, *EVENTS[(i // 500) % len(EVENTS)]) for i in range(0, TICKS, 500)
    ]
    assert {e.file for e in events} == {__file__}
    assert all(e.line > 0 for e in events)


# ---------------------------------------------------------------- the independent reader
def test_independent_reader_decodes_every_message_and_finds_a_complete_summary(reference):
    # mcap-ros2-support is in the dev extra: the suite requires it (a skip would drop the
    # one check by a decoder that is not ours)
    import mcap_ros2.decoder as decoder
    expected = {
        "/all": expected_columns(ALL_TYPES, all_types_rows(TICKS)),
        "/padded": expected_columns(PADDED, padded_rows(TICKS)),
    }
    with open(reference, "rb") as f:
        reader = make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {"/all", "/padded", "/events"}
        for topic, channel in by_topic.items():
            schema = summary.schemas[channel.schema_id]
            if topic == "/events":
                assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
                assert schema.name == json.loads(schema.data)["title"] == "foxglove.Log"
            else:
                assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
                assert schema.data.decode().splitlines() == [f"{t} {n}" for n, t in TOPICS[topic]]
        counts = summary.statistics.channel_message_counts
        assert {c.topic: counts[i] for i, c in summary.channels.items()} == {
            "/all": TICKS, "/padded": TICKS, "/events": TICKS // 500,
        }  # fmt: skip
        assert summary.chunk_indexes
        for index in summary.chunk_indexes:
            assert index.compression == "zstd"
            assert index.message_index_offsets  # Foxglove's indexed reader needs these
        assert [m.name for m in reader.iter_metadata()][:2] == ["config", "device"]
        assert [a.name for a in reader.iter_attachments()] == ["config.yaml"]

        seen = {"/all": 0, "/padded": 0}
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/all", "/padded"], log_time_order=False
        ):
            topic = channel.topic
            k = seen[topic]
            assert len(message.data) == MESSAGE_SIZES[topic]
            assert message.data[:4] == b"\x00\x01\x00\x00"
            assert message.log_time == message.publish_time == T0 + k * TICK
            for name, column in expected[topic].items():
                value, want = getattr(decoded, name), column[k].item()
                assert value == want or (value != value and want != want), (topic, k, name)
                if isinstance(want, float) and want == 0:
                    assert math.copysign(1, value) == math.copysign(1, want)
            seen[topic] += 1
        assert seen == {"/all": TICKS, "/padded": TICKS}
        for _, _, message in reader.iter_messages(topics=["/events"]):
            log = json.loads(message.data)
            assert set(log) == {"timestamp", "level", "message", "name", "file", "line"}
            assert log["timestamp"]["sec"] * 10**9 + log["timestamp"]["nsec"] == message.log_time
            assert 1 <= log["level"] <= 5


# ---------------------------------------------------------------- closing
def test_close_after_exception_still_finalises_everything_logged(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError, match="controller blew up"):
        with Recorder.open(path, {"/padded": PADDED}) as rec:
            topic = rec.topic("/padded")
            for i in range(1234):
                rec.log(topic, T0 + i * TICK, (True, float(i)))
            raise RuntimeError("controller blew up")
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 1234
    assert open_recording(path).columns("/padded")["x_m"][-1] == 1233.0


def test_close_is_idempotent_and_log_after_close_refuses(tmp_path):
    rec = Recorder.open(tmp_path / "a.mcap", {"/padded": PADDED})
    topic = rec.topic("/padded")
    rec.log(topic, T0, (True, 1.0))
    rec.close()
    rec.close()
    with pytest.raises(RuntimeError, match="closed"):
        rec.log(topic, T0 + TICK, (True, 2.0))


# ---------------------------------------------------------------- user mistakes
def test_open_refuses_existing_file_and_missing_folder(tmp_path):
    existing = tmp_path / "a.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(ConfigError, match="exists"):
        Recorder.open(existing, {"/padded": PADDED})
    assert existing.read_bytes() == b"keep me"
    with pytest.raises(ConfigError, match="cannot create"):
        Recorder.open(tmp_path / "no" / "such" / "dir.mcap", {"/padded": PADDED})


@pytest.mark.parametrize(
    "metadata",
    [{"m": {"k": 1}}, {"m": "not a dict"}, {"hil.recording": {"k": "v"}}],
)
def test_open_refuses_malformed_metadata(tmp_path, metadata):
    with pytest.raises(ValueError, match="metadata"):
        Recorder.open(tmp_path / "a.mcap", {"/padded": PADDED}, metadata)
    assert not (tmp_path / "a.mcap").exists()


def test_log_with_wrong_values_names_the_fields(tmp_path):
    with Recorder.open(tmp_path / "a.mcap", {"/padded": PADDED}) as rec:
        topic = rec.topic("/padded")
        with pytest.raises(ValueError, match=r"expected 2 values \(flag, x_m\), got 1"):
            rec.log(topic, T0, (1.0,))
        with pytest.raises(ValueError, match="/padded"):
            rec.log(topic, T0, (True, "not a number"))
        with pytest.raises(KeyError, match="declared"):
            rec.topic("/nope")
        with pytest.raises(ValueError, match="level"):
            rec.event(T0, 7, "x", "y")


def test_reader_refuses_missing_and_non_mcap_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        open_recording(tmp_path / "missing.mcap")
    (tmp_path / "notes.txt").write_text("hello, this is not MCAP at all")
    with pytest.raises(ConfigError, match="not an MCAP file"):
        open_recording(tmp_path / "notes.txt")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(ConfigError, match="not an MCAP file"):
        open_recording(tmp_path / "empty.mcap")


def test_every_public_name_of_the_package_resolves():
    """The package exports lazily: each name in ``__all__`` is looked up in its module (an
    AttributeError here is a name whose module moved)."""
    for name in hil.recording.__all__:
        value = getattr(hil.recording, name)
        if isinstance(value, type) or callable(value) and hasattr(value, "__code__"):
            assert value.__name__ == name, (name, value)


def test_the_reader_side_imports_nothing_of_the_loop_side():
    """Reading and recovering a file start no process: a fresh interpreter that imports them
    has not imported the loop-side recorder, what starts the writer, nor the writer."""
    loop_side = ["hil.recording.recorder", "hil.recording.spawn", "hil.recording.writer"]
    code = ("import sys\n"
            "from hil.recording import open_recording, recover, DamagedRecordingWarning\n"
            "open_recording, recover, DamagedRecordingWarning\n"
            f"print([m for m in {loop_side!r} if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=60)
    assert done.stdout.strip() == "[]", done.stdout


# ---------------------------------------------------------------- the writer never blocks log()
def test_a_stalled_writer_makes_log_drop_not_block(tmp_path):
    """SIGSTOP the writer (a disk that hangs): log() keeps returning and counts what it drops."""
    path = tmp_path / "stall.mcap"
    ring = 4 * 1024 * 1024  # ~4 MiB: holds ~100 000 messages of 40 bytes
    logged = 400_000
    previous = signal.signal(signal.SIGALRM, signal.default_int_handler)
    signal.alarm(60)  # if log() ever blocked, this turns a hang into a failure
    try:
        with Recorder.open(path, {"/padded": PADDED}, ring_bytes=ring) as rec:
            topic = rec.topic("/padded")
            # A first batch (beyond one hand-off period of log time) reaches the writer and
            # is acknowledged: the writer is up and copying, then it stalls.
            i0 = 0
            while rec._acked == 0:
                rec.log(topic, T0 + i0 * TICK, (True, float(i0)))
                i0 += 1
                if i0 % 100 == 0:
                    rec._read_acks()
                    time.sleep(0.001)
            os.kill(rec.writer_pid, signal.SIGSTOP)
            try:
                for i in range(i0, logged):
                    rec.log(topic, T0 + i * TICK, (True, float(i)))
                dropped = rec.dropped
            finally:
                os.kill(rec.writer_pid, signal.SIGCONT)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert 0 < dropped < logged
    recording = open_recording(path)
    x = recording.columns("/padded")["x_m"]
    assert len(x) + dropped == logged
    np.testing.assert_array_equal(x, np.arange(len(x)))  # the ones kept are the first ones
    assert recording.metadata["hil.recording.end"]["dropped_messages"] == str(dropped)


def test_a_dead_writer_is_a_run_error_not_a_silent_gap(tmp_path):
    rec = Recorder.open(tmp_path / "dead.mcap", {"/padded": PADDED})
    topic = rec.topic("/padded")
    os.kill(rec.writer_pid, signal.SIGKILL)
    rec._process.wait(timeout=10)  # dead, its pipes closed
    with pytest.raises(RunError, match="recording writer .* died"):
        for i in range(10_000):  # the next hand-off (50 ms of log time) finds the pipe broken
            rec.log(topic, T0 + i * TICK, (True, float(i)))
    rec.close()  # already released: nothing more to say


def test_logging_does_not_grow_memory(tmp_path):
    with Recorder.open(tmp_path / "mem.mcap", {"/all": ALL_TYPES}) as rec:
        topic = rec.topic("/all")
        row = EXTREMES[6]
        for i in range(2000):  # warm up: first hand-offs, caches
            rec.log(topic, T0 + i * TICK, row)
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for i in range(2000, 22_000):
            rec.log(topic, T0 + i * TICK, row)
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
    assert grown < 16 * 1024, grown


# ---------------------------------------------------------------- hil recover (the command)
def parse(argv):
    parser = argparse.ArgumentParser(prog="hil")
    recover_command.add_parser(parser.add_subparsers())
    return parser.parse_args(argv)


def test_recover_command_on_a_complete_file(reference, tmp_path, capsys):
    fixed = tmp_path / "fixed.mcap"
    args = parse(["recover", str(reference), "-o", str(fixed)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "complete (no truncation)" in out and f"/all: {TICKS} messages" in out
    assert open_recording(fixed).topics["/all"].message_count == TICKS
    with pytest.raises(UsageError, match="--force"):
        args.func(args)


def test_recover_command_user_mistakes_are_config_errors(tmp_path):
    args = parse(["recover", str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "out.mcap")])
    with pytest.raises(ConfigError, match="no such file") as exc:
        args.func(args)
    assert exc.value.exit_code == 2
    (tmp_path / "text.mcap").write_text("not mcap, just text here")
    args = parse(["recover", str(tmp_path / "text.mcap"), "-o", str(tmp_path / "out.mcap")])
    with pytest.raises(ConfigError, match="not an MCAP file"):
        args.func(args)
    args = parse(["recover", str(tmp_path / "text.mcap"), "-o", str(tmp_path / "text.mcap"),
                  "--force"])  # fmt: skip
    # The input is checked first (tests/test_outputs.py: the same file by any name).
    with pytest.raises(ConfigError, match="not an MCAP file"):
        args.func(args)
