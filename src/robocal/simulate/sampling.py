"""Sampling plans for calibration poses.

Joint-space plans draw joint values inside the robot's limits (Latin hypercube
via :mod:`scipy.stats.qmc`, or plain Monte Carlo). The Cartesian plan draws tool
positions in a box and orientations in ranges around a nominal orientation by
Latin hypercube, and solves for joint values with the batched damped
least-squares IK :func:`robocal.kinematics.ik.ik_dls` (re-exported here as
``ik_dls``, with ``finite_limits``, for existing callers).

Units: mm and radians.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.stats import qmc

from ..errors import DataError, UnreachableError, WorkspaceWarning
from ..kinematics.ik import finite_limits, ik_dls  # re-exported: the IK lives in robocal.kinematics.ik
from ..validation import check_seed

__all__ = ["sample_joints", "sample_cartesian", "ik_dls", "finite_limits"]


def sample_joints(robot, n: int, *, method: str = "lhs", limits=None, margin: float = 0.0, seed=None) -> np.ndarray:
    """Joint configurations inside the joint limits.

    Parameters
    ----------
    robot : SerialRobot
    n : int
        Number of configurations.
    method : {"lhs", "mc"}
        Latin hypercube (scipy.stats.qmc) or independent uniform draws.
    limits : array_like, shape (n_joints, 2), optional
        Sampling range; default the robot's limits.
    margin : float
        Fraction of each range kept free at both ends (0 <= margin < 0.5).
    seed : int, Generator or None

    Returns
    -------
    ndarray, shape (n, n_joints)
        rad for revolute joints, mm for prismatic ones.
    """
    if int(n) < 1:
        raise DataError(f"n must be a positive number of poses, got {n}.")
    if not 0 <= margin < 0.5:
        raise DataError(f"margin must lie in [0, 0.5), got {margin}.")
    rng = check_seed(seed)
    lim = finite_limits(robot, limits)
    span = lim[:, 1] - lim[:, 0]
    lo, hi = lim[:, 0] + margin * span, lim[:, 1] - margin * span
    if method == "lhs":
        u = qmc.LatinHypercube(d=robot.n_joints, rng=rng).random(int(n))
    elif method == "mc":
        u = rng.random((int(n), robot.n_joints))
    else:
        raise DataError(f"unknown joint sampling method {method!r}; choose 'lhs' or 'mc'.")
    return lo + u * (hi - lo)


def sample_cartesian(robot, n: int, *, box, orientation=(np.pi, 0.0, 0.0), orientation_range_deg=(20.0, 20.0, 180.0),
                     restarts: int = 5, seed=None, on_unreachable: str = "warn") -> tuple[np.ndarray, np.ndarray]:
    """Latin hypercube of tool poses in a Cartesian box, solved by batched DLS IK.

    Parameters
    ----------
    robot : SerialRobot
    n : int
        Number of poses drawn.
    box : array_like, shape (2, 3)
        ``[[x_min, y_min, z_min], [x_max, y_max, z_max]]`` of the tool point, mm,
        in the world frame of ``robot`` (its base applied).
    orientation : array_like, shape (3,)
        Nominal tool orientation ``(rx, ry, rz)`` rad, ``R = Rz Ry Rx``.
    orientation_range_deg : array_like, shape (3,)
        Full widths of the ranges of ``(rx, ry, rz)`` around ``orientation``, degrees.
    restarts : int
        Extra IK attempts from random configurations for targets not yet reached.
    seed : int, Generator or None
    on_unreachable : {"warn", "raise", "ignore"}
        What to do if some targets cannot be reached (they are dropped).

    Returns
    -------
    q : ndarray, shape (m, n_joints)
        Joint values of the reached poses (m <= n), within the joint limits.
    targets : ndarray, shape (m, 4, 4)
        The reached target frames.

    Raises
    ------
    UnreachableError
        No target could be reached, or ``on_unreachable="raise"`` and some could not.
    """
    rng = check_seed(seed)
    box = np.asarray(box, float)
    if box.shape != (2, 3) or np.any(box[0] > box[1]):
        raise DataError(f"box must be [[x_min, y_min, z_min], [x_max, y_max, z_max]] (mm) with min <= max, got {box.tolist()}.")
    rng_deg = np.asarray(orientation_range_deg, float)
    u = qmc.LatinHypercube(d=6, rng=rng).random(int(n))
    pos = box[0] + u[:, :3] * (box[1] - box[0])
    ang = np.asarray(orientation, float) + (u[:, 3:] - 0.5) * np.deg2rad(rng_deg)
    from ..kinematics.frames import pose_to_matrix

    T = pose_to_matrix(np.concatenate([pos, ang], axis=1))
    lim = finite_limits(robot)
    q, ok = ik_dls(robot, T)
    for _ in range(int(restarts)):
        if ok.all():
            break
        bad = np.flatnonzero(~ok)
        q0 = lim[:, 0] + rng.random((bad.size, robot.n_joints)) * (lim[:, 1] - lim[:, 0])
        qb, okb = ik_dls(robot, T[bad], q0)
        q[bad[okb]] = qb[okb]
        ok[bad[okb]] = True
    if not ok.any():
        raise UnreachableError(
            f"none of the {n} targets in box {box.tolist()} mm is reachable with the requested orientations; "
            "move the box into the workspace or widen the orientation ranges."
        )
    if not ok.all():
        msg = (f"{int((~ok).sum())} of {n} Cartesian targets are unreachable (outside the workspace or joint "
               "limits) and were dropped; shrink the box or the orientation ranges to keep them.")
        if on_unreachable == "raise":
            raise UnreachableError(msg)
        if on_unreachable == "warn":
            warnings.warn(msg, WorkspaceWarning, stacklevel=2)
    return q[ok], T[ok]
