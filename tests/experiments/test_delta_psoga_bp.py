"""Seed 000 experiment: multi-swarm engine, exact reference, BP stage, end-to-end run."""

import json
import os
import time

import numpy as np
import pytest

from robocal.calibrate.delta import angle_fitness as compensation_fitness
from robocal.calibrate.delta import exact_angle_corrections as exact_corrections
from robocal.calibrate.delta import predict_bp, safe_corrections, train_bp
from robocal.errors import DataError, ParameterError, UnknownNameError
from robocal.experiments.delta_psoga_bp import Config, DeltaExperimentConfig, run
from robocal.kinematics.delta import DeltaErrors, default_delta
from robocal.optim import Problem, minimize, minimize_many


def multi_swarm_minimize(f, K, lb, ub, *, method, pop_size=30, max_iter=100, seed=None, params=None):
    r = minimize_many(f, lb, ub, method, n_problems=K, pop_size=pop_size, max_iter=max_iter, seed=seed,
                      **(params or {}))
    return {"x": r.x, "f": r.fun, "history": r.best_history(), "n_evals": r.n_evals}

FULL = os.environ.get("ROBOCAL_FULL") == "1"
ROB = default_delta()
ERR = DeltaErrors.random(5)
B = np.deg2rad(0.5)


def _delta_problem(n, seed):
    targets = ROB.workspace.sample(n, seed=seed)
    theta = ROB.ik(targets)
    return targets, theta, compensation_fitness(ROB, ERR, theta, targets)


@pytest.mark.parametrize("method", ["pso", "ipso", "psoga"])
def test_multi_swarm_solves_independent_problems(method):
    centres = np.random.default_rng(0).uniform(-3, 3, (6, 4))

    def f(X):  # problem k: shifted sphere around centres[k]
        return np.sum((X - centres[:, None, :]) ** 2, axis=2)

    r = multi_swarm_minimize(f, 6, [-5] * 4, [5] * 4, method=method, pop_size=20, max_iter=150, seed=1)
    assert r["x"].shape == (6, 4) and r["history"].shape == (151, 6)
    np.testing.assert_allclose(r["x"], centres, atol=1e-2)
    assert np.all(np.diff(r["history"], axis=0) <= 0)  # best-so-far never increases
    assert np.allclose(r["history"][-1], r["f"])


def test_multi_swarm_is_seeded_and_respects_bounds():
    _, _, f = _delta_problem(10, 0)
    a = multi_swarm_minimize(f, 10, [-B] * 3, [B] * 3, method="psoga", pop_size=10, max_iter=10, seed=3)
    b = multi_swarm_minimize(f, 10, [-B] * 3, [B] * 3, method="psoga", pop_size=10, max_iter=10, seed=3)
    c = multi_swarm_minimize(f, 10, [-B] * 3, [B] * 3, method="psoga", pop_size=10, max_iter=10, seed=4)
    np.testing.assert_array_equal(a["x"], b["x"])
    assert not np.array_equal(a["x"], c["x"])
    assert np.all(np.abs(a["x"]) <= B)


def test_multi_swarm_handles_non_finite_losses():
    def f(X):  # NaN on the left half of the box, minimum at x = 1
        v = np.sum((X - 1.0) ** 2, axis=2)
        return np.where(X[..., 0] < 0, np.nan, v)

    r = multi_swarm_minimize(f, 3, [-2, -2], [2, 2], method="psoga", pop_size=12, max_iter=60, seed=0)
    assert np.all(np.isfinite(r["f"])) and np.all(r["x"][:, 0] >= 0)
    np.testing.assert_allclose(r["x"], 1.0, atol=1e-2)


def test_batched_engine_as_good_as_library_loop():
    targets, theta, f = _delta_problem(8, 1)
    r = multi_swarm_minimize(f, 8, [-B] * 3, [B] * 3, method="psoga", pop_size=30, max_iter=100, seed=0)
    lib = []
    for k in range(8):
        fk = compensation_fitness(ROB, ERR, theta[k:k + 1], targets[k:k + 1])
        res = minimize(Problem(lambda X, fk=fk: fk(X[None])[0], [-B] * 3, [B] * 3), "psoga",
                       pop_size=30, max_iter=100, seed=k)
        lib.append(res.fun)
    before = np.linalg.norm(ROB.fk_actual(theta, ERR) - targets, axis=1)
    # both drive the ~1 mm error to the micrometre level
    assert before.mean() > 0.3
    assert r["f"].max() < 1e-3 and max(lib) < 1e-3


def test_exact_matches_closed_form_true_ik():
    targets, theta, _ = _delta_problem(50, 2)
    ex = exact_corrections(ROB, ERR, theta, targets)
    assert ex["converged"].all() and ex["within_limits"].all()
    assert ex["residual_mm"].max() < 1e-9
    np.testing.assert_allclose(theta + ex["x"], ROB.ik(targets, ERR), atol=1e-12)


def test_fitness_rejects_commands_outside_limits():
    targets, theta, _ = _delta_problem(4, 3)
    # limits that the ideal angle of chain 1 just touches: negative corrections leave the workspace
    tight = ROB.replace(limits=np.column_stack([theta.min(axis=0), np.full(3, np.pi / 2)]))
    f = compensation_fitness(tight, ERR, theta, targets)
    X = np.zeros((4, 2, 3))
    X[:, 1, :] = -1e-3
    out = f(X)
    assert np.all(np.isfinite(out[:, 0]))  # zero correction stays inside
    assert np.isinf(out[np.argmin(theta[:, 0]), 1])
    r = multi_swarm_minimize(f, 4, [-B] * 3, [B] * 3, method="psoga", pop_size=12, max_iter=30, seed=0)
    cmd = theta + r["x"]
    assert np.all(cmd >= tight.limits[:, 0] - 1e-15) and np.all(np.isfinite(r["f"]))


def test_train_bp_reaches_goal_and_predicts():
    rng = np.random.default_rng(0)
    X = rng.uniform(-300, 300, (400, 3))
    Y = np.column_stack([np.sin(X[:, 0] / 200), X[:, 1] / 300 * X[:, 2] / 300, np.cos(X[:, 2] / 150)])
    net = train_bp(X, Y, hidden=10, mse_goal=0.0025, max_epochs=500, seed=0)
    curve = net.history["lbfgs_loss"]
    assert net.history["stop_reason"] == "goal" and curve[-1] <= 0.0025
    assert len(curve) < 500
    pred = predict_bp(net, X)
    assert pred.shape == (400, 3)
    assert np.sqrt(np.mean((pred - Y) ** 2)) < 0.1 * Y.std()
    with pytest.raises(DataError, match="same n"):
        train_bp(X, Y[:10])


def test_config_validation():
    assert Config is DeltaExperimentConfig
    with pytest.raises(ParameterError, match="pop_size"):
        Config(pop_size=2)
    with pytest.raises(ParameterError, match="test_size"):
        Config(test_size=1.5)
    with pytest.raises(UnknownNameError, match="network_input"):
        Config(network_input="joint")
    with pytest.raises(UnknownNameError, match="ipso_strategy"):
        Config(ipso_strategy="zigzag")
    for bad in ({"n_points": 0}, {"n_points": 40.0}, {"hidden_candidates": ()}, {"hidden_candidates": (8, 0)},
                {"length_error_mm": (0.1, 0.0)}, {"ipso_strategies": ("linear", "zigzag")}, {"seed": -1},
                {"budget_sweep_iters": [3, 5]}, {"repeatability_sigma_mm": -0.01}, {"correction_bound_deg": 0.0}):
        (name, _), = bad.items()
        with pytest.raises(ParameterError, match=name):
            Config(**bad)
    with pytest.raises(ParameterError, match="n_network_points"):
        Config(n_network_points=10)
    q = Config.quick(3)
    assert q.seed == 3 and q.n_network_points < Config().n_network_points
    assert Config.from_dict(q.to_dict()) == q
    with pytest.raises(DataError, match="strategy"):
        multi_swarm_minimize(lambda X: X.sum(-1), 1, [0], [1], method="ipso", params={"strategy": "zigzag"})
    with pytest.raises(DataError, match="unknown parameter"):
        multi_swarm_minimize(lambda X: X.sum(-1), 1, [0], [1], method="pso", params={"pc_max": 0.5})


def _no_none(obj, path="results"):
    if obj is None:
        raise AssertionError(f"{path} is None (a NaN or inf reached the results)")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _no_none(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _no_none(v, f"{path}[{i}]")


def test_run_quick_end_to_end(tmp_path, capsys):
    messages = []
    res = run(Config.quick(0), tmp_path, reporter=messages.append)
    assert capsys.readouterr().out == ""  # experiments never print; progress goes to the reporter
    assert any("PSO-GA on 400 points" in m for m in messages) and any("done in" in m for m in messages)
    R = json.loads((tmp_path / "results.json").read_text())
    s = R["summary"]
    for k in ("ipso_mean_reduction_pct", "psoga_mean_reduction_pct", "exact_mean_reduction_pct",
              "psoga_bp_mean_reduction_pct", "points_made_worse", "time_s"):
        assert k in s
    assert s["psoga_mean_reduction_pct"] >= 95.0
    assert s["points_made_worse"] == 0
    assert s["psoga_bp_mean_reduction_pct"] >= 90.0
    # the exact solver is the model-only floor: nothing beats it without noise
    fp = R["forty_points"]
    assert fp["exact"]["after"]["true"]["mean"] <= fp["psoga"]["after"]["true"]["mean"] + 1e-12
    # every error record is report.landing_stats, and the summary quotes it
    assert s["psoga_mean_reduction_pct"] == fp["psoga"]["after"]["reduction_pct"]["mean"]
    assert s["mean_error_before_mm"] == fp["psoga"]["before"]["mean"]
    ho = R["network"]["held_out"]["bp_predicted"]
    assert s["psoga_bp_mean_reduction_pct"] == ho["after"]["reduction_pct"]["mean"]
    assert ho["after"]["n"] == R["network"]["n_test"] and set(ho["after"]["axis"]) == {"x", "y", "z"}
    assert R["quick"] is True and R["config"] == Config.quick(0).to_dict()
    # at a small budget the improved PSO-GA is ahead of standard PSO (seen ~2x on seeds 0-3)
    sw = R["budget_sweep"]["by_method"]
    assert sw["psoga"]["10"]["model_after_mean_mm"] < sw["pso"]["10"]["model_after_mean_mm"]
    assert R["paper"]["psoga_40"]["mean_reduction_pct"] == 83.3
    assert R["config"]["seed"] == 0 and R["robocal_version"] and R["interpretation"]
    _no_none(R)
    assert len(R["forty_points_table"]["psoga"]) == 40
    text = (tmp_path / "tables.md").read_text()
    assert "Table 7" in text and "nan" not in text.lower()
    for name in ("fig4_fig8_rastrigin.png", "fig6_ipso_40_points.png", "fig9_psoga_40_points.png",
                 "fig11_training.png", "fig12_psoga_bp.png", "fig_budget_sweep.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert res["summary"]["psoga_mean_reduction_pct"] == s["psoga_mean_reduction_pct"]


def test_run_same_seed_same_numbers(tmp_path):
    cfg = Config(n_points=10, n_network_points=100, max_iter=15, pop_size=10, hidden_candidates=(8,),
                 max_epochs=50, rastrigin_dims=(2,), rastrigin_runs=1, rastrigin_iter=5, n_table_points=10)
    a_full = run(cfg, tmp_path / "a")
    assert a_full["quick"] is False
    a = a_full["summary"]
    b = run(cfg, tmp_path / "b")["summary"]
    c = run(cfg.replace(seed=1), tmp_path / "c")["summary"]
    a.pop("time_s"), b.pop("time_s"), c.pop("time_s")
    assert a == b
    assert a != c


@pytest.mark.slow
def test_full_size_meets_targets_and_time(tmp_path):
    """Full size with ROBOCAL_FULL=1 (5000 PSO-GA problems + training, < 2 min); reduced otherwise."""
    cfg = Config() if FULL else Config(n_network_points=1500)
    t = time.perf_counter()
    s = run(cfg, tmp_path)["summary"]
    elapsed = time.perf_counter() - t
    assert s["psoga_mean_reduction_pct"] >= 95.0 and s["points_made_worse"] == 0
    assert s["psoga_bp_mean_reduction_pct"] >= 90.0
    assert elapsed < 120.0


def test_safe_corrections_reports_points_without_valid_correction():
    def f(X):  # problem 1 has no valid point at all
        v = np.sum(X**2, axis=2)
        v[1] = np.inf
        return v

    r = multi_swarm_minimize(f, 3, [-1] * 3, [1] * 3, method="psoga", pop_size=8, max_iter=5, seed=0)
    assert np.isinf(r["f"][1]) and np.isfinite(r["f"][[0, 2]]).all()
    x, status = safe_corrections(r["x"], r["f"])
    assert np.all(x[1] == 0) and status[1].startswith("no valid") and list(status[[0, 2]]) == ["ok", "ok"]
    np.testing.assert_array_equal(x[[0, 2]], r["x"][[0, 2]])
