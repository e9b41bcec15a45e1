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
  held-out RMSE of the default, of unregularised LM (``priors=False,
  relinearize=0``) and of the frames-only "before" (``predict_nominal``: the
  nominal geometry with the measurement setup fitted).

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
            for label, kw in (("default", {}), ("previous_default", OLD_DEFAULT), ("box", {"bounds": "box"})):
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
        res = {"default": [], "unregularised": [], "before": []}
        for k in range(draws):
            rng = np.random.default_rng(1000 * n + k)
            idx = rng.permutation(len(d))
            tr, te = idx[:n], idx[n:]
            cal = GeometricCalibrator(rb, measurement="distance").fit(d.q[tr], d.L[tr])
            plain = GeometricCalibrator(rb, measurement="distance", **UNREGULARISED).fit(d.q[tr], d.L[tr])
            res["default"].append(_rmse(d.L[te] - cal.predict(d.q[te])))
            res["unregularised"].append(_rmse(d.L[te] - plain.predict(d.q[te])))
            res["before"].append(_rmse(d.L[te] - cal.predict_nominal(d.q[te])))
        med = {k: float(np.median(v)) for k, v in res.items()}
        rows.append({"n_train": n, "draws": draws, "median_mm": med, "all_mm": res})
        print(f"RobotCali n={n:3d}: median held-out default {med['default']:.4f}  unregularised "
              f"{med['unregularised']:.4f}  before {med['before']:.4f}  (default / before "
              f"{med['default'] / med['before']:.3f}, default / unregularised {med['default'] / med['unregularised']:.3f})",
              flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out = {"twins": twins(), "robotcali_small": small_data(args.draws)}
    path = Path(__file__).resolve().parent / "out" / "defaults_accuracy.json"
    write_json_atomic(path, out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
