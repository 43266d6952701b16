"""What every tick records: the per-tick MCAP topics and how a tick fills them.

Three per-tick topics (``docs/recording.md`` lists every field with its unit):

- ``/trms/sample``  the sample as the device sent it (raw counts, the command in effect, the
  status bits) and in SI units. Everything replay needs, bit for bit.
- ``/trms/control`` the reference, the state estimate, the controller's internals
  (z, z̄, ε, ξ, v, v_f, d̂), the requested (unsaturated) input and the command sent.
- ``/trms/timing``  device and host time, compute time, lateness, missed ticks, stale commands
  and the link's counters.

Values that replay compares (counts, commands, the requested input) are stored exactly
(integers, float64); estimates and internals, which only get plotted, as float32.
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

__all__ = ["TOPICS", "SAMPLE", "CONTROL", "TIMING", "TickLogger", "run_metadata"]

SAMPLE, CONTROL, TIMING = "/trms/sample", "/trms/control", "/trms/timing"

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
    TIMING: [
        ("t_host_s", "float64"), ("compute_us", "float32"), ("lateness_us", "float32"),
        ("missed_ticks", "uint32"), ("stale_commands", "uint32"),
        ("frames", "uint32"), ("bad_frames", "uint32"), ("samples_lost", "uint32"),
    ],
}


class TickLogger:
    """Packs one tick into the three topics of ``TOPICS`` on a ``hil.recording.Recorder``.

    ``t0_ns`` is the log time of tick 0 (Unix epoch, so Foxglove shows dates); tick ``k`` is
    logged at ``t0_ns + k * period_ns``, so the log times of a replay match the original's.
    """

    def __init__(self, recorder, t0_ns: int, period_ns: int):
        self.rec = recorder
        self.t0_ns, self.period_ns = t0_ns, period_ns
        self._sample = recorder.topic(SAMPLE)
        self._control = recorder.topic(CONTROL)
        self._timing = recorder.topic(TIMING)

    def log(self, k: int, pipe, sample: tuple, t_device_us: int, seq: int, status: int,
            timing: tuple) -> None:
        """Record tick ``k`` after ``pipe.tick`` computed its command.

        ``sample`` is ``(enc_yaw, enc_pitch, tacho_tail, tacho_main, u_tail_mv, u_main_mv)``;
        ``timing`` is ``(t_host_s, compute_us, lateness_us, missed, stale, frames, bad_frames,
        samples_lost)``.
        """
        t = self.t0_ns + k * self.period_ns
        log = self.rec.log
        si = pipe.si
        log(self._sample, t, (k, t_device_us & 0xFFFF_FFFF, seq, status, *sample,
                              si[0], si[1], si[2], si[3]))
        st = pipe.ctl_state
        z, zb, eps, v = st.z, st.zbar, st.eps, st.v
        ref, x = pipe.ref, pipe.x_hat
        log(self._control, t, (
            ref[0], ref[1], ref[2], ref[3], x[0], x[1], x[2], x[3], x[4], x[5],
            *z[0], *z[1], *z[2], *zb[0], *zb[1], *zb[2], *eps[0], *eps[1], *eps[2],
            *st.xi[1], *v[0], *v[1], *st.vf[0], *st.vf[1], *st.dhat[1],
            st.u_requested[0], st.u_requested[1], pipe.mv[0], pipe.mv[1]))
        log(self._timing, t, timing)


def _git_revision() -> str:
    root = Path(__file__).resolve().parent.parent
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


def default_recording_path(cfg: Config, command: str, folder: str | Path = "recordings") -> Path:
    """``recordings/20261212-140312_paper_sim1_simulate.mcap`` (a new name each second)."""
    import time

    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stamp}_{cfg.name}_{command}.mcap"
    n = 1
    while path.exists():
        n += 1
        path = folder / f"{stamp}_{cfg.name}_{command}_{n}.mcap"
    return path


def open_run_recording(cfg: Config, command: str, backend: str, path: str | Path | None):
    """Open the recording of a run: the topics, the metadata and the config attachment.

    Returns ``(recorder, path)``. ``path`` ``None`` picks ``default_recording_path``.
    """
    from hil.recording import Attachment, Recorder

    path = Path(path) if path is not None else default_recording_path(cfg, command)
    attachments = []
    if cfg.text:
        attachments.append(Attachment(name=Path(cfg.source).name if cfg.source else
                                      "paper_sim1.yaml", data=cfg.text.encode(),
                                      media_type="application/yaml"))
    rec = Recorder.open(path, TOPICS, run_metadata(cfg, command, backend), attachments,
                        overwrite=True)
    return rec, path
