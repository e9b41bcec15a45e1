"""SerialRobot: conventions, batching, Jacobians, validation, RobotCali check."""

import dataclasses
import warnings

import numpy as np
import pytest

from robocal import robots
from robocal.errors import DataError, ShapeError, UnitsWarning, WorkspaceWarning
from robocal.kinematics import SerialRobot, pose_to_matrix
from robocal.kinematics.frames import rotx, rotz, transl

SERIAL = ["abb_irb120", "g3zi", "heavy6", "ur10"]


# ---------------------------------------------------------------------------
# independent reference: explicit 4x4 products, one sample at a time
# ---------------------------------------------------------------------------


def _T(R):
    T = np.eye(4)
    T[:3, :3] = R
    return T


def ref_fk(robot: SerialRobot, q, dh=None, base=None, tool=None):
    """Tool frame for one configuration q (n,) by explicit matrix products."""
    dh = robot.dh if dh is None else dh
    base = robot.base if base is None else base
    tool = robot.tool if tool is None else tool
    T = base.copy()
    for i in range(robot.n_joints):
        th, d, a, al = dh[i]
        if robot.revolute[i]:
            th = th + q[i]
        else:
            d = d + q[i]
        if robot.convention == "dh":
            A = _T(rotz(th)) @ transl([0, 0, d]) @ transl([a, 0, 0]) @ _T(rotx(al))
        else:
            A = _T(rotx(al)) @ transl([a, 0, 0]) @ _T(rotz(th)) @ transl([0, 0, d])
        T = T @ A
    return T @ transl(tool)


def random_q(robot, m, rng):
    lim = np.clip(robot.limits, -np.pi, np.pi)
    lim = np.where(np.isfinite(lim), lim, [[0.0, 500.0]])
    return rng.uniform(lim[:, 0], lim[:, 1], (m, robot.n_joints))


def random_mdh(seed=0):
    """A random modified-DH chain with revolute and prismatic joints."""
    rng = np.random.default_rng(seed)
    n = 6
    dh = np.column_stack(
        [rng.uniform(-1, 1, n), rng.uniform(-300, 300, n), rng.uniform(-400, 400, n), rng.uniform(-2, 2, n)]
    )
    lim = np.array([[-3, 3], [0, 400], [-3, 3], [-3, 3], [-200, 200], [-3, 3]], float)
    return SerialRobot(
        "random_mdh", dh, convention="mdh", joint_types="RPRRPR", limits=lim,
        base=pose_to_matrix([100, -50, 20, 0.1, -0.3, 0.5]), tool=[10, -20, 60],
    )


def with_base_tool(robot):
    return robot.replace(base=pose_to_matrix([250.0, -120.0, 40.0, 0.05, -0.1, 0.7]), tool=[12.0, -7.0, 55.0])


def all_chains():
    out = []
    for name in SERIAL:
        r = with_base_tool(robots.get(name))
        out += [r, r.to_mdh()]
    out.append(random_mdh())
    return out


CHAINS = all_chains()
IDS = [r.name + ("" if r.convention == "dh" else "(mdh)") for r in CHAINS]


# ---------------------------------------------------------------------------
# forward kinematics
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("robot", CHAINS, ids=IDS)
def test_batched_fk_equals_per_sample_loop(robot):
    rng = np.random.default_rng(11)
    P, M = 3, 7
    q = random_q(robot, M, rng)
    dhs = robot.dh + rng.normal(0, [0.01, 1.0, 1.0, 0.01], (P, robot.n_joints, 4))
    bases = pose_to_matrix(rng.normal(0, [50, 50, 50, 0.1, 0.1, 0.1], (P, 6)))
    tools = rng.normal(0, 30, (P, 3))
    T = robot.fk(q, dhs, base=bases, tool=tools)
    X = robot.position(q, dhs, base=bases, tool=tools)
    assert T.shape == (P, M, 4, 4) and X.shape == (P, M, 3)
    ref = np.array([[ref_fk(robot, q[m], dhs[p], bases[p], tools[p]) for m in range(M)] for p in range(P)])
    np.testing.assert_allclose(T, ref, atol=1e-9, rtol=0)
    np.testing.assert_allclose(X, ref[..., :3, 3], atol=1e-9, rtol=0)
    # robot's own parameters, unbatched
    T0 = robot.fk(q)
    ref0 = np.array([ref_fk(robot, q[m]) for m in range(M)])
    np.testing.assert_allclose(T0, ref0, atol=1e-9, rtol=0)
    np.testing.assert_allclose(robot.position(q), ref0[:, :3, 3], atol=1e-9, rtol=0)


def test_output_shapes_and_single_configuration():
    r = robots.get("abb_irb120")
    q = np.zeros((4, 6))
    assert r.fk(q).shape == (4, 4, 4)
    assert r.position(q).shape == (4, 3)
    assert r.position(q[0]).shape == (3,)
    assert r.fk(q[0]).shape == (4, 4)
    assert r.position(q, r.dh).shape == (4, 3)  # an (n, 4) table is one set, no P axis
    assert r.position(q, r.dh[None]).shape == (1, 4, 3)
    assert r.position(q[0], np.stack([r.dh] * 2)).shape == (2, 3)
    assert r.param_jacobian(q).shape == (4, 3, 33)
    assert r.param_jacobian(q, np.stack([r.dh] * 2)).shape == (2, 4, 3, 33)


def test_mdh_conversion_gives_the_same_frames():
    rng = np.random.default_rng(5)
    for name in SERIAL:
        r = with_base_tool(robots.get(name))
        q = random_q(r, 50, rng)
        np.testing.assert_allclose(r.to_mdh().fk(q), r.fk(q), atol=1e-9)


def test_prismatic_joint_translates_along_its_axis():
    r = robots.get("g3zi")
    rng = np.random.default_rng(0)
    q = random_q(r, 20, rng)
    for j in (2, 6):  # d3 (boom) and d7 (feed)
        q2 = q.copy()
        q2[:, j] += 100.0
        step = r.position(q2) - r.position(q)
        np.testing.assert_allclose(np.linalg.norm(step, axis=1), 100.0, atol=1e-9)


def test_position_from_params_matches_replace():
    rng = np.random.default_rng(4)
    r = random_mdh()
    q = random_q(r, 10, rng)
    pv = r.param_vector() + rng.normal(0, 1e-2, (5, r.n_params))
    X = r.position_from_params(q, pv)
    for k in range(5):
        np.testing.assert_allclose(X[k], r.from_param_vector(pv[k]).position(q), atol=1e-9)
    np.testing.assert_allclose(r.position_from_params(q, pv[0]), X[0], atol=0)


# ---------------------------------------------------------------------------
# Jacobians
# ---------------------------------------------------------------------------


def _fd_jacobian(robot, q, h=1e-5):
    p0 = robot.param_vector()
    K = p0.size
    X = robot.position_from_params(q, np.concatenate([p0 + h * np.eye(K), p0 - h * np.eye(K)]))
    return ((X[:K] - X[K:]) / (2 * h)).transpose(1, 2, 0)  # (M, 3, K)


@pytest.mark.parametrize("robot", CHAINS, ids=IDS)
def test_param_jacobian_matches_central_differences(robot):
    q = random_q(robot, 25, np.random.default_rng(7))
    J = robot.param_jacobian(q)
    assert J.shape == (25, 3, robot.n_params)
    Jfd = _fd_jacobian(robot, q)
    # relative error per column: |J - J_fd| over the column's norm (floor 1 mm per unit)
    scale = np.maximum(np.linalg.norm(J, axis=1, keepdims=True), 1.0)
    rel = np.abs(J - Jfd) / scale
    worst = rel.max()
    k = int(np.unravel_index(rel.argmax(), rel.shape)[2])
    assert worst < 1e-6, f"column {robot.param_names()[k]}: relative error {worst:.2e}"
    assert np.abs(J).max() > 100.0  # not trivially zero


def test_jacobian_theta_columns_are_joint_jacobian():
    r = with_base_tool(robots.get("ur10"))
    rng = np.random.default_rng(8)
    q = random_q(r, 10, rng)
    J = r.param_jacobian(q)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        fd = (r.position(q + dq) - r.position(q - dq)) / (2 * h)
        np.testing.assert_allclose(J[:, :, 4 * j], fd, atol=1e-5 * np.abs(fd).max())


def test_batched_jacobian_equals_per_set():
    r = random_mdh()
    rng = np.random.default_rng(9)
    q = random_q(r, 6, rng)
    dhs = r.dh + rng.normal(0, 0.01, (3, 6, 4))
    tools = rng.normal(0, 20, (3, 3))
    J = r.param_jacobian(q, dhs, tool=tools)
    for p in range(3):
        np.testing.assert_allclose(J[p], r.replace(dh=dhs[p], tool=tools[p]).param_jacobian(q), atol=1e-10)


def test_param_vector_round_trip_and_names():
    r = with_base_tool(robots.get("abb_irb120"))
    p = r.param_vector()
    names = r.param_names()
    assert p.shape == (33,) and len(names) == 33
    assert names[:4] == ["theta1", "d1", "a1", "alpha1"]
    assert names[24:] == ["base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz", "tool_x", "tool_y", "tool_z"]
    assert p[names.index("a2")] == 270.0
    r2 = r.from_param_vector(p)
    np.testing.assert_allclose(r2.base, r.base, atol=1e-12)
    np.testing.assert_array_equal(r2.dh, r.dh)
    with pytest.raises(ShapeError, match="33"):
        r.from_param_vector(p[:-1])


def test_to_dict_round_trip():
    import json

    for r in (with_base_tool(robots.get("g3zi")), random_mdh(), SerialRobot("p", np.zeros((2, 4)), joint_types="RP")):
        back = SerialRobot.from_dict(json.loads(json.dumps(r.to_dict())))
        for f in ("name", "convention", "joint_types"):
            assert getattr(back, f) == getattr(r, f)
        for f in ("dh", "limits", "base", "tool"):
            np.testing.assert_array_equal(getattr(back, f), getattr(r, f))
    with pytest.raises(DataError, match="'dh'"):
        SerialRobot.from_dict({"name": "x"})


# ---------------------------------------------------------------------------
# immutability, limits, validation
# ---------------------------------------------------------------------------


def test_robot_is_immutable_and_copies_inputs():
    dh = robots.get("ur10").dh.copy()
    r = SerialRobot("x", dh)
    dh[0, 1] = 999.0
    assert r.dh[0, 1] == pytest.approx(127.3)
    with pytest.raises(ValueError):
        r.dh[0, 1] = 1.0
    with pytest.raises(ValueError):
        r.tool[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.name = "y"
    r2 = r.replace(tool=[0, 0, 10])
    assert r2.tool[2] == 10 and r.tool[2] == 0


def test_within_and_check_limits():
    r = robots.get("abb_irb120")
    q = np.zeros((3, 6))
    q[1, 2] = np.deg2rad(80)  # axis 3 allows -110..+70 deg
    np.testing.assert_array_equal(r.within_limits(q), [True, False, True])
    assert r.within_limits(q[0]) is True
    with pytest.raises(DataError, match=r"joints 3.*-1\.92, 1\.222"):
        r.check_limits(q)
    with pytest.warns(WorkspaceWarning, match="outside abb_irb120's joint limits"):
        r.position(q, on_limits="warn")
    with pytest.raises(DataError, match="rows 1"):
        r.position(q, on_limits="raise")
    with pytest.raises(DataError, match="on_limits"):
        r.position(q, on_limits="clip")


def test_bad_q_errors():
    r = robots.get("abb_irb120")
    with pytest.raises(ShapeError, match=r"abb_irb120 has 6 joints.*got shape \(10, 5\)"):
        r.position(np.zeros((10, 5)))
    q = np.zeros((4, 6))
    q[2, 3] = np.nan
    with pytest.raises(DataError, match=r"q has 1 NaN.*row\(s\) 2"):
        r.fk(q)
    with pytest.warns(UnitsWarning, match="look like degrees"):
        r.position(np.full((2, 6), 30.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r.position(np.full((2, 6), np.deg2rad(30.0)))  # radians: no warning
        r.position(np.array([[0, 0, 0, 0, 0, 6.9]]))  # axis 6 allows +/-400 deg
    g = robots.get("g3zi")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g.position(np.array([[0, 0, 2000.0, 0, 0, 0, 1500.0]]))  # prismatic mm are not degrees


def test_bad_parameter_errors():
    r = robots.get("abb_irb120")
    q = np.zeros((2, 6))
    with pytest.raises(ShapeError, match=r"\(6, 4\) or \(P, 6, 4\)"):
        r.position(q, np.zeros((3, 5, 4)))
    with pytest.raises(ShapeError, match="share one P"):
        r.position(q, np.stack([r.dh] * 3), tool=np.zeros((2, 3)))
    with pytest.raises(DataError, match="rigid"):
        r.position(q, base=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(DataError, match="NaN"):
        r.position(q, r.dh + np.nan)
    with pytest.raises(ShapeError, match="tool"):
        r.position(q, tool=[1, 2])


def test_bad_construction_errors():
    dh = np.zeros((3, 4))
    with pytest.raises(ShapeError, match=r"\(n_joints, 4\)"):
        SerialRobot("x", np.zeros((3, 3)))
    with pytest.raises(DataError, match="convention"):
        SerialRobot("x", dh, convention="craig")
    with pytest.raises(DataError, match="joint_types must be a string of 3"):
        SerialRobot("x", dh, joint_types="RRX")
    with pytest.raises(DataError, match="joint 2 limits have low > high"):
        SerialRobot("x", dh, limits=[[-1, 1], [1, -1], [0, 1]])
    with pytest.raises(ShapeError, match="limits"):
        SerialRobot("x", dh, limits=[[-1, 1]])
    with pytest.raises(DataError, match="rigid"):
        SerialRobot("x", dh, base=np.ones((4, 4)))
    with pytest.raises(DataError, match="NaN"):
        SerialRobot("x", dh + np.nan)
    with pytest.raises(DataError, match="alpha_3"):
        SerialRobot("x", dh + [0, 0, 0, 0.5]).to_mdh()


# ---------------------------------------------------------------------------
# real data: RobotCali (controller x, y, z versus nominal FK)
# ---------------------------------------------------------------------------


def test_nominal_irb120_reproduces_robotcali_positions():
    from robocal.data import load_robotcali

    data = load_robotcali()
    r = robots.get("abb_irb120")
    err = np.linalg.norm(r.position(data.q) - data.xyz, axis=1)
    # the file stores joint angles to 0.1 deg and x, y, z to 0.1 mm: each
    # row's possible rounding error is sum_j |dp/dq_j| * 0.05 deg + |(0.05, 0.05, 0.05)|
    Jq = r.param_jacobian(data.q)[:, :, 0:24:4]
    bound = np.linalg.norm(Jq, axis=1).sum(axis=1) * np.deg2rad(0.05) + 0.05 * np.sqrt(3)
    outside = np.flatnonzero(err > bound)
    assert outside.size == 1, f"rows outside the rounding bound: {outside}"
    assert err[outside[0]] > 50.0  # the one corrupt row (z off by about 99 mm)
    good = np.delete(err, outside)
    assert np.median(good) < 0.4
    assert np.quantile(good, 0.85) < 0.5
    assert good.max() < 1.2
    # a 1 mm change of one length is visible: the test can fail
    wrong = r.replace(dh=r.dh + np.array([[0, 0, 0, 0], [0, 0, 1.0, 0]] + [[0, 0, 0, 0]] * 4))
    err_w = np.linalg.norm(wrong.position(data.q) - data.xyz, axis=1)
    assert (err_w > bound).sum() > 50


# ---------------------------------------------------------------------------
# link inertials (mass kg, centre of mass mm in DH frame i)
# ---------------------------------------------------------------------------


def _inertials(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.5, 10.0, n), rng.normal(0.0, 80.0, (n, 3))])


def _q_in(robot, M=50, seed=1):
    lim = np.clip(robot.limits, -3000.0, 3000.0)
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(M, robot.n_joints))


def test_inertials_default_none_stored_read_only_and_ignored_by_kinematics():
    bare = robots.get("ur10").replace(inertials=None)
    assert bare.inertials is None
    ine = _inertials(6)
    r = bare.replace(inertials=ine.tolist())
    assert r.inertials.shape == (6, 4) and r.inertials.dtype == float
    np.testing.assert_array_equal(r.inertials, ine)
    with pytest.raises(ValueError):
        r.inertials[0, 0] = 1.0
    ine[0, 0] = 99.0  # the robot holds a copy
    assert r.inertials[0, 0] != 99.0
    q = _q_in(r)
    np.testing.assert_array_equal(r.fk(q), bare.fk(q))
    np.testing.assert_array_equal(r.param_jacobian(q), bare.param_jacobian(q))
    assert r.param_names() == bare.param_names()


@pytest.mark.parametrize("bad, err, match", [
    (np.ones(6), ShapeError, r"shape \(6, 4\).*masses alone"),
    (np.ones((5, 4)), ShapeError, r"shape \(6, 4\)"),
    ([[1.0, 0, 0, 0]] * 5 + [[-2.0, 0, 0, 0]], DataError, r"negative mass.*link\(s\) \[6\]"),
    ([[1.0, 0, 0, 0]] * 2 + [[1.0, np.nan, 0, 0]] + [[1.0, 0, 0, 0]] * 3, DataError, r"NaN or infinite.*\[3\]"),
    ([[1.0, 0, 0, np.inf]] + [[1.0, 0, 0, 0]] * 5, DataError, r"NaN or infinite.*\[1\]"),
    ([["x", 0, 0, 0]] * 6, DataError, "could not be read as numbers"),
])
def test_bad_inertials_are_refused_naming_the_robot(bad, err, match):
    with pytest.raises(err, match=match) as info:
        robots.get("abb_irb120").replace(inertials=bad)
    assert "abb_irb120" in str(info.value)


def test_inertials_survive_replace_param_vector_and_dict_round_trip():
    import json

    r = robots.get("g3zi").replace(inertials=_inertials(7, 2))
    for other in (r.replace(tool=[1.0, 2.0, 3.0]), r.from_param_vector(r.param_vector() + 0.01),
                  SerialRobot.from_dict(json.loads(json.dumps(r.to_dict())))):
        np.testing.assert_array_equal(other.inertials, r.inertials)
    assert r.replace(inertials=None).inertials is None
    # a description written before inertials existed still loads, without them
    old = {k: v for k, v in r.to_dict().items() if k != "inertials"}
    assert SerialRobot.from_dict(old).inertials is None
    assert "inertials" not in robots.get("ur10").replace(inertials=None).to_dict()


def test_replace_with_fewer_dh_rows_keeps_the_sub_chains_links_and_more_rows_need_inertials():
    r = robots.get("abb_irb120").replace(inertials=_inertials(6, 3))
    sub = r.replace(dh=r.dh[:3], joint_types=r.joint_types[:3], limits=r.limits[:3])  # as the twin's frames do
    np.testing.assert_array_equal(sub.inertials, r.inertials[:3])
    with pytest.raises(ShapeError, match=r"7 joints.*inertials="):
        r.replace(dh=np.vstack([r.dh, r.dh[:1]]), joint_types="R" * 7, limits=np.vstack([r.limits, r.limits[:1]]))
    seven = r.replace(dh=np.vstack([r.dh, r.dh[:1]]), joint_types="R" * 7,
                      limits=np.vstack([r.limits, r.limits[:1]]), inertials=None)
    assert seven.inertials is None


@pytest.mark.parametrize("name", ["abb_irb120", "g3zi", "heavy6", "ur10"])
def test_to_mdh_moves_the_centres_so_the_gravity_torques_are_unchanged(name):
    from robocal.calibrate.physics import gravity_torques

    r = robots.get(name).replace(inertials=_inertials(robots.get(name).n_joints, 4))
    m = r.to_mdh()
    q = _q_in(r, 80)
    t_dh = gravity_torques(r, q, r.inertials, 2.0)
    np.testing.assert_allclose(gravity_torques(m, q, m.inertials, 2.0), t_dh, rtol=0, atol=1e-9)
    # the frames differ, so keeping the DH-frame centres unchanged would be wrong
    assert np.abs(gravity_torques(m, q, r.inertials, 2.0) - t_dh).max() > 0.1
