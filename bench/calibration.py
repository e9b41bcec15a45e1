"""Benchmark: geometric calibration on all 1042 RobotCali samples.

Side by side in one process:

* LM (``GeometricCalibrator(method="lm")``, analytic Jacobian) on all samples;
* MRBMO, population 50, 100 iterations (no early stop), batched objective;
* one population evaluation of the RMSE objective (50 parameter vectors x 1042
  samples): batched (one FK call) vs a plain per-sample Python loop of 4x4 DH
  matrix products computing the same objective, and the MRBMO run's time
  extrapolated to the loop (2 population evaluations per iteration).

Prints a table and writes ``bench/out/calibration.json``.
Run: ``.venv/bin/python bench/calibration.py``.
"""

from __future__ import annotations

import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from robocal import __version__
from robocal.calibrate import GeometricCalibrator
from robocal.data import load_robotcali
from robocal.errors import IdentifiabilityWarning
from robocal.measure import DistanceMeasurement, tool_positions_batch
from robocal.robots import get

OUT = Path(__file__).resolve().parent / "out" / "calibration.json"


def _dh_matrix(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def loop_objective(params, q, L, n_joints=6):
    """RMSE of cable-length residuals, one parameter vector and one sample at a time (plain Python)."""
    out = np.empty(len(params))
    for p_i, p in enumerate(params):
        dh = p[: 4 * n_joints].reshape(n_joints, 4)
        pd = p[-3:]
        sq = 0.0
        for m in range(q.shape[0]):
            T = np.eye(4)
            for j in range(n_joints):
                T = T @ _dh_matrix(q[m, j] + dh[j, 0], dh[j, 1], dh[j, 2], dh[j, 3])
            r = np.linalg.norm(T[:3, 3] - pd) - L[m]
            sq += r * r
        out[p_i] = np.sqrt(sq / q.shape[0])
    return out


def batched_objective(robot, params, q, L):
    """The same objective for all parameter vectors in one vectorised FK call."""
    D = robot.n_params
    full = np.zeros((len(params), D))
    full[:, : 4 * robot.n_joints] = params[:, : 4 * robot.n_joints]
    full[:, 4 * robot.n_joints:] = robot.param_vector()[4 * robot.n_joints:]
    pos = tool_positions_batch(robot, q, full)
    pred = DistanceMeasurement().from_positions(pos, params[:, -3:])
    return np.sqrt(np.mean((pred[..., 0] - L) ** 2, axis=1))


def main() -> dict:
    robot = get("abb_irb120")
    data = load_robotcali()
    q, L = data.q, data.L
    warnings.simplefilter("ignore", IdentifiabilityWarning)
    rows = []

    # LM, default settings (the 20 identifiable parameters)
    t = time.perf_counter()
    lm = GeometricCalibrator(robot, measurement="distance", method="lm").fit(q, L)
    t_lm = time.perf_counter() - t
    h = np.asarray(lm.history_["rmse"])
    ts = np.asarray(lm.history_["time_s"])
    k99 = int(np.argmax(h <= 1.01 * h[-1]))  # first iteration within 1 % of the final RMSE
    rows.append({"run": "LM default, all 1042 samples (to convergence)", "time_s": t_lm, "iterations": lm.n_iter_,
                 "train_rmse_mm": lm.train_rmse_, "target_s": 1.0})
    rows.append({"run": "LM default, time to within 1% of its final RMSE", "time_s": float(ts[k99]),
                 "iterations": k99, "train_rmse_mm": float(h[k99]), "target_s": 1.0})
    t = time.perf_counter()
    relin = GeometricCalibrator(robot, measurement="distance", method="lm", relinearize=2).fit(q, L)
    rows.append({"run": "LM re-linearised (frees near-redundant parameters)", "time_s": time.perf_counter() - t,
                 "iterations": relin.n_iter_, "train_rmse_mm": relin.train_rmse_})
    t = time.perf_counter()
    box = GeometricCalibrator(robot, measurement="distance", method="lm", bounds="box").fit(q, L)
    rows.append({"run": "LM in the search box", "time_s": time.perf_counter() - t, "iterations": box.n_iter_,
                 "train_rmse_mm": box.train_rmse_})

    # MRBMO 50 x 100
    t = time.perf_counter()
    mr = GeometricCalibrator(robot, measurement="distance", method="mrbmo", pop_size=50, max_iter=100, tol=None,
                             seed=0).fit(q, L)
    t_mr = time.perf_counter() - t
    n_evals = int(mr.history_["evals"][-1])
    rows.append({"run": "MRBMO pop 50 x 100 iterations (batched)", "time_s": t_mr, "iterations": mr.n_iter_,
                 "train_rmse_mm": mr.train_rmse_, "target_s": 5.0, "paper_s": 82.148, "evaluations": n_evals})

    # one population evaluation: batched vs per-sample loop
    rng = np.random.default_rng(0)
    P = 50
    base = np.concatenate([np.asarray(robot.dh).ravel(), lm.theta_[-3:]])
    X = base + rng.uniform(-1, 1, (P, base.size)) * np.r_[np.tile([8.7e-3, 2, 2, 8.7e-3], 6), [20, 20, 20]]
    reps = 20
    t = time.perf_counter()
    for _ in range(reps):
        fb = batched_objective(robot, X, q, L)
    t_batch = (time.perf_counter() - t) / reps
    n_loop = 5  # members evaluated by the loop (it is slow); scaled to P
    t = time.perf_counter()
    fl = loop_objective(X[:n_loop], q, L)
    t_loop = (time.perf_counter() - t) * P / n_loop
    assert np.allclose(fb[:n_loop], fl, rtol=1e-10), (fb[:n_loop], fl)
    rows.append({"run": f"objective, {P} vectors x {len(L)} samples: batched", "time_s": t_batch})
    rows.append({"run": f"objective, {P} vectors x {len(L)} samples: per-sample Python loop", "time_s": t_loop,
                 "ratio_loop_over_batched": t_loop / t_batch})
    n_pop_evals = n_evals / P
    rows.append({"run": "MRBMO 50 x 100 with the loop objective (extrapolated)", "time_s": t_loop * n_pop_evals,
                 "ratio_loop_over_batched": t_loop * n_pop_evals / t_mr})

    print(f"robocal {__version__}, python {sys.version.split()[0]}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'run':62s} {'time (s)':>10s} {'iter':>6s} {'RMSE mm':>8s} {'ratio':>8s}")
    for r in rows:
        print(f"{r['run']:62s} {r['time_s']:10.4f} {str(r.get('iterations', '')):>6s} "
              f"{(format(r['train_rmse_mm'], '.3f') if 'train_rmse_mm' in r else ''):>8s} "
              f"{(format(r['ratio_loop_over_batched'], '.0f') + 'x' if 'ratio_loop_over_batched' in r else ''):>8s}")
    res = {"rows": rows, "version": __version__, "numpy": np.__version__, "n_samples": int(len(L)),
           "loop_members_timed": n_loop}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=2))
    tmp.replace(OUT)
    return res


if __name__ == "__main__":
    main()
