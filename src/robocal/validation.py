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
    "Interval",
    "Options",
    "Satisfies",
    "check_param",
    "validate_params",
    "encode_param",
    "decode_param",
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
    limit : float or ndarray, shape (n,)
        Largest plausible magnitude per column, rad (default 2 pi).
    """
    if q.size == 0:
        return
    cols = np.arange(q.shape[-1]) if revolute is None else np.flatnonzero(revolute)
    if cols.size == 0:
        return
    lim = np.broadcast_to(np.asarray(limit, float), (q.shape[-1],))[cols]
    over = np.abs(q[..., cols]).reshape(-1, cols.size) > lim
    big = np.abs(q[..., cols]).max()
    if over.any():
        warnings.warn(
            f"{name} has revolute joint values up to {big:.4g}, beyond 2*pi: they look like "
            "degrees, but radians are expected; convert with numpy.deg2rad or declare "
            "degrees when reading the file.",
            UnitsWarning,
            stacklevel=3,
        )


def check_joints(q, n_joints: int, name: str = "q", revolute: np.ndarray | None = None, limits=None) -> np.ndarray:
    """Return joint values as an (M, n_joints) float array; warn on degrees.

    A revolute value beyond 2 pi warns (:class:`UnitsWarning`) unless the joint's own limits
    (``limits`` (n_joints, 2) rad, e.g. ``robot.limits``) allow it: an IRB 120's joint 6 turns +-400 deg.
    """
    a = check_2d(q, name, n_joints)
    lim = 2 * np.pi + 1e-9
    if limits is not None:
        L = np.asarray(limits, float)
        if L.shape == (n_joints, 2) and np.all(np.isfinite(L)):
            lim = np.maximum(lim, np.abs(L).max(axis=1) + 1e-9)
    check_radians(a, name, revolute, lim)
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


# --------------------------------------------------------------------------- declared hyperparameter constraints
#
# An estimator declares, per hyperparameter, a list of constraints (the value is valid when it
# satisfies at least one), in the spirit of scikit-learn's ``_parameter_constraints`` but raising
# robocal errors:
#
#     _param_constraints = {"pop_size": [Interval(int, 1, None)], "bounds": [None, Options({"box"}), dict]}
#
# and ``fit`` starts with ``validate_params(self)``. Entries: ``None`` (the value None), a type
# (isinstance), "boolean", an :class:`Interval`, an :class:`Options` or a :class:`Satisfies`.


class Interval:
    """Numbers in ``[left, right]`` (``closed`` says which ends are included); ``kind`` int or float.

    ``kind=int`` accepts Python and numpy integers (not bools); ``kind=float`` accepts any finite
    real number (ints included, bools not). ``None`` for an end means unbounded on that side.
    """

    def __init__(self, kind, left=None, right=None, closed: str = "both"):
        if kind not in (int, float):
            raise ValueError("Interval kind must be int or float")
        if closed not in ("both", "left", "right", "neither"):
            raise ValueError("closed must be 'both', 'left', 'right' or 'neither'")
        self.kind, self.left, self.right, self.closed = kind, left, right, closed

    def is_satisfied_by(self, v) -> bool:
        if isinstance(v, (bool, np.bool_)):
            return False
        if self.kind is int:
            if not isinstance(v, (int, np.integer)):
                return False
        else:
            if not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                return False
        lo_ok = self.left is None or (v >= self.left if self.closed in ("both", "left") else v > self.left)
        hi_ok = self.right is None or (v <= self.right if self.closed in ("both", "right") else v < self.right)
        return bool(lo_ok and hi_ok)

    def __str__(self) -> str:
        what = "an integer" if self.kind is int else "a finite number"
        lb = "[" if self.closed in ("both", "left") and self.left is not None else "("
        rb = "]" if self.closed in ("both", "right") and self.right is not None else ")"
        if self.left is None and self.right is None:
            return what
        lo = "-inf" if self.left is None else f"{self.left:g}"
        hi = "inf" if self.right is None else f"{self.right:g}"
        return f"{what} in {lb}{lo}, {hi}{rb}"


class Options:
    """One of a set of values; ``values`` may be a callable returning them (read at validation time,
    e.g. the optimizer registry). Strings compare case-insensitively when ``ignore_case``."""

    def __init__(self, values, *, ignore_case: bool = False):
        self._values = values
        self.ignore_case = ignore_case

    @property
    def values(self) -> list:
        vals = self._values() if callable(self._values) else self._values
        return list(vals)

    def is_satisfied_by(self, v) -> bool:
        vals = self.values
        if self.ignore_case and isinstance(v, str):
            return v.lower() in {x.lower() for x in vals if isinstance(x, str)}
        try:
            return any(v == x and type(v) is type(x) for x in vals) or (isinstance(v, str) and v in vals)
        except Exception:  # e.g. an array compared with a string
            return False

    def __str__(self) -> str:
        return "one of " + ", ".join(repr(x) for x in self.values)


class Satisfies:
    """A value for which ``func(value)`` is true; ``description`` says what that means."""

    def __init__(self, func, description: str):
        self.func, self.description = func, description

    def is_satisfied_by(self, v) -> bool:
        try:
            return bool(self.func(v))
        except Exception:
            return False

    def __str__(self) -> str:
        return self.description


def _describe_constraint(c) -> str:
    if c is None:
        return "None"
    if c == "boolean":
        return "a bool"
    if isinstance(c, type):
        return f"a {c.__name__}"
    return str(c)


def _satisfies(c, v) -> bool:
    if c is None:
        return v is None
    if c == "boolean":
        return isinstance(v, (bool, np.bool_))
    if isinstance(c, type):
        return isinstance(v, c)
    return c.is_satisfied_by(v)


def check_param(owner: str, name: str, value, constraints: Sequence) -> None:
    """Raise unless ``value`` satisfies one of ``constraints`` (see :class:`Interval`, :class:`Options`).

    Raises
    ------
    UnknownNameError
        A string that is not among the allowed names (every string constraint is an :class:`Options`).
    ParameterError
        Any other value outside the declared constraints (a :class:`DataError`, so ``ValueError``).
    """
    from .errors import ParameterError, UnknownNameError

    if any(_satisfies(c, value) for c in constraints):
        return
    allowed = " or ".join(_describe_constraint(c) for c in constraints)
    msg = f"{owner}: {name} must be {allowed}; got {value!r}. Pass a valid {name} (see help({owner}))."
    if isinstance(value, str) and any(isinstance(c, Options) for c in constraints):
        raise UnknownNameError(f"{owner}: {name} {value!r} is not known; choose {allowed}.")
    raise ParameterError(msg)


def validate_params(estimator, constraints: dict | None = None) -> None:
    """Check every hyperparameter of ``estimator`` against its declared constraints.

    Parameters
    ----------
    estimator : object
        With ``get_params()`` and a class attribute ``_param_constraints`` (name -> list of
        constraints), unless ``constraints`` is given. A hyperparameter without an entry is an
        error of the estimator's author, reported as ``TypeError``.
    """
    table = type(estimator)._param_constraints if constraints is None else constraints
    owner = type(estimator).__name__
    params = estimator.get_params(deep=False)
    missing = set(params) - set(table)
    if missing:
        raise TypeError(f"{owner} declares no constraints for hyperparameter(s) {sorted(missing)}.")
    for name, value in params.items():
        check_param(owner, name, value, table[name])


# --------------------------------------------------------------------------- hyperparameter (de)serialisation
def encode_param(v):
    """JSON form of a hyperparameter value that :func:`decode_param` restores exactly.

    Tuples, numpy arrays and numpy scalars are tagged (``{"__tuple__": [...]}``, ``{"__ndarray__":
    [...]}``) so that a round trip returns the same types; dicts and lists are encoded element-wise.
    Other objects raise ``TypeError``.
    """
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, tuple):
        return {"__tuple__": [encode_param(x) for x in v]}
    if isinstance(v, list):
        return [encode_param(x) for x in v]
    if isinstance(v, np.ndarray):
        return {"__ndarray__": v.tolist(), "dtype": str(v.dtype)}
    if isinstance(v, dict):
        if any(not isinstance(k, str) for k in v):
            raise TypeError(f"dict hyperparameters need string keys, got {list(v)!r}")
        return {"__dict__": {k: encode_param(x) for k, x in v.items()}}
    raise TypeError(f"cannot encode a {type(v).__name__} hyperparameter as JSON")


def decode_param(v):
    """Inverse of :func:`encode_param`."""
    if isinstance(v, list):
        return [decode_param(x) for x in v]
    if isinstance(v, dict):
        if "__tuple__" in v:
            return tuple(decode_param(x) for x in v["__tuple__"])
        if "__ndarray__" in v:
            return np.asarray(v["__ndarray__"], dtype=v.get("dtype", "float64"))
        if "__dict__" in v:
            return {k: decode_param(x) for k, x in v["__dict__"].items()}
        return {k: decode_param(x) for k, x in v.items()}
    return v


# --------------------------------------------------------------------------- estimator data
def validate_estimator_data(est, X, y=None, *, reset: bool = True, fit: bool = False, y_name: str = "y"):
    """scikit-learn's input validation (sparse, dtype, ``n_features_in_``) then robocal's NaN messages.

    Parameters
    ----------
    est : estimator
        Records ``n_features_in_`` at ``reset=True`` and checks it otherwise.
    X : array_like, shape (M, d)
    y : array_like, shape (M,) or (M, k), optional
        With ``fit=True``.
    reset, fit : bool
        ``fit=True`` validates ``X`` and ``y`` together (multi-output, numeric).
    y_name : str
        The name ``y`` has in messages (e.g. "residual").

    Returns
    -------
    X, or (X, y) with ``fit=True``: float64 arrays.

    Raises
    ------
    ShapeError
        ``X`` has another number of columns than at fit (the message says so).
    DataError
        NaN or infinite values (rows named).
    """
    from sklearn.utils.validation import validate_data

    from .errors import ShapeError

    if not fit:
        try:
            X = validate_data(est, X, reset=reset, dtype=np.float64, ensure_all_finite=False)
        except ValueError as exc:
            if "features" in str(exc) and "expecting" in str(exc):
                raise ShapeError(f"{exc} Pass X with the columns {type(est).__name__} was fitted on.") from None
            raise
        return check_finite(X, "X")
    X, y = validate_data(est, X, y, reset=reset, multi_output=True, y_numeric=True, dtype=np.float64,
                         ensure_all_finite=False)
    check_finite(X, "X")
    return X, check_finite(np.asarray(y, dtype=float), y_name)
