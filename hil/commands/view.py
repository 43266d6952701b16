"""``hil view RECORDING``: serve a recording to Foxglove, with its time range, until Ctrl-C."""

from __future__ import annotations

import argparse
import sys
import threading
import warnings
from pathlib import Path

from hil.commands.common import stop_signals
from hil.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``view`` sub-command."""
    parser = subparsers.add_parser(
        "view", help="serve a recording to Foxglove (the live view's server, played back)",
        description="Serve RECORDING on a Foxglove WebSocket server with its time range "
        "(Foxglove's timeline: play, pause, speed, seek), with the channels and schemas of "
        "the file: the layout docs/foxglove_layout.json shows it as it shows a live run. "
        "Plays from the start at once; Ctrl-C stops. docs/live.md. Exit 0 stopped, 2 bad "
        "file or port.")
    parser.add_argument("recording", type=Path, metavar="RECORDING", help="an .mcap recording")
    parser.add_argument("--port", type=int, default=None,
                        help="port (default 8765; 0 picks a free one)")
    parser.add_argument("--host", default=None,
                        help="address to bind to (default 127.0.0.1: this machine only)")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from hil.recording import TruncatedRecordingWarning, open_recording
    from hil.recording.live import DEFAULT_HOST, DEFAULT_PORT, LiveServer
    from hil.recording.playback import Player

    port = DEFAULT_PORT if args.port is None else args.port
    if not 0 <= port <= 65535:
        raise UsageError(f"--port {port}: the port must be 0 .. 65535")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        recording = open_recording(args.recording)
    for w in caught:
        print(f"hil view: warning: {w.message}", file=sys.stderr)
    with recording:
        try:
            player = Player(recording, loop=args.loop)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    server = LiveServer(player.specs, args.host or DEFAULT_HOST, port, playback=player)
    stop = threading.Event()
    try:
        first, last = player.time_range
        print(f"hil view: serving {args.recording} ({(last - first) / 1e9:.3f} s) on "
              f"{server.url} (Foxglove: Open connection, Foxglove WebSocket); Ctrl-C stops",
              file=sys.stderr, flush=True)
        with stop_signals():
            try:
                player.run(server, stop)
            except KeyboardInterrupt:
                pass
    finally:
        stop.set()
        server.close()
    return 0
