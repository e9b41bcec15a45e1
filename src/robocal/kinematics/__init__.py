"""robocal.kinematics: batched serial (DH / modified DH), general-chain and Delta kinematics, frames,
URDF and robot-file readers.

Units: mm and radians (readers convert declared file units, and URDF metres, once).
See :mod:`robocal.kinematics.serial` for the DH conventions and :mod:`robocal.kinematics.frames` for pose conventions.
"""

from .._lazy import lazy_exports

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27); the
#: function export_catalog shares its name with the script robocal.kinematics.export_catalog, which
#: only ``python -m`` runs
_EXPORTS = {
    "frames": [
        "check_transform", "invert_transform", "matrix_to_pose", "matrix_to_rpy", "pose_to_matrix",
        "rotation_angle", "rotx", "roty", "rotz", "rpy_to_matrix", "transform_points", "transl",
    ],
    "serial": ["SerialRobot", "fk_frames", "fk_positions", "param_jacobian"],
    "delta": ["ERROR_PARAM_NAMES", "DeltaErrors", "DeltaRobot", "DeltaWorkspace", "default_delta"],
    "chain": ["Chain", "ChainPass", "Joint"],
    "layout": ["ParamLayout"],
    "robotfile": ["catalog_file", "export_catalog", "load_robot_file", "save_robot_file"],
    "urdf": ["load_urdf", "urdf_tree"],
    "inertial_frames": ["link_frames", "transfer_inertials"],
    "inertials": ["check_link_inertials"],
}

__all__ = [
    "SerialRobot", "fk_frames", "fk_positions", "param_jacobian", "check_transform", "invert_transform",
    "matrix_to_pose", "matrix_to_rpy", "pose_to_matrix", "rotation_angle", "rotx", "roty", "rotz",
    "rpy_to_matrix", "transform_points", "transl", "DeltaRobot", "DeltaErrors", "DeltaWorkspace",
    "default_delta", "ERROR_PARAM_NAMES", "Chain", "ChainPass", "Joint", "ParamLayout", "load_urdf",
    "urdf_tree", "load_robot_file", "save_robot_file", "export_catalog", "catalog_file",
    "check_link_inertials", "link_frames", "transfer_inertials",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
