"""``hil check``: validate a config and print the resolved values."""

from __future__ import annotations

import sys

import yaml

from hil.commands.common import add_config_args, load_from_args


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="validate a config and print the resolved values",
                       description="Validate a scenario (preset, overrides, gain conditions, "
                       "rotor maps) and print every resolved key as YAML. Without CONFIG the "
                       "embedded paper_sim1 scenario is checked. Exit 0 valid, 2 not.")
    add_config_args(p, optional=True)
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = load_from_args(args)
    source = cfg.source or "(embedded default paper_sim1)"
    sys.stdout.write(f"# {source}: valid ({cfg.ticks} ticks at {cfg['scenario.rate_hz']:g} Hz)\n")
    from hil.build import truth_changes

    changes = truth_changes(cfg)
    if changes:  # what the simulated plant has that the model (controller, estimator) has not
        sys.stdout.write("# truth: the simulated plant differs from the model in "
                         + ", ".join(f"{k} {v!r} -> {t!r}" for k, v, t in changes) + "\n")
    yaml.safe_dump(cfg.data, sys.stdout, sort_keys=False, default_flow_style=None, width=100)
    return 0
