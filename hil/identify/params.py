"""The plant parameters ``hil identify`` can fit: dotted keys of ``plant.*`` on ``TrmsParams``.

A key is a plant key as a config writes it (``tail.a``, ``main.time_constant_s``, ``f_v``,
``m_cb``; ``plant.`` in front is accepted). :data:`DEFAULT_FIT` is what the identification
experiments (``configs/identify_*.yaml``) determine; :data:`HELD` says why the rest of the
numeric keys are held at the preset's values unless asked for.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields, replace

from hil.errors import UsageError
from hil.plant import RotorMap, TrmsParams

__all__ = ["DEFAULT_FIT", "HELD", "FitKey", "fit_keys", "fittable_keys", "get", "with_values"]

DEFAULT_FIT = ("tail.a", "tail.b_pos", "tail.b_neg", "main.a", "main.b_pos", "main.b_neg",
               "tail.time_constant_s", "main.time_constant_s", "tail.speed_full_scale_rad_s",
               "main.speed_full_scale_rad_s", "f_h", "f_v", "yaw_inertia_scale",
               "pitch_inertia_scale", "tail.inertia_kg_m2", "m_cb")
"""Fitted by default: every rotor-map coefficient, the rotor lags and speed maps, both
frictions, both beam inertias, the tail rotor's inertia (its reaction torque on the pitch) and
the counterweight mass (it sets the rest pitch)."""

HELD = {
    "main.inertia_kg_m2": "the yaw axis has no gravity to weigh against: the yaw inertia, the "
                          "tail map and f_h scale together, and only the main rotor's reaction "
                          "and gyroscopic torques (known through this inertia) tell their "
                          "scale; held, it anchors the yaw axis (fitted with the yaw inertia, "
                          "the fit says they cannot be told apart)",
}
"""Numeric plant keys :data:`DEFAULT_FIT` leaves out on purpose, and why; the geometry and
the other masses are the rig's drawing, measured with a ruler and a scale."""

_ROTOR_FIELDS = ("a", "b_pos", "b_neg", "thrust_scale", "speed_full_scale_rad_s",
                 "time_constant_s", "inertia_kg_m2")
_BEAM_EXCLUDED = ("g", "input_limit_v", "centrifugal_term", "tail", "main")
_SIGNED = ("b_pos", "b_neg")  # may be of either sign; everything else is positive


@dataclass(frozen=True)
class FitKey:
    """One fitted parameter: its dotted key, where it lives, and whether it must be > 0."""

    key: str
    rotor: str | None
    name: str
    positive: bool


def fittable_keys(p: TrmsParams) -> list[str]:
    """Every key of ``p`` a fit may name (split-quadratic maps: their coefficients)."""
    beam = [f.name for f in fields(TrmsParams) if f.name not in _BEAM_EXCLUDED]
    rotor = []
    for which in ("tail", "main"):
        r: RotorMap = getattr(p, which)
        for name in _ROTOR_FIELDS:
            if r.kind != "split_quadratic" and name in ("a", "b_pos", "b_neg"):
                continue
            rotor.append(f"{which}.{name}")
    return rotor + beam


def fit_keys(keys: Iterable[str], p: TrmsParams, option: str = "--fit") -> list[FitKey]:
    """Resolve user keys against ``p``; a key that is not a fittable plant parameter is a
    ``UsageError`` naming it and listing what is."""
    known = fittable_keys(p)
    out: list[FitKey] = []
    for raw in keys:
        key = raw.strip()
        key = key[len("plant."):] if key.startswith("plant.") else key
        if not key:
            continue
        if key not in known:
            hint = ""
            if key.split(".")[-1] in ("a", "b_pos", "b_neg"):
                hint = " (a polynomial rotor map has no split-quadratic coefficients)"
            raise UsageError(f"{option}: {raw!r} is not a plant parameter that can be fitted"
                             f"{hint}; expected one of: {', '.join(known)}")
        if any(k.key == key for k in out):
            raise UsageError(f"{option}: {raw!r} is given twice")
        rotor, _, name = key.rpartition(".")
        out.append(FitKey(key, rotor or None, name, name not in _SIGNED))
    if not out:
        raise UsageError(f"{option}: no parameter given")
    return out


def get(p: TrmsParams, k: FitKey) -> float:
    """The value of ``k`` in ``p``."""
    return float(getattr(getattr(p, k.rotor) if k.rotor else p, k.name))


def with_values(p: TrmsParams, keys: Sequence[FitKey], values: Sequence[float]) -> TrmsParams:
    """``p`` with each of ``keys`` set to its value (one ``replace`` per part touched)."""
    beam: dict[str, float] = {}
    rotors: dict[str, dict[str, float]] = {"tail": {}, "main": {}}
    for k, v in zip(keys, values):
        (rotors[k.rotor] if k.rotor else beam)[k.name] = float(v)
    for which, changes in rotors.items():
        if changes:
            beam[which] = replace(getattr(p, which), **changes)
    return replace(p, **beam) if beam else p
