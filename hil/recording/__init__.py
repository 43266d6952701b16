"""Recording every tick to MCAP (Foxglove-viewable, bit-exact) and reading it back.

* :class:`Recorder` - the loop side: ``Recorder.open(path, topics, metadata, attachments)``,
  ``rec.log(rec.topic(name), log_time_ns, values)``, ``rec.event(...)``, ``rec.close()``;
* :func:`open_recording` - columns per topic, events, metadata, attachments; reads files cut
  short by a killed process;
* :func:`recover` - rewrites a cut file as a valid one (``hil recover``);
* :func:`topics_markdown_table` - the topic/field table of ``docs/recording.md``.

Modules, in the order the data flows: :mod:`~hil.recording.schema` (topic layouts),
:mod:`~hil.recording.recorder` (the loop side), :mod:`~hil.recording.spawn` (starts the
writer process), :mod:`~hil.recording.handoff` (what the two say to each other),
:mod:`~hil.recording.writer` (the writer process), :mod:`~hil.recording.mcap_out` (the MCAP
records it writes); reading back: :mod:`~hil.recording.scan` (the records of a file, cut or
damaged), :mod:`~hil.recording.reader`, :mod:`~hil.recording.repair` (``recover``).
See ``docs/recording.md`` for the file layout.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hil.recording.handoff import Attachment, LogLevel
    from hil.recording.reader import (
        DamagedRecordingWarning,
        Event,
        Recording,
        TopicInfo,
        TruncatedRecordingWarning,
        open_recording,
    )
    from hil.recording.recorder import Recorder, Topic
    from hil.recording.repair import RecoverStats, recover
    from hil.recording.schema import FIELD_TYPES, TopicSpec, topics_markdown_table

# Imported on first use (PEP 562): the writer process (``python -m hil.recording.writer``)
# imports this package first, and it needs neither the reader nor what the reader imports
# (lz4, mcap.writer): at its start-up, ~60 ms of CPU on a 2 vCPU VM.
_MODULE_OF = {
    **dict.fromkeys(
        [
            "Event",
            "Recording",
            "TopicInfo",
            "TruncatedRecordingWarning",
            "DamagedRecordingWarning",
            "open_recording",
        ],
        "hil.recording.reader",
    ),
    **dict.fromkeys(["RecoverStats", "recover"], "hil.recording.repair"),
    **dict.fromkeys(["Attachment", "LogLevel"], "hil.recording.handoff"),
    **dict.fromkeys(["Recorder", "Topic"], "hil.recording.recorder"),
    **dict.fromkeys(["FIELD_TYPES", "TopicSpec", "topics_markdown_table"], "hil.recording.schema"),
}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_MODULE_OF])


__all__ = [
    "FIELD_TYPES",
    "Attachment",
    "Event",
    "LogLevel",
    "Recorder",
    "Recording",
    "RecoverStats",
    "Topic",
    "TopicInfo",
    "TopicSpec",
    "TruncatedRecordingWarning",
    "DamagedRecordingWarning",
    "open_recording",
    "recover",
    "topics_markdown_table",
]
