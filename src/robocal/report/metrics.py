"""Error metrics (lengths in mm)."""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from ..validation import as_array

__all__ = ["error_stats", "fold_stats", "landing_stats", "orientation_fold_stats", "orientation_stats", "per_axis_stats",
           "percent_reduction", "rmse", "wrap_angle_deg"]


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


def _axis_names(k: int) -> list[str]:
    return list("xyz"[:k]) if k <= 3 else [str(i) for i in range(k)]


def landing_stats(err, *, before=None, true_err=None, allow_empty: bool = False) -> dict:
    """The one record of landing (position) error statistics that every experiment and command reports.

    Parameters
    ----------
    err : array_like, shape (N, 3) or (N,)
        Error vectors (landed minus target, mm) or signed scalar errors (mm).
    before : array_like or dict, optional
        The uncompensated errors (same shape as ``err``) or their ``landing_stats``; adds
        ``reduction_pct`` and, for an array of the same length, ``points_made_worse``.
    true_err : array_like, optional
        Noise-free errors of the same points (what the instrument noise hides); adds ``true``.
    allow_empty : bool
        Return NaN statistics with ``n = 0`` for an empty ``err`` instead of raising.

    Returns
    -------
    dict
        ``rmse``, ``std``, ``max``, ``mean``, ``n``: :func:`error_stats` of the Euclidean norms
        (``std`` with ddof 0), mm. For vectors also ``axis``: per axis ``{"mean_abs", "max_abs",
        "min", "max"}`` mm. With ``before``: ``reduction_pct`` ``{"mean", "max", "std", "rmse"}``
        (and ``"x"``, ``"y"``, ``"z"`` of the mean absolute per-axis error), %. With ``true_err``:
        ``true``, the :func:`error_stats` of the noise-free errors.
    """
    e = as_array(err, "err")
    if e.ndim not in (1, 2):
        raise DataError(f"err must be (N,) errors or (N, 3) error vectors, got shape {e.shape}.")
    if len(e) == 0:
        if not allow_empty:
            raise DataError("err is empty; nothing to evaluate.")
        nan = float("nan")
        return {"rmse": nan, "std": nan, "max": nan, "mean": nan, "n": 0}
    s: dict = dict(error_stats(e))
    if e.ndim == 2:
        a = np.abs(e)
        s["axis"] = {ax: {"mean_abs": float(a[:, i].mean()), "max_abs": float(a[:, i].max()),
                          "min": float(e[:, i].min()), "max": float(e[:, i].max())}
                     for i, ax in enumerate(_axis_names(e.shape[1]))}
    if before is not None:
        b = before if isinstance(before, dict) else landing_stats(before)
        red = lambda x, y: float(100.0 * (x - y) / x) if x > 0 else float("nan")  # noqa: E731
        r = {k: red(b[k], s[k]) for k in ("mean", "max", "std", "rmse")}
        if "axis" in s and "axis" in b:
            r.update({ax: red(b["axis"][ax]["mean_abs"], v["mean_abs"]) for ax, v in s["axis"].items() if ax in b["axis"]})
        s["reduction_pct"] = r
        if not isinstance(before, dict):
            be = as_array(before, "before")
            if be.shape != e.shape:
                raise DataError(f"before has shape {be.shape} but err has {e.shape}; pass the same points.")
            s["points_made_worse"] = int(np.sum(_magnitudes(np.abs(e)) > _magnitudes(np.abs(be))))
    if true_err is not None:
        t = as_array(true_err, "true_err")
        if t.shape != e.shape:
            raise DataError(f"true_err has shape {t.shape} but err has {e.shape}; pass the same points.")
        s["true"] = error_stats(t)
    return s


def fold_stats(errs) -> dict:
    """Held-out statistics over several splits (folds, cases): the mean of the per-split figures.

    The one aggregation behind every table of held-out results (``robocal calibrate``, ``demo``,
    ``reproduce``), so one data set and split give the same numbers everywhere.

    Parameters
    ----------
    errs : sequence of array_like, each (M_i,) or (M_i, 3)
        Each split's held-out errors (signed scalars or vectors), mm.

    Returns
    -------
    dict
        ``rmse``, ``std``, ``max``, ``mean``: the mean over splits of each split's
        :func:`landing_stats` figure (one split: its own); ``n`` (all held-out samples),
        ``n_folds``, ``per_fold_rmse`` (one RMSE per split) and ``pooled`` (:func:`landing_stats`
        of all held-out errors together).
    """
    errs = [as_array(e, "errs[%d]" % i) for i, e in enumerate(errs)]
    if not errs:
        raise DataError("errs is empty: pass one array of held-out errors per split.")
    per = [landing_stats(e) for e in errs]
    pooled = landing_stats(np.concatenate(errs))
    out = {k: float(np.mean([p[k] for p in per])) for k in ("rmse", "std", "max", "mean")}
    return {**out, "n": pooled["n"], "n_folds": len(per), "per_fold_rmse": [p["rmse"] for p in per],
            "pooled": pooled}


# ---------------------------------------------------------------------- orientation (degrees)
_ROT_AXES = ("rx", "ry", "rz")


def wrap_angle_deg(a) -> np.ndarray:
    """Angles (any shape, degrees) wrapped to (-180, 180]."""
    a = np.asarray(a, dtype=float)
    return -((-a + 180.0) % 360.0 - 180.0)


def _rotation_matrices(x, name: str) -> np.ndarray:
    """Rotation matrices (N, 3, 3) from matrices (N, 3, 3), frames (N, 4, 4), angles (N, 3) or poses (N, 6)."""
    from scipy.spatial.transform import Rotation

    a = as_array(x, name)
    if a.ndim == 3 and a.shape[1:] in ((3, 3), (4, 4)):
        return a[:, :3, :3]
    if a.ndim == 2 and a.shape[1] in (3, 6):
        ang = a[:, -3:]  # rx, ry, rz (rad), R = Rz(rz) Ry(ry) Rx(rx): scipy's extrinsic "xyz"
        return Rotation.from_euler("xyz", ang).as_matrix().reshape(len(a), 3, 3)
    raise DataError(f"{name} must be orientations: angles rx, ry, rz (N, 3) in rad, poses x, y, z, rx, ry, rz (N, 6), "
                    f"rotation matrices (N, 3, 3) or frames (N, 4, 4); got shape {a.shape}.")


def orientation_stats(measured, predicted) -> dict:
    """The one record of orientation error statistics (degrees) of measured against predicted orientations.

    The orientation error of a sample is its residual rotation ``R_err = R_measured R_predicted^T`` (in the
    frame both are given in, as the pose measurement's residual): its rotation angle (``|log R_err|``, in
    [0, 180] deg) and its rotation vector ``log R_err`` (components ``rx, ry, rz``, each in (-180, 180] deg).

    Parameters
    ----------
    measured, predicted : array_like
        Orientations of the same N samples, each as angles ``rx, ry, rz`` (N, 3), rad, robocal's convention
        ``R = Rz(rz) Ry(ry) Rx(rx)``; as poses ``x, y, z, rx, ry, rz`` (N, 6) (the position is ignored);
        as rotation matrices (N, 3, 3) or as frames (N, 4, 4). Angle triples that differ by full turns
        (179 deg and -181 deg) are the same orientation.

    Returns
    -------
    dict
        ``rmse``, ``max``, ``mean``, ``std`` (ddof 0) of the rotation angles, deg; ``n``; ``per_axis``:
        ``{"rx", "ry", "rz"}``, the RMSE of each component of the residual rotation vectors, deg;
        ``per_axis_max``: the largest absolute component per axis, deg; ``unit`` ``"deg"``.

    Raises
    ------
    DataError
        Empty, non-finite or mis-shaped input; measured and predicted of different lengths.
    """
    from scipy.spatial.transform import Rotation

    Rm = _rotation_matrices(measured, "measured")
    Rp = _rotation_matrices(predicted, "predicted")
    if len(Rm) != len(Rp):
        raise DataError(f"measured has {len(Rm)} orientations but predicted has {len(Rp)}; pass the same samples.")
    if len(Rm) == 0:
        raise DataError("no orientations to evaluate (measured and predicted are empty).")
    rv = np.rad2deg(Rotation.from_matrix(Rm @ np.swapaxes(Rp, -1, -2)).as_rotvec())  # (N, 3), |rv| <= 180
    rv = wrap_angle_deg(rv)
    ang = np.linalg.norm(rv, axis=1)
    return {"rmse": float(np.sqrt(np.mean(ang**2))), "max": float(ang.max()), "mean": float(ang.mean()),
            "std": float(np.std(ang)), "n": int(len(ang)),
            "per_axis": {ax: float(np.sqrt(np.mean(rv[:, i] ** 2))) for i, ax in enumerate(_ROT_AXES)},
            "per_axis_max": {ax: float(np.abs(rv[:, i]).max()) for i, ax in enumerate(_ROT_AXES)},
            "unit": "deg"}


def orientation_fold_stats(measured, predicted) -> dict:
    """:func:`orientation_stats` over several splits (folds), aggregated as :func:`fold_stats` does positions.

    Parameters
    ----------
    measured, predicted : sequence of array_like
        One array of orientations per split (see :func:`orientation_stats`).

    Returns
    -------
    dict
        ``rmse``, ``max``, ``mean``, ``std`` and ``per_axis`` (``rx``, ``ry``, ``rz``): the mean over splits
        of each split's figure (one split: its own), deg; ``n`` (all samples), ``n_folds``,
        ``per_fold_rmse``, ``pooled`` (:func:`orientation_stats` of all samples together), ``unit``.
    """
    measured, predicted = list(measured), list(predicted)
    if not measured or len(measured) != len(predicted):
        raise DataError(f"pass one array of measured and one of predicted orientations per split; got {len(measured)} "
                        f"and {len(predicted)}.")
    per = [orientation_stats(m, p) for m, p in zip(measured, predicted)]
    pooled = orientation_stats(np.concatenate([_rotation_matrices(m, "measured") for m in measured]),
                               np.concatenate([_rotation_matrices(p, "predicted") for p in predicted]))
    out = {k: float(np.mean([s[k] for s in per])) for k in ("rmse", "max", "mean", "std")}
    out["per_axis"] = {ax: float(np.mean([s["per_axis"][ax] for s in per])) for ax in _ROT_AXES}
    return {**out, "n": pooled["n"], "n_folds": len(per), "per_fold_rmse": [s["rmse"] for s in per],
            "pooled": pooled, "unit": "deg"}
