"""``hil probe``: the first thing to run on a new rig (identity, live readings, the bump test)."""

from __future__ import annotations

import json
import secrets
import sys

from hil.commands.common import add_config_args, baud_rate, load_from_args, stop_signals
from hil.errors import RunError, UsageError

__all__ = ["add_parser", "run"]

PROBE_DEFAULT_CONFIG = "paper_exp1.yaml"
"""Without CONFIG: the embedded rig experiment, which starts with the beam at rest."""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "probe", help="bring up a rig: identity, live readings, which way each channel turns",
        description="Handshake with the device at PORT, print its identity and configuration "
        "report, then stream its readings without arming (angles, rotor speeds, counts, "
        "status bits, link counters): move the beam by hand and watch the encoders count. "
        "With --bump: arm with a low voltage limit (probe.bump_v, 0.5 V), pulse the tail, then "
        "the main rotor, and check that each tacho and the beam move the way the conventions "
        "say (docs/protocol.md §1); a table says pass, reversed or no motion per channel. "
        "Motors go to 0 V and the device is disarmed on every way out. The config gives the "
        "rig's signs and zeros (rig:); without CONFIG the embedded paper_exp1 (from rest). "
        "Exit 0 all good, 1 a channel failed or the device misbehaved, 2 usage, 130 "
        "interrupted during the bump.")
    add_config_args(p, optional=True)
    p.add_argument("--port", required=True,
                   help="serial port path or backend URL (as hil run / hil dry-run --backend)")
    p.add_argument("--baud", type=baud_rate, default=921600, help="baud rate (default 921600)")
    p.add_argument("--bump", action="store_true",
                   help="arm and pulse each rotor at probe.bump_v to check the directions")
    p.add_argument("--seconds", type=float, default=None, metavar="S",
                   help="stream the readings this long (default: until Ctrl-C; with --bump: "
                   "none)")
    p.add_argument("--yes", action="store_true", help="with --bump: arm without asking")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.set_defaults(func=run)


def _confirm(port: str, volts: float) -> None:
    if not sys.stdin.isatty():
        raise UsageError("refusing to arm the motors for --bump without confirmation: stdin "
                         "is not a terminal; pass --yes")
    try:
        answer = input(f"Arm the TRMS on {port} and pulse each rotor at {volts:g} V? Stand "
                       "clear of the rotors; the beam will move. [y/N] ")
    except EOFError:  # Ctrl-D: no answer is no
        raise UsageError("not armed: no answer (end of input)") from None
    if answer.strip().lower() not in ("y", "yes"):
        raise UsageError("not armed: the answer was not yes")


def _line(r: dict) -> str:
    c, link = r["counts"], r["link"]
    return (f"t {r['t_s']:8.2f} s  yaw {r['yaw_deg']:+8.2f}° ({c['enc_yaw']:+d})  "
            f"pitch {r['pitch_deg']:+7.2f}° ({c['enc_pitch']:+d})  "
            f"tail {r['omega_tail_rad_s']:+7.1f} rad/s ({c['tacho_tail']:+d})  "
            f"main {r['omega_main_rad_s']:+7.1f} rad/s ({c['tacho_main']:+d})  "
            f"{r['status']}  frames {link['frames']} bad {link['bad_frames']} "
            f"lost {link['samples_lost']}")


def _table(bump: dict) -> str:
    rows = [f"bump test at {bump['bump_v']:g} V:",
            f"  {'channel':<11} {'result':<12} {'measured':>10} {'model':>10}  check"]
    for name, c in bump["channels"].items():
        rows.append(f"  {name:<11} {c['result'].upper() if c['result'] != 'pass' else 'pass':<12}"
                    f" {c['measured']:>+10.2f} {c['expected']:>+10.2f}  {c['unit']:<5} "
                    f"{c['check']}")
    rows.append("  all channels pass" if bump["passed"] else
                "  FAILED: fix the wiring or the config's rig: signs (docs/config.md), then "
                "probe again")
    return "\n".join(rows)


def _steps(probe, cfg, args, result: dict, out) -> None:
    """Bring-up, the stream and the bump test, filling ``result``; the caller stops safely."""
    result["device"] = probe.connect(args.bump)
    if not args.json:
        d = result["device"]
        print(f"device: protocol {d['proto']}, firmware {d['firmware']}, uid "
              f"{d['device_uid']}, reset cause {d['reset_cause']}, faults "
              f"0x{d['faults']:04x}", file=out)
        print(f"configured: {d['tick_period_us']} µs per tick, watchdog "
              f"{d['watchdog_us'] / 1000:g} ms, voltage limit ±{d['voltage_limit_mv']} mV, "
              f"mode {('free-run', 'lockstep')[d['mode']]}, encoders "
              f"{d['encoder_counts_per_rev']} counts/rev, tachos "
              f"{[k / 1e9 for k in d['tacho_nrad_s_per_count']]} rad/s per count",
              file=out)
    seconds = args.seconds
    if seconds is not None or not args.bump:
        tty = out.isatty() and not args.json

        def show(r):
            if args.json:
                return
            out.write(("\r" if tty else "") + _line(r) + ("" if tty else "\n"))
            out.flush()

        result["stream"] = probe.stream(seconds, 0.25 if tty else 1.0, show)
        if tty:
            out.write("\n")
    if args.bump:
        probe.wait_still()
        if not args.json:
            print(f"arming with a ±{cfg['probe.bump_v']:g} V limit", file=out, flush=True)
        lines: list[str] = []
        result["bump"] = probe.bump(lines.append)  # disarmed when it returns
        if not args.json:
            print("\n".join(lines), file=out)
            print(_table(result["bump"]), file=out)


def run(args) -> int:
    from hil.build import load_config
    from hil.runtime.backends import open_backend
    from hil.runtime.probe import Probe

    if args.config is None:
        from hil.config import configs_dir

        cfg = load_config(configs_dir() / PROBE_DEFAULT_CONFIG, args.overrides)
    else:
        cfg = load_from_args(args)
    if args.seconds is not None and not args.seconds > 0:
        raise UsageError(f"--seconds: expected a number of seconds > 0, got {args.seconds:g}")
    port = args.port
    url = port if "://" in port else f"serial://{port}?baud={args.baud}"
    if args.bump and not args.yes:
        _confirm(port, cfg["probe.bump_v"])
    out = sys.stdout

    def event(level, name, message):
        if level == "warning":
            print(f"hil probe: warning: {message}", file=sys.stderr)

    backend = open_backend(url, cfg)
    probe = Probe(cfg, backend.transport, secrets.randbits(32) or 1, event)
    result: dict = {"backend": url}
    failure: BaseException | None = None
    try:
        with stop_signals():  # restored before the teardown below
            _steps(probe, cfg, args, result, out)
    except KeyboardInterrupt as exc:
        failure = exc
    except RunError as exc:
        failure = exc
        result["failed"] = str(exc)
    finally:
        result["safe_stop"] = probe.close()
        backend.close()
    if args.json:
        json.dump(result, out)
        out.write("\n")
    if isinstance(failure, KeyboardInterrupt):
        print(f"hil probe: interrupted ({failure or 'Ctrl-C'}); {result['safe_stop']}",
              file=sys.stderr)
        return 130
    if failure is not None:
        print(f"hil probe: failed: {failure}; {result['safe_stop']}", file=sys.stderr)
        return failure.exit_code
    if "bump" in result and not result["bump"]["passed"]:
        bad = [n for n, c in result["bump"]["channels"].items() if c["result"] != "pass"]
        print(f"hil probe: the bump test failed on {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0
