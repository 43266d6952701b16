"""The tail-map finding's mechanism, as docs/controller.md (Robustness) states it, measured on
the linearised sampled loop (benchmarks/loop_modes.py) and on the plant: with a true tail
slope a quarter of the model's and the design before the fix (:data:`OLD`: an estimator that
predicts with the model's map, the paper's mu on both axes), the observer's gain-recovery loop
leaves the yaw lightly damped (zeta 0.017 against 0.17 without the observer); an estimator
that knows the true map restores the damping, and so does the default design (the estimator
learns the tail's thrust gain, the yaw observer sits below the crossover). Each check fails
if the mechanism is not what the docs say."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from runtime_support import SIM1, cli

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import loop_modes  # noqa: E402

TAIL = ["truth.tail.a=0.10", "truth.tail.b_pos=0.13", "truth.tail.b_neg=0.13"]
OLD = ["estimator.thrust_gain_rate=0", "controller.mu=20"]
"""The design before issue 15's fix: the estimator predicting with the model's map, the
paper's observer gain on both axes."""


def yaw_zeta(sets, est_sets=(), seconds: float = 150.0) -> float:
    _, residual, out = loop_modes.modes(SIM1, list(sets), list(est_sets), seconds)
    assert residual < 1e-6  # at an equilibrium: the linearisation means something
    return min(zeta for s, zeta, axis in out
               if axis == "yaw" and abs(s.imag) > 1e-6 and abs(s) < 30)


@pytest.fixture(scope="module")
def zetas():
    return {
        "nominal": yaw_zeta(OLD),
        "tail": yaw_zeta([*TAIL, *OLD], seconds=450.0),  # zeta 0.017: it takes long to settle
        "tail, no observer": yaw_zeta([*TAIL, *OLD, "controller.disturbance_observer=false"]),
        "tail, estimator knows the map": yaw_zeta([*TAIL, *OLD], ["plant.tail.a=0.10",
                                                                  "plant.tail.b_pos=0.13",
                                                                  "plant.tail.b_neg=0.13"]),
        "tail, thrust-gain estimate": yaw_zeta(TAIL),
        "nominal, thrust-gain estimate": yaw_zeta([]),
    }


def test_the_observer_leaves_the_mismatched_yaw_lightly_damped(zetas):
    assert zetas["nominal"] > 0.5, zetas
    assert zetas["tail"] < 0.05, zetas
    assert zetas["tail, no observer"] > 3 * zetas["tail"], zetas


def test_an_estimator_that_knows_the_true_map_restores_the_damping(zetas):
    assert zetas["tail, estimator knows the map"] > 0.1, zetas


def test_the_thrust_gain_estimate_restores_it_too_and_keeps_the_nominal_damping(zetas):
    assert zetas["tail, thrust-gain estimate"] > 0.1, zetas
    assert zetas["nominal, thrust-gain estimate"] > 0.5, zetas


def _yaw(*extra: str) -> float:
    code, out, err = cli("simulate", SIM1, "--no-record", "--json", "--window", "50:60",
                         *[a for o in (*TAIL, *extra) for a in ("--set", o)])
    assert code == 0, err
    return json.loads(out)["windows"][0]["yaw"]["max_abs_err_deg"]


def test_on_the_plant_the_observer_was_worse_than_without_it_in_the_tail_map_case():
    """The finding itself, with the estimator predicting with the model's map: over [50, 60) s
    of paper_sim1 the yaw error with the observer is several times the error without it
    (0.879 against 0.176 deg)."""
    with_observer, without = _yaw(*OLD), _yaw(*OLD, "controller.disturbance_observer=false")
    assert with_observer > 3 * without, (with_observer, without)


def test_with_the_fix_the_observer_is_no_worse_than_without_it():
    """Issue 15's target with the default design: one encoder count (0.088 deg) with the
    observer, as without it (the same estimator); 0.176 without it before the fix."""
    with_observer = _yaw()
    assert with_observer <= 0.1
    assert with_observer <= _yaw("controller.disturbance_observer=false") + 1e-9
    assert with_observer < _yaw(*OLD, "controller.disturbance_observer=false")
