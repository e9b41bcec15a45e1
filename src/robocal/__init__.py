"""robocal: kinematic calibration and error compensation for industrial robots."""

__version__ = "0.1.0"
