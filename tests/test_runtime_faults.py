"""Every fault class ends in its documented outcome (docs/protocol.md § 10, README "Safety"):
a clear message, a non-zero exit code, no hang, and a device left at 0 V and disarmed — or,
where the device is dead, a safe-stop report that says how far the stop got.

In-process runs build the Runner themselves (``runtime_support.InProcessRun``) to look at the
device afterwards; command-line runs check the exit code, the one-line message and the
recording's ``safe_stop`` event.
"""

from __future__ import annotations

import contextlib
import json
import random
import time

import pytest
from runtime_support import (
    ACKED,
    LOSS_SLACK,
    SIM1,
    WATCHDOG_SLACK,
    InProcessRun,
    assert_device_safe,
    cli,
    faults,
    ran_to_the_end,
    safe_stops,
    sets,
)

from hil.runtime import runner as runner_module
from hil.runtime.transport import LinkLost
from trms_link.codec import DeviceState, Fault, Nack, Sample, Status


def _no_draw_below(p: float, seed: int = 0, frames: int = 30) -> None:
    """The premise of a seeded lossy run: none of the first frames (the handshake's replies)
    is hit, so the run gets past the handshake and the fault meets the running loop."""
    rng = random.Random(seed)
    assert min(rng.random() for _ in range(frames)) >= p


# --- each fault, in process: the outcome and the device's state ----------------------------


def test_corrupted_frames_over_the_threshold_abort_the_run():
    _no_draw_below(0.05)
    run = InProcessRun("inproc://fake?mode=free-run&corrupt=0.05&seed=0",
                       [*WATCHDOG_SLACK, *LOSS_SLACK], duration_s=3)
    result = run.run()
    assert "frames bad in the last second" in str(result.failure)
    assert "runtime.max_bad_frame_fraction" in str(result.failure)
    assert result.failure.exit_code == 1 and result.phase == "fault"
    # Checked once a second by the clock: it stops at the first check, one second after the
    # loop started (just before the first armed tick), not at the next one or at the end.
    elapsed = run.tick_times[-1] - run.tick_times[0]
    assert 0.9 <= elapsed < 1.9, elapsed
    assert result.link["bad_frames"] >= 10 and result.link["crc"] + result.link["cobs"] >= 1
    # A flip to 0x00 splits a frame in two bad ones: at most two per corrupted frame.
    assert 2 * run.device.injected["corrupt"] >= result.link["bad_frames"]
    # A corrupted ACK is possible: the stop is reported as sent either way.
    assert result.safe_stop.startswith("commanded 0 V and DISARM")
    assert_device_safe(run)


def test_light_sample_loss_is_tolerated_and_counted():
    _no_draw_below(0.01)
    run = InProcessRun("inproc://fake?mode=free-run&drop=0.01&seed=0", WATCHDOG_SLACK,
                       duration_s=2)
    result = run.run()
    assert result.failure is None, result.failure
    assert result.phase == "done" and ran_to_the_end(result.ticks, 2000)
    assert run.device.injected["drop"] >= 1
    assert 1 <= result.samples_lost <= run.device.injected["drop"]
    assert result.link["samples_lost"] == result.samples_lost
    assert result.missed_ticks >= 1
    assert result.safe_stop == ACKED
    assert_device_safe(run)


def test_heavy_sample_loss_aborts_the_run():
    """From tick 300 on, 90 % of the device's frames are lost: a run of more lost samples in
    a row than runtime.max_consecutive_lost_samples stops the run."""
    run = InProcessRun("inproc://fake?mode=free-run&seed=3", [*WATCHDOG_SLACK, *LOSS_SLACK],
                       duration_s=20)

    def lossy() -> None:
        run.device.faults.drop = 0.9
        run.runner.max_lost = 10  # runtime.max_consecutive_lost_samples, from here on

    run.on_tick_k(300, lossy)
    result = run.run()
    assert "consecutive samples lost" in str(result.failure)
    assert "runtime.max_consecutive_lost_samples = 10" in str(result.failure)
    assert result.failure.exit_code == 1
    assert run.fired_at is not None and run.fired_at < result.ticks < 20_000
    assert result.samples_lost > 10
    run.device.faults.drop = 0.0  # the link heals: see the device's state
    assert_device_safe(run)


def test_a_stalled_device_is_link_lost_within_the_link_timeout():
    """The device hangs (sends nothing, never ticks): the host declares the link lost after
    runtime.link_timeout_ms of silence, tries to stop, and returns — it does not wait for
    the run's end (3 s)."""
    run = InProcessRun("inproc://fake?mode=free-run&silent_at_s=1",
                       [*WATCHDOG_SLACK, *LOSS_SLACK], duration_s=3)
    t0 = time.monotonic()
    result = run.run()
    t_end = time.monotonic()
    assert "no sample for 100 ms (runtime.link_timeout_ms): the link is lost" in \
        str(result.failure)
    assert isinstance(result.failure, LinkLost) and result.failure.exit_code == 1
    assert result.ticks < 1200
    silence = t_end - run.tick_times[-1]
    # Lower bound: the link timeout, plus the 0.2 s the stop waits for an acknowledgement.
    assert silence >= 0.1 + 0.2
    # Upper bound: those, a second read timeout and a generous scheduling margin; without
    # link-loss detection the run would last to its 3 s end (or forever).
    assert silence < 0.1 + 0.1 + 0.2 + 1.0, silence
    assert t_end - t0 < 3.0 + 1.0  # before the run's end, which never comes
    # The device is dead: the stop could only be sent, and the report says so.
    assert result.safe_stop == "commanded 0 V and DISARM; no acknowledgement"
    assert run.device.injected["silent"] == 1


def test_a_device_reboot_ends_the_run():
    run = InProcessRun("inproc://fake?reboot_at_s=1", duration_s=3)
    result = run.run()
    assert "device announced a boot" in str(result.failure)
    assert result.failure.exit_code == 1
    assert run.device.injected["reboot"] == 1
    assert 900 <= result.ticks <= 1000  # about 1 s of lockstep ticks, then nothing
    assert result.safe_stop == ACKED  # DISARM needs no session: the rebooted device acks it
    # The reboot disarmed it (the stop reached a device that no longer knew the session).
    assert run.core.state is not DeviceState.ARMED and run.core.session == 0
    assert_device_safe(run)


def test_the_watchdog_trips_when_the_host_stalls():
    """The host stalls 0.5 s inside one tick against a free-running device with a 100 ms
    watchdog: the device latches the fault and zeroes its outputs; the host stops with a
    watchdog message."""
    run = InProcessRun("inproc://fake?mode=free-run", ["runtime.watchdog_ms=100", *LOSS_SLACK],
                       duration_s=3)
    run.on_tick_k(200, lambda: time.sleep(0.5))
    result = run.run()
    assert "watchdog expired" in str(result.failure)
    assert result.failure.exit_code == 1 and result.phase == "fault"
    assert result.ticks == run.fired_at + 1  # the stalled tick's command was the last sent
    assert run.core.faults & Fault.WATCHDOG
    # Outputs to 0 V within one tick of the expiry, before the host's DISARM: every sample
    # sent with the fault latched shows 0 V and no ARMED bit.
    faulted = [m for m in run.received if type(m) is Sample and m.status & Status.FAULT]
    assert faulted
    assert all((m.u_tail_mv, m.u_main_mv) == (0, 0) and not m.status & Status.ARMED
               for m in faulted)
    assert any(type(m) is Nack for m in run.received)  # the late command was refused
    assert_device_safe(run)


def test_a_slow_collection_before_the_loop_cannot_trip_the_watchdog(monkeypatch):
    """The runner collects garbage once before its loop (then keeps the collector off). A
    full collection of a big heap on a loaded machine takes tens of ms, longer than the
    device's watchdog: it must happen before the ARM, not between the ARM and the first
    command. Here it takes 0.3 s against a 100 ms watchdog."""
    real = runner_module.quiet_gc

    @contextlib.contextmanager
    def slow_quiet_gc():
        time.sleep(0.3)
        with real():
            yield

    monkeypatch.setattr(runner_module, "quiet_gc", slow_quiet_gc)
    run = InProcessRun("inproc://fake?mode=free-run", ["runtime.watchdog_ms=100", *LOSS_SLACK],
                       duration_s=0.3)
    result = run.run()
    assert result.failure is None, result.failure
    assert ran_to_the_end(result.ticks, 300, max_lost=500) and not run.core.faults


def test_a_soft_limit_ends_the_run():
    """paper_sim1 starts at pitch -30° and dips below -35° while it rises."""
    run = InProcessRun("inproc://emulator", ["limits.pitch_deg=[-35, 35]"], duration_s=10)
    result = run.run()
    msg = str(result.failure)
    assert "limit exceeded at t = " in msg and "outside limits.pitch_deg [-35, 35]" in msg
    assert result.failure.exit_code == 1
    assert result.ticks < 10_000
    assert result.safe_stop == ACKED
    assert_device_safe(run)


@pytest.mark.parametrize("query, needle, device", [
    ("version=2", "device refused the session: VERSION_MISMATCH", "device protocol 2.0"),
    ("schema=0x12345678", "device refused the session: SCHEMA_MISMATCH",
     "schema 0x12345678"),
])
def test_a_device_of_another_protocol_is_refused_at_the_handshake(query, needle, device):
    run = InProcessRun(f"inproc://fake?{query}", duration_s=1)
    result = run.run()
    # The message names the refusal and both sides' versions (protocol.md §10).
    assert str(result.failure).startswith(f"handshake: {needle} (")
    assert device in str(result.failure) and "host 1.0" in str(result.failure)
    assert result.failure.exit_code == 1
    assert result.ticks == 0 and result.device == {}
    assert result.safe_stop == "nothing to stop: the device was never armed"
    assert run.core.state is DeviceState.IDLE  # the refused HELLO opened nothing
    assert_device_safe(run)


def test_a_sensor_out_of_range_aborts_the_run():
    run = InProcessRun("inproc://fake?out_of_range=enc_yaw&out_of_range_at_s=1", duration_s=3)
    result = run.run()
    msg = str(result.failure)
    assert msg.startswith("sensor out of range at t = ")
    assert "encoders 2147483647" in msg  # the saturated reading is named
    assert result.failure.exit_code == 1
    assert 900 <= result.ticks <= 1000
    assert result.safe_stop == ACKED
    assert_device_safe(run)


def test_an_arm_refused_for_a_latched_fault_says_so_at_once():
    """A second run on a device whose watchdog fault is still latched: the ARM is refused
    (FAULT_LATCHED); the host says so at once rather than timing out."""
    first = InProcessRun("inproc://fake?mode=free-run", ["runtime.watchdog_ms=100", *LOSS_SLACK],
                         duration_s=2)
    first.on_tick_k(100, lambda: time.sleep(0.3))
    assert "watchdog" in str(first.run().failure)
    assert first.core.faults & Fault.WATCHDOG
    # The same device, the port opened again: a new Runner, a new session.
    from hil.runtime.runner import Runner

    first.transport.closed = False
    second = Runner(first.cfg, first.transport, session_id=2)
    t0 = time.monotonic()
    result = second.run()
    msg = str(result.failure)
    # The NACK (FAULT_LATCHED) or a faulted sample streamed while arming, whichever came last.
    assert msg in ("arm: device has a latched fault", "arm: device latched a fault"), msg
    assert time.monotonic() - t0 < first.cfg["runtime.handshake_timeout_ms"] / 1000
    assert result.ticks == 0
    assert first.core.faults & Fault.WATCHDOG  # never cleared behind the user's back


def test_a_second_run_on_a_device_that_kept_streaming():
    first = InProcessRun("inproc://fake?mode=free-run", [*WATCHDOG_SLACK, *LOSS_SLACK],
                         duration_s=0.3)
    assert first.run().failure is None
    time.sleep(0.05)  # the device, disarmed, streams on: samples wait in the port
    from hil.runtime.runner import Runner

    first.transport.closed = False
    result = Runner(first.cfg, first.transport, session_id=2).run()
    assert result.failure is None, result.failure
    assert ran_to_the_end(result.ticks, 300, max_lost=500)
    assert result.link["samples_out_of_order"] == result.link["samples_lost"] == 0


# --- the same faults on the command line: exit code, message, recording ---------------------


@pytest.mark.parametrize("backend, overrides, needle", [
    ("inproc://fake?mode=free-run&corrupt=0.05&seed=0", (*WATCHDOG_SLACK, *LOSS_SLACK),
     "frames bad in the last second"),
    ("inproc://fake?silent_at_s=1", (), "the link is lost"),
    ("inproc://fake?reboot_at_s=1", (), "device announced a boot"),
    ("inproc://emulator", ("limits.pitch_deg=[-35,35]",), "limit exceeded"),
    ("inproc://fake?out_of_range=enc_yaw", (), "sensor out of range"),
], ids=["corrupt", "stalled", "reboot", "limit", "sensor-range"])
def test_a_fault_exits_1_with_the_reason_and_records_the_stop(tmp_path, backend, overrides,
                                                             needle):
    out = tmp_path / "fault.mcap"
    code, stdout, err = cli("dry-run", SIM1, "--backend", backend, "-o", str(out),
                            *sets("scenario.duration_s=3", *overrides), timeout_s=60)
    assert code == 1
    failed = [line for line in err.splitlines() if line.startswith("hil dry-run: run failed: ")]
    assert len(failed) == 1 and needle in failed[0], err
    assert "Traceback" not in err
    assert stdout  # the report is still printed
    (fault,) = faults(out)
    assert needle in fault
    (stop,) = safe_stops(out)
    assert stop.startswith("commanded 0 V and DISARM")
    if "silent" not in backend:
        assert stop == ACKED


def test_a_refused_handshake_on_the_command_line(tmp_path):
    out = tmp_path / "v2.mcap"
    code, _, err = cli("dry-run", SIM1, "--backend", "inproc://fake?version=2", "-o", str(out))
    assert code == 1
    assert "run failed: handshake: device refused the session: VERSION_MISMATCH" in err
    assert safe_stops(out) == ["nothing to stop: the device was never armed"]


def test_a_loopback_port_is_not_a_device_and_acknowledges_nothing():
    """A port that echoes (loop://, a tty with echo on) is refused at the handshake, and the
    stop is not reported as acknowledged: nobody answered it."""
    code, out, err = cli("dry-run", SIM1, "--backend", "loop://", "--json", "--no-record")
    assert code == 1
    assert "the port echoes what the host sends (a loopback, not a device)" in err
    report = json.loads(out)
    assert report["safe_stop"] == "commanded 0 V and DISARM; no acknowledgement"


def test_a_latched_fault_is_cleared_only_when_asked():
    from hil.runtime.runner import Runner

    first = InProcessRun("inproc://fake?mode=free-run", [*WATCHDOG_SLACK, *LOSS_SLACK],
                         duration_s=0.2)
    assert first.run().failure is None
    first.core._faults |= Fault.WATCHDOG  # as a watchdog trip of the earlier run leaves it
    first.transport.closed = False
    refused = Runner(first.cfg, first.transport, session_id=2).run()
    assert "latched fault" in str(refused.failure) and refused.ticks == 0
    first.transport.closed = False
    cleared = Runner(first.cfg, first.transport, session_id=3, clear_faults=True).run()
    assert cleared.failure is None and cleared.ticks > 0
    assert any(e[2] == "clear_faults" for e in cleared.events)
    assert not first.core.faults


@pytest.mark.parametrize("lost", ["ARM", "DISARM"])
def test_a_lost_reply_to_arm_or_disarm_is_asked_again(lost):
    """protocol.md: a lost reply leaves its request unanswered, so the host asks again. The
    device's answer to the first ARM (or DISARM) is lost here; the run must still arm (and
    the safe stop still be acknowledged)."""
    from trms_link.codec import TO_HOST, Ack, Deframer, MsgType

    run = InProcessRun("inproc://emulator?mode=free-run", [*WATCHDOG_SLACK], duration_s=0.3)
    receive = run.device.receive
    dropped = []

    def lossy(data, now_us):
        out = receive(data, now_us)
        acks = [m for m in Deframer(TO_HOST).feed(out) if type(m) is Ack]
        if not dropped and any(a.ref_type == MsgType[lost] for a in acks):
            dropped.append(out)
            return b""
        return out

    run.device.receive = lossy
    res = run.run()
    assert dropped, "the reply was never lost: the test did not test anything"
    assert res.failure is None, res.failure
    assert ran_to_the_end(res.ticks, 300)
    assert res.safe_stop == ACKED
