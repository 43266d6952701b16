"""``hil sweep``: many points of a scenario — grids, random draws, a perturbed true plant, a
file of true plants — each simulated, one results row per point, resumable, on local cores or
a Dask cluster. Each row says whether the point's true plant is feasible for the scenario
(``hil.sweep.feasibility``); the summary's percentiles are over the feasible points.

The logic is below the command: the points in ``hil.sweep.points``, the results file in
``hil.sweep.store``, the engines and executors in ``hil.sweep.executors``, the figures in
``hil.sweep.plot``. This module parses, checks up front, drives, prints. Exit 0 ran (failed
points are results), 2 bad usage or a bad point (before anything runs), 1 the sweep could not
go on (a worker lost, the results file unwritable), 130 interrupted (the results file holds
every finished point: rerun to resume).
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import TextIO

from hil.commands.common import (
    STOP_SIGNALS,
    add_config_args,
    add_report_args,
    stop_signals,
    windows_from_args,
)
from hil.errors import UsageError

__all__ = ["add_parser", "run", "Progress", "DEFAULT_METRIC"]

DEFAULT_METRIC = "overall.pitch.rmse_deg"


def add_parser(sub) -> None:
    """Register ``sweep`` on the ``hil`` sub-command parser."""
    p = sub.add_parser(
        "sweep", help="simulate many points of a scenario: grids, random draws, a perturbed "
        "plant", description="Simulate CONFIG at many points: the Cartesian product of the "
        "--grid values with --n draws of the --random and --vary keys. Every point is checked "
        "before anything runs; each gives one results row (the report's metrics, the failure "
        "reason, the overrides, the hil simulate command that re-runs it). Rerun with the "
        "same -o to resume. Exit 0 ran, 2 bad usage or point, 1 the sweep could not go on, "
        "130 interrupted (resumable). docs/sweeps.md has a worked example.")
    add_config_args(p)
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="sweep KEY over these values (repeatable: the grids' product); list "
                   "values are one each: controller.A2=[4,4],[5,5]")
    p.add_argument("--random", action="append", default=[], metavar="KEY=LO:HI",
                   help="draw KEY uniformly in [LO, HI] (whole numbers for an integer key), "
                   "--n times (repeatable)")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=±P%",
                   help="the true plant's KEY (a plant key: main.a, l_cb, ...) drawn uniformly "
                   "within ±P %% of the config's value, --n times; only the simulated plant "
                   "changes (truth.KEY), the controller keeps the model (repeatable)")
    p.add_argument("--plants", metavar="FILE", default=None,
                   help="a file of true plants (configs/robustness/plants_30.yaml; written by "
                   "python -m hil.sweep.plants): each plant's truth.* overrides are a point, "
                   "times the --grid points; the rows carry its place in the file (plant)")
    p.add_argument("--n", type=int, default=None, metavar="N",
                   help="draws of the --random and --vary keys (default 100)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the draws (default 0): the same seed, the same points")
    add_report_args(p)
    p.add_argument("-o", "--output", metavar="RESULTS", default=None,
                   help="the results file, NAME.csv or NAME.parquet (pyarrow): created new, "
                   "or resumed when it holds this sweep's rows; without it nothing is kept")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local worker processes (default: the CPUs this process may use)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the chunks on the Dask scheduler at ADDRESS (tcp://HOST:8786; "
                   "the cluster extra)")
    p.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="points per task (default: the batch simulator's points split evenly "
                   "over the workers, at most 256 a task; the scalar's about 4 tasks per "
                   "worker, at most 4 points)")
    p.add_argument("--engine", choices=("auto", "batch", "scalar"), default="auto",
                   help="the simulator: batch (the points of a task together, as arrays), "
                   "scalar (hil simulate's loop, one point at a time), or auto (the default: "
                   "batch for tasks of 10 points or more, where installed). The rows are the "
                   "same")
    p.add_argument("--metric", default=DEFAULT_METRIC, metavar="NAME",
                   help=f"rank the points by this column, lower is better (default "
                   f"{DEFAULT_METRIC}; overall. may be left out: pitch.max_abs_err_deg)")
    p.add_argument("--top", type=int, default=5, metavar="K", help="best points shown (5)")
    p.add_argument("--plot", metavar="FILE", default=None,
                   help="a PNG: the metric's heatmap over a 2-D --grid, or its histogram over "
                   "a --random / --vary study (the plot extra)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --plot FILE (a results file is never replaced: "
                   "it is resumed)")
    p.set_defaults(func=run)


class Progress:
    """A one-line progress report on a terminal: points done, rate, ETA, failures.

    Parameters
    ----------
    stream : TextIO
        Where it goes (stderr); nothing is written unless it is a terminal.
    total : int
        Points of the sweep.
    resumed : int
        Points finished before this run (not counted in the rate).
    """

    def __init__(self, stream: TextIO, total: int, resumed: int):
        self.stream = stream
        self.on = bool(getattr(stream, "isatty", lambda: False)())
        self.total, self.resumed = total, resumed
        self.t0 = time.monotonic()
        self._width = 0

    def line(self, done: int, failed: int, now: float | None = None) -> str:
        """The text for ``done`` points finished in this run, ``failed`` of all failed."""
        elapsed = (time.monotonic() if now is None else now) - self.t0
        rate = done / elapsed * 60.0 if elapsed > 0 and done else 0.0
        left = self.total - self.resumed - done
        eta = _clock(left / (rate / 60.0)) if rate > 0 else "--:--"
        shown = f"{rate:.1f}" if rate > 0 else "--"
        return (f"{self.resumed + done}/{self.total} points, {shown}/min, ETA {eta}"
                + (f", {failed} failed" if failed else ""))

    def update(self, done: int, failed: int) -> None:
        """Redraw the line (a terminal only)."""
        if not self.on:
            return
        text = self.line(done, failed)
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def close(self) -> None:
        """End the line."""
        if self.on and self._width:
            self.stream.write("\n")
            self.stream.flush()


@contextlib.contextmanager
def _whole_rows():
    """Ctrl-C (and the stop signals) wait while rows are written: a results file never ends
    in half a row because of them (a crash can still cut one; resuming drops it)."""
    caught: list[int] = []
    sigs = [s for s in (signal.SIGINT, *STOP_SIGNALS) if signal.getsignal(s) is not signal.SIG_IGN]
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
                for sig in sigs}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            raise KeyboardInterrupt(signal.Signals(caught[0]).name)


def _describe(tasks) -> str:
    """``3 batch tasks of up to 128 points, 2 scalar tasks of up to 4``."""
    parts = []
    for name in ("batch", "scalar"):
        sizes = [len(t.points) for t in tasks if t.engine == name]
        if sizes:
            parts.append(f"{len(sizes)} {name} task{'s' if len(sizes) > 1 else ''} of up to "
                         f"{max(sizes)} point{'s' if max(sizes) > 1 else ''}")
    return ", ".join(parts)


def _finite(v):
    """``v`` with every NaN or infinity as ``None`` (JSON has neither)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return v


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


def _metric_name(name: str, windows) -> str:
    from hil.sweep.store import metric_columns

    cols = metric_columns(windows)
    for cand in (name, f"overall.{name}"):
        if cand in cols:
            return cand
    raise UsageError(f"--metric {name}: not a metric of this sweep; expected one of "
                     f"{', '.join(cols)}")


def _plot_kind(args, spec) -> str | None:
    if args.plot is None:
        return None
    if len(spec.grids) == 2 and not spec.randoms and not spec.varies and not spec.plants:
        kind = "heatmap"
    elif not spec.grids and (spec.randoms or spec.varies or spec.plants):
        kind = "histogram"
    else:
        raise UsageError("--plot draws a heatmap of a sweep of exactly two --grid keys, or a "
                         "histogram of a --random / --vary / --plants study without --grid; "
                         "this sweep is neither")
    from hil.outputs import check_output_path
    from hil.plots import require_matplotlib

    require_matplotlib()
    check_output_path(Path(args.plot), "--plot", args.force)
    return kind


def _spec(args, plant_set=None):
    from hil.sweep.points import SweepSpec, parse_grid, parse_random, parse_vary

    grids = tuple(parse_grid(g) for g in args.grid)
    randoms = tuple(parse_random(r) for r in args.random)
    varies = tuple(parse_vary(v) for v in args.vary)
    plants = plant_set.plants if plant_set is not None else ()
    if not (grids or randoms or varies or plants):
        raise UsageError("nothing to sweep: give --grid KEY=V1,V2,..., --random KEY=LO:HI, "
                         "--vary KEY=±P% or --plants FILE")
    if args.n is not None and not (randoms or varies):
        raise UsageError("--n draws the --random and --vary keys; this sweep has none")
    n = 100 if args.n is None else args.n
    if n < 1:
        raise UsageError(f"--n {n}: expected at least 1")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: expected a whole number >= 0")
    return SweepSpec(grids, randoms, varies, n, args.seed, plants)


def _executor(args):
    from hil.sweep.executors import DaskCluster, LocalPool, available_cpus

    if args.dask is not None:
        if args.jobs is not None:
            raise UsageError("--jobs sizes the local pool; with --dask the cluster's workers "
                             "run the chunks (give one or the other)")
        return DaskCluster(args.dask)
    return LocalPool(available_cpus() if args.jobs is None else args.jobs)


def run(args) -> int:
    """Check everything, run the points not yet in the results file, summarise."""
    from hil.build import load_config
    from hil.sweep.executors import engine, plan
    from hil.sweep.feasibility import feasible
    from hil.sweep.plants import load_plants
    from hil.sweep.points import load_points, make_points, rerun_command, sweep_id
    from hil.sweep.store import FORMATS, flatten, open_results

    plant_set = load_plants(args.plants) if args.plants is not None else None
    spec = _spec(args, plant_set)
    windows = windows_from_args(args)
    if len(set(windows)) != len(windows):
        raise UsageError("--window: a window is given twice")
    metric = _metric_name(args.metric, windows)
    if args.top < 1:
        raise UsageError(f"--top {args.top}: expected at least 1")
    if args.chunk is not None and args.chunk < 1:
        raise UsageError(f"--chunk {args.chunk}: expected at least 1")
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: expected at least 1")
    if args.output is not None:
        from hil.outputs import check_output_path

        out = Path(args.output)
        if out.suffix.lower() not in FORMATS:
            raise UsageError(f"-o {out}: a results file is NAME.csv or NAME.parquet")
        check_output_path(out, "-o", True)
    plot_kind = _plot_kind(args, spec)
    if not Path(args.config).is_file():
        raise UsageError(f"{args.config}: a sweep reads its config once per point; give a "
                         "regular file")
    if args.engine != "auto":
        engine(args.engine)  # there, or the UsageError that says it is not

    base = load_config(args.config, args.overrides)
    if plant_set is not None and plant_set.preset not in (None, base["plant.preset"]):
        print(f"hil sweep: note: --plants {plant_set.path} perturbs the {plant_set.preset} "
              f"preset; {base.name}'s plant is {base['plant.preset']} (the file's values are "
              "absolute: they replace its true plant's)", file=sys.stderr)
    points = make_points(spec, base)
    cfgs = load_points(args.config, args.overrides, points)  # every point, before anything runs
    feasibility = [feasible(c) for c in cfgs]
    sid = sweep_id(base, points, windows)

    executor = _executor(args)
    store = None
    rows: list[dict] = []
    try:
        if args.output is not None:
            store = open_results(args.output, spec.keys, windows, sid,
                                 plants=bool(spec.plants))
            rows = store.rows
        finished = {r["point"] for r in rows}
        todo = [p.index for p in points if p.id not in finished]
        resumed = len(points) - len(todo)
        tasks = plan(cfgs, todo, executor.workers, args.engine, args.chunk)
        engines = "+".join(sorted({t.engine for t in tasks})) or "none"
        print(f"hil sweep: {len(points)} points of {base.name}"
              + (f", {resumed} already in {store.path}" if resumed and store else "")
              + (f"; running {len(todo)} in {_describe(tasks)} on {executor.describe()}"
                 if todo else "; nothing left to run"), file=sys.stderr, flush=True)
        progress = Progress(sys.stderr, len(points), resumed)
        ran = 0
        t0 = time.perf_counter()
        if todo:
            progress.update(0, sum(1 for r in rows if r["failed"]))
        try:
            with stop_signals():
                for idxs, results in executor.run(cfgs, tasks, windows):
                    new = []
                    for i, res in zip(idxs, results):
                        p = points[i]
                        ok, why = feasibility[i]
                        new.append({"index": p.index, "point": p.id,
                                    **({"plant": p.plant} if spec.plants else {}),
                                    **dict.fromkeys(spec.keys), **dict(p.overrides),
                                    **flatten(res, windows),
                                    "feasible": ok, "infeasible_reason": why or None,
                                    "command": rerun_command(args.config, args.overrides, p,
                                                             windows),
                                    "sweep": sid})
                    if store is not None:
                        with _whole_rows():
                            store.append(new)
                    else:
                        rows.extend(new)
                    ran += len(new)
                    progress.update(ran, sum(1 for r in rows if r["failed"]))
        except KeyboardInterrupt:
            executor.close()
            progress.close()
            kept = (f"{len(rows)} of {len(points)} points are in {store.path}; rerun the same "
                    "command to resume" if store is not None else
                    f"{len(rows)} of {len(points)} points ran; without -o nothing was kept")
            print(f"hil sweep: interrupted: {kept}", file=sys.stderr, flush=True)
            return 130
        wall = time.perf_counter() - t0
        progress.close()
    finally:
        executor.close()
        if store is not None:
            store.close()

    rows = sorted(rows, key=lambda r: r["index"])
    plant_keys = set(spec.plant_keys)
    labels = {p.index: " ".join([*([f"plant {p.plant}"] if p.plant is not None else []),
                                 *(f"{k}={v}" for k, v in p.overrides if k not in plant_keys)])
              for p in points}
    _summary(args, rows, metric, store, ran, wall, engines, executor.describe(), sid, labels)
    if plot_kind is not None:
        from hil.sweep.plot import plot_heatmap, plot_histogram

        title = f"{base.name}: {metric}"
        if plot_kind == "heatmap":
            (xk, xv), (yk, yv) = spec.grids
            plot_heatmap(rows, xk, xv, yk, yv, metric, args.plot, title)
        else:
            plot_histogram(rows, metric, args.plot, title + f" over {len(rows)} points")
        print(f"hil sweep: wrote {args.plot}", file=sys.stderr)
    return 0


def _over_feasible(rows, metric) -> dict:
    """The metric's p50, p95 and max over the feasible points that completed, with the counts
    of feasible points (and of those that failed) and of infeasible ones."""
    from hil.sweep.store import is_number

    feas = [r for r in rows if r["feasible"]]
    done = [r[metric] for r in feas if not r["failed"] and is_number(r[metric])]
    out = {"metric": metric, "feasible": len(feas), "infeasible": len(rows) - len(feas),
           "feasible_failed": sum(1 for r in feas if r["failed"]), "points": len(done),
           "p50": None, "p95": None, "max": None}
    if done:
        import numpy as np

        out["p50"], out["p95"], out["max"] = (float(v) for v in
                                              np.percentile(done, [50, 95, 100]))
    return out


def _summary(args, rows, metric, store, ran, wall, engine_name, where, sid, labels) -> None:
    """Print the summary (or ``--json``); ``labels`` names each point by its index (a plant of
    a --plants file by its place in the file, not its fourteen values)."""
    from hil.sweep.store import is_number

    ok = [r for r in rows if not r["failed"] and is_number(r[metric])]
    best = sorted(ok, key=lambda r: r[metric])[:args.top]
    failed = [r for r in rows if r["failed"]]
    rate = ran / wall * 60.0 if wall > 0 and ran else None
    over = _over_feasible(rows, metric)
    if args.json:
        json.dump(_finite({"sweep": sid, "results": str(store.path) if store is not None else None,
                   "engine": engine_name, "executor": where, "points": len(rows), "ran": ran,
                   "resumed": len(rows) - ran, "failed": len(failed), "wall_s": wall,
                   "points_per_min": rate, "metric": metric, "feasible": over["feasible"],
                   "infeasible": over["infeasible"], "over_feasible": over, "best": best,
                   "rows": rows}),
                  sys.stdout, allow_nan=False, default=str)
        sys.stdout.write("\n")
        return
    head = (f"{len(rows)} points, {len(failed)} failed" + (
        f"; {ran} run in {wall:.1f} s ({rate:.1f} points/min)" if rate else ""))
    print(head + (f"; results in {store.path}" if store is not None else
                  " (no -o: pass -o FILE.csv to keep every row and resume)"))
    if ok:
        import numpy as np

        q = [float(v) for v in np.percentile([r[metric] for r in ok], [0, 50, 95, 100])]
        print(f"{metric} over the {len(ok)} completed points: min {q[0]:.4g}, median "
              f"{q[1]:.4g}, p95 {q[2]:.4g}, max {q[3]:.4g}")
    if over["points"]:
        print(f"{metric} over the {over['points']} feasible completed points: p50 "
              f"{over['p50']:.4g}, p95 {over['p95']:.4g}, max {over['max']:.4g}"
              + (f" ({over['feasible_failed']} feasible points failed: not in these)"
                 if over["feasible_failed"] else ""))
    if over["infeasible"]:
        r = next(r for r in rows if not r["feasible"])
        print(f"infeasible: {over['infeasible']} of {len(rows)} points (no controller can hold "
              f"them; left out of the percentiles), the first: {labels[r['index']]}: "
              f"{r['infeasible_reason']}")
    if ok:
        print(f"best {len(best)} by {metric} (lower is better):")
        for rank, r in enumerate(best, 1):
            print(f"  {rank:>2}. {r[metric]:.6g}  {labels[r['index']]}")
            print(f"      {r['command']}")
    if failed:
        r = failed[0]
        print(f"failed: {len(failed)} points, the first: {labels[r['index']]}: "
              f"{r['failed']}")
        print(f"      {r['command']}")
