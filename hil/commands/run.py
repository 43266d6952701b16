"""``hil run``: the scenario on the rig (or any device) at a serial port."""

from __future__ import annotations

import sys

from hil.commands.common import (
    add_config_args,
    add_live_args,
    add_record_args,
    add_report_args,
    baud_rate,
    live_changes_from_args,
    live_from_args,
    load_from_args,
)
from hil.commands.running import execute
from hil.errors import UsageError
from hil.runtime.backends import open_backend


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="run a scenario on the rig at a serial port",
        description="Run the scenario on the TRMS at PORT (a serial device path, a pyserial "
        "URL such as socket://127.0.0.1:PORT, or the pty path printed by hil emulate). Asks "
        "for confirmation before arming the motors unless --yes. Motors go to 0 V on every way "
        "out. Exit 0 ran, 2 bad config or usage, 1 the run failed, 130 interrupted.")
    add_config_args(p)
    p.add_argument("--port", required=True, help="serial port path or pyserial URL")
    p.add_argument("--baud", type=baud_rate, default=921600, help="baud rate (default 921600)")
    p.add_argument("--yes", action="store_true", help="arm without asking")
    p.add_argument("--clear-faults", action="store_true",
                   help="clear the device's latched faults (e.g. a watchdog trip of an earlier "
                   "run) when arming; without it such a device refuses to arm")
    add_report_args(p)
    add_record_args(p)
    add_live_args(p)
    p.set_defaults(func=run)


def _confirm(port: str, live_changes: bool = False) -> None:
    if not sys.stdin.isatty():
        raise UsageError("refusing to arm the motors without confirmation: stdin is not a "
                         "terminal; pass --yes")
    changes = ""
    if live_changes:
        from hil.live_changes import ALLOWED

        changes = (" LIVE CHANGES ARE ENABLED: Foxglove clients of the live view may change "
                   f"{', '.join(ALLOWED)} while the motors run (the soft limits still apply).")
    try:
        answer = input(f"Arm the TRMS motors on {port}?{changes} Stand clear of the rotors. "
                       "[y/N] ")
    except EOFError:  # Ctrl-D: no answer is no
        raise UsageError("not armed: no answer (end of input)") from None
    if answer.strip().lower() not in ("y", "yes"):
        raise UsageError("not armed: the answer was not yes")


def run(args) -> int:
    cfg = load_from_args(args)
    port = args.port
    url = port if "://" in port else f"serial://{port}?baud={args.baud}"
    live_from_args(args)  # a bad --live is refused before the prompt: nothing runs
    allow_changes = live_changes_from_args(args)
    if args.output is not None and not args.no_record:  # before the prompt: nothing runs
        from pathlib import Path

        from hil.outputs import check_output_path

        check_output_path(Path(args.output), "-o", args.force)
    if not args.yes:
        _confirm(port, allow_changes)
    elif allow_changes:
        print("hil run: live changes are enabled (--allow-live-changes): clients of the live "
              "view may change the reference and gains while the motors run", file=sys.stderr)
    return execute(cfg, url, lambda: open_backend(url, cfg), args, "run")
