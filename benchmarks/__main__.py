"""Run the project's benchmarks and print their figures (``--json``: one JSON object).

Usage, from the repository root::

    python -m benchmarks            # all benchmarks, human-readable
    python -m benchmarks --json     # all, as one JSON object on stdout
    python -m benchmarks controller_step_us simulate_realtime_factor

Each ``benchmarks/bench_*.py`` module exposes ``BENCHMARKS``: a dict from the JSON key to a
function taking no arguments and returning a JSON-serialisable result (a number or a dict of
numbers). Timing figures are medians and percentiles, never single runs: the machine is shared.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
from pathlib import Path


def discover() -> dict:
    found: dict = {}
    here = Path(__file__).parent
    for info in sorted(pkgutil.iter_modules([str(here)]), key=lambda i: i.name):
        if info.name.startswith("bench_"):
            module = importlib.import_module(f"benchmarks.{info.name}")
            found.update(module.BENCHMARKS)
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("names", nargs="*", help="benchmark keys to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the benchmark keys and exit")
    args = parser.parse_args(argv)
    registry = discover()
    if args.list:
        print("\n".join(registry))
        return 0
    unknown = [n for n in args.names if n not in registry]
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; known: {', '.join(registry)}",
              file=sys.stderr)
        return 2
    results = {}
    for name in args.names or list(registry):
        t0 = time.perf_counter()
        results[name] = registry[name]()
        if not args.json:
            print(f"{name}: {json.dumps(results[name])}  ({time.perf_counter() - t0:.1f} s)",
                  flush=True)
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
