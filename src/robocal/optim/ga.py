"""Real-coded genetic algorithm and continuous ant colony optimization (ACO_R)."""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .base import Optimizer, register

__all__ = ["GA", "ACOR"]


@register
class GA(Optimizer):
    """Real-coded generational GA with elitism.

    Per generation: ``n_elite`` best individuals survive unchanged (not
    re-evaluated); the other ``N - n_elite`` children come from parents
    chosen by ``selection`` (``"tournament"`` of size ``tournament_size``,
    or ``"roulette"`` on rank weights ``N - rank``, robust to negative or
    infinite losses), crossover with probability ``pc`` (``"sbx"``,
    simulated binary crossover with index ``eta_c`` in Deb's per-variable
    form: each variable crosses with probability ``var_prob`` and the
    children swap it with probability 0.5; or ``"blend"``, BLX-alpha), and
    Gaussian mutation of each gene with probability ``pm`` (None: 1/d),
    standard deviation ``mutation_sigma (ub - lb) (1 - t/T)^2``. Children are
    clipped to the box. The whole brood is one batched evaluation.

    Defaults were chosen on ``bench/optimizers.py`` (30-D shifted Rastrigin,
    pop 50, 200 generations, 6 seeds): median best loss about 11 with these
    (tournament of 4), 30 with binary tournaments, 118 with whole-vector
    SBX and sigma 0.1, 43 with BLX-0.5 (which however converges too slowly
    on the sphere to reach 1e-6 within 1000 generations).
    """

    name = "ga"
    defaults = {"selection": "tournament", "tournament_size": 4, "crossover": "sbx", "pc": 0.9,
                "eta_c": 15.0, "var_prob": 0.5, "blend_alpha": 0.5, "pm": None, "mutation_sigma": 0.3, "n_elite": 2}
    min_pop_size = 4
    default_pop_size = 50
    default_max_iter = 1000

    def _validate_params(self) -> None:
        p = self.params
        if p["selection"] not in ("tournament", "roulette"):
            raise DataError(f"selection must be 'tournament' or 'roulette', got {p['selection']!r}.")
        if p["crossover"] not in ("sbx", "blend"):
            raise DataError(f"crossover must be 'sbx' or 'blend', got {p['crossover']!r}.")
        if not 0 <= p["n_elite"] < self.pop_size:
            raise DataError(f"n_elite must lie in [0, pop_size), got {p['n_elite']}.")
        if not 0 <= p["pc"] <= 1:
            raise DataError(f"pc must lie in [0, 1], got {p['pc']}.")

    def _select(self, F, k):
        n = F.size
        if self.params["selection"] == "tournament":
            cand = self.rng.integers(0, n, (k, self.params["tournament_size"]))
            return cand[np.arange(k), np.argmin(F[cand], axis=1)]
        rank = np.empty(n)
        rank[np.argsort(F, kind="stable")] = np.arange(n)
        w = (n - rank)
        return self.rng.choice(n, size=k, p=w / w.sum())

    def _crossover(self, A, B):
        p = self.params
        n, d = A.shape
        do = (self.rng.random(n) < p["pc"])[:, None]
        if p["crossover"] == "sbx":
            u = self.rng.random((n, d))
            eta = p["eta_c"]
            beta = np.where(u <= 0.5, (2 * u) ** (1 / (eta + 1)), (1 / (2 * (1 - u))) ** (1 / (eta + 1)))
            C1 = 0.5 * ((1 + beta) * A + (1 - beta) * B)
            C2 = 0.5 * ((1 - beta) * A + (1 + beta) * B)
            # Deb's per-variable form: each variable crosses with prob. var_prob,
            # and the two children swap it with prob. 0.5
            keep = self.rng.random((n, d)) >= p["var_prob"]
            C1, C2 = np.where(keep, A, C1), np.where(keep, B, C2)
            swap = self.rng.random((n, d)) < 0.5
            C1, C2 = np.where(swap, C2, C1), np.where(swap, C1, C2)
        else:
            a = p["blend_alpha"]
            lo, hi = np.minimum(A, B), np.maximum(A, B)
            w = hi - lo
            C1 = lo - a * w + self.rng.random((n, d)) * (1 + 2 * a) * w
            C2 = lo - a * w + self.rng.random((n, d)) * (1 + 2 * a) * w
        return np.where(do, C1, A), np.where(do, C2, B)

    def _steps(self):
        p = self.params
        n, d = self.pop_size, self.dim
        X = self._uniform(n)
        X, F = yield X
        self._mark()
        pm = p["pm"] if p["pm"] is not None else 1.0 / d
        while True:
            order = np.argsort(F, kind="stable")
            ne = p["n_elite"]
            nk = n - ne
            npair = (nk + 1) // 2
            A = X[self._select(F, npair)]
            B = X[self._select(F, npair)]
            C1, C2 = self._crossover(A, B)
            C = np.concatenate([C1, C2])[:nk]
            sigma = p["mutation_sigma"] * self.span * max((1.0 - self.tau) ** 2, 1e-6)
            mask = self.rng.random((nk, d)) < pm
            C = np.where(mask, C + self.rng.standard_normal((nk, d)) * sigma, C)
            C, FC = yield self._clip(C)
            X = np.concatenate([X[order[:ne]], C])
            F = np.concatenate([F[order[:ne]], FC])
            self._mark()


@register
class ACOR(Optimizer):
    """Continuous ant colony optimization ACO_R (Socha & Dorigo 2008).

    An archive of ``k = pop_size`` solutions, sorted best first, with rank
    weights ``w_l = exp(-(l-1)^2 / (2 q^2 k^2))``. Each of ``n_ants`` ants
    picks a kernel l with probability ``w_l / sum w`` and samples every
    coordinate from ``N(s_l, sigma_l)``,
    ``sigma_l = xi sum_e |s_e - s_l| / (k - 1)``; samples are clipped to the
    box; the archive keeps the best k of old and new. ``n_ants=None`` uses
    ``pop_size`` ants per iteration so that each iteration is one full batch
    (the paper's m = 2 is ``n_ants=2``).
    """

    name = "acor"
    defaults = {"q": 1e-4, "xi": 0.85, "n_ants": None}
    min_pop_size = 2
    default_pop_size = 50
    default_max_iter = 300

    def _validate_params(self) -> None:
        p = self.params
        if p["q"] <= 0 or p["xi"] <= 0:
            raise DataError(f"q and xi must be > 0, got q={p['q']}, xi={p['xi']}.")
        if p["n_ants"] is not None and int(p["n_ants"]) < 1:
            raise DataError(f"n_ants must be >= 1, got {p['n_ants']}.")

    def _steps(self):
        p = self.params
        k, d = self.pop_size, self.dim
        m = int(p["n_ants"]) if p["n_ants"] is not None else k
        l = np.arange(k)
        w = np.exp(-(l ** 2) / (2.0 * (p["q"] * k) ** 2))
        prob = w / w.sum()
        S = self._uniform(k)
        S, FS = yield S
        self._mark()
        while True:
            order = np.argsort(FS, kind="stable")
            S, FS = S[order], FS[order]
            pick = self.rng.choice(k, size=m, p=prob)
            mu = S[pick]
            # sigma_l = xi * mean distance of the archive from s_l, per coordinate,
            # computed once per distinct kernel picked
            uniq, inv = np.unique(pick, return_inverse=True)
            sig_u = p["xi"] * np.abs(S[None, :, :] - S[uniq][:, None, :]).sum(axis=1) / max(k - 1, 1)
            sig = sig_u[inv.reshape(-1)]
            Xn = self._clip(mu + sig * self.rng.standard_normal((m, d)))
            Xn, Fn = yield Xn
            allS = np.concatenate([S, Xn])
            allF = np.concatenate([FS, Fn])
            keep = np.argsort(allF, kind="stable")[:k]
            S, FS = allS[keep], allF[keep]
            self._mark()
