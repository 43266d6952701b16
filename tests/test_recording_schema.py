"""Topic declarations: validation, ros2msg text, CDR layout, the docs table."""

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.recording.schema import (
    CDR_LE_HEADER,
    FIELD_TYPES,
    TopicLayout,
    cdr_dtype,
    cdr_layout,
    parse_ros2msg,
    schema_name_for,
)

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "recording.md"


def test_layout_aligns_each_field_to_its_size_after_the_cdr_header():
    layout = TopicLayout.build(
        "/trms/measurement",
        [("a", "uint8"), ("b", "float64"), ("c", "int16"), ("d", "bool"), ("e", "float32")],
    )
    # body offsets 0, 8, 16, 18, 20 (+4 for the header); size 4 + 24
    assert layout.field_offsets == (4, 12, 20, 22, 24)
    assert layout.cdr_size == 28
    assert layout.schema_text == "uint8 a\nfloat64 b\nint16 c\nbool d\nfloat32 e\n"
    assert layout.schema_name == "trms_hil/msg/TrmsMeasurement"
    packed = struct.pack(layout.cdr_format, CDR_LE_HEADER, 7, 1.5, -3, True, 2.5)
    assert packed[:4] == b"\x00\x01\x00\x00"
    assert packed[12:20] == struct.pack("<d", 1.5)


@pytest.mark.parametrize(
    "topic, fields, match",
    [
        ("/t", [("Yaw", "float64")], "not a valid ros2msg name"),
        ("/t", [("yaw__rad", "float64")], "not a valid ros2msg name"),
        ("/t", [("yaw_", "float64")], "not a valid ros2msg name"),
        ("/t", [("2yaw", "float64")], "not a valid ros2msg name"),
        ("/t", [("yaw", "double")], "has type 'double'"),
        ("/t", [("yaw", "float64"), ("yaw", "int32")], "declared twice"),
        ("/t", [("log_time_ns", "int32")], "reserved"),
        ("/t", [], "at least one field"),
        ("t", [("yaw", "float64")], "'/lower_snake'"),
        ("/Trms", [("yaw", "float64")], "'/lower_snake'"),
        ("/events", [("yaw", "float64")], "reserved for events"),
    ],
)
def test_bad_declarations_are_refused_with_the_reason(topic, fields, match):
    with pytest.raises(ValueError, match=re.escape(match)):
        TopicLayout.build(topic, fields)


field_lists = st.lists(st.sampled_from(sorted(FIELD_TYPES)), min_size=1, max_size=12).map(
    lambda types: [(f"f{i}", t) for i, t in enumerate(types)]
)


@given(field_lists, st.randoms(use_true_random=False))
def test_struct_format_and_numpy_dtype_agree_on_every_layout(fields, rnd):
    fmt, offsets, size = cdr_layout(fields)
    assert struct.calcsize(fmt) == size
    for (_, ftype), off in zip(fields, offsets, strict=True):
        assert (off - 4) % FIELD_TYPES[ftype][1] == 0
    values = []
    for _, ftype in fields:
        if ftype == "bool":
            values.append(rnd.random() < 0.5)
        elif ftype.startswith("float"):
            values.append(float(np.float32(rnd.uniform(-1e3, 1e3))))
        else:
            info = np.iinfo(FIELD_TYPES[ftype][2])
            values.append(rnd.randint(int(info.min), int(info.max)))
    decoded = np.frombuffer(struct.pack(fmt, CDR_LE_HEADER, *values), dtype=cdr_dtype(fields))
    assert [decoded[name][0].item() for name, _ in fields] == values


def test_parse_ros2msg_reads_back_flat_schemas_and_rejects_others():
    fields = [("yaw_rad", "float64"), ("enc", "int32")]
    text = TopicLayout.build("/t", fields).schema_text
    assert parse_ros2msg("# comment\n" + text + "int32 MODE_A=1\n") == fields
    assert parse_ros2msg("float64[3] v\n") is None
    assert parse_ros2msg("string s\n") is None
    assert parse_ros2msg("geometry_msgs/Vector3 v\n") is None


def test_schema_names_are_ros2_style():
    assert schema_name_for("/trms/controller_state") == "trms_hil/msg/TrmsControllerState"


def test_docs_topic_table_is_the_generated_one():
    from hil.tick_topics import fields_markdown

    text = DOC.read_text()
    start = text.index("<!-- topics-table:start -->") + len("<!-- topics-table:start -->\n")
    end = text.index("<!-- topics-table:end -->")
    assert text[start:end] == fields_markdown()
