"""Osprey optimization algorithm (OOA), Dehghani & Trojovsky 2023, as used by seed 004."""

from __future__ import annotations

import numpy as np

from .base import Optimizer, register

__all__ = ["OOA"]


@register
class OOA(Optimizer):
    """Osprey optimization algorithm, synchronous batched form.

    Each iteration t = 1..T has two evaluated phases (2 N evaluations):

    1. global search: osprey i picks a fish ``SF`` uniformly from
       ``FP_i = {X_k : F_k < F_i} U {X_best}`` and moves
       ``x_ij <- x_ij + r_ij (SF_j - I_ij x_ij)``, r ~ U(0, 1), I in {1, 2};
    2. local search: ``x_ij <- x_ij + (lb_j + r_ij (ub_j - lb_j)) / t``
       (the step divided by t, as in the paper and seed 004).

    Each phase clips to the box and accepts a move only if strictly
    better. The paper updates ospreys one by one; here each phase moves
    all ospreys from one snapshot and is evaluated as one batch.
    ``step_divisor="none"`` drops the ``/ t`` (the form of a popular
    library) for comparison.
    """

    name = "ooa"
    defaults = {"step_divisor": "t"}
    min_pop_size = 2
    default_pop_size = 30
    default_max_iter = 6000
    evals_per_iter = 2.0

    def _validate_params(self) -> None:
        from ..errors import DataError

        if self.params["step_divisor"] not in ("t", "none"):
            raise DataError(f"step_divisor must be 't' or 'none', got {self.params['step_divisor']!r}.")

    def _steps(self):
        n, d = self.pop_size, self.dim
        X = self._uniform(n)
        X, F = yield X
        self._mark()
        while True:
            # phase 1: fish set = strictly better ospreys plus the best
            order = np.argsort(F, kind="stable")
            sortedF = F[order]
            nbetter = np.searchsorted(sortedF, F, side="left")
            size = np.maximum(nbetter, 1)
            pick = np.minimum((self.rng.random(n) * size).astype(int), size - 1)
            SF = X[order[pick]]
            I = self.rng.integers(1, 3, (n, d))
            Xn = self._clip(X + self.rng.random((n, d)) * (SF - I * X))
            Xn, Fn = yield Xn
            X, F = self._greedy(X, F, Xn, Fn)
            # phase 2: local step shrinking with 1/t
            t = self.t + 1
            div = float(t) if self.params["step_divisor"] == "t" else 1.0
            Xn = self._clip(X + (self.lb + self.rng.random((n, d)) * self.span) / div)
            Xn, Fn = yield Xn
            X, F = self._greedy(X, F, Xn, Fn)
            self._mark()

    @staticmethod
    def _greedy(X, F, Xn, Fn):
        better = Fn < F
        return np.where(better[:, None], Xn, X), np.where(better, Fn, F)
