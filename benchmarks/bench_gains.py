"""Where the loop stops being stable: a sweep of the command-filter cut-off ``gamma`` and the
observer gain ``mu`` on paper_sim1 (default preset, realistic sensing, 60 s at 1 kHz).

``gain_stability`` returns, per ``(gamma, mu)``, the pitch max |error| over [50 s, 60 s)
(deg), the fraction of ticks the main rotor saturates, or the reason the run failed (a soft
limit or divergence). control_notes.md §5 warns of a cross-axis loop through the reaction
torques that limits gamma and mu; this measures where it is for the default preset
(docs/controller.md quotes the table). Not a speed benchmark: it takes a few minutes.
"""

from __future__ import annotations

from hil.build import load_config
from hil.errors import RunError
from hil.report import make_report
from hil.simulate import simulate

GAMMAS = (5.0, 10.0, 20.0, 40.0, 80.0, 160.0)
MUS = (5.0, 20.0, 80.0, 160.0)


def _one(gamma: float, mu: float) -> dict:
    cfg = load_config("configs/paper_sim1.yaml",
                      [f"controller.gamma={gamma}", f"controller.mu={mu}"])
    try:
        tr = simulate(cfg)
    except RunError as exc:
        return {"gamma": gamma, "mu": mu, "failed": str(exc).split(":")[1].strip()[:60]}
    rep = make_report(tr, [(50.0, 60.0)], cfg["plant.input_limit_v"])
    w = rep["windows"][0]
    return {"gamma": gamma, "mu": mu,
            "pitch_max_err_deg_50_60": round(w["pitch"]["max_abs_err_deg"], 3),
            "yaw_max_err_deg_50_60": round(w["yaw"]["max_abs_err_deg"], 3),
            "main_saturated": round(rep["saturation_fraction"]["main"], 3),
            "main_total_variation_v": round(rep["control_effort"]["main_total_variation_v"])}


def gain_stability() -> list[dict]:
    return [_one(g, m) for g in GAMMAS for m in MUS]


BENCHMARKS = {"gain_stability": gain_stability}
