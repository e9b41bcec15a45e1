"""Matplotlib figures (headless Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import save_figure_atomic  # noqa: E402

__all__ = ["plot_point_errors", "plot_boxplots", "plot_curves"]


def plot_point_errors(series: Mapping[str, np.ndarray], path: str | Path, *, title: str = "", ylabel: str = "error (mm)") -> Path:
    """Per-point absolute errors of several stages/methods, one line each.

    Parameters
    ----------
    series : mapping name -> ndarray, shape (N,)
        Errors per test point (mm).
    """
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, e in series.items():
        e = np.abs(np.asarray(e))
        ax.plot(np.arange(1, e.size + 1), e, marker=".", lw=0.8, label=f"{name} (RMSE {np.sqrt(np.mean(e**2)):.3f})")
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
