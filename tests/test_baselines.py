"""The baselines (``hil.baselines``: pid, lqr) on the plant: the closed loop regulates and
tracks, the parts of each law do what they are there for (the derivative on the measurement,
the anti-windup, the feed-forward; the LQR's design numerics), the tick split into output and
update is the tick, and a recording of a run replays bit for bit.

The figures in the docstrings were measured with the gains of each kind's design rule
(``hil.baselines.pid.pole_placement_gains``, ``hil.baselines.lqr``), the defaults of
``controller.pid`` / ``controller.lqr``; every bound sits between the measured value and what
a broken law (a sign error, a missing term) gives, also measured and stated.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hil import build
from hil.baselines.pid import (
    PidController,
    PidGains,
    hold_thrust,
    hold_voltage,
    pole_placement_gains,
)
from hil.build import load_config
from hil.cli import main
from hil.errors import RunError
from hil.plant import RotorMap, TrmsParams
from hil.report import RunMetrics
from hil.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")
SIM2 = str(ROOT / "configs" / "paper_sim2.yaml")

PID = ["controller.kind=pid"]


def _report(cfg, windows):
    """``hil simulate``'s report of ``cfg`` over ``windows``, with ``failed``."""
    m = RunMetrics(cfg["scenario.rate_hz"], list(windows), cfg["plant.input_limit_v"])
    failed = None
    try:
        simulate(cfg, None, m)
    except RunError as exc:
        failed = str(exc)
    rep = m.report(cfg.name)
    rep["failed"] = failed
    return rep


def _trace(cfg, every=1):
    """Per tick (every ``every``-th): time, the true state, the controller's requested input
    and its record, from ``hil simulate`` of ``cfg``."""
    rows = []

    def on_tick(k, pipe, counts, mv_eff, plant):
        if k % every == 0:
            st = pipe.ctl_state
            rows.append((k * cfg.sample_time_s, tuple(plant.x), list(st.u_requested),
                         [list(r) for r in st.z], [list(r) for r in st.v],
                         list(st.xi[1]), tuple(pipe.ref)))

    simulate(cfg, on_tick)
    return rows


def _yaml(tmp_path, name, text):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return str(path)


# --- pid ---------------------------------------------------------------------------------------

def test_pid_regulates_paper_sim1():
    """paper_sim1 (60 s, the 15 % loss at 30 s) runs to the end; over [50, 60) the max |e|
    was 0.088 deg on yaw (one encoder count) and 1.41 deg on pitch (the slow recovery from
    the loss: the pitch loop's modes decay at sigma = 0.2 1/s, the most a PID gets on it).
    Without the derivative term the pitch was 5.9 deg, without the integral 6.6 deg (the
    loss's offset); a sign error leaves the soft limits."""
    rep = _report(load_config(SIM1, PID), [(0.0, 1.0), (50.0, 60.0)])
    assert rep["failed"] is None and rep["ticks"] == 60000
    start, end = rep["windows"]
    assert start["yaw"]["max_abs_err_deg"] > 59.0      # it started 60 deg away
    assert end["yaw"]["max_abs_err_deg"] < 0.3
    assert end["pitch"]["max_abs_err_deg"] < 2.5


def test_pid_tracks_paper_sim2():
    """paper_sim2's sinusoids (60 s): RMSE over [20, 60) 3.21 deg on yaw (of 28.6 deg
    amplitude) and 2.49 deg on pitch (of 8.6 deg). Without the feed-forward the pitch RMSE
    was 7.2 deg, without the derivative 7.2 deg."""
    rep = _report(load_config(SIM2, PID), [(20.0, 60.0)])
    assert rep["failed"] is None and rep["ticks"] == 60000
    w = rep["windows"][0]
    assert w["yaw"]["rmse_deg"] < 4.5
    assert w["pitch"]["rmse_deg"] < 3.5


def test_pid_feedforward_holds_the_reference_pitch():
    """The feed-forward is the voltage whose thrust holds the reference pitch on the model
    (exactly, through the closed-form inverse), and in the loop it is what holds the beam:
    with no integral action (``ki = 0``) the pitch settles at the reference with it (measured
    0.00 deg over [25, 30)) and sags towards the rest pitch (-37.5 deg) without it."""
    p = build.plant_params(load_config(SIM1))
    for pitch in (0.0, math.radians(10.0), math.radians(-20.0)):
        u = hold_voltage(p)(pitch)
        assert abs(u) < p.input_limit_v
        assert p.main.thrust(u) == pytest.approx(hold_thrust(p, pitch), rel=1e-13)
        net = p.main.thrust(u) * p.l_m + p.g * ((p.A - p.B) * math.cos(pitch)
                                                  - p.C * math.sin(pitch))
        assert abs(net) < 1e-14
    assert hold_voltage(p)(math.radians(60.0)) == p.input_limit_v   # out of reach: the limit
    sets = [*PID, "controller.pid.ki=[0, 0]", "scenario.disturbances=[]",
            "scenario.duration_s=30"]
    held = _report(load_config(SIM1, sets), [(25.0, 30.0)])["windows"][0]["pitch"]
    sags = _report(load_config(SIM1, [*sets, "controller.pid.feedforward=false"]),
                   [(25.0, 30.0)])["windows"][0]["pitch"]
    assert held["max_abs_err_deg"] < 0.5
    assert sags["max_abs_err_deg"] > 10.0


def test_polynomial_maps_are_inverted_by_bisection():
    """A polynomial main rotor map (monotone on the input range) is inverted to the
    resolution of a double; beyond its range the hold saturates at the limit."""
    main = RotorMap("main", kind="polynomial", coeffs=(0.05, 0.1, 0.65, 0.0),
                    full_scale_v=2.5, time_constant_s=1.4)
    p = TrmsParams(main=main, tail=RotorMap("tail", a=0.4, b_pos=-0.168, b_neg=0.585))
    hold = hold_voltage(p)
    for pitch in (0.0, 0.1, -0.3):
        u = hold(pitch)
        assert -p.input_limit_v < u < p.input_limit_v
        assert main.thrust(u) == pytest.approx(hold_thrust(p, pitch), rel=1e-12, abs=1e-15)
    assert hold(1.2) == p.input_limit_v and hold(-1.5) == -p.input_limit_v


def test_pid_derivative_acts_on_the_measurement_no_kick_at_a_reference_step(tmp_path):
    """A 10 deg step of the pitch reference at 5 s: the command moves by what the
    proportional gain and the feed-forward's new hold give (kp = 0 on pitch by the design
    rule: only the hold's 0.379 V), to within the tick-to-tick motion before the step
    (3e-5 V), and by no more on the ticks after it (2e-4 V). A derivative on the error (the
    same filter and kd, over the same run's error) jumps by 23 V at that tick."""
    text = ("plant: {preset: feedback-33-220}\n"
            "scenario:\n  duration_s: 6\n  initial: {yaw_deg: 0, pitch_deg: 0, u_main_v: 2.0}\n"
            "  reference: {kind: steps, points: [[0, 0, 0], [5, 0, 10]]}\n"
            "controller: {kind: pid}\n")
    cfg = load_config(_yaml(tmp_path, "step", text))
    rows = _trace(cfg)
    k = next(i for i, r in enumerate(rows) if r[0] >= 5.0)
    gains = PidGains.from_section(cfg["controller.pid"])
    du = [abs(rows[i][2][1] - rows[i - 1][2][1]) for i in range(k - 200, k + 200)]
    steady = max(du[:199])                       # tick-to-tick motion before the step
    p = build.plant_params(cfg)
    jump_ff = hold_voltage(p)(math.radians(10.0)) - hold_voltage(p)(0.0)
    expected = gains.kp[1] * math.radians(10.0) + jump_ff
    assert abs(du[200] - expected) < 10 * steady + 1e-4
    assert max(du[201:]) < 10 * steady + 1e-3    # and no kick on the ticks after it
    # The derivative on the error, over the same error sequence.
    Ts, tau = cfg.sample_time_s, gains.derivative_filter_s[1]
    a = math.exp(-Ts / tau)
    e = [r[3][0][1] for r in rows]
    d, d_err = 0.0, []
    for i in range(1, len(e)):
        d = a * d + (1 - a) * (e[i] - e[i - 1]) / Ts
        d_err.append(gains.kd[1] * d)
    kick = abs(d_err[k - 1] - d_err[k - 2])
    assert kick > 10.0 and kick > 30 * du[200]


def test_pid_anti_windup_limits_the_overshoot_after_a_long_saturation(tmp_path):
    """A pitch reference of 40 deg for 20 s (out of reach: the main rotor saturates, the beam
    holds about 13 deg), then back to 0. With back-calculation (the default tracking time) the
    integral term held 0.53 V at the return and the beam was within 6.2 deg of the reference
    over [30, 40); without (tracking_s 1e6 s) the term wound up to 2.24 V and kept the beam
    at the saturated pitch, 12.9 deg and more, for the whole window."""
    text = ("plant: {preset: feedback-33-220}\n"
            "scenario:\n  duration_s: 40\n"
            "  initial: {yaw_deg: 0, pitch_deg: 0, u_main_v: 2.0}\n"
            "  reference: {kind: steps, points: [[0, 0, 0], [1, 0, 40], [21, 0, 0]]}\n"
            "controller: {kind: pid}\n")
    path = _yaml(tmp_path, "sat", text)
    runs = {}
    unlimited = "controller.pid.tracking_s=[1000000.0, 1000000.0]"
    for name, sets in (("default", []), ("none", [unlimited])):
        cfg = load_config(path, sets)
        rows = _trace(cfg, every=100)
        at_return = next(r for r in rows if r[0] >= 21.0)
        late = [abs(math.degrees(r[1][1])) for r in rows if 30.0 <= r[0] < 40.0]
        runs[name] = (at_return[5][1], max(late), min(late))
    assert runs["default"][0] < 1.0 < 2.0 < runs["none"][0]
    assert runs["default"][1] < 8.0
    assert runs["none"][2] > 11.0


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_step_is_output_then_update_bit_for_bit(kind):
    """Over 4 s of paper_sim1 (an input saturates: the anti-windup acts) a second controller
    fed the pipeline's inputs through ``output`` and ``update`` (and on odd ticks through
    ``output`` alone: the next call runs the pending update) gives the pipeline's ``step``
    commands, records and states to the bit."""
    cfg = load_config(SIM1, [f"controller.kind={kind}", "scenario.duration_s=4"])
    twin = build.controller(cfg)
    st = twin.initial_state()
    saturated = [0]

    def on_tick(k, pipe, counts, mv_eff, plant):
        ref = pipe.ref
        u = twin.output(st, k * cfg.sample_time_s, pipe.x_hat, ref[:2], ref[2:], pipe.u_eff)
        mine = pipe.ctl_state
        assert u == pipe.u, k
        for name in ("z", "zbar", "eps", "xi", "v", "vf", "dhat", "u_requested"):
            assert getattr(st, name) == getattr(mine, name), (k, name)
        saturated[0] += max(abs(v) for v in mine.u_requested) > cfg["plant.input_limit_v"]
        if k % 2 == 0:
            twin.update(st)
            assert st == mine, k          # every field, the integrators' and filters' too

    simulate(cfg, on_tick)
    assert saturated[0] > 100


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_state_copy_is_independent(kind):
    cfg = load_config(SIM1, [f"controller.kind={kind}"])
    ctl = build.controller(cfg)
    st = ctl.initial_state()
    x = (0.01, -0.02, 0.0, 0.0, 0.0, 2.0)      # inside the limits: the integrals move
    ctl.step(st, 0.0, x, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    c = st.copy()
    assert c == st and c is not st
    u1 = ctl.step(st, 0.001, x, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert c != st
    u2 = ctl.step(c, 0.001, x, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert u1 == u2 and c == st and st.integral is not c.integral and st.z[0] is not c.z[0]


def test_pid_design_rule_places_the_poles_it_says():
    """The rule's gains put the linearised axis loop (rotor lag included, the derivative
    filter neglected) at a double real pole -sigma and a pair -sigma +- j w: every pole at
    the real part -(1/T + f/J)/4; yaw's pair damped at 1/sqrt 2, pitch's as well as kp >= 0
    allows (kp = 0)."""
    import numpy as np

    from hil.baselines.pid import axis_models

    p = build.plant_params(load_config(SIM1))
    g = pole_placement_gains(p)
    for j, m in enumerate(axis_models(p)):
        c = [m.T, 1 + m.T * m.a1, m.a1 + m.T * m.a0 + m.b * g.kd[j], m.a0 + m.b * g.kp[j],
             m.b * g.ki[j]]
        roots = np.roots(c)
        sigma = (1 / m.T + m.a1) / 4
        assert np.allclose(roots.real, -sigma, atol=2e-4 * sigma + 1e-6), (j, roots)
        pair = roots[np.argmax(np.abs(roots.imag))]
        zeta = -pair.real / abs(pair)
        if j == 0:
            assert zeta == pytest.approx(1 / math.sqrt(2), rel=1e-3)
        else:
            assert g.kp[1] == 0.0 and zeta < 0.1
        assert g.tracking_s[j] == pytest.approx(1 / sigma)


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_a_recording_of_a_baseline_run_replays_bit_for_bit(kind, tmp_path, capsys):
    rec = tmp_path / f"{kind}.mcap"
    assert main(["simulate", SIM1, "--set", f"controller.kind={kind}", "--set",
                 "scenario.duration_s=3", "-o", str(rec), "--json"]) == 0
    capsys.readouterr()
    assert main(["replay", str(rec), "--verify", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["identical"] and out["ticks"] == 3000


def test_pid_refuses_what_the_schema_would():
    p = TrmsParams()
    from hil.baselines import DesignError

    with pytest.raises(DesignError, match="kd"):
        PidController(p, PidGains(kd=(1.0, -1.0)), 0.001)
    with pytest.raises(DesignError, match="tracking_s"):
        PidController(p, PidGains(tracking_s=(0.0, 1.0)), 0.001)


def test_pid_defaults_are_the_design_rule_rounded():
    """The ``controller.pid`` defaults are :func:`pole_placement_gains` of the default
    preset, to three significant digits (the rule, not a tuning, sets them)."""
    cfg = load_config(SIM1)
    g = pole_placement_gains(build.plant_params(cfg))
    d = cfg["controller.pid"]
    for name in ("kp", "ki", "kd", "derivative_filter_s", "tracking_s"):
        assert d[name] == [float(f"{v:.3g}") for v in getattr(g, name)], name
    assert d["feedforward"] is True


# --- lqr ---------------------------------------------------------------------------------------

LQR = ["controller.kind=lqr"]


def test_lqr_regulates_paper_sim1():
    """paper_sim1 runs to the end; over [50, 60) the max |e| was 0.088 deg on yaw (one
    count) and 0.70 deg on pitch. Without the trim (the hold voltage) the pitch was 15.8 deg
    off, without the integrals 7.4 deg (the loss's offset)."""
    rep = _report(load_config(SIM1, LQR), [(0.0, 1.0), (50.0, 60.0)])
    assert rep["failed"] is None and rep["ticks"] == 60000
    start, end = rep["windows"]
    assert start["yaw"]["max_abs_err_deg"] > 59.0
    assert end["yaw"]["max_abs_err_deg"] < 0.3
    assert end["pitch"]["max_abs_err_deg"] < 1.5


def test_lqr_tracks_paper_sim2():
    """paper_sim2: RMSE over [20, 60) 0.34 deg on yaw and 0.93 deg on pitch (the rotor
    voltage it feeds back is what the PID lacks). Without the trim 1.25 and 12.3 deg."""
    rep = _report(load_config(SIM2, LQR), [(20.0, 60.0)])
    assert rep["failed"] is None and rep["ticks"] == 60000
    w = rep["windows"][0]
    assert w["yaw"]["rmse_deg"] < 0.6
    assert w["pitch"]["rmse_deg"] < 1.5


def _lqr_design(*sets):
    from hil.baselines.lqr import LqrWeights, design

    cfg = load_config(SIM1, [*LQR, *sets])
    return design(build.plant_params(cfg), LqrWeights.from_section(cfg["controller.lqr"]),
                  cfg.sample_time_s), cfg


@pytest.mark.parametrize("sets", [(), ("controller.lqr.hover_pitch_deg=10",),
                                  ("controller.lqr.q_rate=[3, 0.5]", "controller.lqr.r=[1, 1]",
                                   "controller.lqr.q_rotor=[0.2, 0.1]")])
def test_lqr_design_is_a_stabilising_riccati_solution(sets):
    """The discrete closed loop of the linearised augmented model has every eigenvalue inside
    the unit circle, P is symmetric positive definite, the DARE residual is at the rounding
    level of P, and K is the gain of P."""
    import numpy as np

    from hil.baselines.linear import dare_residual

    d, _ = _lqr_design(*sets)
    closed = d.Phi - d.Gamma @ d.K
    assert np.abs(np.linalg.eigvals(closed)).max() < 1.0
    assert np.allclose(d.P, d.P.T, rtol=0, atol=1e-12 * np.abs(d.P).max())
    assert np.linalg.eigvalsh(d.P).min() > 0.0
    res = np.abs(dare_residual(d.Phi, d.Gamma, d.Q, d.R, d.P)).max()
    assert res < 1e-9 * np.abs(d.P).max()
    K = np.linalg.solve(d.R + d.Gamma.T @ d.P @ d.Gamma, d.Gamma.T @ d.P @ d.Phi)
    assert np.allclose(K, d.K, rtol=1e-12, atol=0)
    assert d.iterations < 40


def test_dare_equals_the_riccati_recursion_run_to_convergence():
    """On a small system whose plain recursion converges in a few hundred steps, the doubling
    algorithm's solution is the recursion's fixed point."""
    import numpy as np

    from hil.baselines.linear import dare

    A = np.array([[1.0, 0.1, 0.0], [0.0, 0.95, 0.2], [0.05, 0.0, 1.02]])
    B = np.array([[0.0, 0.1], [0.1, 0.0], [0.0, 0.3]])
    Q, R = np.diag([1.0, 0.5, 2.0]), np.diag([0.3, 1.0])
    X = Q.copy()
    for _ in range(5000):
        X = A.T @ X @ A - A.T @ X @ B @ np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A) + Q
    P, it = dare(A, B, Q, R)
    assert np.allclose(P, X, rtol=1e-11, atol=0) and it < 15


def test_expm_matches_a_taylor_series_and_the_exact_exponential():
    """A small matrix: the Taylor series to 20 terms (exact to rounding there); a
    diagonalisable one: V e^Lambda V^-1; a rotation: cos and sin; every branch of the Padé
    degrees and the scaling."""
    import numpy as np

    from hil.baselines.linear import expm

    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.02, 0.2, 0.8, 2.0):       # the degree 3, 5, 7, 9 and 13 branches
        A = rng.normal(size=(5, 5)) * scale / 5
        T, term = np.eye(5), np.eye(5)
        for k in range(1, 30):
            term = term @ A / k
            T = T + term
        assert np.allclose(expm(A), T, rtol=1e-14, atol=1e-15), scale
    V = rng.normal(size=(6, 6))
    lam = np.array([-40.0, -3.0, -0.5, 0.0, 0.7, 2.0])
    A = V @ np.diag(lam) @ np.linalg.inv(V)
    exact = V @ np.diag(np.exp(lam)) @ np.linalg.inv(V)
    assert np.allclose(expm(A), exact, rtol=1e-11, atol=1e-12 * np.abs(exact).max())
    w = 7.3                                          # scaled and squared (norm 7.3 > 5.37)
    R = expm(np.array([[0.0, -w], [w, 0.0]]))
    assert np.allclose(R, [[math.cos(w), -math.sin(w)], [math.sin(w), math.cos(w)]],
                       rtol=0, atol=1e-14)


def test_zoh_is_exact_for_a_held_input():
    """A double integrator and a first-order lag have the textbook zero-order holds."""
    import numpy as np

    from hil.baselines.linear import zoh

    T = 0.01
    Phi, Gamma = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), T)
    assert np.allclose(Phi, [[1.0, T], [0.0, 1.0]], rtol=0, atol=1e-16)
    assert np.allclose(Gamma, [[T * T / 2], [T]], rtol=1e-14, atol=0)
    a = -2.5
    Phi, Gamma = zoh(np.array([[a]]), np.array([[3.0]]), T)
    assert Phi[0, 0] == pytest.approx(math.exp(a * T), rel=1e-15)
    assert Gamma[0, 0] == pytest.approx(3.0 * (math.exp(a * T) - 1.0) / a, rel=1e-13)


@pytest.mark.parametrize("pitch_deg", [0.0, 12.0, -25.0])
def test_lqr_linearisation_is_the_jacobian_of_eq_69(pitch_deg):
    """The analytic Jacobian equals central differences of ``hil.plant.make_rhs`` (the full
    model, reaction torques included) at the hover, and the hover is an equilibrium."""
    import numpy as np

    from hil.baselines.lqr import linearise
    from hil.plant import NO_DISTURBANCE, make_rhs

    p = build.plant_params(load_config(SIM1))
    pitch = math.radians(pitch_deg)
    A, B, uv = linearise(p, pitch)
    f = make_rhs(p)
    x0, u0 = [0.3, pitch, 0.0, 0.0, 0.0, uv], [0.0, uv]
    assert np.abs(f(x0, *u0, NO_DISTURBANCE)).max() < 1e-14
    h = 1e-6
    for j in range(8):
        xp, xm, up, um = list(x0), list(x0), list(u0), list(u0)
        if j < 6:
            xp[j] += h
            xm[j] -= h
        else:
            up[j - 6] += h
            um[j - 6] -= h
        col = (np.array(f(xp, *up, NO_DISTURBANCE)) - np.array(f(xm, *um, NO_DISTURBANCE)))
        col /= 2 * h
        mine = A[:, j] if j < 6 else B[:, j - 6]
        assert np.allclose(mine, col, rtol=1e-6, atol=1e-7), (j, mine, col)


@pytest.mark.parametrize("sets,key", [
    (["controller.lqr.q_angle=[0, 100]"], "controller.lqr.q_angle"),          # the schema
    (["controller.lqr.r=[-1, 1]"], "controller.lqr.r"),                       # the schema
    (["controller.lqr.q_integral=[0, 4]"], "controller.lqr.q_integral"),      # the design
    (["controller.lqr.hover_pitch_deg=60"], "controller.lqr.hover_pitch_deg"),  # no hold
])
def test_a_design_that_cannot_work_is_a_config_error_naming_the_key(sets, key, capsys):
    """Refused with the key named, by ``hil.build.load_config`` and as exit 2 of the CLI:
    weights the schema refuses, an integral of weight 0 (a mode at 0 the cost does not
    see), a hover the main rotor cannot hold."""
    from hil.errors import ConfigError

    with pytest.raises(ConfigError) as exc:
        load_config(SIM1, [*LQR, *sets])
    assert exc.value.key == key
    args = ["simulate", SIM1, "--no-record"]
    for s in [*LQR, *sets]:
        args += ["--set", s]
    capsys.readouterr()
    assert main(args) == 2
    assert key in capsys.readouterr().err


def test_an_unstabilisable_model_is_refused_naming_the_hover():
    """A plant whose yaw no input moves (a flat tail map, which the config's Assumption 2
    check would refuse first, and no main-rotor reaction torque or gyroscope) has no
    stabilising design: the PBH test finds the yaw modes, ``build`` names the key."""
    import numpy as np

    from hil import baselines
    from hil.baselines import DesignError
    from hil.baselines.linear import uncontrollable_modes
    from hil.baselines.lqr import LqrController, LqrWeights
    from hil.errors import ConfigError

    cfg = load_config(SIM1, LQR)
    p = build.plant_params(cfg).with_rotor("tail", a=0.0, b_pos=0.0, b_neg=0.0)
    p = p.with_rotor("main", inertia_kg_m2=0.0)
    w = LqrWeights.from_section(cfg["controller.lqr"])
    with pytest.raises(DesignError, match="neither input moves") as exc:
        LqrController(p, w, cfg.sample_time_s)
    assert exc.value.gain == "hover_pitch_deg"
    with pytest.raises(ConfigError) as cexc:
        baselines.build("lqr", p, cfg["controller.lqr"], cfg.sample_time_s)
    assert cexc.value.key == "controller.lqr.hover_pitch_deg"
    # The tests themselves: a double integrator driven at its rate is controllable, the
    # same with its input removed is not (both modes at 0), and an unseen integrator is.
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    assert uncontrollable_modes(A, np.array([[0.0], [1.0]])) == []
    assert len(uncontrollable_modes(A, np.zeros((2, 1)))) == 2
    from hil.baselines.linear import undetectable_modes

    assert undetectable_modes(A, np.array([[1.0, 0.0]])) == []
    lost = undetectable_modes(A, np.array([[0.0, 1.0]]))
    assert lost and abs(lost[0][0]) < 1e-6 and abs(lost[0][1][0]) > 0.99


def test_lqr_integrals_stop_where_they_would_deepen_a_saturation(tmp_path, monkeypatch):
    """The out-of-reach pitch reference of the PID's anti-windup test (40 deg for 20 s, then
    0): with conditional integration the pitch integral held 0.88 rad s through the
    saturation and the beam was within 1.6 deg of the reference over [30, 40); integrating
    regardless (the update replaced in this test) wound it to 9.5 rad s and kept the beam at
    13 deg and more over that window."""
    import hil.baselines.lqr as lqr

    text = ("plant: {preset: feedback-33-220}\n"
            "scenario:\n  duration_s: 40\n"
            "  initial: {yaw_deg: 0, pitch_deg: 0, u_main_v: 2.0}\n"
            "  reference: {kind: steps, points: [[0, 0, 0], [1, 0, 40], [21, 0, 0]]}\n"
            "controller: {kind: lqr}\n")
    cfg = load_config(_yaml(tmp_path, "sat", text))

    def run():
        rows = _trace(cfg, every=100)
        at_return = next(r for r in rows if r[0] >= 21.0)
        late = [abs(math.degrees(r[1][1])) for r in rows if 30.0 <= r[0] < 40.0]
        return at_return[5][1], max(late), min(late)

    clamped = run()

    def regardless(self, st):
        if st.pending is not None:
            e0, e1, _, _ = st.pending
            st.integral = [st.integral[0] + self.Ts * e0, st.integral[1] + self.Ts * e1]
            st.pending = None

    monkeypatch.setattr(lqr.LqrController, "update", regardless)
    wound = run()
    assert clamped[0] < 2.0 < 5.0 < wound[0]
    assert clamped[1] < 3.0
    assert wound[2] > 10.0


def test_lqr_update_holds_exactly_the_integrals_that_deepen_a_saturation():
    """The rule itself, on hand-made hand-overs: an integral moves unless its increment
    (through its gain on a saturated input) pushes that input further out."""
    d, cfg = _lqr_design()
    ctl = build.controller(cfg)
    K = ctl.K
    Ts = cfg.sample_time_s
    for over0, over1, e in ((0.0, 0.0, (0.1, -0.2)), (0.5, 0.0, (0.1, 0.1)),
                            (0.0, -0.3, (-0.1, 0.2)), (0.2, 0.4, (-0.05, 0.3))):
        st = ctl.initial_state()
        st.integral = [1.0, -2.0]
        st.pending = (e[0], e[1], over0, over1)
        ctl.update(st)
        for j in (0, 1):
            deepens = any(over * (-K[i][6 + j] * Ts * e[j]) > 0.0
                          for i, over in enumerate((over0, over1)))
            moved = st.integral[j] != [1.0, -2.0][j]
            assert moved != deepens, (over0, over1, e, j)


def test_lqr_defaults_are_brysons_rule_rounded():
    from hil.baselines.lqr import bryson_weights

    cfg = load_config(SIM1)
    w = bryson_weights(build.plant_params(cfg))
    d = cfg["controller.lqr"]
    for name in ("q_angle", "q_rate", "q_rotor", "q_integral", "r"):
        assert d[name] == [float(f"{v:.3g}") for v in getattr(w, name)], name
    assert d["hover_pitch_deg"] == w.hover_pitch_deg
