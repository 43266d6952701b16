"""Damaged recordings say so (issue "nothing lost", items 7-9): a damaged chunk is reported
with the ticks it cost, ``replay --verify`` never calls a gap in the data a difference in the
controller nor passes on nothing, and no byte flip anywhere makes report, replay or recover
end in a traceback or leave a partial output."""

from __future__ import annotations

import contextlib
import io
import json
import random
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from runtime_support import SIM1, cli, sets

from hil.cli import main
from hil.recording import open_recording


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("flip") / "short.mcap"
    code, _, err = cli("simulate", SIM1, *sets("scenario.duration_s=0.1"), "-o", str(path))
    assert code == 0, err
    return path


@pytest.fixture(scope="module")
def three_chunks(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("chunks") / "three.mcap"
    code, _, err = cli("simulate", SIM1, *sets("scenario.duration_s=2"), "-o", str(path))
    assert code == 0, err
    with open(path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) >= 3
    return path


def _flip_in_chunk(src: Path, dst: Path, which: int) -> None:
    with open(src, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[which]
    data = bytearray(src.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x10
    dst.write_bytes(bytes(data))


def _quiet(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def test_a_damaged_chunk_is_reported_with_the_ticks_it_cost(three_chunks, tmp_path):
    damaged = tmp_path / "damaged.mcap"
    _flip_in_chunk(three_chunks, damaged, 1)
    code, out, err = cli("report", str(damaged), "--json")
    assert code == 0
    rep = json.loads(out)
    assert rep["damaged"] and "chunk at byte" in rep["damaged"][0]
    assert 0 < rep["missing_ticks"] < 2000 and rep["ticks"] == 2000
    assert "damaged parts skipped" in err and "missing from the file" in err


def test_verify_reports_a_gap_in_the_data_not_a_difference(three_chunks, tmp_path):
    damaged = tmp_path / "damaged.mcap"
    _flip_in_chunk(three_chunks, damaged, 1)
    code, out, err = cli("replay", str(damaged), "--verify", "--json")
    assert code == 1
    assert "differ" not in err
    assert "cannot be verified" in err and "the file lacks ticks" in err
    res = json.loads(out)
    assert not res["identical"] and res["first_difference"] is None
    assert res["compared_ticks"] == res["missing_ticks"][0] > 0


def test_verify_fails_when_it_compared_nothing(short_recording, tmp_path):
    """The only chunk of a 100-tick recording is damaged: no tick has a command left. Zero
    compared ticks used to pass as identical."""
    damaged = tmp_path / "empty.mcap"
    _flip_in_chunk(short_recording, damaged, 0)
    code, out, err = cli("replay", str(damaged), "--verify", "--json")
    assert code == 1 and "nothing to compare" in err
    assert json.loads(out)["identical"] is False


def _rewrite(src: Path, dst: Path, *, metadata=None, extra_event: bytes | None = None) -> None:
    """A copy of ``src`` with metadata records replaced and an extra /events message."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        writer = Writer(out)
        writer.start()
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                      for sid, s in summary.schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                    schema_ids.get(c.schema_id, 0), c.metadata)
                       for cid, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages():
            writer.add_message(channel_ids[channel.id], message.log_time, message.data,
                               message.publish_time)
        if extra_event is not None:
            events = next(cid for cid, c in summary.channels.items() if c.topic == "/events")
            writer.add_message(channel_ids[events], 1, extra_event, 1)
        for record in reader.iter_metadata():
            data = (metadata or {}).get(record.name, record.metadata)
            writer.add_metadata(record.name, data)
        writer.finish()


@pytest.mark.parametrize("resolved, needle", [
    ("[1, 2]", "a list, not a mapping"),
    ('"paper_sim1"', "a str, not a mapping"),
    ("{not json", "damaged: not JSON"),
])
def test_an_edited_recorded_config_is_one_line(short_recording, tmp_path, resolved, needle):
    with open(short_recording, "rb") as f:
        config = next(m for m in make_reader(f).iter_metadata() if m.name == "config")
    edited = tmp_path / "edited.mcap"
    _rewrite(short_recording, edited, metadata={"config": {**config.metadata,
                                                            "resolved_json": resolved}})
    for command in ("report", "replay"):
        code, _, err = cli(command, str(edited))
        assert code == 2 and needle in err and "Traceback" not in err, (command, err)


def test_a_damaged_event_is_skipped_with_a_warning(short_recording, tmp_path):
    edited = tmp_path / "events.mcap"
    _rewrite(short_recording, edited, extra_event=b"{not json \xff")
    code, out, err = cli("report", str(edited), "--json")
    assert code == 0 and "a damaged JSON message skipped" in json.loads(out)["damaged"][0]
    assert open_recording(edited).columns("/trms/sample")["tick"].size == 100


def test_four_hundred_byte_flips_end_in_a_clear_message_never_a_traceback(short_recording,
                                                                          tmp_path):
    """The campaign of the issue, seeded: 1-3 random bit flips per trial anywhere in a
    recording; report, replay --verify and recover each end in an exit code (0 with the rest
    read and a warning, 1 verify failed, 2 unusable file), and recover never leaves a partial
    output."""
    rng = random.Random(20261216)
    data = short_recording.read_bytes()
    work = tmp_path / "f.mcap"
    fixed = tmp_path / "fixed.mcap"
    codes: dict[tuple[str, int], int] = {}
    for _ in range(400):
        b = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        work.write_bytes(bytes(b))
        fixed.unlink(missing_ok=True)
        for args in (("report", str(work), "--json"), ("replay", str(work), "--verify"),
                     ("recover", str(work), "-o", str(fixed))):
            code, _, err = _quiet(*args)  # any exception fails the test here
            assert code in (0, 1, 2), (args, code, err)
            assert "Traceback" not in err
            codes[(args[0], code)] = codes.get((args[0], code), 0) + 1
            if args[0] == "recover":
                assert not list(tmp_path.glob(".fixed.mcap.partial-*"))
                if code == 0:
                    open_recording(fixed)  # a finalised file that reads
    # The flips did damage: every command met files it had to refuse or warn about.
    assert codes.get(("report", 2), 0) > 20 and codes.get(("replay", 1), 0) > 100
