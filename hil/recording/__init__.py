"""Recording every tick to MCAP (Foxglove-viewable, bit-exact) and reading it back.

* :class:`Recorder` - the loop side: ``Recorder.open(path, topics, metadata, attachments)``,
  ``rec.log(rec.topic(name), log_time_ns, values)``, ``rec.event(...)``, ``rec.close()``;
* :func:`open_recording` - columns per topic, events, metadata, attachments; reads files cut
  short by a killed process;
* :func:`recover` - rewrites a cut file as a valid one (``hil recover``);
* :func:`topics_markdown_table` - the topic/field table of ``docs/recording.md``.

See ``docs/recording.md`` for the file layout.
"""

from hil.recording.reader import (
    Event,
    Recording,
    RecoverStats,
    TopicInfo,
    TruncatedRecordingWarning,
    open_recording,
    recover,
)
from hil.recording.recorder import Attachment, LogLevel, Recorder, Topic
from hil.recording.schema import FIELD_TYPES, TopicSpec, topics_markdown_table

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
    "open_recording",
    "recover",
    "topics_markdown_table",
]
