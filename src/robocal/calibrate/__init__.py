"""robocal.calibrate: what a user calls on their own robot."""

from .._lazy import lazy_exports

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "compensate": ["ErrorCompensator", "cross_validate_compensator", "read_model_meta"],
    "export": [
        "EXPORT_FORMATS", "calibrated_model", "export_calibration", "export_dh", "export_parameters_csv",
        "export_ur_params", "export_urdf", "fit_dh", "parameter_table", "ur_kinematics",
    ],
    "delta": ["DeltaCalibrator", "DeltaCompensator"],
    "delta_runner": [
        "correct_delta_commands", "register_delta_calibration", "run_delta_calibration",
        "simulate_delta_dataset",
    ],
    "geometric": ["GeometricCalibrator", "load_calibration", "new_session_residuals"],
    "residual": ["ResidualModel"],
    "ik": [
        "JointBranch", "LearnedIK", "branch_ik", "branch_joints", "ik_dls", "linear_branch", "pose_features",
        "run_learned_ik",
    ],
    "plan": ["PLAN_CRITERIA:CRITERIA", "Instrument", "PosePlan", "plan_poses", "pose_criteria", "write_plan"],
    "physics": ["PhysicsRobot", "gravity_torques", "segment_inertials"],
    "report_inputs": ["calibration_report_inputs"],
}

__all__ = [
    "GeometricCalibrator", "load_calibration", "new_session_residuals", "ErrorCompensator", "read_model_meta",
    "cross_validate_compensator", "export_calibration", "ResidualModel", "calibrated_model", "export_urdf",
    "export_dh", "fit_dh", "export_ur_params", "ur_kinematics", "parameter_table", "export_parameters_csv",
    "EXPORT_FORMATS", "DeltaCalibrator", "DeltaCompensator", "run_delta_calibration", "simulate_delta_dataset",
    "correct_delta_commands", "register_delta_calibration", "LearnedIK", "run_learned_ik", "ik_dls",
    "branch_ik", "branch_joints", "JointBranch", "linear_branch", "pose_features", "plan_poses", "PosePlan",
    "Instrument", "write_plan", "pose_criteria", "PLAN_CRITERIA", "PhysicsRobot", "gravity_torques",
    "segment_inertials", "calibration_report_inputs",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
