"""The general DOB command-filtered backstepping library (hil.dobc) on systems that are not
the TRMS.

Closed-loop tests run the controller against its plant, integrated by RK4 with the input held
over each tick and applied one tick late (as on the rig: the command answering sample k takes
effect at tick k + 1, and the controller is told the input in effect). A plain reference
implementation, written from the module docstring, checks the generated tick function.

Systems (strict feedback, ``y_i' = f_i + g_i y_{i+1} + d_i``):

- ``chain``: x1' = x2, x2' = u + d                                      (n = 1, 2 steps)
- ``pendulum``: th' = w, w' = -a sin th - b w + k(th) u + d              (n = 1, 2 steps)
- ``link``: q' = p, p' = M(q)^-1 (u - G(q) - B p) + d, dense M^-1        (n = 2, 2 steps)
- ``tri``: q' = R(q) p + d1, p' = f(q, p) + G(q) w + d2, w' = (u - w)/T + d3
  with R a rotation and G dense                                         (n = 2, 3 steps)
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hil.dobc import DobcController, DobcState, Step, gain_problems
from hil.dobc_reference import ReferenceDobc

TS = 0.002
BIG = 1e9  # "no saturation"


# --- plant integration and the closed loop ----------------------------------------------------

def rk4(f, x, u, d, h, n):
    for _ in range(n):
        k1 = f(x, u, d)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1)], u, d)
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2)], u, d)
        k4 = f([a + h * b for a, b in zip(x, k3)], u, d)
        x = [a + h / 6 * (b + 2 * c + 2 * e + g) for a, b, c, e, g in zip(x, k1, k2, k3, k4)]
    return x


def closed_loop(plant, ctl, x0, ref, T, d=None, substeps=2):
    """Run ``ctl`` on ``plant`` for ``T`` s; returns (errors y1 - ... as xd - y1, inputs
    applied, dhat history, final controller state). ``d`` is the constant disturbance vector
    passed to the plant (its own layout)."""
    Ts = ctl.Ts
    n = int(round(T / Ts))
    m = ctl.steps[-1].n
    st_ = ctl.initial_state()
    x = list(x0)
    dist = list(d) if d is not None else [0.0] * len(x)
    u_applied = [0.0] * m
    y1 = ctl.steps[0].coordinate()
    E, U, DH = [], [], []
    for k in range(n):
        t = k * Ts
        xd, xd_dot = ref(t)
        u = ctl.step(st_, t, x, xd, xd_dot, u_applied)
        E.append([a - b for a, b in zip(xd, y1(x))])
        U.append(list(u_applied))
        DH.append([list(r) for r in st_.dhat])
        assert all(math.isfinite(v) for v in x), f"diverged at t = {t}"
        x = rk4(plant, x, u_applied, dist, Ts / substeps, substeps)
        u_applied = u
    return np.array(E), np.array(U), DH, st_


def const_ref(*values):
    return lambda t: (list(values), [0.0] * len(values))


def zero_f(n):
    z = (0.0,) * n
    return lambda t, x, u, p: z


def unit_g(n):
    o = (1.0,) * n
    return lambda t, x, u, p: o


# --- chain of integrators, n = 1 ---------------------------------------------------------------

def chain_plant(x, u, d):
    return [x[1], u[0] + d[0]]


def chain_steps(A=(2.0, 5.0), Lam=(None, None), mu=(None, None)):
    return [Step(1, zero_f(1), unit_g(1), (A[0],), Lambda=Lam[0], mu=mu[0], offset=0),
            Step(1, zero_f(1), unit_g(1), (A[1],), Lambda=Lam[1], mu=mu[1], offset=1)]


# --- pendulum-like, n = 1 -----------------------------------------------------------------------

PA, PB = 9.0, 0.4


def pend_k(th):
    return 2.0 + 0.5 * math.cos(th)


def pend_plant(x, u, d):
    th, w = x
    return [w, -PA * math.sin(th) - PB * w + pend_k(th) * u[0] + d[0]]


def pend_steps(A=(2.0, 6.0), Lam=None, mu=30.0):
    return [Step(1, zero_f(1), unit_g(1), (A[0],), offset=0),
            Step(1, lambda t, x, u, p: (-PA * math.sin(x[0]) - PB * x[1],),
                 lambda t, x, u, p: (pend_k(x[0]),), (A[1],), Lambda=Lam, mu=mu, offset=1)]


# --- two-link-like mechanism, n = 2, dense g ----------------------------------------------------

def link_M(q):
    c = math.cos(q[1])
    return [[2.0 + c, 0.5 + 0.5 * c], [0.5 + 0.5 * c, 0.5]]


def link_Minv(q):
    (a, b), (c, e) = link_M(q)
    det = a * e - b * c
    return [[e / det, -b / det], [-c / det, a / det]]


def link_f(q, p):
    Mi = link_Minv(q)
    r = [3.0 * math.sin(q[0]) + 0.5 * math.sin(q[0] + q[1]) + 0.3 * p[0],
         0.5 * math.sin(q[0] + q[1]) + 0.2 * p[1]]
    return [-(Mi[0][0] * r[0] + Mi[0][1] * r[1]), -(Mi[1][0] * r[0] + Mi[1][1] * r[1])]


def link_plant(x, u, d):
    q, p = x[:2], x[2:]
    Mi = link_Minv(q)
    f = link_f(q, p)
    return [p[0], p[1], f[0] + Mi[0][0] * u[0] + Mi[0][1] * u[1] + d[0],
            f[1] + Mi[1][0] * u[0] + Mi[1][1] * u[1] + d[1]]


def link_steps(A=(2.0, 6.0), Lam=None, mu=30.0, Lam1=None, mu1=None):
    return [Step(2, zero_f(2), unit_g(2), (A[0], A[0]), Lambda=Lam1, mu=mu1, offset=0),
            Step(2, lambda t, x, u, p: link_f(x[:2], x[2:4]),
                 lambda t, x, u, p: link_Minv(x[:2]), (A[1], A[1]),
                 Lambda=None if Lam is None else (Lam, Lam), mu=mu, offset=2, diagonal_g=False)]


# --- three steps, n = 2, dense g in steps 1 and 2 ----------------------------------------------

TL = (0.1, 0.2)


def tri_R(q):
    c, s = math.cos(0.5 * q[0]), math.sin(0.5 * q[0])
    return [[c, -s], [s, c]]


def tri_G(q):
    return [[1.5, 0.4], [-0.3, 1.2 + 0.2 * math.cos(q[1])]]


def tri_f(q, p):
    return [-0.5 * p[0] - 2.0 * math.sin(q[0]), -0.3 * p[1] + 0.5 * p[0] * p[1] / (1 + p[0] ** 2)]


def _mv(M, v):
    return [M[0][0] * v[0] + M[0][1] * v[1], M[1][0] * v[0] + M[1][1] * v[1]]


def tri_plant(x, u, d):
    q, p, w = x[:2], x[2:4], x[4:]
    a, b, f = _mv(tri_R(q), p), _mv(tri_G(q), w), tri_f(q, p)
    return [a[0] + d[0], a[1] + d[1], f[0] + b[0] + d[2], f[1] + b[1] + d[3],
            (u[0] - w[0]) / TL[0] + d[4], (u[1] - w[1]) / TL[1] + d[5]]


def tri_steps(A=(1.5, 4.0, 12.0), Lam=(None, None, None), mu=(None, 30.0, None)):
    def L(i):
        return None if Lam[i] is None else (Lam[i], Lam[i])

    return [Step(2, zero_f(2), lambda t, x, u, p: tri_R(x[:2]), (A[0], A[0]), Lambda=L(0),
                 mu=mu[0], offset=0, diagonal_g=False),
            Step(2, lambda t, x, u, p: tri_f(x[:2], x[2:4]), lambda t, x, u, p: tri_G(x[:2]),
                 (A[1], A[1]), Lambda=L(1), mu=mu[1], offset=2, diagonal_g=False),
            Step(2, lambda t, x, u, p: (-x[4] / TL[0], -x[5] / TL[1]),
                 lambda t, x, u, p: (1 / TL[0], 1 / TL[1]), (A[2], A[2]), Lambda=L(2),
                 mu=mu[2], offset=4)]


def sine_ref2(t):
    return ([0.6 * math.sin(0.8 * t), 0.4 * math.cos(0.5 * t)],
            [0.48 * math.cos(0.8 * t), -0.2 * math.sin(0.5 * t)])


# =============================================================================================
# Closed-loop behaviour
# =============================================================================================

def test_chain_regulates_to_a_step_without_disturbance():
    ctl = DobcController(chain_steps(), 40.0, TS, [-BIG], [BIG])
    E, _, _, _ = closed_loop(chain_plant, ctl, [0.0, 0.0], const_ref(1.0), 8.0)
    assert abs(E[0, 0]) == pytest.approx(1.0)
    assert np.max(np.abs(E[-500:])) < 1e-6


@pytest.mark.parametrize("observer_input", ["realised", "virtual"])
def test_three_step_dense_system_tracks_a_sinusoid(observer_input):
    ctl = DobcController(tri_steps(), 40.0, TS, [-BIG] * 2, [BIG] * 2,
                         observer_input=observer_input)
    E, _, _, _ = closed_loop(tri_plant, ctl, [0.3, 0.0, 0.0, 0.0, 0.0, 0.0], sine_ref2, 10.0)
    assert np.max(np.abs(E[:10])) > 0.25  # it started away from the reference
    assert np.max(np.abs(E[-2000:])) < 0.01  # 1.7 % of the yaw-like amplitude


@pytest.fixture(scope="module")
def link_tracking_errors():
    """Steady tracking error of the link on a sinusoid for several command-filter cut-offs."""
    out = {}
    for gamma in (20.0, 40.0, 80.0):
        ctl = DobcController(link_steps(), gamma, TS, [-BIG] * 2, [BIG] * 2)
        E, _, _, _ = closed_loop(link_plant, ctl, [0.3, 0.0, 0.0, 0.0], sine_ref2, 12.0)
        out[gamma] = float(np.max(np.abs(E[-3000:])))
    return out


def test_dense_link_tracks_and_the_error_bound_shrinks_like_one_over_gamma(link_tracking_errors):
    """Paper §4.2: the tracking error is O(1/gamma) (singular perturbation, eps = 1/gamma)."""
    e = link_tracking_errors
    assert e[40.0] < 0.01
    for lo, hi in ((20.0, 40.0), (40.0, 80.0)):
        assert 1.6 < e[lo] / e[hi] < 2.5, e


# --- constant matched disturbance ------------------------------------------------------------

@pytest.fixture(scope="module")
def chain_disturbed():
    """The chain with d = 0.7 in the u channel, step reference 1, four configurations."""
    runs = {}
    for name, lam, mu in (("bare", None, None), ("observer", None, 30.0)):
        ctl = DobcController(chain_steps(Lam=(None, lam), mu=(None, mu)), 40.0, TS,
                             [-BIG], [BIG])
        runs[name] = closed_loop(chain_plant, ctl, [0.0, 0.0], const_ref(1.0), 10.0, d=[0.7])
    return runs


def test_chain_matched_disturbance_rejected_by_observer(chain_disturbed):
    E, _, DH, st_ = chain_disturbed["observer"]
    assert np.max(np.abs(E[-500:])) < 1e-6
    assert st_.dhat[1][0] == pytest.approx(0.7, rel=1e-9)


def test_chain_without_observer_or_integrator_keeps_the_textbook_offset(chain_disturbed):
    """With neither, the steady state of x2' = u + d is u = -d with
    u = A2 z2 + z1 = (A1 A2 + 1) z1, so z1 -> -d / (1 + A1 A2) = -0.0636."""
    E, _, _, _ = chain_disturbed["bare"]
    assert E[-1, 0] == pytest.approx(-0.7 / (1 + 2.0 * 5.0), rel=1e-4)
    E_obs = chain_disturbed["observer"][0]
    assert abs(E[-1, 0]) > 1e4 * abs(E_obs[-1, 0])


def test_observer_estimate_converges_at_its_own_rate(chain_disturbed):
    """For this plant the discrete residual is exactly d, so dhat_k = d (1 - a^k),
    a = exp(-mu Ts): the estimate follows e' = -mu e."""
    _, _, DH, _ = chain_disturbed["observer"]
    a = math.exp(-30.0 * TS)
    for k in (1, 10, 50, 200, 1000):
        assert DH[k][1][0] == pytest.approx(0.7 * (1 - a ** k), rel=1e-9, abs=1e-12)


def test_no_phantom_disturbance_from_a_large_initial_state():
    """delta_0 = -c y_0: with the exact model and d = 0 the estimate is 0 at the first tick
    and stays 0, however far the state starts from the origin."""
    ctl = DobcController(chain_steps(mu=(None, 30.0)), 40.0, TS, [-BIG], [BIG])
    E, _, DH, _ = closed_loop(chain_plant, ctl, [25.0, -40.0], const_ref(0.0), 5.0)
    assert DH[0][1] == [0.0]
    assert max(abs(h[1][0]) for h in DH) < 1e-9
    assert abs(E[-1, 0]) < 1e-4  # and it still regulates (from an error of 25)


def test_dhat_is_zero_at_start_in_every_observed_step():
    ctl = DobcController(tri_steps(mu=(25.0, 30.0, 35.0)), 40.0, TS, [-BIG] * 2, [BIG] * 2)
    st_ = ctl.initial_state()
    x = [1.0, -2.0, 3.0, -4.0, 5.0, -6.0]
    ctl.step(st_, 0.0, x, [0.5, 0.5], [0.0, 0.0], [0.7, -0.3])
    assert st_.dhat == [[0.0, 0.0]] * 3


def test_pendulum_disturbance_rejection_beats_no_observer():
    def ref(t):
        return [math.sin(0.5 * t)], [0.5 * math.cos(0.5 * t)]

    errs = {}
    for mu in (30.0, None):
        ctl = DobcController(pend_steps(mu=mu), 40.0, TS, [-BIG], [BIG])
        E, _, _, st_ = closed_loop(pend_plant, ctl, [0.5, 0.0], ref, 14.0, d=[1.5])
        errs[mu] = float(np.max(np.abs(E[-2000:])))
        if mu:
            assert st_.dhat[1][0] == pytest.approx(1.5, abs=0.02)
    assert errs[30.0] < 0.01
    assert errs[None] > 10 * errs[30.0]


@pytest.mark.parametrize("mu", [30.0, None])
def test_dense_link_matched_disturbance(mu):
    d = [1.0, -2.0]
    ctl = DobcController(link_steps(mu=mu), 40.0, TS, [-BIG] * 2, [BIG] * 2)
    E, _, _, st_ = closed_loop(link_plant, ctl, [0.0, 0.0, 0.0, 0.0], const_ref(0.8, -0.5),
                               8.0, d=d)
    final = float(np.max(np.abs(E[-1])))
    if mu:
        assert final < 1e-6
        assert st_.dhat[1] == pytest.approx(d, rel=1e-6)
    else:
        assert final > 0.05  # the offset the observer removes


@pytest.mark.parametrize("observer_input", ["realised", "virtual"])
def test_unmatched_disturbance_estimated_at_the_intermediate_step(observer_input):
    """d2 enters the tri system at step 2 (not the input channel): the step-2 observer,
    fed y3(x) or v2, estimates it and the output converges."""
    d = [0.0, 0.0, 1.0, -2.0, 0.0, 0.0]
    ctl = DobcController(tri_steps(), 40.0, TS, [-BIG] * 2, [BIG] * 2,
                         observer_input=observer_input)
    E, _, _, st_ = closed_loop(tri_plant, ctl, [0.0] * 6, const_ref(0.8, -0.5), 8.0, d=d)
    assert np.max(np.abs(E[-1])) < 1e-5
    assert st_.dhat[1] == pytest.approx([1.0, -2.0], rel=1e-5)


# --- saturation ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def saturated_chain():
    """The general design (integrator in both steps, observer in step 2) on the chain with
    |u| <= 0.5 and d = 0.2: the step to 1 saturates for about 40 % of the first 20 s."""
    out = {}
    for sc in (True, False):
        ctl = DobcController(chain_steps(Lam=((0.5,), (1.0,)), mu=(None, 30.0)), 40.0, TS,
                             [-0.5], [0.5], saturation_compensation=sc)
        out[sc] = closed_loop(chain_plant, ctl, [0.0, 0.0], const_ref(1.0), 20.0, d=[0.2])
    return out


def test_saturated_run_stays_bounded_and_recovers(saturated_chain):
    E, U, _, _ = saturated_chain[True]
    assert np.max(np.abs(U)) <= 0.5
    assert np.mean(np.abs(U) >= 0.5) > 0.1  # the limit really binds
    assert np.max(np.abs(E)) <= 1.0 + 1e-9  # no overshoot beyond the initial error
    assert np.max(np.abs(E[-1000:])) < 2e-3


def test_saturation_compensation_is_not_worse(saturated_chain):
    iae = {sc: float(np.sum(np.abs(r[0])) * TS) for sc, r in saturated_chain.items()}
    assert iae[True] <= iae[False]
    # without it, the integrators wind up: the error is far from recovered at 20 s
    assert np.max(np.abs(saturated_chain[False][0][-1000:])) > 100 * np.max(
        np.abs(saturated_chain[True][0][-1000:]))


def test_saturation_compensation_with_dense_g():
    lim = 2.6
    iae, final = {}, {}
    for sc in (True, False):
        ctl = DobcController(link_steps(Lam=1.0), 40.0, TS, [-lim] * 2, [lim] * 2,
                             saturation_compensation=sc)
        E, U, _, _ = closed_loop(link_plant, ctl, [0.0] * 4, const_ref(0.8, -0.5), 12.0,
                                 d=[1.0, -2.0])
        assert np.max(np.abs(U)) <= lim
        assert np.mean(np.abs(U) >= lim) > 0.01
        iae[sc], final[sc] = float(np.sum(np.abs(E)) * TS), float(np.max(np.abs(E[-1])))
    assert iae[True] <= iae[False]
    assert final[True] < 5e-3


# =============================================================================================
# Gain conditions (§3.4)
# =============================================================================================

def _steps_with(A1, A2, Lam2, mu=10.0):
    return [Step(2, zero_f(2), unit_g(2), tuple(A1)),
            Step(2, zero_f(2), unit_g(2), tuple(A2), Lambda=None if Lam2 is None else tuple(Lam2),
                 mu=mu, offset=2)]


def test_gain_problems_accepts_good_gains():
    assert gain_problems(_steps_with((1.0, 2.0), (3.0, 4.0), (1.0, 0.5)), 10.0) == []
    assert gain_problems(_steps_with((1.0, 2.0), (3.0, 4.0), None), 10.0) == []


@pytest.mark.parametrize("A1,A2,Lam2,mu,gamma,flagged", [
    ((-1.0, 2.0), (3.0, 4.0), (1.0, 1.0), 10.0, 10.0, "A1"),
    ((1.0, 0.0), (3.0, 4.0), (1.0, 1.0), 10.0, 10.0, "A1"),
    ((1.0, 2.0), (3.0, -4.0), (1.0, 1.0), 10.0, 10.0, "A2/Lambda2"),
    ((1.0, 2.0), (3.0, 4.0), (1.0, -0.5), 10.0, 10.0, "A2/Lambda2"),
    ((1.0, 2.0), (3.0, 4.0), (0.0, 1.0), 10.0, 10.0, "A2/Lambda2"),
    ((1.0, 2.0), (3.0, 4.0), (1.0, 1.0), -5.0, 10.0, "mu2"),
    ((1.0, 2.0), (3.0, 4.0), (1.0, 1.0), 10.0, 0.0, "gamma"),
    ((1.0,), (3.0, 4.0), (1.0, 1.0), 10.0, 10.0, "A1"),
])
def test_gain_problems_flags_bad_gains(A1, A2, Lam2, mu, gamma, flagged):
    problems = gain_problems(_steps_with(A1, A2, Lam2, mu), gamma)
    assert [name for name, _ in problems] == [flagged]
    assert problems[0][1]  # says what is wrong


@settings(max_examples=80, deadline=None)
@given(A=st.lists(st.floats(-5, 5), min_size=2, max_size=2),
       L=st.lists(st.floats(-5, 5), min_size=2, max_size=2))
def test_gain_problems_is_exactly_the_hurwitz_condition(A, L):
    """J = [[0, I], [-Lambda, -A]] is Hurwitz iff every s^2 + A s + Lambda has both roots in
    the open left half-plane, i.e. A > 0 and Lambda > 0 channel by channel."""
    problems = gain_problems(_steps_with((1.0, 1.0), A, L), 10.0)
    good = all(a > 0 and lam > 0 for a, lam in zip(A, L))
    # keep away from 0, where an eigenvalue on the imaginary axis is a matter of round-off
    assume(all(abs(a) > 1e-6 and abs(lam) > 1e-6 for a, lam in zip(A, L)))
    assert (problems == []) == good


def test_constructor_refuses_bad_structure():
    with pytest.raises(ValueError):
        DobcController(chain_steps(), 40.0, TS, [-1], [1], observer_input="paper")
    with pytest.raises(ValueError):
        DobcController([Step(2, zero_f(2), unit_g(2), (1.0, 1.0)),
                        Step(1, zero_f(1), unit_g(1), (1.0,), offset=2)], 40.0, TS, [-1], [1])


# =============================================================================================
# The generated tick function against a plain reference implementation
# =============================================================================================

def _close(a, b, what, k):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(a - b)) <= 1e-12 * scale, f"{what} differs at tick {k}: {a} vs {b}"


CASES = {
    # name: (steps factory, state size)
    "chain-all-features": (lambda: chain_steps(Lam=((0.7,), (1.3,)), mu=(15.0, 30.0)), 2),
    "pendulum-diagonal": (lambda: pend_steps(Lam=(0.8,)), 2),
    "link-dense": (lambda: link_steps(Lam=1.0, Lam1=(0.5, 0.6), mu1=12.0), 4),
    "tri-dense-observers-everywhere": (
        lambda: tri_steps(Lam=(0.4, 0.9, 2.0), mu=(20.0, 30.0, 25.0)), 6),
}


def random_inputs(seed, nx, m, ticks=300):
    """Random-walk states and references (so filter derivatives stay moderate), random
    reference derivatives and applied inputs in [-1, 1]."""
    rng = np.random.default_rng(seed)
    x, xd = rng.normal(0.0, 0.5, nx), rng.normal(0.0, 0.5, m)
    out = []
    for _ in range(ticks):
        x = x + 0.02 * rng.normal(0.0, 1.0, nx)
        xd = xd + 0.02 * rng.normal(0.0, 1.0, m)
        out.append((list(x), list(xd), list(rng.normal(0.0, 0.5, m)),
                    list(rng.uniform(-1.0, 1.0, m))))
    return out


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("observer_input", ["realised", "virtual"])
@pytest.mark.parametrize("satcomp", [True, False])
def test_generated_tick_matches_reference(case, observer_input, satcomp):
    make, nx = CASES[case]
    steps = make()
    m = steps[-1].n
    inputs = random_inputs(zlib.crc32(f"{case}/{observer_input}".encode()), nx, m)
    # A limit at the median of the unsaturated |v_N|: about half the ticks saturate.
    pilot = DobcController(steps, 35.0, TS, [-BIG] * m, [BIG] * m)
    pst = pilot.initial_state()
    vN = []
    for k, (x, xd, xd_dot, u_app) in enumerate(inputs):
        pilot.step(pst, k * TS, x, xd, xd_dot, u_app)
        vN.append(max(abs(v) for v in pst.v[-1]))
    lim = float(np.median(vN))

    gen = DobcController(steps, 35.0, TS, [-lim] * m, [lim] * m,
                         observer_input=observer_input, saturation_compensation=satcomp)
    ref = ReferenceDobc(steps, 35.0, TS, [-lim] * m, [lim] * m, observer_input, satcomp)
    st_ = gen.initial_state()
    saturated = unsaturated = 0
    for k, (x, xd, xd_dot, u_app) in enumerate(inputs):
        t = k * TS
        u_app = [lim * u for u in u_app]
        u_gen = gen.step(st_, t, x, xd, xd_dot, u_app)
        u_ref, out = ref.tick(t, x, xd, xd_dot, u_app)
        _close(u_gen, u_ref, "u", k)
        _close(st_.u_requested, out["v"][-1], "u_requested", k)
        for key in ("z", "zbar", "v", "dhat"):
            for i in range(len(steps)):
                _close(getattr(st_, key)[i], out[key][i], f"{key}[{i}]", k)
        for i in range(len(steps)):
            _close(st_.eps[i], ref.eps[i], f"eps[{i}]", k)
            if steps[i].Lambda:
                _close(st_.xi[i], ref.xi[i], f"xi[{i}]", k)
            if steps[i].mu:
                _close(st_.delta[i], ref.delta[i], f"delta[{i}]", k)
        for i in range(len(steps) - 1):
            _close(st_.vf[i], ref.vf[i], f"vf[{i}]", k)
        hit = bool(np.any(np.abs(out["v"][-1]) > lim))
        saturated += hit
        unsaturated += not hit
    # the comparison covered both regimes
    assert saturated > 30 and unsaturated > 30, (saturated, unsaturated)


def test_state_copy_is_independent_and_replays_identically():
    ctl = DobcController(link_steps(Lam=1.0), 40.0, TS, [-3.0] * 2, [3.0] * 2)
    st_ = ctl.initial_state()
    rng = np.random.default_rng(7)
    inputs = [(list(rng.normal(0, 0.5, 4)), list(rng.normal(0, 0.5, 2))) for _ in range(80)]
    for k, (x, xd) in enumerate(inputs[:40]):
        ctl.step(st_, k * TS, x, xd, [0.0, 0.0], [0.1, -0.1])
    snap = st_.copy()
    assert isinstance(snap, DobcState)
    a = [ctl.step(st_, k * TS, x, xd, [0.0, 0.0], [0.1, -0.1])
         for k, (x, xd) in enumerate(inputs[40:], start=40)]
    assert snap.xi != st_.xi  # the copy did not move with the original
    b = [ctl.step(snap, k * TS, x, xd, [0.0, 0.0], [0.1, -0.1])
         for k, (x, xd) in enumerate(inputs[40:], start=40)]
    assert a == b


@pytest.mark.parametrize("case", list(CASES))
def test_output_and_update_are_step_in_two_halves(case):
    """A loop sends u from ``output`` and advances with ``update`` later (or the next
    ``output`` does): the inputs and every state must be exactly ``step``'s. All that is
    held between the halves is in the state record (``pending``), so a copy taken between
    them continues the same way."""
    make, nx = CASES[case]
    steps = make()
    m = steps[-1].n
    inputs = random_inputs(zlib.crc32(f"halves/{case}".encode()), nx, m)
    a = DobcController(steps, 35.0, TS, [-0.5] * m, [0.5] * m)
    b = DobcController(steps, 35.0, TS, [-0.5] * m, [0.5] * m)
    sa, sb = a.initial_state(), b.initial_state()
    for k, (x, xd, xd_dot, u_app) in enumerate(inputs):
        ua = a.step(sa, k * TS, x, xd, xd_dot, u_app)
        ub = b.output(sb, k * TS, x, xd, xd_dot, u_app)
        assert ua == ub, k
        assert sa.z == sb.z and sa.v == sb.v and sa.u_requested == sb.u_requested, k
        assert sb.pending is not None
        if k == 150:  # a copy between the halves: the controller object holds nothing
            half = sb.copy()
            b.update(half)
            c = (half.eps, half.xi, half.vf, half.delta)
        if k % 3:  # now and then leave the advance to the next output
            b.update(sb)
            assert sb.pending is None
            assert (sa.eps, sa.xi, sa.vf, sa.delta) == (sb.eps, sb.xi, sb.vf, sb.delta), k
        if k == 150:
            b.update(sb)
            assert (sb.eps, sb.xi, sb.vf, sb.delta) == c
    b.update(sb)
    assert (sa.eps, sa.xi, sa.vf, sa.delta) == (sb.eps, sb.xi, sb.vf, sb.delta)
    b.update(sb)  # nothing pending: a no-op
    assert sa.eps == sb.eps


def test_the_generated_tick_has_its_source_registered():
    """Tracebacks through the generated code show its lines; inspect finds them."""
    import inspect
    import traceback

    ctl = DobcController(chain_steps(), 35.0, TS, [-1], [1])
    for fn in (ctl._step, ctl._output, ctl._update):
        assert inspect.getsource(fn).startswith(f"def {fn.__name__}(")
    st_ = ctl.initial_state()
    with pytest.raises(TypeError) as info:
        ctl.step(st_, 0.0, None, [0.0], [0.0], [0.0])  # no state: fails inside the tick
    frames = traceback.extract_tb(info.value.__traceback__)
    generated = [f for f in frames if f.filename.startswith("<hil.dobc tick")]
    assert generated and generated[-1].line  # the line's text, not an empty one
