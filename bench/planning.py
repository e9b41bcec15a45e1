"""Benchmark: planned measurement poses (greedy + exchange D-optimal) against random poses.

Side by side in one process, on digital twins of the ABB IRB 120 and of the
UR10 (``make_twin``: DH errors +-0.5 mm / +-0.2 deg, a tracker 2 m away,
position measurement, noise 0.02 mm per coordinate), ``--seeds`` twins each:

* for every N of a grid, the N poses planned by :func:`robocal.calibrate.plan_poses`
  (criterion D, ``--candidates`` Latin-hypercube candidates in the joint
  limits, 5 % margin) and N random poses (the library's default plan:
  :func:`robocal.simulate.sample_joints`, Latin hypercube, same margin) are
  measured on the twin and calibrated (``GeometricCalibrator``, position, LM);
* held-out RMSE of measured minus predicted positions on 1000 further random
  poses (with their noise), the noise-free model error on them, and the noise
  floor (3-D RMSE of the held-out noise itself);
* the checks of issue 14: planned poses reach the accuracy random poses reach
  with at least 2x as many (planned at N against random at 2N, and the
  random-equivalent N by log-log interpolation), and at N = 2 x the parameter
  count planned is within 1.2x the noise floor;
* the first-order prediction: model error = noise x ``rms_gain`` of the poses,
  and the bound no selection from the candidates can beat (largest candidate
  leverage / p: see docs/results/planning.md);
* timing: planning 50 poses out of 5000 candidates, D and O1, best and median
  of ``--repeats``, with the machine load.

Prints tables with the ratios; writes ``bench/out/planning.json``,
``docs/results/planning.md`` and ``docs/results/planning.png``.
Run: ``.venv/bin/python bench/planning.py [--seeds 5] [--candidates 5000] [--quick]``.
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
from robocal.calibrate import GeometricCalibrator, plan_poses
from robocal.errors import IdentifiabilityWarning
from robocal.report import markdown_table, save_figure_atomic, write_json_atomic, write_text_atomic
from robocal.simulate import make_twin, sample_joints

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out" / "planning.json"
DOC = ROOT / "docs" / "results" / "planning.md"
FIG = ROOT / "docs" / "results" / "planning.png"
ROBOTS = ("abb_irb120", "ur10")
LABELS = {"abb_irb120": "ABB IRB 120", "ur10": "UR10"}
NOISE = 0.02
MARGIN = 0.05
N_TEST = 1000


def _rmse(e) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


def _fit_score(twin, q, seed, qt, yt, ytrue) -> dict:
    y = twin.measure(q, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        # plain least squares, as the page's numbers were measured (the planner's first-order theory is LS)
        cal = GeometricCalibrator(twin.nominal, measurement="position", priors=False).fit(q, y)
    p = cal.predict(qt)
    return {"rmse": _rmse(p - yt), "model_error": _rmse(p - ytrue), "n_identified": len(cal.identified_)}


def _n_equivalent(n_rand, r_rand, value) -> float:
    """Random N reaching ``value`` (log-log interpolation of the decreasing random curve; nan outside it)."""
    x, y = np.log(np.asarray(n_rand, float)), np.log(np.asarray(r_rand, float))
    y = np.minimum.accumulate(y)  # a monotone envelope (means over seeds can wiggle)
    v = np.log(value)
    if v > y[0] or v < y[-1]:
        return float("nan") if v < y[-1] else float(np.exp(x[0]))
    return float(np.exp(np.interp(-v, -y, x)))


def run_robot(name: str, seeds: int, n_candidates: int, quick: bool, log) -> dict:
    nominal = make_twin(name, seed=0).nominal
    probe = plan_poses(nominal, 12, n_candidates=min(n_candidates, 2000), seed=0, n_random=0)
    p = len(probe.parameters)
    # fewest poses the calibrator takes: one position equation per parameter before the identifiability test
    n_min = -(-len(probe.fixed + probe.parameters) // 3)
    grid = [12, 24, 2 * p] if quick else sorted({n_min, 12, 16, 24, 32, 2 * p, 64, 96})
    rgrid = sorted(set(grid) | {2 * n for n in grid})
    runs = []
    bounds = []
    for s in range(seeds):
        base = 1000 * (ROBOTS.index(name) + 1) + 10 * s
        twin = make_twin(name, seed=base, noise_mm=NOISE)
        qt = sample_joints(twin.nominal, N_TEST, margin=MARGIN, seed=base + 1)
        yt = twin.measure(qt, seed=base + 2)
        ytrue = twin.true_values(qt)
        floor = _rmse(yt - ytrue)
        ref = None
        for n in grid:
            t = time.perf_counter()
            pl = plan_poses(twin.nominal, n, n_candidates=n_candidates, criterion="D", margin=MARGIN, seed=base + 3,
                            n_random=0)
            t_plan = time.perf_counter() - t
            ref = ref or pl
            r = _fit_score(twin, pl.q, base + 100 + n, qt, yt, ytrue)
            runs.append({"seed": s, "poses": "planned", "n": n, **r, "noise_floor": floor,
                         "rms_gain": pl.values["rms_gain"], "D": pl.values["D"], "O1": pl.values["O1"],
                         "plan_time_s": t_plan})
            log(f"{name} seed {s} planned N={n:3d}: held-out {r['rmse']:.4f} mm, model {r['model_error']:.4f} mm "
                f"(plan {t_plan:.1f} s)")
        for n in grid:  # I-optimality: the same candidates (same seed), trace(M A^-1) minimised
            pl = plan_poses(twin.nominal, n, n_candidates=n_candidates, criterion="I", margin=MARGIN, seed=base + 3,
                            n_random=0)
            r = _fit_score(twin, pl.q, base + 100 + n, qt, yt, ytrue)
            runs.append({"seed": s, "poses": "planned_I", "n": n, **r, "noise_floor": floor,
                         "rms_gain": pl.values["rms_gain"], "D": pl.values["D"], "O1": pl.values["O1"]})
        for n in rgrid:
            q = sample_joints(twin.nominal, n, margin=MARGIN, seed=base + 5000 + n)
            r = _fit_score(twin, q, base + 200 + n, qt, yt, ytrue)
            c = ref.criteria(q)
            runs.append({"seed": s, "poses": "random", "n": n, **r, "noise_floor": floor,
                         "rms_gain": c["rms_gain"], "D": c["D"], "O1": c["O1"]})
        # the ceiling of any selection from these candidates (see the docs): max leverage / p
        G = ref.rows(ref.candidates[ref.feasible])
        h = np.einsum("ckp,pq,ckq->c", G, np.linalg.inv(ref.candidate_information), G)
        bounds.append(float(h.max() / G.shape[2]))
        log(f"{name} seed {s}: noise floor {floor:.4f} mm, max leverage / p {bounds[-1]:.2f}")
    # ---- summary per N
    rows = []
    floor = float(np.mean([r["noise_floor"] for r in runs if r["poses"] == "random" and r["n"] == rgrid[0]]))
    agg = {}
    for kind, g in (("planned", grid), ("planned_I", grid), ("random", rgrid)):
        for n in g:
            sel = [r for r in runs if r["poses"] == kind and r["n"] == n]
            agg[(kind, n)] = {k: (float(np.mean([r[k] for r in sel])), float(np.std([r[k] for r in sel])))
                              for k in ("rmse", "model_error", "rms_gain")}
    r_rand = [agg[("random", n)]["rmse"][0] for n in rgrid]
    m_rand = [agg[("random", n)]["model_error"][0] for n in rgrid]
    g_rand = [agg[("random", n)]["rms_gain"][0] for n in rgrid]
    for n in rgrid:
        row = {"N": n, "N / p": n / p}
        for kind in ("planned", "random"):
            a = agg.get((kind, n))
            row[f"{kind} held-out rmse"] = None if a is None else a["rmse"][0]
            row[f"{kind} sd"] = None if a is None else a["rmse"][1]
            row[f"{kind} model error"] = None if a is None else a["model_error"][0]
            row[f"{kind} predicted"] = None if a is None else NOISE * a["rms_gain"][0]
        if n in grid:
            pr, pm = agg[("planned", n)]["rmse"][0], agg[("planned", n)]["model_error"][0]
            row["planned / floor"] = pr / floor
            row["random at 2N held-out"] = agg[("random", 2 * n)]["rmse"][0]
            row["planned <= random at 2N"] = bool(pr <= agg[("random", 2 * n)]["rmse"][0])
            row["random-equivalent N / N"] = _n_equivalent(rgrid, r_rand, pr) / n
            row["same, on the model error"] = _n_equivalent(rgrid, m_rand, pm) / n
            row["same, first order"] = _n_equivalent(rgrid, g_rand, agg[("planned", n)]["rms_gain"][0]) / n
        else:
            row["planned / floor"] = None
        row["random / floor"] = agg[("random", n)]["rmse"][0] / floor
        rows.append(row)
    i_rows = []
    for n in grid:
        d, i = agg[("planned", n)], agg[("planned_I", n)]
        i_rows.append({"N": n, "D held-out": d["rmse"][0], "I held-out": i["rmse"][0], "I sd": i["rmse"][1],
                       "D model error": d["model_error"][0], "I model error": i["model_error"][0],
                       "D rms_gain": d["rms_gain"][0], "I rms_gain": i["rms_gain"][0],
                       "random at 2N": agg[("random", 2 * n)]["rmse"][0],
                       "I <= random at 2N": bool(i["rmse"][0] <= agg[("random", 2 * n)]["rmse"][0]),
                       "I equiv. N / N": _n_equivalent(rgrid, r_rand, i["rmse"][0]) / n})
    at2p = next(r for r in rows if r["N"] == 2 * p)
    planned_rows = [r for r in rows if r["N"] in grid]
    return {"robot": name, "label": LABELS[name], "n_parameters": p, "parameters": probe.parameters,
            "fixed": probe.fixed, "grid_planned": grid, "grid_random": rgrid, "noise_floor_mm": floor,
            "leverage_bound": {"mean": float(np.mean(bounds)), "per_seed": bounds},
            "rows": rows, "i_rows": i_rows, "runs": runs,
            "checks": {
                "planned_at_N_le_random_at_2N": [r["planned <= random at 2N"] for r in planned_rows],
                "random_equivalent_ratio": [r["random-equivalent N / N"] for r in planned_rows],
                "random_equivalent_ratio_model_error": [r["same, on the model error"] for r in planned_rows],
                "random_equivalent_ratio_first_order": [r["same, first order"] for r in planned_rows],
                "two_x_target_met": all(r["planned <= random at 2N"] for r in planned_rows),
                "i_planned_at_N_le_random_at_2N": [r["I <= random at 2N"] for r in i_rows],
                "i_random_equivalent_ratio": [r["I equiv. N / N"] for r in i_rows],
                "planned_at_2p_over_floor": at2p["planned / floor"],
                "random_at_2p_over_floor": at2p["random / floor"],
                "within_1_2_noise_floor_met": bool(at2p["planned / floor"] <= 1.2)}}


def timing(n_candidates: int, repeats: int) -> list[dict]:
    out = []
    for name in ROBOTS:
        nominal = make_twin(name, seed=0).nominal
        for crit in ("D", "O1"):
            ts, pl = [], None
            for k in range(repeats):
                t = time.perf_counter()
                pl = plan_poses(nominal, 50, n_candidates=n_candidates, criterion=crit, seed=k)
                ts.append(time.perf_counter() - t)
            out.append({"robot": name, "criterion": crit, "n": 50, "candidates": n_candidates,
                        "best_s": float(min(ts)), "median_s": float(np.median(ts)), "times_s": ts,
                        "under_10_s": bool(np.median(ts) < 10.0), "sweeps": pl.n_sweeps, "swaps": pl.n_swaps,
                        "value": pl.values[crit], "greedy_value": pl.greedy_values[crit],
                        "random_value": pl.random_values[crit]})
    return out


def figure(res: dict):
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(res["robots"]), figsize=(6.0 * len(res["robots"]), 8.0), squeeze=False)
    for j, rr in enumerate(res["robots"].values()):
        p = rr["n_parameters"]
        for i, (key, title) in enumerate((("rmse", "held-out RMSE (measured - predicted), mm"),
                                          ("model_error", "model error (true - predicted, noise-free), mm"))):
            ax = axes[i, j]
            for kind, color, grid in (("planned", "C0", rr["grid_planned"]), ("random", "C1", rr["grid_random"])):
                m = [np.mean([r[key] for r in rr["runs"] if r["poses"] == kind and r["n"] == n]) for n in grid]
                s = [np.std([r[key] for r in rr["runs"] if r["poses"] == kind and r["n"] == n]) for n in grid]
                what = "D-optimal, greedy + exchange" if kind == "planned" else "Latin hypercube"
                ax.errorbar(grid, m, yerr=s, marker="o", ms=4, capsize=3, color=color, label=f"{kind} ({what})")
                if key == "model_error":
                    pred = [NOISE * np.mean([r["rms_gain"] for r in rr["runs"] if r["poses"] == kind and r["n"] == n])
                            for n in grid]
                    ax.plot(grid, pred, ls="--", color=color, lw=1, label=f"{kind}: first-order prediction")
            if key == "rmse":
                f = rr["noise_floor_mm"]
                ax.axhline(f, color="k", lw=1, label=f"noise floor {f:.4f} mm")
                ax.axhline(1.2 * f, color="k", lw=1, ls=":", label="1.2 x noise floor")
            ax.axvline(2 * p, color="grey", lw=0.8, ls="-.", label=f"N = 2p = {2 * p}")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(sorted(set(rr["grid_planned"]) | {2 * rr["grid_planned"][-1]}))
            ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%.3f"))
            ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%.3f"))
            ax.tick_params(axis="y", which="both", labelsize=7)
            ax.tick_params(axis="x", labelsize=7)
            ax.set_xlabel("poses measured N")
            ax.set_ylabel(title)
            ax.set_title(f"{rr['label']} twin, position, noise {NOISE} mm ({p} parameters)", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _pm(m, sd) -> str:
    return "–" if m is None else f"{m:.4f} ± {sd:.4f}"


def _doc_row(r: dict) -> dict:
    """A compact row of the docs table (mean ± sd over seeds, mm)."""
    def f(k):
        return r.get(k)

    def ratio(k):
        v = r.get(k)
        return "–" if v is None or not np.isfinite(v) else f"{v:.2f}"

    return {"N": r["N"], "planned held-out": _pm(f("planned held-out rmse"), f("planned sd")),
            "random held-out": _pm(f("random held-out rmse"), f("random sd")),
            "random at 2N": f("random at 2N held-out"), "planned / floor": ratio("planned / floor"),
            "random / floor": ratio("random / floor"),
            "model error planned": f("planned model error"), "model error random": f("random model error"),
            "1st order planned": f("planned predicted"), "1st order random": f("random predicted"),
            "equiv. N / N (held-out)": ratio("random-equivalent N / N"),
            "equiv. N / N (1st order)": ratio("same, first order")}


def _fmt_ratios(v) -> str:
    return ", ".join("–" if not np.isfinite(x) else f"{x:.2f}" for x in v)


def write_doc(res: dict) -> str:
    cfg = res["config"]
    L = [f"# planning: planned against random measurement poses (issue 14)", "",
         f"Produced by `.venv/bin/python bench/planning.py` (robocal {res['robocal_version']}, {cfg['seeds']} seeds, "
         f"{cfg['candidates']} candidates, {res['machine']}).", "",
         "Twins (`make_twin`): DH errors +-0.5 mm / +-0.2 deg, a tracker 2 m away (unknown instrument frame and tool "
         f"offset identified too), position measurement, noise {NOISE} mm per coordinate, no non-geometric effects. "
         "Planned: `plan_poses(nominal, N, criterion='D')`, greedy start and exchange refinement over "
         f"{cfg['candidates']} Latin-hypercube candidates in the joint limits ({int(MARGIN * 100)} % margin). Random: "
         "`sample_joints(nominal, N)` (Latin hypercube, same margin), the library's default plan. Both calibrated "
         f"by `GeometricCalibrator(measurement='position', priors=False)` (LM, plain least squares). Held out: {N_TEST} further random poses per twin. "
         "'held-out rmse' is measured minus predicted (with the held-out noise), 'model error' true minus predicted "
         "(noise-free), 'predicted' the first-order model error noise x `rms_gain` of the poses. Means over the "
         "seeds, ± the standard deviation over seeds; lengths in mm. p: parameters identified. 'equiv. N / N': "
         "the number of random poses that reach the planned poses' accuracy (log-log interpolation of the random "
         "curve), over N. Plan your own poses with `robocal plan --robot abb_irb120 --n 48 --out poses.csv` or "
         "`robocal.calibrate.plan_poses`.", ""]
    for rr in res["robots"].values():
        c = rr["checks"]
        p = rr["n_parameters"]
        L += [f"## {rr['label']} (p = {p}: {', '.join(rr['parameters'])}; fixed as unidentifiable: "
              f"{', '.join(rr['fixed'])})", "",
              f"Noise floor (3-D RMSE of the held-out noise): {rr['noise_floor_mm']:.4f} mm.", ""]
        L += [markdown_table([_doc_row(r) for r in rr["rows"]], floatfmt=".4f"), ""]
        L += [f"- planned at N against random at 2N (held-out RMSE): "
              f"{sum(c['planned_at_N_le_random_at_2N'])} of {len(c['planned_at_N_le_random_at_2N'])} N "
              f"reach it; **2x target {'met' if c['two_x_target_met'] else 'missed'}**. Random-equivalent N / N "
              f"for N = {', '.join(str(n) for n in rr['grid_planned'])}: {_fmt_ratios(c['random_equivalent_ratio'])} "
              f"(on the model error: {_fmt_ratios(c['random_equivalent_ratio_model_error'])}; first order, "
              f"without the seed-to-seed scatter: {_fmt_ratios(c['random_equivalent_ratio_first_order'])}).",
              f"- at N = 2p = {2 * p}: planned {c['planned_at_2p_over_floor']:.3f} x the noise floor "
              f"(random {c['random_at_2p_over_floor']:.3f} x); **1.2x target "
              f"{'met' if c['within_1_2_noise_floor_met'] else 'missed'}**.",
              f"- largest candidate leverage / p: {rr['leverage_bound']['mean']:.2f} (mean over seeds), the most "
              "an N-pose selection from these candidates can be worth in ideal random poses (first order; see "
              "below).", "",
              "I-optimal poses (`criterion='I'`: `trace(M A^-1)`, the first-order mean squared model error over the "
              "candidates, minimised; same candidates, same twins) against the D-optimal ones above:", "",
              markdown_table(rr["i_rows"], floatfmt=".4f"), "",
              f"- I-optimal at N against random at 2N: {sum(c['i_planned_at_N_le_random_at_2N'])} of "
              f"{len(c['i_planned_at_N_le_random_at_2N'])} N reach it; random-equivalent N / N: "
              f"{_fmt_ratios(c['i_random_equivalent_ratio'])}.", ""]
    L += [f"## Timing: 50 poses out of {cfg['candidates']} candidates", "",
          markdown_table([{k: v for k, v in t.items() if k not in ("times_s",)} for t in res["timing"]],
                         ["robot", "criterion", "n", "candidates", "best_s", "median_s", "under_10_s", "sweeps",
                          "swaps", "greedy_value", "value", "random_value"], floatfmt=".3f"), "",
          f"Load average {res['loadavg_before'][0]:.2f} before / {res['loadavg_after'][0]:.2f} after "
          f"on {res['cpu_count']} CPUs shared with other work. Times include drawing the candidates, their "
          "Jacobian, the identifiability test, the greedy start, the exchange sweeps and 20 random draws for "
          "comparison; value: the criterion (D: log det, O1: smallest singular value of the scaled Jacobian).", ""]
    L += ["## Reading the results", "", res["analysis"], "", "![planned against random poses](planning.png)", ""]
    return "\n".join(L)


def analysis(res: dict) -> str:
    parts = []
    met = []
    for rr in res["robots"].values():
        c = rr["checks"]
        eq = [x for x in c["random_equivalent_ratio"] if np.isfinite(x)]
        fo = [x for x in c["random_equivalent_ratio_first_order"] if np.isfinite(x)]
        parts.append(f"{rr['label']}: planned N poses are worth {min(eq):.2f} to {max(eq):.2f} x N random ones on "
                     f"the held-out RMSE ({min(fo):.2f} to {max(fo):.2f} x to first order); leverage ceiling "
                     f"{rr['leverage_bound']['mean']:.2f}")
        met.append(sum(c["planned_at_N_le_random_at_2N"]))
    o1 = " and ".join(f"{t['value'] / t['random_value']:.2f} x ({LABELS[t['robot']]})"
                      for t in res["timing"] if t["criterion"] == "O1")
    first = " and ".join(f"{rr['checks']['random_equivalent_ratio'][0]:.2f} x at N = {rr['grid_planned'][0]} "
                         f"({rr['label']})" for rr in res["robots"].values())
    return (
        "; ".join(parts) + ". "
        f"Planned poses at N matched random poses at 2N at {sum(met)} of "
        f"{sum(len(rr['grid_planned']) for rr in res['robots'].values())} (robot, N) points: the 2x target is "
        "missed. Planning helps most near the minimum number of poses, where a random draw is often badly "
        "conditioned, and little from about N = 2p on. The first-order theory explains the size of the gain and "
        "why 2x is out of reach here. With noise sigma per coordinate, the model error at a held-out pose drawn "
        "from the candidate distribution has expected square sigma^2 trace(M A^-1), with A the information of "
        "the measured poses and M the mean information of one candidate (this is `rms_gain`^2; the dashed lines "
        "in the figure are sigma x `rms_gain` and follow the fitted curves). Random poses have A close to N M, so "
        "trace(M A^-1) close to p / N (more at small N, where draws are ill-conditioned). For any design, with "
        "X = M^1/2 A^-1 M^1/2, trace(X) trace(X^-1) >= p^2 and trace(X^-1) = sum_i h_i <= N h_max, h_i the "
        "leverage trace(J_i M^-1 J_i^T) of a measured pose (mean p over the candidates): "
        "trace(M A^-1) >= p^2 / (N h_max). So N selected poses cannot be worth more than (h_max / p) x N random "
        "poses once those are near p / N: at most the leverage ceiling listed per robot (below 2 for the UR10), "
        "whatever the selection algorithm; D-optimal exchange gets part of it. This is the case of held-out "
        "poses drawn from the same joint space as the random ones, where random poses are already nearly "
        "optimal. Measured here, planning gains most near the minimum N (" + first + "). Not measured here: a "
        "region to be accurate that differs from where random poses fall, and box or instrument constraints. "
        "Where the model must predict under another condition than the one measured, the ceiling above (from "
        "M, the measured condition's information) does not bound the gain: seed 004's physical model, measured "
        "at 60 kg and predicting 120 kg with criterion='I' and target_payload_kg (docs/results/heavy_load.md), "
        "halves the first-order error of the seed's Latin-hypercube poses with the same number of poses in the "
        "same box, i.e. they are worth more than 3 times as many. "
        "For the parameters themselves the gain is larger: the smallest singular value of the scaled Jacobian "
        "(the standard deviation of the worst-determined parameter combination goes as its inverse) of 50 poses "
        "planned with O1 is " + o1 + " that of 50 random candidates. The 1.2x noise-floor target at N = 2p is "
        "met by planned (and random) poses: at 6 measured values per parameter the model error is already well "
        "below the noise.")


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--candidates", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats")
    ap.add_argument("--from-json", action="store_true",
                    help="rewrite the docs page and figure from bench/out/planning.json without rerunning")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 2 seeds, 3 N; writes bench/out/planning_quick.* only")
    a = ap.parse_args()
    if a.from_json:
        import json

        res = json.loads(OUT.read_text())
        res["analysis"] = analysis(res)
        save_figure_atomic(figure(res), FIG, dpi=110)
        write_text_atomic(DOC, write_doc(res))
        print(f"wrote {DOC}, {FIG} from {OUT}")
        return res
    seeds = 2 if a.quick else a.seeds
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    res = {"bench": "planning", "robocal_version": __version__, "python": platform.python_version(),
           "numpy": np.__version__, "cpu_count": os.cpu_count(),
           "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}",
           "config": {"seeds": seeds, "candidates": a.candidates, "noise_mm": NOISE, "margin": MARGIN,
                      "n_test": N_TEST, "quick": a.quick, "criterion": "D"},
           "loadavg_before": list(load_before), "robots": {}}
    for name in ROBOTS:
        res["robots"][name] = run_robot(name, seeds, a.candidates, a.quick, lambda m: print(m, flush=True))
    res["timing"] = timing(a.candidates, a.repeats)
    res["loadavg_after"] = list(os.getloadavg())
    res["time_s"] = time.perf_counter() - t0
    res["analysis"] = analysis(res)
    # ---- print
    for rr in res["robots"].values():
        print(f"\n{rr['label']}: p = {rr['n_parameters']}, noise floor {rr['noise_floor_mm']:.4f} mm, "
              f"leverage ceiling {rr['leverage_bound']['mean']:.2f}")
        print(f"{'N':>4} {'planned':>9} {'random':>9} {'rand 2N':>9} {'eqN/N':>7} {'eqN/N mod':>9} {'pl/floor':>9}")
        for r in rr["rows"]:
            if r["N"] in rr["grid_planned"]:
                print(f"{r['N']:4d} {r['planned held-out rmse']:9.4f} {r['random held-out rmse']:9.4f} "
                      f"{r['random at 2N held-out']:9.4f} {r['random-equivalent N / N']:7.2f} "
                      f"{r['same, on the model error']:9.2f} {r['planned / floor']:9.3f}")
        c = rr["checks"]
        print(f"2x target {'met' if c['two_x_target_met'] else 'MISSED'}; 1.2x floor at N=2p: "
              f"{c['planned_at_2p_over_floor']:.3f} ({'met' if c['within_1_2_noise_floor_met'] else 'MISSED'})")
    print(f"\ntiming, 50 of {a.candidates} candidates:")
    for t in res["timing"]:
        print(f"  {t['robot']:<11} {t['criterion']:<3} best {t['best_s']:.2f} s, median {t['median_s']:.2f} s; "
              f"value {t['value']:.4g} (greedy {t['greedy_value']:.4g}, random {t['random_value']:.4g}, "
              f"ratio to random {t['value'] / t['random_value']:.3f})")
    print(f"load average {load_before[0]:.2f} before / {res['loadavg_after'][0]:.2f} after; {res['time_s']:.0f} s")
    out = OUT.with_name("planning_quick.json") if a.quick else OUT
    fig_path, doc_path = (out.with_suffix(".png"), out.with_suffix(".md")) if a.quick else (FIG, DOC)
    write_json_atomic(out, res)
    save_figure_atomic(figure(res), fig_path, dpi=110)
    write_text_atomic(doc_path, write_doc(res))
    print(f"wrote {out}, {doc_path}, {fig_path}")
    return res


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
