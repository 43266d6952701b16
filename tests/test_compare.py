"""``hil compare``: the table is ``hil simulate``'s numbers for each kind, bad input is exit 2
before anything runs, a failed run is a row, and --plot draws every run."""

from __future__ import annotations

import json

import pytest
from runtime_support import SIM1, cli

SHORT = ("--set", "scenario.duration_s=4", "--window", "1:4")


def compare_json(*args: str) -> dict:
    code, out, err = cli("compare", *args, "--jobs", "1", "--json")
    assert code == 0, err
    return json.loads(out)


def test_each_row_is_what_hil_simulate_reports_for_its_kind():
    got = compare_json(SIM1, "--kinds", "dobc,backstepping,integral-backstepping", *SHORT)
    assert [r["kind"] for r in got["runs"]] == ["dobc", "backstepping", "integral-backstepping"]
    from hil.sweep.tune import tuned_overrides

    for r in got["runs"]:
        # The row's flags: the kind's tuned layer (configs/tuned/), the command's --set, the kind.
        assert r["overrides"] == [*tuned_overrides(r["kind"]), "scenario.duration_s=4",
                                  f"controller.kind={r['kind']}"]
        code, out, err = cli("simulate", SIM1, "--no-record", "--json", "--window", "1:4",
                             *[a for o in r["overrides"] for a in ("--set", o)])
        assert code == 0, err
        alone = json.loads(out)
        for key in ("windows", "overall", "saturation_fraction", "control_effort", "ticks"):
            assert r[key] == alone[key], (r["kind"], key)
        assert r["failed"] is None
    assert tuned_overrides("backstepping"), "configs/tuned/backstepping.yaml is checked in"
    plain = compare_json(SIM1, "--kinds", "backstepping", "--gains", "defaults", *SHORT)["runs"]
    assert plain[0]["overrides"] == ["scenario.duration_s=4", "controller.kind=backstepping"]
    assert plain[0]["windows"] != got["runs"][1]["windows"]  # the tuned gains made a difference
    # The kinds differ: a comparison of one law with itself would pass the loop above too.
    yaw = {r["kind"]: r["windows"][0]["pitch"]["iae_deg_s"] for r in got["runs"]}
    assert len(set(yaw.values())) == 3, yaw


def test_several_configs_run_every_kind_each():
    got = compare_json(SIM1, "configs/paper_sim2.yaml", "--kinds", "dobc,backstepping", *SHORT)
    assert [(r["scenario"], r["kind"]) for r in got["runs"]] == [
        ("paper_sim1", "dobc"), ("paper_sim1", "backstepping"),
        ("paper_sim2", "dobc"), ("paper_sim2", "backstepping")]


def test_without_kinds_each_config_runs_its_own():
    got = compare_json(SIM1, *SHORT, "--set", "controller.kind=backstepping")
    assert [r["kind"] for r in got["runs"]] == ["backstepping"]


def test_the_text_table_names_every_run_and_window():
    code, out, err = cli("compare", SIM1, "--kinds", "dobc,backstepping", "--jobs", "1", *SHORT)
    assert code == 0, err
    assert "dobc" in out and "backstepping" in out and "1:4" in out and "tv main" in out


@pytest.mark.parametrize("args, message", [
    (("--kinds", "dobc,fuzzy"), "unknown kind 'fuzzy'"),
    (("--kinds", "dobc,dobc"), "named twice"),
    (("--kinds", ","), "expected a comma-separated list"),
    (("--set", "controller.kindd=pid"), "controller.kindd"),
    (("--window", "5:1"), "--window"),
    (("--jobs", "0"), "--jobs 0"),
])
def test_bad_input_is_exit_2_naming_it(args, message):
    code, out, err = cli("compare", SIM1, *args)
    assert code == 2, (out, err)
    assert message in err and "Traceback" not in err


def test_a_failed_run_is_a_row_not_the_end_of_the_comparison():
    """A yaw limit just below 0: dobc undershoots the yaw by about 1 deg on the way from 60
    deg and crosses it (at 1.8 s), backstepping stays above it and runs on."""
    got = compare_json(SIM1, "--kinds", "dobc,backstepping", "--set", "scenario.duration_s=10",
                       "--set", "limits.yaw_deg=[-0.7, 90]")
    dobc, bs = got["runs"]
    assert dobc["failed"] is not None and "limits.yaw_deg" in dobc["failed"]
    assert dobc["ticks"] < 10_000
    assert bs["failed"] is None and bs["ticks"] == 10_000


def test_an_existing_plot_file_is_refused_before_anything_runs(tmp_path):
    pytest.importorskip("matplotlib")
    plot = tmp_path / "cmp.png"
    plot.write_bytes(b"mine")
    code, _, err = cli("compare", SIM1, "--kinds", "dobc", "--plot", str(plot), *SHORT)
    assert code == 2 and "--plot" in err and plot.read_bytes() == b"mine"


def test_plot_overlays_every_run_of_a_scenario(tmp_path):
    pytest.importorskip("matplotlib")
    from PIL import Image

    plot = tmp_path / "cmp.png"
    code, _, err = cli("compare", SIM1, "configs/paper_sim2.yaml", "--kinds",
                       "dobc,backstepping", "--plot", str(plot), "--jobs", "1", *SHORT)
    assert code == 0, err
    for name in ("cmp_paper_sim1.png", "cmp_paper_sim2.png"):
        with Image.open(tmp_path / name) as im:
            assert im.size[0] > 1000 and im.size[1] > 800
            # Drawn, not blank: many colours (two runs, reference, axes).
            assert len(im.convert("RGB").getcolors(1 << 20)) > 50


PLANTS = """\
preset: feedback-33-220
plants:
  - {truth.tail.a: 0.40}
  - {truth.main.a: 0.40, truth.main.b_pos: 0.05}
  - {truth.tail.a: 0.10, truth.tail.b_pos: 0.13, truth.tail.b_neg: 0.13}
"""


def test_plants_give_each_kind_its_distribution_over_the_feasible_plants(tmp_path):
    """Three true plants: the preset, one whose main rotor cannot hold the beam level (about
    half the thrust: infeasible, left out of the percentiles), the mismatched tail."""
    import numpy as np

    plants = tmp_path / "plants.yaml"
    plants.write_text(PLANTS)
    got = compare_json(SIM1, "--kinds", "dobc,backstepping", "--plants", str(plants), *SHORT)
    assert [r["kind"] for r in got["runs"]] == ["dobc", "backstepping"]
    for r in got["runs"]:
        assert r["plants"] == 3 and r["feasible"] == 2
        feasible = [p["feasible"] for p in r["per_plant"]]
        assert feasible == [True, False, True]
        assert "main" in r["per_plant"][1]["infeasible_reason"]
        # Each plant's row is hil simulate of the plant's --set flags.
        code, out, err = cli("simulate", SIM1, "--no-record", "--json", "--window", "1:4",
                             *[a for o in r["overrides"] for a in ("--set", o)],
                             "--set", "truth.tail.a=0.10",
                             "--set", "truth.tail.b_pos=0.13", "--set", "truth.tail.b_neg=0.13")
        assert code == 0, err
        assert r["per_plant"][2]["windows"] == json.loads(out)["windows"]
        vals = [p["windows"][0]["pitch"]["rmse_deg"] for p in r["per_plant"] if p["feasible"]]
        dist = r["windows"][0]["pitch.rmse_deg"]
        assert dist["p50"] == float(np.percentile(vals, 50)) and dist["max"] == max(vals)
    code, out, err = cli("compare", SIM1, "--kinds", "dobc", "--plants", str(plants), *SHORT,
                         "--jobs", "1")
    assert code == 0, err
    assert "2/3" in out and "p95" in out


def test_plants_need_a_window_and_a_good_file(tmp_path):
    plants = tmp_path / "plants.yaml"
    plants.write_text(PLANTS)
    code, _, err = cli("compare", SIM1, "--plants", str(plants))
    assert code == 2 and "--window" in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("plants:\n  - {truth.tail.q: 1}\n")
    code, _, err = cli("compare", SIM1, "--plants", str(bad), "--window", "1:2")
    assert code == 2 and "plants[0]" in err and "truth.tail.q" in err


def test_tuned_gains_are_a_layer_of_set_flags_applied_before_the_commands_own(tmp_path):
    from hil.sweep.tune import tuned_overrides

    (tmp_path / "pid.yaml").write_text("# hil tune pid ...\ncontroller:\n  kind: pid\n  pid:\n"
                                       "    kp: [1.5, 9.25]\n    feedforward: true\n")
    assert tuned_overrides("pid", tmp_path) == ["controller.pid.kp=[1.5, 9.25]",
                                                "controller.pid.feedforward=True"]
    assert tuned_overrides("lqr", tmp_path) == []
    # Every checked-in layer is one the loader takes for its kind.
    from hil.build import load_config
    from hil.config import configs_dir

    layers = [*sorted((configs_dir() / "tuned").glob("*.yaml")),
              *sorted((configs_dir() / "tuned" / "robust").glob("*.yaml"))]
    assert len(layers) == 6  # five kinds tuned, one robustly
    for layer in layers:
        sets = tuned_overrides(layer.stem, layer.parent)
        cfg = load_config(None, [*sets, f"controller.kind={layer.stem}"])
        assert sets and cfg["controller.kind"] == layer.stem


def test_failed_runs_are_the_distributions_tail_never_nan():
    import math

    from hil.commands.compare import _distribution

    d = _distribution([0.1, 0.2, math.inf, math.inf])
    assert 0.2 <= d["p50"] <= math.inf and not math.isnan(d["p50"])
    assert d["p95"] == math.inf and d["max"] == math.inf
    assert _distribution([0.3] * 19 + [math.inf])["p50"] == pytest.approx(0.3)


def test_gains_robust_applies_the_robust_layer():
    from hil.config import configs_dir
    from hil.sweep.tune import tuned_overrides

    got = compare_json(SIM1, "--kinds", "dobc,pid", "--gains", "robust", *SHORT)["runs"]
    robust = tuned_overrides("dobc", configs_dir() / "tuned" / "robust")
    assert robust and got[0]["overrides"][:len(robust)] == robust
    assert got[1]["overrides"] == ["scenario.duration_s=4", "controller.kind=pid"]  # none
