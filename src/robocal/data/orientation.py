"""Orientation formats of pose files, converted once at the border.

Inside robocal a pose's orientation is ``(rx, ry, rz)`` in radians with
``R = Rz(rz) Ry(ry) Rx(rx)`` (scipy's extrinsic ``"xyz"``). Files may hold it as

* ``rpy``: columns ``rx, ry, rz``, ``R = Rz Ry Rx`` (the default);
* ``quaternion``: columns ``qw, qx, qy, qz`` (scalar first; unit norm, no angle unit);
* ``rotvec``: columns ``rx, ry, rz``, the rotation vector ``axis * angle``;
* ``euler:SEQ``: columns ``a1, a2, a3``, scipy Rotation's sequence ``SEQ`` (three of ``x, y, z``; upper case
  intrinsic, e.g. ``euler:XYZ``, lower case extrinsic, e.g. ``euler:zyx``).

Angles are in the file's ``angle_unit`` (deg or rad); :func:`check_orientation_units` stops on values
impossible in the declared unit, like the joints' check.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import DataError, UnitsError

__all__ = ["ORIENTATIONS", "parse_orientation", "orientation_columns", "orientation_to_rpy", "rpy_to_orientation",
           "check_orientation_units"]

#: the orientation formats a pose file may use (``euler:SEQ`` with any valid sequence)
ORIENTATIONS = ("rpy", "quaternion", "rotvec", "euler:SEQ")

_SEQ = re.compile(r"^(?:[xyz]{3}|[XYZ]{3})$")


def parse_orientation(spec: str) -> str:
    """Canonical orientation format: ``"rpy"``, ``"quaternion"``, ``"rotvec"`` or ``"euler:SEQ"``.

    Raises
    ------
    DataError
        An unknown format or Euler sequence (the message lists the valid ones).
    """
    s = str(spec).strip()
    low = s.lower()
    if low in ("rpy", "quaternion", "rotvec"):
        return low
    if low in ("quat", "q"):
        return "quaternion"
    if low.startswith("euler:") or low.startswith("euler_"):
        seq = s[6:]
        if not _SEQ.match(seq) or seq[0].lower() == seq[1].lower() or seq[1].lower() == seq[2].lower():
            raise DataError(f"orientation {spec!r}: the Euler sequence must be three axes from x, y, z, all upper case "
                            "(intrinsic) or all lower case (extrinsic), no axis twice in a row, e.g. --orientation "
                            "euler:XYZ (intrinsic) or euler:zyx (extrinsic).")
        return f"euler:{seq}"
    raise DataError(f"orientation {spec!r} is not known; pass --orientation rpy (rx, ry, rz, R = Rz Ry Rx), "
                    "quaternion (qw, qx, qy, qz), rotvec (rx, ry, rz rotation vector) or euler:SEQ (a1, a2, a3; "
                    "SEQ e.g. XYZ intrinsic, xyz extrinsic).")


def orientation_columns(spec: str) -> list[str]:
    """The orientation columns of a pose file in format ``spec``."""
    s = parse_orientation(spec)
    if s == "quaternion":
        return ["qw", "qx", "qy", "qz"]
    if s.startswith("euler:"):
        return ["a1", "a2", "a3"]
    return ["rx", "ry", "rz"]


def _rotation(values: np.ndarray, spec: str, angle_unit: str):
    from scipy.spatial.transform import Rotation

    v = np.asarray(values, float)
    s = parse_orientation(spec)
    deg = angle_unit == "deg"
    if s == "quaternion":
        n = np.linalg.norm(v, axis=1)
        return Rotation.from_quat(v[:, [1, 2, 3, 0]] / np.where(n > 0, n, 1.0)[:, None])
    if s == "rotvec":
        return Rotation.from_rotvec(np.deg2rad(v) if deg else v)
    if s == "rpy":
        return Rotation.from_euler("xyz", v, degrees=deg)
    return Rotation.from_euler(s[6:], v, degrees=deg)


def orientation_to_rpy(values, spec: str, angle_unit: str = "deg") -> np.ndarray:
    """File orientations (M, 3) or quaternions (M, 4) -> robocal's ``(rx, ry, rz)`` rad, ``R = Rz Ry Rx``, (M, 3)."""
    v = np.asarray(values, float)
    if len(v) == 0:
        return np.zeros((0, 3))
    if parse_orientation(spec) == "rpy":
        return np.deg2rad(v) if angle_unit == "deg" else v.copy()
    return _rotation(v, spec, angle_unit).as_euler("xyz")


def rpy_to_orientation(rpy, spec: str, angle_unit: str = "deg") -> np.ndarray:
    """robocal's ``(rx, ry, rz)`` rad (M, 3) -> the file format ``spec`` (M, 3), quaternions (M, 4) ``qw, qx, qy, qz``
    with ``qw >= 0``, angles in ``angle_unit``."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(rpy, float)
    s = parse_orientation(spec)
    deg = angle_unit == "deg"
    if s == "rpy":
        return np.rad2deg(r) if deg else r.copy()
    R = Rotation.from_euler("xyz", r)
    if s == "quaternion":
        q = R.as_quat()[:, [3, 0, 1, 2]]
        return q * np.where(q[:, :1] < 0, -1.0, 1.0)
    if s == "rotvec":
        v = R.as_rotvec()
        return np.rad2deg(v) if deg else v
    return R.as_euler(s[6:], degrees=deg)


def check_orientation_units(values, spec: str, angle_unit: str, *, src: str = "table",
                            columns: list[str] | None = None) -> None:
    """Stop on orientation values impossible in the declared format and unit.

    * quaternions: rows whose norm is far from 1 (not unit quaternions: wrong columns or format);
    * declared ``"rad"`` but a column holds values beyond ``2 pi``: degrees read as radians;
    * declared ``"deg"`` but every orientation column stays within ``+-pi`` while they move by more than
      0.05 (a pose campaign turns the tool by more than 3.2 degrees): radians read as degrees.

    Raises
    ------
    UnitsError
        Names the columns, the range seen and the flag to pass (``--angle-unit``, ``--orientation``) and
        the override (``--no-unit-check``).
    """
    v = np.asarray(values, float)
    if v.size == 0:
        return
    s = parse_orientation(spec)
    cols = columns or orientation_columns(s)
    override = "if the values really are right, pass --no-unit-check (unit_check=False in Python)"
    if s == "quaternion":
        n = np.linalg.norm(v, axis=1)
        bad = np.flatnonzero(np.abs(n - 1.0) > 1e-3)
        if bad.size:
            raise UnitsError(f"{src}: {bad.size} row(s) of {', '.join(cols)} are not unit quaternions (norms "
                             f"{n[bad].min():.4g}..{n[bad].max():.4g}; first data rows {', '.join(str(int(i)) for i in bad[:8])}); "
                             "check the columns' order (qw, qx, qy, qz: scalar first) or pass the file's format with "
                             f"--orientation; {override}.")
        return
    lo, hi = v.min(axis=0), v.max(axis=0)
    rng = ", ".join(f"{c} {a:.4g}..{b:.4g}" for c, a, b in zip(cols, lo, hi))
    if angle_unit == "rad":
        if np.max(np.abs(v)) > 2 * np.pi + 1e-9:
            raise UnitsError(f"{src}: orientation columns hold values beyond 2 pi rad ({rng}): these look like degrees, "
                             f"but the angle unit is declared 'rad'. Pass --angle-unit deg (angle_unit='deg'); {override}.")
    elif np.max(np.abs(v)) <= np.pi + 1e-9 and np.max(hi - lo) > 0.05:
        raise UnitsError(f"{src}: every orientation column stays within +-pi ({rng}) although the angle unit is "
                         "declared 'deg': these look like radians (a pose campaign turns the tool by more than 3.2 "
                         f"degrees). Pass --angle-unit rad (angle_unit='rad'); {override}.")
