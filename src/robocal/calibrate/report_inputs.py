"""What the calibration report draws that needs the calibrated model.

:mod:`robocal.report` reads a calibration folder's files and imports nothing
from :mod:`robocal.calibrate`; the per-sample nominal ("before") residuals of an
in-sample ``residuals.csv`` and the calibrated model's tool points for the
spatial map need the saved :class:`~robocal.calibrate.GeometricCalibrator`, so
they are computed here and passed to
:func:`robocal.report.write_calibration_report`::

    write_calibration_report(folder, **calibration_report_inputs(folder))

(``robocal calibrate`` and ``robocal report`` do this.) ``held_out.csv``
already carries each fold's nominal residuals; for it only the tool points are
computed. Lengths mm; angles as the folder's files hold them (degrees).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import RobocalError
from ..report.html import calibration_samples
from .geometric import FORMAT, GeometricCalibrator

__all__ = ["calibration_report_inputs"]


def calibration_report_inputs(cal_dir) -> dict:
    """The nominal residuals and tool points of a calibration folder's report, from its ``calibration.json``.

    Parameters
    ----------
    cal_dir : str or Path
        A ``robocal calibrate`` output folder.

    Returns
    -------
    dict
        Keyword arguments of :func:`robocal.report.write_calibration_report`: ``nominal_residuals``
        (M, k) measured minus :meth:`GeometricCalibrator.predict_nominal` at the rows of
        :func:`robocal.report.html.calibration_samples` (mm; degrees for orientations), None where
        ``held_out.csv`` carries them or the model cannot be evaluated; ``tool_points`` (M, 3) of the
        calibrated model (mm, world frame) or None; ``notes`` (list of str: what was left out and why).
    """
    cal_dir = Path(cal_dir)
    out: dict = {"nominal_residuals": None, "tool_points": None, "notes": []}
    s = calibration_samples(cal_dir)
    path = cal_dir / "calibration.json"
    if not s["n"] or s["q"] is None or s["y"] is None or not path.is_file():
        return out
    try:
        fmt = json.loads(path.read_text(encoding="utf-8")).get("format")
    except (OSError, ValueError, AttributeError):
        fmt = None
    if fmt != FORMAT:
        out["notes"].append(f"calibration.json is a {fmt!r} file: the nominal reference per sample is left out.")
        return out
    try:
        cal = GeometricCalibrator.load(path)
    except RobocalError as exc:
        out["notes"].append(f"calibration.json could not be loaded ({exc}); the nominal reference is left out.")
        return out
    try:
        qr = _file_joints(cal, s["q"])
        before = _nominal_residuals(cal, qr, s["y"]) if s["before"] is None else None
        points = _tool_points(cal, qr)
    except (RobocalError, ValueError) as exc:
        out["notes"].append(f"the nominal reference could not be evaluated on {s['source']} ({exc}); it is left out.")
        return out
    out["nominal_residuals"], out["tool_points"] = before, points
    return out


def _nominal_residuals(cal, qr: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Residuals of the nominal reference at the rows of residuals.csv.

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted (loaded from calibration.json).
    qr : ndarray, shape (M, n)
        Joints, rad / mm (:func:`_file_joints`).
    y : ndarray, shape (M, k)
        Measured columns as the file holds them (a pose's orientation in degrees).

    Returns
    -------
    ndarray, shape (M, k)
        Measured minus :meth:`~GeometricCalibrator.predict_nominal` (mm; degrees for orientations).
    """
    yr = y.copy()
    if yr.shape[1] == 6:
        yr[:, 3:] = np.deg2rad(yr[:, 3:])
    meas = cal.measurement_
    pred = np.asarray(cal.predict_nominal(qr), float).reshape(len(qr), -1)
    before = np.asarray(meas.difference(meas.check_y(yr[:, 0] if yr.shape[1] == 1 else yr, len(qr), "y"), pred), float)
    if before.shape[1] == 6:
        before[:, 3:] = np.rad2deg(before[:, 3:])
    return before


def _file_joints(cal, q: np.ndarray) -> np.ndarray:
    """Joint columns as the residual files hold them (degrees revolute, mm prismatic) in rad / mm."""
    qr = q.copy()
    rev = np.asarray(cal.robot_nominal_.revolute, bool)
    qr[:, rev] = np.deg2rad(qr[:, rev])
    return qr


def _tool_points(cal, qr: np.ndarray) -> np.ndarray:
    """Tool points (M, 3) mm of the calibrated model at joints ``qr`` (rad / mm): its kinematic part (the points
    to plot need no payload)."""
    rb = cal.robot_.geometric() if hasattr(cal.robot_, "geometric") else cal.robot_
    return np.asarray(rb.position(qr), float).reshape(len(qr), 3)
