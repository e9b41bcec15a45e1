"""Solvers of an identification problem: Levenberg-Marquardt, population methods, re-linearisation rounds.

Each takes an :class:`~robocal.calibrate.problem.IdentificationProblem` (bound
to the data's conditions), the samples, a starting ``theta`` and the indices
``free`` to move, and returns the step ``x`` (``theta[free] += x``) with its
history. :func:`identify` runs the rounds: optimise the identifiable
parameters, re-test identifiability at the estimate, continue with those that
became identifiable.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, leastsq

from ..errors import ConvergenceWarning
from .problem import Identifiability

__all__ = ["fit_lm", "fit_population", "identify", "Solution"]


def fit_lm(problem, q, Y, groups, theta0, free, lb, ub, *, max_iter: int = 50, prior_w=None, prior_d=None):
    """Levenberg-Marquardt (MINPACK ``lmder``, Jacobian scaling) or, with bounds, scipy's TRF.

    Residuals and Jacobian come from :meth:`SerialProblem.least_squares`: one
    forward-kinematics pass per trial point, reused for the Jacobian at an
    accepted point, and only the ``free`` columns computed. The unbounded case
    calls MINPACK through :func:`scipy.optimize.leastsq` with the Jacobian
    delivered transposed (``col_deriv``), MINPACK's own column-major layout.

    With ``prior_w`` (len(free),) the residual vector gets one row per free
    parameter, ``prior_w * (prior_d + x)`` (``prior_d = theta0[free] - mu``,
    ``prior_w = s / sigma``; zero weights add no row): the MAP estimate under
    Gaussian priors of standard deviation ``sigma`` about ``mu`` and noise ``s``.

    Returns
    -------
    x : ndarray, shape (len(free),)
    history : dict
        ``rmse`` (mm) and ``time_s`` per Jacobian evaluation (an accepted step).
    n_iter : int
    stop : str
        ``"tol"`` or ``"max_iter"``.
    """
    M = q.shape[0]
    prob = problem.least_squares(theta0, free, q, Y, groups)
    hist = {"rmse": [], "time_s": []}
    t0 = time.perf_counter()
    last = {}
    rows = np.zeros(0, int) if prior_w is None else np.flatnonzero(np.asarray(prior_w) > 0)
    m_data = M * problem.n_values
    if rows.size:
        w, d = np.asarray(prior_w, float)[rows], np.asarray(prior_d, float)[rows]
        P = np.zeros((len(free), rows.size))
        P[rows, np.arange(rows.size)] = w

    def fun(x):
        r = prob.residuals(x)
        if rows.size:
            r = np.concatenate([r, w * (d + x[rows])])
        last["x"], last["r"] = x.copy(), r
        return r

    def jac_t(x):  # MINPACK evaluates the Jacobian once per accepted step: record the iteration here
        r = (last["r"] if "x" in last and np.array_equal(last["x"], x) else fun(x))[:m_data]
        hist["rmse"].append(float(np.sqrt(np.dot(r, r) / M)))
        hist["time_s"].append(time.perf_counter() - t0)
        Jt = prob.jacobian_t(x)
        return np.hstack([Jt, P]) if rows.size else Jt

    bounded = np.isfinite(lb).any() or np.isfinite(ub).any()
    x0 = np.zeros(len(free))
    max_nfev = max(100, 20 * int(max_iter))
    if bounded:
        x0 = np.clip(x0, lb, ub)
        res = least_squares(fun, x0, jac=lambda x: jac_t(x).T, bounds=(lb, ub), method="trf", x_scale="jac",
                            ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
        x, ok = res.x, res.status > 0
    else:
        x, _, _, _, ier = leastsq(fun, x0, Dfun=jac_t, full_output=True, col_deriv=True,
                                  ftol=1e-10, xtol=1e-10, gtol=1e-10, maxfev=max_nfev)
        ok = ier in (1, 2, 3, 4)
    r = fun(x)[:m_data]
    hist["rmse"].append(float(np.sqrt(np.dot(r, r) / M)))
    hist["time_s"].append(time.perf_counter() - t0)
    return x, hist, len(hist["rmse"]) - 1, "tol" if ok else "max_iter"


def fit_population(problem, method, q, Y, groups, theta0, free, lb, ub, *, pop_size=50, max_iter=50, tol=1e-3,
                   patience=None, seed=None, progress=False, fallback_to_initial=True, method_params=None):
    """A :mod:`robocal.optim` population method on the RMSE, the whole population in one batched FK call.

    With ``fallback_to_initial``, a best point no better than the start is
    replaced by the start (with a :class:`ConvergenceWarning`). Returns as
    :func:`fit_lm` (the history also has ``evals``).
    """
    from ..optim import Problem, minimize

    f = problem.population_loss(theta0, free, q, Y, groups)
    prob = Problem(f, lb, ub, name=f"geometric-{problem.measurement.kind}")
    res = minimize(prob, method, pop_size=pop_size, max_iter=max_iter, tol=tol, patience=patience, seed=seed,
                   progress=progress, **(method_params or {}))
    hist = {"rmse": res.history.best.tolist(), "time_s": res.history.time_s.tolist(),
            "evals": res.history.evals.tolist()}
    x = res.x
    x0 = np.clip(np.zeros(len(free)), lb, ub)
    f0 = float(f(x0[None])[0])
    if fallback_to_initial and not res.fun < f0:
        warnings.warn(
            f"{method} did not improve on the initial (nominal) geometry within its budget "
            f"(training RMSE {res.fun:.4g} mm vs {f0:.4g} mm after {res.n_iter} iterations); the initial "
            "values are kept. Raise max_iter or pop_size, or use method='lm'.",
            ConvergenceWarning,
            stacklevel=5,
        )
        x = x0
        hist["rmse"].append(f0)
        hist["time_s"].append(hist["time_s"][-1] if hist["time_s"] else 0.0)
        hist["evals"].append(hist["evals"][-1] if hist["evals"] else 0)
    return x, hist, res.n_iter, res.stop_reason


@dataclass
class Solution:
    """What :func:`identify` found.

    Attributes
    ----------
    theta : ndarray
        The estimate (every entry; the fixed ones at their starting values).
    decision : Identifiability
        The last identifiability decision (the parameters optimised).
    rounds : list of dict
        One entry per identifiability test: ``at``, ``n_identified``, ``fixed`` (names), ``condition_number``.
    history : dict
        ``rmse`` (mm), ``time_s`` (and ``evals``) over all rounds.
    n_iter : int
    stop_reason : str
    """

    theta: np.ndarray
    decision: Identifiability
    rounds: list = field(default_factory=list)
    history: dict = field(default_factory=dict)
    n_iter: int = 0
    stop_reason: str = ""


def identify(problem, q, Y, groups, theta0, *, method="lm", bounds=None, relinearize=0, prior=None,
             **options) -> Solution:
    """Identify ``problem``'s parameters from the samples, starting at ``theta0``.

    Each round judges identifiability on the samples at the current estimate
    (the scaled Jacobian's rank test), optimises the identifiable parameters
    and, with ``"lm"``, goes on while that set grows or the noise estimate of
    the priors moves (at most ``1 + relinearize`` rounds).

    Parameters
    ----------
    problem : SerialProblem
        Bound to the samples' conditions.
    q, Y, groups
        Samples, measurements (M, k) and session labels.
    theta0 : ndarray
        Starting values (the nominal geometry, the measurement setup fitted).
    method : str
        ``"lm"`` or a population method of :mod:`robocal.optim`.
    bounds : None, "box", pair or dict
        As :meth:`SerialProblem.half_widths`; None with ``"lm"``: no box. The box
        bounds the deviation of the robot's parameters from ``prior``'s mean (the
        nominal geometry); with ``"lm"`` the measurement setup is not boxed, a
        population method searches it around ``theta0``.
    relinearize : int
        ``"lm"``: extra rounds at the estimate.
    prior : (mu, sigma), optional
        ``"lm"``: Gaussian priors, ``sigma`` (len(theta),) mm / rad about ``mu``
        (inf: none): the MAP estimate, the noise level ``s`` of the prior rows
        re-estimated from the data residuals each round (``RSS / (m - p)``).
    options
        ``max_iter`` for LM; the population keywords of :func:`fit_population`.
    """
    n_eq = q.shape[0] * problem.n_values
    names = problem.names
    theta0 = np.asarray(theta0, float)
    mu, sigma = (theta0.copy(), np.full(theta0.size, np.inf)) if prior is None else \
        (np.asarray(prior[0], float), np.asarray(prior[1], float))
    use_prior = method == "lm" and np.isfinite(sigma).any()
    dec = problem.identifiability(problem.jacobian(theta0, q, groups).reshape(n_eq, -1))
    rounds = [{"at": "initial", "n_identified": len(dec.kept), "fixed": [names[i] for i in dec.fixed],
               "condition_number": dec.condition_number}]
    lo_all, hi_all = problem.half_widths(bounds)
    setup = np.zeros(theta0.size, bool)
    setup[problem.setup_indices()] = True
    centre = np.where(setup, theta0, mu)  # the box: geometry about nominal, setup about its fitted start
    if method == "lm" and prior is not None:
        lo_all = np.where(setup, -np.inf, lo_all)
        hi_all = np.where(setup, np.inf, hi_all)
    unbounded = method == "lm" and bounds is None  # a local least-squares method needs no search box
    theta = theta0.copy()
    hist: dict = {}
    n_iter, stop = 0, ""
    r0 = problem.residuals(theta0, q, Y, groups)
    s_noise = float(np.sqrt(np.dot(r0, r0) / max(r0.size, 1)))  # the setup fit's residual: an upper bound
    n_rounds = 1 + (relinearize if method == "lm" else 0)
    for rnd in range(n_rounds):
        free = np.asarray(dec.kept, int)
        if unbounded:
            lb, ub = np.full(free.size, -np.inf), np.full(free.size, np.inf)
        else:
            lb = lo_all[free] - (theta[free] - centre[free])
            ub = hi_all[free] - (theta[free] - centre[free])
        if method == "lm":
            pw = pd = None
            if use_prior and rnd == 0:
                # the noise level from the least-squares fit first: starting the MAP iteration from the setup
                # fit's residual (the nominal geometry's error) over-regularises the first round, and on an
                # ill-conditioned chain LM then stalls short of the optimum
                x0, h0, it0, _ = fit_lm(problem, q, Y, groups, theta, free, lb, ub,
                                        max_iter=options.get("max_iter", 50))
                th_u = theta.copy()
                th_u[free] += x0
                r = problem.residuals(th_u, q, Y, groups)
                dof = r.size - free.size
                s_noise = float(np.sqrt(np.dot(r, r) / dof)) if dof > 0 else s_noise
                n_iter += it0
                for key, v in h0.items():
                    hist.setdefault(key, []).extend(v)
                lb, ub = lb - x0, ub - x0
                theta = th_u
            if use_prior:
                sig = sigma[free]
                pw = np.where(np.isfinite(sig), s_noise / np.where(np.isfinite(sig), sig, 1.0), 0.0)
                pd = theta[free] - mu[free]
            x, h, it, stop = fit_lm(problem, q, Y, groups, theta, free, lb, ub, max_iter=options.get("max_iter", 50),
                                    prior_w=pw, prior_d=pd)
        else:
            x, h, it, stop = fit_population(problem, method, q, Y, groups, theta, free, lb, ub, **options)
        theta = theta.copy()
        theta[free] += x
        n_iter += it
        for key, v in h.items():
            if key == "time_s" and hist.get(key):
                v = [t + hist[key][-1] for t in v]
            hist.setdefault(key, []).extend(v if not hist.get(key) else v[1:])
        if rnd == n_rounds - 1 or method != "lm":
            break
        s_old = s_noise
        if use_prior:
            r = problem.residuals(theta, q, Y, groups)
            dof = r.size - free.size
            s_noise = float(np.sqrt(np.dot(r, r) / dof)) if dof > 0 else s_noise
        # identifiability re-checked at the estimate: parameters redundant at the nominal
        # geometry can become identifiable once the others moved
        dec2 = problem.identifiability(problem.jacobian(theta, q, groups).reshape(n_eq, -1))
        grew = not set(dec2.kept) <= set(dec.kept)
        if not grew and not (use_prior and abs(s_noise - s_old) > 0.05 * s_old):
            break
        if grew:
            rounds.append({"at": f"estimate after round {rnd + 1}", "n_identified": len(dec2.kept),
                           "fixed": [names[i] for i in dec2.fixed], "condition_number": dec2.condition_number})
            dec = dec2
    sol = Solution(theta, dec, rounds, hist, int(n_iter), stop)
    sol.prior_sigma = sigma if use_prior else None
    sol.noise = s_noise if use_prior else None
    return sol
