"""The live view: the recording's channels on a Foxglove WebSocket server (``foxglove-sdk``).

A :class:`LiveServer` advertises the channels of a recording (each per-tick topic with its
ros2msg schema and CDR encoding, and ``/events`` as foxglove.Log JSON) and publishes messages
as raw bytes with their log times, exactly the bytes the MCAP file holds. Two users:

* the writer process (``python -m hil.recording.writer``, a run's ``--live``): each batch the
  loop hands over is published by :class:`RingPublisher` before it goes to the file, so the
  server never runs in the loop's process, and the loop never waits for it;
* ``hil view`` (:mod:`hil.recording.playback`): a recording played back with its time range.

Clients that read slowly lose messages, the server never waits for them: the SDK keeps a
bounded queue per client (:data:`BACKLOG` messages) and drops its oldest data messages when it
is full; a client whose control messages back up is disconnected.

Decimation: the parameter ``live.rate_hz`` (Foxglove's Parameters panel, or any client with the
Parameters capability) caps the messages per second of each per-tick topic; 0, the default,
publishes every tick. The protocol has no per-subscription rate, so the cap is the server's,
for every client. Events are never decimated.

Live inputs (``--allow-live-changes``, :class:`LiveInputs`): the keys a run lets clients
change are parameters too, and a client may also publish ``{"key", "value"}`` JSON on a
channel it advertises (topic :data:`CHANGES_TOPIC`). Each is validated here, in the writer
process, by the run's validator, and an accepted one goes to the loop over a small pipe the
loop polls; a refused one is recorded as an event, and told to the clients as a status.

``foxglove-sdk`` is an optional dependency (the ``live`` extra): it is imported only here, when
a server starts.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hil.errors import UsageError
from hil.recording.schema import RING_HEADER, TopicLayout

__all__ = ["BACKLOG", "CHANGES_TOPIC", "DEFAULT_HOST", "DEFAULT_PORT", "RATE_PARAMETER",
           "ChannelSpec", "LiveInputs", "LiveServer", "RingPublisher", "layout_channel",
           "parse_address"]

DEFAULT_HOST = "127.0.0.1"
"""Address the server binds to unless another is given: this machine only."""
DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port."""
RATE_PARAMETER = "live.rate_hz"
"""Parameter a client sets to cap each per-tick topic's rate [Hz]; 0 = every tick."""
BACKLOG = 1024
"""Messages queued per client before its oldest data messages are dropped (about 0.5 s of
the two per-tick topics at 1 kHz)."""
CHANGES_TOPIC = "/hil/set"
"""Topic of a client channel whose JSON messages ``{"key": ..., "value": ...}`` are changes."""
CHANGES_PER_S = 20
"""Changes taken per second, from all clients; more are refused (one event a second says
how many), so a flood costs the writer at most this many validations a second."""


class LiveInputs:
    """Client changes, in the writer process: validated, handed to the loop, refusals logged.

    Parameters
    ----------
    validator : object or None
        The run's (``hil.live_changes.ChangeValidator``, unpickled from the setup):
        ``parameters() -> {key: value}``, ``validate(key, value) -> value`` (raises with
        the reason), ``accept()``. ``None``: the run does not allow live changes, and every
        change is refused.
    fd : int or None
        Write end (non-blocking) of the pipe the loop polls; a change that does not fit is
        refused (the loop has not taken the earlier ones).

    Called from the SDK's threads; :attr:`events` is what the writer records on ``/events``
    (``(log_time_ns, level, name, message)``), drained by its main thread.
    """

    def __init__(self, validator: Any, fd: int | None):
        self.validator = validator
        self.fd = fd
        self.events: deque[tuple[int, int, str, str]] = deque(maxlen=1024)
        self._lock = threading.Lock()
        self._second = 0
        self._count = 0
        self._flood = 0
        self.accepted = 0

    def parameters(self) -> dict[str, Any]:
        if self.validator is None:
            return {}
        with self._lock:
            return self.validator.parameters()

    def change(self, key: str, value: Any, client: str) -> str | None:
        """Validate and hand over one change; the reason it was refused, or ``None``."""
        now = time.time_ns()
        with self._lock:
            second = now // 1_000_000_000
            if second != self._second:
                if self._flood > 1:
                    self._log(now, 3, f"refused {self._flood - 1} more changes in one second: "
                              f"at most {CHANGES_PER_S} a second are taken")
                self._second, self._count, self._flood = second, 0, 0
            self._count += 1
            if self._count > CHANGES_PER_S:
                reason = f"more than {CHANGES_PER_S} changes a second"
                if not self._flood:  # the first is logged; the rest are counted
                    self._log(now, 3, f"refused {key} = {value!r} (client {client}): {reason}"
                              "; more of this second are counted, not logged")
                self._flood += 1
                return reason
            reason = self._change(key, value, client)
            if reason is not None:
                self._log(now, 3, f"refused {key} = {value!r} (client {client}): {reason}")
            return reason

    def _change(self, key: str, value: Any, client: str) -> str | None:
        if self.validator is None or self.fd is None:
            return "live changes are off: start the run with --allow-live-changes"
        try:
            checked = self.validator.validate(key, value)
        except Exception as exc:  # ConfigError: names the key and the value
            return str(exc)
        line = json.dumps({"key": key, "value": checked, "client": client},
                          separators=(",", ":")).encode() + b"\n"
        try:
            os.write(self.fd, line)  # < PIPE_BUF: whole or not at all
        except BlockingIOError:
            return "the run has not taken the earlier changes yet; try again"
        except OSError as exc:  # the loop has gone
            return f"the run is not taking changes ({exc.strerror})"
        self.validator.accept()
        self.accepted += 1
        return None

    def _log(self, now: int, level: int, message: str) -> None:
        self.events.append((now, level, "live_change_refused", message))


@dataclass(frozen=True)
class ChannelSpec:
    """One advertised channel: what its Channel record in the MCAP file says.

    Attributes
    ----------
    topic, schema_name, schema_encoding : str
        e.g. ``/trms/sample``, ``trms_hil/msg/TrmsSample``, ``ros2msg``.
    schema : bytes
        The schema text (ros2msg) or JSON Schema.
    message_encoding : str
        ``cdr`` or ``json``.
    per_tick : bool
        A per-tick topic (decimated by ``live.rate_hz``); events are not.
    """

    topic: str
    schema_name: str
    schema_encoding: str
    schema: bytes
    message_encoding: str
    per_tick: bool = True


def layout_channel(layout: TopicLayout) -> ChannelSpec:
    """The channel of a per-tick topic, as the writer registers it in the file."""
    return ChannelSpec(layout.topic, layout.schema_name, "ros2msg",
                       layout.schema_text.encode(), "cdr")


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> ``(host, port)``; the host defaults to :data:`DEFAULT_HOST`.

    Port 0 lets the system choose (the chosen one is reported). IPv6 hosts go in brackets,
    ``[::1]:8765``. Raises :class:`~hil.errors.UsageError` on a malformed address.
    """
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host = ""
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise UsageError(f"--live {text!r}: expected [HOST:]PORT, e.g. 8765 or "
                         "0.0.0.0:8765") from None
    if not 0 <= port <= 65535:
        raise UsageError(f"--live {text!r}: the port must be 0 .. 65535")
    return host or DEFAULT_HOST, port


class LiveServer:
    """A Foxglove WebSocket server advertising ``specs``, and :meth:`log` to publish on them.

    Parameters
    ----------
    specs : sequence of ChannelSpec
        The channels, in channel-index order (the ring's indexes for the writer).
    host : str
        Address to bind to.
    port : int
        Port; 0 lets the system choose (:attr:`port` says which).
    rate_hz : float
        Initial ``live.rate_hz``: 0 publishes every tick.
    playback : object, optional
        For ``hil view``: an object with ``time_range`` (first, last log time [ns]) and
        ``control(request) -> PlaybackState | None``; the server then offers playback control.
    inputs : LiveInputs, optional
        For a run: client changes (parameters, and messages on :data:`CHANGES_TOPIC`); a run
        without ``--allow-live-changes`` passes one without a validator (refusing them all).

    Raises
    ------
    UsageError
        foxglove-sdk is missing, or the address cannot be bound (in use, not this machine's).
    """

    def __init__(self, specs: Sequence[ChannelSpec], host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, *, rate_hz: float = 0.0, playback: Any = None,
                 inputs: LiveInputs | None = None):
        try:
            import foxglove
            from foxglove.websocket import Capability
        except ImportError:
            raise UsageError("the live view needs foxglove-sdk: pip install "
                             "'trms-hil[live]'") from None
        self._context = foxglove.Context()
        self.specs = list(specs)
        self.channels = [
            foxglove.Channel(
                s.topic,
                schema=foxglove.Schema(name=s.schema_name, encoding=s.schema_encoding,
                                       data=s.schema),
                message_encoding=s.message_encoding,
                context=self._context,
            )
            for s in self.specs
        ]
        self._logs = [c.log for c in self.channels]
        self._per_tick = [s.per_tick for s in self.specs]
        self._next_ns = [0] * len(self.specs)
        self.interval_ns = 0
        self.set_rate(rate_hz)
        self.inputs = inputs
        listener = _listener(self, playback, inputs)
        capabilities = [Capability.Parameters]
        if inputs is not None and inputs.validator is not None:
            capabilities.append(Capability.ClientPublish)
        self.server = None
        try:
            self.server = foxglove.start_server(
                name="trms-hil", host=host, port=port, context=self._context,
                capabilities=capabilities, server_listener=listener,
                supported_encodings=["json"],
                playback_time_range=playback.time_range if playback is not None else None,
                message_backlog_size=BACKLOG,
            )
        except Exception as exc:  # the SDK raises RuntimeError for a bind failure
            raise UsageError(f"cannot serve the live view on {host}:{port}: {exc}") from None
        self.host = host
        self.port = self.server.port

    @property
    def url(self) -> str:
        """``ws://HOST:PORT`` of the server, for Foxglove's *Open connection*."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def rate_hz(self) -> float:
        return 1e9 / self.interval_ns if self.interval_ns else 0.0

    def set_rate(self, rate_hz: float) -> None:
        """Cap each per-tick topic to ``rate_hz`` messages per second (0: every tick)."""
        rate = float(rate_hz)
        if not rate >= 0:  # NaN too
            raise ValueError(f"{RATE_PARAMETER} must be >= 0, got {rate_hz!r}")
        self.interval_ns = round(1e9 / rate) if rate > 0 else 0
        self._next_ns = [0] * len(self.specs)

    def subscribed(self) -> bool:
        """Whether any client is subscribed to any channel (else publishing is skipped)."""
        return any(c.has_sinks() for c in self.channels)

    def log(self, index: int, data: bytes, log_time_ns: int) -> None:
        """Publish one message on channel ``index`` (dropped by the decimation, if due)."""
        if self.interval_ns and self._per_tick[index]:
            if log_time_ns < self._next_ns[index]:
                return
            self._next_ns[index] = log_time_ns + self.interval_ns
        self._logs[index](data, log_time=log_time_ns)

    def rewind(self) -> None:
        """Forget the decimation's times (after a seek back in a played recording)."""
        self._next_ns = [0] * len(self.specs)

    def close(self) -> None:
        """Stop the server (clients are disconnected). Idempotent."""
        server, self.server = getattr(self, "server", None), None
        if server is not None:
            server.stop()


def _parameter(name: str, value: Any):
    from foxglove import Parameter, ParameterType

    if isinstance(value, list):
        return Parameter(name, value=[float(v) for v in value], type=ParameterType.Float64Array)
    if isinstance(value, bool | int | float):
        return Parameter(name, value=float(value), type=ParameterType.Float64)
    return Parameter(name, value=value)


def _listener(live: LiveServer, playback: Any, inputs: LiveInputs | None):
    """The server's callbacks: the ``live.rate_hz`` parameter, playback for ``hil view``, and
    a run's live changes (:class:`LiveInputs`).

    Called from the SDK's threads (with the GIL): the rate and playback only set numbers; a
    change is validated here (a few ms), never in the loop's process. The other callbacks
    are :class:`foxglove.websocket.ServerListener`'s, which do nothing.
    """
    from foxglove.websocket import ServerListener, StatusLevel

    channels: dict[tuple[int, int], str] = {}  # (client, client channel) -> topic

    def parameters() -> list:
        out = [_parameter(RATE_PARAMETER, float(live.rate_hz))]
        if inputs is not None:
            out += [_parameter(k, v) for k, v in inputs.parameters().items()]
        return out

    def change(key: str, value: Any, client) -> None:
        reason = inputs.change(key, value, str(client.id)) if inputs is not None else \
            "this server takes no changes"
        if reason is not None and live.server is not None:
            live.server.publish_status(f"refused {key}: {reason}", StatusLevel.Warning)

    class Listener(ServerListener):
        def on_get_parameters(self, client, param_names, request_id=None) -> list:
            return [p for p in parameters() if not param_names or p.name in param_names]

        def on_set_parameters(self, client, parameters_, request_id=None) -> list:
            for p in parameters_:
                if p.name == RATE_PARAMETER:
                    try:
                        live.set_rate(float(p.get_value() or 0.0))
                    except (TypeError, ValueError):
                        pass  # the value stays; the reply says which
                elif inputs is not None:
                    value = p.get_value()
                    change(p.name, list(value) if isinstance(value, list | tuple) else value,
                           client)
            return parameters()

        def on_client_advertise(self, client, channel) -> None:
            channels[(client.id, channel.id)] = channel.topic

        def on_client_unadvertise(self, client, client_channel_id) -> None:
            channels.pop((client.id, client_channel_id), None)

        def on_message_data(self, client, client_channel_id, data) -> None:
            if channels.get((client.id, client_channel_id)) != CHANGES_TOPIC or inputs is None:
                return
            try:
                msg = json.loads(bytes(data))
                key, value = msg["key"], msg["value"]
            except (ValueError, KeyError, TypeError):
                inputs.events.append((time.time_ns(), 3, "live_change_refused",
                                      f"a message on {CHANGES_TOPIC} (client {client.id}) that "
                                      'is not JSON {"key": ..., "value": ...}'))
                return
            change(str(key), value, client)

        def on_playback_control_request(self, request):
            return playback.control(request) if playback is not None else None

    return Listener()


class RingPublisher:
    """Publishes the writer's ring batches on a :class:`LiveServer` (in the writer process).

    Parameters
    ----------
    server : LiveServer
        Channels in ring channel-index order: the per-tick topics, then ``/events``.
    event_index : int
        Ring channel index of events.
    event_json : callable
        ``(log_time_ns, payload) -> bytes``: an event's foxglove.Log JSON, as in the file.
    """

    def __init__(self, server: LiveServer, event_index: int,
                 event_json: Callable[[int, memoryview], bytes]):
        self.server = server
        self.event_index = event_index
        self.event_json = event_json
        self.published = 0

    def publish(self, batch: bytes) -> None:
        """Publish every record of a ring batch; nothing at all while no client subscribes."""
        if not batch or not self.server.subscribed():
            return
        unpack = RING_HEADER.unpack_from
        head = RING_HEADER.size
        log = self.server.log
        events = self.event_index
        view = memoryview(batch)
        pos, end = 0, len(batch)
        while pos + head <= end:
            log_time, index, size = unpack(batch, pos)
            if size < head or pos + size > end or index > events:
                break  # damaged: the file writer reports it
            if index == events:
                log(index, self.event_json(log_time, view[pos + head : pos + size]), log_time)
            else:
                log(index, batch[pos + head : pos + size], log_time)
            self.published += 1
            pos += size
