"""The ``hil`` command line: one sub-command per module, errors as one line and an exit code."""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys
from collections.abc import Sequence

from hil import __version__
from hil.errors import HilError

__all__ = ["main"]

# Each module exposes ``add_parser(subparsers)`` (which sets ``func`` on its parser) and a
# ``run(args) -> int``. Adding a command is adding a line here.
COMMAND_MODULES = {
    "hil.commands.simulate": ("simulate",),
    "hil.commands.check": ("check",),
    "hil.commands.emulate": ("emulate", "fake-device"),
    "hil.commands.dry_run": ("dry-run",),
    "hil.commands.run": ("run",),
    "hil.commands.probe": ("probe",),
    "hil.commands.replay": ("replay",),
    "hil.commands.report": ("report",),
    "hil.commands.recover": ("recover",),
    "hil.commands.export_plant": ("export-plant",),
    "hil.commands.sweep": ("sweep",),
    "hil.commands.compare": ("compare",),
    "hil.commands.tune": ("tune",),
    "hil.commands.identify": ("identify",),
    "hil.commands.view": ("view",),
}
"""Command modules and the sub-commands each adds (a test checks the names)."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``only`` of that one command: importing every
    command module costs about 0.2 s of start-up, a sixth of a fast dry run."""
    parser = argparse.ArgumentParser(
        prog="hil",
        description="Hardware-in-the-loop runner for the twin rotor MIMO system (TRMS).",
    )
    parser.add_argument("--version", action="version", version=f"trms-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, commands in COMMAND_MODULES.items():
        if only is None or only in commands:
            importlib.import_module(name).add_parser(sub)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The sub-command named by ``argv``, if it is a known one and comes first."""
    known = {c for commands in COMMAND_MODULES.values() for c in commands}
    return argv[0] if argv and argv[0] in known else None


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--window -5:3`` as ``--window=-5:3``: argparse takes a value that starts with ``-``
    for an option and says only "expected one argument"; joined, the value's own check
    explains what is wrong with it."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("--window", "--set") and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and len(argv[i + 1]) > 1 and not argv[i + 1].startswith("--"):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = _join_negative_values(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser(_command_of(argv))
    if not argv:  # what there is to do, not just "COMMAND is required"
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HilError as exc:
        print(f"hil {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `hil check ... | head`: the reader left, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EIO, errno.EDQUOT, errno.EFBIG):
            raise
        # stdout on a full disk (> /dev/full) or a terminal that went away: say it once
        # where it can still be said, and stop writing there.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        try:
            print(f"hil {args.command}: error: cannot write the output: {exc.strerror}",
                  file=sys.stderr)
        except OSError:
            pass
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
