"""Exports of a calibrated model: URDF (fresh and rewritten), DH / MDH tables, UR kinematics file, parameter CSV.

Every round trip reads the written file back (load_urdf, load_robot_file, or an
independent numpy reader for the UR file) and compares the tool frames with the
calibrated chain's on 1000 random configurations.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

pytest.importorskip("yourdfpy")
yaml = pytest.importorskip("yaml")

from robocal import robots  # noqa: E402
from robocal.calibrate.export import (  # noqa: E402
    PARAMETER_COLUMNS,
    UR_SEGMENTS,
    export_dh,
    export_parameters_csv,
    export_ur_params,
    export_urdf,
    fit_dh,
    parameter_table,
    ur_kinematics,
)
from robocal.errors import DataError  # noqa: E402
from robocal.kinematics import Chain  # noqa: E402
from robocal.kinematics.robotfile import load_robot_file  # noqa: E402
from robocal.kinematics.urdf import load_urdf  # noqa: E402

CATALOG = ("abb_irb120", "ur10", "heavy6", "g3zi")


# --------------------------------------------------------------------------- helpers (independent of the module)


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], float)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def _h(R=np.eye(3), t=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _q(chain, m=1000, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(chain.limits[:, 0]), chain.limits[:, 0], -500.0)
    hi = np.where(np.isfinite(chain.limits[:, 1]), chain.limits[:, 1], 500.0)
    return lo + (hi - lo) * rng.random((m, chain.n_joints))


def _errors(chain, seed=0, angle=1e-3, length=0.5, tool_rotation=True):
    """Random calibration errors: every joint, base and tool component (mm, rad)."""
    rng = np.random.default_rng(seed)
    lay = chain.layout
    e = rng.normal(size=lay.size) * np.where(lay.is_angle, angle, length)
    if not tool_rotation:
        e[lay.indices(["tool_rx", "tool_ry", "tool_rz"])] = 0.0
    return e


def _frame_diff(Ta, Tb):
    """(max position difference mm, max rotation-matrix entry difference)."""
    return (float(np.linalg.norm(Ta[..., :3, 3] - Tb[..., :3, 3], axis=-1).max()),
            float(np.abs(Ta[..., :3, :3] - Tb[..., :3, :3]).max()))


# --------------------------------------------------------------------------- URDF


import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1] / "kinematics"))
from test_urdf import ARM as _URDF_ARM  # noqa: E402  the test arm of the URDF reader


# A small arm with everything a real description has: comments, a world->base fixed joint,
# a fixed joint between moving joints, tilted axes, visuals and inertials, a transmission.
ARM = (_URDF_ARM
       .replace('<?xml version="1.0"?>\n', '<?xml version="1.0"?>\n<!-- test arm: this comment must survive the export -->\n')
       .replace('<link name="base"/>', '<link name="base">\n    <visual><geometry><box size="0.2 0.2 0.1"/></geometry></visual>\n  </link>')
       .replace('<link name="l1"/>', '<link name="l1">\n    <inertial><mass value="3.5"/><inertia ixx="0.1" ixy="0" ixz="0" '
                'iyy="0.1" iyz="0" izz="0.05"/></inertial>\n  </link>')
       .replace('  <joint name="shoulder"', '  <!-- the shoulder -->\n  <joint name="shoulder"')
       .replace('</robot>', '  <transmission name="t1"><type>transmission_interface/SimpleTransmission</type></transmission>\n</robot>'))
assert ARM.count("<!--") == 2 and "<transmission" in ARM


@pytest.mark.parametrize("name", CATALOG)
def test_fresh_urdf_reproduces_calibrated_fk(name, tmp_path):
    chain = Chain.from_serial(robots.get(name))
    cal = chain.with_errors(_errors(chain, seed=3))
    assert not np.allclose(cal.base, np.eye(4))  # base errors must reach the file
    out = export_urdf(cal, tmp_path / f"{name}.urdf")
    text = out.read_text()
    for tag in ('<link name="world"/>', '<link name="base_link"/>', '<link name="tool0"/>',
                'name="world_to_base_link"', 'name="flange_to_tool0"'):
        assert tag in text
    back = load_urdf(out)
    assert back.joint_names == cal.joint_names and back.joint_types == cal.joint_types
    q = _q(cal)
    dp, dr = _frame_diff(back.fk(q), cal.fk(q))
    print(f"{name}: fresh URDF max FK difference {dp:.3g} mm, {dr:.3g} (rotation)")
    assert dp < 1e-9 and dr < 1e-12
    np.testing.assert_allclose(back.limits, cal.limits, rtol=0, atol=1e-12)
    # the nominal chain must not pass for the calibrated one
    assert _frame_diff(load_urdf(export_urdf(chain, tmp_path / "nom.urdf")).fk(q), cal.fk(q))[0] > 1e-3


def test_rewritten_urdf_keeps_the_document_and_reproduces_calibrated_fk(tmp_path):
    src = tmp_path / "arm.urdf"
    src.write_text(ARM)
    nominal = load_urdf(src, tip_link="tool")
    cal = nominal.with_errors(_errors(nominal, seed=5))
    out = export_urdf(cal, tmp_path / "arm_cal.urdf", nominal=nominal)  # source from the chain's metadata
    text = out.read_text()
    assert text.startswith('<?xml version="1.0"?>')
    for kept in ("<!-- test arm: this comment must survive the export -->", "<!-- the shoulder -->",
                 '<box size="0.2 0.2 0.1"/>', '<mass value="3.5"/>', "transmission_interface/SimpleTransmission",
                 '<origin xyz="0.05 0 0.1" rpy="1.2 0 -0.4"/>',  # a fixed joint between moving joints: untouched
                 '<axis xyz="0 0.6 0.8"/>', '<limit lower="-1.5" upper="2.0" effort="10" velocity="1"/>'):
        assert kept in text, kept
    for changed in ('<origin xyz="0 0 0.3" rpy="0.0 0.0 0.5"/>', '<origin xyz="0.0 0.0 0.08" rpy="0 0.3 0"/>',
                    '<origin xyz="0.1 -0.2 0.05" rpy="0.1 -0.2 0.3"/>'):
        assert changed not in text, changed  # joint, tool and base origins rewritten
    src_lines, out_lines = ARM.splitlines(), text.splitlines()
    assert len(src_lines) == len(out_lines)
    changed = [b for a, b in zip(src_lines, out_lines) if a != b]
    assert len(changed) == 6 and all(b.strip().startswith("<origin xyz=") for b in changed)  # 4 joints, base, tool
    back = load_urdf(out, tip_link="tool")
    assert back.joint_names == cal.joint_names
    q = _q(cal)
    dp, dr = _frame_diff(back.fk(q), cal.fk(q))
    print(f"rewritten URDF max FK difference {dp:.3g} mm, {dr:.3g} (rotation)")
    assert dp < 1e-9 and dr < 1e-12
    # the mid link keeps its place on l1: frame of l1b relative to l1 as in the source
    import yourdfpy

    u_src = yourdfpy.URDF.load(str(src), load_meshes=False, build_collision_scene_graph=False)
    u_out = yourdfpy.URDF.load(str(out), load_meshes=False, build_collision_scene_graph=False)
    np.testing.assert_allclose(u_out.get_transform("l1b", "l1"), u_src.get_transform("l1b", "l1"), atol=1e-15)


def test_unchanged_chain_rewrites_nothing(tmp_path):
    src = tmp_path / "arm.urdf"
    src.write_text(ARM)
    nominal = load_urdf(src, tip_link="tool")
    text = export_urdf(nominal, tmp_path / "same.urdf").read_text()
    assert text == ARM  # byte for byte: nothing changed, nothing rewritten


def test_urdf_without_fixed_joints_gets_world_and_tool0(tmp_path):
    body = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><axis xyz="0 0 1"/>'
        f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>\n' for i in (1, 2, 3))
    src = tmp_path / "r3.urdf"
    links = "".join(f'<link name="l{i}"/>' for i in range(4))
    src.write_text('<robot name="r3">\n  ' + links + "\n" + body + "</robot>\n")
    nominal = load_urdf(src)
    cal = nominal.with_errors(_errors(nominal, seed=2))
    out = export_urdf(cal, tmp_path / "r3_cal.urdf")
    back = load_urdf(out, tip_link="tool0")  # root 'world' added; 'tool0' hangs from l3
    assert back.meta["base_link"] == "world"
    q = _q(cal)
    dp, dr = _frame_diff(back.fk(q), cal.fk(q))
    assert dp < 1e-9 and dr < 1e-12


def test_urdf_export_refuses_a_file_that_is_not_the_chains(tmp_path):
    src = tmp_path / "arm.urdf"
    src.write_text(ARM)
    other = Chain.from_serial(robots.get("abb_irb120"))
    with pytest.raises(DataError, match="the URDF the chain was read from"):
        export_urdf(other, tmp_path / "x.urdf", source_urdf=src)
    nominal = load_urdf(src, tip_link="tool")
    O = nominal.origins.copy()
    O[:, :3, 3] += 5.0  # mm
    moved = nominal.replace(origins=O)
    with pytest.raises(DataError, match="not the nominal model"):
        export_urdf(nominal, tmp_path / "y.urdf", source_urdf=src, nominal=moved)
    with pytest.raises(DataError, match="suffix"):
        export_urdf(nominal, tmp_path / "z.txt")


# --------------------------------------------------------------------------- DH / MDH


@pytest.mark.parametrize("name", CATALOG)
@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_dh_table_of_a_calibrated_chain_reproduces_its_fk(name, convention, tmp_path):
    chain = Chain.from_serial(robots.get(name))
    cal = chain.with_errors(_errors(chain, seed=7, tool_rotation=False))
    out = export_dh(cal, tmp_path / f"{name}_{convention}.yaml", convention=convention)
    robot = load_robot_file(out)
    assert robot.convention == convention and robot.joint_types == cal.joint_types
    q = _q(cal)
    dp, dr = _frame_diff(robot.fk(q), cal.fk(q))
    print(f"{name} {convention}: table file max FK difference {dp:.3g} mm, {dr:.3g} (rotation)")
    assert dp < 1e-6 and dr < 1e-9


@pytest.mark.parametrize("name", CATALOG)
def test_dh_fit_of_a_nominal_chain_gives_the_catalog_table_back(name):
    robot = robots.get(name)
    fit = fit_dh(Chain.from_serial(robot))
    np.testing.assert_allclose(fit.dh, robot.dh, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fit.base, robot.base, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fit.tool, robot.tool, rtol=0, atol=1e-9)


def test_serial_robot_is_written_as_it_is(tmp_path):
    robot = robots.get("abb_irb120")
    cal = robot.replace(dh=robot.dh + 1e-3, tool=np.array([1.0, 2.0, 50.0]))
    back = load_robot_file(export_dh(cal, tmp_path / "irb.yaml"))
    np.testing.assert_allclose(back.dh, cal.dh, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.tool, cal.tool, rtol=0, atol=1e-12)
    # to the other convention, the tool point stays a separate tool offset
    mdh = load_robot_file(export_dh(cal, tmp_path / "irb_mdh.yaml", convention="mdh", position_only=True))
    q = _q(Chain.from_serial(cal))
    assert np.abs(mdh.position(q) - cal.position(q)).max() < 1e-6


def test_tool_rotation_error_is_not_a_dh_table_unless_position_only(tmp_path):
    chain = Chain.from_serial(robots.get("ur10"))
    e = np.zeros(chain.n_params)
    e[chain.layout.index("tool_ry")] = 0.01  # tilts the tool x off the plane normal to the last axis (Rx would not)
    cal = chain.with_errors(e)
    with pytest.raises(DataError, match="position_only=True"):
        export_dh(cal, tmp_path / "ur.yaml")
    robot = load_robot_file(export_dh(cal, tmp_path / "ur.yaml", position_only=True))
    q = _q(cal)
    assert np.abs(robot.position(q) - cal.position(q)).max() < 1e-6


def test_nearly_parallel_axes_are_refused_with_the_reason(tmp_path):
    chain = Chain.from_serial(robots.get("ur10"))  # joints 2, 3, 4 parallel
    e = np.zeros(chain.n_params)
    e[chain.layout.index("j3_ry")] = 1e-9  # 1 nrad tilt in the plane of axes 2, 3: they meet ~1e12 mm away
    with pytest.raises(DataError, match="nearly but not exactly parallel"):
        export_dh(chain.with_errors(e), tmp_path / "ur.yaml")


# --------------------------------------------------------------------------- Universal Robots


def _ur_read(path):
    """Independent reader: base_link_inertia <- wrist_3_link per the UR description (file + numpy only)."""
    d = yaml.safe_load(path.read_text())["kinematics"]
    segs = []
    for key in ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"):
        s = d[key]
        R = _rz(s["yaw"]) @ _ry(s["pitch"]) @ _rx(s["roll"])
        segs.append(_h(R, 1000.0 * np.array([s["x"], s["y"], s["z"]])))  # m -> mm
    return segs, d["hash"]


def _ur_fk(segs, q):
    out = np.empty((len(q), 4, 4))
    for m, qm in enumerate(q):
        T = np.eye(4)
        for S, qi in zip(segs, qm):
            T = T @ S @ _h(_rz(qi))
        out[m] = T
    return out


def test_ur_params_file_reproduces_calibrated_ur10(tmp_path):
    chain = Chain.from_serial(robots.get("ur10"))
    cal = chain.with_errors(_errors(chain, seed=11))
    out = export_ur_params(cal, tmp_path / "ur10_calibration.yaml", hash="calib_123")
    segs, h = _ur_read(out)
    assert h == "calib_123"
    res = ur_kinematics(cal)
    q = _q(cal)
    # world <- base_link = base_link <- base_link_inertia is Rz(pi)
    base_link = res["base_link"]
    T = base_link @ _h(_rz(math.pi)) @ _ur_fk(segs, q) @ res["tool"]
    dp, dr = _frame_diff(T, cal.fk(q))
    print(f"UR10 kinematics file max FK difference {dp:.3g} mm, {dr:.3g} (rotation)")
    assert dp < 1e-6 and dr < 1e-9
    text = out.read_text()
    assert "# " in text and "base_link_inertia" in text and "tool0" in text  # base and tool reported


def test_ur_params_of_nominal_ur10_are_urs_defaults(tmp_path):
    segs, _ = _ur_read(export_ur_params(robots.get("ur10"), tmp_path / "ur10.yaml"))
    # ur_description config/ur10/default_kinematics.yaml (m, rad)
    ref = {"shoulder": (0, 0, 0.1273, 0, 0, 0), "upper_arm": (0, 0, 0, math.pi / 2, 0, 0),
           "forearm": (-0.612, 0, 0, 0, 0, 0), "wrist_1": (-0.5723, 0, 0.163941, 0, 0, 0),
           "wrist_2": (0, -0.1157, 0, math.pi / 2, 0, 0), "wrist_3": (0, 0.0922, 0, math.pi / 2, math.pi, math.pi)}
    for S, key in zip(segs, UR_SEGMENTS):
        x, y, z, r, p, yw = ref[key]
        np.testing.assert_allclose(S, _h(_rz(yw) @ _ry(p) @ _rx(r), (1000 * x, 1000 * y, 1000 * z)), atol=1e-9,
                                   err_msg=key)


def test_ur_params_turn_tilted_axes_to_local_z(tmp_path):
    chain = Chain.from_serial(robots.get("ur10")).with_errors(_errors(Chain.from_serial(robots.get("ur10")), seed=4))
    # the same geometry with every joint axis expressed in a rotated frame (axes no longer local z)
    rng = np.random.default_rng(0)
    B = []
    for _ in range(6):
        Q, _r = np.linalg.qr(rng.normal(size=(3, 3)))
        B.append(_h(Q * np.sign(np.linalg.det(Q))))
    prev = np.eye(4)
    origins = []
    for i in range(6):
        origins.append(prev.T @ chain.origins[i] @ B[i])
        prev = B[i]
    axes = [Bi[:3, :3].T @ np.array([0.0, 0, 1]) for Bi in B]
    tilted = Chain("tilted", np.array(origins), np.array(axes), offsets=chain.offsets, limits=chain.limits,
                   base=chain.base, tool=prev.T @ chain.tool)
    q = _q(chain)
    assert np.abs(tilted.fk(q) - chain.fk(q)).max() < 1e-9
    assert np.abs(tilted.axes - [0, 0, 1]).max() > 0.1
    out = export_ur_params(tilted, tmp_path / "t.yaml")
    segs, _ = _ur_read(out)
    res = ur_kinematics(tilted)
    T = res["base"] @ _ur_fk(segs, q) @ res["tool"]
    assert _frame_diff(T, chain.fk(q))[0] < 1e-6


UR_URDF_HEAD = """<?xml version="1.0"?>
<robot name="ur10">
  <link name="base_link"/><link name="base_link_inertia"/><link name="shoulder_link"/><link name="upper_arm_link"/>
  <link name="forearm_link"/><link name="wrist_1_link"/><link name="wrist_2_link"/><link name="wrist_3_link"/>
  <link name="flange"/><link name="tool0"/>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/><child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
"""


def test_ur_params_of_a_ur_urdf_read_at_base_link_give_the_files_segments(tmp_path):
    kin = {"shoulder": (0.0001, -0.0002, 0.1273, 0.0003, -0.0001, 0.0002),
           "upper_arm": (0.00002, 0.0, 0.0, 1.5707, 0.0004, 0.0001),
           "forearm": (-0.6121, 0.0003, 0.0002, 0.0001, 0.0, 0.0005),
           "wrist_1": (-0.5722, 0.0001, 0.16395, -0.0002, 0.0001, 0.0),
           "wrist_2": (0.0002, -0.1156, 0.0001, 1.5709, 0.0, 0.0003),
           "wrist_3": (0.0, 0.0921, 0.0, 1.5707, 3.1415, 3.1414)}
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint"]
    links = ["base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link"]
    body = ""
    for i, (jn, key) in enumerate(zip(names, UR_SEGMENTS)):
        x, y, z, r, p, yw = kin[key]
        body += (f'  <joint name="{jn}" type="revolute"><parent link="{links[i]}"/><child link="{links[i + 1]}"/>'
                 f'<origin xyz="{x} {y} {z}" rpy="{r} {p} {yw}"/><axis xyz="0 0 1"/>'
                 f'<limit lower="-6.28" upper="6.28" effort="1" velocity="1"/></joint>\n')
    body += ('  <joint name="wrist_3-flange" type="fixed"><parent link="wrist_3_link"/><child link="flange"/>'
             '<origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/></joint>\n'
             '  <joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/>'
             '<origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/></joint>\n</robot>\n')
    src = tmp_path / "ur10.urdf"
    src.write_text(UR_URDF_HEAD + body)
    chain = load_urdf(src, base_link="base_link", tip_link="tool0")
    res = ur_kinematics(chain)
    assert res["base_frame"] == "base_link"
    np.testing.assert_allclose(res["base_link"], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(res["tool"], np.eye(4), atol=1e-12)
    for S, key in zip(res["segments"], UR_SEGMENTS):
        x, y, z, r, p, yw = kin[key]
        np.testing.assert_allclose(S, _h(_rz(yw) @ _ry(p) @ _rx(r), (1000 * x, 1000 * y, 1000 * z)), atol=1e-9,
                                   err_msg=key)


def test_ur_params_need_six_revolute_joints(tmp_path):
    with pytest.raises(DataError, match="six revolute joints"):
        export_ur_params(robots.get("g3zi"), tmp_path / "g.yaml")


# --------------------------------------------------------------------------- parameter table


def test_parameter_table_of_a_chain_error_vector(tmp_path):
    chain = Chain.from_serial(robots.get("abb_irb120"))
    e = _errors(chain, seed=1)
    rows = parameter_table(chain, e, chain.layout, identified=chain.minimal_params("pose"))
    assert tuple(rows[0]) == PARAMETER_COLUMNS
    assert [r["name"] for r in rows] == chain.param_names()
    by = {r["name"]: r for r in rows}
    i = chain.layout.index("j2_rx")
    assert by["j2_rx"]["unit"] == "deg" and by["j2_rx"]["calibrated"] == pytest.approx(math.degrees(e[i]))
    assert by["j2_x"]["unit"] == "mm" and by["j2_x"]["difference"] == pytest.approx(e[chain.layout.index("j2_x")])
    assert by["j2_x"]["identified"] and not by["j2_z"]["identified"]
    out = export_parameters_csv(rows, tmp_path / "parameters.csv")
    with open(out, newline="") as fh:
        back = list(csv.DictReader(fh))
    assert tuple(back[0]) == PARAMETER_COLUMNS and len(back) == chain.n_params
    assert float(back[i]["calibrated"]) == pytest.approx(math.degrees(e[i]), rel=1e-11)


def test_parameter_table_of_serial_robots():
    nominal = robots.get("ur10")
    cal = nominal.replace(dh=nominal.dh + np.array([1e-3, 0.2, -0.1, 2e-3]), tool=np.array([0.0, 0.0, 80.0]))
    rows = {r["name"]: r for r in parameter_table(nominal, cal)}
    assert rows["theta2"]["unit"] == "deg" and rows["theta2"]["difference"] == pytest.approx(math.degrees(1e-3))
    assert rows["a2"]["nominal"] == pytest.approx(-612.0) and rows["a2"]["calibrated"] == pytest.approx(-612.1)
    assert rows["tool_z"]["difference"] == pytest.approx(80.0)
    with pytest.raises(DataError, match="error vector"):
        parameter_table(Chain.from_serial(nominal), Chain.from_serial(cal))


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_general_urdf_chain_fits_a_table_for_positions(convention, tmp_path):
    chain = load_urdf(ARM, tip_link="tool")  # tilted axes, a prismatic joint, a general tool frame
    cal = chain.with_errors(_errors(chain, seed=9))
    with pytest.raises(DataError, match="tool orientation is not expressible"):
        fit_dh(cal, convention=convention)
    robot = load_robot_file(export_dh(cal, tmp_path / "arm.yaml", convention=convention, position_only=True))
    q = _q(cal)
    dp = float(np.linalg.norm(robot.position(q) - cal.position(q), axis=1).max())
    print(f"ARM {convention}: position-only table max difference {dp:.3g} mm")
    assert dp < 1e-6
