"""Red-billed blue magpie optimizer (RBMO) and seed 002's memory variant (MRBMO).

Fu et al., Artif. Intell. Rev. 57:134 (2024); seed 002, Algorithm 1.
Both evaluate twice per iteration (search for food, then attack prey), so
they ask and tell twice per iteration: 2 N evaluations per iteration.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .base import Optimizer, register

__all__ = ["RBMO", "MRBMO"]


def _group_means(rng: np.random.Generator, X: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Row i: mean of ``sizes[i]`` distinct random rows of X. X (N, d), sizes (N,) -> (N, d)."""
    n = X.shape[0]
    ranks = np.argsort(rng.random((sizes.size, n)), axis=1).argsort(axis=1)
    mask = ranks < sizes[:, None]
    return (mask.astype(float) @ X) / sizes[:, None]


@register
class RBMO(Optimizer):
    """Red-billed blue magpie optimizer, synchronous batched form.

    Each iteration (t = 1..T, ``CF = (1 - t/T)^(2 t/T)``):

    1. search for food: with probability ``epsilon`` agent i uses the mean
       ``X_p`` of p in 2..5 random agents, else the mean ``X_q`` of q in
       10..N agents; ``X_i <- X_i + (X_mean - X_rs) r`` (rs random agent,
       r ~ U scalar); clip, evaluate the whole batch;
    2. food storage: keep the old position where it was strictly better;
    3. attack: ``X_i <- X_food + CF (X_mean - X_i) randn(d)`` with a new
       group draw; clip, evaluate, food storage again.

    The published algorithm updates agent by agent; here every agent of a
    phase moves from the same population snapshot so that a phase is one
    batched evaluation. Needs N >= 10 (the large group has at least 10).
    """

    name = "rbmo"
    defaults = {"epsilon": 0.5, "p_range": (2, 5), "q_min": 10, "memory": 0.0, "greedy": True,
                "reuse_group": False}
    min_pop_size = 10
    default_pop_size = 30
    default_max_iter = 300
    evals_per_iter = 2.0

    def _validate_params(self) -> None:
        p = self.params
        if not 0.0 <= p["epsilon"] <= 1.0:
            raise DataError(f"epsilon must lie in [0, 1], got {p['epsilon']}.")
        lo, hi = p["p_range"]
        if not (1 <= lo <= hi <= self.pop_size):
            raise DataError(f"p_range must satisfy 1 <= low <= high <= pop_size, got {p['p_range']}.")
        if not (1 <= p["q_min"] <= self.pop_size):
            raise DataError(f"q_min must lie in [1, pop_size={self.pop_size}], got {p['q_min']}.")

    def _draw_means(self, X):
        n = X.shape[0]
        lo, hi = self.params["p_range"]
        small = self.rng.random(n) < self.params["epsilon"]
        sizes = np.where(small, self.rng.integers(lo, hi + 1, n), self.rng.integers(self.params["q_min"], n + 1, n))
        return _group_means(self.rng, X, sizes)

    def _steps(self):
        p = self.params
        n = self.pop_size
        X = self._uniform(n)
        X, F = yield X
        P, PF = X.copy(), F.copy()  # personal bests (MRBMO memory)
        self._mark()
        mem, greedy = p["memory"], p["greedy"]
        while True:
            # phase 1: search for food
            G = self._draw_means(X)
            rs = self.rng.integers(0, n, n)
            r = self.rng.random((n, 1))
            Xn = X + (G - X[rs]) * r
            if mem:
                Xn = Xn + mem * (P - X)
            Xn, Fn = yield self._clip(Xn)
            X, F, P, PF = self._accept(X, F, Xn, Fn, P, PF, greedy)
            # phase 2: attack prey
            tau = self.tau
            cf = (1.0 - tau) ** (2.0 * tau)
            if not p["reuse_group"]:
                G = self._draw_means(X)
            food = self.best_x
            Xn = food + cf * (G - X) * self.rng.standard_normal((n, self.dim))
            if mem:
                Xn = Xn + mem * (P - X)
            Xn, Fn = yield self._clip(Xn)
            X, F, P, PF = self._accept(X, F, Xn, Fn, P, PF, greedy)
            self._mark()

    @staticmethod
    def _accept(X, F, Xn, Fn, P, PF, greedy):
        imp = Fn < PF
        P = np.where(imp[:, None], Xn, P)
        PF = np.where(imp, Fn, PF)
        if greedy:  # food storage: keep the old position if it was strictly better
            keep_old = F < Fn
            return np.where(keep_old[:, None], X, Xn), np.where(keep_old, F, Fn), P, PF
        return Xn, Fn, P, PF


@register
class MRBMO(RBMO):
    """Seed 002's memory RBMO (Algorithm 1), synchronous batched form.

    As :class:`RBMO`, plus the personal-best memory term
    ``memory (Pbest_i - X_i)`` (``memory = 0.3``) in both updates. As in
    Algorithm 1, positions move unconditionally (no food-storage greedy
    step: the memory term pulls towards ``Pbest`` instead; ``greedy=True``
    restores it), and the prey attack reuses the group mean drawn in the
    food search of the same iteration (``reuse_group=True``).
    """

    name = "mrbmo"
    defaults = {**RBMO.defaults, "memory": 0.3, "greedy": False, "reuse_group": True}
