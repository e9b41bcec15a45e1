"""robocal.nn.ELM: exact least squares, determinism, shapes, errors, sklearn conformance."""

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from robocal.errors import NotFittedError, ParameterError, ShapeError, UnknownNameError
from robocal.nn import ELM

from _nn_data import smooth6


@parametrize_with_checks([ELM(n_hidden=20, seed=0), ELM(n_hidden=5, activation="relu", alpha=1e-2, seed=0)])
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def test_exact_least_squares_recovers_a_representable_target():
    """y built from the ELM's own hidden layer (same seed, same X) is fitted exactly with alpha = 0."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-2.0, 2.0, (200, 4))
    probe = ELM(n_hidden=30, activation="tanh", alpha=0.0, seed=7).fit(X, np.zeros(200))
    H = probe.hidden_outputs(X)
    beta_true = rng.normal(size=(30, 2))
    Y = H @ beta_true + np.array([3.0, -1.0])
    est = ELM(n_hidden=30, activation="tanh", alpha=0.0, seed=7).fit(X, Y)
    np.testing.assert_allclose(est.output_weights_, beta_true, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(est.intercept_, [3.0, -1.0], atol=1e-8)
    np.testing.assert_allclose(est.predict(X), Y, atol=1e-9)
    assert est.train_mse_ < 1e-18


def test_ridge_solution_matches_the_normal_equations():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(120, 3))
    y = np.sin(X[:, 0]) + 0.1 * rng.normal(size=120)
    alpha = 0.5
    est = ELM(n_hidden=15, alpha=alpha, seed=3).fit(X, y)
    H = est.hidden_outputs(X)
    Hc, yc = H - H.mean(0), y - y.mean()
    beta = np.linalg.solve(Hc.T @ Hc + alpha * np.eye(15), Hc.T @ yc)
    np.testing.assert_allclose(est.output_weights_[:, 0], beta, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(est.intercept_[0], y.mean() - H.mean(0) @ beta, atol=1e-10)
    # more penalty, smaller output weights
    big = ELM(n_hidden=15, alpha=100.0, seed=3).fit(X, y)
    assert np.linalg.norm(big.output_weights_) < np.linalg.norm(est.output_weights_)


def test_learns_a_smooth_function():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1.5, 1.5, (800, 3))
    y = np.sin(X[:, 0]) + 0.5 * np.cos(X[:, 1]) * X[:, 2] + 0.01 * rng.normal(size=800)
    est = ELM(n_hidden=100, alpha=1e-3, seed=0).fit(X[:600], y[:600])
    rmse = float(np.sqrt(np.mean((est.predict(X[600:]) - y[600:]) ** 2)))
    assert rmse < 0.05 * y.std(), rmse  # measured 0.020 * std


def test_same_seed_same_model_other_seed_other_model():
    q, y = smooth6(100, seed=3, k=3)
    a = ELM(n_hidden=40, seed=5).fit(q, y)
    b = ELM(n_hidden=40, seed=5).fit(q, y)
    c = ELM(n_hidden=40, seed=6).fit(q, y)
    np.testing.assert_array_equal(a.predict(q), b.predict(q))
    assert not np.allclose(a.input_weights_, c.input_weights_)


def test_shapes_and_state_roundtrip():
    q, y = smooth6(80, seed=4, k=3)
    est = ELM(n_hidden=12, activation="sigmoid", seed=0).fit(q, y)
    assert est.predict(q).shape == (80, 3) and est.hidden_outputs(q).shape == (80, 12)
    assert est.input_weights_.shape == (6, 12) and est.output_weights_.shape == (12, 3)
    assert est.n_features_in_ == 6 and est.n_outputs_ == 3
    one = ELM(n_hidden=12, seed=0).fit(q, y[:, 0])
    assert one.predict(q).shape == (80,)
    back = ELM.from_state_dict(est.state_dict(), **est.get_params())
    np.testing.assert_array_equal(back.predict(q), est.predict(q))
    with pytest.raises(ShapeError, match="do not fit together"):
        ELM.from_state_dict(est.state_dict(), n_hidden=13)


def test_errors_are_named():
    q, y = smooth6(30, seed=5)
    with pytest.raises(NotFittedError, match="not fitted yet"):
        ELM().predict(q)
    with pytest.raises(ParameterError, match="n_hidden"):
        ELM(n_hidden=0).fit(q, y)
    with pytest.raises(ParameterError, match="alpha"):
        ELM(alpha=-1.0).fit(q, y)
    with pytest.raises(UnknownNameError, match="activation 'swish'"):
        ELM(activation="swish").fit(q, y)
    est = ELM(n_hidden=5, seed=0).fit(q, y)
    with pytest.raises(ShapeError, match="6 features"):
        est.predict(q[:, :4])
    bad = q.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="X has 1 NaN"):
        ELM(seed=0).fit(bad, y)
