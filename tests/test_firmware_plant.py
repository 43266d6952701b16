"""The C plant (firmware/plant/) against TrmsPlantPort: the same inputs give the same
trajectory and the same counts, noise included; and its params come from ``hil export-plant``.

The C side runs as ``firmware/build/plant-driver`` (``make -f plant/plant.mk plant-test``),
fed a script of ``read`` / ``state`` / ``advance U_TAIL U_MAIN`` / ``reset`` lines; the Python
side runs the same script on ``TrmsPlantPort.from_config``. The inputs are what a device
applies (steps, sines, clipped sines held at the limit, bang-bang, a chirp, random steps),
with the scenario's disturbances switching on at their times.
"""

from __future__ import annotations

import math
import random
import shutil
import subprocess
from pathlib import Path

import pytest

from hil.build import load_config
from hil.cli import main
from hil.commands.export_plant import plant_entries, render_c_header, render_text
from hil.sim_device import TrmsPlantPort

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
DRIVER = FIRMWARE / "build" / "plant-driver"
TOLERANCE = 1e-9
"""Largest difference in any state component allowed over 60 s (rad, rad/s, V): issue 13."""

OTHER_PATHS = (  # every branch the presets do not take: substeps, the other centrifugal
    # term, a polynomial map, reversed channels, encoder zeros, a two-word seed, four events
    # (two at the same time on one rotor, whose product depends on their order)
    "plant.rk4_substeps=3", "plant.centrifugal_term=lagrangian", "plant.tail.kind=polynomial",
    "plant.tail.coeffs=[0.1, 0.2, 0.5, 0.0]", "rig.enc_yaw.sign=-1",
    "rig.enc_yaw.zero.counts=1234", "rig.enc_pitch.zero.kind=rest", "rig.tacho_main.sign=-1",
    "rig.out_tail.sign=-1", "scenario.seed=12345678901234",
    "scenario.disturbances=[{kind: external_torque, axis: yaw, from_s: 12.5, torque_nm: 0.003},"
    " {kind: loss_of_effectiveness, rotor: tail, from_s: 5, fraction: 0.2},"
    " {kind: loss_of_effectiveness, rotor: tail, from_s: 5, fraction: 0.1},"
    " {kind: external_torque, axis: pitch, from_s: 4, torque_nm: -0.01}]",
)


@pytest.fixture(scope="module")
def driver() -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or shutil.which("make") is None:
        pytest.skip("no C compiler (cc) or make on this machine: the C plant cannot be built")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "-f", "plant/plant.mk", "plant-test"],
                   check=True, capture_output=True)
    return DRIVER


def _inputs(ticks: int, ts: float, limit: float) -> list[tuple[float, float]]:
    """Six 10 s stretches: steps, sines, clipped sines, bang-bang, a chirp, random steps;
    in millivolts as a device applies them (``mv / 1000.0``) except the unquantised sines."""
    def mv(v: float) -> float:
        return max(-limit, min(limit, round(v * 1000.0) / 1000.0))

    levels = (0.0, 1.2, -0.8, 2.5, -2.5, 0.6, 1.9, -1.7)
    rng = random.Random(7)
    steps = [(mv(rng.uniform(-limit, limit)), mv(rng.uniform(-limit, limit)))
             for _ in range(ticks // 50 + 1)]
    out = []
    for k in range(ticks):
        t = k * ts
        stretch, tau = int(t // 10) % 6, t % 10
        if stretch == 0:
            i = int(tau / 1.25)
            u = (levels[i % 8], levels[(i + 3) % 8])
        elif stretch == 1:
            u = (1.8 * math.sin(2 * math.pi * 0.4 * t),
                 1.4 + 0.9 * math.sin(2 * math.pi * 0.15 * t))
        elif stretch == 2:
            u = (mv(4.0 * math.sin(2 * math.pi * 0.5 * t)),
                 mv(1.5 + 3.0 * math.sin(2 * math.pi * 0.2 * t)))
        elif stretch == 3:
            u = (limit if int(tau / 0.7) % 2 else -limit, limit)
        elif stretch == 4:
            u = (mv(2.0 * math.sin(2 * math.pi * (0.1 + 0.1 * tau) * tau)), mv(1.0 + tau / 10.0))
        else:
            u = steps[k // 50]
        out.append(u)
    return out


def _device_script(inputs: list[tuple[float, float]]) -> list[str]:
    """Each tick as a device runs it: read the counts, (the state, for the test), advance."""
    lines = []
    for ut, um in inputs:
        lines += ["read", "state", f"advance {ut!r} {um!r}"]
    return lines


def _run_python(cfg, script: list[str]) -> list[tuple]:
    port = TrmsPlantPort.from_config(cfg)
    port.start()
    out: list[tuple] = []
    for line in script:
        cmd, *args = line.split()
        if cmd == "read":
            out.append(("read", *port.read()))
        elif cmd == "state":
            out.append(("state", port.tick, *port.x))
        elif cmd == "reset":
            port.reset()
        else:
            port.advance(float(args[0]), float(args[1]))
    return out


def _run_c(driver: Path, params: Path | None, script: list[str]) -> list[tuple]:
    proc = subprocess.run([str(driver), *([str(params)] if params else [])],
                          input="\n".join(script) + "\n", capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out: list[tuple] = []
    for line in proc.stdout.splitlines():
        cmd, *vals = line.split()
        if cmd == "read":
            out.append(("read", *map(int, vals)))
        else:
            out.append(("state", int(vals[0]), *map(float, vals[1:])))
    return out


def _export(tmp_path: Path, config: str, overrides: tuple[str, ...] = ()) -> Path:
    path = tmp_path / f"{Path(config).stem}.params"
    args = ["export-plant", str(ROOT / config), *(f"--set={o}" for o in overrides),
            "-o", str(path)]
    assert main(args) == 0
    return path


def _compare(py: list[tuple], c: list[tuple]) -> tuple[float, list[int]]:
    """Largest state difference, and the indices of the reads whose counts differ."""
    assert len(py) == len(c)
    worst, count_diffs = 0.0, []
    for i, (a, b) in enumerate(zip(py, c)):
        assert a[0] == b[0]
        if a[0] == "read":
            if a != b:
                count_diffs.append(i)
        else:
            assert a[1] == b[1]  # the tick
            worst = max(worst, *(abs(x - y) for x, y in zip(a[2:], b[2:])))
    return worst, count_diffs


INERTIA_SCALES = (  # the beam's inertias apart from its masses, with the centrifugal term
    # that scales with them (E - D)
    "truth.yaw_inertia_scale=1.2718", "truth.pitch_inertia_scale=0.7342",
    "plant.centrifugal_term=lagrangian",
)


@pytest.mark.parametrize("config,overrides", [
    ("configs/paper_sim1.yaml", ()),
    ("configs/paper_exp1.yaml", ()),
    ("configs/paper_sim2.yaml", OTHER_PATHS),
    ("configs/paper_sim1.yaml", INERTIA_SCALES),
], ids=["paper_sim1", "paper_exp1", "paper_sim2-other-paths", "paper_sim1-inertia-scales"])
def test_c_plant_matches_the_python_plant_over_60_s(driver, tmp_path, config, overrides):
    cfg = load_config(ROOT / config, overrides)
    assert cfg["sensors.tacho_noise_rad_s"] > 0  # the counts include Python's gauss draws
    assert cfg["scenario.disturbances"], "the scenario's disturbances must act in the run"
    ticks = round(60.0 / cfg.sample_time_s)
    script = _device_script(_inputs(ticks, cfg.sample_time_s, cfg["plant.input_limit_v"]))
    py = _run_python(cfg, script)
    assert all(math.isfinite(v) for row in py if row[0] == "state" for v in row[2:])
    worst, count_diffs = _compare(py, _run_c(driver, _export(tmp_path, config, overrides),
                                             script))
    assert worst <= TOLERANCE
    assert count_diffs == []  # equal at every tick: no rounding-boundary exceptions


def test_builtin_preset_is_paper_sim1(driver):
    cfg = load_config(ROOT / "configs" / "paper_sim1.yaml")
    script = _device_script(_inputs(round(60.0 / cfg.sample_time_s), cfg.sample_time_s,
                                    cfg["plant.input_limit_v"]))
    worst, count_diffs = _compare(_run_python(cfg, script), _run_c(driver, None, script))
    assert worst <= TOLERANCE and count_diffs == []


def test_reset_and_repeated_reads_draw_noise_as_the_python_port(driver, tmp_path):
    # A read with no reading left by an advance draws new noise; a reset starts the noise
    # sequence, the state and the tick again (power-on, ARM).
    cfg = load_config(ROOT / "configs" / "paper_sim2.yaml", OTHER_PATHS)
    inputs = _inputs(3000, cfg.sample_time_s, cfg["plant.input_limit_v"])
    script = ["read", "read", "state"]
    for k, (ut, um) in enumerate(inputs):
        script += [f"advance {ut!r} {um!r}", "read", *(["read", "read"] if k % 7 == 0 else []),
                   "state", *(["reset", "state"] if k in (1000, 2001) else [])]
    py = _run_python(cfg, script)
    worst, count_diffs = _compare(py, _run_c(driver, _export(tmp_path, "configs/paper_sim2.yaml",
                                                             OTHER_PATHS), script))
    assert worst <= TOLERANCE and count_diffs == []
    first_reads = [row for row in py if row[0] == "read"][:2]
    assert first_reads[0] != first_reads[1]  # the same state, two noise draws


def _volts_reading_exactly(half: float, k: float, per_count: float) -> float:
    """A lagged voltage whose noiseless tacho reading is exactly ``half`` counts."""
    lo = hi = half / (k * per_count)
    for _ in range(1000):
        for u in (lo, hi):
            if (k * u + 0.0) * per_count == half:
                return u
        lo, hi = math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)
    raise AssertionError(f"no voltage reads {half} counts")


def test_a_reading_at_an_exact_half_count_rounds_half_to_even_as_python(driver, tmp_path):
    # C's round() takes 2.5 to 3, Python's round() to 2: the port rounds as Python does.
    cfg = load_config(ROOT / "configs" / "paper_sim1.yaml", ["sensors.tacho_noise_rad_s=0"])
    port = TrmsPlantPort.from_config(cfg)
    per_count = 1.0 / cfg["sensors.tacho_rad_s_per_count"]
    u_tail = _volts_reading_exactly(2.5, port.sensors.k_tail, per_count)
    u_main = _volts_reading_exactly(-2.5, port.sensors.k_main, per_count)
    overrides = ("sensors.tacho_noise_rad_s=0", f"scenario.initial.u_tail_v={u_tail!r}",
                 f"scenario.initial.u_main_v={u_main!r}")
    cfg = load_config(ROOT / "configs" / "paper_sim1.yaml", overrides)
    py = _run_python(cfg, ["read"])
    assert py[0][3:] == (2, -2)  # the exact halves, to even
    assert _run_c(driver, _export(tmp_path, "configs/paper_sim1.yaml", overrides),
                  ["read"]) == py


def test_default_preset_header_is_generated_from_paper_sim1():
    entries = plant_entries(load_config(ROOT / "configs" / "paper_sim1.yaml"))
    command = ("hil export-plant configs/paper_sim1.yaml --format c -o "
               "firmware/plant/default_preset.h")
    assert (FIRMWARE / "plant" / "default_preset.h").read_text() == \
        render_c_header(entries, command), f"stale: regenerate it with {command} --force"


def test_the_params_file_holds_every_value_exactly(tmp_path):
    cfg = load_config(ROOT / "configs" / "paper_sim1.yaml")
    path = _export(tmp_path, "configs/paper_sim1.yaml")
    read_back = []
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        key, *words = line.split()
        read_back.append((key, tuple(w if w.isidentifier() else
                                     (int(w) if w.lstrip("-").isdigit() else float(w))
                                     for w in words)))
    assert read_back == plant_entries(cfg)
    assert path.read_text() == render_text(
        plant_entries(cfg), f"hil export-plant {ROOT / 'configs/paper_sim1.yaml'} -o {path}")


def test_export_refuses_an_existing_file_and_replaces_it_only_with_force(tmp_path, capsys):
    out = tmp_path / "plant.params"
    out.write_text("mine\n")
    args = ["export-plant", str(ROOT / "configs" / "paper_sim1.yaml"), "-o", str(out)]
    assert main(args) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_text() == "mine\n"
    assert main([*args, "--force"]) == 0
    assert out.read_text().splitlines()[3] == "trms_plant 2"


def test_export_refuses_what_the_c_plant_cannot_hold_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "plant.params"
    assert main(["export-plant", str(ROOT / "configs" / "paper_sim1.yaml"),
                 f"--set=scenario.seed={2**64}", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "scenario.seed" in err and str(2**64) in err and "2**64 - 1" in err
    assert not out.exists()


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace("l_t 0.25\n", ""), "missing key l_t"),
    (lambda t: t.replace("l_t 0.25", "l_t 0.25x"), "l_t: expected a finite number, got '0.25x'"),
    (lambda t: t.replace("l_t 0.25", "l_t nan"), "l_t: expected a finite number, got 'nan'"),
    (lambda t: t.replace("x0 ", "x0 1.0 "), "x0: expected 6 values, got 7"),
    (lambda t: t.replace("enc_sign 1 1", "enc_sign 1 0"), "enc_sign: expected 1 or -1, got '0'"),
    (lambda t: t + "l_t 0.25\n", "l_t: given twice"),
    (lambda t: t + "l_x 0.25\n", "key: expected a known key, got 'l_x'"),
    (lambda t: t.replace("trms_plant 2", "trms_plant 3"), "expected format version 2"),
    (lambda t: "\n".join(line for line in t.replace("trms_plant 2", "trms_plant 1").split("\n")
                         if "inertia_scale" not in line),
     "line 4: trms_plant: format version 1 is an older hil export-plant's (without the inertia "
     "scales); this plant reads version 2: export the plant again"),
    (lambda t: "plant:\n  preset: feedback-33-220\n", "expected the first line 'trms_plant 2'"),
    (lambda t: t.replace("main 30.0", "rudder 30.0"), "event: expected a rotor, tail or main"),
    (lambda t: t + "event external_torque yaw 1.0 0.1\n",
     "expected the events in the order of from_s"),
    (lambda t: t.replace("sample_time_s 0.001", "sample_time_s 0.0"),
     "sample_time_s: expected > 0, got 0"),
    (lambda t: t.replace("pitch_inertia_scale 1.0", "pitch_inertia_scale -0.5"),
     "pitch_inertia_scale: expected > 0, got -0.5"),
    (lambda t: t.replace("yaw_inertia_scale 1.0\n", ""), "missing key yaw_inertia_scale"),
], ids=["missing", "not-a-number", "nan", "count", "sign", "twice", "unknown", "version",
        "old-version", "yaml", "rotor", "order", "range", "scale-range", "scale-missing"])
def test_the_c_loader_names_the_line_key_and_value_it_refuses(driver, tmp_path, edit, message):
    good = _export(tmp_path, "configs/paper_sim1.yaml").read_text()
    bad = tmp_path / "bad.params"
    bad.write_text(edit(good))
    proc = subprocess.run([str(driver), str(bad)], input="", capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr and "\n" == proc.stderr[-1] and proc.stderr.count("\n") == 1
