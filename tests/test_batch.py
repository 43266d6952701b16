"""The batch simulator against ``hil simulate``, point by point: the same counts and the same
commands at every tick (bit for bit), the same report (exactly with ``exact_metrics``, to the
last bits of a sum without), the same failures, and a failed point leaves the others alone.

Every comparison here is with ``hil.simulate.simulate`` of the same config run on its own
(the reference), never with stored numbers; durations are short (a second or a few) so that
each test takes seconds; the 60 s figures are the benchmark's (benchmarks/bench_sweep.py).
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from hil import build
from hil.batch import sensors as batch_sensors
from hil.batch.control import ControllerArrays, DobcConstants
from hil.batch.model import NominalArrays
from hil.batch.run import _Batch, batch_key, simulate_batch
from hil.batch.sensors import NoiseStreams, python_mt_state
from hil.build import load_config
from hil.errors import RunError
from hil.report import RunMetrics
from hil.simulate import simulate
from hil.trms_control import trms_steps

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")
SIM2 = str(ROOT / "configs" / "paper_sim2.yaml")
EXP1 = str(ROOT / "configs" / "paper_exp1.yaml")


# --- the two ways of running one point -------------------------------------------------------

def scalar(cfg, windows=(), inject=None):
    """``hil simulate`` of ``cfg``: its report (with ``failed``) and, per tick, the counts, the
    command (mV on the wire) and the doubles (the true plant state, the estimate, the
    controller's requested input). ``inject(k, plant)`` may change the plant at a tick."""
    counts, mv, doubles = [], [], []

    def on_tick(k, pipe, c, mv_eff, plant):
        if inject is not None:
            inject(k, plant)
        counts.append(c)
        mv.append(pipe.mv)
        doubles.append((*plant.x, *pipe.x_hat, *pipe.ctl_state.u_requested))

    metrics = RunMetrics(cfg["scenario.rate_hz"], list(windows), cfg["plant.input_limit_v"])
    failed = None
    try:
        simulate(cfg, on_tick, metrics)
    except RunError as exc:
        failed = str(exc)
    rep = metrics.report(cfg.name)
    rep["failed"] = failed
    return (rep, np.array(counts, dtype=np.int64), np.array(mv, dtype=np.int64),
            np.array(doubles, dtype=np.float64))


def batched(cfgs, windows=(), exact=False, before_tick=None):
    """The batch of ``cfgs``: per point what :func:`scalar` gives."""
    b = _Batch(list(cfgs), windows, exact)
    log = []

    def on_tick(k, b):
        x_hat = b.loop.x_true if b.ideal else b.est.x
        log.append((b.alive.copy(), b.loop.counts.copy(), b.loop.mv_wire.copy(),
                    np.concatenate([b.loop.x, x_hat, b.ctl.v2])))

    with np.errstate(all="ignore"):
        reports = b.run(on_tick, before_tick)
    out = []
    for i in range(len(cfgs)):
        rows = [[a[:, np.flatnonzero(alive == i)[0]] for a in arrays]
                for alive, *arrays in log if i in alive]
        counts, mv, doubles = (np.array(col) for col in zip(*rows))
        out.append((reports[i], counts.astype(np.int64), mv.astype(np.int64), doubles))
    return out


def flat(d, prefix=""):
    """``{dotted key: leaf}`` of a report."""
    if isinstance(d, dict):
        return {k: v for key, val in d.items() for k, v in flat(val, f"{prefix}{key}.").items()}
    if isinstance(d, list):
        return {k: v for i, val in enumerate(d) for k, v in flat(val, f"{prefix}{i}.").items()}
    return {prefix[:-1]: d}


def assert_same_run(ref, got, exact):
    """At every tick the counts, the commands and the doubles (true state, estimate, requested
    input) are equal, bit for bit; the report is equal (``exact``), or equal but for the last
    bits of its sums (errors to 1e-9 deg, everything else to 1e-12 relative)."""
    rep, counts, mv, doubles = ref
    brep, bcounts, bmv, bdoubles = got
    assert counts.shape == bcounts.shape, "the runs stopped at different ticks"
    for what, a, b in (("counts", counts, bcounts), ("commands", mv, bmv),
                       ("states", doubles.view(np.int64), bdoubles.view(np.int64))):
        k = np.flatnonzero((a != b).any(axis=1))
        assert not len(k), f"the {what} part ways at tick {k[0]}"
    if exact:
        assert brep == rep
        return
    a, b = flat(rep), flat(brep)
    assert a.keys() == b.keys()
    for key, v in a.items():
        w = b[key]
        if isinstance(v, float) and v is not None and w is not None:
            tol = 1e-9 if key.endswith("_deg") or key.endswith("_deg_s") else 0.0
            assert w == pytest.approx(v, rel=1e-12, abs=tol), key
        else:
            assert w == v, key


def load(path, *sets):
    return load_config(path, list(sets))


# --- the arithmetic the batch relies on ------------------------------------------------------

def test_numpy_sin_cos_sqrt_are_the_c_librarys_and_log_is_not_relied_on():
    """The batch calls numpy's sin, cos and sqrt where the scalar path calls math's: they must
    give the same bits. numpy's log differs from math.log in the last bit for some arguments
    (measured on this machine; it may not elsewhere), which is why the noise has an exact
    path (next tests)."""
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-4.0, 4.0, 100_000), rng.uniform(0.0, 2 * math.pi, 50_000),
                        rng.uniform(-1e-3, 1e-3, 20_000), [0.0, -0.0, math.pi / 2]])
    for f, g in ((np.sin, math.sin), (np.cos, math.cos)):
        assert (f(x).view(np.int64) == np.array([g(v) for v in x]).view(np.int64)).all()
    y = np.abs(x) + 1e-300
    assert (np.sqrt(y) == np.array([math.sqrt(v) for v in y])).all()
    u = 1.0 - rng.random(50_000)
    ulps = np.abs(np.log(u).view(np.int64) - np.array([math.log(v) for v in u]).view(np.int64))
    assert ulps.max() <= 4  # within the margin the exact path assumes (far inside it)


@pytest.mark.parametrize("seed", [0, 1, 12345, 2**32 - 1, 2**32, 2**40 + 7, 2**70 + 5])
def test_each_points_noise_is_pythons_gauss_sequence(seed):
    """Python seeds MT19937 with init_by_array of the seed's 32-bit words; the stream copies
    that state (numpy's own array seeding squeezes a one-word seed to an int and uses
    init_genrand, a different sequence). The doubles are Python's bit for bit, the exact
    noise is random.gauss's bit for bit, the numpy noise within a few ulps of it."""
    key, pos = python_mt_state(seed)
    rs = np.random.RandomState()
    rs.set_state(("MT19937", key, pos))
    r = random.Random(seed)
    assert (rs.random_sample(4000) == np.array([r.random() for _ in range(4000)])).all()
    words = [(seed >> (32 * i)) & 0xFFFFFFFF for i in range(max(1, -(-seed.bit_length() // 32)))]
    seeded = np.random.RandomState(np.array(words, dtype=np.uint32)).random_sample(8)
    first = np.array([random.Random(seed).random()])
    # numpy's own array seeding is init_by_array too, but squeezes a one-word array to an
    # int and runs init_genrand: Python's sequence only from two words on.
    assert (seeded[0] == first[0]) == (len(words) > 1)
    sigma = 2.0
    streams = NoiseStreams([seed, seed + 1], [sigma, 0.5], block=64)
    r0, r1 = random.Random(seed), random.Random(seed + 1)
    for _ in range(150):
        nz = streams.next().copy()
        for p, (rr, sg) in enumerate(((r0, sigma), (r1, 0.5))):
            tail, main = rr.gauss(0.0, sg), rr.gauss(0.0, sg)
            assert streams.exact(0, p) == tail and streams.exact(1, p) == main
            assert nz[0, p] == pytest.approx(tail, rel=1e-15, abs=1e-300)
            assert nz[1, p] == pytest.approx(main, rel=1e-15, abs=1e-300)


def test_every_reading_through_the_exact_path_gives_the_same_run(monkeypatch):
    """With a margin that sends every tacho reading through the exact logarithm, the run is
    the same as ``hil simulate``'s (so the exact path computes what the scalar sensor does),
    and so it is with the normal margin (the numpy path agrees wherever it is used)."""
    cfgs = [load(SIM1, "scenario.duration_s=0.5", f"scenario.seed={s}") for s in (1, 9)]
    refs = [scalar(c) for c in cfgs]
    for got, ref in zip(batched(cfgs, exact=True), refs):
        assert_same_run(ref, got, exact=True)
    monkeypatch.setattr(batch_sensors, "MARGIN_COUNTS", 0.6)
    b = _Batch(cfgs, (), True)
    assert (b.sensors.THR < 0).all()
    with np.errstate(all="ignore"):
        reports = b.run()
    assert b.sensors.exact_readings == 2 * len(cfgs) * cfgs[0].ticks
    assert reports == [r[0] for r in refs]


def test_the_controller_constants_are_the_dobc_controllers():
    """DobcConstants computes what DobcController computes, bit for bit, for varied gains
    and structures, and the batch controller built from either is the same."""
    cfgs = [load(SIM1, "controller.gamma=17.3", "controller.mu=[33.1, 7.5]",
                 "controller.A1=[1.1, 2.3]", "controller.A2=[3.7, 5.2]",
                 "controller.A3=[9.5, 12.25]", "controller.Lambda2=[0.7, 1.9]"),
            load(SIM1, "controller.disturbance_observer=false", "controller.integrator=false",
                 "controller.observer_input=virtual", "scenario.rate_hz=500")]
    for cfg in cfgs:
        real = build.controller(cfg)
        p = build.plant_params(cfg, check=False)
        c = cfg["controller"]
        lim = p.input_limit_v
        mine = DobcConstants(trms_steps(p, build.trms_gains(cfg), c["disturbance_observer"],
                                        c["integrator"]), c["gamma"], cfg.sample_time_s,
                             (-lim, -lim), (lim, lim), c["observer_input"],
                             c["saturation_compensation"])
        for name in ("_af", "_kf", "_ae", "_be", "_ao", "_co", "u_min", "u_max", "Ts",
                     "virtual_observer", "saturation_compensation", "N"):
            assert getattr(mine, name) == getattr(real, name), name
        a = ControllerArrays([real], NominalArrays([p]))
        b = ControllerArrays([mine], NominalArrays([p]))
        for name, v in vars(a).items():
            if isinstance(v, np.ndarray):
                assert (v == getattr(b, name)).all(), name


# --- agreement with hil simulate -------------------------------------------------------------

SIM1_POINTS = [
    (),
    ("controller.gamma=25",),
    ("controller.mu=[0.15, 45]", "scenario.seed=11"),  # the observer gain per axis
    ("controller.Lambda2=[2.5, 0.5]", "controller.A2=[5, 6]"),
    ("estimator.bandwidth_rad_s=9",),
    ("truth.main.a=0.65", "truth.l_cb=0.27", "truth.tail.time_constant_s=0.45"),
    ("truth.m_cb=0.075", "scenario.seed=123456789012"),
    ("controller.A2=[100, 100]",),                 # the loop goes unstable: a pitch limit
    ("limits.rate_deg_s=40",),                     # the estimated rate crosses its limit
]


@pytest.mark.parametrize("exact", [True, False])
def test_paper_sim1_points_agree_with_hil_simulate_tick_by_tick(exact):
    """Gains, estimator bandwidth, true-plant parameters, seeds and limits varied in one
    batch of paper_sim1 (6 s): every point's counts and commands are hil simulate's at every
    tick, its report is (exactly, or to the last bits of its sums), the points that cross a
    limit stop where hil simulate stops with its message, and the loop regulates."""
    windows = [(0.0, 0.2), (2.5, 4.0), (5.0, 6.0)]
    cfgs = [load(SIM1, "scenario.duration_s=6", *s) for s in SIM1_POINTS]
    assert len({batch_key(c) for c in cfgs}) == 1
    got = batched(cfgs, windows, exact)
    for cfg, g in zip(cfgs, got):
        assert_same_run(scalar(cfg, windows), g, exact)
    reps = [g[0] for g in got]
    assert [r["failed"] is not None for r in reps] == [False] * 7 + [True] * 2
    assert "outside limits.pitch_deg" in reps[7]["failed"]
    assert "beyond limits.rate_deg_s" in reps[8]["failed"]
    assert reps[7]["ticks"] < 6000 and reps[8]["ticks"] < 6000
    for r in reps[:7]:  # closed loop: from 60 deg yaw the error shrinks by two orders
        assert r["windows"][0]["yaw"]["max_abs_err_deg"] > 59.0
        # (1.14 deg at most: the point with the 0.45 s tail lag; 0.97 before issue 15's fix)
        assert r["windows"][2]["yaw"]["max_abs_err_deg"] < 1.2
        assert r["ticks"] == 6000


def test_a_failed_point_does_not_disturb_the_others():
    """The same points with and without a failing neighbour (and in another order) give the
    same reports, exactly; the failing point alone gives its own."""
    ok = [load(SIM1, "scenario.duration_s=2.5", s) for s in ("controller.gamma=12",
                                                              "controller.mu=30")]
    bad = load(SIM1, "scenario.duration_s=2.5", "limits.pitch_deg=[-35, 70]")
    with_bad = simulate_batch([ok[0], bad, ok[1]], [(1.0, 2.0)], exact_metrics=True)
    without = simulate_batch(ok[::-1], [(1.0, 2.0)], exact_metrics=True)
    alone = simulate_batch([bad], [(1.0, 2.0)], exact_metrics=True)
    assert with_bad[1]["failed"] is not None and with_bad[1]["ticks"] < 2500
    assert with_bad[0] == without[1] and with_bad[2] == without[0]
    assert with_bad[1] == alone[0]


def test_a_diverging_plant_stops_that_point_as_hil_simulate_does():
    """A true state that is no longer finite (its yaw rate, here set to inf at tick 700:
    the counts stay finite) stops the point with hil simulate's reason at that tick; the
    other point runs to the end unchanged."""
    cfgs = [load(SIM1, "scenario.duration_s=1.5", s) for s in ("scenario.seed=4",
                                                                "controller.gamma=14")]

    def inject(k, plant):
        if k == 700:
            plant.x = (plant.x[0], plant.x[1], math.inf, *plant.x[3:])

    def before_tick(k, b):
        if k == 700:
            b.loop.x[2, 1] = math.inf

    refs = [scalar(cfgs[0]), scalar(cfgs[1], inject=inject)]
    got = batched(cfgs, exact=True, before_tick=before_tick)
    for ref, g in zip(refs, got):
        assert_same_run(ref, g, exact=True)
    assert got[1][0]["failed"] == ("t = 0.700 s: the plant state is no longer finite "
                                   "(diverged); motors commanded to 0 V")
    assert got[0][0]["failed"] is None and got[0][0]["ticks"] == 1500


def _yaml(tmp_path, name, text):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return str(path)


STRUCTURES = {
    "no observer, no integrator": (SIM1, ["controller.disturbance_observer=false",
                                          "controller.integrator=false"]),
    "virtual observer input, no anti-windup": (SIM1, ["controller.observer_input=virtual",
                                                      "controller.saturation_compensation="
                                                      "false"]),
    "nominal estimator model, no dead band": (SIM1, ["estimator.model=nominal",
                                                     "estimator.deadband_counts=0"]),
    "no monitor, two RK4 substeps": (SIM1, ["monitor.enabled=false", "plant.rk4_substeps=2"]),
    "ideal sensors": (SIM1, ["sensors.ideal=true"]),
    "no tacho noise": (SIM1, ["sensors.tacho_noise_rad_s=0"]),
    "sinusoid reference": (SIM2, []),
    "pitch load from rest": (EXP1, ["scenario.disturbances.0.from_s=0.6"]),
    "paper-authority preset, 500 Hz": (SIM1, ["plant.preset=paper-authority",
                                              "scenario.rate_hz=500"]),
    "rig wired the other way round": (SIM1, [
        "rig.enc_yaw.sign=-1", "rig.enc_pitch.sign=-1", "rig.tacho_tail.sign=-1",
        "rig.out_main.sign=-1", "rig.out_tail.sign=-1", "rig.enc_pitch.zero.kind=rest",
        "rig.enc_yaw.zero.kind=power_on", "rig.enc_yaw.zero.angle_deg=60"]),
    "polynomial true tail rotor": (SIM1, ["truth.tail.kind=polynomial",
                                          "truth.tail.coeffs=[-0.1, 0.58, 0.4, 0.0]"]),
    "no thrust-gain estimate": (SIM1, ["estimator.thrust_gain_rate=0"]),
    "thrust-gain estimate on both rotors, mismatched tail": (SIM1, [
        "estimator.thrust_gain_rate=[3, 0.5]", "truth.tail.a=0.10", "truth.tail.b_pos=0.13",
        "truth.tail.b_neg=0.13", "estimator.model=nominal"]),
}
"""Code paths the paper_sim1 batch does not take, each a batch of three points that differ in
numeric values (a gain, a seed, the true plant, the reference or the disturbance)."""

VARY = {
    "sinusoid reference": ["scenario.reference.yaw.amplitude_rad=0.3",
                           "scenario.reference.pitch.phase_rad=0.4"],
    "pitch load from rest": ["scenario.disturbances.0.torque_nm=-0.03",
                             "scenario.disturbances.0.from_s=0.25"],
    "thrust-gain estimate on both rotors, mismatched tail": [
        "estimator.thrust_gain_rate=[30, 0]", "estimator.thrust_gain_rate=[300, 2]"],
}


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_other_code_paths_agree_with_hil_simulate(name):
    path, sets = STRUCTURES[name]
    base = ["scenario.duration_s=1.2", *sets]
    vary = VARY.get(name, ["controller.gamma=16", "truth.f_v=0.007"])
    cfgs = [load(path, *base), load(path, *base, vary[0], "scenario.seed=8"),
            load(path, *base, vary[1], "controller.mu=26")]
    assert len({batch_key(c) for c in cfgs}) == 1
    for cfg, g in zip(cfgs, batched(cfgs, [(0.5, 1.0)], exact=True)):
        assert_same_run(scalar(cfg, [(0.5, 1.0)]), g, exact=True)


def test_steps_references_that_differ_per_point(tmp_path):
    """Stepped references switch at each point's own times."""
    text = ("scenario:\n  duration_s: 1.5\n  initial: {yaw_deg: 0, pitch_deg: -20}\n"
            "  reference: {kind: steps, points: [[0, 0, -10], [%s, 10, 0], [%s, -5, 5]]}\n")
    cfgs = [load_config(_yaml(tmp_path, f"s{i}", text % times))
            for i, times in enumerate([(0.4, 1.0), (0.55, 1.25), (0.4, 0.9)])]
    for cfg, g in zip(cfgs, batched(cfgs, exact=True)):
        assert_same_run(scalar(cfg), g, exact=True)


def test_a_stuck_sensor_alarm_is_hil_simulates():
    """Monitors tight enough to alarm on a healthy beam (an encoder's, a tacho's) stop those
    points with the scalar monitor's message at the same tick; the default one runs on."""
    cfgs = [load(SIM1, "scenario.duration_s=2", *s) for s in (
        ("monitor.encoder_threshold_deg=0.01", "monitor.min_frozen_s=0.01"),
        ("monitor.tacho_threshold_fraction=0.001", "monitor.min_frozen_s=0"),
        ())]
    got = batched(cfgs, exact=True)
    for cfg, g in zip(cfgs, got):
        assert_same_run(scalar(cfg), g, exact=True)
    failed = [g[0]["failed"] for g in got]
    assert "sensor fault: enc_pitch looks stuck" in failed[0]
    assert "sensor fault: tacho_tail looks stuck" in failed[1]
    assert failed[2] is None


def test_batch_key_separates_code_paths_only():
    base = load(SIM1)
    same = [load(SIM1, s) for s in ("controller.gamma=30", "truth.l_cb=0.3",
                                    "scenario.seed=3", "estimator.bandwidth_rad_s=7",
                                    "scenario.disturbances.0.fraction=0.3",
                                    "estimator.thrust_gain_rate=[2, 0]")]
    assert all(batch_key(c) == batch_key(base) for c in same)
    other = [load(SIM1, *s) for s in (
        ("controller.integrator=false",), ("sensors.ideal=true",), ("scenario.duration_s=30",),
        ("monitor.enabled=false",), ("estimator.model=nominal",),
        ("estimator.thrust_gain_rate=0",),
        ("truth.tail.kind=polynomial", "truth.tail.coeffs=[0.2, 0.4, 0]"))]
    keys = {batch_key(c) for c in other}
    assert len(keys) == len(other) and batch_key(base) not in keys
    with pytest.raises(ValueError, match="point 1 cannot run in a batch with point 0: its "
                                         "controller"):
        simulate_batch([base, other[0]])
    assert simulate_batch([]) == []


def test_exact_metrics_hand_over_every_points_blocks_in_chunks():
    """Past the first 64 points (the chunks the full blocks are handed over in) each point's
    report is still hil simulate's exactly; the default metrics agree with the exact ones."""
    cfgs = [load(SIM1, "scenario.duration_s=1.1", f"scenario.seed={s}",
                 f"controller.gamma={8 + s / 10}") for s in range(70)]
    exact = simulate_batch(cfgs, [(0.2, 1.05)], exact_metrics=True)
    fast = simulate_batch(cfgs, [(0.2, 1.05)])
    for i in (0, 63, 64, 69):
        assert exact[i] == scalar(cfgs[i], [(0.2, 1.05)])[0]
    for e, f in zip(exact, fast):
        a, b = flat(e), flat(f)
        assert a.keys() == b.keys()
        assert all(b[k] == pytest.approx(v, rel=1e-12) for k, v in a.items()
                   if isinstance(v, float))


def test_inertia_scales_nominal_and_true_agree_with_hil_simulate():
    """The beam's inertia scales (the true plant's and the controller's model's), with the
    Lagrangian centrifugal term that scales with the yaw inertia: every point is hil
    simulate's bit for bit at every tick, and the scales do change the run."""
    base = ["scenario.duration_s=1.5", "plant.centrifugal_term=lagrangian"]
    cfgs = [load(SIM1, *base),
            load(SIM1, *base, "truth.yaw_inertia_scale=1.3", "truth.pitch_inertia_scale=0.7"),
            load(SIM1, *base, "truth.yaw_inertia_scale=0.72", "truth.pitch_inertia_scale=1.29",
                 "scenario.seed=8"),
            load(SIM1, *base, "plant.yaw_inertia_scale=1.1", "plant.pitch_inertia_scale=0.9",
                 "truth.pitch_inertia_scale=1.2")]
    assert len({batch_key(c) for c in cfgs}) == 1
    got = batched(cfgs, [(0.5, 1.5)], exact=True)
    for cfg, g in zip(cfgs, got):
        assert_same_run(scalar(cfg, [(0.5, 1.5)]), g, exact=True)
    states = [g[3] for g in got]
    for other in states[1:]:
        assert not np.array_equal(other[-1, :6], states[0][-1, :6])
