"""Benchmark: seed 004's zero-shot 120 kg figure with and without a mass table (issue 24, lumped compliance).

Rebuilds the data of ``robocal.experiments.heavy_ooa_dnn`` (``HeavyLoadConfig()``,
seed 0) through the public API alone: the same ``heavy6`` twin (DH errors,
compliance 1.5e-7 rad/(N m) under 300/250/150/40/20/10 kg links at
``com_fraction``, the payload's centre (30, -20, -70) mm off the gripper point,
2e-4 rad backlash, 0.03 mm tracker noise), the same random streams, poses
(1500 training poses in the seed's box, 200 held-out targets) and noise draws,
and the same 1500 poses planned for the 120 kg prediction. The experiment's
own functions are not imported (the module is being refactored); the
constants below are its defaults.

Models, each fitted by LM on 60 kg measurements and asked for the 120 kg
landings from the payload mass alone (zero samples at 120 kg):

* ``masses``: today's physical model, ``GeometricCalibrator(measurement="base_position",
  compliance=True, backlash=True, link_masses=segment_inertials(robot, masses),
  payload_com=...)`` (the experiment's);
* ``masses_no_backlash``: the same without the backlash term (for reference);
* ``lumped``: ``compliance=True`` on the robot with no mass table (``compliance_model="auto"``
  picks the lumped model), the payload centre known, no backlash (the lumped
  model does not know the torques' signs, which the backlash term needs).

Pose sets: the seed's 1500 training poses; the 1500 poses the experiment
plans with the mass-table model (``plan_poses(..., criterion="I",
target_payload_kg=120)``); with ``--plan-lumped``, 1500 poses planned with the
lumped model (no masses anywhere in the pipeline). The first noise draw is the
experiment's (its table's figures); ``--repeats`` further noise draws give a
mean and spread.

Two loads (``--heavy-samples``, ``--heavy-draws``): each model refitted on the
seed's 1500 poses at 60 kg plus n samples drawn from the 120 kg pool (payload
per sample; the draws are this bench's own, the same for every model).

Measured (2 shared cores, 73 s; the experiment's noise draw, then the mean +- sd of 10 further draws), mm:
seed poses: masses 0.126 (0.095 +- 0.043), masses without backlash 0.577, lumped 0.419 (0.419 +- 0.002);
planned poses: masses 0.079 (0.072 +- 0.010), without backlash 0.153, lumped 0.421 (0.424 +- 0.002).
From one load the lumped model cannot predict another (a payload held by the last link is a heavier last
link: the compliances merge with the lumped terms and are fixed), so it predicts no load change (the 60 kg
network as is: 0.423). Two loads, median of 5 draws: n = 20: masses 0.049, masses without backlash 0.063,
lumped 0.058; n = 150: 0.047, 0.057, 0.055 (the lumped model has no backlash term).

Prints a table and writes ``bench/out/lumped_compliance.json``.
Run: ``.venv/bin/python bench/lumped_compliance.py [--repeats N] [--plan-lumped] [--candidates N]
[--heavy-samples 20,150] [--heavy-draws 5]``.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np
from threadpoolctl import threadpool_limits

from robocal import __version__
from robocal.calibrate import GeometricCalibrator, plan_poses, segment_inertials
from robocal.calibrate.poses import landing_errors, sample_box_poses
from robocal.errors import IdentifiabilityWarning
from robocal.kinematics.frames import pose_to_matrix
from robocal.kinematics.ik import ik_dls
from robocal.report import landing_stats, write_json_atomic
from robocal.robots import get
from robocal.simulate import make_twin

OUT = Path(__file__).resolve().parent / "out" / "lumped_compliance.json"

#: HeavyLoadConfig() defaults (robocal.experiments.heavy_ooa_dnn), the ones the data depend on
CFG = {"seed": 0, "tool_mm": (0.0, 0.0, 250.0), "box_mm": ((1600.0, -300.0, 900.0), (2000.0, 300.0, 1200.0)),
       "reference_rpy_deg": (180.0, 0.0, 0.0), "orientation_half_range_deg": 15.0, "base_payload_kg": 60.0,
       "heavy_payload_kg": 120.0, "n_train": 1500, "n_test": 200, "pool": 300, "dh_error_mm": 0.3,
       "dh_error_deg": 0.02, "compliance": 1.5e-7, "link_mass_kg": (300.0, 250.0, 150.0, 40.0, 20.0, 10.0),
       "noise_mm": 0.03, "com_fraction": (0.5, 0.4, 0.6, 0.35, 0.5, 0.6), "payload_com_mm": (30.0, -20.0, -70.0),
       "backlash_rad": 2e-4, "plan_candidates": 20000, "n_source_repeats": 3}


def _seeds(rng, n: int = 4096):
    return iter(int(v) for v in rng.integers(0, 2**31 - 1, size=n))


def setup(cfg=CFG):
    """The experiment's twin, poses, held-out targets and seed streams (its ``_setup``, public API only)."""
    ss = np.random.SeedSequence([cfg["seed"], 4])
    s_twin, s_pose, s_noise, _s_sub, _s_net, _s_more, s_phys, s_plan = (np.random.default_rng(c) for c in ss.spawn(8))
    robot = get("heavy6").replace(tool=np.asarray(cfg["tool_mm"], float))
    twin = make_twin(robot, dh_error_mm=cfg["dh_error_mm"], dh_error_deg=cfg["dh_error_deg"],
                     measurement="base_position", compliance=cfg["compliance"], link_mass_kg=list(cfg["link_mass_kg"]),
                     noise_mm=cfg["noise_mm"], payload_kg=cfg["base_payload_kg"],
                     com_fraction=list(cfg["com_fraction"]),
                     payload_com_mm=list(cfg["payload_com_mm"]), backlash=cfg["backlash_rad"], seed=s_twin)
    ref = tuple(float(a) for a in np.deg2rad(cfg["reference_rpy_deg"]))
    b = np.asarray(cfg["box_mm"], float)
    T = pose_to_matrix(np.concatenate([b.mean(axis=0), np.deg2rad(cfg["reference_rpy_deg"])])[None])
    q_ref, ok = ik_dls(robot, T, np.deg2rad([0.0, 0.0, 20.0, 0.0, 70.0, 0.0])[None])
    assert ok[0]
    q_ref = q_ref[0]
    n_tr, pool, n_te = cfg["n_train"], cfg["pool"], cfg["n_test"]
    q_all, T_all = sample_box_poses(robot, n_tr + pool + n_te, cfg["box_mm"],
                                    np.deg2rad(cfg["orientation_half_range_deg"]), ref, q_ref, s_pose)
    noise = lambda: int(s_noise.integers(0, 2**31 - 1))  # noqa: E731 - the experiment's draw order
    B, H = cfg["base_payload_kg"], cfg["heavy_payload_kg"]
    base_noise = noise()
    P_base = twin.measure(q_all[:n_tr], payload_kg=B, seed=base_noise)
    hp = slice(n_tr, n_tr + pool)
    P_heavy = twin.measure(q_all[hp], payload_kg=H, seed=noise())  # the 120 kg pool
    te = slice(n_tr + pool, None)
    return {"robot": robot, "twin": twin, "ref": ref, "q_ref": q_ref, "q_tr": q_all[:n_tr], "P_base": P_base,
            "q_hp": q_all[hp], "P_heavy": P_heavy,
            "Tt": T_all[te], "qt": q_all[te], "s_phys": s_phys, "s_plan": s_plan, "B": B, "H": H}


def model(kind, robot, cfg=CFG):
    pc = np.asarray(cfg["payload_com_mm"], float)
    if kind == "lumped":
        return GeometricCalibrator(robot.replace(inertials=None), measurement="base_position", compliance=True,
                                   payload_com=pc)
    return GeometricCalibrator(robot, measurement="base_position", compliance=True, backlash=kind == "masses",
                               link_masses=segment_inertials(robot, np.asarray(cfg["link_mass_kg"], float)),
                               payload_com=pc)


def zero_shot(cal, d, noise_seed):
    """Landing statistics at the held-out targets under the heavy payload, the model's prediction compensated."""
    pred = cal.predict(d["qt"], payload_kg=d["H"]) - d["Tt"][:, :3, 3]
    e, et = landing_errors(d["twin"], d["robot"], d["Tt"], d["qt"], pred, d["H"], noise_seed, return_true=True)
    st = landing_stats(e, true_err=et)
    return {"mean": float(st["mean"]), "max": float(st["max"]), "true_mean": float(st["true"]["mean"])}


def fit(kind, d, q, noise_seed):
    y = d["twin"].measure(q, payload_kg=d["B"], seed=noise_seed)
    t0 = time.perf_counter()
    cal = model(kind, d["robot"]).fit(q, y, payload_kg=d["B"])
    return cal, time.perf_counter() - t0


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10, help="further tracker-noise draws per pose set (default 10)")
    ap.add_argument("--candidates", type=int, default=CFG["plan_candidates"], help="planning candidates (20000)")
    ap.add_argument("--plan-lumped", action="store_true", help="also plan 1500 poses with the lumped model")
    ap.add_argument("--heavy-samples", default="20,150",
                    help="comma-separated numbers of 120 kg pool samples added to the seed poses for a refit "
                         "(two loads; '' for none)")
    ap.add_argument("--heavy-draws", type=int, default=5, help="draws of the 120 kg samples per size (default 5)")
    args = ap.parse_args(argv)
    kinds = ("masses", "masses_no_backlash", "lumped")
    t_start = time.perf_counter()
    with warnings.catch_warnings(), threadpool_limits(limits=1):
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        d = setup()
        B, H = d["B"], d["H"]
        # seed poses: the experiment's physics stage fits on the base measurement, zero-shot with the 4th ps draw
        ps = _seeds(d["s_phys"])
        draws = [next(ps) for _ in range(4)]
        designs = {"seed": {"q": d["q_tr"]}}
        # planned poses, as the experiment plans them (the mass-table model, I-optimal for 120 kg)
        t0 = time.perf_counter()
        q_cand, _ = sample_box_poses(d["robot"], args.candidates, CFG["box_mm"],
                                     np.deg2rad(CFG["orientation_half_range_deg"]), d["ref"], d["q_ref"], d["s_plan"])
        plan = plan_poses(model("masses", d["robot"]), CFG["n_train"], candidates=q_cand, criterion="I",
                          payload_kg=B, target_payload_kg=H, exchange=False, n_random=0, seed=0)
        designs["planned"] = {"q": plan.q, "plan_time_s": time.perf_counter() - t0}
        if args.plan_lumped:
            t0 = time.perf_counter()
            pl = plan_poses(model("lumped", d["robot"]), CFG["n_train"], candidates=q_cand, criterion="I",
                            payload_kg=B, target_payload_kg=H, exchange=False, n_random=0, seed=0)
            designs["planned_lumped"] = {"q": pl.q, "plan_time_s": time.perf_counter() - t0}
        plan_seeds = _seeds(d["s_plan"])
        first = {"seed": (None, draws[3])}  # None: the base measurement itself
        first["planned"] = (next(plan_seeds), None)
        next(plan_seeds)  # the experiment's base-load evaluation draw
        first["planned"] = (first["planned"][0], next(plan_seeds))
        rep_seeds = list(plan_seeds)[: 4 * args.repeats]
        res = {}
        for key, des in designs.items():
            q = des["q"]
            fit_seed, eval_seed = first.get(key, first["planned"])
            res[key] = {"n": int(len(q))}
            for kind in kinds:
                if fit_seed is None:
                    t0 = time.perf_counter()
                    cal = model(kind, d["robot"]).fit(q, d["P_base"], payload_kg=np.full(len(q), B))
                    ft = time.perf_counter() - t0
                else:
                    cal, ft = fit(kind, d, q, fit_seed)
                z = zero_shot(cal, d, eval_seed)
                reps = []
                off = 0 if key == "seed" else 2  # the experiment's repeats alternate seed and planned poses
                for r in range(args.repeats):
                    c, _ = fit(kind, d, q, rep_seeds[4 * r + off])
                    reps.append(zero_shot(c, d, rep_seeds[4 * r + off + 1])["mean"])
                comp = {k: round(float(v), 4) for k, v in cal.physical_.items() if k.startswith("compliance_")}
                res[key][kind] = {**z, "fit_time_s": ft, "n_params": len(cal.identified_),
                                  "compliance_urad_per_nm": comp,
                                  "repeats_mean_mm": {"mean": float(np.mean(reps)), "std": float(np.std(reps)),
                                                      "min": float(np.min(reps)), "max": float(np.max(reps)),
                                                      "draws": reps} if reps else None}
        # two loads: the seed poses at 60 kg plus n drawn 120 kg pool samples (payload per sample), both models
        sweep = {}
        rng = np.random.default_rng(12345)
        for n in [int(v) for v in args.heavy_samples.split(",") if v.strip()]:
            rows = {k: [] for k in ("masses", "masses_no_backlash", "lumped")}
            comp = {k: [] for k in rows}
            for _ in range(args.heavy_draws):
                idx = rng.permutation(len(d["q_hp"]))[:n]
                ev = int(rng.integers(0, 2**31 - 1))
                q_f = np.concatenate([d["q_tr"], d["q_hp"][idx]])
                P_f = np.concatenate([d["P_base"], d["P_heavy"][idx]])
                pl_f = np.concatenate([np.full(len(d["q_tr"]), B), np.full(n, H)])
                for kind in rows:
                    cal = model(kind, d["robot"]).fit(q_f, P_f, payload_kg=pl_f)
                    rows[kind].append(zero_shot(cal, d, ev)["mean"])
                    comp[kind].append(cal.physical_.get("compliance_j3", float("nan")))
            sweep[str(n)] = {k: {"median_mm": float(np.median(v)), "draws_mm": v,
                                 "compliance_j3_median": float(np.median(comp[k]))} for k, v in rows.items()}
    out = {"bench": "lumped_compliance", "robocal_version": __version__, "machine": platform.processor() or
           platform.machine(), "config": {k: v for k, v in CFG.items()}, "repeats": args.repeats,
           "candidates": args.candidates, "results": res, "time_s": time.perf_counter() - t_start,
           "twin_compliance_urad_per_nm": 0.15, "two_loads": sweep}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(OUT, out)
    print(f"seed 004, zero-shot {H:g} kg from {B:g} kg, held-out mean landing error (mm); "
          f"{args.repeats} further noise draws: mean +- sd")
    print(f"{'poses':16s} {'model':20s} {'mean':>7s} {'true':>7s} {'max':>7s} {'draws mean':>11s} {'sd':>6s} "
          f"{'params':>6s} {'fit s':>6s}  compliance j2, j3 (urad/Nm)")
    for key, r in res.items():
        for kind in kinds:
            x = r[kind]
            rp = x["repeats_mean_mm"] or {"mean": float("nan"), "std": float("nan")}
            c = x["compliance_urad_per_nm"]
            print(f"{key:16s} {kind:20s} {x['mean']:7.3f} {x['true_mean']:7.3f} {x['max']:7.3f} {rp['mean']:11.3f} "
                  f"{rp['std']:6.3f} {x['n_params']:6d} {x['fit_time_s']:6.1f}  {c.get('compliance_j2')}, "
                  f"{c.get('compliance_j3')}")
    if sweep:
        print(f"\nrefit on the 1500 seed poses at {B:g} kg + n samples at {H:g} kg ({args.heavy_draws} draws, median "
              "held-out mean landing error at 120 kg, mm; compliance j3 median, urad/Nm)")
        for n, r in sweep.items():
            print(f"n = {n:>4s}: " + ", ".join(f"{k} {v['median_mm']:.3f} (j3 {v['compliance_j3_median']:.3f})"
                                               for k, v in r.items()))
    print(f"wrote {OUT} ({out['time_s']:.0f} s)")
    return out


if __name__ == "__main__":
    main()
