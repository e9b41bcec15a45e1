"""Rigid-body frames: rotations, homogeneous transforms and 6-D poses.

All functions are vectorised over leading axes. Lengths are millimetres,
angles radians. A *pose* is the 6-vector ``(x, y, z, rx, ry, rz)`` whose
rotation is ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (roll-pitch-yaw about the fixed
x, y, z axes, the "XYZ fixed angles" of seed 003), and whose translation is
``(x, y, z)``.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ShapeError
from ..validation import as_array

__all__ = [
    "rotx",
    "roty",
    "rotz",
    "transl",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "pose_to_matrix",
    "matrix_to_pose",
    "invert_transform",
    "transform_points",
    "rotation_angle",
    "check_transform",
]


def _axis_rot(angle, i: int, j: int, name: str) -> np.ndarray:
    a = as_array(angle, name)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rotx(angle) -> np.ndarray:
    """Rotation about x.

    Parameters
    ----------
    angle : array_like, shape (...)
        Angle(s) in radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    return _axis_rot(angle, 1, 2, "angle")


def roty(angle) -> np.ndarray:
    """Rotation about y; ``angle`` (...) radians -> (..., 3, 3)."""
    return _axis_rot(angle, 2, 0, "angle")


def rotz(angle) -> np.ndarray:
    """Rotation about z; ``angle`` (...) radians -> (..., 3, 3)."""
    return _axis_rot(angle, 0, 1, "angle")


def transl(p) -> np.ndarray:
    """Pure translation.

    Parameters
    ----------
    p : array_like, shape (..., 3)
        Translation in mm.

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    p = as_array(p, "p")
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ShapeError(f"p must have shape (..., 3), got {p.shape}; pass x, y, z in mm.")
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., 0, 0] = T[..., 1, 1] = T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., :3, 3] = p
    return T


def rpy_to_matrix(rpy) -> np.ndarray:
    """Rotation ``Rz(rz) @ Ry(ry) @ Rx(rx)`` from angles.

    Parameters
    ----------
    rpy : array_like, shape (..., 3)
        ``(rx, ry, rz)`` in radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    rpy = as_array(rpy, "rpy")
    if rpy.ndim == 0 or rpy.shape[-1] != 3:
        raise ShapeError(f"rpy must have shape (..., 3) = (rx, ry, rz) in radians, got {rpy.shape}.")
    cx, cy, cz = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sx, sy, sz = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def matrix_to_rpy(R) -> np.ndarray:
    """Angles ``(rx, ry, rz)`` with ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``.

    ``ry`` lies in [-pi/2, pi/2]; at the singularity ``|ry| = pi/2`` the split
    between ``rx`` and ``rz`` is not unique and ``rx = 0`` is returned.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3) or (..., 4, 4)
        Rotation matrices (the upper-left 3x3 block of a transform is used).

    Returns
    -------
    ndarray, shape (..., 3)
        Radians.
    """
    R = as_array(R, "R")
    if R.ndim < 2 or R.shape[-2:] not in ((3, 3), (4, 4)):
        raise ShapeError(f"R must have shape (..., 3, 3) or (..., 4, 4), got {R.shape}.")
    R = R[..., :3, :3]
    cy = np.hypot(R[..., 0, 0], R[..., 1, 0])
    ry = np.arctan2(-R[..., 2, 0], cy)
    sing = cy < 1e-12
    rz = np.where(sing, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    rx = np.where(sing, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    return np.stack([rx, ry, rz], axis=-1)


def pose_to_matrix(p) -> np.ndarray:
    """Homogeneous transform from a 6-D pose.

    Parameters
    ----------
    p : array_like, shape (..., 6)
        ``(x, y, z, rx, ry, rz)``: mm and radians, ``R = Rz Ry Rx``.

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    p = as_array(p, "pose")
    if p.ndim == 0 or p.shape[-1] != 6:
        raise ShapeError(f"pose must have shape (..., 6) = (x, y, z, rx, ry, rz), got {p.shape}.")
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = rpy_to_matrix(p[..., 3:])
    T[..., :3, 3] = p[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose(T) -> np.ndarray:
    """6-D pose ``(x, y, z, rx, ry, rz)`` of a homogeneous transform.

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)

    Returns
    -------
    ndarray, shape (..., 6)
        mm and radians; inverse of :func:`pose_to_matrix` (away from
        ``|ry| = pi/2``).
    """
    T = as_array(T, "T")
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ShapeError(f"T must have shape (..., 4, 4), got {T.shape}.")
    return np.concatenate([T[..., :3, 3], matrix_to_rpy(T)], axis=-1)


def invert_transform(T) -> np.ndarray:
    """Inverse of rigid transforms, ``[R t] -> [R^T, -R^T t]``.

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    T = as_array(T, "T")
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ShapeError(f"T must have shape (..., 4, 4), got {T.shape}.")
    Ti = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Ti[..., 3, 3] = 1.0
    return Ti


def transform_points(T, points) -> np.ndarray:
    """Apply transforms to points.

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)
    points : array_like, shape (..., 3)
        Broadcast against ``T``'s leading axes.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    T = as_array(T, "T")
    points = as_array(points, "points")
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ShapeError(f"T must have shape (..., 4, 4), got {T.shape}.")
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ShapeError(f"points must have shape (..., 3), got {points.shape}.")
    return np.einsum("...ij,...j->...i", T[..., :3, :3], points) + T[..., :3, 3]


def rotation_angle(R1, R2=None) -> np.ndarray:
    """Angle (radians) of the rotation ``R1^T R2`` (or of ``R1`` alone).

    Parameters
    ----------
    R1, R2 : array_like, shape (..., 3, 3) or (..., 4, 4)

    Returns
    -------
    ndarray, shape (...)
        In [0, pi].
    """
    R1 = as_array(R1, "R1")[..., :3, :3]
    R = R1 if R2 is None else np.swapaxes(R1, -1, -2) @ as_array(R2, "R2")[..., :3, :3]
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    # atan2 form stays accurate near 0 and pi
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.linalg.norm(w, axis=-1) / 2.0
    return np.arctan2(s, c)


def check_transform(T, name: str = "T", *, batch: bool = False, tol: float = 1e-6) -> np.ndarray:
    """Validate rigid homogeneous transforms.

    Parameters
    ----------
    T : array_like, shape (4, 4) or, with ``batch=True``, (P, 4, 4)
    name : str
        Input name used in messages.
    batch : bool
        Accept a leading batch axis.
    tol : float
        Tolerance on ``R^T R = I``, ``det R = 1`` and the last row ``(0, 0, 0, 1)``.

    Returns
    -------
    ndarray
        ``T`` as a float array.
    """
    T = as_array(T, name)
    ok_shape = T.shape == (4, 4) or (batch and T.ndim == 3 and T.shape[1:] == (4, 4))
    if not ok_shape:
        want = "(4, 4) or (P, 4, 4)" if batch else "(4, 4)"
        raise ShapeError(f"{name} must be a homogeneous transform of shape {want}, got {T.shape}.")
    R = T[..., :3, :3]
    err_orth = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max()
    err_det = np.abs(np.linalg.det(R) - 1.0).max()
    err_row = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max()
    if err_orth > tol or err_det > tol or err_row > tol:
        raise DataError(
            f"{name} is not a rigid transform (orthonormality error {err_orth:.2g}, det error "
            f"{err_det:.2g}, last-row error {err_row:.2g}); build it with "
            "robocal.kinematics.frames.pose_to_matrix."
        )
    return T
