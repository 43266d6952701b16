"""A stuck sensor ends a run like any other fault (the monitor of docs/monitor.md, wired into
the run loop): safe stop, exit 1, a message naming the sensor, checked on the fake device's
true plant."""

from __future__ import annotations

import math

import pytest
from runtime_support import SIM1, InProcessRun, assert_device_safe, cli, faults, sets


@pytest.mark.parametrize("sensor", ["enc_yaw", "enc_pitch"])
def test_a_stuck_encoder_stops_the_run_before_the_beam_is_15_deg_away(sensor):
    run = InProcessRun(f"inproc://fake?mode=lockstep&stuck={sensor}&stuck_at_s=5",
                       duration_s=40)
    axis = ("enc_yaw", "enc_pitch").index(sensor)
    frozen = []
    tick = run.runner.pipe.tick

    def watch(k, counts, *args, **kwargs):
        if k == 5000:  # the first tick at t = 5 s: the reading the sensor keeps
            frozen.append(counts[axis] * 2 * math.pi / 4096)
        return tick(k, counts, *args, **kwargs)

    run.runner.pipe.tick = watch
    result = run.run(timeout_s=120)
    assert result.failure is not None and result.failure.exit_code == 1
    assert "sensor fault at t = " in str(result.failure)
    assert f"{sensor} looks stuck" in str(result.failure)
    truth = run.core.plant._plant.x[axis]  # the fake device's true plant, at the stop
    assert abs(math.degrees(truth - frozen[0])) < 15.0
    assert_device_safe(run)


def test_a_stuck_tacho_ends_a_dry_run_with_exit_1_and_a_recorded_fault(tmp_path):
    path = tmp_path / "stuck.mcap"
    code, _, err = cli("dry-run", SIM1, "--backend",
                       "inproc://fake?mode=lockstep&stuck=tacho_tail&stuck_at_s=2",
                       *sets("scenario.duration_s=40"), "-o", str(path))
    assert code == 1
    assert "run failed: sensor fault at t = " in err and "tacho_tail looks stuck" in err
    assert any("tacho_tail looks stuck" in message for message in faults(path))


def test_monitor_disabled_lets_a_stuck_encoder_run_on():
    """The switch is real: without the monitor the same run ends 'done' (the hazard the
    monitor exists for)."""
    run = InProcessRun("inproc://fake?mode=lockstep&stuck=enc_yaw&stuck_at_s=5",
                       ["monitor.enabled=false"], duration_s=15)
    result = run.run(timeout_s=60)
    assert result.failure is None and result.phase == "done"
    assert abs(math.degrees(run.core.plant._plant.x[0])) > 15.0  # the beam ran away
