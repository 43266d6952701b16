"""What every tick records: the per-tick MCAP topics and how a tick fills them.

Two per-tick topics (``docs/recording.md`` lists every field with its unit):

- ``/trms/sample``  the sample as the device sent it (raw counts, the command in effect, the
  status bits) and in SI units — everything replay needs, bit for bit — and the tick's
  timing: device and host time, compute time, lateness, missed ticks, stale commands and the
  link's counters.
- ``/trms/control`` the reference, the state estimate, the controller's internals
  (z, z̄, ε, ξ, v, v_f, d̂), the requested (unsaturated) input and the command sent.

Values that replay compares (counts, commands, the requested input) are stored exactly
(integers, float64); estimates and internals, which only get plotted, as float32; times and
counters as integers (they compress to almost nothing). Each topic costs about 21 bytes per
tick whatever its fields, which is why timing rides with the sample.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import hil
from hil.config import Config
from hil.errors import RunError

__all__ = ["TOPICS", "SAMPLE", "CONTROL", "FIELD_DOCS", "TickLogger", "run_metadata",
           "fields_markdown"]

SAMPLE, CONTROL = "/trms/sample", "/trms/control"

_AXES = ("yaw", "pitch")
_ROTORS = ("tail", "main")


def _pairs(prefix: str, names=_AXES, kind: str = "float32") -> list[tuple[str, str]]:
    return [(f"{prefix}_{n}", kind) for n in names]


TOPICS: dict[str, list[tuple[str, str]]] = {
    SAMPLE: [
        ("tick", "uint32"), ("t_device_us", "uint32"), ("seq", "uint32"), ("status", "uint32"),
        ("enc_yaw", "int32"), ("enc_pitch", "int32"),
        ("tacho_tail", "int16"), ("tacho_main", "int16"),
        ("u_tail_in_effect_mv", "int16"), ("u_main_in_effect_mv", "int16"),
        ("yaw_rad", "float64"), ("pitch_rad", "float64"),
        ("omega_tail_rad_s", "float32"), ("omega_main_rad_s", "float32"),
        ("t_host_us", "uint32"), ("compute_us", "float32"), ("lateness_us", "float32"),
        ("missed_ticks", "uint32"), ("stale_commands", "uint32"),
        ("frames", "uint32"), ("bad_frames", "uint32"), ("samples_lost", "uint32"),
    ],
    CONTROL: [
        ("ref_yaw_rad", "float64"), ("ref_pitch_rad", "float64"),
        ("ref_yaw_rate_rad_s", "float32"), ("ref_pitch_rate_rad_s", "float32"),
        ("est_yaw_rad", "float32"), ("est_pitch_rad", "float32"),
        ("est_yaw_rate_rad_s", "float32"), ("est_pitch_rate_rad_s", "float32"),
        ("est_u_tail_v", "float32"), ("est_u_main_v", "float32"),
        *_pairs("z1"), *_pairs("z2"), *_pairs("z3", _ROTORS),
        *_pairs("zbar1"), *_pairs("zbar2"), *_pairs("zbar3", _ROTORS),
        *_pairs("eps1"), *_pairs("eps2"), *_pairs("eps3", _ROTORS),
        *_pairs("xi2"),
        *_pairs("v1"), *_pairs("v2", _ROTORS), *_pairs("v1f"), *_pairs("v2f", _ROTORS),
        *_pairs("dhat2"),
        ("u_req_tail_v", "float64"), ("u_req_main_v", "float64"),
        ("cmd_tail_mv", "int16"), ("cmd_main_mv", "int16"),
    ],
}

_ZBAR = "compensated tracking error z - eps"
FIELD_DOCS: dict[str, tuple[str, str]] = {
    "tick": ("", "tick index of the run (0 = first armed sample)"),
    "t_device_us": ("µs", "device time of the sample (since its boot)"),
    "seq": ("", "sample sequence number on the wire (u16)"),
    "status": ("", "status bits of the sample (docs/protocol.md)"),
    "enc_yaw": ("counts", "yaw encoder"), "enc_pitch": ("counts", "pitch encoder"),
    "tacho_tail": ("counts", "tail rotor tacho"), "tacho_main": ("counts", "main rotor tacho"),
    "u_tail_in_effect_mv": ("mV", "tail voltage on the output during this tick"),
    "u_main_in_effect_mv": ("mV", "main voltage on the output during this tick"),
    "yaw_rad": ("rad", "measured yaw"), "pitch_rad": ("rad", "measured pitch"),
    "omega_tail_rad_s": ("rad/s", "measured tail rotor speed"),
    "omega_main_rad_s": ("rad/s", "measured main rotor speed"),
    "t_host_us": ("µs", "host receive time since the run started"),
    "compute_us": ("µs", "sample received to command written"),
    "lateness_us": ("µs", "arrival delay against the earliest arrival (0 in lockstep)"),
    "missed_ticks": ("", "running total of ticks skipped or lost"),
    "stale_commands": ("", "running total of ticks the device saw no new command"),
    "frames": ("", "running total of good frames received"),
    "bad_frames": ("", "running total of damaged frames (COBS, length, CRC, overflow); "
                   "intact frames of an unknown type are not counted here"),
    "samples_lost": ("", "running total of samples missing from the sequence"),
    "ref_yaw_rad": ("rad", "yaw reference x_d"), "ref_pitch_rad": ("rad", "pitch reference"),
    "ref_yaw_rate_rad_s": ("rad/s", "yaw reference rate"),
    "ref_pitch_rate_rad_s": ("rad/s", "pitch reference rate"),
    "est_yaw_rad": ("rad", "estimated yaw"), "est_pitch_rad": ("rad", "estimated pitch"),
    "est_yaw_rate_rad_s": ("rad/s", "estimated yaw rate"),
    "est_pitch_rate_rad_s": ("rad/s", "estimated pitch rate"),
    "est_u_tail_v": ("V", "estimated lagged tail voltage u_hh"),
    "est_u_main_v": ("V", "estimated lagged main voltage u_vv"),
    "z1_yaw": ("rad", "z1 = x_d - x1"), "z1_pitch": ("rad", "z1 = x_d - x1"),
    "z2_yaw": ("rad/s", "z2 = v1f - x2"), "z2_pitch": ("rad/s", "z2 = v1f - x2"),
    "z3_tail": ("N", "z3 = v2f - rho1(x3)"), "z3_main": ("N", "z3 = v2f - rho1(x3)"),
    "zbar1_yaw": ("rad", _ZBAR), "zbar1_pitch": ("rad", _ZBAR),
    "zbar2_yaw": ("rad/s", _ZBAR), "zbar2_pitch": ("rad/s", _ZBAR),
    "zbar3_tail": ("N", _ZBAR), "zbar3_main": ("N", _ZBAR),
    "eps1_yaw": ("rad", "command-filter compensation eps1"),
    "eps1_pitch": ("rad", "command-filter compensation eps1"),
    "eps2_yaw": ("rad/s", "command-filter compensation eps2"),
    "eps2_pitch": ("rad/s", "command-filter compensation eps2"),
    "eps3_tail": ("N", "saturation compensation eps3"),
    "eps3_main": ("N", "saturation compensation eps3"),
    "xi2_yaw": ("rad", "integral of zbar2"), "xi2_pitch": ("rad", "integral of zbar2"),
    "v1_yaw": ("rad/s", "virtual control v1"), "v1_pitch": ("rad/s", "virtual control v1"),
    "v2_tail": ("N", "virtual control v2 (thrust)"), "v2_main": ("N", "virtual control v2"),
    "v1f_yaw": ("rad/s", "filtered v1"), "v1f_pitch": ("rad/s", "filtered v1"),
    "v2f_tail": ("N", "filtered v2"), "v2f_main": ("N", "filtered v2"),
    "dhat2_yaw": ("rad/s²", "disturbance estimate d̂1 of eq. 78 (yaw)"),
    "dhat2_pitch": ("rad/s²", "disturbance estimate d̂1 of eq. 78 (pitch)"),
    "u_req_tail_v": ("V", "controller output before saturation"),
    "u_req_main_v": ("V", "controller output before saturation"),
    "cmd_tail_mv": ("mV", "command sent (saturated, quantised)"),
    "cmd_main_mv": ("mV", "command sent (saturated, quantised)"),
}


def fields_markdown() -> str:
    """The per-tick field table of ``docs/recording.md`` (a test keeps the doc in sync)."""
    from hil.recording.schema import validate_topics

    rows = ["| topic | field | type | unit | meaning | CDR offset |", "|---|---|---|---|---|---|"]
    for layout in validate_topics(TOPICS):
        for (name, ftype), offset in zip(layout.fields, layout.field_offsets):
            unit, meaning = FIELD_DOCS[name]
            rows.append(f"| `{layout.topic}` | `{name}` | {ftype} | {unit} | {meaning} | "
                        f"{offset} |")
    return "\n".join(rows) + "\n"


class TickLogger:
    """Packs one tick into the three topics of ``TOPICS`` on a ``hil.recording.Recorder``.

    ``t0_ns`` is the log time of tick 0 (Unix epoch, so Foxglove shows dates); tick ``k`` is
    logged at ``t0_ns + k * period_ns``, so the log times of a replay match the original's.

    A recorder that takes live changes (``--allow-live-changes``) has a ``changes_fd``: after
    a tick is logged, every ``hil.live_changes.POLL_EVERY_S`` of ticks, one non-blocking read
    of it picks up the changes the writer validated and applies them from the next tick on.
    """

    NO_TIMING = (0, 0.0, 0.0, 0, 0, 0, 0, 0)

    def __init__(self, recorder, t0_ns: int, period_ns: int):
        self.rec = recorder
        self.t0_ns, self.period_ns = t0_ns, period_ns
        self._sample = recorder.topic(SAMPLE)
        self._control = recorder.topic(CONTROL)
        self._check_every = max(1, round(1e9 / period_ns))  # once a second of ticks
        self._next_check = self._check_every
        self.changes = None
        if getattr(recorder, "changes_fd", None) is not None:
            from hil.live_changes import ChangePoller

            self.changes = ChangePoller(recorder.changes_fd, recorder, t0_ns, period_ns)

    def storage_error(self) -> RunError | None:
        """The failure to name if the recording can no longer be written (a full disk), or
        ``None``: the file is readable up to there."""
        failure = self.rec.storage_failure()
        if failure is None:
            return None
        return RunError(storage_failure_text(failure, self.t0_ns, self.rec.path))

    def check_storage(self) -> None:
        """Raise :meth:`storage_error` if there is one: the run stops safely with it."""
        error = self.storage_error()
        if error is not None:
            raise error

    def log(self, k: int, pipe, sample: tuple, t_device_us: int, seq: int, status: int,
            timing: tuple = NO_TIMING) -> None:
        """Record tick ``k`` after ``pipe.tick`` computed its command.

        ``sample`` is ``(enc_yaw, enc_pitch, tacho_tail, tacho_main, u_tail_mv, u_main_mv)``;
        ``timing`` is ``(t_host_us, compute_us, lateness_us, missed, stale, frames,
        bad_frames, samples_lost)``.
        """
        if k >= self._next_check:  # one pipe read a second: a full disk ends the run
            self._next_check = k + self._check_every
            self.check_storage()
        t = self.t0_ns + k * self.period_ns
        log = self.rec.log
        si = pipe.si
        log(self._sample, t, (k, t_device_us & 0xFFFF_FFFF, seq, status, *sample,
                              si[0], si[1], si[2], si[3], *timing))
        st = pipe.ctl_state
        z, zb, eps, v = st.z, st.zbar, st.eps, st.v
        ref, x = pipe.ref, pipe.x_hat
        log(self._control, t, (
            ref[0], ref[1], ref[2], ref[3], x[0], x[1], x[2], x[3], x[4], x[5],
            *z[0], *z[1], *z[2], *zb[0], *zb[1], *zb[2], *eps[0], *eps[1], *eps[2],
            *st.xi[1], *v[0], *v[1], *st.vf[0], *st.vf[1], *st.dhat[1],
            st.u_requested[0], st.u_requested[1], pipe.mv[0], pipe.mv[1]))
        changes = self.changes
        if changes is not None and k >= changes.next_k:
            changes.poll(k, pipe)

    def runner_hook(self, t_start_ns: int):
        """An ``on_tick`` for ``hil.runtime.runner.Runner`` that logs each device tick;
        ``t_start_ns`` is the time on the run loop's clock (``hil.runtime.runner.clock_ns``) the
        host times are counted from."""
        log = self.log

        def on_tick(k, pipe, sample, timing, counters):
            t_rx, compute_ns, late_ns, missed, stale = timing
            log(k, pipe, (sample.enc_yaw, sample.enc_pitch, sample.tacho_tail,
                          sample.tacho_main, sample.u_tail_mv, sample.u_main_mv),
                sample.t_us, sample.seq, sample.status,
                (((t_rx - t_start_ns) // 1000) & 0xFFFF_FFFF, compute_ns / 1e3, late_ns / 1e3,
                 missed, stale, *counters))

        return on_tick


def storage_failure_text(failure: dict, t0_ns: int, path) -> str:
    """``recording disk full at t = 12.345 s (...)``: what a run says when its recording
    could not be written from that tick on."""
    import errno

    what = "recording disk full" if failure.get("errno") in (errno.ENOSPC, errno.EDQUOT) \
        else f"recording failed ({failure.get('error')})"
    lost = failure.get("lost_from_ns") or 0
    when = f" at t = {(lost - t0_ns) / 1e9:.3f} s" if lost >= t0_ns > 0 else ""
    return (f"{what}{when}: {failure.get('error')}; {path} holds every tick before that "
            "(hil recover finalises it)")


def _git_revision() -> str:
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists() or not (root / "pyproject.toml").is_file():
        # An installed wheel: site-packages is no checkout (and a venv inside some other
        # repository would report that repository's revision).
        return "unknown (installed package)"
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        rev = out.stdout.strip()
        if rev:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def run_metadata(cfg: Config, command: str, backend: str, device: dict | None = None) -> dict:
    """The metadata records of a recording: config, plant, software and machine, device."""
    from hil import build

    p = build.plant_params(cfg, check=False)
    derived = {k: repr(getattr(p, k)) for k in ("A", "B", "C", "D", "E", "F", "J_v")}
    return {
        "config": {"resolved_json": json.dumps(cfg.data, sort_keys=True),
                   "source": cfg.source or "(embedded default)",
                   "overrides": json.dumps(list(cfg.overrides)), "name": cfg.name},
        "plant": {"preset": cfg["plant.preset"], "description": cfg["plant.description"],
                  **derived},
        "run": {"command": command, "backend": backend,
                "rate_hz": repr(cfg["scenario.rate_hz"]), "ticks": str(cfg.ticks),
                "seed": str(cfg["scenario.seed"])},
        "software": {"trms_hil": hil.__version__, "git_revision": _git_revision(),
                     "python": sys.version.split()[0], "os": platform.platform(),
                     "kernel": platform.release(),
                     "sched_policy": str(os.sched_getscheduler(0))
                     if hasattr(os, "sched_getscheduler") else "unknown"},
        "device": {k: str(v) for k, v in (device or {}).items()},
    }


def _size(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.1f} MB"


BYTES_PER_TICK = 250
"""What a tick costs on disk, rounded up (224 bytes measured on paper_sim1 at 1 kHz, timing
fields included: docs/recording.md): a run checks its recording fits before it starts."""


def open_run_recording(cfg: Config, command: str, backend: str, path: str | Path | None,
                       force: bool = False, folder: str | Path = "recordings",
                       live: tuple[str, int] | None = None, live_changes: bool = False):
    """Open the recording of a run: the topics, the metadata and the config attachment.

    Returns ``(recorder, claim)`` (``hil.outputs.Claim``: the path, and whether this run
    created it). ``path`` ``None`` creates ``recordings/<time>_<scenario>_<command>.mcap``
    exclusively (numbered when a run of the same second has the name); a given path is
    refused when it exists (unless ``force``) or is not a regular file. ``live``
    ``(host, port)``: the writer also serves the ticks to Foxglove there (``docs/live.md``);
    ``live_changes``: and its clients may change the keys of ``hil.live_changes.ALLOWED``.
    """
    import shutil
    import time

    from hil.outputs import claim_output, create_unique
    from hil.recording import Attachment, Recorder

    where = Path(path).parent if path is not None else Path(folder)
    probe = where if where.is_dir() else Path(".")
    need = cfg.ticks * BYTES_PER_TICK + (1 << 20)
    free = shutil.disk_usage(probe).free
    if need > free:
        from hil.errors import UsageError

        raise UsageError(f"scenario.duration_s = {cfg['scenario.duration_s']:g} s at "
                         f"{cfg['scenario.rate_hz']:g} Hz records about {_size(need)}; "
                         f"{probe} has {_size(free)} free: shorten the run, free some "
                         "space, record elsewhere (-o) or pass --no-record")
    if path is not None:
        claim = claim_output(path, "-o", force)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        claim = create_unique(Path(folder), f"{stamp}_{_safe_name(cfg.name)}_{command}", ".mcap")
    attachments = []
    if cfg.text:
        attachments.append(Attachment(name=Path(cfg.source).name if cfg.source else
                                      "paper_sim1.yaml", data=cfg.text.encode(),
                                      media_type="application/yaml"))
    try:
        validator = None
        if live is not None and live_changes:
            from hil.live_changes import ChangeValidator

            validator = ChangeValidator(json.dumps(cfg.data, sort_keys=True))
        rec = Recorder.open(claim.path, TOPICS, run_metadata(cfg, command, backend),
                            attachments, overwrite=True, live=live, live_changes=validator)
    except BaseException:
        claim.discard()
        raise
    return rec, claim


def _safe_name(name: str) -> str:
    """A scenario name as part of a file name: no separators, no control characters."""
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    return keep.strip(".") or "run"
