"""Benchmark: what the physical model (joint compliance, thermal growth) buys on IRB 120 twins.

Side by side in one process, on twins whose structure the model does not share
(link point masses off the segment middles, payload centre off the tool point,
backlash):

1. **Backlash sweep.** The ``robocal reproduce twin`` scenario (500 training,
   1000 held-out poses, seed 0) with 0 to 3e-4 rad of backlash per joint:
   held-out RMSE / noise of geometry alone, of geometry + joint compliance
   (``GeometricCalibrator(compliance=True)``, masses at the segment middles) and
   of geometry + compliance + backlash (``backlash=True``).
2. **Warm-up.** The same arm warming from 20 to 35 deg C during the
   measurements (an exponential warm-up; held-out poses at random temperatures
   in that range), expansion 12 ppm/K: geometry + compliance without and with
   the thermal model (``thermal=True``, temperature per sample). The thermal
   part of a held-out pose's error is ``p_true(T) - p_true(20)``; the fraction
   the model removes is ``1 - RMS(thermal part - predicted thermal part) /
   RMS(thermal part)``, the predicted part being ``predict(q, T) - predict(q, 20)``.
3. **Speed.** A joint geometric + compliance LM fit on 1000 samples against the
   geometric fit on the same samples, best of ``--repeats`` interleaved runs,
   with the ratio.

Prints tables and writes ``bench/out/physics.json``.
Run: ``.venv/bin/python bench/physics.py [--repeats N]``.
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
from threadpoolctl import threadpool_limits

from robocal import __version__
from robocal.calibrate import GeometricCalibrator, segment_inertials
from robocal.experiments.twin_closed_loop import SCENARIO
from robocal.report import write_json_atomic
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

OUT = Path(__file__).resolve().parent / "out" / "physics.json"


def _rmse(e) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


def _twin(robot, backlash, seed=0, thermal_coef=1.2e-5):
    return make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                     measurement="position", compliance=SCENARIO["compliance_rad_per_nm"],
                     payload_kg=SCENARIO["payload_kg"], noise_mm=SCENARIO["noise_mm"],
                     com_fraction=list(SCENARIO["com_fraction"]), payload_com_mm=list(SCENARIO["payload_com_mm"]),
                     backlash=backlash, thermal_coef=thermal_coef, seed=seed)


def _physics(robot, twin, **kw):
    return GeometricCalibrator(robot, measurement="position", compliance=True,
                               link_masses=segment_inertials(robot, twin.link_mass_kg),
                               payload_kg=SCENARIO["payload_kg"], payload_com=list(SCENARIO["payload_com_mm"]), **kw)


def backlash_sweep(robot, values=(0.0, 5e-5, 1e-4, 1.5e-4, 2e-4, 3e-4)) -> list[dict]:
    q = sample_joints(robot, 500, seed=1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, 1000, seed=2, margin=SCENARIO["margin"])
    rows = []
    for b in values:
        tw = _twin(robot, b)
        y = tw.measure(q, seed=3)
        yh, nh = tw.measure(qh, seed=4, return_noise=True)
        noise = _rmse(nh)
        geo = GeometricCalibrator(robot, measurement="position").fit(q, y)
        phy = _physics(robot, tw).fit(q, y)
        lash = _physics(robot, tw, backlash=True).fit(q, y)
        rows.append({"backlash_rad": b, "backlash_arcsec": float(np.rad2deg(b) * 3600), "noise_rmse_mm": noise,
                     "geometric_ratio": _rmse(yh - geo.predict(qh)) / noise,
                     "compliance_ratio": _rmse(yh - phy.predict(qh)) / noise,
                     "compliance_backlash_ratio": _rmse(yh - lash.predict(qh)) / noise})
    return rows


def warm_up(robot, rise=15.0, tau=0.3) -> dict:
    tw = _twin(robot, SCENARIO["backlash_rad"])
    q = sample_joints(robot, 500, seed=1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, 1000, seed=2, margin=SCENARIO["margin"])
    t = np.linspace(0.0, 1.0, len(q))  # measurement time, as a fraction of the session
    T = 20.0 + rise * (1.0 - np.exp(-t / tau))  # deg C, warming up
    Th = 20.0 + rise * np.random.default_rng(5).uniform(0.0, 1.0, len(qh))
    y = tw.measure(q, temperature=T - 20.0, seed=3)
    yh, nh = tw.measure(qh, temperature=Th - 20.0, seed=4, return_noise=True)
    noise = _rmse(nh)
    thermal_part = tw.true_values(qh, temperature=Th - 20.0) - tw.true_values(qh, temperature=0.0)
    cold = _physics(robot, tw).fit(q, y)
    warm = _physics(robot, tw, thermal=True, reference_temperature=20.0).fit(q, y, temperature=T)
    pred_part = warm.predict(qh, temperature=Th) - warm.predict(qh, temperature=20.0)
    removed = 1.0 - _rmse(thermal_part - pred_part) / _rmse(thermal_part)
    return {"rise_k": rise, "thermal_coef_ppm_per_k": tw.thermal_coef * 1e6, "noise_rmse_mm": noise,
            "thermal_part_rmse_mm": _rmse(thermal_part),
            "without_thermal_ratio": _rmse(yh - cold.predict(qh)) / noise,
            "with_thermal_ratio": _rmse(yh - warm.predict(qh, temperature=Th)) / noise,
            "identified_ppm_per_k": warm.physical_["thermal_ppm_per_k"],
            "thermal_part_removed": float(removed)}


def speed(robot, repeats=5, n=1000) -> dict:
    tw = _twin(robot, SCENARIO["backlash_rad"])
    q = sample_joints(robot, n, seed=1, margin=SCENARIO["margin"])
    y = tw.measure(q, seed=3)
    times = {"geometric": [], "geometric_compliance": []}
    iters = {}
    for _ in range(repeats):  # interleaved, so load drifts hit both alike
        for name in times:
            cal = GeometricCalibrator(robot, measurement="position") if name == "geometric" else _physics(robot, tw)
            t0 = time.perf_counter()
            cal.fit(q, y)
            times[name].append(time.perf_counter() - t0)
            iters[name] = cal.n_iter_
    best = {k: min(v) for k, v in times.items()}
    return {"n_samples": n, "best_s": best, "all_s": times, "n_iter": iters,
            "ratio": best["geometric_compliance"] / best["geometric"]}


def main(repeats: int = 5) -> dict:
    robot = get(SCENARIO["robot"])
    warnings.simplefilter("ignore")  # the identifiability warnings (fixed parameters) are expected
    with threadpool_limits(limits=1):
        t0 = time.perf_counter()
        sweep = backlash_sweep(robot)
        warm = warm_up(robot)
        sp = speed(robot, repeats)
    print("backlash sweep (held-out RMSE / noise; 500 training, 1000 held-out poses):")
    print(f"{'backlash rad':>13} {'arcsec':>7} {'geometric':>10} {'geo+compliance':>15} {'+backlash':>10}")
    for r in sweep:
        print(f"{r['backlash_rad']:13.1e} {r['backlash_arcsec']:7.1f} {r['geometric_ratio']:10.3f} "
              f"{r['compliance_ratio']:15.3f} {r['compliance_backlash_ratio']:10.3f}")
    print(f"\nwarm-up 20 -> {20 + warm['rise_k']:g} C, {warm['thermal_coef_ppm_per_k']:g} ppm/K: thermal part "
          f"{warm['thermal_part_rmse_mm']:.3f} mm RMS; held-out / noise without thermal model "
          f"{warm['without_thermal_ratio']:.3f}, with {warm['with_thermal_ratio']:.3f}; identified "
          f"{warm['identified_ppm_per_k']:.2f} ppm/K; thermal part removed {100 * warm['thermal_part_removed']:.1f} %")
    print(f"\nspeed, {sp['n_samples']} samples, best of {repeats}: geometric {sp['best_s']['geometric']:.3f} s "
          f"({sp['n_iter']['geometric']} it), geometric + compliance {sp['best_s']['geometric_compliance']:.3f} s "
          f"({sp['n_iter']['geometric_compliance']} it): ratio {sp['ratio']:.2f}")
    res = {"robocal_version": __version__, "python": sys.version.split()[0], "platform": platform.platform(),
           "cpu_count": os.cpu_count(), "load_average": os.getloadavg(), "scenario": SCENARIO,
           "backlash_sweep": sweep, "warm_up": warm, "speed": sp, "time_s": time.perf_counter() - t0}
    write_json_atomic(OUT, res)
    print(f"wrote {OUT}")
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    main(ap.parse_args().repeats)
