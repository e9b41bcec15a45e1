"""A calibration through a URDF, exported and loaded back, reproduces the calibrated predictions."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from robocal.calibrate import GeometricCalibrator, export_calibration
from robocal.cli import app
from robocal.errors import DataError, IdentifiabilityWarning
from robocal.simulate import sample_joints

pytest.importorskip("yourdfpy")
from robocal.kinematics.urdf import load_urdf  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "kinematics"))
from test_urdf import ARM  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("exp")
    (d / "arm.urdf").write_text(ARM)
    for args in (["simulate", "--robot", d / "arm.urdf", "--measurement", "pose", "--n", 200, "--out", d / "sim"],
                 ["calibrate", d / "sim" / "data.csv", "--robot", d / "arm.urdf", "--measurement", "pose",
                  "--split", "none", "--out", d / "cal"]):
        r = runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})
        assert r.exit_code == 0, r.output
    return d


def test_exported_urdf_reloads_to_the_calibrated_predictions(calibrated):
    d = calibrated
    cal = GeometricCalibrator.load(d / "cal" / "calibration.json")
    r = runner.invoke(app, ["export", str(d / "cal"), "--format", "urdf", "--out", str(d / "arm_cal.urdf")])
    assert r.exit_code == 0, r.output
    back = load_urdf(d / "arm_cal.urdf")
    q = sample_joints(back, 1000, seed=0)
    np.testing.assert_allclose(back.fk(q), cal.robot_.fk(q), atol=1e-9, rtol=0)
    text = (d / "arm_cal.urdf").read_text()
    assert 'name="mid_fixed"' in text and text.count("<joint ") >= ARM.count("<joint ")  # the file kept its joints
    # without the instrument frame: the robot alone equals the calibrated chain with the nominal base
    export_calibration(d / "cal", "urdf", d / "arm_robot.urdf", include_base=False)
    alone = load_urdf(d / "arm_robot.urdf")
    rb = cal.robot_
    p = np.array(rb.params)
    p[rb.layout.slice("base")] = 0
    np.testing.assert_allclose(alone.position(q), rb.from_param_vector(p).position(q), atol=1e-9, rtol=0)


def test_export_csv_and_dh_and_bad_format(calibrated, tmp_path):
    d = calibrated
    r = runner.invoke(app, ["export", str(d / "cal"), "--format", "csv", "--out", str(tmp_path / "p.csv")])
    assert r.exit_code == 0, r.output
    import pandas as pd

    df = pd.read_csv(tmp_path / "p.csv")
    assert list(df.columns) == ["name", "group", "unit", "nominal", "calibrated", "difference", "identified",
                                "std_error", "ci95_low", "ci95_high"]
    assert {"base", "tool"} <= set(df["group"])
    r = runner.invoke(app, ["export", str(d / "cal"), "--format", "dh", "--out", str(tmp_path / "x.yaml")],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "position-only" in r.output.replace("position_only", "position-only")
    r = runner.invoke(app, ["export", str(d / "cal"), "--format", "dh", "--position-only", "--out", str(tmp_path / "x.yaml")],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    with pytest.raises(DataError, match="unknown export format"):
        export_calibration(d / "cal", "step", tmp_path / "x.step")


def test_ur_export_of_a_ur10_calibration(tmp_path):
    """DH calibration of the UR10 twin -> UR kinematics file, read back by an independent numpy reader."""
    import yaml

    import robocal.robots as catalog
    from robocal.simulate import make_twin

    rb = catalog.get("ur10")
    tw = make_twin(rb, measurement="base_position", dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=0.0, seed=3)
    q = sample_joints(rb, 200, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(rb, measurement="base_position").fit(q, tw.measure(q, seed=2))
    export_calibration(cal, "ur", tmp_path / "kin.yaml")
    kin = yaml.safe_load((tmp_path / "kin.yaml").read_text())["kinematics"]

    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        R = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
             "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]
        T = np.eye(4)
        T[:3, :3] = R
        return T

    from robocal.calibrate.export import UR_SEGMENTS, ur_kinematics

    info = ur_kinematics(cal.robot_)
    qq = sample_joints(rb, 100, seed=5)
    for m in range(len(qq)):
        T = np.asarray(info["base"], float).copy()
        for j, seg in enumerate(UR_SEGMENTS):
            e = kin[seg]
            Tr = np.eye(4)
            Tr[:3, 3] = [1000 * e["x"], 1000 * e["y"], 1000 * e["z"]]
            T = T @ Tr @ rot("z", e["yaw"]) @ rot("y", e["pitch"]) @ rot("x", e["roll"]) @ rot("z", qq[m, j])
        T = T @ np.asarray(info["tool"], float)
        assert np.abs(T[:3, 3] - cal.robot_.position(qq[m:m + 1])[0]).max() < 1e-6
