"""``hil tune``: one objective and one budget for every kind, the points drawn reproducibly
inside the kind's space, the winner a config layer whose numbers ``hil simulate`` gives."""

from __future__ import annotations

import json
import math

import pytest
import yaml
from runtime_support import cli

from hil.build import load_config
from hil.sweep.tune import SCENARIOS, SPACES, draw, objective


def _report(v: float, failed: str | None = None) -> dict:
    w = {"yaw": {"max_abs_err_deg": v, "rmse_deg": v}, "pitch": {"max_abs_err_deg": v,
                                                                "rmse_deg": v}}
    return {"windows": [w, w], "failed": failed}


def test_a_point_at_every_target_scores_six_and_a_failure_infinity():
    sim1 = {"windows": [{"yaw": {"max_abs_err_deg": 1.0}, "pitch": {"max_abs_err_deg": 1.0}},
                        {"yaw": {"max_abs_err_deg": 0.5}, "pitch": {"max_abs_err_deg": 0.5}}],
            "failed": None}
    sim2 = {"windows": [{"yaw": {"rmse_deg": 1.0}, "pitch": {"rmse_deg": 1.5}}], "failed": None}
    assert objective((sim1, sim2)) == pytest.approx(6.0)
    assert objective((_report(0.1), _report(0.1))) == pytest.approx(
        0.1 / 1.0 * 2 + 0.1 / 0.5 * 2 + 0.1 / 1.0 + 0.1 / 1.5)
    assert objective((_report(0.1), _report(0.1, "t = 3 s: pitch outside"))) == math.inf
    assert objective((_report(float("nan")), _report(0.1))) == math.inf


@pytest.mark.parametrize("kind", sorted(SPACES))
def test_draws_are_seeded_inside_the_space_and_valid_configs(kind):
    points = draw(kind, 20, seed=3)
    assert points == draw(kind, 20, seed=3) and points != draw(kind, 20, seed=4)
    assert points[0] == () and len(points) == 21
    for sets in points[1:]:
        cfg = load_config(None, [f"controller.kind={kind}", *sets])  # the model's checks too
        for key, (lo, hi, axes) in SPACES[kind].items():
            value = cfg[f"controller.{key}"]
            values = value if isinstance(value, list) else [value]
            assert len(values) == (2 if axes == 2 or isinstance(value, list) else 1)
            # log-uniform draws printed to 4 digits: inside the range up to that rounding
            assert all(lo * 0.9995 <= v <= hi * 1.0005 for v in values), (key, values)


def test_the_winner_is_a_config_layer_that_hil_simulate_reproduces(tmp_path):
    out = tmp_path / "bs.yaml"
    code, stdout, err = cli("tune", "backstepping", "--budget", "2", "--seed", "5", "--jobs",
                            "1", "-o", str(out), "--json", timeout_s=300)
    assert code == 0, err
    ranking = json.loads(stdout)["ranking"]
    best = ranking[0]
    assert [r["score"] for r in ranking] == sorted(r["score"] for r in ranking)
    layer = yaml.safe_load(out.read_text())
    assert layer["controller"]["kind"] == "backstepping"
    overrides = [f"controller.kind={layer['controller']['kind']}"]
    for key, value in layer["controller"].items():
        if key != "kind":
            overrides.append(f"controller.{key}={value}")
    assert sorted(overrides[1:]) == sorted(best["overrides"])
    reports = []
    for (name, windows) in SCENARIOS:
        wins = [a for lo, hi in windows for a in ("--window", f"{lo:g}:{hi:g}")]
        code, rep, err = cli("simulate", f"configs/{name}", "--no-record", "--json", *wins,
                             *[a for o in overrides for a in ("--set", o)])
        assert code == 0, err
        reports.append({**json.loads(rep), "failed": None})
    assert objective(reports) == best["score"]


def test_an_unknown_kind_and_a_bad_budget_are_usage_errors():
    code, _, err = cli("tune", "fuzzy")
    assert code == 2 and "expected one of dobc" in err
    code, _, err = cli("tune", "pid", "--budget", "-1")
    assert code == 2 and "--budget -1" in err


@pytest.mark.parametrize("kind", ["pid", "lqr", "integral-backstepping"])
def test_the_local_half_draws_around_its_centre_inside_the_space(kind):
    from hil.sweep.tune import LOCAL_SIGMA, _parse, refine

    # The centre in the middle of each range (log scale): few draws are clipped, and those
    # few are left out of the mean and spread below.
    centre = tuple(f"controller.{key}=" + ("[" + ", ".join([f"{math.sqrt(lo * hi):.4g}"] * 2)
                                           + "]" if axes == 2 else f"{math.sqrt(lo * hi):.4g}")
                   for key, (lo, hi, axes) in SPACES[kind].items())
    near = refine(kind, centre, 200, seed=9)
    assert near == refine(kind, centre, 200, seed=9)
    c = _parse(centre)
    for key, (lo, hi, _) in SPACES[kind].items():
        ratios = [math.log(_parse(p)[key][0] / c[key][0]) for p in near
                  if lo < _parse(p)[key][0] < hi]
        assert all(lo <= _parse(p)[key][j] <= hi for p in near for j in range(len(c[key])))
        # centred on the centre with the stated spread (up to the clipped draws)
        assert abs(sum(ratios) / len(ratios)) < 0.15, key
        assert 0.5 * LOCAL_SIGMA < (sum(r * r for r in ratios) / len(ratios)) ** 0.5 \
            < 1.5 * LOCAL_SIGMA, key
    for sets in near[:5]:
        load_config(None, [f"controller.kind={kind}", *sets])


def test_a_point_over_the_actuator_budget_scores_infinity():
    from hil.sweep.tune import SAT_EXTRA, TV_FACTOR, within_budget

    def rep(tv_main: float, sat_main: float) -> dict:
        return {"control_effort": {"tail_total_variation_v": 10.0,
                                   "main_total_variation_v": tv_main},
                "saturation_fraction": {"tail": 0.0, "main": sat_main}}

    ref = [rep(50.0, 0.10), rep(40.0, 0.10)]
    assert within_budget([rep(50.0 * TV_FACTOR, 0.10 + SAT_EXTRA), rep(40.0, 0.1)], ref)
    assert not within_budget([rep(50.0 * TV_FACTOR + 0.1, 0.1), rep(40.0, 0.1)], ref)
    assert not within_budget([rep(50.0, 0.1), rep(40.0, 0.10 + SAT_EXTRA + 0.01)], ref)
    good = [{**_report(0.1), **rep(50.0, 0.1)}, {**_report(0.1), **rep(40.0, 0.1)}]
    bad = [good[0], {**_report(0.1), **rep(200.0, 0.1)}]
    assert math.isfinite(objective(good, ref)) and objective(bad, ref) == math.inf
    assert objective(bad) == objective(good)  # without a reference: the tracking terms alone


def test_the_robust_term_is_each_metrics_95th_percentile_over_its_target():
    import numpy as np

    from hil.sweep.tune import robust_term

    sim1 = [_report(v) for v in (0.1, 0.2, 0.3, 0.4, 2.0)]
    sim2 = [_report(v) for v in (0.1, 0.1, 0.1, 0.1, 0.1)]
    p = float(np.percentile([0.1, 0.2, 0.3, 0.4, 2.0], 95))
    assert robust_term((sim1, sim2)) == pytest.approx(
        2 * p / 1.0 + 2 * p / 0.5 + 0.1 / 1.0 + 0.1 / 1.5)
    # One failed plant of five is inside the 95th percentile's reach: infinity.
    sim1[0] = _report(0.1, "t = 3 s: diverged")
    assert robust_term((sim1, sim2)) == math.inf


def test_tuning_plants_are_the_first_feasible_ones_per_scenario(tmp_path):
    from hil.config import configs_dir
    from hil.sweep.tune import tuning_plants

    plants = tmp_path / "plants.yaml"
    plants.write_text("plants:\n  - {truth.main.a: 0.40, truth.main.b_pos: 0.05}\n"
                      "  - {truth.tail.a: 0.30}\n  - {truth.f_h: 0.01}\n  - {truth.f_v: 0.006}\n")
    got = tuning_plants(str(plants), 2, configs_dir())
    assert got == [[("truth.tail.a=0.3",), ("truth.f_h=0.01",)]] * 2  # the weak main is not


def test_a_robust_tuning_adds_the_plants_term_to_the_nominal_score(tmp_path):
    plants = tmp_path / "plants.yaml"
    plants.write_text("plants:\n  - {truth.tail.a: 0.10, truth.tail.b_pos: 0.13, "
                      "truth.tail.b_neg: 0.13}\n")
    code, out, err = cli("tune", "backstepping", "--budget", "1", "--seed", "2", "--jobs", "1",
                         "--plants", str(plants), "--plants-n", "1", "--json", timeout_s=300)
    assert code == 0, err
    got = json.loads(out)
    assert got["plants"] == [1, 1]
    for r in got["ranking"]:
        assert r["robust"] > 0 and r["score"] > r["robust"]


def test_set_tunes_on_another_model_and_a_bad_key_is_refused_before_any_run(tmp_path):
    """``--set`` reaches every run (the reference's too): on a rig whose model has a quarter of
    the tail slope the same defaults score differently; a bad key is exit 2 at once."""
    code, out, err = cli("tune", "backstepping", "--budget", "0", "--jobs", "1", "--json",
                         timeout_s=300)
    assert code == 0, err
    nominal = json.loads(out)["default"]["score"]
    rig = ["--set", "plant.tail.a=0.10", "--set", "plant.tail.b_pos=0.13", "--set",
           "plant.tail.b_neg=0.13"]
    code, out, err = cli("tune", "backstepping", "--budget", "0", "--jobs", "1", "--json",
                         *rig, timeout_s=300)
    assert code == 0, err
    assert json.loads(out)["default"]["score"] != nominal
    code, out, err = cli("tune", "backstepping", "--budget", "0", "--set", "plant.nope=1")
    assert code == 2 and "plant.nope" in err and "Traceback" not in err
