"""A device in a child process for the tests: ``hil emulate`` / ``hil fake-device``, the C host
build, or QEMU running the Cortex-M4F image; the port it serves, and its end by its PID."""

from __future__ import annotations

import select
import signal
import subprocess
from pathlib import Path

import pytest

TIMEOUT_S = 10.0
"""How long a device may take to name its port, and to exit after a signal (s)."""


class DeviceProcess:
    """``argv`` started with pipes; ``where`` is the first line it printed (its pty path or
    ``socket://`` URL), read here within :data:`TIMEOUT_S` or the test fails."""

    def __init__(self, argv: list[str], what: str, cwd: Path | None = None):
        self.proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], TIMEOUT_S)
        if not ready:
            self.stop(signal.SIGKILL)
            pytest.fail(f"{what} printed nothing in {TIMEOUT_S} s")
        self.where = self.proc.stdout.readline().strip()

    def stop(self, sig: int = signal.SIGTERM) -> tuple[int, str]:
        """Signal the device (by its PID) and reap it: its exit status and its stderr."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            _, err = self.proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return self.proc.returncode, err
