"""Sampling plans for calibration poses and a batched damped least-squares IK.

Joint-space plans draw joint values inside the robot's limits (Latin hypercube
via :mod:`scipy.stats.qmc`, or plain Monte Carlo). The Cartesian plan draws tool
positions in a box and orientations in ranges around a nominal orientation by
Latin hypercube, and solves for joint values with a batched damped
least-squares (Levenberg-Marquardt) inverse kinematics.

Units: mm and radians.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import qmc

from ..errors import DataError, UnreachableError, WorkspaceWarning
from ..validation import check_seed

__all__ = ["sample_joints", "sample_cartesian", "ik_dls", "finite_limits"]


def finite_limits(robot, limits=None, prismatic_span: float = 100.0) -> np.ndarray:
    """Joint limits as a finite (n, 2) array (infinite prismatic limits become +-``prismatic_span`` mm)."""
    lim = np.array(robot.limits if limits is None else limits, dtype=float)
    if lim.shape != (robot.n_joints, 2):
        raise DataError(f"limits must have shape ({robot.n_joints}, 2) (low, high per joint), got {lim.shape}.")
    lim[:, 0] = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -prismatic_span)
    lim[:, 1] = np.where(np.isfinite(lim[:, 1]), lim[:, 1], prismatic_span)
    if np.any(lim[:, 0] > lim[:, 1]):
        raise DataError("limits have low > high for some joint; swap them.")
    return lim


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


def _pose_error(T: np.ndarray, Tt: np.ndarray) -> np.ndarray:
    """Position (mm) and rotation-vector (rad) error of ``Tt`` relative to ``T``; (M, 6)."""
    dp = Tt[:, :3, 3] - T[:, :3, 3]
    Rerr = Tt[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2)
    dr = Rotation.from_matrix(Rerr).as_rotvec()
    return np.concatenate([dp, dr], axis=1)


def ik_dls(robot, targets: np.ndarray, q0=None, *, position_only: bool = False, damping: float = 1e-2,
           orientation_weight: float = 200.0, max_iter: int = 200, tol_mm: float = 1e-6, tol_rad: float = 1e-8,
           step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Batched damped least-squares inverse kinematics.

    Each iteration solves ``(J^T W J + lambda^2 I) dq = J^T W e`` for all targets
    at once, with the analytic pose Jacobian ``J`` (6, n) of the general chain
    (:meth:`ChainRobot.joint_jacobian`) and a per-target adaptive ``lambda``
    (raised when a step does not reduce the error).

    Parameters
    ----------
    robot : SerialRobot
    targets : ndarray, shape (M, 4, 4) or (M, 3)
        Target tool frames (or tool positions when ``position_only`` or given as (M, 3)).
    q0 : ndarray, shape (M, n) or (n,), optional
        Start configurations; default the middle of the joint limits.
    damping : float
        Initial damping ``lambda``.
    orientation_weight : float
        mm per rad used to weigh orientation against position errors.
    max_iter : int
    tol_mm, tol_rad : float
        Convergence tolerances on position and orientation error.
    step : float
        Unused (kept for callers of the finite-difference version).

    Returns
    -------
    q : ndarray, shape (M, n)
    converged : ndarray of bool, shape (M,)
    """
    targets = np.asarray(targets, float)
    if targets.ndim == 2 and targets.shape[1] == 3:
        position_only = True
        T_t = np.broadcast_to(np.eye(4), (targets.shape[0], 4, 4)).copy()
        T_t[:, :3, 3] = targets
    elif targets.ndim == 3 and targets.shape[1:] == (4, 4):
        T_t = targets
    else:
        raise DataError(f"targets must have shape (M, 4, 4) or (M, 3), got {targets.shape}.")
    M, n = T_t.shape[0], robot.n_joints
    lim = finite_limits(robot)
    if q0 is None:
        q = np.broadcast_to(lim.mean(axis=1), (M, n)).copy()
    else:
        q = np.broadcast_to(np.asarray(q0, float), (M, n)).copy()
    from ..kinematics.chain_robot import as_chain_robot

    chain = as_chain_robot(robot)  # one compile; equal to the DH kernel to 1e-9 mm
    k = 3 if position_only else 6
    w = np.ones(6)
    w[3:] = orientation_weight
    w = w[:k]
    lam = np.full(M, float(damping))

    def err(qq):
        e = _pose_error(robot.fk(qq), T_t)[:, :k]
        return e

    e = err(q)
    cost = np.sum((e * w) ** 2, axis=1)
    eye = np.eye(n)
    for _ in range(int(max_iter)):
        done = (np.linalg.norm(e[:, :3], axis=1) < tol_mm)
        if not position_only:
            done &= np.linalg.norm(e[:, 3:], axis=1) < tol_rad
        if done.all():
            break
        # analytic geometric Jacobian (tool-point velocity, world angular velocity): the rows of _pose_error
        J = chain.joint_jacobian(q, rows="pose")[:, :k]
        Jw = J * w[None, :, None]
        ew = e * w
        JtJ = np.einsum("mki,mkj->mij", Jw, Jw)
        lam2 = lam**2
        if n > k:  # redundant chain: J^T J is rank-deficient by construction, so the damping needs a
            # floor relative to the matrix scale (an absolute 1e-9 would leave the solve singular)
            lam2 = np.maximum(lam2, 1e-12 * np.maximum(np.max(np.diagonal(JtJ, axis1=1, axis2=2), axis=1), 1.0))
        A = JtJ + lam2[:, None, None] * eye
        b = np.einsum("mki,mk->mi", Jw, ew)
        dq = np.linalg.solve(A, b[..., None])[..., 0]
        qn = np.clip(q + dq, lim[:, 0], lim[:, 1])
        en = err(qn)
        cn = np.sum((en * w) ** 2, axis=1)
        better = (cn < cost) & ~done
        q[better], e[better], cost[better] = qn[better], en[better], cn[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 4.0, 1e6))
    conv = np.linalg.norm(e[:, :3], axis=1) < max(tol_mm, 1e-4) * 10
    if not position_only:
        conv &= np.linalg.norm(e[:, 3:], axis=1) < max(tol_rad, 1e-7) * 10
    return q, conv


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
