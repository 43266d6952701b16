"""The stuck-sensor monitor (hil/monitor.py): detection, false alarms, cost per tick.

- ``monitor_detection``: the acceptance matrix, measured on the true plant state with
  ``hil.monitor_eval.run_case`` (the alarm does not stop the run, so the time the truth would
  reach the bound is measured too):

  * ``table``: each of ``enc_yaw``, ``enc_pitch``, ``tacho_tail``, ``tacho_main`` stuck at
    5, 20 and 35 s in paper_sim1, paper_sim2 and paper_exp2 (36 cases, nominal plant): when
    the monitor fired (s after the freeze) and which sensor it named, how far the truth was
    from the frozen reading then (deg, or % of the rotor's full-scale speed
    ``speed_full_scale_rad_s * input_limit_v / full_scale_v``), when the truth first was
    15° / 30 % away (s after the freeze, ``None``: never within 60 s) and the largest
    distance over the run.
  * ``healthy``: the five paper scenarios, no fault: any alarm is a false alarm.
  * ``perturbed``: paper_sim1, paper_sim2, paper_exp1 and paper_exp2, seeds 1..20 each: the
    true plant's 29 parameters (the 17 scalars l_m ... g; a, b_pos, b_neg,
    speed_full_scale_rad_s, time_constant_s, inertia_kg_m2 of both rotors) each multiplied by
    a factor uniform in [0.8, 1.2] (``perturbed_params(p, seed)``), the controller, estimator
    and monitor on the nominal model. Runs that end on a soft limit or diverge are listed
    apart and not counted.
  * ``perturbed_stuck`` (beyond the acceptance): the stuck cases at 5 and 20 s of paper_sim1
    and paper_sim2 on the perturbed plants of seeds 1..3.

- ``monitor_detection_runner``: the same 36 stuck cases through the path a user runs: the run
  loop (``Runner``) against the in-process fake device (``inproc://fake?stuck=…``,
  lockstep), which stops at the alarm. Per case: how the run ended, when (s after the
  freeze), and how far the fake device's true plant was from the frozen reading then.

- ``monitor_us_per_tick``: ``PlausibilityMonitor.update`` timed alone with
  ``perf_counter_ns`` on the recorded samples of healthy paper_sim1 and paper_sim2 runs
  (20 s each; paper_sim1's pitch sits on one count for long stretches, so its predictor runs
  most of the time). Mean, median and p99 per tick; the median over 5 repetitions of each.
"""

from __future__ import annotations

import statistics
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from hil import build
from hil.build import load_config
from hil.monitor import SENSOR_NAMES
from hil.monitor_eval import BOUND_DEG, BOUND_FS, perturbed_params, run_case

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
STUCK_SCENARIOS = ("paper_sim1", "paper_sim2", "paper_exp2")
STUCK_AT_S = (5.0, 20.0, 35.0)
HEALTHY_SCENARIOS = ("paper_sim1", "paper_sim1_loe50", "paper_sim2", "paper_exp1", "paper_exp2")
PERTURBED_SCENARIOS = ("paper_sim1", "paper_sim2", "paper_exp1", "paper_exp2")
PERTURBED_SEEDS = tuple(range(1, 21))
PERTURBED_STUCK = (("paper_sim1", "paper_sim2"), (5.0, 20.0), (1, 2, 3))
WORKERS = 2


def _cfg(name: str):
    return load_config(CONFIGS / f"{name}.yaml")


def _r(v, nd=2):
    return None if v is None else round(v, nd)


def _case(job) -> dict:
    scenario, sensor, stuck_at_s, seed = job
    cfg = _cfg(scenario)
    true_p = None
    if seed is not None:
        true_p, _ = perturbed_params(build.plant_params(cfg, check=False), seed)
    r = run_case(cfg, true_params=true_p, stuck=sensor,
                 stuck_at_s=stuck_at_s if sensor else 0.0)
    row = {"scenario": scenario, "seed": seed, "sensor": sensor, "stuck_at_s": r.stuck_at_s,
           "alarm_s": _r(r.alarm_s, 3), "alarm": r.alarm, "named": r.alarm_sensor,
           "failed": r.failed, "failed_s": _r(r.failed_s, 3), "peak": r.peak}
    if sensor is not None:
        def after(t):
            return None if t is None else round(t - stuck_at_s, 3)

        bound = BOUND_DEG if r.unit == "deg" else 100 * BOUND_FS
        in_time = (r.alarm_s is not None and r.alarm_sensor == sensor
                   and (r.bound_s is None or r.alarm_s < r.bound_s))
        if r.bound_s is None:
            verdict = "not needed" + (" (alarmed)" if r.alarm_s is not None else "")
        elif in_time:
            verdict = "in time"
        elif r.alarm_s is not None and r.alarm_sensor != sensor:
            verdict = "WRONG SENSOR"
        else:
            verdict = "MISS"
        if r.alarm_s is not None and r.alarm_sensor != sensor:
            verdict += f" (named {r.alarm_sensor})"
        row.update(fired_after_s=after(r.alarm_s), dist_at_alarm=_r(r.dist_at_alarm),
                   unit=r.unit, bound=bound, bound_after_s=after(r.bound_s),
                   max_dist=_r(r.max_dist, 1), verdict=verdict)
    return row


def _pool_map(jobs):
    with get_context("fork").Pool(WORKERS) as pool:
        return pool.map(_case, jobs, chunksize=1)


def monitor_detection() -> dict:
    t0 = time.perf_counter()
    stuck_jobs = [(s, n, t, None) for s in STUCK_SCENARIOS for n in SENSOR_NAMES
                  for t in STUCK_AT_S]
    healthy_jobs = [(s, None, None, None) for s in HEALTHY_SCENARIOS]
    pert_jobs = [(s, None, None, k) for s in PERTURBED_SCENARIOS for k in PERTURBED_SEEDS]
    sc, ts, seeds = PERTURBED_STUCK
    pstuck_jobs = [(s, n, t, k) for s in sc for n in SENSOR_NAMES for t in ts for k in seeds]
    rows = _pool_map(stuck_jobs + healthy_jobs + pert_jobs + pstuck_jobs)
    n1, n2, n3 = len(stuck_jobs), len(healthy_jobs), len(pert_jobs)
    table = [{k: v for k, v in r.items() if k not in ("seed", "alarm", "failed_s", "peak")}
             for r in rows[:n1]]
    healthy = rows[n1:n1 + n2]
    pert = rows[n1 + n2:n1 + n2 + n3]
    pstuck = rows[n1 + n2 + n3:]
    valid = [r for r in pert if r["failed"] is None]
    failed = [{"scenario": r["scenario"], "seed": r["seed"], "at_s": r["failed_s"],
               "why": r["failed"]} for r in pert if r["failed"] is not None]

    def peak(rs):
        return round(max((max(r["peak"].values()) for r in rs if r["peak"]), default=0.0), 3)

    required = [r for r in table if r["bound_after_s"] is not None]
    return {
        "table": table,
        "summary": {
            "cases": len(table),
            "bound_reached": len(required),
            "found_in_time": sum(r["verdict"] == "in time" for r in required),
            "missed_or_wrong": [f"{r['scenario']} {r['sensor']} {r['stuck_at_s']:g}"
                                for r in required if r["verdict"] != "in time"],
            "alarmed_where_not_needed": sum(r["bound_after_s"] is None
                                            and r["fired_after_s"] is not None for r in table),
            "wrong_sensor_named": sum(r["named"] is not None and r["named"] != r["sensor"]
                                      for r in table),
            "median_fired_after_s_where_needed": _r(statistics.median(
                r["fired_after_s"] for r in required if r["fired_after_s"] is not None), 3)
            if required else None,
            "median_lead_s_where_needed": _r(statistics.median(
                r["bound_after_s"] - r["fired_after_s"] for r in required
                if r["fired_after_s"] is not None), 3) if required else None,
        },
        "healthy": {"runs": len(healthy),
                    "false_alarms": [f"{r['scenario']}: {r['alarm']}" for r in healthy
                                     if r["alarm"] is not None],
                    "failed": [r["scenario"] for r in healthy if r["failed"] is not None],
                    "closest_approach": peak(healthy)},
        "perturbed": {"scenarios": list(PERTURBED_SCENARIOS), "seeds": list(PERTURBED_SEEDS),
                      "fraction": 0.2, "runs": len(pert), "valid_runs": len(valid),
                      "false_alarms": [f"{r['scenario']} seed {r['seed']}: {r['alarm']}"
                                       for r in valid if r["alarm"] is not None],
                      "failed_other_reason": failed,
                      "closest_approach": peak(valid)},
        "perturbed_stuck": {
            "scenarios": list(sc), "stuck_at_s": list(ts), "seeds": list(seeds),
            "runs": len(pstuck),
            "failed_other_reason": sum(r["failed"] is not None for r in pstuck),
            "bound_reached": sum(r["bound_after_s"] is not None for r in pstuck),
            "found_in_time": sum(r["bound_after_s"] is not None and r["verdict"] == "in time"
                                 for r in pstuck),
            "not_in_time": [f"{r['scenario']} seed {r['seed']} {r['sensor']} "
                            f"{r['stuck_at_s']:g}: {r['verdict']}, fired "
                            f"{r['fired_after_s']} s, bound {r['bound_after_s']} s, max "
                            f"{r['max_dist']} {r['unit']}" for r in pstuck
                            if r["bound_after_s"] is not None and r["verdict"] != "in time"],
            "wrong_sensor_named": sum(r["named"] is not None and r["named"] != r["sensor"]
                                      for r in pstuck),
        },
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def table_markdown(result: dict) -> str:
    """``result["table"]`` of :func:`monitor_detection` as the Markdown table of
    docs/monitor.md."""
    lines = ["| scenario | sensor | stuck at (s) | fired after (s) | named | truth away then |"
             " truth at bound after (s) | max over run | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["table"]:
        u = "°" if r["unit"] == "deg" else " % FS"
        fired = "—" if r["fired_after_s"] is None else f"{r['fired_after_s']:.2f}"
        dist = "—" if r["dist_at_alarm"] is None else f"{r['dist_at_alarm']:.1f}{u}"
        bound = "never" if r["bound_after_s"] is None else f"{r['bound_after_s']:.2f}"
        lines.append(f"| {r['scenario']} | `{r['sensor']}` | {r['stuck_at_s']:g} | {fired} | "
                     f"{r['named'] or '—'} | {dist} | {bound} | {r['max_dist']:.1f}{u} | "
                     f"{r['verdict']} |")
    return "\n".join(lines) + "\n"


def _recorded(name: str) -> tuple:
    cfg = load_config(CONFIGS / f"{name}.yaml", ["scenario.duration_s=20"])
    samples = []
    run_case(cfg, on_tick=lambda k, plant, pipe, counts, u, reason: samples.append(
        (k, tuple(pipe.si), tuple(u), list(pipe.x_hat))))
    return cfg, samples


def monitor_us_per_tick() -> dict:
    out = {}
    clock = time.perf_counter_ns
    for name in ("paper_sim1", "paper_sim2"):
        cfg, samples = _recorded(name)
        means, medians, p99s = [], [], []
        for _ in range(5):
            mon = build.monitor(cfg)
            st = mon.initial_state()
            times = np.empty(len(samples))
            for i, (k, si, u, xh) in enumerate(samples):
                t0 = clock()
                mon.update(st, k, si, u, xh)
                times[i] = clock() - t0
            assert st.alarm is None, st.alarm
            us = times[1000:] / 1000.0  # skip the start-up transient of the caches
            means.append(float(us.mean()))
            medians.append(float(np.median(us)))
            p99s.append(float(np.percentile(us, 99)))
        out[name] = {"mean": round(statistics.median(means), 2),
                     "median": round(statistics.median(medians), 2),
                     "p99": round(statistics.median(p99s), 2), "ticks": len(samples) - 1000}
    return out


def _runner_case(job) -> dict:
    import math as _math

    from hil.runtime.backends import open_backend
    from hil.runtime.runner import Runner

    name, sensor, at = job
    cfg = _cfg(name)
    backend = open_backend(f"inproc://fake?mode=lockstep&stuck={sensor}&stuck_at_s={at:g}",
                           cfg)
    device = backend.transport.device
    plant = device.core.plant._plant  # the fake device's true plant
    i = SENSOR_NAMES.index(sensor)
    frozen = []

    def on_tick(k, pipe, sample, timing, counters):
        if not frozen and k * cfg.sample_time_s >= at:
            frozen.append(pipe.si[i])

    result = Runner(cfg, backend.transport, on_tick=on_tick).run()
    out = {"scenario": name, "sensor": sensor, "stuck_at_s": at,
           "ended": "stuck" if result.failure is not None and f"{sensor} looks stuck"
           in str(result.failure) else (str(result.failure) if result.failure else "done"),
           "stopped_after_s": _r(result.ticks * cfg.sample_time_s - at)}
    if frozen:
        if i < 2:
            out["truth_away_deg"] = _r(_math.degrees(abs(plant.x[i] - frozen[0])))
        else:
            p = build.plant_params(cfg, check=False)
            rotor = (p.tail, p.main)[i - 2]
            fs = rotor.speed_full_scale_rad_s * p.input_limit_v / rotor.full_scale_v
            w = rotor.speed_gain * plant.x[2 + i]
            out["truth_away_fs_pct"] = _r(100 * abs(w - frozen[0]) / fs, 1)
    return out


def monitor_detection_runner() -> dict:
    jobs = [(s, n, t) for s in STUCK_SCENARIOS for n in SENSOR_NAMES for t in STUCK_AT_S]
    t0 = time.perf_counter()
    with get_context("fork").Pool(WORKERS) as pool:
        rows = pool.map(_runner_case, jobs, chunksize=1)
    return {"cases": rows, "stopped": sum(r["ended"] == "stuck" for r in rows),
            "wrong_sensor_or_other_failure": [r for r in rows
                                              if r["ended"] not in ("stuck", "done")],
            "wall_s": round(time.perf_counter() - t0, 1)}


BENCHMARKS = {
    "monitor_detection": monitor_detection,
    "monitor_detection_runner": monitor_detection_runner,
    "monitor_us_per_tick": monitor_us_per_tick,
}
