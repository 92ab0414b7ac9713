"""Matplotlib figures for reports, written as PNG files (atomically)."""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from callwm.io import atomic_write_bytes  # noqa: E402
from callwm.report.smoothing import ema  # noqa: E402


def save_figure(fig: plt.Figure, path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def curves_with_spread(
    series: Mapping[str, list[tuple[np.ndarray, np.ndarray]]],
    path: str | Path,
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    smoothing: float = 0.72,
) -> Path:
    """A figure of ``plot_spread``."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    plot_spread(ax, series, xlabel=xlabel, ylabel=ylabel, title=title, smoothing=smoothing)
    return save_figure(fig, path)


def plot_spread(
    ax: plt.Axes,
    series: Mapping[str, list[tuple[np.ndarray, np.ndarray]]],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    smoothing: float = 0.72,
) -> None:
    """One line per label: the mean over seeds of EMA-smoothed curves, +-1 std shaded.

    ``series[label]`` is a list of (x, y) per seed; seeds are aligned on the union of
    their x values by linear interpolation within each seed's own range.
    """
    for label, runs in series.items():
        runs = [(np.asarray(x, float), np.asarray(y, float)) for x, y in runs if len(x)]
        if not runs:
            continue
        grid = np.unique(np.concatenate([x for x, _ in runs]))
        ys = np.stack(
            [
                np.where(
                    (grid >= x[0]) & (grid <= x[-1]), np.interp(grid, x, ema(y, smoothing)), np.nan
                )
                for x, y in runs
            ]
        )
        mean = np.nanmean(ys, axis=0)
        std = np.nanstd(ys, axis=0)
        (line,) = ax.plot(grid, mean, label=label)
        if len(runs) > 1:
            ax.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
