"""Seed 002 end to end: MRBMO geometric calibration + learned residual compensation on RobotCali.

Stage 1 identifies the IRB 120's DH errors and the draw-wire sensor's fixed point from cable lengths
(:class:`robocal.calibrate.GeometricCalibrator`). Stage 2 learns what geometry cannot explain, the residual cable
length ``L_measured - L_geometric`` as a function of the six joint angles
(:class:`robocal.calibrate.ErrorCompensator`): BP, ResNN and the chain GNN (all 6-30-30-30-1, 500 epochs, as the
seed), the AMPSO-tuned GNN and a Gaussian process. The compensated prediction is ``L_geometric + residual``; every
figure is the RMSE (mm) of measured minus predicted length on held-out samples.

Evaluations, each stated in ``results.json``:

- ``protocol``: seed 002's protocol as written: 10 cases of 200 samples drawn at random from the whole file, each
  split 80/20; MRBMO stops at 50 iterations or an improvement below 1e-3.
- ``random``: the whole dataset, one random 80/20 split.
- ``grouped``: the whole dataset, 5-fold grouped by measurement run, so no run is on both sides (the honest figure
  for a new session).
- ``new_session`` (in the demo; not in the default ``reproduce``): grouped as above, and each held-out run
  re-registered from its first few samples (its cable offset), the rest scored: the figure for a user who
  re-registers a new session before using the calibration (``robocal register``).

Hyperparameter tuning (AMPSO) scores candidates on a validation split carved out of the *training* samples; the test
samples are never seen during tuning or early stopping.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
from threadpoolctl import threadpool_limits

from .. import __version__
from ..numerics import numerics
from ..data import grouped_kfold, load_robotcali, protocol_cases, random_split
from ..errors import ConvergenceWarning, IdentifiabilityWarning, ParameterError
from ..nn import torch_threads
from ..parallel import Task
from ..report import fold_stats, wilcoxon, write_json_atomic
from ..report.experiment_summaries import irb120_summary
from ..report.experiment_tables import irb120_outputs
from ..validation import Interval, Options
from .base import ExperimentConfig, distinct_names, numbers, positive_pair
from .common import log_reused, quiet, run_keyed, start, task_store, texts

#: the splits run as tasks of robocal.parallel (the executor in scope; robocal.experiments.base.Experiment.parallel)
RUNS_TASKS = True

__all__ = ["Irb120Config", "Config", "DEMO_CONFIG", "PAPER", "run", "demo", "evaluate_split"]

#: the seed's figures and our readings of it (texts/irb120_mrbmo_gnn.json: text and numbers, not code)
_TEXTS = texts("irb120_mrbmo_gnn")

#: Seed 002's own figures (mm): Table 6 (non-geometric models) and Table 7 (stages).
PAPER = _TEXTS["PAPER"]

_MODELS = {  # experiment label -> ErrorCompensator keyword arguments
    "bp": {"model": "mlp"},
    "resnn": {"model": "resmlp"},
    "gnn": {"model": "gnn"},
    "ampso_gnn": {"model": "gnn", "tune": "ampso"},
    "gp": {"model": "gp"},
}


#: "new_session": numbers of first samples re-registering each held-out run, geometry alone (a sweep beside
#: ``register_first``)
_FIRST_SWEEP = (3, 5, 10)

#: the evaluations run() knows (see the module docstring); the default runs the first three
_EVALUATIONS = ("protocol", "random", "grouped", "new_session")


def _optimizer_names() -> list[str]:
    from ..optim import names

    return names()


@dataclass(frozen=True)
class Irb120Config(ExperimentConfig):
    """Configuration of the seed 002 experiment (every field lands in results.json).

    Attributes
    ----------
    seed : int
        Seed of the splits, optimisers and networks (split ``i`` of an evaluation uses ``seed + i``).
    n_cases, case_size, test_size : int, int, float
        Protocol: ``n_cases`` cases of ``case_size`` random samples, ``test_size`` of each held out (also the
        held-out share of the random split).
    protocol_geometric, full_geometric : str
        Geometric method of the protocol and of the whole-dataset evaluations (robocal.optim names).
    full_geometric_bounds : (float, float) or None
        Search box of the whole-dataset geometric stage, (mm, deg) around nominal. Unbounded LM reaches a lower
        random-split RMSE with impossible geometry (d4 hundreds of mm off) that extrapolates to new runs at 6-11 mm;
        None runs it unbounded.
    pop_size, max_iter, tol : int, int, float
        Population methods: population, iterations, improvement threshold (mm).
    patience : int
        Successive iterations below ``tol`` before a population method stops; the literal reading (1) stops an
        elitist method after about 3 iterations (see irb120_geometric).
    models : tuple of str
        Residual models, from "bp", "resnn", "gnn", "ampso_gnn", "gp".
    hidden, epochs, lr : tuple of int, int, float
        Networks (seed: 30-30-30, 500 epochs, 1e-3).
    batch_size : int
        Mini-batch size of the networks (the seed does not give one).
    gp_subsample : int
        GP kernel hyperparameters are learned on a seeded subset of this many samples.
    tune_budget : int
        AMPSO candidate trainings of "ampso_gnn".
    tune_tasks : int
        "ampso_gnn": parts each AMPSO generation is split into (1, the default: each search trains its generations
        as one batch inside its own task, the published numbers). With k > 1, on a Dask cluster the parts run as
        tasks of their own (the search's task waits outside its worker's pool), so the longest tasks of the sweep no
        longer bound it; serially they run one after another. The numbers depend on k, never on the executor (a
        split generation changes only summation order).
    n_folds : int
        Folds of the grouped evaluation (by measurement run).
    evaluations : tuple of str
        Which of "protocol", "random", "grouped", "new_session" to run (default the first three).
    register_first : int
        "new_session": samples of each held-out run that re-register it (its cable offset,
        :meth:`GeometricCalibrator.register`); only the rest of the run is scored.
    new_session_bounds : (float, float) or None
        "new_session": search box (mm, deg) of its geometric stage, LM with one cable offset per run.
    new_session_cable_gain : bool
        "new_session": also identify the draw-wire sensor's gain error.
    """

    n_cases: int = 10
    case_size: int = 200
    test_size: float = 0.2
    protocol_geometric: str = "mrbmo"
    full_geometric: str = "lm"
    full_geometric_bounds: tuple[float, float] | None = (5.0, 2.0)
    pop_size: int = 50
    max_iter: int = 50
    tol: float = 1e-3
    patience: int = 10
    models: tuple[str, ...] = ("bp", "resnn", "gnn", "ampso_gnn", "gp")
    hidden: tuple[int, ...] = (30, 30, 30)
    epochs: int = 500
    lr: float = 1e-3
    batch_size: int = 128
    gp_subsample: int = 300
    tune_budget: int = 40
    tune_tasks: int = 1
    n_folds: int = 5
    evaluations: tuple[str, ...] = _EVALUATIONS[:3]
    register_first: int = 5
    new_session_bounds: tuple[float, float] | None = (2.0, 0.5)
    new_session_cable_gain: bool = True

    _param_constraints: ClassVar[dict] = {
        "n_cases": [Interval(int, 1, None)],
        "case_size": [Interval(int, 10, None)],
        "test_size": [Interval(float, 0.0, 1.0, closed="neither")],
        "protocol_geometric": [Options(_optimizer_names)],
        "full_geometric": [Options(_optimizer_names)],
        "full_geometric_bounds": [positive_pair()],
        "pop_size": [Interval(int, 1, None)],
        "max_iter": [Interval(int, 1, None)],
        "tol": [Interval(float, 0.0, None)],
        "patience": [Interval(int, 1, None)],
        "models": [distinct_names(_MODELS, allow_empty=True)],
        "hidden": [numbers("a non-empty tuple of positive integer widths, e.g. (30, 30, 30)", low=1, kind=int)],
        "epochs": [Interval(int, 1, None)],
        "lr": [Interval(float, 0.0, None, closed="neither")],
        "batch_size": [Interval(int, 1, None)],
        "gp_subsample": [Interval(int, 2, None)],
        "tune_budget": [Interval(int, 1, None)],
        "tune_tasks": [Interval(int, 1, None)],
        "n_folds": [Interval(int, 2, None)],
        "evaluations": [distinct_names(_EVALUATIONS)],
        "register_first": [Interval(int, 1, None)],
        "new_session_bounds": [positive_pair("(mm, deg) of positive half-widths, e.g. (2.0, 0.5)")],
    }

    @classmethod
    def quick(cls, seed: int = 0) -> "Irb120Config":
        """Reduced sizes for tests and smoke runs: 2 protocol cases, 2 grouped folds, 20 epochs of batches of
        256, an AMPSO budget of 4 candidate trainings, GP kernel learned on 150 samples (about 30 s on 2
        idle cores)."""
        return cls(seed=seed, n_cases=2, pop_size=20, max_iter=10, models=("bp", "gnn", "ampso_gnn", "gp"),
                   epochs=20, batch_size=256, tune_budget=4, gp_subsample=150, n_folds=2)


#: the module-level name every experiment exposes (robocal.experiments.base)
Config = Irb120Config

#: ``robocal demo``: the full sizes with the chain GNN and a GP as residual models, and the new-session row
DEMO_CONFIG = Irb120Config(models=("gnn", "gp"), evaluations=_EVALUATIONS)


def _compensator(label: str, cfg: Irb120Config, seed: int):
    from ..calibrate import ErrorCompensator

    kw = dict(_MODELS[label])
    if kw["model"] != "gp":
        kw.update(hidden=tuple(cfg.hidden), epochs=cfg.epochs, lr=cfg.lr, batch_size=cfg.batch_size)
    else:
        kw.update(gp_subsample=cfg.gp_subsample)
    if kw.get("tune"):
        kw["tune_budget"] = int(cfg.tune_budget)
        if cfg.tune_tasks > 1:
            from ..parallel import inner_executor

            kw.update(tune_tasks=int(cfg.tune_tasks), tune_executor=inner_executor())
    return ErrorCompensator(seed=seed, **kw)


def _geometric(method: str, cfg: Irb120Config, seed: int, bounds=None):
    from .. import robots
    from ..calibrate import GeometricCalibrator

    return GeometricCalibrator(robots.get("abb_irb120"), measurement="distance", method=method, priors=False,
                               bounds=None if bounds is None else tuple(bounds), pop_size=cfg.pop_size,
                               max_iter=cfg.max_iter, tol=cfg.tol, patience=cfg.patience, seed=seed)


def _geometric_stage(q, L, tr, te, *, geometric: str, cfg: Irb120Config, seed: int, bounds=None) -> dict:
    """Stage 1 on one split: the fit, nominal and geometric held-out errors, training residuals (mm)."""
    with quiet(IdentifiabilityWarning):  # reported once, by the calibrator's fields
        t0 = time.perf_counter()
        geo = _geometric(geometric, cfg, seed, bounds).fit(q[tr], L[tr])
    dt = time.perf_counter() - t0
    before = L[te] - geo.predict_nominal(q[te])
    r_tr = geo.residuals(q[tr], L[tr])
    r_te = geo.residuals(q[te], L[te])
    return {"before": before, "geometric": r_te, "r_tr": r_tr, "time_s": dt,
            "geometric_history": list(geo.history_.get("rmse", [])),
            "identified": {k: float(v) for k, v in geo.errors_.items()}}


def _model_stage(label: str, q, tr, te, r_tr, r_te, *, cfg: Irb120Config, seed: int) -> dict:
    """Stage 2 on one split for one residual model: held-out errors of geometric + learned (mm)."""
    t0 = time.perf_counter()
    comp = _compensator(label, cfg, seed).fit(q[tr], r_tr)
    err = r_te - np.asarray(comp.predict(q[te])).reshape(-1)
    dt = time.perf_counter() - t0
    curve = (getattr(comp, "history_", None) or {}).get("train_loss")
    return {"error": err, "time_s": dt,
            "curve": None if curve is None else [float(v) for v in np.asarray(curve).reshape(-1)],
            "tuned": comp.hyperparameters_ if getattr(comp, "tuning_", None) else None}


def _merge_stages(g: dict, stages: dict) -> dict:
    """:func:`evaluate_split`'s record from the geometric stage and the model stages (label -> record)."""
    out = {"errors": {"before": g["before"], "geometric": g["geometric"]}, "time_s": {"geometric": g["time_s"]},
           "loss_curves": {}, "geometric_history": g["geometric_history"], "identified": g["identified"]}
    for label, m in stages.items():
        out["errors"][label] = m["error"]
        out["time_s"][label] = m["time_s"]
        if m["curve"] is not None:
            out["loss_curves"][label] = m["curve"]
        if m["tuned"] is not None:
            out.setdefault("tuned", {})[label] = m["tuned"]
    return out


def evaluate_split(q, L, tr, te, *, geometric: str, cfg: Irb120Config, models, seed: int, bounds=None) -> dict:
    """Both stages on one train/test split.

    Parameters
    ----------
    q : ndarray, shape (N, 6)
        Joint angles, rad.
    L : ndarray, shape (N,)
        Cable lengths, mm.
    tr, te : ndarray of int
        Train and test indices.

    Returns
    -------
    dict
        ``errors`` (stage/model -> held-out signed errors (mm)), ``time_s`` per stage, the geometric history and
        identified parameters.
    """
    g = _geometric_stage(q, L, tr, te, geometric=geometric, cfg=cfg, seed=seed, bounds=bounds)
    return _merge_stages(g, {label: _model_stage(label, q, tr, te, g["r_tr"], g["geometric"], cfg=cfg, seed=seed)
                             for label in models})


def _mean_over_folds(errs: list[np.ndarray]) -> dict:
    """:func:`robocal.report.fold_stats` of the splits' held-out errors, with ``rmse_per_case`` (the seed's
    name for ``per_fold_rmse``: one RMSE per case or fold, the samples of the Wilcoxon tests)."""
    s = fold_stats(errs)
    return {**s, "rmse_per_case": s["per_fold_rmse"]}


def _splits(kind: str, data, cfg: Irb120Config, seed: int):
    n = len(data)
    if kind == "protocol":
        return protocol_cases(n, n_cases=cfg.n_cases, size=cfg.case_size, test_size=cfg.test_size, seed=seed)
    if kind == "random":
        return [random_split(n, test_size=cfg.test_size, seed=seed)]
    if kind in ("grouped", "new_session"):
        return grouped_kfold(data.run, n_splits=cfg.n_folds, seed=seed)
    raise ParameterError(f"evaluation {kind!r} is not known; choose from {', '.join(_EVALUATIONS)}.")


_SPLIT_DESC = _TEXTS["SPLIT_DESC"]


def evaluate_new_session(q, L, run, tr, te, *, cfg: Irb120Config, models, seed: int) -> dict:
    """Both stages on one grouped split under the "new session" protocol.

    The geometric stage is LM with one cable offset per training run (and the sensor gain when
    ``cfg.new_session_cable_gain``) inside ``cfg.new_session_bounds``; the residual models learn the training
    residuals (offsets removed). Each held-out run is re-registered from its first ``cfg.register_first`` samples
    (:func:`robocal.calibrate.new_session_residuals`: its offset, for the geometric model alone and for geometric +
    learned) and only the rest of it is scored. Returns the same record as :func:`evaluate_split`.
    """
    from ..calibrate import new_session_residuals

    out = {"errors": {}, "time_s": {}, "loss_curves": {}}
    with quiet(IdentifiabilityWarning):
        t0 = time.perf_counter()
        b = cfg.new_session_bounds
        geo = _geometric(cfg.full_geometric, cfg, seed, b).set_params(
            session_offsets=True, cable_gain=cfg.new_session_cable_gain).fit(q[tr], L[tr], groups=run[tr])
    out["time_s"]["geometric"] = time.perf_counter() - t0
    k = int(cfg.register_first)
    r_te, _, before = new_session_residuals(geo, q[te], L[te], run[te], first=k, reference=True)
    out["errors"]["before"] = before
    out["errors"]["geometric"] = r_te
    out["geometric_history"] = list(geo.history_.get("rmse", []))
    out["identified"] = {kk: float(v) for kk, v in geo.errors_.items()}
    # geometry alone re-registered from other numbers of first samples (the same fit; registration is cheap)
    out["geometric_by_first"] = {kf: new_session_residuals(geo, q[te], L[te], run[te], first=kf)[0]
                                 for kf in _FIRST_SWEEP}
    r_tr = geo.residuals(q[tr], L[tr], run[tr])
    for label in models:
        t0 = time.perf_counter()
        comp = _compensator(label, cfg, seed).fit(q[tr], r_tr)
        extra = np.asarray(comp.predict(q[te])).reshape(-1)
        out["errors"][label] = new_session_residuals(geo, q[te], L[te], run[te], first=k, extra=extra)[0]
        out["time_s"][label] = time.perf_counter() - t0
        curve = (getattr(comp, "history_", None) or {}).get("train_loss")
        if curve is not None:
            out["loss_curves"][label] = [float(v) for v in np.asarray(curve).reshape(-1)]
    return out


def _stage_args(kind: str, cfg: Irb120Config):
    """(geometric method, search box) of an evaluation's stage 1."""
    geometric = cfg.protocol_geometric if kind == "protocol" else cfg.full_geometric
    bounds = None if kind == "protocol" else (cfg.new_session_bounds if kind == "new_session"
                                              else cfg.full_geometric_bounds)
    return geometric, bounds


def _run_splits(data, splits: dict, cfg: Irb120Config, seed: int, models, rep, store) -> dict:
    """Every split of every evaluation as tasks (robocal.parallel): stage 1 per split, then one task per split and
    residual model ("new_session" splits: one task each); evaluation -> list of :func:`evaluate_split` records.

    Split ``i`` of an evaluation uses seed ``seed + i`` (both stages), whatever runs it. The reporter advances once
    per split, when its last task is done.
    """
    q, L = data.q, data.L
    geo_tasks, whole = [], []
    for kind, sp in splits.items():
        geometric, bounds = _stage_args(kind, cfg)
        for i, (tr, te) in enumerate(sp):
            if kind == "new_session":
                whole.append(Task(f"{kind}/split={i}", evaluate_new_session, (q, L, data.run, tr, te),
                                  {"cfg": cfg, "models": models, "seed": seed + i}))
            else:
                geo_tasks.append(Task(f"{kind}/split={i}/geometric", _geometric_stage, (q, L, tr, te),
                                      {"geometric": geometric, "cfg": cfg, "seed": seed + i, "bounds": bounds}))
    left = {t.key.rsplit("/", 1)[0]: len(models) for t in geo_tasks}

    def split_done(task, _):
        if task.key in left:  # a whole new-session split
            rep.advance()
            return
        split = task.key.rsplit("/", 1)[0]
        left[split] -= 1
        if left[split] == 0:
            rep.advance()

    def geo_done(task, _):
        split = task.key.rsplit("/", 1)[0]
        if left[split] == 0:  # no residual models: stage 1 ends the split
            rep.advance()

    g_res = dict(zip((t.key.rsplit("/", 1)[0] for t in geo_tasks),
                     run_keyed(geo_tasks, store, geo_done).values()))
    model_tasks = []
    for split, g in g_res.items():
        kind, i = split.split("/split=")
        tr, te = splits[kind][int(i)]
        for label in models:
            model_tasks.append(Task(f"{split}/{label}", _model_stage, (label, q, tr, te, g["r_tr"], g["geometric"]),
                                    {"cfg": cfg, "seed": seed + int(i)}))
    for t in whole:
        left[t.key] = 0
    by_key = run_keyed(model_tasks + whole, store, split_done)
    log_reused(rep, store, len(geo_tasks) + len(model_tasks) + len(whole))
    runs = {}
    for kind, sp in splits.items():
        runs[kind] = [by_key[f"{kind}/split={i}"] if kind == "new_session" else
                      _merge_stages(g_res[f"{kind}/split={i}"], {m: by_key[f"{kind}/split={i}/{m}"] for m in models})
                      for i in range(len(sp))]
    return runs


def _evaluate(kind, splits, cfg, models, runs) -> dict:
    geometric, bounds = _stage_args(kind, cfg)
    stages = ["before", "geometric", *models]
    method = geometric if bounds is None else f"{geometric}, box +-{bounds[0]:g} mm / +-{bounds[1]:g} deg"
    if kind == "new_session":
        method += ", one cable offset per run" + (", sensor gain" if cfg.new_session_cable_gain else "")
    res = {
        "split": _SPLIT_DESC[kind].format(n=cfg.n_cases, size=cfg.case_size, k=cfg.n_folds, f=cfg.register_first),
        "geometric_method": method,
        "n_splits": len(splits),
        "stats": {s: _mean_over_folds([r["errors"][s] for r in runs]) for s in stages},
        "time_s": {s: float(np.mean([r["time_s"][s] for r in runs])) for s in ["geometric", *models]},
        "geometric_history": [r["geometric_history"] for r in runs],
        "identified_first_split": runs[0]["identified"],
        "loss_curves_first_split": runs[0]["loss_curves"],
        "tuned": [r.get("tuned", {}) for r in runs],
    }
    if kind == "new_session":
        res["geometric_by_first"] = {str(kf): _mean_over_folds([r["geometric_by_first"][kf] for r in runs])["rmse"]
                                     for kf in _FIRST_SWEEP}
    best = min(models, key=lambda m: res["stats"][m]["rmse"]) if models else "geometric"
    res["best_model"] = best
    if len(splits) >= 5 and models:
        res["wilcoxon_vs_geometric"] = {
            m: wilcoxon(res["stats"][m]["rmse_per_case"], res["stats"]["geometric"]["rmse_per_case"]) for m in models
        }
    res["_errors"] = [r["errors"] for r in runs]  # per split, for the figures (not written to results.json)
    return res


def run(config: Irb120Config | None = None, out_dir="results/irb120", *, reporter=None) -> dict:
    """Seed 002 end to end (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    Stage 1 of each split, then each (split, residual model), is a task (``RUNS_TASKS``); the reporter counts the
    splits as they finish. The full size takes about 25 minutes on 2 cores.
    """
    cfg, rep, out = start(Irb120Config, config, out_dir, reporter)
    seed = cfg.seed
    data = load_robotcali()
    t0 = time.perf_counter()
    models = tuple(cfg.models)
    R = {}
    splits = {k: _splits(k, data, cfg, seed) for k in cfg.evaluations}
    rep.start(sum(map(len, splits.values())), "seed 002: geometric + learned")
    try:
        # one torch and one BLAS thread: the small networks and GP matrices gain nothing from more, and on a
        # busy shared machine extra threads slow the run several times (the numbers do not change)
        with torch_threads(1), threadpool_limits(limits=1):
            store = task_store(out, "irb120", cfg)
            runs = _run_splits(data, splits, cfg, seed, models, rep, store)
            for kind in cfg.evaluations:
                R[kind] = _evaluate(kind, splits[kind], cfg, models, runs[kind])
    finally:
        rep.stop()
    errs = {k: R[k].pop("_errors") for k in R}
    summary = irb120_summary(R, models)
    results = {
        "experiment": "irb120 (seed 002): MRBMO geometric calibration + learned residual compensation",
        "robocal_version": __version__, "numerics": numerics(),
        "seed": seed,
        "config": cfg.to_dict(),
        "quick": cfg == Irb120Config.quick(seed),
        "data": data.source,
        "evaluations": R,
        "summary": summary,
        "paper": PAPER,
        "interpretation": "GNN: six joint nodes with the joint angle as 1-D feature, chain adjacency D^-1 A, "
                          "sum readout (ALGORITHMS.md); residual = measured minus geometric cable length; "
                          "AMPSO fitness on a validation split of the training samples",
        "time_s": time.perf_counter() - t0,
    }
    irb120_outputs(out, results, R, errs, models)
    write_json_atomic(out / "results.json", results)
    return results


def demo(config: Irb120Config | None = None, out_dir="results/demo", *, reporter=None) -> dict:
    """The newcomer's first run: both stages on the bundled RobotCali data, beside the paper.

    Runs the paper's protocol (MRBMO, then the chain GNN and a GP on the residuals, 10 cases), the whole dataset
    with a random 80/20 split and with grouped 5-fold splits by run (LM in a +-5 mm / +-2 deg box, then the same
    residual models), and writes ``results.json``, tables and PNG figures to ``out_dir``. 1-4 minutes on 2 cores
    (the new-session row included; 42 s on an idle AMD EPYC with native kernels, about 1.2x that with the pinned
    ones, :mod:`robocal.numerics`). Prints nothing: the CLI (``robocal demo``) shows ``demo_rows`` and
    ``demo_notes``.

    Parameters
    ----------
    config : Irb120Config, optional
        Default :data:`DEMO_CONFIG` (the full sizes, models "gnn" and "gp").
    out_dir : str or Path
        Output folder (created).
    reporter : Reporter or callable, optional
        As for :func:`run`.

    Returns
    -------
    dict
        :func:`run`'s results plus ``demo_rows`` (one dict per evaluation and one for the paper: ``split``,
        ``before``, ``geometric``, ``full (+GNN)``, ``full (+GP)``, held-out RMSE in mm as float, None where there
        is no such figure, or a string with a note; ``std/max best``: std and max of the best model, "std/max" in
        mm) and ``demo_notes`` (the lines that explain the table), both also in results.json.
    """
    cfg = DEMO_CONFIG if config is None else config
    with quiet(ConvergenceWarning):  # MRBMO falling back to nominal is in the table
        res = run(cfg, out_dir, reporter=reporter)
    rows = []
    for kind, r in res["evaluations"].items():
        st = r["stats"]
        b = st[r["best_model"]]
        rows.append({"split": kind, "before": st["before"]["rmse"], "geometric": st["geometric"]["rmse"],
                     "full (+GNN)": st["gnn"]["rmse"] if "gnn" in st else None,
                     "full (+GP)": st["gp"]["rmse"] if "gp" in st else None,
                     "std/max best": f"{b['std']:.3f}/{b['max']:.3f}"})
    p = PAPER["table7"]
    rows.append({"split": "paper", "before": p["before"]["rmse"], "geometric": p["geometric"]["rmse"],
                 "full (+GNN)": f"{p['full']['rmse']:.3f} (AMPSO-GNN)", "full (+GP)": None,
                 "std/max best": f"{p['full']['std']:.3f}/{p['full']['max']:.3f}"})
    notes = [f"  {kind}: {r['split']}; geometric stage {r['geometric_method']}"
             for kind, r in res["evaluations"].items()]
    notes.append("  paper: seed 002's protocol, MRBMO + AMPSO-GNN (Tables 6-7)")
    s = res["summary"]
    notes.append(
        "Random splits put samples of the same measurement run on both sides; the grouped split does not. "
        f"Learned stage helps on grouped splits: {'yes' if s.get('learned_helps_grouped') else 'no'} "
        f"({s.get('geometric_grouped_rmse_mm', float('nan')):.3f} -> "
        f"{s.get('full_grouped_rmse_mm', float('nan')):.3f} mm)."
    )
    if "new_session" in res["evaluations"]:
        notes.append(
            f"A new session re-registered from its first {cfg.register_first} samples (robocal register) lands at "
            f"{s['geometric_new_session_rmse_mm']:.3f} mm with geometry alone; with the best learned stage "
            f"({s['full_new_session_best_model']}) {s['full_new_session_rmse_mm']:.3f} mm: "
            + ("a gain of more than 1 %." if s['full_new_session_rmse_mm'] < 0.99 * s['geometric_new_session_rmse_mm']
               else "no material gain (under 1 %).")
            + " Geometry alone re-registered from the first " + " / ".join(
                res["evaluations"]["new_session"]["geometric_by_first"]) + " samples: " + " / ".join(
                f"{v:.3f}" for v in res["evaluations"]["new_session"]["geometric_by_first"].values()) + " mm.")
    res["demo_rows"], res["demo_notes"] = rows, notes
    write_json_atomic(Path(out_dir) / "results.json", res)
    return res
