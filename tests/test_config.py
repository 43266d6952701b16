"""Configs (hil.config) through the command line: every bad config exits 2 with one line that
names the key or the file; presets, overrides and the `hil check` round trip."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from hil.build import load_config
from hil.cli import main
from hil.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SIM1 = str(CONFIGS / "paper_sim1.yaml")
SCENARIOS = sorted(p.name for p in CONFIGS.glob("*.yaml"))


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(err: str, *names: str) -> None:
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert err.endswith("\n")
    for name in names:
        assert name in lines[0], (name, lines[0])


# --- bad configs: exit 2, one line ---------------------------------------------------------------

@pytest.fixture
def bad_files(tmp_path):
    files = {}
    files["unknown"] = tmp_path / "unknown_key.yaml"
    files["unknown"].write_text("plant:\n  preset: feedback-33-220\nscenario:\n  bogus: 1\n")
    files["badyaml"] = tmp_path / "bad_yaml.yaml"
    files["badyaml"].write_text("scenario: [unclosed\n  duration_s: 5\n")
    (tmp_path / "presets").mkdir()
    files["preset"] = tmp_path / "presets" / "sneaky.yaml"
    files["preset"].write_text("plant:\n  l_m: 0.3\nscenario:\n  duration_s: 5\n")
    files["uses_preset"] = tmp_path / "uses_sneaky.yaml"
    files["uses_preset"].write_text("plant:\n  preset: sneaky\n")
    files["listitem"] = tmp_path / "bad_item.yaml"
    files["listitem"].write_text(
        "scenario:\n  disturbances:\n"
        "    - {kind: loss_of_effectiveness, rotor: main, from_s: 30, fraction: 0.1, when: 3}\n")
    return files


@pytest.mark.parametrize("argv,names", [
    (["--set", "controller.bogus=1"], ["controller.bogus", "--set"]),
    (["--set", "scenario.initial.0=5"], ["scenario.initial.0", "unknown"]),  # index-like key
    (["--set", "sensors.7=5"], ["sensors.7", "unknown"]),
    (["--set", "scenario.duration_s=abc"], ["scenario.duration_s"]),
    (["--set", "scenario.rate_hz=true"], ["scenario.rate_hz"]),
    (["--set", "controller.disturbance_observer=1"], ["controller.disturbance_observer"]),
    (["--set", "sensors.ideal=maybe"], ["sensors.ideal"]),
    (["--set", "controller.A2=[1, 2, 3]"], ["controller.A2"]),
    (["--set", "scenario.duration_s=-5"], ["scenario.duration_s"]),
    (["--set", "runtime.cpu_latency_us=-2"], ["runtime.cpu_latency_us", ">= -1", "-2"]),
    (["--set", "controller.A1=-1"], ["controller.A1", "Hurwitz"]),
    (["--set", "controller.A2=[-1,4]"], ["controller.A2", "Hurwitz"]),
    (["--set", "controller.A3=[10,0]"], ["controller.A3", "Hurwitz"]),
    (["--set", "controller.Lambda2=[1,-0.5]"], ["controller.Lambda2", "Hurwitz"]),
    (["--set", "controller.mu=-3"], ["controller.mu"]),
    (["--set", "controller.gamma=0"], ["controller.gamma"]),
    (["--set", "controller.gamma=600"], ["controller.gamma", "0.5"]),  # gamma Ts > 0.5
    (["--set", "plant.tail.b_pos=-0.5"], ["plant.tail", "u = 0.9"]),  # slope < 0 near 1 V
    (["--set", "plant.main.a=0"], ["plant.main", "u = -2.500 V"]),
    (["--set", "plant.preset=no-such-rig"], ["plant.preset", "no-such-rig"]),
    (["--set", "scenario.disturbances.0.fraction=2"], ["scenario.disturbances.0.fraction"]),
    (["--set", "scenario.disturbances.5.fraction=0.2"], ["scenario.disturbances.5"]),
    (["--set", "scenario.duration_s"], ["scenario.duration_s", "KEY=VALUE"]),
    (["--set", "controller.A1=[1,"], ["controller.A1"]),
    (["--set", "limits.pitch_deg=[10,-10]"], ["limits.pitch_deg"]),
])
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_bad_override_exits_2_naming_the_key(capsys, command, argv, names):
    code, out, err = run_cli(capsys, command, SIM1, "--no-record", *argv) if command == \
        "simulate" else run_cli(capsys, command, SIM1, *argv)
    assert code == 2
    assert out == ""  # nothing ran, nothing reported
    assert_one_line_error(err, *names)


@pytest.mark.parametrize("case,names", [
    ("unknown", ["scenario.bogus", "unknown_key.yaml"]),
    ("badyaml", ["bad_yaml.yaml", "YAML"]),
    ("uses_preset", ["sneaky.yaml", "scenario"]),
    ("listitem", ["scenario.disturbances.0.when"]),
])
def test_bad_file_exits_2_naming_key_or_file(capsys, bad_files, case, names):
    code, out, err = run_cli(capsys, "check", str(bad_files[case]))
    assert code == 2 and out == ""
    assert_one_line_error(err, *names)


def test_missing_file_exits_2_naming_it(capsys, tmp_path):
    missing = str(tmp_path / "nowhere.yaml")
    for command in ("check", "simulate"):
        code, out, err = run_cli(capsys, command, missing)
        assert code == 2 and out == ""
        assert_one_line_error(err, missing)


@pytest.mark.parametrize("window", ["15-30", "30:15", "a:b", "15:", "15:15"])
def test_bad_window_exits_2(capsys, window):
    code, out, err = run_cli(capsys, "simulate", SIM1, "--no-record", "--window", window)
    assert code == 2 and out == ""
    assert_one_line_error(err, "--window", window)


# --- the keys the acceptance runs need ---------------------------------------------------------

@pytest.mark.parametrize("key,text,value", [
    ("scenario.duration_s", "12.5", 12.5),
    ("scenario.rate_hz", "500", 500.0),
    ("controller.disturbance_observer", "false", False),
    ("sensors.ideal", "true", True),
])
def test_required_keys_exist_and_set_changes_them(capsys, key, text, value):
    default = load_config(SIM1)[key]
    assert default != value
    assert load_config(SIM1, [f"{key}={text}"])[key] == value
    code, out, _ = run_cli(capsys, "check", SIM1, "--set", f"{key}={text}")
    assert code == 0
    node = yaml.safe_load(out)
    for part in key.split("."):
        node = node[part]
    assert node == value


def test_duration_and_rate_set_the_run_length(capsys):
    code, out, _ = run_cli(capsys, "simulate", SIM1, "--no-record", "--json",
                           "--set", "scenario.duration_s=0.5", "--set", "scenario.rate_hz=200")
    assert code == 0
    rep = json.loads(out)
    assert rep["ticks"] == 100 and rep["rate_hz"] == 200 and rep["duration_s"] == 0.5


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenarios_are_valid(capsys, name):
    code, out, err = run_cli(capsys, "check", str(CONFIGS / name))
    assert code == 0, err
    assert yaml.safe_load(out)["scenario"]["name"] == Path(name).stem


# --- presets --------------------------------------------------------------------------------

def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_paper_authority_differs_only_in_main_thrust_scale_and_description():
    real = load_config(SIM1, ["plant.preset=feedback-33-220"])
    auth = load_config(SIM1, ["plant.preset=paper-authority"])
    a, b = _flatten(real.data), _flatten(auth.data)
    assert a.keys() == b.keys()
    differ = {k for k in a if a[k] != b[k]}
    assert differ == {"plant.preset", "plant.description", "plant.main.thrust_scale"}
    assert b["plant.main.thrust_scale"] == 2.0 * a["plant.main.thrust_scale"]
    assert "NOT THE REAL RIG" in b["plant.description"]


def test_scenario_file_overrides_preset_and_set_overrides_file(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("plant:\n  preset: paper-authority\n  main: {time_constant_s: 1.0}\n"
                    "scenario: {duration_s: 7}\n")
    cfg = load_config(path)
    assert cfg["plant.main.thrust_scale"] == 2.0  # from the preset
    assert cfg["plant.main.time_constant_s"] == 1.0  # the file beats the preset
    assert cfg["plant.main.a"] == 0.73  # the base preset's value survives
    cfg = load_config(path, ["plant.main.time_constant_s=2.0", "scenario.duration_s=3"])
    assert cfg["plant.main.time_constant_s"] == 2.0 and cfg["scenario.duration_s"] == 3.0


def test_preset_from_a_local_presets_folder(tmp_path):
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "heavy.yaml").write_text(
        "plant:\n  preset: feedback-33-220\n  m_cb: 0.09\n")
    (tmp_path / "s.yaml").write_text("plant:\n  preset: heavy\n")
    cfg = load_config(tmp_path / "s.yaml")
    assert cfg["plant.m_cb"] == 0.09 and cfg["plant.m_mr"] == 0.228


def test_presets_including_each_other_are_refused(tmp_path):
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "a.yaml").write_text("plant:\n  preset: b\n")
    (tmp_path / "presets" / "b.yaml").write_text("plant:\n  preset: a\n")
    (tmp_path / "s.yaml").write_text("plant:\n  preset: a\n")
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "s.yaml")
    assert info.value.key == "plant.preset"


# --- list items -----------------------------------------------------------------------------

def test_list_item_override(capsys):
    base = load_config(SIM1)["scenario.disturbances"]
    cfg = load_config(SIM1, ["scenario.disturbances.0.fraction=0.2"])
    items = cfg["scenario.disturbances"]
    assert len(items) == len(base) == 1
    assert items[0]["fraction"] == 0.2
    assert {k: v for k, v in items[0].items() if k != "fraction"} == \
        {k: v for k, v in base[0].items() if k != "fraction"}
    code, out, _ = run_cli(capsys, "check", SIM1, "--set", "scenario.disturbances.0.fraction=0.2")
    assert code == 0
    assert yaml.safe_load(out)["scenario"]["disturbances"][0]["fraction"] == 0.2


def test_whole_list_override():
    assert load_config(SIM1, ["scenario.disturbances=[]"])["scenario.disturbances"] == []


# --- hil check round trip ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["paper_sim1.yaml", "paper_sim1_loe50.yaml", "paper_exp2.yaml"])
def test_check_prints_yaml_that_loads_again(capsys, tmp_path, name):
    over = ["--set", "controller.A2=[5, 6]", "--set", "scenario.disturbances.0.fraction=0.1"] \
        if name != "paper_exp2.yaml" else ["--set", "scenario.seed=9"]
    code, out, _ = run_cli(capsys, "check", str(CONFIGS / name), *over)
    assert code == 0
    data = yaml.safe_load(out)
    # as data (how a recording's config is rebuilt)
    again = load_config(data=data)
    assert again.data == data
    # and as a scenario file of its own
    path = tmp_path / "resolved.yaml"
    path.write_text(out)
    assert load_config(path).data == data
    # the overrides are in it
    if name != "paper_exp2.yaml":
        assert data["controller"]["A2"] == [5.0, 6.0]
    else:
        assert data["scenario"]["seed"] == 9


def test_recorded_data_is_validated_too():
    data = load_config(SIM1).data
    data["controller"]["A1"] = [-1.0, 1.0]
    with pytest.raises(ConfigError) as info:
        load_config(data=data)
    assert info.value.key == "controller.A1"


# --- the two layers -----------------------------------------------------------------------------

@pytest.mark.parametrize("model_fault", [
    "controller.A2=[-1,4]",   # §3.4
    "controller.gamma=600",   # gain times sample time
    "plant.main.a=0",         # Assumption 2
])
@pytest.mark.parametrize("context,field_fault", [
    ([], "limits.yaw_deg=[10,-10]"),
    (["plant.input_limit_v=2"], "probe.bump_v=2.5"),
    ([], "rig.enc_yaw.zero={kind: rest}"),
    ([], "scenario.duration_s=0.0001"),
])
def test_the_model_checks_come_before_the_checks_between_keys(model_fault, context,
                                                              field_fault):
    # Both faults: the model's is reported, as when load_config was one function.
    with pytest.raises(ConfigError) as between:
        load_config(SIM1, [*context, field_fault])
    with pytest.raises(ConfigError) as model:
        load_config(SIM1, [*context, model_fault])
    with pytest.raises(ConfigError) as both:
        load_config(SIM1, [*context, field_fault, model_fault])
    assert between.value.key != model.value.key
    assert str(both.value) == str(model.value)
