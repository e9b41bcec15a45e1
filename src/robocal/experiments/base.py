"""One experiment configuration type, one ``run(config, out_dir)`` signature, one table of experiments.

Every experiment module in :mod:`robocal.experiments` exposes

* a frozen dataclass ``Config`` derived from :class:`ExperimentConfig` (its fields are the experiment's knobs;
  ``Config()`` is the full size and ``Config.quick(seed)`` the reduced smoke size), validated on construction, saved
  in ``results.json`` (:meth:`ExperimentConfig.to_dict`) and read back from a JSON or YAML file
  (:meth:`ExperimentConfig.from_file`);
* ``run(config=None, out_dir=..., *, reporter=None) -> dict``: writes ``results.json``, ``tables.md`` and figures to
  ``out_dir`` (created) and returns the content of ``results.json``; ``config`` None is the full size ``Config()``.
  Experiments never print: what they have to say goes to the ``reporter`` (:func:`as_reporter`: None, a callable
  taking one line, or a :class:`Reporter`; the CLI shows it). :mod:`robocal.experiments.common` holds the steps
  every ``run`` shares around its method.

:data:`EXPERIMENTS` lists them; ``robocal reproduce NAME`` is built from it.

Scale-out (:mod:`robocal.parallel`): an experiment module with ``RUNS_TASKS = True`` runs its cases as keyed tasks
on the executor in scope (:func:`robocal.parallel.current_executor`: serial, or the Dask cluster that
:meth:`Experiment.run` was given), with the same numbers, keeping finished tasks in ``out_dir/tasks`` when
``resume`` is in scope; :func:`run_seeds` runs any experiment over several seeds, one task per seed
(``robocal reproduce NAME --seeds 0-9``).

Validation: each field is checked against its type annotation (ints are integers, floats finite numbers, tuples
tuples, ``X | None`` may be None) and against the class's ``_param_constraints`` (same entries as the estimators',
:mod:`robocal.validation`), then :meth:`ExperimentConfig.check` runs the cross-field rules. Errors are
:class:`robocal.errors.ParameterError` naming the config class, the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import time
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol

from ..errors import DataError, ParameterError, UnknownNameError
from ..validation import Interval, Satisfies, check_param

__all__ = ["ExperimentConfig", "Reporter", "NullReporter", "Experiment", "EXPERIMENTS", "get_experiment",
           "as_reporter", "distinct_names", "numbers", "positive_pair", "run_seeds"]


# ============================================================================ reporting
class Reporter(Protocol):
    """Where a running experiment sends what it has to say (the CLI renders it; tests ignore it)."""

    def log(self, message: str) -> None:
        """One line of progress text."""

    def start(self, total: int, description: str) -> None:
        """A counted stage of ``total`` steps begins."""

    def advance(self, n: int = 1) -> None:
        """``n`` steps of the current stage are done."""

    def stop(self) -> None:
        """The current counted stage ended."""


class NullReporter:
    """A :class:`Reporter` that says nothing (the default)."""

    def log(self, message: str) -> None:
        pass

    def start(self, total: int, description: str) -> None:
        pass

    def advance(self, n: int = 1) -> None:
        pass

    def stop(self) -> None:
        pass


class _CallableReporter(NullReporter):
    def __init__(self, func):
        self._func = func

    def log(self, message: str) -> None:
        self._func(message)


def as_reporter(reporter) -> Reporter:
    """``None`` -> :class:`NullReporter`; a callable ``f(str)`` -> a reporter that logs through it."""
    if reporter is None:
        return NullReporter()
    if all(hasattr(reporter, m) for m in ("log", "start", "advance", "stop")):
        return reporter
    if callable(reporter):
        return _CallableReporter(reporter)
    raise ParameterError(f"reporter must be None, a callable taking one string, or an object with log/start/"
                         f"advance/stop methods; got {type(reporter).__name__}.")


# ============================================================================ configuration
def distinct_names(options, *, allow_empty: bool = False) -> Satisfies:
    """Constraint: a tuple of distinct names from ``options`` (non-empty unless ``allow_empty``)."""
    opts = tuple(options)
    return Satisfies(lambda v: (allow_empty or len(v) > 0) and len(set(v)) == len(v)
                     and all(isinstance(m, str) and m in opts for m in v),
                     f"a {'' if allow_empty else 'non-empty '}tuple of distinct names from {', '.join(opts)}"
                     + (" (may be empty)" if allow_empty else ""))


def positive_pair(what: str = "(mm, deg) of positive half-widths, e.g. (5.0, 2.0)") -> Satisfies:
    """Constraint: a pair of finite positive numbers (a search box's length and angle half-widths)."""
    import numpy as np

    return Satisfies(lambda v: len(v) == 2 and all(
        isinstance(b, (int, float, np.integer, np.floating)) and not isinstance(b, bool) and np.isfinite(b) and b > 0
        for b in v), f"a pair {what}")


def numbers(what: str, n: int | None = None, low=None, high=None, kind=float, allow_empty: bool = False) -> Satisfies:
    """Constraint: a tuple (of ``n`` when given; non-empty unless ``allow_empty``) of finite numbers in ``[low,
    high]`` (integers, not bools, when ``kind`` is int); ``what`` says what is allowed, e.g. ``"six link masses >= 0,
    kg"``."""
    each = Interval(kind, low, high)
    return Satisfies(lambda v: isinstance(v, tuple) and (allow_empty or len(v) > 0) and (n is None or len(v) == n)
                     and all(each.is_satisfied_by(x) for x in v), what)


def _annotation_constraints(tp) -> list | None:
    """Constraints implied by a field's type annotation; None when the annotation says nothing checkable."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        out: list = []
        for a in typing.get_args(tp):
            if a is type(None):
                out.append(None)
            else:
                c = _annotation_constraints(a)
                if c is None:
                    return None
                out.extend(c)
        return out
    if tp is bool:
        return ["boolean"]
    if tp is int:
        return [Interval(int)]
    if tp is float:
        return [Interval(float)]
    if tp is str:
        return [str]
    if tp is tuple or origin is tuple:
        return [tuple]
    if tp is dict or origin is dict:
        return [dict]
    return None


@dataclass(frozen=True)
class ExperimentConfig:
    """Base of every experiment's configuration (see the module docstring).

    Attributes
    ----------
    seed : int
        Master seed; every random stream of the experiment is derived from it.
    """

    seed: int = 0

    #: field name -> list of constraints (any one satisfied), beyond what the annotation implies
    _param_constraints: ClassVar[dict] = {}

    def __post_init__(self) -> None:
        owner = type(self).__name__
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "seed":
                check_param(owner, "seed", v, [Interval(int, 0, None)])
                continue
            implied = _annotation_constraints(hints.get(f.name))
            if implied is not None:
                check_param(owner, f.name, v, implied)
            extra = self._param_constraints.get(f.name)
            if extra is not None and v is not None:
                check_param(owner, f.name, v, extra)
        self.check()

    def check(self) -> None:
        """Cross-field rules; raise :class:`ParameterError` naming the fields. Subclasses extend it."""

    def _fail(self, message: str) -> None:
        raise ParameterError(f"{type(self).__name__}: {message}")

    @classmethod
    def resolve(cls, config):
        """``config`` checked for the experiment's ``run``: None -> the full size ``cls()``; another type is an
        error that says what to pass (the old ``run(out_dir, ...)`` order included)."""
        if config is None:
            return cls()
        if not isinstance(config, cls):
            hint = " (the output folder is the second argument)" if isinstance(config, (str, Path)) else ""
            raise ParameterError(f"config must be a {cls.__name__} ({cls.__name__}() or {cls.__name__}.quick(seed)) "
                                 f"or None, got {type(config).__name__}{hint}.")
        return config

    @classmethod
    def quick(cls, seed: int = 0):
        """Reduced sizes for smoke runs and tests; the base class has no smaller size than the full one."""
        return cls(seed=seed)

    def replace(self, **changes):
        """A copy with ``changes`` applied (validated); unknown names are an error that lists the valid ones."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise UnknownNameError(f"{type(self).__name__} has no field(s) {unknown}; valid ones are "
                                   f"{sorted(names)}.")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field (tuples as lists)."""
        def conv(v):
            if isinstance(v, (tuple, list)):
                return [conv(x) for x in v]
            if isinstance(v, dict):
                return {str(k): conv(x) for k, x in v.items()}
            return v

        return {f.name: conv(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict, *, base=None):
        """A config from a dict such as :meth:`to_dict` wrote (lists become tuples where the field is a tuple).

        Parameters
        ----------
        d : dict
            Field values; fields not given keep the value of ``base``.
        base : ExperimentConfig, optional
            Defaults for missing fields (``cls()`` when None).
        """
        if not isinstance(d, dict):
            raise DataError(f"{cls.__name__}: a configuration must be a mapping of field names to values, got "
                            f"{type(d).__name__}.")
        hints = typing.get_type_hints(cls)

        def to_tuple(v):
            return tuple(to_tuple(x) for x in v) if isinstance(v, list) else v

        vals = {}
        for k, v in d.items():
            tp = hints.get(k)
            is_tuple = tp is not None and (tp is tuple or typing.get_origin(tp) is tuple or any(
                a is tuple or typing.get_origin(a) is tuple for a in typing.get_args(tp)))
            vals[k] = to_tuple(v) if is_tuple else v
        return (base if base is not None else cls()).replace(**vals)

    @classmethod
    def from_file(cls, path, *, base=None):
        """Read a JSON or YAML file of field values (a results.json's ``config`` entry is accepted too)."""
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise DataError(f"cannot read the configuration file {p}: {e.strerror or e}.") from None
        try:
            if p.suffix.lower() in (".yaml", ".yml"):
                import yaml

                d = yaml.safe_load(text)
            else:
                d = json.loads(text)
        except Exception as e:  # noqa: BLE001 - any parser error becomes one message
            kind = "YAML" if p.suffix.lower() in (".yaml", ".yml") else "JSON"
            raise DataError(f"the configuration file {p} is not valid {kind}: "
                            f"{e}. Fix the file or write it with Config.to_dict().") from None
        fields = {f.name for f in dataclasses.fields(cls)}
        if isinstance(d, dict) and isinstance(d.get("config"), dict) and "config" not in fields:
            d = d["config"]  # a results.json: its configuration entry
        return cls.from_dict(d or {}, base=base)


# ============================================================================ the table
@dataclass(frozen=True)
class Experiment:
    """One entry of :data:`EXPERIMENTS`: a command name, its module and what it reproduces."""

    name: str
    module: str
    description: str

    def _module(self):
        return importlib.import_module(f"{__package__}.{self.module}")

    @property
    def config_class(self) -> type[ExperimentConfig]:
        return self._module().Config

    @property
    def parallel(self) -> bool:
        """Whether the experiment's own cases run as tasks of :mod:`robocal.parallel` (its module sets
        ``RUNS_TASKS = True`` and reads the executor in scope)."""
        return bool(getattr(self._module(), "RUNS_TASKS", False))

    def run(self, config: ExperimentConfig | None = None, out_dir=None, *, reporter=None, executor=None,
            resume: bool = False) -> dict:
        """Run the experiment (``out_dir`` default: ``results/<name>``).

        Parameters
        ----------
        executor : robocal.parallel.Executor, optional
            Runs the experiment's tasks where it has them (:attr:`parallel`); default serial. The others run in this
            process as before.
        resume : bool
            Keep finished tasks in ``out_dir/tasks`` and reuse those an interrupted run of the same configuration
            left there.
        """
        from ..parallel import sweep_settings

        out = out_dir if out_dir is not None else Path("results") / self.name
        with sweep_settings(executor, resume):
            return self._module().run(config, out, reporter=reporter)


#: command name -> :class:`Experiment`; ``robocal reproduce`` is built from this table
EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("delta", "delta_psoga_bp",
               "Seed 000: Delta robot angle compensation (IPSO, PSO-GA, exact) and the BP network."),
    Experiment("irb120-geometric", "irb120_geometric",
               "Seed 002 stage 1: geometric calibration of the IRB 120 on RobotCali (Tables 3-5, Figure 7)."),
    Experiment("irb120", "irb120_mrbmo_gnn",
               "Seed 002 full framework: MRBMO geometry, then BP/ResNN/GNN/AMPSO-GNN/GP residuals (Tables 6-7)."),
    Experiment("g3zi", "g3zi_aswo_bp",
               "Seed 003: G3Zi hydraulic arm, calibrated-model IK vs BP / SWO-BP / ASWO-BP inverse kinematics "
               "(digital twin)."),
    Experiment("heavy-load", "heavy_ooa_dnn",
               "Seed 004: heavy6 OOA-DNN error compensation and transfer to a heavier load (digital twin)."),
    Experiment("twin", "twin_closed_loop",
               "IRB 120 digital twin with payload compliance: geometric + learned compensation and the closed loop."),
)}


def _seed_task(name: str, config: ExperimentConfig, out_dir: str, resume: bool) -> dict:
    """One seed of :func:`run_seeds` (a task): the experiment in its own folder; its summary and time."""
    res = get_experiment(name).run(config, out_dir, resume=resume)
    return {"summary": res.get("summary", {}), "time_s": res.get("time_s")}


def _spread(values: list) -> dict | None:
    import numpy as np

    v = [float(x) for x in values if isinstance(x, (int, float)) and not isinstance(x, bool) and x is not None]
    v = [x for x in v if np.isfinite(x)]
    if len(v) != len(values) or not v:
        return None
    a = np.asarray(v)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0, "min": float(a.min()),
            "max": float(a.max()), "n": int(a.size)}


def run_seeds(experiment: Experiment | str, config: ExperimentConfig, seeds, out_dir, *, reporter=None,
              executor=None, resume: bool = False) -> dict:
    """Run an experiment once per seed, one task per seed, and summarise the spread over seeds.

    Seed ``s`` runs ``config.replace(seed=s)`` in ``out_dir/seed_<s>`` (its own ``results.json``, tables, figures,
    and, with ``resume``, its own stored tasks), on ``executor`` (serial by default). The sweep's ``results.json``
    in ``out_dir`` holds every seed's summary (``per_seed``) and, for every summary number, mean, standard deviation
    (n - 1), min and max over the seeds (``spread``; ``summary`` holds the means); ``tables.md`` shows them.

    Parameters
    ----------
    experiment : Experiment or str
        The experiment or its name in :data:`EXPERIMENTS`.
    config : ExperimentConfig
        Every field but the seed is used as given.
    seeds : sequence of int or str
        Seeds (``"0-9"`` and ``"0,3,7"`` are accepted, :func:`robocal.parallel.parse_seeds`).
    out_dir : str or Path
        The sweep's folder (created).
    reporter : Reporter or callable, optional
        Counts the seeds as they finish.
    executor : robocal.parallel.Executor, optional
        Runs the seeds (a worker runs one seed's experiment serially). Workers write the seed folders: on a cluster
        of several machines put ``out_dir`` on a filesystem they share.
    resume : bool
        Keep each finished seed in ``out_dir/tasks`` and skip the seeds a previous run finished.

    Returns
    -------
    dict
        The content of the sweep's ``results.json``.
    """
    from .. import __version__
    from ..parallel import Task, parse_seeds, run_tasks, sweep_store
    from ..report import markdown_table, write_json_atomic, write_text_atomic

    exp = get_experiment(experiment) if isinstance(experiment, str) else experiment
    seeds = parse_seeds(seeds)
    rep = as_reporter(reporter)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base = {k: v for k, v in config.to_dict().items() if k != "seed"}
    tasks = [Task(f"{exp.name}/seed={s}", _seed_task, (exp.name, config.replace(seed=s), str(out / f"seed_{s:03d}"),
                                                        resume)) for s in seeds]
    store = sweep_store(out, f"{exp.name}-seeds", base) if resume else None
    rep.start(len(tasks), f"{exp.name}: {len(tasks)} seeds")
    try:
        done = run_tasks(tasks, executor=executor, store=store, on_result=lambda t, r: rep.advance())
    finally:
        rep.stop()
    if store is not None and store.reused:
        rep.log(f"{store.reused} of {len(tasks)} seeds read back from {store.folder}; {store.computed} computed now")
    per_seed = {str(s): d["summary"] for s, d in zip(seeds, done)}
    keys = list(dict.fromkeys(k for d in done for k in d["summary"]))
    spread = {}
    for k in keys:
        sp = _spread([d["summary"].get(k) for d in done])
        if sp is not None:
            spread[k] = sp
    rows = [{"quantity": k, **{f: v[f] for f in ("mean", "std", "min", "max", "n")}} for k, v in spread.items()]
    write_text_atomic(out / "tables.md", "\n".join([
        f"# {exp.name}: {len(seeds)} seeds ({seeds[0]}..{seeds[-1]})", "",
        "Every summary number of the experiment over the seeds: mean, standard deviation (n - 1), min, max. "
        "Each seed's own results are in seed_NNN/.", "", markdown_table(rows, floatfmt=".4g"), ""]))
    results = {
        "experiment": exp.name, "sweep": "seeds", "seeds": seeds, "robocal_version": __version__,
        "config": base, "seed_folders": {str(s): f"seed_{s:03d}" for s in seeds},
        "per_seed": per_seed, "spread": spread, "summary": {k: v["mean"] for k, v in spread.items()},
        "seed_time_s": {str(s): d["time_s"] for s, d in zip(seeds, done)},
        "time_s": time.perf_counter() - t0,
    }
    write_json_atomic(out / "results.json", results)
    return results


def get_experiment(name: str) -> Experiment:
    """The :class:`Experiment` called ``name`` (see :data:`EXPERIMENTS`)."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise UnknownNameError(f"no experiment called {name!r}; choose one of {', '.join(EXPERIMENTS)}.") from None
