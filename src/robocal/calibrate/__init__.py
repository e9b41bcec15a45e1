"""robocal.calibrate: what a user calls on their own robot."""

from .compensate import ErrorCompensator, cross_validate_compensator, read_model_meta
from .export import (EXPORT_FORMATS, calibrated_model, export_calibration, export_dh, export_parameters_csv,
                     export_ur_params, export_urdf, fit_dh, parameter_table, ur_kinematics)
from .delta import DeltaCalibrator, DeltaCompensator
from .delta_runner import (correct_delta_commands, register_delta_calibration, run_delta_calibration,
                           simulate_delta_dataset)
from .geometric import GeometricCalibrator, load_calibration, new_session_residuals
from .residual import ResidualModel
from .ik import JointBranch, LearnedIK, branch_ik, branch_joints, ik_dls, linear_branch, pose_features, run_learned_ik
from .plan import CRITERIA as PLAN_CRITERIA, Instrument, PosePlan, plan_poses, pose_criteria, write_plan

__all__ = ["GeometricCalibrator", "load_calibration", "new_session_residuals", "ErrorCompensator", "read_model_meta",
           "cross_validate_compensator", "export_calibration",
           "ResidualModel",
           "calibrated_model", "export_urdf", "export_dh", "fit_dh", "export_ur_params", "ur_kinematics",
           "parameter_table", "export_parameters_csv", "EXPORT_FORMATS",
           "DeltaCalibrator", "DeltaCompensator", "run_delta_calibration", "simulate_delta_dataset",
           "correct_delta_commands", "register_delta_calibration",
           "LearnedIK", "run_learned_ik", "ik_dls", "branch_ik", "branch_joints", "JointBranch", "linear_branch",
           "pose_features"]
__all__ += ["plan_poses", "PosePlan", "Instrument", "write_plan", "pose_criteria", "PLAN_CRITERIA"]

from .physics import PhysicsRobot, gravity_torques, segment_inertials

__all__ += ["PhysicsRobot", "gravity_torques", "segment_inertials"]

from .report_inputs import calibration_report_inputs  # noqa: E402

__all__ += ["calibration_report_inputs"]
