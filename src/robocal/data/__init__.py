"""Bundled datasets, table readers and seeded splitters."""

from .readers import read_table
from .robotcali import RobotCali, load_robotcali, runs_from_joints
from .splits import SPLITS, grouped_kfold, kfold, protocol_cases, random_split

__all__ = [
    "read_table",
    "RobotCali",
    "load_robotcali",
    "runs_from_joints",
    "random_split",
    "kfold",
    "grouped_kfold",
    "protocol_cases",
    "SPLITS",
]
