# robocal robot file, generated from robocal.kinematics.catalog.g3zi() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: dh
name: g3zi
angle_unit: deg
length_unit: mm
description: hydraulic rock-drilling arm, 5R + 2P (boom d3, feed d7); q3, q7 in mm; link masses 1500, 600, 1400, 300, 250, 250, 700 kg with centres of mass at the DH segment middles
source: seed 003, Table 1 (DH and joint ranges); reading per ALGORITHMS.md; link masses assumed (the g3zi experiment's default), centres at segment middles (an approximation)
joints:
  - {theta: 0.0, d: 0.0, a: 200.0, alpha: -90.0, type: R, limits: [-40.0, 40.0], mass: 1500.0, com: [-100.0, 0.0, 0.0]}
  - {theta: 90.0, d: 0.0, a: -35.0, alpha: 90.0, type: R, limits: [-50.0, 40.0], mass: 600.0, com: [17.5, 0.0, 0.0]}
  - {theta: 90.0, d: 4297.0, a: 0.0, alpha: 0.0, type: P, limits: [0.0, 2200.0], mass: 1400.0, com: [0.0, 0.0, -2148.5]}
  - {theta: 90.0, d: 0.0, a: 0.0, alpha: 90.0, type: R, limits: [-180.0, 180.0], mass: 300.0, com: [0.0, 0.0, 0.0]}
  - {theta: 90.0, d: 650.0, a: 80.0, alpha: 90.0, type: R, limits: [-130.0, 130.0], mass: 250.0, com: [-40.0, -325.0, 0.0]}
  - {theta: 90.0, d: 679.5, a: 241.0, alpha: 90.0, type: R, limits: [-12.0, 58.0], mass: 250.0, com: [-120.5, -339.75, 0.0]}
  - {theta: 0.0, d: 3058.0, a: 0.0, alpha: 0.0, type: P, limits: [0.0, 1600.0], mass: 700.0, com: [0.0, 0.0, -1529.0]}
