"""robocal.measure."""
