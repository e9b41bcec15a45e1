"""What every experiment's ``run`` does around its method: start, run keyed tasks, quiet fits, the results header.

The experiments (:mod:`robocal.experiments`) share these steps; each ``run`` then reads as its paper's method: a
short sequence of library calls between :func:`start` and writing ``results.json``.
"""

from __future__ import annotations

import json
import warnings
from contextlib import contextmanager
from importlib.resources import files
from pathlib import Path

from .base import as_reporter

__all__ = ["start", "task_store", "run_keyed", "log_reused", "quiet", "header", "texts"]


def texts(name: str) -> dict:
    """The constant texts and figures of experiment module ``name`` (``texts/<name>.json``, package data): the
    paper's numbers (``PAPER``), our readings of the paper (``INTERPRETATION``) and similar tables."""
    return json.loads(files(__package__).joinpath("texts", f"{name}.json").read_text(encoding="utf-8"))


def start(config_class, config, out_dir, reporter):
    """The checked configuration, the reporter and the output folder (created) of a ``run`` call.

    Parameters
    ----------
    config_class : type
        The experiment's :class:`~robocal.experiments.base.ExperimentConfig` subclass; ``config`` goes through its
        :meth:`~robocal.experiments.base.ExperimentConfig.resolve` (None: the full size).
    config, out_dir, reporter
        ``run``'s arguments.

    Returns
    -------
    (config, Reporter, Path)
    """
    out = Path(out_dir)
    cfg = config_class.resolve(config)
    out.mkdir(parents=True, exist_ok=True)
    return cfg, as_reporter(reporter), out


def task_store(out: Path, name: str, cfg):
    """The resumable task store of ``out/tasks`` when resume is in scope (:mod:`robocal.parallel`), else None."""
    from ..parallel import resume_enabled, sweep_store

    return sweep_store(out, name, cfg.to_dict()) if resume_enabled() else None


def run_keyed(tasks, store=None, on_result=None) -> dict:
    """Run keyed tasks on the executor in scope (:func:`robocal.parallel.run_tasks`); key -> result."""
    from ..parallel import current_executor, run_tasks

    done = run_tasks(tasks, executor=current_executor(), store=store, on_result=on_result)
    return dict(zip((t.key for t in tasks), done))


def log_reused(rep, store, total: int, what: str = "tasks") -> None:
    """Say how many of ``total`` tasks a resumed run read back from its store (nothing when none)."""
    if store is not None and store.reused:
        rep.log(f"{store.reused} of {total} {what} read back from {store.folder} (computed before); "
                f"{store.computed} computed now")


@contextmanager
def quiet(*categories):
    """Ignore warnings of ``categories`` (default: all) inside the block; what they say is in the results."""
    with warnings.catch_warnings():
        for c in categories or (Warning,):
            warnings.simplefilter("ignore", c)
        yield


def header(cfg, experiment: str, **first) -> dict:
    """The head of ``results.json``: experiment, ``first`` (e.g. the seed paper), package version, the numerical
    kernels (:func:`robocal.numerics.numerics`), seed, whether it is the quick size, the full configuration."""
    from .. import __version__
    from ..numerics import numerics

    return {"experiment": experiment, **first, "robocal_version": __version__, "numerics": numerics(),
            "seed": cfg.seed, "quick": cfg == type(cfg).quick(cfg.seed), "config": cfg.to_dict()}
