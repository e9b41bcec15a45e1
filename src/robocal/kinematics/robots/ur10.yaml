# robocal robot file, generated from robocal.kinematics.catalog.ur10() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: dh
name: ur10
angle_unit: deg
length_unit: mm
description: Universal Robots UR10 collaborative 6R, 10 kg, 1300 mm reach; link masses 7.778, 12.93, 3.87, 1.96, 1.96, 0.202 kg with centres of mass at the DH segment middles
source: Universal Robots published nominal DH parameters (UR10); link masses of the ROS-Industrial ur_description UR10 model, centres at segment middles (an approximation)
joints:
  - {theta: 0.0, d: 127.3, a: 0.0, alpha: 90.0, type: R, limits: [-360.0, 360.0], mass: 7.778, com: [0.0, -63.65, 0.0]}
  - {theta: 0.0, d: 0.0, a: -612.0, alpha: 0.0, type: R, limits: [-360.0, 360.0], mass: 12.93, com: [306.0, 0.0, 0.0]}
  - {theta: 0.0, d: 0.0, a: -572.3, alpha: 0.0, type: R, limits: [-360.0, 360.0], mass: 3.87, com: [286.15, 0.0, 0.0]}
  - {theta: 0.0, d: 163.941, a: 0.0, alpha: 90.0, type: R, limits: [-360.0, 360.0], mass: 1.96, com: [0.0, -81.9705, 0.0]}
  - {theta: 0.0, d: 115.7, a: 0.0, alpha: -90.0, type: R, limits: [-360.0, 360.0], mass: 1.96, com: [0.0, 57.85, 0.0]}
  - {theta: 0.0, d: 92.2, a: 0.0, alpha: 0.0, type: R, limits: [-360.0, 360.0], mass: 0.202, com: [0.0, 0.0, -46.1]}
