"""Geometric + learned compensation and the closed loop on the IRB 120 compliance twin (robocal reproduce twin).

Scenario (the one of ``robocal reproduce twin``, repeated below as ``SCENARIO``):
DH errors +-0.5 mm / +-0.2 deg, joint compliance 1e-5 rad/(N m) under gravity
and the rated 3 kg payload (0.31 mm RMS tool deflection), laser-tracker noise
0.02 mm per coordinate (noise level = 3-D RMSE of the injected noise, about
0.035 mm), LHS joint poses; the same seeds as the experiment, so the
"gp joint1 per-output" rows of seed 0 at the default sizes are the published
ones. Side by side in one process, per twin seed, with library calls only
(``make_twin``, ``GeometricCalibrator``, ``ResidualModel``,
``fixed_point_commands``, ``ErrorCompensator.compensate``, ``landing_stats``):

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
import warnings
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np
from threadpoolctl import threadpool_limits

from robocal import __version__
from robocal.calibrate import GeometricCalibrator, ResidualModel
from robocal.calibrate.compensate import fixed_point_commands
from robocal.errors import ConvergenceWarning
from robocal.nn import torch_threads
from robocal.report import landing_stats, rmse
from robocal.report.io import write_json_atomic
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

#: the twin scenario of ``robocal reproduce twin`` (its Config defaults)
SCENARIO = {"robot": "abb_irb120", "dh_error_mm": 0.5, "dh_error_deg": 0.2, "compliance_rad_per_nm": 1e-5,
            "payload_kg": 3.0, "noise_mm": 0.02, "margin": 0.05}
TOL = 1e-4  # closed-loop tolerance on the predicted landing, mm

GP = {"gp_subsample": 250}
MLP = {"hidden": (30, 30, 30), "epochs": 500, "lr": 3e-3, "batch_size": 64, "patience": 100}
MODELS = {
    "gp joint1 per-output": dict(model="gp", frame="joint1", per_output=True, compensator_params=GP),
    "gp joint1 shared": dict(model="gp", frame="joint1", per_output=False, compensator_params=GP),
    "gp tracker shared": dict(model="gp", frame="instrument", per_output=False, compensator_params=GP),
    "mlp joint1": dict(model="mlp", frame="joint1", per_output=False, compensator_params=MLP),
    "mlp tracker": dict(model="mlp", frame="instrument", per_output=False, compensator_params=MLP),
}


def twin_run(seed: int, n_train: int, n_test: int) -> dict:
    """One twin seed: held-out and closed-loop numbers for nominal, geometric and every model of MODELS."""
    robot = get(SCENARIO["robot"])
    kw = dict(dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"], measurement="position",
              noise_mm=SCENARIO["noise_mm"], seed=seed)
    twin = make_twin(robot, compliance=SCENARIO["compliance_rad_per_nm"], payload_kg=SCENARIO["payload_kg"], **kw)
    rigid = make_twin(robot, compliance=0.0, payload_kg=0.0, **kw)
    q = sample_joints(robot, n_train, seed=seed + 1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, n_test, seed=seed + 2, margin=SCENARIO["margin"])
    y = twin.measure(q, seed=seed + 3)
    yh, nh = twin.measure(qh, seed=seed + 4, return_noise=True)
    noise = rmse(nh)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the identifiability warning (9 fixed parameters) is expected here
        cal = GeometricCalibrator(robot, measurement="position", method="lm").fit(q, y)
    res = cal.residuals(q, y)
    true_h = twin.true_values(qh)
    geo = cal.predict(qh)

    def held(pred):
        r = landing_stats(yh - pred)["rmse"]
        return {"rmse_mm": r, "ratio_to_noise": r / noise, "noise_free_rmse_mm": rmse(true_h - pred)}

    targets = twin.nominal.replace(base=twin.true.base).position(qh)

    def landing(qc, s, conv=None):
        meas, n_l = twin.measure(qc, seed=s, return_noise=True)
        e = twin.true_values(qc) - targets
        ok = np.ones(len(qc), bool) if conv is None else np.asarray(conv, bool)
        st = landing_stats(e[ok], allow_empty=True)
        meas_rmse = landing_stats((meas - targets)[ok], allow_empty=True)["rmse"]
        all_rmse = landing_stats(e)["rmse"]
        return {"true_rmse_mm": st["rmse"], "true_ratio_to_noise": st["rmse"] / noise, "true_max_mm": st["max"],
                "measured_rmse_mm": meas_rmse,
                "measured_ratio_to_noise": meas_rmse / landing_stats(n_l[ok], allow_empty=True)["rmse"],
                "n_targets": len(qc), "n_converged": int(ok.sum()), "all_true_rmse_mm": all_rmse,
                "all_true_ratio_to_noise": all_rmse / noise}

    out_held = {"nominal": {k: v for k, v in held(cal.predict_nominal(qh)).items() if k != "noise_free_rmse_mm"},
                "geometric": held(geo)}
    loop = {"open_loop_nominal": landing(qh, seed + 5)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as n_converged
        qg, ig = fixed_point_commands(cal.robot_, targets, qh, lambda qq: np.zeros((len(qq), 3)), tol=TOL)
        loop["geometric"] = landing(qg, seed + 6, ig["converged"])
        for i, (name, mk) in enumerate(MODELS.items()):
            m = ResidualModel(base_rotation=np.asarray(cal.robot_.base)[:3, :3], seed=seed, **mk).fit(q, res)
            out_held[name] = {**held(geo + m.predict(qh)), "fit_time_s": m.fit_time_s_}
            qc, ic = m.compensate(cal.robot_, targets, q0=qh, tol=TOL, return_info=True)
            loop[name] = landing(qc, seed + 7 + i, ic["converged"])
            if mk["frame"] == "instrument" and not mk["per_output"] and mk["model"] == "gp":
                ql, il = m.estimators_[0].compensate(cal.robot_, targets, q0=qh, tol=TOL, return_info=True)
                loop[name + " (ErrorCompensator.compensate)"] = landing(ql, seed + 7 + i, il["converged"])
    return {"seed": seed, "noise_rmse_mm": noise,
            "compliance_deflection_rmse_mm": rmse(twin.base_frame_positions(qh) - rigid.base_frame_positions(qh)),
            "payload_part_rmse_mm": rmse(twin.base_frame_positions(qh) - twin.base_frame_positions(qh, payload_kg=0.0)),
            "held_out": out_held, "closed_loop": loop}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-train", type=int, default=500)
    ap.add_argument("--n-test", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    runs = []
    t0 = time.perf_counter()
    for seed in args.seeds:
        with threadpool_limits(limits=1), torch_threads(1):  # small dense algebra: one thread is fastest
            r = twin_run(seed, args.n_train, args.n_test)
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
    loops = list(runs[0]["closed_loop"])
    summary = {"held_out_ratio_to_noise": {k: [r["held_out"][k]["ratio_to_noise"] for r in runs] for k in keys},
               "closed_loop_true_ratio_to_noise": {k: [r["closed_loop"][k]["true_ratio_to_noise"] for r in runs]
                                                   for k in loops},
               "closed_loop_measured_ratio_to_noise": {k: [r["closed_loop"][k]["measured_ratio_to_noise"]
                                                           for r in runs] for k in loops},
               "closed_loop_all_targets_true_ratio_to_noise": {k: [r["closed_loop"][k]["all_true_ratio_to_noise"]
                                                                   for r in runs] for k in loops},
               "closed_loop_unconverged_targets": {k: [r["closed_loop"][k]["n_targets"]
                                                       - r["closed_loop"][k]["n_converged"] for r in runs]
                                                   for k in loops}}
    print("\nratios to the noise level over seeds " + " ".join(map(str, args.seeds)) + " (mean [min, max]):")
    for title, d in summary.items():
        print(f"  {title}")
        for k, v in d.items():
            print(f"    {k:50s} {np.mean(v):7.2f} [{np.min(v):.2f}, {np.max(v):.2f}]")
    out = Path(__file__).resolve().parent / "out" / "twin_compensation.json"
    write_json_atomic(out, {"robocal_version": __version__, "args": vars(args), "scenario": SCENARIO,
                            "models": MODELS, "summary": summary, "runs": runs, "time_s": time.perf_counter() - t0})
    print(f"\nwrote {out.relative_to(Path(__file__).resolve().parents[1])} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
