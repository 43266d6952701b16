"""The rig over many points: each point's tacho noise stream, the counts its sensors read, the
host's rig map and the millivolt quantiser, with the scalar path's arithmetic.

**The noise.** ``hil.sensors.SensorModel`` draws the tacho noise from
``random.Random(seed).gauss``: Mersenne Twister MT19937, and Box-Muller with the second value
kept, so each reading takes one pair (tail: ``cos(2 pi u1) sqrt(-2 log(1 - u2))``, main: the
same with ``sin``) from two ``random()`` doubles. :class:`NoiseStreams` runs each point's own
MT19937 in numpy's ``RandomState``, started from the generator state Python's
``random.Random(seed)`` computed (``getstate``: Python seeds with ``init_by_array`` of the
seed's 32-bit words; ``RandomState`` given a one-word seed array would squeeze it to an int and
call ``init_genrand`` instead, so the state is copied, not re-derived). ``RandomState``'s
doubles are Python's, ``(a >> 5) * 2**26 + (b >> 6)`` over ``2**53``, bit for bit (the tests
compare 4000 draws of seeds of one, two and three words). ``numpy.cos``, ``numpy.sin`` and
``numpy.sqrt`` give the bits of their ``math`` counterparts; ``numpy.log`` does not (its SIMD
loop differs from the C library's by one ulp in about 0.3 % of arguments).

So the noise is computed with ``numpy.log`` and made exact where it matters: the noise reaches
nothing but the rounding of a tacho reading to counts. A reading whose value lies within
:data:`MARGIN_COUNTS` plus :data:`MARGIN_REL` of the noise's largest size of a half count
(where one ulp of the logarithm could round it the other way) is recomputed exactly, with
``math.log`` on the same two doubles, as the scalar path computes it; elsewhere the two
roundings agree. The margin exceeds the largest difference the numpy logarithm can make by
orders of magnitude (a relative error of 1e-9 would still be covered; it is 2.2e-16). The
counts are therefore the scalar path's, exactly, whatever the last bit of ``numpy.log``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import numpy as np

from hil.batch.model import PerPoint, at, constant, pair, per_point
from hil.rig import RigMap
from hil.sensors import INT16_MAX, SensorModel

__all__ = ["NoiseStreams", "SensorArrays", "HostRigArrays", "Quantiser", "python_mt_state",
           "MARGIN_COUNTS", "MARGIN_REL", "TWOPI"]

_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide

TWOPI = 2.0 * math.pi
"""``random.TWOPI``: Box-Muller's angle scale."""
MARGIN_COUNTS = 1e-6
"""Absolute part of the margin (counts) around a half count inside which a tacho reading is
recomputed with the exact logarithm."""
MARGIN_REL = 1e-9
"""Relative part: times the largest noise a reading can carry (``8.6 sigma``, the Box-Muller
radius of the smallest ``1 - u2``, ``2**-53``), in counts."""
_BOX_MULLER_MAX = math.sqrt(-2.0 * math.log(2.0 ** -53))


def python_mt_state(seed: int) -> tuple[np.ndarray, int]:
    """The MT19937 state of ``random.Random(seed)``: its 624 uint32 words and position (for
    ``numpy.random.RandomState.set_state``)."""
    state = random.Random(seed).getstate()[1]
    return np.array(state[:624], dtype=np.uint32), int(state[624])


class NoiseStreams(PerPoint):
    """Each point's ``random.Random(seed).gauss(0, sigma)`` pairs, drawn ``block`` readings at
    a time.

    Parameters
    ----------
    seeds : sequence of int
        ``scenario.seed`` of each point.
    sigma : sequence of float
        The tacho noise of each point (rad/s, > 0).
    block : int
        Readings drawn at once.
    """

    def __init__(self, seeds: Sequence[int], sigma: Sequence[float], block: int = 256):
        self.n = n = len(seeds)
        self.streams = []
        for seed in seeds:
            rs = np.random.RandomState()
            key, pos = python_mt_state(seed)
            rs.set_state(("MT19937", key, pos))
            self.streams.append(rs)
        self.sigma = per_point(sigma)
        self.block = block
        self.U = np.zeros((2 * block, n))    # the doubles, in draw order (for the exact path)
        self.noise = np.zeros((block, 2, n))  # (tail, main) noise of each reading (rad/s)
        self.i = block                        # next reading in the block

    def compact(self, keep: np.ndarray) -> None:
        self.streams = [s for s, k in zip(self.streams, keep) if k]
        super().compact(keep)

    def _refill(self) -> None:
        U, B = self.U, self.block
        for p, rs in enumerate(self.streams):
            U[:, p] = rs.random_sample(2 * B)
        x2pi = U[0::2] * TWOPI
        g2rad = 1.0 - U[1::2]
        np.log(g2rad, g2rad)
        _mul(g2rad, -2.0, g2rad)
        np.sqrt(g2rad, g2rad)
        nz = self.noise
        np.cos(x2pi, nz[:, 0])
        np.sin(x2pi, nz[:, 1])
        _mul(nz, g2rad[:, None, :], nz)      # z = cos(x2pi) g2rad, sin(x2pi) g2rad
        _mul(nz, self.sigma, nz)             # mu + z sigma (mu = 0.0: see exact())
        self.i = 0

    def next(self) -> np.ndarray:
        """The noise (2, n: tail, main; rad/s) of the next reading."""
        if self.i == self.block:
            self._refill()
        i = self.i
        self.i = i + 1
        return self.noise[i]

    def exact(self, channel: int, p: int) -> float:
        """The noise of the last reading of point ``p`` on ``channel`` (0 tail, 1 main), as
        ``random.gauss`` computes it (``math.log``), from the same two doubles."""
        i = self.i - 1
        u1, u2 = float(self.U[2 * i, p]), float(self.U[2 * i + 1, p])
        x2pi = u1 * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - u2))
        z = math.cos(x2pi) * g2rad if channel == 0 else math.sin(x2pi) * g2rad
        return 0.0 + z * at(self.sigma, p)


class SensorArrays(PerPoint):
    """``SensorModel.read`` of every point: the true state to ``(enc_yaw, enc_pitch,
    tacho_tail, tacho_main)`` counts (``hil.rig.RigMap.counts``, int16 clamp on the tachos).

    Parameters
    ----------
    sensors : sequence of SensorModel
        The simulated rig's sensors of each point (``TrmsPlantPort.from_config(cfg).sensors``).
    """

    def __init__(self, sensors: Sequence[SensorModel]):
        self.n = n = len(sensors)
        rigs = [s.rig for s in sensors]
        self.noisy = sensors[0].noise > 0.0
        self.AY = pair(*([r.zero_angle_rad[j] for r in rigs] for j in (0, 1)))
        self.SY = pair(*([float(r.enc_sign[j]) for r in rigs] for j in (0, 1)))
        self.CPR = pair(*([r._counts_per_rad[j] for r in rigs] for j in (0, 1)))
        self.OFF = constant(np.array([[float(r.zero_counts[0]) for r in rigs],
                                      [float(r.zero_counts[1]) for r in rigs],
                                      [0.0] * n, [0.0] * n]))
        self.KS = pair([s.k_tail for s in sensors], [s.k_main for s in sensors])
        self.ST = pair(*([float(r.tacho_sign[j]) for r in rigs] for j in (0, 1)))
        self.IT = pair(*([r._per_tacho[j] for r in rigs] for j in (0, 1)))
        sig = [s.noise for s in sensors]
        margin = pair(*([MARGIN_COUNTS + MARGIN_REL * _BOX_MULLER_MAX * sg * abs(r._per_tacho[j])
                         for sg, r in zip(sig, rigs)] for j in (0, 1)))
        self.THR = 0.5 - margin
        self.R = np.zeros((4, n))
        self.W = np.zeros((2, n))
        self.D = np.zeros((2, n))
        self.NEAR = np.zeros((2, n), dtype=bool)
        self.exact_readings = 0
        """Readings recomputed with the exact logarithm so far."""

    def read(self, x: np.ndarray, noise: NoiseStreams | None, out: np.ndarray) -> None:
        """``out`` (4, n) = the counts (integer-valued floats) for true states ``x`` (6, n)."""
        R, W = self.R, self.W
        _sub(x[0:2], self.AY, R[0:2])
        _mul(self.SY, R[0:2], R[0:2])
        _mul(R[0:2], self.CPR, R[0:2])       # sign (angle - zero) counts/rad
        _mul(self.KS, x[4:6], W)             # k u (rad/s); the noiseless + 0.0 only signs a zero
        if self.noisy:
            _add(W, noise.next(), W)
        _mul(self.ST, W, R[2:4])
        _mul(R[2:4], self.IT, R[2:4])        # sign omega / rad_s_per_count
        np.rint(R, out)                      # round half to even, as round()
        if self.noisy:
            D = self.D
            _sub(R[2:4], out[2:4], D)
            np.abs(D, D)
            np.greater(D, self.THR, self.NEAR)
            if self.NEAR.any():
                self._exact(x, noise, out)
        _add(out, self.OFF, out)             # + zero counts; also makes a -0.0 count 0.0
        tacho = out[2:4]
        np.maximum(tacho, -INT16_MAX, out=tacho)  # the int16 clamp
        np.minimum(tacho, INT16_MAX, out=tacho)

    def _exact(self, x: np.ndarray, noise: NoiseStreams, out: np.ndarray) -> None:
        for j, p in zip(*np.nonzero(self.NEAR)):
            j, p = int(j), int(p)
            w = at(self.KS, j, p) * float(x[4 + j, p]) + noise.exact(j, p)
            out[2 + j, p] = float(round(at(self.ST, j, p) * w * at(self.IT, j, p)))
            self.exact_readings += 1


class HostRigArrays(PerPoint):
    """The host's rig map of every point (``hil.rig.RigMap``: ``to_si``, ``volts_from_wire``,
    ``mv_to_wire``), on counts and millivolts held as integer-valued floats.

    Parameters
    ----------
    rigs : sequence of RigMap
        The host's map of each point (``hil.build.rig_map(cfg)``).
    """

    def __init__(self, rigs: Sequence[RigMap]):
        self.n = len(rigs)
        self.NZ = pair(*([float(r.zero_counts[j]) for r in rigs] for j in (0, 1)))
        self.KE = pair(*([r._enc_k[j] for r in rigs] for j in (0, 1)))
        self.AZ = pair(*([r.zero_angle_rad[j] for r in rigs] for j in (0, 1)))
        self.KT = pair(*([r._tacho_k[j] for r in rigs] for j in (0, 1)))
        self.OS = pair(*([float(r.out_sign[j]) for r in rigs] for j in (0, 1)))
        self.unsigned = all(r.out_sign == (1, 1) for r in rigs)

    def to_si(self, counts: np.ndarray, out: np.ndarray) -> None:
        """``out`` (4, n) = ``(yaw rad, pitch rad, omega_tail, omega_main rad/s)``."""
        _sub(counts[0:2], self.NZ, out[0:2])
        _mul(out[0:2], self.KE, out[0:2])
        _add(out[0:2], self.AZ, out[0:2])    # (counts - zero) k + zero angle
        _mul(counts[2:4], self.KT, out[2:4])

    def _signed(self, mv: np.ndarray, out: np.ndarray) -> None:
        if self.unsigned:
            np.copyto(out, mv)
        else:
            _mul(self.OS, mv, out)
            _add(out, 0.0, out)              # sign * 0 is the integer 0: +0.0

    def volts_from_wire(self, mv: np.ndarray, out: np.ndarray) -> None:
        """``out`` = the wire's millivolts ``mv`` as the model's volts: ``sign mv / 1000``."""
        self._signed(mv, out)
        _div(out, 1000.0, out)

    def mv_to_wire(self, mv: np.ndarray, out: np.ndarray) -> None:
        """``out`` = the controller's millivolts as the wire's: ``sign mv``."""
        self._signed(mv, out)


class Quantiser(PerPoint):
    """``hil.sensors.volts_to_mv`` of every point: round half to even, clamp to
    ``int(limit_v * 1000)``, NaN to 0.

    Parameters
    ----------
    limits_v : sequence of float
        ``plant.input_limit_v`` of each point (V).
    """

    def __init__(self, limits_v: Sequence[float]):
        self.n = n = len(limits_v)
        lim = per_point([float(int(v * 1000.0)) for v in limits_v])
        self.LIM, self.NLIM = lim, -lim
        self.NAN = np.zeros((2, n), dtype=bool)

    def volts_to_mv(self, u: np.ndarray, out: np.ndarray) -> None:
        """``out`` (2, n) = the millivolts (integer-valued floats) for ``u`` (2, n, V)."""
        _mul(u, 1000.0, out)
        np.rint(out, out)
        _add(out, 0.0, out)
        np.maximum(out, self.NLIM, out=out)
        np.minimum(out, self.LIM, out=out)
        np.isnan(out, self.NAN)
        if self.NAN.any():
            np.copyto(out, 0.0, where=self.NAN)
