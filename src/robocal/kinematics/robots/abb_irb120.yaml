# robocal robot file, generated from robocal.kinematics.catalog.abb_irb120() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: dh
name: abb_irb120
angle_unit: deg
length_unit: mm
description: ABB IRB 120, 6R, 3 kg, 580 mm reach; tool point = flange centre; link masses 6, 7, 5, 4, 2, 1 kg (25 kg arm) with centres of mass at the DH segment middles
source: RobotCali SOURCE.md (DH checked against the data); ABB IRB 120 product specification (limits); link masses split from the stated 25 kg, centres at segment middles (an approximation, not ABB data)
joints:
  - {theta: 0.0, d: 290.0, a: 0.0, alpha: -90.0, type: R, limits: [-165.0, 165.0], mass: 6.0, com: [0.0, 145.0, 0.0]}
  - {theta: -90.0, d: 0.0, a: 270.0, alpha: 0.0, type: R, limits: [-110.0, 110.0], mass: 7.0, com: [-135.0, 0.0, 0.0]}
  - {theta: 0.0, d: 0.0, a: 70.0, alpha: -90.0, type: R, limits: [-110.0, 70.0], mass: 5.0, com: [-35.0, 0.0, 0.0]}
  - {theta: 0.0, d: 302.0, a: 0.0, alpha: 90.0, type: R, limits: [-160.0, 160.0], mass: 4.0, com: [0.0, -151.0, 0.0]}
  - {theta: 0.0, d: 0.0, a: 0.0, alpha: -90.0, type: R, limits: [-120.0, 120.0], mass: 2.0, com: [0.0, 0.0, 0.0]}
  - {theta: 0.0, d: 72.0, a: 0.0, alpha: 0.0, type: R, limits: [-400.0, 400.0], mass: 1.0, com: [0.0, 0.0, -36.0]}
