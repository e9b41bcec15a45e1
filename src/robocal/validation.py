"""The one input gateway of robocal.

Public functions and estimators pass user input through these helpers, which
convert to float arrays, check shape, finiteness and units, and raise
:mod:`robocal.errors` exceptions whose messages name the input, the problem
and the fix.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from .errors import BoundsError, DataError, ShapeError, UnitsWarning

__all__ = [
    "as_array",
    "check_finite",
    "check_2d",
    "check_joints",
    "check_same_length",
    "check_bounds",
    "check_radians",
    "check_seed",
    "check_seed_int",
    "check_joint_limits",
]


def _rows_list(idx: np.ndarray, limit: int = 8) -> str:
    rows = ", ".join(str(int(i)) for i in idx[:limit])
    return rows + (", ..." if idx.size > limit else "")


def check_finite(x: np.ndarray, name: str) -> np.ndarray:
    """Raise :class:`DataError` naming the rows that hold NaN or inf.

    Parameters
    ----------
    x : ndarray
        Array of any shape; rows are taken along axis 0.
    name : str
        Name of the input, used in the message.
    """
    bad = ~np.isfinite(x)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(bad.shape[0], -1).any(axis=1)) if x.ndim else np.array([0])
        raise DataError(
            f"{name} has {int(bad.sum())} NaN or infinite value(s) in row(s) "
            f"{_rows_list(rows)}; drop or fill those rows before passing {name}."
        )
    return x


def as_array(x, name: str, *, ndim: int | None = None, dtype=float, finite: bool = True) -> np.ndarray:
    """Convert ``x`` to a float ndarray and check its dimensionality.

    Parameters
    ----------
    x : array_like
        Input.
    name : str
        Name of the input, used in messages.
    ndim : int, optional
        Required number of dimensions.
    finite : bool
        Reject NaN and inf.
    """
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} could not be read as a numeric array ({exc}); pass numbers only.") from None
    if ndim is not None and a.ndim != ndim:
        raise ShapeError(f"{name} must be {ndim}-dimensional, got shape {a.shape}.")
    if finite and a.size:
        check_finite(a, name)
    return a


def check_2d(x, name: str, n_cols: int | None = None, *, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a 2-D float array of shape (M, n_cols).

    A 1-D input of length ``n_cols`` is taken as one row.
    """
    a = as_array(x, name, finite=finite)
    if a.ndim == 1 and n_cols is not None and a.shape[0] == n_cols:
        a = a[None, :]
    if a.ndim != 2:
        raise ShapeError(f"{name} must be a 2-D array (samples, columns), got shape {a.shape}.")
    if n_cols is not None and a.shape[1] != n_cols:
        raise ShapeError(
            f"{name} must have {n_cols} columns, got {a.shape[1]} (shape {a.shape}); "
            f"pass one column per {'joint' if 'q' in name.lower() or 'joint' in name.lower() else 'coordinate'}."
        )
    return a


def check_radians(q: np.ndarray, name: str, revolute: np.ndarray | None = None, limit: float = 2 * np.pi + 1e-9) -> None:
    """Warn with :class:`UnitsWarning` if revolute joint values look like degrees.

    Parameters
    ----------
    q : ndarray, shape (M, n)
        Joint values; revolute ones in radians.
    revolute : ndarray of bool, shape (n,), optional
        Which columns are revolute (default: all).
    """
    if q.size == 0:
        return
    cols = np.arange(q.shape[-1]) if revolute is None else np.flatnonzero(revolute)
    if cols.size == 0:
        return
    big = np.abs(q[..., cols]).max()
    if big > limit:
        warnings.warn(
            f"{name} has revolute joint values up to {big:.4g}, beyond 2*pi: they look like "
            "degrees, but radians are expected; convert with numpy.deg2rad or declare "
            "degrees when reading the file.",
            UnitsWarning,
            stacklevel=3,
        )


def check_joints(q, n_joints: int, name: str = "q", revolute: np.ndarray | None = None) -> np.ndarray:
    """Return joint values as an (M, n_joints) float array; warn on degrees."""
    a = check_2d(q, name, n_joints)
    check_radians(a, name, revolute)
    return a


def check_same_length(**arrays: Sequence) -> int:
    """Raise :class:`ShapeError` unless all arrays have the same first dimension."""
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ShapeError(f"mismatched lengths: {desc} rows; pass one row per sample in each.")
    return next(iter(lengths.values())) if lengths else 0


def check_bounds(lb, ub, dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validate box bounds.

    Returns
    -------
    lb, ub : ndarray, shape (d,)
    """
    lb = np.atleast_1d(np.asarray(lb, dtype=float))
    ub = np.atleast_1d(np.asarray(ub, dtype=float))
    if dim is not None:
        if lb.size == 1:
            lb = np.full(dim, lb.item())
        if ub.size == 1:
            ub = np.full(dim, ub.item())
    if lb.ndim != 1 or ub.ndim != 1 or lb.shape != ub.shape:
        raise BoundsError(f"lb and ub must be 1-D of equal length, got shapes {lb.shape} and {ub.shape}.")
    if dim is not None and lb.size != dim:
        raise BoundsError(f"bounds have length {lb.size} but the problem has {dim} dimensions.")
    if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
        bad = np.flatnonzero(~(np.isfinite(lb) & np.isfinite(ub)))
        raise BoundsError(f"bounds must be finite; dimension(s) {_rows_list(bad)} are not; give finite limits.")
    if np.any(lb > ub):
        bad = np.flatnonzero(lb > ub)
        j = int(bad[0])
        raise BoundsError(
            f"lb > ub in dimension(s) {_rows_list(bad)} (e.g. lb[{j}]={lb[j]:g} > ub[{j}]={ub[j]:g}); swap or fix them."
        )
    return lb, ub


def check_seed_int(seed, name: str = "seed") -> int:
    """Return ``seed`` as an int; a DataError naming ``name`` unless it is a non-negative integer (not a bool)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DataError(f"{name} must be a non-negative integer, got {seed!r}; pass e.g. {name}=0.")
    return int(seed)


def check_seed(seed) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from a seed, Generator or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        return np.random.default_rng()
    if isinstance(seed, (bool, np.bool_, int, np.integer)):
        return np.random.default_rng(check_seed_int(seed))
    raise DataError(f"seed must be an int, None or numpy.random.Generator, got {type(seed).__name__}.")


def check_joint_limits(limits, revolute: np.ndarray, name: str) -> np.ndarray:
    """Joint limits as an (n, 2) array: default +-pi for revolute and unbounded for prismatic joints.

    Parameters
    ----------
    limits : array_like, shape (n, 2), or None
        (low, high) per joint, rad (revolute) or mm (prismatic); infinite values allowed.
    revolute : ndarray of bool, shape (n,)
    name : str
        The robot's name, for messages.

    Raises
    ------
    ShapeError, DataError
        Wrong shape, NaN, or low > high (naming the joint).
    """
    rev = np.asarray(revolute, bool)
    n = rev.size
    if limits is None:
        return np.where(rev[:, None], [-np.pi, np.pi], [-np.inf, np.inf])
    lim = as_array(limits, f"{name}: limits", finite=False)
    if lim.shape != (n, 2):
        raise ShapeError(f"{name}: limits must have shape ({n}, 2) (low, high per joint), got {lim.shape}.")
    if np.isnan(lim).any():
        raise DataError(f"{name}: limits contain NaN; give a (low, high) pair for every joint.")
    bad = np.flatnonzero(lim[:, 0] > lim[:, 1])
    if bad.size:
        j = int(bad[0])
        raise DataError(f"{name}: joint {j + 1} limits have low > high ({lim[j, 0]:g} > {lim[j, 1]:g}); swap them.")
    return lim
