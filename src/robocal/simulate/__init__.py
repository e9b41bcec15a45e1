"""robocal.simulate: digital twin (geometric + non-geometric errors + noise), sampling plans, dataset writer."""

from .._lazy import lazy_exports

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "dataset": ["MEASURED_COLUMNS", "simulate_dataset"],
    "sampling": ["finite_limits", "ik_dls", "sample_cartesian", "sample_joints"],
    "twin": ["GRAVITY", "TwinRobot", "make_twin"],
}

__all__ = [
    "TwinRobot", "make_twin", "GRAVITY", "sample_joints", "sample_cartesian", "ik_dls", "finite_limits",
    "simulate_dataset", "MEASURED_COLUMNS",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
