"""The codec against the spec: golden vectors both ways, the doc's tables, round trips."""

from __future__ import annotations

import json
import re
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from trms_link import codec, framing, messages
from trms_link.codec import (
    SCHEMA_HASH,
    SCHEMA_TEXT,
    SPECS,
    TO_HOST,
    Command,
    Deframer,
    MessageSpec,
    Sample,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode,
    encode_command,
    encode_frame,
    encode_sample,
    seq_diff,
    seq_newer,
)

DOCS = Path(__file__).resolve().parents[1] / "docs"
VECTORS = json.loads((DOCS / "protocol_vectors.json").read_text())
DOC = (DOCS / "protocol.md").read_text()
BY_NAME = {spec.name: spec for spec in SPECS}
RANGES = {"u8": (0, 2**8 - 1), "u16": (0, 2**16 - 1), "u32": (0, 2**32 - 1),
          "u64": (0, 2**64 - 1), "i16": (-(2**15), 2**15 - 1), "i32": (-(2**31), 2**31 - 1)}


def message(vector: dict) -> codec.Message:
    return BY_NAME[vector["message"]].cls(**vector["fields"])


def typed(msgs: list) -> list:
    """Records with their class: equal NamedTuples of two types are equal tuples."""
    return [(type(m), m) for m in msgs]


def cobs_reference(data: bytes) -> bytes:
    """Byte-by-byte COBS (the textbook loop), to check the codec's split-based one."""
    out, code_at, code = bytearray([0]), 0, 1
    for i, byte in enumerate(data):
        if byte:
            out.append(byte)
            code += 1
        if not byte or code == 0xFF:
            out[code_at] = code
            if not byte or i < len(data) - 1:
                code_at, code = len(out), 1
                out.append(0)
            else:
                return bytes(out)
    out[code_at] = code
    return bytes(out)


# --- golden vectors ----------------------------------------------------------------------


@pytest.mark.parametrize("vector", VECTORS["messages"], ids=lambda v: v["id"])
def test_golden_vector_encodes_to_its_bytes(vector):
    msg = message(vector)
    assert encode(msg).hex() == vector["wire"]
    assert cobs_encode(bytes.fromhex(vector["frame"])).hex() + "00" == vector["wire"]


@pytest.mark.parametrize("vector", VECTORS["messages"], ids=lambda v: v["id"])
def test_golden_vector_decodes_to_its_fields(vector):
    deframer = Deframer()
    assert typed(deframer.feed(bytes.fromhex(vector["wire"]))) == typed([message(vector)])
    assert deframer.counters.frames == 1 and deframer.counters.errors == 0
    frame = bytes.fromhex(vector["frame"])
    assert cobs_decode(bytes.fromhex(vector["wire"])[:-1]) == frame
    assert zlib.crc32(frame) == 0x2144DF1C  # the residue the spec promises


def test_hot_encoders_match_the_generic_one():
    sample = message(next(v for v in VECTORS["messages"] if v["id"] == "V9"))
    command = message(next(v for v in VECTORS["messages"] if v["id"] == "V8"))
    assert encode_sample(*sample) == encode(sample)
    assert encode_command(*command) == encode(command)


@pytest.mark.parametrize("vector", VECTORS["bad_frames"], ids=lambda v: v["id"])
def test_bad_frame_is_refused_counted_and_the_next_frame_still_arrives(vector):
    good = next(v for v in VECTORS["messages"] if v["id"] == "V8")
    deframer = Deframer()
    got = deframer.feed(bytes.fromhex(vector["wire"]) + bytes.fromhex(good["wire"]))
    assert typed(got) == typed([message(good)])
    counts = {k: getattr(deframer.counters, k)
              for k in ("cobs", "length", "crc", "unknown", "overflow")}
    assert counts == {k: int(k == vector["error"]) for k in counts}


def test_longer_payload_from_a_newer_minor_version_is_accepted():
    (vector,) = VECTORS["extended"]
    assert typed(Deframer().feed(bytes.fromhex(vector["wire"]))) == typed([message(vector)])


@pytest.mark.parametrize("case", VECTORS["cobs"], ids=lambda c: c["decoded"][:12] or "empty")
def test_cobs_vectors(case):
    decoded, encoded = bytes.fromhex(case["decoded"]), bytes.fromhex(case["encoded"])
    assert cobs_encode(decoded) == encoded
    assert cobs_decode(encoded) == decoded


def test_crc_check_value_and_schema_hash():
    assert f"0x{zlib.crc32(VECTORS['crc32_check']['ascii'].encode()):08x}" == \
        VECTORS["crc32_check"]["crc"] == "0xcbf43926"
    assert VECTORS["schema_text"] == SCHEMA_TEXT
    assert int(VECTORS["schema_hash"], 16) == SCHEMA_HASH == zlib.crc32(SCHEMA_TEXT.encode())


# --- the doc agrees with the JSON and with the table --------------------------------------


def doc_vectors() -> dict[str, dict[str, str]]:
    """``#### ID NAME: note`` headings followed by a block of ``key: value`` lines."""
    found = {}
    for m in re.finditer(r"^#### (\w+) (\w+): .*?\n\n```text\n(.*?)```", DOC, re.M | re.S):
        lines = dict(line.split(":", 1) for line in m.group(3).strip().splitlines())
        found[m.group(1)] = {"name": m.group(2), **{k: v.strip() for k, v in lines.items()}}
    return found


def test_doc_lists_exactly_the_json_vectors_with_the_same_bytes():
    doc = doc_vectors()
    json_vectors = VECTORS["messages"] + VECTORS["bad_frames"] + VECTORS["extended"]
    assert set(doc) == {v["id"] for v in json_vectors}
    for v in json_vectors:
        d = doc[v["id"]]
        assert d["wire"].replace(" ", "") == v["wire"], v["id"]
        if "frame" in v:
            assert d["frame"].replace(" ", "") == v["frame"], v["id"]
        if "fields" in v:
            assert d["name"] == v["message"]
            fields = dict(item.split("=") for item in d["fields"].split())
            assert {k: int(x, 0) for k, x in fields.items()} == v["fields"], v["id"]


def test_every_doc_vector_decodes():
    for vid, d in doc_vectors().items():
        got = Deframer().feed(bytes.fromhex(d["wire"]))
        assert len(got) == (0 if vid.startswith("B") else 1), vid


def test_doc_message_tables_are_the_codec_table():
    for spec in SPECS:
        m = re.search(rf"^### 0x{spec.type_id:02x} {spec.name}\n\n"
                      rf"Frame (\d+) bytes, wire (\d+) bytes\.\n\n(.*?)(?=^### |^## )",
                      DOC, re.M | re.S)
        assert m, spec.name
        frame_len = 3 + spec.payload_len + 4
        assert (int(m.group(1)), int(m.group(2))) == (frame_len, frame_len + 2)
        rows = re.findall(r"^\| (\d+) \| (\w+) \| (\w+) \|", m.group(3), re.M)
        expected, offset = [], 3
        for name, wire_type in zip(spec.cls._fields[1:], spec.field_types, strict=True):
            expected.append((str(offset), name, wire_type))
            offset += struct.calcsize("<" + messages._WIRE_TYPES[wire_type])
        assert rows == expected + ([(str(offset), "crc", "u32")] if expected else [])
    schema_block = re.search(r"```schema\n(.*?)```", DOC, re.S)
    assert schema_block and schema_block.group(1) == SCHEMA_TEXT
    assert f"0x{SCHEMA_HASH:08x}" in DOC.split("\n", 3)[2]


# --- properties --------------------------------------------------------------------------


def messages_of(spec: MessageSpec) -> st.SearchStrategy:
    values = [st.integers(*RANGES[t]) for t in spec.field_types]
    return st.builds(lambda seq, *v: spec.cls(seq, *v), st.integers(0, 0xFFFF), *values)


any_message = st.one_of(*(messages_of(spec) for spec in SPECS))


@given(any_message)
def test_every_message_type_round_trips(msg):
    wire = encode(msg)
    assert wire.index(0) == len(wire) - 1 and len(wire) <= codec.MAX_ENCODED + 1
    assert typed(Deframer().feed(wire)) == typed([msg])


@pytest.mark.parametrize("spec", [s for s in SPECS if s.field_types], ids=lambda s: s.name)
def test_a_frame_one_byte_short_is_a_length_error(spec):
    msg = spec.cls(0, *(RANGES[t][1] for t in spec.field_types))
    empty = encode_frame(spec.type_id, 0, b"")  # header + CRC only
    full = cobs_decode(encode(msg)[:-1])
    assert full is not None
    short = encode_frame(spec.type_id, 0, full[3:-5])
    assert decode_frame(short[:-1]) is codec.DecodeError.LENGTH
    assert decode_frame(empty[:-1]) is codec.DecodeError.LENGTH


@given(st.binary(max_size=1200))
def test_cobs_round_trips_and_matches_the_textbook_loop(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert len(encoded) <= len(data) + len(data) // 254 + 1
    assert encoded == cobs_reference(data)
    assert cobs_decode(encoded) == data


@pytest.mark.parametrize("bad", [b"", b"\x03\x01", b"\x02\x00", b"\x05\x01\x02"])
def test_cobs_decode_refuses_malformed_input(bad):
    assert cobs_decode(bad) is None


def test_wrong_direction_is_unknown():
    deframer = Deframer(TO_HOST)
    assert deframer.feed(encode(Command(1, 2, 3, 4, 5))) == []
    assert deframer.counters.unknown == 1


def test_out_of_range_field_refuses_to_encode():
    with pytest.raises(struct.error):
        encode(Command(1, 2, 3, 40_000, 0))


def test_message_table_mistakes_fail_at_definition():
    with pytest.raises(TypeError, match="field types"):
        MessageSpec(0x05, "COMMAND", Command, ("u32",))
    with pytest.raises(TypeError, match="another message"):
        MessageSpec(0x06, "COMMAND", Command, ("u32", "u16", "i16", "i16"))
    with pytest.raises(TypeError, match="does not fit"):
        MessageSpec(0x85, "SAMPLE", Sample, ("u64",) * 9)


@given(st.integers(0, 0xFFFF), st.integers(1, 0x7FFF))
def test_seq_newer_across_wrap_around(a, d):
    b = (a + d) & 0xFFFF
    assert seq_newer(b, a) and not seq_newer(a, b)
    assert seq_diff(b, a) == d and seq_diff(a, b) == -d


@given(st.integers(0, 0xFFFF))
def test_seq_half_way_and_equal_are_not_newer(a):
    assert not seq_newer(a, a)
    assert not seq_newer((a + 0x8000) & 0xFFFF, a) and not seq_newer(a, (a + 0x8000) & 0xFFFF)
    assert seq_newer(0, 0xFFFF) and seq_diff(0, 0xFFFF) == 1


# --- the C and pure-Python COBS paths -------------------------------------------------------
# The codec stuffs frames with the ``cobs`` package's C extension when it is built, and falls
# back to its own loop otherwise; both must put the same bytes on the wire and refuse the same
# frames.

needs_c = pytest.mark.skipif(not codec.ACCELERATED, reason="cobs C extension not built")


@needs_c
@given(st.binary(max_size=codec.MAX_FRAME - 4))
def test_c_and_python_framing_write_the_same_bytes(body):
    assert framing._wire_c(body) == framing._wire_py(body)
    assert framing._wire_py(body) == cobs_reference(body + struct.pack("<I", zlib.crc32(body))) \
        + b"\0"


def _unstuff_or_none(unstuff, data):
    try:
        return bytes(unstuff(data))
    except codec._COBS_ERRORS:
        return None


@needs_c
@given(st.one_of(
    st.binary(min_size=1, max_size=codec.MAX_ENCODED),
    st.binary(max_size=codec.MAX_FRAME).map(cobs_encode),
    st.tuples(st.binary(max_size=codec.MAX_FRAME).map(cobs_encode),
              st.integers(0, 200), st.integers(0, 255))
      .map(lambda t: t[0][:t[1] % len(t[0])] + bytes((t[2],)) + t[0][t[1] % len(t[0]) + 1:]),
))
def test_c_and_python_unstuffing_agree_on_any_input(data):
    assert _unstuff_or_none(framing._unstuff_py, data) == _unstuff_or_none(codec._unstuff, data)
    assert _unstuff_or_none(framing._unstuff_py, data) == cobs_decode(data)


@pytest.fixture
def pure_python_codec(monkeypatch):
    monkeypatch.setattr(codec, "_wire", framing._wire_py)
    monkeypatch.setattr(codec, "_unstuff", framing._unstuff_py)
    monkeypatch.setattr(codec, "_COBS_ERRORS", (ValueError,))


@pytest.mark.usefixtures("pure_python_codec")
def test_pure_python_fallback_passes_the_golden_vectors():
    for vector in VECTORS["messages"]:
        msg = message(vector)
        assert encode(msg).hex() == vector["wire"], vector["id"]
        assert typed(Deframer().feed(bytes.fromhex(vector["wire"]))) == typed([msg])
    good = next(v for v in VECTORS["messages"] if v["id"] == "V8")
    for vector in VECTORS["bad_frames"]:
        deframer = Deframer()
        got = deframer.feed(bytes.fromhex(vector["wire"]) + bytes.fromhex(good["wire"]))
        assert typed(got) == typed([message(good)]), vector["id"]
        assert getattr(deframer.counters, vector["error"]) == 1, vector["id"]
        assert deframer.counters.errors == 1, vector["id"]
