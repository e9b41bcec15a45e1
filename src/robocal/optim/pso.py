"""Particle swarm optimizers: standard PSO, seed 000's improved PSO and PSO-GA.

All three are synchronous (gbest updated once per generation after the
whole swarm has been evaluated in one batch), which is also the form of
Kennedy & Eberhart's and Shi & Eberhart's original descriptions.

Velocity is clamped to ``+- vmax_frac * (ub - lb)``. Parameter
``boundary`` says what happens at the box: ``"absorb"`` (default: clamp the
position, zero the velocity component that hit the wall), ``"clip"``
(clamp only), ``"reflect"`` (mirror position and velocity) or
``"periodic"`` (wrap around, pyswarms' default).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .base import Optimizer, register

__all__ = ["PSO", "ImprovedPSO", "PSOGA", "AMPSO", "BOUNDARIES", "INERTIA_STRATEGIES", "inertia_weight"]

BOUNDARIES = ("absorb", "clip", "reflect", "periodic")
INERTIA_STRATEGIES = ("constant", "linear", "concave", "convex", "exponential", "natural_exp")


def inertia_weight(strategy: str, tau: float, w_max: float, w_min: float, c: float = 10.0) -> float:
    """Inertia weight at progress ``tau = t / T`` in [0, 1].

    Strategies (``w`` goes from ``w_max`` at tau=0 towards ``w_min`` at tau=1):

    * ``"linear"``: ``w_max - (w_max - w_min) tau`` (Shi & Eberhart);
    * ``"concave"``: ``w_max - (w_max - w_min) tau^2``;
    * ``"convex"``: ``w_min + (w_max - w_min) (1 - tau)^2``;
    * ``"exponential"``: ``w_min (w_max / w_min)^(1 / (1 + c tau))``;
    * ``"natural_exp"``: ``w_min + (w_max - w_min) exp(-c tau)``;
    * ``"constant"``: ``w_max``.

    The last four non-constant ones are the four dynamic strategies seed 000
    compares (their exact forms were lost from the seed text; these follow
    the common literature forms and are documented as such).
    """
    if strategy == "constant":
        return w_max
    if strategy == "linear":
        return w_max - (w_max - w_min) * tau
    if strategy == "concave":
        return w_max - (w_max - w_min) * tau ** 2
    if strategy == "convex":
        return w_min + (w_max - w_min) * (1.0 - tau) ** 2
    if strategy == "exponential":
        return w_min * (w_max / w_min) ** (1.0 / (1.0 + c * tau))
    if strategy == "natural_exp":
        return w_min + (w_max - w_min) * np.exp(-c * tau)
    raise DataError(f"unknown inertia strategy {strategy!r}; choose one of {', '.join(INERTIA_STRATEGIES)}.")


class _SwarmBase(Optimizer):
    """Shared swarm state and velocity/position update."""

    def _validate_params(self) -> None:
        p = self.params
        if p.get("vmax_frac", 1.0) <= 0:
            raise DataError(f"vmax_frac must be > 0, got {p['vmax_frac']}.")
        if p.get("boundary", "absorb") not in BOUNDARIES:
            raise DataError(f"boundary must be one of {', '.join(BOUNDARIES)}, got {p['boundary']!r}.")

    def _bound(self, Xn, V):
        """Apply the boundary rule to moved positions Xn (n, d) and velocities V."""
        mode = self.params.get("boundary", "absorb")
        hit = (Xn < self.lb) | (Xn > self.ub)
        if mode == "periodic":  # wrap around (pyswarms' default); np.mod only where needed
            if hit.any():
                r, c = np.nonzero(hit)
                span = np.where(self.span > 0, self.span, 1.0)
                Xn = Xn.copy()
                Xn[r, c] = self.lb[c] + np.mod(Xn[r, c] - self.lb[c], span[c])
            return self._clip(Xn), V
        if mode == "absorb":  # stop at the wall, lose the velocity component
            V[hit] = 0.0
        elif mode == "reflect":  # mirror position and velocity at the wall
            Xn = np.where(Xn < self.lb, 2 * self.lb - Xn, np.where(Xn > self.ub, 2 * self.ub - Xn, Xn))
            V = np.where(hit, -V, V)
        return self._clip(Xn), V

    # schedules (overridden)
    def _coefficients(self) -> tuple[float, float, float]:
        p = self.params
        return p["w"], p["c1"], p["c2"]

    def _move(self, X, V, P, g):
        """One synchronous velocity/position update of the whole swarm."""
        w, c1, c2 = self._coefficients()
        r1, r2 = self.rng.random((2,) + X.shape)
        V = w * V + c1 * r1 * (P - X) + c2 * r2 * (g - X)
        vmax = self.params["vmax_frac"] * self.span
        V = np.minimum(np.maximum(V, -vmax), vmax)
        return self._bound(X + V, V)

    def _post_eval(self, X, F, V):
        """Hook between evaluation and the next move (PSO-GA operators)."""
        return X, F, V

    def _steps(self):
        n = self.pop_size
        X = self._uniform(n)
        vmax = self.params["vmax_frac"] * self.span
        V = (self.rng.random((n, self.dim)) * 2.0 - 1.0) * vmax
        X, F = yield X
        P, PF = X.copy(), F.copy()
        self._mark()
        while True:
            X, F, V = self._post_eval(X, F, V)
            gi = int(np.argmin(PF))
            X, V = self._move(X, V, P, P[gi])
            X, F = yield X
            better = F < PF
            P[better] = X[better]
            PF[better] = F[better]
            self._mark()


@register
class PSO(_SwarmBase):
    """Standard global-best PSO with constant inertia (Shi & Eberhart 1998).

    ``v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x)``, ``x <- x + v``.
    Defaults are the constriction-equivalent values of Clerc & Kennedy
    (w = 0.7298, c1 = c2 = 1.49618); velocity clamp ``vmax_frac (ub - lb)``.
    A particle that leaves the box re-enters from the opposite side
    (``boundary="periodic"``, pyswarms' default rule): on 30-D shifted
    Rastrigin it is as good as pyswarms (medians 61.0 vs 60.0 over 80 seeds,
    Mann-Whitney p = 0.5), where absorbing at the wall is worse (74 vs 56,
    p < 0.001). ``"absorb"``, ``"clip"`` and ``"reflect"`` remain available.
    """

    name = "pso"
    defaults = {"w": 0.7298, "c1": 1.49618, "c2": 1.49618, "vmax_frac": 0.2, "boundary": "periodic"}
    min_pop_size = 2
    default_pop_size = 30
    default_max_iter = 400


@register
class ImprovedPSO(_SwarmBase):
    """Seed 000's improved PSO: dynamic inertia weight and time-varying learning factors.

    Inertia ``w(tau)`` follows one of the strategies of :func:`inertia_weight`
    (``strategy``); the learning factors vary linearly with ``tau = t / T``
    (Ratnaweera et al. 2004): ``c1 = c1_start + (c1_end - c1_start) tau``
    from 2.5 to 0.5 (cognitive falls) and ``c2`` from 0.5 to 2.5 (social rises).

    The seed does not say (its equations were lost) which of the four
    strategies the final improved PSO uses; the default ``"convex"`` gave the
    lowest median best loss of the four on ``bench/optimizers.py`` (30-D
    Rastrigin, pop 50, 200 iterations).
    """

    name = "ipso"
    defaults = {"strategy": "convex", "w_max": 0.9, "w_min": 0.4, "c": 10.0,
                "c1_start": 2.5, "c1_end": 0.5, "c2_start": 0.5, "c2_end": 2.5, "vmax_frac": 0.2,
                "boundary": "absorb"}
    min_pop_size = 2
    default_pop_size = 30
    default_max_iter = 400

    def _validate_params(self) -> None:
        super()._validate_params()
        p = self.params
        if p["strategy"] not in INERTIA_STRATEGIES:
            raise DataError(f"unknown inertia strategy {p['strategy']!r}; choose one of {', '.join(INERTIA_STRATEGIES)}.")
        if not (0 < p["w_min"] <= p["w_max"]):
            raise DataError(f"need 0 < w_min <= w_max, got w_min={p['w_min']}, w_max={p['w_max']}.")

    def _coefficients(self):
        p = self.params
        tau = self.tau
        w = inertia_weight(p["strategy"], tau, p["w_max"], p["w_min"], p["c"])
        c1 = p["c1_start"] + (p["c1_end"] - p["c1_start"]) * tau
        c2 = p["c2_start"] + (p["c2_end"] - p["c2_start"]) * tau
        return w, c1, c2


@register
class PSOGA(ImprovedPSO):
    """Seed 000's improved PSO-GA: improved PSO plus GA selection, crossover and mutation.

    After each batch evaluation, before the next velocity update:

    1. *selection*: the worst ``selection_frac`` of particles (by the loss of
       their current position) take over position and velocity of the best
       ones (elitist truncation replacement, Angeline 1998);
    2. *crossover*: random pairs cross with probability
       ``pc = pc_max - (pc_max - pc_min) t / T`` (decays with the iteration):
       arithmetic blend ``x1' = r x1 + (1 - r) x2`` (and symmetrically), the
       velocities blended alike;
    3. *adaptive mutation*: each particle's rate is
       ``pm = pm_max - (pm_max - pm_min) (f_avg - f) / (f_avg - f_min)`` if
       ``f <= f_avg`` else ``pm_max``; each coordinate mutates with that rate
       by ``N(0, (mutation_sigma (ub - lb) (1 - t/T))^2)``.

    The seed's probability values were lost from its text; the defaults
    (pc 0.6 -> 0.2, pm 0.1 -> 0.01, selection 10 %) were chosen on
    ``bench/optimizers.py``. The best particle is exempt from crossover and mutation. The GA
    operators act on the positions and losses of the last evaluated batch,
    so each generation still needs exactly one batched evaluation (the seed
    evaluates the offspring separately; that is the documented difference).
    """

    name = "psoga"
    defaults = {**ImprovedPSO.defaults, "selection_frac": 0.1, "pc_max": 0.6, "pc_min": 0.2,
                "pm_max": 0.1, "pm_min": 0.01, "mutation_sigma": 0.1}
    min_pop_size = 4

    def _validate_params(self) -> None:
        super()._validate_params()
        p = self.params
        for k in ("selection_frac", "pc_max", "pc_min", "pm_max", "pm_min"):
            if not 0.0 <= p[k] <= 1.0:
                raise DataError(f"{k} must lie in [0, 1], got {p[k]}.")

    def _post_eval(self, X, F, V):
        p = self.params
        n = X.shape[0]
        order = np.argsort(F, kind="stable")
        X, F, V = X.copy(), F.copy(), V.copy()
        # 1. selection: worst fraction replaced by copies of the best
        k = int(np.floor(p["selection_frac"] * n))
        if k > 0:
            worst, best = order[n - k:], order[:k]
            X[worst], V[worst], F[worst] = X[best], V[best], F[best]
        elite = order[0]
        # 2. crossover with decaying probability
        tau = self.tau
        pc = p["pc_max"] - (p["pc_max"] - p["pc_min"]) * tau
        perm = self.rng.permutation(n)
        perm = perm[perm != elite]
        m = perm.size // 2
        a, b = perm[:m], perm[m:2 * m]
        do = self.rng.random(m) < pc
        a, b = a[do], b[do]
        r = self.rng.random((a.size, 1))
        xa, xb = X[a], X[b]
        X[a], X[b] = r * xa + (1 - r) * xb, r * xb + (1 - r) * xa
        va, vb = V[a], V[b]
        V[a], V[b] = r * va + (1 - r) * vb, r * vb + (1 - r) * va
        # 3. adaptive mutation
        fin = np.isfinite(F)
        f_use = np.where(fin, F, np.nan)
        if fin.any():
            f_avg, f_min = np.nanmean(f_use), np.nanmin(f_use)
        else:
            f_avg = f_min = 0.0
        denom = f_avg - f_min
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(denom > 0, (f_avg - F) / denom, 0.0)
        pm = np.where(fin & (F <= f_avg), p["pm_max"] - (p["pm_max"] - p["pm_min"]) * np.clip(frac, 0, 1), p["pm_max"])
        pm[elite] = 0.0
        mask = self.rng.random((n, self.dim)) < pm[:, None]
        sigma = p["mutation_sigma"] * self.span * max(1.0 - tau, 1e-3)
        X = np.where(mask, X + self.rng.standard_normal((n, self.dim)) * sigma, X)
        X = np.clip(X, self.lb, self.ub)
        return X, F, V


@register
class AMPSO(_SwarmBase):
    """Seed 002's adaptive-momentum PSO (Algorithm 2).

    ``v <- w_t [m_t v + c1 r1 (pbest - x) + c2 r2 (gbest - x)]``, with the
    inertia decreasing linearly, ``w_t = w_max - (w_max - w_min) t / T``,
    and the momentum set from the velocity dispersion of the swarm,
    ``gamma_t = mean_i ||v_i - mean(v)||``,
    ``m_t = m_min + (m_max - m_min) exp(-lam gamma_t / (gamma_0 + zeta))``
    (``gamma_0`` from the initial velocities: a dispersed swarm keeps less
    momentum). The minus sign of the exponent was lost from the seed text;
    it is the reading under which ``lam`` is a *decay* parameter, as the
    seed calls it. Velocities are clamped to ``+- vmax_frac (ub - lb)``.
    """

    name = "ampso"
    defaults = {"w_max": 0.9, "w_min": 0.4, "c1": 2.0, "c2": 2.0, "m_max": 1.0, "m_min": 0.5,
                "lam": 1.0, "zeta": 1e-12, "vmax_frac": 0.2, "boundary": "absorb"}
    min_pop_size = 2
    default_pop_size = 30
    default_max_iter = 400

    def _validate_params(self) -> None:
        super()._validate_params()
        p = self.params
        if not (p["w_min"] <= p["w_max"] and p["m_min"] <= p["m_max"]):
            raise DataError("need w_min <= w_max and m_min <= m_max for ampso.")

    @staticmethod
    def _dispersion(V):
        return float(np.mean(np.linalg.norm(V - V.mean(axis=0), axis=1)))

    def _move(self, X, V, P, g):
        p = self.params
        if not hasattr(self, "_gamma0"):
            self._gamma0 = self._dispersion(V)
        tau = self.tau
        w = p["w_max"] - (p["w_max"] - p["w_min"]) * tau
        m = p["m_min"] + (p["m_max"] - p["m_min"]) * np.exp(-p["lam"] * self._dispersion(V) / (self._gamma0 + p["zeta"]))
        n = X.shape[0]
        r1 = self.rng.random((n, self.dim))
        r2 = self.rng.random((n, self.dim))
        V = w * (m * V + p["c1"] * r1 * (P - X) + p["c2"] * r2 * (g - X))
        vmax = p["vmax_frac"] * self.span
        V = np.clip(V, -vmax, vmax)
        return self._bound(X + V, V)
