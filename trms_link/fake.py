"""The fake device: the device core with fault-injection switches, for tests and for people.

:class:`FakeDevice` has the same sans-I/O interface as :class:`trms_link.device.DeviceCore`
(``boot``, ``receive``, ``poll``, ``next_deadline_us``), so it runs in-process in tests or
behind a pty/TCP transport (``hil fake-device --pty --fault corrupt=0.05``). The switches in
:class:`Faults` shape what the device sends (corrupt, drop, duplicate, delay, reorder, garbage
bursts), make it hang or reboot, lie about its protocol version or schema, or make its sensors
stuck or out of range. ``docs/protocol.md`` (§ "Fake device") lists what each one does.
"""

from __future__ import annotations

import bisect
import math
import random
from collections import Counter
from dataclasses import dataclass, fields, replace

from trms_link.codec import PROTOCOL_MAJOR, SCHEMA_HASH, ResetCause
from trms_link.device import DeviceCore, PlantPort

__all__ = ["Faults", "FakeDevice", "SENSORS", "OUTPUTS", "CHANNELS", "parse_faults"]

SENSORS = ("enc_yaw", "enc_pitch", "tacho_tail", "tacho_main")
"""Sensor names for ``stuck`` and ``out_of_range`` (or ``all``)."""
OUTPUTS = ("out_tail", "out_main")
"""Output names for ``invert``."""
CHANNELS = SENSORS + OUTPUTS
"""Every channel of the bridge, as ``invert`` (and the config's ``rig:`` section) name them."""

# Readings outside the wire fields (int32 encoders, int16 tachos): the device saturates them.
_OUT_OF_RANGE = (2**31 + 1000, -(2**31) - 1000, 40_000, -40_000)


@dataclass
class Faults:
    """Fault-injection switches, all off by default. Probabilities are per frame sent.

    Attributes
    ----------
    corrupt : float
        Flip one random bit of a sent frame (the host's CRC or COBS check then fails).
    drop : float
        Lose a sent frame.
    duplicate : float
        Send a frame twice.
    delay : float
        Hold a frame back ``delay_s`` (later frames overtake it).
    delay_s : float
        How long a delayed frame is held (s).
    reorder : float
        Swap a frame with the next one sent (sent alone after ``delay_s`` if none follows).
    garbage : float
        Send a burst of 1..``garbage_max`` random bytes and a delimiter before a frame (line
        noise between frames; ``corrupt`` is noise inside one).
    garbage_max : int
        Longest garbage burst (bytes).
    silent_at_s : float or None
        From this time on the device hangs: reads nothing, sends nothing, never ticks.
    reboot_at_s : float or None
        At this time the device reboots once: a new boot announcement, the session is lost.
    version : int or None
        Protocol major version the device claims (and checks HELLOs against).
    schema : int or None
        Schema hash the device claims (and checks HELLOs against).
    stuck : str or None
        Sensor (``enc_yaw``, ``enc_pitch``, ``tacho_tail``, ``tacho_main``, ``all``) that
        keeps reading the value it had at ``stuck_at_s``.
    stuck_at_s : float
        When the sensor sticks (s).
    out_of_range : str or None
        Sensor that reads outside its wire field from ``out_of_range_at_s`` on.
    out_of_range_at_s : float
        When the sensor goes out of range (s).
    invert : str or None
        Channels wired the other way round, comma-separated (``enc_yaw``, ``enc_pitch``,
        ``tacho_tail``, ``tacho_main``, ``out_tail``, ``out_main``): a sensor reads the
        negated value; an output drives its rotor with the negated voltage while the SAMPLE
        still reports the commanded one (the device cannot know). ``hil probe --bump`` names
        such a channel.
    seed : int
        Seed of the random choices.

    Times are seconds since the fake device first booted, on the clock it is fed.
    """

    corrupt: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.005
    reorder: float = 0.0
    garbage: float = 0.0
    garbage_max: int = 32
    silent_at_s: float | None = None
    reboot_at_s: float | None = None
    version: int | None = None
    schema: int | None = None
    stuck: str | None = None
    stuck_at_s: float = 0.0
    out_of_range: str | None = None
    out_of_range_at_s: float = 0.0
    invert: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "duplicate", "delay", "reorder", "garbage"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}={p}: a probability must be within [0, 1]")
        for name in ("stuck", "out_of_range"):
            sensor = getattr(self, name)
            if sensor is not None and sensor not in (*SENSORS, "all"):
                raise ValueError(f"{name}={sensor}: expected one of {', '.join(SENSORS)}, all")
        for channel in self.inverted:
            if channel not in CHANNELS:
                raise ValueError(f"invert={self.invert}: {channel!r} is not a channel; expected "
                                 f"one or more of {', '.join(CHANNELS)} (comma-separated)")
        if self.delay_s < 0.0 or self.garbage_max < 1:
            raise ValueError("delay_s must be >= 0 and garbage_max >= 1")


    @property
    def inverted(self) -> tuple[str, ...]:
        """The channels of ``invert``."""
        return tuple(c.strip() for c in self.invert.split(",")) if self.invert else ()


def parse_faults(items: list[str], base: Faults | None = None) -> Faults:
    """``["corrupt=0.05", "reboot_at_s=3", ...]`` to :class:`Faults`.

    Raises
    ------
    ValueError
        Unknown name, missing ``=``, or a value of the wrong type or range (one line).
    """
    kinds = {f.name: f.type for f in fields(Faults)}
    changes: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in kinds:
            raise ValueError(f"--fault {item!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(kinds)}")
        kind = str(kinds[name]).split()[0]  # "float", "int" or "str" (maybe "| None")
        try:
            changes[name] = (float(text) if kind == "float" else
                             int(text, 0) if kind == "int" else text.strip())
        except ValueError:
            what = {"float": "a number", "int": "an integer"}[kind]
            raise ValueError(f"--fault {item!r}: {text.strip()!r} is not {what}") from None
        if kind == "float" and not math.isfinite(changes[name]):
            raise ValueError(f"--fault {item!r}: expected a finite number, got {text.strip()}")
    return replace(base or Faults(), **changes)  # type: ignore[arg-type]


class _FaultyPlant:
    """The real plant with sensors that can stick or leave their range."""

    def __init__(self, plant: PlantPort, fake: FakeDevice):
        self._plant = plant
        self._fake = fake
        self.encoder_counts_per_rev = plant.encoder_counts_per_rev
        self.tacho_rad_s_per_count = plant.tacho_rad_s_per_count
        self.voltage_limit_v = plant.voltage_limit_v
        self._stuck_values: tuple[int, ...] | None = None

    def reset(self) -> None:
        self._plant.reset()

    def advance(self, u_tail_v: float, u_main_v: float) -> None:
        inverted = self._fake.faults.inverted
        if inverted:
            u_tail_v = -u_tail_v if "out_tail" in inverted else u_tail_v
            u_main_v = -u_main_v if "out_main" in inverted else u_main_v
        self._plant.advance(u_tail_v, u_main_v)

    def start(self) -> None:
        self._plant.start()

    def read(self) -> tuple[int, int, int, int]:
        values = list(self._plant.read())
        f, t = self._fake.faults, self._fake.time_s
        for i, name in enumerate(SENSORS):  # the wiring first: a reversed channel reads -x
            if name in f.inverted:
                values[i] = -values[i]
        if f.stuck is not None and t >= f.stuck_at_s:
            if self._stuck_values is None:
                self._stuck_values = tuple(values)
                self._fake.injected["stuck"] += 1
            for i, name in enumerate(SENSORS):
                if f.stuck in (name, "all"):
                    values[i] = self._stuck_values[i]
        if f.out_of_range is not None and t >= f.out_of_range_at_s:
            self._fake.injected["out_of_range"] += 1
            for i, name in enumerate(SENSORS):
                if f.out_of_range in (name, "all"):
                    values[i] = _OUT_OF_RANGE[i]
        return values[0], values[1], values[2], values[3]


class FakeDevice:
    """A :class:`~trms_link.device.DeviceCore` whose link and sensors misbehave on purpose.

    Parameters
    ----------
    plant : PlantPort
        The plant behind the device.
    faults : Faults, optional
        The switches; the attribute ``faults`` may be changed at any time, except ``version``
        and ``schema``, which are read here.
    **core_options
        Passed to :class:`~trms_link.device.DeviceCore` (``lockstep``, tick period bounds...).

    Attributes
    ----------
    core : DeviceCore
        The device core inside.
    injected : collections.Counter
        How many times each fault was applied (``drop``, ``corrupt``, ``reboot``...).
    """

    def __init__(self, plant: PlantPort, faults: Faults | None = None, **core_options: object):
        self.faults = faults if faults is not None else Faults()
        f = self.faults
        self.core = DeviceCore(
            _FaultyPlant(plant, self),
            proto_major=f.version if f.version is not None else PROTOCOL_MAJOR,
            schema_hash=f.schema if f.schema is not None else SCHEMA_HASH,
            **core_options)  # type: ignore[arg-type]
        self.injected: Counter[str] = Counter()
        self.time_s = 0.0
        self._rng = random.Random(f.seed)
        self._start_us: int | None = None
        self._rebooted = False
        self._held: list[tuple[int, bytes]] = []  # (release time, wire frame), release order
        self._swap: bytes | None = None  # a frame waiting for the next one to overtake it
        self._swap_until = 0

    # --- the transport's interface ---------------------------------------------------------

    def boot(self, now_us: int) -> bytes:
        """Power on; the announcement goes through the link faults like any frame."""
        self._start_us = now_us
        self._set_time(now_us)
        return self._shape(self.core.boot(now_us), now_us)

    def receive(self, data: bytes, now_us: int) -> bytes:
        """As :meth:`DeviceCore.receive`, with the faults applied."""
        if self._set_time(now_us):
            return b""
        return self._step(now_us, data)

    def poll(self, now_us: int) -> bytes:
        """As :meth:`DeviceCore.poll`, with the faults applied."""
        if self._set_time(now_us):
            return b""
        return self._step(now_us, None)

    def settle(self) -> None:
        """As :meth:`DeviceCore.settle`."""
        self.core.settle()

    def next_deadline_us(self) -> int | None:
        """The core's deadline, or earlier for a held frame or a pending reboot."""
        if self._silent():
            return None
        core = self.core.next_deadline_us()
        due = [] if core is None else [core]
        if self._held:
            due.append(self._held[0][0])
        if self._swap is not None:
            due.append(self._swap_until)
        f = self.faults
        if f.reboot_at_s is not None and not self._rebooted and self._start_us is not None:
            due.append(self._start_us + round(f.reboot_at_s * 1e6))
        return min(due) if due else None

    # --- internals -------------------------------------------------------------------------

    def _set_time(self, now_us: int) -> bool:
        """Update ``time_s``; True if the device has stopped answering."""
        if self._start_us is None:
            raise RuntimeError("FakeDevice.boot() must be called first")
        self.time_s = (now_us - self._start_us) / 1e6
        if self._silent():
            self.injected["silent"] = 1
            return True
        return False

    def _silent(self) -> bool:
        f = self.faults
        return f.silent_at_s is not None and self.time_s >= f.silent_at_s

    def _step(self, now_us: int, data: bytes | None) -> bytes:
        out = bytearray()
        f = self.faults
        if f.reboot_at_s is not None and not self._rebooted and self.time_s >= f.reboot_at_s:
            self._rebooted = True
            self.injected["reboot"] += 1
            sent = self.core.boot(now_us, ResetCause.SOFTWARE)
        else:
            sent = self.core.receive(data, now_us) if data is not None else self.core.poll(now_us)
        out += self._release(now_us)
        out += self._shape(sent, now_us)
        return bytes(out)

    def _release(self, now_us: int) -> bytes:
        out = bytearray()
        while self._held and self._held[0][0] <= now_us:
            out += self._held.pop(0)[1]
        if self._swap is not None and self._swap_until <= now_us:
            out += self._swap
            self._swap = None
        return bytes(out)

    def _shape(self, sent: bytes, now_us: int) -> bytes:
        """Apply the per-frame link faults to the frames the core sent."""
        f, rng, n = self.faults, self._rng, self.injected
        out = bytearray(b"\0" if sent.startswith(b"\0") else b"")
        for body in sent.split(b"\0"):
            if not body:
                continue
            frame = body + b"\0"
            if f.drop and rng.random() < f.drop:
                n["drop"] += 1
                continue
            if f.corrupt and rng.random() < f.corrupt:
                n["corrupt"] += 1
                broken = bytearray(frame)
                broken[rng.randrange(len(body))] ^= 1 << rng.randrange(8)
                frame = bytes(broken)
            if f.garbage and rng.random() < f.garbage:
                n["garbage"] += 1
                frame = rng.randbytes(rng.randint(1, f.garbage_max)) + b"\0" + frame
            if f.duplicate and rng.random() < f.duplicate:
                n["duplicate"] += 1
                frame = frame + frame
            if f.delay and rng.random() < f.delay:
                n["delay"] += 1
                bisect.insort(self._held, (now_us + round(f.delay_s * 1e6), frame),
                              key=lambda held: held[0])
                continue
            if self._swap is not None:
                out += frame + self._swap
                self._swap = None
                continue
            if f.reorder and rng.random() < f.reorder:
                n["reorder"] += 1
                self._swap = frame
                self._swap_until = now_us + round(f.delay_s * 1e6)
                continue
            out += frame
        return bytes(out)
