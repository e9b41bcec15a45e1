"""Algorithm-specific checks: the seed modifications behave as their equations say."""

import numpy as np
import pytest

from robocal.optim import Problem, functions, get, minimize, names
from robocal.optim.pso import INERTIA_STRATEGIES, inertia_weight
from robocal.optim.rbmo import _group_means
from robocal.optim.swo import levy

D = 6
LB, UB = np.full(D, -5.0), np.full(D, 5.0)


def sizes_of_batches(method, n_iter, pop_size=None, **params):
    """Run a manual ask/tell loop on the sphere; return batch sizes and the optimizer."""
    prob = Problem(functions.sphere, LB, UB)
    opt = get(method)(prob, pop_size=pop_size, seed=0, max_iter=n_iter, **params)
    sizes, marks = [], []
    while opt.t < n_iter:
        X = opt.ask()
        sizes.append(X.shape[0])
        opt.tell(X, prob.f(X))
        marks.append(opt.t)
    return sizes, marks, opt


# ---------------------------------------------------------------- PSO family (seeds 000, 002)
@pytest.mark.parametrize("strategy", [s for s in INERTIA_STRATEGIES if s != "constant"])
def test_inertia_strategies_decrease_from_w_max(strategy):
    taus = np.linspace(0, 1, 51)
    w = np.array([inertia_weight(strategy, t, 0.9, 0.4) for t in taus])
    assert w[0] == pytest.approx(0.9)
    assert np.all(np.diff(w) <= 1e-12) and w[-1] < 0.9
    assert np.all(w >= 0.4 - 1e-12)
    if strategy in ("linear", "concave", "convex"):
        assert w[-1] == pytest.approx(0.4)


def test_inertia_strategy_shapes_differ():
    # concave stays high longer than linear, convex drops faster
    assert inertia_weight("concave", 0.5, 0.9, 0.4) > inertia_weight("linear", 0.5, 0.9, 0.4) \
        > inertia_weight("convex", 0.5, 0.9, 0.4)


def test_ipso_time_varying_learning_factors():
    opt = get("ipso")(Problem(functions.sphere, LB, UB), seed=0, max_iter=10)
    opt.t = 0  # computing iteration 1 of 10
    w, c1, c2 = opt._coefficients()
    assert c1 == pytest.approx(2.5 - 2.0 * 0.1) and c2 == pytest.approx(0.5 + 2.0 * 0.1)
    opt.t = 9  # computing iteration 10 of 10
    w, c1, c2 = opt._coefficients()
    assert (c1, c2) == (pytest.approx(0.5), pytest.approx(2.5))
    assert w == pytest.approx(inertia_weight(opt.params["strategy"], 1.0, 0.9, 0.4))


def test_psoga_operators():
    prob = Problem(functions.sphere, LB, UB)
    opt = get("psoga")(prob, pop_size=20, seed=0, max_iter=10, selection_frac=0.25)
    rng = np.random.default_rng(1)
    X = rng.uniform(-5, 5, (20, D))
    F = functions.sphere(X)
    V = np.zeros_like(X)
    X2, F2, V2 = opt._post_eval(X, F, V)
    best = int(np.argmin(F))
    np.testing.assert_array_equal(X2[best], X[best])  # elite untouched
    assert np.all(X2 >= LB) and np.all(X2 <= UB)
    worst = np.argsort(F)[-5:]
    assert np.all(F2[worst] <= np.sort(F)[4])  # worst quarter took over the best quarter's losses
    # all GA operators off: nothing changes except the selection
    off = get("psoga")(prob, pop_size=20, seed=0, max_iter=10, selection_frac=0.0, pc_max=0.0, pc_min=0.0,
                       pm_max=0.0, pm_min=0.0)
    X3, F3, V3 = off._post_eval(X, F, V)
    np.testing.assert_array_equal(X3, X)


def test_psoga_crossover_probability_decays():
    prob = Problem(functions.sphere, LB, UB)
    changed = []
    for t in (0, 99):
        opt = get("psoga")(prob, pop_size=40, seed=3, max_iter=100, pm_max=0.0, pm_min=0.0, selection_frac=0.0,
                           pc_max=1.0, pc_min=0.0)
        opt.t = t
        X = np.random.default_rng(2).uniform(-5, 5, (40, D))
        X2, _, _ = opt._post_eval(X, functions.sphere(X), np.zeros_like(X))
        changed.append(int(np.any(X2 != X, axis=1).sum()))
    assert changed[0] >= 30 and changed[1] <= 2


@pytest.mark.parametrize("boundary", ["absorb", "clip", "reflect", "periodic"])
@pytest.mark.parametrize("method", ["pso", "ipso", "psoga", "ampso"])
def test_swarm_boundary_modes_stay_in_box(method, boundary):
    lb, ub = np.array([-1.0, 2.0, 0.0]), np.array([1.0, 2.0, 3.0])  # one fixed coordinate
    seen = []

    def f(X):
        seen.append(X.copy())
        return functions.sphere(X - 10.0)  # optimum outside the box

    res = minimize(Problem(f, lb, ub), method, boundary=boundary, max_iter=30, seed=0)
    X = np.concatenate(seen)
    assert np.all(X >= lb) and np.all(X <= ub)
    assert np.all(X[:, 1] == 2.0)
    if boundary != "periodic":  # walls push the best to the upper corner
        np.testing.assert_allclose(res.x[[0, 2]], [1.0, 3.0], atol=0.05)


def test_ampso_momentum_from_dispersion():
    prob = Problem(functions.sphere, LB, UB)
    opt = get("ampso")(prob, pop_size=10, seed=0, max_iter=10, lam=1.0)
    V0 = np.random.default_rng(0).normal(size=(10, D))
    opt._gamma0 = opt._dispersion(V0)
    X = np.zeros((10, D))
    # with c1 = c2 = 0 the velocity is w_t m_t v: read m_t back
    opt.params.update(c1=0.0, c2=0.0, vmax_frac=1e9)
    opt.t = 0
    _, V1 = opt._move(X, V0, X, X[0])
    w = 0.9 - 0.5 * 0.1
    m = 0.5 + 0.5 * np.exp(-1.0)  # dispersion equals the initial one
    np.testing.assert_allclose(V1, w * m * V0)
    _, V2 = opt._move(X, 3 * V0, X, X[0])  # three times the dispersion: less momentum
    np.testing.assert_allclose(V2, w * (0.5 + 0.5 * np.exp(-3.0)) * 3 * V0)


# ---------------------------------------------------------------- RBMO / MRBMO (seed 002)
def test_group_means_distinct_members():
    rng = np.random.default_rng(0)
    X = np.arange(12.0)[:, None] * np.ones((12, 2))
    G = _group_means(rng, X, np.full(5, 12))
    np.testing.assert_allclose(G, np.full((5, 2), X.mean()))  # all 12 distinct rows
    G1 = _group_means(rng, X, np.ones(200, int))
    assert set(G1[:, 0]) <= set(X[:, 0]) and len(set(G1[:, 0])) > 6


@pytest.mark.parametrize("method", ["rbmo", "mrbmo", "ooa"])
def test_two_phase_methods_evaluate_2n_per_iteration(method):
    sizes, marks, opt = sizes_of_batches(method, 5, pop_size=12)
    assert sizes == [12] * 11  # initial population, then two phases per iteration
    assert marks == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5]


def test_mrbmo_memory_term_pulls_to_personal_best():
    # with memory the phase-1 proposal is RBMO's plus 0.3 (Pbest - X); compare one step from a shared state
    prob = Problem(functions.sphere, LB, UB)
    a = get("mrbmo")(prob, pop_size=10, seed=5, max_iter=10)
    b = get("mrbmo")(prob, pop_size=10, seed=5, max_iter=10, memory=0.0)
    Xa = a.ask()
    Xb = b.ask()
    np.testing.assert_array_equal(Xa, Xb)
    a.tell(Xa, prob.f(Xa))
    b.tell(Xb, prob.f(Xb))
    # just after the initial population Pbest = X, so the memory term is zero
    np.testing.assert_array_equal(a.ask(), b.ask())
    assert get("mrbmo").defaults["memory"] == 0.3 and get("rbmo").defaults["memory"] == 0.0


def test_rbmo_needs_ten():
    with pytest.raises(ValueError, match="pop_size=9 is below the minimum of 10 for 'rbmo'"):
        minimize(Problem(functions.sphere, LB, UB), "rbmo", pop_size=9)


# ---------------------------------------------------------------- OOA (seed 004)
@pytest.mark.parametrize("divisor", ["t", "none"])
def test_ooa_phase2_step_divided_by_t(divisor):
    big = 1000.0
    prob = Problem(lambda X: np.ones(len(X)), [-big] * D, [big] * D)  # nothing is ever accepted
    opt = get("ooa")(prob, pop_size=8, seed=0, max_iter=50, step_divisor=divisor)
    X0 = opt.ask()
    opt.tell(X0, np.ones(8))
    steps = {}
    for t in range(1, 41):
        X1 = opt.ask()
        opt.tell(X1, np.ones(8))  # phase 1
        X2 = opt.ask()
        opt.tell(X2, np.ones(8))  # phase 2
        steps[t] = np.abs(X2 - X0).max()
    if divisor == "t":
        assert steps[40] <= big / 40 + 1e-9
        assert steps[1] > big / 40
    else:
        assert steps[40] > big / 40


# ---------------------------------------------------------------- SWO / ASWO (seed 003)
def test_swo_population_shrinks_to_n_min():
    sizes, _, opt = sizes_of_batches("swo", 30, pop_size=40, N_min=10)
    assert sizes[0] == 40 and sizes[1] == 40
    # the batch of the last iteration was sized after iteration 29 of 30: floor(10 + 30 * 1/30)
    assert sizes[-1] == 11
    assert all(a >= b for a, b in zip(sizes[1:], sizes[2:]))


def test_levy_steps_heavy_tailed():
    L = levy(np.random.default_rng(0), 20000)
    assert np.isfinite(L).all()
    q50, q999 = np.percentile(np.abs(L), [50, 99.9])
    assert q999 / q50 > 50  # far heavier tail than a Gaussian (ratio ~4.9)


def _aswo(m=3, **kw):
    prob = Problem(functions.sphere, LB, UB)
    opt = get("aswo")(prob, pop_size=100, seed=0, max_iter=100, m=m, **kw)
    opt._init_schedule()
    return opt


def test_aswo_fast_improvement_lowers_tr_cr_and_shrinks_fast():
    fast, normal = _aswo(m=3), _aswo(m=3)
    for k in range(4):
        fast._next_size(100, np.full(100, 1000.0) / 2 ** k)  # dF = 0.5 > th_u = 0.2
        normal._next_size(100, np.full(100, 1000.0) * 0.9 ** k)  # dF = 0.1, between th_l and th_u
    tr = fast.trace["TR"]
    assert tr[0] == pytest.approx(0.4)  # first generation: no previous average, dF = 0
    # the third generation in a row with dF > th_u (4th call) triggers: TR -= beta_TR (dF - th_u)
    assert tr[2] == pytest.approx(0.4) and tr[3] == pytest.approx(0.4 - 0.5 * 0.3)
    assert fast.trace["CR"][3] == pytest.approx(0.3 - 0.5 * 0.3)
    assert normal.trace["TR"][3] == pytest.approx(0.4) and normal.trace["CR"][3] == pytest.approx(0.3)
    # population: alpha_fast = 2 alpha_normal on the triggering generation
    an = 2.0 * (100 - 80) / 100
    assert normal._N == pytest.approx(100 - an * (1 - 0.01) * 4)
    assert fast._N == pytest.approx(100 - an * (1 - 0.01) * 3 - 2 * an * (1 - 0.01))


def test_aswo_stagnation_raises_tr_cr():
    opt = _aswo(m=2)
    F = np.full(100, 5.0)
    for _ in range(3):  # dF = 0 < th_l = 0.01
        opt._next_size(100, F)
    # counter reaches m = 2 at the second call: TR += 0.5 (0.01 - 0)
    assert opt.trace["TR"][1] == pytest.approx(0.4 + 0.5 * 0.01)
    assert opt.trace["CR"][1] == pytest.approx(0.3 + 0.5 * 0.01)
    assert all(0 <= v <= 1 for v in opt.trace["TR"])


def test_aswo_tr_cr_clipped():
    opt = _aswo(m=1, beta_TR=100.0, beta_CR=100.0)
    F = np.full(100, 1000.0)
    for k in range(3):
        opt._next_size(100, F / 4 ** k)  # dF = 0.75
    assert opt.trace["TR"][-1] == 0.0 and opt.trace["CR"][-1] == 0.0


def test_aswo_population_bounded_by_n_min():
    sizes, _, opt = sizes_of_batches("aswo", 60, pop_size=30, N_min=12)
    assert min(sizes) >= 12 and sizes[-1] < 30


# ---------------------------------------------------------------- GA, ACOR
def test_ga_elitism_and_brood_size():
    sizes, _, opt = sizes_of_batches("ga", 5, pop_size=20, n_elite=3)
    assert sizes == [20] + [17] * 5
    res = minimize(Problem(functions.rastrigin, LB, UB), "ga", pop_size=20, max_iter=30, seed=0)
    assert np.all(np.diff(res.history.best) <= 0)


@pytest.mark.parametrize("selection,crossover", [("tournament", "sbx"), ("roulette", "blend")])
def test_ga_variants_improve(selection, crossover):
    prob = Problem(functions.sphere, LB, UB)
    res = minimize(prob, "ga", selection=selection, crossover=crossover, max_iter=100, seed=0)
    assert res.fun < 1e-2 * res.history.best[0]


def test_acor_ants_per_iteration():
    sizes, _, _ = sizes_of_batches("acor", 4, pop_size=15, n_ants=2)
    assert sizes == [15, 2, 2, 2, 2]
    sizes, _, _ = sizes_of_batches("acor", 2, pop_size=15)
    assert sizes == [15, 15, 15]


# ---------------------------------------------------------------- LM adapter
def test_lm_matches_linear_least_squares():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(40, D))
    b = rng.normal(size=40)
    x_ls = np.linalg.lstsq(A, b, rcond=None)[0]
    prob = Problem(None, np.full(D, -50.0), np.full(D, 50.0), residuals=lambda x: A @ x - b)
    for ls_method, jac in (("auto", "2-point"), ("lm", "2-point"), ("trf", lambda x: A), ("dogbox", "3-point")):
        res = minimize(prob, "lm", ls_method=ls_method, jac=jac)
        np.testing.assert_allclose(res.x, x_ls, atol=1e-6)
        assert res.fun == pytest.approx(np.sum((A @ x_ls - b) ** 2), rel=1e-9)


def test_lm_respects_bounds_and_x0():
    prob = Problem(functions.sphere, LB, UB, residuals=lambda x: x - 7.0)  # optimum outside
    res = minimize(prob, "lm", x0=np.full(D, 1.0))
    np.testing.assert_allclose(res.x, UB, atol=1e-6)
    with pytest.raises(ValueError, match=r"x0 must have shape \(6,\)"):
        minimize(prob, "lm", x0=[1.0, 2.0])


# ---------------------------------------------------------------- test functions
@pytest.mark.parametrize("name", list(functions.FUNCTIONS))
def test_functions_batch_equals_loop_and_minimum(name):
    f = functions.FUNCTIONS[name]
    X = np.random.default_rng(0).uniform(-3, 3, (7, 5))
    batch = f(X)
    loop = np.array([f(x[None, :])[0] for x in X])
    assert batch.shape == (7,)
    np.testing.assert_allclose(batch, loop, rtol=0, atol=1e-12)
    xstar = np.ones((1, 5)) if name == "rosenbrock" else np.zeros((1, 5))
    assert f(xstar)[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(batch > 0)


def test_function_known_values_and_shift():
    assert functions.rastrigin(np.array([[1.0, 0.5]]))[0] == pytest.approx(1 + 0.25 + 20)
    assert functions.rosenbrock(np.array([[0.0, 0.0]]))[0] == pytest.approx(1.0)
    s = np.array([1.5, -2.0])
    g = functions.shifted(functions.rastrigin, s)
    assert g(s[None, :])[0] == pytest.approx(0.0, abs=1e-12)
    assert g(np.zeros((1, 2)))[0] > 10


def test_describe_lists_registry():
    from robocal.optim import describe

    d = dict(describe())
    assert list(d) == names()
    assert d["mrbmo"]["memory"] == 0.3 and d["rbmo"]["min_pop_size"] == 10
    assert d["aswo"]["TR"] == 0.4 and d["swo"]["TR"] == 0.3
