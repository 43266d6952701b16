"""``hil emulate`` / ``hil fake-device`` as a person runs them: a process, a pty or TCP port,
pyserial on the host side."""

from __future__ import annotations

import os
import select
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial
from device_process import DeviceProcess
from firmware_support import host_argv
from qemu_support import QemuBridge

from hil.cli import main
from trms_link.codec import TO_HOST, Deframer, Sample, Status, encode_sample
from trms_link.emulator import PtyLink
from trms_link.host import HostSession, LinkState

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 10.0
DEVICES = ["python", "c", "qemu"]
"""``hil emulate`` itself, or in its place the C firmware's host build (firmware/) or the
firmware cross-compiled for a Cortex-M4F on QEMU's mps2-an386 (tests/qemu_support.py)."""
STOPPED = {"python": "stopped", "c": "stopped", "qemu": "terminating on signal"}
"""What each device prints on stderr when a signal ends it (QEMU's own words: the firmware
inside sees no signal)."""


class Emulator(DeviceProcess):
    """A ``hil`` device command in a child process (or the C host build standing in for
    ``hil emulate``), and what it printed first."""

    def __init__(self, *args: str, device: str = "python"):
        argv = [sys.executable, "-m", "hil.cli", *args] if device == "python" else host_argv(*args)
        super().__init__(argv, f"hil {' '.join(args)}", cwd=ROOT)


@pytest.fixture
def spawn() -> Iterator[Callable[..., Emulator]]:
    started: list[Emulator | QemuBridge] = []

    def start(*args: str, device: str = "python") -> Emulator | QemuBridge:
        started.append(QemuBridge(*args) if device == "qemu" else Emulator(*args, device=device))
        return started[-1]

    yield start
    for emulator in started:
        emulator.stop(signal.SIGKILL)


def exchange(port: serial.SerialBase, host: HostSession, done: Callable[[], bool]) -> list:
    """Read and feed the host until ``done()`` (or fail after TIMEOUT_S)."""
    got: list = []
    deadline = time.monotonic() + TIMEOUT_S
    while not done():
        assert time.monotonic() < deadline, f"stuck in {host.state}: {host.reason}"
        got += host.feed(port.read(port.in_waiting or 1))
    return got


def next_sample(port: serial.SerialBase, host: HostSession) -> Sample:
    """The next sample the host accepts."""
    last = host.last_sample
    exchange(port, host, lambda: host.last_sample is not last)
    return host.last_sample


def handshake(port: serial.SerialBase, host: HostSession, watchdog_us: int = 2_000_000) -> list:
    """HELLO, CONFIGURE, ARM; returns what arrived while arming. The long default watchdog
    keeps a stalled CI machine from failing the round-trip tests; the watchdog test asks for
    the real one."""
    port.write(host.hello())
    exchange(port, host, lambda: host.state is not LinkState.HELLO_SENT)
    assert host.state is LinkState.OPEN, host.reason
    port.write(host.configure(watchdog_us=watchdog_us))
    exchange(port, host, lambda: host.state is LinkState.READY)
    port.write(host.arm())
    return exchange(port, host, lambda: host.state is LinkState.ARMED)


@pytest.mark.parametrize("device", DEVICES)
def test_lockstep_emulator_over_a_pty_answers_every_command_with_the_next_sample(spawn, device):
    emu = spawn("emulate", "--pty", "--lockstep", "--plant", "integrator", device=device)
    assert emu.where.startswith("/dev/")
    with serial.Serial(emu.where, timeout=1) as port:
        host = HostSession(0xE1)
        handshake(port, host)
        last = host.last_sample
        for k in range(500):
            u = 10 * (k % 250)  # within the 2.5 V limit
            port.write(host.command(last.seq, u, -u))
            cmd_seq = host.last_seq
            sample = next_sample(port, host)
            # The command answering sample k is the output of tick k + 1, at once.
            assert sample.seq == (last.seq + 1) & 0xFFFF and sample.cmd_seq == cmd_seq
            assert (sample.u_tail_mv, sample.u_main_mv) == (u, -u)
            assert sample.t_us - last.t_us == 1000 and not sample.status & Status.STALE
            last = sample
    assert host.samples_lost == 0 and host.counters.errors == 0
    code, err = emu.stop(signal.SIGTERM)
    assert code == 0 and STOPPED[device] in err


@pytest.mark.parametrize("device", DEVICES)
def test_free_run_emulator_keeps_its_rate_flags_stale_ticks_and_its_watchdog_fires(spawn, device):
    emu = spawn("emulate", "--free-run", "--plant", "integrator", device=device)
    with serial.Serial(emu.where, timeout=1) as port:
        host = HostSession(0xE2)
        arming = handshake(port, host, watchdog_us=20_000)
        got = exchange(port, host, lambda: bool(host.last_sample.status & Status.FAULT))
    armed = [s for s in got if type(s) is Sample and s.status & Status.ARMED]
    fault = host.last_sample
    assert armed and all(s.status & Status.STALE for s in armed)  # the host sent nothing
    seqs = [s.seq for s in got if type(s) is Sample]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # one sample per tick
    # Fed last by the ARM, after the last unarmed tick and at most one tick before the first
    # armed tick (more where the emulator's clock slipped in between: it was scheduled late;
    # protocol.md §7.2). The watchdog fires at the first tick 20 ms after the last feed:
    # within one tick spacing of it, which the samples' device times show.
    window = [m for m in armed if m.t_us <= fault.t_us] + [fault]
    spacing = max(b.t_us - a.t_us for a, b in zip(window, window[1:]))
    unarmed = [s for s in arming + got if type(s) is Sample and not s.status & Status.ARMED
               and s.t_us < armed[0].t_us]
    fed_after_us = unarmed[-1].t_us if unarmed else armed[0].t_us - max(spacing, 1000)
    assert fault.t_us - fed_after_us >= 20_000
    assert fault.t_us - armed[0].t_us <= 20_000 + max(spacing, 1000)
    assert (fault.u_tail_mv, fault.u_main_mv) == (0, 0) and fault.status & Status.WATCHDOG
    assert emu.stop(signal.SIGINT)[0] == 0


def test_tcp_emulator_is_a_pyserial_socket_url(spawn):
    emu = spawn("emulate", "--tcp", "0", "--lockstep", "--plant", "integrator")
    assert emu.where.startswith("socket://127.0.0.1:")
    with serial.serial_for_url(emu.where, timeout=1) as port:
        host = HostSession(0xE3)
        handshake(port, host)
        first = host.last_sample.seq  # disarmed, it streamed on its clock until the ARM
        for _ in range(50):
            port.write(host.command(host.last_sample.seq, 1, 1))
            next_sample(port, host)
    assert host.last_sample.seq == first + 50 and host.samples_lost == 0
    assert emu.stop()[0] == 0


@pytest.mark.parametrize("device", DEVICES)
def test_trms_emulator_serves_the_default_scenario(spawn, device):
    emu = spawn("emulate", "--lockstep", device=device)
    with serial.Serial(emu.where, timeout=1) as port:
        host = HostSession(0xE4)
        handshake(port, host)
        assert host.identity.min_tick_period_us == host.config.tick_period_us
        first = host.last_sample.seq
        for _ in range(20):
            port.write(host.command(host.last_sample.seq, 0, 1000))
            next_sample(port, host)
    assert host.last_sample.seq == first + 20 and host.last_sample.u_main_mv == 1000
    assert emu.stop()[0] == 0


def test_fake_device_over_a_pty_lies_about_its_version(spawn):
    emu = spawn("fake-device", "--pty", "--plant", "integrator", "--fault", "version=3")
    with serial.Serial(emu.where, timeout=1) as port:
        host = HostSession(0xE5)
        port.write(host.hello())
        exchange(port, host, lambda: host.state is not LinkState.HELLO_SENT)
    assert host.state is LinkState.REFUSED and host.identity.proto_major == 3
    assert emu.stop()[0] == 0


@pytest.mark.parametrize("argv, message", [
    (["emulate", "--tcp", "70000"], "a port is within 0..65535"),
    (["emulate", "--plant", "integrator", "x.yaml"], "takes no CONFIG"),
    (["fake-device", "--plant", "integrator", "--fault", "bogus=1"], "NAME one of"),
    (["fake-device", "--plant", "integrator", "--fault", "drop=2"], "probability"),
])
def test_user_mistakes_are_one_line_and_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_a_busy_tcp_port_is_a_usage_error(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert main(["emulate", "--tcp", str(port), "--plant", "integrator"]) == 2
    assert "cannot listen" in capsys.readouterr().err


def test_a_full_pty_drops_whole_bytes_and_the_next_write_resynchronises():
    link = PtyLink.open()
    try:
        frame = encode_sample(1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
        writes = 0
        while link.dropped_bytes == 0:  # nobody reads the host end: the buffer fills
            link.write(frame)
            writes += 1
        received = b""
        while select.select([link.slave], [], [], 0)[0]:
            received += os.read(link.slave, 65536)
        link.write(frame)  # starts with a delimiter: the truncated frame cannot swallow it
        received += os.read(link.slave, 65536)
        deframer = Deframer(TO_HOST)
        got = deframer.feed(received)
        assert len(got) == writes  # all whole frames, the truncated one lost, the new one in
        assert deframer.counters.errors <= 1 and link.dropped_bytes < len(frame) * 2
    finally:
        link.close()
