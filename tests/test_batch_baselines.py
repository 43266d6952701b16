"""The batch simulator's baselines (``hil.batch.baselines``) against ``hil simulate``, point by
point, as ``tests/test_batch.py`` holds the backstepping kinds: every point's counts, commands
and doubles (the true state, the estimate, the requested input) are the scalar run's at every
tick, bit for bit, its report is ``hil simulate``'s exactly, and the points that fail stop
where and as the scalar run stops. Every comparison is with the same config run on its own,
never with stored numbers; durations are a few seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_batch import SIM1, SIM2, assert_same_run, batched, load, scalar

from hil import build
from hil.batch import BATCH_KINDS, batch_key, simulate_batch, supports
from hil.batch.baselines import HoldArrays, LqrArrays, PidArrays

PID_POINTS = [
    (),
    ("controller.pid.kp=[1.5, 0.4]", "controller.pid.kd=[2.0, 3.1]"),
    ("controller.pid.ki=[0.5, 0.8]", "controller.pid.tracking_s=[0.0004, 0.3]",
     "scenario.seed=11"),                           # a tracking time below the tick
    ("controller.pid.feedforward=false", "controller.pid.derivative_filter_s=[0.05, 0.004]"),
    ("controller.pid.ki=[0, 0]", "truth.main.a=0.65", "truth.l_cb=0.27"),
    ("estimator.bandwidth_rad_s=9", "truth.tail.time_constant_s=0.45"),
    ("controller.pid.kp=[1.08, 12]", "controller.pid.kd=[1.57, 0]"),   # oscillates
    ("limits.pitch_deg=[-31, 70]",),                 # the first sag crosses a pitch limit
]

LQR_POINTS = [
    (),
    ("controller.lqr.q_angle=[40, 300]", "controller.lqr.r=[0.5, 2]"),
    ("controller.lqr.q_rate=[2, 0.5]", "controller.lqr.q_rotor=[0.3, 0.1]",
     "scenario.seed=11"),
    ("controller.lqr.q_integral=[30, 0.5]", "controller.lqr.hover_pitch_deg=5"),
    ("truth.main.a=0.65", "truth.l_cb=0.27", "truth.tail.time_constant_s=0.45"),
    ("limits.rate_deg_s=40",),                       # the estimated rate crosses its limit
]


@pytest.mark.parametrize("kind,points,failing", [("pid", PID_POINTS, 1), ("lqr", LQR_POINTS, 1)])
def test_paper_sim1_points_agree_with_hil_simulate_tick_by_tick(kind, points, failing):
    """Gains (pid: a tracking time shorter than the tick, no feed-forward, no integral;
    lqr: every weight and the hover), the estimator, the true plant, seeds and limits varied
    in one batch of paper_sim1 (6 s): each point is its hil simulate run, bit for bit, with
    the same report; the last point(s) fail as the scalar ones do, the others regulate."""
    windows = [(0.0, 0.2), (2.5, 4.0), (5.0, 6.0)]
    cfgs = [load(SIM1, f"controller.kind={kind}", "scenario.duration_s=6", *s) for s in points]
    assert len({batch_key(c) for c in cfgs}) == 1 and all(supports(c) for c in cfgs)
    got = batched(cfgs, windows, exact=True)
    refs = [scalar(cfg, windows) for cfg in cfgs]
    for ref, g in zip(refs, got):
        assert_same_run(ref, g, exact=True)
    reps = [g[0] for g in got]
    assert [r["failed"] is not None for r in reps] == [False] * (len(points) - failing) \
        + [True] * failing
    for r in reps[:-failing]:
        assert r["ticks"] == 6000
        assert r["windows"][0]["yaw"]["max_abs_err_deg"] > 59.0
    assert reps[-1]["ticks"] < 6000
    # The face the sweep uses gives the same reports.
    assert simulate_batch(cfgs, windows, exact_metrics=True) == [r[0] for r in refs]


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_sinusoids_recompute_the_hold_every_tick_as_the_scalar_does(kind):
    """paper_sim2 (the reference pitch moves every tick: the vectorised hold each tick), with
    per-point references and gains."""
    vary = {"pid": ["controller.pid.kp=[1.3, 0.2]", "controller.pid.feedforward=false"],
            "lqr": ["controller.lqr.q_angle=[80, 200]", "controller.lqr.r=[0.3, 5]"]}[kind]
    base = [f"controller.kind={kind}", "scenario.duration_s=2"]
    cfgs = [load(SIM2, *base), load(SIM2, *base, vary[0], "scenario.seed=8",
                                    "scenario.reference.pitch.amplitude_rad=0.25"),
            load(SIM2, *base, vary[1], "scenario.reference.pitch.phase_rad=0.7")]
    assert len({batch_key(c) for c in cfgs}) == 1
    for cfg, g in zip(cfgs, batched(cfgs, [(0.5, 2.0)], exact=True)):
        assert_same_run(scalar(cfg, [(0.5, 2.0)]), g, exact=True)


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_a_polynomial_main_rotor_is_inverted_per_point_by_the_scalar_bisection(kind):
    """A polynomial nominal main rotor (a batch key of its own): the hold is each point's
    scalar bisection, and the runs are still hil simulate's."""
    poly = ["plant.main.kind=polynomial", "plant.main.coeffs=[0.05, 0.1, 0.65, 0.0]"]
    base = [f"controller.kind={kind}", "scenario.duration_s=1.2", *poly]
    cfgs = [load(SIM2, *base), load(SIM2, *base, "scenario.reference.pitch.offset_rad=0.1"),
            load(SIM2, *base, "scenario.seed=5")]
    assert len({batch_key(c) for c in cfgs}) == 1
    b = batched(cfgs, [(0.2, 1.2)], exact=True)
    for cfg, g in zip(cfgs, b):
        assert_same_run(scalar(cfg, [(0.2, 1.2)]), g, exact=True)


def test_the_vectorised_hold_is_the_scalar_hold_bit_for_bit():
    """Over pitches across and beyond the reachable range (the saturated ends included) and
    main rotors that differ per point, HoldArrays is each point's hold_voltage, bit for bit."""
    from hil.baselines.pid import hold_voltage

    cfgs = [load(SIM1, *s) for s in ((), ("plant.main.a=0.6", "plant.main.b_pos=0.2"),
                                     ("plant.main.thrust_scale=1.3", "plant.l_cb=0.2"))]
    params = [build.plant_params(c) for c in cfgs]
    holds = [hold_voltage(p) for p in params]
    arrays = HoldArrays(params, holds)
    assert arrays.vector
    rng = np.random.default_rng(7)
    for pitch in np.concatenate([rng.uniform(-1.6, 1.6, 400), [0.0, -0.0, 1.5, -1.5]]):
        with np.errstate(invalid="ignore"):      # out of reach: a NaN root, then the limit
            got = arrays.at(np.full(3, pitch)).copy()
        want = np.array([h(float(pitch)) for h in holds])
        assert (got.view(np.int64) == want.view(np.int64)).all(), pitch
    with np.errstate(invalid="ignore"):
        ends = arrays.at(np.array([1.4, -1.4, 0.0]))
    assert ends[0] == params[0].input_limit_v and ends[1] == -params[1].input_limit_v


def test_the_baselines_are_batch_kinds_with_their_own_arrays():
    assert {"pid", "lqr"} <= set(BATCH_KINDS)
    from hil.batch.run import _Batch

    for kind, cls in (("pid", PidArrays), ("lqr", LqrArrays)):
        b = _Batch([load(SIM1, f"controller.kind={kind}", "scenario.duration_s=0.1")], (),
                   True)
        assert isinstance(b.ctl, cls)
    pid, lqr = (load(SIM1, f"controller.kind={k}") for k in ("pid", "lqr"))
    assert batch_key(pid) != batch_key(lqr)
    with pytest.raises(ValueError, match="controller"):
        simulate_batch([pid, lqr])
