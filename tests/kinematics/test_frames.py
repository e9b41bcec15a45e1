"""Frames helpers: rotations, poses, transforms."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robocal.errors import DataError, ShapeError
from robocal.kinematics import frames as F


def test_axis_rotations_rotate_the_right_way():
    e = np.eye(3)
    np.testing.assert_allclose(F.rotz(np.pi / 2) @ e[0], e[1], atol=1e-15)
    np.testing.assert_allclose(F.rotx(np.pi / 2) @ e[1], e[2], atol=1e-15)
    np.testing.assert_allclose(F.roty(np.pi / 2) @ e[2], e[0], atol=1e-15)


def test_rotations_batched_and_orthonormal():
    a = np.random.default_rng(0).uniform(-4, 4, (5, 2))
    for f in (F.rotx, F.roty, F.rotz):
        R = f(a)
        assert R.shape == (5, 2, 3, 3)
        np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)


def test_rpy_is_rz_ry_rx():
    rpy = np.random.default_rng(1).uniform(-3, 3, (20, 3))
    R = F.rpy_to_matrix(rpy)
    ref = F.rotz(rpy[:, 2]) @ F.roty(rpy[:, 1]) @ F.rotx(rpy[:, 0])
    np.testing.assert_allclose(R, ref, atol=1e-14)


def test_rpy_round_trip_batched():
    rng = np.random.default_rng(2)
    rpy = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)])
    np.testing.assert_allclose(F.matrix_to_rpy(F.rpy_to_matrix(rpy)), rpy, atol=1e-10)


def test_rpy_gimbal_lock_reproduces_the_rotation():
    for ry in (np.pi / 2, -np.pi / 2):
        R = F.rpy_to_matrix([0.3, ry, -0.7])
        back = F.matrix_to_rpy(R)
        assert back[0] == 0.0
        np.testing.assert_allclose(F.rpy_to_matrix(back), R, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-2000, 2000), min_size=3, max_size=3),
    st.floats(-3.1, 3.1),
    st.floats(-1.55, 1.55),
    st.floats(-3.1, 3.1),
)
def test_pose_round_trip(t, rx, ry, rz):
    p = np.array([*t, rx, ry, rz])
    T = F.pose_to_matrix(p)
    np.testing.assert_allclose(F.matrix_to_pose(T), p, atol=1e-8)
    np.testing.assert_allclose(F.invert_transform(T) @ T, np.eye(4), atol=1e-9)


def test_invert_and_transform_points():
    rng = np.random.default_rng(3)
    T = F.pose_to_matrix(np.column_stack([rng.normal(0, 100, (4, 3)), rng.uniform(-1, 1, (4, 3))]))
    pts = rng.normal(0, 50, (4, 3))
    homo = np.einsum("nij,nj->ni", T, np.column_stack([pts, np.ones(4)]))[:, :3]
    np.testing.assert_allclose(F.transform_points(T, pts), homo, atol=1e-12)
    np.testing.assert_allclose(F.transform_points(F.invert_transform(T), homo), pts, atol=1e-10)
    np.testing.assert_allclose(F.transl([1, 2, 3])[:3, 3], [1, 2, 3])


def test_rotation_angle():
    for a in (0.0, 1e-6, 0.5, 2.0, np.pi - 1e-7):
        assert F.rotation_angle(F.rotx(a)) == pytest.approx(a, abs=1e-9)
    R1, R2 = F.rotz(0.2), F.rotz(0.9)
    assert F.rotation_angle(R1, R2) == pytest.approx(0.7, abs=1e-12)


def test_check_transform_rejects_bad_input():
    F.check_transform(np.eye(4))
    with pytest.raises(ShapeError, match=r"\(4, 4\)"):
        F.check_transform(np.eye(3), "base")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(DataError, match="base is not a rigid transform"):
        F.check_transform(bad, "base")
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(DataError, match="last-row"):
        F.check_transform(bad, "base")
    refl = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(DataError):
        F.check_transform(refl, "base")
    assert F.check_transform(np.stack([np.eye(4)] * 2), batch=True).shape == (2, 4, 4)


def test_shape_and_nan_errors():
    with pytest.raises(ShapeError, match="pose"):
        F.pose_to_matrix([1, 2, 3])
    with pytest.raises(ShapeError):
        F.matrix_to_pose(np.eye(3))
    with pytest.raises(ShapeError):
        F.rpy_to_matrix([1, 2])
    with pytest.raises(DataError, match="NaN"):
        F.pose_to_matrix([0, 0, np.nan, 0, 0, 0])
