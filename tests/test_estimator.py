"""State estimation (hil.estimator): pole placement, convergence on the true plant,
quantisation, and the innovation dead band's effect on the closed loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil import build
from hil.build import load_config
from hil.estimator import observer_gain
from hil.plant import make_rhs, rk4_step
from hil.report import make_report
from hil.sensors import SensorModel
from hil.simulate import simulate

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SIM1 = CONFIGS / "paper_sim1.yaml"


def _F(Ts):
    return np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])


def _closed(Ts, bw):
    K = np.array(observer_gain(Ts, bw))
    H = np.array([[1.0, 0.0, 0.0]])
    return K, (np.eye(3) - np.outer(K, H)) @ _F(Ts)


# --- pole placement --------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(Ts=st.floats(1e-4, 1e-2), bwTs=st.floats(1e-3, 0.5))
def test_observer_gain_places_a_triple_pole_at_exp_minus_bw_Ts(Ts, bwTs):
    bw = bwTs / Ts
    _, M = _closed(Ts, bw)
    lam = math.exp(-bw * Ts)
    # the characteristic polynomial is (z - lam)^3 (eigenvalues of a triple pole are only
    # determined to ~eps^(1/3), the coefficients to round-off)
    assert np.allclose(np.poly(M), np.poly([lam, lam, lam]), rtol=0, atol=1e-9)
    assert np.allclose(np.linalg.eigvals(M), lam, atol=2e-4)


def test_observer_error_dies_out_at_the_bandwidth():
    """A triple pole at exp(-bw Ts): an initial error has decayed like t^2 exp(-bw t)."""
    Ts, bw = 1e-3, 5.0
    _, M = _closed(Ts, bw)
    e = np.array([0.0, 1.0, 0.0])  # 1 rad/s rate error
    for _ in range(int(3.0 / Ts)):
        e = M @ e
    assert abs(e[1]) < 0.05
    for _ in range(int(3.0 / Ts)):
        e = M @ e
    assert abs(e[1]) < 5e-4


# --- convergence on the true plant -----------------------------------------------------------

def _inputs(t):
    return (0.25 * math.sin(0.7 * t) + 0.1 * math.sin(2.3 * t),
            1.6 + 0.6 * math.sin(0.5 * t) + 0.2 * math.sin(1.9 * t))


@pytest.fixture(scope="module")
def trajectory():
    """20 s of the true plant (default preset) under smooth open-loop inputs: the beam swings
    between about -30 and +10 deg pitch and yaws back and forth at up to ~1 rad/s."""
    cfg = load_config(SIM1)
    p = build.plant_params(cfg)
    rhs = make_rhs(p)
    Ts = cfg.sample_time_s
    x = (0.0, math.radians(-30.0), 0.3, -0.2, 0.0, 1.0)
    X, U = [], []
    for k in range(int(20.0 / Ts)):
        u = _inputs(k * Ts)
        X.append(x)
        U.append(u)
        x = rk4_step(x, u[0], u[1], Ts, rhs)
    X = np.array(X)
    assert np.ptp(X[:, 1]) > math.radians(20) and np.max(np.abs(X[:, 2])) > 0.5  # it moves
    return p, Ts, X, np.array(U)


def _estimate(p, X, U, deadband_counts, quantised):
    cfg = load_config(SIM1, [f"estimator.deadband_counts={deadband_counts}"])
    est = build.estimator(cfg)
    st_ = est.initial_state()
    rig = build.rig_map(cfg)
    sensors = SensorModel(rig, 0.0, p.tail.speed_gain, p.main.speed_gain, seed=0)
    rates, meas = [], []
    for x, u in zip(X, U):
        if quantised:
            y = rig.to_si(*sensors.read(tuple(x)))
        else:
            y = (x[0], x[1], p.tail.speed_gain * x[4], p.main.speed_gain * x[5])
        rates.append(est.update(st_, *y, (u[0], u[1]))[2:4])
        meas.append(y[:2])
    return np.array(rates), np.array(meas), est


@pytest.fixture(scope="module")
def exact_estimate(trajectory):
    p, Ts, X, U = trajectory
    return _estimate(p, X, U, 0.0, quantised=False)


def test_rate_estimate_converges_to_true_rate(trajectory, exact_estimate):
    p, Ts, X, U = trajectory
    rates, _, _ = exact_estimate
    err = np.abs(rates - X[:, 2:4])
    assert err[0].max() == pytest.approx(0.3, abs=1e-9)  # starts at 0, the true rate is 0.3
    settled = err[int(3.0 / Ts):]
    # below 0.5 % of the largest rate, and 0.1 deg/s
    assert settled.max() < 0.005 * np.abs(X[:, 2:4]).max()
    assert settled.max() < math.radians(0.1)


@pytest.fixture(scope="module")
def quantised_runs(trajectory):
    p, Ts, X, U = trajectory
    return {db: _estimate(p, X, U, db, quantised=True) for db in (0.0, 0.5)}


@pytest.mark.parametrize("deadband_counts", [0.0, 0.5])
def test_quantised_rate_error_bounded_by_quantum_times_bandwidth(
        trajectory, exact_estimate, quantised_runs, deadband_counts):
    """Rounding to 4096 counts/rev perturbs the angle by at most q/2 (q = 2 pi / 4096); the
    dead band lets a further db of innovation go unused. The observer is linear in that
    perturbation, so the rate error is at most (q/2 + db) times the l1 norm of its
    measurement-to-rate impulse response (about 1.75 bw for a triple pole: so at most
    1.75 q bw = 0.013 rad/s here), plus the model error seen without quantisation."""
    p, Ts, X, U = trajectory
    rates, meas, est = quantised_runs[deadband_counts]
    q = 2 * math.pi / 4096
    bw = est.bandwidth_rad_s
    K, M = _closed(Ts, bw)
    v, l1 = K.copy(), abs(K[1])
    for _ in range(int(20.0 / (bw * Ts))):
        v = M @ v
        l1 += abs(v[1])
    assert l1 == pytest.approx(1.75 * bw, rel=0.02)
    skip = int(3.0 / Ts)
    model_err = np.abs(exact_estimate[0] - X[:, 2:4])[skip:].max()
    bound = l1 * (q / 2 + deadband_counts * q) + model_err
    err = np.abs(rates - X[:, 2:4])[skip:]
    assert err.max() <= bound
    assert bound < 2 * q * bw  # i.e. "two quantisation steps times the bandwidth"
    # A naive finite difference of the same counts is off by up to a count per tick.
    fd = np.diff(meas, axis=0) / Ts
    fd_err = np.abs(fd - X[1:, 2:4])[skip:]
    assert fd_err.max() > 0.5 * q / Ts
    assert err.max() < fd_err.max() / 100
    assert np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(fd_err**2)) / 100


# --- the dead band in the closed loop ------------------------------------------------------

@pytest.fixture(scope="module")
def deadband_reports():
    out = {}
    for db in (0.0, 0.5):
        cfg = load_config(SIM1, ["scenario.duration_s=15", f"estimator.deadband_counts={db}"])
        out[db] = make_report(simulate(cfg), [(10.0, 15.0)], cfg["plant.input_limit_v"])
    return out


def test_deadband_lowers_input_total_variation(deadband_reports):
    """Why estimator.deadband_counts defaults to 0.5: quantisation steps otherwise reach the
    main-rotor voltage amplified (docs/controller.md), and the rotors chatter."""
    without, with_ = deadband_reports[0.0], deadband_reports[0.5]
    for rotor in ("tail", "main"):
        key = f"{rotor}_total_variation_v"
        assert with_["control_effort"][key] < 0.8 * without["control_effort"][key]
    # ... without giving up tracking: late errors stay within a count or so of each other
    q_deg = 360 / 4096
    for axis in ("yaw", "pitch"):
        assert (with_["windows"][0][axis]["max_abs_err_deg"]
                <= without["windows"][0][axis]["max_abs_err_deg"] + 1.5 * q_deg)


# --- predicting ahead of the sample -----------------------------------------------------------

def test_predicting_early_changes_no_estimate_and_lost_ticks_are_bridged(trajectory):
    """A loop predicts after its command is out (``predict``); ``update`` alone must give the
    very same estimates, with samples lost on the way too; and bridging lost ticks must keep
    the estimate on the plant (it predicts with the input in effect)."""
    p, Ts, X, U = trajectory
    cfg = load_config(SIM1)
    est = build.estimator(cfg)
    lazy, early = est.initial_state(), est.initial_state()
    rng = np.random.default_rng(3)
    k, last, worst = 0, 0, 0.0
    while k < len(X):
        x = X[k]
        y = (x[0], x[1], p.tail.speed_gain * x[4], p.main.speed_gain * x[5])
        steps = k - last if k else 1
        a = est.update(lazy, *y, (U[k][0], U[k][1]), steps)
        b = est.update(early, *y, (U[k][0], U[k][1]), steps)
        assert a == b, k
        est.predict(early)
        if k > 2000:
            worst = max(worst, abs(a[2] - x[2]), abs(a[3] - x[3]))
        last = k
        # Lose up to 4 samples now and then; the inputs here change slowly, so the input in
        # effect over a gap is nearly the one the estimator assumes.
        k += 1 + (int(rng.integers(1, 5)) if rng.random() < 0.05 else 0)
    assert early.predicted is not None and lazy.predicted is None
    assert worst < 0.02, worst  # rad/s: the rate estimate stays on the plant across gaps


# --- the thrust-gain estimate ----------------------------------------------------------------

TAIL = ["truth.tail.a=0.10", "truth.tail.b_pos=0.13", "truth.tail.b_neg=0.13"]


def _theta(sets):
    """The tail's estimated thrust-gain error every 5 s of paper_sim1."""
    cfg = load_config(SIM1, list(sets))
    seen = []

    def on_tick(k, pipe, counts, mv, plant):
        if k % 5000 == 4999:
            seen.append(pipe.est_state.theta[0])

    simulate(cfg, on_tick, None)
    return seen


def test_the_thrust_gain_estimate_learns_the_tail_maps_slope_and_stays_at_the_model():
    """With a true tail map whose slope is a quarter of the model's at 0 V (about the model's
    at +1 V: not a scaled model map), the tail's ratio ``1 + theta`` settles within 10 s at
    about 0.6, what the transient from 60 deg excited, and stays there once the beam is
    regulated (nothing excites it any more); on the nominal plant it stays at 1."""
    tail, nominal = _theta(TAIL), _theta([])
    assert all(-0.45 < t < -0.33 for t in tail[1:]), tail
    assert max(tail[1:]) - min(tail[1:]) < 0.03, tail
    assert all(abs(t) < 0.02 for t in nominal), nominal
    assert _theta([*TAIL, "estimator.thrust_gain_rate=0"]) == [0.0] * 12


def test_the_thrust_gain_estimate_is_projected_on_its_range():
    est = build.estimator(load_config(SIM1, ["estimator.thrust_gain_rate=[1.0e+9, 1.0e+9]"]))
    st_ = est.initial_state()
    est.update(st_, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0))
    st_.x[4], st_.x[5] = 1.0, 2.0  # thrust on both rotors, then a large innovation
    est.update(st_, 0.01, 0.01, 0.0, 0.0, (1.0, 2.0))
    assert st_.theta == [1.0, 1.0]
    est.update(st_, -0.5, -0.5, 0.0, 0.0, (1.0, 2.0))
    assert st_.theta == pytest.approx([-0.9, -0.9])
