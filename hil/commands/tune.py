"""``hil tune KIND``: the kind's gains tuned on the nominal plant by the objective and budget
every kind gets (``hil.sweep.tune``), the best points printed and the winner written as a
config layer."""

from __future__ import annotations

import json
import shlex
import sys
import time

from hil.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tune", help="tune a controller kind's gains on paper_sim1 and paper_sim2",
        description="Run the kind's defaults and --budget random points of its search space on "
        "paper_sim1 and paper_sim2 (nominal plant) and rank them by one objective: each "
        "tracking metric over its target, summed (docs/controller.md, Tuning). The same budget "
        "and objective serve every kind. Exit 0 tuned, 2 usage.")
    p.add_argument("kind", help="dobc, integral-backstepping, backstepping, pid or lqr")
    p.add_argument("--budget", type=int, default=200, metavar="N",
                   help="random points besides the defaults (default 200)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the draws")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local worker processes (default: the CPUs this process may use)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the chunks on a Dask distributed scheduler (the cluster extra)")
    p.add_argument("--plants", metavar="FILE", default=None,
                   help="also run every point on true plants of FILE (configs/robustness/"
                   "plants_30.yaml) and add their 95th percentiles to the score: a robust "
                   "tuning")
    p.add_argument("--plants-n", type=int, default=20, metavar="N",
                   help="with --plants: the first N plants of FILE feasible for each scenario "
                   "(default 20)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a config key in every run, before the point's gains "
                   "(repeatable): --set plant.preset=my_rig.yaml tunes on an identified rig "
                   "(hil identify)")
    p.add_argument("--top", type=int, default=5, metavar="N", help="best points to print")
    p.add_argument("-o", "--output", metavar="FILE", default=None,
                   help="write the winner as a config layer (YAML), a new file")
    p.add_argument("--force", action="store_true", help="with -o: replace FILE if it exists")
    p.add_argument("--json", action="store_true", help="print the ranking as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from hil.config import configs_dir
    from hil.sweep.executors import DaskCluster, LocalPool, available_cpus
    from hil.sweep.tune import SCENARIOS, SPACES, render, tune, tuning_plants

    if args.kind not in SPACES:
        raise UsageError(f"hil tune {args.kind}: expected one of {', '.join(SPACES)}")
    if args.budget < 0:
        raise UsageError(f"--budget {args.budget}: expected 0 or more")
    if args.top < 1:
        raise UsageError(f"--top {args.top}: expected at least 1")
    if args.plants_n < 1:
        raise UsageError(f"--plants-n {args.plants_n}: expected at least 1")
    from hil.build import load_config

    for name, _ in SCENARIOS:  # a bad --set: exit 2 before any run
        load_config(configs_dir() / name, args.overrides)
    plants = (tuning_plants(args.plants, args.plants_n, configs_dir(), args.overrides)
              if args.plants is not None else None)
    if args.output is not None:
        from pathlib import Path

        from hil.outputs import check_output_path

        check_output_path(Path(args.output), "-o", args.force)
    executor = (DaskCluster(args.dask) if args.dask is not None
                else LocalPool(available_cpus() if args.jobs is None else args.jobs))
    t0 = time.perf_counter()
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if sys.stderr.isatty() and (now - last[0] > 0.5 or done == total):
            last[0] = now
            print(f"\rhil tune: {done}/{total} runs, {now - t0:.0f} s", end="",
                  file=sys.stderr, flush=True)

    try:
        ranked = tune(args.kind, args.budget, args.seed, executor, configs_dir(), progress,
                      plants, args.overrides)
    finally:
        executor.close()
    if sys.stderr.isatty():
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    default = next(c for c in ranked if c.index == 0)
    best = ranked[0]
    command = shlex.join(["hil", "tune", args.kind, "--budget", str(args.budget), "--seed",
                          str(args.seed), *(["--plants", args.plants, "--plants-n",
                                             str(args.plants_n)] if plants else []),
                          *(f"--set={o}" for o in args.overrides)])
    note = (f"Robust: every point also ran on the first {args.plants_n} plants of "
            f"{args.plants} feasible for each scenario; the score adds each metric's 95th "
            "percentile over them over its target." if plants else "")
    if args.output is not None:
        from hil.outputs import claim_output

        claim = claim_output(args.output, "-o", args.force)
        claim.path.write_text(render(args.kind, best, default, args.budget, args.seed, command,
                                     note))
        print(f"hil tune: wrote {claim.path}", file=sys.stderr)
    if args.json:
        json.dump({"kind": args.kind, "budget": args.budget, "seed": args.seed, "wall_s": wall,
                   "default": {"score": default.score, "rank": ranked.index(default) + 1},
                   "plants": [len(p) for p in plants] if plants else None,
                   "ranking": [{"point": c.index, "score": c.score, "robust": c.robust,
                                "overrides": c.overrides[1:],
                                "failed": [r.get("failed") for r in c.reports]}
                               for c in ranked[:args.top]]}, sys.stdout)
        print()
        return 0
    print(f"hil tune {args.kind}: {len(ranked)} points x 2 scenarios in {wall:.0f} s; "
          f"the defaults score {default.score:.4g} (rank {ranked.index(default) + 1})")
    for c in ranked[:args.top]:
        sets = " ".join(shlex.quote(f"--set={o}") for o in c.overrides[1:]) or "(defaults)"
        print(f"  point {c.index:>4}  score {c.score:8.4g}  {sets}")
    return 0
