"""``hil view``: a recording played back to Foxglove with its time range (playback control).

The server (:class:`hil.recording.live.LiveServer`) advertises the recording's channels as the
file has them, so the layout that shows a live run shows an old recording the same way, and
offers Foxglove's playback control over the recording's time range: play, pause, speed and
seek on the app's timeline. :class:`Player` keeps the playback position; :meth:`Player.run`
publishes, every few milliseconds, the messages whose log time the position has passed, in
log-time order, and tells the clients the current time. A slow client loses messages, as in
a live run (the SDK's per-client backlog).
"""

from __future__ import annotations

import bisect
import threading
import time
from typing import Any

import numpy as np

from hil.recording.live import ChannelSpec, LiveServer
from hil.recording.reader import Recording
from hil.recording.schema import EVENTS_TOPIC

__all__ = ["Player", "STEP_S"]

STEP_S = 0.01
"""How often the player publishes what is due and broadcasts the time [s]."""


class Player:
    """The playback state of one recording, and what the server asks of it.

    Parameters
    ----------
    recording : Recording
        An open recording (:func:`hil.recording.open_recording`); its messages are served.
    loop : bool
        At the end, start again from the beginning instead of stopping there.
    playing : bool
        Start playing at once (else paused at the start until a client presses play).
    """

    def __init__(self, recording: Recording, *, loop: bool = False, playing: bool = True):
        self.specs: list[ChannelSpec] = []
        times, channels, datas = [], [], []
        for topic, info in recording.topics.items():
            index = len(self.specs)
            self.specs.append(ChannelSpec(topic, info.schema_name, info.schema_encoding,
                                          info.schema_text.encode(), info.message_encoding,
                                          per_tick=topic != EVENTS_TOPIC))
            for log_time, data in recording.raw_messages(topic):
                times.append(log_time)
                channels.append(index)
                datas.append(bytes(data))
        if not times:
            raise ValueError(f"{recording.path}: no messages to play")
        order = np.argsort(np.asarray(times, dtype=np.uint64), kind="stable")
        self.times = [times[i] for i in order]
        self.channels = [channels[i] for i in order]
        self.datas = [datas[i] for i in order]
        self.time_range = (self.times[0], self.times[-1])
        self.loop = loop
        self.server: LiveServer | None = None
        self._lock = threading.Lock()
        self._playing = playing
        self._speed = 1.0
        self._position = 0  # index of the next message to publish
        self._anchor_log = self.times[0]  # the playback time at _anchor_wall
        self._anchor_wall = time.monotonic()
        self._ended = False
        self._did_seek = False

    # ------------------------------------------------------------------ called by the server
    def control(self, request: Any):
        """Play, pause, speed and seek from a client (the SDK's PlaybackControlRequest)."""
        from foxglove.websocket import PlaybackCommand

        with self._lock:
            now = self._now()
            if request.seek_time is not None:
                now = min(max(int(request.seek_time), self.time_range[0]), self.time_range[1])
                self._position = bisect.bisect_left(self.times, now)
                self._did_seek = True
                self._ended = False
                if self.server is not None:
                    self.server.rewind()
            if request.playback_speed and request.playback_speed > 0:
                self._speed = float(request.playback_speed)
            self._playing = request.playback_command == PlaybackCommand.Play
            if self._playing and self._ended:  # play after the end: from the start
                now, self._position = self.time_range[0], 0
                self._ended, self._did_seek = False, True
            self._anchor_log, self._anchor_wall = now, time.monotonic()
            return self._state(request.request_id)

    # ------------------------------------------------------------------ the player
    def _now(self) -> int:
        """The playback time [ns of log time] (call with the lock held)."""
        if not self._playing:
            return self._anchor_log
        elapsed = (time.monotonic() - self._anchor_wall) * self._speed
        return min(self._anchor_log + round(elapsed * 1e9), self.time_range[1])

    def _state(self, request_id: str | None):
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = (PlaybackStatus.Ended if self._ended else
                  PlaybackStatus.Playing if self._playing else PlaybackStatus.Paused)
        did_seek, self._did_seek = self._did_seek, False
        return PlaybackState(status=status, current_time=self._now(),
                             playback_speed=self._speed, did_seek=did_seek,
                             request_id=request_id)

    def run(self, server: LiveServer, stop: threading.Event) -> None:
        """Publish what is due every :data:`STEP_S` until ``stop`` is set."""
        self.server = server
        while not stop.wait(STEP_S):
            with self._lock:
                now = self._now()
                start = self._position
                end = bisect.bisect_right(self.times, now, lo=start)
                self._position = end
                ended = end == len(self.times) and self._playing
                if ended and self.loop:
                    self._position, self._did_seek = 0, True
                    self._anchor_log, self._anchor_wall = self.time_range[0], time.monotonic()
                elif ended:
                    self._playing, self._ended = False, True
                    self._anchor_log = self.time_range[1]
                state = self._state(None) if ended else None
            # Published outside the lock: a client's request (an SDK thread) never waits on it.
            log, times, channels, datas = server.log, self.times, self.channels, self.datas
            for i in range(start, end):
                log(channels[i], datas[i], times[i])
            if server.server is None:
                return
            server.server.broadcast_time(now)
            if state is not None:
                if self.loop:
                    server.rewind()
                server.server.broadcast_playback_state(state)
