"""robocal.calibrate."""
