"""robocal.calibrate."""

from .compensate import ErrorCompensator, read_model_meta

__all__ = ["ErrorCompensator", "read_model_meta"]
