"""The rig's conventions (config ``rig:``, ``hil.rig``): signs and encoder zeros applied on
the host in one place, emulated on the device side, validated up front; recordings made
before the section existed replay bit for bit."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from runtime_support import ROOT, SIM1, cli, sets

from hil import build
from hil.build import load_config
from hil.recording import open_recording
from hil.report import make_report
from hil.rig import RigMap
from hil.sim_device import TrmsPlantPort
from hil.simulate import simulate

DATA = Path(__file__).parent / "data"
MIXED = ("rig.enc_yaw.sign=-1", "rig.tacho_tail.sign=-1", "rig.out_main.sign=-1",
         "rig.enc_yaw.zero={kind: counts, counts: 1234}", "rig.enc_pitch.zero.kind=counts",
         "rig.enc_pitch.zero.counts=-77")
"""Reversed channels and integer count zeros: the measurement grid is the same, so the closed
loop must be the same to the bit."""


def test_the_default_map_is_the_plain_scale():
    rig = build.rig_map(load_config(SIM1))
    assert rig.identity
    r = 2 * math.pi / 4096
    for counts in ((0, 0, 0, 0), (17, -427, 123, -5), (2**31 - 1, -(2**31) + 1, 32767, -32767)):
        yaw, pitch, wt, wm = rig.to_si(*counts)
        assert (yaw, pitch, wt, wm) == (counts[0] * r, counts[1] * r, counts[2] * 0.1,
                                        counts[3] * 0.1)
    assert rig.mv_to_wire(1500, -2500) == (1500, -2500)


@pytest.mark.parametrize("zero, counts_at_zero_deg, angle_at_zero_counts_deg", [
    ("{kind: counts, counts: 500}", 500, -500 * 360 / 4096),
    ("{kind: power_on, angle_deg: -37}", round(37 * 4096 / 360), -37.0),
    ("{kind: rest}", None, -37.52036724374711),
])
def test_encoder_zeros(zero, counts_at_zero_deg, angle_at_zero_counts_deg):
    cfg = load_config(SIM1, [f"rig.enc_pitch.zero={zero}"])
    rig = build.rig_map(cfg)
    assert math.degrees(rig.to_si(0, 0, 0, 0)[1]) == pytest.approx(angle_at_zero_counts_deg,
                                                                     abs=1e-9)
    if counts_at_zero_deg is not None:
        assert rig.counts(0.0, 0.0, 0.0, 0.0)[1] == counts_at_zero_deg
    rest = build.plant_params(cfg).rest_pitch()
    assert math.degrees(rest) == pytest.approx(-37.52, abs=0.01)
    # Host and emulator agree to half a count everywhere.
    for pitch in np.radians(np.linspace(-70, 70, 29)):
        back = rig.to_si(*rig.counts(0.0, pitch, 0.0, 0.0))[1]
        assert abs(back - pitch) <= 0.5 * 2 * math.pi / 4096 + 1e-12


def test_the_emulated_rig_reads_as_its_config_says():
    """At rest with the pitch zeroed at rest, the pitch encoder reads 0; with the yaw encoder
    reversed and a tail pulse, the yaw counts go down while the model's yaw goes up."""
    cfg = load_config(str(ROOT / "configs" / "paper_exp1.yaml"),
                      ["rig.enc_pitch.zero.kind=rest", "rig.enc_yaw.sign=-1",
                       "rig.out_tail.sign=-1", "sensors.tacho_noise_rad_s=0"])
    plant = TrmsPlantPort.from_config(cfg)
    plant.start()
    assert plant.read()[1] == round((math.radians(-37.5) - plant.params.rest_pitch())
                                    * 4096 / (2 * math.pi))
    for _ in range(500):  # -0.5 V on the wire: +0.5 V on a reversed tail output
        plant.advance(-0.5, 0.0)
    enc_yaw, _, tacho_tail, _ = plant.read()
    assert plant.x[0] > math.radians(0.5) and enc_yaw < -5 and tacho_tail > 0
    yaw, _, w_tail, _ = build.rig_map(cfg).to_si(*plant.read())
    assert yaw == pytest.approx(plant.x[0], abs=2 * math.pi / 4096)
    assert w_tail > 0


def test_a_rig_wired_the_other_way_runs_the_same_closed_loop():
    base = load_config(SIM1, ["scenario.duration_s=10"])
    mixed = load_config(SIM1, ["scenario.duration_s=10", *MIXED])
    assert not build.rig_map(mixed).identity
    a, b = simulate(base), simulate(mixed)
    # In the model's frame the measurements and commands are the same, to the bit; on the
    # wire the commands of a reversed output have the other sign.
    np.testing.assert_array_equal(a.rows[:, :7], b.rows[:, :7])
    np.testing.assert_array_equal(a.rows[:, 7], b.rows[:, 7])
    np.testing.assert_array_equal(a.rows[:, 8], -b.rows[:, 8])
    assert make_report(a, [], 2.5) == make_report(b, [], 2.5)


def test_a_pitch_zeroed_at_rest_tracks_as_well():
    """The rest zero shifts the quantisation grid by a fraction of a count: not the same bits,
    the same behaviour."""
    base = make_report(simulate(load_config(SIM1, ["scenario.duration_s=20"])), [(15, 20)], 2.5)
    rest = make_report(simulate(load_config(SIM1, ["scenario.duration_s=20",
                                                   "rig.enc_pitch.zero.kind=rest"])),
                       [(15, 20)], 2.5)
    for axis in ("yaw", "pitch"):
        assert rest["overall"][axis]["rmse_deg"] == pytest.approx(
            base["overall"][axis]["rmse_deg"], abs=0.02)
        assert rest["windows"][0][axis]["rmse_deg"] < 0.5


def test_simulate_and_the_emulator_link_agree_on_a_mixed_rig(tmp_path):
    paths = {}
    for command, extra in (("simulate", ()), ("dry-run", ("--fast",))):
        paths[command] = tmp_path / f"{command}.mcap"
        code, _, err = cli(command, SIM1, *extra, *sets("scenario.duration_s=2", *MIXED),
                           "-o", str(paths[command]))
        assert code == 0, err
    cols = {c: open_recording(p) for c, p in paths.items()}
    for topic, fields in (("/trms/sample", ("enc_yaw", "enc_pitch", "tacho_tail",
                                            "tacho_main", "u_main_in_effect_mv")),
                          ("/trms/control", ("cmd_tail_mv", "cmd_main_mv", "u_req_main_v"))):
        sim, dry = cols["simulate"].columns(topic), cols["dry-run"].columns(topic)
        for f in fields:
            np.testing.assert_array_equal(sim[f], dry[f], err_msg=f)
    assert cols["simulate"].columns("/trms/sample")["enc_yaw"][0] == \
        1234 - round(60 * 4096 / 360)  # reversed, zeroed at 1234 counts, from yaw 60°
    for path in paths.values():
        code, out, err = cli("replay", str(path), "--verify", "--json")
        assert code == 0 and json.loads(out)["identical"], err


@pytest.mark.parametrize("name", ["sim2_simulate_af74f60.mcap", "exp1_dryrun_af74f60.mcap"])
def test_recordings_from_before_the_rig_section_replay_bit_for_bit(name):
    """Recorded by the code of commit af74f60 (no rig: section, a preallocated trace): their
    resolved config lacks the section, which means the identity."""
    code, out, err = cli("replay", str(DATA / name), "--verify", "--json")
    assert code == 0, err
    assert json.loads(out)["identical"] and json.loads(out)["ticks"] == 500


@pytest.mark.parametrize("override, key, needle", [
    ("rig.enc_yaw.sign=2", "rig.enc_yaw.sign", "expected 1 or -1, got 2"),
    ("rig.out_main.sign=true", "rig.out_main.sign", "expected 1 or -1, got True"),
    ("rig.enc_yaw.zero.kind=rest", "rig.enc_yaw.zero.kind", "the yaw has no rest position"),
    ("rig.enc_pitch.zero.counts=1.5", "rig.enc_pitch.zero.counts", "expected an integer"),
    ("rig.enc_pitch.zero.kind=middle", "rig.enc_pitch.zero.kind", "counts, power_on, rest"),
    ("rig.enc_roll.sign=1", "rig.enc_roll", "unknown key"),
])
def test_bad_rig_values_name_the_key(override, key, needle):
    code, _, err = cli("check", SIM1, "--set", override)
    assert code == 2
    assert key in err and needle in err and "Traceback" not in err


def test_rig_map_refuses_a_sign_that_is_not_plus_or_minus_one():
    with pytest.raises(ValueError, match="enc_sign must be"):
        RigMap(enc_sign=(1, 0))
