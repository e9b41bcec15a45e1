"""Seed 002, stage 1: geometric calibration of the ABB IRB 120 on RobotCali (Tables 3-5, Figure 7).

What runs (``robocal reproduce irb120-geometric``):

1. **Paper protocol** (seed 002, section 5.1): ``n_cases`` = 10 cases of 200 samples drawn at random from the whole
   file, each split 80/20; every method identifies the 24 DH errors and the draw-wire fixed point ``Pd`` on the 160
   training samples and is scored on the 40 held-out ones. Methods: PSO, GA, ACO (ACO_R), RBMO, MRBMO (population
   50, at most 50 iterations, stop when the best RMSE improves by less than 1e-3 mm) and LM. Table 4 (RMSE, std,
   max, time, mean over the cases), Table 5 (Wilcoxon signed-rank MRBMO vs each), Table 3 (identified parameters),
   Figure 7 (training RMSE per iteration).
2. **Whole dataset, random 80/20** (one split, seeded), every method; LM also with one length offset per measurement
   run (``session_offsets``), and LM over several split seeds.
3. **Whole dataset, grouped 5-fold by run** (no run on both sides), every method.

Reading of the stopping rule (stated in ``results.json``): seed 002 stops "when the improvement of the objective
between two successive iterations falls below 1e-3". Taken literally (patience 1) an elitist population method stops
at its first iteration without a new best, typically after 3 iterations, which contradicts the paper's 50-iteration
curves (Figure 7). The main tables use patience 10 (ten successive iterations below 1e-3 mm); the literal reading is
reported beside them (full mode).

Honesty notes: the paper reports 2.240 mm before and 0.428 mm after MRBMO. Our numbers are whatever the code reaches
and sit beside the paper's in the tables and in ``results.json``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import __version__
from ..calibrate import GeometricCalibrator
from ..data import grouped_kfold, load_robotcali, protocol_cases, random_split
from ..errors import IdentifiabilityWarning
from ..kinematics.layout import serial_layout
from ..numerics import numerics
from ..parallel import Task
from ..report import landing_stats, signed_rank_sums, wilcoxon, write_json_atomic, write_text_atomic
from ..report.experiment_summaries import irb120_geometric_summary, irb120_geometric_table3
from ..report.experiment_tables import (irb120_geometric_figures, irb120_geometric_markdown, irb120_geometric_tables,
                                        pad_curve)
from ..robots import get as get_robot
from ..validation import Interval, Options, Satisfies
from .base import ExperimentConfig, distinct_names
from .common import log_reused, quiet, run_keyed, start, task_store, texts

#: the fits run as tasks of robocal.parallel (the executor in scope; robocal.experiments.base.Experiment.parallel)
RUNS_TASKS = True

__all__ = ["run", "PAPER", "METHODS", "SPLIT_METHODS", "Irb120GeometricConfig", "Config", "REFERENCE_LM_RANDOM_MM"]

#: the seed's figures and our readings of it (texts/irb120_geometric.json: text and numbers, not code)
_TEXTS = texts("irb120_geometric")

#: the protocol's methods (seed 002, Table 4): five population methods and LM
METHODS = ("pso", "ga", "acor", "rbmo", "mrbmo", "lm")
#: what the whole-dataset evaluations may run: METHODS and two LM variants (see ``_fit``)
SPLIT_METHODS = METHODS + ("lm_box", "lm_relin")
_LABEL = {"pso": "PSO", "ga": "GA", "acor": "ACO", "rbmo": "RBMO", "mrbmo": "MRBMO", "lm": "LM",
          "lm_box": "LM in the search box", "lm_relin": "LM re-linearised (frees near-redundant params)"}

#: seed 002, Table 4 (mm, s) and Table 5
PAPER = _TEXTS["PAPER"]


@dataclass(frozen=True)
class Irb120GeometricConfig(ExperimentConfig):
    """Configuration of seed 002 stage 1 on RobotCali (mm, s).

    Attributes
    ----------
    seed : int
        Seed of the protocol cases, the grouped folds and every optimiser (case ``c`` / fold ``k`` uses
        ``1000 seed + c`` / ``1000 seed + k``).
    methods : tuple of str
        Protocol methods (from :data:`METHODS`; "mrbmo" and "lm" are required: the Wilcoxon tests compare MRBMO with
        each, the summary quotes LM).
    measurement : {"distance"}
        RobotCali's measurement (draw-wire cable lengths).
    identify : {"dh", "dh+tool", "dh+base", "all"}
        Parameters identified (:class:`robocal.calibrate.GeometricCalibrator`); Table 3 lists the DH rows.
    n_cases, case_size, test_size : int, int, float
        Protocol: ``n_cases`` cases of ``case_size`` random samples, ``test_size`` of each held out.
    pop_size, max_iter, tol, patience : int, int, float, int
        Population methods: population, iterations, and stop after ``patience`` successive iterations that improve
        the best training RMSE by less than ``tol`` mm.
    literal_patience : int
        The stopping rule read literally (reported beside the main tables when ``run_literal``).
    run_literal : bool
        Also run the protocol with ``literal_patience``.
    lm_max_iter : int
        Levenberg-Marquardt iterations.
    random_split_seeds : tuple of int or None
        Seeds of the whole-dataset random 80/20 splits over which LM's spread is reported; the first is the main
        random split. None: ``seed, seed + 1, ..., seed + 9``.
    grouped_splits : int
        Folds of the grouped k-fold by measurement run.
    grouped_methods, random_methods : tuple of str
        Methods of the grouped and random whole-dataset evaluations (from :data:`SPLIT_METHODS`; "lm" and "mrbmo"
        are required). "lm_box" in ``random_methods`` adds its run-offset row, "lm_relin" its spread over the split
        seeds.
    """

    methods: tuple[str, ...] = METHODS
    measurement: str = "distance"
    identify: str = "dh"
    n_cases: int = 10
    case_size: int = 200
    test_size: float = 0.2
    pop_size: int = 50
    max_iter: int = 50
    tol: float = 1e-3
    patience: int = 10
    literal_patience: int = 1
    run_literal: bool = True
    lm_max_iter: int = 50
    random_split_seeds: tuple[int, ...] | None = None
    grouped_splits: int = 5
    grouped_methods: tuple[str, ...] = SPLIT_METHODS
    random_methods: tuple[str, ...] = SPLIT_METHODS

    _param_constraints: ClassVar[dict] = {
        "methods": [distinct_names(METHODS)],
        "measurement": [Options(("distance",))],
        "identify": [Options(("dh", "dh+tool", "dh+base", "all"))],
        "n_cases": [Interval(int, 1, None)],
        "case_size": [Interval(int, 10, None)],
        "test_size": [Interval(float, 0.0, 1.0, closed="neither")],
        "pop_size": [Interval(int, 1, None)],
        "max_iter": [Interval(int, 1, None)],
        "tol": [Interval(float, 0.0, None)],
        "patience": [Interval(int, 1, None)],
        "literal_patience": [Interval(int, 1, None)],
        "lm_max_iter": [Interval(int, 1, None)],
        "random_split_seeds": [Satisfies(lambda v: len(v) > 0 and len(set(v)) == len(v) and all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0 for s in v),
            "a non-empty tuple of distinct seeds >= 0")],
        "grouped_splits": [Interval(int, 2, None)],
        "grouped_methods": [distinct_names(SPLIT_METHODS)],
        "random_methods": [distinct_names(SPLIT_METHODS)],
    }

    def check(self) -> None:
        """Every evaluation runs MRBMO and LM (the tables and the summary compare them)."""
        for name in ("methods", "grouped_methods", "random_methods"):
            missing = [m for m in ("mrbmo", "lm") if m not in getattr(self, name)]
            if missing:
                self._fail(f"{name} must include 'mrbmo' and 'lm'; {missing} missing in {getattr(self, name)}.")

    @property
    def split_seeds(self) -> tuple[int, ...]:
        """The random-split seeds in use: ``random_split_seeds``, or ``seed, ..., seed + 9`` when None."""
        return self.random_split_seeds if self.random_split_seeds is not None else \
            tuple(self.seed + k for k in range(10))

    @classmethod
    def quick(cls, seed: int = 0) -> "Irb120GeometricConfig":
        """Reduced sizes (2 cases, population 20, 10 iterations, one random split, LM and MRBMO only on the
        whole dataset, no literal-rule protocol): under a minute."""
        return cls(seed=seed, n_cases=2, pop_size=20, max_iter=10, run_literal=False, lm_max_iter=5,
                   random_split_seeds=(seed,), grouped_methods=("lm", "mrbmo"), random_methods=("lm", "mrbmo"))


#: the module-level name every experiment exposes (robocal.experiments.base)
Config = Irb120GeometricConfig

#: the search boxes (stated in results.json's readings)
_BOUNDS = "population methods: DH +-2 mm / +-0.5 deg, Pd +-20 mm around its nominal fit; lm: unbounded"


def _fit(robot, method, q, L, cfg, seed, groups=None, session_offsets=False):
    bounds, relin = None, 0
    if method == "lm_box":  # LM inside the population methods' search box
        method, bounds = "lm", "box"
    elif method == "lm_relin":  # LM that re-tests identifiability at its estimate and frees more parameters
        method, relin = "lm", 2
    kw = dict(measurement=cfg.measurement, method=method, identify=cfg.identify, seed=seed, bounds=bounds,
              relinearize=relin, fallback_to_initial=False, priors=False)  # each method's own result
    if method == "lm":
        kw.update(max_iter=cfg.lm_max_iter)
    else:
        kw.update(pop_size=cfg.pop_size, max_iter=cfg.max_iter, tol=cfg.tol, patience=cfg.patience)
    if session_offsets:
        kw.update(session_offsets=True)
    with quiet(IdentifiabilityWarning):
        t = time.perf_counter()
        cal = GeometricCalibrator(robot, **kw).fit(q, L, groups=groups if session_offsets else None)
        dt = time.perf_counter() - t
    return cal, dt


#: Held-out RMSE (mm) of LM on a random 80/20 split of RobotCali that the dataset supports: an independent
#: scipy least-squares fit of the 24 DH errors and the fixed point Pd reaches 1.38-1.40 mm there (nominal
#: 2.66 mm; shared/data/robotcali/SOURCE.md), and 1.45 mm leaves room for the split-to-split spread.
#: Reported beside what our LM reaches on each split seed.
REFERENCE_LM_RANDOM_MM = 1.45


def _fit_task(method, q_tr, L_tr, q_te, L_te, cfg, seed, g_tr=None, g_te=None, offsets=False) -> dict:
    """One fit and its held-out evaluation (a task of the sweep: plain arrays in, numbers out).

    Returns the held-out signed residuals ``r`` and nominal residuals ``rn`` (mm), ``st``
    (:func:`robocal.report.landing_stats` of ``r``), the fit time and the calibrator's fitted attributes.
    """
    robot = get_robot("abb_irb120")
    cal, dt = _fit(robot, method, q_tr, L_tr, cfg, seed, groups=g_tr, session_offsets=offsets)
    g = g_te if offsets else None
    r = cal.residuals(q_te, L_te, g)
    return {"r": r, "st": landing_stats(r), "dt": dt, "train_rmse": cal.train_rmse_, "n_iter": cal.n_iter_,
            "stop_reason": cal.stop_reason_, "history": cal.history_["rmse"], "errors": dict(cal.errors_),
            "fixed": cal.fixed_, "implausible": cal.implausible_, "rn": L_te - cal.predict_nominal(q_te, g)}


class _Sweep:
    """The experiment's fits as one list of keyed tasks (robocal.parallel), run together, read back by key."""

    def __init__(self, data):
        self.data, self.tasks, self.log, self.res = data, [], {}, {}

    def add(self, key, method, tr, te, cfg, seed, line, offsets=False):
        d = self.data
        self.tasks.append(Task(key, _fit_task, (method, d.q[tr], d.L[tr], d.q[te], d.L[te], cfg, seed),
                               {"g_tr": d.run[tr], "g_te": d.run[te], "offsets": offsets}))
        self.log[key] = line
        return key

    def run(self, store, rep):
        self.res = run_keyed(self.tasks, store, lambda task, r: rep.log(self.log[task.key](r)))


def _protocol_tasks(sweep, data, cfg, patience, tag):
    cases = protocol_cases(len(data), cfg.n_cases, cfg.case_size, cfg.test_size, seed=cfg.seed)
    ccfg = cfg.replace(patience=patience)
    keys = {}
    for c, (tr, te) in enumerate(cases):
        for m in cfg.methods:
            line = (lambda c, m: lambda r: f"[{tag}] case {c + 1}/{len(cases)} {m:6s} test RMSE {r['st']['rmse']:.3f} "
                    f"mm, {r['n_iter']} it, {r['dt']:.2f} s")(c, m)
            keys[c, m] = sweep.add(f"{tag}/case={c}/{m}", m, tr, te, ccfg, cfg.seed * 1000 + c, line)
    return {"cases": cases, "keys": keys, "patience": patience}


def _protocol(sweep, plan, cfg):
    methods, cases = cfg.methods, plan["cases"]
    per = {m: [] for m in methods}
    nominal = []
    curves = {m: [] for m in methods}
    params = {m: [] for m in methods}
    point_errors = {}
    for c, (tr, te) in enumerate(cases):
        for m in methods:
            f = sweep.res[plan["keys"][c, m]]
            r, st = f["r"], dict(f["st"])
            st.update(time_s=f["dt"], train_rmse=f["train_rmse"], n_iter=f["n_iter"], stop_reason=f["stop_reason"])
            per[m].append(st)
            curves[m].append(f["history"])
            params[m].append({k: v for k, v in f["errors"].items()})
            if c == 0:
                point_errors[m] = np.abs(r)
                if m == methods[0]:
                    point_errors["before"] = np.abs(f["rn"])
            if m == methods[0]:
                nominal.append(landing_stats(f["rn"]))
    summary = {}
    for m in methods:
        summary[m] = {k: float(np.mean([s[k] for s in per[m]]))
                      for k in ("rmse", "std", "max", "mean", "time_s", "train_rmse", "n_iter")}
        summary[m]["rmse_sd_over_cases"] = float(np.std([s["rmse"] for s in per[m]]))
    summary["before"] = {k: float(np.mean([s[k] for s in nominal])) for k in ("rmse", "std", "max", "mean")}
    wil = {}
    for m in methods:
        if m == "mrbmo":
            continue
        wil[m] = {}
        for k in ("rmse", "std", "max"):
            a = [s[k] for s in per["mrbmo"]]
            b = [s[k] for s in per[m]]
            rm, rp = signed_rank_sums(a, b)  # R+: b > a (mrbmo better), R-: a > b
            w = wilcoxon(a, b) if len(a) > 1 else {"p_value": float("nan")}
            wil[m][k] = {"R+": rp, "R-": rm, "p_value": w["p_value"]}
    return {"cases": [{"train": tr.tolist(), "test": te.tolist()} for tr, te in cases], "per_case": per,
            "nominal_per_case": nominal, "summary": summary, "wilcoxon": wil, "curves": curves,
            "params": params, "point_errors_case0": {k: v.tolist() for k, v in point_errors.items()},
            "patience": plan["patience"]}


def _split_tasks(sweep, cfg, splits, methods, tag, name, offsets=False):
    keys = {}
    for m in methods:
        for k, (tr, te) in enumerate(splits):
            line = (lambda k, m: lambda r: f"[{tag}] split {k + 1}/{len(splits)} {m:6s} test RMSE "
                    f"{r['st']['rmse']:.3f} mm, {r['dt']:.2f} s")(k, m)
            keys[m, k] = sweep.add(f"{name}/split={k}/{m}", m, tr, te, cfg, cfg.seed * 1000 + k, line, offsets)
    return {"n": len(splits), "methods": tuple(methods), "keys": keys}


def _split_eval(sweep, plan):
    out = {}
    methods = plan["methods"]
    for m in methods:
        res, times, fixed = [], [], None
        per_fold = []
        for k in range(plan["n"]):
            last = sweep.res[plan["keys"][m, k]]
            r, st, dt = last["r"], last["st"], last["dt"]
            res.append(r)
            times.append(dt)
            per_fold.append(dict(st, time_s=dt, train_rmse=last["train_rmse"], n_iter=last["n_iter"]))
            fixed = last["fixed"]
            if k == 0 and m == methods[0]:
                out.setdefault("before", landing_stats(last["rn"]))
                out["before_pooled_parts"] = [last["rn"].tolist()]
            elif m == methods[0]:
                out["before_pooled_parts"].append(last["rn"].tolist())
        pooled = landing_stats(np.concatenate(res))
        out[m] = dict(pooled, time_s=float(np.mean(times)), per_split=per_fold,
                      mean_split_rmse=float(np.mean([f["rmse"] for f in per_fold])), fixed=fixed,
                      errors=last["errors"] if plan["n"] == 1 else None, implausible=last["implausible"])
    parts = out.pop("before_pooled_parts")
    out["before"] = landing_stats(np.concatenate([np.asarray(p) for p in parts]))
    return out


def run(config: Irb120GeometricConfig | None = None, out_dir="results/irb120-geometric", *, reporter=None) -> dict:
    """Seed 002 stage 1 (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    Every fit is a task (``RUNS_TASKS``) and says one line to the reporter; the full size takes a few minutes.
    """
    t0 = time.perf_counter()
    cfg, rep, out = start(Irb120GeometricConfig, config, out_dir, reporter)
    robot, data = get_robot("abb_irb120"), load_robotcali()
    # every fit of every evaluation is one task of one sweep, each with its documented seed (1000 seed + case / fold)
    sweep = _Sweep(data)
    # 1. the paper's protocol: random cases of 200 samples, 80/20 in each, every method (and the literal rule)
    p_main = _protocol_tasks(sweep, data, cfg, cfg.patience, "protocol")
    p_lit = _protocol_tasks(sweep, data, cfg, cfg.literal_patience, "protocol-literal") if cfg.run_literal else None
    # 2. the whole dataset, random 80/20: every method, LM with one length offset per run, LM over split seeds
    split_seeds = cfg.split_seeds
    rnd_splits = {s: random_split(len(data), 0.2, seed=s) for s in split_seeds}
    main_split = [rnd_splits[split_seeds[0]]]
    s_rand = _split_tasks(sweep, cfg, main_split, cfg.random_methods, "random 80/20", f"random/seed={split_seeds[0]}")
    s_off = _split_tasks(sweep, cfg, main_split, ["lm"] + [m for m in ("lm_box",) if m in cfg.random_methods],
                         "random 80/20 + run offsets", f"random-offsets/seed={split_seeds[0]}", offsets=True)
    seed_methods = ["lm"] + [m for m in ("lm_relin",) if m in cfg.random_methods]
    s_seeds = {s: _split_tasks(sweep, cfg, [sp], seed_methods, f"random seed {s}", f"random/seed={s}")
               for s, sp in rnd_splits.items() if s != split_seeds[0]}
    # 3. the whole dataset, grouped k-fold by measurement run (no run on both sides)
    s_grp = _split_tasks(sweep, cfg, grouped_kfold(data.run, cfg.grouped_splits, seed=cfg.seed), cfg.grouped_methods,
                         f"grouped {cfg.grouped_splits}-fold", "grouped")
    store = task_store(out, "irb120-geometric", cfg)
    sweep.run(store, rep)
    log_reused(rep, store, len(sweep.tasks), "fits")

    proto = _protocol(sweep, p_main, cfg)
    literal = _protocol(sweep, p_lit, cfg) if p_lit is not None else None
    random_res, random_off, grouped = _split_eval(sweep, s_rand), _split_eval(sweep, s_off), _split_eval(sweep, s_grp)
    lm_seeds = {}
    for s in rnd_splits:
        r = random_res if s == split_seeds[0] else _split_eval(sweep, s_seeds[s])
        lm_seeds[str(s)] = {"before": r["before"]["rmse"], **{m: r[m]["rmse"] for m in seed_methods}}
    c = dataclasses.asdict(cfg)
    lay = serial_layout(robot)
    dh = np.flatnonzero([g not in ("base", "tool") for g in lay.groups])  # the DH rows, from the layout
    table3 = irb120_geometric_table3([lay.names[i] for i in dh], robot.param_vector()[dh], proto, random_res)
    tables = irb120_geometric_tables(table3, c, proto, literal, random_res, random_off,
                                     grouped, paper=PAPER, labels=_LABEL, split_methods=SPLIT_METHODS)
    figures = irb120_geometric_figures(out, proto, c, _LABEL)
    write_text_atomic(out / "tables.md", irb120_geometric_markdown(c, tables, lm_seeds, seed_methods,
                                                                  REFERENCE_LM_RANDOM_MM))
    results = {
        "experiment": "irb120-geometric", "seed": cfg.seed, "version": __version__, "numerics": numerics(),
        "config": cfg.to_dict(), "quick": cfg == Irb120GeometricConfig.quick(cfg.seed),
        "random_split_seeds": list(split_seeds),
        "data": {"name": "RobotCali", "n_samples": len(data), "n_runs": int(np.unique(data.run).size),
                 "source": data.source},
        "splits_used": {"protocol": "seed 002: random 200-sample cases from the whole file, 80/20 inside each",
                        "random": f"random 80/20 of all samples, seed {split_seeds[0]}",
                        "grouped": f"GroupKFold({cfg.grouped_splits}) by measurement run (no run on both sides)"},
        "readings": _READINGS,
        "protocol": {k: proto[k] for k in ("summary", "wilcoxon", "per_case", "nominal_per_case", "patience")},
        "protocol_curves_mean": {m: np.mean([pad_curve(h, cfg.max_iter + 1) for h in proto["curves"][m]],
                                         axis=0).tolist()
                                 for m in cfg.methods},
        "protocol_literal": {k: literal[k] for k in ("summary", "wilcoxon", "patience")} if literal else None,
        **{k: tables[k] for k in ("table3", "table4", "table5")},
        "random_split": random_res, "random_split_run_offsets": random_off, "random_split_lm_over_seeds": lm_seeds,
        "grouped_5fold": grouped, "paper": PAPER,
        "summary": irb120_geometric_summary(c, proto["summary"], random_res, random_off, grouped, lm_seeds,
                                            seed_methods, paper=PAPER, reference_mm=REFERENCE_LM_RANDOM_MM),
        "figures": figures, "time_s": time.perf_counter() - t0,
    }
    write_json_atomic(out / "results.json", results)
    return results


#: how the paper is read (results.json's "readings")
_READINGS = _TEXTS["READINGS"] + [f"search box: {_BOUNDS}"]


