"""Problem, ask/tell optimizer base class, the ``minimize`` loop and the registry.

Every optimizer in :mod:`robocal.optim` follows one protocol:

* ``X = opt.ask()`` returns the next batch of points to evaluate, shape
  (n, d), always inside ``[lb, ub]``;
* ``opt.tell(X, f)`` hands back their losses, shape (n,).

The objective ``Problem.f`` receives the whole batch at once, so forward
kinematics or neural forward passes run vectorised. Algorithms whose
published form has two evaluation phases per iteration (RBMO, OOA, SWO)
ask and tell twice per iteration; ``Optimizer.t`` counts *complete*
algorithm iterations, and :class:`History` has one row per complete
iteration (row 0 is the initial population).

Non-finite losses (NaN, +-inf) are treated as ``+inf``: such a point is
never the best and is never accepted over a finite one.
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Generator

import numpy as np

from ..errors import DataError, DuplicateNameError, ShapeError, UnknownNameError
from ..validation import check_bounds, check_seed

__all__ = [
    "Problem",
    "History",
    "OptimizeResult",
    "Optimizer",
    "minimize",
    "register",
    "get",
    "names",
    "population_names",
    "describe",
    "REGISTRY",
    "STOP_REASONS",
]

STOP_REASONS = ("max_iter", "max_evals", "target", "tol", "stagnation", "callback")


# --------------------------------------------------------------------------- problem
class Problem:
    """A box-bounded minimisation problem over a batched objective.

    Parameters
    ----------
    f : callable or None
        ``f(X) -> losses`` with ``X`` of shape (n, d) and losses of shape
        (n,) (a (n, 1) column is accepted). It is called once per batch.
        May be None when ``residuals`` is given: the loss is then the sum of
        squared residuals, evaluated row by row.
    lb, ub : array_like, shape (d,) or scalar
        Finite lower and upper bounds, ``lb <= ub``. Scalars broadcast to
        ``dim`` when ``dim`` is given.
    residuals : callable, optional
        ``residuals(x) -> r`` with ``x`` of shape (d,) and ``r`` of shape
        (m,); needed by the ``"lm"`` method (scipy ``least_squares``).
    name : str
        Label used in reports.
    dim : int, optional
        Dimension, only needed to broadcast scalar bounds.

    Raises
    ------
    BoundsError
        Bounds non-finite, of unequal length, or ``lb > ub``.
    """

    def __init__(self, f: Callable | None, lb, ub, *, residuals: Callable | None = None,
                 name: str = "", dim: int | None = None):
        self.lb, self.ub = check_bounds(lb, ub, dim)
        if f is None and residuals is None:
            raise DataError("Problem needs an objective f(X) or residuals(x); pass at least one of them.")
        if f is not None and not callable(f):
            raise DataError(f"Problem f must be callable f(X (n, d)) -> (n,), got {type(f).__name__}.")
        if residuals is not None and not callable(residuals):
            raise DataError(f"Problem residuals must be callable r(x (d,)) -> (m,), got {type(residuals).__name__}.")
        self._f = f
        self.residuals = residuals
        self.name = name
        self.dim = int(self.lb.size)

    @property
    def f(self) -> Callable:
        """The batched objective ``X (n, d) -> (n,)``."""
        if self._f is not None:
            return self._f
        return self._sum_sq

    def _sum_sq(self, X: np.ndarray) -> np.ndarray:
        return np.array([float(np.sum(np.square(self.residuals(x)))) for x in X])

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """Evaluate a batch and return float losses of shape (n,), non-finite as +inf.

        Raises
        ------
        ShapeError
            The objective returned anything but n values.
        """
        n = X.shape[0]
        out = self.f(X)
        try:
            out = np.asarray(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataError(f"objective f returned values that are not numbers ({exc}); return a float array of shape ({n},).") from None
        if out.shape == (n, 1):
            out = out[:, 0]
        if out.shape != (n,):
            raise ShapeError(
                f"objective f returned shape {out.shape} for a batch X of shape {X.shape}; "
                f"it must return one loss per row, shape ({n},)."
            )
        return sanitize(out)

    def __repr__(self) -> str:
        return f"Problem(name={self.name!r}, dim={self.dim})"


def sanitize(f: np.ndarray) -> np.ndarray:
    """Return a float copy of ``f`` with NaN and +-inf replaced by +inf."""
    f = np.array(f, dtype=float, copy=True)
    fin = np.isfinite(f)
    if not fin.all():
        f[~fin] = np.inf
    return f


# --------------------------------------------------------------------------- history / result
@dataclass
class History:
    """Per-iteration trace of a run.

    Row 0 is the initial population (or, for ``"lm"``, the first residual
    evaluation); row k is the state after the k-th complete iteration.

    Attributes
    ----------
    best : ndarray, shape (T,)
        Best-so-far loss.
    mean : ndarray, shape (T,)
        Mean of the finite losses evaluated in that iteration (NaN if none).
    evals : ndarray of int, shape (T,)
        Cumulative number of objective evaluations (rows of X).
    time_s : ndarray, shape (T,)
        Wall time since the start of the run, seconds.
    """

    best: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    evals: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.best.size)

    def as_dict(self) -> dict:
        """Plain-list form for JSON."""
        return {"best": self.best.tolist(), "mean": self.mean.tolist(),
                "evals": self.evals.tolist(), "time_s": self.time_s.tolist()}


class _Recorder:
    def __init__(self):
        self.best: list[float] = []
        self.mean: list[float] = []
        self.evals: list[int] = []
        self.time_s: list[float] = []

    def add(self, best, mean, evals, t):
        self.best.append(float(best))
        self.mean.append(float(mean))
        self.evals.append(int(evals))
        self.time_s.append(float(t))

    def freeze(self) -> History:
        return History(np.asarray(self.best, float), np.asarray(self.mean, float),
                       np.asarray(self.evals, int), np.asarray(self.time_s, float))


@dataclass
class OptimizeResult:
    """Outcome of :func:`minimize`.

    Attributes
    ----------
    x : ndarray, shape (d,)
        Best point found.
    fun : float
        Its loss (``inf`` if no finite loss was ever seen).
    history : History
    n_evals : int
        Objective evaluations used (rows of X evaluated).
    n_iter : int
        Complete iterations (the initial population is not counted).
    stop_reason : str
        One of ``"max_iter", "max_evals", "target", "tol", "stagnation", "callback"``.
    method : str
    time_s : float
        Wall time, seconds.
    """

    x: np.ndarray
    fun: float
    history: History
    n_evals: int
    n_iter: int
    stop_reason: str
    method: str
    time_s: float

    @property
    def success(self) -> bool:
        """True when a finite loss was found."""
        return bool(np.isfinite(self.fun))


# --------------------------------------------------------------------------- optimizer base
class Optimizer(abc.ABC):
    """Abstract base class of the batched ask/tell optimizers.

    A subclass that does not implement the algorithm (``_steps``, or ``ask``
    and ``tell`` themselves) cannot be instantiated: ``TypeError`` names the
    missing methods at construction, not at the first call.

    Parameters
    ----------
    problem : Problem
    pop_size : int, optional
        Population size (default: the class's ``default_pop_size``).
    seed : int, Generator or None
        Random seed; the same seed gives the same run.
    max_iter : int, optional
        Planned number of iterations, used by schedules that depend on
        ``t / T`` (inertia weights, step decays). :func:`minimize` sets it
        from its budget. Past it, ``t / T`` is held at 1.
    **params
        Algorithm parameters; see the class's ``defaults``.

    Notes
    -----
    The protocol is :meth:`ask` and :meth:`tell`. Population methods implement
    the abstract ``_steps()``, a generator that yields each batch to evaluate
    and receives ``(X, f)`` back, and calls ``self._mark()`` once after
    evaluating the initial population and once at the end of each complete
    iteration; :meth:`ask` and :meth:`tell` drive it. A method that drives its
    own loop (the least-squares adapters, ``least_squares = True``) implements
    ``_run_direct`` instead, which :func:`minimize` calls, and its ``ask`` /
    ``tell`` raise ``NotImplementedError`` naming the way to run it.
    """

    name: str = ""
    #: True for methods that need ``Problem.residuals`` and run their own loop (not a population method)
    least_squares: bool = False
    defaults: dict[str, Any] = {}
    min_pop_size: int = 1
    default_pop_size: int = 50
    default_max_iter: int = 500
    #: objective evaluations per iteration, in units of pop_size (for turning max_evals into T)
    evals_per_iter: float = 1.0

    def __init__(self, problem: Problem, *, pop_size: int | None = None, seed=None,
                 max_iter: int | None = None, **params):
        if not isinstance(problem, Problem):
            raise DataError(f"problem must be a robocal.optim.Problem, got {type(problem).__name__}; wrap f, lb, ub in Problem(f, lb, ub).")
        self.problem = problem
        self.lb, self.ub, self.dim = problem.lb, problem.ub, problem.dim
        self.span = self.ub - self.lb
        if pop_size is None:
            pop_size = self.default_pop_size
        if isinstance(pop_size, bool) or not isinstance(pop_size, (int, np.integer)):
            raise DataError(f"pop_size must be an integer, got {pop_size!r}.")
        if pop_size < self.min_pop_size:
            raise DataError(
                f"pop_size={pop_size} is below the minimum of {self.min_pop_size} for {self.name!r}; "
                f"use pop_size >= {self.min_pop_size}."
            )
        self.pop_size = int(pop_size)
        self.max_iter = int(max_iter) if max_iter is not None else int(self.default_max_iter)
        if self.max_iter < 1:
            raise DataError(f"max_iter must be >= 1, got {max_iter}.")
        unknown = set(params) - set(self.defaults)
        if unknown:
            raise DataError(
                f"unknown parameter(s) {sorted(unknown)} for optimizer {self.name!r}; "
                f"valid ones are {sorted(self.defaults)}."
            )
        self.params = {**self.defaults, **params}
        self.rng = check_seed(seed)
        self.best_x = np.full(self.dim, np.nan)
        self.best_f = np.inf
        self.t = 0            # complete iterations
        self._marks = 0       # init + complete iterations
        self._gen: Generator | None = None
        self._pending: np.ndarray | None = None
        self._done = False
        self._validate_params()

    # -- hooks ---------------------------------------------------------------
    def _validate_params(self) -> None:
        """Subclasses check ``self.params`` here."""

    @abc.abstractmethod
    def _steps(self) -> Generator[np.ndarray, tuple[np.ndarray, np.ndarray], None]:  # pragma: no cover
        """The algorithm: a generator yielding batches X (n, d) and receiving ``(X, f)`` back."""

    # -- helpers for subclasses ---------------------------------------------
    @property
    def tau(self) -> float:
        """Progress ``t / T`` of the iteration being computed, in (0, 1]."""
        return min(1.0, (self.t + 1) / self.max_iter)

    def _mark(self) -> None:
        self._marks += 1
        self.t = self._marks - 1

    def _clip(self, X: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(X, self.lb), self.ub)

    def _uniform(self, n: int) -> np.ndarray:
        return self.lb + self.rng.random((n, self.dim)) * self.span

    # -- public protocol -----------------------------------------------------
    def ask(self) -> np.ndarray:
        """Return the next batch to evaluate, shape (n, d), inside the bounds."""
        if self._pending is None:
            if self._gen is None:
                self._gen = self._steps()
                X = next(self._gen)
            else:  # pragma: no cover - tell always advances
                raise RuntimeError("ask() called after the optimizer finished")
            self._pending = self._clip(np.asarray(X, dtype=float))
        return self._pending.copy()

    def tell(self, X: np.ndarray, f) -> None:
        """Hand back the losses of the batch last asked.

        Parameters
        ----------
        X : ndarray, shape (n, d)
            The evaluated points (normally exactly what :meth:`ask` returned).
        f : array_like, shape (n,)
            Their losses; NaN and inf are taken as +inf.
        """
        if self._gen is None or self._pending is None:
            raise DataError("tell() called without a pending ask(); call ask() first.")
        X = np.asarray(X, dtype=float)
        f = sanitize(f).reshape(-1)
        if X.shape != self._pending.shape or f.shape != (X.shape[0],):
            raise ShapeError(
                f"tell() got X of shape {X.shape} and f of shape {f.shape}; expected X of shape "
                f"{self._pending.shape} (the last ask) and f of shape ({self._pending.shape[0]},)."
            )
        X = self._clip(X)
        if f.size and np.isfinite(f).any():
            i = int(np.argmin(f))
            if f[i] < self.best_f:
                self.best_f = float(f[i])
                self.best_x = X[i].copy()
        self._pending = None
        try:
            nxt = self._gen.send((X, f))
        except StopIteration:  # pragma: no cover - generators loop forever
            self._done = True
            return
        self._pending = self._clip(np.asarray(nxt, dtype=float))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(pop_size={self.pop_size}, max_iter={self.max_iter})"


# --------------------------------------------------------------------------- registry
REGISTRY: dict[str, type[Optimizer]] = {}


def register(cls: type[Optimizer] | None = None, *, replace: bool = False):
    """Class decorator adding an optimizer to :data:`REGISTRY` under ``cls.name``.

    ``@register`` or ``@register(replace=True)``.

    Parameters
    ----------
    cls : subclass of Optimizer
    replace : bool
        Allow overriding a name that is already registered by another class.

    Raises
    ------
    DuplicateNameError
        ``cls.name`` is taken by another class and ``replace`` is False (re-registering the
        same class, e.g. on a module reload, is allowed).
    DataError
        ``cls`` is not an Optimizer subclass or has no name.
    """
    if cls is None:
        return lambda c: register(c, replace=replace)
    if not (isinstance(cls, type) and issubclass(cls, Optimizer)):
        raise DataError(f"register needs a subclass of robocal.optim.Optimizer, got {cls!r}.")
    if not cls.name or cls.name != str(cls.name).lower():
        raise DataError(f"optimizer class {cls.__qualname__} needs a non-empty lower-case name, got {cls.name!r}.")
    old = REGISTRY.get(cls.name)
    same = old is not None and (old is cls or (old.__module__, old.__qualname__) == (cls.__module__, cls.__qualname__))
    if old is not None and not same and not replace:
        raise DuplicateNameError(
            f"optimizer name {cls.name!r} is already registered by {old.__module__}.{old.__qualname__}; "
            f"give {cls.__module__}.{cls.__qualname__} another name, or pass register(replace=True) to override it."
        )
    REGISTRY[cls.name] = cls
    return cls


def names() -> list[str]:
    """Registered optimizer names, in registration order."""
    return list(REGISTRY)


def population_names() -> list[str]:
    """Registered population (ask/tell) methods: :func:`names` without the least-squares entries."""
    return [n for n, c in REGISTRY.items() if not c.least_squares]


def get(name: str) -> type[Optimizer]:
    """Return the optimizer class registered as ``name``.

    Raises
    ------
    UnknownNameError
        ``name`` is not registered.
    """
    key = str(name).lower()
    if key not in REGISTRY:
        raise UnknownNameError(f"unknown optimizer {name!r}; choose one of {', '.join(names())}.")
    return REGISTRY[key]


def describe() -> list[tuple[str, dict]]:
    """List ``(name, defaults)`` for every registered optimizer.

    The defaults dict also carries ``pop_size``, ``min_pop_size`` and
    ``max_iter`` (the default budget) so the CLI can show them.
    """
    out = []
    for n, cls in REGISTRY.items():
        d = {"pop_size": cls.default_pop_size, "min_pop_size": cls.min_pop_size,
             "max_iter": cls.default_max_iter, **cls.defaults}
        out.append((n, d))
    return out


# --------------------------------------------------------------------------- minimize
class _Stop(Exception):
    pass


def _check_positive(name, value, integer=True):
    if value is None:
        return None
    if integer:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise DataError(f"{name} must be a positive integer, got {value!r}.")
        return int(value)
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise DataError(f"{name} must be a finite number >= 0, got {value!r}.")
    return value


def _planned_iterations(cls, max_iter, max_evals, pop_size) -> int:
    """Iterations an optimizer of class ``cls`` plans for (its schedules depend on it): ``max_iter``, else
    what ``max_evals`` allows at the population size, else the class default."""
    if max_iter is not None:
        return max_iter
    if max_evals is not None:
        ps = pop_size if pop_size is not None else cls.default_pop_size
        return max(1, math.ceil((max_evals - ps) / max(1.0, cls.evals_per_iter * ps)))
    return cls.default_max_iter


def _stop_rules(max_iter, max_evals, patience, stagnation, tol, target):
    """Validated stop rules of :func:`minimize` and :func:`robocal.optim.minimize_many` (patience defaults to 1)."""
    return (_check_positive("max_iter", max_iter), _check_positive("max_evals", max_evals),
            _check_positive("patience", patience) or 1, _check_positive("stagnation", stagnation),
            _check_positive("tol", tol, integer=False), None if target is None else float(target))


class _StopRule:
    """The end-of-iteration stop decision of one run (:func:`minimize`, and each problem of
    :func:`robocal.optim.minimize_many`): budget, target, iterations, then tolerance with patience and
    stagnation; it keeps the best value of the previous iteration and the two counters."""

    def __init__(self, max_iter, max_evals, target, tol, patience, stagnation):
        self.max_iter, self.max_evals, self.target = max_iter, max_evals, target
        self.tol, self.patience, self.stagnation = tol, patience, stagnation
        self.prev_best, self.n_small, self.n_flat = np.inf, 0, 0

    def __call__(self, best_f: float, it: int, n_evals: int, truncated: bool) -> str | None:
        """The stop reason after iteration ``it`` (None: go on)."""
        reason = None
        if truncated or (self.max_evals is not None and n_evals >= self.max_evals):
            reason = "max_evals"
        elif self.target is not None and best_f <= self.target:
            reason = "target"
        elif self.max_iter is not None and it >= self.max_iter:
            reason = "max_iter"
        if it > 0 and reason is None:
            prev = self.prev_best
            improvement = prev - best_f if np.isfinite(prev) else np.inf
            if self.tol is not None:
                self.n_small = self.n_small + 1 if improvement < self.tol else 0
                if self.n_small >= self.patience:
                    reason = "tol"
            if self.stagnation is not None and reason is None:
                self.n_flat = self.n_flat + 1 if not best_f < prev else 0
                if self.n_flat >= self.stagnation:
                    reason = "stagnation"
        self.prev_best = best_f
        return reason


def _finite_mean(f: np.ndarray) -> float:
    """Mean of the finite losses of one iteration (the History's ``mean`` column); NaN when none is finite."""
    fin = np.isfinite(f)
    if fin.all():
        return float(f.mean()) if f.size else float("nan")
    return float(f[fin].mean()) if fin.any() else float("nan")


def minimize(problem: Problem, method: str | Optimizer = "pso", *, pop_size: int | None = None,
             max_iter: int | None = None, max_evals: int | None = None, target: float | None = None,
             tol: float | None = None, patience: int | None = None, stagnation: int | None = None,
             seed=None, callback: Callable | None = None, progress: bool = False, **params) -> OptimizeResult:
    """Minimise ``problem`` with a registered method or a ready optimizer.

    Parameters
    ----------
    problem : Problem
    method : str or Optimizer
        A registry name (see :func:`names`) or an :class:`Optimizer`
        instance (then ``pop_size``, ``seed`` and ``params`` must be left out:
        the instance carries them).
    pop_size : int, optional
        Population size (class default when omitted).
    max_iter : int, optional
        Iteration budget. Default: the class's ``default_max_iter`` unless
        ``max_evals`` is given, in which case only evaluations limit the run.
    max_evals : int, optional
        Evaluation budget, never exceeded: the last batch is truncated to
        the remaining budget (the rows not evaluated are told as +inf, so
        they are never accepted) and the run stops with ``"max_evals"``.
    target : float, optional
        Stop with ``"target"`` once the best loss is <= target.
    tol : float, optional
        Stop with ``"tol"`` when the best loss improves by less than ``tol``
        between successive iterations ``patience`` times in a row (seed
        002's rule: tol=1e-3, patience=1).
    patience : int, optional
        Consecutive iterations for ``tol`` (default 1).
    stagnation : int, optional
        Stop with ``"stagnation"`` after this many consecutive iterations
        without any strict improvement of the best loss.
    seed : int, Generator or None
    callback : callable, optional
        ``callback(iteration, best_x, best_f)`` after each complete
        iteration (each residual evaluation for ``"lm"``); return True to
        stop (``stop_reason="callback"``).
    progress : bool
        Show a rich progress bar.
    **params
        Algorithm parameters (see ``get(method).defaults``).

    Returns
    -------
    OptimizeResult
    """
    max_iter, max_evals, patience, stagnation, tol, target = _stop_rules(max_iter, max_evals, patience, stagnation,
                                                                         tol, target)

    if isinstance(method, Optimizer):
        opt = method
        if params or pop_size is not None or seed is not None:
            raise DataError(
                "minimize got an Optimizer instance together with pop_size, seed or parameters; "
                "set those when building the instance, or pass the method name instead."
            )
        if opt.problem is not problem:
            raise DataError("the optimizer instance was built for a different Problem; build it with this problem.")
    else:
        cls = get(method)
        opt = cls(problem, pop_size=pop_size, seed=seed, max_iter=_planned_iterations(cls, max_iter, max_evals, pop_size),
                  **params)
    if max_iter is None and max_evals is None:
        max_iter = opt.max_iter

    runner = getattr(opt, "_run_direct", None)
    if runner is not None:  # e.g. the scipy least_squares adapter
        return runner(max_iter=max_iter, max_evals=max_evals, target=target, tol=tol,
                      patience=patience, stagnation=stagnation, callback=callback, progress=progress)

    rec = _Recorder()
    n_evals = 0
    t0 = time.perf_counter()
    stop_reason = None
    batch_losses: list[np.ndarray] = []
    rule = _StopRule(max_iter, max_evals, target, tol, patience, stagnation)
    bar, close_bar = _progress_bar(progress, max_iter, max_evals, opt.name)
    try:
        while stop_reason is None:
            X = opt.ask()
            n = X.shape[0]
            truncated = False
            if max_evals is not None and n_evals + n > max_evals:
                k = max_evals - n_evals
                fk = problem.evaluate(X[:k]) if k > 0 else np.zeros(0)
                f = np.concatenate([fk, np.full(n - k, np.inf)])
                n_evals += k
                truncated = True
                batch_losses.append(fk)
            else:
                f = problem.evaluate(X)
                n_evals += n
                batch_losses.append(f)
            marks = opt._marks
            opt.tell(X, f)
            if opt._marks == marks and not truncated:
                if max_evals is not None and n_evals >= max_evals:
                    stop_reason = "max_evals"
                else:
                    continue
            # one complete iteration (or the initial population) has finished
            allf = batch_losses[0] if len(batch_losses) == 1 else np.concatenate(batch_losses)
            rec.add(opt.best_f, _finite_mean(allf), n_evals, time.perf_counter() - t0)
            batch_losses = []
            it = opt.t
            bar.update(completed=(n_evals if max_iter is None else it), description=f"{opt.name} best={opt.best_f:.4g}")
            stop_reason = rule(opt.best_f, it, n_evals, truncated)
            if callback is not None and it > 0:
                if callback(it, opt.best_x.copy(), opt.best_f) and stop_reason is None:
                    stop_reason = "callback"
    finally:
        close_bar()
    return OptimizeResult(x=opt.best_x.copy(), fun=float(opt.best_f), history=rec.freeze(),
                          n_evals=int(n_evals), n_iter=int(opt.t), stop_reason=stop_reason,
                          method=opt.name, time_s=time.perf_counter() - t0)


def _progress_bar(progress: bool, max_iter, max_evals, label):
    """``(bar, close)``: a :func:`robocal.report.progress.progress_bar` over the iterations (or evaluations) and
    the function that ends it; the bar does nothing unless ``progress`` and a terminal (see that module)."""
    from ..report.progress import progress_bar

    total = max_iter if max_iter is not None else max_evals
    cm = progress_bar(str(label), total=total, enabled=bool(progress))
    return cm.__enter__(), lambda: cm.__exit__(None, None, None)
