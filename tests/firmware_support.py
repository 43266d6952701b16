"""The C firmware for the tests: building it, its host binary, and its core as a Python object.

:class:`CDeviceCore` is the C device core (``firmware/core``) on an injected clock, loaded with
ctypes from the host build's ``libtrms_harness.so``: it has the interface of
:class:`trms_link.device.DeviceCore` (``boot``, ``receive``, ``poll``, ``settle``,
``next_deadline_us`` and the properties a test looks at) and drives a plant of the caller's,
so the conformance tests written for the Python core run against the C core unchanged.
"""

from __future__ import annotations

import ctypes
import functools
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from trms_link.codec import PROTOCOL_MAJOR, PROTOCOL_MINOR, SCHEMA_HASH, DeviceState, ResetCause
from trms_link.device import FIRMWARE_VERSION, MAX_TICK_PERIOD_US, PlantPort

__all__ = ["FIRMWARE", "BUILD", "HOST_BINARY", "build_firmware", "host_argv", "CDeviceCore"]

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"
HOST_BINARY = BUILD / "trms-bridge-host"
_HARNESS = BUILD / "libtrms_harness.so"

_LATE_SLIP, _LATE_BURST = 1, 2  # trms_late_policy
_CONFIG_ERRORS = {
    1: "encoder_counts_per_rev {counts} is refused by the C core (0 < counts <= 2^32 - 1)",
    2: "tacho_rad_s_per_count {tacho} is refused by the C core: not in (0, 4.29] rad/s",
    3: "tick periods {min}..{max} µs are refused by the C core (within 1..1000000 µs)",
    4: "voltage_limit_v {volts} is refused by the C core (> 0)",
}
_INT64 = (-(2**63), 2**63 - 1)
_INT32 = (-(2**31), 2**31 - 1)


@functools.cache
def _make() -> str:
    """Run ``make -C firmware host`` once per test session; its output, or why it failed."""
    cc = os.environ.get("CC", "cc")
    if shutil.which("make") is None or shutil.which(cc) is None:
        return f"skip: no make or no C compiler ({cc}) on this machine"
    proc = subprocess.run(["make", "-C", str(FIRMWARE), "host"], capture_output=True,
                          text=True, timeout=600)
    if proc.returncode != 0:
        return f"fail: make -C firmware host exited {proc.returncode}:\n{proc.stdout}{proc.stderr}"
    return "ok"


def build_firmware() -> None:
    """Build the host build (incrementally); skip the test where there is no make or cc."""
    result = _make()
    if result.startswith("skip: "):
        pytest.skip(result[6:])
    if result != "ok":
        pytest.fail(result[6:])


def host_argv(*args: str) -> list[str]:
    """The host build's command line for ``hil emulate``'s arguments (``emulate`` first)."""
    if not args or args[0] != "emulate":
        raise ValueError(f"the C host build stands in for 'hil emulate', not {args[:1]}")
    build_firmware()
    return [str(HOST_BINARY), *args[1:]]


def _clip(value: int, bounds: tuple[int, int]) -> int:
    return min(max(int(value), bounds[0]), bounds[1])


class _Counters(ctypes.Structure):
    """The C deframer's counters (trms_counters), in the device's memory: u32s that wrap."""

    _fields_ = [(name, ctypes.c_uint32)
                for name in ("frames", "cobs", "length", "crc", "unknown", "overflow")]


_READ = ctypes.CFUNCTYPE(None, ctypes.POINTER(ctypes.c_int64))
_ADVANCE = ctypes.CFUNCTYPE(None, ctypes.c_double, ctypes.c_double)
_START = ctypes.CFUNCTYPE(None)


@functools.cache
def _library() -> ctypes.CDLL:
    build_firmware()
    lib = ctypes.CDLL(str(_HARNESS))
    p, i64, u32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_uint32
    lib.harness_new.restype = p
    lib.harness_new.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, u32, u32,
                                ctypes.c_uint64, u32, u32, u32, u32, u32, _READ, _ADVANCE,
                                _START, ctypes.POINTER(ctypes.c_int)]
    lib.harness_free.argtypes = [p]
    lib.harness_boot.argtypes = [p, i64, ctypes.c_uint8]
    lib.harness_receive.argtypes = [p, ctypes.c_char_p, ctypes.c_size_t, i64]
    lib.harness_poll.argtypes = [p, i64]
    lib.harness_settle.argtypes = [p]
    lib.harness_take.restype = ctypes.POINTER(ctypes.c_uint8)
    lib.harness_take.argtypes = [p, ctypes.POINTER(ctypes.c_size_t)]
    lib.harness_next_deadline.argtypes = [p, ctypes.POINTER(i64)]
    for name, restype in (("state", ctypes.c_int),
                          ("faults", ctypes.c_int), ("session", u32), ("tick", u32),
                          ("out_tail_mv", ctypes.c_int16), ("out_main_mv", ctypes.c_int16),
                          ("slips", u32), ("slipped_us", i64), ("skipped_ticks", u32)):
        fn = getattr(lib, f"harness_{name}")
        fn.restype, fn.argtypes = restype, [p]
    lib.harness_counters.restype = ctypes.POINTER(_Counters)
    lib.harness_counters.argtypes = [p]
    return lib


class CDeviceCore:
    """The C device core with the interface of :class:`trms_link.device.DeviceCore`.

    Parameters
    ----------
    plant : PlantPort
        The plant the outputs drive and the sensors read (Python). Its readings reach the C
        core as its HAL's: encoders as int64, tachos as int32 (saturated to those).
    lockstep, device_uid, min_tick_period_us, max_tick_period_us, proto_major, proto_minor,
    schema_hash, slip_when_late
        As for :class:`~trms_link.device.DeviceCore`. Free-run without ``slip_when_late``
        runs every overdue tick back to back (the Python core's default).
    late_skip : bool
        Free-run: the firmware's rule for a late tick handler instead (protocol.md §7.2).

    Attributes
    ----------
    instances : int
        How many were made (class attribute): a test can tell that it drove the C core.
    """

    instances = 0

    def __init__(self, plant: PlantPort, *, lockstep: bool = False,
                 device_uid: int = 0x454D_554C_4154_4F52, min_tick_period_us: int = 100,
                 max_tick_period_us: int = MAX_TICK_PERIOD_US,
                 proto_major: int = PROTOCOL_MAJOR, proto_minor: int = PROTOCOL_MINOR,
                 schema_hash: int = SCHEMA_HASH, slip_when_late: bool = False,
                 late_skip: bool = False):
        CDeviceCore.instances += 1
        self.plant = plant
        self.lockstep = lockstep
        lib = self._lib = _library()
        counts = int(plant.encoder_counts_per_rev)
        tacho = round(plant.tacho_rad_s_per_count * 1e9)
        max_mv = min(0x7FFF, round(plant.voltage_limit_v * 1000.0))
        # What a u32 cannot hold goes in as 0, which the C core refuses.
        fits = [v if 0 < v <= 0xFFFF_FFFF else 0
                for v in (min_tick_period_us, max_tick_period_us, counts, tacho, max_mv)]
        late = 0 if late_skip else _LATE_SLIP if slip_when_late else _LATE_BURST
        # The callbacks live as long as the device: the C side holds their addresses.
        self._callbacks = (_READ(self._read), _ADVANCE(plant.advance), _START(plant.start))
        error = ctypes.c_int(0)
        self._h = lib.harness_new(int(lockstep), late, proto_major, proto_minor, schema_hash,
                                  FIRMWARE_VERSION, device_uid, *fits, *self._callbacks,
                                  ctypes.byref(error))
        if not self._h:
            raise ValueError(_CONFIG_ERRORS[error.value].format(
                counts=counts, tacho=plant.tacho_rad_s_per_count, min=min_tick_period_us,
                max=max_tick_period_us, volts=plant.voltage_limit_v))

    def __del__(self) -> None:
        h = getattr(self, "_h", None)
        if h:
            self._lib.harness_free(h)

    def _read(self, out: ctypes.Array) -> None:
        yaw, pitch, tail, main = self.plant.read()
        out[0], out[1] = _clip(yaw, _INT64), _clip(pitch, _INT64)
        out[2], out[3] = _clip(tail, _INT32), _clip(main, _INT32)

    def _take(self) -> bytes:
        n = ctypes.c_size_t(0)
        data = self._lib.harness_take(self._h, ctypes.byref(n))
        return ctypes.string_at(data, n.value)

    # --- the transport's interface ---------------------------------------------------------

    def boot(self, now_us: int, reset_cause: ResetCause = ResetCause.POWER_ON) -> bytes:
        """Power on (the plant reset, then the C boot); the announcement's bytes."""
        self.plant.reset()
        self._lib.harness_boot(self._h, now_us, int(reset_cause))
        return self._take()

    def receive(self, data: bytes, now_us: int) -> bytes:
        """Bytes received at ``now_us`` (µs); the bytes the device sends."""
        self._lib.harness_receive(self._h, data, len(data), now_us)
        return self._take()

    def poll(self, now_us: int) -> bytes:
        """Time passes to ``now_us`` (µs); the bytes the device sends."""
        self._lib.harness_poll(self._h, now_us)
        return self._take()

    def settle(self) -> None:
        """Integrate the last tick's input (the plant's advance), as ``DeviceCore.settle``."""
        self._lib.harness_settle(self._h)

    def next_deadline_us(self) -> int | None:
        """When :meth:`poll` must next run (µs), ``None``: no ticks."""
        due = ctypes.c_int64(0)
        if not self._lib.harness_next_deadline(self._h, ctypes.byref(due)):
            return None
        return due.value

    # --- what a test may look at -----------------------------------------------------------

    @property
    def state(self) -> DeviceState:
        """Session state."""
        return DeviceState(self._lib.harness_state(self._h))

    @property
    def faults(self) -> int:
        """Latched fault bits."""
        return int(self._lib.harness_faults(self._h))

    @property
    def session(self) -> int:
        """Open session id, 0 if none."""
        return int(self._lib.harness_session(self._h))

    @property
    def outputs_mv(self) -> tuple[int, int]:
        """``(tail, main)`` voltages (mV) of the current tick."""
        return (int(self._lib.harness_out_tail_mv(self._h)),
                int(self._lib.harness_out_main_mv(self._h)))

    @property
    def tick(self) -> int:
        """The next SAMPLE's number (mod 2^32 in C)."""
        return int(self._lib.harness_tick(self._h))

    @property
    def counters(self) -> _Counters:
        """The C deframer's counters, in place (assigning to a field writes the device's)."""
        return self._lib.harness_counters(self._h).contents

    @property
    def slips(self) -> int:
        """Times a slipping clock slipped."""
        return int(self._lib.harness_slips(self._h))

    @property
    def slipped_us(self) -> int:
        """How far it slipped in all (µs)."""
        return int(self._lib.harness_slipped_us(self._h))

    @property
    def skipped_ticks(self) -> int:
        """Ticks a late tick handler skipped (``late_skip``)."""
        return int(self._lib.harness_skipped_ticks(self._h))
