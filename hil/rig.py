"""How a rig's channels map to the model's conventions: scale, sign and zero of each one.

The device reports raw counts and applies raw millivolts (``docs/protocol.md`` §1); which way
a channel counts and where an encoder reads zero is a property of the rig's wiring, set in the
config's ``rig:`` section and applied here, on the host, in one place:

    angle [rad]   = sign × (counts − zero_counts) × 2π / counts_per_rev + zero_angle
    speed [rad/s] = sign × counts × rad_s_per_count
    wire mV       = sign × the controller's mV     (and back for the voltages in effect)

The model's conventions: positive voltage → positive rotor speed and thrust; positive tail
thrust turns the beam to +yaw, positive main thrust lifts the main-rotor end (+pitch); pitch 0
is the beam horizontal. The default (every sign +1, every zero 0) is a rig whose encoders read
0 at yaw = pitch = 0, as the emulator always did. The emulator and the fake device emulate a
rig wired as the config says (:meth:`RigMap.counts`), so a dry run goes through the same map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

__all__ = ["RigMap"]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class RigMap:
    """Scales, signs and zeros of the six channels (yaw/pitch encoders, tail/main tachos and
    outputs). Each pair is ``(yaw, pitch)`` for encoders and ``(tail, main)`` otherwise.

    Parameters
    ----------
    counts_per_rev : (int, int)
        Encoder counts per revolution.
    rad_s_per_count : (float, float)
        Rotor speed per tacho count (rad/s).
    enc_sign, tacho_sign, out_sign : (int, int)
        +1 where the channel counts (or drives) the model's way, -1 where it is reversed.
    zero_counts : (int, int)
        What an encoder reads at ``zero_angle_rad``: for a zero given as counts, the counts
        read at angle 0 (and ``zero_angle_rad`` 0).
    zero_angle_rad : (float, float)
        The angle at which the encoder reads ``zero_counts`` (rad): the power-on angle of an
        incremental encoder (``zero_counts`` 0), e.g. the rest pitch.
    """

    counts_per_rev: tuple[int, int] = (4096, 4096)
    rad_s_per_count: tuple[float, float] = (0.1, 0.1)
    enc_sign: tuple[int, int] = (1, 1)
    tacho_sign: tuple[int, int] = (1, 1)
    out_sign: tuple[int, int] = (1, 1)
    zero_counts: tuple[int, int] = (0, 0)
    zero_angle_rad: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("enc_sign", "tacho_sign", "out_sign"):
            if any(s not in (1, -1) or isinstance(s, bool) for s in getattr(self, name)):
                raise ValueError(f"{name} must be +1 or -1, got {getattr(self, name)}")
        # Bound once: the per-tick conversion is a multiply and an add per channel.
        r = tuple(TWO_PI / c for c in self.counts_per_rev)
        object.__setattr__(self, "_enc_k", (self.enc_sign[0] * r[0], self.enc_sign[1] * r[1]))
        object.__setattr__(self, "_tacho_k", (self.tacho_sign[0] * self.rad_s_per_count[0],
                                              self.tacho_sign[1] * self.rad_s_per_count[1]))
        object.__setattr__(self, "_counts_per_rad", (self.counts_per_rev[0] / TWO_PI,
                                                     self.counts_per_rev[1] / TWO_PI))
        object.__setattr__(self, "_per_tacho", (1.0 / self.rad_s_per_count[0],
                                                1.0 / self.rad_s_per_count[1]))

    @property
    def identity(self) -> bool:
        """Every sign +1 and every zero 0: counts are the model's angles as they are."""
        return (self.enc_sign == self.tacho_sign == self.out_sign == (1, 1)
                and self.zero_counts == (0, 0) and self.zero_angle_rad == (0.0, 0.0))

    def with_scales(self, counts_per_rev: tuple[int, int],
                    rad_s_per_count: tuple[float, float]) -> RigMap:
        """The same map with the scale factors a device reported (its config report)."""
        return replace(self, counts_per_rev=tuple(counts_per_rev),
                       rad_s_per_count=tuple(rad_s_per_count))

    # --- host side: what the device reports, in the model's conventions ---------------------

    def to_si(self, enc_yaw: int, enc_pitch: int, tacho_tail: int, tacho_main: int):
        """Counts to ``(yaw rad, pitch rad, omega_tail rad/s, omega_main rad/s)``."""
        ky, kp = self._enc_k
        ny, np_ = self.zero_counts
        ay, ap = self.zero_angle_rad
        kt, km = self._tacho_k
        return ((enc_yaw - ny) * ky + ay, (enc_pitch - np_) * kp + ap,
                tacho_tail * kt, tacho_main * km)

    def volts_from_wire(self, tail_mv: int, main_mv: int) -> tuple[float, float]:
        """The wire's millivolts (a sample's voltages in effect) as the model's volts."""
        st, sm = self.out_sign
        return st * tail_mv / 1000.0, sm * main_mv / 1000.0

    def mv_to_wire(self, tail_mv: int, main_mv: int) -> tuple[int, int]:
        """The controller's millivolts as the wire's (the COMMAND the device applies)."""
        st, sm = self.out_sign
        return st * tail_mv, sm * main_mv

    # --- device side: what a rig wired this way reports and applies ------------------------

    def counts(self, yaw: float, pitch: float, omega_tail: float, omega_main: float):
        """What the rig's encoders and tachos read for these true values (the emulator):
        counts rounded to the nearest (half to even) before the zero is added."""
        cy, cp = self._counts_per_rad
        sy, sp = self.enc_sign
        ay, ap = self.zero_angle_rad
        ny, np_ = self.zero_counts
        st, sm = self.tacho_sign
        it, im = self._per_tacho
        return (round(sy * (yaw - ay) * cy) + ny, round(sp * (pitch - ap) * cp) + np_,
                round(st * omega_tail * it), round(sm * omega_main * im))

    def volts_on_rotors(self, tail_v: float, main_v: float) -> tuple[float, float]:
        """The voltage the rotors get when the device applies these wire volts."""
        st, sm = self.out_sign
        return st * tail_v, sm * main_v
