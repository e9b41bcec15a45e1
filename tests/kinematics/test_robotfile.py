"""Robot files: shipped catalog files, round trips in every unit, and every refused input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from robocal import robots
from robocal.errors import DataError, ModelFileError, UnknownNameError
from robocal.kinematics import Chain, DeltaRobot, SerialRobot, catalog
from robocal.kinematics.robotfile import (
    catalog_dir,
    catalog_file,
    export_catalog,
    load_robot_file,
    robot_to_text,
    save_robot_file,
)

SERIAL = [n for n in catalog.names() if n != "delta"]


def _q(robot, n=1000, seed=0):
    lim = np.clip(robot.limits, -3000.0, 3000.0)
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n, robot.n_joints))


def _write(tmp_path, text, name="robot.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------
# the shipped catalog files
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", catalog.names())
def test_shipped_file_equals_catalog_robot(name):
    p = catalog_file(name)
    assert p.parent == catalog_dir() and p.name == f"{name}.yaml"
    ref = catalog.get(name)
    got = load_robot_file(p)
    assert type(got) is type(ref)
    if isinstance(ref, SerialRobot):
        q = _q(ref)
        assert np.abs(got.fk(q) - ref.fk(q)).max() < 1e-9
        np.testing.assert_array_equal(got.dh, ref.dh)
        np.testing.assert_array_equal(got.limits, ref.limits)
        assert got.joint_types == ref.joint_types and got.convention == ref.convention
        assert got.name == ref.name and got.description == ref.description
        # through robots.get with the path, and as a general chain
        assert np.abs(robots.get(str(p)).position(q) - ref.position(q)).max() < 1e-9
        ch = robots.get(p, as_chain=True)
        assert isinstance(ch, Chain) and np.abs(ch.fk(q) - ref.fk(q)).max() < 1e-9
    else:
        assert isinstance(got, DeltaRobot)
        for k in ("R", "r", "La", "Lb"):
            assert getattr(got, k) == getattr(ref, k)
        np.testing.assert_array_equal(got.phi, ref.phi)
        np.testing.assert_array_equal(got.limits, ref.limits)
        assert got.workspace == ref.workspace
        th = np.random.default_rng(1).uniform(-0.5, 1.2, size=(200, 3))
        a, b = got.fk(th), ref.fk(th)
        assert np.array_equal(np.isnan(a), np.isnan(b)) and np.nanmax(np.abs(a - b)) < 1e-9


def test_shipped_files_are_up_to_date(tmp_path):
    written = export_catalog(tmp_path)
    assert sorted(p.name for p in written) == sorted(f"{n}.yaml" for n in catalog.names())
    for p in written:
        shipped = catalog_dir() / p.name
        assert shipped.read_text() == p.read_text(), (
            f"{shipped} is stale; run: python -m robocal.kinematics.export_catalog"
        )


def test_catalog_names_still_win_and_unknown_names_list_files():
    assert isinstance(robots.get("ur10"), SerialRobot)
    with pytest.raises(UnknownNameError, match="robot file path"):
        robots.get("ur11")
    with pytest.raises(UnknownNameError, match="shipped: abb_irb120"):
        catalog_file("nope")


# ---------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("units", [("deg", "mm"), ("rad", "mm"), ("deg", "m"), ("rad", "cm")])
@pytest.mark.parametrize("suffix", [".yaml", ".csv"])
def test_dh_tables_round_trip_in_any_declared_units(tmp_path, units, suffix):
    au, lu = units
    for name in SERIAL:
        ref = catalog.get(name)
        p = save_robot_file(ref, tmp_path / f"{name}{suffix}", angle_unit=au, length_unit=lu)
        text = p.read_text()
        assert f"angle_unit: {au}" in text and f"length_unit: {lu}" in text
        got = load_robot_file(p)
        q = _q(ref, 200)
        assert np.abs(got.fk(q) - ref.fk(q)).max() < 1e-9
        np.testing.assert_allclose(got.limits, ref.limits, rtol=1e-15, atol=0)
        assert got.joint_types == ref.joint_types


def test_mdh_with_base_and_tool_round_trips(tmp_path):
    ref = catalog.get("abb_irb120").to_mdh()
    from robocal.kinematics import pose_to_matrix

    ref = ref.replace(base=pose_to_matrix([100.0, -50.0, 20.0, 0.01, -0.02, 0.3]), tool=np.array([1.0, 2.0, 150.0]),
                      name="irb120_mdh")
    p = save_robot_file(ref, tmp_path / "m.yml", length_unit="m")
    got = load_robot_file(p)
    assert got.convention == "mdh"
    q = _q(ref)
    assert np.abs(got.fk(q) - ref.fk(q)).max() < 1e-9
    with pytest.raises(DataError, match="CSV table holds no base or tool"):
        save_robot_file(ref, tmp_path / "m.csv")


def test_chain_round_trips_as_transform_sequence(tmp_path):
    ref = Chain.from_serial(catalog.get("g3zi")).replace(name="g3zi_chain")
    for lu in ("mm", "m"):
        p = save_robot_file(ref, tmp_path / f"c_{lu}.yaml", length_unit=lu)
        got = load_robot_file(p)
        assert isinstance(got, Chain) and got.joint_names == ref.joint_names
        q = _q(ref)
        assert np.abs(got.fk(q) - ref.fk(q)).max() < 1e-9
        np.testing.assert_allclose(got.limits, ref.limits, rtol=1e-15)


def test_handwritten_ets_file_in_degrees_equals_from_ets(tmp_path):
    p = _write(tmp_path, """
kind: ets
name: two_link
angle_unit: deg
length_unit: m
elements:
  - {type: tz, value: 0.29}
  - {type: rz, joint: j1, limits: [-170, 170], offset: 10}
  - {type: origin, xyz: [0.1, 0, 0.05], rpy: [90, 0, 0]}
  - [rz, j2]
  - {type: prismatic, joint: j3, axis: [1, 0, 0], limits: [0, 0.5]}
  - {type: rx, value: -90}
tool: {xyz: [0, 0, 0.072], rpy: [0, 0, 45]}
""")
    got = load_robot_file(p)
    d = math.pi / 180
    ref = Chain.from_ets([
        {"type": "tz", "value": 290.0},
        {"type": "rz", "joint": "j1", "limits": [-170 * d, 170 * d], "offset": 10 * d},
        {"type": "origin", "xyz": [100.0, 0, 50.0], "rpy": [90 * d, 0, 0]},
        ("rz", "j2"),
        {"type": "prismatic", "joint": "j3", "axis": [1, 0, 0], "limits": [0, 500.0]},
        {"type": "rx", "value": -90 * d},
        {"type": "origin", "xyz": [0, 0, 72.0], "rpy": [0, 0, 45 * d]},
    ])
    assert got.joint_types == "RRP"
    np.testing.assert_allclose(got.limits, ref.limits, rtol=1e-15)
    q = np.column_stack([np.linspace(-2, 2, 50), np.linspace(1, -1, 50), np.linspace(0, 500, 50)])
    assert np.abs(got.fk(q) - ref.fk(q)).max() < 1e-9


def test_csv_with_units_in_column_names(tmp_path):
    p = _write(tmp_path, """# kind: dh
theta [deg],d (mm),a_mm,alpha_deg,type,lower,upper
0,290,0,-90,R,-165,165
-90,0,270,0,R,,
0,100,0,0,P,0,
""", "t.csv")
    got = load_robot_file(p)
    assert got.name == "t" and got.joint_types == "RRP"
    np.testing.assert_array_equal(got.dh[1], [np.deg2rad(-90), 0, 270, 0])
    np.testing.assert_array_equal(got.limits[1], [-math.pi, math.pi])  # both empty: the default
    np.testing.assert_array_equal(got.limits[2], [0.0, math.inf])  # one empty: unbounded that side


def test_delta_file_round_trips(tmp_path):
    ref = catalog.get("delta").replace(La=410.0)
    got = load_robot_file(save_robot_file(ref, tmp_path / "d.yaml", angle_unit="rad", length_unit="m"))
    assert got.La == pytest.approx(410.0, abs=1e-12) and got.workspace.radius == pytest.approx(300.0, abs=1e-12)


# ---------------------------------------------------------------------------
# refused inputs
# ---------------------------------------------------------------------------

_GOOD = """kind: dh
name: t
angle_unit: deg
length_unit: mm
joints:
  - {theta: 0, d: 290, a: 0, alpha: -90, type: R, limits: [-165, 165]}
  - {theta: -90, d: 0, a: 270, alpha: 0}
"""


def test_good_minimal_table_reads(tmp_path):
    r = load_robot_file(_write(tmp_path, _GOOD))
    assert r.n_joints == 2 and r.joint_types == "RR"
    np.testing.assert_array_equal(r.limits[1], [-math.pi, math.pi])


def test_angles_without_declared_unit_are_refused(tmp_path):
    with pytest.raises(DataError) as exc:
        load_robot_file(_write(tmp_path, _GOOD.replace("angle_unit: deg\n", "")))
    msg = str(exc.value)
    assert "angles" in msg and "no declared unit" in msg and "angle_unit" in msg
    csv_text = "# kind: dh\n# length_unit: mm\ntheta,d,a,alpha\n0,290,0,-90\n"
    with pytest.raises(DataError, match="angles .* no declared unit"):
        load_robot_file(_write(tmp_path, csv_text, "t.csv"))
    with pytest.raises(DataError, match="angles .* no declared unit"):
        load_robot_file(_write(tmp_path, "kind: ets\nlength_unit: mm\nelements: [[rz, j1]]\n"))


def test_lengths_without_declared_unit_and_unknown_units_are_refused(tmp_path):
    with pytest.raises(DataError, match="lengths .* no declared unit.*length_unit"):
        load_robot_file(_write(tmp_path, _GOOD.replace("length_unit: mm\n", "")))
    with pytest.raises(DataError, match="'furlong' is not a known unit"):
        load_robot_file(_write(tmp_path, _GOOD.replace("length_unit: mm", "length_unit: furlong")))


def test_conflicting_units_are_refused(tmp_path):
    csv_text = "# kind: dh\n# angle_unit: rad\n# length_unit: mm\ntheta_deg,d,a,alpha\n0,290,0,-90\n"
    with pytest.raises(DataError, match="conflicting units"):
        load_robot_file(_write(tmp_path, csv_text, "t.csv"))


def test_table_missing_columns_is_refused_naming_them(tmp_path):
    bad = _GOOD.replace("alpha: -90, ", "").replace(", alpha: 0", "")
    with pytest.raises(DataError) as exc:
        load_robot_file(_write(tmp_path, bad))
    assert "lacks the column(s) alpha" in str(exc.value)
    csv_text = "# kind: dh\n# angle_unit: deg\n# length_unit: mm\ntheta,a\n0,0\n"
    with pytest.raises(DataError, match="lacks the column\\(s\\) d, alpha"):
        load_robot_file(_write(tmp_path, csv_text, "t.csv"))
    # one row missing a value
    with pytest.raises(DataError, match="joint row 2 lacks a"):
        load_robot_file(_write(tmp_path, _GOOD.replace("a: 270, ", "")))


def test_unknown_keys_columns_and_values_are_refused(tmp_path):
    with pytest.raises(DataError, match="'angle_units' \\(did you mean 'angle_unit'\\?\\)"):
        load_robot_file(_write(tmp_path, _GOOD.replace("length_unit: mm", "length_unit: mm\nangle_units: deg")))
    with pytest.raises(DataError, match="unknown key 'twist'"):
        load_robot_file(_write(tmp_path, _GOOD.replace("alpha: 0}", "alpha: 0, twist: 1}")))
    with pytest.raises(DataError, match="unknown column 'beta'"):
        load_robot_file(_write(tmp_path, "# kind: dh\n# angle_unit: deg\n# length_unit: mm\ntheta,d,a,alpha,beta\n",
                               "t.csv"))
    with pytest.raises(DataError, match="type must be R .* or P"):
        load_robot_file(_write(tmp_path, _GOOD.replace("type: R", "type: X")))
    with pytest.raises(DataError, match="expected a number"):
        load_robot_file(_write(tmp_path, _GOOD.replace("d: 290", "d: lots")))
    with pytest.raises(DataError, match="kind must be one of dh, mdh, ets, delta"):
        load_robot_file(_write(tmp_path, _GOOD.replace("kind: dh", "kind: scara")))
    with pytest.raises(DataError, match="# kind: dh"):
        load_robot_file(_write(tmp_path, "# angle_unit: deg\n# length_unit: mm\ntheta,d,a,alpha\n0,0,0,0\n", "t.csv"))


def test_bad_files_and_formats_are_refused(tmp_path):
    with pytest.raises(DataError, match="bare list"):
        load_robot_file(_write(tmp_path, "- [rz, j1]\n- {type: tz, value: 100}\n"))
    with pytest.raises(DataError, match="not valid YAML"):
        load_robot_file(_write(tmp_path, "kind: dh\njoints: [\n"))
    with pytest.raises(ModelFileError, match="version 9"):
        load_robot_file(_write(tmp_path, "format: robocal.robot\nversion: 9\n" + _GOOD))
    with pytest.raises(DataError, match="unknown suffix '.txt'"):
        load_robot_file(_write(tmp_path, _GOOD, "r.txt"))
    with pytest.raises(DataError, match="does not exist"):
        load_robot_file(tmp_path / "missing.yaml")
    with pytest.raises(DataError, match="URDF files only"):
        load_robot_file(_write(tmp_path, _GOOD), tip_link="tool0")
    with pytest.raises(DataError, match="needs R, r, La, Lb; missing Lb"):
        load_robot_file(_write(tmp_path, "kind: delta\nangle_unit: deg\nlength_unit: mm\nR: 200\nr: 50\nLa: 400\n"))
    with pytest.raises(DataError, match="save as .yaml, .yml or .csv"):
        save_robot_file(catalog.get("ur10"), tmp_path / "x.urdf")
    with pytest.raises(DataError, match="CSV files hold DH"):
        robot_to_text(Chain.from_serial(catalog.get("ur10")), fmt="csv")


def test_json_from_to_dict_reads(tmp_path):
    import json

    ref = catalog.get("heavy6")
    p = tmp_path / "h.json"
    p.write_text(json.dumps(ref.to_dict()))
    q = _q(ref, 100)
    assert np.abs(load_robot_file(p).fk(q) - ref.fk(q)).max() == 0.0
    p.write_text(json.dumps(Chain.from_serial(ref).to_dict()))
    assert np.abs(robots.get(str(p)).fk(q) - ref.fk(q)).max() < 1e-9


def test_shipped_files_are_package_data():
    files = sorted(Path(catalog_dir()).glob("*.yaml"))
    assert [f.stem for f in files] == sorted(catalog.names())


# ---------------------------------------------------------------------------
# link inertials in robot files (mass kg, com in the length unit)
# ---------------------------------------------------------------------------


def _inertials(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.5, 10.0, n), rng.normal(0.0, 80.0, (n, 3))])


@pytest.mark.parametrize("name", ["abb_irb120", "g3zi", "heavy6"])
def test_shipped_files_carry_the_catalog_inertials(name):
    ref = catalog.get(name)
    got = load_robot_file(catalog_file(name))
    assert ref.inertials is not None
    np.testing.assert_array_equal(got.inertials, ref.inertials)
    assert "mass:" in catalog_file(name).read_text()
    ch = load_robot_file(catalog_file(name), as_chain=True)  # as a chain: centres moved into its link frames
    np.testing.assert_array_equal(ch.inertials, Chain.from_serial(ref).inertials)


@pytest.mark.parametrize("fmt", ["yaml", "csv"])
@pytest.mark.parametrize("length_unit", ["mm", "cm", "m"])
def test_dh_inertials_round_trip(tmp_path, fmt, length_unit):
    r = catalog.get("g3zi").replace(inertials=_inertials(7, 1))
    p = save_robot_file(r, tmp_path / f"r.{fmt}", length_unit=length_unit)
    text = p.read_text()
    assert ("mass,com_x,com_y,com_z" in text) if fmt == "csv" else ("com: [" in text)
    back = load_robot_file(p)
    np.testing.assert_array_equal(back.inertials[:, 0], r.inertials[:, 0])
    np.testing.assert_allclose(back.inertials[:, 1:], r.inertials[:, 1:], rtol=1e-15, atol=1e-12)
    np.testing.assert_array_equal(back.dh, r.dh)
    if length_unit == "m":  # the file holds metres: 1000x smaller numbers than the mm values
        assert f"{r.inertials[0, 1] / 1000.0:.6f}"[:7] in text
    # no inertials: no columns, no keys
    plain = save_robot_file(catalog.get("ur10").replace(inertials=None), tmp_path / f"u.{fmt}", length_unit=length_unit)
    text = plain.read_text()
    assert "mass:" not in text and "mass,com_x" not in text and load_robot_file(plain).inertials is None


def test_ets_inertials_round_trip(tmp_path):
    ch = Chain.from_serial(catalog.get("abb_irb120").replace(inertials=_inertials(6, 2)))
    for lu in ("mm", "m"):
        back = load_robot_file(save_robot_file(ch, tmp_path / f"c_{lu}.yaml", length_unit=lu))
        assert isinstance(back, Chain)
        np.testing.assert_allclose(back.inertials, ch.inertials, rtol=1e-15, atol=1e-12)
    assert load_robot_file(save_robot_file(Chain.from_serial(catalog.get("ur10").replace(inertials=None)),
                                       tmp_path / "u.yaml")).inertials is None


_HEAD = "kind: dh\nname: two\nangle_unit: deg\nlength_unit: m\njoints:\n"


def test_dh_yaml_inertials_read_in_the_files_length_unit(tmp_path):
    text = _HEAD + ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 6.5, com: [0.01, -0.02, 0.03]}\n"
                    "  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 2, com_x: -0.2, com_y: 0, com_z: 0.005}\n")
    r = load_robot_file(_write(tmp_path, text))
    np.testing.assert_allclose(r.inertials, [[6.5, 10.0, -20.0, 30.0], [2.0, -200.0, 0.0, 5.0]], rtol=1e-15)


@pytest.mark.parametrize("rows, match", [
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 6.5, com: [0, 0, 0]}\n  - {theta: 0, d: 0, a: 0.4, alpha: 0}\n",
     r"given for joint row\(s\) \[1\] but not for \[2\]"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 6.5}\n  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 1}\n",
     r"joint row 1: 'mass' without a centre of mass"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, com: [0, 0, 0]}\n  - {theta: 0, d: 0, a: 0.4, alpha: 0}\n",
     r"joint row 1: a centre of mass without 'mass'"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: -1, com: [0, 0, 0]}\n"
     "  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 1, com: [0, 0, 0]}\n", r"negative mass.*link\(s\) \[1\]"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 1, com: [0, .nan, 0]}\n"
     "  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 1, com: [0, 0, 0]}\n", r"joint row 1 com: NaN"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 1, com: [0, 0]}\n"
     "  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 1, com: [0, 0, 0]}\n", r"com must be \[x, y, z\]"),
    ("  - {theta: 0, d: 0.3, a: 0, alpha: -90, mass: 1, com: [0, 0, 0], com_x: 1}\n"
     "  - {theta: 0, d: 0, a: 0.4, alpha: 0, mass: 1, com: [0, 0, 0]}\n", r"not both"),
])
def test_bad_dh_yaml_inertials_are_refused(tmp_path, rows, match):
    p = _write(tmp_path, _HEAD + rows)
    with pytest.raises(DataError, match=match) as info:
        load_robot_file(p)
    assert str(p) in str(info.value)


def test_csv_inertial_columns_partial_rows_and_units(tmp_path):
    head = "# kind: dh\n# angle_unit: deg\n# length_unit: mm\n"
    ok = head + "theta,d,a,alpha,mass_kg,com_x,com_y,com_z\n0,290,0,-90,6,0,145,0\n0,0,270,0,7,-135,0,0\n"
    r = load_robot_file(_write(tmp_path, ok, "ok.csv"))
    np.testing.assert_array_equal(r.inertials, [[6, 0, 145, 0], [7, -135, 0, 0]])
    empty = head + "theta,d,a,alpha,mass,com_x,com_y,com_z\n0,290,0,-90,,,,\n0,0,270,0,,,,\n"
    assert load_robot_file(_write(tmp_path, empty, "empty.csv")).inertials is None  # empty columns: none
    partial = head + "theta,d,a,alpha,mass,com_x,com_y,com_z\n0,290,0,-90,6,0,145,0\n0,0,270,0,,,,\n"
    with pytest.raises(DataError, match=r"given for joint row\(s\) \[1\] but not for \[2\]"):
        load_robot_file(_write(tmp_path, partial, "partial.csv"))
    clash = head + "theta,d,a,alpha,mass,com_x [m],com_y,com_z\n0,290,0,-90,6,0,145,0\n0,0,270,0,7,0,0,0\n"
    with pytest.raises(DataError, match="conflicting units"):
        load_robot_file(_write(tmp_path, clash, "clash.csv"))
    grams = head + "theta,d,a,alpha,mass_deg,com_x,com_y,com_z\n0,290,0,-90,6,0,145,0\n0,0,270,0,7,0,0,0\n"
    with pytest.raises(DataError, match="masses are in kg"):
        load_robot_file(_write(tmp_path, grams, "grams.csv"))


def test_ets_file_inertials_all_or_none_and_on_joints_only(tmp_path):
    head = "kind: ets\nname: e\nangle_unit: deg\nlength_unit: m\nelements:\n"
    ok = head + ("  - [rz, j1, {mass: 3, com: [0.1, 0, 0]}]\n  - {type: tz, value: 0.3}\n"
                 "  - {type: revolute, joint: j2, axis: [0, 1, 0], mass: 1.5, com: [0, 0, 0.25]}\n")
    c = load_robot_file(_write(tmp_path, ok))
    np.testing.assert_allclose(c.inertials, [[3, 100, 0, 0], [1.5, 0, 0, 250]])
    partial = head + "  - [rz, j1, {mass: 3, com: [0.1, 0, 0]}]\n  - {type: tz, value: 0.3}\n  - [ry, j2]\n"
    with pytest.raises(DataError, match=r"given for joint element\(s\) \[1\] but not for \[2\]"):
        load_robot_file(_write(tmp_path, partial))
    on_const = head + "  - [rz, j1]\n  - {type: tz, value: 0.3, mass: 2, com: [0, 0, 0]}\n"
    with pytest.raises(DataError, match="belong on joint elements"):
        load_robot_file(_write(tmp_path, on_const))
