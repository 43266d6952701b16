"""Replay: the recorded measurements through a fresh controller, and reports from recordings.

``replay`` rebuilds the config a recording stores (``config.resolved_json``), applies any
``--set`` overrides, and feeds every recorded sample — raw counts and the command in effect,
exactly as the device reported them — to a new ``ControlPipeline``. Without overrides the
commands must come out bit for bit as recorded; ``verify`` reports the first tick where they
do not. With overrides the result is open loop: what a changed controller would have sent on
the same measurements (the plant never saw those commands).

A run's live changes (``--allow-live-changes``: its ``live_change`` events,
``hil.live_changes``) are applied before the tick each took effect at, as the run applied
them, so a run with changes replays bit for bit too (with ``--set``, on top of the overrides).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np

from hil.build import load_config
from hil.config import Config
from hil.errors import ConfigError
from hil.live_changes import apply_change, recorded_changes
from hil.pipeline import ControlPipeline
from hil.recording import DamagedRecordingWarning, TruncatedRecordingWarning, open_recording
from hil.report import RunTrace
from hil.safety import SafetyLimits
from hil.tick_topics import CONTROL, SAMPLE, TOPICS

__all__ = ["load_recording", "replay", "trace_from_recording", "ReplayResult"]


def load_recording(path: str, overrides=()) -> tuple[object, Config, list[str]]:
    """Open a recording and rebuild its config; returns ``(recording, config, notes)``.

    ``notes`` are warnings to show: a truncated file, damaged parts skipped, ticks missing
    from the file. Raises ``ConfigError`` (exit 2, one line) for anything that makes the file
    unusable: not MCAP, no or damaged config, the per-tick topics missing or damaged.
    """
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        warnings.simplefilter("always", DamagedRecordingWarning)
        rec = open_recording(path)
    notes += [str(w.message) for w in caught if issubclass(
        w.category, TruncatedRecordingWarning | DamagedRecordingWarning)]
    meta = rec.metadata.get("config", {})
    if "resolved_json" not in meta:
        if rec.truncated:
            raise ConfigError(str(path), f"cut at byte {rec.truncated_at}, before its config "
                              "was written: nothing to read")
        raise ConfigError(str(path), "the recording holds no config (metadata 'config' with "
                          "'resolved_json'): not a trms-hil recording")
    try:
        data = json.loads(meta["resolved_json"])
    except ValueError:
        raise ConfigError(str(path), "the recorded config (metadata config.resolved_json) is "
                          "damaged: not JSON") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "the recorded config (metadata config.resolved_json) is "
                          f"damaged: a {type(data).__name__}, not a mapping")
    for topic in (SAMPLE, CONTROL):
        info = rec.topics.get(topic)
        if info is None:
            raise ConfigError(str(path), f"the recording has no {topic} topic")
        have = {name for name, _ in info.fields or ()}
        lacking = [name for name, _ in TOPICS[topic] if name not in have]
        if lacking:
            raise ConfigError(str(path), f"the {topic} topic's schema lacks "
                              f"{', '.join(lacking[:4])}{'…' if len(lacking) > 4 else ''} "
                              "(damaged, or not written by trms-hil)")
    for dotted, value in BEFORE_THE_KEY.items():
        *parents, key = dotted.split(".")
        node = data
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and key not in node:
            node[key] = value
    cfg = load_config(data=data, overrides=overrides)
    gaps = missing_ticks(rec)
    if gaps:
        shown = ", ".join(f"{a}..{b}" if a != b else f"{a}" for a, b in gaps[:5])
        notes.append(f"{path}: {sum(b - a + 1 for a, b in gaps)} ticks the run had are "
                     f"missing from the file (ticks {shown}{'…' if len(gaps) > 5 else ''}): "
                     "a damaged part")
    return rec, cfg, notes


BEFORE_THE_KEY = {"estimator.thrust_gain_rate": [0.0, 0.0]}
"""Keys added after recordings were made, with the value that reproduces what the code did
before the key existed: a recording whose resolved config lacks the key (its section there)
replays with it, not with today's default."""


def missing_ticks(rec) -> list[tuple[int, int]]:
    """Ticks the run had that the file lacks, as ``(first, last)`` ranges.

    A run may skip ticks (a free-running device, a late host): each sample records the
    running total of ticks it missed, so a jump of the tick number by more than the missed
    count grew is data lost from the file (a damaged chunk), not from the run.
    """
    s = rec.columns(SAMPLE)
    tick, missed = s["tick"].astype(np.int64), s["missed_ticks"].astype(np.int64)
    if len(tick) < 2:
        return []
    jump = np.diff(tick) - 1 - np.diff(missed)
    out = []
    for i in np.nonzero(jump > 0)[0]:
        out.append((int(tick[i] + 1), int(tick[i + 1] - 1)))
    return out


def paired_columns(rec) -> tuple[dict, dict]:
    """The sample and control columns of the ticks that have both, in tick order: the two
    topics of a tick share its log time; a damaged part may have lost one of them."""
    s, c = rec.columns(SAMPLE), rec.columns(CONTROL)
    ts, tc = s["log_time_ns"], c["log_time_ns"]
    if len(ts) == len(tc) and np.array_equal(ts, tc):
        return s, c
    common, i, j = np.intersect1d(ts, tc, assume_unique=False, return_indices=True)
    return ({k: v[i] for k, v in s.items()}, {k: v[j] for k, v in c.items()})


def trace_from_recording(rec, cfg: Config) -> RunTrace:
    """The per-tick arrays of a recorded run (for ``hil report``)."""
    s, c = paired_columns(rec)
    n = len(s["tick"])
    tr = RunTrace.allocate(n, cfg["scenario.rate_hz"])
    tr.t[:] = s["tick"][:n] / cfg["scenario.rate_hz"]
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
    compared: int = 0
    """Ticks whose commands were compared: up to the first tick missing from the file (after
    a gap in the data the controller's state cannot be the recorded run's)."""
    gap: tuple[int, int] | None = None
    """The first ticks the run had and the file lacks, ``(first, last)``."""

    @property
    def identical(self) -> bool:
        """Every tick compared, none differed, and there was at least one."""
        return self.first_difference is None and self.gap is None and self.compared > 0


def replay(rec, cfg: Config, on_tick=None) -> ReplayResult:
    """Feed the recorded samples to a fresh pipeline; compare with the recorded commands.

    ``on_tick(k, pipe, sample_row)`` after each tick (a what-if recording hooks in here).
    """
    if cfg["sensors.ideal"]:
        raise ConfigError("sensors.ideal", "this run used the true plant state, which a "
                          "recording does not hold; replay needs sensors.ideal: false")
    s, c = paired_columns(rec)
    n = len(s["tick"])
    gaps = missing_ticks(rec)
    gap = gaps[0] if gaps else None
    stop_at = gap[0] if gap is not None else None
    compared = 0
    cols = [s[k][:n].tolist() for k in ("tick", "enc_yaw", "enc_pitch", "tacho_tail",
                                          "tacho_main", "u_tail_in_effect_mv",
                                          "u_main_in_effect_mv")]
    rec_t, rec_m = c["cmd_tail_mv"][:n].tolist(), c["cmd_main_mv"][:n].tolist()
    rec_ut, rec_um = c["u_req_tail_v"][:n].tolist(), c["u_req_main_v"][:n].tolist()
    pipe = ControlPipeline(cfg)
    guard = SafetyLimits(cfg).guard  # as the run applied them: 0 V on the tick that crossed
    out = np.zeros((n, 2), dtype=np.int64)
    first = None
    changes = recorded_changes(rec)
    next_change = changes[0].tick if changes else None
    for i, (k, ey, ep, tt, tm, ut, um) in enumerate(zip(*cols)):
        if next_change is not None and k >= next_change:
            while changes and changes[0].tick <= k:  # before the tick, as the run did
                change = changes.pop(0)
                apply_change(pipe, change.key, change.value)
            next_change = changes[0].tick if changes else None
        pipe.tick(k, (ey, ep, tt, tm), (ut, um))
        guard(pipe)
        mv = pipe.mv
        out[i] = mv
        if stop_at is not None and k > stop_at:
            stop_at = -1  # past the gap: nothing more is compared
        if first is None and stop_at != -1:
            compared += 1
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
    upto = compared if first is None else n
    diff = np.abs(out[:upto] - recorded[:upto]).max(axis=0) if upto else np.zeros(2)
    return ReplayResult(n, first, (int(diff[0]), int(diff[1])), out, compared, gap)
