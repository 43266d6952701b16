"""``hil compare``: control laws side by side on one or more scenarios.

Each run is ``hil simulate`` of one config with ``--set controller.kind=KIND`` (and the
command's ``--set``), so every number in the table is one a ``hil simulate`` of the printed
flags reproduces. Per run: the windows' max |e|, RMSE and IAE per axis, the saturation
fractions, the control effort (RMS) and its total variation; a run that fails (a soft limit,
divergence) is a row with its reason, never the end of the comparison. ``--plot`` overlays the
runs of each scenario in the paper's figures; ``--plants`` runs each kind over a robustness set
of true plants (``configs/robustness/``) and gives the distribution per kind instead.
"""

from __future__ import annotations

import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hil.errors import UsageError

__all__ = ["add_parser", "run", "run_one", "format_table"]

PLOT_RATE_HZ = 100.0
"""The rate the traces of ``--plot`` are kept at (every tick of a 1 kHz run is 10x more ink)."""


def add_parser(sub) -> None:
    from hil.commands.common import add_report_args

    p = sub.add_parser(
        "compare", help="control laws side by side: one table, overlaid figures",
        description="Run each CONFIG with each controller kind of --kinds (as hil simulate "
        "with --set controller.kind=KIND) and print one table: per window the max |e|, RMSE "
        "and IAE of each axis, the saturation fractions, the control effort and its total "
        "variation. A run that fails is a row with its reason. Exit 0 compared, 2 bad config "
        "or usage.")
    p.add_argument("configs", nargs="*", metavar="CONFIG",
                   help="scenario YAML files (default: the embedded paper_sim1)")
    p.add_argument("--kinds", default=None, metavar="K1,K2,...",
                   help="controller kinds to compare (default: each config's own); one of "
                   "dobc, integral-backstepping, backstepping, pid, lqr")
    p.add_argument("--gains", choices=("tuned", "robust", "defaults"), default="tuned",
                   help="tuned (default): each kind with its tuned gains of "
                   "configs/tuned/KIND.yaml (hil tune), where there is one; robust: those of "
                   "configs/tuned/robust/KIND.yaml (hil tune --plants); defaults: the "
                   "config's own gains")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key in every run, after the tuned gains "
                   "(repeatable)")
    add_report_args(p)
    p.add_argument("--plot", metavar="FILE", default=None,
                   help="write the runs of each scenario overlaid as a PNG (the plot extra); "
                   "with several configs FILE gets the scenario's name before its suffix")
    p.add_argument("--force", action="store_true", help="with --plot: replace FILE if it exists")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPUs this process may use)")
    p.add_argument("--plants", metavar="FILE", default=None,
                   help="robustness: run every kind on each true plant of FILE "
                   "(configs/robustness/plants_30.yaml) and give the distribution per kind "
                   "over the plants the scenario is feasible for (hil.sweep.feasibility)")
    p.set_defaults(func=run)


def _kinds(text: str | None) -> list[str] | None:
    from hil.config.schema import KINDS

    if text is None:
        return None
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    if not kinds:
        raise UsageError(f"--kinds {text!r}: expected a comma-separated list of "
                         f"{', '.join(KINDS)}")
    for k in kinds:
        if k not in KINDS:
            raise UsageError(f"--kinds: unknown kind {k!r}; expected one of {', '.join(KINDS)}")
    if len(set(kinds)) != len(kinds):
        raise UsageError(f"--kinds {text!r}: a kind is named twice")
    return kinds


def _plan(args) -> list[tuple[str | None, list[str], str]]:
    """``(config, overrides, label)`` of every run, every config validated first (a bad key
    is exit 2 before anything runs)."""
    from hil.build import load_config
    from hil.config import configs_dir
    from hil.sweep.tune import tuned_overrides

    kinds = _kinds(args.kinds)
    configs = args.configs or [None]
    runs = []
    for config in configs:
        base = load_config(config, args.overrides)
        for kind in kinds or [base["controller.kind"]]:
            tuned = ([] if args.gains == "defaults" else tuned_overrides(
                kind, configs_dir() / "tuned" / ("robust" if args.gains == "robust" else "")))
            overrides = [*tuned, *args.overrides, f"controller.kind={kind}"]
            load_config(config, overrides)  # the kind's own checks (the LQR's design)
            runs.append((config, overrides, kind))
    return runs


def run_one(config: str | None, overrides: list[str], windows: list[tuple[float, float]],
            trace: bool = False) -> dict:
    """One run as ``hil simulate --no-record --json`` reports it, plus ``failed`` (the
    reason or ``None``) and, with ``trace``, the run's ``t``, reference, measured angles and
    commands at :data:`PLOT_RATE_HZ` (lists, for the figures)."""
    from hil.build import load_config
    from hil.errors import RunError
    from hil.report import RunMetrics
    from hil.simulate import simulate

    cfg = load_config(config, overrides)
    metrics = RunMetrics(cfg["scenario.rate_hz"], windows, cfg["plant.input_limit_v"])
    every = max(1, round(cfg["scenario.rate_hz"] / PLOT_RATE_HZ))
    rows: list[tuple] = []

    def keep(k, pipe, counts, mv_eff, plant):
        if k % every == 0:
            rows.append(pipe.trace_row(k, plant.x if pipe.ideal else pipe.si))

    failed = None
    try:
        simulate(cfg, keep if trace else None, metrics)
    except RunError as exc:
        failed = str(exc)
    rep = metrics.report(cfg.name)
    rep["failed"] = failed
    rep["kind"] = cfg["controller.kind"]
    if trace:
        rep["trace"] = [list(r) for r in rows]
    return rep


def _cell(v, fmt: str = "{:.3f}") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def format_table(runs: list[dict]) -> str:
    """The comparison as text: one line per run (scenario, kind), then per window and overall
    the axes' max |e|, RMSE and IAE (deg, deg s), saturation (%), effort (V RMS) and total
    variation (V)."""
    lines = []
    head = (f"{'scenario':<14} {'kind':<22} {'span':<9} {'yaw max':>8} {'pitch max':>9} "
            f"{'yaw rmse':>8} {'pitch rmse':>10} {'yaw iae':>8} {'pitch iae':>9}")
    lines.append(head)
    lines.append("-" * len(head))
    for r in runs:
        spans = [(f"{w['from_s']:g}:{w['to_s']:g}", w) for w in r["windows"]]
        spans.append(("all", r["overall"]))
        for i, (name, s) in enumerate(spans):
            first = i == 0
            y, p = s["yaw"], s["pitch"]
            lines.append(f"{r['scenario'] if first else '':<14} {r['kind'] if first else '':<22} "
                         f"{name:<9} {_cell(y['max_abs_err_deg']):>8} "
                         f"{_cell(p['max_abs_err_deg']):>9} {_cell(y['rmse_deg']):>8} "
                         f"{_cell(p['rmse_deg']):>10} {_cell(y['iae_deg_s']):>8} "
                         f"{_cell(p['iae_deg_s']):>9}")
    lines.append("")
    head = (f"{'scenario':<14} {'kind':<22} {'sat tail':>8} {'sat main':>8} {'rms tail':>8} "
            f"{'rms main':>8} {'tv tail':>8} {'tv main':>8}  result")
    lines.append(head)
    lines.append("-" * len(head))
    for r in runs:
        sf, ce = r["saturation_fraction"], r["control_effort"]
        result = "ok" if r["failed"] is None else f"FAILED {r['failed']}"
        lines.append(f"{r['scenario']:<14} {r['kind']:<22} {100 * sf['tail']:>7.1f}% "
                     f"{100 * sf['main']:>7.1f}% {ce['tail_rms_v']:>8.3f} "
                     f"{ce['main_rms_v']:>8.3f} {ce['tail_total_variation_v']:>8.1f} "
                     f"{ce['main_total_variation_v']:>8.1f}  {result}")
    lines.append("(max, rmse in deg; iae in deg s; sat: share of ticks the request was at "
                 "the input limit; rms and tv (total variation) of the command in V)")
    return "\n".join(lines)


def _plot_paths(out: str, scenarios: list[str]) -> dict[str, Path]:
    path = Path(out)
    if len(scenarios) == 1:
        return {scenarios[0]: path}
    return {s: path.with_name(f"{path.stem}_{s}{path.suffix or '.png'}") for s in scenarios}


def plot_overlay(runs: list[dict], path: Path, title: str) -> None:
    """The paper's figures with every run of one scenario overlaid: the angle errors, the
    angles against their reference, the two control signals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(3, 2, figsize=(12, 10), sharex=True)
    for r in runs:
        tr = np.asarray(r["trace"], dtype=float).reshape(-1, 9)
        if not len(tr):
            continue
        t = tr[:, 0]
        ref, meas = np.degrees(tr[:, 1:3]), np.degrees(tr[:, 3:5])
        label = r["kind"] + ("" if r["failed"] is None else " (failed)")
        for j in (0, 1):
            (line,) = ax[0, j].plot(t, ref[:, j] - meas[:, j], label=label, lw=1.0)
            ax[1, j].plot(t, meas[:, j], color=line.get_color(), label=label, lw=1.0)
            ax[2, j].plot(t, tr[:, 7 + j], color=line.get_color(), label=label, lw=0.8)
    ref_run = next((r for r in runs if r["trace"]), None)
    if ref_run is not None:
        tr = np.asarray(ref_run["trace"], dtype=float)
        for j in (0, 1):
            ax[1, j].plot(tr[:, 0], np.degrees(tr[:, 1 + j]), "k--", lw=1.0, label="desired")
    names = (("(a) Yaw error", "error (deg)"), ("(b) Pitch error", "error (deg)"),
             ("(c) Yaw angle", "yaw (deg)"), ("(d) Pitch angle", "pitch (deg)"),
             ("(e) Tail control signal U_h", "voltage (V)"),
             ("(f) Main control signal U_v", "voltage (V)"))
    for a, (name, unit) in zip(ax.flat, names):
        a.set(title=name, ylabel=unit)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    for a in ax[2]:
        a.set(xlabel="time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_robustness(args, runs, windows) -> int:
    from hil.commands.common import print_report
    from hil.outputs import check_output_path, claim_output
    from hil.sweep.executors import LocalPool
    from hil.sweep.plants import load_plants

    if not windows:
        raise UsageError("--plants: give the windows to compare over (--window A:B)")
    load_plants(args.plants)  # a bad file is exit 2 before anything runs
    if args.plot:
        from hil.plots import require_matplotlib

        require_matplotlib()
        check_output_path(Path(args.plot), "--plot", args.force)
    pool = LocalPool(_workers(args.jobs))
    try:
        res = robustness(runs, windows, args.plants, pool)
    finally:
        pool.close()
    if args.plot:
        claim = claim_output(args.plot, "--plot", args.force)
        plot_robustness(res, claim.path)
        print(f"hil compare: wrote {claim.path}", file=sys.stderr)
    if args.json:
        print_report({"plants_file": args.plants, "runs": res,
                      "windows": [list(w) for w in windows]}, True)
    else:
        print(format_robustness(res, args.plants))
    return 0


def _workers(jobs: int | None, n: int | None = None) -> int:
    """Worker processes: ``--jobs`` (at least 1) or the CPUs this process may use, and no more
    than ``n`` runs need."""
    from hil.sweep.executors import available_cpus

    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs {jobs}: expected at least 1")
    want = jobs or available_cpus()
    return max(1, want if n is None else min(n, want))


PERCENTILES = (50, 95)


def _distribution(values: list[float]) -> dict:
    """p50, p95 and max of ``values`` (a failed run counts as infinity: it is in the tail)."""
    import numpy as np

    if not values:
        return {"p50": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):  # interpolating between two failed runs: inf - inf
        qs = np.percentile(a, PERCENTILES)
    out = {f"p{q}": float(v) if not math.isnan(v) else math.inf for q, v in zip(PERCENTILES, qs)}
    out["max"] = float(a.max())
    return out


def robustness(runs, windows, plants_path: str, executor) -> list[dict]:
    """Each run of ``runs`` (config, overrides, kind) over every plant of ``plants_path``:
    per run the plants' results and, over the feasible plants, the distribution of each
    window's max |e| and RMSE per axis (:func:`_distribution`)."""
    from hil.build import load_config
    from hil.sweep.executors import plan
    from hil.sweep.feasibility import feasible
    from hil.sweep.plants import load_plants

    plant_set = load_plants(plants_path)
    out = []
    for config, overrides, kind in runs:
        cfgs = [load_config(config, [*overrides, *(f"{k}={v}" for k, v in plant)])
                for plant in plant_set.plants]
        reports: list[dict | None] = [None] * len(cfgs)
        for idxs, reps in executor.run(cfgs, plan(cfgs, range(len(cfgs)), executor.workers),
                                       windows):
            for i, rep in zip(idxs, reps):
                reports[i] = rep
        rows = []
        for i, (cfg, rep) in enumerate(zip(cfgs, reports)):
            ok, why = feasible(cfg)
            rows.append({"plant": i, "feasible": ok, "infeasible_reason": why or None,
                         "failed": rep.get("failed") or None,
                         "windows": rep["windows"], "saturation_fraction":
                         rep["saturation_fraction"]})
        dist = []
        usable = [r for r in rows if r["feasible"]]
        for w in range(len(windows)):
            axes = {}
            for axis in ("yaw", "pitch"):
                for metric in ("max_abs_err_deg", "rmse_deg"):
                    vals = [math.inf if r["failed"] else
                            (r["windows"][w][axis][metric] if r["windows"][w][axis][metric]
                             is not None else math.inf) for r in usable]
                    axes[f"{axis}.{metric}"] = _distribution(vals)
            dist.append({"from_s": windows[w][0], "to_s": windows[w][1], **axes})
        name = load_config(config, overrides).name
        out.append({"scenario": name, "kind": kind, "config": config or "(embedded paper_sim1)",
                    "overrides": overrides, "plants": len(rows), "feasible": len(usable),
                    "failed": sum(1 for r in usable if r["failed"]),
                    "windows": dist, "per_plant": rows})
    return out


def format_robustness(res: list[dict], plants_path: str) -> str:
    """The distribution table of :func:`robustness`, one line per run and window."""
    lines = [f"robustness over the true plants of {plants_path} (percentiles over the plants "
             "each scenario is feasible for; a failed run counts as infinity)"]
    head = (f"{'scenario':<12} {'kind':<22} {'feasible':>8} {'failed':>6} {'window':<7} "
            f"{'yaw max p50':>11} {'p95':>7} {'pitch max p50':>13} {'p95':>7} "
            f"{'yaw rmse p50':>12} {'p95':>7} {'pitch rmse p50':>14} {'p95':>7}")
    lines += [head, "-" * len(head)]
    for r in res:
        for i, w in enumerate(r["windows"]):
            first = i == 0
            cells = []
            for key, width in (("yaw.max_abs_err_deg", 11), ("pitch.max_abs_err_deg", 13),
                               ("yaw.rmse_deg", 12), ("pitch.rmse_deg", 14)):
                cells.append(f"{_cell(w[key]['p50']):>{width}} {_cell(w[key]['p95']):>7}")
            count = f"{r['feasible']}/{r['plants']}" if first else ""
            span = f"{w['from_s']:g}:{w['to_s']:g}"
            lines.append(f"{r['scenario'] if first else '':<12} {r['kind'] if first else '':<22} "
                         f"{count:>8} {str(r['failed']) if first else '':>6} {span:<7} "
                         + " ".join(cells))
    lines.append("(deg; max: the largest |e| in the window; rmse: its RMS)")
    return "\n".join(lines)


def plot_robustness(res: list[dict], path: Path) -> None:
    """Box plots per scenario and window: each kind's max |e| over the feasible plants."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = [(r["scenario"], w) for r in res for w in range(len(r["windows"]))]
    panels = list(dict.fromkeys(panels))
    fig, ax = plt.subplots(len(panels), 2, figsize=(12, 3.8 * len(panels)), squeeze=False)
    for row, (scen, w) in enumerate(panels):
        mine = [r for r in res if r["scenario"] == scen]
        for j, axis in enumerate(("yaw", "pitch")):
            data = []
            for r in mine:
                vals = [p["windows"][w][axis]["max_abs_err_deg"] for p in r["per_plant"]
                        if p["feasible"] and not p["failed"]]
                data.append(np.asarray([v for v in vals if v is not None], dtype=float))
            a = ax[row, j]
            a.boxplot(data, whis=(5, 95), showfliers=True)
            a.set_xticks(range(1, len(mine) + 1), [r["kind"] for r in mine], fontsize=8,
                         rotation=25, ha="right")
            wd = mine[0]["windows"][w]
            a.set(title=f"{scen}: {axis} max|e| over [{wd['from_s']:g}, {wd['to_s']:g}) s",
                  ylabel="deg")
            a.set_yscale("log")
            a.grid(True, alpha=0.3, which="both")
    fig.suptitle("Robustness: whiskers at the 5th and 95th percentiles, feasible plants")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from hil.commands.common import print_report, windows_from_args
    from hil.outputs import check_output_path, claim_output

    windows = windows_from_args(args)
    runs = _plan(args)
    if args.plants is not None:
        return _run_robustness(args, runs, windows)
    plots: dict[str, Path] = {}
    if args.plot:  # refused before anything runs: matplotlib missing, a file in the way
        from hil.build import load_config
        from hil.plots import require_matplotlib

        require_matplotlib()
        scenarios = list(dict.fromkeys(load_config(c, o).name for c, o, _ in runs))
        plots = _plot_paths(args.plot, scenarios)
        for path in plots.values():
            check_output_path(path, "--plot", args.force)
    jobs = _workers(args.jobs, len(runs))
    want = bool(args.plot)
    if jobs == 1:
        results = [run_one(c, o, windows, want) for c, o, _ in runs]
    else:
        with ProcessPoolExecutor(jobs) as pool:
            futures = [pool.submit(run_one, c, o, windows, want) for c, o, _ in runs]
            results = [f.result() for f in futures]
    for (config, overrides, _), rep in zip(runs, results):
        rep["config"] = config or "(embedded paper_sim1)"
        rep["overrides"] = overrides
    for name, path in plots.items():
        claim = claim_output(path, "--plot", args.force)
        mine = [r for r in results if r["scenario"] == name]
        plot_overlay(mine, claim.path, f"{name}: " + ", ".join(r["kind"] for r in mine))
        print(f"hil compare: wrote {claim.path}", file=sys.stderr)
    for rep in results:
        rep.pop("trace", None)
    if args.json:
        print_report({"runs": results, "windows": [list(w) for w in windows]}, True)
    else:
        print(format_table(results))
    return 0
