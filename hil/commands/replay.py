"""``hil replay``: re-run the controller on a recording's measurements."""

from __future__ import annotations

import json
import sys
import time

from hil.commands.common import add_record_args
from hil.errors import RunError
from hil.replay import load_recording, replay
from hil.tick_topics import SAMPLE, TickLogger, open_run_recording


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay", help="re-run the controller on a recording's measurements",
        description="Feed the recorded measurements (raw counts, commands in effect) to a "
        "fresh controller built from the recorded config. --verify checks that the commands "
        "come out bit for bit as recorded (exit 1 and the first differing tick if not). With "
        "--set the controller changes and the replay writes a what-if recording of the "
        "commands it would have sent, marked open-loop.")
    p.add_argument("recording", help="an MCAP recording of hil simulate, dry-run or run")
    p.add_argument("--verify", action="store_true", help="check the commands bit for bit")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="change the controller (or any key) for a what-if replay")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_record_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.verify and args.overrides:
        print("hil replay: note: --verify with --set compares a changed controller with the "
              "recorded one; differences are expected", file=sys.stderr)
    rec, cfg, notes = load_recording(args.recording, args.overrides)
    for note in notes:
        print(f"hil replay: warning: {note}", file=sys.stderr)
    out_rec = path = None
    on_tick = None
    write = bool(args.overrides or args.output) and not args.no_record
    if write and args.output is not None:
        import os

        from hil.errors import UsageError

        try:
            same = os.path.samefile(args.output, args.recording)
        except OSError:
            same = False
        if same:
            raise UsageError(f"-o {args.output} is the recording being replayed; the what-if "
                             "goes to another file")
    if write:
        out_rec, claim = open_run_recording(cfg, "replay", f"replay of {args.recording} "
                                            "(open loop)", args.output, args.force)
        path = claim.path
        s = rec.columns(SAMPLE)
        t0 = int(s["log_time_ns"][0]) if len(s["log_time_ns"]) else time.time_ns()
        logger = TickLogger(out_rec, t0, round(cfg.sample_time_s * 1e9))
        dev_t, seqs, status = (s["t_device_us"].tolist(), s["seq"].tolist(),
                               s["status"].tolist())
        out_rec.event(t0, 2, "replay", f"open-loop replay of {args.recording} with "
                      f"{' '.join(args.overrides) or 'no changes'}: the plant never received "
                      "these commands")

        def on_tick(i, k, pipe, row):
            logger.log(k, pipe, row, dev_t[i], seqs[i], status[i])

    t0 = time.perf_counter()
    try:
        res = replay(rec, cfg, on_tick)
    finally:
        if out_rec is not None:
            out_rec.close()
    wall = time.perf_counter() - t0
    sim_s = res.ticks * cfg.sample_time_s
    out = {"recording": args.recording, "ticks": res.ticks, "open_loop": bool(args.overrides),
           "overrides": list(args.overrides), "wall_s": wall,
           "realtime_factor": sim_s / wall if wall > 0 else None,
           "identical": res.identical, "compared_ticks": res.compared,
           "missing_ticks": list(res.gap) if res.gap else None,
           "first_difference": res.first_difference,
           "max_abs_diff_mv": {"tail": res.max_abs_diff_mv[0], "main": res.max_abs_diff_mv[1]},
           "truncated": bool(notes)}
    if path is not None:
        out["output"] = str(path)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"replayed {res.ticks} ticks of {args.recording} in {wall:.2f} s "
              f"({out['realtime_factor']:.0f}x real time)")
        if res.identical:
            print("  commands identical to the recording, bit for bit")
        elif res.first_difference is None and res.gap is not None:
            print(f"  identical up to tick {res.gap[0] - 1}; ticks {res.gap[0]}..{res.gap[1]} "
                  "are missing from the file (a damaged part): the rest cannot be verified")
        elif res.first_difference is None:
            print("  nothing compared: the recording holds no tick with a command")
        else:
            d = res.first_difference
            print(f"  first difference at tick {d['tick']}: recorded {d['recorded_mv']} mV, "
                  f"replayed {d['replayed_mv']} mV; largest difference "
                  f"{out['max_abs_diff_mv']['tail']} / {out['max_abs_diff_mv']['main']} mV")
        if path is not None:
            print(f"  what-if recording (open loop): {path}")
    if args.verify and res.first_difference is not None:
        raise RunError(f"--verify: the replayed commands differ from the recording from tick "
                       f"{res.first_difference['tick']} on")
    if args.verify and res.compared == 0:
        raise RunError("--verify: nothing to compare: the recording holds no tick with both a "
                       "sample and a command")
    if args.verify and res.gap is not None:
        raise RunError(f"--verify: identical for the {res.compared} ticks before tick "
                       f"{res.gap[0]}; the file lacks ticks {res.gap[0]}..{res.gap[1]} (a "
                       "damaged part), so the rest cannot be verified")
    return 0
