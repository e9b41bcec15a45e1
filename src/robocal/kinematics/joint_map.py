"""Controller joints -> kinematic joints: the joint coupling matrix and mimic joints.

A robot's controller reports (and is commanded in) *controller joints*
``q_ctrl`` (M, n); its kinematics needs *kinematic joints*
``q_kin = q_ctrl @ C.T`` where ``C`` is the (n, n) **coupling** matrix
(``kinematic joints = coupling @ controller joints``): FANUC's J2/J3
interaction is ``q3_kin = q3 + q2``, i.e. ``C = I`` with ``C[2, 1] = 1``; a
wrist's coupled gears give off-diagonal entries in the wrist rows. Entries
are per unit: rad per rad, mm per mm, and mm per rad (or rad per mm) where a
prismatic joint is driven by a revolute motor (a SCARA's ball-screw spline).

A chain's **mimic joint** (URDF ``<mimic joint="leader" multiplier="m"
offset="o"/>``) has no value of its own: its kinematic value is
``m * q_leader + o``. :class:`~robocal.kinematics.chain.Chain` compiles both
into one affine map from the controller joints to the values of all its joint
frames, ``q_frames = q_ctrl @ A.T + b`` with ``A = S @ C`` (``S`` puts each
independent joint on its frame and each mimic frame on ``m`` times its
leader's, ``b`` the mimic offsets), so forward kinematics, every Jacobian and
every caller (simulate, calibrate, compensate, plan, export) speak
controller joints. Joint Jacobians chain-rule through the map:
``J_ctrl = J_frames @ A``. Parameter Jacobians (w.r.t. the geometry) are
unaffected.

This module only validates; the robots apply the map
(:class:`~robocal.kinematics.SerialRobot`,
:class:`~robocal.kinematics.chain.Chain`).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ShapeError

__all__ = ["check_coupling", "apply_coupling"]

#: smallest singular value of a coupling matrix, relative to its largest, that is still invertible
_SINGULAR_RTOL = 1e-10


def check_coupling(coupling, n: int, name: str = "robot") -> np.ndarray | None:
    """Validate a joint coupling matrix: ``None`` or an invertible finite (n, n) array.

    Parameters
    ----------
    coupling : array_like, shape (n, n), or None
        ``kinematic joints = coupling @ controller joints`` (rad / mm per unit).
    n : int
        Number of (independent) joints.
    name : str
        The robot's name, for messages.

    Returns
    -------
    ndarray, shape (n, n), read-only, or None

    Raises
    ------
    ShapeError
        Not an (n, n) matrix.
    DataError
        Not numbers, NaN or infinite entries (named by row and column), or a
        singular matrix (controller joints could not be recovered).
    """
    if coupling is None:
        return None
    try:
        C = np.array(coupling, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{name}: coupling must be an ({n}, {n}) matrix of numbers (kinematic joints = coupling @ "
                        f"controller joints), got {coupling!r}.") from None
    if C.shape != (n, n):
        raise ShapeError(f"{name}: coupling must be an ({n}, {n}) matrix (one row per kinematic joint, one column per "
                         f"controller joint; kinematic joints = coupling @ controller joints), got shape {C.shape}.")
    bad = np.argwhere(~np.isfinite(C))
    if bad.size:
        cells = ", ".join(f"[{i + 1}, {j + 1}]" for i, j in bad[:8]) + (", ..." if len(bad) > 8 else "")
        raise DataError(f"{name}: coupling has {len(bad)} NaN or infinite entr{'y' if len(bad) == 1 else 'ies'} "
                        f"(row, column {cells}); give a finite number in every cell (0 where joints do not couple).")
    s = np.linalg.svd(C, compute_uv=False)
    if s[-1] <= _SINGULAR_RTOL * max(s[0], 1.0):
        rank = int(np.sum(s > _SINGULAR_RTOL * max(s[0], 1.0)))
        raise DataError(f"{name}: coupling is singular (rank {rank} of {n}, smallest singular value {s[-1]:.3g}): "
                        "two controller joints would give the same kinematic joints; an identity diagonal plus the "
                        "coupled terms (e.g. [[1, 0], [1, 1]] for q2_kin = q2 + q1) is invertible.")
    C.setflags(write=False)
    return C


def apply_coupling(q: np.ndarray, coupling: np.ndarray | None) -> np.ndarray:
    """Kinematic joints ``q @ coupling.T`` (M, n) of controller joints ``q`` (M, n); ``q`` itself without coupling."""
    if coupling is None:
        return q
    return q @ coupling.T
