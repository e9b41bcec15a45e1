"""One AMPSO generation of 20 GNN candidates: trained batched against one after another.

Seed 002 tunes its chain GNN with AMPSO: every particle is a set of
hyperparameters (h1, h2, h3, learning rate, activation, initialisation), and
its fitness is the held-out RMSE of a GNN trained with them. This benchmark
takes one real AMPSO generation (``robocal.optim.get("ampso")``, ask -> 20
particles), decodes it into 20 different GNNs, and trains them, in one process
and on the same data:

* ``sequential``: :func:`robocal.nn.train_candidates_sequential`, the shared
  training loop :func:`robocal.nn.train` once per candidate;
* ``batched``: :func:`robocal.nn.train_candidates`, all 20 in one training
  loop: zero-padded parameter stacks holding every activation family (the
  default ``n_buckets="auto"`` splits the 20 into a few width buckets by a
  cost model; the ``stacks`` column says how many), hand-written batched
  forward and backward passes and one Adam update for all candidates.

Both arms use the same seeds, so they must reach the same networks; the table
shows the largest prediction difference next to the wall times. The
generation's fitnesses are then told to AMPSO. Two training settings are run:
mini-batches of 64 (the library default) and full batch.

Data: 6 joint angles (rad) and a smooth residual (mm) plus noise, at two
sizes: 200 samples (one case of seed 002's protocol: 200-sample subsets,
80/20) and 800 (about the whole RobotCali set); 80 % trains.
Usage: ``python bench/tuning.py [--epochs 100] [--pop 20] [--n 200,800] [--repeat 3] [--buckets auto]
[--dtype float32] [--scaling]``.
Both arms use the same number of torch threads (2, the project machine's cores, unless
``ROBOCAL_BENCH_THREADS`` says otherwise). Times are the minimum over ``--repeat`` interleaved runs (the machine is shared);
the median ratio is printed too.
Writes ``bench/out/tuning.json`` (``tuning_float64.json`` with ``--dtype float64``).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np
import torch

#: both arms run with the same number of torch threads: the project's 2 cores by default
#: (ROBOCAL_BENCH_THREADS=1 for the single-thread comparison). Small networks trained one after
#: another do not get faster with more threads; the stacked candidates do.
THREADS = int(os.environ.get("ROBOCAL_BENCH_THREADS", "2"))
torch.set_num_threads(THREADS)

from robocal import __version__  # noqa: E402
from robocal import optim  # noqa: E402
from robocal.report import write_json_atomic  # noqa: E402
from robocal.nn import (AMPSO_BOUNDS, Candidate, TrainConfig, decode_ampso, train_candidates,  # noqa: E402
                        train_candidates_sequential)


def residual_data(n: int, seed: int = 0):
    """Joint angles q (n, 6) rad and a smooth residual (n,) mm with 0.02 mm noise."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi / 2, np.pi / 2, (n, 6))
    y = (0.3 * np.sin(q[:, 0] + q[:, 1]) + 0.2 * np.cos(2 * q[:, 2]) * q[:, 3] + 0.1 * q[:, 4] ** 2
         - 0.15 * np.sin(q[:, 5]) + 0.02 * rng.normal(size=n))
    return q, y


def _scaling(seed: int) -> dict:
    """Milliseconds per Adam step (mini-batch 64, 640 samples): one network vs width, one stack vs K."""
    q, y = residual_data(800, seed)
    cfg = TrainConfig(epochs=20, batch_size=64, patience=None, val_fraction=0.2)
    steps = cfg.epochs * 10
    one, stack = {}, {}
    for w in (5, 20, 40):
        c = [Candidate((w, w, w), lr=1e-3, activation="tanh", seed=0)]
        t0 = time.perf_counter()
        train_candidates_sequential("gnn", c, q, y, cfg, seed=seed)
        one[w] = 1e3 * (time.perf_counter() - t0) / steps
    for k in (1, 5, 10, 20):
        c = [Candidate((20, 20, 20), lr=1e-3, activation="tanh", seed=i) for i in range(k)]
        t0 = time.perf_counter()
        train_candidates("gnn", c, q, y, cfg, seed=seed)
        stack[k] = 1e3 * (time.perf_counter() - t0) / steps
    print("ms per Adam step, mini-batch 64 (incl. per-epoch validation):")
    print("  one network, widths w-w-w:   " + "  ".join(f"w={w}: {v:.2f}" for w, v in one.items()))
    print("  one stack of K 20-20-20 nets: " + "  ".join(f"K={k}: {v:.2f} ({v / k:.2f}/net)" for k, v in stack.items()))
    return {"ms_per_step_one_network_by_width": one, "ms_per_step_stack_by_K": stack}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--pop", type=int, default=20)
    ap.add_argument("--n", default="200,800", help="comma-separated dataset sizes (80 %% trains)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats per arm (min reported)")
    ap.add_argument("--settings", default="minibatch64,fullbatch")
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"],
                    help="training precision of both arms (float64: the arms agree to rounding, see max |dpred|)")
    ap.add_argument("--buckets", default="auto", type=lambda v: v if v == "auto" else int(v),
                    help="width buckets of the batched arm: 'auto' (cost model) or a count (1 = one stack)")
    ap.add_argument("--scaling", action="store_true",
                    help="also time one Adam step against width (one network) and against K (one stack)")
    args = ap.parse_args()

    lb, ub = AMPSO_BOUNDS
    problem = optim.Problem(lambda X: np.zeros(len(X)), lb, ub, name="gnn-hyperparameters")
    opt = optim.get("ampso")(problem, pop_size=args.pop, seed=args.seed)
    X = opt.ask()
    hps = [decode_ampso(row) for row in X]
    seeds = np.random.default_rng(args.seed + 1).integers(0, 2**31 - 1, size=len(hps))
    cands = [Candidate(tuple(h["hidden"]), lr=h["lr"], activation=h["activation"], init=h["init"], seed=int(s))
             for h, s in zip(hps, seeds)]

    settings = {"minibatch64": TrainConfig(epochs=args.epochs, batch_size=64, patience=None, dtype=args.dtype),
                "fullbatch": TrainConfig(epochs=args.epochs, batch_size=None, patience=None, dtype=args.dtype)}
    rows = []
    fitness = None
    for n in [int(v) for v in str(args.n).split(",")]:
        q, y = residual_data(n, args.seed)
        perm = np.random.default_rng(args.seed).permutation(n)
        n_test = n // 5
        te, tr = perm[:n_test], perm[n_test:]
        for name in [s.strip() for s in args.settings.split(",") if s.strip()]:
            cfg = settings[name]
            train_candidates("gnn", cands[:2], q[tr][:64], y[tr][:64], replace(cfg, epochs=2), seed=0)  # warm-up
            t_seq, t_bat = [], []
            for _ in range(args.repeat):  # interleaved repeats; the minimum is the least disturbed run
                t0 = time.perf_counter()
                seq = train_candidates_sequential("gnn", cands, q[tr], y[tr], cfg, seed=args.seed)
                t_seq.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                bat = train_candidates("gnn", cands, q[tr], y[tr], cfg, seed=args.seed, n_buckets=args.buckets)
                t_bat.append(time.perf_counter() - t0)
            diff = max(float(np.abs(a.predict(q[te]) - b.predict(q[te])).max()) for a, b in zip(seq, bat))
            rmse = np.array([float(np.sqrt(np.mean((b.predict(q[te])[:, 0] - y[te]) ** 2))) for b in bat])
            rows.append({"n_samples": n, "n_train": int(len(tr)), "setting": name, "epochs": cfg.epochs,
                         "batch_size": cfg.batch_size, "sequential_s": min(t_seq), "batched_s": min(t_bat),
                         "speedup": min(t_seq) / min(t_bat), "sequential_s_all": t_seq, "batched_s_all": t_bat,
                         "speedup_median": float(np.median(t_seq) / np.median(t_bat)),
                         "max_abs_prediction_diff_mm": diff, "stacks": bat[0].history["n_groups"],
                         "rmse_mm_min": float(rmse.min()), "rmse_mm_median": float(np.median(rmse)),
                         "rmse_mm_max": float(rmse.max())})
            if fitness is None:
                fitness = rmse
    opt.tell(X, fitness)

    print(f"One AMPSO generation: {args.pop} GNN candidates (6 nodes, widths {min(min(c.hidden) for c in cands)}.."
          f"{max(max(c.hidden) for c in cands)}), {args.epochs} epochs, {args.dtype}, {torch.get_num_threads()} thread(s) in both arms; min of {args.repeat} "
          "interleaved runs")
    head = (f"{'samples':>7} {'setting':<12} {'sequential s':>12} {'batched s':>10} {'speedup':>8} {'(median)':>8} "
            f"{'max |dpred| mm':>15} {'stacks':>6} {'RMSE mm min/med/max':>22}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['n_samples']:>7d} {r['setting']:<12} {r['sequential_s']:>12.2f} {r['batched_s']:>10.2f} "
              f"{r['speedup']:>7.1f}x {r['speedup_median']:>7.1f}x "
              f"{r['max_abs_prediction_diff_mm']:>15.2e} {r['stacks']:>6d} "
              f"{r['rmse_mm_min']:>7.3f}/{r['rmse_mm_median']:.3f}/{r['rmse_mm_max']:.3f}")
    print("fitness told to AMPSO: the first row's held-out RMSE; best so far "
          f"{opt.best_f:.4f} mm ({decode_ampso(opt.best_x)})")

    scaling = _scaling(args.seed) if args.scaling else None

    out = {"benchmark": "tuning", "scaling": scaling, "version": __version__, "python": platform.python_version(),
           "torch": torch.__version__, "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
           "n_samples": args.n, "pop": args.pop, "epochs": args.epochs, "seed": args.seed, "dtype": args.dtype,
           "buckets": args.buckets,
           "candidates": [{**h, "hidden": list(h["hidden"])} for h in hps], "rows": rows,
           "ampso_best_f_mm": float(opt.best_f), "ampso_best": {**decode_ampso(opt.best_x),
                                                               "hidden": list(decode_ampso(opt.best_x)["hidden"])}}
    name = "tuning.json" if args.dtype == "float32" else f"tuning_{args.dtype}.json"
    path = Path(__file__).resolve().parent / "out" / name
    write_json_atomic(path, out)
    print(f"wrote {path.relative_to(Path(__file__).resolve().parent.parent)}")


if __name__ == "__main__":
    main()
