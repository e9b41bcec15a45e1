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
from .base import OptimizeResult, Problem, _Recorder, _StopRule, _finite_mean, _planned_iterations, _stop_rules, get, sanitize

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
    opts = [cls(Problem(_never, b[0], b[1]), pop_size=pop_size, seed=rngs[k], max_iter=planned, **params)
            for k, b in enumerate(bounds)]
    if max_iter is None and max_evals is None:
        max_iter = opts[0].max_iter
    if cls.name in _VECTOR_SWARMS and callback is None:
        return _run_swarms(f, opts, rngs, bounds, max_iter=max_iter, max_evals=max_evals, target=target, tol=tol,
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


def _stack(rngs, draw):
    return np.stack([draw(g) for g in rngs])


def _run_swarms(f, opts, rngs, bounds, *, max_iter, max_evals, target, tol, patience, stagnation) -> MultiResult:
    """pso / ipso / psoga for K problems as arrays (K, n, d).

    Problem k draws its random numbers from its own Generator in exactly the
    order :class:`robocal.optim.pso.PSO` / ``ImprovedPSO`` / ``PSOGA`` do, and
    the schedules (``_coefficients``, ``tau``) come from the optimizer object
    itself, so each problem's run equals the single run (tests check 1e-12).
    """
    tmpl = opts[0]
    p = tmpl.params
    K, n, d = len(opts), tmpl.pop_size, tmpl.dim
    lb = np.stack([b[0] for b in bounds])[:, None, :]
    ub = np.stack([b[1] for b in bounds])[:, None, :]
    ar = np.arange(K)
    t0 = time.perf_counter()

    best_f = np.full(K, np.inf)
    best_x = np.full((K, d), np.nan)
    rec_best, rec_mean, rec_evals, rec_t = [], [], [], []
    stop: list[str | None] = [None] * K
    stopped_at = np.full(K, -1)
    n_small = np.zeros(K, dtype=int)
    n_flat = np.zeros(K, dtype=int)
    prev_best = np.full(K, np.inf)
    n_evals = 0
    n_calls = 0
    final_x = np.full((K, d), np.nan)
    final_f = np.full(K, np.inf)
    final_t = np.zeros(K, dtype=int)

    def clip(X):
        return np.minimum(np.maximum(X, lb), ub)

    def evaluate(X):
        nonlocal n_calls
        F = np.asarray(f(X), dtype=float)
        n_calls += 1
        if F.shape == X.shape[:2] + (1,):
            F = F[..., 0]
        if F.shape != X.shape[:2]:
            raise ShapeError(f"objective f returned shape {F.shape} for X of shape {X.shape}; it must return "
                             f"one loss per problem and row, shape {X.shape[:2]}.")
        return sanitize(F)

    def tell_best(X, F):
        fin = np.isfinite(F).any(axis=1)
        i = np.argmin(F, axis=1)
        fi = F[ar, i]
        upd = fin & (fi < best_f)
        best_f[upd] = fi[upd]
        best_x[upd] = X[ar, i][upd]

    def record(F, it, truncated):
        """Bookkeeping after a complete iteration ``it``; returns True when every problem has stopped."""
        fin = np.isfinite(F)
        cnt = fin.sum(axis=1)
        with np.errstate(invalid="ignore"):
            mean = np.where(cnt > 0, np.where(fin, F, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)
        allfin = fin.all(axis=1)
        if allfin.any():
            mean[allfin] = F[allfin].mean(axis=1)
        rec_best.append(best_f.copy()); rec_mean.append(mean); rec_evals.append(n_evals)
        rec_t.append(time.perf_counter() - t0)
        act = stopped_at < 0
        has = np.zeros(K, dtype=bool)
        why = np.empty(K, dtype=object)
        if truncated or (max_evals is not None and n_evals >= max_evals):
            why[act], has[act] = "max_evals", True
        else:
            if target is not None:
                m = act & (best_f <= target)
                why[m], has[m] = "target", True
            if max_iter is not None and it >= max_iter:
                m = act & ~has
                why[m], has[m] = "max_iter", True
        if it > 0:
            pend = act & ~has
            with np.errstate(invalid="ignore"):
                improvement = np.where(np.isfinite(prev_best), prev_best - best_f, np.inf)
            if tol is not None:
                n_small[pend] = np.where(improvement < tol, n_small + 1, 0)[pend]
                m = pend & (n_small >= patience)
                why[m], has[m] = "tol", True
                pend &= ~m
            if stagnation is not None:
                n_flat[pend] = np.where(~(best_f < prev_best), n_flat + 1, 0)[pend]
                m = pend & (n_flat >= stagnation)
                why[m], has[m] = "stagnation", True
        prev_best[act] = best_f[act]
        new = act & has
        if new.any():
            for k in np.flatnonzero(new):
                stop[k] = why[k]
            stopped_at[new] = len(rec_best)
            final_x[new], final_f[new], final_t[new] = best_x[new], best_f[new], it
        return all(s is not None for s in stop)

    def run_batch(X):
        """Evaluate X (K, m, d) under the evaluation budget; returns F and whether it was truncated."""
        nonlocal n_evals
        m = X.shape[1]
        F = evaluate(X)
        if max_evals is not None and n_evals + m > max_evals:
            r = max_evals - n_evals
            F = F.copy()
            F[:, r:] = np.inf
            n_evals += r
            return F, True
        n_evals += m
        return F, False

    steps = (_ga_steps if tmpl.name == "ga" else _swarm_steps)(tmpl, rngs, lb, ub, clip)
    X = next(steps)
    t = 0
    while True:
        X = clip(X)
        F, trunc = run_batch(X)
        tell_best(X, F)
        if record(F, t, trunc):
            break
        tmpl.t = t  # schedules read tau = (t + 1) / T
        X = steps.send((X, F))
        t += 1
    total = time.perf_counter() - t0
    B, M, E, TT = np.array(rec_best), np.array(rec_mean), np.array(rec_evals, int), np.array(rec_t)
    results = []
    for k in range(K):
        L = stopped_at[k]
        from .base import History

        results.append(OptimizeResult(x=final_x[k].copy(), fun=float(final_f[k]),
                                      history=History(B[:L, k].copy(), M[:L, k].copy(), E[:L].copy(), TT[:L].copy()),
                                      n_evals=int(E[L - 1]), n_iter=int(final_t[k]), stop_reason=stop[k],
                                      method=tmpl.name, time_s=total))
    return MultiResult(results=results, x=final_x, fun=final_f, method=tmpl.name, time_s=total, n_calls=n_calls)


def _swarm_steps(tmpl, rngs, lb, ub, clip):
    """PSO._steps (and ImprovedPSO / PSOGA) for K swarms; yields X (K, n, d), receives (X, F)."""
    p = tmpl.params
    K, n, d = len(rngs), tmpl.pop_size, tmpl.dim
    span = ub - lb
    vmax = p["vmax_frac"] * span
    mode = p.get("boundary", "absorb")
    psoga = tmpl.name == "psoga"
    kk = np.arange(K)[:, None]
    ar = np.arange(K)
    X = lb + _stack(rngs, lambda g: g.random((n, d))) * span
    V = (_stack(rngs, lambda g: g.random((n, d))) * 2.0 - 1.0) * vmax
    X, F = yield X
    P, PF = X.copy(), F.copy()
    while True:
        tau = tmpl.tau
        if psoga:
            X, F, V = _psoga_ops(X, F, V, p, tau, span, lb, ub, rngs, kk)
        g = P[ar, np.argmin(PF, axis=1)][:, None, :]
        w, c1, c2 = tmpl._coefficients()
        R = _stack(rngs, lambda gg: gg.random((2, n, d)))
        V = w * V + c1 * R[:, 0] * (P - X) + c2 * R[:, 1] * (g - X)
        V = np.minimum(np.maximum(V, -vmax), vmax)
        Xn = X + V
        hit = (Xn < lb) | (Xn > ub)
        if mode == "periodic":
            if hit.any():
                sp = np.where(span > 0, span, 1.0)
                Xn = np.where(hit, lb + np.mod(Xn - lb, sp), Xn)
        elif mode == "absorb":
            V = np.where(hit, 0.0, V)
        elif mode == "reflect":
            Xn = np.where(Xn < lb, 2 * lb - Xn, np.where(Xn > ub, 2 * ub - Xn, Xn))
            V = np.where(hit, -V, V)
        X, F = yield clip(Xn)
        better = F < PF
        P[better] = X[better]
        PF[better] = F[better]


def _ga_steps(tmpl, rngs, lb, ub, clip):
    """GA._steps for K populations; per-problem draws in the class's order (consecutive uniforms in one call)."""
    p = tmpl.params
    K, n, d = len(rngs), tmpl.pop_size, tmpl.dim
    span = ub - lb
    kk = np.arange(K)[:, None]
    X = lb + _stack(rngs, lambda g: g.random((n, d))) * span
    X, F = yield X
    pm = p["pm"] if p["pm"] is not None else 1.0 / d
    ne = p["n_elite"]
    nk = n - ne
    npair = (nk + 1) // 2
    ts = p["tournament_size"]
    sbx = p["crossover"] == "sbx"
    n_u = npair + (3 if sbx else 2) * npair * d + nk * d
    while True:
        order = np.argsort(F, axis=1, kind="stable")
        if p["selection"] == "tournament":
            CA = np.empty((K, npair, ts), dtype=np.int64)
            CB = np.empty((K, npair, ts), dtype=np.int64)
            Uu = np.empty((K, n_u))
            Nz = np.empty((K, nk * d))
            for j, g in enumerate(rngs):
                CA[j] = g.integers(0, n, (npair, ts))
                CB[j] = g.integers(0, n, (npair, ts))
                Uu[j] = g.random(n_u)
                Nz[j] = g.standard_normal(nk * d)
            ia = np.take_along_axis(CA, np.argmin(F[kk[..., None], CA], axis=2)[..., None], axis=2)[..., 0]
            ib = np.take_along_axis(CB, np.argmin(F[kk[..., None], CB], axis=2)[..., None], axis=2)[..., 0]
        else:
            rank = np.empty((K, n))
            np.put_along_axis(rank, order, np.arange(n, dtype=float)[None].repeat(K, 0), axis=1)
            w = n - rank
            prob = w / w.sum(axis=1, keepdims=True)
            ia = np.empty((K, npair), dtype=np.int64)
            ib = np.empty((K, npair), dtype=np.int64)
            Uu = np.empty((K, n_u))
            Nz = np.empty((K, nk * d))
            for j, g in enumerate(rngs):
                ia[j] = g.choice(n, size=npair, p=prob[j])
                ib[j] = g.choice(n, size=npair, p=prob[j])
                Uu[j] = g.random(n_u)
                Nz[j] = g.standard_normal(nk * d)
        A, B = X[kk, ia], X[kk, ib]
        o = 0
        do = (Uu[:, o:o + npair] < p["pc"])[..., None]
        o += npair
        blk = npair * d
        if sbx:
            u = Uu[:, o:o + blk].reshape(K, npair, d); o += blk
            eta = p["eta_c"]
            beta = np.where(u <= 0.5, (2 * u) ** (1 / (eta + 1)), (1 / (2 * (1 - u))) ** (1 / (eta + 1)))
            C1 = 0.5 * ((1 + beta) * A + (1 - beta) * B)
            C2 = 0.5 * ((1 - beta) * A + (1 + beta) * B)
            keep = Uu[:, o:o + blk].reshape(K, npair, d) >= p["var_prob"]; o += blk
            C1, C2 = np.where(keep, A, C1), np.where(keep, B, C2)
            swap = Uu[:, o:o + blk].reshape(K, npair, d) < 0.5; o += blk
            C1, C2 = np.where(swap, C2, C1), np.where(swap, C1, C2)
        else:
            a = p["blend_alpha"]
            lo, hi = np.minimum(A, B), np.maximum(A, B)
            w = hi - lo
            C1 = lo - a * w + Uu[:, o:o + blk].reshape(K, npair, d) * (1 + 2 * a) * w; o += blk
            C2 = lo - a * w + Uu[:, o:o + blk].reshape(K, npair, d) * (1 + 2 * a) * w; o += blk
        C1, C2 = np.where(do, C1, A), np.where(do, C2, B)
        C = np.concatenate([C1, C2], axis=1)[:, :nk]
        sigma = p["mutation_sigma"] * span * max((1.0 - tmpl.tau) ** 2, 1e-6)
        mask = Uu[:, o:o + nk * d].reshape(K, nk, d) < pm
        C = np.where(mask, C + Nz.reshape(K, nk, d) * sigma, C)
        C, FC = yield clip(C)
        elite = order[:, :ne]
        X = np.concatenate([X[kk, elite], C], axis=1)
        F = np.concatenate([F[kk, elite], FC], axis=1)


def _psoga_ops(X, F, V, p, tau, span, lb, ub, rngs, kk):
    """PSOGA._post_eval for K swarms; per-problem draws in the class's order."""
    K, n, d = X.shape
    order = np.argsort(F, axis=1, kind="stable")
    X, F, V = X.copy(), F.copy(), V.copy()
    k = int(np.floor(p["selection_frac"] * n))
    if k > 0:
        worst, best = order[:, n - k:], order[:, :k]
        X[kk, worst], V[kk, worst], F[kk, worst] = X[kk, best], V[kk, best], F[kk, best]
    elite = order[:, 0]
    pc = p["pc_max"] - (p["pc_max"] - p["pc_min"]) * tau
    m = (n - 1) // 2
    nd = n * d
    Perm = np.empty((K, n), dtype=np.int64)
    U = np.empty((K, m))
    Mr = np.empty((K, nd))
    Nz = np.empty((K, nd))
    r_parts = []
    # per problem, in the class's order: permutation, crossover coin flips, blend weights
    # (one per pair that crosses), mutation coins, mutation noise; consecutive uniform
    # draws are concatenated into one call (the same stream values)
    for j, g in enumerate(rngs):
        Perm[j] = g.permutation(n)
        u = g.random(m)
        U[j] = u
        c = int(np.count_nonzero(u < pc))
        rest = g.random(c + nd)
        r_parts.append(rest[:c])
        Mr[j] = rest[c:]
        Nz[j] = g.standard_normal(nd)
    perm = Perm[Perm != elite[:, None]].reshape(K, n - 1)
    A, Bi = perm[:, :m], perm[:, m:2 * m]
    DO = U < pc
    Rr = np.zeros((K, m))
    Rr[DO] = np.concatenate(r_parts) if r_parts else np.zeros(0)
    Rr = Rr[..., None]
    masks = Mr.reshape(K, n, d)
    noise = Nz.reshape(K, n, d)
    do3 = DO[..., None]
    xa, xb, va, vb = X[kk, A], X[kk, Bi], V[kk, A], V[kk, Bi]
    X[kk, A] = np.where(do3, Rr * xa + (1 - Rr) * xb, xa)
    X[kk, Bi] = np.where(do3, Rr * xb + (1 - Rr) * xa, xb)
    V[kk, A] = np.where(do3, Rr * va + (1 - Rr) * vb, va)
    V[kk, Bi] = np.where(do3, Rr * vb + (1 - Rr) * va, vb)
    fin = np.isfinite(F)
    anyf = fin.any(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cnt = fin.sum(axis=1)
        f_avg = np.where(anyf, np.where(fin, F, 0.0).sum(axis=1) / np.maximum(cnt, 1), 0.0)
        allfin = fin.all(axis=1)
        if allfin.any():
            f_avg[allfin] = F[allfin].mean(axis=1)
        f_min = np.where(anyf, np.where(fin, F, np.inf).min(axis=1), 0.0)
        f_avg, f_min = f_avg[:, None], f_min[:, None]
        denom = f_avg - f_min
        frac = np.where(denom > 0, (f_avg - F) / denom, 0.0)
    pm = np.where(fin & (F <= f_avg), p["pm_max"] - (p["pm_max"] - p["pm_min"]) * np.clip(frac, 0, 1), p["pm_max"])
    pm[np.arange(K), elite] = 0.0
    mask = masks < pm[..., None]
    sigma = p["mutation_sigma"] * span * max(1.0 - tau, 1e-3)
    X = np.where(mask, X + noise * sigma, X)
    X = np.clip(X, lb, ub)
    return X, F, V
