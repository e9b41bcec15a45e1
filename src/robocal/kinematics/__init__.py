"""robocal.kinematics: batched serial (DH / modified DH) and Delta kinematics, frames.

Units: mm and radians. See :mod:`robocal.kinematics.serial` for the DH
conventions and :mod:`robocal.kinematics.frames` for pose conventions.
"""

from .frames import (
    check_transform,
    invert_transform,
    matrix_to_pose,
    matrix_to_rpy,
    pose_to_matrix,
    rotation_angle,
    rotx,
    roty,
    rotz,
    rpy_to_matrix,
    transform_points,
    transl,
)
from .serial import SerialRobot, fk_frames, fk_positions, param_jacobian

__all__ = [
    "SerialRobot",
    "fk_frames",
    "fk_positions",
    "param_jacobian",
    "check_transform",
    "invert_transform",
    "matrix_to_pose",
    "matrix_to_rpy",
    "pose_to_matrix",
    "rotation_angle",
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "transform_points",
    "transl",
]

# --- Delta robot (owned by the Delta helper; imported if present) ---------
from .delta import ERROR_PARAM_NAMES, DeltaErrors, DeltaRobot, DeltaWorkspace, default_delta  # noqa: E402

__all__ += ["DeltaRobot", "DeltaErrors", "DeltaWorkspace", "default_delta", "ERROR_PARAM_NAMES"]
