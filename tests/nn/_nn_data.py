"""Synthetic residual data for the nn tests: a smooth function of 6 joint angles plus noise."""

import numpy as np


def smooth6(n: int = 400, noise: float = 0.01, seed: int = 0, k: int = 1):
    """Return q (n, 6) rad and y (n,) (k == 1) or (n, k) mm."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.0, 2.0, (n, 6))
    base = np.sin(q[:, 0]) + np.cos(q[:, 1]) + 0.3 * q[:, 2] ** 2 + 0.2 * q[:, 3] * q[:, 4]
    cols = [base * (1 + 0.5 * j) + 0.1 * j * np.sin(q[:, 5]) for j in range(k)]
    y = np.stack(cols, axis=1) + noise * rng.normal(size=(n, k))
    return q, (y[:, 0] if k == 1 else y)
