"""robocal.simulate."""
