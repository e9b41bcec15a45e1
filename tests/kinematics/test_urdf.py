"""URDF front-end: a hand-checked URDF, every refused input, and (where installed) pinocchio on real robots."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("yourdfpy")

from robocal import robots  # noqa: E402
from robocal.errors import DataError, WorkspaceWarning  # noqa: E402
from robocal.kinematics import Chain  # noqa: E402
from robocal.kinematics.urdf import load_urdf, urdf_tree  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

# A 4-joint arm: a fixed world->base joint with an rpy origin, a revolute joint
# about a tilted axis, a fixed joint in the middle, a prismatic joint along a
# tilted axis, a revolute joint about -y, a continuous joint with explicit
# limits, and a fixed tool joint. Lengths in metres.
ARM = """<?xml version="1.0"?>
<robot name="test_arm">
  <link name="world"/>
  <link name="base"/>
  <link name="l1"/>
  <link name="l1b"/>
  <link name="l2"/>
  <link name="l3"/>
  <link name="l4"/>
  <link name="tool"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0.1 -0.2 0.3"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0.0 0.0 0.5"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <joint name="mid_fixed" type="fixed">
    <parent link="l1"/><child link="l1b"/>
    <origin xyz="0.05 0 0.1" rpy="1.2 0 -0.4"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="l1b"/><child link="l2"/>
    <origin xyz="0.2 0.01 0" rpy="0 0.7 0"/>
    <axis xyz="0.8 0 0.6"/>
    <limit lower="-0.1" upper="0.4" effort="10" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.0 0.0 0.25" rpy="-0.3 0.2 0.1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="2.0" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist" type="continuous">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.12 0.03 -0.02" rpy="0.4 0.5 0.6"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="1"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <parent link="l4"/><child link="tool"/>
    <origin xyz="0.0 0.0 0.08" rpy="0 0.3 0"/>
  </joint>
</robot>
"""

# (name, type, xyz (m), rpy, axis) of ARM's joints in path order, for the hand-written reference
ARM_JOINTS = [
    ("world_to_base", "fixed", (0.1, -0.2, 0.05), (0.1, -0.2, 0.3), None),
    ("shoulder", "revolute", (0, 0, 0.3), (0.0, 0.0, 0.5), (0, 0.6, 0.8)),
    ("mid_fixed", "fixed", (0.05, 0, 0.1), (1.2, 0, -0.4), None),
    ("slide", "prismatic", (0.2, 0.01, 0), (0, 0.7, 0), (0.8, 0, 0.6)),
    ("elbow", "revolute", (0.0, 0.0, 0.25), (-0.3, 0.2, 0.1), (0, -1, 0)),
    ("wrist", "continuous", (0.12, 0.03, -0.02), (0.4, 0.5, 0.6), (1, 0, 0)),
    ("tool_fixed", "fixed", (0.0, 0.0, 0.08), (0, 0.3, 0), None),
]


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _h(R=np.eye(3), t=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rodrigues(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def reference_fk(q_row):
    """World <- tool of ARM, one configuration, as a plain product of 4x4 matrices (mm)."""
    T = np.eye(4)
    k = 0
    for _name, kind, xyz, rpy, axis in ARM_JOINTS:
        T = T @ _h(_rz(rpy[2]) @ _ry(rpy[1]) @ _rx(rpy[0]), 1000.0 * np.asarray(xyz, float))
        if kind in ("revolute", "continuous"):
            T = T @ _h(_rodrigues(axis, q_row[k]))
            k += 1
        elif kind == "prismatic":
            T = T @ _h(t=q_row[k] * np.asarray(axis, float) / np.linalg.norm(axis))
            k += 1
    return T


def _urdf(body: str, name: str = "r") -> str:
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{body}\n</robot>\n'


def _rev(name, parent, child, extra="", z=0.1, axis="0 0 1"):
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {z}" rpy="0 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="-1" upper="1" effort="1" velocity="1"/>{extra}</joint>')


def _links(*names):
    return "".join(f'<link name="{n}"/>' for n in names)


# ---------------------------------------------------------------------------
# the hand-checked arm
# ---------------------------------------------------------------------------


def test_hand_written_urdf_matches_plain_matrix_product():
    chain = load_urdf(ARM)
    assert isinstance(chain, Chain)
    assert chain.name == "test_arm"
    assert chain.joint_names == ("shoulder", "slide", "elbow", "wrist")
    assert chain.joint_types == "RPRR"
    # limits: metres -> mm for the prismatic joint, radians kept
    np.testing.assert_allclose(chain.limits, [[-2.5, 2.5], [-100.0, 400.0], [-1.5, 2.0], [-3.0, 3.0]], rtol=0, atol=1e-12)
    rng = np.random.default_rng(7)
    q = rng.uniform(chain.limits[:, 0], chain.limits[:, 1], size=(300, 4))
    T = chain.fk(q)
    ref = np.array([reference_fk(r) for r in q])
    assert np.abs(T[:, :3, 3] - ref[:, :3, 3]).max() < 1e-9  # mm
    assert np.abs(T[:, :3, :3] - ref[:, :3, :3]).max() < 1e-12
    np.testing.assert_allclose(chain.position(q), ref[:, :3, 3], rtol=0, atol=1e-9)
    # the zero configuration too (fixed joints folded into origins and tool)
    assert np.abs(chain.fk(np.zeros(4)) - reference_fk(np.zeros(4))).max() < 1e-9


def test_prismatic_joint_moves_the_tool_in_mm_along_its_axis():
    chain = load_urdf(ARM)
    q0 = np.array([0.3, 50.0, 0.2, 0.1])
    q1 = q0 + np.array([0.0, 10.0, 0.0, 0.0])  # +10 mm on the slide
    d = chain.position(q1) - chain.position(q0)
    assert np.linalg.norm(d) == pytest.approx(10.0, abs=1e-9)
    # direction: the slide axis in the world at that configuration
    J = chain.joint_jacobian(q0, rows="position")
    np.testing.assert_allclose(d / 10.0, J[:, 1], atol=1e-12)


def test_metadata_keeps_document_path_and_joint_names(tmp_path):
    p = tmp_path / "arm.urdf"
    p.write_text(ARM)
    chain = load_urdf(p)
    assert chain.source == str(p.resolve())
    m = chain.meta
    assert m["format"] == "urdf" and m["base_link"] == "world" and m["tip_link"] == "tool"
    assert m["links"] == ["world", "base", "l1", "l1b", "l2", "l3", "l4", "tool"]
    assert m["path_joints"] == [j[0] for j in ARM_JOINTS]
    assert m["path_joint_types"] == [j[1] for j in ARM_JOINTS]
    import yourdfpy

    assert isinstance(m["urdf"], yourdfpy.URDF)
    assert m["urdf"].joint_map["slide"].type == "prismatic"
    # metadata survives replace / with_errors; to_dict keeps only the JSON-ready part
    c2 = chain.with_errors(np.full(chain.n_params, 1e-4))
    assert c2.meta["path_joints"] == m["path_joints"]
    d = json.loads(json.dumps(chain.to_dict()))
    assert "urdf" not in d["meta"] and d["meta"]["tip_link"] == "tool"
    back = Chain.from_dict(d)
    q = np.random.default_rng(0).uniform(-0.5, 0.5, (20, 4))
    np.testing.assert_allclose(back.fk(q), chain.fk(q), atol=1e-9)
    assert back.meta["links"] == m["links"]


def test_sub_chain_between_chosen_links_and_urdf_tree():
    full = load_urdf(ARM)
    sub = load_urdf(ARM, base_link="l1b", tip_link="l3", name="fore")
    assert sub.name == "fore" and sub.joint_names == ("slide", "elbow")
    # the base link frame is the chain base: full FK = world<-l1b . sub FK . l3<-tool
    q = np.array([0.4, 120.0, -0.3, 0.7])
    T_full = full.fk(q)
    upto = load_urdf(ARM, tip_link="l1b")
    after = load_urdf(ARM, base_link="l3")
    T = upto.fk(q[:1]) @ sub.fk(q[1:3]) @ after.fk(q[3:])
    np.testing.assert_allclose(T, T_full, atol=1e-9)
    tree = urdf_tree(ARM)
    assert tree["roots"] == ["world"] and tree["leaves"] == ["tool"] and tree["joints"]["wrist"] == "continuous"


def test_robots_get_accepts_urdf_paths(tmp_path):
    p = tmp_path / "arm.urdf"
    p.write_text(ARM)
    c = robots.get(str(p))
    assert isinstance(c, Chain) and c.n_joints == 4
    c2 = robots.get(p, base_link="l1b", tip_link="l3")
    assert c2.joint_names == ("slide", "elbow")
    with pytest.raises(DataError, match="no link 'nope'"):
        robots.get(p, tip_link="nope")


# ---------------------------------------------------------------------------
# refused inputs
# ---------------------------------------------------------------------------


BRANCHED = _urdf(
    _links("base", "a", "left", "right")
    + _rev("j1", "base", "a") + _rev("jl", "a", "left") + _rev("jr", "a", "right"),
    "branched",
)


def test_branching_tree_needs_a_tip_and_lists_candidates():
    with pytest.raises(DataError) as exc:
        load_urdf(BRANCHED)
    msg = str(exc.value)
    assert "tip_link" in msg and "'left'" in msg and "'right'" in msg
    # choosing a tip resolves it; links off the path are ignored
    c = load_urdf(BRANCHED, tip_link="right")
    assert c.joint_names == ("j1", "jr")


def test_missing_base_or_tip_link_lists_the_links():
    for kw in ({"base_link": "nope"}, {"tip_link": "nope"}):
        with pytest.raises(DataError) as exc:
            load_urdf(BRANCHED, **kw)
        msg = str(exc.value)
        assert "'nope'" in msg and all(f"'{lk}'" in msg for lk in ("base", "a", "left", "right"))


def test_tip_not_below_base_is_refused():
    with pytest.raises(DataError, match="not below base link 'left'"):
        load_urdf(BRANCHED, base_link="left", tip_link="right")


def test_joint_naming_an_undefined_link_is_refused():
    bad = _urdf(_links("base", "a") + _rev("j1", "base", "a") + _rev("j2", "a", "ghost"))
    with pytest.raises(DataError) as exc:
        load_urdf(bad)
    msg = str(exc.value)
    assert "'j2'" in msg and "'ghost'" in msg and "'base'" in msg and "'a'" in msg


def test_closed_loop_is_refused():
    loop = _urdf(_links("base", "a", "b", "c") + _rev("j1", "base", "a") + _rev("j2", "a", "b")
                 + _rev("j3", "b", "c") + _rev("j4", "a", "c"))
    with pytest.raises(DataError, match="link 'c' is the child of two joints"):
        load_urdf(loop)


def test_mimic_joint_on_the_chain_follows_its_leader():
    """(tests/kinematics/test_mimic.py checks mimic joints in depth.)"""
    body = (_links("base", "a", "b", "c") + _rev("j1", "base", "a") + _rev("j2", "a", "b")
            + _rev("j3", "b", "c", extra='<mimic joint="j2" multiplier="2" offset="0.5"/>'))
    c = load_urdf(_urdf(body))
    assert c.joint_names == ("j1", "j2", "j3") and c.active_joint_names == ("j1", "j2") and c.n_joints == 2
    assert c.mimic == (None, None, ("j2", 2.0, 0.5))
    assert load_urdf(_urdf(body), tip_link="b").joint_names == ("j1", "j2")
    # a mimic of a joint that is not on the path is refused, naming both
    with pytest.raises(DataError) as exc:
        load_urdf(_urdf(_links("base", "a", "b", "c") + _rev("j1", "base", "a") + _rev("j2", "a", "b")
                        + _rev("j3", "a", "c", extra='<mimic joint="j2"/>')), tip_link="c")
    msg = str(exc.value)
    assert "'j3'" in msg and "mimic" in msg and "'j2'" in msg


def test_mimic_joint_off_the_chain_is_ignored():
    body = (_links("base", "a", "f1", "f2", "tcp") + _rev("j1", "base", "a") + _rev("f1j", "a", "f1")
            + _rev("f2j", "a", "f2", extra='<mimic joint="f1j"/>')
            + '<joint name="tcpj" type="fixed"><parent link="a"/><child link="tcp"/></joint>')
    assert load_urdf(_urdf(body), tip_link="tcp").joint_names == ("j1",)


def test_continuous_joint_without_limits_warns_and_gets_pm_pi():
    body = (_links("base", "a", "b") + _rev("j1", "base", "a")
            + '<joint name="spin" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>')
    with pytest.warns(WorkspaceWarning, match="'spin'"):
        c = load_urdf(_urdf(body))
    np.testing.assert_array_equal(c.limits[1], [-math.pi, math.pi])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c2 = load_urdf(_urdf(body), continuous_limits=(-6.0, 6.0))
    np.testing.assert_array_equal(c2.limits[1], [-6.0, 6.0])


def test_unsupported_joint_types_and_missing_limits():
    floating = _urdf(_links("base", "a", "b") + _rev("j1", "base", "a")
                     + '<joint name="float" type="floating"><parent link="a"/><child link="b"/></joint>')
    with pytest.raises(DataError, match="'float'.*'floating'"):
        load_urdf(floating)
    nolimit = _urdf(_links("base", "a") + '<joint name="j1" type="revolute"><parent link="base"/>'
                    '<child link="a"/><axis xyz="0 0 1"/></joint>')
    with pytest.raises(DataError, match="'j1' has no <limit>"):
        load_urdf(nolimit)
    only_fixed = _urdf(_links("base", "a") + '<joint name="f" type="fixed"><parent link="base"/><child link="a"/></joint>')
    with pytest.raises(DataError, match="no revolute, continuous or prismatic joint"):
        load_urdf(only_fixed)


def test_unparsable_and_missing_inputs():
    with pytest.raises(DataError, match="not well-formed XML"):
        load_urdf("<robot name='x'><link name='a'></robot>")
    with pytest.raises(DataError, match="not <robot>"):
        load_urdf("<sdf version='1.6'><model name='m'/></sdf>")
    with pytest.raises(DataError, match="no <link>"):
        load_urdf("<robot name='empty'/>")
    with pytest.raises(DataError, match="does not exist"):
        load_urdf("/no/such/robot.urdf")
    with pytest.raises(DataError, match="file path, a URDF XML string"):
        load_urdf(42)


# ---------------------------------------------------------------------------
# real robots against pinocchio (skips where the peers environment is absent)
# ---------------------------------------------------------------------------


def _peer_python():
    env = os.environ.get("ROBOCAL_KIN_PEERS_PYTHON")
    for c in ([env] if env else []) + [str(ROOT / ".venv-kin-peers" / "bin" / "python")]:
        if c and Path(c).is_file():
            return c
    return None


def _peer(py, job):
    res = subprocess.run([py, str(ROOT / "bench" / "peers" / "urdf_fk_peer.py")], input=json.dumps(job),
                         capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        return None
    return json.loads(res.stdout)


_PY = _peer_python()
_LOC = _peer(_PY, {"action": "locate"}) if _PY else None


@pytest.mark.skipif(_LOC is None, reason="pinocchio peers environment absent (sh bench/peers/setup_kin.sh)")
@pytest.mark.parametrize("key, tip", [("ur10", "tool0"), ("panda", "panda_hand_tcp")])
def test_real_urdf_matches_pinocchio(key, tip):
    urdf = _LOC["urdfs"].get(key)
    if urdf is None:
        pytest.skip(f"{key} URDF not shipped by the peers environment")
    chain = load_urdf(urdf, tip_link=tip)
    q = np.random.default_rng(3).uniform(chain.limits[:, 0], chain.limits[:, 1], size=(1000, chain.n_joints))
    out = _peer(_PY, {"action": "fk", "urdf": urdf, "tip_link": tip, "joint_names": list(chain.joint_names),
                      "q": np.where(chain.revolute, q, q / 1000.0).tolist()})
    assert out is not None
    Tp = np.asarray(out["frames"])
    T = chain.fk(q)
    assert np.abs(T[:, :3, 3] - 1000.0 * Tp[:, :3, 3]).max() < 1e-9  # mm
    assert np.abs(T[:, :3, :3] - Tp[:, :3, :3]).max() < 1e-12


# ---------------------------------------------------------------------------
# link inertials: <inertial> of each moving joint's child link, fixed links lumped in
# ---------------------------------------------------------------------------

# base (ignored: it does not move) -> j1 (z) -> l1 -> fixed (0.5 m along x, turned 90 deg about z) -> l1b
# -> j2 (y) -> l2 -> fixed -> tool; l1b also carries a sensor by a fixed joint off the path, and a finger on a
# prismatic joint off the path (not carried).
INERT = _urdf("""
<link name="base"><inertial><mass value="50"/><origin xyz="0 0 0.1"/></inertial></link>
<link name="l1"><inertial><mass value="2.0"/><origin xyz="0.1 0 0" rpy="0.3 0 0"/></inertial></link>
<link name="l1b"><inertial><mass value="1.0"/><origin xyz="0 0.2 0"/></inertial></link>
<link name="sensor"><inertial><mass value="0.5"/><origin xyz="0 0 0.04"/></inertial></link>
<link name="finger"><inertial><mass value="0.1"/></inertial></link>
<link name="l2"><inertial><mass value="3.0"/><origin xyz="0 0 0.05"/></inertial></link>
<link name="tool"><inertial><mass value="0.4"/><origin xyz="0.01 0 0"/></inertial></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="f" type="fixed"><parent link="l1"/><child link="l1b"/>
  <origin xyz="0.5 0 0" rpy="0 0 1.5707963267948966"/></joint>
<joint name="s" type="fixed"><parent link="l1b"/><child link="sensor"/><origin xyz="0 0.1 0"/></joint>
<joint name="fj" type="prismatic"><parent link="l1b"/><child link="finger"/><axis xyz="1 0 0"/>
  <limit lower="0" upper="0.01" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="l1b"/><child link="l2"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
  <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="t" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0 0 0.2" rpy="0 1.5707963267948966 0"/>
</joint>
""", "inert")


def test_inertials_lump_fixed_links_into_the_moving_link_by_hand():
    chain = load_urdf(INERT, tip_link="tool")
    # link of j1, in l1's frame (mm): l1 2 kg at (100, 0, 0); l1b 1 kg at (500, 0, 0) + Rz(90) (0, 200, 0)
    # = (300, 0, 0); the sensor 0.5 kg at (500, 0, 0) + Rz(90) (0, 100, 40) = (400, 0, 40)
    m1 = 2.0 + 1.0 + 0.5
    c1 = (2.0 * np.array([100, 0, 0]) + 1.0 * np.array([300, 0, 0]) + 0.5 * np.array([400, 0, 40])) / m1
    # link of j2, in l2's frame: l2 3 kg at (0, 0, 50); the tool 0.4 kg at (0, 0, 200) + Ry(90) (10, 0, 0)
    # = (0, 0, 190)
    m2 = 3.4
    c2 = (3.0 * np.array([0, 0, 50]) + 0.4 * np.array([0, 0, 190])) / m2
    np.testing.assert_allclose(chain.inertials, [[m1, *c1], [m2, *c2]], atol=1e-9)
    assert chain.meta["inertial_links"] == [["l1", "l1b", "sensor"], ["l2", "tool"]]
    assert chain.meta["inertials_not_carried"] == ["finger"]  # behind a moving joint off the path
    assert 50.0 not in chain.inertials[:, 0]  # the base link does not move


def test_inertial_torque_of_the_lumped_urdf_by_hand():
    from robocal.calibrate.physics import gravity_torques
    from robocal.kinematics.chain_robot import ChainRobot

    chain = load_urdf(INERT, tip_link="tool")
    # q = 0: j2's axis is y of l2 through (500, 0, 400) mm in the base frame; its link's centre sits straight above
    # the axis (no lever): zero torque. Turned by q2, the lever is |c2| sin(q2) in x, so the torque is
    # m2 g |c2| sin(q2) (sign: gravity pulls the centre on, along the rotation).
    q2 = 0.7
    tau = gravity_torques(ChainRobot(chain), np.array([[0.0, 0.0], [0.0, q2]]), chain.inertials)
    c2z = chain.inertials[1, 3] * 1e-3
    assert abs(tau[0, 1]) < 1e-12
    np.testing.assert_allclose(tau[1, 1], 3.4 * 9.80665 * c2z * np.sin(q2), rtol=1e-12)
    assert abs(tau[:, 0]).max() < 1e-12  # joint 1 is vertical: gravity has no torque about it


def test_urdf_without_inertials_gives_none():
    chain = load_urdf(ARM)
    assert chain.inertials is None
    assert "inertials" not in chain.to_dict()
    only_base = _urdf('<link name="b"><inertial><mass value="9"/></inertial></link>' + _links("a")
                      + _rev("j", "b", "a"))
    assert load_urdf(only_base).inertials is None  # a mass that never moves is not the chain's


def test_urdf_inertials_travel_through_to_dict_and_robot_files(tmp_path):
    from robocal.kinematics.robotfile import load_robot_file, save_robot_file

    chain = load_urdf(INERT, tip_link="tool")
    back = Chain.from_dict(json.loads(json.dumps(chain.to_dict())))
    np.testing.assert_array_equal(back.inertials, chain.inertials)
    f = save_robot_file(chain, tmp_path / "inert.yaml", length_unit="m")
    np.testing.assert_allclose(load_robot_file(f).inertials, chain.inertials, atol=1e-12)
    p = tmp_path / "inert.urdf"
    p.write_text(INERT)
    np.testing.assert_array_equal(robots.get(p, tip_link="tool").inertials, chain.inertials)


def test_negative_urdf_mass_is_refused_naming_the_robot():
    bad = INERT.replace('<mass value="3.0"/>', '<mass value="-3.0"/>')
    with pytest.raises(DataError, match=r"URDF 'inert': link 'l2' has a negative mass \(-3 kg\)"):
        load_urdf(bad, tip_link="tool")


_PIN_GRAVITY = r"""
import json, sys
import numpy as np
import pinocchio as pin
job = json.load(sys.stdin)
model = pin.buildModelFromUrdf(job["urdf"])
for jn in job["zero_mass_joints"]:
    model.inertias[model.getJointId(jn)] = pin.Inertia.Zero()
model.gravity.linear = np.array([0.0, 0.0, -9.80665])
data = model.createData()
out = []
for row in job["q"]:
    q = pin.neutral(model)
    for name, v in zip(job["joint_names"], row):
        q[model.joints[model.getJointId(name)].idx_q] = v
    g = pin.computeGeneralizedGravity(model, data, q)
    out.append([float(g[model.joints[model.getJointId(n)].idx_v]) for n in job["joint_names"]])
print(json.dumps(out))
"""


@pytest.mark.skipif(_LOC is None, reason="pinocchio peers environment absent (sh bench/peers/setup_kin.sh)")
@pytest.mark.parametrize("key, tip, off_path", [("ur10", "tool0", []),
                                                ("panda", "panda_hand_tcp", ["panda_finger_joint1",
                                                                             "panda_finger_joint2"])])
def test_real_urdf_gravity_torques_match_pinocchio(key, tip, off_path):
    """The read and lumped inertials give pinocchio's generalized gravity (holding torque = minus ours); the
    fingers behind off-path joints, which the chain does not carry, are massless on both sides."""
    from robocal.calibrate.physics import gravity_torques
    from robocal.kinematics.chain_robot import ChainRobot

    urdf = _LOC["urdfs"].get(key)
    if urdf is None:
        pytest.skip(f"{key} URDF not shipped by the peers environment")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WorkspaceWarning)
        chain = load_urdf(urdf, tip_link=tip)
    assert chain.inertials is not None and chain.inertials[:, 0].sum() > 10.0
    q = np.random.default_rng(3).uniform(chain.limits[:, 0], chain.limits[:, 1], size=(200, chain.n_joints))
    res = subprocess.run([_PY, "-c", _PIN_GRAVITY], capture_output=True, text=True, timeout=300,
                         input=json.dumps({"urdf": urdf, "joint_names": list(chain.joint_names), "q": q.tolist(),
                                           "zero_mass_joints": off_path}))
    assert res.returncode == 0, res.stderr
    tau_pin = np.asarray(json.loads(res.stdout))
    tau = gravity_torques(ChainRobot(chain), q, chain.inertials)
    assert np.abs(tau).max() > 20.0
    np.testing.assert_allclose(tau, -tau_pin, rtol=0, atol=1e-9)
