"""Tasks: :class:`Task`, :func:`task_seed`, :func:`parse_seeds` (what a sweep is made of).

A sweep is a list of independent tasks, each with a unique key that says
what it computes (``"protocol/case=3/method=mrbmo"``); :func:`check_tasks`
enforces that. This module describes tasks and imports no executor: the
executors (:mod:`robocal.parallel.executor`) run the calls of
:meth:`Task.call`, and :func:`robocal.parallel.run_tasks`
(:mod:`robocal.parallel.sweep`) runs a sweep with its store.

Seeds: a task's seed is an argument of the task, chosen by the caller from the
configuration seed and the task's place in the sweep (an experiment keeps its
documented rule, e.g. ``1000 seed + case``), or :func:`task_seed` of the
configuration seed and the task key. It never depends on the worker, the
executor or the order in which tasks finish.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from typing import Callable, Iterable

from ..errors import DataError, DuplicateNameError

__all__ = ["Task", "task_seed", "parse_seeds", "check_tasks"]


@dataclass(frozen=True, eq=False)
class Task:
    """One unit of a sweep.

    Attributes
    ----------
    key : str
        Unique within the sweep; names the task in the store, in progress and in errors.
    fn : callable
        A module-level function (workers import it by name); returns what :func:`robocal.parallel.codec.encode`
        accepts (numbers, strings, lists, tuples, dicts, numpy arrays).
    args, kwargs : tuple, dict
        Its arguments (the task's seed among them).
    threads : int
        Torch and BLAS threads the task runs with (default 1: same numbers on every worker).
    """

    key: str
    fn: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    threads: int = 1

    def call(self) -> tuple:
        """The call an executor runs: ``(key, fn, args, kwargs, threads)`` (see :meth:`robocal.parallel.Executor.run`)."""
        return (self.key, self.fn, tuple(self.args), dict(self.kwargs), int(self.threads))


def check_tasks(tasks: Iterable[Task]) -> list[Task]:
    """``tasks`` as a list, checked: every one a :class:`Task`, no key twice.

    Raises
    ------
    DataError
        Something that is not a Task.
    DuplicateNameError
        Two tasks share a key.
    """
    tasks = list(tasks)
    seen = set()
    for t in tasks:
        if not isinstance(t, Task):
            raise DataError(f"run_tasks takes Task objects, got {type(t).__name__}.")
        if t.key in seen:
            raise DuplicateNameError(f"two tasks of one sweep share the key {t.key!r}; every task needs its own key.")
        seen.add(t.key)
    return tasks


def task_seed(seed: int, key: str) -> int:
    """A seed in [0, 2**31 - 1) for task ``key`` of a sweep run with configuration seed ``seed``.

    SHA-256 of ``"seed|key"``: the same on every machine and Python (no ``hash()`` salt), different for
    every key, and independent of the worker and the order of execution.
    """
    digest = hashlib.sha256(f"{int(seed)}|{key}".encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") % (2**31 - 1)


def parse_seeds(text: str | Iterable[int]) -> list[int]:
    """``"0-9"``, ``"0,3,7"`` or ``"0-4,10"`` (or a sequence of ints) -> distinct seeds in the order given.

    Raises
    ------
    DataError
        Anything else, with an example of what is accepted.
    """
    if not isinstance(text, str):
        out = [int(s) for s in text]
    else:
        out = []
        for part in filter(None, (p.strip() for p in text.split(","))):
            m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
            if not m:
                raise DataError(f"--seeds {text!r}: {part!r} is not a seed or a range; write e.g. 0-9 or 0,3,7 or 0-4,10.")
            lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
            if hi < lo:
                raise DataError(f"--seeds {text!r}: the range {part!r} runs backwards; write {hi}-{lo}.")
            out.extend(range(lo, hi + 1))
    if not out:
        raise DataError(f"--seeds {text!r} names no seed; write e.g. 0-9.")
    if any(s < 0 for s in out):
        raise DataError(f"--seeds {text!r}: seeds must be >= 0.")
    dup = sorted({s for s in out if out.count(s) > 1})
    if dup:
        raise DataError(f"--seeds {text!r} names seed(s) {dup} more than once.")
    return out
