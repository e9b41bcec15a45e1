"""Where the sweep being run sends its tasks: the executor and the resume setting in scope.

Experiments keep one ``run(config, out_dir, *, reporter)`` signature; the table
entry (:meth:`robocal.experiments.base.Experiment.run`, ``executor=``,
``resume=``) and the CLI put their choice in scope with :func:`sweep_settings`,
and an experiment that runs its cases as tasks reads it with
:func:`current_executor` and :func:`resume_enabled`. The scope is a context
variable: it does not leak into other threads, and a worker process starts
with the default (serial, no store), so a task never spreads further tasks.
"""

from __future__ import annotations

import contextvars
from contextlib import contextmanager

from .executor import Executor, SerialExecutor

__all__ = ["sweep_settings", "current_executor", "resume_enabled"]

_SCOPE: contextvars.ContextVar = contextvars.ContextVar("robocal_parallel_scope", default=(None, False))


@contextmanager
def sweep_settings(executor: Executor | None = None, resume: bool = False):
    """``with sweep_settings(executor, resume=True): experiment.run(...)``: the executor (None: serial) and
    whether finished tasks are kept in, and read back from, the output folder."""
    token = _SCOPE.set((executor, bool(resume)))
    try:
        yield
    finally:
        _SCOPE.reset(token)


def current_executor() -> Executor:
    """The executor in scope (a :class:`SerialExecutor` when none is)."""
    ex = _SCOPE.get()[0]
    return ex if ex is not None else SerialExecutor()


def resume_enabled() -> bool:
    """Whether the sweep in scope keeps and reuses finished tasks (``OUT/tasks``)."""
    return bool(_SCOPE.get()[1])
