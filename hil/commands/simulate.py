"""``hil simulate``: run a scenario in-process, as fast as it goes (or, watched live, in real
time), record it, and report."""

from __future__ import annotations

import sys
import time

from hil.commands.common import (
    add_config_args,
    add_live_args,
    add_record_args,
    add_report_args,
    live_changes_from_args,
    live_from_args,
    load_from_args,
    print_live,
    print_report,
    windows_from_args,
)
from hil.errors import RunError
from hil.report import RunMetrics
from hil.simulate import simulate
from hil.tick_topics import TickLogger, open_run_recording

_ARMED = 0x2  # trms_link.codec.Status.ARMED: an in-process plant is armed from tick 0


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="run a scenario in-process (plant model + controller)",
                       description="Run a scenario in-process as fast as possible, record every "
                       "tick to MCAP and print the tracking report. With --live, served to "
                       "Foxglove as it runs, in real time unless --fast. Without CONFIG the "
                       "embedded paper_sim1 scenario runs. Exit 0 ran, 2 bad config or "
                       "usage, 1 the run failed (diverged, limit exceeded).")
    add_config_args(p, optional=True)
    add_report_args(p)
    add_record_args(p)
    add_live_args(p)
    p.add_argument("--fast", action="store_true",
                   help="with --live: as fast as possible, not in real time (without --live "
                   "a simulation always runs as fast as possible)")
    p.set_defaults(func=run)


def paced(on_tick, t0_ns: int, period_ns: int):
    """``on_tick`` called no earlier than tick ``k``'s time, ``t0_ns + k * period_ns`` on the
    wall clock (``time.time_ns``, as the recording's log times), so that a simulation watched
    live runs in real time. A tick that is late runs at once: a simulation skips no tick, it
    catches up. Sleeps on the monotonic clock (a wall-clock step does not stall it)."""
    offset = time.monotonic_ns() - time.time_ns()
    start = t0_ns + offset  # tick 0 on the monotonic clock
    clock = time.monotonic_ns

    def tick(k, *rest):
        delay = start + k * period_ns - clock()
        if delay > 0:
            time.sleep(delay * 1e-9)
        if on_tick is not None:
            on_tick(k, *rest)

    return tick


def run(args) -> int:
    cfg = load_from_args(args)
    windows = windows_from_args(args)
    live = live_from_args(args)
    allow_changes = live_changes_from_args(args)
    rec = path = None
    if not args.no_record:
        rec, claim = open_run_recording(cfg, "simulate", "inproc (no protocol)", args.output,
                                        args.force, live=live, live_changes=allow_changes)
        path = claim.path
        print_live(rec, "simulate")
    period_ns = round(cfg.sample_time_s * 1e9)
    period_us = period_ns // 1000
    on_tick = None
    t0_ns = time.time_ns()
    if rec is not None:
        logger = TickLogger(rec, t0_ns, period_ns)

        def on_tick(k, pipe, counts, mv_eff, plant):
            logger.log(k, pipe, (*counts, *mv_eff), k * period_us, k & 0xFFFF, _ARMED)

    if live is not None and not args.fast:
        on_tick = paced(on_tick, t0_ns, period_ns)

    t0 = time.perf_counter()
    failure = None
    metrics = RunMetrics(cfg["scenario.rate_hz"], windows, cfg["plant.input_limit_v"])
    try:
        try:
            simulate(cfg, on_tick, metrics)  # in bounded memory, whatever the duration
        except RunError as exc:
            failure = exc
            if rec is not None:
                rec.event(time.time_ns(), 4, "fault", str(exc))
    finally:
        if rec is not None:
            rec.close()
    if rec is not None and failure is None:
        # The last chunk may not have fitted: the run is complete, its recording is not.
        failure = logger.storage_error()
    wall = time.perf_counter() - t0
    rep = metrics.report(cfg.name)
    rep["wall_s"] = wall
    rep["realtime_factor"] = rep["duration_s"] / wall if wall > 0 else None
    if path is not None:
        rep["recording"] = str(path)
    if failure is not None:
        rep["failed"] = str(failure)
    print_report(rep, args.json)
    if path is not None:
        held = (rec.written or {}).get("/trms/sample", metrics.ticks)
        print(f"hil simulate: recorded {held} ticks to {path}", file=sys.stderr)
    if failure is not None:
        print(f"hil simulate: run failed: {failure}", file=sys.stderr)
        return 1
    return 0
