"""robocal.kinematics: batched serial (DH / modified DH), general-chain and Delta kinematics, frames,
URDF and robot-file readers.

Units: mm and radians (readers convert declared file units, and URDF metres, once).
See :mod:`robocal.kinematics.serial` for the DH conventions and :mod:`robocal.kinematics.frames` for pose conventions.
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

# --- general chains, URDF and robot files -----------------------------------
from .chain import Chain, ChainPass, Joint  # noqa: E402
from .layout import ParamLayout  # noqa: E402
from .robotfile import catalog_file, export_catalog, load_robot_file, save_robot_file  # noqa: E402
from .urdf import load_urdf, urdf_tree  # noqa: E402

__all__ += ["Chain", "ChainPass", "Joint", "ParamLayout", "load_urdf", "urdf_tree", "load_robot_file",
            "save_robot_file", "export_catalog", "catalog_file"]

# --- link inertials (masses and centres of mass carried by robots) ------------
from .inertial_frames import link_frames, transfer_inertials  # noqa: E402
from .inertials import check_link_inertials  # noqa: E402

__all__ += ["check_link_inertials", "link_frames", "transfer_inertials"]
