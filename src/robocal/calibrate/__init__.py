"""robocal.calibrate: what a user calls on their own robot."""

from .compensate import ErrorCompensator, read_model_meta
from .geometric import GeometricCalibrator, load_calibration

__all__ = ["GeometricCalibrator", "load_calibration", "ErrorCompensator", "read_model_meta"]
