"""The writer process's MCAP files: valid to the specification and to the official reader,
and the same content as ``mcap.writer.Writer`` writes from the same ring batches.

The property test feeds ``_FileWriter`` (the writer process's file side, without its process)
ring batches of random interleavings: topics of different sizes (one of an odd size, so the
records are not aligned), dropped messages, ticks whose topics come in another order, events
anywhere (with log times of their own), batches cut anywhere between records, and flushes at
random (the writer's wall-clock rule). The oracle is ``mcap.writer.Writer`` driven the way the
writer drove it before (one ``add_message`` per message, channel by channel per chunk).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_check import check_mcap

from hil.recording import LogLevel, Recorder, open_recording
from hil.recording.handoff import EVENT_HEAD, RECORDING_END_METADATA
from hil.recording.schema import CDR_LE_HEADER, EVENTS_TOPIC, RING_HEADER, validate_topics
from hil.recording.writer import FOXGLOVE_LOG_SCHEMA, _FileWriter
from hil.tick_topics import TOPICS as TICK_TOPICS

ROOT = Path(__file__).resolve().parent.parent
T0 = 1_700_000_000_000_000_000
TICK = 1_000_000

# Message sizes 16, 5 (odd: every record after it is unaligned) and 28 bytes.
TOPICS = {
    "/a": [("x", "float64"), ("k", "uint32")],
    "/b": [("flag", "uint8")],
    "/c": [("v_float32", "float32"), ("v_int32", "int32"), ("v_float64", "float64"),
           ("v_int16", "int16"), ("v_uint8", "uint8"), ("v_bool", "bool"), ("v_u", "uint32")],
}  # fmt: skip
LAYOUTS = validate_topics(TOPICS)
METADATA = {"config": {"a": "1", "note": "ünïcode ✓"}, "empty": {}}
ATTACHMENTS = [("config.yaml", "application/yaml", b"a: 1\n", T0 - 5, T0 - 7)]


def setup_for(layouts, chunk_period_s: float) -> dict:
    return {
        "topics": [(layout.topic, list(layout.fields)) for layout in layouts],
        "metadata": METADATA,
        "attachments": ATTACHMENTS,
        "chunk_period_s": chunk_period_s,
        "fsync": False,
        "library": "trms-hil/test",
    }


def values_for(layout, rng) -> tuple:
    out = []
    for _, ftype in layout.fields:
        if ftype.startswith("float"):
            out.append(float(rng.normal() * 1e3))
        elif ftype == "bool":
            out.append(bool(rng.integers(0, 2)))
        else:
            info = np.iinfo(np.dtype({"uint8": "u1", "int16": "i2", "int32": "i4",
                                      "uint32": "u4"}[ftype]))  # fmt: skip
            out.append(int(rng.integers(info.min, int(info.max) + 1)))
    if out and isinstance(out[-1], float):
        out[-1] = float(np.float32(out[-1]))
    return tuple(out)


def ring_record(layouts, index: int, log_time: int, values: tuple) -> tuple[bytes, bytes]:
    """A ring record as ``Recorder.log`` packs it, and its CDR message."""
    packer = layouts[index].record_struct
    record = packer.pack(log_time, index, packer.size, CDR_LE_HEADER, *values)
    return record, record[RING_HEADER.size :]


def event_record(event_index: int, log_time: int, level: int, name: str, message: str,
                 file: str, line: int) -> bytes:  # fmt: skip
    """A ring record as ``Recorder.event`` packs it."""
    texts = [s.encode() for s in (name, message, file)]
    payload = EVENT_HEAD.pack(level, line, *map(len, texts)) + b"".join(texts)
    return RING_HEADER.pack(log_time, event_index, RING_HEADER.size + len(payload)) + payload


def write_ours(path: Path, setup: dict, batches: list[bytes], flush_after: set[int]) -> None:
    with open(path, "wb") as out:
        writer = _FileWriter(out, setup)
        for i, batch in enumerate(batches):
            writer.add_batch(batch)
            if i in flush_after and writer.pending_bytes:
                writer.flush()
        writer.finish({"end_reason": "closed", "dropped_messages": "0"})


def write_oracle(path: Path, setup: dict, batches: list[bytes], flush_after: set[int]) -> None:
    """The same batches through mcap.writer.Writer, one add_message per message."""
    layouts = validate_topics(dict(setup["topics"]))
    with open(path, "wb") as out:
        w = Writer(out, chunk_size=2**62, compression=CompressionType.ZSTD)
        w.start(profile="", library=setup["library"])
        ids = []
        for layout in layouts:
            schema = w.register_schema(layout.schema_name, "ros2msg", layout.schema_text.encode())
            ids.append(w.register_channel(layout.topic, "cdr", schema))
        log_schema = w.register_schema(
            "foxglove.Log", "jsonschema", json.dumps(FOXGLOVE_LOG_SCHEMA).encode()
        )
        ids.append(w.register_channel(EVENTS_TOPIC, "json", log_schema))
        for name, data in setup["metadata"].items():
            w.add_metadata(name, data)
        for name, media_type, data, log_time, create_time in setup["attachments"]:
            w.add_attachment(create_time, log_time, name, media_type, data)
        pending: list[list[tuple[int, bytes]]] = [[] for _ in ids]
        period_ns = round(setup["chunk_period_s"] * 1e9)
        first = None
        total = 0

        def flush():
            nonlocal first, total
            for channel_id, messages in zip(ids, pending):
                for log_time, data in messages:
                    w.add_message(channel_id, log_time, data, log_time)
                total += len(messages)
                messages.clear()
            first = None
            w.flush()

        for i, batch in enumerate(batches):
            offset = 0
            while offset < len(batch):
                log_time, index, size = RING_HEADER.unpack_from(batch, offset)
                body = batch[offset + RING_HEADER.size : offset + size]
                if first is None:
                    first = log_time
                if index == len(layouts):
                    body = expected_event_json(log_time, body)
                pending[index].append((log_time, body))
                offset += size
            if log_time - first >= period_ns or (i in flush_after and first is not None):
                flush()
        flush()
        w.add_metadata(RECORDING_END_METADATA, {"end_reason": "closed", "dropped_messages": "0",
                                                "messages": str(total)})  # fmt: skip
        w.finish()


def expected_event_json(log_time: int, payload: bytes) -> bytes:
    level, line, n_name, n_message, n_file = EVENT_HEAD.unpack_from(payload)
    texts, start = [], EVENT_HEAD.size
    for n in (n_name, n_message, n_file):
        texts.append(payload[start : start + n].decode())
        start += n
    return json.dumps(
        {"timestamp": {"sec": log_time // 10**9, "nsec": log_time % 10**9}, "level": level,
         "message": texts[1], "name": texts[0], "file": texts[2], "line": line},
        separators=(",", ":"),
    ).encode()  # fmt: skip


def official_messages(path: Path, log_time_order: bool) -> list[tuple]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
            for _, c, m in reader.iter_messages(log_time_order=log_time_order)
        ]


def stream_records(path: Path) -> list:
    """Every record through the official streaming reader, which checks the data section CRC."""
    with open(path, "rb") as f:
        return list(StreamReader(f, validate_crcs=True).records)


# ---------------------------------------------------------------- random interleavings
@st.composite
def ring_streams(draw):
    """(expected messages per topic, events, batches, flush points, chunk period)."""
    seed = draw(st.integers(0, 2**32 - 1))
    ticks = draw(st.integers(0, 400))
    p_drop = draw(st.sampled_from([0.0, 0.0, 0.05, 0.5]))
    p_shuffle = draw(st.sampled_from([0.0, 0.0, 0.1, 1.0]))
    p_event = draw(st.sampled_from([0.0, 0.01, 0.2]))
    # the topics logged per tick, in order (a topic may be logged twice in a tick)
    topics = draw(st.sampled_from([[0, 1, 2], [0], [2, 1], [1, 0, 2], [0, 0, 1], [2, 1, 2]]))
    max_batch = draw(st.sampled_from([1, 3, 50, 10_000]))
    p_flush = draw(st.sampled_from([0.0, 0.1, 0.5]))
    chunk_period_s = draw(st.sampled_from([0.001, 0.05, 0.75]))
    rng = np.random.default_rng(seed)
    event_index = len(LAYOUTS)
    records: list[bytes] = []
    expected: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
    events: list[tuple] = []
    for k in range(ticks):
        t = T0 + k * TICK
        order = list(topics)
        if rng.random() < p_shuffle:
            rng.shuffle(order)
        for index in order:
            if rng.random() < p_drop:
                continue
            record, cdr = ring_record(LAYOUTS, index, t, values_for(LAYOUTS[index], rng))
            records.append(record)
            expected[LAYOUTS[index].topic].append((t, cdr))
        while rng.random() < p_event:
            when = int(t + rng.integers(-10 * TICK, 10 * TICK))  # own clock, any order
            level = int(rng.integers(1, 6))
            name, message = f"src{k}", "é" * int(rng.integers(0, 40)) + f" tick {k}"
            records.append(event_record(event_index, when, level, name, message, "f.py", k))
            events.append((when, level, name, message, "f.py", k))
    batches: list[bytes] = []
    i = 0
    while i < len(records):
        n = int(rng.integers(1, max_batch + 1))
        batches.append(b"".join(records[i : i + n]))
        i += n
    flush_after = {j for j in range(len(batches)) if rng.random() < p_flush}
    return expected, events, batches, flush_after, chunk_period_s


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=ring_streams())
def test_random_interleavings_give_a_valid_file_with_exactly_what_was_logged(stream):
    expected, events, batches, flush_after, chunk_period_s = stream
    setup = setup_for(LAYOUTS, chunk_period_s)
    with tempfile.TemporaryDirectory() as tmp:
        ours, oracle = Path(tmp) / "ours.mcap", Path(tmp) / "oracle.mcap"
        write_ours(ours, setup, batches, flush_after)
        write_oracle(oracle, setup, batches, flush_after)
        checked = check_mcap(ours.read_bytes())

        # Exactly what was logged, per topic in the order logged, log time = publish time.
        by_topic = checked.by_topic()
        for topic, messages in expected.items():
            assert [(m.log_time, m.data) for m in by_topic[topic]] == messages, topic
            assert all(m.publish_time == m.log_time and m.sequence == 0 for m in by_topic[topic])
        logged_events = [
            (m.log_time, json.loads(m.data)) for m in by_topic[EVENTS_TOPIC]
        ]
        assert [
            (t, e["level"], e["name"], e["message"], e["file"], e["line"],
             e["timestamp"]["sec"] * 10**9 + e["timestamp"]["nsec"])
            for t, e in logged_events
        ] == [(*e, e[0]) for e in events]  # fmt: skip

        # The official reader, CRCs checked: the same messages as mcap.writer.Writer's file,
        # in file order and in log time order, and the same statistics and chunk boundaries.
        assert official_messages(ours, False) == official_messages(oracle, False)
        in_time_order = official_messages(ours, True)
        assert sorted(in_time_order) == sorted(official_messages(oracle, True))
        times = [m[1] for m in in_time_order]
        assert times == sorted(times)
        with open(ours, "rb") as f, open(oracle, "rb") as g:
            a, b = make_reader(f).get_summary(), make_reader(g).get_summary()
            assert a is not None and b is not None
            assert a.statistics == b.statistics
            assert [(c.message_start_time, c.message_end_time, sorted(c.message_index_offsets))
                    for c in a.chunk_indexes] == [
                (c.message_start_time, c.message_end_time, sorted(c.message_index_offsets))
                for c in b.chunk_indexes]  # fmt: skip
            assert {i: (c.topic, c.message_encoding, a.schemas[c.schema_id].data)
                    for i, c in a.channels.items()} == {
                i: (c.topic, c.message_encoding, b.schemas[c.schema_id].data)
                for i, c in b.channels.items()}  # fmt: skip
            f.seek(0)
            g.seek(0)
            meta = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
            assert meta == [(m.name, m.metadata) for m in make_reader(g).iter_metadata()]
            assert meta[-1][1]["messages"] == str(len(checked.messages))
        stream_records(ours)  # the data section CRC holds

        # The project's reader agrees.
        recording = open_recording(ours)
        for topic, messages in expected.items():
            assert recording.topics[topic].message_count == len(messages)
            np.testing.assert_array_equal(
                recording.columns(topic)["log_time_ns"], [t for t, _ in messages]
            )


# ---------------------------------------------------------------- edges
def test_a_recording_without_messages_is_valid_and_knows_its_channels(tmp_path):
    path = tmp_path / "empty.mcap"
    write_ours(path, setup_for(LAYOUTS, 0.75), [], set())
    checked = check_mcap(path.read_bytes())
    assert checked.messages == [] and checked.chunk_indexes == []
    assert [c.topic for c in checked.channels.values()] == [*TOPICS, EVENTS_TOPIC]
    assert checked.statistics.message_start_time == checked.statistics.message_end_time == 0
    # the channels are in the data section, so a linear reader sees them without a summary
    recording = open_recording(path)
    assert list(recording.topics) == [*TOPICS, EVENTS_TOPIC]
    assert recording.metadata[RECORDING_END_METADATA]["messages"] == "0"
    assert [(a.name, a.data) for a in recording.attachments] == [("config.yaml", b"a: 1\n")]


def test_a_ring_record_of_the_wrong_size_is_refused_not_misread(tmp_path):
    record, _ = ring_record(LAYOUTS, 0, T0, (1.0, 2))
    bad = RING_HEADER.pack(T0, 0, len(record) + 4) + record[RING_HEADER.size :] + b"\0" * 4
    with open(tmp_path / "bad.mcap", "wb") as out:
        writer = _FileWriter(out, setup_for(LAYOUTS, 0.75))
        with pytest.raises(ValueError, match="expected 32"):
            writer.add_batch(record + bad)
        with pytest.raises(ValueError, match="channel index 9"):
            writer.add_batch(RING_HEADER.pack(T0, 9, 16))


def test_the_checker_accepts_mcap_writer_files_and_catches_damage(tmp_path):
    """check_mcap is not vacuous: the reference library's file passes, damaged copies fail."""
    path = tmp_path / "ref.mcap"
    with open(path, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start("", "x")
        schema = w.register_schema("s", "ros2msg", b"uint8 flag\n")
        channel = w.register_channel("/b", "cdr", schema)
        for i in range(100):
            w.add_message(channel, T0 + i, bytes([0, 1, 0, 0, i]), T0 + i)
        w.add_metadata("m", {"k": "v"})
        w.finish()
    good = path.read_bytes()
    assert len(check_mcap(good).messages) == 100

    ours = tmp_path / "ours.mcap"
    records = [ring_record(LAYOUTS, 1, T0 + i * TICK, (i,))[0] for i in range(100)]
    write_ours(ours, setup_for(LAYOUTS, 0.75), [b"".join(records)], set())
    data = ours.read_bytes()
    check_mcap(data)
    with open(ours, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    (index,) = summary.chunk_indexes
    damaged = [
        # a message index entry's offset (the first entry after the chunk's index header)
        index.chunk_start_offset + index.chunk_length + 9 + 2 + 4 + 8,
        # a byte of the compressed chunk data (its CRC or decompression fails)
        index.chunk_start_offset + index.chunk_length - 10,
        # a byte of the summary offsets (the summary CRC fails)
        len(data) - 8 - 29 - 5,
        # the Header's library string (the data section CRC fails)
        8 + 9 + 4 + 4 + 2,
    ]
    for at in damaged:
        broken = bytearray(data)
        broken[at] ^= 0x01
        with pytest.raises(Exception):  # noqa: B017 - an assertion or a parse error
            check_mcap(bytes(broken))


# ---------------------------------------------------------------- through the processes
def tick_values(layout, k: int) -> tuple:
    """Deterministic, realistic-looking values of tick k for every field type."""
    out = []
    for j, (_, ftype) in enumerate(layout.fields):
        if ftype == "float64":
            out.append(np.sin(k * 1e-3 + j) * 0.7 + 1e-9 * k)
        elif ftype == "float32":
            out.append(float(np.float32(np.cos(k * 1e-3 * (j + 1)))))
        elif ftype == "int16":
            out.append((k * 7 + j) % 30000 - 15000)
        elif ftype == "uint32":
            out.append(k * 13 + j)
        elif ftype == "int32":
            out.append(k * 17 - 10_000 + j)
        else:
            out.append(k % 256 if ftype == "uint8" else bool(k & 1))
    return tuple(out)


def test_the_real_tick_topics_decode_with_mcap_ros2_and_pass_every_check(tmp_path):
    decoder = pytest.importorskip("mcap_ros2.decoder")
    path = tmp_path / "ticks.mcap"
    layouts = validate_topics(TICK_TOPICS)
    ticks = 3000
    with Recorder.open(path, TICK_TOPICS, {"run": {"k": "v"}}) as rec:
        handles = [rec.topic(layout.topic) for layout in layouts]
        for k in range(ticks):
            for handle, layout in zip(handles, layouts):
                rec.log(handle, T0 + k * TICK, tick_values(layout, k))
            if k % 250 == 17:
                rec.event(T0 + k * TICK, LogLevel.WARNING, "test", f"tick {k}")
    checked = check_mcap(path.read_bytes())
    assert checked.statistics.channel_message_counts == {1: ticks, 2: ticks, 3: 12}
    stream_records(path)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[decoder.DecoderFactory()])
        seen = {layout.topic: 0 for layout in layouts}
        fields = {layout.topic: layout for layout in layouts}
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=list(seen), log_time_order=True
        ):
            layout = fields[channel.topic]
            k = seen[channel.topic]
            assert message.log_time == T0 + k * TICK
            want = tick_values(layout, k)
            for (name, ftype), value in zip(layout.fields, want):
                got = getattr(decoded, name)
                if ftype == "float32":
                    assert np.float32(got) == np.float32(value), (channel.topic, k, name)
                else:
                    assert got == value, (channel.topic, k, name)
            seen[channel.topic] += 1
        assert seen == {layout.topic: ticks for layout in layouts}
        events = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[EVENTS_TOPIC])]
        assert [e["message"] for e in events] == [f"tick {k}" for k in range(17, ticks, 250)]


CHILD = textwrap.dedent(
    """
    import os, signal, sys
    sys.path.insert(0, {tests!r})
    from test_mcap_out import T0, TICK, TOPICS, LAYOUTS, tick_values
    from hil.recording import LogLevel, Recorder
    rec = Recorder.open(sys.argv[1], TOPICS)
    handles = [rec.topic(t) for t in TOPICS]
    for k in range({ticks}):
        for handle, layout in zip(handles, LAYOUTS):
            rec.log(handle, T0 + k * TICK, tick_values(layout, k))
        if k % 100 == 5:
            rec.event(T0 + k * TICK, LogLevel.INFO, "child", f"tick {{k}}")
    os.kill(os.getpid(), signal.SIGKILL)  # the loop dies; the writer finishes the file alone
    """
)


def test_a_file_finalised_by_the_writer_after_the_loop_died(tmp_path):
    path = tmp_path / "died.mcap"
    ticks = 2345
    script = CHILD.format(tests=str(Path(__file__).parent), ticks=ticks)
    child = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                           text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert child.returncode == -signal.SIGKILL, child.stderr
    deadline = time.monotonic() + 30
    while not path.read_bytes().endswith(b"\x89MCAP0\r\n"):  # the writer finishes the file
        assert time.monotonic() < deadline, "the writer did not finalise the file"
        time.sleep(0.05)
    checked = check_mcap(path.read_bytes())
    stream_records(path)
    by_topic = checked.by_topic()
    # A hand-off (every 50 ms of log time) starts at a tick's first record, so what the writer
    # got is every record of the first `kept` ticks: all but at most the last 50.
    kept = len(by_topic["/a"])
    assert ticks - 50 <= kept < ticks
    for index, layout in enumerate(LAYOUTS):
        messages = by_topic[layout.topic]
        assert [m.log_time for m in messages] == [T0 + k * TICK for k in range(kept)]
        assert [m.data for m in messages] == [
            ring_record(LAYOUTS, index, 0, tick_values(layout, k))[1] for k in range(kept)
        ]
    assert [json.loads(m.data)["message"] for m in by_topic[EVENTS_TOPIC]] == [
        f"tick {k}" for k in range(5, kept, 100)
    ]
    recording = open_recording(path)
    assert recording.metadata[RECORDING_END_METADATA]["end_reason"].startswith(
        "recorder vanished"
    )

