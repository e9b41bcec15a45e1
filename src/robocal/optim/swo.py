"""Spider wasp optimizer (SWO, Abdel-Basset et al. 2023) and seed 003's adaptive ASWO."""

from __future__ import annotations

import math

import numpy as np

from ..errors import DataError
from .base import Optimizer, register

__all__ = ["SWO", "ASWO", "levy"]


def levy(rng: np.random.Generator, size, beta: float = 1.5) -> np.ndarray:
    """Mantegna Levy steps, ``0.05 u / |v|^(1/beta)``, u ~ N(0, s^2), v ~ N(0, 1)."""
    s = (math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
         / (math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2))) ** (1 / beta)
    u = rng.standard_normal(size) * s
    v = rng.standard_normal(size)
    return 0.05 * u / np.abs(v) ** (1 / beta)


@register
class SWO(Optimizer):
    """Spider wasp optimizer, synchronous batched form.

    Per generation (``a = 2 - 2 tau``, ``a2 = -1 - tau``, ``k = 1 - tau``,
    ``tau = t/T`` counted in iterations, where the authors count
    evaluations): one permutation JK of the agents, ``a, b, c = JK[0..2]``;
    one draw decides for the whole population: if ``U < TR`` every agent
    hunts (agent index < k N; searching when ``p < k``, else following or
    escaping) or nests, otherwise every agent mates (crossover rate CR).
    Out-of-box coordinates are re-sampled uniformly; a move is kept only if
    strictly better. Then the population shrinks to
    ``floor(N_min + (N - N_min)(1 - tau))`` (the worst agents go). The
    published code moves agents in place one after the other; here all
    agents move from the same snapshot (one batched evaluation per generation).
    """

    name = "swo"
    defaults = {"TR": 0.3, "CR": 0.2, "N_min": 20}
    min_pop_size = 4
    default_pop_size = 50
    default_max_iter = 800

    def _validate_params(self) -> None:
        p = self.params
        for k in ("TR", "CR"):
            if not 0 <= p[k] <= 1:
                raise DataError(f"{k} must lie in [0, 1], got {p[k]}.")
        if int(p["N_min"]) < self.min_pop_size:
            raise DataError(f"N_min must be >= {self.min_pop_size}, got {p['N_min']}.")

    # -- moves ---------------------------------------------------------------
    def _hunt_nest(self, X, F):
        n, d = X.shape
        rng = self.rng
        tau = self.tau
        a = 2.0 - 2.0 * tau
        a2 = -1.0 - tau
        k = 1.0 - tau
        JK = rng.permutation(n)
        ia, ib, ic = JK[0], JK[1], JK[2]
        r1, r2, r3, pp = (rng.random((n, 1)) for _ in range(4))
        C = a * (2 * r1 - 1)
        l = 1 + (a2 - 1) * rng.random((n, 1))
        L = levy(rng, (n, 1))
        vc = rng.uniform(-k, k, (n, d))
        rn = rng.standard_normal((n, 1))
        idx = np.arange(1, n + 1)[:, None]  # 1-based agent index
        hunting = idx < k * n
        search = pp < k
        first = r1 < r2
        m1 = np.abs(rn) * r1
        B = 1.0 / (1.0 + np.exp(l))
        m2 = B * np.cos(2 * np.pi * l)
        s1 = X + m1 * (X[ia] - X[ib])
        s2 = X[JK] + m2 * (self.lb + rng.random((n, d)) * self.span)
        f1 = X + C * np.abs(2 * rng.random((n, d)) * X[ic] - X)
        f2 = X * vc
        best = self.best_x
        n1 = best + np.cos(2 * np.pi * l) * (best - X)
        n2 = X[ia] + r3 * np.abs(L) * (X[ia] - X) + (1 - r3) * (rng.random((n, d)) > rng.random((n, d))) * (X[ic] - X[ib])
        hunt = np.where(search, np.where(first, s1, s2), np.where(first, f1, f2))
        nest = np.where(first, n1, n2)
        return np.where(hunting, hunt, nest)

    def _mate(self, X, F, CR):
        n, d = X.shape
        rng = self.rng
        a2 = -1.0 - self.tau
        JK = rng.permutation(n)
        ia, ib, ic = JK[0], JK[1], JK[2]
        l = 1 + (a2 - 1) * rng.random((n, 1))
        v1 = np.where((F[ia] < F)[:, None], X[ia] - X, X - X[ia])
        v2 = X[ib] - X[ic] if F[ib] < F[ic] else X[ic] - X[ib]
        b1 = np.abs(rng.standard_normal((n, 1)))
        b2 = np.abs(rng.standard_normal((n, 1)))
        male = X + np.exp(l) * b1 * v1 + (1 - np.exp(l)) * b2 * v2
        cross = rng.random((n, d)) < CR
        return np.where(cross, male, X)

    def _repair(self, Xn):
        bad = (Xn < self.lb) | (Xn > self.ub) | ~np.isfinite(Xn)
        if bad.any():
            Xn = np.where(bad, self.lb + self.rng.random(Xn.shape) * self.span, Xn)
        return Xn

    # -- schedule hooks (ASWO overrides) -----------------------------------------
    def _init_schedule(self):
        self._TR, self._CR = float(self.params["TR"]), float(self.params["CR"])
        self._nmin = min(int(self.params["N_min"]), self.pop_size)

    def _next_size(self, n, F):
        return int(math.floor(self._nmin + (self.pop_size - self._nmin) * (1.0 - self.tau)))

    def _steps(self):
        self._init_schedule()
        X = self._uniform(self.pop_size)
        X, F = yield X
        self._mark()
        while True:
            if self.rng.random() < self._TR:
                Xn = self._hunt_nest(X, F)
            else:
                Xn = self._mate(X, F, self._CR)
            Xn, Fn = yield self._repair(Xn)
            better = Fn < F
            X = np.where(better[:, None], Xn, X)
            F = np.where(better, Fn, F)
            n_new = max(self._nmin, min(X.shape[0], self._next_size(X.shape[0], F)))
            if n_new < X.shape[0]:
                keep = np.argsort(F, kind="stable")[:n_new]
                X, F = X[keep], F[keep]
            self._mark()


@register
class ASWO(SWO):
    """Seed 003's adaptive SWO (Algorithm 1, equations 5-10).

    After each generation the average-fitness change rate
    ``dF = -(F_avg(t) - F_avg(t-1)) / |F_avg(t-1)|`` (eq. 5; the absolute
    value keeps the sign meaningful for negative losses) updates two
    counters: ``count_low`` (consecutive generations with ``dF < th_l``)
    and ``count_high`` (``dF > th_u``). When a counter reaches ``m`` the
    parameters move and the counter restarts (so a long streak acts every
    m generations, our reading of "count = m"):

    * population (eq. 6): ``N <- max(N - alpha (T - t)/T, N_min)`` with
      ``alpha_fast`` (count_high = m), ``alpha_slow`` (count_low = m), else
      ``alpha_normal``; None defaults are ``alpha_normal = 2 (N0 - N_min) / T``
      (reaches N_min at T like SWO's linear schedule), ``alpha_fast = 2
      alpha_normal``, ``alpha_slow = alpha_normal / 2``;
    * TR and CR (eqs. 7-8): ``+ alpha_TR (th_l - dF)`` on count_low = m,
      ``- beta_TR (dF - th_u)`` on count_high = m (CR likewise), clipped to
      [0, 1] (eqs. 9-10).

    Defaults follow seed 003 (TR = 0.4, CR = 0.3, N_min = 80 with N = 100,
    th_l = 0.01, th_u = 0.2, m = 50); the rate weights are not given in the
    seed and default to 0.5 (exposed). ``N_min`` is capped at pop_size.
    """

    name = "aswo"
    defaults = {"TR": 0.4, "CR": 0.3, "N_min": 80, "th_l": 0.01, "th_u": 0.2, "m": 50,
                "alpha_fast": None, "alpha_slow": None, "alpha_normal": None,
                "alpha_TR": 0.5, "beta_TR": 0.5, "alpha_CR": 0.5, "beta_CR": 0.5}
    default_pop_size = 100

    def _validate_params(self) -> None:
        super()._validate_params()
        p = self.params
        if p["th_l"] > p["th_u"]:
            raise DataError(f"th_l must be <= th_u, got th_l={p['th_l']}, th_u={p['th_u']}.")
        if int(p["m"]) < 1:
            raise DataError(f"m must be >= 1, got {p['m']}.")

    def _init_schedule(self):
        super()._init_schedule()
        p = self.params
        an = p["alpha_normal"] if p["alpha_normal"] is not None else 2.0 * (self.pop_size - self._nmin) / self.max_iter
        self._alpha = {"normal": an,
                       "fast": p["alpha_fast"] if p["alpha_fast"] is not None else 2.0 * an,
                       "slow": p["alpha_slow"] if p["alpha_slow"] is not None else 0.5 * an}
        self._N = float(self.pop_size)
        self._favg_prev = None
        self._low = self._high = 0
        self.trace = {"N": [], "TR": [], "CR": [], "dF": []}

    def _next_size(self, n, F):
        p = self.params
        fin = F[np.isfinite(F)]
        favg = float(fin.mean()) if fin.size else None
        dF = 0.0
        if favg is not None and self._favg_prev is not None and self._favg_prev != 0:
            dF = -(favg - self._favg_prev) / abs(self._favg_prev)
        if favg is not None:
            self._favg_prev = favg
        if dF < p["th_l"]:
            self._low, self._high = self._low + 1, 0
        elif dF > p["th_u"]:
            self._low, self._high = 0, self._high + 1
        else:
            self._low = self._high = 0
        m = int(p["m"])
        frac = max(0.0, 1.0 - self.tau)
        if self._high >= m:
            rate = self._alpha["fast"]
            self._TR -= p["beta_TR"] * (dF - p["th_u"])
            self._CR -= p["beta_CR"] * (dF - p["th_u"])
            self._high = 0
        elif self._low >= m:
            rate = self._alpha["slow"]
            self._TR += p["alpha_TR"] * (p["th_l"] - dF)
            self._CR += p["alpha_CR"] * (p["th_l"] - dF)
            self._low = 0
        else:
            rate = self._alpha["normal"]
        self._TR = min(max(self._TR, 0.0), 1.0)
        self._CR = min(max(self._CR, 0.0), 1.0)
        self._N = max(self._N - rate * frac, float(self._nmin))
        for k, v in (("N", self._N), ("TR", self._TR), ("CR", self._CR), ("dF", dF)):
            self.trace[k].append(v)
        return int(math.floor(self._N + 1e-9))
