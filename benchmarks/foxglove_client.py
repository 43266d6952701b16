"""A small client of the Foxglove WebSocket protocol, for the live view's tests and benchmarks.

It speaks what the Foxglove app speaks to ``foxglove-sdk``'s server (subprotocol
``foxglove.sdk.v1``, the successor of ``foxglove.websocket.v1`` with the same messages): JSON
text frames for ``serverInfo``, ``advertise``, ``subscribe``, ``setParameters``...; binary
frames for data, opcode 1 = MessageData ``<B I Q`` (opcode, subscription id, log time [ns])
then the message bytes. Built on ``websockets``' synchronous client.
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

__all__ = ["SUBPROTOCOL", "FoxgloveClient", "Message"]

SUBPROTOCOL = "foxglove.sdk.v1"
_MESSAGE_DATA = struct.Struct("<BIQ")
_CLIENT_DATA = struct.Struct("<BI")
_PLAYBACK = struct.Struct("<BBfBQI")


@dataclass(frozen=True)
class Message:
    topic: str
    log_time_ns: int
    data: bytes
    received_ns: int
    """``time.time_ns()`` when the frame was read."""


class FoxgloveClient:
    """One connection: the server's advertised channels, subscriptions, messages.

    Parameters
    ----------
    url : str
        ``ws://HOST:PORT``.
    rcvbuf : int, optional
        SO_RCVBUF of the socket before it connects: a small one makes a client that stops
        reading back up at once, as a stalled remote viewer does.
    max_queue : int
        Frames ``websockets`` reads ahead of :meth:`messages`; past it, it stops reading the
        socket (so a client that never calls :meth:`messages` stalls the TCP stream).
    """

    def __init__(self, url: str, *, rcvbuf: int | None = None, max_queue: int = 64,
                 timeout_s: float = 10.0):
        sock = None
        if rcvbuf is not None:
            host, port = url.removeprefix("ws://").rsplit(":", 1)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            sock.settimeout(timeout_s)
            sock.connect((host, int(port)))
        options = dict(subprotocols=[SUBPROTOCOL], sock=sock, max_queue=max_queue,
                       open_timeout=timeout_s, max_size=None)
        try:  # websockets >= 17.1 asks for the flag to return the connection directly
            self.ws: ClientConnection = connect(url, legacy=True, **options)
        except TypeError:
            self.ws = connect(url, **options)
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}
        self.parameters: dict[str, object] = {}
        self._subscriptions: dict[int, str] = {}
        deadline = time.monotonic() + timeout_s
        while not self.channels:  # serverInfo, then the advertise of the channels
            self._handle(self.ws.recv(timeout=max(0.0, deadline - time.monotonic())))

    def _handle(self, frame) -> Message | None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            elif op == "parameterValues":
                self.parameters.update({p["name"]: p.get("value") for p in msg["parameters"]})
            return None
        if frame and frame[0] == 1:
            _, sub, log_time = _MESSAGE_DATA.unpack_from(frame)
            return Message(self._subscriptions.get(sub, ""), log_time,
                           bytes(frame[_MESSAGE_DATA.size:]), time.time_ns())
        return None

    def subscribe(self, topics: Iterable[str]) -> None:
        subs = []
        for topic in topics:
            sub = len(self._subscriptions) + 1
            self._subscriptions[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def set_parameter(self, name: str, value) -> None:
        """A setParameters of one parameter: a number (float64), a list of numbers
        (float64_array) or a string."""
        param = {"name": name, "value": value}
        if isinstance(value, int | float):
            param["type"] = "float64"
        elif isinstance(value, list):
            param["type"] = "float64_array"
        self.ws.send(json.dumps({"op": "setParameters", "id": "set", "parameters": [param]}))

    def advertise(self, topic: str, channel_id: int = 1, encoding: str = "json") -> int:
        """Advertise a client channel (the server needs the clientPublish capability)."""
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": ""}]}))
        return channel_id

    def publish(self, channel_id: int, data: bytes) -> None:
        """A ClientMessageData frame (binary opcode 1) on an advertised client channel."""
        self.ws.send(_CLIENT_DATA.pack(1, channel_id) + data)

    def get_parameters(self, names: list[str]) -> None:
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names, "id": "get"}))

    def playback(self, command: str, speed: float = 1.0, seek_time: int | None = None) -> None:
        """A PlaybackControlRequest (binary opcode 3): ``play`` or ``pause``, speed, seek."""
        request_id = f"r{time.monotonic_ns()}".encode()
        self.ws.send(_PLAYBACK.pack(3, 0 if command == "play" else 1, speed,
                                    seek_time is not None, seek_time or 0, len(request_id))
                     + request_id)

    def messages(self, timeout_s: float = 5.0) -> Iterator[Message]:
        """Messages as they come, until the server closes or ``timeout_s`` passes without one."""
        while True:
            try:
                frame = self.ws.recv(timeout=timeout_s)
            except (TimeoutError, ConnectionClosed):
                return
            message = self._handle(frame)
            if message is not None:
                yield message

    def pump(self, timeout_s: float) -> None:
        """Read control frames (and drop data) for up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._handle(self.ws.recv(timeout=left))
            except (TimeoutError, ConnectionClosed):
                return

    def close(self) -> None:
        self.ws.close()

    def abort(self) -> None:
        """Drop the connection without a closing handshake (a viewer that vanishes)."""
        self.ws.socket.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.close()
        except OSError:
            pass


def main(argv: list[str] | None = None) -> int:
    """``python benchmarks/foxglove_client.py URL TOPIC...``: a viewer in its own process.

    Subscribes, reads until the server closes, then prints one JSON object: messages per
    topic and the latency from each message's log time to its arrival [ms] (p50, p99, max),
    measured on this machine's wall clock, as the log times are.
    """
    import argparse

    import numpy as np

    parser = argparse.ArgumentParser(description=main.__doc__.split("\n")[0])
    parser.add_argument("url")
    parser.add_argument("topics", nargs="+")
    parser.add_argument("--skip-s", type=float, default=1.0,
                        help="leave out the first seconds of log time (start-up)")
    args = parser.parse_args(argv)
    counts = dict.fromkeys(args.topics, 0)
    latency, first = [], None
    with FoxgloveClient(args.url) as client:
        client.subscribe(args.topics)
        print("subscribed", file=sys.stderr, flush=True)
        for m in client.messages(timeout_s=10):
            counts[m.topic] += 1
            first = m.log_time_ns if first is None else first
            if m.log_time_ns - first >= args.skip_s * 1e9:
                latency.append(m.received_ns - m.log_time_ns)
    ms = np.asarray(latency, dtype=float) / 1e6
    out = {"messages": counts, "latency_ms_n": int(ms.size), "cpu_s": round(time.process_time(), 2)}
    if ms.size:
        out.update(latency_ms_p50=round(float(np.percentile(ms, 50)), 2),
                   latency_ms_p99=round(float(np.percentile(ms, 99)), 2),
                   latency_ms_max=round(float(ms.max()), 2))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
