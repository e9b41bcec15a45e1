"""Tables (markdown) and figures of the seed experiments, from their plain results.

The experiments in :mod:`robocal.experiments` compute; these functions render what they computed: each takes the
experiment's results (dicts of numbers, the lists and arrays they hold) and its configuration fields as a dict
(``dataclasses.asdict(config)``), never a config object, and writes ``tables.md`` / PNG figures or returns their
text. :func:`median_stats` (median over runs of nested landing statistics) and :func:`rmse_spread` are the two
summaries the tables share with results.json.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .io import write_text_atomic
from .plots import plot_lines
from .tables import markdown_table

__all__ = ["median_stats", "rmse_spread", "pad_curve", "heavy_load_tables", "heavy_load_figures", "g3zi_label",
           "g3zi_tables", "g3zi_figures", "delta_per_point_rows", "delta_tables", "delta_figures",
           "irb120_geometric_figures", "irb120_geometric_tables", "irb120_geometric_markdown", "irb120_outputs",
           "twin_outputs"]


# ----------------------------------------------------------------------------- shared summaries
def median_stats(rows: list[dict]) -> dict:
    """Median over runs of every number of their :func:`robocal.report.landing_stats` records (nested too)."""
    def med(vals):
        v0 = vals[0]
        if isinstance(v0, dict):
            out = {}
            for k in v0:
                if all(isinstance(v, dict) and k in v for v in vals):
                    m = med([v[k] for v in vals])
                    if m is not None:
                        out[k] = m
            return out
        if isinstance(v0, (int, float, np.integer, np.floating)) and not isinstance(v0, bool):
            return float(np.median(vals))
        return None

    return med(rows)


def rmse_spread(v, reference_mm: float) -> dict:
    """Median, min, max of per-split RMSEs (mm) and how many are at or below ``reference_mm``."""
    v = np.asarray(v, float)
    return {"n_splits": int(v.size), "rmse_median_over_seeds_mm": float(np.median(v)),
            "rmse_min_over_seeds_mm": float(v.min()), "rmse_max_over_seeds_mm": float(v.max()),
            "n_splits_at_most_reference": int(np.sum(v <= reference_mm))}


def pad_curve(h, n: int) -> np.ndarray:
    """The first ``n`` values of a best-so-far curve, its last value repeated to length ``n``."""
    h = list(h)[:n]
    return np.asarray(h + [h[-1]] * (n - len(h)), float)


# ----------------------------------------------------------------------------- seed 004: heavy-load
def heavy_load_tables(R: dict, cfg: dict, paper: dict, base_models: dict) -> str:
    """tables.md of seed 004 (heavy-load): ``R`` its results, ``cfg`` its configuration fields, ``paper`` the
    seed's figures, ``base_models`` result key -> (label, init)."""
    cfg, P, S = SimpleNamespace(**cfg), paper, R["summary"]
    b = R["base_load"]
    rows = [{"model": "before compensation", **_landing_row(b["before"]), "paper mean red. %": None,
             "paper max red. %": None, "paper std red. %": None}]
    for name, (label, _) in base_models.items():
        m = b["median"][name]
        ooa = name == "ooa_dnn"
        rows.append({"model": label, **_landing_row(m),
                     "paper mean red. %": P["ooa_dnn_mean_reduction_pct"] if ooa else None,
                     "paper max red. %": P["ooa_dnn_max_reduction_pct"] if ooa else None,
                     "paper std red. %": P["ooa_dnn_std_reduction_pct"] if ooa else None,
                     "epochs run": int(m["epochs"]) if "epochs" in m else None,
                     "best epoch": int(m["best_epoch"]) if "best_epoch" in m else None})
    ph = R["physics"]
    B, H, nm = cfg.base_payload_kg, cfg.heavy_payload_kg, cfg.transfer_main
    rows.append({"model": "physical model (compliance; no network)", **_landing_row(ph["base_load"])})
    rows.append({"model": "physics + ELM on its residuals (hybrid)", **_landing_row(ph["hybrid_base_load"])})
    pl = ph.get("planned")
    if pl:
        rows.append({"model": f"physical model, {pl['n']} planned poses (see below)", **_landing_row(pl["base_load"])})
    elm_runs = ", ".join(f"{int(r['n_hidden'])} / {r['alpha']:g}" for r in b["runs"]["elm"])
    h = R["heavy_load"]
    main = h["sweep"][str(cfg.transfer_main)]
    hrows = [{"model": "before compensation", "n target samples": 0, **_landing_row(h["before"])},
             {"model": f"source OOA-DNN ({cfg.base_payload_kg:g} kg) as is", "n target samples": 0,
              **_landing_row(h["source_as_is"])},
             {"model": "DNN from scratch", "n target samples": cfg.transfer_main, **_landing_row(main["scratch"])},
             {"model": f"transfer ({cfg.strategy})", "n target samples": cfg.transfer_main,
              **_landing_row(main["transfer"]),
              "paper mean red. %": P["transfer_mean_reduction_pct"],
              "paper max red. %": P["transfer_max_reduction_pct"],
              "paper std red. %": P["transfer_std_reduction_pct"]},
             {"model": f"physical model from {B:g} kg (zero-shot)", "n target samples": 0,
              **_landing_row(ph["zero_shot"])},
             {"model": f"hybrid from {B:g} kg (zero-shot)", "n target samples": 0,
              **_landing_row(ph["hybrid_zero_shot"])},
             *([{"model": f"physical model from {B:g} kg, {pl['n']} poses planned for {H:g} kg (zero-shot)",
                 "n target samples": 0, **_landing_row(pl["zero_shot"])}] if pl else []),
             {"model": f"physical model refitted ({B:g} kg + {H:g} kg samples)", "n target samples": nm,
              **_landing_row(main["physics"])},
             {"model": "hybrid refitted", "n target samples": nm, **_landing_row(main["hybrid"])}]
    srows = []
    for n, v in h["sweep"].items():
        sc, tr = v["scratch"]["mean"], v["transfer"]["mean"]
        srows.append({"n target samples": int(n), "scratch mean (mm)": sc, "transfer mean (mm)": tr,
                      "physics mean (mm)": v["physics"]["mean"], "hybrid mean (mm)": v["hybrid"]["mean"],
                      "scratch / transfer": sc / tr, "scratch max (mm)": v["scratch"]["max"],
                      "transfer max (mm)": v["transfer"]["max"], "physics max (mm)": v["physics"]["max"]})
    joints = list(ph["twin_compliance_urad_per_nm"])
    crows = [{"joint": j, "twin": ph["twin_compliance_urad_per_nm"][j],
              f"identified at {B:g} kg": ph["compliance_urad_per_nm"].get(j),
              "its std error": ph["compliance_std_error_urad_per_nm"].get(j),
              f"identified at {B:g} kg + {nm} at {H:g} kg (median)": main["physics"]["compliance_urad_per_nm"].get(j),
              "fixed (no effect)": "yes" if f"compliance_{j}" in ph["fixed"] else "no"} for j in joints]
    brows = [{"twin backlash (urad)": 1e6 * v["backlash_rad"], "zero-shot mean (mm)": v["mean"], "max (mm)": v["max"],
              "noise-free mean (mm)": v["true_mean"],
              **{f"identified {j}": v["compliance_urad_per_nm"].get(j) for j in ("j2", "j3", "j4", "j5")}}
             for v in ph["backlash_sensitivity"]]
    if brows:
        brows.append({"twin backlash (urad)": 1e6 * cfg.backlash_rad, "zero-shot mean (mm)": ph["zero_shot"]["mean"],
                      "max (mm)": ph["zero_shot"]["max"], "noise-free mean (mm)": ph["zero_shot"]["true"]["mean"],
                      **{f"identified {j}": ph["compliance_urad_per_nm"].get(j) for j in ("j2", "j3", "j4", "j5")}})
        brows.sort(key=lambda r: r["twin backlash (urad)"])
    prows = []
    if pl:
        for key, label in (("seed", f"seed's poses (Latin hypercube, {cfg.n_train})"),
                           ("planned", f"planned ({pl['n']} of {pl['n_candidates']}, I-optimal for {H:g} kg)")):
            d = pl["designs"][key]
            r = d.get("repeats_mean_mm", {})
            prows.append({"poses at " + f"{B:g} kg": label, "rms_gain": d["rms_gain"],
                          "predicted rms model error (mm)": d["predicted_rms_model_error_mm"],
                          "j3 torque range (N m)": f"{d['tau3_min_nm']:.0f} - {d['tau3_max_nm']:.0f}",
                          "j3 torque std (N m)": d["tau3_std_nm"],
                          "zero-shot mean, mean over draws (mm)": r.get("mean"), "sd": r.get("std"),
                          "min": r.get("min"), "max": r.get("max"),
                          "draws <= 0.08 mm": f"{r['n_at_most_0.08']} / {pl['n_noise_repeats']}" if r else None,
                          "noise-free mean (mm)": d.get("repeats_true_mean_mm", {}).get("mean"),
                          "identified j3 (mean, sd)": (f"{d['repeats_compliance_j3']['mean']:.3f}, "
                                                       f"{d['repeats_compliance_j3']['std']:.3f}")
                          if "repeats_compliance_j3" in d else None})
    hb = ph["held_out_base_load"]
    hrows_rule = [{"held-out data": f"{hb['n']} {B:g} kg training poses left out (validation split)",
                   "physics RMSE (mm)": hb["physics_rmse_mm"], "hybrid RMSE (mm)": hb["hybrid_rmse_mm"],
                   "hybrid vs physics %": 100.0 * (hb["hybrid_rmse_mm"] / hb["physics_rmse_mm"] - 1.0)}]
    for n, v in h["sweep"].items():
        if "held_out" in v:
            ho = v["held_out"]
            hrows_rule.append({"held-out data": f"{int(ho['n'])} {H:g} kg pool samples not drawn, n = {n} (median)",
                               "physics RMSE (mm)": ho["physics_rmse_mm"], "hybrid RMSE (mm)": ho["hybrid_rmse_mm"],
                               "hybrid vs physics %": 100.0 * (ho["hybrid_rmse_mm"] / ho["physics_rmse_mm"] - 1.0)})
    lrows = [{"quantity": "mean error increase (mm)", "ours": S["load_increase_mean_mm"],
              "paper": P["load_increase_mean_mm"],
              "note": "matched by construction (twin compliance set to it, on the twin before com_fraction, "
                      "payload_com_mm and backlash_rad)"},
             {"quantity": "max error increase (mm)", "ours": S["load_increase_max_mm"],
              "paper": P["load_increase_max_mm"]},
             {"quantity": "std increase (mm)", "ours": S["load_increase_std_mm"], "paper": P["load_increase_std_mm"]}]
    st = h["strategies"]
    strows = [{"strategy": k, "mean (mm)": v["mean"], "max (mm)": v["max"],
               "noise-free mean (mm)": v["true"]["mean"], "mean red. %": v["reduction_pct"]["mean"]}
              for k, v in st["median"].items()]
    return "\n".join([
        f"# Seed 004: OOA-DNN compensation of heavy6 (seed {R['seed']})\n",
        f"Held-out poses: {cfg.n_test} (paper: {P['n_test']}); errors are tracker-measured landings of the "
        "compensated command on the true twin, Euclidean, mm (std with ddof 0). Medians over "
        f"{cfg.n_source_repeats} trainings (base load) and {cfg.n_repeats} draws (heavy load). Tracker noise "
        f"{cfg.noise_mm} mm per axis: a perfect compensation still measures a mean of "
        f"{R['summary']['noise_floor_mean_mm']:.3f} mm; the noise-free column is the true landing error. "
        "Epochs run: epochs trained before early stopping (or the budget); best epoch: the epoch (from 1) whose "
        "weights were kept, lowest validation MSE.\n",
        f"## Base load {cfg.base_payload_kg:g} kg, {cfg.n_train} training poses (paper Table 5)\n",
        markdown_table(rows),
        f"PSO-DNN: the OOA-DNN's weight search with 'pso' (population {cfg.ooa_pop}, {cfg.ooa_iter} iterations, "
        f"box +-{cfg.ooa_bound:g}). ELM: {cfg.elm_activation} hidden layer, size / ridge penalty chosen by "
        f"validation MSE from {list(cfg.elm_hidden)} x {list(cfg.elm_alpha)}; chosen per training: {elm_runs}. "
        "The paper reports only OOA-DNN's reductions, and that it beat the other three in mean, max and std.\n",
        f"## Load {cfg.base_payload_kg:g} kg -> {cfg.heavy_payload_kg:g} kg, uncompensated (paper Table 3)\n",
        markdown_table(lrows),
        f"## Heavy load {cfg.heavy_payload_kg:g} kg, {cfg.transfer_main} target samples (paper Table 6)\n",
        markdown_table(hrows),
        "## Transfer vs scratch over the number of target-load samples (paper Figure 13)\n",
        markdown_table(srows),
        f"## Fine-tuning strategies, {st['n']} target samples (paper Section 4.1: freeze then unfreeze best)\n",
        markdown_table(strows),
        "## Physical model: identified joint compliance vs the twin, urad/(N m) (not in the paper)\n",
        markdown_table(crows),
        f"Twin: link point masses at {list(cfg.com_fraction)} of their segments (model: the middles), payload "
        f"centre of mass {list(cfg.payload_com_mm)} mm from the gripper point (the model is told it), full backlash "
        f"{cfg.backlash_rad:g} rad on every joint (model: "
        f"{'a backlash term per joint, settling over 2 % of its torque range' if cfg.model_backlash else 'none'}). "
        f"Fixed by the identifiability test at {B:g} kg: "
        f"{', '.join(ph['fixed']) or 'none'}.\n",
        f"## Cause check: physical model zero-shot at {H:g} kg vs the twin's backlash (same poses and noise)\n",
        markdown_table(brows) if brows else "(backlash_sensitivity_rad is empty)\n",
        *([f"## Zero-shot at {H:g} kg from planned {B:g} kg poses (not in the paper)\n",
           markdown_table(prows),
           f"Same count ({pl['n']}), same box and orientation ranges, same tracker, measured at {B:g} kg only: the "
           f"poses are chosen by `plan_poses(GeometricCalibrator(..., compliance=True, ...), {pl['n']}, "
           f"candidates=<{pl['n_candidates']} box poses>, criterion='I', payload_kg={B:g}, "
           f"target_payload_kg={H:g})` ({pl['plan_time_s']:.0f} s, greedy), linearised at the nominal geometry. "
           f"rms_gain: first-order RMS error of the {H:g} kg prediction over the candidates per mm of noise. "
           f"Over {pl['n_noise_repeats']} tracker-noise draws per pose set (same targets); the row in the "
           f"table above is one more draw. Identified compliance on the planned poses (that draw): "
           + ", ".join(f"{j} {v:.3f}" for j, v in pl["compliance_urad_per_nm"].items()) + " urad/(N m).\n"]
          if pl else []),
        "## Is the learned stage worth it? Residual RMSE on measured poses neither stage saw\n",
        markdown_table(hrows_rule),
        f"Tracker noise alone gives an RMSE of {R['summary']['noise_floor_rmse_mm']:.3f} mm. Hybrid ELM: "
        f"{int(ph['hybrid_elm']['n_hidden'])} neurons, ridge penalty {ph['hybrid_elm']['alpha']:g} (validation MSE "
        f"on the {B:g} kg residuals, kept for the sweep).\n",
    ])


def _landing_row(s: dict) -> dict:
    red = s.get("reduction_pct", {})
    return {"mean (mm)": s["mean"], "max (mm)": s["max"], "std (mm)": s["std"],
            "noise-free mean (mm)": s.get("true", {}).get("mean"),
            "mean red. %": red.get("mean"), "max red. %": red.get("max"), "std red. %": red.get("std")}


def heavy_load_figures(out, cfg: dict, before_e, heavy_before_e, errs, heavy_errs, heavy, phys,
                       base_models: dict) -> None:
    """Figures of seed 004: landing errors per held-out pose at both loads, and the transfer sweep."""
    cfg = SimpleNamespace(**cfg)
    B, H, main, i = cfg.base_payload_kg, cfg.heavy_payload_kg, cfg.transfer_main, np.arange(1, len(before_e) + 1)
    line = lambda e, mk: (i, np.linalg.norm(e, axis=1), mk)  # noqa: E731
    base = {"before": line(before_e, "o-"), **{label: line(errs[name], mk) for (name, (label, _)), mk in zip(
        base_models.items(), ("s-", "^-", "v-", "x-"))}, "physical model": line(errs["physics"], "+-")}
    heavy_lines = {"before": line(heavy_before_e, "o-"), "source as is": line(heavy_errs["source as is"], "d-"),
                   **{f"{k} (n={main})": line(heavy_errs[k], mk) for k, mk in (("scratch", "s-"), ("transfer", "^-"),
                                                                             ("physics", "+-")) if k in heavy_errs},
                   "physics zero-shot (n=0)": line(heavy_errs["physics zero-shot"], "x-")}
    small = {"ms": 2, "lw": 0.7, "legend": 7, "xlabel": "held-out pose"}
    plot_lines(out / "fig_compensation.png", [
        {"lines": base, "ylabel": "position error (mm)", "title": f"{B:g} kg", **small},
        {"lines": heavy_lines, "title": f"{H:g} kg", **small}], figsize=(10, 3.4), tight=True)
    sw = heavy["sweep"]
    ns = sorted(sw, key=int)
    plot_lines(out / "fig_transfer_sweep.png", {
        "lines": {label: ([int(n) for n in ns], [sw[n][k]["mean"] for n in ns], mk) for k, label, mk in (
            ("scratch", "DNN from scratch", "s-"), ("transfer", "transfer", "^-"),
            ("physics", "physical model refitted", "o-"), ("hybrid", "hybrid (physics + ELM)", "d--"))},
        "hlines": [(heavy["before"]["mean"], "before", {"color": "k", "ls": "--", "lw": 0.8}),
                   (heavy["source_as_is"]["mean"], "source as is", {"color": "C3", "ls": ":", "lw": 1.0}),
                   (phys["zero_shot"]["mean"], "physical model zero-shot", {"color": "C2", "ls": "-.", "lw": 1.0})],
        "xlabel": f"target-load ({H:g} kg) training samples", "ylabel": "mean error (mm)", "yscale": "log",
        "legend": 7}, figsize=(5, 3.4), tight=True)


# ----------------------------------------------------------------------------- seed 003: g3zi
def g3zi_label(k: str) -> str:
    """Table label of a method key; unknown ``<name>_bp`` keys get ``NAME-BP``."""
    if k in _LABELS:
        return _LABELS[k]
    return f"{k[:-3].upper()}-BP" if k.endswith("_bp") else k


_LABELS = {"before": "nominal IK (before; seed: Jacobi iteration)", "calibrated_ik": "calibrated-model IK",
           "calibrated_compliance_ik": "calibrated-model IK with compliance",
           "bp": "BP (random init)", "swo_bp": "SWO-BP", "aswo_bp": "ASWO-BP", "ga_bp": "GA-BP", "pso_bp": "PSO-BP",
           "aswo_bp_theoretical": "ASWO-BP, theoretical positions as input"}


def g3zi_tables(out: Path, R: dict) -> None:
    """tables.md of seed 003 (g3zi) from its results ``R``."""
    P, M = R["paper"], R["methods"]
    xyz = lambda fmt, d: {fmt.format(ax): d[ax] for ax in "xyz"}  # noqa: E731
    rows = [{"method": g3zi_label(k), **xyz("mean abs e{}", {ax: v["mean_abs"] for ax, v in m["axis"].items()}),
             "mean eucl.": m["mean"], "max eucl.": m["max"], **xyz("red. {} %", m["reduction_pct"])}
            for k, m in M.items()]
    rows += [{"method": "paper: Jacobi iteration (before)", **xyz("mean abs e{}", P["before_mean_abs_mm"])},
             {"method": "paper: ASWO-BP", **xyz("mean abs e{}", P["aswo_bp_mean_abs_mm"]),
              "mean eucl.": P["aswo_bp_mean_euclidean_mm"], **xyz("red. {} %", P["reduction_pct"])},
             {"method": "paper: ASWO-BP, theoretical input", **xyz("mean abs e{}", P["theoretical_input_mean_abs_mm"])}]
    t2 = []
    for k in [k for k in M if k.endswith("bp")]:
        m = M[k]
        j, r = m["joint_error_range"], {ax: [v["min"], v["max"]] for ax, v in m["axis"].items()}
        f = lambda v: f"{v[0]:.3g} ~ {v[1]:.3g}"  # noqa: E731
        t2.append({"model": g3zi_label(k), "d theta1 (deg)": f(j["theta1_deg"]), "d theta2 (deg)": f(j["theta2_deg"]),
                   "d d3 (mm)": f(j["d3_mm"]), "test MSE (std.)": f"{m['test_mse_standardised']:.2e}",
                   "Adam-phase val. MSE": f"{m['adam_best_val_mse']:.2e}",
                   "init MSE": m.get("init_mse_after", float("nan")), "init evals": m.get("init_evals", "–"),
                   "dX (mm)": f(r["x"]), "dY (mm)": f(r["y"]), "dZ (mm)": f(r["z"])})
    for k in ("ga_bp", "pso_bp", "swo_bp", "aswo_bp"):
        p = P["table2_simulation"][k]
        f = lambda v: f"{v[0]} ~ {v[1]}"  # noqa: E731
        t2.append({"model": f"paper: {g3zi_label(k)}", "test MSE (std.)": p["mse"],
                   "init MSE": P["best_fitness"][k.split('_')[0]], "dX (mm)": f(p["dx_range_mm"]),
                   "dY (mm)": f(p["dy_range_mm"]), "dZ (mm)": f(p["dz_range_mm"])})
    d, s, c = R["data"], R["summary"], R["config"]
    calib = [{"model": lab, "parameters identified": M[k]["n_identified"],
              "train (measured)": M[k]["forward_model_train_rmse_mm"],
              "held-out (measured)": M[k]["forward_model_test_rmse_mm"],
              "held-out (true, noise-free)": M[k]["forward_model_test_rmse_true_mm"],
              "IK: max model residual at reached targets": f"{M[k]['ik_model_residual_max_mm']:.1e}"}
             for k, lab in (("calibrated_ik", "DH errors"), ("calibrated_compliance_ik", "DH errors + compliance"))]
    text = [f"# Seed 003: G3Zi hydraulic arm, ASWO-BP inverse kinematics (robocal {R['robocal_version']}, "
            f"seed {R['seed']}{', quick' if R['quick'] else ''})", "",
            f"Digital twin: DH errors +-{c['dh_error_mm']} mm / +-{c['dh_error_deg']} deg, joint compliance "
            f"{c['compliance']:g} rad/(N m) on the revolute joints, payload {c['payload_kg']} kg, noise "
            f"{c['noise_mm']} mm. Structure the models do not share: link masses at "
            f"{', '.join(f'{v:g}' for v in c['com_fraction'])} of each DH segment (models: 0.5), drill centre of "
            f"mass ({', '.join(f'{v:g}' for v in c['payload_com_mm'])}) mm from the tool point (the compliance "
            f"model is told it), backlash {c['backlash_rad']:g} rad on every revolute joint (models: none). "
            f"Forward error "
            f"(true - nominal FK) mean |.| x, y, z = "
            + ", ".join(f"{v:.1f}" for v in d["forward_error_mean_abs_mm"].values())
            + " mm, of which gravity deflection (compliance) "
            + ", ".join(f"{v:.1f}" for v in d["gravity_deflection_mean_abs_mm"].values())
            + f" mm. Data: {d['n_samples']} samples, {d['n_train']} train / {d['n_val']} validation / "
            f"{d['n_test']} held-out targets. Compute time {s['time_s']:.1f} s.", "",
            f"**{R['network_input_note']}**", "",
            "## Positioning error at held-out targets (mm; reduction against nominal IK)", "",
            f"Nominal IK reached {R['methods']['before']['ik_converged']} of {d['n_test']} true target positions "
            f"within the joint limits, calibrated-model IK {R['methods']['calibrated_ik']['ik_converged']}, with "
            f"compliance {M['calibrated_compliance_ik']['ik_converged']} "
            "(the others end at the closest point the model allows).", "",
            markdown_table(rows, floatfmt=".2f"), "",
            "## Calibrated forward models (held-out configurations, Euclidean RMSE, mm)", "",
            markdown_table(calib, floatfmt=".3f"), "",
            "Compliance identified jointly with the DH errors, urad / (N m) (twin: "
            + ", ".join(f"{k[len('compliance_'):]} {v:g}" for k, v in
                        M["calibrated_compliance_ik"]["twin_compliance_urad_per_nm"].items())
            + "; fixed by the identifiability test: "
            + (", ".join(k for k in M["calibrated_compliance_ik"]["fixed"] if k.startswith("compliance_")) or "none")
            + "): "
            + ", ".join(f"{k[len('compliance_'):]} {v:.4f}" for k, v in
                        M["calibrated_compliance_ik"]["compliance_urad_per_nm"].items()) + ".", "",
            f"## Table 2 analogue: joint and position error ranges on the held-out set "
            f"({M['aswo_bp']['n_inputs']}-{'-'.join(str(h) for h in c['hidden'])}-7 network, "
            f"{M['aswo_bp']['n_weights']} weights; paper 12-22-18-7, 833)", "",
            markdown_table(t2, floatfmt=".3f"), "",
            "Init MSE: best training MSE (standardised outputs) of the weight search; the paper's value is its best "
            "fitness (Figure 9) on its own scale. Paper budget: N = 100, T = 50000; ours: "
            f"{c['init_pop']} x {c['init_iter']}.", ""]
    write_text_atomic(out / "tables.md", "\n".join(text))


def g3zi_figures(out: Path, R: dict, errs: dict) -> None:
    """Figures 9 and 12 analogues of seed 003: ``errs`` method key -> (M, 3) errors at the held-out targets, mm."""
    log = {"yscale": "log", "legend": 7}
    plot_lines(out / "fig9_init_and_training.png", [
        {"lines": {g3zi_label(k): h for k, h in R["init_history_best"].items()}, "xlabel": "iteration",
         "ylabel": "best training MSE (std.)", "title": "weight search (Figure 9 analogue)", **log},
        {"lines": {g3zi_label(k): h["val"] for k, h in R["training_loss"].items()}, "xlabel": "Adam epoch",
         "ylabel": "validation MSE (std.)", **log}], figsize=(10, 3.4))
    n = min(55, len(errs["before"]))
    i = np.arange(1, n + 1)
    shown = (("before", "o"), ("calibrated_ik", "x"), ("calibrated_compliance_ik", "+"), ("aswo_bp", "*"))
    plot_lines(out / "fig12_errors_per_target.png", [
        {"lines": {g3zi_label(k): (i, errs[k][:n, j], mk) for k, mk in shown}, "ms": 4,
         "hlines": [(0, None, {"color": "k", "lw": 0.6})], "ylabel": f"{'XYZ'[j]} error (mm)",
         "legend": 7 if j == 0 else None, "xlabel": "held-out target" if j == 2 else "",
         "title": f"first {n} held-out targets (Figure 12 analogue)" if j == 0 else ""} for j in range(3)],
        figsize=(8, 7), layout=(3, 1), sharex=True)


# ----------------------------------------------------------------------------- seed 000: delta
# ----------------------------------------------------------------------------- tables and figures
def delta_per_point_rows(targets, before, corr_deg, after, status) -> list[dict]:
    cb, ca = np.linalg.norm(before, axis=1), np.linalg.norm(after, axis=1)
    return [{"point": k + 1, "x_mm": targets[k, 0], "y_mm": targets[k, 1], "z_mm": targets[k, 2],
             "e_before_mm": cb[k], "dth1_deg": corr_deg[k, 0], "dth2_deg": corr_deg[k, 1],
             "dth3_deg": corr_deg[k, 2], "ex_after_mm": after[k, 0], "ey_after_mm": after[k, 1],
             "ez_after_mm": after[k, 2], "e_after_mm": ca[k], "status": str(status[k])} for k in range(len(targets))]


def delta_tables(out: Path, R: dict, ipso_key: str) -> None:
    """tables.md of seed 000 (delta) from its results ``R``."""
    m, P, n, s, c = R["forty_points"], R["paper"], R["network"], R["summary"], R["config"]
    paper_red = {ipso_key: P["ipso_40"]["mean_reduction_pct"], "psoga": P["psoga_40"]["mean_reduction_pct"]}
    rows = [{"method": k, "mean before (mm)": v["before"]["mean"], "mean after (mm)": a["mean"],
             "std after (mm)": a["std"], "max after (mm)": a["max"], "reduction %": r["mean"], "x red. %": r["x"],
             "y red. %": r["y"], "z red. %": r["z"], "made worse": a["points_made_worse"],
             "no valid corr.": v.get("n_no_valid_correction", 0), "model-only after (mm)": f"{a['true']['mean']:.2e}",
             "paper red. %": paper_red.get(k, "")}
            for k, v in m.items() for a in (v["after"],) for r in (a["reduction_pct"],)]
    nrows = [{"set": label, "compensation": meth, "mean before (mm)": v["before"]["mean"],
              "mean after (mm)": v["after"]["mean"], "std after (mm)": v["after"]["std"],
              "reduction %": v["after"]["reduction_pct"]["mean"], "made worse": v["after"]["points_made_worse"],
              "model-only after (mm)": f"{v['after']['true']['mean']:.2e}",
              "paper red. %": P["psoga_bp_40"]["mean_reduction_pct" if meth == "bp_predicted"
                                                else "psoga_optimised_reduction_pct"]}
             for label, key in (("held-out (all)", "held_out"),
                                (f"Table 7 ({n['table7_points']['bp_predicted']['after']['n']} pts)", "table7_points"))
             for meth in ("psoga_optimised", "bp_predicted") for v in (n[key][meth],)]
    sweep_rows = [{"method": k, **{f"T={T}: red. % / model (mm)": f"{v['mean_reduction_pct']:.2f} / "
                                                                  f"{v['model_after_mean_mm']:.2e}"
                                   for T, v in byT.items()}} for k, byT in R["budget_sweep"]["by_method"].items()]
    rast = [{"dim": d, "method": k, "final median": v["final_median"], "final mean": v["final_mean"]}
            for d, byd in R["rastrigin"]["by_dim"].items() for k, v in byd.items()]
    text = [f"# Seed 000: Delta robot angle compensation (robocal {R['robocal_version']}, seed {R['seed']})", "",
            f"True robot errors drawn once; repeatability noise sigma = {c['repeatability_sigma_mm']} mm "
            f"per axis (noise-floor mean error {s['noise_floor_mean_mm']:.4f} mm). Compute time {s['time_s']:.1f} s.",
            "",
            f"## Tables 3 and 5: {c['n_points']}-point compensation (paper: ipso 74.4 %, PSO-GA 83.3 %)", "",
            markdown_table(rows, floatfmt=".4f"), "",
            f"## Table 7: PSO-GA-BP predictive compensation (BP 3-{n['hidden']}-3, {n['epochs']} epochs, "
            f"goal reached: {n['reached_goal']}; paper: 83.8 %)", "",
            markdown_table(nrows, floatfmt=".4f"), "",
            f"Predicted corrections outside the search box: {n['n_pred_outside_search_box']}; outside joint limits: "
            f"{n['n_pred_outside_limits']}.", "",
            f"## Small budgets: measured mean reduction % / noise-free mean error (mm) after T iterations "
            f"(pop {R['budget_sweep']['pop_size']}, same {c['n_points']} points)", "",
            markdown_table(sweep_rows), "",
            f"## Figures 4 and 8: Rastrigin, best value after {R['rastrigin']['iterations']} iterations "
            f"(pop {R['rastrigin']['pop_size']}), over {R['rastrigin']['runs']} runs", "",
            markdown_table(rast, floatfmt=".4g"), ""]
    for key in (ipso_key, "psoga"):
        text += [f"## Tables 2/4: per-point results, {key}", "", markdown_table(R["forty_points_table"][key],
                                                                                 floatfmt=".4f"), ""]
    write_text_atomic(out / "tables.md", "\n".join(text))


def delta_figures(out, cfg: dict, R, inertia, point_results, ipso_key, before, after_ex, b40, o40, p40,
                  curve) -> None:
    """Figures 3-12 analogues of seed 000; ``inertia``: strategy -> (t / T, w) curves."""
    cfg, logy = SimpleNamespace(**cfg), {"yscale": "log", "legend": 7}
    plot_lines(out / "fig3_inertia_strategies.png", {  # Figure 3: inertia strategies
        "lines": inertia, "xlabel": "t / T", "ylabel": "inertia weight w", "legend": 7}, figsize=(5, 3.2))
    byd = R["rastrigin"]["by_dim"]
    plot_lines(out / "fig4_fig8_rastrigin.png", [  # Figures 4 and 8: Rastrigin
        {"lines": {k: v["median_curve"] for k, v in methods.items()}, "yscale": "symlog", "xlabel": "iteration",
         "ylabel": "best value (median)", "title": f"Rastrigin d = {d}"} for d, methods in byd.items()],
        figsize=(5 * len(byd), 3.2))
    plot_lines(out / "fig5_convergence_point1.png", {  # Figure 5: convergence on point 1
        "lines": {k: point_results[k][0]["history"][:, 0] for k in ("pso", ipso_key, "psoga")}, "yscale": "log",
        "xlabel": "iteration", "ylabel": "fitness of point 1 (mm)"}, figsize=(5, 3.2))
    i = np.arange(1, len(before) + 1)
    for k, name in ((ipso_key, "fig6_ipso_40_points.png"), ("psoga", "fig9_psoga_40_points.png")):  # Figures 6, 9
        plot_lines(out / name, {"lines": {"before": (i, np.linalg.norm(before, axis=1), "o-"),
                                          f"after {k}": (i, np.linalg.norm(point_results[k][1], axis=1), "s-"),
                                          "after exact (Newton)": (i, np.linalg.norm(after_ex, axis=1), "x:")},
                                "xlabel": "point", "ylabel": "comprehensive error (mm)", "ms": 3, **logy},
                   figsize=(7, 3.2))
    plot_lines(out / "fig_budget_sweep.png", {  # budget sweep (not in the seed): error after T iterations
        "lines": {m: ([int(t) for t in byT], [v["model_after_mean_mm"] for v in byT.values()], "o-")
                  for m, byT in R["budget_sweep"]["by_method"].items()}, "xscale": "log", "yscale": "log",
        "xlabel": "iterations T", "ylabel": "noise-free mean error (mm)",
        "title": f"{cfg.n_points} points, pop {cfg.pop_size}"}, figsize=(5, 3.2))
    plot_lines(out / "fig11_training.png", {  # Figure 11: training MSE
        "lines": {None: (np.arange(1, curve.size + 1), curve)}, "hlines": [(cfg.mse_goal, "goal", {
            "color": "k", "ls": "--", "lw": 0.8})], "yscale": "log", "xlabel": "epoch",
        "ylabel": "MSE (scaled outputs)"}, figsize=(5, 3.2))
    i = np.arange(1, len(b40) + 1)
    plot_lines(out / "fig12_psoga_bp.png", {  # Figure 12: BP predictive compensation
        "lines": {lab: (i, np.linalg.norm(e, axis=1), mk) for e, lab, mk in (
            (b40, "uncompensated", "o-"), (o40, "PSO-GA optimised", "s-"), (p40, "PSO-GA-BP predicted", "^-"))},
        "xlabel": "held-out point", "ylabel": "comprehensive error (mm)", "ms": 3, **logy}, figsize=(7, 3.2))


# ----------------------------------------------------------------------------- seed 002 stage 1: irb120-geometric
def _seed_line(label: str, v, reference_mm: float) -> str:
    d = rmse_spread(v, reference_mm)
    return (f"{label} over {d['n_splits']} random splits: mean {np.mean(v):.3f}, median "
            f"{d['rmse_median_over_seeds_mm']:.3f}, range {d['rmse_min_over_seeds_mm']:.3f}-"
            f"{d['rmse_max_over_seeds_mm']:.3f} mm; {d['n_splits_at_most_reference']} of {d['n_splits']} at or below "
            f"{reference_mm} mm (an independent least-squares fit reaches 1.38-1.40 mm).")


def irb120_geometric_figures(out: Path, proto: dict, cfg: dict, labels: dict) -> list[str]:
    """Figures 6-8 analogues of seed 002 stage 1 (protocol cases); ``labels``: method key -> label. File names."""
    from .figures import plot_boxplots, plot_curves, plot_point_errors

    cfg, _LABEL = SimpleNamespace(**cfg), labels
    n = cfg.max_iter + 1
    curves = {_LABEL[m]: np.mean([pad_curve(h, n) for h in proto["curves"][m]], axis=0) for m in cfg.methods}
    files = []
    plot_curves(curves, out / "fig7_convergence.png",
                title=f"RobotCali, training RMSE per iteration (mean of {cfg.n_cases} cases)",
                ylabel="training RMSE (mm)")
    files.append("fig7_convergence.png")
    plot_boxplots({_LABEL[m]: [s["rmse"] for s in proto["per_case"][m]] for m in cfg.methods},
                  out / "fig6_rmse_boxplot.png", title="held-out RMSE over protocol cases")
    files.append("fig6_rmse_boxplot.png")
    pe = proto["point_errors_case0"]
    plot_point_errors({("before" if k == "before" else _LABEL[k]): np.asarray(v) for k, v in pe.items()},
                      out / "fig8_point_errors.png",
                      title=f"protocol case 1 of {cfg.n_cases}: held-out |cable length error| "
                            "(legend: this case's RMSE; Table 4 is the mean over cases)")
    files.append("fig8_point_errors.png")
    return files


def _geo_label(key: str, labels: dict) -> str:
    return "before" if key == "before" else labels[key]


def irb120_geometric_tables(table3, cfg: dict, proto, literal, random_res, random_off, grouped, *, paper: dict,
                            labels: dict, split_methods) -> dict:
    """Tables 3-5 (ours beside the paper's), the whole-dataset table and the literal-rule table (rows of dicts)."""
    S, cfg, PAPER, _LABEL = proto["summary"], SimpleNamespace(**cfg), paper, labels
    _label = lambda key: _geo_label(key, labels)  # noqa: E731
    table4 = []
    for key in ["before"] + list(cfg.methods):
        ours, paper = S[key], PAPER["table4"].get(key, {})
        table4.append({"method": _label(key), "RMSE": ours["rmse"], "paper RMSE": paper.get("rmse"),
                       "Std": ours["std"], "paper Std": paper.get("std"), "Max": ours["max"],
                       "paper Max": paper.get("max"), "time (s)": ours.get("time_s"),
                       "paper time (s)": paper.get("time_s"), "iterations": ours.get("n_iter")})
    table5 = []
    for m, d in proto["wilcoxon"].items():
        pp = PAPER["table5"].get(m)
        table5.append({"MRBMO vs": _LABEL[m], **{f"{k} {w}": d[k][v] for k in ("rmse", "std", "max")
                                                for w, v in (("R+", "R+"), ("R-", "R-"), ("p", "p_value"))},
                       "paper (R+, R-, p)": f"{pp['R+']}, {pp['R-']}, {pp['p_value']}" if pp else "-"})
    splits = []
    for key in ["before"] + list(split_methods):
        if key in random_res or key in grouped:
            r, g = random_res.get(key, {}), grouped.get(key, {})
            splits.append({"method": _label(key), "random 80/20 RMSE": r.get("rmse"), "random max": r.get("max"),
                           "grouped 5-fold RMSE (pooled)": g.get("rmse"),
                           "grouped mean of folds": g.get("mean_split_rmse"),
                           "time per fit (s)": r.get("time_s")})
    splits += [{"method": f"{_LABEL[key]} + one length offset per run", "random 80/20 RMSE": random_off[key]["rmse"],
                "random max": random_off[key]["max"], "time per fit (s)": random_off[key]["time_s"]}
               for key in ("lm", "lm_box") if key in random_off]
    lit = [{"method": _label(key), "RMSE": s["rmse"], "Std": s["std"], "Max": s["max"], "iterations": s.get("n_iter"),
            "time (s)": s.get("time_s")} for key in ["before"] + list(cfg.methods) if literal
           for s in (literal["summary"][key],)]
    return {"table3": table3, "table4": table4, "table5": table5, "splits": splits,
            "literal": lit}


def irb120_geometric_markdown(cfg: dict, t: dict, lm_seeds: dict, seed_methods, reference_mm: float) -> str:
    """tables.md of seed 002 stage 1 from :func:`irb120_geometric_tables` ``t``."""
    cfg = SimpleNamespace(**cfg)
    md = [
        "# irb120-geometric: seed 002 stage 1 on RobotCali", "",
        f"Protocol: {cfg.n_cases} cases x {cfg.case_size} random samples, 80/20, population {cfg.pop_size}, "
        f"at most {cfg.max_iter} iterations, stop after {cfg.patience} iterations improving < {cfg.tol} mm. "
        "Held-out (test) errors, mean over cases. Paper = seed 002 Table 4.", "",
        "## Table 4 (ours vs paper)", markdown_table(t["table4"]), "",
        "## Table 5: Wilcoxon signed-rank, MRBMO vs each (R+ = ranks where MRBMO is better)",
        markdown_table(t["table5"]), "",
        "## Whole dataset (1042 samples): random 80/20 and grouped 5-fold by run (held-out RMSE, mm)",
        markdown_table(t["splits"]), "",
        "LM over random split seeds (held-out RMSE, mm): " + "; ".join(
            f"seed {s}: before {v['before']:.3f}, LM {v['lm']:.3f}"
            + (f", LM re-linearised {v['lm_relin']:.3f}" if "lm_relin" in v else "") for s, v in lm_seeds.items()),
        "",
        _seed_line("LM", [v["lm"] for v in lm_seeds.values()], reference_mm),
        _seed_line("LM re-linearised", [v["lm_relin"] for v in lm_seeds.values()], reference_mm)
        if "lm_relin" in seed_methods
        else "",
        "",
        "The re-linearised LM lands on the least-squares optimum of all 24 DH parameters and Pd (an independent "
        "scipy fit with its own kinematics agrees; tests/calibrate/test_robotcali_lm.py), so its spread over split "
        "seeds is the geometric model's, not the solver's: what is left is the per-run cable offsets (see the "
        "'one length offset per run' rows), which no geometry explains. The default LM keeps parameters that are "
        "redundant at the nominal geometry fixed, and gives up training fit for plausible values.",
        "",
    ]
    if t["literal"]:
        md += ["## Protocol with the stopping rule read literally (patience 1)", markdown_table(t["literal"]), ""]
    md += ["## Table 3: identified DH errors (MRBMO mean over cases; LM on the random 80/20 training set)",
           markdown_table(t["table3"], floatfmt=".4f"), ""]
    return "\n".join(md)


# ----------------------------------------------------------------------------- seed 002: irb120
def _gnn_rows(R: dict, models) -> list[dict]:
    rows = []
    for kind, res in R.items():
        for stage in ["before", "geometric", *models]:
            s = res["stats"][stage]
            rows.append({"evaluation": kind, "stage": stage, "rmse": s["rmse"], "std": s["std"], "max": s["max"],
                         "mean": s["mean"], "time_s": res["time_s"].get(stage)})
    return rows


def _gnn_paper_rows(paper: dict) -> list[dict]:
    rows = [{"stage": k, **v} for k, v in paper["table7"].items()]
    rows += [{"stage": f"{k} (Table 6)", **v} for k, v in paper["table6"].items()]
    return rows


_GNN_UNIT = {"protocol": "case", "random": "split", "grouped": "fold", "new_session": "fold"}


def irb120_outputs(out: Path, results: dict, R: dict, errs: dict, models) -> None:
    """tables.md and figures of seed 002 end to end: ``R`` evaluation -> results, ``errs`` evaluation -> per-split
    held-out errors by stage."""
    from .figures import plot_boxplots, plot_curves, plot_point_errors

    lines = ["# Seed 002 on RobotCali: geometric + learned compensation (held-out RMSE, mm)\n"]
    for kind, res in R.items():
        lines.append(f"\n## {kind}: {res['split']}; geometric stage: {res['geometric_method']}\n")
        lines.append(markdown_table([r for r in _gnn_rows({kind: res}, models)],
                                    ["stage", "rmse", "std", "max", "mean", "time_s"]))
    lines.append("\n## Paper (seed 002, Tables 6 and 7, its protocol)\n")
    lines.append(markdown_table(_gnn_paper_rows(results["paper"]), ["stage", "rmse", "std", "max"]))
    write_text_atomic(out / "tables.md", "".join(lines))
    stages = ("before", "geometric", *models)
    for kind, per_split in errs.items():
        # every split's held-out points, pooled; the legend gives the table's RMSE (the mean over splits)
        n, unit = len(per_split), _GNN_UNIT.get(kind, "split")
        show = {s: np.concatenate([e[s] for e in per_split]) for s in stages if s in per_split[0]}
        what = (f"{kind}: all {n} {unit}s' held-out points pooled ({len(next(iter(show.values())))} points)"
                if n > 1 else f"{kind}: held-out points of the one {unit} ({len(next(iter(show.values())))} points)")
        legend_label = f"RMSE, mean of {n} {unit}s," if n > 1 else "RMSE"
        plot_point_errors(show, out / f"point_errors_{kind}.png", title=f"RobotCali |cable length error|, {what}",
                          legend_rmse={s: R[kind]["stats"][s]["rmse"] for s in show}, legend_label=legend_label)
        plot_boxplots({k: np.abs(v) for k, v in show.items()}, out / f"boxplot_{kind}.png",
                      title=f"|error| per test point, {what}", ylabel="|error| (mm)")
    for kind, res in R.items():
        curves = res["loss_curves_first_split"]
        if curves:
            plot_curves(curves, out / f"loss_curves_{kind}.png",
                        title=f"training loss, {kind}: {_GNN_UNIT.get(kind, 'split')} 1 of {res['n_splits']}",
                        xlabel="epoch", ylabel="MSE (standardised)", logy=True)


# ----------------------------------------------------------------------------- twin
_TWIN_STAGE_DESC = {
    "nominal": "nominal robot, tracker frame fitted (before calibration)",
    "geometric": "geometric calibration (LM: DH + base + tool)",
    "open_loop_nominal": "nominal commands, no correction",
    "geometric_compliance": "geometry + joint compliance (LM, masses at segment middles, payload at its centre)",
    "geometric_compliance_backlash": "geometry + joint compliance + backlash (LM, the same masses)",
}


def _twin_stage_desc(name: str, models: dict) -> str:
    if name in _TWIN_STAGE_DESC:
        return _TWIN_STAGE_DESC[name]
    if name.startswith("geometric_compliance_") and name not in _TWIN_STAGE_DESC:
        return "geometry + compliance, then " + _twin_stage_desc(name[len("geometric_compliance_"):], models)[
            len("geometric + "):]
    kw = models.get(name, {})
    return (f"geometric + learned residual ({kw.get('model', 'gp')}, {kw.get('frame', 'joint1')} frame"
            f"{', one model per axis' if kw.get('per_output', True) else ''})")


def twin_outputs(out: Path, R: dict, errs: dict, models: dict) -> list[str]:
    """tables.md and the histograms of the twin experiment: ``R`` its results, ``errs`` "held_out" / "closed_loop" ->
    stage -> (M, 3) errors (mm), ``models`` its learned models (name -> ResidualModel keywords). Figure names."""
    from .figures import plot_histograms

    noise, stat = R["noise_rmse_mm"], ("rmse", "std", "max", "mean")
    held_rows = [{"stage": name, "what": _twin_stage_desc(name, models), **{k: h[k] for k in stat},
                  "rmse / noise": h["ratio_to_noise"], "noise-free rmse": h.get("noise_free_rmse_mm")}
                 for name, h in R["held_out"].items()]
    loop_rows = [{"commands": name, "what": _twin_stage_desc(name, models), "converged": f"{c['n_converged']}/"
                  f"{c['n_targets']}", **{k: R["stats"]["closed_loop"][name][k] for k in stat},
                  "rmse / noise": c["true_ratio_to_noise"], "measured rmse": c["measured_rmse_mm"],
                  "rmse, all targets": c["all_true_rmse_mm"]} for name, c in R["closed_loop"].items()]
    sc = R["scenario"]
    floor = [{"quantity": "tracker noise, 3-D RMSE of the held-out measurements", "mm": noise},
             {"quantity": f"expected: {sc['noise_mm']:g} mm per coordinate x sqrt(3)",
              "mm": R["noise_rmse_expected_mm"]},
             {"quantity": "joint compliance deflection (payload + links), RMS over held-out poses",
              "mm": R["compliance_deflection_rmse_mm"]},
             {"quantity": f"of which the {sc['payload_kg']:g} kg payload", "mm": R["payload_part_rmse_mm"]}]
    if "backlash_part_rmse_mm" in R:
        floor.append({"quantity": f"backlash ({sc['backlash_rad']:g} rad per joint), RMS over held-out poses",
                      "mm": R["backlash_part_rmse_mm"]})
    comp_rows = [{"joint": i + 1, "twin (urad/(N m))": tv,
                  "identified": R["compliance_identified_urad_per_nm"].get(f"compliance_j{i + 1}")
                  if f"compliance_j{i + 1}" not in R["physics_fixed"] else "fixed (no effect on the data)"}
                 for i, tv in enumerate(R.get("compliance_true_urad_per_nm", ()))]
    md = [
        "# twin: IRB 120 digital twin, geometric + learned compensation and the closed loop",
        "",
        f"Twin: DH errors +-{sc['dh_error_mm']:g} mm / +-{sc['dh_error_deg']:g} deg, joint compliance "
        f"{sc['compliance_rad_per_nm']:g} rad/(N m) under gravity with a {sc['payload_kg']:g} kg payload "
        f"(centre {list(sc['payload_com_mm'])} mm from the tool point), link point masses at fractions "
        f"{list(sc['com_fraction'])} of their segments, backlash {sc['backlash_rad']:g} rad per joint, tracker "
        f"noise {sc['noise_mm']:g} mm per coordinate. {sc['n_train']} training poses, {sc['n_test']} held-out poses "
        f"(Latin hypercube in joint space), seed {R['seed']}{', quick' if R['quick'] else ''}. "
        f"Geometric stage: {R['geometric_identified']} parameters identified, {len(R['geometric_fixed'])} fixed. "
        "Errors are 3-D distances (mm): rmse = sqrt(mean |e|^2); std, max, mean of |e|.",
        "",
        "## Held-out poses: measured minus predicted position (mm)",
        markdown_table(held_rows),
        "",
        "## Closed loop: true landing minus target (mm), over the converged targets",
        "Targets are the nominal robot's tool positions of the held-out poses in the tracker frame; the corrected "
        "command is executed on the true twin. 'measured rmse' is the landing as the tracker sees it (with noise); "
        "'rmse, all targets' includes targets whose corrected command did not converge.",
        "",
        markdown_table(loop_rows),
        "",
        "## Noise floor and non-geometric error size",
        markdown_table(floor),
        "",
    ]
    if comp_rows:
        md += ["## Joint compliance: twin and identified (geometry + compliance stage)",
               "The model puts each link's mass at the middle of its segment; the twin does not, so the identified "
               "values absorb the difference in torque and are not expected to equal the twin's.", "",
               markdown_table(comp_rows), ""]
    write_text_atomic(out / "tables.md", "\n".join(md))
    held = {k: np.linalg.norm(v, axis=1) for k, v in errs["held_out"].items()}
    loop = {k: np.linalg.norm(v, axis=1) for k, v in errs["closed_loop"].items() if len(v)}
    figures = {"held_out_errors.png": (held, f"held-out |measured - predicted| per stage "
                                             f"({len(next(iter(held.values())))} poses)"),
               "closed_loop_landing_errors.png": (loop, "closed loop: |true landing - target| (converged targets)")}
    for name, (groups, title) in figures.items():
        plot_histograms(groups, out / name, vline=noise, logx=True, vline_label=f"noise {noise:.3f} mm", title=title,
                        xlabel="|error| (mm, log scale)")
    return list(figures)
