"""Measurement models: values, analytic Jacobians against finite differences, input errors."""

import numpy as np
import pytest

from robocal.errors import DataError, ShapeError, UnknownNameError
from robocal.measure import (BasePositionMeasurement, DistanceMeasurement, PositionMeasurement, get_measurement,
                             tool_positions_batch)
from robocal.robots import get
from robocal.simulate import sample_joints


@pytest.fixture(scope="module")
def robot():
    r = get("abb_irb120")
    return r.replace(tool=np.array([5.0, -3.0, 40.0]))


@pytest.fixture(scope="module")
def q(robot):
    return sample_joints(robot, 20, seed=0, margin=0.05)


def _fd(fun, x, h=1e-6):
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_distance_jacobian_matches_finite_differences(robot, q):
    groups = np.repeat([3, 7], 10)
    m = DistanceMeasurement(sessions=[3, 7])
    extras = np.array([400.0, -300.0, 50.0, 1.5, -0.7])
    D = robot.n_params
    theta = np.concatenate([robot.param_vector(), extras])

    def fun(th):
        return m.predict(robot.from_param_vector(th[:D]), q, th[D:], groups)[:, 0]

    J = m.jacobian(robot, q, extras, groups)[:, 0, :]
    Jfd = _fd(fun, theta)
    assert J.shape == (20, D + 5)
    np.testing.assert_allclose(J, Jfd, atol=1e-5)
    # offsets act per session only
    assert np.all(J[:10, D + 3] == 1) and np.all(J[:10, D + 4] == 0)


def test_position_models_values_and_jacobian(robot, q):
    pm, bm = PositionMeasurement(), BasePositionMeasurement()
    np.testing.assert_allclose(pm.predict(robot, q), robot.position(q))
    np.testing.assert_allclose(pm.jacobian(robot, q), robot.param_jacobian(q))
    assert "base" in pm.robot_groups and "base" in bm.robot_excluded
    assert pm.extra_names() == [] and bm.n_values == 3


def test_distance_values_and_unknown_session_uses_default(robot, q):
    m = DistanceMeasurement(sessions=["a"], default_offset=0.25)
    extras = np.array([100.0, 200.0, 300.0, 2.0])
    p = robot.position(q)
    want = np.linalg.norm(p - extras[:3], axis=1)
    got_known = m.predict(robot, q, extras, np.array(["a"] * 20))[:, 0]
    got_unknown = m.predict(robot, q, extras, np.array(["b"] * 20))[:, 0]
    np.testing.assert_allclose(got_known, want + 2.0)
    np.testing.assert_allclose(got_unknown, want + 0.25)


def test_tool_positions_batch_equals_loop(robot, q):
    rng = np.random.default_rng(1)
    base = robot.param_vector()
    P = rng.normal(0, 1e-3, size=(5, base.size)) + base
    P[:, -9:-6] += rng.normal(0, 50, size=(5, 3))  # base translations
    batch = tool_positions_batch(robot, q, P)
    loop = np.stack([robot.from_param_vector(p).position(q) for p in P])
    np.testing.assert_allclose(batch, loop, atol=1e-9)


def test_init_extras_recovers_fixed_point(robot, q):
    m = DistanceMeasurement()
    pd = np.array([350.0, -420.0, -30.0])
    L = np.linalg.norm(robot.position(q) - pd, axis=1)
    np.testing.assert_allclose(m.init_extras(robot.position(q), L), pd, atol=1e-6)


def test_check_y_rejects_wrong_kind_and_nan():
    m = DistanceMeasurement()
    with pytest.raises(ShapeError, match="position"):
        m.check_y(np.zeros((4, 3)), 4)
    with pytest.raises(ShapeError, match="distance"):
        PositionMeasurement().check_y(np.zeros(4), 4)
    y = np.ones(5)
    y[[1, 3]] = np.nan
    with pytest.raises(DataError, match=r"2 row\(s\) \(1, 3\)"):
        m.check_y(y, 5)
    with pytest.raises(ShapeError, match="rows but q has"):
        m.check_y(np.ones(3), 5)


def test_get_measurement_unknown():
    with pytest.raises(UnknownNameError, match="distance"):
        get_measurement("laser")
    assert isinstance(get_measurement("base_position"), BasePositionMeasurement)


def test_distance_gain_error_jacobian_and_values(robot, q):
    """With gain=True the sensor reads (1 + gain_error) |p - Pd| + offset; the Jacobian (gain column included)
    matches finite differences, and a population batch of extras gives the same values."""
    groups = np.repeat([3, 7], 10)
    m = DistanceMeasurement(sessions=[3, 7], gain=True)
    assert m.extra_names()[-1] == "gain_error" and len(m.extra_names()) == 6
    extras = np.array([400.0, -300.0, 50.0, 1.5, -0.7, -0.012])
    D = robot.n_params
    theta = np.concatenate([robot.param_vector(), extras])

    def fun(th):
        return m.predict(robot.from_param_vector(th[:D]), q, th[D:], groups)[:, 0]

    L = fun(theta)
    dist = np.linalg.norm(robot.position(q) - extras[:3], axis=1)
    np.testing.assert_allclose(L, 0.988 * dist + np.where(groups == 3, 1.5, -0.7), rtol=1e-12)
    J = m.jacobian(robot, q, extras, groups)[:, 0, :]
    np.testing.assert_allclose(J, _fd(fun, theta), atol=1e-5)
    np.testing.assert_allclose(J[:, -1], dist, rtol=1e-12)
    batch = m.from_positions(robot.position(q)[None].repeat(2, 0), np.stack([extras, extras]), groups)
    np.testing.assert_allclose(batch[1, :, 0], L, rtol=1e-12)
