"""The ``truth:`` section: the simulated plant differs from the model, nothing else does.

A truth equal to the nominal plant changes no sample; a different truth changes the plant
(``hil simulate``, the in-process devices, ``hil emulate``, ``hil export-plant``) while the
controller, the estimator and the monitor compute exactly what they compute without it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from hil import build
from hil.build import load_config
from hil.cli import main
from hil.commands import emulate
from hil.commands.export_plant import plant_entries
from hil.errors import RunError
from hil.pipeline import ControlPipeline
from hil.sim_device import TrmsPlantPort
from hil.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")
SHORT = ("scenario.duration_s=1.5",)
OTHER = ("truth.main.a=0.6", "truth.l_cb=0.28", "truth.tail.time_constant_s=0.5")
"""A true plant far enough from the model that every trace differs within 1.5 s."""


def cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def run_counts(cfg) -> tuple[np.ndarray, list, list]:
    """The trace rows, every sample's counts and every command of ``simulate(cfg)``."""
    counts, commands = [], []

    def on_tick(k, pipe, c, mv_eff, plant):
        counts.append(c)
        commands.append(pipe.mv)

    try:
        tr = simulate(cfg, on_tick)
    except RunError as exc:  # the trace up to the failure is still a trace to compare
        tr = exc.trace
    return tr.rows[:tr.n].copy(), counts, commands


def nominal_values(cfg) -> list[str]:
    """Truth overrides that restate the nominal plant, key by key (every scalar, both rotors)."""
    out = []
    for k, v in cfg["plant"].items():
        if k in ("tail", "main"):
            out += [f"truth.{k}.{kk}={json.dumps(vv)}" for kk, vv in v.items()]
        elif k not in ("preset", "description", "input_limit_v", "rotor_slope_min_n_per_v",
                       "rk4_substeps"):
            out.append(f"truth.{k}={json.dumps(v)}")
    return out


def test_a_truth_equal_to_the_nominal_plant_changes_no_sample():
    base = load_config(SIM1, SHORT)
    rows0, counts0, cmds0 = run_counts(base)
    same = nominal_values(base)
    assert len(same) > 30  # every plant key, restated
    for over in (same, ["truth.preset=feedback-33-220"]):
        cfg = load_config(SIM1, [*SHORT, *over])
        assert build.truth_changes(cfg) == []
        rows, counts, cmds = run_counts(cfg)
        assert counts == counts0 and cmds == cmds0
        assert np.array_equal(rows, rows0)


def test_a_different_truth_changes_the_plant_and_not_the_controllers_model():
    base = load_config(SIM1, SHORT)
    cfg = load_config(SIM1, [*SHORT, *OTHER])
    # The simulated plant is the truth, the model is the nominal plant.
    port = TrmsPlantPort.from_config(cfg)
    assert port.params == build.truth_params(cfg) != build.plant_params(cfg)
    assert port.params.main.a == 0.6 and port.params.l_cb == 0.28
    assert build.plant_params(cfg) == build.plant_params(base)
    assert {k for k, _, _ in build.truth_changes(cfg)} == {
        "plant.main.a", "plant.l_cb", "plant.tail.time_constant_s"}

    rows0, counts0, _ = run_counts(base)
    rows, counts, cmds = run_counts(cfg)
    assert counts != counts0 and not np.array_equal(rows, rows0)

    # The controller and estimator of the truth's config, fed the truth's samples, command
    # exactly what the nominal config's pipeline commands for those samples: only the plant
    # moved.
    for pipe_cfg in (base, cfg):
        pipe = ControlPipeline(pipe_cfg)
        mv_eff = (0, 0)
        replayed = []
        for k, c in enumerate(counts):
            replayed.append(pipe.tick(k, c, mv_eff))
            mv_eff = replayed[-1]
        assert replayed == cmds
    # The monitor keeps the model too.
    assert build.monitor(cfg).params == build.monitor(base).params


def test_the_in_process_devices_and_the_emulator_serve_the_truth():
    cfg_args = ["--set", SHORT[0], *[a for o in OTHER for a in ("--set", o)]]
    code, out, err = cli("simulate", SIM1, *cfg_args, "--no-record", "--json")
    assert code == 0, err
    sim = json.loads(out)
    code, out, err = cli("dry-run", SIM1, "--backend", "inproc://emulator?mode=lockstep",
                         *cfg_args, "--no-record", "--json")
    assert code == 0, err
    dry = json.loads(out)
    assert dry["overall"] == sim["overall"]  # the same samples, through the wire protocol
    code, out, _ = cli("simulate", SIM1, "--set", SHORT[0], "--no-record", "--json")
    assert json.loads(out)["overall"] != sim["overall"]
    # hil emulate's plant (what a dry run's emulator child serves)
    args = argparse.Namespace(plant="trms", config=SIM1, overrides=[*SHORT, *OTHER])
    plant = emulate._plant(args)[0]
    assert plant.params == build.truth_params(load_config(SIM1, [*SHORT, *OTHER]))


def test_export_plant_writes_the_true_plant():
    entries = dict(plant_entries(load_config(SIM1, OTHER)))
    nominal = dict(plant_entries(load_config(SIM1)))
    assert entries["main.a"] == (0.6,) and entries["l_cb"] == (0.28,)
    assert nominal["main.a"] == (0.73,) and nominal["l_cb"] == (0.26,)


def test_the_tachos_read_the_true_rotors_and_a_rest_zero_is_the_true_rest():
    over = ["rig.enc_pitch.zero={kind: rest}", "truth.l_cb=0.3",
            "truth.main.speed_full_scale_rad_s=300"]
    cfg = load_config(SIM1, over)
    true_p, model_p = build.truth_params(cfg), build.plant_params(cfg)
    assert true_p.rest_pitch() != model_p.rest_pitch()
    sensors = build.sensor_model(cfg, truth=True)
    assert sensors.k_main == true_p.main.speed_gain != model_p.main.speed_gain
    # The simulated encoder reads 0 where the true beam rests; the host's map (the model's
    # rest) reads that as the model's rest pitch: the offset a wrong model gives on the rig.
    x = (0.0, true_p.rest_pitch(), 0.0, 0.0, 0.0, 0.0)
    assert sensors.rig.counts(x[0], x[1], 0.0, 0.0)[1] == 0
    host = build.rig_map(cfg)
    assert host.to_si(0, 0, 0, 0)[1] == pytest.approx(model_p.rest_pitch(), abs=1e-12)


@pytest.mark.parametrize("override,key", [
    ("truth.nope=1", "truth.nope"),
    ("truth.main.zz=1", "truth.main.zz"),
    ("truth.l_m=-1", "truth.l_m"),
    ("truth.main.a=fast", "truth.main.a"),
    ("truth.preset=no-such-preset", "truth.preset"),
    ("truth.main.kind=polynomial", "truth.main.coeffs"),
    ("truth.input_limit_v=2", "truth.input_limit_v"),
    ("truth.m_mr=0", None),  # still positive inertia: valid
])
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_a_bad_truth_key_is_exit_2_naming_it(command, override, key):
    extra = ["--no-record"] if command == "simulate" else []
    code, out, err = cli(command, SIM1, "--set", "scenario.duration_s=0.01", "--set", override,
                         *extra)
    if key is None:
        assert code == 0, err
        return
    assert code == 2
    assert err.startswith(f"hil {command}: error: {key}:") and err.count("\n") == 1, err
    assert "Traceback" not in err and out == ""


def test_hil_check_shows_the_truth_and_its_output_loads_again(tmp_path):
    code, out, _ = cli("check", SIM1, "--set", "truth.preset=paper-authority",
                       "--set", "truth.main.a=0.7")
    assert code == 0
    assert ("# truth: the simulated plant differs from the model in plant.main.a 0.73 -> 0.7, "
            "plant.main.thrust_scale 1.0 -> 2.0") in out
    data = yaml.safe_load(out)
    assert data["truth"]["main"]["thrust_scale"] == 2.0 and data["truth"]["main"]["a"] == 0.7
    assert load_config(data=data).data == data
    path = tmp_path / "resolved.yaml"
    path.write_text(out)
    assert load_config(path).data == data
    code, out, _ = cli("check", SIM1)
    assert "# truth:" not in out and yaml.safe_load(out)["truth"]["main"]["a"] is None


def test_a_recorded_truth_rebuilds_and_a_replay_can_name_another_truth_preset():
    cfg = load_config(SIM1, ["truth.preset=paper-authority", "truth.l_m=0.25"])
    again = load_config(data=cfg.data)
    assert build.truth_params(again) == build.truth_params(cfg)
    # As with plant.preset: the named preset's values replace the recorded truth.
    other = load_config(data=cfg.data, overrides=["truth.preset=feedback-33-220"])
    assert build.truth_params(other) == build.plant_params(other)
