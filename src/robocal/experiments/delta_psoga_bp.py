"""Seed 000 end to end: Delta robot actuation-angle compensation.

Pipeline (seed 000, sections 3-5):

1. One true robot: the catalog Delta (:func:`robocal.kinematics.delta.default_delta`) plus per-chain errors drawn
   once (R, r, La, Lb and spherical-joint clearance in [0, 0.100] mm, actuation-angle offsets in [0, 0.100] deg).
2. Targets drawn uniformly in the workspace; ideal angles from nominal IK; actual positions from the true robot's
   FK; comprehensive error = Euclidean distance target - actual (plus per-axis errors).
3. Per-point compensation, D = 3 angle corrections per point, fitness = the comprehensive error when the true robot
   is commanded ideal + correction. Standard PSO, improved PSO (each inertia strategy, time-varying learning
   factors) and improved PSO-GA. All points of a run are one batched problem:
   :func:`robocal.calibrate.delta.search_angle_corrections` runs K independent swarms through
   :func:`robocal.optim.minimize_many` (``robocal.optim``'s own ``pso`` / ``ipso`` / ``psoga``, their defaults, one
   seed stream per point).
4. The exact reference: batched Newton on the three angles of every point
   (:func:`robocal.calibrate.delta.exact_angle_corrections`), the physical limit of angle-only compensation.
5. Network stage: PSO-GA corrections for 5000 new points, a 3-h-3 BP network (h from the seed's empirical rule,
   8..13), 4:1 split, trained to the seed's MSE goal or the epoch limit, predictive compensation on held-out points.
6. The seed's Rastrigin comparisons (Figures 4 and 8) with ``robocal.optim``.

Reported positions are *measured*: true FK plus an isotropic repeatability noise (``repeatability_sigma_mm`` per
axis, drawn afresh for every measurement), which is the floor no compensation can beat.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..calibrate.delta import bp_scaled_mse, exact_angle_corrections, predict_bp, search_angle_corrections, train_bp
from ..errors import UnreachableError
from ..kinematics.delta import DeltaErrors, DeltaRobot, default_delta
from ..nn import torch_threads
from ..optim import functions as _testfns
from ..optim import minimize as _minimize
from ..optim.base import Problem
from ..optim.pso import INERTIA_STRATEGIES, ImprovedPSO, inertia_weight
from ..parallel import Task
from ..report import landing_stats, write_json_atomic
from ..report.experiment_summaries import delta_summary
from ..report.experiment_tables import delta_figures, delta_per_point_rows, delta_tables
from ..validation import Interval, Options, Satisfies
from .base import ExperimentConfig, numbers
from .common import header, run_keyed, start, task_store, texts

#: the batched runs are tasks of robocal.parallel (the executor in scope; robocal.experiments.base.Experiment.parallel)
RUNS_TASKS = True

__all__ = ["DeltaExperimentConfig", "Config", "PAPER", "INTERPRETATION", "run"]

#: the seed's figures and our readings of it (texts/delta_psoga_bp.json: text and numbers, not code)
_TEXTS = texts("delta_psoga_bp")

#: Seed 000's own figures (mm and %), shown beside ours.
PAPER = _TEXTS["PAPER"]

INTERPRETATION = _TEXTS["INTERPRETATION"]


_POS = [Interval(int, 1, None)]


def _range(v) -> bool:
    return (isinstance(v, tuple) and len(v) == 2 and all(Interval(float, 0, None).is_satisfied_by(x) for x in v)
            and v[0] <= v[1])


@dataclass(frozen=True)
class DeltaExperimentConfig(ExperimentConfig):
    """Configuration of the seed 000 experiment (mm, degrees at the border).

    Attributes
    ----------
    seed : int
        Master seed; every random stream is derived from it.
    n_points : int
        Points of the per-point compensation study (seed: 40).
    n_network_points : int
        Points optimised with PSO-GA for the network stage (seed: 5000).
    pop_size, max_iter : int
        Swarm size and iterations of every per-point optimisation.
    correction_bound_deg : float
        Search box for each angle correction, +- this many degrees.
    length_error_mm, angle_error_deg, clearance_mm : (lo, hi)
        Error ranges of the true robot (seed: [0, 0.100]).
    repeatability_sigma_mm : float
        Repeatability noise, standard deviation per axis (mm).
    ipso_strategies : tuple of str
        Inertia strategies compared (``robocal.optim.pso.INERTIA_STRATEGIES``).
    ipso_strategy : str or None
        The one called "improved PSO" in the headline (default: robocal.optim's ``ipso`` default, ``"convex"``);
        None means that default too.
    budget_sweep_iters : tuple of int
        Small iteration budgets at which pso / ipso / psoga are also compared on the same points (at full budget all
        reach the noise floor).
    hidden_candidates : tuple of int
        Hidden widths allowed by the seed's rule (8..13); chosen by validation MSE inside the training set.
    mse_goal : float
        Training goal on [-1, 1]-scaled outputs (seed: 0.0025).
    max_epochs : int
        Epoch (L-BFGS iteration) limit.
    test_size : float
        Held-out fraction (seed: 4:1 -> 0.2).
    n_table_points : int
        Held-out points listed in the Table 7 analogue (seed: 40).
    network_input : {"actual", "target"}
        What the network sees (see ``INTERPRETATION``).
    rastrigin_dims : tuple of int
        Rastrigin dimensions (the seed's was lost; 2 and 10 are run).
    rastrigin_runs, rastrigin_iter, rastrigin_pop : int
        Rastrigin comparison (Figures 4 and 8): median over runs.
    """

    n_points: int = 40
    n_network_points: int = 5000
    pop_size: int = 30
    max_iter: int = 100
    correction_bound_deg: float = 0.5
    length_error_mm: tuple[float, float] = (0.0, 0.1)
    angle_error_deg: tuple[float, float] = (0.0, 0.1)
    clearance_mm: tuple[float, float] = (0.0, 0.1)
    repeatability_sigma_mm: float = 0.01
    ipso_strategies: tuple[str, ...] = ("linear", "concave", "convex", "exponential", "natural_exp")
    ipso_strategy: str | None = ImprovedPSO.defaults["strategy"]
    budget_sweep_iters: tuple[int, ...] = (3, 5, 10, 20, 40)
    hidden_candidates: tuple[int, ...] = (8, 9, 10, 11, 12, 13)
    mse_goal: float = 0.0025
    max_epochs: int = 2000
    test_size: float = 0.2
    n_table_points: int = 40
    network_input: str = "actual"
    rastrigin_dims: tuple[int, ...] = (2, 10)
    rastrigin_runs: int = 10
    rastrigin_iter: int = 100
    rastrigin_pop: int = 30

    _param_constraints = {
        "n_points": _POS, "n_network_points": _POS, "max_iter": _POS, "max_epochs": _POS, "n_table_points": _POS,
        "rastrigin_runs": _POS, "rastrigin_iter": _POS, "rastrigin_pop": _POS,
        "pop_size": [Interval(int, 4, None)],  # PSO-GA pairs particles
        "correction_bound_deg": [Interval(float, 0, None, closed="neither")],
        "length_error_mm": [Satisfies(_range, "a (lo, hi) pair with 0 <= lo <= hi")],
        "angle_error_deg": [Satisfies(_range, "a (lo, hi) pair with 0 <= lo <= hi")],
        "clearance_mm": [Satisfies(_range, "a (lo, hi) pair with 0 <= lo <= hi")],
        "repeatability_sigma_mm": [Interval(float, 0, None)],
        "ipso_strategies": [Satisfies(lambda v: isinstance(v, tuple) and len(v) > 0
                                      and all(x in INERTIA_STRATEGIES for x in v),
                                      f"a non-empty tuple of inertia strategies from {INERTIA_STRATEGIES}")],
        "ipso_strategy": [Options(INERTIA_STRATEGIES)],
        "budget_sweep_iters": [numbers("a non-empty tuple of positive iteration counts", low=1, kind=int)],
        "hidden_candidates": [numbers("a non-empty tuple of positive hidden widths", low=1, kind=int)],
        "mse_goal": [Interval(float, 0, None)],
        "test_size": [Interval(float, 0, 1, closed="neither")],
        "network_input": [Options(["actual", "target"])],
        "rastrigin_dims": [numbers("a non-empty tuple of positive dimensions", low=1, kind=int)],
    }

    def check(self) -> None:
        if self.n_network_points * self.test_size < 2 or self.n_network_points * (1 - self.test_size) < 10:
            self._fail(f"n_network_points={self.n_network_points} with test_size={self.test_size} is too small to "
                       "split into >= 2 test and >= 10 training points; raise n_network_points.")

    @classmethod
    def quick(cls, seed: int = 0) -> "DeltaExperimentConfig":
        """Reduced sizes for tests (a few seconds)."""
        return cls(seed=seed, n_network_points=400, max_iter=40, hidden_candidates=(10,), max_epochs=300,
                   rastrigin_runs=2, rastrigin_iter=30)


#: the experiment contract's name for the configuration class
Config = DeltaExperimentConfig


# ----------------------------------------------------------------------------- tasks (plain arrays in, numbers out)
def _swarm_task(robot, errors, theta, targets, method, bound_deg, pop_size, max_iter, seed, params) -> dict:
    """Per-point corrections with robocal.calibrate.delta.search_angle_corrections (one batched run; a task)."""
    r = search_angle_corrections(robot, errors, theta, targets, method=method, bound_deg=bound_deg,
                                 pop_size=pop_size, max_iter=max_iter, seed=seed, **params)
    return {"x": r["x"], "f": r["f"], "status": r["status"], "time_s": r["time_s"], "n_evals": r["n_evals"],
            "history": r["result"].best_history()}


def _swarm(robot, errors, theta, targets, method, cfg, seed_rng, params, key) -> Task:
    """The task of one batched per-point run; its seed is drawn here, in the experiment's order of draws."""
    params = dict(params)
    max_iter = cfg.max_iter if "max_iter" not in params else params.pop("max_iter")
    return Task(key, _swarm_task, (robot, errors, theta, targets, method, cfg.correction_bound_deg, cfg.pop_size,
                                   max_iter, int(seed_rng.integers(2**31)), params))


def _hidden_task(X_fit, Y_fit, X_val, Y_val, hidden, mse_goal, max_epochs, seed) -> float:
    """Validation MSE (scaled outputs) of a 3-h-3 BP network trained on the fitting part (a task)."""
    net = train_bp(X_fit, Y_fit, hidden=hidden, mse_goal=mse_goal, max_epochs=max_epochs, seed=seed)
    return bp_scaled_mse(net, X_val, Y_val)


def _rastrigin_task(dim, method, pop_size, max_iter, seeds) -> dict:
    """Best-so-far curves and final values of ``len(seeds)`` runs of ``method`` on Rastrigin in ``dim`` D (a task)."""
    prob = Problem(_testfns.rastrigin, [-5.12] * dim, [5.12] * dim, name=f"rastrigin{dim}")
    t0 = time.perf_counter()
    curves, finals = [], []
    for sd in seeds:
        res = _minimize(prob, method, pop_size=pop_size, max_iter=max_iter, seed=int(sd))
        curves.append(np.asarray(res.history.best))
        finals.append(float(res.fun))
    return {"curves": curves, "finals": finals, "time_s": time.perf_counter() - t0}


def _tasks(robot, errors, cfg, ipso, forty, network, opt_seeds, rng_net, rng_ras) -> tuple[list, dict]:
    """Every batched run of the experiment as keyed tasks, their seeds drawn in one fixed order; and the forty-point
    runs (key -> (robocal.optim name, parameters))."""
    runs = {"pso": ("pso", {}), **{f"ipso_{s}": ("ipso", {"strategy": s}) for s in cfg.ipso_strategies},
            "psoga": ("psoga", {"strategy": ipso})}
    tasks = [_swarm(robot, errors, forty[1], forty[0], meth, cfg, opt_seeds, prm, f"forty/{key}")
             for key, (meth, prm) in runs.items()]
    for meth in ("pso", "ipso", "psoga"):
        prm = {} if meth == "pso" else {"strategy": ipso}
        tasks += [_swarm(robot, errors, forty[1], forty[0], meth, cfg, opt_seeds, {**prm, "max_iter": T},
                         f"sweep/{meth}/T={T}") for T in cfg.budget_sweep_iters]
    tasks.append(_swarm(robot, errors, network[1], network[0], "psoga", cfg, rng_net, {"strategy": ipso},
                        "network/psoga"))
    tasks += [Task(f"rastrigin/d={dim}/{meth}", _rastrigin_task,
                   (int(dim), meth, cfg.rastrigin_pop, cfg.rastrigin_iter,
                    [int(rng_ras.integers(2**31)) for _ in range(cfg.rastrigin_runs)]))
              for dim in cfg.rastrigin_dims for meth in ("pso", "ipso", "psoga")]
    return tasks, runs


# ----------------------------------------------------------------------------- measurement
def _measure(robot, errors, theta_cmd, targets, sigma, rng, noise=None) -> tuple[np.ndarray, np.ndarray]:
    """Measured error (true FK + repeatability noise - target) and noise-free model error, (K, 3) each (mm).

    ``noise`` (K, 3), when given, is used instead of a fresh draw (common random numbers, so that methods compared
    on the same points see the same noise).
    """
    P, ok = robot.fk_reachable(theta_cmd, errors)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise UnreachableError(f"commanded angles of point(s) {bad[:8].tolist()} cannot be assembled by the true "
                               "robot.")
    if noise is None:
        noise = rng.normal(0.0, sigma, P.shape) if sigma > 0 else np.zeros_like(P)
    return P + noise - targets, P - targets


def _scenario(robot: DeltaRobot, errors: DeltaErrors, n: int, rng, sigma: float):
    """Targets drawn in the workspace, ideal angles from nominal IK, measured errors of the uncompensated robot."""
    targets = robot.workspace.sample(n, seed=rng)
    theta = robot.ik(targets)  # all workspace targets are reachable (checked); raises with names otherwise
    before, _ = _measure(robot, errors, theta, targets, sigma, rng)
    return targets, theta, before


def _compared(before, after, true_err) -> dict:
    """Landing statistics before and after a compensation of the same points (robocal.report.landing_stats)."""
    return {"before": landing_stats(before), "after": landing_stats(after, before=before, true_err=true_err)}


# ----------------------------------------------------------------------------- the experiment
@torch_threads(1)
def run(config: Config | None = None, out_dir="results/delta", *, reporter=None) -> dict:
    """Seed 000 end to end (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    The batched swarm runs, the hidden-width candidates and the Rastrigin runs are tasks (``RUNS_TASKS``) whose
    seeds are drawn here in one fixed order. Every error record in the results is
    :func:`robocal.report.landing_stats`: ``before`` of the uncompensated points, and ``after`` with
    ``reduction_pct``, ``points_made_worse`` and ``true`` (the noise-free errors).
    """
    t_start = time.perf_counter()
    cfg, rep, out = start(Config, config, out_dir, reporter)

    def say(msg: str) -> None:
        rep.log(f"[delta {time.perf_counter() - t_start:6.1f}s] {msg}")

    # 1. one true robot: the catalog Delta with per-chain errors drawn once
    s_err, s_pts, s_opt, s_net, s_nn, s_ras = np.random.SeedSequence(cfg.seed).spawn(6)
    robot = default_delta()
    errors = DeltaErrors.random(np.random.default_rng(s_err), length_range=cfg.length_error_mm,
                                angle_range_deg=cfg.angle_error_deg, clearance_range=cfg.clearance_mm)
    sigma, ipso = cfg.repeatability_sigma_mm, cfg.ipso_strategy or ImprovedPSO.defaults["strategy"]
    # 2. targets, ideal angles from nominal IK, measured comprehensive errors (one shared "after" noise draw)
    rng_pts, rng_net = np.random.default_rng(s_pts), np.random.default_rng(s_net)
    targets, theta, before = forty = _scenario(robot, errors, cfg.n_points, rng_pts, sigma)
    noise_after = rng_pts.normal(0.0, sigma, targets.shape)
    network_pts = _scenario(robot, errors, cfg.n_network_points, rng_net, sigma)
    # 3. PSO, IPSO and PSO-GA per point (and at small budgets), with PSO-GA on step 5's points and step 6's
    # Rastrigin runs: one batch of tasks
    tasks, runs = _tasks(robot, errors, cfg, ipso, forty, network_pts, np.random.default_rng(s_opt), rng_net,
                         np.random.default_rng(s_ras))
    store = task_store(out, "delta", cfg)
    done = run_keyed(tasks, store)

    def measured(x):  # compensated by x (K, 3), with the shared noise
        return _measure(robot, errors, theta + x, targets, sigma, rng_pts, noise_after)

    methods, point_results = _forty_points(done, runs, before, measured, say)
    ipso_key = f"ipso_{ipso}"
    # 4. the exact reference (batched Newton): the physical limit of angle-only compensation
    methods["exact"], after_ex = _exact(robot, errors, theta, targets, before, measured, cfg)
    sweep = _budget_sweep(done, cfg, before, measured)
    timings = {"forty_points_s": float(sum(v["time_s"] for k, v in done.items() if k.startswith(("forty/", "sweep/"))))}
    say(f"exact: {methods['exact']['after']['reduction_pct']['mean']:.2f} %")
    # 5. the BP network on PSO-GA corrections of new points, predictive compensation on held-out points
    network, net_fig = _network_stage(robot, errors, cfg, done["network/psoga"], network_pts, rng_net, s_nn, store,
                                      timings, say)
    ras = _rastrigin(done, cfg)  # 6. the seed's Rastrigin comparisons (Figures 4 and 8)
    timings["rastrigin_s"] = float(sum(v["time_s"] for k, v in done.items() if k.startswith("rastrigin/")))

    results = {
        **header(cfg, "delta_psoga_bp", seed_paper="000"), "interpretation": INTERPRETATION,
        "robot": robot.to_dict(), "true_errors": errors.to_dict(),
        "summary": delta_summary(methods, network, ipso_key, ipso, sigma, time.perf_counter() - t_start),
        "paper": PAPER, "forty_points": methods,
        "budget_sweep": {"pop_size": cfg.pop_size, "by_method": sweep},
        "forty_points_table": {k: delta_per_point_rows(targets, before, np.rad2deg(point_results[k][0]["x"]),
                                                  point_results[k][1], point_results[k][0]["status"])
                               for k in (ipso_key, "psoga")},
        "network": network, "rastrigin": {"dims": list(cfg.rastrigin_dims), "runs": cfg.rastrigin_runs,
                                           "iterations": cfg.rastrigin_iter, "pop_size": cfg.rastrigin_pop,
                                           "by_dim": ras},
        "timings_s": timings,
    }
    delta_tables(out, results, ipso_key)
    p, tau = ImprovedPSO.defaults, np.linspace(0, 1, 101)
    inertia = {s: (tau, [inertia_weight(s, t, p["w_max"], p["w_min"], p["c"]) for t in tau])
               for s in cfg.ipso_strategies}
    delta_figures(out, dataclasses.asdict(cfg), results, inertia, point_results, ipso_key, before, after_ex, **net_fig)
    results["summary"]["time_s"] = time_s = time.perf_counter() - t_start  # includes tables and figures
    write_json_atomic(out / "results.json", results)
    say(f"done in {time_s:.1f}s -> {out / 'results.json'}")
    return results


# ----------------------------------------------------------------------------- the stages' records
def _forty_points(done, runs, before, measured, say) -> tuple[dict, dict]:
    """Each forty-point run's record (landing statistics, model error, time) and (run result, measured errors)."""
    methods, point_results = {}, {}
    for key, (meth, prm) in runs.items():
        r = done[f"forty/{key}"]
        after, after_m = measured(r["x"])
        methods[key] = {**_compared(before, after, after_m),
                        "n_no_valid_correction": int(np.sum(r["status"] != "ok")),
                        "method": meth, "params": prm, "model_error_after_mean_mm": float(r["f"].mean()),
                        "model_error_after_max_mm": float(r["f"].max()), "time_s": r["time_s"],
                        "n_evals_per_point": r["n_evals"]}
        point_results[key] = (r, after)
        say(f"{key}: {methods[key]['after']['reduction_pct']['mean']:.2f} % in {r['time_s']:.2f}s")
    return methods, point_results


def _exact(robot, errors, theta, targets, before, measured, cfg) -> tuple[dict, np.ndarray]:
    """The exact angle corrections' record, with the closed-form cross-check (the true robot's IK)."""
    ex = exact_angle_corrections(robot, errors, theta, targets)
    after_ex, after_ex_m = measured(ex["x"])
    b = np.deg2rad(cfg.correction_bound_deg)
    th_cf, _ = robot.ik_reachable(targets, errors)
    return {**_compared(before, after_ex, after_ex_m),
            "method": "newton", "model_residual_max_mm": float(ex["residual_mm"].max()),
            "n_converged": int(ex["converged"].sum()), "n_within_limits": int(ex["within_limits"].sum()),
            "n_outside_search_box": int(np.sum(np.any(np.abs(ex["x"]) > b, axis=1))),
            "closed_form_ik_max_diff_deg": float(np.rad2deg(np.nanmax(np.abs(th_cf - (theta + ex["x"])))))}, after_ex


def _budget_sweep(done, cfg, before, measured) -> dict:
    """pso / ipso / psoga after few iterations on the same points: method -> T -> reduction and model error."""
    sweep = {}
    for meth in ("pso", "ipso", "psoga"):
        sweep[meth] = {}
        for T in cfg.budget_sweep_iters:
            after, after_m = measured(done[f"sweep/{meth}/T={T}"]["x"])
            c = landing_stats(after, before=before, true_err=after_m)
            sweep[meth][str(T)] = {"mean_reduction_pct": c["reduction_pct"]["mean"],
                                   "model_after_mean_mm": c["true"]["mean"], "model_after_max_mm": c["true"]["max"],
                                   "points_made_worse": c["points_made_worse"]}
    return sweep


def _network_stage(robot, errors, cfg, rn, network_pts, rng_net, s_nn, store, timings, say) -> tuple[dict, dict]:
    """The PSO-GA-BP stage: a 3-h-3 BP network from measured positions to PSO-GA corrections (4:1 split, h chosen
    by validation MSE inside the training set), then predictive compensation of the held-out points.

    Returns the stage's record and the arrays of its figures (the Table 7 points, the training curve).
    """
    t_net = time.perf_counter()
    nt, nth, nbefore = network_pts
    sigma, b = cfg.repeatability_sigma_mm, np.deg2rad(cfg.correction_bound_deg)
    timings["network_psoga_s"] = rn["time_s"]
    say(f"PSO-GA on {cfg.n_network_points} points: {rn['time_s']:.1f}s, model error mean {rn['f'].mean():.4f} mm")
    Xin = nt + nbefore if cfg.network_input == "actual" else nt  # measured actual positions, uncompensated
    Ydeg = np.rad2deg(rn["x"])
    perm = rng_net.permutation(cfg.n_network_points)
    n_test = int(round(cfg.test_size * cfg.n_network_points))
    te, tr = np.sort(perm[:n_test]), np.sort(perm[n_test:])
    nn_seed = int(np.random.default_rng(s_nn).integers(2**31))
    t_tr = time.perf_counter()
    hid_scores = {}
    if len(cfg.hidden_candidates) > 1:  # the seed's rule 8..13, chosen by validation MSE inside the training set
        vperm = rng_net.permutation(tr)
        nv = max(1, len(tr) // 5)
        va, fi = vperm[:nv], vperm[nv:]
        h_tasks = [Task(f"network/hidden={int(h)}", _hidden_task, (Xin[fi], Ydeg[fi], Xin[va], Ydeg[va], int(h),
                                                                   cfg.mse_goal, cfg.max_epochs, nn_seed))
                   for h in cfg.hidden_candidates]
        hid_scores = {int(h): v for h, v in zip(cfg.hidden_candidates, run_keyed(h_tasks, store).values())}
        hidden = min(hid_scores, key=hid_scores.get)
    else:
        hidden = int(cfg.hidden_candidates[0])
    net = train_bp(Xin[tr], Ydeg[tr], hidden=hidden, mse_goal=cfg.mse_goal, max_epochs=cfg.max_epochs, seed=nn_seed)
    timings["network_training_s"] = time.perf_counter() - t_tr
    curve = np.asarray(net.history["lbfgs_loss"] or [net.history["train_loss"][-1]])
    epochs, goal = int(curve.size), net.history["stop_reason"] == "goal"
    say(f"BP 3-{hidden}-3: {epochs} epochs, goal reached {goal}, {net.history['time_s']:.1f}s")
    # predicted corrections that leave the search box or the joint limits are reported, then clipped to the box
    pred = np.deg2rad(predict_bp(net, Xin[te]))
    cmd = nth[te] + np.clip(pred, -b, b)
    out_lim = ~np.all((cmd >= robot.limits[:, 0]) & (cmd <= robot.limits[:, 1]), axis=1)
    noise_te = rng_net.normal(0.0, sigma, (n_test, 3))
    after_bp, after_bp_m = _measure(robot, errors, cmd, nt[te], sigma, rng_net, noise_te)
    after_opt, after_opt_m = _measure(robot, errors, nth[te] + rn["x"][te], nt[te], sigma, rng_net, noise_te)
    k = min(cfg.n_table_points, n_test)
    b_all = nbefore[te]
    network = {
        "n_points": cfg.n_network_points, "n_train": int(len(tr)), "n_test": int(n_test), "hidden": hidden,
        "hidden_validation_mse": hid_scores, "epochs": epochs, "reached_goal": bool(goal),
        "final_train_mse_scaled": float(curve[-1]), "test_mse_scaled": bp_scaled_mse(net, Xin[te], Ydeg[te]),
        "impl": "robocal.nn.MLP + robocal.nn.train (L-BFGS, minmax scaling, MSE goal)",
        "train_time_s": net.history["time_s"],
        "psoga_model_error_mean_mm": float(rn["f"].mean()), "psoga_model_error_max_mm": float(rn["f"].max()),
        "held_out": {"bp_predicted": _compared(b_all, after_bp, after_bp_m),
                     "psoga_optimised": _compared(b_all, after_opt, after_opt_m)},
        "table7_points": {"bp_predicted": _compared(b_all[:k], after_bp[:k], after_bp_m[:k]),
                          "psoga_optimised": _compared(b_all[:k], after_opt[:k], after_opt_m[:k])},
        "n_pred_outside_search_box": int(np.any(np.abs(pred) > b, axis=1).sum()),
        "n_pred_outside_limits": int(out_lim.sum()), "n_no_valid_correction": int(np.sum(rn["status"] != "ok")),
    }
    timings["network_stage_s"] = time.perf_counter() - t_net + rn["time_s"]
    return network, {"b40": b_all[:k], "o40": after_opt[:k], "p40": after_bp[:k], "curve": curve}


def _rastrigin(done, cfg) -> dict:
    """Figures 4 and 8: per dimension and method, the median best-so-far curve and the final values."""
    ras = {}
    for dim in cfg.rastrigin_dims:
        ras[str(dim)] = {}
        for meth in ("pso", "ipso", "psoga"):
            curves, finals = done[f"rastrigin/d={dim}/{meth}"]["curves"], done[f"rastrigin/d={dim}/{meth}"]["finals"]
            L = min(len(c) for c in curves)
            ras[str(dim)][meth] = {"median_curve": np.median([c[:L] for c in curves], axis=0),
                                   "final_median": float(np.median(finals)), "final_mean": float(np.mean(finals)),
                                   "finals": finals}
    return ras


