"""``hil simulate``: run a scenario in-process, as fast as it goes, and report."""

from __future__ import annotations

import sys
import time

from hil.commands.common import (add_config_args, add_report_args, load_from_args,
                                 print_report, windows_from_args)
from hil.errors import RunError
from hil.report import make_report
from hil.simulate import simulate


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="run a scenario in-process (plant model + controller)",
                       description="Run a scenario in-process as fast as possible and print "
                       "the tracking report. Exit 0 ran, 2 bad config or usage, 1 the run "
                       "failed (diverged, limit exceeded).")
    add_config_args(p)
    add_report_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = load_from_args(args)
    windows = windows_from_args(args)
    t0 = time.perf_counter()
    failure = None
    try:
        trace = simulate(cfg)
    except RunError as exc:
        failure, trace = exc, exc.trace
    wall = time.perf_counter() - t0
    rep = make_report(trace, windows, cfg["plant.input_limit_v"], cfg.name)
    rep["wall_s"] = wall
    rep["realtime_factor"] = (trace.n / trace.rate_hz) / wall if wall > 0 else None
    if failure is not None:
        rep["failed"] = str(failure)
    print_report(rep, args.json)
    if failure is not None:
        print(f"hil simulate: run failed: {failure}", file=sys.stderr)
        return 1
    return 0
