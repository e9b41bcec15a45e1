"""Many problems at once: ``robocal.optim.minimize_many`` (K problems, one batched run) vs K ``minimize`` runs.

For each method (pso, ipso, psoga, ga) and two objectives -- a cheap
shifted Rastrigin (3-D, one shift per problem) and seed 000's Delta
angle-compensation fitness (3 corrections per target, true-robot FK) --
times K = 200 problems solved together against the same K problems solved
one by one with the same seeds (``seeds=range(K)`` vs ``seed=k``), same
objective, population and iteration budget, checks that both give the same
answers (max |dx| and max |df| over the timed singles, and whether their
histories, evaluation counts and stop reasons are identical) and prints the
speed ratio (target >= 10x). Writes ``bench/out/optimizers_multi.json``.

Timing on a shared machine: the batched run is repeated ``--repeat`` times
and its median is used (one run takes well under a second, so a burst of
another process can double it); the singles are timed once over
``--single`` problems (many seconds in all) and scaled to K. Both wall time
(the headline ratio) and this process's CPU time (``ratio_cpu``, much less
sensitive to other processes) are recorded, with the load average before
and after each row.

Usage: ``python bench/optimizers_multi.py [--problems 200] [--iter 100] [--pop 30] [--single 50] [--repeat 3]``
(``--single``: how many of the K single runs are timed; the time is scaled to K).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

from robocal import __version__
from robocal.calibrate.delta import angle_fitness
from robocal.kinematics.delta import DeltaErrors, default_delta
from robocal.optim import Problem, minimize, minimize_many
from robocal.report import write_json_atomic


def objectives(K: int, seed: int):
    rng = np.random.default_rng(seed)
    S = rng.uniform(-2, 2, (K, 3))

    def ras_many(X):
        Z = X - S[:, None, :]
        return 10 * 3 + np.sum(Z**2 - 10 * np.cos(2 * np.pi * Z), axis=-1)

    def ras_one(k):
        return lambda X: 10 * 3 + np.sum((X - S[k]) ** 2 - 10 * np.cos(2 * np.pi * (X - S[k])), axis=-1)

    robot, errors = default_delta(), DeltaErrors.random(seed)
    T = robot.workspace.sample(K, seed=seed + 1)
    th = robot.ik(T)
    delta_many = angle_fitness(robot, errors, th, T)

    def delta_one(k):
        fk = angle_fitness(robot, errors, th[k:k + 1], T[k:k + 1])
        return lambda X: fk(X[None])[0]

    b = np.deg2rad(0.5)
    return {"rastrigin3": (ras_many, ras_one, -5.12, 5.12), "delta_compensation": (delta_many, delta_one, -b, b)}


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--iter", type=int, default=100)
    ap.add_argument("--pop", type=int, default=30)
    ap.add_argument("--single", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=3, help="batched runs per row (median time kept)")
    ap.add_argument("--methods", default="pso,ipso,psoga,ga")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    K, ns = a.problems, min(a.single, a.problems)
    kw = dict(pop_size=a.pop, max_iter=a.iter)
    rows = []
    for oname, (fm, f1, lo, hi) in objectives(K, a.seed).items():
        for m in a.methods.split(","):
            load0 = os.getloadavg()
            walls, cpus = [], []
            for _ in range(max(1, a.repeat)):
                r, w, c = _timed(lambda: minimize_many(fm, [lo] * 3, [hi] * 3, m, n_problems=K, seeds=range(K), **kw))
                walls.append(w)
                cpus.append(c)
            t_many, c_many = float(np.median(walls)), float(np.median(cpus))
            dx = df = 0.0
            same = True
            t_single = c_single = 0.0
            for k in range(ns):
                s, w, c = _timed(lambda: minimize(Problem(f1(k), [lo] * 3, [hi] * 3), m, seed=k, **kw))
                t_single += w
                c_single += c
                dx = max(dx, float(np.max(np.abs(s.x - r.x[k]))))
                df = max(df, abs(s.fun - float(r.fun[k])))
                same &= (np.array_equal(s.x, r.x[k]) and s.fun == r.fun[k]
                         and np.array_equal(s.history.best, r[k].history.best) and s.n_evals == r[k].n_evals
                         and s.n_iter == r[k].n_iter and s.stop_reason == r[k].stop_reason)
            t_single *= K / ns
            c_single *= K / ns
            load1 = os.getloadavg()
            rows.append({"objective": oname, "method": m, "K": K, "many_s": t_many, "many_s_runs": walls,
                         "singles_s": t_single, "ratio": t_single / t_many, "many_cpu_s": c_many,
                         "singles_cpu_s": c_single, "ratio_cpu": c_single / c_many, "max_abs_dx": dx,
                         "max_abs_df": df, "identical": bool(same), "singles_timed": ns,
                         "mean_best": float(np.mean(r.fun)), "load_avg_1min": [load0[0], load1[0]]})
            print(f"{oname:<20}{m:<7} many {t_many:6.2f} s   {K} singles {t_single:7.2f} s   "
                  f"ratio {t_single / t_many:5.1f}x (cpu {c_single / c_many:5.1f}x)   max|dx| {dx:.1e}  "
                  f"max|df| {df:.1e}  identical {same}   load {load0[0]:.1f}->{load1[0]:.1f}", flush=True)
    out = Path(__file__).resolve().parent / "out"
    payload = {"bench": "optimizers_multi", "robocal_version": __version__, "python": platform.python_version(),
               "numpy": np.__version__, "cpu_count": os.cpu_count(), "config": vars(a), "target_ratio": 10.0,
               "results": rows}
    write_json_atomic(out / "optimizers_multi.json", payload)
    print(f"wrote {out / 'optimizers_multi.json'}")


if __name__ == "__main__":
    main()
