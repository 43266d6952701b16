"""hil.sweep.feasibility: whether the statics of a scenario leave its true plant trackable.

The expected numbers come from the model's constants in shared/reference/trms_model.md
(A = 0.09469, B = 0.11046, C = 0.02054 kg m, l_m = 0.24 m, l_t = 0.25 m) and the preset's
maps (main F(+1) = 0.826 N), written here as literals.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hil.build import load_config
from hil.plant import RotorMap
from hil.sweep.feasibility import VOLTAGE_FRACTION, feasible, needs, thrust_range

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SIM1, SIM2, EXP1 = (str(CONFIGS / f"paper_{n}.yaml") for n in ("sim1", "sim2", "exp1"))
A, B, C, G, L_M, L_T = 0.09469, 0.11046, 0.02054, 9.81, 0.24, 0.25
"""Printed to 4-5 digits: B - A to 6e-4 relative, the needs below to 1e-3."""
MAIN_MAX_N = 0.826  # the preset's main rotor at +2.5 V
WEAK_MAIN = ("truth.main.a=0.657", "truth.main.b_pos=0.0864", "truth.main.b_neg=-0.1836")
"""The preset's main map, every coefficient 10 % weaker."""


def hold(pitch: float, torque: float = 0.0) -> float:
    """Main thrust (N) that holds ``pitch`` (rad) against gravity and a pitch torque."""
    return (G * ((B - A) * math.cos(pitch) + C * math.sin(pitch)) - torque) / L_M


@pytest.mark.parametrize("path", [SIM1, SIM2, EXP1])
def test_the_nominal_preset_is_feasible_for_the_paper_scenarios(path):
    assert feasible(load_config(path)) == (True, "")


def test_holding_pitch_0_after_the_15_percent_loss_takes_92_percent_of_the_main_rotor():
    cfg = load_config(SIM1)
    before, after = needs(cfg)
    assert (before.rotor, before.from_s, before.to_s) == ("main", 0.0, 30.0)
    assert (after.rotor, after.from_s, after.to_s) == ("main", 30.0, 60.0)
    assert before.pitch_rad == after.pitch_rad == 0.0
    assert before.thrust_n == pytest.approx(hold(0.0), rel=1e-3)        # 0.645 N
    assert after.thrust_n == pytest.approx(hold(0.0) / 0.85, rel=1e-3)  # 0.759 N
    assert after.effectiveness == 0.85
    assert after.thrust_n / MAIN_MAX_N == pytest.approx(0.92, abs=0.005)
    # within the margin's 2.375 V the preset's main rotor gives 0.780 N: just enough
    assert after.limit_v == pytest.approx(VOLTAGE_FRACTION * 2.5)
    assert after.available_n[1] == pytest.approx(0.73 * 0.95 + 0.096 * 0.95**2, rel=1e-12)
    assert after.ok and 0.95 < after.fraction < 1.0


def test_a_main_map_10_percent_weak_is_infeasible_for_paper_sim1_after_the_loss_only():
    ok, why = feasible(load_config(SIM1, WEAK_MAIN))
    assert not ok
    for part in ("holding pitch 0 rad", "from 30 s", "15% loss of effectiveness at 30 s",
                 "0.7585 N of main thrust", "at most 0.7021 N within ±2.375 V",
                 "95% of plant.input_limit_v"):
        assert part in why, why
    # without the loss the weak map holds the beam level: 0.645 N of 0.702
    assert feasible(load_config(SIM1, [*WEAK_MAIN, "scenario.disturbances=[]"])) == (True, "")


def test_the_margin_is_what_separates_the_nominal_plant_from_the_limit():
    # 92.6 % of the input limit holds pitch 0 after the loss on the preset
    assert feasible(load_config(SIM1), voltage_fraction=0.93)[0]
    ok, why = feasible(load_config(SIM1), voltage_fraction=0.90)
    assert not ok and "within ±2.25 V (90% of plant.input_limit_v)" in why


def test_paper_sim2_needs_the_top_of_its_pitch_sinusoid_without_any_loss():
    cfg = load_config(SIM2)
    (n,) = needs(cfg)  # no disturbance: one stretch; no yaw torque: no tail need
    assert (n.from_s, n.to_s, n.effectiveness) == (0.0, 60.0, 1.0)
    assert n.pitch_rad == pytest.approx(0.15, abs=1e-12)
    assert n.thrust_n == pytest.approx(hold(0.15), rel=1e-3)  # 0.763 N
    ok, why = feasible(load_config(SIM2, ["truth.main.thrust_scale=0.97"]))
    assert not ok and "holding pitch 0.15 rad (8.6 deg) from the start" in why
    # the bottom of the sinusoid asks less: a sinusoid shifted down is feasible again
    assert feasible(load_config(SIM2, ["truth.main.thrust_scale=0.97",
                                       "scenario.reference.pitch.offset_rad=-0.05"]))[0]


def test_a_sinusoid_over_the_gravity_torques_peak_needs_the_peak():
    # The torque (B - A) cos α + C sin α peaks at tan α = C / (B - A) (52.4 deg); a
    # sinusoid from 0.8 to 1.0 rad sweeps across it.
    peak = math.atan2(C, B - A)
    cfg = load_config(SIM2, ["scenario.reference.pitch.offset_rad=0.9",
                             "scenario.reference.pitch.amplitude_rad=0.1"])
    (n,) = needs(cfg)
    assert n.pitch_rad == pytest.approx(peak, abs=1e-3)
    assert n.thrust_n == pytest.approx(hold(peak), rel=1e-3)
    assert n.thrust_n > hold(0.8) and n.thrust_n > hold(1.0)
    assert not n.ok  # 0.874 N: beyond the main rotor


def test_a_short_scenario_needs_only_the_pitches_its_reference_reaches():
    # 2 s of a 20 s sinusoid from phase 0 reach 0.15 sin(0.2 pi) = 0.088 rad, not 0.15
    (n,) = needs(load_config(SIM2, ["scenario.duration_s=2"]))
    assert n.pitch_rad == pytest.approx(0.15 * math.sin(2 * math.pi * 2 / 20), abs=1e-12)


@pytest.mark.parametrize("pitch_deg,ok", [(-60, True), (-80, False)])
def test_a_pitch_below_the_rest_needs_the_reverse_thrust(pitch_deg, ok):
    cfg = load_config(SIM1, ["scenario.disturbances=[]",
                             f"scenario.reference.pitch_deg={pitch_deg}"])
    (n,) = needs(cfg)
    assert n.thrust_n == pytest.approx(hold(math.radians(pitch_deg)), rel=1e-3) and n.thrust_n < 0
    got, why = feasible(cfg)
    assert got is ok
    if not ok:
        assert "at least -0.5094 N" in why  # the preset's main map at -2.375 V


def test_steps_need_each_of_their_values_with_the_disturbance_of_their_time():
    cfg = load_config(SIM1, ["scenario.reference.kind=steps",
                             "scenario.reference.points=[[0, 0, -10], [20, 0, 5], [40, 0, -5]]"])
    a, b = needs(cfg)
    assert a.pitch_rad == pytest.approx(math.radians(5))   # the worst of -10 and 5 before 30 s
    assert b.pitch_rad == pytest.approx(math.radians(5))   # 5 (from 20 s) and -5 after 30 s
    assert b.thrust_n == pytest.approx(hold(math.radians(5)) / 0.85, rel=1e-3)
    assert not feasible(cfg)[0]  # 5 deg after the loss: 0.811 N


def test_the_yaw_needs_tail_thrust_only_against_an_external_yaw_torque():
    assert [n.rotor for n in needs(load_config(SIM1))] == ["main", "main"]
    torque = "scenario.disturbances=[{kind: external_torque, axis: yaw, from_s: 10, " \
        "torque_nm: %s}]"
    small = needs(load_config(SIM1, [torque % "0.02"]))
    assert [(n.rotor, n.from_s) for n in small] == [("main", 0.0), ("main", 10.0),
                                                    ("tail", 10.0)]
    assert small[2].thrust_n == pytest.approx(-0.02 / L_T, rel=1e-12) and small[2].ok
    ok, why = feasible(load_config(SIM1, [torque % "-0.1"]))  # 0.4 N: beyond 0.228 N
    assert not ok
    assert why.startswith("holding the yaw against its external torque at pitch 0 rad "
                          "from 10 s needs 0.4 N of tail thrust; the true tail rotor gives at "
                          "most 0.2284 N"), why


def test_a_rotor_without_any_effectiveness_is_infeasible():
    ok, why = feasible(load_config(SIM1, ["scenario.disturbances.0.fraction=1"]))
    assert not ok and "cannot give" in why and "100% loss" in why


def test_the_true_plant_decides_not_the_model():
    # a weak main rotor in the controller's model alone (the truth unset is the model: set
    # it to the preset's) leaves the scenario feasible
    assert feasible(load_config(SIM1, [*(s.replace("truth.", "plant.") for s in WEAK_MAIN),
                                       "truth.main.a=0.73", "truth.main.b_pos=0.096",
                                       "truth.main.b_neg=-0.204"]))[0]
    assert not feasible(load_config(SIM1, WEAK_MAIN))[0]
    # the true masses set the gravity torque: a heavier tail rotor (A up by 0.0025 kg m)
    # leaves the weak main rotor 0.638 N to give after the loss, and the counterweight does
    # not act at pitch 0 (C sin 0)
    assert feasible(load_config(SIM1, [*WEAK_MAIN, "truth.m_tr=0.216"]))[0]
    assert not feasible(load_config(SIM1, [*WEAK_MAIN, "truth.m_cb=0.05"]))[0]
    # nor does the beam's inertia: no static need changes with it
    scaled = load_config(SIM1, ["truth.pitch_inertia_scale=1.3", "truth.yaw_inertia_scale=0.7"])
    assert needs(scaled) == needs(load_config(SIM1))


def test_thrust_range_finds_the_vertex_of_a_map_that_turns():
    r = RotorMap("main", a=1.0, b_pos=-1.0, b_neg=0.5, full_scale_v=2.0)
    # s - s^2 peaks at s = 0.5 (0.25 N); for s < 0, s - 0.5 s^2 is smallest at the end
    assert thrust_range(r, 2.0) == (-1.5, 0.25)
    assert thrust_range(r, 0.5) == (r.thrust(-0.5), r.thrust(0.5))
    poly = RotorMap("main", kind="polynomial", coeffs=(-1.0, 0.0, 1.0, 0.0), full_scale_v=1.0)
    lo, hi = thrust_range(poly, 1.0)  # -s^3 + s: extremes at s = ±1/sqrt(3)
    assert hi == pytest.approx(2 / (3 * math.sqrt(3)), rel=1e-12) and lo == pytest.approx(-hi)
