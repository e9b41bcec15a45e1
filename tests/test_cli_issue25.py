"""Command line of real cells (issue 25, items 4, 5, 7): orientation formats, length units, simulate's links,
CLI flags in messages, ';' CSVs, duplicate rows, wrapped angle residuals."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.cli import app, cli_message

runner = CliRunner()
ENV = {"COLUMNS": "200"}


@pytest.fixture(scope="module")
def pose_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = runner.invoke(app, ["simulate", "--measurement", "pose", "--n", "60", "--out", str(d / "s"),
                            "--orientation", "quaternion", "--seed", "2"], env=ENV)
    assert r.exit_code == 0, r.output
    return d / "s" / "data.csv"


def test_simulate_writes_the_orientation_format_and_calibrate_reads_it(pose_csv, tmp_path):
    df = pd.read_csv(pose_csv)
    assert {"qw", "qx", "qy", "qz"} <= set(df.columns) and "rx" not in df.columns
    r = runner.invoke(app, ["calibrate", str(pose_csv), "--measurement", "pose", "--orientation", "quaternion",
                            "--out", str(tmp_path / "c"), "--no-report", "--stages", "geometric"], env=ENV)
    assert r.exit_code == 0, r.output
    assert "rotation weight:" in r.output
    res = json.loads((tmp_path / "c" / "results.json").read_text())
    assert res["config"]["orientation"] == "quaternion"
    assert res["rotation_weight"]["mm_per_rad"] > 0 and res["rotation_weight"]["iterations"]
    ho = pd.read_csv(tmp_path / "c" / "held_out.csv")
    ang = [c for c in ho.columns if c.endswith(("residual_rx", "residual_ry", "residual_rz"))]
    assert len(ang) == 6 and float(ho[ang].abs().to_numpy().max()) <= 180.0
    rs = pd.read_csv(tmp_path / "c" / "residuals.csv")
    assert float(rs[[c for c in rs.columns if c.startswith("residual_r")]].abs().to_numpy().max()) <= 180.0


def test_wrong_orientation_format_names_the_flag(pose_csv, tmp_path):
    r = runner.invoke(app, ["calibrate", str(pose_csv), "--measurement", "pose", "--out", str(tmp_path / "c"),
                            "--no-report"], env=ENV)
    assert r.exit_code == 2 and "--orientation quaternion" in r.output and "Traceback" not in r.output


def _sim(tmp_path, measurement="position", extra=()):
    r = runner.invoke(app, ["simulate", "--measurement", measurement, "--n", "60", "--out", str(tmp_path / "s"),
                            *extra], env=ENV)
    assert r.exit_code == 0, r.output
    return tmp_path / "s" / "data.csv"


def test_metres_read_as_mm_stop_with_the_flag(tmp_path):
    df = pd.read_csv(_sim(tmp_path))
    df[["x", "y", "z"]] /= 1000.0
    p = tmp_path / "metres.csv"
    df.to_csv(p, index=False)
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "position", "--out", str(tmp_path / "c"),
                            "--no-report", "--stages", "geometric"], env=ENV)
    assert r.exit_code == 2 and "--length-unit m" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "position", "--length-unit", "m",
                            "--out", str(tmp_path / "c2"), "--no-report", "--stages", "geometric"], env=ENV)
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "c2" / "results.json").read_text())["table"][1]["rmse"] > 1e-3


def test_distances_in_metres_stop(tmp_path):
    df = pd.read_csv(_sim(tmp_path, "distance"))
    df["L"] /= 1000.0
    p = tmp_path / "wire_m.csv"
    df.to_csv(p, index=False)
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "distance", "--out", str(tmp_path / "c"),
                            "--no-report"], env=ENV)
    assert r.exit_code == 2 and "--length-unit m" in r.output and "Traceback" not in r.output


def test_orientation_radians_declared_as_degrees_stop(tmp_path):
    df = pd.read_csv(_sim(tmp_path, "pose"))
    df[["rx", "ry", "rz"]] = np.deg2rad(df[["rx", "ry", "rz"]])
    p = tmp_path / "rad.csv"
    df.to_csv(p, index=False)
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "pose", "--out", str(tmp_path / "c"),
                            "--no-report"], env=ENV)
    assert r.exit_code == 2 and "--angle-unit rad" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "pose", "--orientation-unit", "rad",
                            "--out", str(tmp_path / "c2"), "--no-report", "--stages", "geometric"], env=ENV)
    assert r.exit_code == 0, r.output


def test_semicolon_csv_with_decimal_commas_is_read(tmp_path):
    src = _sim(tmp_path)
    df = pd.read_csv(src)
    p = tmp_path / "eu.csv"
    df.to_csv(p, index=False, sep=";", decimal=",")
    assert "," in p.read_text().splitlines()[1]
    from robocal.data import read_table

    back = read_table(p, angle_columns=())
    assert np.allclose(back[list(df.columns)].to_numpy(float), df.to_numpy(float))
    r = runner.invoke(app, ["calibrate", str(p), "--measurement", "position", "--out", str(tmp_path / "c"),
                            "--no-report", "--stages", "geometric", "--split", "none"], env=ENV)
    assert r.exit_code == 0, r.output


def test_unrecognised_separator_is_named(tmp_path):
    from robocal.data import read_table
    from robocal.errors import DataError

    p = tmp_path / "odd.csv"
    p.write_text("q1#q2\n1#2\n")
    with pytest.raises(DataError, match="separator"):
        read_table(p, required=["q1"])


def test_duplicate_rows_are_warned_about_with_line_numbers(tmp_path):
    from robocal.data import read_table
    from robocal.data.readers import DuplicateRowsWarning

    p = tmp_path / "d.csv"
    p.write_text("q1,q2,L\n1,2,3\n4,5,6\n1,2,3\n7,8,9\n4,5,6\n")
    with pytest.warns(DuplicateRowsWarning, match=r"file line\(s\) 4, 6"):
        read_table(p)


def test_simulate_takes_base_and_tip_links(tmp_path):
    rev = ('<joint name="{n}" type="revolute"><parent link="{p}"/><child link="{c}"/><origin xyz="{x} 0 0.1" '
           'rpy="0 0 0"/><axis xyz="0 {a} 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
    links = "".join(f'<link name="{n}"/>' for n in ("base", "l1", "l2", "l3", "tool", "side"))
    joints = "".join(rev.format(n=n, p=p, c=c, x=x, a=a) for n, p, c, x, a in (
        ("j1", "base", "l1", 0.0, 0), ("j2", "l1", "l2", 0.3, 1), ("j3", "l2", "l3", 0.25, 1),
        ("j4", "l3", "tool", 0.1, 0), ("js", "l1", "side", 0.05, 0)))
    u = tmp_path / "branch.urdf"
    u.write_text(f'<?xml version="1.0"?><robot name="b">{links}{joints}</robot>')
    pytest.importorskip("yourdfpy")
    r = runner.invoke(app, ["simulate", "--robot", str(u), "--n", "20", "--out", str(tmp_path / "no")], env=ENV)
    assert r.exit_code == 2 and "--tip-link" in r.output and "tip_link=" not in r.output
    r = runner.invoke(app, ["simulate", "--robot", str(u), "--tip-link", "tool", "--n", "20",
                            "--out", str(tmp_path / "s")], env=ENV)
    assert r.exit_code == 0, r.output
    assert {"q1", "q4"} <= set(pd.read_csv(tmp_path / "s" / "data.csv").columns)


def test_messages_name_cli_flags():
    assert cli_message("pass tip_link= one of the candidate tip links") == "pass --tip-link one of the candidate tip links"
    assert "--bounds box" in cli_message("a search box (bounds='box'; --bounds box)")
    assert "bounds=" not in cli_message("a search box (bounds='box'; --bounds box)")
    m = cli_message("Pass position_only=True to keep the positions only, or export a URDF (export_urdf)")
    assert "--position-only" in m and "--format urdf" in m and "position_only" not in m
    m = cli_message("Pass --angle-unit deg (angle_unit='deg'); pass --no-unit-check (unit_check=False in Python).")
    assert m == "Pass --angle-unit deg; pass --no-unit-check."
    m = cli_message("Rename them or map them with --col CANONICAL=FILE_COLUMN (columns={'q1': 'J1'} in Python).")
    assert "--col" in m and "columns=" not in m


def test_missing_column_message_names_col(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("J1,J2,J3,J4,J5,J6,L\n" + "\n".join(",".join(str(v) for v in np.arange(7) * k) for k in range(1, 6)))
    r = runner.invoke(app, ["calibrate", str(p), "--out", str(tmp_path / "c"), "--no-report"], env=ENV)
    assert r.exit_code == 2 and "--col" in r.output and "column mapping" not in r.output
