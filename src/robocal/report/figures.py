"""Matplotlib figures (headless Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import save_figure_atomic  # noqa: E402

__all__ = ["plot_point_errors", "plot_boxplots", "plot_curves", "plot_histograms"]


def plot_point_errors(
    series: Mapping[str, np.ndarray], path: str | Path, *, title: str = "", ylabel: str = "error (mm)",
    legend_rmse: Mapping[str, float] | None = None, legend_label: str = "RMSE",
) -> Path:
    """Per-point absolute errors of several stages/methods, one marker series each (no joining lines).

    Parameters
    ----------
    series : mapping name -> ndarray, shape (N,)
        Errors per test point (mm).
    legend_rmse : mapping name -> float, optional
        The number each legend entry shows (e.g. the table's RMSE when that is
        a mean over folds); default: the RMSE of the plotted points.
    legend_label : str
        What the legend number is called (e.g. "RMSE, mean of 5 folds").
    """
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, e in series.items():
        e = np.abs(np.asarray(e))
        v = float(np.sqrt(np.mean(e**2))) if legend_rmse is None else float(legend_rmse[name])
        # markers only: the test points are separate samples, a line between them would suggest an order
        ax.plot(np.arange(1, e.size + 1), e, marker="o" if e.size <= 200 else ".", ls="none",
                ms=3 if e.size > 200 else 4, label=f"{name} ({legend_label} {v:.3f} mm)")
    ax.set_xlabel("test point")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure_atomic(fig, path)


def plot_boxplots(groups: Mapping[str, Sequence[float]], path: str | Path, *, title: str = "", ylabel: str = "RMSE (mm)") -> Path:
    """Boxplots of a metric per method (e.g. RMSE over protocol cases)."""
    fig, ax = plt.subplots(figsize=(max(4, 1.1 * len(groups)), 3.5))
    ax.boxplot([np.asarray(v, float) for v in groups.values()], tick_labels=list(groups.keys()))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    return save_figure_atomic(fig, path)


def plot_curves(
    curves: Mapping[str, np.ndarray], path: str | Path, *, title: str = "", xlabel: str = "iteration",
    ylabel: str = "RMSE (mm)", logy: bool = False,
) -> Path:
    """Convergence or loss curves, one line per method."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, c in curves.items():
        c = np.asarray(c, float)
        ax.plot(np.arange(c.size), c, label=name)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure_atomic(fig, path)


def plot_histograms(
    groups: Mapping[str, Sequence[float]], path: str | Path, *, title: str = "", xlabel: str = "|error| (mm)",
    bins: int = 40, vline: float | None = None, vline_label: str = "", logx: bool = False,
) -> Path:
    """Histograms of a per-point quantity, one panel per stage/method, on a shared x axis.

    Parameters
    ----------
    groups : mapping name -> sequence of float
        Values per point (e.g. 3-D error magnitudes, mm); a legend gives each panel's RMSE.
    vline : float, optional
        A reference drawn in every panel (e.g. the noise RMSE).
    logx : bool
        Logarithmic x axis and bins, for stages whose errors differ by orders of magnitude.
    """
    data = {k: np.asarray(v, float).reshape(-1) for k, v in groups.items()}
    hi = max((float(v.max()) for v in data.values() if v.size), default=1.0) or 1.0
    if logx:
        pos = [float(v[v > 0].min()) for v in data.values() if np.any(v > 0)]
        lo = min(pos + ([vline] if vline else []), default=hi * 1e-3)
        edges = np.geomspace(max(lo * 0.98, hi * 1e-6), hi * 1.02, bins + 1)
    else:
        edges = np.linspace(0.0, hi * 1.02, bins + 1)
    n = max(len(data), 1)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.6 * n + 0.6), sharex=True, squeeze=False)
    for ax, (name, v) in zip(axes[:, 0], data.items()):
        ax.hist(v, bins=edges, alpha=0.8, label=f"{name} (n {v.size}, RMSE {np.sqrt(np.mean(v**2)):.3f})")
        if vline is not None:
            ax.axvline(vline, color="k", ls="--", lw=0.8, label=vline_label or None)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
        ax.set_ylabel("count")
    if logx:
        axes[-1, 0].set_xscale("log")
    axes[-1, 0].set_xlabel(xlabel)
    axes[0, 0].set_title(title)
    return save_figure_atomic(fig, path)
