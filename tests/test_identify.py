"""``hil identify``: the model reproduces a simulated rig, a hidden plant is recovered, what the
data cannot determine is said and never returned as a number, bad input is a clear error."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("scipy")

from hil import build  # noqa: E402
from hil.cli import main  # noqa: E402
from hil.identify.data import load_experiment, segments  # noqa: E402
from hil.identify.fit import validate  # noqa: E402
from hil.identify.model import lag_factor, rotor_lag  # noqa: E402
from hil.identify.params import DEFAULT_FIT, fit_keys  # noqa: E402
from hil.identify.preset import check_monotone  # noqa: E402
from hil.plant import make_rhs, rk4_step  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
sys.path.insert(0, str(ROOT / "benchmarks"))
import identify_trials  # noqa: E402


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def simulate(capsys, path, config, *sets):
    argv = ["simulate", str(config), "-o", str(path)]
    for s in sets:
        argv += ["--set", s]
    code, out, err = cli(capsys, *argv)
    assert code == 0, err
    return str(path)


# --- the model: the rotor lag in closed form, the simulated rig reproduced ---------------------

@pytest.mark.parametrize("substeps", [1, 3])
def test_the_closed_form_rotor_lag_is_the_plants_rk4_step(substeps):
    p = build.plant_params(build.load_config())
    rhs = make_rhs(p)
    rng = np.random.default_rng(4)
    U = rng.uniform(-2.5, 2.5, 400)
    x = (0.0, -0.3, 0.0, 0.0, 0.7, -0.2)
    lags = [[x[4]], [x[5]]]
    for k in range(len(U) - 1):
        x = rk4_step(x, U[k], -U[k], 1e-3, rhs, substeps=substeps)
        lags[0].append(x[4])
        lags[1].append(x[5])
    for r, (rotor, u, u0) in enumerate(((p.tail, U, 0.7), (p.main, -U, -0.2))):
        got = rotor_lag(u, u0, lag_factor(1e-3, rotor.time_constant_s, substeps))
        np.testing.assert_allclose(got, lags[r], rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def rotors_run(tmp_path_factory):
    """identify_rotors (60 s) recorded on the preset itself."""
    path = tmp_path_factory.mktemp("rotors") / "rotors.mcap"
    code = main(["simulate", str(CONFIGS / "identify_rotors.yaml"), "-o", str(path)])
    assert code == 0
    return str(path)


def test_with_the_true_parameters_the_simulation_is_the_rig_to_the_encoders_rounding(rotors_run):
    """The RK4, the lag in closed form and the input alignment (a sample's input in effect
    drives the next tick): with the rig's own parameters the error is the encoders' rounding,
    and moving the inputs a tick either way makes it worse."""
    e = load_experiment(rotors_run)
    segs = segments([e], 5.0)
    v = validate([e], segs, e.model, step=10)
    q = 2.0 * math.pi / 4096 / math.sqrt(12.0)  # an encoder count's rounding, one sigma
    assert v.rms[0] < 1.05 * q and v.rms[1] < 1.05 * q, (v.rms, q)
    sigma = build.load_config(str(CONFIGS / "identify_rotors.yaml"))["sensors.tacho_noise_rad_s"]
    for rms in v.rms[2:]:
        assert abs(rms / sigma - 1.0) < 0.1, (v.rms, sigma)
    for shift in (1, -1):
        moved = type(e)(**{**e.__dict__, "u": np.roll(e.u, shift, axis=1)})
        w = validate([moved], segs, e.model, step=10)
        assert w.rms[0] > 1.02 * v.rms[0] and w.rms[1] > 1.01 * v.rms[1], (shift, w.rms, v.rms)


# --- the acceptance: a hidden plant recovered -------------------------------------------------

@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """One trial of benchmarks/identify_trials.py (ten run in python -m benchmarks
    identify_recovery): every DEFAULT_FIT parameter moved by up to ±30 %, hidden."""
    return identify_trials.trial(3, tmp_path_factory.mktemp("trial3"))


def test_a_hidden_plant_is_recovered_within_5_percent(trial):
    assert trial["not_fitted"] == []
    assert set(trial["errors_percent"]) == set(DEFAULT_FIT)
    bad = {k: e for k, e in trial["errors_percent"].items() if not abs(e) <= 5.0}
    assert not bad, bad


def test_held_out_simulation_error_is_within_1_5x_of_the_true_parameters(trial):
    assert max(trial["heldout_ratio"]) <= 1.5, trial
    assert max(trial["heldout_tacho_ratio"]) <= 1.5, trial
    # Held out against the starting model this error is degrees, not a count: not vacuous.
    assert max(trial["heldout_deg"]) < 0.05, trial


def test_the_hidden_plant_is_a_perturbation_of_every_fitted_parameter():
    truth = identify_trials.perturbation(3)
    base = build.plant_params(build.load_config(str(CONFIGS / "identify_pitch.yaml")))
    keys = fit_keys(DEFAULT_FIT, base)
    from hil.identify.params import get

    factors = [truth[f"truth.{k.key}"] / get(base, k) for k in keys]
    assert all(0.7 <= f <= 1.3 for f in factors)
    assert sum(abs(f - 1.0) > 0.05 for f in factors) >= len(keys) // 2


# --- the command: the preset, what cannot be determined, bad input -----------------------------

def test_the_command_writes_a_preset_plant_preset_accepts(capsys, rotors_run, tmp_path):
    preset = tmp_path / "fitted.yaml"
    code, out, err = cli(capsys, "identify", rotors_run, "--fit",
                         "tail.a,tail.time_constant_s,f_h", "-o", preset, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert [p["status"] for p in res["parameters"]] == ["fitted"] * 3
    cfg = build.load_config(overrides=[f"plant.preset={preset}"])
    p = build.plant_params(cfg)
    for entry in res["parameters"]:
        rotor, _, name = entry["key"].rpartition(".")
        value = getattr(getattr(p, rotor) if rotor else p, name)
        assert value == entry["value"]
        assert abs(value / entry["start"] - 1.0) < 0.01  # the rig is the preset
    text = preset.read_text()
    assert "fitted ±" in text and "hil identify" in text
    # An existing -o is refused before anything is fitted.
    code, out, err = cli(capsys, "identify", rotors_run, "-o", preset)
    assert code == 2 and "exists" in err and "Traceback" not in err
    assert preset.read_text() == text


@pytest.fixture(scope="module")
def hold_run(tmp_path_factory):
    """10 s holding pitch -10 deg from there: the main rotor's lagged voltage never goes
    negative, so nothing moves main.b_neg."""
    path = tmp_path_factory.mktemp("hold") / "hold.mcap"
    code = main(["simulate", "--set", "scenario.duration_s=10", "--set",
                 "scenario.initial.pitch_deg=-10", "--set", "scenario.initial.yaw_deg=0",
                 "--set", "scenario.reference.pitch_deg=-10", "--set",
                 "scenario.disturbances=[]", "-o", str(path)])
    assert code == 0
    return str(path)


def test_a_parameter_the_recording_does_not_excite_is_said_not_returned(capsys, hold_run):
    e = load_experiment(hold_run)
    assert np.all(e.u[1] > -2.6)  # the command does go negative for a moment ...
    code, out, err = cli(capsys, "identify", hold_run, "--fit", "main.b_neg,main.a", "--json")
    assert code == 0, err
    res = {p["key"]: p for p in json.loads(out)["parameters"]}
    assert res["main.b_neg"]["status"] == "not excited"
    assert res["main.b_neg"]["value"] is None and res["main.b_neg"]["ci95"] is None
    assert res["main.a"]["status"] == "fitted"
    code, out, err = cli(capsys, "identify", hold_run, "--fit", "main.b_neg")
    assert code == 1
    assert "main.b_neg" in err and "not excited" in err and "determine none" in err
    assert "Traceback" not in err


def test_the_text_report_names_what_is_not_determined(capsys, hold_run):
    code, out, err = cli(capsys, "identify", hold_run, "--fit", "main.a,tail.b_neg",
                         "--holdout", "0")
    assert code == 0, err
    line = next(li for li in out.splitlines() if li.startswith("tail.b_neg"))
    assert "not determined" in line and "interval" in line
    assert "no held-out data" in out


def test_parameters_only_a_combination_of_which_shows_are_said_and_one_is_held(capsys,
                                                                              rotors_run):
    """The yaw axis has no gravity: with the main rotor's inertia (whose reaction and
    gyroscopic torques anchor it) fitted too, the yaw inertia and the tail map scale together."""
    keys = "tail.a,tail.b_pos,tail.b_neg,f_h,yaw_inertia_scale,main.inertia_kg_m2"
    code, out, err = cli(capsys, "identify", rotors_run, "--fit", keys, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["groups"], res
    group = set(res["groups"][0])
    assert len(group) >= 2 and group <= set(keys.split(",")), group
    held = [p for p in res["parameters"] if p["status"] != "fitted"]
    assert len(held) == 1 and held[0]["key"] in group and held[0]["value"] is None
    assert "only a combination" in held[0]["reason"]
    # The others are then found relative to the held one: here the rig is the preset.
    for p in res["parameters"]:
        if p["status"] == "fitted":
            assert abs(p["value"] / p["start"] - 1.0) < 0.05, p


def test_a_recording_is_used_up_to_its_first_scripted_disturbance(tmp_path, capsys):
    path = simulate(capsys, tmp_path / "sim1.mcap", CONFIGS / "paper_sim1.yaml",
                    "scenario.duration_s=32")
    e = load_experiment(path)
    assert e.n == 30000 and any("disturbance" in n for n in e.notes)


@pytest.mark.parametrize("key,expected", [
    ("tail.foo", "'tail.foo' is not a plant parameter"),
    ("g", "'g' is not a plant parameter"),
    ("main.a,main.a", "given twice"),
])
def test_a_key_that_is_not_a_fittable_plant_parameter_is_exit_2(capsys, hold_run, key, expected):
    code, out, err = cli(capsys, "identify", hold_run, "--fit", key)
    assert code == 2, err
    assert expected in err and "Traceback" not in err and len(err.splitlines()) == 1
    if "not a plant" in expected:
        assert "main.time_constant_s" in err  # what is expected


def test_a_recording_without_the_needed_topics_is_exit_2(capsys, tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    code, out, err = cli(capsys, "identify", path)
    assert code == 2 and "Traceback" not in err
    assert str(path) in err
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    code, out, err = cli(capsys, "identify", text)
    assert code == 2 and "Traceback" not in err and str(text) in err


def test_a_fit_that_does_not_converge_is_exit_1(capsys, rotors_run):
    code, out, err = cli(capsys, "identify", rotors_run, "--fit", "tail.a,tail.b_pos,f_h",
                         "--max-evaluations", "1")
    assert code == 1
    assert "did not converge in 1 evaluations" in err and "Traceback" not in err


@pytest.mark.parametrize("args,expected", [
    (["--segment-s", "0"], "--segment-s"), (["--step", "0"], "--step"),
    (["--holdout", "1"], "--holdout"), (["--max-ci", "-1"], "--max-ci"),
    (["--max-evaluations", "0"], "--max-evaluations"),
])
def test_bad_options_are_exit_2(capsys, hold_run, args, expected):
    code, out, err = cli(capsys, "identify", hold_run, *args)
    assert code == 2 and expected in err and "Traceback" not in err


def test_a_fitted_map_that_is_not_monotone_is_refused():
    p = build.plant_params(build.load_config())
    bad = p.with_rotor("tail", a=0.3122, b_pos=-0.2030)
    with pytest.raises(Exception) as info:
        check_monotone(bad, 0.01, 2.5)
    assert "tail" in str(info.value) and "not monotone" in str(info.value)
    check_monotone(p, 0.01, 2.5)


def test_a_dry_run_recording_fits_to_the_same_numbers_as_the_in_process_one(capsys, tmp_path):
    """The emulator behind the wire protocol records the samples hil simulate does, so the
    fit is the same to the bit: identification can be rehearsed as a lab would run it."""
    sets = ["scenario.duration_s=12", "truth.tail.a=0.3", "truth.f_h=0.011"]
    args = [a for s in sets for a in ("--set", s)]
    sim = tmp_path / "sim.mcap"
    dry = tmp_path / "dry.mcap"
    cfg = CONFIGS / "identify_rotors.yaml"
    code, out, err = cli(capsys, "simulate", cfg, *args, "-o", sim)
    assert code == 0, err
    code, out, err = cli(capsys, "dry-run", cfg, *args, "--fast", "-o", dry)
    assert code == 0, err
    results = []
    for path in (sim, dry):
        code, out, err = cli(capsys, "identify", path, "--fit", "tail.a,f_h", "--json")
        assert code == 0, err
        results.append([(p["key"], p["value"]) for p in json.loads(out)["parameters"]])
    assert results[0] == results[1]
    values = dict(results[0])
    assert abs(values["tail.a"] / 0.3 - 1) < 0.05 and abs(values["f_h"] / 0.011 - 1) < 0.05
