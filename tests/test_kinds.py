"""``controller.kind``: the backstepping kinds are the paper's law with parts taken away, one key
apart, and each behaves on the plant as its structure says."""

from __future__ import annotations

import json

import pytest
from runtime_support import SIM1, cli

from hil import batch
from hil.build import backstepping_structure, load_config

LOE_EARLY = ("scenario.duration_s=40", "scenario.initial.yaw_deg=0",
             "scenario.initial.pitch_deg=0",
             "scenario.disturbances=[{kind: loss_of_effectiveness, rotor: main, from_s: 5, "
             "fraction: 0.15}]")


def simulate(*overrides: str, windows=("15:20",)) -> dict:
    args = [a for o in overrides for a in ("--set", o)]
    args += [a for w in windows for a in ("--window", w)]
    code, out, err = cli("simulate", SIM1, "--no-record", "--json", *args)
    assert code == 0, err
    return json.loads(out)


@pytest.mark.parametrize("kind, flags", [
    ("integral-backstepping", ("controller.disturbance_observer=false",)),
    ("backstepping", ("controller.disturbance_observer=false", "controller.integrator=false")),
])
def test_a_backstepping_kind_is_dobc_with_its_parts_switched_off(kind, flags):
    by_kind = simulate("scenario.duration_s=8", f"controller.kind={kind}")
    by_flags = simulate("scenario.duration_s=8", *flags)
    for key in ("windows", "overall", "saturation_fraction", "control_effort"):
        assert by_kind[key] == by_flags[key], key
    full = simulate("scenario.duration_s=8")
    assert full["overall"] != by_kind["overall"]  # the parts taken away did something


def test_the_flags_only_turn_parts_off():
    assert backstepping_structure(load_config(None, [])) == (True, True)
    assert backstepping_structure(load_config(None, ["controller.kind=backstepping"])) == \
        (False, False)
    assert backstepping_structure(load_config(None, ["controller.kind=integral-backstepping",
                                                     "controller.integrator=false"])) == \
        (False, False)
    assert backstepping_structure(load_config(None, ["controller.kind=pid"])) is None


def test_without_an_integrator_or_observer_the_loss_of_effectiveness_leaves_an_offset():
    """A 15 % loss of main-rotor thrust at 5 s, pitch held at 0, paper gains: the observer
    (dobc) brings the pitch back within 10 s (max |e| over [15, 20) s measured 0.0 deg), the
    integrator alone (integral-backstepping) more slowly (0.70 deg there, 0.088 over [35, 40)),
    and plain backstepping keeps an offset of 2.64 deg: nothing in its law learns the lost
    thrust."""
    pitch = {kind: [w["pitch"]["max_abs_err_deg"] for w in simulate(
        *LOE_EARLY, f"controller.kind={kind}", windows=("15:20", "35:40"))["windows"]]
        for kind in ("dobc", "integral-backstepping", "backstepping")}
    assert pitch["dobc"][0] < 0.2 and pitch["dobc"][1] < 0.2, pitch
    assert pitch["integral-backstepping"][0] > 2 * pitch["dobc"][0], pitch
    assert pitch["integral-backstepping"][1] < 0.2, pitch
    assert min(pitch["backstepping"]) > 1.5, pitch


def test_kinds_are_batched_apart_and_every_kind_has_the_batch_engine():
    keys = {kind: batch.batch_key(load_config(None, [f"controller.kind={kind}"]))
            for kind in ("dobc", "integral-backstepping", "backstepping", "pid", "lqr")}
    assert len(set(keys.values())) == 5
    assert all(batch.supports(load_config(None, [f"controller.kind={k}"])) for k in keys)
    # Gains of one kind share a batch.
    assert batch.batch_key(load_config(None, ["controller.kind=pid",
                                              "controller.pid.kp=[1, 2]"])) == keys["pid"]


def test_a_backstepping_kind_replays_bit_for_bit(tmp_path):
    rec = tmp_path / "bs.mcap"
    code, _, err = cli("simulate", SIM1, "-o", str(rec), "--set", "scenario.duration_s=3",
                       "--set", "controller.kind=backstepping")
    assert code == 0, err
    code, out, err = cli("replay", str(rec), "--verify", "--json")
    assert code == 0, err
    got = json.loads(out)
    assert got["identical"] is True and got["ticks"] == 3000
