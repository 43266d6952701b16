"""A stand-in plant for the device core: one double integrator per axis.

Used by the protocol tests, the benchmarks and ``hil emulate --plant integrator``, where what
matters is the wire behaviour rather than the TRMS dynamics: it is exact, cheap and its
response to a command is easy to predict.
"""

from __future__ import annotations

import math

__all__ = ["IntegratorPlant"]


class IntegratorPlant:
    """Yaw and pitch as double integrators of the tail and main voltages.

    ``yaw'' = gain * u_tail``, ``pitch'' = gain * u_main``, integrated exactly for an input held
    over one tick; each rotor speed follows its voltage at once, ``omega = rotor_gain * u``.
    Implements :class:`trms_link.device.PlantPort`.

    Parameters
    ----------
    tick_period_s : float
        Length of one :meth:`advance` (s).
    gain_rad_s2_per_v : float
        Angular acceleration per volt (rad/s^2/V).
    rotor_rad_s_per_v : float
        Rotor speed per volt (rad/s/V).
    encoder_counts_per_rev : int
        Encoder resolution (counts per revolution).
    tacho_rad_s_per_count : float
        Tacho resolution (rad/s per count).
    voltage_limit_v : float
        Output limit the device clamps to (V).
    """

    def __init__(self, tick_period_s: float = 0.001, gain_rad_s2_per_v: float = 1.0,
                 rotor_rad_s_per_v: float = 100.0, encoder_counts_per_rev: int = 4096,
                 tacho_rad_s_per_count: float = 0.1, voltage_limit_v: float = 2.5):
        self.tick_period_s = tick_period_s
        self.gain = gain_rad_s2_per_v
        self.rotor_gain = rotor_rad_s_per_v
        self.encoder_counts_per_rev = encoder_counts_per_rev
        self.tacho_rad_s_per_count = tacho_rad_s_per_count
        self.voltage_limit_v = voltage_limit_v
        self.reset()

    def reset(self) -> None:
        """At rest at yaw = pitch = 0 with both rotors stopped."""
        self.angles = [0.0, 0.0]
        self.rates = [0.0, 0.0]
        self.inputs = (0.0, 0.0)

    def start(self) -> None:
        """Nothing: the stand-in has no scenario to start."""

    def read(self) -> tuple[int, int, int, int]:
        """``(enc_yaw, enc_pitch, tacho_tail, tacho_main)`` counts."""
        per_rad = self.encoder_counts_per_rev / (2.0 * math.pi)
        per_rad_s = self.rotor_gain / self.tacho_rad_s_per_count
        return (round(self.angles[0] * per_rad), round(self.angles[1] * per_rad),
                round(self.inputs[0] * per_rad_s), round(self.inputs[1] * per_rad_s))

    def advance(self, u_tail_v: float, u_main_v: float) -> None:
        """Integrate one tick with ``u_tail_v``, ``u_main_v`` (V) held."""
        dt = self.tick_period_s
        for axis, u in enumerate((u_tail_v, u_main_v)):
            a = self.gain * u
            self.angles[axis] += self.rates[axis] * dt + 0.5 * a * dt * dt
            self.rates[axis] += a * dt
        self.inputs = (u_tail_v, u_main_v)
