"""The identification experiments of issue 16 (configs/identify_*.yaml) and the chirp reference
they use: the chirp's values and exact derivative, its validation, the batch simulator's chirp
against hil simulate's (bit for bit), each experiment's config, and each experiment run closed
loop on the nominal plant and on the mismatched tail map staying well inside the soft limits.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from test_batch import assert_same_run, batched, load, scalar

from hil import build
from hil.batch.run import batch_key, supports
from hil.build import load_config
from hil.cli import main
from hil.errors import ConfigError, RunError
from hil.references import AxisChirp, Chirp
from hil.report import RunMetrics
from hil.simulate import simulate

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
EXPERIMENTS = ("identify_pitch.yaml", "identify_yaw.yaml", "identify_rotors.yaml")
TAIL_MAP = ("truth.tail.a=0.10", "truth.tail.b_pos=0.13", "truth.tail.b_neg=0.13")
"""The mismatched tail of docs/controller.md (tests/test_robustness.py): the true tail map
nearly symmetric and far weaker on the negative side than the model's."""
MARGIN_DEG = 10.0
"""Every experiment keeps at least this much room to the soft limits on these plants."""


# --- the chirp --------------------------------------------------------------------------------

CHIRP = AxisChirp(amplitude=0.4, offset=-0.2, f0_hz=0.05, f1_hz=0.45, start_s=3.0,
                  duration_s=20.0)


def test_chirp_holds_its_offset_before_and_its_end_value_after_the_window():
    assert CHIRP.at(0.0) == (-0.2, 0.0)
    assert CHIRP.at(2.999) == (-0.2, 0.0)
    assert CHIRP.at(3.0)[0] == -0.2                  # starts at the sine's zero: continuous
    end = CHIRP.offset + CHIRP.amplitude * math.sin(math.pi * 20.0 * (0.05 + 0.45))
    for t in (23.0, 24.0, 1e4):
        assert CHIRP.at(t) == (pytest.approx(end, abs=1e-12), 0.0)
    assert CHIRP.at(23.0 - 1e-9)[0] == pytest.approx(end, abs=1e-8)   # continuous at the end
    # T (f0 + f1) = 10, a whole number: the phase ends at 10 pi, the value back at the offset
    assert end == pytest.approx(-0.2, abs=1e-12)


def test_chirp_frequency_runs_linearly_from_f0_to_f1():
    assert CHIRP.frequency_hz(3.0) == 0.05
    assert CHIRP.frequency_hz(13.0) == pytest.approx(0.25, rel=1e-12)
    assert CHIRP.frequency_hz(23.0 - 1e-9) == pytest.approx(0.45, rel=1e-9)
    assert CHIRP.frequency_hz(1.0) == 0.0 and CHIRP.frequency_hz(30.0) == 0.0
    h = 1e-5
    for t in (3.5, 8.0, 13.0, 18.0, 22.5):  # frequency = phase' / (2 pi)
        dphase = (CHIRP.phase(t + h) - CHIRP.phase(t - h)) / (2 * h)
        assert dphase / (2 * math.pi) == pytest.approx(CHIRP.frequency_hz(t), rel=1e-7)
    # the zero crossings: half a period of the local frequency apart, near either end
    crossings, prev, t = [], CHIRP.at(3.0005)[0] + 0.2, 3.0005
    while t < 22.99:
        t += 0.0005
        now = CHIRP.at(t)[0] + 0.2
        if (now > 0) != (prev > 0):
            crossings.append(t)
        prev = now
    # the phase is quadratic: between two zeros the mean frequency is the midpoint's exactly
    for a, b in ((crossings[0], crossings[1]), (crossings[-2], crossings[-1])):
        assert b - a == pytest.approx(1 / (2 * CHIRP.frequency_hz((a + b) / 2)), abs=1e-3)
    assert CHIRP.frequency_hz(crossings[0]) < 0.16 and CHIRP.frequency_hz(crossings[-1]) > 0.4
    assert len(crossings) == 9         # 10 pi of phase: the zeros at pi, 2 pi, ..., 9 pi


@pytest.mark.parametrize("t", [3.2, 4.0, 7.7, 12.5, 16.1, 19.9, 22.7])
def test_chirp_derivative_is_exact(t):
    h = 1e-6
    fd = (CHIRP.at(t + h)[0] - CHIRP.at(t - h)[0]) / (2 * h)
    assert CHIRP.at(t)[1] == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_chirp_reference_gives_both_axes_and_a_falling_sweep():
    down = AxisChirp(amplitude=0.1, offset=0.0, f0_hz=0.5, f1_hz=0.1, start_s=0.0,
                     duration_s=10.0)
    ref = Chirp(yaw=CHIRP, pitch=down)
    y, p, yd, pd = ref.at(5.0)
    assert (y, yd) == CHIRP.at(5.0) and (p, pd) == down.at(5.0)
    assert down.frequency_hz(0.0) == 0.5 and down.frequency_hz(9.999) == pytest.approx(0.1,
                                                                                      rel=1e-3)


def test_chirp_config_is_in_degrees_and_built_as_a_chirp():
    cfg = load_config(CONFIGS / "identify_yaw.yaml")
    ref = build.reference(cfg)
    r = cfg["scenario.reference"]
    assert isinstance(ref, Chirp)
    assert ref.yaw.amplitude == pytest.approx(math.radians(r["yaw"]["amplitude_deg"]))
    assert ref.pitch.offset == pytest.approx(math.radians(r["pitch"]["offset_deg"]))
    assert ref.at(0.0)[1] == pytest.approx(math.radians(r["pitch"]["offset_deg"]))
    for axis in (ref.yaw, ref.pitch):  # each window ends back at its offset (documented)
        assert (axis.duration_s * (axis.f0_hz + axis.f1_hz)).is_integer()


BAD_CHIRP = [
    ("scenario.reference.yaw.f0_hz=-0.1", "scenario.reference.yaw.f0_hz", "expected a number >= 0"),
    ("scenario.reference.pitch.f1_hz=50", "scenario.reference.pitch.f1_hz",
     "expected a number <= 10"),
    ("scenario.reference.yaw.duration_s=0", "scenario.reference.yaw.duration_s",
     "expected a number > 0"),
    ("scenario.reference.pitch.start_s=-1", "scenario.reference.pitch.start_s",
     "expected a number >= 0"),
    ("scenario.reference.yaw.amplitude_deg=big", "scenario.reference.yaw.amplitude_deg",
     "expected a number"),
    ("scenario.reference.yaw.period_s=3", "scenario.reference.yaw.period_s", "unknown key"),
]


@pytest.mark.parametrize("override,key,expected", BAD_CHIRP)
def test_bad_chirp_keys_are_refused_naming_the_key(capsys, override, key, expected):
    path = CONFIGS / "identify_yaw.yaml"
    with pytest.raises(ConfigError) as exc:
        load_config(path, [override])
    assert exc.value.key == key and expected in str(exc.value)
    code = main(["check", str(path), "--set", override])
    err = capsys.readouterr().err
    assert code == 2 and key in err and expected in err and "Traceback" not in err


def test_batch_chirps_are_hil_simulates_bit_for_bit():
    """Three points of identify_yaw whose chirps differ (start, frequencies, amplitude), with
    the windows inside 1.2 s: every tick's counts, commands and doubles are hil simulate's."""
    path = str(CONFIGS / "identify_yaw.yaml")
    base = ["scenario.duration_s=1.2", "scenario.reference.yaw.start_s=0.1",
            "scenario.reference.yaw.duration_s=0.8", "scenario.reference.pitch.start_s=0.3",
            "scenario.reference.pitch.duration_s=0.5", "scenario.reference.pitch.f1_hz=2"]
    cfgs = [load(path, *base),
            load(path, *base, "scenario.reference.yaw.f1_hz=1.5", "scenario.seed=8"),
            load(path, *base, "scenario.reference.yaw.amplitude_deg=-20",
                 "scenario.reference.pitch.start_s=0.05", "truth.f_v=0.007")]
    assert all(supports(c) for c in cfgs) and len({batch_key(c) for c in cfgs}) == 1
    assert batch_key(cfgs[0]) != batch_key(load(str(CONFIGS / "paper_sim2.yaml")))
    for cfg, got in zip(cfgs, batched(cfgs, [(0.2, 1.0)], exact=True)):
        assert_same_run(scalar(cfg, [(0.2, 1.0)]), got, exact=True)


# --- the experiments --------------------------------------------------------------------------

@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_config_is_a_normal_rig_scenario(capsys, name):
    path = CONFIGS / name
    code = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    resolved = yaml.safe_load(out)
    assert resolved["scenario"]["name"] == Path(name).stem
    cfg = load_config(path)
    assert cfg["plant.preset"] == "feedback-33-220" and cfg["controller.kind"] == "dobc"
    assert cfg["scenario.rate_hz"] == 1000 and "seed" in yaml.safe_load(path.read_text())[
        "scenario"]
    text = path.read_text()
    assert text.startswith("#") and "soft limits" in text and "identifies" in text.lower()


def test_the_experiments_take_under_five_minutes_of_rig_time():
    total = sum(load_config(CONFIGS / n)["scenario.duration_s"] for n in EXPERIMENTS)
    assert total <= 300


def test_the_pitch_staircase_holds_below_rest_and_above_it():
    """main b_neg needs a held pitch below the rest pitch (negative main voltage); m_cb and
    the main map a, b_pos the holds above it."""
    cfg = load_config(CONFIGS / "identify_pitch.yaml")
    rest = math.degrees(build.plant_params(cfg).rest_pitch())
    holds = [p for _, _, p in cfg["scenario.reference.points"]]
    assert sum(p < rest - 5 for p in holds) >= 2 and sum(p > rest + 5 for p in holds) >= 4
    lo, hi = cfg["limits.pitch_deg"]
    assert min(holds) >= lo + MARGIN_DEG and max(holds) <= hi - MARGIN_DEG


def _run(name: str, sets: tuple[str, ...]) -> dict:
    """The experiment simulated in-process: the largest |yaw| and pitch excursions of the
    true plant, the saturation, the failure (None)."""
    cfg = load_config(CONFIGS / name, list(sets))
    ext = {"yaw": 0.0, "pitch_lo": math.inf, "pitch_hi": -math.inf}

    def on_tick(k, pipe, counts, mv, plant):
        y, p = plant.x[0], plant.x[1]
        ext["yaw"] = max(ext["yaw"], abs(y))
        ext["pitch_lo"] = min(ext["pitch_lo"], p)
        ext["pitch_hi"] = max(ext["pitch_hi"], p)

    metrics = RunMetrics(cfg["scenario.rate_hz"], [], cfg["plant.input_limit_v"])
    failed = None
    try:
        simulate(cfg, on_tick, metrics)
    except RunError as exc:
        failed = str(exc)
    out = {k: math.degrees(v) for k, v in ext.items()}
    out.update(failed=failed, ticks=metrics.ticks, cfg=cfg,
               saturation=metrics.report(cfg.name)["saturation_fraction"])
    return out


@pytest.mark.parametrize("sets", [(), TAIL_MAP], ids=["nominal", "tail-map"])
@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_stays_well_inside_the_soft_limits(name, sets):
    r = _run(name, sets)
    cfg = r["cfg"]
    assert r["failed"] is None and r["ticks"] == cfg.ticks
    (ylo, yhi), (plo, phi) = cfg["limits.yaw_deg"], cfg["limits.pitch_deg"]
    assert r["yaw"] <= min(yhi, -ylo) - MARGIN_DEG
    assert r["pitch_lo"] >= plo + MARGIN_DEG and r["pitch_hi"] <= phi - MARGIN_DEG
    # the excitation reaches the beam: yaw moves (but in the pitch staircase), pitch below rest
    if name != "identify_pitch.yaml":
        assert r["yaw"] > 20.0
    else:
        assert r["pitch_lo"] < -50.0 and r["yaw"] < 5.0
    assert r["saturation"]["main"] < 0.3 and r["saturation"]["tail"] < 0.3
