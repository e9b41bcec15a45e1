"""Problem validation, minimize's stop rules, registry and ask/tell protocol."""

import numpy as np
import pytest

from robocal.errors import BoundsError, DataError, ShapeError, UnknownNameError
from robocal.optim import (History, OptimizeResult, Optimizer, Problem, describe, functions, get, minimize,
                           names)

LB, UB = [-5.0] * 4, [5.0] * 4


def test_registry_names():
    assert set(names()) >= {"pso", "ipso", "psoga", "lm"}
    with pytest.raises(UnknownNameError, match="unknown optimizer 'nope'"):
        get("nope")
    desc = dict(describe())
    assert desc["pso"]["w"] == get("pso").defaults["w"]
    assert "pop_size" in desc["pso"] and "max_iter" in desc["pso"]


def test_lb_greater_than_ub():
    with pytest.raises(BoundsError, match=r"lb > ub in dimension\(s\) 1"):
        Problem(functions.sphere, [0, 2, 0], [1, 1, 1])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_bounds(bad):
    with pytest.raises(BoundsError, match="finite"):
        Problem(functions.sphere, [0, bad], [1, 1])


def test_bounds_length_mismatch():
    with pytest.raises(BoundsError, match="equal length"):
        Problem(functions.sphere, [0, 0], [1, 1, 1])


def test_no_objective():
    with pytest.raises(DataError, match="needs an objective"):
        Problem(None, LB, UB)


@pytest.mark.parametrize("bad", [lambda X: np.zeros((len(X), 2)), lambda X: np.zeros(len(X) + 1),
                                 lambda X: 1.0])
def test_objective_wrong_shape(bad):
    with pytest.raises(ShapeError, match=r"must return one loss per row"):
        minimize(Problem(bad, LB, UB), "pso", max_iter=2, seed=0)


def test_column_objective_accepted():
    res = minimize(Problem(lambda X: functions.sphere(X)[:, None], LB, UB), "pso", max_iter=5, seed=0)
    assert np.isfinite(res.fun)


def test_unknown_parameter():
    with pytest.raises(DataError, match=r"unknown parameter\(s\) \['omega'\]"):
        minimize(Problem(functions.sphere, LB, UB), "pso", omega=0.5)


def test_pop_size_below_minimum():
    for name in names():
        cls = get(name)
        if cls.min_pop_size > 1:
            with pytest.raises(DataError, match=f"below the minimum of {cls.min_pop_size}"):
                cls(Problem(functions.sphere, LB, UB), pop_size=cls.min_pop_size - 1)


def test_lm_needs_residuals():
    with pytest.raises(DataError, match="needs residuals"):
        minimize(Problem(functions.sphere, LB, UB), "lm")


def test_stop_target_and_history_shape():
    res = minimize(Problem(functions.sphere, LB, UB), "pso", target=1e-3, seed=0)
    assert res.stop_reason == "target" and res.fun <= 1e-3
    h = res.history
    assert isinstance(h, History) and isinstance(res, OptimizeResult)
    assert len(h) == res.n_iter + 1  # row 0 = initial population
    assert h.best.shape == h.mean.shape == h.evals.shape == h.time_s.shape
    assert np.all(np.diff(h.evals) > 0) and np.all(np.diff(h.time_s) >= 0)
    assert np.all(h.mean >= h.best - 1e-12)


def test_stop_tol_patience():
    prob = Problem(functions.sphere, LB, UB)
    a = minimize(prob, "pso", tol=1e-3, seed=0)
    assert a.stop_reason == "tol"
    imp = -np.diff(a.history.best)
    assert imp[-1] < 1e-3
    b = minimize(prob, "pso", tol=1e-3, patience=5, seed=0)
    assert b.stop_reason == "tol" and b.n_iter > a.n_iter
    assert np.all(imp[-1:] < 1e-3)
    assert np.all(-np.diff(b.history.best)[-5:] < 1e-3)


def test_stop_stagnation():
    # constant objective: nothing ever improves after the initial population
    res = minimize(Problem(lambda X: np.ones(len(X)), LB, UB), "pso", stagnation=3, seed=0)
    assert res.stop_reason == "stagnation" and res.n_iter == 3


def test_callback_stops_and_sees_progress():
    seen = []

    def cb(it, x, f):
        seen.append((it, f))
        return it >= 4

    res = minimize(Problem(functions.sphere, LB, UB), "ipso", callback=cb, seed=0)
    assert res.stop_reason == "callback" and res.n_iter == 4
    assert [s[0] for s in seen] == [1, 2, 3, 4]
    assert seen[-1][1] == res.fun
    seen.clear()
    res = minimize(Problem(functions.sphere, LB, UB), "ipso", callback=lambda *a: seen.append(a), max_iter=6, seed=0)
    assert res.stop_reason == "max_iter" and [s[0] for s in seen] == [1, 2, 3, 4, 5, 6]


def test_progress_bar_runs():
    res = minimize(Problem(functions.sphere, LB, UB), "pso", max_iter=3, progress=True, seed=0)
    assert res.n_iter == 3
    res = minimize(Problem(functions.sphere, LB, UB), "rbmo", max_evals=95, progress=True, seed=0)
    assert res.n_evals == 95 and res.stop_reason == "max_evals"
    res = minimize(Problem(None, LB, UB, residuals=lambda x: x - 1), "lm", progress=True)
    assert res.fun < 1e-12


def test_ask_tell_protocol_manual_loop():
    prob = Problem(functions.sphere, LB, UB)
    opt = get("pso")(prob, pop_size=8, seed=0, max_iter=10)
    with pytest.raises(DataError, match="without a pending ask"):
        opt.tell(np.zeros((8, 4)), np.zeros(8))
    X = opt.ask()
    np.testing.assert_array_equal(X, opt.ask())  # ask is idempotent until tell
    with pytest.raises(ShapeError):
        opt.tell(X, np.zeros(3))
    for _ in range(10):
        X = opt.ask()
        opt.tell(X, prob.f(X))
    assert opt.t == 9 and np.isfinite(opt.best_f)
    assert isinstance(opt, Optimizer)


def test_instance_method_and_bad_budget():
    prob = Problem(functions.sphere, LB, UB)
    opt = get("pso")(prob, seed=0, max_iter=5)
    assert minimize(prob, opt).n_iter == 5
    with pytest.raises(DataError, match="max_evals must be a positive integer"):
        minimize(prob, "pso", max_evals=0)
    with pytest.raises(DataError, match="Optimizer instance together with"):
        minimize(prob, get("pso")(prob, seed=0), seed=1)
    with pytest.raises(DataError, match="different Problem"):
        minimize(Problem(functions.sphere, LB, UB), opt)


def test_seed_generator_accepted():
    prob = Problem(functions.sphere, LB, UB)
    a = minimize(prob, "pso", max_iter=5, seed=np.random.default_rng(7))
    b = minimize(prob, "pso", max_iter=5, seed=np.random.default_rng(7))
    assert a.fun == b.fun


def test_fixed_dimension_lb_equals_ub():
    prob = Problem(functions.sphere, [1.0, -5, -5], [1.0, 5, 5], residuals=lambda x: x)
    for m in ("pso", "lm"):
        res = minimize(prob, m, seed=0)
        assert res.x[0] == 1.0 and res.fun == pytest.approx(1.0, abs=1e-6)


# ---------------------------------------------------------------- abstract base and registry rules
def test_optimizer_is_abstract():
    import abc

    from robocal.optim.base import Optimizer as Base

    assert isinstance(Base, abc.ABCMeta)
    with pytest.raises(TypeError, match="abstract"):
        Base(Problem(functions.sphere, LB, UB))

    class Half(Base):  # no algorithm
        name = "half"

    with pytest.raises(TypeError, match="_steps"):
        Half(Problem(functions.sphere, LB, UB))


def test_registering_a_taken_name_is_an_error():
    from robocal.errors import DuplicateNameError, RobocalError
    from robocal.optim import REGISTRY, register

    pso = get("pso")

    class Other(pso):
        name = "pso"

    with pytest.raises(DuplicateNameError, match=r"'pso' is already registered by robocal\.optim\.pso\.") as info:
        register(Other)
    assert isinstance(info.value, RobocalError) and "replace=True" in str(info.value)
    assert get("pso") is pso
    try:
        assert register(replace=True)(Other) is Other and get("pso") is Other
    finally:
        REGISTRY["pso"] = pso
    assert register(pso) is pso  # the same class again (a module reload) is fine


def test_least_squares_names_say_what_runs(monkeypatch):
    import robocal.optim.lm as lm_mod

    seen = []
    real = lm_mod.least_squares

    def spy(*a, **kw):
        seen.append(kw["method"])
        return real(*a, **kw)

    monkeypatch.setattr(lm_mod, "least_squares", spy)
    A = np.random.default_rng(0).normal(size=(12, 4))
    prob = Problem(None, LB, UB, residuals=lambda x: A @ x - 1.0)
    for name, scipy_method in (("lm", "lm"), ("trf", "trf")):
        cls = get(name)
        assert cls.least_squares and cls.scipy_method == scipy_method
        minimize(prob, name)
        assert seen[-1] == scipy_method
    assert "lm" in names() and "trf" in names()
    from robocal.optim.base import population_names

    assert "lm" not in population_names() and "trf" not in population_names() and "pso" in population_names()
    with pytest.raises(DataError, match="at least as many residuals"):
        minimize(Problem(None, LB, UB, residuals=lambda x: x[:2]), "lm")
    assert np.isfinite(minimize(Problem(None, LB, UB, residuals=lambda x: x[:2]), "trf").fun)
