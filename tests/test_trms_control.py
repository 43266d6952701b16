"""The TRMS instance of the controller (hil.trms_control): its nominal model is eq. 69 without
the reaction torques of eq. 76, and the corrected signs of eq. 77."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hil import build
from hil.build import load_config
from hil.plant import NO_DISTURBANCE, make_rhs
from hil.trms_control import TrmsGains, build_trms_controller, nominal_beam_accel, trms_steps

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def p():
    return build.plant_params(load_config(CONFIGS / "paper_sim1.yaml"))


def _states(n=200, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.normal(0, 1.0), rng.normal(0, 1.0),
               rng.uniform(-2.5, 2.5), rng.uniform(-2.5, 2.5))


def test_nominal_model_is_eq69_without_reaction_torques(p):
    """With the rotors settled (U = u) the reaction torques vanish and the plant's beam
    accelerations are exactly f1 + g1 rho1 (eqs. 72-75, with the yaw rate squared of eq. 69
    in the pitch centrifugal term)."""
    rhs = make_rhs(p)
    nominal = nominal_beam_accel(p)
    for x in _states():
        d = rhs(x, x[4], x[5], NO_DISTURBANCE)
        assert nominal(x) == pytest.approx((d[2], d[3]), rel=1e-12, abs=1e-12)


def test_the_difference_is_eq76s_d1(p):
    """With U != u, plant minus nominal is d1 of eq. 76: (J_mr/T_mr)(U_v - u_vv) P_v1'
    cos(pitch) / J_h on yaw and (J_tr/T_tr)(U_h - u_hh) P_h1' / J_v on pitch."""
    rhs = make_rhs(p)
    nominal = nominal_beam_accel(p)
    rng = np.random.default_rng(4)
    for x in _states(50):
        U = rng.uniform(-2.5, 2.5, 2)
        d = rhs(x, U[0], U[1], NO_DISTURBANCE)
        n = nominal(x)
        d1_yaw = (2.65e-5 / 1.432 * (U[1] - x[5]) * (282.0 / 2.5) * math.cos(x[1])
                  / p.J_h(x[1]))
        d1_pitch = 1.6543e-5 / 0.3842 * (U[0] - x[4]) * (427.0 / 2.5) / p.J_v
        assert d[2] - n[0] == pytest.approx(d1_yaw, rel=1e-9, abs=1e-12)
        assert d[3] - n[1] == pytest.approx(d1_pitch, rel=1e-9, abs=1e-12)


def test_step3_model_is_the_thrust_rate_along_the_rotor_lag(p):
    """Step 3's coordinate is rho1(x3); its model J1 f2 + J1 g2 u must be d rho1 / dt along
    the plant's lag u' = (U - u)/T (eq. 80)."""
    rhs = make_rhs(p)
    s3 = trms_steps(p, TrmsGains())[2]
    rng = np.random.default_rng(5)
    for x in _states(50):
        U = tuple(rng.uniform(-2.5, 2.5, 2))
        d = rhs(x, U[0], U[1], NO_DISTURBANCE)
        h = 1e-6
        xp = list(x)
        xp[4] += h * d[4]
        xp[5] += h * d[5]
        xm = list(x)
        xm[4] -= h * d[4]
        xm[5] -= h * d[5]
        rate = [(a - b) / (2 * h) for a, b in zip(s3.y(xp), s3.y(xm))]
        f, g = s3.f(0.0, x, U, p), s3.g(0.0, x, U, p)
        model = [f[0] + g[0] * U[0], f[1] + g[1] * U[1]]
        assert model == pytest.approx(rate, rel=1e-5, abs=1e-8)


def test_first_virtual_control_has_the_corrected_sign(p):
    """Eq. 77 prints v1 = x1d' - A1 z1; with z1 = x1d - x1 only + A1 z1 asks the beam to
    move towards the reference."""
    gains = TrmsGains()
    ctl = build_trms_controller(p, gains, 1e-3)
    st_ = ctl.initial_state()
    x = (0.0, 0.0, 0.0, 0.0, 1.9, 2.0)
    ctl.step(st_, 0.0, x, (0.2, -0.1), (0.0, 0.0), (0.0, 0.0))
    assert st_.v[0] == pytest.approx([gains.A1[0] * 0.2, gains.A1[1] * -0.1])


def test_ablation_switches_remove_observer_and_integrator(p):
    on = trms_steps(p, TrmsGains(), observer=True, integrator=True)
    off = trms_steps(p, TrmsGains(), observer=False, integrator=False)
    assert [s.mu for s in on] == [None, 20.0, None]
    assert [s.Lambda for s in on] == [None, (1.0, 1.0), None]
    assert [s.mu for s in off] == [None, None, None]
    assert [s.Lambda for s in off] == [None, None, None]
