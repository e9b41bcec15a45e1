"""Sweeps: :func:`run_tasks` runs a list of :class:`~robocal.parallel.Task` on an executor, with a store.

:func:`run_tasks` takes what a :class:`~robocal.parallel.TaskStore` already
holds, runs the rest on an :class:`~robocal.parallel.Executor`, stores each
result the moment it arrives and returns all results in task order, every one
of them decoded from the same bytes (:mod:`robocal.parallel.codec`) whether it
was computed now, elsewhere, or before an interruption.

Above :mod:`.tasks` (what a task is) and :mod:`.executor` (what runs it); see
:mod:`.tasks` for the seed rules.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from . import codec
from .executor import Executor, SerialExecutor
from .store import TaskStore
from .tasks import Task, check_tasks

__all__ = ["run_tasks"]


def run_tasks(tasks: Sequence[Task], *, executor: Executor | None = None, store: TaskStore | None = None,
              on_result: Callable[[Task, Any], None] | None = None) -> list:
    """Run a sweep: stored results are reused, the rest computed on ``executor`` and stored as they finish.

    Parameters
    ----------
    tasks : sequence of Task
        Keys must be unique.
    executor : Executor, optional
        Default :class:`~robocal.parallel.SerialExecutor`.
    store : TaskStore, optional
        Where finished tasks are kept (resumable sweeps); None keeps nothing.
    on_result : callable, optional
        ``on_result(task, result)`` in this process for every task, stored ones first (in task order), then
        as computed tasks finish (progress bars, log lines).

    Returns
    -------
    list
        One result per task, in the order of ``tasks``.

    Raises
    ------
    TaskError
        A task raised (its key and exception are named); the tasks finished before are stored.
    """
    tasks = check_tasks(tasks)
    ex = executor if executor is not None else SerialExecutor()
    results: list = [None] * len(tasks)
    todo = []
    for i, t in enumerate(tasks):
        payload = store.get_payload(t.key) if store is not None else None
        if payload is None:
            todo.append(i)
            continue
        results[i] = codec.loads(payload)
        store.reused += 1
        if on_result is not None:
            on_result(t, results[i])
    if not todo:
        return results

    def done(j: int, payload: bytes) -> None:
        i = todo[j]
        if store is not None:
            store.put(tasks[i].key, payload)
            store.computed += 1
        results[i] = codec.loads(payload)
        if on_result is not None:
            on_result(tasks[i], results[i])

    ex.run([tasks[i].call() for i in todo], done)
    return results
