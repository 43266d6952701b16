"""Wire-protocol benchmarks: the codec's per-tick cost, and round trips through a pty.

- ``codec_pair_us``: encode + decode (through the deframer, as on the link) of one SAMPLE and
  one COMMAND, in µs per pair: ``{"median", "p99", "cobs_c"}`` over batches (``cobs_c``: the
  COBS C extension was used). Target: median <= 10 µs.
- ``pty_roundtrips_per_s``: a lockstep ``hil emulate --plant integrator`` in a child process,
  its pty opened with pyserial and driven by ``trms_link.host.HostSession``; SAMPLE -> COMMAND
  -> next SAMPLE round trips per second, the median over windows. Target: >= 5000. The loop
  reads and writes the port's descriptor directly, as the host runtime does (pyserial's
  ``write`` adds two ``select`` calls). The stand-in plant keeps the figure about the link and
  the protocol, not the TRMS integration.
"""

from __future__ import annotations

import os
import select
import statistics
import subprocess
import sys
import time
from pathlib import Path

import serial

from trms_link.codec import ACCELERATED, Deframer, encode_command, encode_sample
from trms_link.host import HostSession, LinkState

ROOT = Path(__file__).resolve().parents[1]


def codec_pair_us(batches: int = 300, pairs: int = 200) -> dict:
    """µs per SAMPLE + COMMAND encode/decode pair: median and 99th percentile of batches."""
    device_rx, host_rx = Deframer(), Deframer()
    per_pair = []
    for b in range(batches):
        t0 = time.perf_counter()
        for k in range(pairs):
            host_rx.feed(encode_sample(k, 1_000_000 + k, b, 1200, -850, 40_321 + k, -421,
                                       1234, -567, 0x81))
            device_rx.feed(encode_command(k, 0x1234ABCD, k, 1200, -850))
        per_pair.append((time.perf_counter() - t0) / pairs * 1e6)
    assert device_rx.counters.frames == host_rx.counters.frames == batches * pairs
    q = statistics.quantiles(per_pair, n=100)
    return {"median": round(statistics.median(per_pair), 3), "p99": round(q[98], 3),
            "cobs_c": ACCELERATED}


def _read_until(port: serial.Serial, host: HostSession, done, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f"emulator stuck in {host.state}: {host.reason}")
        host.feed(port.read(port.in_waiting or 1))


def roundtrip_rates(argv: list[str], windows: int, per_window: int) -> list[float]:
    """Round trips per second of each window (after one to warm up) against the lockstep
    device that ``argv`` serves on a pty (``hil emulate``, the C host build): one COMMAND
    answers each SAMPLE, written and read on the pty's descriptor."""
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        if not select.select([proc.stdout], [], [], 10.0)[0]:
            raise RuntimeError(f"{argv[0]} printed no pty path")
        path = proc.stdout.readline().strip()
        with serial.Serial(path, timeout=1) as port:
            host = HostSession(0xBE7C)
            port.write(host.hello())
            _read_until(port, host, lambda: host.state is LinkState.OPEN)
            # A long watchdog: a shared VM can stall a process for tens of ms, and this
            # measures throughput, not the safety net.
            port.write(host.configure(watchdog_us=1_000_000))
            _read_until(port, host, lambda: host.state is LinkState.READY)
            port.write(host.arm())
            _read_until(port, host, lambda: host.state is LinkState.ARMED)
            rates = []
            fd = port.fd
            for w in range(windows + 1):  # the first window warms up
                t0 = time.perf_counter()
                for _ in range(per_window):
                    last = host.last_sample
                    os.write(fd, host.command(last.seq, 100, -100))
                    while host.last_sample is last:
                        if not select.select([fd], [], [], 1.0)[0]:
                            raise RuntimeError("no sample within 1 s")
                        host.feed(os.read(fd, 4096))
                if w:
                    rates.append(per_window / (time.perf_counter() - t0))
            if host.state is not LinkState.ARMED or host.samples_lost:
                raise RuntimeError(f"link degraded: {host.state} {host.reason}")
        return rates
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def pty_roundtrips_per_s(windows: int = 7, per_window: int = 3000) -> float:
    """Median round trips per second through a lockstep emulator on a pty."""
    return round(statistics.median(roundtrip_rates(
        [sys.executable, "-m", "hil.cli", "emulate", "--pty", "--lockstep", "--plant",
         "integrator"], windows, per_window)), 1)


BENCHMARKS = {
    "codec_pair_us": codec_pair_us,
    "pty_roundtrips_per_s": pty_roundtrips_per_s,
}
