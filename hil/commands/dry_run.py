"""``hil dry-run``: the whole protocol path against the plant emulator on a pty."""

from __future__ import annotations

from hil.commands.common import add_config_args, add_record_args, add_report_args, load_from_args
from hil.commands.running import execute
from hil.runtime.backends import open_backend

FAST_WATCHDOG_MS = 1000.0
"""Device watchdog of ``--fast`` runs (ms) unless ``--set runtime.watchdog_ms=`` says otherwise."""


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
                   f"(the device watchdog becomes {FAST_WATCHDOG_MS:g} ms of wall-clock silence)")
    p.add_argument("--backend", metavar="URL", default=None,
                   help="another backend instead of the spawned emulator, e.g. "
                   "inproc://emulator?mode=lockstep or inproc://fake?drop=0.01")
    add_report_args(p)
    add_record_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.fast and not any(o.startswith("runtime.watchdog_ms=") for o in args.overrides):
        # Lockstep time is virtual but the device watchdog is wall-clock silence: on a
        # loaded machine a 20 ms scheduling hiccup would trip it in a run that drives no motor.
        args.overrides = [*args.overrides, f"runtime.watchdog_ms={FAST_WATCHDOG_MS}"]
    cfg = load_from_args(args)
    url = args.backend or f"emulator://?mode={'lockstep' if args.fast else 'free-run'}"
    return execute(cfg, open_backend(url, cfg), args, "dry-run")
