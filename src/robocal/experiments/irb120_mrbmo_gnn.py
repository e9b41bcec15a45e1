"""Seed 002 end to end: MRBMO geometric calibration + learned residual compensation on RobotCali.

Stage 1 identifies the IRB 120's DH errors and the draw-wire sensor's fixed
point from cable lengths (:class:`robocal.calibrate.GeometricCalibrator`).
Stage 2 learns what geometry cannot explain, the residual cable length
``L_measured - L_geometric`` as a function of the six joint angles
(:class:`robocal.calibrate.ErrorCompensator`): BP, ResNN and the chain GNN
(all 6-30-30-30-1, 500 epochs, as the seed), the AMPSO-tuned GNN and a
Gaussian process. The compensated prediction is ``L_geometric + residual``;
every figure is the RMSE (mm) of measured minus predicted length on held-out
samples.

Three evaluations, each stated in ``results.json``:

- ``protocol``: seed 002's protocol as written: 10 cases of 200 samples drawn
  at random from the whole file, each split 80/20; MRBMO stops at 50
  iterations or an improvement below 1e-3.
- ``random``: the whole dataset, one random 80/20 split.
- ``grouped``: the whole dataset, 5-fold grouped by measurement run, so no
  run is on both sides (the honest figure for a new session).

Hyperparameter tuning (AMPSO) scores candidates on a validation split carved
out of the *training* samples; the test samples are never seen during
tuning or early stopping.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .. import __version__
from ..data import grouped_kfold, load_robotcali, protocol_cases, random_split
from ..errors import ConvergenceWarning, IdentifiabilityWarning
from ..nn import torch_threads
from ..report import error_stats, markdown_table, wilcoxon, write_json_atomic, write_text_atomic
from ..report.figures import plot_boxplots, plot_curves, plot_point_errors

__all__ = ["Irb120Config", "PAPER", "run", "demo", "evaluate_split"]

#: Seed 002's own figures (mm): Table 6 (non-geometric models) and Table 7 (stages).
PAPER = {
    "table6": {
        "bp": {"rmse": 0.354, "std": 0.315, "max": 0.625},
        "resnn": {"rmse": 0.275, "std": 0.245, "max": 0.486},
        "gnn": {"rmse": 0.321, "std": 0.285, "max": 0.567},
        "ampso_gnn": {"rmse": 0.220, "std": 0.196, "max": 0.389},
    },
    "table7": {
        "before": {"rmse": 2.240, "std": 2.030, "max": 3.520},
        "geometric": {"rmse": 0.428, "std": 0.391, "max": 1.126},
        "full": {"rmse": 0.220, "std": 0.196, "max": 0.389},
    },
    "protocol": "10 cases x 200 random samples, 80/20; MRBMO 50 iterations or improvement < 1e-3",
    "table4_geometric": {"before": 2.240, "pso": 0.642, "ga": 0.681, "aco": 0.625, "rbmo": 0.515, "mrbmo": 0.428},
}

_MODELS = {  # experiment label -> ErrorCompensator keyword arguments
    "bp": {"model": "mlp"},
    "resnn": {"model": "resmlp"},
    "gnn": {"model": "gnn"},
    "ampso_gnn": {"model": "gnn", "tune": "ampso"},
    "gp": {"model": "gp"},
}


@dataclass
class Irb120Config:
    """Configuration of the seed 002 experiment (every field lands in results.json)."""

    n_cases: int = 10
    case_size: int = 200
    test_size: float = 0.2
    protocol_geometric: str = "mrbmo"
    full_geometric: str = "lm"
    #: search box of the whole-dataset geometric stage, (mm, deg) around nominal. Unbounded LM
    #: reaches a lower random-split RMSE with impossible geometry (d4 hundreds of mm off) that
    #: extrapolates to new runs at 6-11 mm; None runs it unbounded.
    full_geometric_bounds: tuple | None = (5.0, 2.0)
    pop_size: int = 50
    max_iter: int = 50
    tol: float = 1e-3
    #: successive iterations below ``tol`` before a population method stops; the literal
    #: reading (1) stops an elitist method after about 3 iterations (see irb120_geometric)
    patience: int = 10
    models: tuple = ("bp", "resnn", "gnn", "ampso_gnn", "gp")
    hidden: tuple = (30, 30, 30)
    epochs: int = 500
    lr: float = 1e-3
    #: mini-batch size of the networks (the seed does not give one)
    batch_size: int = 128
    #: GP kernel hyperparameters are learned on a seeded subset of this many samples
    gp_subsample: int = 300
    tune_budget: int = 40
    n_folds: int = 5
    evaluations: tuple = ("protocol", "random", "grouped")

    @classmethod
    def quick(cls) -> "Irb120Config":
        """Reduced sizes for tests and smoke runs: 2 protocol cases, 2 grouped folds, 20 epochs of batches of
        256, an AMPSO budget of 4 candidate trainings, GP kernel learned on 150 samples (about 30 s on 2
        idle cores)."""
        return cls(n_cases=2, pop_size=20, max_iter=10, models=("bp", "gnn", "ampso_gnn", "gp"), epochs=20,
                   batch_size=256, tune_budget=4, gp_subsample=150, n_folds=2)


def _compensator(label: str, cfg: Irb120Config, seed: int):
    from ..calibrate import ErrorCompensator

    kw = dict(_MODELS[label])
    if kw["model"] != "gp":
        kw.update(hidden=tuple(cfg.hidden), epochs=cfg.epochs, lr=cfg.lr, batch_size=cfg.batch_size)
    else:
        kw.update(gp_subsample=cfg.gp_subsample)
    if kw.get("tune"):
        kw["tune_budget"] = int(cfg.tune_budget)
    return ErrorCompensator(seed=seed, **kw)


def _geometric(method: str, cfg: Irb120Config, seed: int, bounds=None):
    from .. import robots
    from ..calibrate import GeometricCalibrator

    return GeometricCalibrator(robots.get("abb_irb120"), measurement="distance", method=method,
                               bounds=None if bounds is None else tuple(bounds), pop_size=cfg.pop_size,
                               max_iter=cfg.max_iter, tol=cfg.tol, patience=cfg.patience, seed=seed)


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
        ``errors`` (stage/model -> held-out signed errors (mm)), ``time_s``
        per stage, the geometric history and identified parameters.
    """
    out = {"errors": {}, "time_s": {}, "loss_curves": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)  # reported once, by the calibrator's fields
        t0 = time.perf_counter()
        geo = _geometric(geometric, cfg, seed, bounds).fit(q[tr], L[tr])
    out["time_s"]["geometric"] = time.perf_counter() - t0
    out["errors"]["before"] = L[te] - geo.predict_nominal(q[te])
    r_tr = geo.residuals(q[tr], L[tr])
    r_te = geo.residuals(q[te], L[te])
    out["errors"]["geometric"] = r_te
    out["geometric_history"] = list(geo.history_.get("rmse", []))
    out["identified"] = {k: float(v) for k, v in geo.errors_.items()}
    for label in models:
        t0 = time.perf_counter()
        comp = _compensator(label, cfg, seed).fit(q[tr], r_tr)
        out["errors"][label] = r_te - np.asarray(comp.predict(q[te])).reshape(-1)
        out["time_s"][label] = time.perf_counter() - t0
        curve = (getattr(comp, "history_", None) or {}).get("train_loss")
        if curve is not None:
            out["loss_curves"][label] = [float(v) for v in np.asarray(curve).reshape(-1)]
        if getattr(comp, "tuning_", None):
            out.setdefault("tuned", {})[label] = comp.hyperparameters_
    return out


def _stats(errs: list[np.ndarray]) -> dict:
    per = [error_stats(e) for e in errs]
    pooled = error_stats(np.concatenate(errs))
    return {
        "rmse": float(np.mean([p["rmse"] for p in per])),
        "std": float(np.mean([p["std"] for p in per])),
        "max": float(np.mean([p["max"] for p in per])),
        "mean": float(np.mean([p["mean"] for p in per])),
        "rmse_per_case": [p["rmse"] for p in per],
        "pooled": pooled,
    }


def _splits(kind: str, data, cfg: Irb120Config, seed: int):
    n = len(data)
    if kind == "protocol":
        return protocol_cases(n, n_cases=cfg.n_cases, size=cfg.case_size, test_size=cfg.test_size, seed=seed)
    if kind == "random":
        return [random_split(n, test_size=cfg.test_size, seed=seed)]
    if kind == "grouped":
        return grouped_kfold(data.run, n_splits=cfg.n_folds, seed=seed)
    raise ValueError(kind)


_SPLIT_DESC = {
    "protocol": "seed 002 protocol: {n} cases of {size} random samples, 80/20 inside each (mean over cases)",
    "random": "whole dataset, random 80/20 (one split)",
    "grouped": "whole dataset, grouped {k}-fold by measurement run (mean over folds)",
}


def _evaluate(kind, data, splits, cfg, seed, models, progress_cb=None) -> dict:
    geometric = cfg.protocol_geometric if kind == "protocol" else cfg.full_geometric
    bounds = None if kind == "protocol" else cfg.full_geometric_bounds
    runs = []
    for i, (tr, te) in enumerate(splits):
        runs.append(evaluate_split(data.q, data.L, tr, te, geometric=geometric, cfg=cfg, models=models,
                                   seed=seed + i, bounds=bounds))
        if progress_cb:
            progress_cb()
    stages = ["before", "geometric", *models]
    res = {
        "split": _SPLIT_DESC[kind].format(n=cfg.n_cases, size=cfg.case_size, k=cfg.n_folds),
        "geometric_method": geometric if bounds is None else f"{geometric}, box +-{bounds[0]:g} mm / +-{bounds[1]:g} deg",
        "n_splits": len(splits),
        "stats": {s: _stats([r["errors"][s] for r in runs]) for s in stages},
        "time_s": {s: float(np.mean([r["time_s"][s] for r in runs])) for s in ["geometric", *models]},
        "geometric_history": [r["geometric_history"] for r in runs],
        "identified_first_split": runs[0]["identified"],
        "loss_curves_first_split": runs[0]["loss_curves"],
        "tuned": [r.get("tuned", {}) for r in runs],
    }
    best = min(models, key=lambda m: res["stats"][m]["rmse"]) if models else "geometric"
    res["best_model"] = best
    if len(splits) >= 5 and models:
        res["wilcoxon_vs_geometric"] = {
            m: wilcoxon(res["stats"][m]["rmse_per_case"], res["stats"]["geometric"]["rmse_per_case"]) for m in models
        }
    res["_errors"] = [r["errors"] for r in runs]  # per split, for the figures (not written to results.json)
    return res


def _rows(R: dict, models) -> list[dict]:
    rows = []
    for kind, res in R.items():
        for stage in ["before", "geometric", *models]:
            s = res["stats"][stage]
            rows.append({"evaluation": kind, "stage": stage, "rmse": s["rmse"], "std": s["std"], "max": s["max"],
                         "mean": s["mean"], "time_s": res["time_s"].get(stage)})
    return rows


def _paper_rows() -> list[dict]:
    rows = [{"stage": k, **v} for k, v in PAPER["table7"].items()]
    rows += [{"stage": f"{k} (Table 6)", **v} for k, v in PAPER["table6"].items()]
    return rows


def run(out_dir, *, quick: bool = False, seed: int = 0, progress: bool = False, config: Irb120Config | None = None) -> dict:
    """Run the seed 002 experiment and write ``results.json``, ``tables.md`` and figures.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    quick : bool
        Reduced sizes (:meth:`Irb120Config.quick`) for tests.
    seed : int
        Seed of splits, optimisers and networks.
    config : Irb120Config, optional
        Overrides ``quick``.

    Returns
    -------
    dict
        The content of ``results.json``.
    """
    cfg = config or (Irb120Config.quick() if quick else Irb120Config())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = load_robotcali()
    t0 = time.perf_counter()
    models = tuple(cfg.models)
    R = {}
    splits = {k: _splits(k, data, cfg, seed) for k in cfg.evaluations}
    bar, task = _progress(progress, sum(map(len, splits.values())), "seed 002: geometric + learned")
    try:
        # one torch and one BLAS thread: the small networks and GP matrices gain nothing from more, and on a
        # busy shared machine extra threads slow the run several times (the numbers do not change)
        with torch_threads(1), threadpool_limits(limits=1):
            for kind in cfg.evaluations:
                R[kind] = _evaluate(kind, data, splits[kind], cfg, seed, models,
                                    (lambda: bar.advance(task)) if bar else None)
    finally:
        if bar:
            bar.stop()
    errs = {k: R[k].pop("_errors") for k in R}
    summary = _summary(R, models)
    results = {
        "experiment": "irb120 (seed 002): MRBMO geometric calibration + learned residual compensation",
        "robocal_version": __version__,
        "seed": seed,
        "config": asdict(cfg),
        "data": data.source,
        "evaluations": R,
        "summary": summary,
        "paper": PAPER,
        "interpretation": "GNN: six joint nodes with the joint angle as 1-D feature, chain adjacency D^-1 A, "
                          "sum readout (ALGORITHMS.md); residual = measured minus geometric cable length; "
                          "AMPSO fitness on a validation split of the training samples",
        "time_s": time.perf_counter() - t0,
    }
    _write_outputs(out, results, R, errs, models)
    write_json_atomic(out / "results.json", results)
    return results


def _summary(R: dict, models) -> dict:
    s = {}
    if "protocol" in R:
        p = R["protocol"]["stats"]
        s["nominal_protocol_rmse_mm"] = p["before"]["rmse"]
        s["geometric_protocol_rmse_mm"] = p["geometric"]["rmse"]
        s["full_protocol_rmse_mm"] = min(p[m]["rmse"] for m in models) if models else p["geometric"]["rmse"]
        if "ampso_gnn" in p:
            s["ampso_gnn_protocol_rmse_mm"] = p["ampso_gnn"]["rmse"]
    for kind in ("random", "grouped"):
        if kind in R:
            st = R[kind]["stats"]
            s[f"geometric_{kind}_rmse_mm"] = st["geometric"]["rmse"]
            s[f"full_{kind}_rmse_mm"] = min(st[m]["rmse"] for m in models) if models else st["geometric"]["rmse"]
            s[f"full_{kind}_best_model"] = R[kind]["best_model"]
            s[f"learned_helps_{kind}"] = bool(models) and s[f"full_{kind}_rmse_mm"] < st["geometric"]["rmse"]
    return s


_UNIT = {"protocol": "case", "random": "split", "grouped": "fold"}


def _write_outputs(out: Path, results: dict, R: dict, errs: dict, models) -> None:
    lines = ["# Seed 002 on RobotCali: geometric + learned compensation (held-out RMSE, mm)\n"]
    for kind, res in R.items():
        lines.append(f"\n## {kind}: {res['split']}; geometric stage: {res['geometric_method']}\n")
        lines.append(markdown_table([r for r in _rows({kind: res}, models)],
                                    ["stage", "rmse", "std", "max", "mean", "time_s"]))
    lines.append("\n## Paper (seed 002, Tables 6 and 7, its protocol)\n")
    lines.append(markdown_table(_paper_rows(), ["stage", "rmse", "std", "max"]))
    write_text_atomic(out / "tables.md", "".join(lines))
    stages = ("before", "geometric", *models)
    for kind, per_split in errs.items():
        # every split's held-out points, pooled; the legend gives the table's RMSE (the mean over splits)
        n, unit = len(per_split), _UNIT.get(kind, "split")
        show = {s: np.concatenate([e[s] for e in per_split]) for s in stages if s in per_split[0]}
        what = (f"{kind}: all {n} {unit}s' held-out points pooled ({len(next(iter(show.values())))} points)"
                if n > 1 else f"{kind}: held-out points of the one {unit} ({len(next(iter(show.values())))} points)")
        legend_label = f"RMSE, mean of {n} {unit}s," if n > 1 else "RMSE"
        plot_point_errors(show, out / f"point_errors_{kind}.png", title=f"RobotCali |cable length error|, {what}",
                          legend_rmse={s: R[kind]["stats"][s]["rmse"] for s in show}, legend_label=legend_label)
        plot_boxplots({k: np.abs(v) for k, v in show.items()}, out / f"boxplot_{kind}.png",
                      title=f"|error| per test point, {what}", ylabel="|error| (mm)")
    for kind, res in R.items():
        curves = res["loss_curves_first_split"]
        if curves:
            plot_curves(curves, out / f"loss_curves_{kind}.png",
                        title=f"training loss, {kind}: {_UNIT.get(kind, 'split')} 1 of {res['n_splits']}",
                        xlabel="epoch", ylabel="MSE (standardised)", logy=True)


def _progress(enabled: bool, total: int, desc: str):
    if not enabled:
        return None, None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    bar.start()
    return bar, bar.add_task(desc, total=total)


def demo(out_dir="results/demo", *, seed: int = 0, console=None) -> dict:
    """The newcomer's first run: both stages on the bundled RobotCali data, beside the paper.

    Runs the paper's protocol (MRBMO, then the chain GNN and a GP on the
    residuals, 10 cases), the whole dataset with a random 80/20 split and with
    grouped 5-fold splits by run (LM in a +-5 mm / +-2 deg box, then the same
    residual models), prints the before / geometric / full table beside the
    paper's (2.240 / 0.428 / 0.220 mm) and writes ``results.json``, tables
    and PNG figures to ``out_dir``. About a minute on 2 cores.
    """
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    cfg = Irb120Config(models=("gnn", "gp"))
    console.print(f"[bold]robocal demo[/]: two-stage calibration of RobotCali ({len(load_robotcali())} samples, "
                  f"ABB IRB 120, draw-wire lengths) -> {out_dir}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # MRBMO falling back to nominal is in the table
        res = run(out_dir, seed=seed, progress=True, config=cfg)
    t = Table(title="held-out cable-length RMSE (mm): before / geometric / full = geometric + learned residual")
    for c in ("split", "before", "geometric", "full (+GNN)", "full (+GP)", "std/max best"):
        t.add_column(c)
    for kind, r in res["evaluations"].items():
        st = r["stats"]
        b = st[r["best_model"]]
        t.add_row(kind, f"{st['before']['rmse']:.3f}", f"{st['geometric']['rmse']:.3f}",
                  f"{st['gnn']['rmse']:.3f}", f"{st['gp']['rmse']:.3f}", f"{b['std']:.3f}/{b['max']:.3f}")
    p = PAPER["table7"]
    t.add_row("paper", f"{p['before']['rmse']:.3f}", f"{p['geometric']['rmse']:.3f}",
              f"{p['full']['rmse']:.3f} (AMPSO-GNN)", "–", f"{p['full']['std']:.3f}/{p['full']['max']:.3f}")
    console.print(t)
    for kind, r in res["evaluations"].items():
        console.print(f"  {kind}: {r['split']}; geometric stage {r['geometric_method']}")
    console.print("  paper: seed 002's protocol, MRBMO + AMPSO-GNN (Tables 6-7)")
    s = res["summary"]
    console.print(
        "Random splits put samples of the same measurement run on both sides; the grouped split does not. "
        f"Learned stage helps on grouped splits: {'yes' if s.get('learned_helps_grouped') else 'no'} "
        f"({s.get('geometric_grouped_rmse_mm', float('nan')):.3f} -> {s.get('full_grouped_rmse_mm', float('nan')):.3f} mm)."
    )
    console.print(f"wrote {Path(out_dir) / 'results.json'}, {Path(out_dir) / 'tables.md'} and PNG figures "
                  f"in {out_dir} ({res['time_s']:.0f} s)")
    return res
