"""The stuck-sensor plausibility monitor (hil/monitor.py) in closed loop on the plant
(hil/monitor_eval.py): a stuck encoder or tacho is found and named before the truth is 15° /
30 % of full scale away from the frozen reading; healthy runs, also on perturbed plants, raise
nothing; the state record copies; the config keys are checked.

Everything is measured on the true plant state. The full matrix (36 stuck cases, 80 perturbed
plants) is ``python -m benchmarks monitor_detection``.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hil import build
from hil.build import load_config
from hil.errors import ConfigError
from hil.monitor import SENSOR_NAMES, MonitorSettings, PlausibilityMonitor
from hil.monitor_eval import BOUND_DEG, BOUND_FS, perturbed_params, run_case

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def cfg_of(name: str, *overrides: str):
    return load_config(CONFIGS / f"{name}.yaml", overrides)


def assert_found_in_time(r, sensor: str) -> None:
    """The monitor named ``sensor`` and fired before the truth reached the bound, which it
    did reach within the run (else the case proves nothing)."""
    assert r.failed is None, r.failed
    assert r.bound_s is not None, f"the truth never left the bound (max {r.max_dist:.1f})"
    assert r.alarm_s is not None, f"no alarm; the truth reached the bound at {r.bound_s} s"
    assert r.alarm_sensor == sensor, r.alarm
    assert r.alarm_s < r.bound_s, (r.alarm_s, r.bound_s, r.alarm)
    assert r.alarm.startswith(f"{sensor} looks stuck") and "\n" not in r.alarm


# --- detection ---------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario, sensor, stuck_at_s, duration_s", [
    ("paper_sim2", "enc_yaw", 20.0, 23.0),     # tracking: the beam keeps being driven
    ("paper_sim2", "enc_pitch", 20.0, 27.0),
    # regulation: the beam was still turning (at 5 s, with issue 15's slow yaw observer, the
    # beam has settled and a stuck yaw encoder lets it drift 3 deg at most in 7 s: no hazard)
    ("paper_sim1", "enc_yaw", 4.0, 11.0),
    ("paper_sim1", "enc_pitch", 5.0, 7.0),
])
def test_stuck_encoder_found_and_named_before_the_truth_is_15_deg_away(scenario, sensor,
                                                                         stuck_at_s, duration_s):
    r = run_case(cfg_of(scenario), stuck=sensor, stuck_at_s=stuck_at_s, duration_s=duration_s)
    assert_found_in_time(r, sensor)
    assert r.unit == "deg" and r.dist_at_alarm < BOUND_DEG
    # The reason says where the reading stayed and how far the model puts the beam.
    assert "°" in r.alarm and "away" in r.alarm


@pytest.mark.parametrize("sensor, reference", [
    # A pitch step of 20° at 8 s takes 36 % more main thrust; a yaw step of 60° slams the
    # tail rotor.
    ("tacho_main", "{kind: steps, points: [[0, 0, 0], [8, 0, 20]]}"),
    ("tacho_tail", "{kind: steps, points: [[0, 0, 0], [8, 60, 0]]}"),
])
def test_stuck_tacho_found_and_named_before_the_truth_is_30_percent_away(sensor, reference):
    cfg = cfg_of("paper_sim2", f"scenario.reference={reference}", "scenario.duration_s=12")
    r = run_case(cfg, stuck=sensor, stuck_at_s=5.0)
    assert_found_in_time(r, sensor)
    assert r.unit == "%FS" and r.dist_at_alarm < 100 * BOUND_FS
    assert "rad/s" in r.alarm and "% of full scale" in r.alarm


def test_a_stuck_tacho_is_not_blamed_on_an_encoder():
    # paper_sim2's main rotor speed swings with the pitch reference: with its tacho stuck the
    # monitor must name the tacho, and the encoders keep moving.
    r = run_case(cfg_of("paper_sim2", "scenario.duration_s=12"), stuck="tacho_main",
                 stuck_at_s=5.0)
    assert r.failed is None
    assert r.alarm_sensor == "tacho_main", r.alarm
    assert r.dist_at_alarm >= 5.0  # the truth really had moved (% FS), not a noise artefact


# --- no false alarms ---------------------------------------------------------------------------

@pytest.mark.parametrize("scenario", ["paper_sim1", "paper_sim1_loe50", "paper_sim2",
                                      "paper_exp1", "paper_exp2"])
def test_no_alarm_on_the_paper_scenarios(scenario):
    cfg = cfg_of(scenario)
    longest = [0, 0]
    last, run = [None, None], [0, 0]

    def freezes(k, plant, pipe, counts, u, reason):
        for i in (0, 1):
            run[i] = run[i] + 1 if counts[i] == last[i] else 0
            last[i] = counts[i]
            longest[i] = max(longest[i], run[i])

    r = run_case(cfg, on_tick=freezes)
    assert r.failed is None and r.ticks == cfg.ticks
    assert r.alarm is None, r.alarm
    assert max(r.peak.values()) < 1.0
    if scenario == "paper_sim1":
        # The case a frozen-count check would get wrong: pitch stays on one count for > 20 s
        # (with the design before issue 15's fix; with the fix 2.6 s at most, and no alarm).
        longest[:], last[:], run[:] = [0, 0], [None, None], [0, 0]
        old = cfg_of(scenario, "estimator.thrust_gain_rate=0", "controller.mu=20")
        r = run_case(old, on_tick=freezes)
        assert r.alarm is None, r.alarm
        assert longest[1] * cfg.sample_time_s > 20.0, longest


@pytest.mark.parametrize("scenario, seed", [("paper_sim1", 5), ("paper_sim1", 19),
                                            ("paper_exp1", 5), ("paper_sim2", 11)])
def test_no_alarm_on_a_perturbed_plant_with_the_nominal_model(scenario, seed):
    # Every plant parameter off by up to ±20 % (seeded); controller, estimator and monitor
    # keep the nominal model. These seeds are among the closest calls of the benchmark.
    cfg = cfg_of(scenario)
    true_p, factors = perturbed_params(build.plant_params(cfg, check=False), seed)
    assert len(factors) == 17 + 2 * 6
    assert all(0.8 <= f <= 1.2 for f in factors.values())
    assert any(abs(f - 1.0) > 0.1 for f in factors.values())
    r = run_case(cfg, true_params=true_p)
    assert r.failed is None, r.failed
    assert r.alarm is None, r.alarm


def test_no_alarm_with_noise_free_tachos():
    # Without noise a healthy tacho's count stands still at a steady speed: the rotor model,
    # not the frozen count, decides.
    r = run_case(cfg_of("paper_sim1", "sensors.tacho_noise_rad_s=0"))
    assert r.failed is None and r.alarm is None, r.alarm


# --- the core ----------------------------------------------------------------------------------

def _samples(cfg, **kw):
    out = []
    run_case(cfg, on_tick=lambda k, plant, pipe, counts, u, reason: out.append(
        (k, tuple(pipe.si), tuple(u), list(pipe.x_hat))), **kw)
    return out


def _replay(mon, st, samples, steps=1):
    for k, si, u, xh in samples:
        reason = mon.update(st, k, si, u, xh, steps)
        if reason is not None:
            return k, reason
    return None


def test_state_copies_and_the_monitor_is_deterministic():
    cfg = cfg_of("paper_sim2", "scenario.duration_s=23")
    samples = _samples(cfg, stuck="enc_yaw", stuck_at_s=20.0)
    mon = build.monitor(cfg)
    first = _replay(mon, mon.initial_state(), samples)
    assert first is not None and first[1].startswith("enc_yaw")
    again = _replay(build.monitor(cfg), build.monitor(cfg).initial_state(), samples)
    assert again == first
    # A copy taken halfway goes on exactly as the original, and is independent of it.
    st = mon.initial_state()
    half = 20_200  # after the freeze at 20 s, before the alarm
    assert _replay(mon, st, samples[:half]) is None
    snap = st.copy()
    assert snap == st and snap is not st and snap.pred is not st.pred
    from_snap = _replay(mon, snap, samples[half:])
    assert snap != st  # the original did not move with the copy
    assert from_snap == _replay(mon, st, samples[half:]) == first


def test_lost_samples_still_find_the_stuck_encoder():
    cfg = cfg_of("paper_sim2", "scenario.duration_s=23")
    samples = _samples(cfg, stuck="enc_yaw", stuck_at_s=20.0)
    mon = build.monitor(cfg)
    found = _replay(mon, mon.initial_state(), samples[::3], steps=3)
    assert found is not None and found[1].startswith("enc_yaw")
    assert 20_000 < found[0] < 21_000


def test_the_alarm_latches():
    mon = PlausibilityMonitor(build.plant_params(cfg_of("paper_sim1"), check=False), 0.001,
                              MonitorSettings(min_frozen_s=0.0, decimation=1))
    st = mon.initial_state()
    x = [0.0, 0.0, 0.0, 0.0, 2.0, 2.0]
    assert mon.update(st, 0, (0.0, 0.0, 0.0, 0.0), (2.5, 2.5), x) is None
    reasons = [mon.update(st, k, (0.0, 0.0, 0.0, 0.0), (2.5, 2.5), x) for k in range(1, 400)]
    fired = [r for r in reasons if r is not None]
    assert fired and all(r == fired[0] for r in fired)
    assert fired[0].split(" ")[0] in SENSOR_NAMES


# --- config ------------------------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [
    ("monitor.encoder_threshold_deg", "0"),
    ("monitor.encoder_threshold_deg", "-3"),
    ("monitor.tacho_threshold_fraction", "1.5"),
    ("monitor.min_frozen_s", "-0.1"),
    ("monitor.disturbance_time_constant_s", "0"),
    ("monitor.decimation", "0"),
    ("monitor.decimation", "2.5"),
    ("monitor.enabled", "maybe"),
])
def test_a_bad_monitor_value_is_a_config_error_naming_the_key(key, value):
    with pytest.raises(ConfigError) as exc:
        cfg_of("paper_sim1", f"{key}={value}")
    assert exc.value.key == key


def test_an_unknown_monitor_key_is_refused():
    with pytest.raises(ConfigError) as exc:
        cfg_of("paper_sim1", "monitor.threshold=3")
    assert exc.value.key == "monitor.threshold"


def test_the_config_reaches_the_monitor():
    cfg = cfg_of("paper_sim1", "monitor.encoder_threshold_deg=7.5", "monitor.decimation=4",
                 "monitor.tacho_threshold_fraction=0.2")
    mon = build.monitor(cfg)
    assert mon.settings == MonitorSettings(7.5, 0.2, 0.2, 1.0, 4)
    assert math.isclose(mon.full_scale_rad_s[1], 282.0)
    assert build.monitor(cfg_of("paper_sim1", "monitor.enabled=false")) is None
