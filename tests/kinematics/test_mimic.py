"""Mimic joints on the compiled chain: a telescopic column and a revolute mimic, from a URDF and from ETS.

The reference is the same robot with the mimic tags removed (every joint
independent), fed the mimic joints' values by hand: ``q_mimic = m q_leader + o``.
"""

from __future__ import annotations

import numpy as np
import pytest

from robocal.errors import DataError, ShapeError
from robocal.kinematics import Chain
from robocal.kinematics.chain_robot import ChainRobot
from robocal.kinematics.inertial_frames import link_frames
from robocal.kinematics.robotfile import load_robot_file, save_robot_file
from test_chain import assert_jacobian_close, fd_joint_jacobian  # noqa: E402 (same folder)

pytest.importorskip("yourdfpy")

from robocal.kinematics.urdf import load_urdf  # noqa: E402

#: (mimic joint, leader, multiplier, offset in URDF units)
MIMICS = {"lift2": ("lift1", 1.0, 0.0), "elbow": ("shoulder", -0.5, 0.1)}


def column_urdf(mimic: bool = True, mimics=None) -> str:
    """A telescopic column (the middle stage mimics the lower one) with an arm whose elbow mimics its shoulder.

    Lengths in metres. ``mimic=False``: the same robot with every joint independent.
    """
    mimics = MIMICS if mimics is None else mimics

    def tag(name):
        if not mimic or name not in mimics:
            return ""
        lead, m, o = mimics[name]
        return f'<mimic joint="{lead}" multiplier="{m!r}" offset="{o!r}"/>'

    def joint(name, kind, parent, child, xyz, rpy, axis, lo, hi):
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
                f'<limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/>{tag(name)}</joint>\n')

    links = "".join(f'<link name="{k}"/>' for k in ("base", "stage1", "stage2", "turret", "upper", "fore", "hand",
                                                    "tool0"))
    return (
        '<?xml version="1.0"?>\n<robot name="column">\n' + links + "\n"
        + joint("lift1", "prismatic", "base", "stage1", "0 0 0.2", "0 0 0", "0 0 1", 0, 0.5)
        + joint("lift2", "prismatic", "stage1", "stage2", "0.01 0.005 0.3", "0.02 -0.01 0", "0 0 1", 0, 0.5)
        + joint("yaw", "revolute", "stage2", "turret", "0 0 0.1", "0 0 0.3", "0 0 1", -2.5, 2.5)
        + joint("shoulder", "revolute", "turret", "upper", "0.05 0 0.05", "0.1 0 0", "0 1 0", -1.5, 1.5)
        + joint("elbow", "revolute", "upper", "fore", "0.4 0 0", "0 0.2 0", "0 1 0", -2, 2)
        + joint("wrist", "revolute", "fore", "hand", "0.3 0.02 0", "0 0 0", "1 0 0", -3, 3)
        + '<joint name="flange" type="fixed"><parent link="hand"/><child link="tool0"/>'
          '<origin xyz="0.1 0.03 0.05" rpy="0 0.4 0"/></joint>\n</robot>\n'
    )


def demimic(q):
    """Joint values of the all-independent robot (lift1, lift2, yaw, shoulder, elbow, wrist) from (lift1, yaw,
    shoulder, wrist): lift2 = lift1, elbow = -0.5 shoulder + 0.1."""
    q = np.atleast_2d(q)
    return np.column_stack([q[:, 0], q[:, 0], q[:, 1], q[:, 2], -0.5 * q[:, 2] + 0.1, q[:, 3]])


@pytest.fixture(scope="module")
def column():
    return load_urdf(column_urdf())


@pytest.fixture(scope="module")
def free():
    return load_urdf(column_urdf(mimic=False))


def sample(chain, m, seed):
    lim = chain.limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (m, chain.n_joints))


def test_mimic_joints_are_frames_but_not_columns_of_q(column):
    assert column.n_joints == 4 and column.n_frames == 6
    assert column.joint_names == ("lift1", "lift2", "yaw", "shoulder", "elbow", "wrist")
    assert column.active_joint_names == ("lift1", "yaw", "shoulder", "wrist")
    assert column.joint_types == "PPRRRR"
    np.testing.assert_array_equal(column.revolute, [False, True, True, True])
    assert column.limits.shape == (4, 2)
    np.testing.assert_allclose(column.limits[0], [0.0, 500.0])  # mm
    assert column.mimic[1] == ("lift1", 1.0, 0.0) and column.mimic[4] == ("shoulder", -0.5, 0.1)
    np.testing.assert_array_equal(column.is_mimic, [False, True, False, False, True, False])
    # calibration parameters: six per joint frame, mimic frames included
    assert column.n_params == 6 * 6 + 12
    assert "lift2_x" in column.param_names() and "elbow_rz" in column.param_names()
    # a mimic joint's range follows its leader's
    np.testing.assert_allclose(column.frame_limits[4], sorted([-0.5 * 1.5 + 0.1, 0.5 * 1.5 + 0.1]))
    with pytest.raises(ShapeError, match=r"\(M, 4\)"):
        column.fk(np.zeros(6))


@pytest.mark.parametrize("at", ["nominal", "perturbed"])
def test_fk_equals_the_hand_demimicked_robot(column, free, at):
    q = sample(column, 200, 1)
    p = None if at == "nominal" else np.random.default_rng(2).normal(0, 1, column.n_params) * np.where(
        column.layout.is_angle, 0.01, 1.0)
    np.testing.assert_allclose(column.fk(q, p), free.fk(demimic(q), p), atol=1e-9, rtol=0)
    np.testing.assert_allclose(column.position(q, p), free.position(demimic(q), p), atol=1e-9, rtol=0)
    np.testing.assert_allclose(column.frame_values(q), demimic(q), atol=1e-15)
    # the parameter Jacobian is w.r.t. the geometry: the same as the free robot's at the demimicked joints
    np.testing.assert_allclose(column.param_jacobian(q[:20], p), free.param_jacobian(demimic(q[:20]), p),
                               atol=1e-9)
    # link frames (the inertials' frames) too
    np.testing.assert_allclose(link_frames(column, q[:20]), link_frames(free, demimic(q[:20])), atol=1e-9)


@pytest.mark.parametrize("at", ["nominal", "perturbed"])
def test_joint_jacobian_chain_rules_through_the_multiplier(column, free, at):
    q = sample(column, 10, 3)
    rng = np.random.default_rng(4)
    p = np.zeros((1, column.n_params)) if at == "nominal" else rng.normal(0, 1, (2, column.n_params)) * np.where(
        column.layout.is_angle, 0.05, 2.0)
    J = column.forward(q, p).joint_jacobian()
    assert J.shape == (p.shape[0], 10, 6, 4)
    assert_jacobian_close(J, fd_joint_jacobian(column, q, p))
    # the leader's column is its own plus multiplier times its mimic's
    Jf = free.forward(demimic(q), p).joint_jacobian()
    np.testing.assert_allclose(J[..., 0], Jf[..., 0] + Jf[..., 1], atol=1e-9)
    np.testing.assert_allclose(J[..., 2], Jf[..., 3] - 0.5 * Jf[..., 4], atol=1e-9)
    np.testing.assert_allclose(ChainRobot(column, p[-1]).joint_jacobian(q, rows="pose"), J[-1], atol=1e-12)


def test_mimic_of_a_mimic_composes_and_units_convert():
    """A prismatic joint mimicking a revolute one: the multiplier becomes mm per rad, the offset mm."""
    mim = {"lift2": ("yaw", 0.02, 0.01), "elbow": ("lift2", 3.0, 0.0)}  # m per rad, m; rad per m
    c = load_urdf(column_urdf(mimics=mim))
    free = load_urdf(column_urdf(mimic=False))
    assert c.active_joint_names == ("lift1", "yaw", "shoulder", "wrist")
    assert c.mimic[1] == ("yaw", 20.0, 10.0)  # mm per rad, mm
    q = sample(c, 50, 5)
    lift2 = 20.0 * q[:, 1] + 10.0
    qd = np.column_stack([q[:, 0], lift2, q[:, 1], q[:, 2], 0.003 * lift2, q[:, 3]])
    np.testing.assert_allclose(c.fk(q), free.fk(qd), atol=1e-9, rtol=0)
    p0 = np.zeros((1, c.n_params))
    assert_jacobian_close(c.forward(q[:5], p0).joint_jacobian(), fd_joint_jacobian(c, q[:5], p0))


def test_from_ets_dict_and_robot_file_round_trip(column, tmp_path):
    q = sample(column, 30, 6)
    p = np.random.default_rng(7).normal(0, 0.01, column.n_params)
    for back in (Chain.from_dict(column.to_dict()), Chain.from_ets(column.to_ets(), tool=column.tool)):
        assert back.mimic == column.mimic and back.n_joints == 4
        np.testing.assert_allclose(back.fk(q, p), column.fk(q, p), atol=1e-9)
    # an ETS robot file in degrees and metres keeps the mimic joints (units converted)
    path = save_robot_file(column, tmp_path / "column.yaml", angle_unit="deg", length_unit="m")
    text = path.read_text()
    assert "mimic: {joint: lift1, multiplier: 1.0, offset: 0.0}" in text
    assert "mimic: {joint: shoulder, multiplier: -0.5" in text
    back = load_robot_file(path)
    assert [m[0] if m else None for m in back.mimic] == [m[0] if m else None for m in column.mimic]
    np.testing.assert_allclose([m[1:] for m in back.mimic if m], [m[1:] for m in column.mimic if m], atol=1e-12)
    np.testing.assert_allclose(back.fk(q, p), column.fk(q, p), atol=1e-9)
    # with_errors keeps them
    np.testing.assert_allclose(column.with_errors(p).fk(q), column.fk(q, p), atol=1e-9)


def test_ets_mimic_spellings_and_refusals():
    base = [("tz", 100.0), ("tz", "a"), ("tx", 50.0), {"type": "rz", "joint": "b", "mimic": "a"}, ("tx", 30.0)]
    with pytest.raises(DataError, match="mimics 'zz', which is not a joint"):
        Chain.from_ets(base + [{"type": "rz", "joint": "c", "mimic": {"joint": "zz"}}])
    c = Chain.from_ets(base + [("rz", "c", {"mimic": ("b", 2.0, 0.5)})])
    assert c.n_joints == 1 and c.mimic[1] == ("a", 1.0, 0.0) and c.mimic[2] == ("b", 2.0, 0.5)
    A, b = c.joint_map
    np.testing.assert_allclose(A[:, 0], [1.0, 1.0, 2.0])  # c = 2 (a) + 0.5
    np.testing.assert_allclose(b, [0.0, 0.0, 0.5])
    with pytest.raises(DataError, match="mimics itself"):
        Chain.from_ets([("rz", "a", {"mimic": "a"})])
    with pytest.raises(DataError, match="loop"):
        Chain.from_ets([("rz", "x"), ("rz", "a", {"mimic": "b"}), ("rz", "b", {"mimic": "a"})])
    with pytest.raises(DataError, match="at least one must be independent"):
        Chain.from_ets([("rz", "a", {"mimic": "b"}), ("rz", "b", {"mimic": ("a", 1.0)})])
    with pytest.raises(DataError, match="multiplier must be finite"):
        Chain.from_ets([("rz", "a"), ("rz", "b", {"mimic": ("a", float("nan"))})])
    with pytest.raises(DataError, match="'mimic' applies to joints only"):
        Chain.from_ets([("rz", "a"), {"type": "tz", "value": 3.0, "mimic": "a"}])


def test_mimic_of_a_joint_off_the_path_is_refused_naming_it():
    text = column_urdf(mimics={"lift2": ("gripper", 1.0, 0.0)}).replace(
        "</robot>", '<link name="finger"/><joint name="gripper" type="prismatic"><parent link="hand"/>'
        '<child link="finger"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>'
        "</joint></robot>")
    with pytest.raises(DataError) as exc:
        load_urdf(text, tip_link="tool0")
    msg = str(exc.value)
    assert "'lift2'" in msg and "'gripper'" in msg and "not a moving joint on the chain" in msg
    with pytest.raises(DataError, match="not a joint of this URDF"):
        load_urdf(column_urdf(mimics={"lift2": ("nope", 1.0, 0.0)}))
