"""The project installs and starts the normal way: every package in the wheel, the embedded
configs found from a checkout and from an install, the commands without a config.

``.ci/run`` builds the wheel, installs it into a fresh environment and runs the commands from
outside the checkout; these tests check the same properties in this process.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

from runtime_support import cli, sets
from setuptools import find_packages

ROOT = Path(__file__).resolve().parents[1]


def _packages_in_tree() -> set[str]:
    found = set()
    for top in ("hil", "trms_link"):
        for folder, _, files in os.walk(ROOT / top, followlinks=True):  # hil/configs: a link
            if "__init__.py" in files:
                found.add(".".join(Path(folder).relative_to(ROOT).parts))
    return found


def test_package_discovery_finds_every_package_of_the_tree():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setuptools_cfg = cfg["tool"]["setuptools"]
    packages = setuptools_cfg["packages"]
    assert isinstance(packages, dict), "an explicit package list leaves new ones out"
    include = packages["find"]["include"]
    discovered = set(find_packages(where=str(ROOT), include=include))
    tree = _packages_in_tree()
    assert {"hil.runtime", "hil.recording", "hil.commands", "hil.configs",
            "hil.configs.presets"} <= tree
    assert discovered == tree, f"left out of the wheel: {sorted(tree - discovered)}"


def test_embedded_configs_are_the_top_level_configs_folder():
    here = Path(str(resources.files("hil.configs")))
    assert (here / "paper_sim1.yaml").is_file()
    assert (here / "presets" / "feedback-33-220.yaml").is_file()
    assert here.resolve() == (ROOT / "configs").resolve()


def test_python_m_hil_check_works_from_a_plain_checkout():
    # -m puts the working directory first: the checkout's hil, not an installed one.
    out = subprocess.run([sys.executable, "-m", "hil", "check", "configs/paper_sim1.yaml"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("# configs/paper_sim1.yaml: valid (60000 ticks")


def test_hil_without_arguments_lists_the_commands_and_exits_2():
    code, out, err = cli()
    assert code == 2 and out == ""
    for command in ("simulate", "dry-run", "run", "replay", "probe"):
        assert command in err


def test_check_and_simulate_without_a_config_use_the_embedded_default():
    code, out, _ = cli("check")
    assert code == 0 and out.startswith("# (embedded default paper_sim1): valid (60000 ticks")
    code, out, err = cli("simulate", *sets("scenario.duration_s=0.5"), "--no-record", "--json")
    assert code == 0, err
    assert '"scenario": "paper_sim1"' in out and '"ticks": 500' in out
