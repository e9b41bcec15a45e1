"""Conformance checks run over the whole optimizer registry."""

import numpy as np
import pytest

from robocal.optim import Problem, functions, get, minimize, names

D = 10
LB = np.full(D, -5.0)
UB = np.full(D, 8.0)  # asymmetric: the box centre is not the optimum


class Counting:
    """Batched objective that records every row it is asked for."""

    def __init__(self, f):
        self.f = f
        self.rows = []
        self.calls = 0

    def __call__(self, X):
        self.calls += 1
        self.rows.append(np.array(X, copy=True))
        return self.f(X)

    @property
    def X(self):
        return np.concatenate(self.rows) if self.rows else np.zeros((0, D))


def make_problem(f, lb=LB, ub=UB, shift=None):
    """Problem with residuals too, so 'lm' runs on the same objective."""
    s = np.zeros(len(lb)) if shift is None else np.asarray(shift, float)
    g = functions.shifted(f, s) if shift is not None else f
    return Problem(g, lb, ub, residuals=lambda x: x - s)


@pytest.mark.parametrize("method", names())
def test_points_in_bounds(method):
    # optimum (10, ...) lies outside the box: the methods push against the upper walls
    shift = np.full(D, 10.0)
    cnt = Counting(functions.shifted(functions.sphere, shift))
    prob = Problem(cnt, LB, UB, residuals=lambda x: (cnt(x[None, :]) * 0 + (x - shift)))
    res = minimize(prob, method, max_evals=600, seed=1)
    X = cnt.X
    assert X.shape[0] >= 1
    assert np.all(X >= LB) and np.all(X <= UB)
    assert np.all(res.x >= LB) and np.all(res.x <= UB)
    # the best point is pulled from the box centre (1.5) towards the violated upper wall
    assert res.x.mean() > 3.0


@pytest.mark.parametrize("method", names())
def test_seeded_determinism(method):
    prob = make_problem(functions.rastrigin, shift=np.linspace(-1, 1, D))
    a = minimize(prob, method, max_iter=20, seed=123)
    b = minimize(prob, method, max_iter=20, seed=123)
    for k in ("best", "mean", "evals"):
        np.testing.assert_array_equal(getattr(a.history, k), getattr(b.history, k))
    np.testing.assert_array_equal(a.x, b.x)
    assert a.fun == b.fun and a.n_evals == b.n_evals
    if not get(method).least_squares:  # deterministic methods: no seed to vary
        c = minimize(prob, method, max_iter=20, seed=124)
        assert not np.array_equal(a.history.mean, c.history.mean)


@pytest.mark.parametrize("method", names())
def test_nan_and_inf_losses(method):
    def f(X):
        out = functions.sphere(X - 1.0)
        out[X[:, 0] < 0] = np.nan
        out[X[:, 1] < 0] = np.inf
        out[X[:, 2] < -2] = -np.inf  # -inf must not count as a best either
        return out

    def r(x):
        if x[0] < 0:
            return np.full(D, np.nan)
        return x - 1.0

    res = minimize(Problem(f, LB, UB, residuals=r), method, max_evals=800, seed=3)
    assert np.isfinite(res.fun)
    assert res.x[0] >= 0 and res.x[1] >= 0 and res.x[2] >= -2
    assert np.all(np.isfinite(res.history.best[np.isfinite(res.history.best)]))
    assert not np.isnan(res.history.best).any()
    # every loss non-finite: no crash, no best
    res = minimize(Problem(lambda X: np.full(len(X), np.nan), LB, UB,
                           residuals=lambda x: np.full(D, np.nan)), method, max_evals=200, seed=0)
    assert res.fun == np.inf and res.n_evals <= 200


@pytest.mark.parametrize("method", names())
@pytest.mark.parametrize("budget", [1, 37, 101])
def test_budget_exact(method, budget):
    # Rosenbrock: no method converges within 101 evaluations (the least-squares ones start at
    # x0 = -1.2: from the box centre MINPACK's lm converges in 77, trf in 122; from -1.2 they need ~300)
    cnt = Counting(functions.rosenbrock)
    prob = Problem(cnt, LB, UB, residuals=lambda x: np.concatenate(
        [10.0 * (x[1:] - x[:-1] ** 2), 1.0 - x[:-1]]) + 0 * cnt(x[None, :])[0])
    kw = {"x0": np.full(D, -1.2)} if get(method).least_squares else {}
    res = minimize(prob, method, max_evals=budget, seed=0, **kw)
    seen = cnt.X.shape[0] - (1 if get(method).least_squares else 0)  # lm, trf: one final f(x) for fun
    assert res.n_evals == budget
    assert seen == budget
    assert res.stop_reason == "max_evals"
    assert res.history.evals[-1] == budget


@pytest.mark.parametrize("method", names())
def test_sphere_10d_default_budget(method):
    prob = make_problem(functions.sphere, shift=np.linspace(-2.0, 3.0, D))
    res = minimize(prob, method, seed=0)
    assert res.fun < 1e-6, f"{method}: {res.fun:.3g} after {res.n_evals} evaluations"
    assert res.stop_reason in ("max_iter", "tol")
    # the trace is monotone and ends at the reported best (lm traces sum r^2 = f here)
    assert np.all(np.diff(res.history.best) <= 0)
    assert res.history.best[-1] == pytest.approx(res.fun, abs=1e-12)


@pytest.mark.parametrize("method", names())
def test_class_attributes(method):
    cls = get(method)
    assert cls.name == method
    assert isinstance(cls.defaults, dict)
    assert cls.min_pop_size >= 1 and cls.default_pop_size >= cls.min_pop_size
