"""Arguments and output shared by the commands that run a scenario."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from typing import TYPE_CHECKING

from hil.errors import UsageError

if TYPE_CHECKING:
    from hil.config import Config

# hil.build and hil.report (numpy, yaml) are imported where they are used: a dry run starts
# its emulator child before it loads them, so the two start-ups overlap.

__all__ = ["add_config_args", "add_report_args", "add_record_args", "add_live_args",
           "live_from_args", "live_changes_from_args", "print_live", "load_from_args",
           "windows_from_args", "print_report", "stop_signals", "STOP_SIGNALS"]


def add_config_args(p: argparse.ArgumentParser, optional: bool = False) -> None:
    if optional:
        p.add_argument("config", nargs="?", default=None,
                       help="scenario YAML (default: the embedded paper_sim1)")
    else:
        p.add_argument("config", help="scenario YAML, e.g. configs/paper_sim1.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set scenario.duration_s=10 (repeatable)")


def add_report_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--window", dest="windows", action="append", default=[], metavar="A:B",
                   help="also report the errors over [A s, B s) (repeatable)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


def add_record_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", metavar="FILE", default=None,
                   help="record to FILE, a new regular file (default: a new "
                   "recordings/<time>_<scenario>_<command>.mcap)")
    p.add_argument("--force", action="store_true",
                   help="with -o: replace FILE if it exists (without it an existing file is "
                   "refused and nothing runs)")
    p.add_argument("--no-record", action="store_true", help="do not record")


def add_live_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", metavar="[HOST:]PORT", default=None,
                   help="serve the run to Foxglove as it happens (a WebSocket server in the "
                   "recording's writer process, the recording's topics; docs/live.md); bound "
                   "to 127.0.0.1 unless HOST is given; port 0 picks a free one")
    p.add_argument("--allow-live-changes", action="store_true",
                   help="with --live: let Foxglove clients change the reference and a few "
                   "gains while the run runs (hil.live_changes.ALLOWED; each validated like a "
                   "--set, applied at a tick, recorded so hil replay --verify reproduces it; "
                   "docs/live.md)")


def live_from_args(args) -> tuple[str, int] | None:
    """``(host, port)`` of ``--live``, or ``None``; UsageError if malformed or not recording."""
    text = getattr(args, "live", None)
    if text is None:
        return None
    from hil.recording.live import parse_address

    address = parse_address(text)
    if args.no_record:
        raise UsageError("--live serves what the recording's writer writes: drop --no-record")
    return address


def live_changes_from_args(args) -> bool:
    """Whether ``--allow-live-changes`` was given; UsageError without ``--live``."""
    allow = bool(getattr(args, "allow_live_changes", False))
    if allow and getattr(args, "live", None) is None:
        raise UsageError("--allow-live-changes takes changes from the live view's clients: "
                         "give --live [HOST:]PORT too")
    return allow


def print_live(rec, command: str) -> None:
    """Say where the live view serves (stderr), if the recording has one."""
    if rec is not None and rec.live_url is not None:
        print(f"hil {command}: live view on {rec.live_url} (Foxglove: Open connection, "
              "Foxglove WebSocket)", file=sys.stderr, flush=True)
        if getattr(rec, "changes_fd", None) is not None:
            from hil.live_changes import ALLOWED

            print(f"hil {command}: live changes allowed: {', '.join(ALLOWED)} (Foxglove: "
                  "Parameters panel)", file=sys.stderr, flush=True)


MAX_BAUD = 12_000_000
"""Fastest UART rate taken (FTDI's high-speed parts reach 12 Mbaud)."""


def baud_rate(text: str) -> int:
    """argparse type of ``--baud``: a whole number of baud, 50 .. 12 000 000."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of baud, got {text!r}") \
            from None
    if not 50 <= value <= MAX_BAUD:
        raise argparse.ArgumentTypeError(f"expected 50 .. {MAX_BAUD} baud, got {value}")
    return value


def load_from_args(args) -> Config:
    from hil.build import load_config

    return load_config(args.config, args.overrides)


def windows_from_args(args) -> list[tuple[float, float]]:
    from hil.report import parse_window

    try:
        return [parse_window(w) for w in args.windows]
    except ValueError as exc:
        raise UsageError(f"--window: {exc}") from None


def print_report(rep: dict, as_json: bool) -> None:
    if as_json:
        json.dump(rep, sys.stdout)
        sys.stdout.write("\n")
    else:
        from hil.report import format_report

        print(format_report(rep))


STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
"""Signals that stop a run safely, as Ctrl-C does: SIGTERM (a service manager, ``kill``),
SIGHUP (the terminal closed, the SSH session lost), SIGQUIT (Ctrl-\\). Without a handler each
would end the process at once: no 0 V, no DISARM, an unfinished recording."""


def _stop(signum, frame):
    name = signal.Signals(signum).name
    if signum == signal.SIGHUP:
        # The terminal is gone: writes to it would fail (EIO) on the way out. The report
        # and the "run failed" line are in the recording; a file or pipe stays as it is.
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            with contextlib.suppress(OSError):
                if os.isatty(fd):
                    os.dup2(devnull, fd)
        os.close(devnull)
    raise KeyboardInterrupt(name)


@contextlib.contextmanager
def stop_signals():
    """While a device may be armed: SIGTERM, SIGHUP and SIGQUIT raise ``KeyboardInterrupt``
    (named) in the main thread, so the run takes its safe stop; the handlers are restored
    after. A signal that was ignored when the program started (``nohup`` ignores SIGHUP) stays
    ignored: such a run survives its terminal."""
    previous = {}
    for sig in STOP_SIGNALS:
        current = signal.getsignal(sig)
        if current is signal.SIG_IGN:
            continue
        previous[sig] = signal.signal(sig, _stop)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
