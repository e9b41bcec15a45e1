"""robocal.experiments."""
