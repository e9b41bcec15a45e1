"""minimize_many: K problems in one batched run equal K single minimize runs."""

import numpy as np
import pytest

from robocal.errors import DataError, ShapeError
from robocal.optim import MULTI_METHODS, Problem, minimize, minimize_many

K, D = 5, 3
C = np.random.default_rng(5).uniform(-2, 2, (K, D))


def f_many(X):
    return np.sum((X - C[:, None, :]) ** 2, -1) + np.sum(np.cos(3 * X), -1)


def f_one(k):
    return lambda X: np.sum((X - C[k]) ** 2, -1) + np.sum(np.cos(3 * X), -1)


@pytest.mark.parametrize("method", MULTI_METHODS)
def test_equals_single_runs(method):
    kw = dict(max_iter=15, pop_size=12)
    r = minimize_many(f_many, [-4] * D, [4] * D, method, n_problems=K, seeds=range(K), **kw)
    assert len(r) == K and r.x.shape == (K, D)
    for k in range(K):
        s = minimize(Problem(f_one(k), [-4] * D, [4] * D), method, seed=k, **kw)
        np.testing.assert_allclose(r.x[k], s.x, atol=1e-12, rtol=0)
        assert abs(r.fun[k] - s.fun) <= 1e-12
        np.testing.assert_allclose(r[k].history.best, s.history.best, atol=1e-12, rtol=0)
        assert r[k].n_evals == s.n_evals and r[k].stop_reason == s.stop_reason and r[k].n_iter == s.n_iter
        assert len(r[k].history) == len(s.history) == 16


@pytest.mark.parametrize("method", ["pso", "psoga", "ga"])
def test_stop_rules_per_problem_equal_single(method):
    kw = dict(max_evals=200, stagnation=3, pop_size=12)
    r = minimize_many(f_many, [-4] * D, [4] * D, method, n_problems=K, seeds=range(K), **kw)
    for k in range(K):
        s = minimize(Problem(f_one(k), [-4] * D, [4] * D), method, seed=k, **kw)
        assert r[k].stop_reason == s.stop_reason and r[k].n_evals == s.n_evals
        np.testing.assert_allclose(r[k].history.best, s.history.best, atol=1e-12, rtol=0)


@pytest.mark.parametrize("method", ["pso", "ipso", "psoga", "ga"])
def test_bounds_respected_per_problem(method):
    lb = np.column_stack([np.arange(K) - 0.5] * D).astype(float)
    ub = lb + 0.25
    seen = []

    def f(X):
        seen.append(X.copy())
        return np.sum(X**2, -1)

    r = minimize_many(f, lb, ub, method, max_iter=10, pop_size=10, seed=1)
    for X in seen:
        assert np.all(X >= lb[:, None, :]) and np.all(X <= ub[:, None, :])
    assert np.all(r.x >= lb) and np.all(r.x <= ub)


def test_periodic_default_for_pso_matches_and_seed_spawning():
    r1 = minimize_many(f_many, [-1] * D, [1] * D, "pso", n_problems=K, max_iter=10, seed=3)
    r2 = minimize_many(f_many, [-1] * D, [1] * D, "pso", n_problems=K, max_iter=10, seed=3)
    np.testing.assert_array_equal(r1.x, r2.x)
    kids = np.random.SeedSequence(3).spawn(K)
    s = minimize(Problem(f_one(2), [-1] * D, [1] * D), "pso", max_iter=10, seed=np.random.default_rng(kids[2]))
    np.testing.assert_allclose(r1.x[2], s.x, atol=1e-12)


def test_nan_losses_and_bad_input():
    def f(X):
        F = np.sum(X**2, -1)
        F[:, ::2] = np.nan
        return F

    r = minimize_many(f, [-1] * D, [1] * D, "psoga", n_problems=3, max_iter=5, seed=0)
    assert np.all(np.isfinite(r.fun))
    with pytest.raises(ShapeError):
        minimize_many(lambda X: np.zeros(X.shape[0]), [-1] * D, [1] * D, "pso", n_problems=3, max_iter=2)
    with pytest.raises(DataError):
        minimize_many(f_many, [-1] * D, [1] * D, "lm", n_problems=3)
    with pytest.raises(DataError):
        minimize_many(f_many, [-1] * D, [1] * D, "pso")  # shared bounds need n_problems
    with pytest.raises(DataError):
        minimize_many(f_many, [-1] * D, [1] * D, "pso", n_problems=3, seeds=[0, 1])


@pytest.mark.parametrize("method,params", [("ga", {"selection": "roulette", "crossover": "blend"}),
                                           ("pso", {"boundary": "reflect"}), ("psoga", {"boundary": "periodic"}),
                                           ("ipso", {"strategy": "natural_exp", "boundary": "clip"})])
def test_variants_equal_single_runs(method, params):
    kw = dict(max_iter=12, pop_size=10, **params)
    r = minimize_many(f_many, [-1] * D, [1] * D, method, n_problems=K, seeds=range(K), **kw)
    for k in range(K):
        s = minimize(Problem(f_one(k), [-1] * D, [1] * D), method, seed=k, **kw)
        np.testing.assert_allclose(r.x[k], s.x, atol=1e-12, rtol=0)
        np.testing.assert_allclose(r[k].history.best, s.history.best, atol=1e-12, rtol=0)
        np.testing.assert_allclose(r[k].history.mean, s.history.mean, atol=1e-9, rtol=1e-12)


@pytest.mark.parametrize("method", ["pso", "ipso", "psoga", "ga"])
def test_batches_given_to_the_objective_are_not_changed_afterwards(method):
    # the vectorised path works in place on its own arrays; what the objective was given stays as it was
    kept = []

    def f(X):
        kept.append((X, X.copy()))
        return f_many(X)

    minimize_many(f, [-4] * D, [4] * D, method, n_problems=K, seeds=range(K), max_iter=12, pop_size=10)
    assert len(kept) == 13
    for X, X0 in kept:
        np.testing.assert_array_equal(X, X0)
