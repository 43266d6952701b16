"""Paper-style figures of a run (Figs. 2–4 of the paper): angle errors and control signals,
desired and actual trajectories. Needs matplotlib (the ``plot`` extra)."""

from __future__ import annotations

import numpy as np

from hil.errors import UsageError
from hil.report import RunTrace

__all__ = ["plot_run", "require_matplotlib"]


def require_matplotlib() -> None:
    """Raise ``UsageError`` (before any file is written) when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'trms-hil[plot]'") from None


def plot_run(tr: RunTrace, out_path: str, title: str = "") -> None:
    """Write a 2×2 PNG: errors (deg), control signals (V), yaw and pitch trajectories (deg)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'trms-hil[plot]'") from None
    n = tr.n
    t = tr.t[:n]
    ref, meas = np.degrees(tr.ref[:n]), np.degrees(tr.meas[:n])
    err = ref - meas
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    blue, red = "tab:blue", "tab:red"
    a = ax[0, 0]
    a.plot(t, err[:, 0], color=blue, label="yaw")
    a.plot(t, err[:, 1], "--", color=red, label="pitch")
    a.set(title="(a) Angle errors", ylabel="error (deg)")
    a.legend(loc="upper right")
    a = ax[0, 1]
    a.plot(t, tr.u_cmd[:n, 0], color=blue, label="tail $U_h$")
    a.plot(t, tr.u_cmd[:n, 1], "--", color=red, label="main $U_v$")
    a.set(title="(b) Control signals", ylabel="voltage (V)")
    a.legend(loc="upper right")
    for j, (a, name) in enumerate(((ax[1, 0], "Yaw"), (ax[1, 1], "Pitch"))):
        a.plot(t, meas[:, j], color=blue, label="actual")
        a.plot(t, ref[:, j], "--", color=red, label="desired")
        a.set(title=f"({'cd'[j]}) {name} angle", xlabel="time (s)", ylabel=f"{name.lower()} (deg)")
        a.legend(loc="upper right")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
