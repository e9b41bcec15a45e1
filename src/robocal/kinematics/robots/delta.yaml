# robocal robot file, generated from robocal.kinematics.catalog.delta() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: delta
name: delta
angle_unit: deg
length_unit: mm
R: 200.0
r: 50.0
La: 400.0
Lb: 950.0
phi: [0.0, 120.0, 240.0]
limits: [[-40.0, 90.0], [-40.0, 90.0], [-40.0, 90.0]]
workspace: {radius: 300.0, z_min: -1100.0, z_max: -800.0}
