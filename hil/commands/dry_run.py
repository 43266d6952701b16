"""``hil dry-run``: the whole protocol path against the plant emulator on a pty."""

from __future__ import annotations

import math

from hil.commands.common import (
    add_config_args,
    add_live_args,
    add_record_args,
    add_report_args,
    live_changes_from_args,
    live_from_args,
    load_from_args,
)

FAST_WATCHDOG_MS = 1000.0
"""Device watchdog of ``--fast`` runs (ms) unless ``--set runtime.watchdog_ms=`` says otherwise."""
DRY_RUN_WATCHDOG_MS = 100.0
"""Device watchdog of real-time dry runs (ms) unless set; ``hil run`` keeps the config's."""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "dry-run", help="rehearse a run against the plant emulator (spawned on a pty)",
        description="Spawn the plant emulator (hil emulate) on a pseudo-terminal and run the "
        "scenario through the real protocol path: handshake, configure, arm, one sample and "
        "one command per tick, disarm. Paced in real time by the emulator's clock (a rehearsal "
        "of the hardware run), or with --fast in lockstep, as fast as possible. Without CONFIG "
        "the embedded paper_sim1 scenario runs. Exit 0 ran, 2 bad config or usage, 1 the run "
        "failed, 130 interrupted.")
    add_config_args(p, optional=True)
    p.add_argument("--fast", action="store_true",
                   help="lockstep: the emulator waits for each command; as fast as possible "
                   f"(the device watchdog becomes {FAST_WATCHDOG_MS:g} ms of wall-clock "
                   f"silence; {DRY_RUN_WATCHDOG_MS:g} ms in real time, 20 ms on the rig; "
                   "samples lost in a row end a dry run only when they span the watchdog)")
    p.add_argument("--backend", metavar="URL", default=None,
                   help="another backend instead of the spawned emulator, e.g. "
                   "inproc://emulator?mode=lockstep or inproc://fake?drop=0.01")
    add_report_args(p)
    add_record_args(p)
    add_live_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    live_from_args(args)  # a bad --live is refused before the emulator starts
    live_changes_from_args(args)
    if not any(o.startswith("runtime.watchdog_ms=") for o in args.overrides):
        # The emulator drives no motor, and on a shared VM a process can be descheduled for
        # 20 ms and more (measured: a 22 ms gap between two samples): the rig's 20 ms
        # watchdog would end a rehearsal at random. Lockstep time is virtual on top of that.
        ms = FAST_WATCHDOG_MS if args.fast else DRY_RUN_WATCHDOG_MS
        args.overrides = [*args.overrides, f"runtime.watchdog_ms={ms}"]
    url = args.backend or f"emulator://?mode={'lockstep' if args.fast else 'free-run'}"
    from hil.runtime.backends import begin_backend

    # The emulator child starts before this process loads the config and the run's modules
    # (about 0.3 s each on the 2-core VM): the two start-ups overlap.
    opening = begin_backend(url, args.config, args.overrides)
    try:
        cfg = load_from_args(args)
        if not any(o.startswith("runtime.max_consecutive_lost_samples=")
                   for o in args.overrides):
            # Nor does a gap shorter than that watchdog end it: on a loaded machine the loop
            # can be stalled for tens of ms (measured: 68 and 83 ms, with nine stray
            # real-time processes competing), which the rig's limit of 50 samples would turn
            # into a failed rehearsal. The gap still counts as missed ticks; hil run keeps
            # the limit.
            n = math.ceil(cfg["runtime.watchdog_ms"] * cfg["scenario.rate_hz"] / 1000)
            if n > cfg["runtime.max_consecutive_lost_samples"]:
                args.overrides = [*args.overrides, f"runtime.max_consecutive_lost_samples={n}"]
                cfg = load_from_args(args)
        from hil.commands.running import execute
    except BaseException:
        opening.cancel()
        raise
    return execute(cfg, url, lambda: opening.open(cfg), args, "dry-run")
