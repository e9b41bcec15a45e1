"""Bundled datasets, table readers and seeded splitters."""

from .._lazy import lazy_exports

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "readers": ["read_table"],
    "robotcali": ["RobotCali", "load_robotcali", "runs_from_joints"],
    "splits": ["SPLITS", "grouped_kfold", "kfold", "protocol_cases", "random_split"],
}

__all__ = [
    "read_table", "RobotCali", "load_robotcali", "runs_from_joints", "random_split", "kfold", "grouped_kfold",
    "protocol_cases", "SPLITS",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
