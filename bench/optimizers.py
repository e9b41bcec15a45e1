"""Optimizer benchmark: every registry method, seed 000's PSO comparisons, and peers.

Runs, in one process (peers in their own environment, driven by subprocess):

1. every method of ``robocal.optim`` on 30-D Rastrigin and on a shifted
   Rastrigin (optimum away from the origin), population 50, 200 iterations,
   10 seeds: median and IQR of the best loss, wall time, evaluations;
2. seed 000's four inertia strategies of the improved PSO;
3. seed 000's figures 4 and 8 (standard PSO vs improved PSO vs improved
   PSO-GA) as a convergence plot of medians over seeds:
   ``bench/out/optimizers_convergence.png``;
4. peers on the same functions, population and iterations: mealpy's PSO,
   GA, ACOR and OOA, and pyswarms' GlobalBestPSO, with wall-time-per-
   evaluation ratios and best-loss comparisons. The peers live in a
   separate environment (``sh bench/peers/setup.sh`` creates
   ``.venv-peers``; or point ``--peers-python`` / env ``ROBOCAL_PEERS_PYTHON``
   at one); when it is absent they are skipped, and the report says so.

Usage::

    python bench/optimizers.py            # full size (about 10 minutes with peers)
    python bench/optimizers.py --quick    # 3 seeds, 50 iterations
    python bench/optimizers.py --no-peers

Writes ``bench/out/optimizers.json`` and the PNG (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np
from scipy.stats import mannwhitneyu

from robocal.optim import Problem, functions, minimize, names
from robocal.optim.pso import INERTIA_STRATEGIES
from robocal.report import save_figure_atomic, write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out"
LB, UB = -5.12, 5.12
#: timing repeats (same seed, fastest time kept) for the close pyswarms comparison, on both sides
TIMING_REPEATS = 3
PAIRS = [  # (peer, our method, our extra params so that evaluations per iteration match)
    ("mealpy.PSO", "pso", {}),
    ("mealpy.GA", "ga", {}),
    ("mealpy.ACOR", "acor", {"n_ants": 25}),  # mealpy samples 25 ants per epoch
    ("mealpy.OOA", "ooa", {}),
    ("pyswarms.GlobalBestPSO", "pso", {}),
    ("pyswarms.GlobalBestPSO", "pso", {"boundary": "periodic"}),  # pyswarms' own boundary rule
]


def stats(v) -> dict:
    v = np.asarray(v, float)
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
            "min": float(v.min()), "max": float(v.max())}


def rastrigin_residuals(shift):
    """Residual form for 'lm': r_j = sqrt(x_j^2 - 10 cos(2 pi x_j) + 10) >= 0, sum r^2 = Rastrigin."""
    def r(x):
        z = x - shift
        return np.sqrt(np.maximum(z * z - 10.0 * np.cos(2.0 * np.pi * z) + 10.0, 0.0))
    return r


def make_problems(dim: int) -> dict:
    shift = np.random.default_rng(2026).uniform(-3.0, 3.0, dim)
    zero = np.zeros(dim)
    return {
        "rastrigin": (Problem(functions.rastrigin, np.full(dim, LB), np.full(dim, UB),
                              residuals=rastrigin_residuals(zero), name="rastrigin"), zero),
        "shifted_rastrigin": (Problem(functions.shifted(functions.rastrigin, shift), np.full(dim, LB),
                                      np.full(dim, UB), residuals=rastrigin_residuals(shift),
                                      name="shifted_rastrigin"), shift),
    }


def mw_p(a, b) -> float:
    """Two-sided Mann-Whitney U p-value of two samples of best losses (nan if degenerate)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if np.all(a == a[0]) and np.all(b == a[0]):
        return float("nan")
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def run_ours(prob, method, pop, iters, seeds, repeats=1, **params):
    """Run ``method`` once per seed (``repeats`` times for timing: same seed, same result, fastest time kept)."""
    runs = []
    for s in seeds:
        times = []
        for _ in range(repeats):
            if method == "lm":  # one random start per seed, the evaluation budget of a PSO run
                x0 = np.random.default_rng(s).uniform(prob.lb, prob.ub)
                res = minimize(prob, "lm", max_evals=pop * (iters + 1), x0=x0)
            else:
                res = minimize(prob, method, pop_size=pop, max_iter=iters, seed=s, **params)
            times.append(res.time_s)
        runs.append({"seed": int(s), "best": res.fun, "time_s": min(times), "n_evals": res.n_evals,
                     "history": res.history.best.tolist()})
    return runs


def summarise(runs) -> dict:
    t = [r["time_s"] for r in runs]
    ev = [r["n_evals"] for r in runs]
    return {"best": stats([r["best"] for r in runs]), "bests": [r["best"] for r in runs], "time_s": stats(t),
            "n_evals": int(np.median(ev)), "us_per_eval": float(np.median(np.array(t) / np.array(ev)) * 1e6),
            "us_per_eval_min": float(np.min(np.array(t) / np.array(ev)) * 1e6)}


def find_peers_python(arg: str | None) -> str | None:
    cand = arg or os.environ.get("ROBOCAL_PEERS_PYTHON") or str(ROOT / ".venv-peers" / "bin" / "python")
    return cand if Path(cand).is_file() else None


def run_peers(py, dim, shift, pop, iters, seeds, peers, check_points, timeout):
    job = {"dim": dim, "lb": LB, "ub": UB, "shift": np.asarray(shift).tolist(), "pop": pop, "iters": iters,
           "seeds": list(map(int, seeds)), "peers": peers, "check_points": check_points.tolist(),
           "repeats": {p: TIMING_REPEATS for p in peers if p.startswith("pyswarms")}}
    proc = subprocess.run([py, str(ROOT / "bench" / "peers" / "run_peers.py")], input=json.dumps(job),
                          capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}")
    return json.loads(proc.stdout)


def convergence_plot(curves: dict, iters: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    labels = {"pso": "standard PSO", "ipso": "improved PSO", "psoga": "improved PSO-GA"}
    for ax, (fname, per_method) in zip(axes, curves.items()):
        for m, H in per_method.items():
            H = np.asarray(H)
            med = np.median(H, axis=0)
            q25, q75 = np.percentile(H, [25, 75], axis=0)
            x = np.arange(H.shape[1])
            ax.plot(x, med, label=labels.get(m, m))
            ax.fill_between(x, q25, q75, alpha=0.2)
        ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel("best loss (median, IQR band)")
        ax.set_title(f"30-D {fname.replace('_', ' ')}")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"seed 000 figs. 4 and 8: PSO vs improved PSO vs PSO-GA (pop 50, {iters} iterations, "
                 f"{H.shape[0]} seeds)")
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)


def fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 seeds, 50 iterations")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--pop", type=int, default=50)
    ap.add_argument("--dim", type=int, default=30)
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--peers-python", default=None)
    ap.add_argument("--methods", default=None, help="comma-separated subset of the registry")
    a = ap.parse_args(argv)
    n_seeds = a.seeds or (3 if a.quick else 10)
    iters = a.iters or (50 if a.quick else 200)
    seeds = list(range(n_seeds))
    pop, dim = a.pop, a.dim
    methods = a.methods.split(",") if a.methods else names()
    problems = make_problems(dim)
    t_start = time.perf_counter()
    out = {"config": {"dim": dim, "pop": pop, "iters": iters, "seeds": seeds, "bounds": [LB, UB],
                      "shift": problems["shifted_rastrigin"][1].tolist(), "quick": a.quick},
           "registry": {}, "ipso_strategies": {}, "peers": {}, "python": sys.version.split()[0]}

    # 1. every registry method ------------------------------------------------------------
    curves = {f: {} for f in problems}
    print(f"\n== registry on {dim}-D Rastrigin, pop {pop}, {iters} iterations, {n_seeds} seeds ==")
    print(f"{'method':8s} {'function':18s} {'median best':>12s} {'IQR':>10s} {'q25':>10s} {'q75':>10s} "
          f"{'evals':>7s} {'time s':>8s} {'us/eval':>8s}")
    for m in methods:
        out["registry"][m] = {}
        for fname, (prob, _) in problems.items():
            runs = run_ours(prob, m, pop, iters, seeds)
            s = summarise(runs)
            out["registry"][m][fname] = {**s, "runs": [{k: r[k] for k in ("seed", "best", "time_s", "n_evals")}
                                                       for r in runs]}
            if m in ("pso", "ipso", "psoga"):
                curves[fname][m] = [r["history"] for r in runs]
            b = s["best"]
            print(f"{m:8s} {fname:18s} {fmt(b['median']):>12s} {fmt(b['iqr']):>10s} {fmt(b['q25']):>10s} "
                  f"{fmt(b['q75']):>10s} {s['n_evals']:7d} {s['time_s']['median']:8.3f} {s['us_per_eval']:8.2f}")

    # 2. seed 000's inertia strategies --------------------------------------------------------
    print("\n== improved PSO: inertia strategies (seed 000), median best loss ==")
    for strat in INERTIA_STRATEGIES:
        out["ipso_strategies"][strat] = {}
        row = []
        for fname, (prob, _) in problems.items():
            runs = run_ours(prob, "ipso", pop, iters, seeds, strategy=strat)
            s = summarise(runs)
            out["ipso_strategies"][strat][fname] = {"best": s["best"]}
            row.append(f"{fname}={fmt(s['best']['median'])} (IQR {fmt(s['best']['iqr'])})")
        print(f"  {strat:12s} " + "  ".join(row))

    # 3. convergence plot ---------------------------------------------------------------------
    if all(k in curves[f] for f in curves for k in ("pso", "ipso", "psoga")):
        png = OUT / "optimizers_convergence.png"
        convergence_plot(curves, iters, png)
        out["convergence_png"] = str(png.relative_to(ROOT))
        med = {f: {m: float(np.median(np.asarray(h)[:, -1])) for m, h in c.items()} for f, c in curves.items()}
        it20 = {f: {m: float(np.median(np.asarray(h)[:, min(20, iters)])) for m, h in c.items()}
                for f, c in curves.items()}
        out["convergence_medians"] = {"final": med, "iteration_20": it20}
        print(f"\nconvergence plot: {png.relative_to(ROOT)}")
        for f in curves:
            print(f"  {f}: median best at iteration 20: " + ", ".join(f"{m}={fmt(v)}" for m, v in it20[f].items()))

    # 4. peers --------------------------------------------------------------------------------
    py = None if a.no_peers else find_peers_python(a.peers_python)
    if py is None:
        why = "--no-peers given" if a.no_peers else (
            "peers environment not found (run `sh bench/peers/setup.sh` or pass --peers-python)")
        print(f"\n== peers SKIPPED: {why} ==")
        out["peers"] = {"skipped": why}
    else:
        print(f"\n== peers (same function, pop {pop}, {iters} iterations, {n_seeds} seeds) ==")
        print(f"{'peer':24s} {'ours':10s} {'function':18s} {'peer med':>10s} {'ours med':>10s} {'no worse':>8s} {'MW p':>6s} "
              f"{'peer us/ev':>10s} {'ours us/ev':>10s} {'speed x':>8s} {'(median)':>8s} {'ev peer/ours':>13s}")
        check = np.random.default_rng(1).uniform(LB, UB, (4, dim))
        peer_names = list(dict.fromkeys(p for p, _, _ in PAIRS))
        for fname, (prob, shift) in problems.items():
            try:
                res = run_peers(py, dim, shift, pop, iters, seeds, peer_names, check, timeout=3000)
            except Exception as exc:  # environment broken: report and skip
                print(f"  peers SKIPPED on {fname}: {exc}")
                out["peers"][fname] = {"skipped": str(exc)}
                continue
            ours_check = prob.f(check)
            if not np.allclose(ours_check, res["check_values"], rtol=1e-12, atol=1e-9):
                raise SystemExit("peer objective differs from ours: benchmark invalid")
            out["peers"]["versions"] = res["versions"]
            out["peers"][fname] = {}
            for peer, mine, extra in PAIRS:
                key = peer + ("+" + ",".join(f"{k}={v}" for k, v in extra.items()) if extra else "")
                if peer in res.get("errors", {}):
                    print(f"  {peer:24s} SKIPPED: {res['errors'][peer]}")
                    out["peers"][fname][key] = {"skipped": res["errors"][peer]}
                    continue
                pr = res["runs"][peer]
                ps = summarise(pr)
                # ours re-run here, next to the peer run, so both are timed under similar machine load
                reps = TIMING_REPEATS if peer.startswith("pyswarms") else 1
                os_ = summarise(run_ours(prob, mine, pop, iters, seeds, repeats=reps, **extra))
                # per-evaluation time ratio from the fastest of the seeds on each side: on a shared
                # machine the minimum is the least disturbed by other load (the median ratio is kept too)
                speed = ps["us_per_eval_min"] / os_["us_per_eval_min"]
                speed_med = ps["us_per_eval"] / os_["us_per_eval"]
                no_worse = os_["best"]["median"] <= ps["best"]["median"]
                p_mw = mw_p(os_["bests"], ps["bests"])
                out["peers"][fname][key] = {"peer_name": peer, "ours": mine, "ours_params": extra, "peer": ps, "ours_summary": os_,
                                             "speedup_per_eval": speed, "speedup_per_eval_median": speed_med,
                                             "no_worse_median": bool(no_worse),
                                             "mann_whitney_p": p_mw,
                                             "peer_runs": pr}
                print(f"  {peer:24s} {mine + ('*' if extra else ''):10s} {fname:18s} {fmt(ps['best']['median']):>10s} "
                      f"{fmt(os_['best']['median']):>10s} {str(no_worse):>8s} {p_mw:6.3f} {ps['us_per_eval_min']:10.2f} "
                      f"{os_['us_per_eval_min']:10.2f} {speed:8.1f} {speed_med:8.1f} {ps['n_evals'] / os_['n_evals']:13.2f}")
        print("  (* acor with n_ants=25 to match mealpy's 25 samples per epoch; pso* with boundary='periodic',"
              " pyswarms' default rule; pyswarms runs with pso's w, c1, c2 and velocity clamp; mealpy with its defaults;"
              " MW p: two-sided Mann-Whitney U on the per-seed best losses; us/ev and speed x from the fastest seed"
              " of each side, (median) from the median seeds; pyswarms pairs: fastest of 3 repeats per seed on both sides)")
    out["total_time_s"] = time.perf_counter() - t_start
    write_text_atomic(OUT / "optimizers.json", json.dumps(out, indent=1))
    print(f"\nwrote {(OUT / 'optimizers.json').relative_to(ROOT)} in {out['total_time_s']:.0f} s")
    return out


if __name__ == "__main__":
    main()
