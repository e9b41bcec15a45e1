"""robocal.report.orientation_stats: the one orientation-error computation (degrees)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robocal.errors import DataError
from robocal.kinematics.frames import pose_to_matrix
from robocal.report import orientation_fold_stats, orientation_stats, wrap_angle_deg


def _pair(n=60, seed=0, sigma=0.01):
    rng = np.random.default_rng(seed)
    a = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-np.pi, np.pi, n)])
    Rb = Rotation.from_rotvec(rng.normal(0, sigma, (n, 3))).inv() * Rotation.from_euler("xyz", a)
    return a, Rb.as_euler("xyz")


def test_equals_scipy_of_the_residual_rotation_and_takes_every_orientation_form():
    meas, pred = _pair()
    rv = np.rad2deg((Rotation.from_euler("xyz", meas) * Rotation.from_euler("xyz", pred).inv()).as_rotvec())
    ang = np.linalg.norm(rv, axis=1)
    s = orientation_stats(meas, pred)
    assert s["rmse"] == pytest.approx(np.sqrt(np.mean(ang**2)), rel=1e-12)
    assert s["max"] == pytest.approx(ang.max(), rel=1e-12) and s["mean"] == pytest.approx(ang.mean(), rel=1e-12)
    assert s["std"] == pytest.approx(ang.std(), rel=1e-12) and s["n"] == len(meas) and s["unit"] == "deg"
    for i, ax in enumerate(("rx", "ry", "rz")):
        assert s["per_axis"][ax] == pytest.approx(np.sqrt(np.mean(rv[:, i] ** 2)), rel=1e-12)
        assert s["per_axis_max"][ax] == pytest.approx(np.abs(rv[:, i]).max(), rel=1e-12)
    # poses (x, y, z, rx, ry, rz), robocal's frames (R = Rz Ry Rx) and rotation matrices give the same figures
    P = np.column_stack([np.ones((len(meas), 3)), meas])
    T = pose_to_matrix(P)
    Rp = Rotation.from_euler("xyz", pred).as_matrix()
    for m, p in ((P, pred), (T, pred), (T[:, :3, :3], Rp)):
        assert orientation_stats(m, p)["rmse"] == pytest.approx(s["rmse"], rel=1e-10)


def test_full_turns_do_not_count_and_residuals_stay_within_180():
    meas, pred = _pair(seed=1)
    s = orientation_stats(meas, pred)
    turned = meas + np.array([2 * np.pi, -2 * np.pi, 4 * np.pi])  # the same orientations written otherwise
    assert orientation_stats(turned, pred)["rmse"] == pytest.approx(s["rmse"], rel=1e-9)
    # a half-turn-sized error: the angle is at most 180 and every component within +-180
    big = orientation_stats(meas, np.column_stack([meas[:, :2], meas[:, 2] + np.deg2rad(179.5)]))
    assert big["max"] <= 180.0 and all(v <= 180.0 for v in big["per_axis_max"].values())
    assert big["rmse"] == pytest.approx(179.5, abs=1e-6)
    np.testing.assert_allclose(wrap_angle_deg([-359.6, 180.0, -180.0, 540.0, 0.4]), [0.4, 180.0, 180.0, 180.0, 0.4])


def test_fold_stats_are_the_mean_over_folds_with_the_pooled_figures():
    m1, p1 = _pair(30, seed=2)
    m2, p2 = _pair(50, seed=3, sigma=0.03)
    f = orientation_fold_stats([m1, m2], [p1, p2])
    a, b = orientation_stats(m1, p1), orientation_stats(m2, p2)
    assert f["rmse"] == pytest.approx((a["rmse"] + b["rmse"]) / 2) and f["n_folds"] == 2 and f["n"] == 80
    assert f["per_axis"]["ry"] == pytest.approx((a["per_axis"]["ry"] + b["per_axis"]["ry"]) / 2)
    assert f["pooled"]["rmse"] == pytest.approx(orientation_stats(np.vstack([m1, m2]), np.vstack([p1, p2]))["rmse"])


def test_bad_input_is_named():
    meas, pred = _pair(5)
    with pytest.raises(DataError, match="same samples"):
        orientation_stats(meas, pred[:4])
    with pytest.raises(DataError, match="orientations"):
        orientation_stats(meas[:, :2], pred[:, :2])
    with pytest.raises(DataError, match="empty"):
        orientation_stats(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(DataError):
        orientation_stats(np.full((5, 3), np.nan), pred)
