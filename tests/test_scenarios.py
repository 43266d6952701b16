"""The acceptance scenarios, through the project's own command:
``hil simulate CONFIG --json --window A:B ...`` (in-process plant, realistic sensing unless
said), parsed from stdout. Each full 60 s scenario runs once per module."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import pytest

from hil.build import load_config
from hil.cli import main
from hil.simulate import simulate

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

_cache: dict[tuple, tuple[int, dict, str]] = {}


def hil_simulate(config: str, windows=(), overrides=()) -> tuple[int, dict, str]:
    """Run ``hil simulate`` once per distinct argument list; (exit code, report, stderr)."""
    argv = ["simulate", str(CONFIGS / config), "--json", "--no-record"]
    for w in windows:
        argv += ["--window", w]
    for o in overrides:
        argv += ["--set", o]
    key = tuple(argv)
    if key not in _cache:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
        _cache[key] = (code, json.loads(out.getvalue()), err.getvalue())
    return _cache[key]


def window(rep: dict, lo: float, hi: float) -> dict:
    (w,) = [w for w in rep["windows"] if (w["from_s"], w["to_s"]) == (lo, hi)]
    return w


# --- paper simulation 1 (realistic plant: 15 % loss of main-rotor effectiveness at 30 s) ----

@pytest.fixture(scope="module")
def sim1():
    code, rep, err = hil_simulate("paper_sim1.yaml", ["15:30", "50:60"])
    assert code == 0, err
    return rep


@pytest.mark.parametrize("axis", ["yaw", "pitch"])
def test_sim1_converges_before_the_fault(sim1, axis):
    assert window(sim1, 15, 30)[axis]["max_abs_err_deg"] < 1.0


@pytest.mark.parametrize("axis", ["yaw", "pitch"])
def test_sim1_recovers_after_the_fault(sim1, axis):
    assert window(sim1, 50, 60)[axis]["max_abs_err_deg"] < 0.5


def test_sim1_starts_from_the_papers_initial_condition(sim1):
    """Initial errors of 60 deg (yaw) and 30 deg (pitch) as in Fig. 2a; the pitch first
    drops further (the main rotor spins up with T_mr = 1.4 s)."""
    assert sim1["overall"]["yaw"]["max_abs_err_deg"] == pytest.approx(60.0, abs=0.1)
    assert sim1["overall"]["pitch"]["max_abs_err_deg"] > 30.0


def test_report_contract(sim1):
    rep = sim1
    assert rep["ticks"] == 60000 and rep["rate_hz"] == 1000 and rep["duration_s"] == 60
    assert isinstance(rep["ticks"], int)
    assert [(w["from_s"], w["to_s"]) for w in rep["windows"]] == [(15, 30), (50, 60)]
    stats = ("rmse_deg", "max_abs_err_deg", "iae_deg_s")
    for block, length in [(w, w["to_s"] - w["from_s"]) for w in rep["windows"]] + [
            (rep["overall"], rep["duration_s"])]:
        for axis in ("yaw", "pitch"):
            s = block[axis]
            assert set(stats) <= set(s)
            assert all(isinstance(s[k], float) and math.isfinite(s[k]) for k in stats)
            assert 0 <= s["rmse_deg"] <= s["max_abs_err_deg"]
            assert s["iae_deg_s"] <= s["max_abs_err_deg"] * length + 1e-9
    assert window(rep, 15, 30)["ticks"] == 15000
    assert set(rep["saturation_fraction"]) == {"tail", "main"}
    assert all(0.0 <= v <= 1.0 for v in rep["saturation_fraction"].values())
    # the large initial errors saturate the main rotor for a while (Fig. 2b), not always
    assert 0.0 < rep["saturation_fraction"]["main"] < 0.5
    effort = rep["control_effort"]
    for rotor in ("tail", "main"):
        assert 0 < effort[f"{rotor}_rms_v"] <= 2.5
        assert effort[f"{rotor}_total_variation_v"] > 0


# --- the paper's central claim: the observer rejects the disturbance -----------------------

@pytest.fixture(scope="module")
def sim1_ideal():
    out = {}
    for obs in (True, False):
        code, rep, err = hil_simulate("paper_sim1.yaml", ["45:60"], [
            "sensors.ideal=true", f"controller.disturbance_observer={str(obs).lower()}"])
        assert code == 0, err
        out[obs] = window(rep, 45, 60)
    return out


def test_observer_halves_the_pitch_error_after_the_fault(sim1_ideal):
    """On ideal sensing, with the observer off (integral action only) the pitch error over
    [45, 60) s is at least twice that with it on."""
    on, off = sim1_ideal[True]["pitch"], sim1_ideal[False]["pitch"]
    assert on["max_abs_err_deg"] > 0  # ideal sensing: a real number, not a quantum
    assert off["max_abs_err_deg"] >= 2.0 * on["max_abs_err_deg"]
    assert off["iae_deg_s"] >= 2.0 * on["iae_deg_s"]


# --- paper simulation 1 as printed (50 % LoE, paper-authority preset) -----------------------

def test_sim1_loe50_recovers_on_paper_authority():
    code, rep, err = hil_simulate("paper_sim1_loe50.yaml", ["25:30", "50:60"])
    assert code == 0, err
    assert window(rep, 50, 60)["pitch"]["max_abs_err_deg"] < 1.5
    assert window(rep, 50, 60)["yaw"]["max_abs_err_deg"] < 1.5
    assert window(rep, 25, 30)["pitch"]["max_abs_err_deg"] < 1.0  # settled before the fault


# --- paper simulation 2: sinusoid tracking ---------------------------------------------------

def test_sim2_tracks_the_sinusoid():
    code, rep, err = hil_simulate("paper_sim2.yaml", ["20:60"])
    assert code == 0, err
    w = window(rep, 20, 60)
    assert w["yaw"]["rmse_deg"] <= 0.5
    assert w["pitch"]["rmse_deg"] <= 1.5
    # tracking, not sitting still: the reference swings 0.5 rad = 28.6 deg in yaw
    assert w["yaw"]["max_abs_err_deg"] < 0.1 * math.degrees(0.5)


# --- the experiments, on the realistic rig from rest -----------------------------------------

def test_exp1_regulates_from_rest_and_rejects_the_pitch_load():
    """From the rest pitch (-37.5 deg) to level; at 30 s a -0.015 N m load (0.06 N of extra
    main thrust, 9 % of the hover thrust). The slow main rotor (T_mr = 1.4 s) lets the beam
    sag for a moment: at 0.25 rad/s^2 for about half a second, a few degrees."""
    code, rep, err = hil_simulate("paper_exp1.yaml", ["15:30", "30:40", "40:60"])
    assert code == 0, err
    assert rep["overall"]["pitch"]["max_abs_err_deg"] == pytest.approx(37.5, abs=0.2)
    for axis in ("yaw", "pitch"):
        assert window(rep, 15, 30)[axis]["max_abs_err_deg"] < 1.0
        assert window(rep, 40, 60)[axis]["max_abs_err_deg"] < 1.0
    sag = window(rep, 30, 40)["pitch"]["max_abs_err_deg"]
    assert 0.5 < sag < 5.0  # the load is felt, and rejected


def test_exp2_tracks_the_sinusoid_from_rest():
    code, rep, err = hil_simulate("paper_exp2.yaml", ["20:60"])
    assert code == 0, err
    w = window(rep, 20, 60)
    assert w["yaw"]["rmse_deg"] <= 0.5
    assert w["pitch"]["rmse_deg"] <= 1.5


# --- soft limits --------------------------------------------------------------------------

def test_soft_limit_crossed_during_the_run_exits_1():
    """paper_sim1 starts at pitch -30 deg and dips below -35 deg while the main rotor spins
    up: with limits.pitch_deg = [-35, 70] the run starts inside and aborts after ~2.4 s."""
    code, rep, err = hil_simulate("paper_sim1.yaml", overrides=["limits.pitch_deg=[-35,70]"])
    assert code == 1
    assert "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if "run failed" in ln]
    assert "limits.pitch_deg" in line and "pitch -35." in line
    assert 0 < rep["ticks"] < 60000
    t_fail = float(line.split("t = ")[1].split(" s")[0])
    assert t_fail == pytest.approx((rep["ticks"] - 1) / 1000.0, abs=1e-9)
    assert t_fail > 0.5  # really during the run, not at the first sample
    assert "failed" in rep


def test_rate_limit_crossed_exits_1():
    code, rep, err = hil_simulate("paper_sim1.yaml", overrides=["limits.rate_deg_s=5"])
    assert code == 1
    assert "limits.rate_deg_s" in err
    assert 0 < rep["ticks"] < 60000


# --- determinism ---------------------------------------------------------------------------

def _trace(overrides):
    cfg = load_config(CONFIGS / "paper_sim1.yaml", ["scenario.duration_s=4", *overrides])
    commands, samples = [], []

    def on_tick(k, pipe, counts, mv_eff, plant):
        commands.append(pipe.mv)
        samples.append(counts)

    simulate(cfg, on_tick)
    return commands, samples


@pytest.fixture(scope="module")
def traces():
    return {"a": _trace([]), "b": _trace([]), "seed": _trace(["scenario.seed=77"])}


def test_same_config_and_seed_give_identical_commands(traces):
    (ca, sa), (cb, sb) = traces["a"], traces["b"]
    assert len(ca) == 4000
    assert ca == cb and sa == sb
    assert len(set(ca)) > 100  # the commands do vary over the run


def test_different_seed_changes_the_tacho_noise(traces):
    (ca, sa), (cs, ss) = traces["a"], traces["seed"]
    tacho_a = [s[2:] for s in sa]
    tacho_s = [s[2:] for s in ss]
    assert tacho_a[0] != tacho_s[0] or tacho_a[1] != tacho_s[1]
    differing = sum(x != y for x, y in zip(tacho_a, tacho_s))
    assert differing > 0.5 * len(tacho_a)
    assert ca != cs  # the noise reaches the commands through the estimator


def test_a_plant_state_that_stops_being_finite_ends_the_run_as_a_failure(monkeypatch):
    """A state gone NaN (a model or parameter the integrator cannot follow) reads as
    out-of-range counts, so simulate ends with a RunError at a limit, not a ValueError from
    rounding NaN; the same counts make a device flag SENSOR_RANGE."""
    import hil.sim_device as sim_device
    from hil.errors import RunError
    from hil.sensors import DIVERGED_COUNTS
    from hil.simulate import simulate

    real = sim_device.rk4_step
    calls = []

    def blows_up_at_tick_200(x, *args, **kwargs):
        calls.append(1)
        out = real(x, *args, **kwargs)
        return tuple(float("nan") for _ in out) if len(calls) >= 200 else out

    monkeypatch.setattr(sim_device, "rk4_step", blows_up_at_tick_200)
    cfg = load_config(CONFIGS / "paper_sim1.yaml", ["scenario.duration_s=1"])
    with pytest.raises(RunError, match=r"t = 0\.200 s: yaw .* outside limits"):
        simulate(cfg)
    plant = sim_device.TrmsPlantPort.from_config(cfg)
    assert plant.sensors.read((float("nan"),) * 6) == DIVERGED_COUNTS
    assert plant.sensors.read((float("inf"), 0.0, 0.0, 0.0, 0.0, 0.0)) == DIVERGED_COUNTS
