# robocal robot file, generated from robocal.kinematics.catalog.heavy6() by
# `python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.
format: robocal.robot
version: 1
kind: dh
name: heavy6
angle_unit: deg
length_unit: mm
description: 6R heavy-duty robot, 100 kg class, 3.5 m reach (stands for seed 004's BRTIRUS3511A); link masses 300, 250, 150, 40, 20, 10 kg with centres of mass at the DH segment middles
source: representative DH sized to seed 004's stated reach (3500 mm) and initial height (2227 mm); link masses assumed, centres at segment middles (an approximation)
joints:
  - {theta: 0.0, d: 645.0, a: 350.0, alpha: -90.0, type: R, limits: [-170.0, 170.0], mass: 300.0, com: [-175.0, 322.5, 0.0]}
  - {theta: -90.0, d: 0.0, a: 1500.0, alpha: 0.0, type: R, limits: [-65.0, 85.0], mass: 250.0, com: [-750.0, 0.0, 0.0]}
  - {theta: 0.0, d: 0.0, a: 82.0, alpha: -90.0, type: R, limits: [-180.0, 70.0], mass: 150.0, com: [-41.0, 0.0, 0.0]}
  - {theta: 0.0, d: 1650.0, a: 0.0, alpha: 90.0, type: R, limits: [-300.0, 300.0], mass: 40.0, com: [0.0, -825.0, 0.0]}
  - {theta: 0.0, d: 0.0, a: 0.0, alpha: -90.0, type: R, limits: [-130.0, 130.0], mass: 20.0, com: [0.0, 0.0, 0.0]}
  - {theta: 0.0, d: 240.0, a: 0.0, alpha: 0.0, type: R, limits: [-360.0, 360.0], mass: 10.0, com: [0.0, 0.0, -120.0]}
