"""Many independent problems of one dimension, solved together in one batched run.

:func:`minimize_many` runs K copies of a registered optimizer, one per
problem, in lockstep: each iteration it asks every optimizer for its batch,
evaluates all K batches with *one* objective call ``f(X)`` with ``X`` of
shape (K, n, d), and tells each optimizer its own row of the (K, n) losses.
The update rules, boundary rules (``pso`` wraps periodically, ``ipso`` and
``psoga`` absorb, as their defaults say), stop rules and budgets are those of
:mod:`robocal.optim` itself: problem k's run is exactly the run
``minimize(Problem(f_k, lb_k, ub_k), method, seed=seeds[k], ...)`` would make,
with its own :class:`History` (``result.results[k]``).

Seeding: ``seed`` (int, SeedSequence or None) is spawned into K child
streams, problem k drawing only from child k; or pass ``seeds``, one seed or
Generator per problem (``seeds=range(K)`` reproduces K single runs with
``seed=k``).

>>> import numpy as np
>>> from robocal.optim import minimize_many
>>> c = np.linspace(-1, 1, 5)[:, None, None]          # 5 shifted spheres in 2-D
>>> res = minimize_many(lambda X: ((X - c) ** 2).sum(-1), [-3, -3], [3, 3], n_problems=5,
...                     method="pso", max_iter=50, seed=0)
>>> res.x.shape, len(res.results[0].history)
((5, 2), 51)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..errors import DataError, ShapeError
from ..validation import check_bounds
from ._streams import Streams
from .base import (History, OptimizeResult, Problem, _Recorder, _StopRule, _finite_mean, _planned_iterations,
                   _stop_rules, get, sanitize)

__all__ = ["MultiResult", "minimize_many", "MULTI_METHODS"]

#: Population methods that :func:`minimize_many` runs (every registered one except the LM adapter).
MULTI_METHODS = ("pso", "ipso", "psoga", "ampso", "ga", "acor", "rbmo", "mrbmo", "swo", "aswo", "ooa")


def _never(X):  # pragma: no cover - the per-problem Problem objects are never evaluated directly
    raise RuntimeError("minimize_many evaluates all problems through one batched objective")


@dataclass
class MultiResult:
    """Outcome of :func:`minimize_many`.

    Attributes
    ----------
    results : list of OptimizeResult
        One per problem, each with its own ``history``, ``stop_reason``, ``n_evals``.
    x : ndarray, shape (K, d)
        Best point of each problem.
    fun : ndarray, shape (K,)
        Best loss of each problem (``inf`` where none was finite).
    method : str
    time_s : float
        Wall time of the whole batched run, seconds.
    n_calls : int
        Objective calls (each on all K problems at once).
    """

    results: list
    x: np.ndarray
    fun: np.ndarray
    method: str
    time_s: float
    n_calls: int

    def __len__(self) -> int:
        return len(self.results)

    def __getitem__(self, k) -> OptimizeResult:
        return self.results[k]

    @property
    def n_evals(self) -> np.ndarray:
        """Objective evaluations (rows) counted per problem, shape (K,)."""
        return np.array([r.n_evals for r in self.results], dtype=int)

    @property
    def success(self) -> np.ndarray:
        """True where a finite loss was found, shape (K,)."""
        return np.isfinite(self.fun)

    def best_history(self) -> np.ndarray:
        """Best-so-far per iteration and problem, shape (T, K) (padded with the last value)."""
        T = max(len(r.history) for r in self.results)
        out = np.empty((T, len(self.results)))
        for k, r in enumerate(self.results):
            b = r.history.best
            out[: b.size, k] = b
            out[b.size:, k] = b[-1] if b.size else np.inf
        return out


def _child_generators(n: int, seed, seeds) -> list[np.random.Generator]:
    from ..validation import check_seed

    if seeds is not None:
        if seed is not None:
            raise DataError("pass either seed (spawned into one stream per problem) or seeds (one per problem), not both.")
        seeds = list(seeds)
        if len(seeds) != n:
            raise DataError(f"seeds must hold one seed per problem ({n}), got {len(seeds)}.")
        return [check_seed(s) for s in seeds]
    if isinstance(seed, np.random.Generator):
        raise DataError("seed must be an int, SeedSequence or None for minimize_many (each problem gets its own "
                        "spawned stream); to pass Generators use seeds=[g_0, ..., g_{K-1}].")
    if seed is not None and not isinstance(seed, np.random.SeedSequence):
        from ..validation import check_seed_int

        seed = check_seed_int(seed)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return [np.random.default_rng(c) for c in ss.spawn(n)]


def _bounds(lb, ub, n_problems):
    lb_a, ub_a = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
    if lb_a.ndim <= 1 and ub_a.ndim <= 1:
        if n_problems is None:
            raise DataError("n_problems is needed when the bounds are shared (shape (d,)); pass n_problems=K.")
        b = check_bounds(lb_a, ub_a)
        return [b] * int(n_problems)
    if lb_a.ndim != 2 and ub_a.ndim != 2:
        raise ShapeError(f"bounds must have shape (d,) or (K, d), got {lb_a.shape} and {ub_a.shape}.")
    K = (lb_a if lb_a.ndim == 2 else ub_a).shape[0]
    if n_problems is not None and int(n_problems) != K:
        raise ShapeError(f"bounds give {K} problems but n_problems={n_problems}.")
    d = (lb_a if lb_a.ndim == 2 else ub_a).shape[1]
    lb_a = np.broadcast_to(lb_a, (K, d))
    ub_a = np.broadcast_to(ub_a, (K, d))
    out = []
    for k in range(K):
        try:
            out.append(check_bounds(lb_a[k], ub_a[k]))
        except Exception as exc:
            raise type(exc)(f"problem {k}: {exc}") from None
    return out


def minimize_many(f: Callable[[np.ndarray], np.ndarray], lb, ub, method: str = "pso", *,
                  n_problems: int | None = None, pop_size: int | None = None, max_iter: int | None = None,
                  max_evals: int | None = None, target: float | None = None, tol: float | None = None,
                  patience: int | None = None, stagnation: int | None = None, seed=None,
                  seeds: Sequence | None = None, callback: Callable | None = None, **params) -> MultiResult:
    """Minimise K independent box-bounded problems of dimension d in one batched run.

    Parameters
    ----------
    f : callable
        ``f(X) -> F`` with ``X`` of shape (K, n, d) (row k belongs to problem
        k) and ``F`` of shape (K, n); non-finite losses count as +inf. Called
        once per iteration (per phase for two-phase methods). Rows of problems
        that have already stopped hold their best point and are ignored.
    lb, ub : array_like, shape (d,) or (K, d)
        Bounds, shared by all problems or one row per problem.
    method : str
        A registered population method (:data:`MULTI_METHODS`).
    n_problems : int, optional
        K; needed when the bounds are shared.
    pop_size, max_iter, max_evals, target, tol, patience, stagnation
        As in :func:`robocal.optim.minimize`, applied to every problem
        separately (each problem stops on its own; the batch runs until all have).
    seed : int, SeedSequence or None
        Spawned into K independent streams (problem k uses child k).
    seeds : sequence of int or Generator, optional
        One seed per problem instead (``seeds=range(K)`` equals K single
        :func:`~robocal.optim.minimize` runs with ``seed=k``).
    callback : callable, optional
        ``callback(k, iteration, best_x, best_f)`` after each complete
        iteration of problem k; return True to stop that problem.
    **params
        Algorithm parameters (``get(method).defaults``).

    Returns
    -------
    MultiResult
        ``results[k]`` is problem k's :class:`OptimizeResult`.

    Raises
    ------
    UnknownNameError
        ``method`` is not registered.
    DataError
        ``method`` is not a population method, or bad budgets / seeds.
    ShapeError
        Bounds of inconsistent shapes, or ``f`` returned anything but (K, n).
    """
    cls = get(method)
    if cls.name not in MULTI_METHODS:
        raise DataError(f"method {method!r} is not a population method; minimize_many runs {', '.join(MULTI_METHODS)}.")
    if not callable(f):
        raise DataError(f"f must be callable f(X (K, n, d)) -> (K, n), got {type(f).__name__}.")
    max_iter, max_evals, patience, stagnation, tol, target = _stop_rules(max_iter, max_evals, patience, stagnation,
                                                                         tol, target)
    bounds = _bounds(lb, ub, n_problems)
    K = len(bounds)
    if K < 1:
        raise DataError("need at least one problem (n_problems >= 1).")
    dims = {b[0].size for b in bounds}
    if len(dims) != 1:
        raise ShapeError(f"all problems must have the same dimension, got {sorted(dims)}.")
    rngs = _child_generators(K, seed, seeds)
    planned = _planned_iterations(cls, max_iter, max_evals, pop_size)
    vector = cls.name in _VECTOR_SWARMS and callback is None
    # the vectorised path needs one optimizer object, for its parameters and schedules (all K share them)
    opts = [cls(Problem(_never, b[0], b[1]), pop_size=pop_size, seed=rngs[k], max_iter=planned, **params)
            for k, b in enumerate(bounds[:1] if vector else bounds)]
    if max_iter is None and max_evals is None:
        max_iter = opts[0].max_iter
    if vector:
        return _run_swarms(f, opts[0], rngs, bounds, max_iter=max_iter, max_evals=max_evals, target=target, tol=tol,
                           patience=patience, stagnation=stagnation)

    t0 = time.perf_counter()
    recs = [_Recorder() for _ in range(K)]
    n_evals = np.zeros(K, dtype=int)
    stop: list[str | None] = [None] * K
    batch_losses: list[list[np.ndarray]] = [[] for _ in range(K)]
    rules = [_StopRule(max_iter, max_evals, target, tol, patience, stagnation) for _ in range(K)]
    n_calls = 0
    last_X: list[np.ndarray | None] = [None] * K
    while True:
        active = [k for k in range(K) if stop[k] is None]
        if not active:
            break
        asked = {k: opts[k].ask() for k in active}
        n = asked[active[0]].shape[0]
        if any(a.shape[0] != n for a in asked.values()):  # pragma: no cover - lockstep keeps sizes equal
            raise RuntimeError("problems asked batches of different sizes")
        d = asked[active[0]].shape[1]
        X = np.empty((K, n, d))
        for k in range(K):
            if k in asked:
                X[k] = asked[k]
            else:  # a stopped problem: evaluate a harmless valid row, ignored
                bx = opts[k].best_x
                X[k] = bx if np.all(np.isfinite(bx)) else (last_X[k][0] if last_X[k] is not None else bounds[k][0])
        F = f(X)
        n_calls += 1
        try:
            F = np.asarray(F, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataError(f"objective f returned values that are not numbers ({exc}); return a float array "
                            f"of shape ({K}, {n}).") from None
        if F.shape == (K, n, 1):
            F = F[..., 0]
        if F.shape != (K, n):
            raise ShapeError(f"objective f returned shape {F.shape} for X of shape {X.shape}; it must return "
                             f"one loss per problem and row, shape ({K}, {n}).")
        F = sanitize(F)
        for k in active:
            opt = opts[k]
            Xk = asked[k]
            last_X[k] = Xk
            fk = F[k]
            truncated = False
            if max_evals is not None and n_evals[k] + n > max_evals:
                m = max_evals - n_evals[k]
                fk = np.concatenate([fk[:m], np.full(n - m, np.inf)])
                n_evals[k] += m
                truncated = True
                batch_losses[k].append(F[k][:m])
            else:
                n_evals[k] += n
                batch_losses[k].append(fk)
            marks = opt._marks
            opt.tell(Xk, fk)
            reason = None
            if opt._marks == marks and not truncated:
                if max_evals is not None and n_evals[k] >= max_evals:
                    reason = "max_evals"
                else:
                    continue
            bl = batch_losses[k]
            allf = bl[0] if len(bl) == 1 else np.concatenate(bl)
            recs[k].add(opt.best_f, _finite_mean(allf), n_evals[k], time.perf_counter() - t0)
            batch_losses[k] = []
            it = opt.t
            reason = rules[k](opt.best_f, it, n_evals[k], truncated)
            if callback is not None and it > 0:
                if callback(k, it, opt.best_x.copy(), opt.best_f) and reason is None:
                    reason = "callback"
            stop[k] = reason
    total = time.perf_counter() - t0
    results = [OptimizeResult(x=o.best_x.copy(), fun=float(o.best_f), history=recs[k].freeze(),
                              n_evals=int(n_evals[k]), n_iter=int(o.t), stop_reason=stop[k], method=o.name,
                              time_s=total) for k, o in enumerate(opts)]
    return MultiResult(results=results, x=np.array([r.x for r in results]), fun=np.array([r.fun for r in results]),
                       method=cls.name, time_s=total, n_calls=n_calls)


# --------------------------------------------------------------------------- vectorised swarm path
#: methods advanced as one (K, n, d) array (same draws, same arithmetic as their classes; tested equal)
_VECTOR_SWARMS = ("pso", "ipso", "psoga", "ga")


def _select(mask, a, b):
    """``np.where(mask, a, b)`` for float arrays of one shape, bit for bit: a bitwise blend of the two
    (``np.where`` branches, and is slower on the dense random masks of the GA operators); ``mask``
    broadcasts to their shape."""
    ai, bi = a.view(np.int64), b.view(np.int64)
    r = ai ^ bi
    r &= -mask.astype(np.int64)
    r ^= bi
    return r.view(np.float64)


def _run_swarms(f, tmpl, rngs, bounds, *, max_iter, max_evals, target, tol, patience, stagnation) -> MultiResult:
    """pso / ipso / psoga / ga for K problems as arrays (K, n, d).

    Problem k draws its random numbers from its own Generator exactly as the
    optimizer classes do (:class:`~robocal.optim._streams.Streams`: same
    kinds, same order, same lengths), and the schedules (``_coefficients``,
    ``tau``) come from the optimizer object itself, so each problem's run is
    the single run, bit for bit (tests check it). Per-problem bookkeeping
    (best so far, History rows, the stop rules) is kept as (K,) arrays.
    """
    K, n, d = len(rngs), tmpl.pop_size, tmpl.dim
    shape = (K, n, d)
    LB = np.ascontiguousarray(np.broadcast_to(np.stack([b[0] for b in bounds])[:, None, :], shape))
    UB = np.ascontiguousarray(np.broadcast_to(np.stack([b[1] for b in bounds])[:, None, :], shape))
    SPAN = UB - LB
    ar = np.arange(K)
    t0 = time.perf_counter()

    best_f = np.full(K, np.inf)
    best_x = np.full((K, d), np.nan)
    rec_best, rec_mean, rec_evals, rec_t = [], [], [], []
    stop = np.full(K, None, dtype=object)
    stopped_at = np.full(K, -1)
    active = np.ones(K, dtype=bool)
    n_small = np.zeros(K, dtype=int)
    n_flat = np.zeros(K, dtype=int)
    prev_best = np.full(K, np.inf)
    n_evals = 0
    n_calls = 0
    final_x = np.full((K, d), np.nan)
    final_f = np.full(K, np.inf)
    final_t = np.zeros(K, dtype=int)

    def evaluate(X):
        nonlocal n_calls
        F = f(X)
        n_calls += 1
        try:
            F = np.asarray(F, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataError(f"objective f returned values that are not numbers ({exc}); return a float array "
                            f"of shape {X.shape[:2]}.") from None
        if F.shape == X.shape[:2] + (1,):
            F = F[..., 0]
        if F.shape != X.shape[:2]:
            raise ShapeError(f"objective f returned shape {F.shape} for X of shape {X.shape}; it must return "
                             f"one loss per problem and row, shape {X.shape[:2]}.")
        return sanitize(F)

    def record(X, F, it, truncated):
        """Best so far, the History row and the stop rules after a complete iteration ``it``, for all
        problems at once (the rule of :class:`~robocal.optim.base._StopRule`); True when all have stopped."""
        i = np.argmin(F, axis=1)
        fi = F[ar, i]
        upd = fi < best_f  # a non-finite row is all +inf and never below best_f
        if upd.any():
            best_f[upd] = fi[upd]
            best_x[upd] = X[ar[upd], i[upd]]
        fin = np.isfinite(F)
        allfin = fin.all(axis=1)
        if allfin.all():
            mean = F.mean(axis=1)
        else:
            cnt = fin.sum(axis=1)
            with np.errstate(invalid="ignore"):
                mean = np.where(cnt > 0, np.where(fin, F, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)
            if allfin.any():
                mean[allfin] = F[allfin].mean(axis=1)
        rec_best.append(best_f.copy()); rec_mean.append(mean); rec_evals.append(n_evals)
        rec_t.append(time.perf_counter() - t0)
        has = np.zeros(K, dtype=bool)
        why = np.full(K, None, dtype=object)
        if truncated or (max_evals is not None and n_evals >= max_evals):
            why[active], has[active] = "max_evals", True
        else:
            if target is not None:
                m = active & (best_f <= target)
                why[m], has[m] = "target", True
            if max_iter is not None and it >= max_iter:
                m = active & ~has
                why[m], has[m] = "max_iter", True
        if it > 0 and (tol is not None or stagnation is not None):
            pend = active & ~has
            if tol is not None:
                with np.errstate(invalid="ignore"):
                    improvement = np.where(np.isfinite(prev_best), prev_best - best_f, np.inf)
                n_small[pend] = np.where(improvement < tol, n_small + 1, 0)[pend]
                m = pend & (n_small >= patience)
                why[m], has[m] = "tol", True
                pend &= ~m
            if stagnation is not None:
                n_flat[pend] = np.where(~(best_f < prev_best), n_flat + 1, 0)[pend]
                m = pend & (n_flat >= stagnation)
                why[m], has[m] = "stagnation", True
        prev_best[active] = best_f[active]
        new = active & has
        if new.any():
            stop[new] = why[new]
            stopped_at[new] = len(rec_best)
            final_x[new], final_f[new], final_t[new] = best_x[new], best_f[new], it
            active[new] = False
        return not active.any()

    def run_batch(X):
        """Evaluate X (K, m, d) under the evaluation budget; returns F and whether it was truncated."""
        nonlocal n_evals
        m = X.shape[1]
        F = evaluate(X)
        if max_evals is not None and n_evals + m > max_evals:
            r = max_evals - n_evals
            F[:, r:] = np.inf
            n_evals += r
            return F, True
        n_evals += m
        return F, False

    streams = Streams(rngs, uniform_only=tmpl.name in ("pso", "ipso"))
    steps = (_ga_steps if tmpl.name == "ga" else _swarm_steps)(tmpl, streams, LB, UB, SPAN)
    try:
        X = next(steps)  # every batch the steps yield lies inside the bounds already
        t = 0
        while True:
            F, trunc = run_batch(X)
            if record(X, F, t, trunc):
                break
            tmpl.t = t  # schedules read tau = (t + 1) / T
            X = steps.send((X, F))
            t += 1
    finally:
        streams.finish()
    total = time.perf_counter() - t0
    B, M, E, TT = np.array(rec_best), np.array(rec_mean), np.array(rec_evals, int), np.array(rec_t)
    results = []
    for k in range(K):
        L = stopped_at[k]
        results.append(OptimizeResult(x=final_x[k].copy(), fun=float(final_f[k]),
                                      history=History(B[:L, k].copy(), M[:L, k].copy(), E[:L].copy(), TT[:L].copy()),
                                      n_evals=int(E[L - 1]), n_iter=int(final_t[k]), stop_reason=stop[k],
                                      method=tmpl.name, time_s=total))
    return MultiResult(results=results, x=final_x, fun=final_f, method=tmpl.name, time_s=total, n_calls=n_calls)


def _swarm_steps(tmpl, S, LB, UB, SPAN):
    """PSO._steps (and ImprovedPSO / PSOGA) for K swarms; yields X (K, n, d), receives (X, F).

    The velocity update runs in place on work arrays in the class's order of operations
    (``w V + c1 r1 (P - X) + c2 r2 (g - X)``, left to right), so every value is the class's.
    """
    p = tmpl.params
    K, n, d = LB.shape
    nd = n * d
    vmax = p["vmax_frac"] * SPAN
    nvmax = -vmax
    mode = p.get("boundary", "absorb")
    psoga = tmpl.name == "psoga"
    base = np.arange(K) * n
    if mode == "periodic":
        LBf = LB.reshape(-1)
        SPf = np.where(SPAN > 0, SPAN, 1.0).reshape(-1)
    U = S.random(2 * nd)
    X = LB + U[:, :nd].reshape(K, n, d) * SPAN
    V = (U[:, nd:].reshape(K, n, d) * 2.0 - 1.0) * vmax
    X, F = yield _clip_(X, LB, UB)
    P, PF = X.copy(), F.copy()
    Pr = P.reshape(K * n, d)
    T1, T2 = np.empty((K, n, d)), np.empty((K, n, d))
    W = (np.empty((K, n, d)), SPAN.reshape(-1)) if psoga else None
    while True:
        if psoga:
            X, F = _psoga_ops(X, F, V, W, p, tmpl.tau, LB, UB, S)
        g = Pr[base + np.argmin(PF, axis=1)]
        w, c1, c2 = tmpl._coefficients()
        R = S.random(2 * nd).reshape(K, 2, n, d)
        np.multiply(R[:, 0], c1, out=T1)
        T1 *= np.subtract(P, X, out=T2)
        V *= w
        V += T1
        np.multiply(R[:, 1], c2, out=T1)
        T1 *= np.subtract(g[:, None, :], X, out=T2)
        V += T1
        np.maximum(V, nvmax, out=V)
        np.minimum(V, vmax, out=V)
        Xn = X + V  # a new array: the objective may keep what it is given
        if mode == "periodic":
            i = np.flatnonzero((Xn < LB) | (Xn > UB))
            if i.size:
                Xf = Xn.reshape(-1)
                Xf[i] = LBf[i] + np.mod(Xf[i] - LBf[i], SPf[i])
        elif mode == "absorb":
            V.reshape(-1)[np.flatnonzero((Xn < LB) | (Xn > UB))] = 0.0
        elif mode == "reflect":
            hit = (Xn < LB) | (Xn > UB)
            Xn = np.where(Xn < LB, 2 * LB - Xn, np.where(Xn > UB, 2 * UB - Xn, Xn))
            np.negative(V, out=V, where=hit)
        X, F = yield _clip_(Xn, LB, UB)
        better = F < PF
        np.copyto(P, X, where=np.repeat(better, d, axis=1).reshape(K, n, d))
        np.copyto(PF, F, where=better)


def _clip_(X, LB, UB):
    """Clip X into [LB, UB] in place; returns X."""
    np.maximum(X, LB, out=X)
    return np.minimum(X, UB, out=X)


def _ga_steps(tmpl, S, LB, UB, SPAN):
    """GA._steps for K populations; per-problem draws in the class's order (consecutive uniforms in one call).

    The two parents and the two children of each pair are handled together as (K, 2, npair, d) arrays
    ([A, B] and [C1, C2]; C2's sum is C1's with the terms swapped, the same value), selections are
    bitwise blends (:func:`_select`), and with tournament selection the draws, which do not depend on the
    losses, are made several iterations at a time (:meth:`Streams.integers_random_normal`).
    """
    p = tmpl.params
    K, n, d = LB.shape
    kk = np.arange(K)[:, None]
    X = LB + S.random(n * d).reshape(K, n, d) * SPAN
    X, F = yield _clip_(X, LB, UB)
    pm = p["pm"] if p["pm"] is not None else 1.0 / d
    ne = p["n_elite"]
    nk = n - ne
    npair = (nk + 1) // 2
    ts = p["tournament_size"]
    sbx = p["crossover"] == "sbx"
    n_u = npair + (3 if sbx else 2) * npair * d + nk * d
    LBc, UBc = LB[:, :nk], UB[:, :nk]
    msig = p["mutation_sigma"] * SPAN[:, :nk]
    base = np.arange(K) * n
    e = 1 / (p["eta_c"] + 1)
    chunk = int(np.clip((4 << 20) // (K * 8 * (3 * npair * ts + n_u + nk * d)), 2, 16))  # iterations, ~4-8 MB
    while True:
        order = np.argsort(F, axis=1, kind="stable")
        Ff = F.reshape(-1)
        if p["selection"] == "tournament":
            # two integers(0, n, (npair, ts)) calls, one after the other: one stream of 2 npair ts integers;
            # each tournament's winner is its first candidate of least loss (argmin's rule)
            # (these draws do not depend on the losses: they are made `ahead` iterations at a time)
            ahead = max(1, min(chunk, tmpl.max_iter - tmpl.t))
            C, Uu, Nz = S.integers_random_normal(n, 2 * npair * ts, n_u, nk * d, ahead=ahead)
            Nz = Nz.reshape(K, nk, d)
            C = C.reshape(K, 2 * npair, ts) + base[:, None, None]
            win, best = C[..., 0], Ff[C[..., 0]]
            for t in range(1, ts):
                ft = Ff[C[..., t]]
                up = ft < best
                win = np.where(up, C[..., t], win)
                best = np.minimum(best, ft)
            ia, ib = win[:, :npair], win[:, npair:]
        else:
            rank = np.empty((K, n))
            np.put_along_axis(rank, order, np.arange(n, dtype=float)[None].repeat(K, 0), axis=1)
            w = n - rank
            prob = w / w.sum(axis=1, keepdims=True)
            ia = np.empty((K, npair), dtype=np.int64)
            ib = np.empty((K, npair), dtype=np.int64)
            for j, g in enumerate(S.rngs):
                ia[j] = g.choice(n, size=npair, p=prob[j])
                ib[j] = g.choice(n, size=npair, p=prob[j])
            ia += base[:, None]
            ib += base[:, None]
            Uu = S.random(n_u)
            Nz = S.standard_normal(nk * d).reshape(K, nk, d)
        # parents and children as (K, 2, npair, d): [A, B] and [C1, C2] (the brood is C1 then C2)
        AB = X.reshape(K * n, d)[np.stack([ia, ib], axis=1)]
        BA = AB[:, ::-1]
        o = 0
        do = Uu[:, None, o:o + npair, None] < p["pc"]
        o += npair
        blk = npair * d
        if sbx:
            u = Uu[:, o:o + blk].reshape(K, 1, npair, d); o += blk
            # (2 u) ** e where u <= 0.5, else (1 / (2 (1 - u))) ** e: one power of the chosen base
            beta = _select(u <= 0.5, 2 * u, 1 / (2 * (1 - u))) ** e
            # C1 = 0.5 ((1 + beta) A + (1 - beta) B), C2 = 0.5 ((1 - beta) A + (1 + beta) B)
            CC = (1 + beta) * AB
            CC += (1 - beta) * BA
            CC *= 0.5
            keep = Uu[:, None, o:o + blk].reshape(K, 1, npair, d) >= p["var_prob"]; o += blk
            swap = Uu[:, None, o:o + blk].reshape(K, 1, npair, d) < 0.5; o += blk
            CC = _select(keep, AB, CC)  # C1 <- A, C2 <- B where keep
            CC = _select(swap, CC[:, ::-1], CC)  # the two children exchange the gene where swap
        else:
            a = p["blend_alpha"]
            A, B = AB[:, 0], AB[:, 1]
            lo, hi = np.minimum(A, B), np.maximum(A, B)
            w = hi - lo
            C1 = lo - a * w + Uu[:, o:o + blk].reshape(K, npair, d) * (1 + 2 * a) * w; o += blk
            C2 = lo - a * w + Uu[:, o:o + blk].reshape(K, npair, d) * (1 + 2 * a) * w; o += blk
            CC = np.stack([C1, C2], axis=1)
        C = _select(do, CC, AB).reshape(K, 2 * npair, d)[:, :nk]
        mut = Nz * (msig * max((1.0 - tmpl.tau) ** 2, 1e-6))
        mut += C  # C + noise * sigma
        C = _select(Uu[:, o:o + nk * d].reshape(K, nk, d) < pm, mut, C)
        C, FC = yield _clip_(C, LBc, UBc)
        elite = order[:, :ne]
        X = np.concatenate([X[kk, elite], C], axis=1)
        F = np.concatenate([F[kk, elite], FC], axis=1)


def _swap(mask, a, b):
    """``(np.where(mask, b, a), np.where(mask, a, b))`` bit for bit."""
    t = a.view(np.int64) ^ b.view(np.int64)
    t &= -mask.astype(np.int64)
    return (a.view(np.int64) ^ t).view(np.float64), (b.view(np.int64) ^ t).view(np.float64)


def _psoga_ops(X, F, V, W, p, tau, LB, UB, S):
    """PSOGA._post_eval for K swarms, per-problem draws in the class's order.

    Returns X (written into the work array ``W[0]``: the objective's array stays as it was) and F; V
    changes in place. ``W[1]`` is the flat span (K n d,).
    """
    K, n, d = X.shape
    ar = np.arange(K)
    order = np.argsort(F, axis=1, kind="stable")
    Xw, SPf = W
    np.copyto(Xw, X)
    X, F = Xw, F.copy()
    Xr, Vr, Ff = X.reshape(K * n, d), V.reshape(K * n, d), F.reshape(-1)  # rows of all problems, flat
    base = (ar * n)[:, None]
    k = int(np.floor(p["selection_frac"] * n))
    if k > 0:
        worst, best = (base + order[:, n - k:]).ravel(), (base + order[:, :k]).ravel()
        Xr[worst], Vr[worst], Ff[worst] = Xr[best], Vr[best], Ff[best]
    elite = order[:, 0]
    pc = p["pc_max"] - (p["pc_max"] - p["pc_min"]) * tau
    m = (n - 1) // 2
    nd = n * d
    # per problem, in the class's order: permutation, crossover coins, blend weights (one per
    # crossing pair: a count that differs between problems), mutation coins, mutation noise; the
    # weights and the coins are consecutive uniforms of one draw, split so that the coins line up
    perm = S.permutation(n)
    DO = S.random(m) < pc
    c = DO.sum(axis=1)
    RW, RM = S.random_split(c, m, nd)
    noise = S.standard_normal(nd)
    perm = perm[perm != elite[:, None]].reshape(K, n - 1) + base
    kr, j = np.nonzero(DO)  # crossing pairs, problem by problem, in pair order
    if kr.size:  # arithmetic blends r x_a + (1 - r) x_b (and back), element by element over the flat arrays
        dd = np.arange(d)
        a = (perm[kr, j][:, None] * d + dd).ravel()
        b = (perm[kr, m + j][:, None] * d + dd).ravel()
        r = np.repeat(RW[np.arange(m)[None, :] < c[:, None]], d)
        q = 1 - r
        Xf, Vf = X.reshape(-1), V.reshape(-1)
        xa, xb = Xf[a], Xf[b]
        Xf[a], Xf[b] = r * xa + q * xb, r * xb + q * xa
        va, vb = Vf[a], Vf[b]
        Vf[a], Vf[b] = r * va + q * vb, r * vb + q * va
    # adaptive mutation rates from the mean and least finite loss of each problem (nanmean / nanmin)
    fin = np.isfinite(F)
    with np.errstate(invalid="ignore", divide="ignore"):
        if fin.all():
            f_avg, f_min = F.mean(axis=1)[:, None], F.min(axis=1)[:, None]
            good = F <= f_avg
        else:
            anyf = fin.any(axis=1)
            cnt = fin.sum(axis=1)
            f_avg = np.where(anyf, np.where(fin, F, 0.0).sum(axis=1) / np.maximum(cnt, 1), 0.0)
            allfin = fin.all(axis=1)
            if allfin.any():
                f_avg[allfin] = F[allfin].mean(axis=1)
            f_min = np.where(anyf, np.where(fin, F, np.inf).min(axis=1), 0.0)
            f_avg, f_min = f_avg[:, None], f_min[:, None]
            good = fin & (F <= f_avg)
        denom = f_avg - f_min
        frac = np.where(denom > 0, (f_avg - F) / denom, 0.0)
    pm = np.where(good, p["pm_max"] - (p["pm_max"] - p["pm_min"]) * np.clip(frac, 0, 1), p["pm_max"])
    pm[ar, elite] = 0.0
    mut = np.flatnonzero(RM < np.repeat(pm, d, axis=1))
    if mut.size:  # X + noise * sigma, sigma = mutation_sigma (ub - lb) max(1 - tau, 1e-3), where the coin says so
        Xf = X.reshape(-1)
        Xf[mut] = Xf[mut] + noise.reshape(-1)[mut] * (p["mutation_sigma"] * SPf[mut] * max(1.0 - tau, 1e-3))
    return _clip_(X, LB, UB), F
