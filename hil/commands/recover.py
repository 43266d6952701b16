"""``hil recover BROKEN -o FIXED``: rewrite a recording cut short by a kill as a valid MCAP file."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.outputs import check_output_path
from hil.recording import recover

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``recover`` sub-command."""
    parser = subparsers.add_parser(
        "recover",
        help="rewrite a truncated recording as a valid MCAP file",
        description=(
            "Read every complete record of BROKEN (a recording whose process was killed: no "
            "summary, last chunk cut) and write them to FIXED as a finalised MCAP file with "
            "summary, chunk indexes and statistics. Works on complete files too."
        ),
    )
    parser.add_argument("broken", type=Path, metavar="BROKEN", help="the damaged .mcap file")
    parser.add_argument(
        "-o", "--output", type=Path, required=True, metavar="FIXED", help="the file to write"
    )
    parser.add_argument("--force", action="store_true", help="replace FIXED if it exists")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Recover ``args.broken`` into ``args.output``; print what was kept. Returns 0."""
    check_output_path(args.output, "-o", args.force)
    stats = recover(args.broken, args.output)
    state = (
        "complete (no truncation)"
        if stats.truncated_at is None
        else f"truncated at byte {stats.truncated_at}"
    )
    print(f"{args.broken}: {state}")
    for topic, count in stats.per_topic.items():
        print(f"  {topic}: {count} messages")
    print(
        f"wrote {args.output}: {stats.messages} messages, {stats.channels} channels, "
        f"{stats.metadata} metadata, {stats.attachments} attachments"
    )
    for problem in stats.problems:
        print(f"  skipped: {problem}")
    return 0
