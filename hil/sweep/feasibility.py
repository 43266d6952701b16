"""Whether any controller could track a scenario on its true plant within the input range.

A plant is **infeasible** for a scenario when the static thrust the scenario asks of a true
rotor exceeds what that rotor gives within :data:`VOLTAGE_FRACTION` of ``±plant.input_limit_v``
(the margin a controller needs to act at all). What a scenario asks, at every instant of
``[0, scenario.duration_s)``, with the disturbances in force then (the schedule's losses of
effectiveness and external torques):

- **main rotor (pitch)**: holding each pitch the reference takes against gravity and the
  external pitch torque, ``eff_main F_main l_m + g ((A - B) cos α - C sin α) + τ_pitch = 0``:
  at every pitch of the reference's range (steps: each value; a sinusoid: the interval it
  sweeps, with the extremes of the gravity torque inside it);
- **tail rotor (yaw)**: the yaw has no gravity in this model, so a yaw reference needs no
  static thrust; only an external yaw torque does, ``eff_tail F_tail l_t cos α + τ_yaw = 0``.

Both use the true plant (``hil.build.truth_params``: its masses, lengths and rotor maps), and
the true rotor's thrust map over the margin's voltage range, its largest and its smallest
value (a perturbed map need not be monotone). What it leaves out, by design: the reference's
own accelerations and friction, the yaw rate's centrifugal torque on pitch, the rotors' lag
(each under 1 % of the need in the paper's scenarios); and the transient from the initial
state. So "infeasible" means no controller can do it; "feasible" means the statics allow it.

Pure: a function of a resolved config (``hil.build.load_config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.config import Config
from hil.disturbances import LossOfEffectiveness
from hil.plant import RotorMap, TrmsParams
from hil.references import Chirp, Constant, Sinusoid, Steps

__all__ = ["VOLTAGE_FRACTION", "Need", "thrust_range", "needs", "feasible"]

VOLTAGE_FRACTION = 0.95
"""The rotors' usable input, as a fraction of ``±plant.input_limit_v``. 95 %: on the
feedback-33-220 preset, holding pitch 0 after paper_sim1's 15 % loss of effectiveness takes
92.6 % of the input limit (91.8 % of the main rotor's largest thrust), and paper_sim2's pitch
of 0.15 rad 93.1 % (92.4 %); a 90 % margin would call the nominal plant infeasible for both.
At 95 % the nominal plant needs 97 % (sim1) and 98 % (sim2) of what its main rotor gives there:
a true main rotor 2-3 % weaker is infeasible."""


@dataclass(frozen=True)
class Need:
    """The thrust one rotor must give during one stretch of the scenario.

    Attributes
    ----------
    rotor : str
        ``"main"`` or ``"tail"``.
    from_s, to_s : float
        The stretch (s): between two switch times of the disturbance schedule.
    pitch_rad : float
        The reference pitch that asks the most of the rotor in the stretch.
    thrust_n : float
        The thrust (N) the rotor must give there, its loss of effectiveness included (what
        its map must reach: the torque's thrust divided by the effectiveness).
    effectiveness : float
        The rotor's effectiveness in the stretch (1 = healthy).
    available_n : tuple of (float, float)
        The smallest and largest thrust (N) of the true map within the margin's voltages.
    limit_v : float
        Those voltages: ``±VOLTAGE_FRACTION × plant.input_limit_v`` (V).
    """

    rotor: str
    from_s: float
    to_s: float
    pitch_rad: float
    thrust_n: float
    effectiveness: float
    available_n: tuple[float, float]
    limit_v: float

    @property
    def ok(self) -> bool:
        """Whether the map reaches the need within the margin."""
        lo, hi = self.available_n
        return math.isfinite(self.thrust_n) and lo <= self.thrust_n <= hi

    @property
    def fraction(self) -> float:
        """The need as a fraction of the thrust on its side (largest or smallest)."""
        lo, hi = self.available_n
        side = hi if self.thrust_n >= 0.0 else lo
        if self.thrust_n == 0.0:
            return 0.0
        return self.thrust_n / side if side != 0.0 else math.inf


def thrust_range(rotor: RotorMap, u_max: float) -> tuple[float, float]:
    """The smallest and largest thrust (N) of ``rotor`` over inputs ``[-u_max, u_max]`` (V).

    A split-quadratic map's extremes are at the ends, at 0 or at a branch's vertex, taken
    exactly; a polynomial's at the ends or at a real root of its slope.
    """
    s_max = u_max / rotor.full_scale_v
    cands = [-s_max, 0.0, s_max]
    if rotor.kind == "split_quadratic":
        if rotor.b_pos != 0.0:
            cands.append(-rotor.a / (2.0 * rotor.b_pos))      # vertex of a s + b_pos s^2
        if rotor.b_neg != 0.0:
            cands.append(rotor.a / (2.0 * rotor.b_neg))       # vertex of a s - b_neg s^2
    elif len(rotor.coeffs) > 2:
        slope = np.polyder(np.array(rotor.coeffs, dtype=float))
        cands += [float(r.real) for r in np.roots(slope) if abs(r.imag) < 1e-12]
    values = [rotor.thrust(s * rotor.full_scale_v) for s in cands if -s_max <= s <= s_max]
    return min(values), max(values)


def _pitch_candidates(ref, t0: float, t1: float, p: TrmsParams) -> list[float]:
    """The reference pitches in ``[t0, t1)`` at which the gravity torque is extreme: every
    value of a constant or of steps; a sinusoid's ends, its peaks inside the stretch and the
    gravity torque's own extremes inside the interval it sweeps; a chirp's ends, and its
    whole range where the stretch meets its sweep."""
    if isinstance(ref, Constant):
        return [ref.pitch]
    if isinstance(ref, Steps):
        out = [ref.at(t0)[1]]
        out += [pitch for t, _, pitch in ref.points if t0 < t < t1]
        return out
    if isinstance(ref, Chirp):
        # Its value at the stretch's ends, and anywhere in offset ± amplitude where the
        # stretch overlaps the sweep (the sweep's peaks are not worth locating exactly).
        c = ref.pitch
        values = [c.at(t0)[0], c.at(t1)[0]]
        if c.amplitude != 0.0 and t0 < c.start_s + c.duration_s and t1 > c.start_s:
            values += [c.offset - abs(c.amplitude), c.offset + abs(c.amplitude)]
        return _with_gravity_extremes(values, p)
    if not isinstance(ref, Sinusoid):  # pragma: no cover - a new reference kind
        raise TypeError(f"no feasibility rule for the reference {type(ref).__name__}")
    s = ref.pitch
    if s.amplitude == 0.0:
        return [s.offset]
    w = 2.0 * math.pi / s.period_s
    th0, th1 = w * t0 + s.phase, w * t1 + s.phase
    values = [s.offset + s.amplitude * math.sin(th0), s.offset + s.amplitude * math.sin(th1)]
    k = math.ceil((th0 - math.pi / 2) / math.pi)
    while math.pi / 2 + k * math.pi <= th1:                # the peaks inside the stretch
        values.append(s.offset + s.amplitude * (1.0 if k % 2 == 0 else -1.0))
        k += 1
    return _with_gravity_extremes(values, p)


def _with_gravity_extremes(values: list[float], p: TrmsParams) -> list[float]:
    """``values`` and the pitches between their extremes where the gravity torque is."""
    lo, hi = min(values), max(values)
    # d/dα of (A - B) cos α - C sin α vanishes where tan α = -C / (A - B)
    a0 = math.atan2(-p.C, p.A - p.B)
    k = math.ceil((lo - a0) / math.pi)
    while a0 + k * math.pi <= hi:
        values.append(a0 + k * math.pi)
        k += 1
    return values


def _stretches(cfg: Config, schedule) -> list[tuple[float, float]]:
    duration = cfg["scenario.duration_s"]
    cuts = sorted({e.from_s for e in schedule.events if 0.0 < e.from_s < duration})
    edges = [0.0, *cuts, duration]
    return list(zip(edges[:-1], edges[1:]))


def needs(cfg: Config, voltage_fraction: float = VOLTAGE_FRACTION) -> list[Need]:
    """Per stretch of the scenario (between the schedule's switch times) and rotor, the need
    that asks the most of that rotor, in time order (main before tail in a stretch).

    The main rotor has a need in every stretch; the tail only where an external yaw torque
    acts (a yaw reference needs no static thrust).
    """
    from hil.build import reference, schedule, truth_params

    p = truth_params(cfg, check=False)
    ref, sched = reference(cfg), schedule(cfg)
    limit = voltage_fraction * cfg["plant.input_limit_v"]
    avail = {"main": thrust_range(p.main, limit), "tail": thrust_range(p.tail, limit)}
    out = []
    for t0, t1 in _stretches(cfg, sched):
        d = sched.active(t0)
        pitches = _pitch_candidates(ref, t0, t1, p)
        main = [_need("main", t0, t1, a, -(p.g * ((p.A - p.B) * math.cos(a) - p.C * math.sin(a))
                                         + d.torque_pitch_nm) / p.l_m,
                      d.effectiveness_main, avail["main"], limit) for a in pitches]
        out.append(_worst(main))
        if d.torque_yaw_nm != 0.0:
            # the need grows with 1 / cos α: the pitches farthest from level; 0 if inside
            tail = [_need("tail", t0, t1, a, -d.torque_yaw_nm / (p.l_t * math.cos(a))
                          if math.cos(a) > 0.0 else math.copysign(math.inf, -d.torque_yaw_nm),
                          d.effectiveness_tail, avail["tail"], limit) for a in pitches]
            out.append(_worst(tail))
    return out


def _need(rotor: str, t0: float, t1: float, pitch: float, thrust: float, eff: float,
          avail: tuple[float, float], limit: float) -> Need:
    """The :class:`Need` of a thrust ``thrust`` (N) at full effectiveness: the map must reach
    ``thrust / eff``."""
    if thrust == 0.0:
        f = 0.0
    elif eff > 0.0:
        f = thrust / eff
    else:
        f = math.copysign(math.inf, thrust)
    return Need(rotor, t0, t1, pitch, f, eff, avail, limit)


def _worst(cands: list[Need]) -> Need:
    worst = cands[0]
    for n in cands[1:]:
        if _worse(n, worst):
            worst = n
    return worst


def _worse(a: Need, b: Need) -> bool:
    """Whether ``a`` asks more of its rotor than ``b`` (out of range first, then the larger
    fraction of the thrust on its side)."""
    if a.ok != b.ok:
        return not a.ok
    return a.fraction > b.fraction


def _why(n: Need, cfg: Config) -> str:
    lo, hi = n.available_n
    when = f"from {n.from_s:g} s" if n.from_s > 0.0 else "from the start"
    losses = [e for e in _losses(cfg) if e.rotor == n.rotor and e.from_s <= n.from_s]
    after = (" (after the " + " and ".join(f"{e.fraction:.0%} loss of effectiveness at "
                                           f"{e.from_s:g} s" for e in losses) + ")"
             if losses else "")
    what = (f"holding pitch {n.pitch_rad:.4g} rad ({math.degrees(n.pitch_rad):.1f} deg)"
            if n.rotor == "main" else
            f"holding the yaw against its external torque at pitch {n.pitch_rad:.4g} rad")
    if not math.isfinite(n.thrust_n):
        return (f"{what} {when}{after} needs {n.rotor} thrust the {n.rotor} rotor cannot give "
                "(its effectiveness is 0, or the beam is vertical)")
    side, word = (hi, "at most") if n.thrust_n >= 0.0 else (lo, "at least")
    share = n.limit_v / cfg["plant.input_limit_v"]
    return (f"{what} {when}{after} needs {n.thrust_n:.4g} N of {n.rotor} thrust; the true "
            f"{n.rotor} rotor gives {word} {side:.4g} N within ±{n.limit_v:.4g} V "
            f"({share:.0%} of plant.input_limit_v)")


def _losses(cfg: Config) -> list[LossOfEffectiveness]:
    from hil.build import schedule

    return [e for e in schedule(cfg).events if isinstance(e, LossOfEffectiveness)]


def feasible(cfg: Config, voltage_fraction: float = VOLTAGE_FRACTION) -> tuple[bool, str]:
    """``(True, "")`` when every need of :func:`needs` is within the true rotor's thrust at
    ``voltage_fraction`` of the input limit; else ``(False, reason)``, the reason naming the
    first need in time that is not (what it holds, when, the thrust it needs, what the rotor
    gives).

    Parameters
    ----------
    cfg : Config
        A resolved config (``hil.build.load_config``).
    voltage_fraction : float
        The usable fraction of ``±plant.input_limit_v`` (:data:`VOLTAGE_FRACTION`).
    """
    for n in needs(cfg, voltage_fraction):
        if not n.ok:
            return False, _why(n, cfg)
    return True, ""
