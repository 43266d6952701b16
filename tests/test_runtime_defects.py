"""Loop and link defects found in review (issue "rig readiness", §2). Each test failed (or
hung, caught by its deadline) before the fix it pins.
"""

from __future__ import annotations

import argparse
import threading
import tracemalloc

import pytest
from runtime_support import (
    LOSS_SLACK,
    SIM1,
    WATCHDOG_SLACK,
    Child,
    InProcessRun,
    assert_device_safe,
    cli,
    ran_to_the_end,
    sets,
)

from hil.build import load_config
from hil.runtime import runner as runner_module
from hil.runtime.backends import open_backend
from hil.runtime.runner import Interrupted, Runner
from hil.runtime.transport import LinkLost
from trms_link.codec import TO_DEVICE, Arm, Command, Deframer, Disarm, encode, encode_frame


def _tap_writes(run: InProcessRun) -> list:
    """Every message the host writes to the device, decoded."""
    sent: list = []
    deframer = Deframer(TO_DEVICE)
    write = run.transport.write

    def tapped(data: bytes) -> None:
        sent.extend(deframer.feed(data))
        write(data)

    run.transport.write = tapped
    return sent


def test_a_stream_of_bad_frames_without_a_sample_times_out():
    """After tick 100 every frame the device sends fails its CRC: bytes keep arriving, but no
    valid sample. The link timeout (100 ms) ends the run; before, it ran on forever (the
    timeout was checked only when a read returned nothing)."""
    run = InProcessRun("inproc://fake?mode=free-run&seed=1", [*WATCHDOG_SLACK, *LOSS_SLACK],
                       duration_s=30)
    run.on_tick_k(100, lambda: setattr(run.device.faults, "corrupt", 1.0))
    result = run.run(timeout_s=10)
    assert isinstance(result.failure, LinkLost), result.failure
    assert "no armed sample for 100 ms (runtime.link_timeout_ms)" in str(result.failure)
    assert 100 <= result.ticks < 400
    assert result.link["bad_frames"] >= 50  # the bytes kept coming, all of them damaged


def test_the_bad_frame_rate_is_checked_by_the_clock_without_good_samples():
    """The same stream with a link timeout longer than the check interval: the bad-frame limit
    ends the run at its next check, one second on, though no good sample arrives."""
    run = InProcessRun("inproc://fake?mode=free-run&seed=1",
                       [*WATCHDOG_SLACK, *LOSS_SLACK, "runtime.link_timeout_ms=5000"],
                       duration_s=30)
    run.on_tick_k(100, lambda: setattr(run.device.faults, "corrupt", 1.0))
    result = run.run(timeout_s=10)
    assert "frames bad in the last second" in str(result.failure), result.failure
    assert result.failure.exit_code == 1
    assert 100 <= result.ticks < 2100  # the first check after tick 100 (one per second)


def test_an_unarmed_sample_after_armed_ones_is_a_lost_arm():
    """The device disarms on its own (a DISARM from elsewhere; no fault bit): the run stops
    and says so. Before, such samples were skipped forever (as if from before the ARM)."""
    run = InProcessRun("inproc://fake?mode=free-run", [*WATCHDOG_SLACK, *LOSS_SLACK],
                       duration_s=30)
    run.on_tick_k(200, lambda: run.device.receive(encode(Disarm(0x7777)),
                                                  run.transport._clock()))
    result = run.run(timeout_s=10)
    assert "lost arm: the device sent an unarmed sample" in str(result.failure)
    assert "no fault bit" in str(result.failure)
    assert result.failure.exit_code == 1 and result.phase == "fault"
    assert 200 <= result.ticks < 260
    assert_device_safe(run)


def test_unarmed_samples_after_the_arm_ack_time_out_rather_than_run_forever():
    """A device that acknowledges the ARM but never streams an armed sample: the link timeout
    ends the run (unarmed samples no longer count as the link being alive)."""
    run = InProcessRun("inproc://fake?mode=free-run", [*WATCHDOG_SLACK, *LOSS_SLACK],
                       duration_s=30)
    core = run.core
    on_arm = core._handlers[Arm]

    def ack_but_stay_disarmed(msg, now, out) -> None:  # before any tick can run armed
        on_arm(msg, now, out)
        core._disarm(now)

    core._handlers[Arm] = ack_but_stay_disarmed
    result = run.run(timeout_s=10)
    assert "no armed sample for 100 ms" in str(result.failure), result.failure
    assert result.ticks == 0


def test_unknown_message_types_are_counted_apart_and_never_abort():
    """A device of a newer minor version sends a new message type at 20 Hz: intact frames
    this host does not know. They used to count as bad frames ("21 of 1055 frames bad in the
    last second" ended such a run); now they are counted in link.unknown_types, warned about
    once, and the run completes."""
    events = []
    run = InProcessRun("inproc://fake?mode=free-run", [*WATCHDOG_SLACK, *LOSS_SLACK],
                       duration_s=3)
    run.runner.on_event = lambda level, name, message: events.append((level, name, message))
    read = run.transport.read
    state = {"reads": 0}

    def with_new_type(timeout_s, wake_s=None):
        data = read(timeout_s, wake_s)
        if data:
            state["reads"] += 1
            if state["reads"] % 50 == 0:
                data += encode_frame(0x88, state["reads"] & 0xFFFF, bytes(12))
        return data

    run.transport.read = with_new_type
    result = run.run(timeout_s=20)
    assert result.failure is None, result.failure
    assert ran_to_the_end(result.ticks, 3000, max_lost=500)
    assert result.link["unknown_types"] >= 40 and result.link["bad_frames"] == 0
    warnings = [e for e in events if e[1] == "unknown_types"]
    assert len(warnings) == 1 and warnings[0][0] == "warning"
    assert "newer protocol minor version" in warnings[0][2]


def test_a_tick_that_crosses_a_soft_limit_writes_0_v_not_the_controllers_output():
    """paper_sim1 starts at yaw 60°: with a yaw limit of ±10° the very first tick crosses it.
    Every COMMAND the host sent is 0 V; before, tick 0's controller output went out first
    and the limit was checked after it."""
    run = InProcessRun("inproc://emulator?mode=lockstep", ["limits.yaw_deg=[-10, 10]"],
                       duration_s=2)
    sent = _tap_writes(run)
    result = run.run()
    assert "limit exceeded at t = 0.000 s: yaw 60.0 deg outside limits.yaw_deg" in \
        str(result.failure)
    assert "this tick commanded 0 V" in str(result.failure)
    commands = [m for m in sent if type(m) is Command]
    assert commands and all((m.u_tail_mv, m.u_main_mv) == (0, 0) for m in commands)
    # The controller did ask for something (the check, not the controller, made it 0 V).
    assert run.runner.pipe.ctl_state.u_requested != [0.0, 0.0]
    assert_device_safe(run)


def test_a_limit_crossing_is_recorded_as_0_v_and_replays_bit_for_bit(tmp_path):
    path = tmp_path / "limit.mcap"
    code, _, err = cli("dry-run", SIM1, "--fast", *sets("scenario.duration_s=5",
                                                        "limits.pitch_deg=[-70, -20]"),
                       "-o", str(path))
    assert code == 1 and "limit exceeded" in err and "pitch" in err
    code, out, err = cli("replay", str(path), "--verify")
    assert code == 0, err


class _BlockedTerminal:
    """A terminal whose writes block until ``gate`` opens (a stalled SSH session)."""

    def __init__(self):
        self.gate = threading.Event()
        self.written: list[str] = []

    def isatty(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self.gate.wait()
        self.written.append(text)
        return len(text)

    def flush(self) -> None:
        self.gate.wait()


def test_a_blocked_terminal_does_not_stall_the_loop(monkeypatch):
    """The progress line is written by the console thread: with the terminal blocked for the
    whole run, the loop runs to its end on time (a free-running device, the rig's 20 ms
    watchdog). Before, the loop wrote the line itself and hung in the write."""
    from hil.commands import running

    term = _BlockedTerminal()
    real_run = Runner.run
    results = []

    def run_then_unblock(self):
        try:
            results.append(real_run(self))
            return results[-1]
        finally:
            term.gate.set()

    monkeypatch.setattr(Runner, "run", run_then_unblock)
    monkeypatch.setattr(running.sys, "stderr", term)
    cfg = load_config(SIM1, ["scenario.duration_s=1.5", *LOSS_SLACK])
    url = "inproc://emulator?mode=free-run"
    args = argparse.Namespace(windows=[], json=False, no_record=True, output=None)
    code = running.execute(cfg, url, lambda: open_backend(url, cfg), args, "dry-run")
    assert code == 0 and results[0].failure is None
    assert ran_to_the_end(results[0].ticks, 1500, max_lost=500)
    assert any("t " in line and "err yaw" in line for line in term.written)


def test_device_scale_factors_that_differ_from_the_config_are_said_on_stderr():
    emulator = Child("emulate", "--pty", "--lockstep", "--set",
                     "sensors.encoder_counts_per_rev=2048")
    try:
        path = emulator.first_line()
        code, _, err = cli("run", SIM1, "--port", path, "--yes", "--no-record",
                           *sets("scenario.duration_s=0.5", "runtime.watchdog_ms=1000"))
    finally:
        emulator.kill()
    assert code == 0, err
    assert "warning: the device's scale factors differ from the config's: encoders 2048, " \
           "2048 counts/rev (config sensors.encoder_counts_per_rev 4096)" in err


def test_a_ten_hour_run_starts_and_its_memory_does_not_grow_with_its_length():
    """A 10 h real-time run arms within the rig's watchdog (the loop used to preallocate and
    lock a trace for every tick: about 2 GB, which outlasted the watchdog), and the loop's
    allocations do not depend on the duration."""
    cfg = load_config(SIM1, ["scenario.duration_s=36000", *LOSS_SLACK])
    backend = open_backend("inproc://emulator?mode=free-run", cfg)

    def stop_at_300(k, *args):
        if k >= 300:
            raise KeyboardInterrupt("enough")

    result = Runner(cfg, backend.transport, on_tick=stop_at_300).run()
    assert isinstance(result.failure, Interrupted), result.failure
    assert 300 <= result.ticks < 400

    def peak_alloc(duration_s: float) -> int:
        cfg = load_config(SIM1, [f"scenario.duration_s={duration_s}"])
        backend = open_backend("inproc://emulator?mode=lockstep", cfg)
        tracemalloc.start()
        try:
            res = Runner(cfg, backend.transport).run()
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert res.failure is None and res.ticks == cfg.ticks
        return peak

    short, long = peak_alloc(2), peak_alloc(40)
    # A per-tick trace would add 40 000 x 11 float64 = 3.5 MB; bookkeeping is one block.
    assert long - short < 500_000, (short, long)


@pytest.mark.parametrize("block", [1, 7])
def test_metrics_folded_block_by_block_equal_the_recordings_report(block, monkeypatch,
                                                                   tmp_path):
    """The run's report comes from metrics folded block by block; the recording holds every
    tick: both give the same tracking figures (to the order of floating-point summation)."""
    monkeypatch.setattr(runner_module, "BLOCK_TICKS", block)
    path = tmp_path / "r.mcap"
    code, out, err = cli("dry-run", SIM1, "--fast", *sets("scenario.duration_s=1"),
                         "--window", "0.2:0.7", "--json", "-o", str(path))
    assert code == 0, err
    import json

    live = json.loads(out)
    code, out, err = cli("report", str(path), "--window", "0.2:0.7", "--json")
    assert code == 0, err
    rec = json.loads(out)
    assert live["ticks"] == rec["ticks"] == 1000
    for a, b in ((live["overall"], rec["overall"]), (live["windows"][0], rec["windows"][0])):
        for axis in ("yaw", "pitch"):
            for key in ("rmse_deg", "max_abs_err_deg", "iae_deg_s"):
                assert a[axis][key] == pytest.approx(b[axis][key], rel=1e-12, abs=1e-15)
    assert live["saturation_fraction"] == rec["saturation_fraction"]
    for key, value in live["control_effort"].items():
        assert value == pytest.approx(rec["control_effort"][key], rel=1e-12)
