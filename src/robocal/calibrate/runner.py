"""File-level workflows behind ``robocal calibrate`` and ``robocal compensate``.

These read a user's table (column mapping and angle unit declared at the
border), run the estimators with an honest held-out split, and write
``results.json``, the calibrated DH table and figures atomically.
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .. import __version__
from ..data import grouped_kfold, random_split, read_table
from ..errors import DataError
from ..report import error_stats, write_json_atomic, write_text_atomic
from ..report.figures import plot_point_errors
from ..validation import check_finite

__all__ = ["read_measurements", "run_calibration", "fit_compensator", "predict_compensator", "correct_commands"]

_MEAS_COLS = {"distance": ["L"], "position": ["x", "y", "z"], "base_position": ["x", "y", "z"]}


def read_measurements(path, robot, measurement: str, *, columns: Mapping[str, str] | None = None,
                      angle_unit: str = "deg", need_run: bool = False, run_from: Sequence[str] | None = None):
    """Read joint values, measurements and optional run labels for ``robot``.

    Parameters
    ----------
    path : str or Path
        CSV/xlsx/parquet with columns ``q1..qn`` and ``L`` (distance) or
        ``x, y, z`` (positions), after ``columns`` mapping; optional ``run``.
    robot : SerialRobot
    measurement : {"distance", "position", "base_position"}
    angle_unit : {"deg", "rad"}
        Unit of the revolute joint columns in the file (prismatic ones are mm).
    run_from : sequence of str, optional
        Joint columns (e.g. ``["q3", "q4", "q5", "q6"]``) whose consecutive
        equal values define measurement runs, when the file has no ``run``
        column (see :func:`robocal.data.runs_from_joints`).

    Returns
    -------
    q : ndarray, shape (M, n), rad / mm
    y : ndarray, shape (M,) or (M, 3), mm
    run : ndarray, shape (M,) or None
    """
    if measurement not in _MEAS_COLS:
        raise DataError(f"measurement must be one of {sorted(_MEAS_COLS)}, got {measurement!r}.")
    n = robot.n_joints
    qcols = [f"q{i + 1}" for i in range(n)]
    revolute = [c for c, r in zip(qcols, robot.revolute) if r]
    ycols = _MEAS_COLS[measurement]
    df = read_table(path, columns=columns, required=qcols, angle_columns=revolute, angle_unit=angle_unit)
    missing = [c for c in ycols if c not in df.columns]
    if missing:
        other = [k for k, v in _MEAS_COLS.items() if all(c in df.columns for c in v)]
        hint = f" The file has the columns of {other}: did you mean --measurement {other[0]}?" if other else \
            " Map them with --col (e.g. --col L=wire)."
        raise DataError(f"{path}: measurement kind {measurement!r} needs column(s) {ycols}, missing {missing}; "
                        f"the file has {list(df.columns)}.{hint}")
    y = check_finite(df[ycols].to_numpy(dtype=float), f"{path} columns {ycols}")
    y = y[:, 0] if len(ycols) == 1 else y
    run = None
    if "run" in df.columns:
        run = df["run"].to_numpy()
    elif run_from:
        from ..data import runs_from_joints

        bad = [c for c in run_from if c not in qcols]
        if bad:
            raise DataError(f"run_from names {bad}, which are not joint columns {qcols}.")
        run = runs_from_joints(df[list(run_from)].to_numpy(dtype=float), cols=slice(None))
    elif need_run:
        raise DataError(f"{path}: a 'run' column (measurement session per row) is needed for grouped splits and "
                        "session offsets; add one or map it with --col run=NAME.")
    return df[qcols].to_numpy(dtype=float), y, run


def _point_errors(e: np.ndarray) -> np.ndarray:
    """Per-point error (mm): |residual| for distances (M,), its norm for positions (M, 3)."""
    return np.linalg.norm(e, axis=1) if e.ndim == 2 else e


def _folds(split: str, n: int, run, seed) -> list[tuple[np.ndarray, np.ndarray]]:
    if split == "random":
        return [random_split(n, test_size=0.2, seed=seed)]
    if split == "grouped":
        return grouped_kfold(run, n_splits=min(5, np.unique(run).size), seed=seed)
    if split == "none":
        idx = np.arange(n)
        return [(idx, idx)]
    raise DataError(f"split must be 'random', 'grouped' or 'none', got {split!r}.")


def run_calibration(data, *, robot: str = "abb_irb120", measurement: str = "distance", method: str = "lm",
                    out="results/calibrate", columns=None, angle_unit: str = "deg", split: str = "random",
                    session_offsets: bool = False, run_from: Sequence[str] | None = None, seed: int = 0,
                    progress: bool = False, **calibrator_kw) -> dict:
    """Calibrate ``robot`` from a measurement file and write the results.

    The held-out figures come from calibrations fitted without the test
    samples (random 80/20, or grouped 5-fold by the ``run`` column); the
    saved calibration (``calibration.json``, ``dh_calibrated.csv``) is then
    fitted on all samples.

    Returns
    -------
    dict
        ``results.json`` content, with a ``table`` of before/after rows.
    """
    from .. import robots
    from .geometric import GeometricCalibrator

    rb = robots.get(robot)
    q, y, run = read_measurements(data, rb, measurement, columns=columns, angle_unit=angle_unit,
                                  need_run=(split == "grouped" or session_offsets), run_from=run_from)
    out = Path(out)
    t0 = time.perf_counter()
    kw = dict(measurement=measurement, method=method, session_offsets=session_offsets, seed=seed,
              progress=progress, **calibrator_kw)
    before, after, test_idx = [], [], []
    for tr, te in _folds(split, len(q), run, seed):
        g = GeometricCalibrator(rb, **kw).fit(q[tr], y[tr], groups=None if run is None else run[tr])
        grp = None if run is None else run[te]
        before.append(y[te] - g.predict_nominal(q[te], grp))
        after.append(g.residuals(q[te], y[te], grp))
        test_idx.append(te)
    before, after = np.concatenate(before), np.concatenate(after)
    final = GeometricCalibrator(rb, **kw).fit(q, y, groups=run)
    split_desc = {"random": "random 80/20 (held out)", "grouped": "grouped 5-fold by run (held out)",
                  "none": "none: in-sample (optimistic)"}[split]
    stats_b, stats_a = error_stats(before), error_stats(after)
    table = [{"stage": "nominal", **{k: stats_b[k] for k in ("rmse", "std", "max", "mean")}},
             {"stage": f"calibrated ({method})", **{k: stats_a[k] for k in ("rmse", "std", "max", "mean")}}]
    results = {
        "robocal_version": __version__, "seed": seed, "split": split_desc, "data": str(data),
        "config": {"robot": robot, "measurement": measurement, "method": method, "angle_unit": angle_unit,
                   "session_offsets": session_offsets, "run_from": list(run_from or []), "columns": dict(columns or {}), **{k: v for k, v in calibrator_kw.items()}},
        "n_samples": int(len(q)), "held_out": {"nominal": stats_b, "calibrated": stats_a},
        "identified": final.identified_, "fixed": final.fixed_, "condition_number": final.condition_number_,
        "errors": final.errors_, "extras": final.extras_, "time_s": time.perf_counter() - t0, "table": table,
    }
    out.mkdir(parents=True, exist_ok=True)
    final.save(out / "calibration.json")
    rows = final.dh_table()
    _write_csv(out / "dh_calibrated.csv", list(rows[0]), [list(r.values()) for r in rows])
    plot_point_errors({"nominal": _point_errors(before), "calibrated": _point_errors(after)},
                      out / "point_errors.png", title=f"{robot}: held-out errors ({split_desc})")
    write_json_atomic(out / "results.json", results)
    return results


# ---------------------------------------------------------------------- compensate fit / predict / correct
_MODEL_FILE = "compensator.pt"


def _angle_cols(cols: Sequence[str]) -> list[str]:
    return [c for c in cols if c.startswith("q")]


def fit_compensator(data, *, inputs: Sequence[str], targets: Sequence[str], model: str = "gnn",
                    angle_unit: str = "deg", epochs: int = 500, seed: int = 0, out="results/compensator",
                    **compensator_kw) -> dict:
    """Fit an :class:`ErrorCompensator` on a table of inputs and residuals and save it.

    Parameters
    ----------
    data : str or Path
        Table with the ``inputs`` columns (joint angles ``q*`` in ``angle_unit``;
        other inputs as they are) and the ``targets`` residual columns (mm).
    out : str or Path
        Folder; receives ``compensator.pt`` and ``fit.json``.

    Returns
    -------
    dict
        ``{"train_rmse", "n_samples", "inputs", "targets", "model", ...}``.
    """
    from .compensate import ErrorCompensator

    inputs, targets = [c.strip() for c in inputs], [c.strip() for c in targets]
    df = read_table(data, required=[*inputs, *targets], angle_columns=_angle_cols(inputs), angle_unit=angle_unit)
    X = df[inputs].to_numpy(dtype=float)
    Y = df[targets].to_numpy(dtype=float)
    Y = Y[:, 0] if Y.shape[1] == 1 else Y
    t0 = time.perf_counter()
    kw = dict(model=model, seed=seed, **compensator_kw)
    if model != "gp":
        kw["epochs"] = epochs
    est = ErrorCompensator(**kw).fit(X, Y)
    resid = Y - est.predict(X)
    info = {
        "robocal_version": __version__, "model": model, "inputs": inputs, "targets": targets,
        "angle_unit_in_file": angle_unit, "n_samples": int(len(X)), "seed": seed,
        "train_rmse": error_stats(resid)["rmse"], "time_s": time.perf_counter() - t0,
        "config": {k: v for k, v in kw.items()},
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    est.save(out / _MODEL_FILE)
    write_json_atomic(out / "fit.json", info)
    return info


def _load_fitted(model_dir):
    import json

    from ..errors import ModelFileError
    from .compensate import ErrorCompensator

    model_dir = Path(model_dir)
    meta_path = model_dir / "fit.json"
    if not meta_path.is_file():
        raise ModelFileError(f"{model_dir}: no fit.json; pass a folder written by `robocal compensate fit`.")
    try:
        info = json.loads(meta_path.read_text())
        missing = {"inputs", "targets"} - set(info)
        if missing:
            raise KeyError(f"missing {sorted(missing)}")
    except (ValueError, KeyError, TypeError) as exc:
        raise ModelFileError(f"{meta_path}: corrupt ({exc}); refit with `robocal compensate fit`.") from None
    return ErrorCompensator.load(model_dir / _MODEL_FILE), info


def _write_csv(path, header: list[str], rows) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows.tolist() if isinstance(rows, np.ndarray) else rows)
    return write_text_atomic(Path(path), buf.getvalue())


def predict_compensator(model_dir, data, *, out="results/predicted.csv", angle_unit: str = "deg") -> Path:
    """Predict residuals for new inputs with a saved compensator; write them as CSV (mm)."""
    est, info = _load_fitted(model_dir)
    inputs = info["inputs"]
    df = read_table(data, required=inputs, angle_columns=_angle_cols(inputs), angle_unit=angle_unit)
    pred = np.asarray(est.predict(df[inputs].to_numpy(dtype=float)))
    pred = pred[:, None] if pred.ndim == 1 else pred
    return _write_csv(out, [f"{t}_pred" for t in info["targets"]], pred)


def correct_commands(model_dir, targets, *, robot: str = "abb_irb120", calibration=None, out="results/corrected.csv",
                     angle_unit: str = "deg", tol: float = 1e-3) -> dict:
    """Corrected joint commands for target configurations (compensator of position errors from q).

    Each target row holds the nominal command ``q1..qn``; its target tool
    position is where the (calibrated) model puts it. The command is
    iterated until the model's position plus the predicted error lands on
    the target (:meth:`ErrorCompensator.compensate`). Output columns are the
    corrected commands in ``angle_unit`` and the predicted landing error (mm).

    Parameters
    ----------
    calibration : str or Path, optional
        A ``calibration.json`` from ``robocal calibrate``; its calibrated
        robot is the model (default: the nominal catalog robot).
    """
    from .. import robots

    est, info = _load_fitted(model_dir)
    if len(info["targets"]) != 3:
        raise DataError(f"{model_dir}: correction needs a compensator of position errors (3 target columns), "
                        f"this one predicts {info['targets']}.")
    if calibration is not None:
        from .geometric import load_calibration

        rb = load_calibration(calibration).robot_
    else:
        rb = robots.get(robot)
    qcols = [f"q{i + 1}" for i in range(rb.n_joints)]
    rev = [c for c, r in zip(qcols, rb.revolute) if r]
    df = read_table(targets, required=qcols, angle_columns=rev, angle_unit=angle_unit)
    q = df[qcols].to_numpy(dtype=float)
    q_cmd, cinfo = est.compensate(rb, q, tol=tol, return_info=True)
    shown = q_cmd.copy()
    if angle_unit == "deg":
        shown[:, rb.revolute] = np.rad2deg(shown[:, rb.revolute])
    err = np.asarray(cinfo["predicted_error_mm"], dtype=float)
    _write_csv(out, [*qcols, "predicted_error_mm"], np.column_stack([shown, err]))
    return {"max_residual_mm": float(err.max()), "converged": int(np.sum(cinfo["converged"])), "n": int(len(q))}
