"""Link inertials carried by a robot: each moving link's mass and centre of mass.

An *inertials table* has one row per joint, for the link that joint moves::

    mass_kg, cx, cy, cz        (kg; mm, in that link's own frame)

The link frame is the one the physics model
(:mod:`robocal.calibrate.physics`) expects:

* :class:`~robocal.kinematics.SerialRobot`: DH frame ``i`` (standard DH: the
  frame at the end of DH row ``i``; modified DH: frame ``i`` too);
* :class:`~robocal.kinematics.Chain`: the frame moved by joint ``i``
  (``origin_i . J_i(q_i + offset_i)``; for a URDF the joint's child link frame).

``None`` means the masses are unknown. This module validates tables, moves
centres between frames rigidly attached to the same link and lumps rigidly
joined bodies into one (the URDF reader's fixed joints). It imports no robot
class (chain and serial both import it); the link frames of a robot and the
transfer of a table between two models of one arm are in
:mod:`robocal.kinematics.inertial_frames`.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ShapeError

__all__ = ["check_link_inertials", "transform_inertials", "lump_bodies", "INERTIAL_COLUMNS"]

#: Column names of an inertials table (kg, mm, mm, mm).
INERTIAL_COLUMNS = ("mass_kg", "cx_mm", "cy_mm", "cz_mm")


def check_link_inertials(inertials, n: int, name: str = "robot") -> np.ndarray | None:
    """Validate a robot's inertials table; a read-only copy (or None).

    Parameters
    ----------
    inertials : array_like, shape (n, 4), or None
        Per link (the link moved by joint ``i``): mass (kg), centre of mass
        x, y, z (mm, link frame).
    n : int
        Number of joints of the robot.
    name : str
        Robot name, for messages.

    Returns
    -------
    ndarray, shape (n, 4), read-only, or None

    Raises
    ------
    ShapeError
        Not one row of 4 numbers per joint.
    DataError
        Non-numeric or non-finite entries, negative masses.
    """
    if inertials is None:
        return None
    try:
        a = np.array(inertials, dtype=float, copy=True)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name}: inertials could not be read as numbers ({exc}); give (n, 4) rows "
                        "mass_kg, cx, cy, cz (mm, link frame).") from None
    if a.shape != (n, 4):
        hint = (" (masses alone: give the centres too, e.g. robocal.calibrate.segment_inertials(robot, masses) "
                "puts them at the DH segment middles)" if a.shape == (n,) else "")
        raise ShapeError(f"{name}: inertials must have one row per joint's link, shape ({n}, 4) with columns "
                         f"mass_kg, cx, cy, cz (mm, link frame), got shape {a.shape}{hint}.")
    bad = ~np.isfinite(a)
    if bad.any():
        links = sorted({int(i) + 1 for i in np.argwhere(bad)[:, 0]})
        raise DataError(f"{name}: inertials have NaN or infinite values for link(s) {links}; give a finite mass "
                        "(kg) and centre of mass (mm) for every link (0 kg for a massless one).")
    neg = np.flatnonzero(a[:, 0] < 0)
    if neg.size:
        raise DataError(f"{name}: inertials give negative mass(es) {a[neg, 0].tolist()} kg for link(s) "
                        f"{(neg + 1).tolist()}; masses are non-negative kilograms.")
    a += 0.0  # no negative zeros
    a.setflags(write=False)
    return a


def transform_inertials(inertials, transforms) -> np.ndarray:
    """Centres of mass moved into other frames of the same links (masses unchanged).

    Parameters
    ----------
    inertials : ndarray, shape (n, 4)
        ``mass, cx, cy, cz`` in the current frames (kg, mm).
    transforms : ndarray, shape (n, 4, 4)
        ``new frame <- current frame`` of each link (mm).

    Returns
    -------
    ndarray, shape (n, 4)
        ``c_new = R c + t`` per row.
    """
    a = np.asarray(inertials, float)
    T = np.asarray(transforms, float)
    out = a.copy()
    out[:, 1:] = np.einsum("nij,nj->ni", T[:, :3, :3], a[:, 1:]) + T[:, :3, 3]
    return out


def lump_bodies(masses, centres) -> tuple[float, np.ndarray]:
    """One rigid body from several: total mass and mass-weighted centre.

    Parameters
    ----------
    masses : array_like, shape (k,)
        kg.
    centres : array_like, shape (k, 3)
        Centres of mass in one common frame, mm.

    Returns
    -------
    mass : float
        kg.
    centre : ndarray, shape (3,)
        mm (the origin for a massless body).
    """
    m = np.asarray(masses, float).reshape(-1)
    c = np.asarray(centres, float).reshape(-1, 3)
    total = float(m.sum())
    if total <= 0.0:
        return 0.0, np.zeros(3)
    return total, (m[:, None] * c).sum(axis=0) / total
