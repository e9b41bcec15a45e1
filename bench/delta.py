"""Seed 000 per-point compensation: batched multi-swarm PSO-GA against a loop over points.

Runs, in one process, on the same 200 targets of one true Delta robot:

* ``batched``: :func:`robocal.calibrate.delta.search_angle_corrections`
  (:func:`robocal.optim.minimize_many`), all 200 swarms advanced together
  (array (200, N, 3));
* ``loop_engine``: the same function called once per point (K = 1);
* ``loop_optim``: ``robocal.optim.minimize(..., "psoga")`` once per point
  (the library's ask/tell class, one Problem per point);
* ``exact_newton``: the batched Newton reference.

Prints a table with wall times, ratios and the final mean fitness (mm) and
writes ``bench/out/delta.json``. Usage: ``python bench/delta.py [--points 200]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

from robocal import __version__
from robocal.calibrate.delta import exact_angle_corrections as exact_corrections
from robocal.calibrate.delta import search_angle_corrections
from robocal.kinematics.delta import DeltaErrors, default_delta
from robocal.optim import Problem, minimize
from robocal.report import write_json_atomic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--pop", type=int, default=30)
    ap.add_argument("--iter", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    robot = default_delta()
    errors = DeltaErrors.random(a.seed)
    targets = robot.workspace.sample(a.points, seed=a.seed + 1)
    theta = robot.ik(targets)
    b = np.deg2rad(0.5)
    lb, ub = np.full(3, -b), np.full(3, b)
    rows = {}

    t = time.perf_counter()
    r = search_angle_corrections(robot, errors, theta, targets, method="psoga", pop_size=a.pop, max_iter=a.iter,
                                 seed=a.seed)
    rows["batched"] = {"time_s": time.perf_counter() - t, "mean_fitness_mm": float(r["f"].mean()),
                       "max_fitness_mm": float(r["f"].max())}

    t = time.perf_counter()
    f_loop = []
    for k in range(a.points):
        rk = search_angle_corrections(robot, errors, theta[k:k + 1], targets[k:k + 1], method="psoga",
                                      pop_size=a.pop, max_iter=a.iter, seed=a.seed + k)
        f_loop.append(rk["f"][0])
    rows["loop_engine"] = {"time_s": time.perf_counter() - t, "mean_fitness_mm": float(np.mean(f_loop)),
                           "max_fitness_mm": float(np.max(f_loop))}

    t = time.perf_counter()
    f_opt = []
    for k in range(a.points):
        th_k, tg_k = theta[k], targets[k]

        def f(X, th_k=th_k, tg_k=tg_k):
            P, ok = robot.fk_reachable(th_k + X, errors)
            return np.where(ok, np.linalg.norm(P - tg_k, axis=1), np.inf)

        res = minimize(Problem(f, lb, ub), "psoga", pop_size=a.pop, max_iter=a.iter, seed=a.seed + k)
        f_opt.append(res.fun)
    rows["loop_optim"] = {"time_s": time.perf_counter() - t, "mean_fitness_mm": float(np.mean(f_opt)),
                          "max_fitness_mm": float(np.max(f_opt))}

    t = time.perf_counter()
    ex = exact_corrections(robot, errors, theta, targets)
    rows["exact_newton"] = {"time_s": time.perf_counter() - t, "mean_fitness_mm": float(ex["residual_mm"].mean()),
                            "max_fitness_mm": float(ex["residual_mm"].max())}

    base = rows["batched"]["time_s"]
    print(f"Delta PSO-GA compensation, {a.points} points, pop {a.pop}, {a.iter} iterations "
          f"({a.pop * (a.iter + 1)} evaluations per point)")
    print(f"{'approach':<14}{'time (s)':>10}{'x batched':>11}{'mean fit (mm)':>15}{'max fit (mm)':>14}")
    for k, v in rows.items():
        v["ratio_to_batched"] = v["time_s"] / base
        print(f"{k:<14}{v['time_s']:>10.3f}{v['ratio_to_batched']:>11.1f}{v['mean_fitness_mm']:>15.3e}"
              f"{v['max_fitness_mm']:>14.3e}")
    out = Path(__file__).resolve().parent / "out"
    payload = {"bench": "delta", "robocal_version": __version__, "python": platform.python_version(),
               "cpu_count": os.cpu_count(), "config": vars(a), "results": rows}
    write_json_atomic(out / "delta.json", payload)
    print(f"wrote {out / 'delta.json'}")


if __name__ == "__main__":
    main()
