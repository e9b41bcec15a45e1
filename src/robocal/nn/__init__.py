"""robocal.nn."""
