"""``hil report``: the tracking report of a recording, and paper-style plots."""

from __future__ import annotations

import sys

from hil.commands.common import add_report_args, print_report, windows_from_args
from hil.errors import UsageError
from hil.replay import (
    load_recording,
    missing_ticks,
    timing_from_recording,
    trace_from_recording,
)
from hil.report import make_report


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report", help="the report of a recording (and paper-style plots)",
        description="Compute the same report as hil simulate from a recording; with --plot "
        "write the paper-style figure (angle errors, control signals, desired and actual "
        "trajectories). A truncated recording is read up to its last complete record.")
    p.add_argument("recording", help="an MCAP recording")
    add_report_args(p)
    p.add_argument("--plot", metavar="OUT.png", default=None,
                   help="write the figure (.png, .pdf or .svg; a new file)")
    p.add_argument("--force", action="store_true", help="with --plot: replace the file")
    p.set_defaults(func=run)


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def run(args) -> int:
    windows = windows_from_args(args)
    if args.plot:
        from pathlib import Path

        from hil.outputs import check_output_path

        if Path(args.plot).suffix.lower() not in PLOT_SUFFIXES:
            raise UsageError(f"--plot {args.plot}: the file name must end in "
                             f"{', '.join(PLOT_SUFFIXES)} (the format is taken from it)")
        check_output_path(Path(args.plot), "--plot", args.force)
    rec, cfg, notes = load_recording(args.recording)
    for note in notes:
        print(f"hil report: warning: {note}", file=sys.stderr)
    tr = trace_from_recording(rec, cfg)
    rep = make_report(tr, windows, cfg["plant.input_limit_v"], cfg.name)
    timing = timing_from_recording(rec)
    if timing is not None:
        rep["timing"] = timing
    rep["recording"] = args.recording
    rep["command"] = rec.metadata.get("run", {}).get("command", "")
    rep["truncated"] = bool(rec.truncated)
    known = len(rec.problems)
    rep["events"] = [{"level": e.level, "name": e.name, "message": e.message}
                     for e in rec.events if e.level >= 3]
    for problem in rec.problems[known:]:  # found while reading the events
        print(f"hil report: warning: {args.recording}: {problem}", file=sys.stderr)
    rep["damaged"] = list(rec.problems)
    gaps = missing_ticks(rec)
    rep["missing_ticks"] = sum(b - a + 1 for a, b in gaps)
    if args.plot:
        from hil.outputs import claim_output
        from hil.plots import plot_run, require_matplotlib

        require_matplotlib()
        claim = claim_output(args.plot, "--plot", args.force)
        try:
            plot_run(tr, args.plot, f"{cfg.name} ({rep['command']})")
        except BaseException:
            claim.discard()
            raise
        rep["plot"] = args.plot
    print_report(rep, args.json)
    if args.plot:
        print(f"hil report: wrote {args.plot}", file=sys.stderr)
    return 0
