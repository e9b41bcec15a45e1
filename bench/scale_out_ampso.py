"""AMPSO generations on a Dask local cluster: seed 002's tuned GNN, one generation split into tasks.

Side by side in one process, on the bundled RobotCali data (ABB IRB 120 draw-wire; residuals of an LM
geometric calibration, the GNN's targets in ``robocal reproduce irb120``), the seed's search as
``robocal reproduce irb120`` runs it (``ErrorCompensator(model="gnn", tune="ampso")``, 30-30-30 start,
``--epochs`` epochs, batches of 64, ``--budget`` candidate trainings = 20 particles x budget / 20
generations), three ways:

* ``one batch``: ``tune_tasks=1`` (each generation one batched training, this process);
* ``split, here``: ``tune_tasks=--tasks`` with no executor (the tasks one after another, this process);
* ``split, cluster``: the same tasks on a ``--workers`` Dask local cluster (cluster start timed apart).

Prints wall times, the ratios ``split here / split cluster`` (what the cluster buys for the same numbers)
and ``one batch / split cluster`` (against the default), and whether ``split here`` and ``split cluster``
agree (every trial's RMSE, the chosen hyperparameters and the final model's predictions: they must).
Writes ``bench/out/scale_out_ampso.json``.

Run: ``.venv/bin/python bench/scale_out_ampso.py [--budget 60] [--epochs 500] [--tasks 2] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

from robocal import robots
from robocal.calibrate import ErrorCompensator, GeometricCalibrator
from robocal.data import load_robotcali
from robocal.errors import IdentifiabilityWarning
from robocal.nn import torch_threads
from robocal.parallel import DaskExecutor, Task, run_tasks

HERE = Path(__file__).resolve().parent


def _warm(i: int) -> int:
    import robocal.calibrate  # noqa: F401
    import robocal.nn  # noqa: F401

    time.sleep(0.5)
    return i


def _one_batch_vs_split(a: list, b: list) -> dict:
    """How the one-batch search and the split one differ: the same candidates (hyperparameters) in the same order,
    and per trial |d rmse| (summation order inside the batched matmuls; a long training can amplify it)."""
    same = [{k: t[k] for k in ("hidden", "lr", "activation", "init")} for t in a] == \
        [{k: t[k] for k in ("hidden", "lr", "activation", "init")} for t in b]
    d = np.abs(np.subtract([t["rmse"] for t in a], [t["rmse"] for t in b])) if same else np.array([np.nan])
    return {"one_batch_vs_split_same_candidates": same,
            "one_batch_vs_split_max_abs_rmse_diff_mm": float(np.max(d)),
            "one_batch_vs_split_median_abs_rmse_diff_mm": float(np.median(d)),
            "one_batch_vs_split_trials_over_1e-6_mm": int(np.sum(d > 1e-6)), "n_compared": int(d.size)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", type=int, default=60, help="candidate trainings (20 per generation)")
    ap.add_argument("--epochs", type=int, default=500)
    ap.add_argument("--tasks", type=int, default=2, help="tasks per generation")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=HERE / "out" / "scale_out_ampso.json")
    a = ap.parse_args()

    d = load_robotcali()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        geo = GeometricCalibrator(robots.get("abb_irb120"), measurement="distance", method="lm").fit(d.q, d.L)
    r = geo.residuals(d.q, d.L)
    kw = dict(model="gnn", hidden=(30, 30, 30), epochs=a.epochs, batch_size=64, tune="ampso", tune_budget=a.budget,
              seed=a.seed)
    load0 = os.getloadavg()
    rec = {"bench": "scale_out_ampso", "n_samples": int(len(r)), "compensator": kw, "tasks": a.tasks,
           "workers": a.workers, "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                             "platform": platform.platform()}}
    runs = {}
    for label, extra in (("one batch", {}), ("split, here", {"tune_tasks": a.tasks})):
        print(f"{label} ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        with torch_threads(1):
            est = ErrorCompensator(**kw, **extra).fit(d.q, r)
        runs[label] = (time.perf_counter() - t, est)
    print(f"{a.workers}-worker local cluster ...", file=sys.stderr, flush=True)
    t = time.perf_counter()
    with DaskExecutor(workers=a.workers) as ex:
        run_tasks([Task(f"warm/{i}", _warm, (i,)) for i in range(2 * a.workers)], executor=ex)
        startup = time.perf_counter() - t
        t = time.perf_counter()
        with torch_threads(1):
            est = ErrorCompensator(**kw, tune_tasks=a.tasks, tune_executor=ex).fit(d.q, r)
        runs["split, cluster"] = (time.perf_counter() - t, est)
    here, there = runs["split, here"][1], runs["split, cluster"][1]
    same = ([t["rmse"] for t in here.tuning_["trials"]] == [t["rmse"] for t in there.tuning_["trials"]]
            and here.hyperparameters_ == there.hyperparameters_
            and bool(np.array_equal(here.predict(d.q), there.predict(d.q))))
    one = runs["one batch"][1]
    search = {k: float(v[1].tuning_["time_s"]) for k, v in runs.items()}
    rec.update({
        "wall_s": {k: v[0] for k, v in runs.items()}, "search_s": search, "cluster_start_s": startup,
        "ratio_split_here_over_cluster": search["split, here"] / search["split, cluster"],
        "ratio_one_batch_over_cluster": search["one batch"] / search["split, cluster"],
        "identical_split_here_and_cluster": same,
        "best": {k: v[1].tuning_["best"] for k, v in runs.items()},
        "best_rmse_mm": {k: float(v[1].tuning_["best_rmse"]) for k, v in runs.items()},
        **_one_batch_vs_split(one.tuning_["trials"], here.tuning_["trials"]),
        "n_trials": len(here.tuning_["trials"]), "load_before": load0, "load_after": os.getloadavg()})
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rec, indent=1) + "\n")
    print(f"\nAMPSO-GNN search, {rec['n_trials']} trainings of {a.epochs} epochs on {len(r)} samples, "
          f"{a.tasks} tasks per generation, {os.cpu_count()} cores")
    print(f"{'':28s} {'search (s)':>11s} {'fit (s)':>9s}")
    for k in runs:
        print(f"{k:28s} {search[k]:11.1f} {rec['wall_s'][k]:9.1f}")
    print(f"split here / split cluster: {rec['ratio_split_here_over_cluster']:.2f}; one batch / split cluster: "
          f"{rec['ratio_one_batch_over_cluster']:.2f} (cluster start {startup:.1f} s apart)")
    print(f"split here == split cluster (trials, choice, predictions): {same}")
    print(f"one batch vs split: same candidates {rec['one_batch_vs_split_same_candidates']}, |d rmse| median "
          f"{rec['one_batch_vs_split_median_abs_rmse_diff_mm']:.1e} mm, max {rec['one_batch_vs_split_max_abs_rmse_diff_mm']:.1e}"
          f" mm, {rec['one_batch_vs_split_trials_over_1e-6_mm']} of {rec['n_compared']} trials over 1e-6 mm "
          "(summation order inside the batched matmuls, amplified by long trainings)")
    print(f"load {load0[0]:.2f} before, {rec['load_after'][0]:.2f} after; wrote {a.out}")


if __name__ == "__main__":
    main()
