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
from ..numerics import numerics
from ..data import grouped_kfold, random_split, read_table
from ..errors import DataError, UnitsError
from ..report import check_writable_dir, check_writable_file, error_stats, fold_stats, write_json_atomic, write_text_atomic
from ..report.figures import plot_point_errors
from ..report.metrics import orientation_fold_stats
from ..report.progress import progress_bar
from ..validation import check_finite
from .paths import registration_paths

__all__ = ["read_measurements", "read_plane_contacts", "read_joints", "calibration_options", "parse_columns", "run_calibration", "fit_compensator", "predict_compensator", "correct_commands",
           "parameter_rows", "residual_table", "register_calibration"]

_MEAS_COLS = {"distance": ["L"], "position": ["x", "y", "z"], "base_position": ["x", "y", "z"],
              "pose": ["x", "y", "z", "rx", "ry", "rz"], "markers": None, "plane": ["contact"]}
#: orientation columns of a pose file: angles in the file's --angle-unit
_POSE_ANGLES = ["rx", "ry", "rz"]


def measurement_columns(measurement: str, n_markers: int = 3) -> list[str]:
    """Canonical measured-value columns of a measurement kind.

    ``distance``: ``L``; ``position`` and ``base_position``: ``x, y, z`` (mm); ``pose``:
    ``x, y, z`` (mm) and ``rx, ry, rz`` (the tool frame's orientation, ``R = Rz(rz) Ry(ry) Rx(rx)``,
    in the file's angle unit); ``markers``: ``x1, y1, z1, ..., xm, ym, zm`` (mm), one triple per marker;
    ``plane``: ``contact`` (the tool point's signed distance to its plane, mm; optional, 0 for a touch), with the
    plane label of each row in the ``plane_col`` column.
    """
    if measurement not in _MEAS_COLS:
        raise DataError(f"measurement must be one of {sorted(_MEAS_COLS)}, got {measurement!r}.")
    if measurement == "markers":
        return [f"{c}{k + 1}" for k in range(int(n_markers)) for c in "xyz"]
    return list(_MEAS_COLS[measurement])


def _require_serial(robot, name: str) -> None:
    if not hasattr(robot, "revolute") or not (hasattr(robot, "param_jacobian") or hasattr(robot, "layout")):
        raise DataError(
            f"robot {name!r} is a {type(robot).__name__} (a parallel robot): `calibrate` identifies serial chains "
            "only. Pass a serial robot (see `robocal robots`); for the Delta robot's angle compensation run "
            "`robocal reproduce delta`."
        )


def read_measurements(path, robot, measurement: str, *, columns: Mapping[str, str] | None = None,
                      angle_unit: str = "deg", need_run: bool = False, run_from: Sequence[str] | None = None,
                      unit_check: bool = True, n_markers: int = 3, orientation: str = "rpy",
                      orientation_unit: str | None = None, length_unit: str = "mm", plane_col: str = "plane"):
    """Read joint values, measurements and optional run labels for ``robot``.

    ``measurement="plane"``: the file holds the joints and the plane label of each contact (column
    ``plane_col``); ``y`` is the optional ``contact`` column (the probe's signed stand-off from the plane, mm)
    or zeros, and the third value returned is the plane labels (:func:`read_plane_contacts`).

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
    unit_check : bool
        Stop on joint values impossible in ``angle_unit`` (see
        :func:`robocal.data.readers.check_angle_units`), on pose orientations impossible in their unit
        (:func:`robocal.data.orientation.check_orientation_units`) and on lengths about 1/1000 (or 1000x)
        of what the robot's nominal model spans at the file's joint values (metres read as mm).
    orientation : {"rpy", "quaternion", "rotvec", "euler:SEQ"}
        pose only: the file's orientation format (:mod:`robocal.data.orientation`), converted here to
        robocal's ``rx, ry, rz`` rad (``R = Rz Ry Rx``).
    orientation_unit : {"deg", "rad"}, optional
        pose only: unit of the orientation angles (default ``angle_unit``).
    length_unit : {"mm", "m"}
        Unit of the measured lengths (``x, y, z``, ``L``, marker coordinates); converted to mm here.

    Returns
    -------
    q : ndarray, shape (M, n), rad / mm
    y : ndarray, shape (M,) or (M, 3), mm (poses (M, 6): mm and rad)
    run : ndarray, shape (M,) or None
    """
    from ..data.orientation import check_orientation_units, orientation_columns, orientation_to_rpy, parse_orientation

    if length_unit not in ("mm", "m"):
        raise DataError(f"length_unit (--length-unit) must be 'mm' or 'm', got {length_unit!r}.")
    if measurement == "plane":
        return read_plane_contacts(path, robot, plane_col=plane_col, columns=columns, angle_unit=angle_unit,
                                   unit_check=unit_check, length_unit=length_unit)
    ori_unit = angle_unit if orientation_unit is None else orientation_unit
    if ori_unit not in ("deg", "rad"):
        raise DataError(f"orientation_unit (--orientation-unit) must be 'deg' or 'rad', got {orientation_unit!r}.")
    orientation = parse_orientation(orientation)
    ycols = measurement_columns(measurement, n_markers)
    if measurement == "pose":
        ycols = ycols[:3] + orientation_columns(orientation)
    _require_serial(robot, getattr(robot, "name", "robot"))
    n = robot.n_joints
    qcols = [f"q{i + 1}" for i in range(n)]
    revolute = [c for c, r in zip(qcols, robot.revolute) if r]
    df = read_table(path, columns=columns, required=qcols, angle_columns=revolute, angle_unit=angle_unit,
                    angle_limits=_limits(robot, revolute), unit_check=unit_check, numeric=ycols)
    missing = [c for c in ycols if c not in df.columns]
    if measurement == "markers":
        import re as _re

        found = sorted({int(m.group(1)) for c in df.columns if (m := _re.fullmatch(r"[xyz]([1-9][0-9]*)", c))})
        if missing or (found and max(found) != int(n_markers)):
            raise DataError(
                f"{path}: --markers {n_markers} needs columns {', '.join(ycols)}; the file has marker columns for "
                f"marker(s) {found or 'none'} ({[c for c in df.columns if c[:1] in 'xyz' and c[1:].isdigit()]}). "
                f"Pass --markers {max(found) if found else 'N'} or map the columns with --col x1=..., y1=....")
    if missing:
        other = [k for k, v in _MEAS_COLS.items() if v is not None and all(c in df.columns for c in v)]
        formats = [f for f in ("quaternion", "rpy", "euler:XYZ") if f != orientation
                   and all(c in df.columns for c in orientation_columns(f))]
        if measurement == "pose" and formats and all(c in df.columns for c in ycols[:3]):
            hint = (f" The file has the orientation columns of --orientation {formats[0]}"
                    f"{' (or rotvec, or euler:SEQ with a1, a2, a3)' if formats[0] == 'rpy' else ''}: pass the "
                    "file's orientation format, or map the columns with --col.")
        elif other and measurement == "pose" and all(c in df.columns for c in ycols[:3]):
            hint = (" The orientation columns are missing: pass the file's format with --orientation (rpy: rx, ry, "
                    "rz; quaternion: qw, qx, qy, qz; rotvec; euler:SEQ: a1, a2, a3), map them with --col, or use "
                    f"--measurement {other[0]} for positions only.")
        elif other:
            hint = f" The file has the columns of {other}: did you mean --measurement {other[0]}?"
        else:
            hint = " Map them with --col (e.g. --col L=wire)."
        raise DataError(f"{path}: measurement kind {measurement!r} needs column(s) {ycols}, missing {missing}; "
                        f"the file has {list(df.columns)}.{hint}")
    y = check_finite(df[ycols].to_numpy(dtype=float), f"{path} columns {ycols}")
    if measurement == "pose":  # the file's orientation format and unit -> rx, ry, rz rad (R = Rz Ry Rx), here only
        if unit_check:
            check_orientation_units(y[:, 3:], orientation, ori_unit, src=str(path), columns=ycols[3:])
        y = np.column_stack([y[:, :3], orientation_to_rpy(y[:, 3:], orientation, ori_unit)])
    lcols = slice(0, 3) if measurement == "pose" else slice(None)
    if length_unit == "m":
        y = y.copy()
        y[:, lcols] *= 1000.0
    if unit_check:
        _check_length_unit(y[:, lcols], robot, df[qcols].to_numpy(dtype=float), measurement, length_unit, str(path))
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
                        "session offsets; add one, map it with --col run=NAME, or derive runs from joints that "
                        "stay fixed within a run with --run-from (e.g. --run-from q3,q4,q5,q6).")
    return df[qcols].to_numpy(dtype=float), y, run


def read_plane_contacts(path, robot, *, plane_col: str = "plane", columns: Mapping[str, str] | None = None,
                        angle_unit: str = "deg", unit_check: bool = True, length_unit: str = "mm"):
    """Read plane contacts: joint values ``q1..qn``, the plane label of each row (column ``plane_col``) and an
    optional ``contact`` column (signed distance of the tool point from its plane, mm; default 0: a touch).

    Returns
    -------
    q : ndarray, shape (M, n), rad / mm
    y : ndarray, shape (M,), mm
    planes : ndarray, shape (M,)
        The plane label of each contact (strings).
    """
    _require_serial(robot, getattr(robot, "name", "robot"))
    qcols = [f"q{i + 1}" for i in range(robot.n_joints)]
    revolute = [c for c, r in zip(qcols, robot.revolute) if r]
    df = read_table(path, columns=columns, required=qcols, angle_columns=revolute, angle_unit=angle_unit,
                    angle_limits=_limits(robot, revolute), unit_check=unit_check)
    if plane_col not in df.columns:
        raise DataError(f"{path}: --measurement plane needs the plane label of each contact in column {plane_col!r}, "
                        f"which the file lacks (it has {list(df.columns)}); name the label column with --plane-col "
                        f"COL (plane_col=) or map it with --col {plane_col}=NAME.")
    import pandas as pd

    lab = df[plane_col]
    bad = np.flatnonzero(lab.isna().to_numpy())
    if bad.size:
        raise DataError(f"{path}: the plane label column {plane_col!r} is empty in {bad.size} row(s) (data rows "
                        f"{', '.join(str(int(i) + 1) for i in bad[:8])}{', ...' if bad.size > 8 else ''}); give every "
                        "contact its plane or drop those rows.")
    labels = np.array([str(int(v)) if isinstance(v, float) and float(v).is_integer() else str(v) for v in lab])
    if "contact" in df.columns:
        y = check_finite(pd.to_numeric(df["contact"], errors="coerce").to_numpy(dtype=float), f"{path} column contact")
        y = y * (1000.0 if length_unit == "m" else 1.0)
    else:
        y = np.zeros(len(df))
    counts = {k: int(np.sum(labels == k)) for k in dict.fromkeys(labels)}
    few = [k for k, c in counts.items() if c < 3]
    if few:
        raise DataError(f"{path}: plane(s) {few} have fewer than 3 contacts ({counts}); a plane needs at least 3 "
                        "(several times that, spread over it, is advisable).")
    return df[qcols].to_numpy(dtype=float), y, labels


def _check_length_unit(y, robot, q, measurement: str, length_unit: str, src: str) -> None:
    """Stop on measured lengths (mm after conversion) about 1/1000 (or 1000x) of what the robot's nominal model spans
    at the same joint values: positions or distances in metres read as mm (or the reverse)."""
    y = np.asarray(y, float)
    if len(y) < 3:
        return
    try:
        p = np.asarray(robot.position(q), float).reshape(len(q), -1)[:, :3]
    except Exception:  # a robot without a plain position(q): nothing to compare with
        return
    span = float(np.max(np.ptp(p, axis=0)))
    if not np.isfinite(span) or span <= 1e-6:
        return
    seen = float(np.max(np.abs(y))) if measurement == "distance" else float(np.max(np.ptp(y, axis=0)))
    what = "distances" if measurement == "distance" else "positions"
    how = "reach" if measurement == "distance" else "spread"
    if seen < span / 30.0 and length_unit == "mm":
        raise UnitsError(f"{src}: the measured {what} {how} only {seen:.4g} mm, about 1/{span / max(seen, 1e-300):.0f} of "
                         f"the {span:.4g} mm the robot's nominal tool point spans at these joint values: these look like "
                         "metres read as mm. Pass --length-unit m (length_unit='m'); if the values really are mm, pass "
                         "--no-unit-check.")
    if seen > span * 30.0 and length_unit == "m":
        raise UnitsError(f"{src}: the measured {what} {how} {seen:.4g} mm after reading them as metres, about "
                         f"{seen / span:.0f} times the {span:.4g} mm the robot's nominal tool point spans at these joint "
                         "values: these look like mm read as metres. Pass --length-unit mm (the default); if the "
                         "values really are metres, pass --no-unit-check.")


def read_joints(path, robot, *, columns: Mapping[str, str] | None = None, angle_unit: str = "deg",
                unit_check: bool = True, what: str = "joints") -> np.ndarray:
    """Joint configurations from a file: ``q1..qn`` (a Delta's actuation angles ``a1..a3``), to rad / mm.

    Parameters
    ----------
    path : str, Path or DataFrame
        CSV, xlsx or parquet file, one configuration per row (other columns are ignored).
    robot : robot
        Serial robot (revolute columns are converted, prismatic ones stay mm) or DeltaRobot.
    columns : mapping, optional
        Canonical name -> file column.
    angle_unit : {"deg", "rad"}
    unit_check : bool
        Stop on values impossible in ``angle_unit`` or outside the joint limits' range.
    what : str
        What the rows are, for the error messages ("candidates", "targets").

    Returns
    -------
    ndarray, shape (M, n)
    """
    if type(robot).__name__ == "DeltaRobot":
        cols, rev = ["a1", "a2", "a3"], ["a1", "a2", "a3"]
        lim = None
    else:
        cols = [f"q{i + 1}" for i in range(robot.n_joints)]
        rev = [c for c, r in zip(cols, robot.revolute) if r]
        lim = _limits(robot, rev)
    df = read_table(path, columns=columns, required=cols, angle_columns=rev, angle_unit=angle_unit,
                    angle_limits=lim, unit_check=unit_check)
    q = df[cols].to_numpy(dtype=float)
    if len(q) == 0:
        raise DataError(f"{path}: no {what} in the file; give one configuration per row ({', '.join(cols)}).")
    return q


def _limits(robot, cols: Sequence[str]) -> dict | None:
    lim = getattr(robot, "limits", None)
    if lim is None:
        return None
    lim = np.asarray(lim, float)
    return {c: (float(lim[int(c[1:]) - 1, 0]), float(lim[int(c[1:]) - 1, 1])) for c in cols}


def _point_errors(e: np.ndarray) -> np.ndarray:
    """Per-point error (mm): |residual| for distances (M,), the norm of the position part for positions (M, 3)
    and poses (M, 6; orientation left out), the RMS over markers of their position errors (M, 3m)."""
    if e.ndim == 1:
        return e
    if e.shape[1] == 6:
        return np.linalg.norm(e[:, :3], axis=1)
    return np.sqrt(np.mean(np.sum(e.reshape(len(e), -1, 3) ** 2, axis=-1), axis=1))


def _predicted_rotations(y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Predicted tool orientations (M, 3, 3) behind pose residuals: ``R_pred = exp(r_rot)^T R_measured``.

    ``y`` (M, 6) are the measured poses (rad), ``r`` (M, 6) the pose measurement's residuals (position
    mm, then the rotation vector ``log(R_measured R_pred^T)``, rad), for samples whose predictions are
    not returned by themselves (re-registered runs)."""
    from scipy.spatial.transform import Rotation

    Rm = Rotation.from_euler("xyz", np.asarray(y, float)[:, 3:6])  # R = Rz(rz) Ry(ry) Rx(rx)
    return (Rotation.from_rotvec(np.asarray(r, float)[:, 3:6]).inv() * Rm).as_matrix().reshape(len(y), 3, 3)


def _folds(split: str, n: int, run, seed) -> list[tuple[np.ndarray, np.ndarray]]:
    if split == "random":
        return [random_split(n, test_size=0.2, seed=seed)]
    if split == "grouped":
        return grouped_kfold(run, n_splits=min(5, np.unique(run).size), seed=seed)
    if split == "none":
        idx = np.arange(n)
        return [(idx, idx)]
    raise DataError(f"split must be 'random', 'grouped' or 'none', got {split!r}.")


def _fold_stats(errs: list[np.ndarray]) -> dict:
    """:func:`robocal.report.fold_stats` of the per-point errors (:func:`_point_errors`) of each fold."""
    return fold_stats([_point_errors(e) for e in errs])


def parameter_rows(cal) -> list[dict]:
    """Every parameter of a fitted calibrator: nominal, calibrated, difference and unit (mm or deg).

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted.

    Returns
    -------
    list of dict
        ``{"name", "group", "unit", "nominal", "calibrated", "difference", "identified", "std_error",
        "ci95_low", "ci95_high"}`` per parameter, DH rows first, then base pose, tool offset and
        measurement parameters (``pd_*``, ``offset_*``). The nominal of a measurement parameter is its
        value with the geometry held nominal (the "before" reference). ``std_error`` is the standard
        error of the calibrated value and ``ci95_low``, ``ci95_high`` its 95 % interval (Student t),
        from the linearised covariance at the solution (``cal.uncertainty_``), in the row's unit;
        None for parameters without an uncertainty of their own (fixed or merged by the
        identifiability test, ``identified`` False) and for calibrations saved without a covariance.
    """
    names = cal.param_names_
    unc = getattr(cal, "uncertainty_", None)
    std = {} if unc is None else dict(zip(unc.names, (float(v) for v in unc.std)))
    tq = None if unc is None else unc.quantile(0.95)
    model = cal.robot_nominal_
    lay = cal.problem_.layout
    D = lay.size
    ident = set(cal.identified_)
    ref = np.asarray(cal.theta_reference_, float)
    rows = []
    physics = ("compliance", "mass", "thermal")
    for i, nm in enumerate(names):
        grp = (lay.groups[i] if lay.groups[i] in ("base", "tool") + physics else
               ("dh" if hasattr(model, "dh") else lay.groups[i])) if i < D else "measurement"
        if i < D:
            nom = float(cal.theta_nominal_[i])
        else:  # the "before" reference's value: its fixed point; it has no session offsets
            nom = float(ref[i]) if nm.startswith("pd_") and i < ref.size else 0.0
        ang = bool(lay.is_angle[i]) if i < D else False
        f = np.rad2deg if ang else float
        cval = float(cal.theta_[i])
        unit = "deg" if ang else ("1" if nm == "gain_error" else "mm")  # the cable gain error is a ratio
        if grp in physics:
            unit = lay.units[i]  # urad/Nm (um/N for a prismatic joint), kg, ppm/K
        sd = std.get(nm)
        se = None if sd is None or not np.isfinite(sd) or not np.isfinite(tq) else float(f(sd))
        rows.append({"name": nm, "group": grp, "unit": unit, "nominal": float(f(nom)),
                     "calibrated": float(f(cval)), "difference": float(f(cval - nom)), "identified": nm in ident,
                     "std_error": se, "ci95_low": None if se is None else float(f(cval - tq * sd)),
                     "ci95_high": None if se is None else float(f(cval + tq * sd))})
    return rows


def residual_table(robot, q: np.ndarray, y: np.ndarray, residuals: np.ndarray, run=None,
                   conditions: Mapping[str, np.ndarray] | None = None) -> tuple[list[str], np.ndarray]:
    """Header and rows of ``residuals.csv``: inputs and residuals ready for ``robocal compensate fit``.

    Joint columns ``q1..qn`` are written in degrees (revolute) and mm (prismatic), the
    measured columns as read (pose orientations in degrees), then ``residual`` (distance) or
    ``residual_<column>`` per measured column (mm; degrees for a pose's rotation-vector residual),
    and ``run`` when known, then the per-sample ``conditions`` (e.g. ``payload_kg``,
    ``temperature``: inputs a learned compensator may use too).
    """
    n = robot.n_joints
    rev = np.asarray(robot.revolute)
    qout = np.where(rev, np.rad2deg(q), q)
    y2 = y[:, None] if y.ndim == 1 else y
    r2 = residuals[:, None] if residuals.ndim == 1 else residuals
    if y2.shape[1] == 6:  # pose: orientation in degrees at the border
        y2, r2 = y2.copy(), r2.copy()
        y2[:, 3:] = np.rad2deg(y2[:, 3:])
        r2[:, 3:] = np.rad2deg(r2[:, 3:])
    k = y2.shape[1]
    ycols = {1: ["L"], 3: ["x", "y", "z"], 6: ["x", "y", "z", "rx", "ry", "rz"]}.get(
        k, [f"{c}{m + 1}" for m in range(k // 3) for c in "xyz"])
    rcols = ["residual"] if k == 1 else [f"residual_{c}" for c in ycols]
    header = [f"q{i + 1}" for i in range(n)] + ycols + rcols
    cols = [qout, y2, r2]
    if run is not None:
        header.append("run")
        cols.append(np.asarray(run, dtype=float)[:, None] if np.issubdtype(np.asarray(run).dtype, np.number)
                    else np.asarray(run, dtype=object)[:, None])
    for name, v in (conditions or {}).items():
        header.append(name)
        cols.append(np.asarray(v, dtype=float).reshape(-1, 1))
    return header, np.column_stack(cols)


def read_conditions(data, *, payload_col: str | None = None, temperature_col: str | None = None,
                    columns: Mapping[str, str] | None = None, n: int | None = None) -> dict:
    """Per-sample payload (kg) and temperature columns of a measurement file.

    Parameters
    ----------
    data : str or Path
        The measurement table.
    payload_col, temperature_col : str, optional
        Column names (after ``columns`` mapping).
    n : int, optional
        Expected number of rows (the measurements read from the same file).

    Returns
    -------
    dict
        ``{"payload_kg": (M,), "temperature": (M,)}`` for the columns given.

    Raises
    ------
    DataError
        A missing column, non-numeric or NaN values (rows named), negative payloads.
    """
    from .physics import check_payload, check_temperature

    want = {k: c for k, c in (("payload_kg", payload_col), ("temperature", temperature_col)) if c}
    if not want:
        return {}
    df = read_table(data, columns=columns, required=list(want.values()), angle_columns=(), unit_check=False)
    out = {}
    for key, col in want.items():
        try:
            v = df[col].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"{data}: column {col!r} ({key}) must hold numbers; found non-numeric values.") from None
        chk = check_payload if key == "payload_kg" else check_temperature
        out[key] = chk(v, len(v), f"column {col!r} of {data}")
        if n is not None and len(v) != n:
            raise DataError(f"{data}: column {col!r} has {len(v)} values for {n} measurements; the file's rows "
                            "must match.")
    return out


def parse_columns(columns) -> dict:
    """``{"q1": "J1"}`` as it is, or ``"q1=J1 q2=J2 L=wire"`` (space- or ;-separated) parsed."""
    import re

    if columns is None or isinstance(columns, Mapping):
        return dict(columns or {})
    out = {}
    for part in filter(None, re.split(r"[;\s]+", str(columns))):
        if "=" not in part:
            raise DataError(f"columns: {part!r} is not CANONICAL=FILE_COLUMN; write e.g. 'q1=J1 q2=J2 L=wire'.")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _parse_bounds(bounds):
    if bounds is None or bounds == "" or bounds == "box" or isinstance(bounds, tuple):
        return None if bounds == "" else bounds
    try:
        mm, deg = (float(v) for v in str(bounds).split(","))
    except ValueError:
        raise DataError(f"bounds (--bounds) {bounds!r}: write 'box' or 'MM,DEG' DH half-widths (e.g. 5,2), or leave it "
                        "empty for unbounded LM.") from None
    return (mm, deg)


#: ``--priors`` words: a scale of robocal.calibrate.problem.DEFAULT_PRIORS, or False (none)
PRIOR_WORDS = {"tolerance": 0.1, "weak": 1.0, "very-weak": 10.0, "none": False}


def parse_priors(value):
    """``--priors`` as the calibrator's ``priors``: a word of :data:`PRIOR_WORDS` or a positive scale."""
    if isinstance(value, (bool, int, float, dict)) and not isinstance(value, str):
        return value
    v = str(value).strip().lower()
    if v in PRIOR_WORDS:
        return PRIOR_WORDS[v]
    try:
        k = float(v)
    except ValueError:
        k = float("nan")
    if not (np.isfinite(k) and k > 0):
        raise DataError(f"--priors {value!r}: give one of {', '.join(PRIOR_WORDS)} (tolerance: 1 mm / 0.25 deg, "
                        "weak: 10 mm / 2.5 deg, the default) or a positive scale of the weak priors (e.g. 0.5).")
    return k


def _parse_rotation_weight(w):
    """``"auto"`` (chosen from the data) or a positive number of mm per rad (issue 25)."""
    if w is None or (isinstance(w, str) and w.strip().lower() == "auto"):
        return "auto"
    try:
        v = float(w)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise DataError(f"rotation_weight (--rotation-weight) must be 'auto' (chosen from the data) or a positive "
                        f"number of mm per rad (e.g. 100), got {w!r}.")
    return v


def calibration_options(*, robot: str = "abb_irb120", measurement: str = "distance", method: str = "lm",
                        columns=None, angle_unit: str = "deg", split: str = "random", session_offsets: bool = False,
                        run_from=None, seed: int = 0, bounds=None, pop_size: int = 50, max_iter: int = 50,
                        relinearize: int | None = None, unit_check: bool = True, base_link: str | None = None,
                        tip_link: str | None = None, markers: int = 3, rotation_weight="auto",
                        parameterization: str = "auto", register_first: int | None = None, cable_gain: bool = False,
                        compliance: bool = False, payload_col: str | None = None, payload_kg: float | None = None,
                        payload_com=None, backlash: bool = False, thermal: bool = False,
                        temperature_col: str | None = None, reference_temperature: float = 20.0,
                        stages: str | None = None, priors=None, orientation: str = "rpy",
                        orientation_unit: str | None = None, length_unit: str = "mm",
                        plane_col: str | None = None) -> dict:
    """Keywords of :func:`run_calibration` from the options of ``robocal calibrate`` or a fleet manifest row.

    The one place both are turned into calibration settings (same defaults, same checks). Options come as a
    user writes them: ``bounds`` ``"box"``, ``"MM,DEG"`` (e.g. ``"5,2"``) or None; ``columns`` a mapping or
    ``"q1=J1 q2=J2 L=wire"``; ``run_from`` ``"q3,q4"`` or a list; ``payload_com`` ``"X,Y,Z"`` (mm, tool frame)
    or three numbers. Physics options are passed on only when set, so the calibrator's defaults stay.

    Raises
    ------
    DataError
        A malformed option, or one that needs another (``backlash`` and the payload options need
        ``compliance``; ``compliance`` needs ``payload_col`` or ``payload_kg``; ``temperature_col`` needs
        ``thermal``), naming the option and its CLI flag.
    """
    if isinstance(run_from, str):
        run_from = [c.strip() for c in run_from.split(",") if c.strip()] or None
    kw = dict(robot=robot, measurement=measurement, method=method, columns=parse_columns(columns),
              angle_unit=angle_unit, split=split, session_offsets=bool(session_offsets), run_from=run_from,
              seed=int(seed), bounds=_parse_bounds(bounds), pop_size=int(pop_size), max_iter=int(max_iter),
              relinearize=relinearize, unit_check=bool(unit_check), base_link=base_link, tip_link=tip_link,
              n_markers=int(markers), rotation_weight=_parse_rotation_weight(rotation_weight), parameterization=parameterization,
              register_first=register_first)
    if measurement == "pose" or orientation not in (None, "", "rpy") or orientation_unit is not None:
        from ..data.orientation import parse_orientation

        kw["orientation"] = parse_orientation(orientation or "rpy")
        if orientation_unit is not None:
            kw["orientation_unit"] = orientation_unit
    if length_unit not in (None, "", "mm"):
        if length_unit != "m":
            raise DataError(f"length_unit (--length-unit) must be 'mm' or 'm', got {length_unit!r}.")
        kw["length_unit"] = "m"
    if plane_col not in (None, "") and measurement != "plane":
        raise DataError(f"plane_col (--plane-col) names the plane label of each contact: it needs --measurement "
                        f"plane, got --measurement {measurement}.")
    if measurement == "plane":
        kw["plane_col"] = str(plane_col or "plane")
    if stages not in (None, "", "auto"):
        kw["stages"] = str(stages)
    if priors not in (None, ""):
        kw["priors"] = parse_priors(priors)
    if cable_gain:
        kw["cable_gain"] = True
    if backlash and not compliance:
        raise DataError("backlash (--backlash) needs compliance (--compliance): the same masses and payload give the "
                        "torques it settles by.")
    if (payload_col or payload_kg is not None or payload_com) and not compliance:
        raise DataError("payload_col / payload_kg / payload_com (--payload-col / --payload-kg / --payload-com) need "
                        "compliance (--compliance): a payload only matters to a compliance model.")
    if temperature_col and not thermal:
        raise DataError("temperature_col (--temperature-col) needs thermal (--thermal).")
    if backlash:
        kw["backlash"] = True
    if compliance:
        kw["compliance"] = True
        if payload_col:
            kw["payload_col"] = payload_col
        if payload_kg is not None:
            if not (np.isfinite(float(payload_kg)) and float(payload_kg) >= 0):
                raise DataError(f"payload_kg (--payload-kg) must be a finite mass >= 0 kg, got {payload_kg!r}.")
            kw["payload_kg"] = float(payload_kg)
        if payload_com is not None and payload_com != "":
            try:
                com = [float(v) for v in (payload_com.split(",") if isinstance(payload_com, str) else payload_com)]
                if len(com) != 3:
                    raise ValueError
            except (TypeError, ValueError):
                raise DataError(f"payload_com (--payload-com) expects 'X,Y,Z' in mm in the tool frame (e.g. 0,0,80), "
                                f"got {payload_com!r}.") from None
            kw["payload_com"] = com
        if not payload_col and payload_kg is None:
            raise DataError("compliance (--compliance) needs the payload: payload_col (--payload-col COLUMN, kg per "
                            "sample) or payload_kg (--payload-kg KG; 0 for none).")
    if thermal:
        kw["thermal"] = True
        kw["reference_temperature"] = float(reference_temperature)
        if temperature_col:
            kw["temperature_col"] = temperature_col
    return kw


def run_calibration(data, *, robot: str = "abb_irb120", measurement: str = "distance", method: str = "lm",
                    out="results/calibrate", columns=None, angle_unit: str = "deg", split: str = "random",
                    session_offsets: bool = False, run_from: Sequence[str] | None = None, seed: int = 0,
                    progress: bool = False, unit_check: bool = True, base_link: str | None = None,
                    tip_link: str | None = None, register_first: int | None = None, bootstrap: int = 0,
                    bootstrap_runs: bool = False, payload_col: str | None = None,
                    temperature_col: str | None = None, orientation: str = "rpy",
                    orientation_unit: str | None = None, length_unit: str = "mm", plane_col: str = "plane",
                    **calibrator_kw) -> dict:
    """Calibrate ``robot`` from a measurement file and write the results.

    ``measurement="plane"`` (plane contact, no tracker): the file holds the joints and the plane label of each
    contact in ``plane_col`` (:func:`read_plane_contacts`); the calibrator gets
    :meth:`robocal.measure.PlaneMeasurement.from_samples` and, unless ``identify`` is given, every joint
    parameter but the length scale contact cannot see (:meth:`~robocal.measure.PlaneMeasurement.geometry_names`).
    Its held-out split is random (a split grouped by plane would hold out whole planes) and its stages are the
    geometry alone.

    ``orientation`` (pose files: ``rpy``, ``quaternion``, ``rotvec``, ``euler:SEQ``), ``orientation_unit``
    (default ``angle_unit``) and ``length_unit`` (``mm`` or ``m``) say how the file holds poses and lengths;
    they are converted once, at the border (:func:`read_measurements`).

    The held-out figures come from calibrations fitted without the test
    samples (random 80/20, or grouped 5-fold by the ``run`` column, the mean
    over folds as in ``robocal demo``); the saved calibration is then fitted
    on all samples. "nominal" is :meth:`GeometricCalibrator.predict_nominal`:
    the nominal geometry with only the measurement setup fitted.

    ``register_first=K`` (grouped split only) evaluates the "new session"
    protocol: every held-out run is re-registered from its first K samples
    (:meth:`GeometricCalibrator.register`: the cable offset, or the instrument
    frame) and only its remaining samples are scored, for the nominal reference
    and the calibration alike (:func:`robocal.calibrate.new_session_residuals`).

    Physics: with ``compliance=True`` (and/or ``thermal=True``) the joint
    compliances (and the expansion coefficient) are identified with the
    geometry; the payload per sample comes from ``payload_col`` (kg) or a fixed
    ``payload_kg``, the temperature from ``temperature_col``
    (:mod:`robocal.calibrate.physics`); both are also written to
    ``residuals.csv`` as inputs for ``robocal compensate fit``.

    Uncertainty: the final calibration's linearised parameter covariance
    (:mod:`robocal.calibrate.uncertainty`) gives every identified parameter a
    standard error and a 95 % interval, in ``parameters.csv`` (columns
    ``std_error, ci95_low, ci95_high``, mm / deg) and in ``results.json``
    (``"uncertainty"``: standard errors, intervals, degrees of freedom, residual
    std, and the fixed and merged parameters that have none; ``"parameters"``:
    the rows of ``parameters.csv``). ``bootstrap=N`` adds N bootstrap refits
    (:meth:`GeometricCalibrator.bootstrap`; over whole runs with
    ``bootstrap_runs=True``, which needs the ``run`` column) under
    ``"uncertainty"``/``"bootstrap"``.

    Files written to ``out`` (checked for writability before any work):
    ``calibration.json`` (load with :func:`load_calibration`), ``dh_calibrated.csv``
    (DH rows, mm / deg; DH models only, not the general chain), ``parameters.csv`` (every parameter incl. base, tool and
    measurement setup: nominal, calibrated, difference, unit, standard error and 95 %
    interval), ``residuals.csv``
    (joint values in degrees, measurements and residuals of the final calibration,
    ready for ``robocal compensate fit``), ``held_out.csv`` (random or grouped split: every fold's
    scored test points, with ``register_first`` those after each run's first K, with the residuals of
    that fold's calibration and of its nominal reference, and the fold; the held-out table's rows),
    ``point_errors.png`` and
    ``results.json``.

    Pose measurements: every stage of ``held_out`` also holds ``orientation_deg``
    (:func:`robocal.report.orientation_fold_stats`: ``rmse``, ``max``, ``mean``, ``std`` of the
    rotation angle of each point's residual rotation ``R_measured R_predicted^T`` and ``per_axis``
    ``rx, ry, rz`` RMSE of its rotation vector, degrees), the ``table`` rows ``orientation_rmse_deg``
    and ``orientation_max_deg``, and ISO 9283 (repeated poses) the orientation accuracy ``AP_a``,
    ``AP_b``, ``AP_c``. Orientation residuals (``residuals.csv``, ``held_out.csv``) are rotation
    vectors in degrees, each component within +-180.

    ``progress``: progress bars of the folds (and the optimizer's iterations, population methods)
    on a terminal (:mod:`robocal.report.progress`).

    Returns
    -------
    dict
        ``results.json`` content, with a ``table`` of before/after rows and ``files``.
    """
    from .. import robots
    from .geometric import GeometricCalibrator

    rb = robots.get(robot, base_link=base_link, tip_link=tip_link)
    _require_serial(rb, str(robot))
    out = Path(out)
    check_writable_dir(out)
    q, y, run = read_measurements(data, rb, measurement, columns=columns, angle_unit=angle_unit,
                                  need_run=(split == "grouped" or session_offsets), run_from=run_from,
                                  unit_check=unit_check, n_markers=calibrator_kw.get("n_markers", 3),
                                  orientation=orientation, orientation_unit=orientation_unit, length_unit=length_unit,
                                  plane_col=plane_col)
    cond = read_conditions(data, payload_col=payload_col, temperature_col=temperature_col, columns=columns,
                           n=len(q))
    if cond and not (calibrator_kw.get("compliance") or calibrator_kw.get("thermal") or calibrator_kw.get("backlash")):
        what = " and ".join(f"--{k.replace('_kg', '')}-col" for k in cond)
        raise DataError(f"{what} given but no physics asked for: add compliance=True (--compliance) for a payload "
                        "column, thermal=True (--thermal) for a temperature column, or drop the column option.")
    if calibrator_kw.get("thermal") and "temperature" not in cond:
        raise DataError("thermal=True (--thermal) needs a temperature per sample: name its column with "
                        "temperature_col (--temperature-col).")

    if cond and register_first is not None:
        raise DataError("register_first with payload or temperature columns is not supported yet; score the "
                        "physics model without --register-first.")

    def at(idx):
        return {k: v[idx] for k, v in cond.items()}

    t0 = time.perf_counter()
    kw = dict(measurement=measurement, method=method, session_offsets=session_offsets, seed=seed,
              progress=progress, **calibrator_kw)
    if measurement == "plane":  # the plane labels are the groups; the planes start from the nominal tool points
        from ..measure import PlaneMeasurement

        if split == "grouped" or register_first is not None or calibrator_kw.get("stages") is not None:
            raise DataError("--measurement plane: the plane labels are the groups, so a split grouped by them "
                            "(--split grouped, --register-first) would hold out whole planes, and --stages is not "
                            "available; use --split random or none.")
        kw["measurement"] = PlaneMeasurement.from_samples(rb, q, run, y)
        kw.setdefault("identify", PlaneMeasurement.geometry_names(rb))
    if register_first is not None:
        if split != "grouped":
            raise DataError(f"register_first={register_first} re-registers each held-out run: it needs split='grouped' "
                            f"(--split grouped), got split={split!r}.")
        if isinstance(register_first, bool) or not isinstance(register_first, (int, np.integer)) or register_first < 1:
            raise DataError(f"register_first must be a positive integer (samples per held-out run), got {register_first!r}.")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, (int, np.integer)) or bootstrap < 0 or bootstrap == 1:
        raise DataError(f"bootstrap must be 0 (none) or a number of resamples >= 2 (100 or more for intervals), "
                        f"got {bootstrap!r}.")
    if bootstrap_runs and run is None:
        raise DataError("bootstrap_runs=True resamples whole measurement runs: the data need a 'run' column (or "
                        "run_from); add one or bootstrap over samples.")
    # ---- the stages: chosen by cross-validation on the samples unless the options fix them
    stages = calibrator_kw.pop("stages", None)
    kw.pop("stages", None)
    fixed_physics = any(calibrator_kw.get(k) for k in ("compliance", "thermal", "backlash"))
    auto = stages is None and method == "lm" and not fixed_physics and not cond and measurement != "plane"
    selection = staged = None
    learned_kind = None
    if auto or stages is not None:
        from .selection import select_calibration

        with progress_bar("choosing the stages by cross-validation", total=None, enabled=progress) as sbar:
            staged = select_calibration(
                rb, q, y, run, stages=stages, seed=seed, learned=register_first is None,
                progress=lambda text: sbar.update(description=f"cross-validating: {text}"),
                **{k: v for k, v in kw.items() if k not in ("seed", "progress")}, **cond)
        selection = staged.selection
        kw.update(selection["calibrator"])
        learned_kind = staged.learned_kind
    folds = _folds(split, len(q), run, seed)
    before, after, tested = [], [], []
    # pose only: each fold's measured orientations and those the nominal reference and the calibration predict
    orient: dict[str, list] = {"measured": [], "nominal": [], "calibrated": []}
    n_f = len(folds)
    with progress_bar(f"calibrating {getattr(rb, 'name', robot)}", total=n_f + 1, enabled=progress) as bar:
        for k, (tr, te) in enumerate(folds):
            bar.update(description=f"calibrating: fold {k + 1} of {n_f}" if split != "none" else "calibrating")
            tested.append(np.asarray(te))
            g = GeometricCalibrator(rb, **kw).fit(q[tr], y[tr], groups=None if run is None else run[tr], **at(tr))
            grp = None if run is None else run[te]
            meas = g.measurement_
            if register_first is not None:
                from .geometric import new_session_residuals

                r, scored, b = new_session_residuals(g, q[te], y[te], grp, first=int(register_first), reference=True)
                tested[-1] = np.asarray(te)[np.asarray(scored, int)]  # the scored samples (after each run's first K)
                ys = y[tested[-1]]
                b = meas.difference(ys, ys - b)  # measured minus predicted as the measurement defines it (poses:
                before.append(b)                 # the residual rotation, never a raw angle difference)
                after.append(r)
                if measurement == "pose":
                    orient["measured"].append(ys)
                    orient["nominal"].append(_predicted_rotations(ys, b))
                    orient["calibrated"].append(_predicted_rotations(ys, r))
                bar.advance()
                continue
            pred_b = g.predict_nominal(q[te], grp)
            before.append(meas.difference(y[te], pred_b))
            r_te = g.residuals(q[te], y[te], grp, **at(te))
            if learned_kind is not None:  # the chosen learned stage, fitted on this fold's training residuals
                from .selection import learned_stage

                lm = learned_stage(learned_kind, g, seed).fit(q[tr], g.residuals(q[tr], y[tr], None if run is None
                                                                                 else run[tr], **at(tr)))
                r_te = r_te - np.asarray(lm.predict(q[te]), float).reshape(r_te.shape)
            after.append(r_te)
            if measurement == "pose":
                orient["measured"].append(y[te])
                orient["nominal"].append(pred_b)
                orient["calibrated"].append(g.predict(q[te], grp, **at(te)))
            bar.advance()
        if n_f > 1 or split != "none":
            bar.update(description=f"calibrating: final fit on all {len(q)} samples")
        final = staged.geometric if staged is not None else GeometricCalibrator(rb, **kw).fit(q, y, groups=run, **cond)
        bar.advance()
    split_desc = {"random": "random 80/20 (held out)", "grouped": f"grouped {n_f}-fold by run (held out, mean over folds)",
                  "none": "none: in-sample (optimistic)"}[split]
    if register_first is not None:
        split_desc = (f"grouped {n_f}-fold by run, each held-out run re-registered from its first {register_first} "
                      "samples, the rest scored (mean over folds)")
    stats_b, stats_a = _fold_stats(before), _fold_stats(after)
    keys = ("rmse", "std", "max", "mean")
    extra = [] if staged is None else [st for st in staged.stages if st != "geometric"]
    label = f"calibrated ({' + '.join([method, *extra])})"
    table = [{"stage": "nominal", **{k: stats_b[k] for k in keys}},
             {"stage": label, **{k: stats_a[k] for k in keys}}]
    if measurement == "pose":  # orientation accuracy (deg) beside the position figures (mm)
        for st, row, stage in ((stats_b, table[0], "nominal"), (stats_a, table[1], "calibrated")):
            st["orientation_deg"] = orientation_fold_stats(orient["measured"], orient[stage])
            row.update({"orientation_rmse_deg": st["orientation_deg"]["rmse"],
                        "orientation_max_deg": st["orientation_deg"]["max"]})
    res_final = final.residuals(q, y, run, **cond)  # the geometric stage's: what `compensate fit` learns from
    has_dh = hasattr(final.robot_nominal_, "dh")
    prow = parameter_rows(final)
    unc = final.uncertainty_
    uncertainty = {
        "method": "linearised covariance s^2 (J^T J)^-1 of the identified parameters at the solution, "
                  "s^2 = RSS / (m - p); intervals calibrated +- t std (Student t, m - p degrees of freedom)",
        "level": 0.95, "quantile": unc.quantile(0.95), "dof": unc.dof, "n_equations": unc.n_equations,
        "n_identified": len(unc.names), "rank": unc.rank,
        "residual_std": float(np.sqrt(unc.residual_variance)) if np.isfinite(unc.residual_variance) else None,
        "units": "mm and deg as in parameters.csv (gain_error: 1)",
        "std_errors": {r["name"]: r["std_error"] for r in prow if r["std_error"] is not None},
        "ci95": {r["name"]: [r["ci95_low"], r["ci95_high"]] for r in prow if r["std_error"] is not None},
        "excluded": {"fixed": list(final.fixed_), "merged": {k: list(v) for k, v in final.merged_.items()},
                     "note": "parameters fixed (or merged into others) by the identifiability test have no "
                             "uncertainty of their own: their std_error is empty"},
    }
    if bootstrap:
        b = final.bootstrap(q, y, run, n=int(bootstrap), seed=seed, runs=run if bootstrap_runs else None)
        unit = {r["name"]: r["unit"] for r in prow}
        conv = [np.rad2deg if unit[nm] == "deg" else float for nm in b["names"]]
        uncertainty["bootstrap"] = {
            "n": b["n"], "n_valid": b["n_valid"], "over": "runs" if bootstrap_runs else "samples", "seed": seed,
            "std_errors": {nm: float(f(v)) for nm, f, v in zip(b["names"], conv, b["std"]) if np.isfinite(v)},
            "ci95": {nm: [float(f(lo)), float(f(hi))] for nm, f, (lo, hi) in zip(b["names"], conv, b["interval"])
                     if np.isfinite(lo) and np.isfinite(hi)},
            "interval": "percentile"}
    files = {
        "calibration": out / "calibration.json",
        **({"dh_table": out / "dh_calibrated.csv"} if has_dh else {}),
        "parameters": out / "parameters.csv",
        "residuals": out / "residuals.csv",
        **({"held_out": out / "held_out.csv"} if split != "none" else {}),
        **({"stages": out / "stages.json"} if staged is not None else {}),
        **({"learned_stage": out / "learned_stage.pt"} if learned_kind is not None else {}),
        "figure": out / "point_errors.png",
        "results": out / "results.json",
    }
    results = {
        "robocal_version": __version__, "numerics": numerics(), "seed": seed, "split": split_desc, "data": str(data),
        "config": {"robot": str(robot), "base_link": base_link, "tip_link": tip_link, "measurement": measurement, "method": method, "angle_unit": angle_unit,
                   "session_offsets": session_offsets, "run_from": list(run_from or []), "columns": dict(columns or {}),
                   "unit_check": unit_check, "register_first": register_first, "bootstrap": int(bootstrap),
                   "bootstrap_runs": bool(bootstrap_runs), "payload_col": payload_col,
                   "temperature_col": temperature_col, "orientation": orientation,
                   "orientation_unit": orientation_unit or angle_unit, "length_unit": length_unit,
                   **({"plane_col": plane_col, "identify": list(kw["identify"])} if measurement == "plane" else {}),
                   **{k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in calibrator_kw.items()},
                   "parameterization": "dh" if has_dh else "chain"},
        **({"rotation_weight": (selection or {}).get("rotation_weight") or {
                                "mm_per_rad": float(final._rotation_weight_value()),
                                "chosen": "from the data (w = sigma_pos / sigma_rot, iteratively reweighted)"
                                if hasattr(final, "rotation_weight_history_") else "given",
                                "iterations": list(getattr(final, "rotation_weight_history_", []))}}
           if measurement == "pose" else {}),
        "n_samples": int(len(q)), "held_out": {"nominal": stats_b, "calibrated": stats_a},
        "nominal_definition": "nominal geometry with only the measurement setup (instrument frame and tool offset, "
                              "or the draw-wire fixed point) fitted on the training samples",
        "identified": final.identified_, "fixed": final.fixed_, "condition_number": final.condition_number_,
        "implausible": list(getattr(final, "implausible_", [])),
        "errors": final.errors_, "extras": final.extras_, "train_rmse_all_samples_mm": final.train_rmse_,
        "physics": {"parameters": final.physical_, "units": "compliance urad/(N m) (prismatic um/N), mass kg, "
                    "thermal ppm/K", "fixed": [f for f in final.fixed_ if f.startswith(("compliance_", "mass_",
                                                                                        "thermal_"))]}
                   if final.has_physics else None,
        "uncertainty": uncertainty, "parameters": prow,
        "stages": ["geometric"] if staged is None else list(staged.stages),
        "selection": selection,
        "time_s": time.perf_counter() - t0, "table": table,
        "files": {k: str(v) for k, v in files.items()},
    }
    iso = _iso9283_of(data, columns, final, q, y, measurement, cond)
    if iso is not None:
        results["iso9283"] = iso
    if staged is not None:  # calibration.json, learned_stage.pt and stages.json: load_calibration(out) reads them
        staged.save(out)
    else:
        final.save(files["calibration"])
    if has_dh:
        rows = final.dh_table()
        _write_csv(files["dh_table"], list(rows[0]), [list(r.values()) for r in rows])
    _write_csv(files["parameters"], list(prow[0]), [list(r.values()) for r in prow])
    header, table_rows = residual_table(rb, q, y, res_final, run, cond)
    _write_csv(files["residuals"], header, table_rows)
    if "held_out" in files:  # every fold's test points: what its calibration left, and the nominal reference
        _write_held_out(files["held_out"], rb, q, y, run, tested, before, after)
    fold_note = "" if n_f == 1 else f", all {n_f} folds' test points"
    plot_point_errors({"nominal": _point_errors(np.concatenate(before)), "calibrated": _point_errors(np.concatenate(after))},
                      files["figure"], title=f"{getattr(rb, 'name', robot)}: "
                      + ("in-sample errors (no split)" if split == "none" else
                         f"held-out errors ({split_desc.split(' (')[0]}{fold_note})"),
                      legend_rmse={"nominal": stats_b["rmse"], "calibrated": stats_a["rmse"]},
                      legend_label="RMSE" if n_f == 1 else f"RMSE, mean of {n_f} folds")
    write_json_atomic(files["results"], results)
    return results


def _write_held_out(path, robot, q, y, run, tested, before, after) -> Path:
    """``held_out.csv``: each fold's test points with the residuals of that fold's calibration (``residual*``)
    and of its nominal reference (``nominal_residual*``), and the ``fold`` (from 0), as residuals.csv lays
    them out; the held-out table's numbers are statistics of these rows."""
    idx = np.concatenate(tested)
    run_t = None if run is None else np.asarray(run)[idx]
    header, rows = residual_table(robot, q[idx], y[idx], np.concatenate(after), run_t)
    _, rows_b = residual_table(robot, q[idx], y[idx], np.concatenate(before), run_t)  # same units (pose: deg)
    rcols = [j for j, c in enumerate(header) if c == "residual" or c.startswith("residual_")]
    fold = np.concatenate([np.full(len(t), i) for i, t in enumerate(tested)]).astype(float)
    return _write_csv(path, [*header, *(f"nominal_{header[j]}" for j in rcols), "fold"],
                      np.column_stack([rows, rows_b[:, rcols], fold[:, None]]))


def _iso9283_of(data, columns, cal, q, y, measurement: str, cond=None) -> dict | None:
    """ISO 9283 pose accuracy and repeatability when the file has repeats (a ``pose`` column), else None.

    The attained positions are the measured ones; the commanded position of each pose is where the
    nominal model ("before") and the calibrated model ("after") put it. Repeatability (RP) is the
    robot's and the same in both; accuracy (AP) is what commanding the robot with each model gives.
    In-sample: the calibration was fitted on these samples.
    """
    if measurement not in ("position", "base_position", "pose"):
        return None
    df = read_table(data, columns=columns, required=[], angle_columns=(), unit_check=False)
    if "pose" not in df.columns:
        return None
    from ..report.iso9283 import iso9283

    import pandas as pd

    lab = df["pose"]
    counts = lab.map(lab.value_counts())
    keep = (pd.notna(lab) & (lab.astype(str).str.strip() != "") & (counts >= 2)).to_numpy()
    if not keep.any():
        return None  # no pose is repeated: nothing to compute (rows measured once may leave 'pose' empty)
    labels = lab.astype(str).to_numpy()[keep]
    ncol = 6 if measurement == "pose" else 3  # a pose measurement adds the orientation figures AP_a, AP_b, AP_c, RP_a ...
    attained = np.asarray(y, float)[keep, :ncol]
    before = np.asarray(cal.predict_nominal(q[keep]), float)[:, :ncol]
    after = np.asarray(cal.predict(q[keep], **{k: v[keep] for k, v in (cond or {}).items()}), float)[:, :ncol]
    return {"definition": "ISO 9283 AP / RP per commanded pose (file column 'pose'); attained = measured, commanded = "
                          "the nominal model's (before) and the calibrated model's (after) position of the pose"
                          + (" and its orientation (angles a, b, c = rx, ry, rz, deg)" if ncol == 6 else "") + ", "
                          "in-sample; rows whose pose is measured once are left out", "before": iso9283(before, attained, labels, distance_pairs="none"),
            "after": iso9283(after, attained, labels, distance_pairs="none")}


# ---------------------------------------------------------------------- compensate fit / predict / correct
_MODEL_FILE = "compensator.pt"


def _angle_cols(cols: Sequence[str]) -> list[str]:
    from ..data.readers import JOINT_COLUMN

    return [c for c in cols if JOINT_COLUMN.match(c)]


def _default_targets(path, columns) -> list[str]:
    """``residual`` if the table has it, else ``residual_x, residual_y, residual_z`` (as ``residuals.csv``)."""
    df = read_table(path, columns=columns, angle_columns=(), unit_check=False)
    if "residual" in df.columns:
        return ["residual"]
    xyz = ["residual_x", "residual_y", "residual_z"]
    if all(c in df.columns for c in xyz):
        return xyz
    raise DataError(f"{path}: no residual column found (expected 'residual' or 'residual_x, residual_y, residual_z', "
                    f"as `robocal calibrate` writes in residuals.csv); the file has {list(df.columns)}. "
                    "Name the residual columns with --targets (or map them with --col residual=NAME).")


def fit_compensator(data, *, inputs: Sequence[str], targets: Sequence[str] | None = None, model: str = "gnn",
                    angle_unit: str = "deg", epochs: int = 500, seed: int = 0, out="results/compensator",
                    columns: Mapping[str, str] | None = None, unit_check: bool = True, cv_folds: int = 5,
                    progress: bool = False, **compensator_kw) -> dict:
    """Fit an :class:`ErrorCompensator` on a table of inputs and residuals and save it.

    The figure to judge it by is cross-validated (:func:`robocal.calibrate.compensate.cross_validate_compensator`:
    ``cv_folds``-fold, shuffled, seeded by ``seed``): ``cv`` and ``cv_rmse`` in the result. ``train_rmse`` is
    in-sample, the error on the samples the model was fitted on; a model that can interpolate them (the
    GP, a large network) drives it to ~0 even on pure noise.

    Parameters
    ----------
    data : str or Path
        Table with the ``inputs`` columns (joint angles ``q1..qn`` in ``angle_unit``;
        other inputs as they are) and the ``targets`` residual columns (mm), e.g.
        the ``residuals.csv`` that ``robocal calibrate`` writes.
    targets : sequence of str, optional
        Residual columns; default ``residual`` or ``residual_x, residual_y, residual_z``.
    columns : mapping, optional
        Canonical name -> file column, as in :func:`robocal.data.read_table`.
    out : str or Path
        Folder; receives ``compensator.pt`` and ``fit.json`` (checked before training).
    cv_folds : int
        Cross-validation folds (>= 2; 0: none, then the result has no held-out figure and says so).
    progress : bool
        Progress bars (epochs, tuning, folds) on a terminal (:mod:`robocal.report.progress`).

    Returns
    -------
    dict
        ``{"cv", "cv_rmse", "train_rmse", "train_rmse_note", "n_samples", "inputs", "targets", "model",
        "files", ...}`` (mm).
    """
    from .compensate import ErrorCompensator, cross_validate_compensator

    if isinstance(cv_folds, bool) or not isinstance(cv_folds, (int, np.integer)) or cv_folds < 0 or cv_folds == 1:
        raise DataError(f"cv_folds (--cv-folds) must be 0 (no cross-validation) or a number of folds >= 2, got "
                        f"{cv_folds!r}.")

    out = Path(out)
    check_writable_dir(out)
    inputs = [c.strip() for c in inputs]
    targets = _default_targets(data, columns) if targets is None else [c.strip() for c in targets]
    df = read_table(data, columns=columns, required=[*inputs, *targets], angle_columns=_angle_cols(inputs),
                    angle_unit=angle_unit, unit_check=unit_check)
    X = df[inputs].to_numpy(dtype=float)
    Y = df[targets].to_numpy(dtype=float)
    Y = Y[:, 0] if Y.shape[1] == 1 else Y
    t0 = time.perf_counter()
    kw = dict(model=model, seed=seed, **compensator_kw)
    if model != "gp":
        kw["epochs"] = epochs
    est = ErrorCompensator(**kw, progress=bool(progress)).fit(X, Y)
    resid = Y - est.predict(X)
    fit_s = time.perf_counter() - t0
    cv = None
    if cv_folds:
        t1 = time.perf_counter()
        cv = cross_validate_compensator(est, X, Y, n_splits=min(int(cv_folds), len(X)), seed=seed, progress=progress,
                                        out_of_fold=True)
        cv["time_s"] = time.perf_counter() - t1
        oof = cv.pop("out_of_fold")
    files = {"model": out / _MODEL_FILE, "fit": out / "fit.json"}
    if cv is not None:  # each sample's measured residual and its fold model's prediction: the report's figures
        files["cv_predictions"] = out / "cv_predictions.csv"
        P = np.asarray(oof["predicted"], dtype=float).reshape(len(X), -1)
        Ym = np.asarray(Y, dtype=float).reshape(len(X), -1)
        _write_csv(files["cv_predictions"], ["row", "fold", *targets, *[f"{t}_pred" for t in targets]],
                   [[i, int(oof["fold"][i]), *map(_fmt, Ym[i]), *map(_fmt, P[i])] for i in range(len(X))])
    info = {
        "robocal_version": __version__, "numerics": numerics(), "model": model, "inputs": inputs, "targets": targets,
        "angle_unit_in_file": angle_unit, "columns": dict(columns or {}), "n_samples": int(len(X)), "seed": seed,
        "cv_rmse": None if cv is None else cv["rmse"], "cv": cv,
        "train_rmse": error_stats(resid)["rmse"],
        "train_rmse_note": "training (in-sample) RMSE, mm: the error on the samples the model was fitted on; a model "
                           "that can interpolate them (the GP, a large network) drives it to ~0 even on noise. Judge "
                           "the model by cv_rmse" + ("" if cv is not None else " (not computed: cv_folds=0)") + ".",
        "time_s": fit_s,
        "config": {k: v for k, v in kw.items() if k != "tune_executor"},
        **({"tune_executor": kw["tune_executor"].describe()} if kw.get("tune_executor") is not None
           and hasattr(kw["tune_executor"], "describe") else {}),
        "files": {k: str(v) for k, v in files.items()},
    }
    est.save(files["model"])
    write_json_atomic(files["fit"], info)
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


def _fmt(v):
    """CSV cell: floats with 12 significant digits (no 30.799999999999997 from a degree round trip)."""
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.12g}"
    return v


def _write_csv(path, header: list[str], rows) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    for row in (rows.tolist() if isinstance(rows, np.ndarray) else rows):
        w.writerow([_fmt(v) for v in row])
    return write_text_atomic(Path(path), buf.getvalue())


def predict_compensator(model_dir, data, *, out="results/predicted.csv", angle_unit: str = "deg",
                        columns: Mapping[str, str] | None = None, unit_check: bool = True) -> Path:
    """Predict residuals for new inputs with a saved compensator; write inputs and predictions as CSV.

    The output has the input columns as read (joint angles in ``angle_unit``) followed by one
    ``<target>_pred`` column per residual the model predicts (mm).
    """
    check_writable_file(out)
    est, info = _load_fitted(model_dir)
    inputs = info["inputs"]
    df = read_table(data, columns=columns, required=inputs, angle_columns=_angle_cols(inputs), angle_unit=angle_unit,
                    unit_check=unit_check)
    X = df[inputs].to_numpy(dtype=float)
    pred = np.asarray(est.predict(X))
    pred = pred[:, None] if pred.ndim == 1 else pred
    shown = X.copy()
    ang = [i for i, c in enumerate(inputs) if c in _angle_cols(inputs)]
    if angle_unit == "deg" and ang:
        shown[:, ang] = np.rad2deg(shown[:, ang])
    return _write_csv(out, [*inputs, *(f"{t}_pred" for t in info["targets"])], np.column_stack([shown, pred]))


def correct_commands(model_dir, targets, *, robot: str = "abb_irb120", calibration=None, out="results/corrected.csv",
                     angle_unit: str = "deg", tol: float = 1e-3, columns: Mapping[str, str] | None = None,
                     unit_check: bool = True, payload_kg: float | None = None) -> dict:
    """Corrected joint commands for target configurations (compensator of position errors from q).

    Each target row holds the nominal command ``q1..qn``; its target tool
    position is where the (calibrated) model puts it. The command is
    iterated until the model's position plus the predicted error lands on
    the target (:meth:`ErrorCompensator.compensate`). Output columns are the
    corrected commands in ``angle_unit`` and the model-predicted landing error (mm): what the
    compensator and the robot model expect, not a measured error.

    Parameters
    ----------
    calibration : str or Path, optional
        A ``calibration.json`` from ``robocal calibrate``, or its folder; its
        calibrated robot is the model (default: the nominal catalog robot). A
        learned stage the folder keeps is not applied here: the compensator
        (fitted on the folder's ``residuals.csv``, the geometric stage's
        residuals) learns what the geometry left.
    payload_kg : float, optional
        Payload of the motion, kg, for a calibration with joint compliance
        (its deflection is then inside the correction); default the
        calibration's fixed payload.
    """
    from .. import robots

    check_writable_file(out)
    est, info = _load_fitted(model_dir)
    if len(info["targets"]) != 3:
        raise DataError(f"{model_dir}: correction needs a compensator of position errors (3 target columns), "
                        f"this one predicts {info['targets']}.")
    if calibration is not None:
        from .selection import load_calibration

        cal = load_calibration(calibration)  # calibration.json, or the folder (its geometric stage)
        cal = getattr(cal, "geometric", cal)
        rb = cal.robot_
        if hasattr(rb, "at"):  # a physical model: its conditions (payload) must be known for every target
            rb = rb.at(payload_kg=payload_kg)
            rb.conditions_for(1)
        elif payload_kg is not None:
            raise DataError(f"--payload-kg was given but {calibration} models no joint compliance; drop it or "
                            "calibrate with --compliance.")
    else:
        if payload_kg is not None:
            raise DataError("--payload-kg needs a calibration with joint compliance (--calibration).")
        rb = robots.get(robot)
        _require_serial(rb, robot)
    qcols = [f"q{i + 1}" for i in range(rb.n_joints)]
    q = read_joints(targets, rb, columns=columns, angle_unit=angle_unit, unit_check=unit_check, what="targets")
    q_cmd, cinfo = est.compensate(rb, q, tol=tol, return_info=True)
    shown = q_cmd.copy()
    if angle_unit == "deg":
        shown[:, rb.revolute] = np.rad2deg(shown[:, rb.revolute])
    err = np.asarray(cinfo["predicted_error_mm"], dtype=float)
    _write_csv(out, [*qcols, "predicted_error_mm"], np.column_stack([shown, err]))
    return {"max_residual_mm": float(err.max()), "converged": int(np.sum(cinfo["converged"])), "n": int(len(q))}


# ---------------------------------------------------------------------- register
def register_calibration(calibration, data, *, out="results/registered", columns=None, angle_unit: str = "deg",
                         params="auto", session: str = "registered", unit_check: bool = True,
                         progress: bool = False) -> dict:
    """Re-register a saved calibration to a new measurement session from a few points (``robocal register``).

    ``progress``: a bar of its stages on a terminal (:mod:`robocal.report.progress`).

    Reads ``data`` (the new session's joint values and measurements, the same
    columns as for ``robocal calibrate``), calls
    :meth:`GeometricCalibrator.register` and writes a complete calibration
    folder to ``out``: ``calibration.json`` (what ``compensate correct
    --calibration`` and ``export`` take), ``parameters.csv``,
    ``dh_calibrated.csv`` (DH robots), ``residuals.csv`` (the registration
    points) and ``results.json``. The original calibration is not touched.

    Parameters
    ----------
    calibration : str or Path
        ``calibration.json`` written by ``robocal calibrate`` (or its folder).
    data : str or Path
        The new session's points.
    params : "auto" or sequence of str
        Session parameters (see :meth:`GeometricCalibrator.register`).

    Returns
    -------
    dict
        ``results.json`` content: the registration (parameters, their old and new
        values, points, RMSE on them, condition number) and ``files``.
    """
    import json

    from .geometric import GeometricCalibrator

    p = Path(calibration)
    src = p / "calibration.json" if p.is_dir() else p
    try:
        fmt = json.loads(src.read_text()).get("format")
    except (OSError, ValueError, AttributeError):
        fmt = None  # the loader below names the problem
    if fmt == "robocal.delta_calibration":
        from .delta_runner import register_delta_calibration

        return register_delta_calibration(src, data, out=out, columns=columns, angle_unit=angle_unit)
    src, out = registration_paths(src, out)
    with progress_bar("registering: reading the calibration and the points", total=2, enabled=progress) as bar:
        cal = GeometricCalibrator.load(src)
        kind = cal.measurement_.kind
        q, y, _ = read_measurements(data, cal.robot_nominal_, kind, columns=columns, angle_unit=angle_unit,
                                    unit_check=unit_check, n_markers=getattr(cal.measurement_, "n_markers", 3))
        bar.advance()
        bar.update(description=f"registering: re-identifying the session parameters from {len(q)} points")
        t0 = time.perf_counter()
        reg = cal.register(q, y, params=params, session=session)
        bar.advance()
    info = reg.registration_
    old = dict(zip(cal.param_names_, cal.theta_.tolist()))
    rows = [{"parameter": nm, "before": old.get(nm), "after": info["values"][nm]} for nm in info["parameter_names"]]
    files = {"calibration": out / "calibration.json", "parameters": out / "parameters.csv",
             **({"dh_table": out / "dh_calibrated.csv"} if hasattr(reg.robot_nominal_, "dh") else {}),
             "residuals": out / "residuals.csv", "results": out / "results.json"}
    reg.save(files["calibration"])
    prow = parameter_rows(reg)
    _write_csv(files["parameters"], list(prow[0]), [list(r.values()) for r in prow])
    if "dh_table" in files:
        drows = reg.dh_table()
        _write_csv(files["dh_table"], list(drows[0]), [list(r.values()) for r in drows])
    res = reg.residuals(q, y)
    header, table_rows = residual_table(reg.robot_nominal_, q, y, res, None)
    _write_csv(files["residuals"], header, table_rows)
    results = {"robocal_version": __version__, "source_calibration": str(src), "data": str(data),
               "measurement": kind, "registration": info, "parameters": rows,
               "rmse_on_points_mm": info["rmse_mm"], "time_s": time.perf_counter() - t0,
               "files": {k: str(v) for k, v in files.items()}}
    write_json_atomic(files["results"], results)
    return results


def run_iso9283(data, *, columns: Mapping[str, str] | None = None, out=None, distance_pairs="consecutive",
                angle_unit: str = "deg", commanded_tol_mm: float = 1e-3) -> dict:
    """ISO 9283 pose accuracy and repeatability (and distance accuracy) of a table of repeated poses.

    The file workflow behind ``robocal iso9283``: reads the table, calls
    :func:`robocal.report.iso9283` and optionally writes the result as JSON.

    Parameters
    ----------
    data : str, Path or DataFrame
        CSV/xlsx/parquet, one row per measured sample, with columns (after ``columns`` mapping)
        ``pose`` (label of the commanded pose the sample repeats), ``x_c, y_c, z_c`` (commanded
        position, mm) and ``x, y, z`` (attained position, mm); optionally ``rx_c, ry_c, rz_c`` and
        ``rx, ry, rz`` (commanded and attained orientation, ``R = Rz Ry Rx``, in ``angle_unit``)
        and ``cycle`` (measurement-cycle label, pairs the repeats for the distance figures).
    columns : mapping, optional
        Canonical name -> file column, as in :func:`robocal.data.read_table`.
    out : str or Path, optional
        JSON file to write the result to (atomically).
    distance_pairs : {"consecutive", "all", "none"} or sequence of (label, label)
        See :func:`robocal.report.iso9283`.
    angle_unit : {"deg", "rad"}
        Unit of the orientation columns in the file.
    commanded_tol_mm : float
        See :func:`robocal.report.iso9283`.

    Returns
    -------
    dict
        :func:`robocal.report.iso9283`'s result plus ``data`` (the source), ``robocal_version``
        and ``files`` (``{"results": path}`` when ``out`` is given).
    """
    from ..report import iso9283

    if angle_unit not in ("deg", "rad"):
        raise DataError(f"angle_unit must be 'deg' or 'rad', got {angle_unit!r}.")
    if out is not None:
        check_writable_file(out)
    pos = ["x_c", "y_c", "z_c", "x", "y", "z"]
    ang = ["rx_c", "ry_c", "rz_c", "rx", "ry", "rz"]
    df = read_table(data, columns=columns, required=pos, angle_columns=(), unit_check=False, numeric=ang)
    src = df.attrs.get("source", str(data))
    if "pose" not in df.columns:
        raise DataError(f"{src}: column 'pose' (the label of the commanded pose each row repeats) missing; the file has "
                        f"{list(df.columns)}. Add it or map it with --col pose=NAME.")
    for c in ("pose", "cycle"):
        nan = np.flatnonzero(df[c].isna().to_numpy()) if c in df.columns else np.array([], int)
        if nan.size:
            first, where = (0, "row(s) (0-based)") if src == "table" else (2, "file line(s) (line 1 is the header)")
            lines = ", ".join(str(int(i) + first) for i in nan[:8]) + (", ..." if nan.size > 8 else "")
            raise DataError(f"{src}: column {c!r} is empty at {nan.size} row(s), {where} {lines}; give every row its "
                            "label, or drop those rows.")
    have = [c for c in ang if c in df.columns]
    if have and len(have) != len(ang):
        raise DataError(f"{src}: orientation needs all of {ang}; the file has only {have}. Add the others (or map them "
                        "with --col), or drop the orientation columns for a position-only evaluation.")
    cols = pos[:3] + (ang[:3] if have else [])
    att = pos[3:] + (ang[3:] if have else [])
    commanded = df[cols].to_numpy(dtype=float)
    attained = df[att].to_numpy(dtype=float)
    if have and angle_unit == "deg":
        commanded[:, 3:] = np.deg2rad(commanded[:, 3:])
        attained[:, 3:] = np.deg2rad(attained[:, 3:])
    cycles = df["cycle"].to_numpy() if "cycle" in df.columns else None
    res = iso9283(commanded, attained, df["pose"].to_numpy(), distance_pairs=distance_pairs, cycles=cycles,
                  commanded_tol_mm=commanded_tol_mm)
    res = {**res, "data": src, "robocal_version": __version__, "files": {}}
    if out is not None:
        res["files"] = {"results": str(out)}
        write_json_atomic(out, res)
    return res
