"""Real processes: Ctrl-C and SIGTERM during a real-time ``hil dry-run``, and the port closed
under a running ``hil run`` (the emulator killed: an unplugged cable).

Bounds on exit times are for a loaded 2-core machine: the host reacts within one tick
(1 ms) or, with nothing arriving, within the link timeout (100 ms); the safe stop waits at
most 0.2 s for the DISARM's acknowledgement; the rest is process teardown (the recorder's
writer finalising the file, the emulator child stopped, the interpreter exiting), given a
generous 2.5 s. Without the handling under test the run would last its 30 s.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from runtime_support import (
    ACKED,
    LOSS_SLACK,
    SIM1,
    WATCHDOG_SLACK,
    Child,
    events,
    safe_stops,
    sets,
    wait_for_recorded_ticks,
)

from hil.recording import open_recording

TICK_S, LINK_TIMEOUT_S, ACK_WAIT_S, TEARDOWN_S = 0.001, 0.1, 0.2, 2.5
EXIT_BOUND_S = TICK_S + LINK_TIMEOUT_S + ACK_WAIT_S + TEARDOWN_S
LONG_RUN = sets("scenario.duration_s=30", *WATCHDOG_SLACK, *LOSS_SLACK)


@pytest.mark.parametrize("sig, to_group, cause", [
    (signal.SIGINT, False, "interrupted ()"),
    (signal.SIGTERM, False, "interrupted (SIGTERM)"),
    # The terminal closed or the SSH session lost; Ctrl-\ at the terminal. Both used to end
    # the process at once: no 0 V, no DISARM, an unfinished recording.
    (signal.SIGHUP, False, "interrupted (SIGHUP)"),
    (signal.SIGQUIT, False, "interrupted (SIGQUIT)"),
    # A Ctrl-C at a terminal: SIGINT to the whole foreground process group. The emulator
    # child must not take it: the host still needs it to stop the run.
    (signal.SIGINT, True, "interrupted ()"),
], ids=["SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "Ctrl-C-to-the-group"])
def test_an_interrupted_real_time_dry_run_stops_safely(tmp_path, sig, to_group, cause):
    out = tmp_path / "interrupted.mcap"
    run = Child("dry-run", SIM1, "-o", str(out), *LONG_RUN)
    try:
        wait_for_recorded_ticks(out, run)
        time.sleep(0.5)
        t0 = time.monotonic()
        if to_group:
            os.killpg(run.proc.pid, sig)
        else:
            run.proc.send_signal(sig)
        code, _, err = run.wait(timeout_s=30)
        elapsed = time.monotonic() - t0
    finally:
        run.kill()
    assert code == 130, err
    assert elapsed < EXIT_BOUND_S, elapsed
    assert f"run failed: {cause} at phase running; motors commanded to 0 V" in err
    assert "Traceback" not in err
    # The recording is complete (finalised, not truncated), with the stop in it.
    assert safe_stops(out) == [ACKED]
    names = [name for name, _ in events(out)]
    assert names.index("safe_stop") < names.index("fault")
    ticks = open_recording(out).columns("/trms/sample")["tick"]
    assert 0 < len(ticks) and ticks[-1] < 30_000


def test_a_port_closed_under_a_running_hil_run_is_link_lost(tmp_path):
    """``hil run`` on the pty of a free-running ``hil emulate``; the emulator is killed (the
    cable pulled): exit 1 with the reason, quickly, the stop attempted and recorded."""
    emulator = Child("emulate", "--pty", "--free-run", SIM1)
    out = tmp_path / "unplugged.mcap"
    run = None
    try:
        pty = emulator.first_line()
        assert pty.startswith("/dev/")
        run = Child("run", SIM1, "--port", pty, "--yes", "-o", str(out), *LONG_RUN)
        wait_for_recorded_ticks(out, run)
        time.sleep(0.5)
        t0 = time.monotonic()
        emulator.kill()
        code, _, err = run.wait(timeout_s=30)
        elapsed = time.monotonic() - t0
    finally:
        emulator.kill()
        if run is not None:
            run.kill()
    assert code == 1, err
    assert elapsed < EXIT_BOUND_S, elapsed
    assert "run failed: " in err and "(unplugged or closed)" in err, err
    assert "Traceback" not in err
    (stop,) = safe_stops(out)
    assert stop.startswith("commanded 0 V and DISARM as far as the link allowed")
    assert stop.endswith("the device's watchdog zeroes the outputs")


@pytest.mark.parametrize("limit", [None, 50], ids=["dry-run-default", "rig-limit"])
def test_a_host_stalled_for_60_ms_is_missed_ticks_in_a_dry_run_unless_the_rig_limit_is_asked(
        tmp_path, limit):
    """The host is stopped (SIGSTOP) for 60 ms, as a loaded VM does: about 60 samples pile
    up, and the host takes the newest. A dry run counts them as missed and goes on (its loss
    limit spans its 100 ms watchdog); with the rig's limit of 50 it ends with the reason."""
    import json

    out = tmp_path / "stalled.mcap"
    extra = [] if limit is None else [f"runtime.max_consecutive_lost_samples={limit}"]
    run = Child("dry-run", SIM1, "-o", str(out), "--json",
                *sets("scenario.duration_s=4", *extra))
    try:
        wait_for_recorded_ticks(out, run)
        time.sleep(0.3)
        t0 = time.monotonic()
        os.kill(run.proc.pid, signal.SIGSTOP)
        time.sleep(0.06)
        os.kill(run.proc.pid, signal.SIGCONT)
        stalled_ms = (time.monotonic() - t0) * 1000
        code, stdout, err = run.wait(timeout_s=30)
    finally:
        run.kill()
    if not 52 <= stalled_ms <= 95:
        pytest.skip(f"the machine stretched a 60 ms stop to {stalled_ms:.0f} ms")
    report = json.loads(stdout)
    if limit is None:
        assert code == 0, err
        assert "failed" not in report and report["ticks"] == 4000
        assert report["timing"]["missed_ticks"] >= 50
    else:
        assert code == 1
        assert "consecutive samples lost (limit runtime.max_consecutive_lost_samples = 50)" \
            in report["failed"]
    assert "Traceback" not in err


def test_a_run_started_under_nohup_survives_its_terminal(tmp_path):
    """``nohup`` starts a program with SIGHUP ignored: the run keeps going when the terminal
    goes away, and ends normally."""
    import subprocess
    import sys

    out = tmp_path / "nohup.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "dry-run", SIM1, "--fast", "-o", str(out),
         *sets("scenario.duration_s=6")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 20
        while not (out.exists() and out.stat().st_size > 4096) and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert open_recording(out).columns("/trms/sample")["tick"].size == 6000
