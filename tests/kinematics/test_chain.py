"""General chain kernel: front-ends, batched FK, analytic Jacobians, error model, layout, validation."""

import json
import warnings

import numpy as np
import pytest

from robocal import robots
from robocal.errors import DataError, ModelFileError, ShapeError, UnitsWarning, UnknownNameError
from robocal.kinematics import SerialRobot, pose_to_matrix
from robocal.kinematics.chain import ETS_TYPES, Chain, Joint
from robocal.kinematics.layout import DEFAULT_HALF_WIDTHS, ParamLayout, serial_layout

SERIAL = [n for n in robots.names() if isinstance(robots.get(n), SerialRobot)]  # the delta is parallel


# ---------------------------------------------------------------------------
# test chains
# ---------------------------------------------------------------------------


def urdf_like() -> Chain:
    """6R chain with URDF-style rpy origins and non-z axes (y, x, oblique, -y)."""
    spec = [
        {"type": "origin", "xyz": [0, 0, 150], "rpy": [0, 0, 0.3]},
        {"type": "revolute", "axis": [0, 0, 1], "joint": "pan", "limits": [-3, 3]},
        {"type": "origin", "xyz": [50, 20, 100], "rpy": [1.2, -0.4, 0.1]},
        {"type": "revolute", "axis": [0, 1, 0], "joint": "lift", "offset": 0.2},
        {"type": "origin", "xyz": [400, -30, 10], "rpy": [0.05, 0.1, -0.2]},
        {"type": "revolute", "axis": [0, 1, 0], "joint": "elbow"},
        ("tx", 350.0),
        ("rx", 0.4),
        {"type": "revolute", "axis": [1, 0, 0], "joint": "wrist1"},
        {"type": "origin", "xyz": [80, 0, 0], "rpy": [0, 0.3, 0]},
        {"type": "revolute", "axis": [0.6, 0, -0.8], "joint": "wrist2"},
        {"type": "revolute", "axis": [0, -1, 0], "joint": "wrist3"},  # identity origin between joints
        ("tz", 90.0),
    ]
    return Chain.from_ets(spec, name="urdf_like", base=pose_to_matrix([100, -50, 20, 0.1, -0.05, 0.4]),
                          tool=[20.0, -10.0, 60.0])


def prismatic_chain() -> Chain:
    """RPRRPR chain with prismatic joints along x and along an oblique axis, with offsets."""
    spec = [
        ("rz", "j1"),
        ("tz", 300.0),
        {"type": "prismatic", "axis": [1, 0, 0], "joint": "slide", "offset": 50.0, "limits": [0, 500]},
        ("ry", 0.3),
        ("rx", "j3", {"offset": -0.2}),
        ("tx", 100.0),
        ("ry", "j4"),
        {"type": "prismatic", "axis": [0, 0.6, 0.8], "joint": "feed", "limits": [0, 300], "offset": 20.0},
        ("tx", 40.0),
        ("rz", "j6"),
    ]
    return Chain.from_ets(spec, name="prismatic", tool=[10.0, 30.0, 80.0])


def seven_joint() -> Chain:
    """7R redundant arm (KUKA iiwa-like alternating z / y axes)."""
    spec = [("tz", 340.0), ("rz", "a1"), ("ry", "a2"), ("tz", 400.0), ("rz", "a3"), ("ry", "a4", {"offset": 0.1}),
            ("tz", 400.0), ("rz", "a5"), ("ry", "a6"), ("tz", 126.0), ("rz", "a7")]
    return Chain.from_ets(spec, name="seven", tool=[0.0, 15.0, 45.0], base=pose_to_matrix([0, 0, 50, 0, 0, 0.7]))


def catalog_chain(name) -> Chain:
    return Chain.from_serial(robots.get(name))


JAC_CHAINS = {
    "urdf_like": urdf_like,
    "prismatic": prismatic_chain,
    "seven": seven_joint,
    "g3zi": lambda: catalog_chain("g3zi"),
    "irb120_mdh": lambda: Chain.from_serial(robots.get("abb_irb120").replace(tool=[5.0, 0, 30.0]).to_mdh()),
}


def random_q(limits, m, rng):
    lim = np.clip(limits, -np.pi, np.pi)
    lim = np.where(np.isfinite(lim), lim, [[0.0, 500.0]])
    return rng.uniform(lim[:, 0], lim[:, 1], (m, len(limits)))


def chain_q(chain, m, rng):
    lim = np.where(chain.revolute[:, None], np.clip(chain.limits, -np.pi, np.pi), chain.limits)
    lim = np.where(np.isfinite(lim), lim, [[0.0, 500.0]])
    return rng.uniform(lim[:, 0], lim[:, 1], (m, chain.n_joints))


def with_base_tool(robot):
    return robot.replace(base=pose_to_matrix([250.0, -120.0, 40.0, 0.05, -0.1, 0.7]), tool=[12.0, -7.0, 55.0])


# ---------------------------------------------------------------------------
# independent reference: the documented model, one sample at a time
# ---------------------------------------------------------------------------


def _axis_motion(axis, kind, x):
    T = np.eye(4)
    a = np.asarray(axis, float)
    if kind == "P":
        T[:3, 3] = x * a
    else:  # Rodrigues
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        T[:3, :3] = np.eye(3) + np.sin(x) * K + (1 - np.cos(x)) * K @ K
    return T


def ref_fk(chain: Chain, q, e=None):
    """base E_b prod(origin A E A^T J(axis, q + offset)) tool E_t, by explicit 4x4 products."""
    n = chain.n_joints
    e = np.zeros((n + 2, 6)) if e is None else np.asarray(e).reshape(n + 2, 6)
    T = chain.base @ pose_to_matrix(e[n])
    for i in range(n):
        A = np.eye(4)
        A[:3, :3] = chain.error_frames[i]
        T = T @ chain.origins[i] @ A @ pose_to_matrix(e[i]) @ A.T
        T = T @ _axis_motion(chain.axes[i], chain.joint_types[i], q[i] + chain.offsets[i])
    return T @ chain.tool @ pose_to_matrix(e[n + 1])


# ---------------------------------------------------------------------------
# finite differences
# ---------------------------------------------------------------------------


def _vee_rot(Tp, Tm, T0, h):
    dR = (Tp[..., :3, :3] - Tm[..., :3, :3]) / (2 * h) @ np.swapaxes(T0[..., :3, :3], -1, -2)
    return np.stack([dR[..., 2, 1], dR[..., 0, 2], dR[..., 1, 0]], -1)


def fd_param_jacobian(chain, q, p, h=1e-6):
    """Central differences of the tool pose; p (P, K) -> (P, M, 6, K)."""
    T0 = chain.fk(q, p)
    J = np.zeros(T0.shape[:-2] + (6, chain.n_params))
    for k in range(chain.n_params):
        pp, pm = p.copy(), p.copy()
        pp[:, k] += h
        pm[:, k] -= h
        Tp, Tm = chain.fk(q, pp), chain.fk(q, pm)
        J[..., :3, k] = (Tp[..., :3, 3] - Tm[..., :3, 3]) / (2 * h)
        J[..., 3:, k] = _vee_rot(Tp, Tm, T0, h)
    return J


def fd_joint_jacobian(chain, q, p, h=1e-6):
    T0 = chain.fk(q, p)
    J = np.zeros(T0.shape[:-2] + (6, chain.n_joints))
    for k in range(chain.n_joints):
        qp, qm = q.copy(), q.copy()
        qp[:, k] += h
        qm[:, k] -= h
        Tp, Tm = chain.fk(qp, p), chain.fk(qm, p)
        J[..., :3, k] = (Tp[..., :3, 3] - Tm[..., :3, 3]) / (2 * h)
        J[..., 3:, k] = _vee_rot(Tp, Tm, T0, h)
    return J


def assert_jacobian_close(J, Jfd, rtol=1e-6):
    """Relative error per row block (mm rows, rad rows) below ``rtol`` of the block's largest entry."""
    for rows in (slice(0, 3), slice(3, 6)):
        a, b = J[..., rows, :], Jfd[..., rows, :]
        scale = max(np.abs(b).max(), 1e-12)
        err = np.abs(a - b).max() / scale
        assert err < rtol, f"relative Jacobian error {err:.3g} in rows {rows}"


# ---------------------------------------------------------------------------
# DH / MDH front-ends equal the DH kernel
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", SERIAL)
@pytest.mark.parametrize("variant", ["nominal", "base_tool", "mdh"])
def test_catalog_robot_compiled_equals_dh_kernel(name, variant):
    robot = robots.get(name)
    if variant != "nominal":
        robot = with_base_tool(robot)
    if variant == "mdh":
        robot = robot.to_mdh()
    chain = Chain.from_serial(robot)
    rng = np.random.default_rng(7)
    lim = np.where(np.isfinite(robot.limits), robot.limits, [[0.0, 500.0]])
    q = rng.uniform(lim[:, 0], lim[:, 1], (1000, robot.n_joints))  # within limits (wrist +/-400 deg too)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnitsWarning)
        T_ref, T = robot.fk(q), chain.fk(q)
        X_ref, X = robot.position(q), chain.position(q)
    np.testing.assert_allclose(T[..., :3, 3], T_ref[..., :3, 3], atol=1e-9, rtol=0)
    np.testing.assert_allclose(T[..., :3, :3], T_ref[..., :3, :3], atol=1e-12, rtol=0)
    np.testing.assert_allclose(X, X_ref, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(T[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], (1000, 4)))


def test_from_dh_table_and_conventions():
    r = with_base_tool(robots.get("g3zi"))
    c = Chain.from_dh(r.dh, convention="dh", joint_types=r.joint_types, limits=r.limits, base=r.base, tool=r.tool)
    q = random_q(r.limits, 50, np.random.default_rng(1))
    np.testing.assert_allclose(c.fk(q), r.fk(q), atol=1e-9)
    assert c.joint_types == "RRPRRRP" and c.joint_names == tuple(f"j{i}" for i in range(1, 8))
    np.testing.assert_array_equal(c.limits, r.limits)
    m = r.to_mdh()
    cm = Chain.from_dh(m.dh, convention="mdh", joint_types=m.joint_types, base=m.base, tool=m.tool)
    np.testing.assert_allclose(cm.fk(q), r.fk(q), atol=1e-9)
    # a 4x4 tool frame is appended after the flange
    Ttool = pose_to_matrix([0, 0, 100, 0, 0.5, 0])
    ct = Chain.from_dh(r.dh, joint_types=r.joint_types, tool=Ttool)
    np.testing.assert_allclose(ct.fk(q), robots.get("g3zi").fk(q) @ Ttool, atol=1e-9)


def test_ets_front_end_equals_dh():
    """The IRB 120 written as an elementary-transform sequence gives the DH kernel's frames."""
    r = robots.get("abb_irb120")
    spec = []
    for i, (th, d, a, al) in enumerate(r.dh):
        spec += [{"type": "rz", "joint": f"q{i + 1}", "offset": th, "limits": list(r.limits[i])},
                 ("tz", d), ("tx", a), ("rx", al)]
    c = Chain.from_ets(spec, name="irb120_ets")
    q = random_q(r.limits, 200, np.random.default_rng(2))
    np.testing.assert_allclose(c.fk(q), r.fk(q), atol=1e-9)
    assert c.param_names()[:6] == ["q1_x", "q1_y", "q1_z", "q1_rx", "q1_ry", "q1_rz"]
    # compile: constants fold into one origin per joint, and into the tool after the last joint
    assert c.origins.shape == (6, 4, 4)
    np.testing.assert_allclose(c.tool[:3, 3], [0, 0, 72.0], atol=1e-12)


@pytest.mark.parametrize("make", list(JAC_CHAINS.values()), ids=list(JAC_CHAINS))
def test_fk_matches_documented_model(make):
    chain = make()
    rng = np.random.default_rng(3)
    q = chain_q(chain, 6, rng)
    e = rng.normal(0, 0.02, chain.n_params) * np.where(chain.layout.is_angle, 1.0, 50.0)
    T = chain.fk(q, e)
    ref = np.array([ref_fk(chain, qm, e) for qm in q])
    np.testing.assert_allclose(T, ref, atol=1e-9)
    np.testing.assert_allclose(chain.position(q, e), ref[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(chain.fk(q), np.array([ref_fk(chain, qm) for qm in q]), atol=1e-9)


# ---------------------------------------------------------------------------
# analytic Jacobians against central differences
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("make", list(JAC_CHAINS.values()), ids=list(JAC_CHAINS))
@pytest.mark.parametrize("at", ["nominal", "perturbed"])
def test_jacobians_match_finite_differences(make, at):
    chain = make()
    rng = np.random.default_rng(4)
    q = chain_q(chain, 8, rng)
    if at == "nominal":
        p = np.zeros((1, chain.n_params))
    else:  # two parameter sets away from zero (angles ~0.05 rad, lengths ~2 mm)
        p = rng.normal(0, 1, (2, chain.n_params)) * np.where(chain.layout.is_angle, 0.05, 2.0)
    fp = chain.forward(q, p)
    J = fp.param_jacobian()
    assert J.shape == (p.shape[0], 8, 6, chain.n_params)
    assert_jacobian_close(J, fd_param_jacobian(chain, q, p))
    Jq = fp.joint_jacobian()
    assert Jq.shape == (p.shape[0], 8, 6, chain.n_joints)
    assert_jacobian_close(Jq, fd_joint_jacobian(chain, q, p))
    # the same pass gives the frames and positions
    np.testing.assert_allclose(fp.frames, chain.fk(q, p), atol=1e-9)
    np.testing.assert_allclose(fp.position, chain.position(q, p), atol=1e-9)


def test_jacobian_rows_columns_and_shapes():
    chain = urdf_like()
    q = chain_q(chain, 5, np.random.default_rng(5))
    J = chain.param_jacobian(q)
    assert J.shape == (5, 6, chain.n_params)
    np.testing.assert_array_equal(chain.param_jacobian(q, rows="position"), J[:, :3])
    cols = ["elbow_rx", "tool_y", "pan_x", "base_rz", "lift_z"]
    sub = chain.param_jacobian(q, columns=cols)
    np.testing.assert_allclose(sub, J[..., chain.layout.indices(cols)], atol=1e-12)
    np.testing.assert_allclose(chain.param_jacobian(q, columns="wrist2"), J[..., chain.layout.slice("wrist2")], atol=1e-12)
    assert chain.joint_jacobian(q).shape == (5, 6, 6)
    assert chain.joint_jacobian(q, rows="position").shape == (5, 3, 6)
    assert chain.param_jacobian(q[0]).shape == (6, chain.n_params)
    assert chain.joint_jacobian(q[0], np.zeros((3, chain.n_params))).shape == (3, 6, 6)
    fp = chain.forward(q)
    assert fp.param_jacobian_t().shape == (1, chain.n_params, 6, 5)
    np.testing.assert_allclose(fp.param_jacobian_t()[0].transpose(2, 1, 0), J, atol=0)
    # the tool's rotation errors do not move the tool point
    np.testing.assert_array_equal(J[:, :3, chain.layout.indices(["tool_rx", "tool_ry", "tool_rz"])], 0.0)


def test_joint_jacobian_revolute_and_prismatic_columns():
    chain = prismatic_chain()
    q = chain_q(chain, 4, np.random.default_rng(6))
    Jq = chain.joint_jacobian(q)
    for i, kind in enumerate(chain.joint_types):
        if kind == "P":  # pure translation: unit linear part, no rotation
            np.testing.assert_allclose(np.linalg.norm(Jq[:, :3, i], axis=1), 1.0, atol=1e-12)
            np.testing.assert_array_equal(Jq[:, 3:, i], 0.0)
        else:
            np.testing.assert_allclose(np.linalg.norm(Jq[:, 3:, i], axis=1), 1.0, atol=1e-12)


# ---------------------------------------------------------------------------
# batching
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("make", [urdf_like, prismatic_chain], ids=["urdf_like", "prismatic"])
def test_batch_over_parameter_sets_equals_loop(make):
    chain = make()
    rng = np.random.default_rng(8)
    q = chain_q(chain, 9, rng)
    p = rng.normal(0, 1, (4, chain.n_params)) * np.where(chain.layout.is_angle, 0.01, 1.0)
    T, X = chain.fk(q, p), chain.position(q, p)
    J, Jq = chain.param_jacobian(q, p), chain.joint_jacobian(q, p)
    assert T.shape == (4, 9, 4, 4) and X.shape == (4, 9, 3)
    for k in range(4):
        np.testing.assert_allclose(T[k], chain.fk(q, p[k]), atol=1e-10)
        np.testing.assert_allclose(X[k], chain.position(q, p[k]), atol=1e-10)
        np.testing.assert_allclose(J[k], chain.param_jacobian(q, p[k]), atol=1e-10)
        np.testing.assert_allclose(Jq[k], chain.joint_jacobian(q, p[k]), atol=1e-10)
        for m in (0, 5):  # and one configuration at a time
            np.testing.assert_allclose(chain.fk(q[m], p[k]), T[k, m], atol=1e-10)
    np.testing.assert_allclose(chain.fk(q, np.zeros(chain.n_params)), chain.fk(q), atol=0)
    assert chain.position(q[0]).shape == (3,) and chain.fk(q[0]).shape == (4, 4)
    assert chain.position(q[0], p).shape == (4, 3)


# ---------------------------------------------------------------------------
# error model: semantics, minimal set, conditioning, folding
# ---------------------------------------------------------------------------


def test_axis_errors_are_offset_and_slide_along_the_axis():
    chain = urdf_like()
    q = chain_q(chain, 6, np.random.default_rng(9))
    lay = chain.layout
    # rz of a revolute joint's error frame is a joint-offset error
    e = lay.vector({"wrist2_rz": 0.03})
    q2 = q.copy()
    q2[:, 4] += 0.03
    np.testing.assert_allclose(chain.fk(q, e), chain.fk(q2), atol=1e-9)
    # z of a prismatic joint's error frame is an offset error along its (oblique) axis
    pc = prismatic_chain()
    qp = chain_q(pc, 6, np.random.default_rng(9))
    qp2 = qp.copy()
    qp2[:, 4] += 1.5
    np.testing.assert_allclose(pc.fk(qp, pc.layout.vector({"feed_z": 1.5})), pc.fk(qp2), atol=1e-9)
    # error frames are rotations with z = joint axis
    A = chain.error_frames
    np.testing.assert_allclose(A[:, :, 2], chain.axes, atol=1e-15)
    np.testing.assert_allclose(A @ np.swapaxes(A, 1, 2), np.broadcast_to(np.eye(3), A.shape), atol=1e-15)


def _stacked(chain, q, measure, columns=None):
    J = chain.param_jacobian(q, rows=measure, columns=columns)
    return J.reshape(-1, J.shape[-1])


@pytest.mark.parametrize("make", [urdf_like, prismatic_chain, seven_joint,
                                  lambda: Chain.from_serial(robots.get("abb_irb120").replace(tool=[30.0, -20, 50])),
                                  lambda: Chain.from_serial(robots.get("ur10").replace(tool=[30.0, -20, 50])),
                                  lambda: catalog_chain("g3zi").replace(tool=pose_to_matrix([40, -20, 60, 0, 0, 0]))],
                         ids=["urdf_like", "prismatic", "seven", "irb120", "ur10", "g3zi"])
@pytest.mark.parametrize("measure", ["position", "pose"])
def test_minimal_set_is_complete_and_independent(make, measure):
    """rank(minimal columns) = their number = rank(all 6n + 12 columns) = 4R + 2P + (3 | 6)."""
    chain = make()
    q = chain_q(chain, 120, np.random.default_rng(10))
    names = chain.minimal_params(measure)
    n_r = int(chain.revolute.sum())
    n_p = chain.n_joints - n_r
    assert len(names) == 4 * n_r + 2 * n_p + (3 if measure == "position" else 6)
    Jmin = _stacked(chain, q, measure, names)
    Jall = _stacked(chain, q, measure)
    Jmin = Jmin / np.linalg.norm(Jmin, axis=0)
    Jall = Jall / np.maximum(np.linalg.norm(Jall, axis=0), 1e-300)
    assert np.linalg.matrix_rank(Jmin, tol=1e-8) == len(names)
    assert np.linalg.matrix_rank(Jall, tol=1e-8) == len(names)


def _scaled_cond(J):
    s = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    return s[0] / s[-1]


def _greedy_rank_reduce(J, tol=1e-6):
    """Priority-ordered rank test (as the calibrator's): keep columns that add a direction."""
    Js = J / np.where(np.linalg.norm(J, axis=0) > 0, np.linalg.norm(J, axis=0), 1.0)
    basis = np.zeros((J.shape[0], 0))
    kept = []
    for k in range(J.shape[1]):
        r = Js[:, k] - basis @ (basis.T @ Js[:, k])
        r -= basis @ (basis.T @ r)
        if np.linalg.norm(r) > tol:
            kept.append(k)
            basis = np.column_stack([basis, r / np.linalg.norm(r)])
    return kept


@pytest.mark.parametrize("name", ["abb_irb120", "ur10"])
def test_nearly_parallel_axes_stay_well_conditioned(name):
    """Tilting axis 3 by 0.01 rad off parallel to axis 2: DH gets ill-conditioned, the chain does not."""
    base = robots.get(name).replace(tool=[30.0, -20.0, 50.0])
    q = random_q(base.limits, 200, np.random.default_rng(11))
    conds = []
    for tilt in (0.0, 1e-4, 1e-2):
        dh = base.dh.copy()
        dh[1, 3] += tilt
        robot = base.replace(dh=dh)
        chain = Chain.from_serial(robot)
        Jc = _stacked(chain, q, "position", chain.minimal_params("position"))
        assert np.linalg.matrix_rank(Jc / np.linalg.norm(Jc, axis=0), tol=1e-8) == 27
        conds.append(_scaled_cond(Jc))
        if tilt == 1e-2:
            Jd = robot.param_jacobian(q).reshape(-1, robot.n_params)
            kept = _greedy_rank_reduce(Jd)
            cond_dh = _scaled_cond(Jd[:, kept])
            assert cond_dh > 100 * conds[-1], (cond_dh, conds[-1])
    assert max(conds) < 100
    assert max(conds) / min(conds) < 1.05  # continuous: the geometry change barely moves it


def test_with_errors_folds_the_errors_into_the_nominal():
    for chain in (urdf_like(), prismatic_chain()):
        rng = np.random.default_rng(12)
        q = chain_q(chain, 10, rng)
        e = rng.normal(0, 1, chain.n_params) * np.where(chain.layout.is_angle, 0.02, 3.0)
        c2 = chain.with_errors(e)
        np.testing.assert_allclose(c2.fk(q), chain.fk(q, e), atol=1e-9)
        np.testing.assert_allclose(c2.error_frames, chain.error_frames, atol=1e-12)
    with pytest.raises(ShapeError):
        chain.with_errors(np.zeros((2, chain.n_params)))


# ---------------------------------------------------------------------------
# serialisation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("make", [urdf_like, prismatic_chain, lambda: catalog_chain("g3zi")],
                         ids=["urdf_like", "prismatic", "g3zi"])
def test_to_dict_round_trip_through_json(make):
    chain = make()
    d = json.loads(json.dumps(chain.to_dict()))
    c2 = Chain.from_dict(d)
    q = chain_q(chain, 20, np.random.default_rng(13))
    e = np.random.default_rng(14).normal(0, 0.01, chain.n_params)
    np.testing.assert_allclose(c2.fk(q, e), chain.fk(q, e), atol=1e-12)
    assert c2.param_names() == chain.param_names()
    assert c2.joint_types == chain.joint_types and c2.name == chain.name
    np.testing.assert_array_equal(c2.limits, chain.limits)
    with pytest.raises(ModelFileError, match="version"):
        Chain.from_dict({**d, "version": 99})
    with pytest.raises(DataError, match="elements"):
        Chain.from_dict({"name": "x"})


# ---------------------------------------------------------------------------
# validation and messages
# ---------------------------------------------------------------------------


def test_bad_q_and_params_raise_clear_errors():
    chain = urdf_like()
    with pytest.raises(ShapeError, match=r"\(M, 6\).*one column per joint"):
        chain.fk(np.zeros((4, 5)))
    with pytest.raises(ShapeError, match="q must have shape"):
        chain.position(np.zeros((2, 3, 6)))
    with pytest.raises(ShapeError, match="at least one row"):
        chain.position(np.zeros((0, 6)))
    q = np.zeros((5, 6))
    q[3, 2] = np.nan
    with pytest.raises(DataError, match=r"q has 1 NaN.*row\(s\) 3"):
        chain.param_jacobian(q)
    with pytest.raises(ShapeError, match=rf"\({chain.n_params},\) or \(P, {chain.n_params}\)"):
        chain.position(np.zeros((2, 6)), np.zeros(10))
    with pytest.raises(DataError, match="NaN"):
        chain.position(np.zeros((2, 6)), np.full(chain.n_params, np.nan))
    with pytest.raises(DataError, match="rows must be"):
        chain.param_jacobian(np.zeros((2, 6)), rows="xyz")
    with pytest.raises(UnknownNameError, match="elbow_rx"):
        chain.param_jacobian(np.zeros((2, 6)), columns=["elbow_rxx"])
    with pytest.warns(UnitsWarning, match="degrees"):
        chain.position(np.full((2, 6), 90.0))


def test_bad_elements_raise_clear_errors():
    with pytest.raises(DataError, match="unknown element type 'rw'"):
        Chain.from_ets([("rz", "j1"), ("rw", 1.0)])
    with pytest.raises(DataError, match="known types: " + ", ".join(ETS_TYPES)):
        Chain.from_ets([{"type": "screw", "value": 1.0}])
    with pytest.raises(DataError, match="no joint"):
        Chain.from_ets([("tz", 100.0), ("rx", 0.3)])
    with pytest.raises(DataError, match="zero length"):
        Chain.from_ets([{"type": "revolute", "axis": [0, 0, 0]}])
    with pytest.raises(DataError, match="unknown key"):
        Chain.from_ets([{"type": "tz", "value": 1.0, "vlaue": 2.0}, ("rz", "j1")])
    with pytest.raises(DataError, match="needs a 'value'"):
        Chain.from_ets([{"type": "tz"}, ("rz", "j1")])
    with pytest.raises(DataError, match="must be a number"):
        Chain.from_ets([("tz", [1, 2]), ("rz", "j1")])
    with pytest.raises(DataError, match="not both"):
        Chain.from_ets([{"type": "rz", "value": 1.0, "joint": "j1"}])
    with pytest.raises(DataError, match="unique"):
        Chain.from_ets([("rz", "a"), ("rz", "a")])
    with pytest.raises(DataError, match="reserved"):
        Chain.from_ets([("rz", "tool")])
    with pytest.raises(DataError, match="low > high"):
        Chain.from_ets([{"type": "rz", "joint": "j1", "limits": [1.0, -1.0]}])
    with pytest.raises(DataError, match="not a rigid transform"):
        Chain.from_ets([{"type": "transform", "matrix": np.eye(4) * 2}, ("rz", "j1")])
    with pytest.raises(DataError, match="list of elements"):
        Chain.from_ets("rz j1")
    with pytest.raises(DataError, match="kind must be"):
        Joint("j1", "Q")


def test_elements_and_joint_objects():
    c = Chain.from_elements([np.eye(4), Joint("a", "R", (0, 2, 0)), pose_to_matrix([10, 0, 0, 0, 0, 0]),
                             Joint("b", "prismatic", (1, 0, 0), offset=5.0)], name="el")
    assert c.joint_types == "RP" and c.joint_names == ("a", "b")
    np.testing.assert_allclose(c.axes[0], [0, 1, 0])
    np.testing.assert_allclose(c.limits, [[-np.pi, np.pi], [-np.inf, np.inf]])
    np.testing.assert_allclose(c.position(np.array([0.0, 1.0])), [16.0, 0, 0], atol=1e-12)
    assert c.within_limits(np.array([[0.0, 1.0], [4.0, 0.0]])).tolist() == [True, False]
    assert c.n_params == 6 * 2 + 12 and len(c.minimal_params("pose")) == 4 + 2 + 6
    d = json.loads(json.dumps(c.to_dict()))  # unbounded limits travel as null
    assert d["elements"][-1]["limits"] == [None, None]
    np.testing.assert_array_equal(Chain.from_dict(d).limits, c.limits)


# ---------------------------------------------------------------------------
# the parameter layout
# ---------------------------------------------------------------------------


def test_chain_layout_groups_units_and_bounds():
    chain = urdf_like()
    lay = chain.layout
    n = chain.n_joints
    assert lay.size == 6 * n + 12 == chain.n_params and len(lay) == lay.size
    assert lay.group_names == chain.joint_names + ("base", "tool")
    assert lay.slice("elbow") == slice(12, 18) and lay.slice("base") == slice(6 * n, 6 * n + 6)
    assert lay.index("tool_rz") == lay.size - 1 and "lift_ry" in lay
    np.testing.assert_array_equal(lay.is_angle, np.tile([False] * 3 + [True] * 3, n + 2))
    assert lay.units[:6] == ("mm",) * 3 + ("rad",) * 3 and lay.kinds[3] == "angle"
    lo, hi = lay.bounds()
    np.testing.assert_allclose(hi[lay.index("pan_x")], DEFAULT_HALF_WIDTHS["joint_length_mm"])
    np.testing.assert_allclose(hi[lay.index("pan_rx")], np.deg2rad(DEFAULT_HALF_WIDTHS["joint_angle_deg"]))
    np.testing.assert_allclose(hi[lay.index("base_z")], DEFAULT_HALF_WIDTHS["base_length_mm"])
    np.testing.assert_array_equal(lo, -hi)
    with pytest.raises(UnknownNameError, match="did you mean 'elbow_rx'"):
        lay.index("elbow_rxx")
    v = lay.vector({"elbow_rx": 0.1, "tool_z": 3.0})
    assert lay.as_dict(v)["elbow_rx"] == 0.1 and v.sum() == pytest.approx(3.1)
    assert list(lay.indices(["tool", "pan_x"])) == list(range(lay.size - 6, lay.size)) + [0]
    sub = lay.select(chain.minimal_params())
    assert sub.size == 27 and sub.names[0] == "pan_x"
    assert ParamLayout.from_dict(json.loads(json.dumps(lay.to_dict()))) == lay
    assert lay.with_half_widths({"tool": 5.0}).half_widths[-1] == 5.0


def test_layout_validation_and_concat():
    a = ParamLayout.from_entries([("x", "g", "mm", 1.0), ("y", "g", "rad", 0.1)])
    b = ParamLayout.from_entries([("pd_1", "session", "mm", 20.0)])
    c = a + b
    assert c.names == ("x", "y", "pd_1") and c.slice("session") == slice(2, 3)
    with pytest.raises(DataError, match="unique"):
        a + a
    with pytest.raises(DataError, match="split"):
        ParamLayout.from_entries([("x", "g", "mm", 1.0), ("y", "h", "mm", 1.0), ("z", "g", "mm", 1.0)])
    with pytest.raises(ShapeError):
        ParamLayout(("x",), ("g", "h"), ("mm",), [1.0])
    with pytest.raises(DataError, match="non-negative"):
        ParamLayout.from_entries([("x", "g", "mm", -1.0)])
    with pytest.raises(ShapeError, match=r"\(2,\) or \(P, 2\)"):
        a.check_vector(np.zeros(3))


def test_serial_layout_matches_serial_robot_vector():
    r = robots.get("g3zi")
    lay = serial_layout(r)
    assert list(lay.names) == r.param_names() and lay.size == r.n_params == 4 * 7 + 9
    assert lay.slice("joint3") == slice(8, 12) and lay.slice("base") == slice(28, 34)
    assert lay.slice("tool") == slice(34, 37)
    assert lay.is_angle[lay.indices(["theta1", "alpha7", "base_rx"])].all()
    assert not lay.is_angle[lay.indices(["d1", "a7", "base_x", "tool_z"])].any()


# ---------------------------------------------------------------------------
# link inertials (mass kg, centre of mass mm in the frame moved by joint i)
# ---------------------------------------------------------------------------


def _inertials(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.5, 10.0, n), rng.normal(0.0, 80.0, (n, 3))])


def _serial_variants():
    out = {}
    for name in SERIAL:
        r = robots.get(name)
        out[name] = r
        if abs(r.dh[-1, 3]) < 1e-15:
            out[name + "_mdh"] = r.to_mdh()
    return out


@pytest.mark.parametrize("name", list(_serial_variants()))
def test_from_serial_moves_dh_centres_into_link_frames_with_equal_gravity_torques(name):
    from robocal.calibrate.physics import gravity_torques
    from robocal.kinematics.chain_robot import as_chain_robot

    r = _serial_variants()[name]
    r = r.replace(inertials=_inertials(r.n_joints, 5), tool=[10.0, -20.0, 30.0])
    cr = as_chain_robot(r)
    chain = Chain.from_serial(r)
    np.testing.assert_array_equal(cr.inertials, chain.inertials)
    np.testing.assert_array_equal(chain.inertials[:, 0], r.inertials[:, 0])  # masses unchanged
    q = chain_q(chain, 200, np.random.default_rng(6))
    t_serial = gravity_torques(r, q, r.inertials, 3.0, [5.0, 0.0, 20.0])
    t_chain = gravity_torques(cr, q, cr.inertials, 3.0, [5.0, 0.0, 20.0])
    assert np.abs(t_serial).max() > 10.0
    np.testing.assert_allclose(t_chain, t_serial, rtol=0, atol=1e-9)
    # DH-frame centres read as chain link-frame centres would be wrong: the conversion is doing work
    assert np.abs(gravity_torques(cr, q, r.inertials, 3.0, [5.0, 0.0, 20.0]) - t_serial).max() > 0.1
    np.testing.assert_array_equal(cr.chain.fk(q), Chain.from_serial(r.replace(inertials=None)).fk(q))


def _is_joint(item):
    if isinstance(item, tuple):
        return isinstance(item[1], str)
    return isinstance(item, dict) and ("joint" in item or item.get("type") in ("revolute", "prismatic"))


def test_chain_centres_are_in_the_frame_right_after_each_joint_element():
    """Gravity torques on a chain with inertials equal minus the gradient of the potential of centres placed by
    independent prefix chains (the spec cut right after joint k, the centre as its tool point)."""
    from robocal.calibrate.physics import gravity_torques
    from robocal.kinematics.chain_robot import ChainRobot

    spec = [
        ("rz", "j1"), ("tz", 300.0),
        {"type": "prismatic", "axis": [1, 0, 0], "joint": "slide", "offset": 50.0, "limits": [0, 500]},
        ("ry", 0.3), ("rx", "j3", {"offset": -0.2}), ("tx", 100.0), ("ry", "j4"),
        {"type": "revolute", "axis": [0, 0.6, 0.8], "joint": "tilt", "offset": 0.3}, ("tx", 40.0), ("rz", "j6"),
    ]
    ine = _inertials(6, 7)
    chain = Chain.from_ets(spec, name="inert", tool=[10.0, 30.0, 80.0], inertials=ine)
    np.testing.assert_array_equal(chain.inertials, ine)
    cut = [k for k, it in enumerate(spec) if _is_joint(it)]
    q = chain_q(chain, 30, np.random.default_rng(8))

    def potential(qq):
        V = np.zeros(len(qq))
        for j, k in enumerate(cut):
            x = Chain.from_ets(spec[:k + 1], tool=ine[j, 1:]).position(qq[:, :j + 1])
            V += ine[j, 0] * 9.80665 * x[:, 2] * 1e-3
        return V

    h = 1e-6
    fd = np.column_stack([(potential(q - h * e) - potential(q + h * e)) / (2 * h) for e in np.eye(6)])
    tau = gravity_torques(ChainRobot(chain), q, chain.inertials)
    assert np.abs(tau).max() > 5.0
    np.testing.assert_allclose(tau, fd, atol=1e-6 * np.abs(tau).max())


def test_chain_inertials_survive_errors_replace_dict_and_chain_robot():
    from robocal.kinematics.chain_robot import ChainRobot, as_chain_robot

    chain = Chain.from_serial(robots.get("heavy6").replace(inertials=_inertials(6, 9)))
    e = np.random.default_rng(10).normal(0, 0.01, chain.n_params)
    cr = ChainRobot(chain, e)
    d = json.loads(json.dumps(chain.to_dict()))
    for other in (chain.with_errors(e), chain.replace(base=np.eye(4)), Chain.from_dict(d), cr.calibrated_chain(),
                  cr.from_param_vector(e * 2).chain, cr.replace(base=pose_to_matrix([1, 2, 3, 0, 0, 0.1])).chain,
                  ChainRobot.from_dict(json.loads(json.dumps(cr.to_dict()))).chain):
        np.testing.assert_array_equal(other.inertials, chain.inertials)
    assert as_chain_robot(chain).inertials is chain.inertials
    old = {k: v for k, v in d.items() if k != "inertials"}  # written before inertials existed
    assert Chain.from_dict(old).inertials is None
    assert "inertials" not in Chain.from_serial(robots.get("ur10").replace(inertials=None)).to_dict()
    assert ChainRobot(Chain.from_serial(robots.get("ur10").replace(inertials=None))).inertials is None
    sub = chain.replace(origins=chain.origins[:4], axes=chain.axes[:4], joint_types="RRRR", offsets=chain.offsets[:4],
                        limits=chain.limits[:4], joint_names=chain.joint_names[:4])
    np.testing.assert_array_equal(sub.inertials, chain.inertials[:4])


def test_from_dh_takes_dh_frame_inertials():
    r = robots.get("abb_irb120").replace(inertials=_inertials(6, 11))
    c = Chain.from_dh(r.dh, limits=r.limits, inertials=r.inertials, name="x")
    np.testing.assert_allclose(c.inertials, Chain.from_serial(r).inertials, atol=1e-12)


@pytest.mark.parametrize("bad, err, match", [
    (np.ones((6, 3)), ShapeError, r"shape \(6, 4\)"),
    ([[1.0, 0, 0, 0]] * 3 + [[-0.1, 0, 0, 0]] + [[1.0, 0, 0, 0]] * 2, DataError, r"negative mass.*\[4\]"),
    ([[1.0, 0, np.nan, 0]] + [[1.0, 0, 0, 0]] * 5, DataError, r"NaN or infinite.*\[1\]"),
])
def test_bad_chain_inertials_are_refused_naming_the_chain(bad, err, match):
    with pytest.raises(err, match=match) as info:
        Chain.from_serial(robots.get("abb_irb120")).replace(inertials=bad)
    assert "abb_irb120" in str(info.value)
    with pytest.raises(err, match=match):
        Chain.from_ets([("rz", f"j{i}") for i in range(6)], name="six", inertials=bad)


def test_transfer_inertials_between_models_of_one_arm():
    from robocal.calibrate.export import fit_dh
    from robocal.calibrate.physics import gravity_torques
    from robocal.kinematics import transfer_inertials
    from robocal.kinematics.chain_robot import ChainRobot

    r = robots.get("g3zi").replace(inertials=_inertials(7, 12))
    chain = Chain.from_serial(r)
    # the generic transfer (frames compared at q = 0) agrees with from_serial's closed form
    np.testing.assert_allclose(transfer_inertials(r.inertials, r, chain), chain.inertials, atol=1e-9)
    # a calibrated chain re-fitted as a DH table: the same physics once the centres are moved (gravity is along -z
    # of each robot's own base frame, and the fitted table's base frame is turned: rotate g into it)
    cal = chain.with_errors(np.random.default_rng(13).normal(0, 0.002, chain.n_params))
    for conv in ("dh", "mdh"):
        d = fit_dh(cal, convention=conv, position_only=True)
        ti = transfer_inertials(cal.inertials, cal, d)
        g = np.linalg.solve(cal.base, d.base)[:3, :3].T @ np.array([0.0, 0.0, -9.80665])
        q = chain_q(cal, 60, np.random.default_rng(14))
        ref = gravity_torques(ChainRobot(cal), q, cal.inertials, 2.0)
        np.testing.assert_allclose(gravity_torques(d, q, ti, 2.0, gravity=g), ref, rtol=0, atol=1e-8)
    with pytest.raises(DataError, match="not models of the same arm"):
        transfer_inertials(r.inertials, r, robots.get("g3zi").replace(dh=robots.get("g3zi").dh + 0.05))
