"""robocal.parallel: one executor layer for sweeps, fleets and tuning.

Serial by default; a Dask local cluster (``workers=N``, the CLI's ``--workers N``)
or an existing Dask cluster (``scheduler=ADDRESS``, ``--scheduler``) when one
machine is not enough. Sweeps are lists of keyed :class:`Task` objects run by
:func:`run_tasks`; finished tasks are kept in a :class:`TaskStore` in the output
folder, so an interrupted sweep resumes where it stopped. Seeds come from the
task, never from the worker, and every result passes through the same exact
serialisation (:mod:`robocal.parallel.codec`), so serial and distributed runs
give the same numbers. See ``docs/scale_out.md``.
"""

from .._lazy import lazy_exports

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "codec": ["UnsupportedResultError"],
    "executor": [
        "ClusterError", "DaskExecutor", "Executor", "SerialExecutor", "TaskError", "execute", "inner_executor",
        "make_executor",
    ],
    "settings": ["current_executor", "resume_enabled", "sweep_settings"],
    "store": ["TaskStore", "fingerprint", "sweep_store"],
    "tasks": ["Task", "parse_seeds", "task_seed"],
    "sweep": ["run_tasks"],
    "fleet": ["FLEET_COLUMNS", "calibrate_fleet", "calibration_kwargs", "read_manifest"],
}

__all__ = [
    "Task", "run_tasks", "task_seed", "parse_seeds", "Executor", "SerialExecutor", "DaskExecutor",
    "make_executor", "inner_executor", "execute", "TaskError", "ClusterError", "TaskStore", "sweep_store",
    "fingerprint", "UnsupportedResultError", "calibrate_fleet", "read_manifest", "calibration_kwargs",
    "FLEET_COLUMNS", "sweep_settings", "current_executor", "resume_enabled",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
