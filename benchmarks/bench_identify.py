"""``hil identify`` against hidden plants: the acceptance figures of docs/identify.md.

``identify_recovery``: ten seeded trials (``benchmarks/identify_trials.py``): each a plant with
every parameter of ``DEFAULT_FIT`` moved by up to ±30 %, the three identification experiments
recorded against it, fitted. Per seed the largest parameter error (%) and the held-out
simulation error of the fit over that of the true parameters; overall the worst of each, and
the fit's time (median, max; seconds of one core). Not a speed benchmark: it takes several
minutes.

``identify_tail_case``: the controller-science issue's mismatched tail (slope near 0 V a
quarter of the preset's): the experiments recorded on it, fitted, the paper's law tuned on the
fitted preset (``hil tune dobc --budget 100 --set plant.preset=FITTED``), and paper_sim1 run
with the fitted preset as the controller's model on that rig, with the paper's and the tuned
gains, against the nominal plant's result and the unfitted model's (max |e| over [50, 60) s,
deg). About four minutes.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

TAIL = {"truth.tail.a": 0.10, "truth.tail.b_pos": 0.13, "truth.tail.b_neg": 0.13}
SEEDS = tuple(range(1, 11))


def identify_recovery() -> dict:
    from benchmarks.identify_trials import trial

    rows, trials = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in SEEDS:
            folder = Path(tmp) / f"seed{seed}"
            folder.mkdir()
            r = trial(seed, folder)
            trials.append(r)
            worst = max(r["errors_percent"], key=lambda k: abs(r["errors_percent"][k]))
            err = abs(r["errors_percent"][worst])
            rows.append({"seed": seed, "max_error_percent": round(err, 3),
                         "worst": worst, "not_fitted": r["not_fitted"],
                         "heldout_ratio": [round(x, 4) for x in r["heldout_ratio"]],
                         "heldout_deg": [round(x, 4) for x in r["heldout_deg"]],
                         "fit_rms": round(r["fit_rms"], 3), "fit_s": round(r["seconds"], 1)})
    fit_s = [r["fit_s"] for r in rows]
    by_key: dict[str, float] = {}
    for r in trials:
        for k, e in r["errors_percent"].items():
            by_key[k] = max(by_key.get(k, 0.0), round(abs(e), 3))
    return {"seeds": rows,
            "max_error_percent": max(r["max_error_percent"] for r in rows),
            "max_heldout_ratio": max(max(r["heldout_ratio"]) for r in rows),
            "max_error_percent_by_key": by_key,
            "all_fitted": all(not r["not_fitted"] for r in rows),
            "fit_s_median": statistics.median(fit_s), "fit_s_max": max(fit_s)}


def _sim1(sets: list[str]) -> list[float]:
    from hil.build import load_config
    from hil.report import make_report
    from hil.simulate import simulate

    cfg = load_config("configs/paper_sim1.yaml", sets)
    rep = make_report(simulate(cfg), [(50.0, 60.0)], cfg["plant.input_limit_v"])
    w = rep["windows"][0]
    return [round(w["yaw"]["max_abs_err_deg"], 3), round(w["pitch"]["max_abs_err_deg"], 3)]


def identify_tail_case() -> dict:
    import contextlib
    import io
    import json

    from benchmarks.identify_trials import record
    from hil.cli import main

    truth = [f"{k}={v}" for k, v in TAIL.items()]
    with tempfile.TemporaryDirectory() as tmp:
        paths = record(TAIL, Path(tmp))
        preset = Path(tmp) / "fitted.yaml"
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(["identify", *paths, "-o", str(preset), "--json"])
        if code != 0:
            raise RuntimeError(f"hil identify failed: exit {code}")
        fit = {p["key"]: p["value"] for p in json.loads(out.getvalue())["parameters"]}
        model = f"plant.preset={preset}"
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(["tune", "dobc", "--budget", "100", "--jobs", "1", "--set", model,
                         "--json"])
        if code != 0:
            raise RuntimeError(f"hil tune failed: exit {code}")
        gains = list(json.loads(out.getvalue())["ranking"][0]["overrides"])
        return {"fitted_tail": {k: round(fit[k], 5) for k in ("tail.a", "tail.b_pos",
                                                             "tail.b_neg")},
                "nominal_plant": _sim1([]), "tail_case_model_unfitted": _sim1(truth),
                "tail_case_model_fitted": _sim1([model, *truth]),
                "tail_case_model_fitted_gains_tuned_on_it": _sim1([model, *truth, *gains]),
                "fitted_model_itself_gains_tuned_on_it": _sim1([model, *gains]),
                "tuned_gains": gains}


BENCHMARKS = {"identify_recovery": identify_recovery, "identify_tail_case": identify_tail_case}
