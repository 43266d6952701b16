"""The bridge firmware cross-compiled for a Cortex-M4F and run on QEMU's ``mps2-an386``.

``make -C firmware qemu`` builds ``firmware/build/arm/trms-bridge-qemu.elf``: the core, the
QEMU board's HAL (``firmware/boards/qemu-mps2-an386``) and a plant (the C TRMS plant or the
double integrator), lockstep unless told otherwise. :class:`QemuBridge` runs it as a device
on a pty, in place of ``hil emulate`` or the host build: it starts ::

    qemu-system-arm -M mps2-an386 -display none -monitor none -serial pty \\
        -semihosting-config enable=on,target=native,arg=trms-bridge-qemu,arg=OPTION... \\
        -kernel trms-bridge-qemu.elf

waits for QEMU's ``char device redirected to /dev/pts/N (label serial0)``, and ends QEMU by
its PID. The options are the host build's (``--lockstep``, ``--free-run``, ``--plant``,
``--params``), passed to the firmware by semihosting. The machine keeps QEMU's defaults:
with ``-nodefaults`` or ``-nic none``, QEMU 7.2 never read the pty (its main loop was not
woken to poll it); the default user-mode network, which the firmware never touches, wakes it.

QEMU reads a pty only while some process has it open, and it looks for one once a second: a
host that opened the pty after QEMU started would wait up to a second for its first answer
(as long as ``runtime.handshake_timeout_ms``). The host build holds its own pty open for that
reason; :class:`QemuBridge` does the same, and returns only when the firmware has answered a
PING on it, so that QEMU is known to read the pty. That PING is the device's first frame
received and its PONG the device's first frame sent after its boot announcement (which QEMU
dropped: no one had the pty open); the PING opens no session and feeds no watchdog.

Not a test module (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import functools
import os
import re
import select
import shutil
import signal
import subprocess
import time
import tty

import pytest
from device_process import DeviceProcess
from firmware_support import BUILD, FIRMWARE

from trms_link.codec import TO_HOST, Deframer, Ping, Pong, encode

__all__ = ["QEMU", "QEMU_ELF", "QemuBridge", "build_qemu", "missing_tools", "qemu_argv"]

QEMU = "qemu-system-arm"
QEMU_ELF = BUILD / "arm" / "trms-bridge-qemu.elf"
ARM_CC = "arm-none-eabi-gcc"
TIMEOUT_S = 10.0
_BANNER = re.compile(r"char device redirected to (\S+) \(label serial0\)")


def missing_tools(*tools: str) -> str | None:
    """Why the Cortex-M4F builds cannot be made or run here (``tools`` and newlib for the
    target), or ``None``."""
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if ARM_CC in tools and ARM_CC not in missing:
        libc = subprocess.run([ARM_CC, "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard",
                               "-mfpu=fpv4-sp-d16", "-print-file-name=libc_nano.a"],
                              capture_output=True, text=True).stdout.strip()
        if not os.path.isabs(libc):
            missing.append("newlib for it")
    if not missing:
        return None
    return (f"no {' and no '.join(missing)} on this machine (Debian: apt-get install make "
            "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")


@functools.cache
def _make() -> str:
    """Run ``make -C firmware qemu`` once per test session; its output, or why not."""
    why = missing_tools("make", ARM_CC, QEMU)
    if why:
        return f"skip: {why}"
    proc = subprocess.run(["make", "-C", str(FIRMWARE), "qemu"], capture_output=True,
                          text=True, timeout=600)
    if proc.returncode != 0:
        return f"fail: make -C firmware qemu exited {proc.returncode}:\n{proc.stdout}{proc.stderr}"
    return "ok"


def build_qemu() -> None:
    """Build the QEMU image (incrementally); skip the test where the tools are missing."""
    result = _make()
    if result.startswith("skip: "):
        pytest.skip(result[6:])
    if result != "ok":
        pytest.fail(result[6:])


def qemu_argv(*args: str) -> list[str]:
    """QEMU's command line running the firmware with ``hil emulate``'s arguments
    (``emulate`` first; ``--pty`` is what QEMU gives anyway)."""
    if not args or args[0] != "emulate":
        raise ValueError(f"the QEMU build stands in for 'hil emulate', not {args[:1]}")
    options = [a for a in args[1:] if a != "--pty"]
    if "--tcp" in options:
        raise ValueError("the QEMU build serves a pty, not --tcp")
    if any("," in a for a in options):  # QEMU's option syntax would split it
        raise ValueError(f"a semihosting argument cannot hold a comma: {options}")
    build_qemu()
    semihosting = ",".join(["enable=on", "target=native", "arg=trms-bridge-qemu",
                            *(f"arg={a}" for a in options)])
    return [QEMU, "-M", "mps2-an386", "-display", "none", "-monitor", "none", "-serial", "pty",
            "-semihosting-config", semihosting, "-kernel", str(QEMU_ELF)]


class QemuBridge(DeviceProcess):
    """The QEMU image as a device in a child process: the pty it serves, and its end.

    Attributes
    ----------
    proc : subprocess.Popen
        QEMU.
    where : str
        The pty (``/dev/pts/N``), held open here until :meth:`stop`.
    """

    def __init__(self, *args: str):
        self._held = -1
        self.proc = subprocess.Popen(qemu_argv(*args), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        try:
            ready, _, _ = select.select([self.proc.stdout], [], [], TIMEOUT_S)
            line = self.proc.stdout.readline() if ready else ""
            found = _BANNER.search(line)
            if found is None:
                code, err = self.stop(signal.SIGKILL)
                pytest.fail(f"QEMU named no pty within {TIMEOUT_S} s (exit {code}): "
                            f"{line!r} {err}")
            self.where = found.group(1)
            self._held = os.open(self.where, os.O_RDWR | os.O_NOCTTY)
            self._wait_until_served()
        except BaseException:
            self.stop(signal.SIGKILL)
            raise

    def _wait_until_served(self, nonce: int = 0x51454D55) -> None:
        """PING the firmware on the held pty until its PONG: QEMU reads the pty."""
        tty.setraw(self._held)  # as QEMU left it; echo would send the PING back
        os.write(self._held, encode(Ping(seq=0, nonce=nonce)))
        deframer = Deframer(TO_HOST)
        end = time.monotonic() + TIMEOUT_S
        while (left := end - time.monotonic()) > 0 and self.proc.poll() is None:
            if select.select([self._held], [], [], min(left, 0.5))[0]:
                try:
                    got = deframer.feed(os.read(self._held, 4096))
                except OSError:  # EIO: QEMU closed the pty
                    break
                if any(type(m) is Pong and m.nonce == nonce for m in got):
                    return
        code, err = self.stop(signal.SIGKILL)
        pytest.fail(f"the firmware on QEMU answered no PING (waited up to {TIMEOUT_S} s; "
                    f"QEMU's exit status {code}): {err}")

    def stop(self, sig: int = signal.SIGTERM) -> tuple[int, str]:
        """Signal QEMU (by its PID), reap it; its exit status and what it wrote on stderr
        (the firmware's description, by semihosting, and QEMU's own messages)."""
        code, err = super().stop(sig)
        if self._held >= 0:
            os.close(self._held)
            self._held = -1
        return code, err
