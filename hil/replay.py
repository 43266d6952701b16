"""Replay: the recorded measurements through a fresh controller, and reports from recordings.

``replay`` rebuilds the config a recording stores (``config.resolved_json``), applies any
``--set`` overrides, and feeds every recorded sample — raw counts and the command in effect,
exactly as the device reported them — to a new ``ControlPipeline``. Without overrides the
commands must come out bit for bit as recorded; ``verify`` reports the first tick where they
do not. With overrides the result is open loop: what a changed controller would have sent on
the same measurements (the plant never saw those commands).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np

from hil.config import Config, load_config
from hil.errors import ConfigError
from hil.pipeline import ControlPipeline
from hil.recording import TruncatedRecordingWarning, open_recording
from hil.report import RunTrace
from hil.safety import SafetyLimits
from hil.tick_topics import CONTROL, SAMPLE

__all__ = ["load_recording", "replay", "trace_from_recording", "ReplayResult"]


def load_recording(path: str, overrides=()) -> tuple[object, Config, list[str]]:
    """Open a recording and rebuild its config; returns ``(recording, config, warnings)``."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        rec = open_recording(path)
    notes += [str(w.message) for w in caught if issubclass(w.category,
                                                             TruncatedRecordingWarning)]
    meta = rec.metadata.get("config", {})
    if "resolved_json" not in meta:
        raise ConfigError(str(path), "the recording holds no config (metadata 'config' with "
                          "'resolved_json'): not a trms-hil recording")
    for topic in (SAMPLE, CONTROL):
        if topic not in rec.topics:
            raise ConfigError(str(path), f"the recording has no {topic} topic")
    cfg = load_config(data=json.loads(meta["resolved_json"]), overrides=overrides)
    return rec, cfg, notes


def trace_from_recording(rec, cfg: Config) -> RunTrace:
    """The per-tick arrays of a recorded run (for ``hil report``)."""
    s, c = rec.columns(SAMPLE), rec.columns(CONTROL)
    n = min(len(s["tick"]), len(c["ref_yaw_rad"]))
    tr = RunTrace.allocate(n, cfg["scenario.rate_hz"])
    tr.rows[:, 0] = s["tick"][:n] / cfg["scenario.rate_hz"]
    tr.ref[:, 0], tr.ref[:, 1] = c["ref_yaw_rad"][:n], c["ref_pitch_rad"][:n]
    tr.meas[:, 0], tr.meas[:, 1] = s["yaw_rad"][:n], s["pitch_rad"][:n]
    tr.u_req[:, 0], tr.u_req[:, 1] = c["u_req_tail_v"][:n], c["u_req_main_v"][:n]
    tr.u_cmd[:, 0], tr.u_cmd[:, 1] = c["cmd_tail_mv"][:n] / 1000.0, c["cmd_main_mv"][:n] / 1000.0
    tr.n = n
    return tr


def timing_from_recording(rec) -> dict | None:
    """The report's timing section from the recorded per-tick timing (None if empty)."""
    t = rec.columns(SAMPLE)
    if not len(t["compute_us"]):
        return None

    def pct(a, q):
        return round(float(np.percentile(a, q)), 1)

    return {"lateness_us_p50": pct(t["lateness_us"], 50),
            "lateness_us_p99": pct(t["lateness_us"], 99),
            "lateness_us_p999": pct(t["lateness_us"], 99.9),
            "missed_ticks": int(t["missed_ticks"][-1]),
            "stale_commands": int(t["stale_commands"][-1]),
            "bad_frames": int(t["bad_frames"][-1]), "samples_lost": int(t["samples_lost"][-1])}


@dataclass
class ReplayResult:
    ticks: int
    first_difference: dict | None
    max_abs_diff_mv: tuple[int, int]
    commands_mv: np.ndarray  # (n, 2) the replayed commands


def replay(rec, cfg: Config, on_tick=None) -> ReplayResult:
    """Feed the recorded samples to a fresh pipeline; compare with the recorded commands.

    ``on_tick(k, pipe, sample_row)`` after each tick (a what-if recording hooks in here).
    """
    if cfg["sensors.ideal"]:
        raise ConfigError("sensors.ideal", "this run used the true plant state, which a "
                          "recording does not hold; replay needs sensors.ideal: false")
    s, c = rec.columns(SAMPLE), rec.columns(CONTROL)
    n = min(len(s["tick"]), len(c["cmd_tail_mv"]))
    cols = [s[k][:n].tolist() for k in ("tick", "enc_yaw", "enc_pitch", "tacho_tail",
                                          "tacho_main", "u_tail_in_effect_mv",
                                          "u_main_in_effect_mv")]
    rec_t, rec_m = c["cmd_tail_mv"][:n].tolist(), c["cmd_main_mv"][:n].tolist()
    rec_ut, rec_um = c["u_req_tail_v"][:n].tolist(), c["u_req_main_v"][:n].tolist()
    pipe = ControlPipeline(cfg)
    guard = SafetyLimits(cfg).guard  # as the run applied them: 0 V on the tick that crossed
    out = np.zeros((n, 2), dtype=np.int64)
    first = None
    for i, (k, ey, ep, tt, tm, ut, um) in enumerate(zip(*cols)):
        pipe.tick(k, (ey, ep, tt, tm), (ut, um))
        guard(pipe)
        mv = pipe.mv
        out[i] = mv
        if first is None:
            req = pipe.ctl_state.u_requested
            if mv[0] != rec_t[i] or mv[1] != rec_m[i] or req[0] != rec_ut[i] \
                    or req[1] != rec_um[i]:
                first = {"tick": int(k), "recorded_mv": [rec_t[i], rec_m[i]],
                         "replayed_mv": [int(mv[0]), int(mv[1])],
                         "recorded_u_req_v": [rec_ut[i], rec_um[i]],
                         "replayed_u_req_v": [req[0], req[1]]}
        if on_tick is not None:
            on_tick(i, k, pipe, (ey, ep, tt, tm, ut, um))
    recorded = np.column_stack([rec_t, rec_m]) if n else np.zeros((0, 2))
    diff = np.abs(out - recorded).max(axis=0) if n else np.zeros(2)
    return ReplayResult(n, first, (int(diff[0]), int(diff[1])), out)
