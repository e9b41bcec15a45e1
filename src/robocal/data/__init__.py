"""robocal.data."""
