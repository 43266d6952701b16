"""The host runtime end to end: ``hil dry-run --fast`` through the real emulator child on a pty
(determinism against ``hil simulate``, the paper's tracking targets, the report), the
command-line refusals, and the backends (serial:// URLs, pyserial socket:// to ``hil emulate
--tcp``)."""

from __future__ import annotations

import io
import json
import os
import sys
import time

import numpy as np
import pytest
from runtime_support import (
    ACKED,
    LOSS_SLACK,
    SIM1,
    TRACKING_TARGETS,
    WATCHDOG_SLACK,
    Child,
    InProcessRun,
    cli,
    ran_to_the_end,
    rt_privileges,
    safe_stops,
    sets,
)

from hil.build import load_config
from hil.commands import running
from hil.errors import UsageError
from hil.recording import open_recording
from hil.runtime.backends import open_backend
from hil.runtime.transport import LinkLost, SerialTransport

SAMPLE_COLUMNS = ("enc_yaw", "enc_pitch", "tacho_tail", "tacho_main",
                  "u_tail_in_effect_mv", "u_main_in_effect_mv")
CONTROL_COLUMNS = ("cmd_tail_mv", "cmd_main_mv", "u_req_tail_v", "u_req_main_v")


def sequences(path) -> dict[str, np.ndarray]:
    rec = open_recording(path)
    sample, control = rec.columns("/trms/sample"), rec.columns("/trms/control")
    return {**{c: sample[c] for c in SAMPLE_COLUMNS}, **{c: control[c] for c in CONTROL_COLUMNS},
            "tick": sample["tick"]}


@pytest.fixture(scope="module")
def fast_sim1(tmp_path_factory):
    """``hil dry-run --fast`` of the full paper_sim1 (60 s) over the spawned emulator, once."""
    out = tmp_path_factory.mktemp("fast") / "sim1_fast.mcap"
    code, stdout, stderr = cli("dry-run", SIM1, "--fast", "--json", "--window", "15:30",
                               "--window", "50:60", "-o", str(out), timeout_s=300)
    assert code == 0, stderr
    return json.loads(stdout), out


# --- 1. determinism ------------------------------------------------------------------------


def test_fast_dry_run_through_the_emulator_equals_simulate(fast_sim1, tmp_path):
    report, dry = fast_sim1
    assert report["backend"] == "emulator://?mode=lockstep"
    assert report["device"]["mode"] == 1  # the child really ran in lockstep
    sim = tmp_path / "sim.mcap"
    code, _, err = cli("simulate", SIM1, "-o", str(sim))
    assert code == 0, err
    a, b = sequences(sim), sequences(dry)
    assert len(a["tick"]) == len(b["tick"]) == 60_000
    assert np.array_equal(b["tick"], np.arange(60_000))  # no tick missed, none repeated
    for name in (*SAMPLE_COLUMNS, *CONTROL_COLUMNS):
        assert a[name].dtype == b[name].dtype, name
        assert np.array_equal(a[name], b[name]), f"{name} differs between simulate and dry-run"
    # Not a vacuous comparison: the commands move, and the outputs follow them one tick late.
    assert np.count_nonzero(np.diff(b["cmd_main_mv"])) > 1000
    assert np.array_equal(b["u_main_in_effect_mv"][1:], b["cmd_main_mv"][:-1])


def test_another_seed_gives_other_samples_and_commands(fast_sim1, tmp_path):
    _, dry = fast_sim1
    other = tmp_path / "seed2.mcap"
    code, _, err = cli("simulate", SIM1, "--set", "scenario.seed=2", "--set",
                       "scenario.duration_s=3", "-o", str(other))
    assert code == 0, err
    a, b = sequences(dry), sequences(other)
    n = len(b["tick"])
    assert n == 3000
    assert not np.array_equal(a["tacho_main"][:n], b["tacho_main"])  # the noise is seeded
    assert not np.array_equal(a["cmd_main_mv"][:n], b["cmd_main_mv"])  # and the loop sees it


def test_a_short_fast_dry_run_is_repeatable(tmp_path):
    """Two lockstep runs of the same config through two emulator children: the same bytes of
    samples and commands (the device's samples do not depend on host timing)."""
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}.mcap"
        code, _, err = cli("dry-run", SIM1, "--fast", "--set", "scenario.duration_s=1",
                           "-o", str(out))
        assert code == 0, err
        runs.append(sequences(out))
    for name in (*SAMPLE_COLUMNS, *CONTROL_COLUMNS):
        assert np.array_equal(runs[0][name], runs[1][name]), name


# --- 2. tracking targets --------------------------------------------------------------------


@pytest.mark.parametrize("window, bound_deg", TRACKING_TARGETS)
def test_fast_dry_run_meets_the_tracking_targets(fast_sim1, window, bound_deg):
    report, _ = fast_sim1
    assert report["ticks"] == 60_000
    (w,) = [w for w in report["windows"] if (w["from_s"], w["to_s"]) == window]
    assert w["ticks"] == round((window[1] - window[0]) * 1000)
    for axis in ("yaw", "pitch"):
        assert w[axis]["max_abs_err_deg"] < bound_deg, (axis, w[axis])


def test_the_tracking_windows_agree_with_the_recording(fast_sim1):
    """The report's window statistics are those of the recorded samples (not of something
    the runner keeps on the side)."""
    report, path = fast_sim1
    rec = open_recording(path)
    s, c = rec.columns("/trms/sample"), rec.columns("/trms/control")
    t = s["tick"] / 1000.0
    sel = (t >= 50) & (t < 60)
    for axis in ("yaw", "pitch"):
        err = np.degrees(c[f"ref_{axis}_rad"][sel] - s[f"{axis}_rad"][sel])
        (w,) = [w for w in report["windows"] if w["from_s"] == 50.0]
        assert np.max(np.abs(err)) == pytest.approx(w[axis]["max_abs_err_deg"], abs=1e-9)


# --- 6. the run report ----------------------------------------------------------------------


def test_the_report_has_timing_and_link_sections(fast_sim1):
    report, path = fast_sim1
    timing, link = report["timing"], report["link"]
    for key in ("lateness_us_p50", "lateness_us_p99", "missed_ticks", "stale_commands"):
        assert key in timing, key
    # Lockstep: the device waits for every command, so nothing is late, missed or stale.
    assert timing["lateness_us_p50"] == timing["lateness_us_p99"] == 0.0
    assert timing["missed_ticks"] == timing["stale_commands"] == 0
    assert timing["compute_us_p50"] > 0 and timing["compute_us_p99"] >= timing["compute_us_p50"]
    assert link["frames"] >= 60_000  # every sample, plus the handshake's replies
    assert link["bad_frames"] == link["samples_lost"] == link["samples_out_of_order"] == 0
    assert report["phase"] == "done" and report["safe_stop"] == ACKED
    assert "failed" not in report
    assert report["recording"] == str(path)
    assert safe_stops(path) == [ACKED]


def test_the_report_counts_a_lossy_link(tmp_path):
    """Free-run against the fake device dropping 1 % of its frames: tolerated (exit 0) and
    visible in the report: samples lost on the link, ticks missed, late arrivals measured."""
    # seed=0: no drop among the first 30 frames, so the handshake's replies all arrive (a
    # lost reply is a handshake timeout, another test). The premise, checked:
    import random

    rng = random.Random(0)
    assert min(rng.random() for _ in range(30)) >= 0.01
    code, out, err = cli("dry-run", SIM1, "--backend", "inproc://fake?mode=free-run&drop=0.01"
                         "&seed=0", *sets("scenario.duration_s=2", *WATCHDOG_SLACK), "--json",
                         "--no-record")
    assert code == 0, err
    report = json.loads(out)
    assert "failed" not in report and report["phase"] == "done"
    assert ran_to_the_end(report["ticks"], 2000)
    assert report["link"]["samples_lost"] >= 1
    assert report["timing"]["missed_ticks"] >= 1
    assert report["timing"]["lateness_us_p50"] is not None
    assert report["timing"]["lateness_us_p99"] >= report["timing"]["lateness_us_p50"]
    assert report["device"]["mode"] == 0  # free-run


def test_the_human_report_prints_timing_and_link(tmp_path):
    code, out, err = cli("dry-run", SIM1, "--backend", "inproc://emulator",
                         "--set", "scenario.duration_s=0.5", "--no-record")
    assert code == 0, err
    assert "timing: lateness_us_p50" in out and "missed_ticks 0" in out
    assert "link: frames" in out


# --- 5. refusals ----------------------------------------------------------------------------


def test_run_without_yes_and_without_a_terminal_refuses_to_arm(monkeypatch):
    # stdin has an answer, but it is not a terminal: nobody confirmed. The port does not exist:
    # a refusal must come before any attempt to open it (that would be exit 1, "cannot open").
    monkeypatch.setattr(sys, "stdin", io.StringIO("y\n"))
    code, out, err = cli("run", SIM1, "--port", "/dev/hil-test-no-such-port")
    assert code == 2
    assert "--yes" in err and "refusing to arm" in err
    assert err.count("\n") == 1  # one line
    assert out == ""


def test_run_with_yes_on_a_missing_port_fails_with_the_port_named():
    code, _, err = cli("run", SIM1, "--port", "/dev/hil-test-no-such-port", "--yes")
    assert code == 1
    assert "cannot open /dev/hil-test-no-such-port" in err


@pytest.mark.parametrize("url, needle", [
    ("bogus://x", "unknown backend"),
    ("inproc://nothing", "inproc:// takes emulator or fake"),
    ("emulator://?mode=warp", "mode is lockstep or free-run"),
    ("inproc://fake?nonsense=1", "nonsense"),
    ("inproc://fake?drop=lots", "not a number"),
    ("serial:///dev/ttyUSB0?baud=fast", "baud must be a number"),
])
def test_a_bad_backend_url_is_a_usage_error(url, needle):
    code, out, err = cli("dry-run", SIM1, "--backend", url, "--no-record")
    assert code == 2, err
    assert needle in err and err.startswith("hil dry-run: error:")
    assert err.count("\n") == 1 and out == ""


@pytest.mark.parametrize("backend", [[], ["--backend", "inproc://emulator"]])
def test_ideal_sensors_are_refused_by_dry_run(backend, tmp_path):
    out = tmp_path / "ideal.mcap"
    code, stdout, err = cli("dry-run", SIM1, *backend, "--set", "sensors.ideal=true",
                            "-o", str(out))
    assert code == 2
    assert "sensors.ideal" in err and "simulate" in err
    assert stdout == "" and not out.exists()  # refused before anything ran or was recorded


def test_each_run_opens_a_new_random_session(monkeypatch):
    """docs/protocol.md § 8.1: the session id is random, so frames of an earlier host's
    session are refused by the device."""
    ids = []
    real = running.Runner

    class Spy(real):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            ids.append(self.session.session_id)

    monkeypatch.setattr(running, "Runner", Spy)
    for _ in range(3):
        code, _, err = cli("dry-run", SIM1, "--backend", "inproc://emulator",
                           "--set", "scenario.duration_s=0.05", "--no-record")
        assert code == 0, err
    assert len(set(ids)) == 3 and all(0 < i <= 0xFFFF_FFFF for i in ids)


# --- 7. backends ----------------------------------------------------------------------------


@pytest.fixture
def pty_path():
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_serial_url_opens_the_path_at_the_baud_given(pty_path):
    cfg = load_config(SIM1)
    backend = open_backend(f"serial://{pty_path}?baud=115200", cfg)
    try:
        assert isinstance(backend.transport, SerialTransport)
        assert backend.transport.url == pty_path
        assert backend.transport._port.baudrate == 115200
        assert backend.child is None
    finally:
        backend.close()


@pytest.mark.parametrize("form", ["serial://{p}", "{p}"])
def test_serial_defaults_to_921600_baud(pty_path, form):
    backend = open_backend(form.format(p=pty_path), load_config(SIM1))
    try:
        assert backend.transport.url == pty_path
        assert backend.transport._port.baudrate == 921600
        assert backend.transport.describe()["ftdi_latency_timer_ms"] is None  # not an FTDI
    finally:
        backend.close()


def test_serial_url_of_a_missing_device_is_link_lost():
    with pytest.raises(LinkLost, match="cannot open /dev/hil-test-none"):
        open_backend("serial:///dev/hil-test-none?baud=921600", load_config(SIM1))


def test_unknown_scheme_is_refused_before_opening_anything():
    with pytest.raises(UsageError, match="unknown backend"):
        open_backend("ftp://host/file", load_config(SIM1))


def test_inproc_backends_run_the_scenario_rate():
    run = InProcessRun("inproc://fake?mode=lockstep", duration_s=0.2)
    assert run.transport.virtual and run.transport.tick_us == 1000
    result = run.run()
    assert result.failure is None and result.ticks == 200
    assert result.device["tick_period_us"] == 1000 and result.device["mode"] == 1


def test_run_over_pyserial_socket_url_to_a_tcp_emulator(tmp_path):
    """``hil emulate --tcp 0`` prints its socket:// URL first; ``hil run --port URL`` runs
    on it through pyserial, in real time (the emulator free-runs)."""
    emulator = Child("emulate", "--tcp", "0", SIM1)
    try:
        url = emulator.first_line()
        assert url.startswith("socket://127.0.0.1:")
        out = tmp_path / "tcp.mcap"
        code, stdout, err = cli("run", SIM1, "--port", url, "--yes", "--json", "-o", str(out),
                                *sets("scenario.duration_s=1", *WATCHDOG_SLACK, *LOSS_SLACK),
                                timeout_s=30)
        assert code == 0, err
        report = json.loads(stdout)
        assert report["backend"] == url
        assert report["device"]["url"] == url and report["device"]["mode"] == 0
        assert report["device"]["device_uid"] == "0x454d554c41544f52"
        assert "failed" not in report and report["phase"] == "done"
        assert ran_to_the_end(report["ticks"], 1000, max_lost=500)  # LOSS_SLACK's limit
        assert report["safe_stop"] == ACKED
        assert safe_stops(out) == [ACKED]
        assert emulator.proc.poll() is None  # the device outlives the host's connection
    finally:
        emulator.kill()


@pytest.mark.skipif(not rt_privileges(), reason="needs SCHED_FIFO, mlockall and the CPU "
                    "latency device (root); the refusals are tested in test_rt.py")
def test_real_time_settings_take_effect_before_arm_and_the_rig_watchdog_holds():
    """Locking the memory takes tens of ms: done after ARM it tripped a 20 ms device
    watchdog (seen in the record_us_per_tick benchmark). With the rig's watchdog, a
    free-running device and the default settings, a run must end cleanly, with the loop
    under the settings the report names."""
    from hil.runtime.rt import cpu_latency_in_force

    latency_before = cpu_latency_in_force()
    run = InProcessRun("inproc://emulator?mode=free-run", ["runtime.watchdog_ms=20"],
                       duration_s=0.5)
    res = run.run()
    assert res.failure is None, res.failure
    assert run.core.faults == 0
    assert res.scheduling == "SCHED_FIFO 50, memory locked, CPU latency 0 µs"
    assert ran_to_the_end(res.ticks, 500)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # undone after the run
    assert cpu_latency_in_force() in (None, latency_before)  # the request was dropped


def test_a_device_clock_slip_is_counted_apart_from_missed_ticks():
    """An emulator scheduled late slips its clock (DeviceCore.slip_when_late) instead of
    bursting; the host reports it as the device's lateness (device_slips, device_slip_ms),
    not as ticks it missed."""
    import time as _time

    from hil.runtime.runner import Runner
    from hil.runtime.transport import DeviceTransport
    from hil.sim_device import TrmsPlantPort
    from trms_link.device import DeviceCore

    cfg = load_config(SIM1, ["scenario.duration_s=0.3", "runtime.watchdog_ms=100",
                             "runtime.rt_priority=0", "runtime.lock_memory=false"])
    device = DeviceCore(TrmsPlantPort.from_config(cfg), slip_when_late=True,
                        min_tick_period_us=1000, max_tick_period_us=1000)
    runner = Runner(cfg, DeviceTransport(device, virtual=False))
    tick = runner.pipe.tick

    def slow_once(k, *args, **kwargs):
        if k == 100:
            _time.sleep(0.004)  # this process (and so the device in it) is 4 ms late
        return tick(k, *args, **kwargs)

    runner.pipe.tick = slow_once
    res = runner.run()
    assert res.failure is None, res.failure
    # The host sees the slips of the armed stream (the device also slips before the ARM).
    assert 1 <= res.device_slips <= device.slips
    assert res.device_slip_us >= 3000
    assert res.missed_ticks == 0
    rep = res.report(cfg.name)
    assert rep["timing"]["device_slips"] == res.device_slips


@pytest.mark.skipif(not rt_privileges(), reason="needs the CPU latency device (root); the "
                    "refusal is tested in test_rt.py")
def test_the_loop_holds_the_cpu_latency_request_while_it_runs_and_minus_one_makes_none():
    """runtime.cpu_latency_us = 0 (the default): idle CPUs poll while the loop runs (where
    the OS allows the request), and not after; -1: no request at all."""
    from hil.runtime.rt import cpu_latency_in_force

    before = cpu_latency_in_force()
    seen = {}
    for value in ("0", "-1"):
        run = InProcessRun("inproc://emulator?mode=free-run",
                           ["runtime.rt_priority=0", "runtime.lock_memory=false",
                            f"runtime.cpu_latency_us={value}"], duration_s=0.2)
        run.on_tick_k(100, lambda v=value: seen.__setitem__(v, cpu_latency_in_force()))
        res = run.run()
        assert res.failure is None, res.failure
        if value == "-1":
            assert res.scheduling == "normal"
            assert seen[value] == before
        else:
            assert res.scheduling == "normal, CPU latency 0 µs"
            assert seen[value] == 0
        assert cpu_latency_in_force() == before


def test_a_serving_emulator_holds_the_cpu_latency_request_until_it_stops():
    from hil.runtime.rt import CPU_LATENCY_DEVICE, cpu_latency_in_force

    before = cpu_latency_in_force()
    if before is None or not os.access(CPU_LATENCY_DEVICE, os.W_OK):
        pytest.skip(f"needs write access to {CPU_LATENCY_DEVICE} (root)")
    emulator = Child("emulate", "--pty", SIM1)
    try:
        assert emulator.first_line().startswith("/dev/")
        end = time.monotonic() + 5
        while cpu_latency_in_force() != 0 and time.monotonic() < end:
            time.sleep(0.01)
        assert cpu_latency_in_force() == 0
        emulator.proc.terminate()
        code, _, err = emulator.wait(10)
        assert code == 0, err
    finally:
        emulator.kill()
    assert cpu_latency_in_force() == before
