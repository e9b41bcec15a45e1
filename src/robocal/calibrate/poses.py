"""Pose-input compensation: sampling target poses, the pose features, and landing errors.

Seed 004 learns the position error of a robot as a function of the commanded
tool pose ``(x, y, z, u, v, w)`` rather than of the joint angles. The functions
here are its building blocks, with plain arguments:

* :func:`sample_box_poses`: a Latin hypercube of target poses in a box of
  positions and a range of orientations around a reference orientation, each
  solved by inverse kinematics from one start configuration (one IK branch,
  as a controller would);
* :func:`relative_pose_features`: the network input of a pose, position (mm)
  and the roll-pitch-yaw angles (rad) of the rotation relative to a reference
  orientation (continuous over a +-15 deg range around a tool pointing down,
  where the absolute angles of rx = 180 deg would wrap);
* :func:`landing_errors`: command ``target - predicted error``, execute on a
  (digital-twin) robot and measure where the tool lands.

:class:`robocal.calibrate.ErrorCompensator` with ``inputs="pose"`` computes
:func:`relative_pose_features` inside ``fit`` and ``predict``.

Units: mm, radians; ``R = Rz(rz) Ry(ry) Rx(rx)`` as in :mod:`robocal.kinematics.frames`.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ShapeError, UnreachableError
from ..kinematics.frames import check_transform, matrix_to_rpy, pose_to_matrix, rpy_to_matrix
from ..validation import check_finite, check_seed

__all__ = ["sample_box_poses", "relative_pose_features", "landing_errors", "check_box", "check_reference_rpy"]


def check_box(box_mm, name: str = "box_mm") -> np.ndarray:
    """A sampling box ``((x0, y0, z0), (x1, y1, z1))`` as a (2, 3) float array, mm, with min < max."""
    b = np.asarray(box_mm, dtype=float)
    if b.shape != (2, 3):
        raise ShapeError(f"{name} must be ((x0, y0, z0), (x1, y1, z1)), shape (2, 3) in mm; got shape {b.shape}.")
    check_finite(b, name)
    if np.any(b[0] >= b[1]):
        raise DataError(f"{name} must have min < max on every axis, got {b.tolist()}; put the lower corner first.")
    return b


def check_reference_rpy(reference_rpy, name: str = "reference_rpy") -> np.ndarray:
    """A reference orientation ``(rx, ry, rz)`` in radians as a (3,) float array."""
    r = np.asarray(reference_rpy, dtype=float)
    if r.shape != (3,):
        raise ShapeError(f"{name} must be (rx, ry, rz) in radians, shape (3,); got shape {r.shape}.")
    return check_finite(r, name)


def relative_pose_features(poses, reference_rpy=(0.0, 0.0, 0.0), *, name: str = "X") -> np.ndarray:
    """Seed 004's network input of tool poses: position and orientation relative to a reference.

    Parameters
    ----------
    poses : array_like, shape (N, 4, 4) or (N, 6)
        Tool frames (mm), or poses ``(x, y, z, rx, ry, rz)`` (mm, rad, ``R = Rz Ry Rx``).
    reference_rpy : array_like, shape (3,)
        Reference orientation ``(rx, ry, rz)``, rad (seed 004: a tool pointing
        down, ``(pi, 0, 0)``).
    name : str
        Input name used in messages.

    Returns
    -------
    ndarray, shape (N, 6)
        ``(x, y, z)`` mm and ``(u, v, w)`` rad, the roll-pitch-yaw angles of
        ``R_ref^T R`` (so ``R = R_ref Rz(w) Ry(v) Rx(u)``). With the reference
        ``(0, 0, 0)`` a (N, 6) pose comes back unchanged (angles in their
        canonical range, ``|v| <= pi/2``).

    Raises
    ------
    ShapeError
        ``poses`` is neither (N, 4, 4) nor (N, 6).
    DataError
        NaN or infinite values, or frames that are not rigid transforms.
    """
    a = np.asarray(poses, dtype=float)
    R_ref = rpy_to_matrix(check_reference_rpy(reference_rpy))
    if a.ndim == 3 and a.shape[1:] == (4, 4):
        check_finite(a.reshape(len(a), -1), name)
        T = check_transform(a, name, batch=True)
    elif a.ndim == 2 and a.shape[1] == 6:
        check_finite(a, name)
        T = pose_to_matrix(a)
    else:
        raise ShapeError(f"{name} must be tool frames (N, 4, 4) or poses (N, 6) = (x, y, z, rx, ry, rz) in mm and "
                         f"rad; got shape {a.shape}. For joint angles use inputs='joints'.")
    rel = np.einsum("ji,mjk->mik", R_ref, T[:, :3, :3])
    return np.concatenate([T[:, :3, 3], matrix_to_rpy(rel)], axis=1)


def sample_box_poses(robot, n: int, box_mm, orientation_half_range: float, reference_rpy, q_ref, seed=None, *,
                     max_joint_travel: float = np.pi / 2) -> tuple[np.ndarray, np.ndarray]:
    """Latin hypercube of target poses in a box, solved on one IK branch (seed 004's sampling plan).

    The 6-D hypercube covers the tool position in ``box_mm`` and the relative
    roll-pitch-yaw ``(u, v, w)`` in ``+-orientation_half_range``; the target
    orientation is ``R_ref Rz(w) Ry(v) Rx(u)``. Every pose is solved by
    :func:`robocal.kinematics.ik.ik_dls` of ``robot`` from ``q_ref``; poses
    without a solution, or whose solution moves a joint more than
    ``max_joint_travel`` from ``q_ref`` (another branch), are dropped. A few
    extra poses (5 %, at least 5) are drawn so that ``n`` remain.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        Nominal robot (tool included).
    n : int
        Poses wanted.
    box_mm : array_like, shape (2, 3)
        ``((x0, y0, z0), (x1, y1, z1))``: tool-point box in the robot base frame, mm.
    orientation_half_range : float
        Half-range of ``u``, ``v``, ``w``, rad, in (0, pi/2).
    reference_rpy : array_like, shape (3,)
        Reference orientation ``(rx, ry, rz)``, rad.
    q_ref : array_like, shape (n_joints,)
        IK start of every pose (keeps all on one branch), rad / mm.
    seed : int, Generator or None
        Seeds the hypercube.
    max_joint_travel : float
        Largest joint move from ``q_ref`` accepted as the same branch, rad.

    Returns
    -------
    q : ndarray, shape (n, n_joints)
        Nominal joint commands, rad / mm.
    T : ndarray, shape (n, 4, 4)
        Target tool frames, mm.

    Raises
    ------
    UnreachableError
        Fewer than ``n`` poses were reached on the branch.
    """
    from scipy.stats import qmc

    from ..kinematics.ik import ik_dls

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise DataError(f"n must be a positive integer (the number of poses), got {n!r}.")
    b = check_box(box_mm)
    h = float(orientation_half_range)
    if not 0.0 < h < np.pi / 2:
        raise DataError(f"orientation_half_range must be in (0, pi/2) rad, got {orientation_half_range!r}; "
                        "degrees? pass np.deg2rad(15.0).")
    R_ref = rpy_to_matrix(check_reference_rpy(reference_rpy))
    q_ref = np.asarray(q_ref, dtype=float)
    if q_ref.shape != (robot.n_joints,):
        raise ShapeError(f"q_ref must have shape ({robot.n_joints},) (one start configuration), got {q_ref.shape}.")
    rng = check_seed(seed)
    m = int(n) + max(5, int(0.05 * n))
    u = qmc.LatinHypercube(d=6, rng=rng).random(m)
    pos = b[0] + u[:, :3] * (b[1] - b[0])
    rel = (2.0 * u[:, 3:] - 1.0) * h
    T = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
    T[:, :3, :3] = R_ref[None] @ rpy_to_matrix(rel)
    T[:, :3, 3] = pos
    q, ok = ik_dls(robot, T, q_ref[None])
    near = np.all(np.abs(q - q_ref) < float(max_joint_travel), axis=1)
    keep = np.flatnonzero(ok & near)[: int(n)]
    if keep.size < n:
        raise UnreachableError(f"only {keep.size} of {n} poses in box_mm {b.tolist()} were reached on one IK branch "
                               "from q_ref; move or shrink the box, or lower orientation_half_range.")
    return q[keep], T[keep]


def landing_errors(twin, robot, T_target, q_target, correction, payload_kg: float | None = None, seed=None, *,
                   return_true: bool = False):
    """Command ``target - correction``, execute it on the (true) robot, measure the landing error.

    The corrected command keeps the target orientation and moves the target
    position by ``-correction``; the nominal IK (:func:`robocal.kinematics.ik.ik_dls`
    of ``robot``, started at ``q_target``) turns it into joint commands, which
    ``twin`` executes and measures.

    Parameters
    ----------
    twin : TwinRobot
        The robot that executes: ``measure(q, payload_kg=, seed=)`` (measured tool
        positions in the base frame, (M, 3) mm) and, for ``return_true``,
        ``base_frame_positions(q, payload_kg=)``. A
        :func:`robocal.simulate.make_twin` with ``measurement="base_position"``.
    robot : SerialRobot or ChainRobot
        Nominal robot (its IK turns the command into joints).
    T_target : array_like, shape (M, 4, 4)
        Target tool frames, mm.
    q_target : array_like, shape (M, n_joints)
        Nominal IK of the targets (the command without correction, and the IK start), rad.
    correction : array_like, shape (M, 3) or None
        Predicted position error subtracted from the target position, mm (None: no compensation).
    payload_kg : float, optional
        Payload of the execution (the twin's own when None).
    seed : int, Generator or None
        Measurement noise.
    return_true : bool
        Also return the noise-free landing error (what the measurement noise hides).

    Returns
    -------
    ndarray, shape (M, 3)
        Measured landing position minus target position, mm.
    ndarray, shape (M, 3)
        Noise-free landing error, mm (only with ``return_true``).

    Raises
    ------
    UnreachableError
        A corrected command has no IK solution near its target.
    """
    from ..kinematics.ik import ik_dls

    T_target = np.asarray(T_target, dtype=float)
    if T_target.ndim != 3 or T_target.shape[1:] != (4, 4):
        raise ShapeError(f"T_target must be tool frames (M, 4, 4), got shape {T_target.shape}.")
    q_target = np.asarray(q_target, dtype=float)
    if q_target.shape != (len(T_target), robot.n_joints):
        raise ShapeError(f"q_target must have shape ({len(T_target)}, {robot.n_joints}) (one configuration per "
                         f"target), got {q_target.shape}.")
    if correction is None:
        q = q_target
    else:
        c = np.asarray(correction, dtype=float)
        if c.shape != (len(T_target), 3):
            raise ShapeError(f"correction must have shape ({len(T_target)}, 3) (a position error per target, mm), "
                             f"got {c.shape}.")
        Tc = np.array(T_target, copy=True)
        Tc[:, :3, 3] -= c
        q, ok = ik_dls(robot, Tc, q_target)
        if not ok.all():
            raise UnreachableError(f"{int((~ok).sum())} of {len(ok)} compensated commands (target - predicted error) "
                                   "have no IK solution near their target; keep the targets away from the workspace "
                                   "border (shrink the sampling box or the orientation range), or check that the "
                                   "predicted errors are of the size of the robot's (mm, not m).")
    p = T_target[:, :3, 3]
    measured = twin.measure(q, payload_kg=payload_kg, seed=seed) - p
    if return_true:
        return measured, twin.base_frame_positions(q, payload_kg=payload_kg) - p
    return measured
