"""``hil identify``: fit the plant preset's parameters to a rig's own recordings.

A grey-box, output-error fit (``hil.identify``): the plant model simulated with the inputs the
device applied, against the recorded angles and tachos; scipy's ``least_squares`` (the
``identify`` extra). Prints each parameter with its 95 % interval, says which parameters the
data cannot determine (never a number for those), the simulation error on held-out data, and
writes a preset YAML file (``-o``) that ``plant.preset`` accepts. docs/identify.md.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from pathlib import Path

from hil.errors import RunError, UsageError

__all__ = ["add_parser", "run", "identify", "format_result"]


def add_parser(sub) -> None:
    from hil.identify.fit import FitOptions
    from hil.identify.params import DEFAULT_FIT

    d = FitOptions()
    p = sub.add_parser(
        "identify", help="fit the plant preset's parameters to recordings of a rig",
        description="Fit plant parameters to RECORDINGs (hil run / dry-run / simulate of the "
        "configs/identify_*.yaml experiments, or any run) by output error: the model, "
        "simulated segment by segment with the applied inputs, against the recorded angles "
        "and tachos. Prints each parameter with its 95 % interval and which ones the data "
        "cannot determine, the error on held-out segments, and writes a preset (-o). Needs "
        "scipy: pip install 'trms-hil[identify]'. Exit 0 fitted, 1 the fit failed (did not "
        "converge, a map not monotone, nothing determined), 2 bad input.")
    p.add_argument("recordings", nargs="+", metavar="RECORDING", help="MCAP recordings")
    p.add_argument("--fit", default=",".join(DEFAULT_FIT), metavar="KEY,...",
                   help="plant keys to fit (default: %(default)s)")
    p.add_argument("-o", "--output", metavar="PRESET.yaml", default=None,
                   help="write the fitted plant as a preset file")
    p.add_argument("--force", action="store_true",
                   help="replace the -o or --plot file if it exists")
    p.add_argument("--plot", metavar="FILE", default=None,
                   help="held-out data, measured against simulated (fitted and starting "
                   "model), as a PNG (the plot extra)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--validate", action="append", default=[], metavar="RECORDING",
                   help="a recording only to validate on, never fitted (repeatable)")
    p.add_argument("--holdout", type=int, default=d.holdout_every, metavar="N",
                   help="hold out every Nth segment of the fitted recordings for validation "
                   "(default %(default)s; 0: none)")
    p.add_argument("--segment-s", type=float, default=d.segment_s, metavar="S",
                   help="length of the segments simulated from their own initial state "
                   "(default %(default)s s)")
    p.add_argument("--step", type=int, default=d.step, metavar="TICKS",
                   help="compare every TICKS-th tick (default %(default)s)")
    p.add_argument("--max-evaluations", type=int, default=d.max_evaluations, metavar="N",
                   help="give up after N evaluations of the residuals (default %(default)s)")
    p.add_argument("--max-ci", type=float, default=100 * d.max_relative_ci, metavar="PCT",
                   help="a parameter whose 95 %% interval is wider than PCT %% of its value "
                   "is not determined (default %(default)g)")
    p.set_defaults(func=run)


def _options(args):
    from hil.identify.fit import FitOptions

    if not (math.isfinite(args.segment_s) and 0.05 <= args.segment_s <= 60.0):
        raise UsageError(f"--segment-s {args.segment_s:g}: expected 0.05 to 60 seconds")
    if not 1 <= args.step <= 1000:
        raise UsageError(f"--step {args.step}: expected 1 to 1000 ticks")
    if args.holdout < 0 or args.holdout == 1:
        raise UsageError(f"--holdout {args.holdout}: expected 0 (none) or N >= 2 (every Nth "
                         "segment held out)")
    if args.max_evaluations < 1:
        raise UsageError(f"--max-evaluations {args.max_evaluations}: expected at least 1")
    if not (math.isfinite(args.max_ci) and 0.0 < args.max_ci):
        raise UsageError(f"--max-ci {args.max_ci:g}: expected a percentage > 0")
    return FitOptions(segment_s=args.segment_s, step=args.step, holdout_every=args.holdout,
                      max_relative_ci=args.max_ci / 100.0,
                      max_evaluations=args.max_evaluations)


def identify(recordings, validate_with=(), fit="", opts=None, progress=None):
    """Load, check and fit: ``(experiments, result)``. Raises ``HilError`` for bad input."""
    try:
        import scipy  # noqa: F401
    except ImportError:
        raise UsageError("hil identify needs scipy: pip install 'trms-hil[identify]'") from None
    from hil.identify.data import load_experiment
    from hil.identify.fit import FitOptions
    from hil.identify.fit import fit as run_fit
    from hil.identify.params import fit_keys

    paths = list(recordings) + list(validate_with)
    exps = [load_experiment(p) for p in paths]
    rates = {e.Ts for e in exps}
    if len(rates) > 1:
        raise UsageError("the recordings have different tick rates ("
                         + ", ".join(f"{e.path}: {1 / e.Ts:g} Hz" for e in exps)
                         + "); identify recordings of one rate together")
    start = exps[0].model
    keys = fit_keys(fit.split(","), start)
    val_only = list(range(len(recordings), len(paths)))
    return exps, run_fit(exps, keys, start, opts or FitOptions(), val_only, progress)


def format_result(result, exps, seconds: float) -> str:
    """The text report."""
    lines = []
    dur = sum(e.duration_s for e in exps)
    lines.append(f"{len(exps)} recording(s), {dur:.0f} s; {result.segments_fit} segments "
                 f"fitted, {len(result.held_out)} held out")
    lines.append(f"{'parameter':30s} {'start':>12s} {'fitted':>12s} {'±95 %':>10s} "
                 f"{'change':>8s}")
    for r in result.parameters:
        if r.fitted:
            change = 100.0 * (r.value / r.start - 1.0) if r.start else math.nan
            lines.append(f"{r.key:30s} {r.start:12.6g} {r.value:12.6g} {r.ci95:10.3g} "
                         f"{change:7.1f}%")
        else:
            lines.append(f"{r.key:30s} {r.start:12.6g} {'-':>12s} {'-':>10s}  "
                         f"{r.status}: {r.reason}")
    lines.append(f"fit: residual RMS {result.fit_rms:.3f} of the sensors' resolution (about 1 "
                 f"when the model explains the data), {result.evaluations} evaluations, "
                 f"{seconds:.0f} s")
    if result.fit_rms > 3.0:
        lines.append("  the model explains the data only to "
                     f"{result.fit_rms:.1f}x the sensors' resolution: effects it does not have "
                     "(friction's stiction, the cable's pull) or a wrong rig map; docs/identify.md")
    for group in result.groups:
        lines.append("cannot tell apart: " + ", ".join(group) + " (only a combination shows)")
    for a, b, c in result.correlations:
        lines.append(f"correlated: {a} and {b} ({c:+.3f})")
    for note in result.notes:
        lines.append("note: " + note)
    v, v0 = result.validation, result.validation_start
    if v is not None and v0 is not None:
        lines.append(f"held-out simulation error ({v.segments} segments), RMS: yaw "
                     f"{math.degrees(v.rms[0]):.3f} deg, pitch {math.degrees(v.rms[1]):.3f} deg, "
                     f"tachos {v.rms[2]:.2f} / {v.rms[3]:.2f} rad/s; the starting model: "
                     f"{math.degrees(v0.rms[0]):.3f} deg, {math.degrees(v0.rms[1]):.3f} deg, "
                     f"{v0.rms[2]:.2f} / {v0.rms[3]:.2f} rad/s")
    else:
        lines.append("no held-out data (--holdout 0 and no --validate): no validation")
    return "\n".join(lines)


def _as_json(result, exps, seconds: float, output: str | None) -> dict:
    def num(x):
        return None if x is None or not math.isfinite(x) else x

    return {
        "recordings": [e.path for e in exps],
        "parameters": [{"key": r.key, "start": r.start,
                        "value": r.value if r.fitted else None,
                        "ci95": num(r.ci95) if r.fitted else None, "status": r.status,
                        "reason": r.reason} for r in result.parameters],
        "groups": result.groups,
        "correlations": [list(c) for c in result.correlations],
        "fit_rms": num(result.fit_rms), "evaluations": result.evaluations,
        "segments_fit": result.segments_fit, "segments_held_out": len(result.held_out),
        "validation": result.validation.as_dict() if result.validation else None,
        "validation_start": (result.validation_start.as_dict() if result.validation_start
                             else None),
        "notes": result.notes, "seconds": round(seconds, 2), "preset": output,
    }


def _plot(path, exps, result, step: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.identify.fit import validate

    fitted = validate(exps, result.held_out, result.params, step, traces=True)
    start = validate(exps, result.held_out, result.start, step, traces=True)
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    labels = ("yaw (deg)", "pitch (deg)", "tail rotor (rad/s)", "main rotor (rad/s)")
    offset, ticks = 0.0, []
    for (e_i, t, meas, sim), (_, _, _, sim0) in zip(fitted.traces, start.traces):
        tt = t - t[0] + offset
        for row, ax in enumerate(axes):
            k = 180.0 / math.pi if row < 2 else 1.0
            ax.plot(tt, meas[row] * k, color="0.55", lw=1.2,
                    label="measured" if offset == 0.0 else None)
            ax.plot(tt, sim0[row] * k, color="tab:red", lw=0.9, ls="--",
                    label="starting model" if offset == 0.0 else None)
            ax.plot(tt, sim[row] * k, color="tab:blue", lw=0.9,
                    label="fitted model" if offset == 0.0 else None)
        ticks.append((offset, f"{Path(exps[e_i].path).stem}\n{t[0]:.0f} s"))
        offset = tt[-1] + 0.3
        for ax in axes:
            ax.axvline(offset - 0.15, color="0.85", lw=0.8)
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xticks([a for a, _ in ticks[:: max(1, len(ticks) // 8)]])
    axes[-1].set_xticklabels([b for _, b in ticks[:: max(1, len(ticks) // 8)]], fontsize=7)
    axes[-1].set_xlabel("held-out segments (not used for the fit), each from its best "
                        "initial state")
    v = result.validation
    fig.suptitle("hil identify: held-out data, measured against simulated"
                 + (f" (fitted: yaw {math.degrees(v.rms[0]):.3f} deg, pitch "
                    f"{math.degrees(v.rms[1]):.3f} deg RMS)" if v else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _command(args) -> str:
    """The command line that reproduces this fit (for the preset's header)."""
    words = ["hil", "identify", *args.recordings, "--fit", args.fit]
    for v in args.validate:
        words += ["--validate", v]
    words += ["--holdout", str(args.holdout), "--segment-s", f"{args.segment_s:g}",
              "--step", str(args.step), "--max-ci", f"{args.max_ci:g}",
              "--max-evaluations", str(args.max_evaluations)]
    return " ".join(shlex.quote(w) for w in words)


def run(args) -> int:
    from hil import build
    from hil.identify.preset import check_monotone, render_preset
    from hil.outputs import check_output_path, claim_output

    def progress(msg: str) -> None:
        if not args.json:
            print(f"hil identify: {msg}", file=sys.stderr, flush=True)

    opts = _options(args)
    if args.output:
        check_output_path(Path(args.output), "-o", args.force)
    if args.plot:
        from hil.plots import require_matplotlib

        require_matplotlib()
        check_output_path(Path(args.plot), "--plot", args.force)
        if opts.holdout_every == 0 and not args.validate:
            raise UsageError("--plot shows held-out data: give --holdout N or --validate "
                             "RECORDING")
    t0 = time.monotonic()
    exps, result = identify(args.recordings, args.validate, args.fit, opts, progress)
    seconds = time.monotonic() - t0
    for e in exps:
        for note in e.notes:
            progress(note)
    if not any(r.fitted for r in result.parameters):
        print(format_result(result, exps, seconds), file=sys.stderr)
        raise RunError("the recordings determine none of the parameters asked for; no "
                       "preset written")
    cfg = exps[0].cfg
    if args.output:
        check_monotone(result.params, cfg["plant.rotor_slope_min_n_per_v"],
                       cfg["plant.input_limit_v"])
        text = render_preset(cfg["plant"], result, [e.path for e in exps], _command(args))
        claim = claim_output(args.output, "-o", args.force)
        try:
            Path(claim.path).write_text(text, encoding="utf-8")
        except OSError as exc:
            claim.discard()
            raise RunError(f"-o {claim.path}: cannot write: {exc.strerror}") from None
        # The preset must load as any preset does (the monotonicity check included).
        build.plant_params(build.load_config(overrides=[f"plant.preset={claim.path}"]))
    if args.plot:
        claim = claim_output(args.plot, "--plot", args.force)
        try:
            _plot(claim.path, exps, result, opts.step)
        except Exception:
            claim.discard()
            raise
    if args.json:
        print(json.dumps(_as_json(result, exps, seconds, args.output), indent=2))
    else:
        print(format_result(result, exps, seconds))
        if args.output:
            print(f"wrote {args.output}: use it with --set plant.preset={args.output}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
