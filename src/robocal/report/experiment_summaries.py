"""Headline numbers (results.json's "summary") of the seed experiments, from their plain results.

Each function flattens what an experiment computed (dicts of landing statistics and fold results) into the
summary its results.json and the reproduce table show; configuration fields come as a dict
(``dataclasses.asdict(config)``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .experiment_tables import rmse_spread

__all__ = ["heavy_load_summary", "irb120_geometric_table3", "irb120_geometric_summary", "twin_summary",
           "delta_summary", "irb120_summary", "g3zi_summary"]


#: summary key suffix -> where it is in a landing_stats record
_STAT_KEYS = {"mean": ("mean_error_mm", "mean"), "max": ("max_error_mm", "max"), "std": ("std_error_mm", "std"),
              "red": ("mean_reduction_pct", "reduction_pct", "mean"),
              "red_max": ("max_reduction_pct", "reduction_pct", "max"),
              "red_std": ("std_reduction_pct", "reduction_pct", "std"), "true": ("true_mean_error_mm", "true", "mean")}


def _keys(prefix: str, st: dict, *which: str) -> dict:
    """Summary entries ``<prefix>_<suffix>`` of a landing_stats record, e.g. ``_keys("dnn", st, "mean")``."""
    out = {}
    for w in which:
        suffix, *path = _STAT_KEYS[w]
        v = st
        for p in path:
            v = v[p]
        out[f"{prefix}_{suffix}"] = v
    return out


def heavy_load_summary(cfg: dict, before: dict, heavy_before: dict, base, phys, heavy, planned,
                       base_models: dict) -> dict[str, float]:
    """Every headline number of seed 004, flat (floats): ``before`` / ``heavy_before`` the uncompensated
    landing_stats at the two loads, the others its results sections."""
    cfg, b, hb, med, sweep = SimpleNamespace(**cfg), before, heavy_before, base["median"], heavy["sweep"]
    main = sweep[str(cfg.transfer_main)]
    s = {**_keys("before", b, "mean", "max", "std"), "noise_floor_mean_mm": float(cfg.noise_mm * np.sqrt(8.0 / np.pi))}
    for name in base_models:
        s.update(_keys(name, med[name], "mean", "max", "std", "red", "red_max", "red_std", "true"))
        s.update({"elm_n_hidden": med[name]["n_hidden"], "elm_alpha": med[name]["alpha"]} if name == "elm" else
                 {f"{name}_epochs": med[name]["epochs"], f"{name}_best_epoch": med[name]["best_epoch"]})
    s.update({**_keys("heavy_before", hb, "mean", "max", "std"), "load_increase_mean_mm": hb["mean"] - b["mean"],
              "load_increase_max_mm": hb["max"] - b["max"], "load_increase_std_mm": hb["std"] - b["std"],
              "heavy_source_as_is_mean_error_mm": heavy["source_as_is"]["mean"],
              **_keys("heavy_scratch", main["scratch"], "mean", "max"), **_keys("heavy_transfer", main["transfer"],
                                                                                "mean", "max"),
              **_keys("heavy_scratch", main["scratch"], "true"),
              **_keys("heavy_transfer", main["transfer"], "true", "red", "red_max", "red_std"),
              "heavy_transfer_n": float(cfg.transfer_main)})
    for n in cfg.transfer_sizes:
        s[f"heavy_scratch_mean_error_mm_n{n}"] = sweep[str(n)]["scratch"]["mean"]
        s[f"heavy_transfer_mean_error_mm_n{n}"] = sweep[str(n)]["transfer"]["mean"]
    s.update({f"heavy_strategy_{k}_mean_error_mm": v["mean"] for k, v in heavy["strategies"]["median"].items()})
    # physics beyond geometry
    for key, st in (("physics", phys["base_load"]), ("hybrid", phys["hybrid_base_load"])):
        s.update(_keys(key, st, "mean", "max", "std", "red", "true"))
    for key, zero in (("physics", phys["zero_shot"]), ("hybrid", phys["hybrid_zero_shot"])):
        s.update(_keys(f"heavy_{key}_zero_shot", zero, "mean", "max", "true", "red"))
    s.update({**_keys("heavy_physics", main["physics"], "mean", "max", "true"),
              **_keys("heavy_hybrid", main["hybrid"], "mean", "true"),
              "physics_val_rmse_mm": phys["held_out_base_load"]["physics_rmse_mm"],
              "hybrid_val_rmse_mm": phys["held_out_base_load"]["hybrid_rmse_mm"],
              "noise_floor_rmse_mm": float(cfg.noise_mm * np.sqrt(3.0)), "twin_backlash_rad": float(cfg.backlash_rad)})
    for what, comp in (("twin", phys["twin_compliance_urad_per_nm"]), ("physics", phys["compliance_urad_per_nm"]),
                       ("heavy_physics", main["physics"]["compliance_urad_per_nm"])):
        s.update({f"{what}_compliance_{j}_urad_per_nm": v for j, v in comp.items()})
    for n in cfg.transfer_sizes:
        v = sweep[str(n)]
        s[f"heavy_physics_mean_error_mm_n{n}"] = v["physics"]["mean"]
        s[f"heavy_hybrid_mean_error_mm_n{n}"] = v["hybrid"]["mean"]
        if "held_out" in v:
            s[f"heavy_physics_heldout_rmse_mm_n{n}"] = v["held_out"]["physics_rmse_mm"]
            s[f"heavy_hybrid_heldout_rmse_mm_n{n}"] = v["held_out"]["hybrid_rmse_mm"]
    if planned is not None:
        d = planned["designs"]
        s.update({**_keys("physics_planned", planned["base_load"], "mean", "true"),
                  **_keys("heavy_physics_planned_zero_shot", planned["zero_shot"], "mean", "max", "true"),
                  "plan_rms_gain_planned": d["planned"]["rms_gain"], "plan_rms_gain_seed": d["seed"]["rms_gain"]})
        s.update({f"physics_planned_compliance_{j}_urad_per_nm": v
                  for j, v in planned["compliance_urad_per_nm"].items()})
        for k in ("seed", "planned") if planned["n_noise_repeats"] else ():
            s[f"heavy_physics_{k}_zero_shot_repeats_mean_mm"] = d[k]["repeats_mean_mm"]["mean"]
            s[f"heavy_physics_{k}_zero_shot_repeats_std_mm"] = d[k]["repeats_mean_mm"]["std"]
            s[f"heavy_physics_{k}_zero_shot_repeats_true_mean_mm"] = d[k]["repeats_true_mean_mm"]["mean"]
    for v in phys["backlash_sensitivity"]:
        u = f"{1e6 * v['backlash_rad']:.0f}urad"
        s[f"heavy_physics_zero_shot_mean_error_mm_backlash_{u}"] = v["mean"]
        s[f"heavy_physics_zero_shot_true_mean_error_mm_backlash_{u}"] = v["true_mean"]
    return {k: float(v) for k, v in s.items()}


def irb120_geometric_table3(names, nom, proto, random_res) -> list[dict]:
    """Table 3 of seed 002 stage 1: identified DH errors, ``names`` / ``nom`` the DH rows' parameter names and
    nominal values (mm, rad)."""
    rows = []
    lm_err = (random_res.get("lm") or {}).get("errors") or {}
    relin_err = (random_res.get("lm_relin") or {}).get("errors") or {}
    for i, nm in enumerate(names):
        ang = nm.startswith(("theta", "alpha"))
        f = np.rad2deg if ang else (lambda v: v)
        vals = [p.get(nm) for p in proto["params"]["mrbmo"]]
        got = [v for v in vals if v is not None]
        rows.append({
            "parameter": nm, "unit": "deg" if ang else "mm", "nominal": float(f(nom[i])),
            "mrbmo_error_mean": float(f(np.mean(got))) if got else None,
            "mrbmo_error_sd": float(f(np.std(got))) if got else None,
            "mrbmo_identified_in": f"{len(got)}/{len(vals)}",
            "lm_whole_data_error": float(f(lm_err[nm])) if nm in lm_err else None,
            "lm_relin_whole_data_error": float(f(relin_err[nm])) if nm in relin_err else None,
        })
    for k in ("pd_x", "pd_y", "pd_z"):
        got = [p[k] for p in proto["params"]["mrbmo"] if k in p]
        rows.append({"parameter": k, "unit": "mm", "nominal": None,
                     "mrbmo_error_mean": float(np.mean(got)) if got else None,
                     "mrbmo_error_sd": float(np.std(got)) if got else None,
                     "mrbmo_identified_in": f"{len(got)}/{len(proto['params']['mrbmo'])}",
                     "lm_whole_data_error": lm_err.get(k), "lm_relin_whole_data_error": relin_err.get(k)})
    return rows


def irb120_geometric_summary(cfg: dict, S, random_res, random_off, grouped, lm_seeds, seed_methods, *, paper: dict,
                             reference_mm: float) -> dict:
    """The headline numbers of seed 002 stage 1 (held-out RMSEs, mm)."""
    relin, cfg, PAPER, REFERENCE_LM_RANDOM_MM = "lm_relin" in seed_methods, SimpleNamespace(**cfg), paper, reference_mm
    return {
        "lm_random_rmse_mm": random_res["lm"]["rmse"],
        "nominal_random_rmse_mm": random_res["before"]["rmse"],
        "lm_random_offsets_rmse_mm": random_off["lm"]["rmse"],
        "lm_box_random_offsets_rmse_mm": random_off.get("lm_box", {}).get("rmse"),
        "lm_box_random_rmse_mm": random_res.get("lm_box", {}).get("rmse"),
        "lm_box_grouped_rmse_mm": grouped.get("lm_box", {}).get("rmse"),
        "lm_grouped_worst_fold_rmse_mm": max(f["rmse"] for f in grouped["lm"]["per_split"]),
        "lm_relin_grouped_worst_fold_rmse_mm": max(f["rmse"] for f in grouped["lm_relin"]["per_split"])
        if "lm_relin" in grouped else None,
        "lm_random_rmse_mean_over_seeds_mm": float(np.mean([v["lm"] for v in lm_seeds.values()])),
        "lm_relin_random_rmse_mm": random_res.get("lm_relin", {}).get("rmse"),
        "lm_relin_random_rmse_mean_over_seeds_mm": float(np.mean([v["lm_relin"] for v in lm_seeds.values()]))
        if relin else None,
        **{f"{m}_random_{k}": v for m in seed_methods
           for k, v in rmse_spread([r[m] for r in lm_seeds.values()], REFERENCE_LM_RANDOM_MM).items()},
        "reference_lm_random_rmse_mm": REFERENCE_LM_RANDOM_MM,
        "lm_relin_grouped_rmse_mm": grouped.get("lm_relin", {}).get("rmse"),
        "lm_grouped_rmse_mm": grouped["lm"]["rmse"],
        "nominal_grouped_rmse_mm": grouped["before"]["rmse"],
        "mrbmo_grouped_rmse_mm": grouped["mrbmo"]["rmse"],
        "mrbmo_random_rmse_mm": random_res["mrbmo"]["rmse"],
        "mrbmo_protocol_rmse_mm": S["mrbmo"]["rmse"],
        "nominal_protocol_rmse_mm": S["before"]["rmse"],
        "lm_protocol_rmse_mm": S["lm"]["rmse"],
        "mrbmo_protocol_time_s": S["mrbmo"]["time_s"],
        "best_protocol_method": min(cfg.methods, key=lambda m: S[m]["rmse"]),
        "paper_mrbmo_protocol_rmse_mm": PAPER["table4"]["mrbmo"]["rmse"],
        "paper_nominal_protocol_rmse_mm": PAPER["table4"]["before"]["rmse"],
    }


def twin_summary(res: dict, models: dict) -> dict:
    """The headline numbers: the best learned model (held-out RMSE) against geometry and the noise; the physical
    model and its hybrid when they ran."""
    held, loop = res["held_out"], res["closed_loop"]
    best = min(models, key=lambda m: held[m]["rmse_mm"])
    s = {"noise_rmse_mm": res["noise_rmse_mm"], "nominal_held_out_rmse_mm": held["nominal"]["rmse_mm"],
         "geometric_held_out_rmse_mm": held["geometric"]["rmse_mm"], "learned_held_out_rmse_mm": held[best]["rmse_mm"],
         "learned_held_out_ratio_to_noise": held[best]["ratio_to_noise"],
         "open_loop_landing_rmse_mm": loop["open_loop_nominal"]["true_rmse_mm"],
         "geometric_landing_rmse_mm": loop["geometric"]["true_rmse_mm"],
         "learned_landing_rmse_mm": loop[best]["true_rmse_mm"],
         "learned_landing_ratio_to_noise": loop[best]["true_ratio_to_noise"],
         "learned_n_converged": loop[best]["n_converged"], "n_targets": loop[best]["n_targets"], "best_model": best}
    if "geometric_compliance" in held:
        hp, lp, hyb = held["geometric_compliance"], loop["geometric_compliance"], f"geometric_compliance_{best}"
        s.update({
            "physics_held_out_rmse_mm": hp["rmse_mm"], "physics_held_out_ratio_to_noise": hp["ratio_to_noise"],
            "physics_landing_rmse_mm": lp["true_rmse_mm"], "physics_landing_ratio_to_noise": lp["true_ratio_to_noise"],
            "physics_n_converged": lp["n_converged"], "hybrid_held_out_rmse_mm": held[hyb]["rmse_mm"],
            "hybrid_held_out_ratio_to_noise": held[hyb]["ratio_to_noise"],
            "hybrid_landing_rmse_mm": loop[hyb]["true_rmse_mm"],
            "hybrid_landing_ratio_to_noise": loop[hyb]["true_ratio_to_noise"],
            "backlash_model_held_out_ratio_to_noise": held["geometric_compliance_backlash"]["ratio_to_noise"],
            "backlash_model_landing_rmse_mm": loop["geometric_compliance_backlash"]["true_rmse_mm"],
        })
    return s


def delta_summary(methods, network, ipso_key, ipso, sigma, time_s) -> dict:
    """The headline numbers of seed 000 (reductions %, errors mm)."""
    ps, bp = methods["psoga"], network["held_out"]["bp_predicted"]
    red = lambda rec: rec["after"]["reduction_pct"]["mean"]  # noqa: E731
    floor = float(sigma * np.sqrt(8 / np.pi))
    return {
        "pso_mean_reduction_pct": red(methods["pso"]), "ipso_mean_reduction_pct": red(methods[ipso_key]),
        "ipso_strategy": ipso, "psoga_mean_reduction_pct": red(ps), "exact_mean_reduction_pct": red(methods["exact"]),
        "psoga_bp_mean_reduction_pct": red(bp),
        "psoga_bp_table7_mean_reduction_pct": red(network["table7_points"]["bp_predicted"]),
        "points_made_worse": ps["after"]["points_made_worse"], "points_made_worse_bp": bp["after"]["points_made_worse"],
        "mean_error_before_mm": ps["before"]["mean"], "psoga_mean_error_after_mm": ps["after"]["mean"],
        "noise_floor_mean_mm": floor,
        "noise_floor_reduction_limit_pct": float(100.0 * (1.0 - sigma * np.sqrt(8 / np.pi) / ps["before"]["mean"])),
        "psoga_model_mean_reduction_pct": float(100.0 * (1.0 - ps["after"]["true"]["mean"] / ps["before"]["mean"])),
        "psoga_bp_model_mean_reduction_pct": float(100.0 * (1.0 - bp["after"]["true"]["mean"] / bp["before"]["mean"])),
        "time_s": time_s,
    }


def irb120_summary(R: dict, models) -> dict:
    """The headline numbers of seed 002 end to end (held-out RMSEs, mm) from its evaluations ``R``."""
    s = {}
    if "protocol" in R:
        p = R["protocol"]["stats"]
        s["nominal_protocol_rmse_mm"] = p["before"]["rmse"]
        s["geometric_protocol_rmse_mm"] = p["geometric"]["rmse"]
        s["full_protocol_rmse_mm"] = min(p[m]["rmse"] for m in models) if models else p["geometric"]["rmse"]
        if "ampso_gnn" in p:
            s["ampso_gnn_protocol_rmse_mm"] = p["ampso_gnn"]["rmse"]
    for kind in ("random", "grouped", "new_session"):
        if kind in R:
            st = R[kind]["stats"]
            s[f"geometric_{kind}_rmse_mm"] = st["geometric"]["rmse"]
            s[f"full_{kind}_rmse_mm"] = min(st[m]["rmse"] for m in models) if models else st["geometric"]["rmse"]
            s[f"full_{kind}_best_model"] = R[kind]["best_model"]
            s[f"learned_helps_{kind}"] = bool(models) and s[f"full_{kind}_rmse_mm"] < st["geometric"]["rmse"]
    return s


def g3zi_summary(methods: dict, init_methods, fk_err, grav, time_s: float) -> dict[str, float]:
    """Every method's landing_stats (Euclidean rmse/std/max/mean, per-axis mean_abs/max_abs/min/max, reduction_pct
    against the nominal IK), flattened; ``fk_err`` / ``grav``: (M, 3) forward error and its gravity part, mm."""
    s = {f"{k}_mean_error_mm": methods[k]["mean"] for k in ("before", "calibrated_ik", "calibrated_compliance_ik",
                                                             "bp", "swo_bp", "aswo_bp", "aswo_bp_theoretical")
         if k in methods}
    for ax in "xyz":
        s[f"before_mean_abs_{ax}_mm"] = methods["before"]["axis"][ax]["mean_abs"]
        s[f"aswo_bp_mean_abs_{ax}_mm"] = methods["aswo_bp"]["axis"][ax]["mean_abs"]
        for name in ("aswo_bp", "swo_bp", "bp", "calibrated_ik", "calibrated_compliance_ik"):
            s[f"{name}_reduction_{ax}_pct"] = methods[name]["reduction_pct"][ax]
    bp_names = ["bp"] + [f"{m}_bp" for m in init_methods]
    for name in bp_names[1:]:
        s[f"{name}_init_mse"] = methods[name]["init_mse_after"]
        s.setdefault(f"{name}_mean_error_mm", methods[name]["mean"])
    for name in bp_names:  # validation MSE after the Adam phase alone (before L-BFGS)
        s[f"{name}_adam_val_mse"] = methods[name]["adam_best_val_mse"]
    s["forward_error_mean_mm"] = float(np.linalg.norm(fk_err, axis=1).mean())
    s["gravity_deflection_mean_mm"] = float(np.linalg.norm(grav, axis=1).mean())
    s["time_s"] = time_s
    return s
