"""The Delta file workflow: measurement tables in, calibration and corrected-command files out.

* :func:`run_delta_calibration`: a measurement table -> ``calibration.json``
  (:class:`~robocal.calibrate.DeltaCalibrator`), ``results.json`` and a figure;
* :func:`correct_delta_commands`: a saved calibration and a targets table ->
  corrected commands, per point or through a fitted or saved workspace network
  (:class:`~robocal.calibrate.DeltaCompensator`);
* :func:`register_delta_calibration`: a saved calibration re-registered to a
  new session (``robocal register`` on a Delta calibration);
* :func:`simulate_delta_dataset`: a Delta twin's measurement CSV and its truth.

The Delta counterpart of :mod:`robocal.calibrate.runner` (which dispatches
Delta files of ``robocal register`` here). It sits above
:mod:`robocal.calibrate.delta` (the estimators) and shares the path helpers of
:mod:`robocal.calibrate.paths` with the runner, so imports point one way.
Angles in files are degrees (``angle_unit``), radians inside; lengths mm.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import DataError, IdentifiabilityWarning
from ..kinematics.delta import DeltaErrors, DeltaRobot, default_delta
from ..validation import check_seed
from .delta import DeltaCalibrator, DeltaCompensator
from .paths import registration_paths

__all__ = ["run_delta_calibration", "correct_delta_commands", "register_delta_calibration", "simulate_delta_dataset"]


def simulate_delta_dataset(n: int = 200, out_dir="results/delta_twin", seed: int = 0, noise_mm: float = 0.01, *,
                           robot: DeltaRobot | None = None, length_range=(0.0, 0.1), angle_range_deg=(0.0, 0.1),
                           clearance_range=(0.0, 0.1), phi_range_deg=(0.0, 0.0)) -> dict:
    """Write a Delta twin's measurement CSV (``a1, a2, a3`` deg, ``x, y, z`` mm) and its truth.

    Returns
    -------
    dict
        ``data`` (the CSV path), ``truth`` (JSON path with the true errors), ``errors`` (DeltaErrors).
    """
    import pandas as pd

    from ..report import write_json_atomic, write_text_atomic

    if int(n) < 1:
        raise DataError(f"n must be >= 1, got {n}.")
    rng = check_seed(seed)
    robot = robot or default_delta()
    errors = DeltaErrors.random(rng, length_range=length_range, angle_range_deg=angle_range_deg,
                                clearance_range=clearance_range, phi_range_deg=phi_range_deg)
    targets = robot.workspace.sample(int(n), seed=rng)
    theta = robot.ik(targets)
    P = robot.fk(theta, errors) + rng.normal(0.0, float(noise_mm), (int(n), 3))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame({"a1": np.rad2deg(theta[:, 0]), "a2": np.rad2deg(theta[:, 1]), "a3": np.rad2deg(theta[:, 2]),
                       "x": P[:, 0], "y": P[:, 1], "z": P[:, 2]})
    data = write_text_atomic(out / "delta_measurements.csv", df.to_csv(index=False, float_format="%.9g"))
    truth = write_json_atomic(out / "truth.json", {"robot": robot.to_dict(), "errors": errors.to_dict(),
                                                    "error_vector": errors.vector().tolist(), "noise_mm": float(noise_mm),
                                                    "seed": seed, "n": int(n), "angle_unit": "deg"})
    return {"data": data, "truth": truth, "errors": errors}


def _stats(e: np.ndarray) -> dict:
    from ..report.metrics import error_stats

    s = error_stats(e)
    return {k: float(s[k]) for k in ("rmse", "std", "max", "mean")}


def run_delta_calibration(data_path, *, out="results/delta_calibrate", columns=None, angle_unit: str = "deg",
                          split: str = "random", seed: int = 0, robot: DeltaRobot | None = None,
                          test_size: float = 0.2, **calibrator_kw) -> dict:
    """Calibrate a Delta robot from a measurement table and write the results.

    The table holds ``a1, a2, a3`` (commanded actuation angles in ``angle_unit``)
    and ``x, y, z`` (measured platform positions, mm); ``columns`` maps these
    names to the file's. Held-out figures come from a calibration fitted
    without the test rows (random 80/20, or ``split="none"``: in-sample); the
    saved calibration is fitted on all rows.

    Writes ``calibration.json`` (:meth:`DeltaCalibrator.load`), ``results.json``
    and ``point_errors.png`` to ``out``.

    Returns
    -------
    dict
        ``results.json`` content with ``table`` (before/after rows: rmse, std, max, mean, mm) and ``files``.
    """
    from ..data import read_table
    from ..data.splits import random_split
    from ..report import write_json_atomic
    from ..report.figures import plot_point_errors
    from ..report.io import check_writable_dir
    from .. import __version__

    if split not in ("random", "none"):
        raise DataError(f"split must be 'random' or 'none' for Delta calibration, got {split!r}.")
    out = Path(out)
    check_writable_dir(out)
    cols = ["a1", "a2", "a3", "x", "y", "z"]
    df = read_table(data_path, columns=columns, required=cols, angle_columns=["a1", "a2", "a3"], angle_unit=angle_unit)
    q = df[["a1", "a2", "a3"]].to_numpy(float)
    y = df[["x", "y", "z"]].to_numpy(float)
    t0 = time.perf_counter()
    kw = dict(calibrator_kw, seed=seed)
    if split == "random":
        tr, te = random_split(len(q), test_size=test_size, seed=seed)
    else:
        tr = te = np.arange(len(q))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentifiabilityWarning)
        held = DeltaCalibrator(robot, **kw).fit(q[tr], y[tr])
        final = DeltaCalibrator(robot, **kw).fit(q, y)
    notes = sorted({str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)})
    e_before = held.predict_nominal(q[te]) - y[te]
    e_after = held.predict(q[te]) - y[te]
    table = [{"stage": "nominal", **_stats(e_before)},
             {"stage": f"calibrated ({final.method})", **_stats(e_after)}]
    files = {"calibration": out / "calibration.json", "results": out / "results.json", "figure": out / "point_errors.png"}
    final.save(files["calibration"])
    plot_point_errors({"nominal": np.linalg.norm(e_before, axis=1), "calibrated": np.linalg.norm(e_after, axis=1)},
                      files["figure"], title=f"Delta calibration, held-out points ({split})")
    results = {"robocal_version": __version__, "kind": "delta_calibration", "data": str(data_path),
               "split": {"random": f"random {1 - test_size:.0%}/{test_size:.0%} (held out)",
                         "none": "none: in-sample (optimistic)"}[split],
               "n_points": int(len(q)), "n_train": int(len(tr)), "n_test": int(len(te)), "seed": seed,
               "config": {"columns": columns, "angle_unit": angle_unit, "split": split, "test_size": test_size,
                          **{k: (list(v) if isinstance(v, tuple) else v) for k, v in final.get_params().items() if k != "robot"}},
               "table": table, "nominal": table[0], "calibrated": table[1],
               "errors": final.errors_.to_dict(), "free": final.free_, "fixed": final.fixed_, "warnings": notes,
               "time_s": time.perf_counter() - t0, "files": {k: str(v) for k, v in files.items()}}
    write_json_atomic(files["results"], results)
    results["files"] = files
    return results


def correct_delta_commands(calibration, targets, *, out="results/delta_corrected.csv", method: str = "newton",
                           columns=None, seed: int = 0, network=None, fit_network=None, fit_targets=None,
                           **compensator_kw) -> dict:
    """Corrected actuation commands for target platform positions, from a saved Delta calibration.

    Three ways, one output:

    * per point (default): a correction for every target from the identified model
      (:meth:`DeltaCompensator.corrections`, ``method`` ``"newton"`` or a swarm method);
    * ``fit_network=PATH``: fit the workspace BP network (:meth:`DeltaCompensator.fit`, training
      corrections by ``method``) on ``fit_targets`` (default: ``targets``), save it to PATH, and
      correct ``targets`` with it;
    * ``network=PATH``: correct ``targets`` with a saved network (:meth:`DeltaCompensator.load`),
      no per-point search. Its calibrator must be the one in ``calibration``.

    Parameters
    ----------
    calibration : str or Path
        ``calibration.json`` written by :func:`run_delta_calibration` (or its folder).
    targets : str or Path
        Table with target positions ``x, y, z`` (mm; ``columns`` maps names).
    out : str or Path
        CSV to write: the targets, the nominal commands ``a1_nominal..a3_nominal`` and the
        corrected commands ``a1, a2, a3`` (deg), and the identified model's landing error after
        correction ``predicted_error_mm``.
    method : str
        ``"newton"`` (exact) or a swarm method of :data:`robocal.optim.MULTI_METHODS` (e.g. ``"ipso"``,
        ``"psoga"``): the per-point corrections, or the network's training corrections.
    seed : int
        Seeds the swarms and the network.
    network, fit_network : str or Path, optional
        A saved :class:`DeltaCompensator` to use, or the file to save a newly fitted one to
        (not both).
    fit_targets : str or Path, optional
        Training targets for ``fit_network`` (same columns as ``targets``).
    **compensator_kw
        Further :class:`DeltaCompensator` hyperparameters (``hidden``, ``max_epochs``, ``mse_goal``,
        ``pop_size``, ``max_iter``, ``bound_deg``).

    Returns
    -------
    dict
        ``{"n", "max_predicted_error_mm", "mean_predicted_error_mm", "method", "source", "files"}``
        (``source``: ``"per-point"`` or ``"network"``; with a network also ``"n_train"`` and
        ``"n_outside_limits"``, the corrected commands beyond the joint limits).
    """
    import pandas as pd

    from ..data import read_table
    from ..report import check_writable_file, write_text_atomic

    if network is not None and fit_network is not None:
        raise DataError("pass either network (use a saved workspace network) or fit_network (fit one and save "
                        "it), not both.")
    if fit_targets is not None and fit_network is None:
        raise DataError("fit_targets is the training set of fit_network; pass fit_network=PATH too.")
    check_writable_file(out)
    if fit_network is not None:
        check_writable_file(fit_network)
    p = Path(calibration)
    cal = DeltaCalibrator.load(p / "calibration.json" if p.is_dir() else p)

    def read_targets(path):
        df = read_table(path, columns=columns, required=["x", "y", "z"], angle_columns=(), unit_check=False)
        return df[["x", "y", "z"]].to_numpy(dtype=float)

    P = read_targets(targets)
    files = {"commands": str(out)}
    info: dict = {}
    if network is None and fit_network is None:
        comp = DeltaCompensator(cal, method=method, seed=seed, **compensator_kw)
        res = comp.corrections(P)
        theta0 = res["theta_nominal"]
        cmd = theta0 + res["x"]
        err = np.asarray(res.get("residual_mm", res.get("f")), float).reshape(-1)
        source = "per-point"
    else:
        if network is not None:
            comp = DeltaCompensator.load(network)
            if comp.calibrator is None or not np.array_equal(comp.calibrator.errors_.vector(), cal.errors_.vector()) \
                    or comp.calibrator.robot_.to_dict() != cal.robot_.to_dict():
                raise DataError(f"the network {network} was fitted on another Delta calibration than {p}; use "
                                "the calibration it was fitted on, or fit a new network with fit_network.")
            method = comp.method
            files["network"] = str(network)
        else:
            T = P if fit_targets is None else read_targets(fit_targets)
            comp = DeltaCompensator(cal, method=method, seed=seed, **compensator_kw).fit(T)
            comp.save(fit_network)
            files["network"] = str(fit_network)
        theta0 = cal.robot_.ik(P)
        cmd = theta0 + comp.predict(P)
        err = comp.landing_error(P)
        lim = cal.robot_.limits
        info = {"n_train": int(len(comp.train_targets_)),
                "n_outside_limits": int(np.sum(~np.all((cmd >= lim[:, 0]) & (cmd <= lim[:, 1]), axis=1)))}
        source = "network"
    table = pd.DataFrame({"x": P[:, 0], "y": P[:, 1], "z": P[:, 2],
                          **{f"a{i + 1}_nominal": np.rad2deg(theta0[:, i]) for i in range(3)},
                          **{f"a{i + 1}": np.rad2deg(cmd[:, i]) for i in range(3)}, "predicted_error_mm": err})
    write_text_atomic(Path(out), table.to_csv(index=False, float_format="%.12g"))
    return {"n": int(len(P)), "max_predicted_error_mm": float(err.max()), "mean_predicted_error_mm": float(err.mean()),
            "method": method, "source": source, **info, "files": files}


def register_delta_calibration(calibration, data, *, out="results/delta_registered", columns=None,
                               angle_unit: str = "deg") -> dict:
    """Re-register a saved Delta calibration to a new session (``robocal register`` for the Delta).

    ``data`` holds the new session's ``a1, a2, a3`` (commanded angles in ``angle_unit``) and ``x, y,
    z`` (platform positions measured in the new instrument frame, mm). Writes ``calibration.json``
    (the registered calibration, :meth:`DeltaCalibrator.load`) and ``results.json`` to ``out``; the
    original file is not touched.

    Returns
    -------
    dict
        ``results.json`` content: ``registration`` (points, RMSE on them, the frame's pose) and ``files``.
    """
    from .. import __version__
    from ..data import read_table
    from ..report import write_json_atomic

    src, out = registration_paths(calibration, out)
    cal = DeltaCalibrator.load(src)
    df = read_table(data, columns=columns, required=["a1", "a2", "a3", "x", "y", "z"],
                    angle_columns=["a1", "a2", "a3"], angle_unit=angle_unit)
    reg = cal.register(df[["a1", "a2", "a3"]].to_numpy(float), df[["x", "y", "z"]].to_numpy(float))
    files = {"calibration": out / "calibration.json", "results": out / "results.json"}
    reg.save(files["calibration"])
    info = reg.registration_
    rows = [{"parameter": f"frame_{k}", "before": 0.0, "after": float(np.rad2deg(v) if k.startswith("r") else v)}
            for k, v in info["values"].items()]
    results = {"robocal_version": __version__, "source_calibration": str(src), "data": str(data), "measurement": "delta",
               "registration": info, "parameters": rows, "rmse_on_points_mm": info["rmse_mm"],
               "files": {k: str(v) for k, v in files.items()}}
    write_json_atomic(files["results"], results)
    return results
