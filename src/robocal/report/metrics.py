"""Error metrics (lengths in mm)."""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from ..validation import as_array

__all__ = ["error_stats", "per_axis_stats", "percent_reduction", "rmse"]


def _magnitudes(err) -> np.ndarray:
    e = as_array(err, "err")
    if e.ndim == 2:
        return np.linalg.norm(e, axis=1)
    if e.ndim != 1:
        raise DataError(f"err must be (N,) errors or (N, 3) error vectors, got shape {e.shape}.")
    return e


def rmse(err) -> float:
    """Root-mean-square of errors (N,) or of the norms of error vectors (N, 3)."""
    e = _magnitudes(err)
    if e.size == 0:
        raise DataError("err is empty; nothing to evaluate.")
    return float(np.sqrt(np.mean(e**2)))


def error_stats(err) -> dict[str, float]:
    """RMSE, standard deviation, maximum absolute and mean absolute error.

    Parameters
    ----------
    err : array_like, shape (N,) or (N, 3)
        Signed scalar errors (e.g. cable-length residuals, mm) or error
        vectors (mm); for vectors the Euclidean norm is used.

    Returns
    -------
    dict
        ``{"rmse", "std", "max", "mean", "n"}``; ``std`` is the standard
        deviation of the (signed or norm) errors, ``max`` and ``mean`` are of
        their absolute values.
    """
    e = _magnitudes(err)
    if e.size == 0:
        raise DataError("err is empty; nothing to evaluate.")
    a = np.abs(e)
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "std": float(np.std(e)),
        "max": float(a.max()),
        "mean": float(a.mean()),
        "n": int(e.size),
    }


def per_axis_stats(err) -> dict[str, dict[str, float]]:
    """:func:`error_stats` of each axis of error vectors ``err`` (N, 3)."""
    e = as_array(err, "err", ndim=2)
    if e.shape[1] != 3:
        raise DataError(f"err must have 3 columns (x, y, z), got shape {e.shape}.")
    return {ax: error_stats(e[:, i]) for i, ax in enumerate("xyz")}


def percent_reduction(before: float, after: float) -> float:
    """Percent by which ``after`` is below ``before`` (100 * (before - after) / before)."""
    if not before > 0:
        raise DataError(f"before must be positive to compute a reduction, got {before}.")
    return float(100.0 * (before - after) / before)
