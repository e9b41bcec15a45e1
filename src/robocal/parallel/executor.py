"""Executors: where a sweep's tasks run (this process, a Dask local cluster, or an existing Dask cluster).

Three kinds, one interface (:class:`Executor`):

* :class:`SerialExecutor` (the default): tasks run one after another in this
  process.
* :class:`DaskExecutor` with ``workers=N``: a ``distributed.LocalCluster`` of N
  worker processes (one thread each) on this machine, started by the executor
  and stopped when it closes.
* :class:`DaskExecutor` with ``scheduler="tcp://host:8786"``: an existing Dask
  cluster (``dask scheduler`` plus ``dask worker`` processes on other
  machines, Kubernetes, SLURM via dask-jobqueue, ...). Its workers need the same
  robocal and torch installed; the output folder is written by this process
  (task results) and by the workers (files an experiment writes itself, e.g.
  each seed's folder of a ``--seeds`` sweep), so put it on a filesystem the
  workers share.

Every task runs through :func:`execute`, serial or not: torch and BLAS are
pinned to the task's thread count (1 by default) and the result is serialised
with :mod:`robocal.parallel.codec`, so the numbers are the same whatever runs
them. A task's seed travels with the task (see :func:`robocal.parallel.task_seed`);
nothing is derived from the worker.

A worker that dies (killed, out of memory) is replaced by Dask and its tasks run
again elsewhere; a task whose workers die ``allowed_failures`` times (Dask's
default 3) and a task that raises end the sweep with :class:`TaskError` naming
the task, after the tasks that finished are stored.
"""

from __future__ import annotations

import logging
import re
import uuid
import warnings
from typing import Callable, Sequence

from ..errors import RobocalError
from . import codec
from .tasks import Task, check_tasks

__all__ = ["Executor", "SerialExecutor", "DaskExecutor", "make_executor", "inner_executor", "execute", "TaskError",
           "ClusterError"]


class TaskError(RobocalError, RuntimeError):
    """A task of a sweep raised (or its workers kept dying); ``key`` names it and ``original`` is the exception."""

    def __init__(self, key: str, original: BaseException):
        self.key, self.original = key, original
        what = f"{type(original).__name__}: {original}"
        super().__init__(f"task {key!r} failed: {what}")


class ClusterError(RobocalError, ConnectionError):
    """A Dask cluster cannot be started or reached."""


def execute(fn: Callable, args: tuple, kwargs: dict, threads: int = 1, capture_warnings: bool = False):
    """Run one task with torch and BLAS pinned to ``threads`` threads; its result as codec bytes.

    Returns
    -------
    payload : bytes
        :func:`robocal.parallel.codec.dumps` of ``fn(*args, **kwargs)``.
    warned : list of (type, str)
        Warnings the task raised, when ``capture_warnings`` (a worker's warnings are re-issued by the client).
    """
    from threadpoolctl import threadpool_limits

    from ..nn import torch_threads

    warned = []
    with threadpool_limits(limits=int(threads)), torch_threads(int(threads)):
        if capture_warnings:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = fn(*args, **kwargs)
            warned = [(w.category, str(w.message)) for w in caught]
        else:
            result = fn(*args, **kwargs)
    return codec.dumps(result), warned


#: one call of a sweep: (key, fn, args, kwargs, threads)
Call = tuple


class Executor:
    """Runs calls and hands each result back as it finishes (see the module docstring).

    Attributes
    ----------
    kind : {"serial", "local", "scheduler"}
    n_workers : int
        Worker processes (1 for serial; for a scheduler, those connected when it was reached).
    """

    kind = "serial"
    n_workers = 1

    def run(self, calls: Sequence[Call], on_done: Callable[[int, bytes], None]) -> None:
        """Run ``calls``; call ``on_done(index, payload)`` in this process as each one finishes."""
        raise NotImplementedError

    def map(self, fn: Callable, arg_list: Sequence[tuple], *, keys: Sequence[str] | None = None,
            threads: int = 1) -> list:
        """``[fn(*args) for args in arg_list]``, each call one task on this executor, results in order.

        What the library layers below this one (``robocal.nn``, ``robocal.calibrate``) call when they are
        handed an executor (e.g. :func:`robocal.nn.ampso_tune`'s ``executor``): ``fn`` must be a module-level
        function, its results what :mod:`robocal.parallel.codec` encodes; ``keys`` name the tasks in errors
        (default ``"map/<i>"``).
        """
        arg_list = list(arg_list)
        keys = [f"map/{i}" for i in range(len(arg_list))] if keys is None else list(keys)
        if len(keys) != len(arg_list):
            raise ValueError(f"map got {len(arg_list)} argument tuples but {len(keys)} keys.")
        tasks = check_tasks(Task(k, fn, tuple(a), threads=int(threads)) for k, a in zip(keys, arg_list))
        results: list = [None] * len(tasks)

        def done(i: int, payload: bytes) -> None:
            results[i] = codec.loads(payload)

        self.run([t.call() for t in tasks], done)
        return results

    def describe(self) -> str:
        """One line for logs: what runs the tasks."""
        return "serial (this process)"

    def close(self) -> None:
        """Release the workers (a local cluster is stopped; an existing cluster is only disconnected)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """Tasks one after another in this process (the default)."""

    def run(self, calls, on_done) -> None:
        for i, (key, fn, args, kwargs, threads) in enumerate(calls):
            try:
                payload, _ = execute(fn, args, kwargs, threads)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001 - every task error is reported with its key
                raise TaskError(key, e) from e
            on_done(i, payload)


#: Dask settings of the local cluster's workers (for an existing cluster, set them where its workers start:
#: DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False; see docs/scale_out.md)
_WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                  "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def _dask_key(key: str) -> str:
    return f"robocal-{re.sub(r'[^A-Za-z0-9_.=-]+', '_', key)[:60]}-{uuid.uuid4().hex[:10]}"


def _run_on_client(client, calls, on_done) -> None:
    """Submit ``calls`` through ``client`` (each via :func:`execute`), hand results back as they finish; a failing
    task is a :class:`TaskError` naming it, and what is still pending is cancelled."""
    from distributed import as_completed

    index = {}
    for i, (key, fn, args, kwargs, threads) in enumerate(calls):
        f = client.submit(execute, fn, args, kwargs, threads, True, key=_dask_key(key), pure=False)
        index[f.key] = (i, key, f)
    pending = dict(index)
    try:
        for f in as_completed([v[2] for v in index.values()]):
            i, key, _ = index[f.key]
            try:
                payload, warned = f.result()
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001 - a task's own error or KilledWorker, named by its key
                raise TaskError(key, e) from e
            for category, message in warned:
                warnings.warn(message, category if isinstance(category, type) and issubclass(category, Warning)
                              else UserWarning, stacklevel=2)
            del pending[f.key]
            f.release()
            on_done(i, payload)
    finally:
        if pending:
            try:
                client.cancel([v[2] for v in pending.values()])
            except Exception:  # noqa: BLE001 - cancelling on the way out must not hide the real error
                pass


class DaskExecutor(Executor):
    """Tasks on Dask distributed workers: a local cluster (``workers=N``) or an existing one (``scheduler``).

    Parameters
    ----------
    workers : int, optional
        Worker processes of a ``LocalCluster`` started here (one thread each).
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); mutually exclusive with ``workers``.
    timeout : float
        Seconds to wait for the scheduler (and, for a local cluster, its workers).
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *, timeout: float = 60.0):
        if (workers is None) == (scheduler is None):
            raise ClusterError("DaskExecutor needs exactly one of workers=N (a local cluster) or "
                               "scheduler='tcp://host:8786' (an existing cluster).")
        from distributed import Client, LocalCluster

        self._cluster = None
        try:
            if scheduler is not None:
                self.kind, self.address = "scheduler", str(scheduler)
                self.client = Client(self.address, timeout=timeout)
            else:
                if int(workers) < 1:
                    raise ClusterError(f"workers must be >= 1, got {workers}; pass e.g. --workers 2.")
                self.kind = "local"
                import dask

                # measured here: one irb120 model task ran 3.1 s in-process, 12 s on a default worker, 6-7 s with
                # the worker's sampling profiler off and glibc's aggressive malloc trimming not forced
                with dask.config.set(_WORKER_CONFIG):
                    self._cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                                 dashboard_address=None, silence_logs=logging.CRITICAL)
                self.client = Client(self._cluster, timeout=timeout)
                self.address = self._cluster.scheduler_address
        except ClusterError:
            raise
        except (OSError, TimeoutError) as e:
            self.close()
            where = f"the Dask scheduler at {scheduler!r}" if scheduler else f"a local cluster of {workers} workers"
            raise ClusterError(f"cannot reach {where}: {e}. Check the address (tcp://HOST:PORT, default port 8786) "
                               "and that `dask scheduler` runs there, or use --workers N for a local cluster."
                               ) from None
        self.n_workers = len(self.client.scheduler_info().get("workers", {})) or int(workers or 0)

    def describe(self) -> str:
        if self.kind == "local":
            return f"Dask local cluster, {self.n_workers} worker processes ({self.address})"
        return f"Dask cluster at {self.address} ({self.n_workers} workers connected)"

    def worker_pids(self) -> dict:
        """Worker address -> process id (for tests and diagnostics)."""
        import os

        return self.client.run(os.getpid)

    def run(self, calls, on_done) -> None:
        _run_on_client(self.client, calls, on_done)

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self._cluster
        self.client, self._cluster = None, None
        if client is not None:
            try:
                client.close()
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:  # noqa: BLE001
                pass


class _WorkerClientExecutor(Executor):
    """Tasks submitted from inside a Dask task to the same cluster (``distributed.worker_client``: the calling
    task leaves its worker's thread pool while it waits, so its sub-tasks can run anywhere, its own worker too)."""

    kind = "worker"

    def describe(self) -> str:
        return "the Dask cluster this task runs on"

    def run(self, calls, on_done) -> None:
        from distributed import worker_client

        with worker_client() as client:
            _run_on_client(client, calls, on_done)


def inner_executor() -> Executor | None:
    """For a task that wants to spread its own work (e.g. an AMPSO search's generations): inside a Dask worker,
    an executor submitting to the same cluster; anywhere else None (run the parts in this process). The parts'
    numbers must not depend on which (the callers split their work by a fixed rule)."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return None
    return _WorkerClientExecutor()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor for the CLI's ``--workers`` / ``--scheduler``.

    Parameters
    ----------
    workers : int, optional
        None or 0: serial (this process); N >= 1: a Dask local cluster of N worker processes.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); excludes ``workers``.
    """
    if scheduler:
        if workers:
            raise ClusterError("pass either --workers N (a local cluster) or --scheduler ADDRESS (an existing "
                               "cluster), not both.")
        return DaskExecutor(scheduler=scheduler)
    if workers is None or int(workers) == 0:
        return SerialExecutor()
    if int(workers) < 0:
        raise ClusterError(f"--workers must be >= 0 (0: serial), got {workers}.")
    return DaskExecutor(workers=int(workers))
