"""Joint coupling: robots take controller joints, the kinematics kinematic joints ``q_kin = q_ctrl @ C.T``.

FANUC's J2/J3 interaction (``q3_kin = q3 + q2``) on a DH robot, a wrist
coupling on a chain, a SCARA-like revolute-to-prismatic coupling (mm per rad)
through robot files; bad matrices are refused naming ``coupling``.
"""

from __future__ import annotations

import numpy as np
import pytest

import robocal.robots as catalog
from robocal.errors import DataError, ShapeError
from robocal.kinematics import Chain, SerialRobot
from robocal.kinematics.chain_robot import ChainRobot, as_chain_robot
from robocal.kinematics.inertial_frames import link_frames
from robocal.kinematics.robot_io import robot_from_dict, robot_to_dict
from robocal.kinematics.robotfile import catalog_dir, load_robot_file, robot_to_text, save_robot_file
from test_chain import assert_jacobian_close, fd_joint_jacobian  # noqa: E402 (same folder)


def fanuc(n: int = 6) -> np.ndarray:
    """q3_kin = q3 + q2."""
    C = np.eye(n)
    C[2, 1] = 1.0
    return C


def wrist(n: int = 6) -> np.ndarray:
    """q3_kin = q3 + q2 and a coupled wrist: q5_kin = q5 + 0.1 q4, q6_kin = q6 - 0.2 q4 + 0.05 q5."""
    C = fanuc(n)
    C[4, 3], C[5, 3], C[5, 4] = 0.1, -0.2, 0.05
    return C


def sample(robot, m, seed):
    lim = np.clip(robot.limits, -2.0, 2.0)
    lim = np.where(np.isfinite(lim), lim, [[0.0, 300.0]])
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (m, robot.n_joints))


@pytest.fixture(scope="module")
def irb():
    return catalog.get("abb_irb120").replace(tool=[10.0, -5.0, 60.0])


def test_dh_robot_takes_controller_joints(irb):
    rc = irb.replace(coupling=fanuc())
    q = sample(irb, 100, 1)
    qk = q @ fanuc().T
    np.testing.assert_allclose(qk[:, 2], q[:, 2] + q[:, 1])
    np.testing.assert_allclose(rc.kinematic_q(q), qk, atol=0)
    np.testing.assert_allclose(rc.fk(q), irb.fk(qk), atol=1e-12)
    np.testing.assert_allclose(rc.position(q), irb.position(qk), atol=1e-12)
    p = np.random.default_rng(2).normal(0, 0.01, (3, irb.n_params)) + irb.param_vector()
    np.testing.assert_allclose(rc.position_from_params(q, p), irb.position_from_params(qk, p), atol=1e-12)
    np.testing.assert_allclose(rc.param_jacobian(q), irb.param_jacobian(qk), atol=1e-12)
    for check in (True, False):
        a, b = rc.chain_frames(q, p[0], check=check), irb.chain_frames(qk, p[0], check=check)
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.jacobian_t(), b.jacobian_t(), atol=1e-12)
    # limits and the degree check stay on the controller joints
    np.testing.assert_array_equal(rc.limits, irb.limits)
    np.testing.assert_array_equal(rc.within_limits(q), irb.within_limits(q))
    # the DH frames (the inertials' frames) are those of the kinematic joints
    np.testing.assert_allclose(link_frames(rc, q[:10]), link_frames(irb, qk[:10]), atol=1e-12)
    assert rc.to_mdh().coupling is not None


def test_chain_of_a_coupled_robot_keeps_the_coupling_and_chain_rules_the_jacobian(irb):
    rc = irb.replace(coupling=wrist())
    ch = Chain.from_serial(rc)
    np.testing.assert_array_equal(ch.coupling, wrist())
    q = sample(irb, 12, 3)
    np.testing.assert_allclose(ch.fk(q), rc.fk(q), atol=1e-9)
    free = Chain.from_serial(irb)
    rng = np.random.default_rng(4)
    for p in (np.zeros((1, ch.n_params)), rng.normal(0, 1, (2, ch.n_params)) * np.where(ch.layout.is_angle, 0.05, 2.0)):
        J = ch.forward(q, p).joint_jacobian()
        assert_jacobian_close(J, fd_joint_jacobian(ch, q, p))  # finite differences on the controller joints
        Jk = free.forward(q @ wrist().T, p).joint_jacobian()
        np.testing.assert_allclose(J, Jk @ wrist(), atol=1e-9)  # J_ctrl = J_kin @ C
        # the parameter Jacobian (w.r.t. the geometry) is the kinematic robot's at the converted joints
        np.testing.assert_allclose(ch.param_jacobian(q, p), free.param_jacobian(q @ wrist().T, p), atol=1e-9)
    cr = as_chain_robot(rc)
    np.testing.assert_array_equal(cr.coupling, wrist())
    np.testing.assert_allclose(cr.joint_jacobian(q), free.joint_jacobian(q @ wrist().T, rows="position") @ wrist(),
                               atol=1e-9)
    Jt_kin = ChainRobot(free).chain_frames(q @ wrist().T).joint_jacobian_t()
    np.testing.assert_allclose(cr.chain_frames(q).joint_jacobian_t(), np.einsum("krm,kj->jrm", Jt_kin, wrist()),
                               atol=1e-9)
    A, b = ch.joint_map
    np.testing.assert_array_equal(A, wrist())
    np.testing.assert_array_equal(b, 0.0)


def test_mimic_and_coupling_compose():
    """Frame values = mimic(C q): the mimic joint follows its leader's kinematic value."""
    els = [("rz", "j1"), ("tx", 300.0), ("ry", "j2"), ("tx", 250.0), ("ry", "j3"), ("tx", 100.0),
           ("ry", "m", {"mimic": ("j3", -0.5, 0.1)}), ("tx", 80.0), ("tz", 20.0)]
    C = fanuc(3)
    ch = Chain.from_ets(els, coupling=C)
    free = Chain.from_ets([e if len(e) < 3 else e[:2] for e in els])
    q = sample(ch, 40, 5)
    qk = q @ C.T
    qf = np.column_stack([qk, -0.5 * qk[:, 2] + 0.1])
    np.testing.assert_allclose(ch.frame_values(q), qf, atol=1e-15)
    np.testing.assert_allclose(ch.fk(q), free.fk(qf), atol=1e-9)
    p = np.zeros((1, ch.n_params))
    assert_jacobian_close(ch.forward(q[:6], p).joint_jacobian(), fd_joint_jacobian(ch, q[:6], p))
    back = Chain.from_dict(ch.to_dict())
    np.testing.assert_array_equal(back.coupling, C)
    np.testing.assert_allclose(back.fk(q), ch.fk(q), atol=1e-12)


@pytest.mark.parametrize("bad, err, match", [
    (np.eye(5), ShapeError, r"coupling must be an \(6, 6\) matrix.*got shape \(5, 5\)"),
    (np.ones(6), ShapeError, r"coupling must be an \(6, 6\) matrix.*got shape \(6,\)"),
    (np.eye(6) + np.where(np.eye(6)[::-1] > 0, np.nan, 0.0), DataError, r"coupling has 6 NaN or infinite.*\[1, 6\]"),
    (np.eye(6) + np.diag([np.inf, 0, 0, 0, 0, 0]), DataError,
     r"coupling has 1 NaN or infinite entry \(row, column \[1, 1\]\)"),
    (np.diag([1.0, 1, 1, 1, 1, 0]), DataError, r"coupling is singular \(rank 5 of 6"),
    (np.eye(6)[[0, 1, 1, 3, 4, 5]], DataError, r"coupling is singular"),
    ([["a"] * 6] * 6, DataError, r"coupling must be an \(6, 6\) matrix of numbers"),
])
def test_bad_coupling_is_refused_naming_it(irb, bad, err, match):
    with pytest.raises(err, match=match):
        irb.replace(coupling=bad)
    with pytest.raises(err, match=match):
        Chain.from_serial(irb).replace(coupling=bad)


def test_robot_files_keep_the_matrix(irb, tmp_path):
    rc = irb.replace(coupling=wrist())
    for au, lu in (("deg", "mm"), ("rad", "m")):
        p = save_robot_file(rc, tmp_path / f"c_{au}.yaml", angle_unit=au, length_unit=lu)
        assert "coupling:" in p.read_text()
        back = load_robot_file(p)
        np.testing.assert_array_equal(back.coupling, wrist())  # revolute-to-revolute entries carry no unit
        q = sample(irb, 20, 6)
        np.testing.assert_allclose(back.fk(q), rc.fk(q), atol=1e-9)
    with pytest.raises(DataError, match="CSV table holds no joint coupling"):
        robot_to_text(catalog.get("abb_irb120").replace(coupling=fanuc()), fmt="csv")
    # JSON records (calibration files) and to_dict
    np.testing.assert_array_equal(SerialRobot.from_dict(rc.to_dict()).coupling, wrist())
    np.testing.assert_array_equal(robot_from_dict(robot_to_dict(rc)).coupling, wrist())
    assert "coupling" not in robot_to_dict(irb) and "coupling" not in irb.to_dict()
    # a chain (transform sequence) file too
    ch = Chain.from_serial(rc)
    p = save_robot_file(ch, tmp_path / "chain.yaml", angle_unit="deg", length_unit="m")
    np.testing.assert_array_equal(load_robot_file(p).coupling, wrist())


def test_revolute_to_prismatic_coupling_converts_units(tmp_path):
    """A SCARA's ball-screw spline: the quill (prismatic, mm) moves with the last motor (rad)."""
    scara = SerialRobot("scara", [[0, 200, 250, 0], [0, 0, 200, np.pi], [0, 0, 0, 0], [0, 0, 0, 0]],
                        joint_types="RRPR", limits=[[-2, 2], [-2, 2], [0, 150], [-3, 3]])
    C = np.eye(4)
    C[2, 3] = 20.0 / (2 * np.pi)  # 20 mm lead per turn: mm per rad
    sc = scara.replace(coupling=C)
    p = save_robot_file(sc, tmp_path / "scara.yaml", angle_unit="deg", length_unit="m")
    text = p.read_text()
    assert repr(20.0 / (2 * np.pi) / 1000.0 * np.pi / 180.0)[:8] in text  # m per deg in the file
    back = load_robot_file(p)
    np.testing.assert_allclose(back.coupling, C, rtol=1e-12, atol=0)
    q = sample(sc, 30, 7)
    np.testing.assert_allclose(back.position(q), scara.position(q @ C.T), atol=1e-9)
    head = ("kind: dh\nname: s\nangle_unit: deg\nlength_unit: mm\njoints:\n"
            "  - {theta: 0, d: 200, a: 250, alpha: 0}\n  - {theta: 0, d: 0, a: 200, alpha: 180}\n")
    (tmp_path / "bad.yaml").write_text(head + "coupling: [[1, 0], [1]]\n")
    with pytest.raises(DataError, match=r"coupling must be an \(2, 2\) matrix of numbers"):
        load_robot_file(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text(head + "coupling: [[1, 1], [1, 1]]\n")
    with pytest.raises(DataError, match=r"bad2.yaml: coupling is singular"):
        load_robot_file(tmp_path / "bad2.yaml")
    (tmp_path / "bad3.yaml").write_text(head + "coupling: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    with pytest.raises(ShapeError, match=r"coupling must be an \(2, 2\) matrix"):
        load_robot_file(tmp_path / "bad3.yaml")
    (tmp_path / "bad4.yaml").write_text(head + "coupling: [[1, .nan], [0, 1]]\n")
    with pytest.raises(DataError, match=r"coupling has 1 NaN"):
        load_robot_file(tmp_path / "bad4.yaml")


def test_sub_robot_keeps_a_lower_triangular_coupling(irb):
    rc = irb.replace(coupling=fanuc())
    sub = rc.replace(dh=rc.dh[:3], joint_types=rc.joint_types[:3], limits=rc.limits[:3])
    np.testing.assert_array_equal(sub.coupling, fanuc(3))
    upper = np.eye(6)
    upper[1, 4] = 1.0  # joint 2 moves with motor 5
    with pytest.raises(ShapeError, match="couples joints 1..3 to later ones"):
        irb.replace(coupling=upper).replace(dh=irb.dh[:3], joint_types="RRR", limits=irb.limits[:3])


def test_catalog_robots_and_files_have_no_coupling():
    for name in catalog.names():
        rb = catalog.get(name)
        if hasattr(rb, "dh"):
            assert rb.coupling is None
    for f in catalog_dir().glob("*.yaml"):
        assert "coupling" not in f.read_text()
