"""Benchmark: geometric calibration on all 1042 RobotCali samples.

Side by side in one process:

* LM (``GeometricCalibrator(method="lm")``, analytic Jacobian) on all samples,
  beside the previous LM path kept callable here (:class:`LegacyLMCalibrator`:
  a robot object rebuilt per trial point, the generic model ``predict`` and a
  full 33-column ``param_jacobian`` per iteration, ``least_squares``); best of
  ``--repeats`` runs each, interleaved, with the machine load; train RMSE,
  iterations, and the held-out RMSE of both on ``random_split(1042, seed=0)``;
* MRBMO, population 50, 100 iterations (no early stop), batched objective;
* one population evaluation of the RMSE objective (50 parameter vectors x 1042
  samples): batched (one FK call) vs a plain per-sample Python loop of 4x4 DH
  matrix products computing the same objective, and the MRBMO run's time
  extrapolated to the loop (2 population evaluations per iteration).

Prints a table and writes ``bench/out/calibration.json``.
Run: ``.venv/bin/python bench/calibration.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

from robocal import __version__
from robocal.calibrate import GeometricCalibrator
from robocal.data import load_robotcali, random_split
from robocal.errors import IdentifiabilityWarning
from robocal.measure import DistanceMeasurement, tool_positions_batch
from robocal.robots import get
from robocal.report import write_json_atomic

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


class LegacyLMCalibrator(GeometricCalibrator):
    """The LM path before the one-pass evaluation, kept callable for the side-by-side timing.

    Per trial point it rebuilds a robot (``from_param_vector``) and evaluates the
    generic model (``predict``: validated q, positions-only FK); per accepted
    point it evaluates the tool positions again and the full ``param_jacobian``
    (all 33 columns), contracts it with the cable directions and drops the
    unused columns; scipy ``least_squares(method="lm", x_scale="jac")`` drives
    MINPACK. Same tolerances and starting point as the current path.
    """

    def _fit_lm(self, robot, meas, q, Y, groups, theta0, free, lb, ub):
        from scipy.optimize import least_squares

        if not isinstance(meas, DistanceMeasurement) or meas.sessions:
            raise NotImplementedError("the legacy path is kept for measurement='distance' without session offsets")
        D = len(robot.param_names())
        M = q.shape[0]
        cache: dict = {}

        def state(x):
            key = x.tobytes()
            if cache.get("key") != key:
                th = theta0.copy()
                th[free] += x
                cache.update(key=key, theta=th, robot=robot.from_param_vector(th[:D]), r=None)
            return cache["robot"], cache["theta"]

        def fun(x):
            rb, th = state(x)
            r = (meas.predict(rb, q, th[D:], groups) - Y).ravel()
            cache["r"] = r
            return r

        def model_jacobian(rb, ex):  # DistanceMeasurement.jacobian as it was: positions + full Jacobian
            p = rb.position(q)
            J = rb.param_jacobian(q)
            diff = p - ex[:3]
            u = diff / np.linalg.norm(diff, axis=1, keepdims=True)
            return np.concatenate([np.einsum("mi,mij->mj", u, J), -u], axis=1)

        hist = {"rmse": [], "time_s": []}
        t0 = time.perf_counter()

        def jac(x):
            rb, th = state(x)
            r = cache["r"] if cache["r"] is not None else fun(x)
            hist["rmse"].append(float(np.sqrt(np.sum(r**2) / M)))
            hist["time_s"].append(time.perf_counter() - t0)
            return model_jacobian(rb, th[D:])[:, free]

        max_nfev = max(100, 20 * int(self.max_iter))
        res = least_squares(fun, np.zeros(free.size), jac=jac, method="lm", x_scale="jac",
                            ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
        r = fun(res.x)
        hist["rmse"].append(float(np.sqrt(np.sum(r**2) / M)))
        hist["time_s"].append(time.perf_counter() - t0)
        return res.x, hist, len(hist["rmse"]) - 1, "tol" if res.status > 0 else "max_iter"


def lm_side_by_side(robot, q, L, repeats: int = 5) -> list[dict]:
    """Current vs legacy LM on all samples (best of ``repeats``, interleaved) and on the 80/20 split."""
    kinds = {"current": GeometricCalibrator, "legacy": LegacyLMCalibrator}
    times: dict = {k: [] for k in kinds}
    fits: dict = {}
    for _ in range(repeats):
        for k, cls in kinds.items():  # interleaved, so both see the same machine load
            t = time.perf_counter()
            fits[k] = cls(robot, measurement="distance", method="lm").fit(q, L)
            times[k].append(time.perf_counter() - t)
    tr, te = random_split(len(L), seed=0)
    out = []
    for k, cls in kinds.items():
        cal = fits[k]
        split = cls(robot, measurement="distance", method="lm").fit(q[tr], L[tr])
        out.append({"run": f"LM {k} path, all {len(L)} samples (to convergence)", "path": k,
                    "time_s": min(times[k]), "time_median_s": float(np.median(times[k])), "times_s": times[k],
                    "iterations": cal.n_iter_, "train_rmse_mm": cal.train_rmse_, "target_s": 1.0,
                    "split_train_rmse_mm": split.train_rmse_, "split_heldout_rmse_mm": -split.score(q[te], L[te]),
                    "split_iterations": split.n_iter_, "theta": cal.theta_.tolist()})
    out[1]["ratio_legacy_over_current"] = out[1]["time_s"] / out[0]["time_s"]
    return out


def main(repeats: int = 5) -> dict:
    robot = get("abb_irb120")
    data = load_robotcali()
    q, L = data.q, data.L
    warnings.simplefilter("ignore", IdentifiabilityWarning)
    load_before = os.getloadavg()
    rows = []

    # LM, default settings (the 20 identifiable parameters): current vs legacy evaluation path
    lm_rows = lm_side_by_side(robot, q, L, repeats)
    rows += lm_rows
    lm = GeometricCalibrator(robot, measurement="distance", method="lm", priors=False).fit(q, L)  # the LM path
    h = np.asarray(lm.history_["rmse"])
    ts = np.asarray(lm.history_["time_s"])
    k99 = int(np.argmax(h <= 1.01 * h[-1]))  # first iteration within 1 % of the final RMSE
    rows.append({"run": "LM default, time to within 1% of its final RMSE", "time_s": float(ts[k99]),
                 "iterations": k99, "train_rmse_mm": float(h[k99]), "target_s": 1.0})
    t = time.perf_counter()
    relin = GeometricCalibrator(robot, measurement="distance", method="lm", relinearize=2, priors=False).fit(q, L)
    rows.append({"run": "LM re-linearised (frees near-redundant parameters)", "time_s": time.perf_counter() - t,
                 "iterations": relin.n_iter_, "train_rmse_mm": relin.train_rmse_})
    t = time.perf_counter()
    box = GeometricCalibrator(robot, measurement="distance", method="lm", bounds="box", priors=False).fit(q, L)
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

    load_after = os.getloadavg()
    print(f"robocal {__version__}, python {sys.version.split()[0]}, numpy {np.__version__}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs, load average {load_before[0]:.2f} before / {load_after[0]:.2f} after")
    print(f"LM rows: best of {repeats} fits each (current and legacy interleaved)")
    print(f"{'run':62s} {'time (s)':>10s} {'iter':>6s} {'RMSE mm':>8s} {'ratio':>8s}")
    for r in rows:
        ratio = r.get("ratio_loop_over_batched", r.get("ratio_legacy_over_current"))
        print(f"{r['run']:62s} {r['time_s']:10.4f} {str(r.get('iterations', '')):>6s} "
              f"{(format(r['train_rmse_mm'], '.3f') if 'train_rmse_mm' in r else ''):>8s} "
              f"{(format(ratio, '.1f' if ratio < 100 else '.0f') + 'x' if ratio is not None else ''):>8s}")
    cur, leg = lm_rows
    print(f"LM current vs legacy: train RMSE {cur['train_rmse_mm']:.10f} vs {leg['train_rmse_mm']:.10f} mm, "
          f"{cur['iterations']} vs {leg['iterations']} iterations, median {cur['time_median_s']:.3f} vs "
          f"{leg['time_median_s']:.3f} s; split(seed=0) train {cur['split_train_rmse_mm']:.10f} vs "
          f"{leg['split_train_rmse_mm']:.10f}, held-out {cur['split_heldout_rmse_mm']:.7f} vs "
          f"{leg['split_heldout_rmse_mm']:.7f} mm ({cur['split_iterations']} vs {leg['split_iterations']} iterations); "
          f"max |theta difference| {np.max(np.abs(np.subtract(cur['theta'], leg['theta']))):.3g}")
    res = {"rows": rows, "version": __version__, "numpy": np.__version__, "n_samples": int(len(L)),
           "loop_members_timed": n_loop, "lm_repeats": repeats, "cpu_count": os.cpu_count(),
           "loadavg_before": list(load_before), "loadavg_after": list(load_after)}
    write_json_atomic(OUT, res)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="fits per LM path; the best time is reported")
    main(ap.parse_args().repeats)
