"""Run peer optimizers (mealpy, pyswarms) for bench/optimizers.py.

Runs in the separate peers environment (see setup.sh); it does not import
robocal. Reads a JSON job from stdin, writes a JSON result to stdout:

job = {"dim": 30, "lb": -5.12, "ub": 5.12, "shift": [...] (d,), "pop": 50, "iters": 200,
       "seeds": [0, ...], "peers": ["mealpy.PSO", ...], "check_points": [[...], ...]}
result = {"versions": {...}, "check_values": [...],
          "runs": {peer: [{"seed", "best", "time_s", "n_evals"}, ...]}, "errors": {peer: msg}}
"""

import json
import os
import sys
import tempfile
import time

import numpy as np


def rastrigin(X):
    X = np.atleast_2d(X)
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


def main():
    job = json.load(sys.stdin)
    d, pop, iters = int(job["dim"]), int(job["pop"]), int(job["iters"])
    lb, ub = float(job["lb"]), float(job["ub"])
    shift = np.asarray(job["shift"], float)
    out = {"versions": {}, "runs": {}, "errors": {}}
    out["check_values"] = rastrigin(np.asarray(job["check_points"], float) - shift).tolist()
    counter = {"n": 0}

    def f_single(x):  # mealpy: one solution per call
        counter["n"] += 1
        return float(rastrigin(np.asarray(x)[None, :] - shift)[0])

    def f_batch(X):  # pyswarms: the whole swarm per call
        counter["n"] += X.shape[0]
        return rastrigin(X - shift)

    for peer in job["peers"]:
        runs = []
        try:
            if peer.startswith("mealpy."):
                import mealpy
                from mealpy import ACOR, GA, OOA, PSO, FloatVar

                out["versions"]["mealpy"] = mealpy.__version__
                make = {"mealpy.PSO": lambda: PSO.OriginalPSO(epoch=iters, pop_size=pop),
                        "mealpy.GA": lambda: GA.BaseGA(epoch=iters, pop_size=pop),
                        "mealpy.ACOR": lambda: ACOR.OriginalACOR(epoch=iters, pop_size=pop),
                        "mealpy.OOA": lambda: OOA.OriginalOOA(epoch=iters, pop_size=pop)}[peer]
                for s in job["seeds"]:
                    problem = {"obj_func": f_single, "bounds": FloatVar(lb=[lb] * d, ub=[ub] * d),
                               "minmax": "min", "log_to": None}
                    model = make()
                    counter["n"] = 0
                    t0 = time.perf_counter()
                    best = model.solve(problem, seed=int(s))
                    dt = time.perf_counter() - t0
                    runs.append({"seed": int(s), "best": float(best.target.fitness), "time_s": dt,
                                 "n_evals": counter["n"]})
            elif peer == "pyswarms.GlobalBestPSO":
                import logging

                import pyswarms
                from pyswarms.single import GlobalBestPSO

                logging.disable(logging.CRITICAL)
                out["versions"]["pyswarms"] = pyswarms.__version__
                opts = job.get("pso_options", {"c1": 1.49618, "c2": 1.49618, "w": 0.7298})
                vmax = 0.2 * (ub - lb)
                repeats = int(job.get("repeats", {}).get(peer, 1))
                for s in job["seeds"]:
                    times = []
                    for _ in range(repeats):  # same seed, same result: keep the fastest timing
                        np.random.seed(int(s))  # pyswarms draws from numpy's global generator
                        opt = GlobalBestPSO(n_particles=pop, dimensions=d, options=opts,
                                            bounds=(np.full(d, lb), np.full(d, ub)), velocity_clamp=(-vmax, vmax))
                        counter["n"] = 0
                        t0 = time.perf_counter()
                        cost, _ = opt.optimize(f_batch, iters=iters, verbose=False)
                        times.append(time.perf_counter() - t0)
                    runs.append({"seed": int(s), "best": float(cost), "time_s": min(times), "n_evals": counter["n"]})
            else:
                raise ValueError(f"unknown peer {peer!r}")
            out["runs"][peer] = runs
        except Exception as exc:  # report, do not crash the whole peer run
            out["errors"][peer] = f"{type(exc).__name__}: {exc}"
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    # pyswarms writes a report.log into the working directory: keep it out of the checkout
    os.chdir(tempfile.mkdtemp(prefix="robocal-peers-"))
    main()
