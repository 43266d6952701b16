"""Scenario inputs: reference trajectories (hil.references) and disturbance schedules
(hil.disturbances), and how the config builds them (hil.build)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil import build
from hil.build import load_config
from hil.disturbances import ExternalTorque, LossOfEffectiveness, Schedule
from hil.plant import NO_DISTURBANCE, Disturbance
from hil.references import AxisSine, Constant, Sinusoid, Steps

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


# --- references -----------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(amp_y=st.floats(-2, 2), per_y=st.floats(0.5, 200), off_y=st.floats(-1, 1),
       ph_y=st.floats(-4, 4), amp_p=st.floats(-1, 1), per_p=st.floats(0.5, 200),
       off_p=st.floats(-1, 1), ph_p=st.floats(-4, 4), t=st.floats(0, 120))
def test_sinusoid_derivative_is_exact(amp_y, per_y, off_y, ph_y, amp_p, per_p, off_p, ph_p, t):
    """Assumption 3 needs x_d and its derivative: compare with a central difference
    (error O(h^2 w^3 A), far below the tolerance for h = 1e-5 s)."""
    ref = Sinusoid(AxisSine(amp_y, per_y, off_y, ph_y), AxisSine(amp_p, per_p, off_p, ph_p))
    h = 1e-5
    y0, p0, yd, pd = ref.at(t)
    yp, pp, _, _ = ref.at(t + h)
    ym, pm, _, _ = ref.at(t - h)
    assert yd == pytest.approx((yp - ym) / (2 * h), rel=1e-6, abs=1e-7)
    assert pd == pytest.approx((pp - pm) / (2 * h), rel=1e-6, abs=1e-7)
    assert y0 == pytest.approx(off_y + amp_y * math.sin(2 * math.pi * t / per_y + ph_y))
    assert p0 == pytest.approx(off_p + amp_p * math.sin(2 * math.pi * t / per_p + ph_p))


def test_sinusoid_of_paper_sim2():
    ref = build.reference(load_config(CONFIGS / "paper_sim2.yaml"))
    assert ref.at(0.0) == pytest.approx((0.0, 0.0, 0.5 * 2 * math.pi / 20, 0.15 * 2 * math.pi / 20))
    y, p, yd, pd = ref.at(5.0)  # a quarter period: at the peak, not moving
    assert (y, p) == pytest.approx((0.5, 0.15))
    assert (yd, pd) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_constant_reference_in_degrees_from_config():
    cfg = load_config(CONFIGS / "paper_sim1.yaml",
                      ["scenario.reference={kind: constant, yaw_deg: 30, pitch_deg: -10}"])
    ref = build.reference(cfg)
    assert isinstance(ref, Constant)
    for t in (0.0, 3.0, 100.0):
        assert ref.at(t) == pytest.approx((math.radians(30), math.radians(-10), 0.0, 0.0))


def test_steps_hold_and_switch_at_their_times():
    ref = Steps(((0.0, 0.1, -0.1), (10.0, 0.4, 0.0), (25.0, -0.2, 0.05)))
    assert ref.at(-1.0) == (0.1, -0.1, 0.0, 0.0)  # before the first time, the first value
    assert ref.at(0.0) == (0.1, -0.1, 0.0, 0.0)
    assert ref.at(9.999999) == (0.1, -0.1, 0.0, 0.0)
    assert ref.at(10.0) == (0.4, 0.0, 0.0, 0.0)  # switches exactly at t_i
    assert ref.at(24.9) == (0.4, 0.0, 0.0, 0.0)
    assert ref.at(25.0) == (-0.2, 0.05, 0.0, 0.0)
    assert ref.at(1e6) == (-0.2, 0.05, 0.0, 0.0)


def test_steps_from_config_are_in_degrees_and_first_value_holds_before_start():
    cfg = load_config(CONFIGS / "paper_sim1.yaml", [
        "scenario.reference={kind: steps, points: [[2, 10, -5], [8, -20, 4]]}"])
    ref = build.reference(cfg)
    assert ref.at(0.0) == pytest.approx((math.radians(10), math.radians(-5), 0.0, 0.0))
    assert ref.at(8.0) == pytest.approx((math.radians(-20), math.radians(4), 0.0, 0.0))


# --- disturbance schedules ------------------------------------------------------------------

def test_schedule_switches_at_from_s():
    s = Schedule((LossOfEffectiveness("main", 30.0, 0.15),))
    assert s.active(0.0) == NO_DISTURBANCE
    assert s.active(math.nextafter(30.0, 0.0)) == NO_DISTURBANCE
    assert s.active(30.0).effectiveness_main == pytest.approx(0.85)
    assert s.active(30.0).effectiveness_tail == 1.0
    assert s.active(59.999) == s.active(30.0)


def test_schedule_combines_events():
    s = Schedule((
        ExternalTorque("pitch", 20.0, -0.01),
        LossOfEffectiveness("main", 10.0, 0.2),
        LossOfEffectiveness("main", 30.0, 0.5),
        ExternalTorque("pitch", 40.0, -0.005),
        ExternalTorque("yaw", 40.0, 0.002),
        LossOfEffectiveness("tail", 40.0, 0.1),
    ))
    assert s.active(5.0) == NO_DISTURBANCE
    assert s.active(10.0) == Disturbance(1.0, 0.8, 0.0, 0.0)
    assert s.active(20.0) == Disturbance(1.0, 0.8, 0.0, -0.01)
    d = s.active(30.0)  # two losses on one rotor compound: (1 - 0.2)(1 - 0.5)
    assert d.effectiveness_main == pytest.approx(0.4)
    d = s.active(45.0)  # torques on one axis add
    assert d.torque_pitch_nm == pytest.approx(-0.015)
    assert d.torque_yaw_nm == pytest.approx(0.002)
    assert d.effectiveness_tail == pytest.approx(0.9)
    assert d.effectiveness_main == pytest.approx(0.4)


def _brute_force(events, t):
    eff = {"tail": 1.0, "main": 1.0}
    torque = {"yaw": 0.0, "pitch": 0.0}
    for e in events:
        if t >= e.from_s:
            if isinstance(e, LossOfEffectiveness):
                eff[e.rotor] *= 1.0 - e.fraction
            else:
                torque[e.axis] += e.torque_nm
    return eff["tail"], eff["main"], torque["yaw"], torque["pitch"]


_event = st.one_of(
    st.builds(LossOfEffectiveness, st.sampled_from(["tail", "main"]),
              st.floats(0, 60).map(lambda v: round(v, 1)), st.floats(0, 1)),
    st.builds(ExternalTorque, st.sampled_from(["yaw", "pitch"]),
              st.floats(0, 60).map(lambda v: round(v, 1)), st.floats(-0.05, 0.05)),
)


@settings(max_examples=150, deadline=None)
@given(events=st.lists(_event, max_size=6),
       times=st.lists(st.floats(-1, 70).map(lambda v: round(v, 1)), min_size=1, max_size=40))
def test_schedule_matches_brute_force_in_any_query_order(events, times):
    """The O(1) cache between switch times must give the same answer as recomputing, also
    when queried out of order (replay, tests) and exactly at switch times."""
    s = Schedule(tuple(events))
    for t in times:
        d = s.active(t)
        want = _brute_force(events, t)
        got = (d.effectiveness_tail, d.effectiveness_main, d.torque_yaw_nm, d.torque_pitch_nm)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_schedule_from_config():
    cfg = load_config(CONFIGS / "paper_exp1.yaml")
    s = build.schedule(cfg)
    assert s.active(29.999) == NO_DISTURBANCE
    assert s.active(30.0).torque_pitch_nm == pytest.approx(-0.015)
    cfg = load_config(CONFIGS / "paper_sim1.yaml", ["scenario.disturbances.0.fraction=0.2"])
    assert build.schedule(cfg).active(30.0).effectiveness_main == pytest.approx(0.8)
