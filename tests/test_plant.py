"""The TRMS plant (hil.plant): constants, equilibria, rotor lag and maps, RK4, signs.

Expected values come from shared/reference/trms_model.md (§2 numbers, §3 manual values, §4
feasibility facts), written here as literals: the tests check the code against the
reference, not against itself.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hil import build
from hil.build import load_config
from hil.errors import ConfigError
from hil.plant import NO_DISTURBANCE, Disturbance, RotorMap, TrmsParams, make_rhs, rk4_step

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

# trms_model.md §2 (Feedback 33-220, l_cb = 0.26 m)
J_MR, J_TR = 2.65e-5, 1.6543e-5
T_MR, T_TR = 1.432, 0.3842
# trms_model.md §3 rotor speeds at full input (rad/s), over the ±2.5 V input range
W_MAIN_FULL, W_TAIL_FULL, U_FULL = 282.0, 427.0, 2.5


@pytest.fixture(scope="module")
def preset_params() -> TrmsParams:
    """The realistic default plant, as the config system builds it."""
    return build.plant_params(load_config(CONFIGS / "paper_sim1.yaml"))


@pytest.fixture(scope="module")
def rhs(preset_params):
    return make_rhs(preset_params)


def run(x, u_tail, u_main, dt, steps, f, dist=NO_DISTURBANCE):
    out = [x]
    for _ in range(steps):
        x = rk4_step(x, u_tail, u_main, dt, f, dist)
        out.append(x)
    return np.array(out)


# --- derived constants ------------------------------------------------------------------------

# (name, value in trms_model.md §2, half a unit of its last printed digit)
DERIVED = [("A", 0.09469, 5e-6), ("B", 0.11046, 5e-6), ("C", 0.02054, 5e-6),
           ("D", 0.005093, 5e-7), ("E", 0.04988, 5e-6), ("F", 0.006231, 5e-7),
           ("J_v", 0.05933, 5e-6)]


@pytest.mark.parametrize("name,value,tol", DERIVED)
def test_derived_constants_match_reference(preset_params, name, value, tol):
    assert getattr(preset_params, name) == pytest.approx(value, abs=tol)
    # the dataclass defaults are the same rig
    assert getattr(TrmsParams(), name) == pytest.approx(value, abs=tol)


def test_J_h_is_E_plus_F_level_and_D_plus_F_vertical(preset_params):
    p = preset_params
    assert p.J_h(0.0) == pytest.approx(0.04988 + 0.006231, abs=1e-5)
    assert p.J_h(math.pi / 2) == pytest.approx(0.005093 + 0.006231, abs=1e-5)


# --- rest and equilibrium --------------------------------------------------------------------

def test_rest_pitch_value(preset_params):
    assert math.degrees(preset_params.rest_pitch()) == pytest.approx(-37.5, abs=0.1)


def test_unforced_plant_settles_at_rest_pitch_and_loses_energy(preset_params, rhs):
    """From pitch 0, zero input, rotors still: the beam swings down and settles near the rest
    pitch; with the yaw at rest the pitch energy never grows (viscous friction only)."""
    p = preset_params
    dt, T = 0.01, 250.0
    traj = run((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, dt, int(T / dt), rhs)
    pitch, rate = traj[:, 1], traj[:, 3]
    # The yaw is untouched (no thrust, no reaction torque, no gyroscopic term at rest).
    assert np.max(np.abs(traj[:, 0])) < 1e-12 and np.max(np.abs(traj[:, 2])) < 1e-12
    last = pitch[-int(20 / dt):]
    assert np.degrees(np.max(np.abs(last - p.rest_pitch()))) < 1.0
    assert math.degrees(last.mean()) == pytest.approx(-37.5, abs=0.5)
    # It did swing (a damped oscillation, not an overdamped creep): it went below rest early.
    assert pitch[: int(10 / dt)].min() < p.rest_pitch() - math.radians(20)
    # Energy: E = J_v w^2 / 2 + V(a) with V = -g[(A - B) sin a + C cos a].
    energy = 0.5 * p.J_v * rate**2 - p.g * ((p.A - p.B) * np.sin(pitch) + p.C * np.cos(pitch))
    assert np.all(np.diff(energy) <= 1e-12)
    # ... and dE/dt = -f_v w^2 (the friction power), checked on the integral.
    lost = energy[0] - energy[-1]
    friction = p.f_v * np.trapezoid(rate**2, dx=dt)
    assert lost == pytest.approx(friction, rel=1e-3)


def test_main_thrust_holding_pitch_zero(preset_params, rhs):
    """Holding the beam level takes F_v l_m = g (B - A): 0.645 N, 78 % of the main rotor's
    thrust at full input (trms_model.md §4)."""
    p = preset_params
    needed = p.g * (p.B - p.A) / p.l_m
    assert needed == pytest.approx(0.645, abs=1e-3)
    assert needed / p.main.thrust(p.input_limit_v) == pytest.approx(0.78, abs=0.01)

    def pitch_accel(u):  # rotor settled at u, input u: no lag, no reaction torque
        return rhs((0.0, 0.0, 0.0, 0.0, 0.0, u), 0.0, u, NO_DISTURBANCE)[3]

    lo, hi = 0.0, p.input_limit_v
    assert pitch_accel(lo) < 0 < pitch_accel(hi)
    for _ in range(60):  # bisection for the hover voltage
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if pitch_accel(mid) < 0 else (lo, mid)
    u_hover = 0.5 * (lo + hi)
    assert p.main.thrust(u_hover) == pytest.approx(needed, rel=1e-9)
    # Held there, the beam stays level.
    traj = run((0.0, 0.0, 0.0, 0.0, 0.0, u_hover), 0.0, u_hover, 0.01, 500, rhs)
    assert np.max(np.abs(traj[:, 1])) < 1e-9


# --- rotor lag -------------------------------------------------------------------------------

@pytest.mark.parametrize("which,T", [("tail", T_TR), ("main", T_MR)])
def test_rotor_lag_reaches_63_percent_in_T(preset_params, rhs, which, T):
    assert getattr(preset_params, which).time_constant_s == pytest.approx(T)
    step = 1.7
    n = 1000
    dt = T / n
    x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    u = (step, 0.0) if which == "tail" else (0.0, step)
    for _ in range(n):
        x = rk4_step(x, u[0], u[1], dt, rhs)
    lagged = x[4] if which == "tail" else x[5]
    assert lagged / step == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)


# --- RK4 order -------------------------------------------------------------------------------

def test_rk4_converges_at_fourth_order(rhs):
    """Global error on a nonlinear trajectory (swinging beam, yawing, rotors spinning up, all
    coupling terms active) falls 16-fold when dt halves. Inputs keep both rotor voltages
    positive so the thrust maps stay smooth (the split quadratic has a kink in F'' at 0)."""
    x0 = (math.radians(60), math.radians(-30), 0.8, -0.5, 0.5, 1.0)
    T = 2.0

    def final(h):
        return np.array(run(x0, 1.5, 2.2, h, int(round(T / h)), rhs)[-1])

    ref = final(T / 3200)
    errs = [np.max(np.abs(final(T / n) - ref)) for n in (50, 100, 200)]
    assert errs[-1] > 1e-12  # not at round-off: the ratios below mean something
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    for r in ratios:
        assert 13.0 < r < 19.0, ratios
    # substeps split the tick into equal RK4 steps
    x_sub = rk4_step(x0, 1.5, 2.2, 0.04, rhs, substeps=4)
    x_seq = run(x0, 1.5, 2.2, 0.01, 4, rhs)[-1]
    assert np.allclose(x_sub, x_seq, rtol=0, atol=1e-15)


# --- signs -----------------------------------------------------------------------------------

def test_positive_tail_thrust_gives_positive_yaw_acceleration(preset_params, rhs):
    for u in (0.3, 1.0, 2.5):
        assert preset_params.tail.thrust(u) > 0
        # rotor settled (U = u): no reaction torque; pitch 0, at rest
        d = rhs((0.0, 0.0, 0.0, 0.0, u, 0.0), u, 0.0, NO_DISTURBANCE)
        assert d[2] > 0
        expected = preset_params.tail.thrust(u) * preset_params.l_t / preset_params.J_h(0.0)
        assert d[2] == pytest.approx(expected, rel=1e-12)
        # and the opposite sign reverses it
        assert rhs((0.0, 0.0, 0.0, 0.0, -u, 0.0), -u, 0.0, NO_DISTURBANCE)[2] < 0


def test_positive_main_thrust_raises_pitch(preset_params, rhs):
    p = preset_params
    for pitch in (-0.6, 0.0, 0.4):
        base = rhs((0.0, pitch, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, NO_DISTURBANCE)[3]
        for u in (0.5, 2.0):
            d = rhs((0.0, pitch, 0.0, 0.0, 0.0, u), 0.0, u, NO_DISTURBANCE)[3]
            assert d - base == pytest.approx(p.main.thrust(u) * p.l_m / p.J_v, rel=1e-9)
            assert d > base


def test_loss_of_effectiveness_and_external_torque(preset_params, rhs):
    p = preset_params
    x = (0.0, 0.0, 0.0, 0.0, 1.0, 2.0)
    healthy = rhs(x, 1.0, 2.0, NO_DISTURBANCE)
    hurt = rhs(x, 1.0, 2.0, Disturbance(effectiveness_main=0.5, effectiveness_tail=0.8))
    assert healthy[3] - hurt[3] == pytest.approx(0.5 * p.main.thrust(2.0) * p.l_m / p.J_v)
    assert healthy[2] - hurt[2] == pytest.approx(0.2 * p.tail.thrust(1.0) * p.l_t / p.J_h(0))
    loaded = rhs(x, 1.0, 2.0, Disturbance(torque_pitch_nm=-0.015, torque_yaw_nm=0.01))
    assert loaded[3] - healthy[3] == pytest.approx(-0.015 / p.J_v)
    assert loaded[2] - healthy[2] == pytest.approx(0.01 / p.J_h(0))


# --- inertia scales: the beam's inertia apart from its masses ---------------------------------

def test_inertia_scales_change_the_inertias_and_not_the_gravity(preset_params):
    p = preset_params
    q = replace(p, yaw_inertia_scale=1.3, pitch_inertia_scale=0.75)
    for name, scale in (("D", 1.3), ("E", 1.3), ("F", 1.3), ("J_v", 0.75)):
        assert getattr(q, name) == pytest.approx(scale * getattr(p, name), rel=1e-15)
    for a in (-0.6, 0.0, 0.4, math.pi / 2):
        assert q.J_h(a) == pytest.approx(1.3 * p.J_h(a), rel=1e-15)
    assert (q.A, q.B, q.C) == (p.A, p.B, p.C)
    assert q.rest_pitch() == p.rest_pitch()
    assert q.K_cent == p.K_cent  # the paper's A + B + C: no inertia
    lag_p, lag_q = (replace(r, centrifugal_term="lagrangian") for r in (p, q))
    assert lag_q.K_cent == pytest.approx(1.3 * lag_p.K_cent, rel=1e-14)  # E - D = ½ dJ_h/dα


def test_inertia_scales_slow_the_beam_and_keep_its_rest(preset_params):
    p = preset_params
    q = replace(p, yaw_inertia_scale=1.3, pitch_inertia_scale=0.75)
    fp, fq = make_rhs(p), make_rhs(q)
    rest = (0.0, p.rest_pitch(), 0.0, 0.0, 0.0, 0.0)
    assert fq(rest, 0.0, 0.0, NO_DISTURBANCE)[3] == pytest.approx(0.0, abs=1e-15)
    # away from rest: the pitch torques (thrust, friction, gravity, the paper's centrifugal
    # term) are the same, so the acceleration is 1/scale; on yaw all torques are the same
    # but the beam's own gyroscopic one, -w_h w_v 2 (D - E) s c, which scales with J_h
    x = (0.2, -0.3, 0.4, -0.25, 1.1, 1.7)
    dp, dq = fp(x, 1.5, 2.0, NO_DISTURBANCE), fq(x, 1.5, 2.0, NO_DISTURBANCE)
    assert dq[3] == pytest.approx(dp[3] / 0.75, rel=1e-13)
    s, c = math.sin(x[1]), math.cos(x[1])
    gyro = -x[2] * x[3] * 2.0 * (p.D - p.E) * s * c
    assert dq[2] * q.J_h(x[1]) - dp[2] * p.J_h(x[1]) == pytest.approx(0.3 * gyro, rel=1e-12)
    assert gyro != 0.0
    assert dq[:2] == dp[:2] and dq[4:] == dp[4:]
    # a small swing about the same rest (0.02 rad) has the linearised beam's quarter period
    # with J = scale J_v: gravity's stiffness k and the friction's decay sigma unchanged
    a = p.rest_pitch()
    k = p.g * ((p.A - p.B) * math.sin(a) + p.C * math.cos(a))
    for scale in (0.75, 1.0, 1.3):
        xs = run((0.0, a + 0.02, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.001, 3000,
                 make_rhs(replace(p, pitch_inertia_scale=scale)))
        e = xs[:, 1] - a
        n = int(np.flatnonzero(e <= 0.0)[0])
        crossing = 0.001 * (n - 1 + e[n - 1] / (e[n - 1] - e[n]))  # the first time at rest
        J = scale * p.J_v
        sigma = p.f_v / (2.0 * J)
        w = math.sqrt(k / J - sigma * sigma)
        assert crossing == pytest.approx((math.pi - math.atan(w / sigma)) / w, rel=1e-4)


def test_inertia_scales_from_the_config_default_one_and_refuse_zero():
    cfg = load_config(CONFIGS / "paper_sim1.yaml",
                      ["truth.yaw_inertia_scale=1.2", "truth.pitch_inertia_scale=0.8"])
    nominal, true = build.plant_params(cfg), build.truth_params(cfg)
    assert (nominal.yaw_inertia_scale, nominal.pitch_inertia_scale) == (1.0, 1.0)
    assert (true.yaw_inertia_scale, true.pitch_inertia_scale) == (1.2, 0.8)
    assert true.J_v == pytest.approx(0.8 * nominal.J_v, rel=1e-15)
    assert true.J_h(0.1) == pytest.approx(1.2 * nominal.J_h(0.1), rel=1e-15)
    assert nominal.J_v == TrmsParams().J_v  # the default 1.0 is the masses' inertia exactly
    for key in ("plant.yaw_inertia_scale", "truth.pitch_inertia_scale"):
        with pytest.raises(ConfigError, match=re.escape(key)):
            load_config(CONFIGS / "paper_sim1.yaml", [f"{key}=0"])


# --- reaction torques (eq. 69's last terms, the d1 of eq. 76) --------------------------------

@pytest.mark.parametrize("pitch_deg", [-37.5, -10.0, 0.0, 25.0])
def test_main_step_reaction_torque_on_yaw(preset_params, rhs, pitch_deg):
    """A step U_main = dU with the main rotor at rest: the yaw acceleration is
    (J_mr / T_mr) (dP_v1/du) dU cos(pitch) / J_h(pitch), proportional to dU and cos(pitch)."""
    p = preset_params
    a = math.radians(pitch_deg)
    dPdu = W_MAIN_FULL / U_FULL
    for dU in (0.5, 1.0, 2.5, -1.2):
        d = rhs((0.0, a, 0.0, 0.0, 0.0, 0.0), 0.0, dU, NO_DISTURBANCE)
        expected = J_MR / T_MR * dPdu * dU * math.cos(a) / p.J_h(a)
        assert d[2] == pytest.approx(expected, rel=1e-9)
    # the pitch axis does not see the main rotor's reaction
    assert rhs((0.0, a, 0.0, 0.0, 0.0, 0.0), 0.0, 1.0, NO_DISTURBANCE)[3] == pytest.approx(
        rhs((0.0, a, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, NO_DISTURBANCE)[3], rel=1e-12)


def test_tail_step_reaction_torque_on_pitch(preset_params, rhs):
    p = preset_params
    a = -0.3
    base = rhs((0.0, a, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, NO_DISTURBANCE)[3]
    for dU in (0.5, 2.0, -2.5):
        d = rhs((0.0, a, 0.0, 0.0, 0.0, 0.0), dU, 0.0, NO_DISTURBANCE)[3]
        expected = J_TR / T_TR * (W_TAIL_FULL / U_FULL) * dU / p.J_v
        assert d - base == pytest.approx(expected, rel=1e-9)


def test_reaction_torque_vanishes_once_rotor_settles(preset_params, rhs):
    """The reaction is proportional to U - u: with the rotor settled (u = U) it is gone."""
    p = preset_params
    x = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    d = rhs(x, 0.0, 1.0, NO_DISTURBANCE)
    assert d[2] == pytest.approx(0.0, abs=1e-15)
    assert rhs(x, 0.0, 2.0, NO_DISTURBANCE)[2] == pytest.approx(
        J_MR / T_MR * (W_MAIN_FULL / U_FULL) * 1.0 / p.J_h(0.0), rel=1e-9)


# --- rotor maps ------------------------------------------------------------------------------

# trms_model.md §3: the manual's polynomials at u = ±1 (normalised), i.e. ±2.5 V here
MANUAL_F = {("main", +1): 0.826, ("main", -1): -0.526, ("tail", +1): 0.232, ("tail", -1): -0.985}


@pytest.mark.parametrize("which,sign", list(MANUAL_F))
def test_rotor_maps_hit_manual_values_at_full_input(preset_params, which, sign):
    r = getattr(preset_params, which)
    assert r.thrust(sign * U_FULL) == pytest.approx(MANUAL_F[(which, sign)], abs=5e-4)
    assert r.thrust(0.0) == 0.0


def test_paper_authority_doubles_main_thrust_only():
    real = build.plant_params(load_config(CONFIGS / "paper_sim1.yaml"))
    auth = build.plant_params(load_config(CONFIGS / "paper_sim1_loe50.yaml"))
    for u in (-2.5, -1.0, 0.7, 2.5):
        assert auth.main.thrust(u) == pytest.approx(2.0 * real.main.thrust(u))
        assert auth.tail.thrust(u) == pytest.approx(real.tail.thrust(u))


@pytest.mark.parametrize("which", ["tail", "main"])
def test_preset_maps_are_monotone_with_slope_bounded_away_from_zero(preset_params, which):
    r = getattr(preset_params, which)
    u = np.linspace(-2.5, 2.5, 5001)
    F = np.array([r.thrust(v) for v in u])
    slope = np.diff(F) / np.diff(u)
    assert slope.min() >= 0.01  # plant.rotor_slope_min_n_per_v of the preset
    assert r.first_slope_below(0.01, 2.5) is None


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.1, 2.0), b_pos=st.floats(-0.3, 0.3), b_neg=st.floats(-0.3, 0.6),
       fs=st.floats(1.0, 10.0), scale=st.floats(0.5, 3.0), u=st.floats(-1.0, 1.0))
def test_thrust_slope_is_the_derivative_of_thrust(a, b_pos, b_neg, fs, scale, u):
    """The controller inverts thrust_slope (J1, eq. 80): it must be dF/du."""
    u = u * fs
    for r in (RotorMap("t", a=a, b_pos=b_pos, b_neg=b_neg, full_scale_v=fs, thrust_scale=scale),
              RotorMap("t", kind="polynomial", coeffs=(b_neg, b_pos, a, 0.1), full_scale_v=fs,
                       thrust_scale=scale)):
        h = 1e-6 * fs
        fd = (r.thrust(u + h) - r.thrust(u - h)) / (2 * h)
        assert r.thrust_slope(u) == pytest.approx(fd, rel=1e-5, abs=1e-7)


# --- the manual's tail polynomial is refused ---------------------------------------------------

P_H1 = [2020, -194.69, -4283.15, 262.27, 3796.83, 0]
P_H2 = [-3e-14, -1.595e-11, 2.5121766e-7, -1.8087473021e-4, 0.08010909850208, 0]
KBAL = 5 / (2.895 * 2048)


def manual_tail_thrust() -> np.poly1d:
    """F_h(s) = kbal P_h2(P_h1(s)) as one polynomial in the normalised input s."""
    return KBAL * np.polyval(np.poly1d(P_H2), np.poly1d(P_H1))


def test_composed_manual_polynomial_reproduces_manual_values():
    F = manual_tail_thrust()
    assert F(1.0) == pytest.approx(0.232, abs=5e-4)
    assert F(-1.0) == pytest.approx(-0.985, abs=5e-4)
    assert F.deriv()(np.linspace(-1, 1, 201)).min() < 0  # not monotone (trms_model.md §3)


def test_manual_tail_polynomial_is_refused_naming_rotor_and_input(tmp_path):
    F = manual_tail_thrust()
    scenario = yaml.safe_load((CONFIGS / "paper_sim1.yaml").read_text())
    scenario["plant"]["tail"] = {"kind": "polynomial", "coeffs": [float(c) for c in F.coeffs],
                                 "full_scale_v": 2.5}
    path = tmp_path / "manual_tail.yaml"
    path.write_text(yaml.safe_dump(scenario))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    assert err.key == "plant.tail"
    m = re.search(r"u = (-?\d+\.\d+) V", err.message)
    assert m, err.message
    u_bad = float(m.group(1))
    # Independently: the first input (V) in [-2.5, 2.5] where dF/du < 0.01 N/V.
    u = np.linspace(-2.5, 2.5, 20001)
    slope = F.deriv()(u / 2.5) / 2.5
    u_first = u[np.argmax(slope < 0.01)]
    assert u_bad == pytest.approx(u_first, abs=0.01)
    assert slope[u < u_first].min() >= 0.01  # and the map is fine below that input
