# robocal robot file, generated from robocal.kinematics.catalog.ur10() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: dh
name: ur10
angle_unit: deg
length_unit: mm
description: Universal Robots UR10 collaborative 6R, 10 kg, 1300 mm reach
source: Universal Robots published nominal DH parameters (UR10)
joints:
  - {theta: 0.0, d: 127.3, a: 0.0, alpha: 90.0, type: R, limits: [-360.0, 360.0]}
  - {theta: 0.0, d: 0.0, a: -612.0, alpha: 0.0, type: R, limits: [-360.0, 360.0]}
  - {theta: 0.0, d: 0.0, a: -572.3, alpha: 0.0, type: R, limits: [-360.0, 360.0]}
  - {theta: 0.0, d: 163.941, a: 0.0, alpha: 90.0, type: R, limits: [-360.0, 360.0]}
  - {theta: 0.0, d: 115.7, a: 0.0, alpha: -90.0, type: R, limits: [-360.0, 360.0]}
  - {theta: 0.0, d: 92.2, a: 0.0, alpha: 0.0, type: R, limits: [-360.0, 360.0]}
