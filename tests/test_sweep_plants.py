"""Robustness sets (``hil.sweep.plants``) and ``hil sweep --plants``: the checked-in set is
what its command writes, each plant is a point (times the grid), its row says its plant and
its feasibility, its re-run command reproduces it, the summary's percentiles are over the
feasible points, and a bad plants file is a clear error (exit 2) naming file, entry and key.

Runs are short (a second or two, three or four plants): what is tested is the bookkeeping.
"""

from __future__ import annotations

import contextlib
import io
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from hil.build import load_config, truth_params
from hil.cli import main
from hil.errors import UsageError
from hil.sweep.feasibility import feasible
from hil.sweep.plants import (
    ROBUSTNESS_KEYS,
    generate,
    load_plants,
    render,
    value_text,
)
from hil.sweep.plants import main as plants_main
from hil.sweep.store import flatten, metric_columns

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")
SET = ROOT / "configs" / "robustness" / "plants_30.yaml"
SET_COMMAND = ("python -m hil.sweep.plants --preset feedback-33-220 --n 400 --seed 15 "
               "--spread 30 -o configs/robustness/plants_30.yaml")
# 1.5 s with the loss of effectiveness at 0.5 s: the statics of the loss act in the run
SHORT = ["--set", "scenario.duration_s=1.5", "--set", "scenario.disturbances.0.from_s=0.5",
         "--window", "1:1.5"]
WEAK_MAIN = {"truth.main.a": 0.657, "truth.main.b_pos": 0.0864, "truth.main.b_neg": -0.1836}


def cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def plants_file(tmp_path: Path, plants: list[dict], name: str = "plants.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"preset": "feedback-33-220", "plants": plants},
                                   sort_keys=False))
    return path


# --- the checked-in set -----------------------------------------------------------------------


def test_the_checked_in_set_is_what_its_command_writes(tmp_path):
    text = SET.read_text()
    assert f"#     {SET_COMMAND} --force\n" in text
    assert text == render(generate("feedback-33-220", 400, 15, 30.0), "feedback-33-220", 15,
                          30.0, "configs/robustness/plants_30.yaml"), \
        f"stale: regenerate it with {SET_COMMAND} --force"
    # and the command itself writes those bytes
    out = tmp_path / "again.yaml"
    argv = shlex.split(SET_COMMAND)[3:]
    argv[argv.index("-o") + 1] = str(out)
    assert plants_main(argv) == 0
    assert out.read_text().replace(str(out), "configs/robustness/plants_30.yaml") == text


def test_the_set_is_400_plants_of_the_fourteen_keys_within_30_percent_of_the_preset():
    data = yaml.safe_load(SET.read_text())
    assert (data["preset"], data["seed"], data["spread_percent"]) == ("feedback-33-220", 15, 30)
    plants = data["plants"]
    assert len(plants) >= 400
    nominal = load_config(None, ["plant.preset=feedback-33-220"])
    keys = [f"truth.{k}" for k in ROBUSTNESS_KEYS]
    factors = np.array([[p[k] / nominal[f"plant.{k[len('truth.'):]}"] for k in keys]
                        for p in plants])
    assert all(list(p) == keys for p in plants)
    assert factors.min() >= 0.7 and factors.max() <= 1.3
    # uniform: each key's factors fill the range (400 draws: the extremes within 1 %, the
    # mean within 0.03 of 1), and the keys are drawn independently of each other
    assert (factors.min(axis=0) < 0.71).all() and (factors.max(axis=0) > 1.29).all()
    assert np.abs(factors.mean(axis=0) - 1.0).max() < 0.03
    corr = np.corrcoef(factors.T) - np.eye(len(keys))
    assert np.abs(corr).max() < 0.2
    # what the header says feasible means is what hil.sweep.feasibility does: for
    # paper_sim1 (pitch 0 held after a 15 % loss), infeasible are exactly the plants whose
    # main rotor at 95 % of 2.5 V gives less than g (B - A) / l_m / 0.85 (0.759 N; the
    # literals' 4-5 digits decide no plant of these 40 within 1e-3 of it)
    hold = 9.81 * (0.11046 - 0.09469) / 0.24 / 0.85
    infeasible = 0
    for p in plants[:40]:
        cfg = load_config(SIM1, [f"{k}={value_text(v)}" for k, v in p.items()])
        ok, why = feasible(cfg)
        gives = truth_params(cfg).main.thrust(0.95 * 2.5)
        assert abs(gives / hold - 1.0) > 1e-3
        assert ok == (gives >= hold), why
        infeasible += not ok
    assert 0 < infeasible < 40


def test_values_read_back_exactly_in_yaml_and_in_set():
    for x in (2e-05, 1e-12, 0.1, 0.16800000000000001, 1.6543e-05, 3.0):
        text = value_text(x)
        assert yaml.safe_load(f"v: {text}")["v"] == x and isinstance(
            yaml.safe_load(f"v: {text}")["v"], float)
        cfg = load_config(SIM1, [f"truth.main.inertia_kg_m2={text}"])
        assert cfg["truth.main.inertia_kg_m2"] == x
    assert value_text(2e-05) == "2.0e-05"


# --- hil sweep --plants -----------------------------------------------------------------------


def test_each_plant_times_each_grid_point_is_a_row_that_reruns_exactly(tmp_path):
    plants = generate(n=3, seed=4)
    path = plants_file(tmp_path, plants)
    out = tmp_path / "r.csv"
    code, text, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), "--grid",
                          "controller.gamma=10,14", "--jobs", "1", "-o", str(out), "--json")
    assert code == 0, err
    rep = json.loads(text)
    rows = rep["rows"]
    assert [(r["index"], r["plant"], r["controller.gamma"]) for r in rows] == [
        (0, 0, "10"), (1, 0, "14"), (2, 1, "10"), (3, 1, "14"), (4, 2, "10"), (5, 2, "14")]
    for r in rows:
        for k, v in plants[r["plant"]].items():
            assert float(r[k]) == v  # the file's numbers, exactly
    header = out.read_text().partition("\n")[0].split(",")
    assert header[:3] == ["index", "point", "plant"]
    assert {"feasible", "infeasible_reason"} <= set(header)
    windows = [(1.0, 1.5)]
    metrics = metric_columns(windows)
    for r in rows[::3]:  # the printed command gives the same metrics, exactly
        argv = shlex.split(r["command"])
        assert argv[:3] == ["hil", "simulate", SIM1]
        code, sim, err = cli(*argv[1:], "--json", "--no-record")
        assert code == 0, err
        again = flatten(json.loads(sim) | {"failed": None}, windows)
        assert {c: again[c] for c in metrics} == {c: r[c] for c in metrics}
        cfg = load_config(SIM1, [argv[i + 1] for i, a in enumerate(argv) if a == "--set"])
        assert feasible(cfg) == (r["feasible"], r["infeasible_reason"] or "")
    # the plants differ, so do their runs
    assert len({r["overall.pitch.rmse_deg"] for r in rows}) == 6
    # resumed: nothing runs again, the rows read back typed as they were written
    code, text, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), "--grid",
                          "controller.gamma=10,14", "--jobs", "1", "-o", str(out), "--json")
    assert code == 0 and "nothing left to run" in err
    again = json.loads(text)
    assert again["ran"] == 0 and again["rows"] == rows


def test_rows_say_which_plants_are_infeasible_and_the_percentiles_leave_them_out(tmp_path):
    plants = [{"truth.f_h": 0.011, "truth.yaw_inertia_scale": 1.2},
              WEAK_MAIN,  # plant 1: the main map 10 % weak
              {"truth.main.a": 0.8, "truth.pitch_inertia_scale": 0.8},
              {"truth.f_v": 0.007, "truth.main.time_constant_s": 1.2}]
    path = plants_file(tmp_path, plants)
    code, text, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), "--jobs", "1",
                          "--metric", "window[1:1.5].pitch.max_abs_err_deg", "--json")
    assert code == 0, err
    rep = json.loads(text)
    rows = rep["rows"]
    expect = [feasible(load_config(SIM1, [s for s in SHORT if "=" in s]
                                   + [f"{k}={value_text(v)}" for k, v in p.items()]))
              for p in plants]
    assert [(r["feasible"], r["infeasible_reason"] or "") for r in rows] == expect
    assert rows[1]["feasible"] is False
    assert "15% loss of effectiveness at 0.5 s" in rows[1]["infeasible_reason"]
    metric = "window[1:1.5].pitch.max_abs_err_deg"
    ok = [r[metric] for r in rows if r["feasible"] and not r["failed"]]
    over = rep["over_feasible"]
    assert (rep["feasible"], rep["infeasible"]) == (over["feasible"], over["infeasible"])
    assert over["infeasible"] == sum(not f for f, _ in expect) >= 1
    assert over["points"] == len(ok) == 3
    assert [over["p50"], over["p95"], over["max"]] == list(np.percentile(ok, [50, 95, 100]))
    assert over["max"] == max(ok)
    # the text summary says the same, naming the first infeasible plant by its place
    code, text, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), "--jobs", "1",
                          "--metric", "window[1:1.5].pitch.max_abs_err_deg")
    assert code == 0, err
    assert (f"over the {len(ok)} feasible completed points: p50 {over['p50']:.4g}, p95 "
            f"{over['p95']:.4g}, max {over['max']:.4g}") in text
    assert "infeasible: 1 of 4 points" in text and "the first: plant 1: holding pitch" in text


def test_a_plants_key_swept_again_is_refused(tmp_path):
    path = plants_file(tmp_path, generate(n=2, seed=1))
    for extra in (["--grid", "truth.f_h=0.01,0.02"], ["--vary", "f_h=±5%", "--n", "2"]):
        code, out, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), *extra)
        assert code == 2 and "truth.f_h: swept twice" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("content,needle", [
    ({"plants": [{"truth.f_h": 0.01}, {"truth.main.x": 0.7}]},
     "plants[1]: truth.main.x: not a numeric key of the true plant"),
    ({"plants": [{"plant.main.a": 0.7}]},
     "plants[0]: plant.main.a: not a numeric key of the true plant (write truth.main.a"),
    ({"plants": [{"truth.f_h": 0.01}, {"truth.f_v": 0.005, "truth.f_h": "fast"}]},
     "plants[1]: truth.f_h: expected a number, got 'fast'"),
    ({"plants": [{"truth.f_h": -0.01}]}, "plants[0]: truth.f_h: expected a number >= 0"),
    ({"plants": [{"truth.yaw_inertia_scale": 0}]},
     "plants[0]: truth.yaw_inertia_scale: expected a number > 0"),
    ({"plants": [{"truth.f_h": True}]}, "plants[0]: truth.f_h: expected a number, got True"),
    ({"plants": [{"truth.centrifugal_term": "paper"}]},
     "plants[0]: truth.centrifugal_term: not a numeric key"),
    ({"plants": [[0.7, 0.8]]}, "plants[0]: expected a mapping of truth.* keys to numbers"),
    ({"plants": []}, "plants: expected a non-empty list"),
    ({"plant": [{"truth.f_h": 0.01}]}, "expected a mapping with a 'plants' list"),
    ({"plants": [{"truth.f_h": 0.01}], "seeds": 3}, "seeds: not a key of a plants file"),
    ("plants: [{truth.f_h: 0.01}\n", "not valid YAML at line"),
], ids=["unknown-key", "plant-key", "not-a-number", "range", "scale-zero", "bool",
        "not-numeric-key", "not-a-mapping", "empty", "no-plants", "top-key", "yaml"])
def test_a_bad_plants_file_is_exit_2_naming_file_entry_and_key(tmp_path, content, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(content if isinstance(content, str) else yaml.safe_dump(content))
    with pytest.raises(UsageError) as info:
        load_plants(path)
    assert f"--plants {path}: " in str(info.value) and needle in str(info.value)
    out = tmp_path / "r.csv"
    code, text, err = cli("sweep", SIM1, *SHORT, "--plants", str(path), "-o", str(out))
    assert code == 2 and needle in err and str(path) in err, err
    assert err.count("\n") == 1 and "Traceback" not in err and text == ""
    assert not out.exists()


def test_a_missing_plants_file_is_exit_2(tmp_path):
    code, _, err = cli("sweep", SIM1, *SHORT, "--plants", str(tmp_path / "none.yaml"))
    assert code == 2 and "none.yaml: cannot read" in err


def test_the_generator_refuses_to_overwrite_and_bad_arguments(tmp_path, capsys):
    out = tmp_path / "p.yaml"
    out.write_text("mine\n")
    assert plants_main(["-o", str(out), "--n", "2"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err and out.read_text() == "mine\n"
    assert plants_main(["-o", str(tmp_path / "q.yaml"), "--spread", "120"]) == 2
    assert "--spread 120: expected 0 < PERCENT < 100" in capsys.readouterr().err
    assert plants_main(["-o", str(tmp_path / "q.yaml"), "--preset", "nonesuch"]) == 2
    assert not (tmp_path / "q.yaml").exists()
    assert plants_main(["-o", str(out), "--n", "2", "--seed", "3", "--force"]) == 0
    assert [dict(p) for p in load_plants(out).plants] == [
        {k: value_text(v) for k, v in p.items()} for p in generate(n=2, seed=3)]


def test_a_file_of_another_preset_is_noted(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"preset": "paper-authority",
                                    "plants": [{"truth.f_h": 0.01}]}))
    code, _, err = cli("sweep", SIM1, "--set", "scenario.duration_s=0.2", "--plants", str(path),
                       "--jobs", "1")
    assert code == 0, err
    assert "note: --plants" in err and "perturbs the paper-authority preset" in err


def test_parquet_keeps_the_plant_and_feasibility_columns_typed(tmp_path):
    pytest.importorskip("pyarrow")
    path = plants_file(tmp_path, [{"truth.f_h": 0.011}, WEAK_MAIN])
    out = tmp_path / "r.parquet"
    args = ["sweep", SIM1, *SHORT, "--plants", str(path), "--jobs", "1", "-o", str(out),
            "--json"]
    code, text, err = cli(*args)
    assert code == 0, err
    first = json.loads(text)["rows"]
    assert [(r["plant"], r["feasible"]) for r in first] == [(0, True), (1, False)]
    code, text, err = cli(*args)  # resumed from the file: the same typed rows
    assert code == 0 and json.loads(text)["rows"] == first
