"""Extreme learning machine: one random hidden layer, output weights by regularised least squares.

An ELM (Huang, Zhu & Siew 2006) maps standardised inputs ``z`` through one
hidden layer whose weights and biases are drawn once at random and never
trained, ``h = g(z W + b)``, and fits only the linear output layer,
``y = h beta + c``, by ridge regression. Training is one least-squares solve:
no epochs, no learning rate, no gradient. Seed 004 compares it with the DNN,
PSO-DNN and OOA-DNN error models (its parameters were lost with the seed's
Table 4).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from ..errors import NotFittedError, ShapeError
from ..validation import Interval, Options, check_seed, validate_estimator_data, validate_params
from .train import Standardizer

__all__ = ["ELM", "ELM_ACTIVATIONS", "select_elm_size"]

_ACT = {
    "sigmoid": lambda a: 0.5 * (1.0 + np.tanh(0.5 * a)),  # 1 / (1 + exp(-a)), without overflow
    "tanh": np.tanh,
    "relu": lambda a: np.maximum(a, 0.0),
    "leaky_relu": lambda a: np.where(a > 0.0, a, 0.01 * a),
    "sin": np.sin,
}
_ALIAS = {"logsig": "sigmoid", "tansig": "tanh", "leakyrelu": "leaky_relu", "sine": "sin"}

#: activations the ELM accepts (with the MATLAB-style aliases ``logsig``, ``tansig``)
ELM_ACTIVATIONS = (*_ACT, *_ALIAS)


def _canon(name: str) -> str:
    key = str(name).lower().replace("-", "_")
    return _ALIAS.get(key, key)


class ELM(RegressorMixin, BaseEstimator):
    """Extreme learning machine regressor.

    The inputs are standardised with training statistics, ``z = (x - mean) /
    std``. The hidden layer is ``H = g(z W + b)`` with ``W`` (d, n_hidden) and
    ``b`` (n_hidden,) drawn from U(-1, 1) by ``seed`` and never trained. The
    output layer solves the ridge problem

    ``min_{beta, c}  ||H beta + c - Y||^2 + alpha ||beta||^2``

    (the intercept ``c`` is not penalised; the same convention as
    :class:`sklearn.linear_model.Ridge` on the hidden outputs), exactly, by the
    SVD of the centred hidden outputs. ``alpha = 0`` gives the minimum-norm
    least-squares solution (Moore-Penrose pseudo-inverse, singular values below
    ``max(N, n_hidden) * eps * s_max`` cut).

    Parameters
    ----------
    n_hidden : int
        Hidden neurons.
    activation : str
        Hidden activation: ``"sigmoid"`` (``"logsig"``), ``"tanh"`` (``"tansig"``),
        ``"relu"``, ``"leaky_relu"`` or ``"sin"``.
    alpha : float
        Ridge penalty on the output weights (>= 0), in units of the sum of
        squared residuals (it does not scale with the number of samples).
    seed : int or None
        Seeds the hidden weights and biases (the only random part).

    Attributes
    ----------
    x_scaler_ : Standardizer
        Input standardisation.
    input_weights_ : ndarray, shape (n_features_in_, n_hidden)
    biases_ : ndarray, shape (n_hidden,)
    output_weights_ : ndarray, shape (n_hidden, n_outputs_)
    intercept_ : ndarray, shape (n_outputs_,)
    n_features_in_, n_outputs_ : int
    train_mse_ : float
        Mean squared training residual (over samples and outputs), in the units of y squared.

    Notes
    -----
    :meth:`score` is the negative RMSE (higher is better), as for every robocal
    estimator, not scikit-learn's R^2.
    """

    def __init__(self, *, n_hidden: int = 100, activation: str = "sigmoid", alpha: float = 1e-6,
                 seed: int | None = None):
        self.n_hidden = n_hidden
        self.activation = activation
        self.alpha = alpha
        self.seed = seed

    _param_constraints = {
        "n_hidden": [Interval(int, 1, None)],
        "activation": [Options(ELM_ACTIVATIONS, ignore_case=True)],
        "alpha": [Interval(float, 0, None)],
        "seed": [None, Interval(int, 0, None)],
    }

    # ------------------------------------------------------------------ sklearn plumbing
    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        tags.regressor_tags.poor_score = True  # score is the negative RMSE, not R^2
        return tags

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "output_weights_")

    def _check_fitted(self) -> None:
        if not hasattr(self, "output_weights_"):
            raise NotFittedError("this ELM is not fitted yet; call fit(X, y) first.")

    def _validate(self, X, y=None, reset: bool = True, fit: bool = False):
        return validate_estimator_data(self, X, y, reset=reset, fit=fit)

    # ------------------------------------------------------------------ fit / predict
    def hidden_outputs(self, X) -> np.ndarray:
        """The hidden layer's outputs ``H = g(z W + b)`` of inputs ``X``.

        Parameters
        ----------
        X : array_like, shape (M, n_features_in_)

        Returns
        -------
        ndarray, shape (M, n_hidden)
        """
        self._check_fitted()
        X = self._validate(X, reset=False)
        return self._hidden(X)

    def _hidden(self, X: np.ndarray) -> np.ndarray:
        z = self.x_scaler_.transform(X)
        return _ACT[_canon(self.activation)](z @ self.input_weights_ + self.biases_)

    def fit(self, X, y):
        """Draw the hidden layer and solve for the output weights.

        Parameters
        ----------
        X : array_like, shape (N, d)
        y : array_like, shape (N,) or (N, k)

        Returns
        -------
        self
        """
        validate_params(self)
        X, y = self._validate(X, y, reset=True, fit=True)
        self._y_1d = y.ndim == 1
        Y = y[:, None] if y.ndim == 1 else y
        rng = check_seed(self.seed)
        d, m = X.shape[1], int(self.n_hidden)
        self.x_scaler_ = Standardizer.fit(X)
        self.input_weights_ = rng.uniform(-1.0, 1.0, (d, m))
        self.biases_ = rng.uniform(-1.0, 1.0, m)
        H = self._hidden(X)
        h_mean, y_mean = H.mean(axis=0), Y.mean(axis=0)
        U, s, Vt = np.linalg.svd(H - h_mean, full_matrices=False)
        alpha = float(self.alpha)
        if alpha > 0.0:
            f = s / (s * s + alpha)
        else:
            cut = max(H.shape) * np.finfo(float).eps * (s.max(initial=0.0))
            f = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
        beta = Vt.T @ (f[:, None] * (U.T @ (Y - y_mean)))
        self.output_weights_ = beta
        self.intercept_ = y_mean - h_mean @ beta
        self.n_outputs_ = int(Y.shape[1])
        self.train_mse_ = float(np.mean((H @ beta + self.intercept_ - Y) ** 2))
        return self

    def predict(self, X) -> np.ndarray:
        """Predict.

        Parameters
        ----------
        X : array_like, shape (M, n_features_in_)

        Returns
        -------
        ndarray, shape (M,) or (M, k)
            1-D when fitted on a 1-D ``y``.
        """
        self._check_fitted()
        X = self._validate(X, reset=False)
        out = self._hidden(X) @ self.output_weights_ + self.intercept_
        return out[:, 0] if self._y_1d else out

    def score(self, X, y, sample_weight=None) -> float:
        """Negative RMSE of ``y - predict(X)`` (Euclidean norm per sample for a 2-D y; higher is better)."""
        pred = np.asarray(self.predict(X), dtype=float)
        d = np.asarray(y, dtype=float).reshape(pred.shape) - pred
        sq = d**2 if d.ndim == 1 else np.sum(d**2, axis=1)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)
        return -float(np.sqrt(np.average(sq, weights=w)))

    # ------------------------------------------------------------------ state (saving)
    def state_dict(self) -> dict:
        """The fitted arrays: ``x_mean``, ``x_scale`` (d,), ``input_weights`` (d, n_hidden), ``biases``,
        ``output_weights`` (n_hidden, k), ``intercept`` (k,), and ``y_1d`` (bool)."""
        self._check_fitted()
        return {"x_mean": self.x_scaler_.mean.copy(), "x_scale": self.x_scaler_.scale.copy(),
                "input_weights": self.input_weights_.copy(), "biases": self.biases_.copy(),
                "output_weights": self.output_weights_.copy(), "intercept": self.intercept_.copy(),
                "y_1d": bool(self._y_1d)}

    @classmethod
    def from_state_dict(cls, state: dict, **params) -> "ELM":
        """A fitted ELM from :meth:`state_dict` and its hyperparameters (predicts exactly as the original).

        Raises
        ------
        ShapeError
            The arrays do not fit together.
        """
        est = cls(**params)
        W = np.asarray(state["input_weights"], dtype=float)
        b = np.asarray(state["biases"], dtype=float).reshape(-1)
        beta = np.asarray(state["output_weights"], dtype=float)
        c = np.asarray(state["intercept"], dtype=float).reshape(-1)
        mean = np.asarray(state["x_mean"], dtype=float).reshape(-1)
        scale = np.asarray(state["x_scale"], dtype=float).reshape(-1)
        d, m = W.shape if W.ndim == 2 else (-1, -1)
        if (W.ndim != 2 or b.shape != (m,) or beta.ndim != 2 or beta.shape[0] != m or c.shape != (beta.shape[1],)
                or mean.shape != (d,) or scale.shape != (d,) or m != int(est.n_hidden)):
            raise ShapeError(f"ELM state arrays do not fit together (input_weights {W.shape}, biases {b.shape}, "
                             f"output_weights {beta.shape}, intercept {c.shape}, x_mean {mean.shape}, n_hidden "
                             f"{est.n_hidden}); pass a state_dict() of a fitted ELM with the same n_hidden.")
        est.x_scaler_ = Standardizer(mean, scale)
        est.input_weights_, est.biases_, est.output_weights_, est.intercept_ = W, b, beta, c
        est.n_features_in_, est.n_outputs_ = int(d), int(beta.shape[1])
        est._y_1d = bool(state.get("y_1d", False))
        return est


def select_elm_size(make, X, Y, *, hidden, alpha, val_fraction: float, seed: int):
    """An ELM whose hidden size and ridge penalty are chosen by validation MSE, then refitted on all of ``(X, Y)``.

    Parameters
    ----------
    make : callable
        ``make(n_hidden, alpha)`` -> an unfitted estimator with ``fit(X, Y)`` and ``predict(X)`` (an :class:`ELM`,
        or a compensator wrapping one).
    X, Y : ndarray, shapes (N, ...) and (N, n_out)
        Training inputs and targets (units of ``Y``: the MSE's, squared; mm gives mm^2).
    hidden, alpha : sequence
        The grid: hidden sizes and ridge penalties, tried in this order.
    val_fraction : float
        Share of the samples held out (at least one), drawn by a permutation of ``default_rng(seed)``.
    seed : int

    Returns
    -------
    (estimator, best, grid)
        The estimator refitted on all samples with the best pair; ``best`` and each ``grid`` entry are
        ``{"n_hidden", "alpha", "val_mse_mm2"}`` (the validation MSE, in ``Y``'s units squared).
    """
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(X))
    n_val = max(1, int(round(len(X) * val_fraction)))
    va, tr = perm[:n_val], perm[n_val:]
    grid = []
    for m in hidden:
        for a in alpha:
            c = make(m, a).fit(X[tr], Y[tr])
            grid.append({"n_hidden": int(m), "alpha": float(a),
                         "val_mse_mm2": float(np.mean((c.predict(X[va]) - Y[va]) ** 2))})
    best = min(grid, key=lambda g: g["val_mse_mm2"])
    return make(best["n_hidden"], best["alpha"]).fit(X, Y), best, grid
