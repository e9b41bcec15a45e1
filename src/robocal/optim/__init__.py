"""robocal.optim."""
