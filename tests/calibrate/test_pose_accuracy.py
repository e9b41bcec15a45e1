"""Orientation accuracy of pose calibrations (issue 26): console, results.json, the HTML report and ISO 9283.

The twin: a UR10 chain with errors in every joint frame, the base and the tool (a perturbed
ChainRobot), measured by robocal's pose measurement model with position and orientation noise. The
file holds the orientation angles in [0, 360) degrees, as some instruments write them: the same
rotations as robocal's (-180, 180], so that a raw difference of angles would be off by 360 degrees
(held_out.csv once held -359.6 deg). Every figure must equal a direct scipy computation of the
residual rotation R_measured R_predicted^T, and no orientation residual may leave +-180 deg.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

import robocal.robots as catalog
from robocal.cli import app
from robocal.kinematics.chain import Chain
from robocal.kinematics.chain_robot import ChainRobot
from robocal.measure import get_measurement
from robocal.simulate import sample_joints

runner = CliRunner()
NOISE_MM, NOISE_RAD = 0.02, 2e-4
N_RANDOM, N_POSES, N_REPEATS = 100, 4, 6


def _true_robot() -> ChainRobot:
    chain = Chain.from_serial(catalog.get("ur10"))
    lay = chain.layout
    rng = np.random.default_rng(0)
    e = np.where(np.array(lay.units) == "mm", rng.normal(0, 0.5, lay.size), rng.normal(0, np.deg2rad(0.15), lay.size))
    e[lay.slice("base")] = [500.0, -200.0, 100.0, 0.1, -0.05, 0.3]
    e[lay.slice("tool")] = [10.0, -5.0, 80.0, 0.02, 0.01, 0.03]
    return ChainRobot(chain, e)


def _measure(true, q, seed) -> np.ndarray:
    """Poses (M, 6), mm and rad, of the true robot through robocal's pose measurement model, with noise."""
    rng = np.random.default_rng(seed)
    y = get_measurement("pose").predict(true, q)
    R = Rotation.from_rotvec(rng.normal(0, NOISE_RAD, (len(q), 3))) * Rotation.from_euler("xyz", y[:, 3:])
    return np.column_stack([y[:, :3] + rng.normal(0, NOISE_MM, (len(q), 3)), R.as_euler("xyz")])


def _direct(y_rad: np.ndarray, pred_rad: np.ndarray) -> dict:
    """Orientation figures straight from scipy: the rotation of R_measured R_predicted^T, degrees."""
    Rm, Rp = Rotation.from_euler("xyz", y_rad[:, 3:6]), Rotation.from_euler("xyz", pred_rad[:, 3:6])
    rv = np.rad2deg((Rm * Rp.inv()).as_rotvec())
    ang = np.rad2deg((Rm * Rp.inv()).magnitude())
    return {"rmse": np.sqrt(np.mean(ang**2)), "max": ang.max(), "mean": ang.mean(), "std": ang.std(),
            "per_axis": dict(zip(("rx", "ry", "rz"), np.sqrt(np.mean(rv**2, axis=0))))}


@pytest.fixture(scope="module")
def pose_file(tmp_path_factory):
    rb = catalog.get("ur10")
    true = _true_robot()
    q = np.vstack([sample_joints(rb, N_RANDOM, seed=1, margin=0.05),
                   np.repeat(sample_joints(rb, N_POSES, seed=2, margin=0.1), N_REPEATS, axis=0)])
    y = _measure(true, q, seed=3)
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i}" for i in range(1, 7)])
    df[["x", "y", "z"]] = y[:, :3]
    df[["rx", "ry", "rz"]] = np.mod(np.rad2deg(y[:, 3:]), 360.0)  # the instrument's [0, 360) convention
    df["pose"] = [""] * N_RANDOM + [f"P{i // N_REPEATS + 1}" for i in range(N_POSES * N_REPEATS)]
    df["run"] = np.arange(len(df)) // 10  # measurement sessions, for the grouped split
    path = tmp_path_factory.mktemp("pose") / "poses.csv"
    df.to_csv(path, index=False)
    assert (df[["rx", "ry", "rz"]] > 180).any(axis=None)  # angles a raw difference would get wrong
    return path, q, y


def _calibrate(path, out, *args):
    r = runner.invoke(app, ["calibrate", str(path), "--robot", "ur10", "--measurement", "pose", "--out", str(out),
                            *args], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    return r.output, json.loads((out / "results.json").read_text())


def test_orientation_figures_equal_a_direct_scipy_computation(pose_file, tmp_path):
    """--split none: the calibration scored is the saved one, so its predictions give the figures directly."""
    from robocal.calibrate import load_calibration

    path, q, y = pose_file
    out = tmp_path / "cal"
    text, res = _calibrate(path, out, "--split", "none")
    cal = load_calibration(out / "calibration.json")
    for stage, pred in (("calibrated", cal.predict(q)), ("nominal", cal.predict_nominal(q))):
        got, want = res["held_out"][stage]["orientation_deg"], _direct(y, pred)
        for k in ("rmse", "max", "mean", "std"):
            assert got[k] == pytest.approx(want[k], rel=1e-9, abs=1e-12), (stage, k)
        for ax in ("rx", "ry", "rz"):
            assert got["per_axis"][ax] == pytest.approx(want["per_axis"][ax], rel=1e-9, abs=1e-12), (stage, ax)
        assert got["n"] == len(q) and got["unit"] == "deg"
    ho = res["held_out"]
    # the calibration reaches the noise floor in orientation too; the nominal geometry does not
    assert ho["calibrated"]["orientation_deg"]["rmse"] < 2 * np.rad2deg(NOISE_RAD) * np.sqrt(3)
    assert ho["nominal"]["orientation_deg"]["rmse"] > 5 * ho["calibrated"]["orientation_deg"]["rmse"]
    rows = {r["stage"]: r for r in res["table"]}
    assert rows["calibrated (lm)"]["orientation_rmse_deg"] == ho["calibrated"]["orientation_deg"]["rmse"]
    assert rows["nominal"]["orientation_max_deg"] == ho["nominal"]["orientation_deg"]["max"]
    # console: position in mm and orientation in degrees, both stages
    assert "RMSE (mm)" in text and "orientation error (deg)" in text and "rz RMSE (deg)" in text
    assert f"{ho['calibrated']['orientation_deg']['rmse']:.4f}" in text
    assert f"{ho['nominal']['orientation_deg']['per_axis']['ry']:.4f}" in text
    # the HTML report: a labelled orientation table keyed to results.json
    page = (out / "report.html").read_text()
    assert "Orientation error" in page and "RMSE about z, rz (deg)" in page
    v = ho["calibrated"]["orientation_deg"]["rmse"]
    assert f'data-key="/held_out/calibrated/orientation_deg/rmse" data-value="{json.dumps(v)}"' in page


@pytest.mark.parametrize("split", [["--split", "random"], ["--split", "grouped", "--register-first", "4"]],
                         ids=["random", "grouped-new-session"])
def test_held_out_orientation_figures_are_those_of_held_out_csv_and_no_residual_leaves_180(pose_file, tmp_path,
                                                                                           split):
    """Each fold's test points (with --register-first, those after each run's first 4, scored by the
    re-registered models) give the held-out figures; their residuals are rotations, never raw angle
    differences of the file's [0, 360) angles."""
    path, q, y = pose_file
    out = tmp_path / "cal"
    _, res = _calibrate(path, out, *split, "--no-report")
    ho = pd.read_csv(out / "held_out.csv")
    rot = [f"residual_r{a}" for a in "xyz"]
    for stage, cols in (("calibrated", rot), ("nominal", [f"nominal_{c}" for c in rot])):
        rv = ho[cols].to_numpy()  # the residual rotation vector, deg
        ang = np.linalg.norm(rv, axis=1)
        got = res["held_out"][stage]["orientation_deg"]
        assert got["n"] == len(ho)
        pooled = got["pooled"]  # all folds' test points together (one fold: the figures themselves)
        assert pooled["rmse"] == pytest.approx(np.sqrt(np.mean(ang**2)), rel=1e-8)
        assert pooled["max"] == pytest.approx(ang.max(), rel=1e-8)
        assert pooled["per_axis"]["rz"] == pytest.approx(np.sqrt(np.mean(rv[:, 2] ** 2)), rel=1e-8)
        folds = [np.sqrt(np.mean(ang[ho["fold"].to_numpy() == f] ** 2)) for f in sorted(ho["fold"].unique())]
        np.testing.assert_allclose(got["per_fold_rmse"], folds, rtol=1e-8)
        assert got["rmse"] == pytest.approx(np.mean(folds), rel=1e-8)
    for name in ("held_out.csv", "residuals.csv"):
        df = pd.read_csv(out / name)
        cols = [c for c in df.columns if c.endswith(("residual_rx", "residual_ry", "residual_rz"))]
        assert len(cols) == (6 if name == "held_out.csv" else 3), cols
        vals = df[cols].to_numpy()
        assert np.all(np.abs(vals) <= 180.0), (name, np.abs(vals).max())
        assert np.abs(vals).max() < 30.0, (name, np.abs(vals).max())  # degree-sized errors, not 360-degree wraps


def test_iso9283_orientation_accuracy_of_a_pose_calibration(pose_file, tmp_path):
    """Repeated poses (file column 'pose'): ISO 9283 AP_a, AP_b, AP_c (deg) before and after, as the standard
    defines them: the mean over a pose's repeats of the attained minus commanded angle, wrapped to +-180."""
    from robocal.calibrate import load_calibration

    path, q, y = pose_file
    out = tmp_path / "cal"
    text, res = _calibrate(path, out, "--split", "none", "--no-report")
    cal = load_calibration(out / "calibration.json")
    iso = res["iso9283"]
    rep = slice(N_RANDOM, None)
    for model, pred in (("after", cal.predict(q[rep])), ("before", cal.predict_nominal(q[rep]))):
        assert iso[model]["orientation"] is True
        d = np.rad2deg(y[rep, 3:] - pred[:, 3:])
        d = (d + 180.0) % 360.0 - 180.0
        want = d.reshape(N_POSES, N_REPEATS, 3).mean(axis=1)
        for i, row in enumerate(iso[model]["poses"]):
            got = [row["AP_a_deg"], row["AP_b_deg"], row["AP_c_deg"]]
            np.testing.assert_allclose(got, want[i], atol=1e-9)
            assert all(abs(v) < 180 for v in got)
    assert iso["after"]["overall"]["AP_c_max_abs_deg"] < iso["before"]["overall"]["AP_c_max_abs_deg"]
    assert "AP_a max abs (deg)" in text
