"""Every ErrorCompensator model on one synthetic residual with a known noise floor.

A smooth residual (mm) of 6 joint angles (rad) plus 0.02 mm Gaussian noise,
1042 samples (the size of RobotCali), random 80/20 split. Each model is fitted
with its defaults (seed 002's 6-30-30-30-1 networks, 500 epochs, Adam
1e-3, mini-batches of 64, early stopping on 10 %) and scored on the held-out
20 %. The noise level is the best any model can reach. Two readings of seed
002's GNN are compared: the paper's layer ``act(D^-1 A H W + B)`` (no self
loops) and the same with a root weight for each node's own embedding
(``model_params={"root_weight": True}``).

Usage: ``python bench/compensators.py [--n 1042] [--noise 0.02]``. Writes
``bench/out/compensators.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np
import torch

torch.set_num_threads(1)

from robocal import __version__  # noqa: E402
from robocal.calibrate import ErrorCompensator  # noqa: E402
from robocal.report import write_json_atomic  # noqa: E402

MODELS = {
    "bp (mlp)": {"model": "mlp"},
    "resnn (resmlp)": {"model": "resmlp"},
    "gnn (seed reading)": {"model": "gnn"},
    "gnn + root weight": {"model": "gnn", "model_params": {"root_weight": True}},
    "dnn 6x13 relu": {"model": "dnn", "hidden": (13,) * 6, "activation": "relu", "init": "he"},
    "gp (matern+white)": {"model": "gp"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1042)
    ap.add_argument("--noise", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    q = rng.uniform(-1.5, 1.5, (args.n, 6))
    clean = 0.3 * np.sin(q[:, 0] + q[:, 1]) + 0.2 * np.cos(2 * q[:, 2]) * q[:, 3] + 0.1 * q[:, 4] ** 2
    y = clean + args.noise * rng.normal(size=args.n)
    perm = rng.permutation(args.n)
    n_te = args.n // 5
    te, tr = perm[:n_te], perm[n_te:]
    rows = []
    for label, kw in MODELS.items():
        t0 = time.perf_counter()
        est = ErrorCompensator(seed=args.seed, **kw).fit(q[tr], y[tr])
        fit_s = time.perf_counter() - t0
        p = est.predict(q[te])
        rows.append({"model": label, "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()},
                     "rmse_mm": float(np.sqrt(np.mean((p - y[te]) ** 2))),
                     "rmse_vs_clean_mm": float(np.sqrt(np.mean((p - clean[te]) ** 2))),
                     "fit_s": fit_s, "epochs_run": est.history_.get("n_epochs")})
    print(f"{args.n} samples, held-out {n_te}, noise {args.noise} mm (the floor); target std {y.std():.3f} mm")
    head = f"{'model':<20} {'held-out RMSE mm':>16} {'x noise':>8} {'RMSE vs clean':>13} {'fit s':>7}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['model']:<20} {r['rmse_mm']:>16.4f} {r['rmse_mm'] / args.noise:>7.2f}x "
              f"{r['rmse_vs_clean_mm']:>13.4f} {r['fit_s']:>7.1f}")
    out = {"benchmark": "compensators", "version": __version__, "n": args.n, "noise_mm": args.noise,
           "seed": args.seed, "target_std_mm": float(y.std()), "rows": rows}
    path = Path(__file__).resolve().parent / "out" / "compensators.json"
    write_json_atomic(path, out)
    print(f"wrote {path.relative_to(Path(__file__).resolve().parent.parent)}")


if __name__ == "__main__":
    main()
