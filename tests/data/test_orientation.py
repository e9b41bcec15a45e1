"""Orientation formats of pose files (issue 25, item 4): rpy, quaternion, rotvec, euler:SEQ, and their unit checks."""

import numpy as np
import pytest

from robocal import robots
from robocal.calibrate.geometric import GeometricCalibrator
from robocal.calibrate.runner import read_measurements
from robocal.data.orientation import (check_orientation_units, orientation_columns, orientation_to_rpy,
                                      parse_orientation, rpy_to_orientation)
from robocal.errors import DataError, UnitsError
from robocal.simulate import simulate_dataset

FORMATS = ["rpy", "quaternion", "rotvec", "euler:XYZ", "euler:zyx", "euler:ZYZ"]


def _angle_between(a, b):
    from scipy.spatial.transform import Rotation

    return (Rotation.from_euler("xyz", a) * Rotation.from_euler("xyz", b).inv()).magnitude()


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("unit", ["deg", "rad"])
def test_each_format_round_trips_to_1e9(fmt, unit):
    rpy = np.random.default_rng(1).uniform(-3.0, 3.0, (200, 3)) * np.array([1.0, 0.5, 1.0])
    v = rpy_to_orientation(rpy, fmt, unit)
    assert v.shape == (200, len(orientation_columns(fmt)))
    back = orientation_to_rpy(v, fmt, unit)
    assert np.max(_angle_between(back, rpy)) < 1e-9
    assert np.max(np.abs(rpy_to_orientation(back, fmt, unit) - v)) < 1e-9


def test_rpy_is_today_s_convention_and_euler_case_means_intrinsic_or_extrinsic():
    from scipy.spatial.transform import Rotation

    rpy = np.array([[0.3, -0.2, 1.1]])
    assert np.allclose(orientation_to_rpy(np.rad2deg(rpy), "rpy", "deg"), rpy)
    # R = Rz Ry Rx: extrinsic x-y-z = intrinsic Z-Y-X
    e = rpy_to_orientation(rpy, "euler:ZYX", "rad")
    assert np.allclose(e, rpy[:, ::-1])
    assert np.allclose(rpy_to_orientation(rpy, "euler:xyz", "rad"), rpy)
    assert np.allclose(Rotation.from_euler("XYZ", rpy_to_orientation(rpy, "euler:XYZ", "rad")).as_matrix(),
                       Rotation.from_euler("xyz", rpy).as_matrix())
    q = rpy_to_orientation(rpy, "quaternion")
    assert orientation_columns("quaternion") == ["qw", "qx", "qy", "qz"] and q[0, 0] >= 0


def test_bad_format_names_the_flag():
    with pytest.raises(DataError, match="--orientation"):
        parse_orientation("euler:XyZ")
    with pytest.raises(DataError, match="--orientation"):
        parse_orientation("matrix")
    assert parse_orientation("Quaternion") == "quaternion"


def test_orientation_unit_check():
    rng = np.random.default_rng(0)
    rad = rng.uniform(-3, 3, (50, 3))
    with pytest.raises(UnitsError, match="--angle-unit rad"):
        check_orientation_units(rad, "rpy", "deg")
    with pytest.raises(UnitsError, match="--angle-unit deg"):
        check_orientation_units(np.rad2deg(rad), "euler:XYZ", "rad")
    check_orientation_units(np.rad2deg(rad), "rpy", "deg")
    check_orientation_units(rad, "rotvec", "rad")
    with pytest.raises(UnitsError, match="unit quaternions"):
        check_orientation_units(np.full((5, 4), 2.0), "quaternion", "deg")


@pytest.fixture(scope="module")
def pose_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("poses")
    out = {}
    for fmt in ["rpy", "quaternion", "rotvec", "euler:XYZ", "euler:zyx"]:
        sub = d / fmt.replace(":", "_")
        simulate_dataset("abb_irb120", n=80, measurement="pose", out_dir=sub, seed=5, orientation=fmt)
        out[fmt] = sub / "data.csv"
    return out


def test_files_in_each_format_read_to_the_same_poses_and_calibrate_to_the_same_parameters(pose_files):
    rb = robots.get("abb_irb120")
    q0, y0, _ = read_measurements(pose_files["rpy"], rb, "pose")
    g0 = GeometricCalibrator(rb, measurement="pose", rotation_weight=100.0).fit(q0, y0)
    for fmt, path in pose_files.items():
        q, y, _ = read_measurements(path, rb, "pose", orientation=fmt)
        assert np.allclose(q, q0, atol=0)
        assert np.max(np.abs(y[:, :3] - y0[:, :3])) < 1e-9
        assert np.max(_angle_between(y[:, 3:], y0[:, 3:])) < 1e-9
        if fmt == "rpy":
            continue
        g = GeometricCalibrator(rb, measurement="pose", rotation_weight=100.0).fit(q, y)
        assert g.param_names_ == g0.param_names_
        assert np.max(np.abs(g.theta_ - g0.theta_)) < 1e-6, fmt


def test_wrong_format_is_named(pose_files):
    rb = robots.get("abb_irb120")
    with pytest.raises(DataError, match="--orientation quaternion"):
        read_measurements(pose_files["quaternion"], rb, "pose")


def test_radians_declared_as_degrees_stop(tmp_path, pose_files):
    import pandas as pd

    df = pd.read_csv(pose_files["rpy"])
    df[["rx", "ry", "rz"]] = np.deg2rad(df[["rx", "ry", "rz"]])
    p = tmp_path / "rad.csv"
    df.to_csv(p, index=False)
    rb = robots.get("abb_irb120")
    with pytest.raises(UnitsError, match="--orientation-unit|--angle-unit rad"):
        read_measurements(p, rb, "pose")
    q, y, _ = read_measurements(p, rb, "pose", orientation_unit="rad")
    _, y0, _ = read_measurements(pose_files["rpy"], rb, "pose")
    assert np.max(np.abs(y - y0)) < 1e-9


def test_length_unit_metres(tmp_path, pose_files):
    import pandas as pd

    df = pd.read_csv(pose_files["rpy"])
    df[["x", "y", "z"]] = df[["x", "y", "z"]] / 1000.0
    p = tmp_path / "m.csv"
    df.to_csv(p, index=False)
    rb = robots.get("abb_irb120")
    with pytest.raises(UnitsError, match="--length-unit m"):
        read_measurements(p, rb, "pose")
    _, y, _ = read_measurements(p, rb, "pose", length_unit="m")
    _, y0, _ = read_measurements(pose_files["rpy"], rb, "pose")
    assert np.max(np.abs(y - y0)) < 1e-9
    with pytest.raises(UnitsError, match="--length-unit mm"):
        read_measurements(pose_files["rpy"], rb, "pose", length_unit="m")
