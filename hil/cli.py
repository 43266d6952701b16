"""The ``hil`` command line: one sub-command per module, errors as one line and an exit code."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from hil import __version__
from hil.errors import HilError

__all__ = ["main"]

# Each module exposes ``add_parser(subparsers)`` (which sets ``func`` on its parser) and a
# ``run(args) -> int``. Adding a command is adding a line here.
COMMAND_MODULES = [
    "hil.commands.simulate",
    "hil.commands.check",
    "drivers.cli_emulate",
    "hil.commands.dry_run",
    "hil.commands.run",
    "hil.commands.replay",
    "hil.commands.report",
    "hil.commands.recover",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil",
        description="Hardware-in-the-loop runner for the twin rotor MIMO system (TRMS).",
    )
    parser.add_argument("--version", action="version", version=f"trms-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
