"""Geometric + learned compensation and the closed loop on the IRB 120 compliance twin (robocal reproduce twin).

Scenario (``robocal.experiments.twin_closed_loop.SCENARIO``): DH errors
+-0.5 mm / +-0.2 deg, joint compliance 1e-5 rad/(N m) under gravity and the
rated 3 kg payload (0.31 mm RMS tool deflection), laser-tracker noise 0.02 mm
per coordinate (noise level = 3-D RMSE of the injected noise, about 0.035 mm),
LHS joint poses. Side by side in one process, per twin seed:

* held-out RMSE of measured minus model: nominal, geometric (LM), and
  geometric + each learned model (GP and MLP; in the tracker frame or in the
  joint-1 frame; one model for x, y, z or one per component);
* closed loop: targets = nominal tool positions of held-out q (tracker
  frame); landing RMSE of the TRUE tool (noise-free) and of the tracker
  measurement, open loop (nominal commands), geometric-corrected and
  geometric + learned corrected commands; also ErrorCompensator.compensate
  itself for the tracker-frame GP.

Usage: ``python bench/twin_compensation.py [--n-train 500] [--n-test 1000] [--seeds 0 1 2]``.
Writes ``bench/out/twin_compensation.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

torch.set_num_threads(1)

from robocal import __version__  # noqa: E402
from robocal.experiments.twin_closed_loop import run_twin_compensation  # noqa: E402
from robocal.report.io import write_json_atomic  # noqa: E402

MLP = dict(model="mlp", hidden=(30, 30, 30), epochs=500, lr=3e-3, batch_size=64, patience=100)
MODELS = {
    "gp joint1 per-output": dict(model="gp", frame="joint1", per_output=True, gp_subsample=250),
    "gp joint1 shared": dict(model="gp", frame="joint1", per_output=False, gp_subsample=250),
    "gp tracker shared": dict(model="gp", frame="instrument", per_output=False, gp_subsample=250),
    "mlp joint1": dict(frame="joint1", per_output=False, **MLP),
    "mlp tracker": dict(frame="instrument", per_output=False, **MLP),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-train", type=int, default=500)
    ap.add_argument("--n-test", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    runs = []
    t0 = time.perf_counter()
    for seed in args.seeds:
        r = run_twin_compensation(n_train=args.n_train, n_test=args.n_test, models=MODELS, seed=seed,
                                  check_library_compensate=True)
        runs.append(r)
        noise = r["noise_rmse_mm"]
        print(f"\nseed {seed}: n_train {args.n_train}, n_test {args.n_test}; noise level {noise:.4f} mm "
              f"(3-D RMSE of the injected noise); compliance deflection {r['compliance_deflection_rmse_mm']:.3f} mm "
              f"RMS, of which payload {r['payload_part_rmse_mm']:.3f} mm")
        print(f"  {'held-out (measured - model)':34s} {'RMSE mm':>9s} {'x noise':>8s} {'noise-free':>10s} "
              f"{'fit s':>6s}")
        for name, h in r["held_out"].items():
            label = name if name in ("nominal", "geometric") else "geometric + " + name
            nf = f"{h['noise_free_rmse_mm']:10.4f}" if "noise_free_rmse_mm" in h else " " * 10
            ft = f"{h['fit_time_s']:6.1f}" if "fit_time_s" in h else ""
            print(f"  {label:34s} {h['rmse_mm']:9.4f} {h['ratio_to_noise']:8.2f} {nf} {ft}")
        print(f"  {'closed loop (landing - target), converged targets':54s} {'true mm':>8s} {'x noise':>8s} "
              f"{'meas mm':>8s} {'x noise':>8s} {'true max':>8s} {'conv':>5s} {'all mm':>8s} {'x noise':>8s}")
        for name, c in r["closed_loop"].items():
            label = {"open_loop_nominal": "open loop (nominal commands)", "geometric": "geometric"}.get(
                name, "geometric + " + name)
            print(f"  {label:54s} {c['true_rmse_mm']:8.4f} {c['true_ratio_to_noise']:8.2f} "
                  f"{c['measured_rmse_mm']:8.4f} {c['measured_ratio_to_noise']:8.2f} {c['true_max_mm']:8.3f} "
                  f"{c['n_converged']:5d} {c['all_true_rmse_mm']:8.4f} {c['all_true_ratio_to_noise']:8.2f}")
    keys = list(runs[0]["held_out"])
    summary = {"held_out_ratio_to_noise": {k: [r["held_out"][k]["ratio_to_noise"] for r in runs] for k in keys},
               "closed_loop_true_ratio_to_noise": {k: [r["closed_loop"][k]["true_ratio_to_noise"] for r in runs]
                                                   for k in runs[0]["closed_loop"]},
               "closed_loop_measured_ratio_to_noise": {k: [r["closed_loop"][k]["measured_ratio_to_noise"]
                                                           for r in runs] for k in runs[0]["closed_loop"]},
               "closed_loop_all_targets_true_ratio_to_noise": {k: [r["closed_loop"][k]["all_true_ratio_to_noise"]
                                                                   for r in runs] for k in runs[0]["closed_loop"]},
               "closed_loop_unconverged_targets": {k: [r["closed_loop"][k]["n_targets"]
                                                           - r["closed_loop"][k]["n_converged"] for r in runs]
                                                       for k in runs[0]["closed_loop"]}}
    print("\nratios to the noise level over seeds " + " ".join(map(str, args.seeds)) + " (mean [min, max]):")
    for title, d in summary.items():
        print(f"  {title}")
        for k, v in d.items():
            print(f"    {k:50s} {np.mean(v):7.2f} [{np.min(v):.2f}, {np.max(v):.2f}]")
    out = Path(__file__).resolve().parent / "out" / "twin_compensation.json"
    write_json_atomic(out, {"robocal_version": __version__, "args": vars(args), "summary": summary, "runs": runs,
                            "time_s": time.perf_counter() - t0})
    print(f"\nwrote {out.relative_to(Path(__file__).resolve().parents[1])} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
