"""Link frames of a robot and inertials tables moved between two models of one arm.

:func:`link_frames` gives the frames an inertials table (see
:mod:`robocal.kinematics.inertials`) refers to, for a
:class:`~robocal.kinematics.SerialRobot`, a :class:`~robocal.kinematics.Chain`
or a ChainRobot; :func:`transfer_inertials` re-expresses a table given in one
model's link frames in another's. This module sits above :mod:`.chain` and
:mod:`.serial` (it builds sub-chains), so :mod:`.inertials` stays below both.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .chain import Chain
from .inertials import check_link_inertials, transform_inertials

__all__ = ["link_frames", "transfer_inertials"]


def link_frames(robot, q) -> np.ndarray:
    """World <- link frame of every joint's link (the frames an inertials table refers to).

    Parameters
    ----------
    robot : SerialRobot, Chain or ChainRobot
        A SerialRobot gives its DH frames ``1 .. n``; a Chain the frame moved
        by each joint frame (:meth:`Chain.link_frames`, mimic joints included:
        ``F`` frames); a ChainRobot those of its chain with its current errors.
    q : array_like, shape (M, n)
        Controller joint values, rad / mm (a coupling is applied).

    Returns
    -------
    ndarray, shape (M, n, 4, 4) (a Chain: (M, F, 4, 4))
        mm; the robot's base transform included.
    """
    if hasattr(robot, "calibrated_chain"):
        robot = robot.calibrated_chain()
    q = np.atleast_2d(np.asarray(q, float))
    if isinstance(robot, Chain):
        return robot.link_frames(q)
    n = robot.n_joints
    if getattr(robot, "coupling", None) is not None:  # DH frames at the kinematic joints
        q = robot.kinematic_q(q)
        robot = robot.replace(coupling=None)
    out = np.empty((q.shape[0], n, 4, 4))
    for k in range(n):
        sub = robot.replace(dh=robot.dh[:k + 1], joint_types=robot.joint_types[:k + 1],
                            limits=robot.limits[:k + 1], tool=np.zeros(3), inertials=None)
        out[:, k] = sub.fk(q[:, :k + 1])
    return out


def transfer_inertials(inertials, source, target, *, tol_mm: float = 1e-6) -> np.ndarray:
    """An inertials table of ``source``'s link frames re-expressed in ``target``'s.

    For two models of the same arm (a chain and the DH table fitted to it,
    say): each centre of mass is moved by the constant transform between the
    two robots' frames of the same link, found at ``q = 0`` and checked at
    other joint values.

    Parameters
    ----------
    inertials : array_like, shape (n, 4)
        ``mass, cx, cy, cz`` in ``source``'s link frames (kg, mm).
    source, target : SerialRobot, Chain or ChainRobot
        Same joints, same tool motion.
    tol_mm : float
        How far the two frames of one link may drift apart over the check
        configurations (mm, on points 1 m from the frame origin).

    Returns
    -------
    ndarray, shape (n, 4)

    Raises
    ------
    DataError
        The robots' link frames do not move together (not the same arm).
    """
    n = source.n_joints
    ine = check_link_inertials(inertials, n, getattr(source, "name", "robot"))
    if target.n_joints != n:
        raise DataError(f"transfer_inertials: {getattr(source, 'name', 'source')} has {n} joints, "
                        f"{getattr(target, 'name', 'target')} {target.n_joints}; they must be models of one arm.")
    lim = np.clip(np.asarray(source.limits, float), -1.0, 1.0)
    rng = np.random.default_rng(0)
    q = np.vstack([np.zeros(n), rng.uniform(lim[:, 0], lim[:, 1], size=(8, n))])
    Fs, Ft = link_frames(source, q), link_frames(target, q)
    S = np.linalg.solve(Ft, Fs)  # target frame <- source frame, per configuration
    drift = np.abs(S - S[:1]) * np.array([1000.0, 1000.0, 1000.0, 1.0])[None, None, None, :]
    if drift.max() > tol_mm:
        k = int(np.unravel_index(np.argmax(drift), drift.shape)[1])
        raise DataError(f"transfer_inertials: link {k + 1}'s frames of {getattr(source, 'name', 'source')} and "
                        f"{getattr(target, 'name', 'target')} move apart by {drift.max():.3g} mm; the robots are not "
                        "models of the same arm.")
    return transform_inertials(ine, S[0])
