"""robocal.calibrate: what a user calls on their own robot."""

from .geometric import GeometricCalibrator, load_calibration

__all__ = ["GeometricCalibrator", "load_calibration"]
