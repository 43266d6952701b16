"""``hil emulate`` and ``hil fake-device``: a plant emulator device on a pty or TCP port.

``hil emulate [--pty | --tcp PORT] [--lockstep | --free-run] [CONFIG]`` serves the TRMS
plant of CONFIG behind the device core; ``hil fake-device ... --fault NAME=VALUE`` serves the
same core with fault-injection switches (``trms_link.fake``). The first line on stdout is what a
host opens: the pty path, or the ``socket://127.0.0.1:PORT`` URL. Both run until SIGINT or
SIGTERM and then close the port and exit 0.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from hil.commands.common import add_config_args
from hil.errors import UsageError
from hil.runtime.rt import cpu_latency_setting, realtime, set_timer_slack_ns
from trms_link.device import DeviceCore, PlantPort
from trms_link.emulator import Endpoint, PtyLink, TcpLink, serve
from trms_link.fake import FakeDevice, parse_faults
from trms_link.integrator_plant import IntegratorPlant

__all__ = ["add_parser", "run"]

_INTEGRATOR_TICK_US = 1000
LOCKSTEP_SPIN_S = 0.002
"""How long a lockstep pty emulator polls for the next command before it sleeps (s), where
idle CPUs may halt. Where they poll (a 0 µs CPU latency request) it sleeps at once: the
kernel worker that moves the command's bytes then runs on its CPU straight away (measured:
a 60 s fast dry run in 2.9 s instead of 5.5 s)."""
DEADLINE_SPIN_US = 300
"""A free-run pty emulator wakes this long before each tick and polls until it (µs), where
idle CPUs may halt (they wake a median 80 µs late on this project's VM)."""
DEADLINE_SPIN_POLLING_US = 150
"""The same where idle CPUs poll (they wake a median 23 µs and at p99 about 50 µs late)."""


def add_parser(sub) -> None:
    """Register ``emulate`` and ``fake-device`` on the ``hil`` sub-command parser."""
    for name, fake in (("emulate", False), ("fake-device", True)):
        what = ("a fake rig device with fault injection" if fake
                else "the TRMS rig as a device (plant emulator)")
        p = sub.add_parser(
            name, help=f"serve {what} on a pty or TCP port",
            description=f"Serve {what} speaking the wire protocol (docs/protocol.md) on a "
            "pseudo-terminal or on TCP 127.0.0.1. Prints the pty path or the socket:// URL "
            "on the first stdout line; runs until Ctrl-C or SIGTERM.")
        link = p.add_mutually_exclusive_group()
        link.add_argument("--pty", action="store_true",
                          help="serve on a new pseudo-terminal (the default)")
        link.add_argument("--tcp", type=int, metavar="PORT",
                          help="serve on 127.0.0.1:PORT (0: any free port)")
        timing = p.add_mutually_exclusive_group()
        timing.add_argument("--lockstep", action="store_true",
                            help="tick k+1 only once the command answering sample k arrived")
        timing.add_argument("--free-run", action="store_true",
                            help="tick on the device's own clock, like hardware (the default)")
        add_config_args(p, optional=True)
        p.add_argument("--exit-with-parent", type=int, metavar="PID", default=None,
                       help=argparse.SUPPRESS)  # set by hil dry-run for the child it spawns
        p.add_argument("--plant", choices=("trms", "integrator"), default="trms",
                       help="trms: the TRMS model of CONFIG (default); integrator: a double "
                       "integrator per axis at 1 kHz, for protocol work")
        if fake:
            p.add_argument("--fault", dest="faults", action="append", default=[],
                           metavar="NAME=VALUE",
                           help="a fault switch, e.g. corrupt=0.05, drop=0.01, reboot_at_s=5, "
                           "silent_at_s=10, version=2, stuck=enc_pitch (repeatable; "
                           "docs/protocol.md lists them)")
        p.set_defaults(func=run, fake=fake)


def _plant(args) -> tuple[PlantPort, int, str, int, int | None]:
    """The plant, its tick period (µs), a description, the real-time priority to serve it at
    (``runtime.rt_priority``; 0 for the stand-in plant) and the CPU latency to request
    (``runtime.cpu_latency_us``; ``None``: none)."""
    if args.plant == "integrator":
        if args.config is not None or args.overrides:
            raise UsageError("--plant integrator takes no CONFIG or --set")
        plant = IntegratorPlant(tick_period_s=_INTEGRATOR_TICK_US / 1e6)
        return plant, _INTEGRATOR_TICK_US, "double-integrator plant", 0, None
    from hil.build import load_config
    from hil.sim_device import TrmsPlantPort

    cfg = load_config(args.config, args.overrides)
    return (TrmsPlantPort.from_config(cfg), round(cfg.sample_time_s * 1e6),
            f"TRMS plant of {cfg.name}", cfg["runtime.rt_priority"],
            cpu_latency_setting(cfg["runtime.cpu_latency_us"]))


def run(args) -> int:
    """Serve until SIGINT/SIGTERM; 0 on a clean stop."""
    name = "fake-device" if args.fake else "emulate"
    if args.exit_with_parent is not None:
        from hil.runtime.rt import exit_with_parent

        exit_with_parent(args.exit_with_parent, signal.SIGTERM)
    if args.tcp is not None and not 0 <= args.tcp <= 65535:
        raise UsageError(f"--tcp {args.tcp}: a port is within 0..65535")
    plant, tick_us, what, rt_priority, cpu_latency = _plant(args)
    options = dict(lockstep=args.lockstep, min_tick_period_us=tick_us,
                   max_tick_period_us=tick_us)
    device: Endpoint
    if args.fake:
        try:
            faults = parse_faults(args.faults)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        device = FakeDevice(plant, faults, **options)
    else:
        # Its own process: when it is scheduled late, its clock slips rather than bursting
        # (DeviceCore.slip_when_late); it reports the slips when it stops.
        device = DeviceCore(plant, slip_when_late=True, **options)  # type: ignore[arg-type]

    link: PtyLink | TcpLink
    if args.tcp is not None:
        try:
            link = TcpLink.open(args.tcp)
        except OSError as exc:
            raise UsageError(f"--tcp {args.tcp}: cannot listen on 127.0.0.1 "
                             f"({exc.strerror})") from None
        where = link.url
    else:
        link = PtyLink.open()
        where = link.path
    stop_r, stop_w = os.pipe()
    os.set_blocking(stop_w, False)

    def stop(signum: int, frame: object) -> None:
        try:
            os.write(stop_w, b"x")
        except BlockingIOError:
            pass

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(where, flush=True)
        mode = "lockstep" if args.lockstep else "free-run"
        print(f"hil {name}: {mode} device, {what}, {tick_us} µs ticks, on {where} "
              "(Ctrl-C to stop)", file=sys.stderr, flush=True)
        pty = args.tcp is None
        # A free-running device keeps real time, as the rig's microcontroller does: at
        # SCHED_FIFO (where allowed) no other process delays its ticks. Lockstep time is
        # virtual and needs no priority. Either way idle CPUs poll rather than halt while it
        # serves (the CPU latency request): a halted CPU wakes late.
        with realtime(0 if args.lockstep else rt_priority, lock_memory=not args.lockstep,
                      cpu_latency_us=cpu_latency) as scheduling:
            if scheduling.refused:
                print(f"hil {name}: {scheduling}", file=sys.stderr, flush=True)
            # Where idle CPUs may halt, a lockstep emulator on a pty spins between commands
            # (it answers at once instead of a wake-up later) and a free-running one spins
            # into each tick. Where they poll, sleeping is as quick and leaves the CPU to the
            # kernel worker that carries the pty's bytes.
            polls = scheduling.idle_polls
            set_timer_slack_ns(1)  # wake at each tick deadline, not up to 50 µs after it
            serve(device, link, stop_r,
                  spin_s=LOCKSTEP_SPIN_S if args.lockstep and pty and not polls else 0.0,
                  deadline_spin_us=0 if args.lockstep or not pty else
                  DEADLINE_SPIN_POLLING_US if polls else DEADLINE_SPIN_US)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        link.close()
        slips = getattr(device, "slips", 0)
        if slips:
            print(f"hil {name}: its clock slipped {slips} times, "
                  f"{getattr(device, 'slipped_us', 0) / 1000:.1f} ms in all (this process was "
                  "scheduled late)", file=sys.stderr, flush=True)
        os.close(stop_r)
        os.close(stop_w)
    print(f"hil {name}: stopped ({link.dropped_bytes} bytes dropped while no host read)",
          file=sys.stderr, flush=True)
    return 0

