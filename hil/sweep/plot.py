"""Figures of a sweep: a heatmap of a metric over a 2-D grid, and the distribution of a metric
over a random or perturbed-plant study. Needs matplotlib (the ``plot`` extra)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.errors import UsageError
from hil.sweep.store import is_number

__all__ = ["plot_heatmap", "plot_histogram"]


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'trms-hil[plot]'") from None
    return plt


def plot_heatmap(rows: Sequence[dict], x_key: str, x_values: Sequence[str], y_key: str,
                 y_values: Sequence[str], metric: str, out_path: str, title: str = "") -> None:
    """Write a PNG heatmap of ``metric`` over the grid ``x_key`` × ``y_key``.

    Parameters
    ----------
    rows : sequence of dict
        One results row per grid point (the ``x_key`` and ``y_key`` columns hold the value
        texts of ``x_values`` and ``y_values``).
    x_key, y_key : str
        The grid's keys (columns, rows of the picture).
    x_values, y_values : sequence of str
        Their values, in the grid's order.
    metric : str
        The metric column; a failed point's cell is grey and marked ``failed``.
    out_path : str
        The PNG to write.
    title : str
        The figure's title.
    """
    plt = _pyplot()
    z = np.full((len(y_values), len(x_values)), np.nan)
    failed = np.zeros(z.shape, dtype=bool)
    xi = {v: i for i, v in enumerate(x_values)}
    yi = {v: i for i, v in enumerate(y_values)}
    for r in rows:
        i, j = yi[r[y_key]], xi[r[x_key]]
        if r["failed"]:
            failed[i, j] = True
        elif is_number(r[metric]):
            z[i, j] = r[metric]
    fig, ax = plt.subplots(figsize=(1.6 + 0.9 * max(4, len(x_values)),
                                    1.4 + 0.6 * max(4, len(y_values))))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
    im = ax.imshow(np.ma.masked_invalid(z), origin="lower", cmap=cmap, aspect="auto")
    fig.colorbar(im, ax=ax, label=metric)
    ax.set_xticks(range(len(x_values)), labels=list(x_values))
    ax.set_yticks(range(len(y_values)), labels=list(y_values))
    ax.set(xlabel=x_key, ylabel=y_key)
    if z.size <= 400:
        finite = z[np.isfinite(z)]
        mid = (finite.min() + finite.max()) / 2 if finite.size else 0.0
        for i in range(z.shape[0]):
            for j in range(z.shape[1]):
                if failed[i, j]:
                    ax.text(j, i, "failed", ha="center", va="center", fontsize=7, color="k")
                elif np.isfinite(z[i, j]):
                    ax.text(j, i, f"{z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                            color="k" if z[i, j] > mid else "w")
    if finite_best := [(z[i, j], i, j) for i in range(z.shape[0]) for j in range(z.shape[1])
                       if np.isfinite(z[i, j])]:
        _, i, j = min(finite_best)
        ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=2, ec="tab:red"))
    ax.set_title(title or f"{metric} (red: best)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_path, dpi=100)
    plt.close(fig)


def plot_histogram(rows: Sequence[dict], metric: str, out_path: str, title: str = "") -> None:
    """Write a PNG histogram of ``metric`` over the completed points, with the median and the
    95th percentile marked and the failed points counted in the legend.

    Parameters
    ----------
    rows : sequence of dict
        The results rows.
    metric : str
        The metric column.
    out_path : str
        The PNG to write.
    title : str
        The figure's title.
    """
    plt = _pyplot()
    values = np.array([r[metric] for r in rows if not r["failed"] and is_number(r[metric])])
    n_failed = sum(1 for r in rows if r["failed"])
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if values.size:
        ax.hist(values, bins=min(40, max(5, int(np.sqrt(values.size)) * 2)), color="tab:blue",
                alpha=0.8, label=f"{values.size} completed points")
        for q, style in ((50, "-"), (95, "--")):
            v = float(np.percentile(values, q))
            ax.axvline(v, color="tab:red", ls=style, label=f"{'median' if q == 50 else 'p95'} "
                       f"{v:.3g}")
    if n_failed:
        ax.plot([], [], " ", label=f"{n_failed} failed (not shown)")
    ax.set(xlabel=metric, ylabel="points")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(title or f"distribution of {metric}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
