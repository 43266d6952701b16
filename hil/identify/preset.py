"""The fitted plant as a preset YAML file that ``plant.preset`` (or ``truth.preset``) accepts.

The file is self-contained: every ``plant.*`` key of the recording's model, with the fitted
values in place and a comment on each saying what it was and its interval. It must pass the
same check as any preset (the thrust maps monotone with the minimum slope over the input
range, paper Assumption 2): :func:`check_monotone` refuses a fit that is not, before a file
is written.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hil.errors import RunError
from hil.identify.fit import FitResult
from hil.plant import TrmsParams

__all__ = ["check_monotone", "render_preset"]


def check_monotone(p: TrmsParams, slope_min: float, limit_v: float) -> None:
    """Raise ``RunError`` if a fitted thrust map's slope drops below ``slope_min`` (N/V)
    somewhere in ``±limit_v``: the controller inverts it every tick."""
    for which in ("tail", "main"):
        rotor = getattr(p, which)
        u_bad = rotor.first_slope_below(slope_min, limit_v)
        if u_bad is not None:
            raise RunError(
                f"the fitted {which} thrust map is not monotone with slope >= {slope_min} N/V "
                f"over ±{limit_v} V: at u = {u_bad:.3f} V dF/du = "
                f"{rotor.thrust_slope(u_bad):.4g} N/V (a = {rotor.a:.4g}, b_pos = "
                f"{rotor.b_pos:.4g}, b_neg = {rotor.b_neg:.4g}); no preset written. The data "
                "may not cover the whole input range: fit fewer coefficients (--fit) or run "
                "the identification experiments (configs/identify_*.yaml)")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ".nan"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    text = str(v).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def render_preset(plant: dict, result: FitResult, sources: Sequence[str], command: str,
                  description: str | None = None) -> str:
    """The preset file's text: ``plant`` (a resolved ``plant`` mapping, the fit's start) with
    ``result``'s fitted values, headed by how it was made."""
    fitted = {r.key: r for r in result.parameters if r.fitted}
    others = {r.key: r for r in result.parameters if not r.fitted}
    lines = ["# A plant preset fitted by hil identify (docs/identify.md) from:"]
    lines += [f"#   {s}" for s in sources]
    lines += [f"# Command: {command}",
              "# Fitted values carry their 95 % interval in a comment; every other key is the "
              "recordings' model.",
              "# Use it as the controller's model (plant.preset: THIS_FILE) or as a simulated "
              "rig (truth.preset)."]
    if others:
        lines.append("# Not fitted (held at the model's value): " + "; ".join(
            f"{k} ({r.status})" for k, r in others.items()))
    desc = description or ("fitted by hil identify: " + ", ".join(fitted) if fitted else
                           "hil identify: nothing could be fitted")
    lines += ["plant:", f"  description: {_value(desc)}"]

    def emit(section: dict, prefix: str, indent: str) -> None:
        for key, v in section.items():
            if key in ("preset", "description"):
                continue
            dotted = prefix + key
            if isinstance(v, dict):
                lines.append(f"{indent}{key}:")
                emit(v, dotted + ".", indent + "  ")
                continue
            r = fitted.get(dotted)
            if r is None:
                lines.append(f"{indent}{key}: {_value(v)}")
            else:
                lines.append(f"{indent}{key}: {_value(r.value)}   # fitted ±{r.ci95:.3g} "
                             f"(95 %); was {_value(r.start)}")

    emit(plant, "", "  ")
    return "\n".join(lines) + "\n"
