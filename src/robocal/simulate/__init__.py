"""robocal.simulate: digital twin (geometric + non-geometric errors + noise), sampling plans, dataset writer."""

from .dataset import MEASURED_COLUMNS, simulate_dataset
from .sampling import finite_limits, ik_dls, sample_cartesian, sample_joints
from .twin import GRAVITY, TwinRobot, make_twin

__all__ = [
    "TwinRobot",
    "make_twin",
    "GRAVITY",
    "sample_joints",
    "sample_cartesian",
    "ik_dls",
    "finite_limits",
    "simulate_dataset",
    "MEASURED_COLUMNS",
]
