"""Benchmark: is the default calibration the best the data support? (issue 24)

Side by side in one process, on the same samples:

* **twins** (IRB 120, UR10, the 7-axis G3ZI arm; an unknown tracker frame; tool
  offsets of 0, 20 and (10, 40, 180) mm that the nominal robot does not know;
  0.02 mm noise per coordinate, 200 training and 300 held-out poses): held-out
  RMSE of the default ``GeometricCalibrator(robot, measurement="position")``,
  of the previous default (``priors=False, relinearize=None`` with the old
  rule: no priors, DH path not re-linearised) and of ``bounds="box"``, each
  over the noise floor (the RMSE of the held-out noise itself);
* **small real data** (RobotCali, draw-wire lengths): training sets of 30, 50
  and 100 random samples, 20 draws each, the other samples held out: median
  held-out RMSE of the default priors, of the cross-validated choice
  (:func:`robocal.calibrate.select_calibration`, what ``robocal calibrate``
  fits), of unregularised LM (``priors=False, relinearize=0``) and of the
  frames-only "before" (``predict_nominal``: the nominal geometry with the
  measurement setup fitted);
* **automatic stages**: on RobotCali (a random 80/20 split, and whole runs
  held out), a payload twin (IRB 120, gravity compliance, payloads of 0, 2
  and 4 kg) and a purely geometric twin: the held-out RMSE of the
  cross-validated choice (made on the training part only) over that of the
  best single candidate, each candidate fitted on the training part.

Prints tables and writes ``bench/out/defaults_accuracy.json``.
Run: ``.venv/bin/python bench/defaults_accuracy.py [--draws 20]``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels (robocal.numerics)
import numpy as np

from robocal.calibrate import GeometricCalibrator
from robocal.calibrate.selection import select_calibration
from robocal.data import load_robotcali
from robocal.report import write_json_atomic
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

OLD_DEFAULT = {"priors": False}  # relinearize None then means the old rule (DH 0, chain 2)
UNREGULARISED = {"priors": False, "relinearize": 0}


def _rmse(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e**2 if e.ndim == 1 else np.sum(e**2, axis=1))))


def twins() -> list[dict]:
    rows = []
    for name in ("abb_irb120", "ur10", "g3zi"):
        rb = get(name)
        for tool in ((0, 0, 0), (0, 0, 20), (10, 40, 180)):
            tw = make_twin(rb.replace(tool=np.asarray(rb.tool) + np.asarray(tool, float)), seed=0, noise_mm=0.02)
            q = sample_joints(rb, 200, seed=1, margin=0.05)
            qt = sample_joints(rb, 300, seed=2, margin=0.05)
            y = tw.measure(q, seed=3)
            yt, noise = tw.measure(qt, seed=4, return_noise=True)
            floor = _rmse(noise)
            row = {"robot": name, "tool_mm": list(tool), "floor_mm": floor}
            for label, kw in (("default", {"priors": None}), ("previous_default", OLD_DEFAULT),
                              ("box", {"priors": None, "bounds": "box"})):
                t0 = time.perf_counter()
                cal = GeometricCalibrator(rb, measurement="position", **kw).fit(q, y)
                row[label] = {"held_out_mm": _rmse(yt - cal.predict(qt)), "time_s": time.perf_counter() - t0}
                row[label]["ratio"] = row[label]["held_out_mm"] / floor
            rows.append(row)
            print(f"{name:11s} tool {str(tool):14s} floor {floor:.4f}  " + "  ".join(
                f"{k} {row[k]['ratio']:.3f}x" for k in ("default", "previous_default", "box")), flush=True)
    return rows


def small_data(draws: int) -> list[dict]:
    d = load_robotcali()
    rb = get("abb_irb120")
    rows = []
    for n in (30, 50, 100):
        res = {"default": [], "selected": [], "unregularised": [], "before": []}
        for k in range(draws):
            rng = np.random.default_rng(1000 * n + k)
            idx = rng.permutation(len(d))
            tr, te = idx[:n], idx[n:]
            cal = GeometricCalibrator(rb, measurement="distance", priors=None).fit(d.q[tr], d.L[tr])
            plain = GeometricCalibrator(rb, measurement="distance", **UNREGULARISED).fit(d.q[tr], d.L[tr])
            res["default"].append(_rmse(d.L[te] - cal.predict(d.q[te])))
            sel = select_calibration(rb, d.q[tr], d.L[tr], measurement="distance", seed=k)
            res["selected"].append(_rmse(d.L[te] - sel.predict(d.q[te])))
            res["unregularised"].append(_rmse(d.L[te] - plain.predict(d.q[te])))
            res["before"].append(_rmse(d.L[te] - cal.predict_nominal(d.q[te])))
        med = {k: float(np.median(v)) for k, v in res.items()}
        rows.append({"n_train": n, "draws": draws, "median_mm": med, "all_mm": res})
        print(f"RobotCali n={n:3d}: median held-out: default priors {med['default']:.4f}, cross-validated choice "
              f"{med['selected']:.4f}, unregularised {med['unregularised']:.4f}, before {med['before']:.4f}  "
              f"(choice / unregularised {med['selected'] / med['unregularised']:.3f}, choice / before "
              f"{med['selected'] / med['before']:.3f}; default / unregularised "
              f"{med['default'] / med['unregularised']:.3f})", flush=True)
    return rows


def _candidate_errors(rb, q, y, tr, te, measurement, groups=None, **kw):
    """Held-out RMSE of every candidate of the selection's table fitted on ``tr`` alone, and of the choice."""
    sel = select_calibration(rb, q[tr], y[tr], None if groups is None else groups[tr], measurement=measurement,
                             **kw)
    out = {}
    for row in sel.selection["table"]:
        if not row["applicable"]:
            continue
        forced = select_calibration(rb, q[tr], y[tr], None if groups is None else groups[tr],
                                    measurement=measurement, stages=row["stages"],
                                    **{"priors": sel.selection["calibrator"].get("priors"), **kw}) \
            if row["candidate"] != sel.selection["chosen"] and row["step"] != "geometry" else sel
        if row["step"] == "geometry":  # the prior widths: the geometry with that prior, nothing else
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prior = next(s for s in (0.1, 1.0, 10.0, False) if row["candidate"] == _label(s))
                g = GeometricCalibrator(rb, measurement=measurement, priors=prior,
                                        **{k: v for k, v in kw.items() if k == "payload_kg"}).fit(
                    q[tr], y[tr], None if groups is None else groups[tr])
            out[row["candidate"]] = _rmse(y[te] - g.predict(q[te]))
        else:
            out[row["candidate"]] = _rmse(y[te] - forced.predict(q[te]))
    chosen = _rmse(y[te] - sel.predict(q[te]))
    best = min(out.values())
    return {"candidates_mm": out, "chosen": sel.selection["chosen"], "chosen_mm": chosen, "best_mm": best,
            "ratio": chosen / best}


def _label(s):
    from robocal.calibrate.selection import _prior_label

    return _prior_label(s)


def automatic_stages() -> list[dict]:
    from robocal.data import random_split

    rows = []
    d = load_robotcali()
    rb = get("abb_irb120")
    tr, te = random_split(len(d), seed=0)
    rows.append({"data": "RobotCali, random 80/20", **_candidate_errors(rb, d.q, d.L, tr, te, "distance")})
    runs = np.unique(d.run)
    test_runs = np.random.default_rng(0).choice(runs, size=max(1, len(runs) // 5), replace=False)
    te = np.flatnonzero(np.isin(d.run, test_runs))
    tr = np.flatnonzero(~np.isin(d.run, test_runs))
    rows.append({"data": "RobotCali, whole runs held out", **_candidate_errors(rb, d.q, d.L, tr, te, "distance",
                                                                               groups=d.run)})
    tw = make_twin(rb, compliance=1e-5, payload_kg=0.0, seed=0, noise_mm=0.02)
    q = sample_joints(rb, 600, seed=1, margin=0.05)
    pay = np.tile([0.0, 2.0, 4.0], 200)
    y = np.concatenate([tw.measure(q[pay == p], seed=2 + int(p), payload_kg=p) for p in (0.0, 2.0, 4.0)])
    order = np.concatenate([np.flatnonzero(pay == p) for p in (0.0, 2.0, 4.0)])
    q, pay = q[order], pay[order]
    idx = np.random.default_rng(1).permutation(len(q))
    tr, te = idx[:450], idx[450:]
    r = _candidate_errors_payload(rb, q, y, pay, tr, te)
    rows.append({"data": "payload twin (IRB 120, compliance, 0/2/4 kg)", **r})
    tw = make_twin(rb, seed=5, noise_mm=0.02)
    q = sample_joints(rb, 500, seed=6, margin=0.05)
    y = tw.measure(q, seed=7)
    rows.append({"data": "geometric twin (IRB 120)", **_candidate_errors(rb, q, y, np.arange(400),
                                                                        np.arange(400, 500), "position")})
    for r in rows:
        print(f"{r['data']:46s} chosen {r['chosen']!r}: {r['chosen_mm']:.4f} mm, best single candidate "
              f"{r['best_mm']:.4f} mm, ratio {r['ratio']:.3f}", flush=True)
    return rows


def _candidate_errors_payload(rb, q, y, pay, tr, te):
    sel = select_calibration(rb, q[tr], y[tr], measurement="position", payload_kg=pay[tr])
    out = {}
    for row in sel.selection["table"]:
        if not row["applicable"]:
            continue
        if row["step"] == "geometry":
            prior = next(s for s in (0.1, 1.0, 10.0, False) if row["candidate"] == _label(s))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                g = GeometricCalibrator(rb, measurement="position", priors=prior).fit(q[tr], y[tr])
            out[row["candidate"]] = _rmse(y[te] - g.predict(q[te]))
        else:
            forced = select_calibration(rb, q[tr], y[tr], measurement="position", payload_kg=pay[tr],
                                        stages=row["stages"], priors=sel.selection["calibrator"].get("priors"))
            kw = {"payload_kg": pay[te]} if "compliance" in row["stages"] else {}
            out[row["candidate"]] = _rmse(y[te] - forced.predict(q[te], **kw))
    kw = {"payload_kg": pay[te]} if "compliance" in sel.stages else {}
    chosen = _rmse(y[te] - sel.predict(q[te], **kw))
    best = min(out.values())
    return {"candidates_mm": out, "chosen": sel.selection["chosen"], "chosen_mm": chosen, "best_mm": best,
            "ratio": chosen / best}


def speed() -> dict:
    rb = get("abb_irb120")
    tw = make_twin(rb, seed=0, noise_mm=0.02)
    q = sample_joints(rb, 1000, seed=1, margin=0.05)
    y = tw.measure(q, seed=3)
    t0 = time.perf_counter()
    sel = select_calibration(rb, q, y, measurement="position")
    t = time.perf_counter() - t0
    print(f"automatic choice on 1000 position samples: {t:.1f} s ({len(sel.selection['table'])} candidates)",
          flush=True)
    return {"n": 1000, "time_s": t, "candidates": len(sel.selection["table"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out = {"twins": twins(), "robotcali_small": small_data(args.draws), "automatic_stages": automatic_stages(),
           "speed": speed()}
    path = Path(__file__).resolve().parent / "out" / "defaults_accuracy.json"
    write_json_atomic(path, out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
