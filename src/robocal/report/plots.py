"""Line figures described as data: panels of labelled lines, reference lines and axis scales (headless Agg).

One call draws a whole figure, so code that makes many figures (the experiments) states what each one shows
and not how matplotlib draws it::

    plot_lines(out / "fig.png", {"lines": {"before": (i, e0, "o-"), "after": (i, e1, "s-")},
                                 "xlabel": "point", "ylabel": "error (mm)", "yscale": "log"})
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import save_figure_atomic  # noqa: E402

__all__ = ["plot_lines"]


def _draw(ax, lines: Mapping, *, title: str = "", xlabel: str = "", ylabel: str = "", xscale: str | None = None,
          yscale: str | None = None, linthresh: float = 1e-3, hlines: Sequence = (), legend: float | None = 8,
          grid: bool = True, **plot_kw) -> None:
    # separate test points / targets / samples: markers only, never joined by a line (it would suggest an order)
    points = any(w in xlabel.lower() for w in ("point", "target", "sample", "pose"))
    for label, v in lines.items():
        if isinstance(v, tuple):
            x, y, *fmt = v
            kw = dict(plot_kw)
            if points:
                fmt = [f.replace("--", "").replace("-", "").replace(":", "") or "o" for f in fmt] or ["o"]
                kw["ls"] = "none"
            ax.plot(np.asarray(x), np.asarray(y), *fmt, label=label, **kw)
        else:
            ax.plot(np.asarray(v), label=label, **plot_kw)
    for y, label, kw in hlines:
        ax.axhline(y, label=label, **kw)
    if xscale:
        ax.set_xscale(xscale)
    if yscale:
        ax.set_yscale(yscale, **({"linthresh": linthresh} if yscale == "symlog" else {}))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if legend and (lines or hlines):
        ax.legend(fontsize=legend)
    if grid:
        ax.grid(alpha=0.3)


def plot_lines(path: str | Path, panels: Mapping | Sequence[Mapping], *, figsize=(6, 3.5), layout=None,
               sharex: bool = False, tight: bool = False) -> Path:
    """Draw one figure of line panels and save it as PNG (atomically).

    Parameters
    ----------
    path : str or Path
        The PNG file.
    panels : mapping or sequence of mappings
        One panel, or one per axes (row-major in ``layout``). A panel has ``lines``: label -> ``y`` (plotted
        against 0..n-1), ``(x, y)`` or ``(x, y, fmt)`` (a matplotlib format string such as ``"o-"``); optional
        ``title``, ``xlabel``, ``ylabel``, ``xscale`` / ``yscale`` ("log", "symlog" with ``linthresh``),
        ``hlines`` (a sequence of ``(y, label or None, axhline keyword arguments)``), ``legend`` (font size, or
        None for no legend), ``grid``, and keyword arguments for every line of the panel (``ms``, ``lw``).
    figsize : (float, float)
        Figure size, inches.
    layout : (int, int), optional
        Rows and columns of panels (default one row).
    sharex : bool
        Panels share their x axis.
    tight : bool
        ``tight_layout`` before saving.

    Returns
    -------
    Path
        ``path``.
    """
    panels = [panels] if isinstance(panels, Mapping) else list(panels)
    rows, cols = layout or (1, len(panels))
    fig, axes = plt.subplots(rows, cols, figsize=figsize, sharex=sharex, squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        _draw(ax, **panel)
    if tight:
        fig.tight_layout()
    return save_figure_atomic(fig, path)  # closes the figure
