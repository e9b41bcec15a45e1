"""Least-squares adapters over :func:`scipy.optimize.least_squares`: ``"lm"`` and ``"trf"``.

They let gradient-based least squares share :func:`robocal.optim.minimize`
with the population methods; both need ``Problem.residuals``. Each registry
name says what runs:

* ``"lm"`` (:class:`LevenbergMarquardt`): MINPACK's Levenberg-Marquardt
  (``least_squares(method="lm")``), the same algorithm as
  :class:`robocal.calibrate.GeometricCalibrator`'s ``method="lm"``. MINPACK
  takes no bounds: residuals are evaluated at the point clipped into the box,
  so every evaluated point lies in ``[lb, ub]``. Needs at least as many
  residuals as free dimensions.
* ``"trf"`` (:class:`TrustRegionReflective`): scipy's trust-region reflective
  method, which honours the box bounds itself.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from ..errors import DataError, ShapeError
from .base import OptimizeResult, Optimizer, _Recorder, _progress_bar, register

__all__ = ["LeastSquares", "LevenbergMarquardt", "TrustRegionReflective"]


class _Halt(Exception):
    pass


class LeastSquares(Optimizer):
    """scipy ``least_squares`` on ``Problem.residuals`` (base of the registered ``"lm"`` and ``"trf"``).

    Parameters (``defaults``)
    -------------------------
    x0 : array_like (d,) or None
        Start point; None takes the centre of the box. Clipped into the box.
    ls_method : {"auto", "trf", "dogbox", "lm"}
        scipy's ``method`` (named ``ls_method`` here because ``method`` is
        :func:`minimize`'s own argument). ``"auto"`` (default) is the class's
        own algorithm (:attr:`scipy_method`: ``"lm"`` for the registry's
        ``"lm"``, ``"trf"`` for ``"trf"``); another value overrides it. ``"lm"``
        (MINPACK) ignores bounds; the adapter then evaluates the residuals
        at the point clipped into the box, so every evaluated point still
        lies inside ``[lb, ub]``.
    jac : "2-point", "3-point", "cs" or callable
        Jacobian, passed to scipy; a callable gets ``x (d,)`` and returns (m, d).
    x_scale, loss, f_scale : passed to scipy.
    ftol, xtol, gtol : float
        scipy's termination tolerances.

    Notes
    -----
    One "iteration" in :class:`History` is one residual evaluation (scipy
    evaluates sequentially, including the finite-difference Jacobian
    columns). ``History.best`` tracks the best sum of squared residuals
    ``sum r^2``; ``OptimizeResult.fun`` is ``Problem.f`` at the final point
    (one extra evaluation of ``f``, not counted in ``n_evals``), so that it
    compares with the population methods. ``max_evals`` counts residual
    evaluations and is enforced exactly (scipy is stopped when it is used
    up, and the best point so far is returned). ``max_iter`` maps to
    scipy's ``max_nfev``. Stop reasons: ``"tol"`` when scipy converged on
    its own tolerances, otherwise the budget, target or callback.
    """

    least_squares = True
    #: scipy ``least_squares`` method that ``ls_method="auto"`` runs
    scipy_method: str = "trf"
    defaults = {"x0": None, "ls_method": "auto", "jac": "2-point", "x_scale": 1.0, "loss": "linear",
                "f_scale": 1.0, "ftol": 1e-12, "xtol": 1e-12, "gtol": 1e-12}
    min_pop_size = 1
    default_pop_size = 1
    default_max_iter = 2000

    def _validate_params(self) -> None:
        if self.problem.residuals is None:
            raise DataError(
                f"method {self.name!r} needs residuals: build the problem as Problem(f, lb, ub, residuals=r) "
                "with r(x (d,)) -> (m,); or choose a population method."
            )
        if self.params["ls_method"] not in ("auto", "trf", "dogbox", "lm"):
            raise DataError(f"ls_method must be 'auto', 'trf', 'dogbox' or 'lm', got {self.params['ls_method']!r}.")

    def _steps(self):  # pragma: no cover - documented limitation
        raise NotImplementedError(f"{self.name!r} drives scipy least_squares itself; call minimize(problem, {self.name!r}).")

    def ask(self):  # pragma: no cover - documented limitation
        raise NotImplementedError(f"{self.name!r} drives scipy least_squares itself; call minimize(problem, {self.name!r}).")

    tell = ask

    def _x0(self) -> np.ndarray:
        x0 = self.params["x0"]
        if x0 is None:
            return 0.5 * (self.lb + self.ub)
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (self.dim,):
            raise ShapeError(f"{self.name} x0 must have shape ({self.dim},), got {x0.shape}.")
        if not np.all(np.isfinite(x0)):
            raise DataError(f"{self.name} x0 has NaN or infinite values; pass a finite start point.")
        return np.clip(x0, self.lb, self.ub)

    def _run_direct(self, *, max_iter, max_evals, target, tol, patience, stagnation, callback, progress):
        p = self.params
        lb, ub = self.lb, self.ub
        method = p["ls_method"]
        fixed = lb == ub
        if method == "auto":
            method = self.scipy_method
        # scipy requires lb < ub strictly: optimise only the free coordinates
        free = ~fixed
        base = self._x0()
        if not free.any():
            free = np.zeros(self.dim, bool)
        rec = _Recorder()
        t0 = time.perf_counter()
        state = {"n": 0, "best": np.inf, "x": base.copy(), "reason": None, "m": None}
        budget = max_evals
        bar, close_bar = _progress_bar(progress, max_iter, max_evals, self.name)

        def full(z):
            x = base.copy()
            x[free] = z
            return np.clip(x, lb, ub)

        def fun(z):
            if budget is not None and state["n"] >= budget:
                state["reason"] = "max_evals"
                raise _Halt
            x = full(z)
            r = np.asarray(self.problem.residuals(x), dtype=float).reshape(-1)
            if state["m"] is None:
                state["m"] = r.size
            elif r.size != state["m"]:
                raise ShapeError(f"residuals returned {r.size} values here but {state['m']} before; return a fixed length (m,).")
            state["n"] += 1
            s = float(np.sum(r * r)) if np.all(np.isfinite(r)) else np.inf
            if s < state["best"]:
                state["best"], state["x"] = s, x.copy()
            rec.add(state["best"], s if np.isfinite(s) else np.nan, state["n"], time.perf_counter() - t0)
            bar.update(completed=state["n"], description=f"{self.name} best={state['best']:.4g}")
            if target is not None and state["best"] <= target:
                state["reason"] = "target"
                raise _Halt
            if callback is not None and callback(state["n"], state["x"].copy(), state["best"]):
                state["reason"] = "callback"
                raise _Halt
            if not np.all(np.isfinite(r)):
                r = np.where(np.isfinite(r), r, 1e150)  # scipy cannot take inf; steer away
            return r

        jac = p["jac"]
        if callable(jac):
            user_jac = jac

            def jac(z):  # noqa: F811 - restrict to the free columns
                return np.asarray(user_jac(full(z)), dtype=float)[:, free]

        kw = dict(jac=jac, method=method, x_scale=p["x_scale"], ftol=p["ftol"], xtol=p["xtol"], gtol=p["gtol"])
        if method != "lm":
            kw.update(bounds=(lb[free], ub[free]), loss=p["loss"], f_scale=p["f_scale"])
        if max_iter is not None:
            kw["max_nfev"] = int(max_iter)
        z0 = base[free]
        if method != "lm":  # trf/dogbox need a strictly feasible start
            eps = 1e-10 * (ub[free] - lb[free])
            z0 = np.clip(z0, lb[free] + eps, ub[free] - eps)
        reason = None
        try:
            if free.any():
                sol = least_squares(fun, z0, **kw)
                reason = "tol" if sol.status > 0 else "max_iter"
            else:
                fun(z0)
                reason = "tol"
        except _Halt:
            reason = state["reason"]
        except ValueError as exc:
            if method == "lm" and "number of residuals" in str(exc):
                raise DataError(
                    f"method {self.name!r} runs MINPACK's Levenberg-Marquardt, which needs at least as many residuals "
                    f"as free dimensions; residuals gives {state['m']} for {int(free.sum())} dimensions. Use method "
                    "'trf' (trust-region reflective) or add residuals."
                ) from None
            raise
        finally:
            close_bar()
        x = state["x"]
        fval = float(self.problem.evaluate(x[None, :])[0])
        self.best_x, self.best_f = x.copy(), fval
        self.t = state["n"]
        hist = rec.freeze()
        return OptimizeResult(x=x.copy(), fun=fval, history=hist, n_evals=int(state["n"]),
                              n_iter=int(state["n"]), stop_reason=reason, method=self.name,
                              time_s=time.perf_counter() - t0)


@register
class LevenbergMarquardt(LeastSquares):
    """``"lm"``: MINPACK's Levenberg-Marquardt (``scipy.optimize.least_squares(method="lm")``).

    MINPACK takes no bounds: each residual evaluation is at the point clipped
    into the box. It needs at least as many residuals as free dimensions.
    Options: see :class:`LeastSquares`.
    """

    name = "lm"
    scipy_method = "lm"


@register
class TrustRegionReflective(LeastSquares):
    """``"trf"``: scipy's trust-region reflective least squares, which honours the box bounds.

    Options: see :class:`LeastSquares`.
    """

    name = "trf"
    scipy_method = "trf"
