"""robocal.kinematics."""
