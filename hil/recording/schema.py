"""Per-tick topic layouts: validation, ros2msg schema text, CDR packing and numpy decoding.

A topic is declared once, before the loop starts, as an ordered list of ``(field_name, type)``
pairs. From that list this module derives everything the recorder, the writer process and the
reader need: the ros2msg schema text Foxglove parses, one precompiled :class:`struct.Struct`
that packs a whole record (ring header + CDR message) in one call, and a numpy dtype that decodes
many messages at once.

CDR layout (XCDR1, little endian, as ROS 2 and Foxglove expect): a 4-byte encapsulation header
``00 01 00 00``, then each field in declaration order, aligned to its own size counted from the
byte after the header, with no trailing padding.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FIELD_TYPES",
    "EVENTS_TOPIC",
    "RESERVED_FIELD",
    "TopicLayout",
    "TopicSpec",
    "cdr_dtype",
    "cdr_layout",
    "validate_topics",
    "parse_ros2msg",
    "schema_name_for",
    "topics_markdown_table",
]

# ros2msg type -> (struct code, size in bytes, numpy dtype). Sizes are also the CDR alignment.
FIELD_TYPES: dict[str, tuple[str, int, str]] = {
    "float64": ("d", 8, "<f8"),
    "float32": ("f", 4, "<f4"),
    "int32": ("i", 4, "<i4"),
    "uint32": ("I", 4, "<u4"),
    "int16": ("h", 2, "<i2"),
    "uint8": ("B", 1, "u1"),
    "bool": ("?", 1, "?"),
}

#: Topic of the foxglove.Log event channel; no per-tick topic may use it.
EVENTS_TOPIC = "/events"
#: Column name the reader adds for each message's log time; no field may use it.
RESERVED_FIELD = "log_time_ns"

#: A topic declaration: ordered ``(field_name, type)`` pairs.
TopicSpec = Sequence[tuple[str, str]]

# ROS 2 field names: lower case letter first, then lower case letters, digits and single
# underscores, not ending in an underscore.
_FIELD_NAME = re.compile(r"^[a-z](?:_?[a-z0-9])*$")
_TOPIC_NAME = re.compile(r"^(?:/[a-z](?:_?[a-z0-9])*)+$")

# Ring record header, shared by the recorder (which writes it) and the writer process: log time
# [ns, uint64 as in MCAP], channel index [uint32], record length incl. this header [bytes, uint32].
RING_HEADER = struct.Struct("<QII")
# CDR encapsulation header 00 01 00 00 (CDR_LE) read as a little-endian uint32.
CDR_LE_HEADER = 0x0100
CDR_HEADER_SIZE = 4


def schema_name_for(topic: str) -> str:
    """ros2msg schema name of a topic: ``/trms/measurement`` -> ``trms_hil/msg/TrmsMeasurement``."""
    words = re.split(r"[/_]", topic.strip("/"))
    return "trms_hil/msg/" + "".join(w[:1].upper() + w[1:] for w in words if w)


@dataclass(frozen=True)
class TopicLayout:
    """Everything derived from one topic declaration.

    Attributes
    ----------
    topic : str
        Topic name, e.g. ``/trms/measurement``.
    fields : tuple of (str, str)
        The declared ``(field_name, type)`` pairs, in order.
    schema_name : str
        ros2msg schema name (``trms_hil/msg/...``).
    schema_text : str
        ros2msg schema text: one ``type name`` line per field.
    cdr_format : str
        :mod:`struct` format of the CDR message, header included (``<I`` then the fields with
        explicit ``x`` alignment padding).
    cdr_size : int
        Bytes in one CDR message, header included.
    field_offsets : tuple of int
        Byte offset of each field inside the CDR message, header included.
    """

    topic: str
    fields: tuple[tuple[str, str], ...]
    schema_name: str
    schema_text: str
    cdr_format: str
    cdr_size: int
    field_offsets: tuple[int, ...]

    @classmethod
    def build(cls, topic: str, fields: TopicSpec) -> TopicLayout:
        """Validate a declaration and derive its layout; raises ValueError on a bad name/type."""
        if not _TOPIC_NAME.match(topic):
            raise ValueError(
                f"topic {topic!r}: use '/lower_snake' path segments, e.g. '/trms/measurement'"
            )
        if topic == EVENTS_TOPIC:
            raise ValueError(f"topic {topic!r} is reserved for events")
        pairs = tuple((str(name), str(ftype)) for name, ftype in fields)
        if not pairs:
            raise ValueError(f"topic {topic!r}: declare at least one field")
        seen: set[str] = set()
        for name, ftype in pairs:
            if not _FIELD_NAME.match(name):
                raise ValueError(
                    f"topic {topic!r}: field {name!r} is not a valid ros2msg name "
                    "(lower_snake: a-z first, then a-z, 0-9 and single underscores)"
                )
            if name == RESERVED_FIELD:
                raise ValueError(f"topic {topic!r}: field name {name!r} is reserved")
            if name in seen:
                raise ValueError(f"topic {topic!r}: field {name!r} declared twice")
            seen.add(name)
            if ftype not in FIELD_TYPES:
                raise ValueError(
                    f"topic {topic!r}: field {name!r} has type {ftype!r}; "
                    f"expected one of {', '.join(FIELD_TYPES)}"
                )
        fmt, offsets, size = cdr_layout(pairs)
        return cls(
            topic=topic,
            fields=pairs,
            schema_name=schema_name_for(topic),
            schema_text="".join(f"{ftype} {name}\n" for name, ftype in pairs),
            cdr_format=fmt,
            cdr_size=size,
            field_offsets=offsets,
        )

    @property
    def record_struct(self) -> struct.Struct:
        """Struct packing one ring record: ring header, CDR header, fields.

        Arguments of ``pack_into``: log time [ns], channel index, record length,
        :data:`CDR_LE_HEADER`, then the field values in declaration order.
        """
        return struct.Struct(RING_HEADER.format + self.cdr_format[1:])


def cdr_layout(fields: TopicSpec) -> tuple[str, tuple[int, ...], int]:
    """CDR layout of flat primitive fields of :data:`FIELD_TYPES` (names are not checked).

    Returns
    -------
    fmt : str
        :mod:`struct` format of the whole message: ``<I`` for the CDR header, then the fields
        with explicit ``x`` alignment padding.
    offsets : tuple of int
        Byte offset of each field in the message, header included.
    size : int
        Bytes in the message, header included.
    """
    fmt = "<I"
    offset = 0  # counted from the byte after the CDR header, as CDR aligns
    offsets = []
    for _, ftype in fields:
        code, size, _ = FIELD_TYPES[ftype]
        pad = -offset % size
        fmt += "x" * pad + code
        offset += pad
        offsets.append(CDR_HEADER_SIZE + offset)
        offset += size
    return fmt, tuple(offsets), CDR_HEADER_SIZE + offset


def cdr_dtype(fields: TopicSpec, prefix: int = 0) -> np.dtype:
    """Structured numpy dtype of one CDR message of ``fields``, starting ``prefix`` bytes in."""
    _, offsets, size = cdr_layout(fields)
    return np.dtype(
        {
            "names": [name for name, _ in fields],
            "formats": [FIELD_TYPES[ftype][2] for _, ftype in fields],
            "offsets": [prefix + off for off in offsets],
            "itemsize": prefix + size,
        }
    )


def validate_topics(topics: Mapping[str, TopicSpec]) -> list[TopicLayout]:
    """Layouts of all declared topics, in declaration order; raises ValueError on any mistake."""
    if not topics:
        raise ValueError("declare at least one topic")
    return [TopicLayout.build(topic, fields) for topic, fields in topics.items()]


def parse_ros2msg(text: str) -> list[tuple[str, str]] | None:
    """``(field_name, type)`` pairs of a flat ros2msg schema, or None if it is not flat.

    Flat means every line is a primitive field of :data:`FIELD_TYPES` (comments, blank lines and
    constants are skipped); arrays, strings and nested messages make the schema not flat.
    """
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("="):  # separator before dependent message definitions
            return None
        if "=" in line:
            continue  # a constant, "int32 MODE_A=1"
        parts = line.split()
        if len(parts) < 2 or parts[0] not in FIELD_TYPES:
            return None
        fields.append((parts[1], parts[0]))
    return fields


def topics_markdown_table(topics: Mapping[str, TopicSpec]) -> str:
    """Markdown table of the per-tick topics: one row per field, with its CDR byte offset.

    The table is what ``docs/recording.md`` shows for the topics the lead declares; a test
    regenerates it and compares, so the document cannot drift from the code.
    """
    lines = [
        "| topic | schema | field | type | CDR offset [bytes] |",
        "|---|---|---|---|---|",
    ]
    for layout in validate_topics(topics):
        for (name, ftype), offset in zip(layout.fields, layout.field_offsets, strict=True):
            lines.append(
                f"| `{layout.topic}` | `{layout.schema_name}` | `{name}` | {ftype} | {offset} |"
            )
    return "\n".join(lines) + "\n"
