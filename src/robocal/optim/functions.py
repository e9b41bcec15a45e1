"""Batched benchmark functions: each takes X of shape (n, d) and returns (n,).

All have their global minimum 0. ``shifted(f, shift)`` moves the optimum to
``shift`` (so that origin-biased optimizers do not look good by accident),
and ``BOUNDS`` holds the usual search box per function.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["sphere", "rastrigin", "rosenbrock", "ackley", "griewank", "shifted", "BOUNDS", "FUNCTIONS"]


def _X(X) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    return X[None, :] if X.ndim == 1 else X


def sphere(X) -> np.ndarray:
    """Sum of squares, ``sum x_j^2``; X (n, d) -> (n,). Minimum 0 at the origin."""
    X = _X(X)
    return np.einsum("ij,ij->i", X, X)


def rastrigin(X) -> np.ndarray:
    """Rastrigin, ``10 d + sum(x_j^2 - 10 cos(2 pi x_j))``; X (n, d) -> (n,). Minimum 0 at 0."""
    X = _X(X)
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


def rosenbrock(X) -> np.ndarray:
    """Rosenbrock, ``sum 100 (x_{j+1} - x_j^2)^2 + (1 - x_j)^2``; minimum 0 at (1, ..., 1)."""
    X = _X(X)
    a, b = X[:, :-1], X[:, 1:]
    return np.sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2, axis=1)


def ackley(X) -> np.ndarray:
    """Ackley (a=20, b=0.2, c=2 pi); X (n, d) -> (n,). Minimum 0 at 0."""
    X = _X(X)
    d = X.shape[1]
    s1 = np.sqrt(np.sum(X * X, axis=1) / d)
    s2 = np.sum(np.cos(2.0 * np.pi * X), axis=1) / d
    out = -20.0 * np.exp(-0.2 * s1) - np.exp(s2) + 20.0 + np.e
    return np.maximum(out, 0.0)  # remove -4e-16 rounding at the optimum


def griewank(X) -> np.ndarray:
    """Griewank, ``1 + sum x_j^2 / 4000 - prod cos(x_j / sqrt(j))``; minimum 0 at 0."""
    X = _X(X)
    j = np.sqrt(np.arange(1, X.shape[1] + 1, dtype=float))
    return 1.0 + np.sum(X * X, axis=1) / 4000.0 - np.prod(np.cos(X / j), axis=1)


def shifted(f: Callable, shift) -> Callable:
    """Return ``g(X) = f(X - shift)``, whose optimum sits at ``shift`` instead.

    Parameters
    ----------
    f : callable
        Batched function X (n, d) -> (n,).
    shift : array_like, shape (d,)
        Location of the new optimum.
    """
    s = np.asarray(shift, dtype=float)

    def g(X):
        return f(_X(X) - s)

    g.__name__ = f"shifted_{getattr(f, '__name__', 'f')}"
    return g


#: usual search box (per coordinate) of each function
BOUNDS = {
    "sphere": (-5.12, 5.12),
    "rastrigin": (-5.12, 5.12),
    "rosenbrock": (-5.0, 10.0),
    "ackley": (-32.768, 32.768),
    "griewank": (-600.0, 600.0),
}

FUNCTIONS = {"sphere": sphere, "rastrigin": rastrigin, "rosenbrock": rosenbrock,
             "ackley": ackley, "griewank": griewank}
