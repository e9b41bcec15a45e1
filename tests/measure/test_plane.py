"""The plane-contact measurement: values, analytic Jacobian, starting planes, records."""

import numpy as np
import pytest

from robocal.errors import DataError, ShapeError
from robocal.measure import MEASUREMENTS, PlaneMeasurement, get_measurement
from robocal.measure.models import LeastSquaresProblem
from robocal.robots import get
from robocal.simulate import sample_joints


@pytest.fixture(scope="module")
def robot():
    return get("abb_irb120").replace(tool=np.array([10.0, -5.0, 80.0]))


def _planes(meas, normals, d):
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return np.column_stack([meas.angles(n), d]).ravel()


def test_registered_and_angles_round_trip():
    assert MEASUREMENTS["plane"] is PlaneMeasurement
    m = get_measurement("plane", planes=["floor", "wall", 3])
    assert m.planes == ["floor", "wall", "3"] and m.n_values == 1
    assert m.extra_names()[:3] == ["plane_floor_a", "plane_floor_b", "plane_floor_d"]
    assert list(m.extra_is_length()) == [False, False, True] * 3
    assert m.robot_excluded == ("base",) and m.robot_groups == ("tool",)
    n = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -0.6, 0.8]])
    e = _planes(m, n, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(m.normals(e), n, atol=1e-12)
    assert PlaneMeasurement(planes=2).planes == ["1", "2"]


def test_values_are_signed_distances_and_nearest_plane_without_labels(robot):
    m = PlaneMeasurement(planes=["a", "b"])
    e = _planes(m, [[0, 0, 1.0], [1.0, 0, 0]], [100.0, 300.0])
    q = sample_joints(robot, 20, seed=0)
    p = robot.position(q)
    g = np.array(["a", "b"] * 10)
    v = m.predict(robot, q, e, g)[:, 0]
    want = np.where(g == "a", p[:, 2] - 100.0, p[:, 0] - 300.0)
    np.testing.assert_allclose(v, want, atol=1e-9)
    near = m.predict(robot, q, e, None)[:, 0]
    both = np.column_stack([p[:, 2] - 100.0, p[:, 0] - 300.0])
    np.testing.assert_allclose(np.abs(near), np.abs(both).min(axis=1), atol=1e-9)
    # a population of extras in one call equals the loop
    E = np.stack([e, e + 0.01])
    P = np.stack([p, p + 1.0])
    batch = m.from_positions(P, E, g)
    for k in range(2):
        np.testing.assert_allclose(batch[k], m.from_positions(P[k], E[k], g), atol=1e-12)


@pytest.mark.parametrize("labelled", [True, False])
def test_jacobian_matches_finite_differences(robot, labelled):
    m = PlaneMeasurement(planes=["t", "w", "s"])
    e = _planes(m, [[0.1, 0.05, 1.0], [1.0, 0.2, -0.1], [0.3, -1.0, 0.7]], [120.0, 250.0, -80.0])
    q = sample_joints(robot, 15, seed=3)
    g = np.array(["t", "w", "s"] * 5) if labelled else None
    J = m.jacobian(robot, q, e, g)  # (M, 1, D + e)
    theta = np.concatenate([robot.param_vector(), e])
    D = robot.n_params

    def f(th):
        return m.predict(robot.from_param_vector(th[:D]), q, th[D:], g)[:, 0]

    h = 1e-6
    num = np.column_stack([(f(theta + h * np.eye(theta.size)[i]) - f(theta - h * np.eye(theta.size)[i])) / (2 * h)
                           for i in range(theta.size)])
    np.testing.assert_allclose(J[:, 0, :], num, atol=1e-5, rtol=1e-6)
    # the optimiser loop's one-pass residuals and columns agree with predict / jacobian
    free = np.array([1, 2, 5, D - 1, D, D + 4, D + 8])
    lsq = LeastSquaresProblem(m, robot, q, np.zeros((15, 1)), g, theta, free)
    np.testing.assert_allclose(lsq.residuals(np.zeros(free.size)), f(theta), atol=1e-9)
    np.testing.assert_allclose(lsq.jacobian_t(np.zeros(free.size)).T, J[:, 0, free], atol=1e-9)


def test_initial_planes_from_labelled_points_and_records(robot):
    q = sample_joints(robot, 60, seed=5)
    p = robot.position(q)
    g = np.repeat(["x", "y", "z"], 20)
    # points projected onto three known planes
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    d = np.array([50.0, 120.0, 200.0])
    idx = np.repeat([0, 1, 2], 20)
    pts = p - ((np.einsum("mi,mi->m", p, n[idx]) - d[idx]))[:, None] * n[idx]
    m = PlaneMeasurement(planes=["x", "y", "z"])
    e = m.init_extras(pts, np.zeros(60), g)
    np.testing.assert_allclose(m.normals(e), n, atol=1e-9)
    np.testing.assert_allclose(e.reshape(3, 3)[:, 2], d, atol=1e-9)
    table = m.plane_table(e)
    assert set(table) == {"x", "y", "z"} and abs(table["z"]["d_mm"] - 200.0) < 1e-9
    with pytest.raises(DataError, match="groups="):
        m.init_extras(pts, np.zeros(60), None)
    with pytest.raises(DataError, match="at least 3"):
        m.init_extras(pts[:22], np.zeros(22), g[:22])
    fs = PlaneMeasurement.from_samples(robot, q, g)
    assert fs.planes == ["x", "y", "z"] and fs.initial.shape == (3, 3)
    np.testing.assert_allclose(fs.init_extras(p, np.zeros(60), None), fs.initial.ravel())
    back = get_measurement(**fs.to_dict())  # the record restores the planes and their start
    assert back.planes == fs.planes and np.allclose(back.initial, fs.initial)
    with pytest.raises(DataError, match="plane labels"):
        PlaneMeasurement().predict(robot, q, np.zeros(0))
    with pytest.raises(ShapeError, match="plane label per sample"):
        m.predict(robot, q, e, g[:5])


def test_scale_reference_is_a_long_joint_length(robot):
    assert PlaneMeasurement.scale_reference(robot) == "d4"  # IRB 120: d4 = 302 mm (d1 = 290 mm is joint 1's)
    names = PlaneMeasurement.geometry_names(robot)
    assert "d4" not in names and "a2" in names and not any(n.startswith(("base", "tool")) for n in names)
    assert "a2" not in PlaneMeasurement.geometry_names(robot, reference="a2")
