"""robocal fleet: 20 simulated robots (twins with different errors) in one manifest; the per-robot numbers equal
20 single `robocal calibrate` runs."""

import csv
import json

import pytest
from typer.testing import CliRunner

from robocal.cli import app
from robocal.errors import DataError
from robocal.parallel import read_manifest
from robocal.simulate import simulate_dataset

runner = CliRunner()
N_ROBOTS = 20


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    """20 IRB 120 twins, each with its own DH errors (seed i), 40 tracker positions each."""
    root = tmp_path_factory.mktemp("fleet")
    rows = []
    for i in range(N_ROBOTS):
        simulate_dataset("abb_irb120", n=40, measurement="position", out_dir=root / "data" / f"r{i:02d}",
                         dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=0.02, seed=100 + i)
        rows.append({"name": f"cell{i:02d}", "robot": "abb_irb120", "data": f"data/r{i:02d}/data.csv",
                     "measurement": "position", "seed": str(i % 3), "bounds": "box" if i % 5 == 0 else ""})
    with open(root / "fleet.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return root, rows


def test_fleet_equals_single_calibrate_runs(twins):
    root, rows = twins
    out = root / "out"
    r = runner.invoke(app, ["fleet", str(root / "fleet.csv"), "--out", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())
    assert res["n_robots"] == res["n_ok"] == N_ROBOTS
    with open(out / "summary.csv") as fh:
        summary = list(csv.DictReader(fh))
    assert [s["name"] for s in summary] == [row["name"] for row in rows]
    for row, rec, srow in zip(rows, res["robots"], summary):
        assert (out / row["name"] / "calibration.json").is_file() and (out / row["name"] / "results.json").is_file()
        single = root / "single" / row["name"]
        args = ["calibrate", str(root / row["data"]), "--robot", "abb_irb120", "--measurement", "position",
                "--seed", row["seed"], "--out", str(single), "--no-report"]
        if row["bounds"]:
            args += ["--bounds", row["bounds"]]
        s = runner.invoke(app, args, env={"COLUMNS": "200"})
        assert s.exit_code == 0, s.output
        one = json.loads((single / "results.json").read_text())
        mine = json.loads((out / row["name"] / "results.json").read_text())
        assert rec["held_out"] == one["held_out"]  # the same numbers, exactly
        assert rec["calibrated_rmse"] == one["held_out"]["calibrated"]["rmse"]
        assert float(srow["calibrated_rmse"]) == pytest.approx(one["held_out"]["calibrated"]["rmse"], rel=1e-12)
        for k in ("errors", "identified", "parameters", "uncertainty", "config", "table"):
            assert mine[k] == one[k], (row["name"], k)
    # the twins differ, and so do their calibrations
    assert len({round(rec["calibrated_rmse"], 9) for rec in res["robots"]}) == N_ROBOTS
    # a rerun finds every robot stored and recomputes none
    r2 = runner.invoke(app, ["fleet", str(root / "fleet.csv"), "--out", str(out)], env={"COLUMNS": "200"})
    assert r2.exit_code == 0 and json.loads((out / "results.json").read_text())["robots"] == res["robots"]


def test_fleet_reports_a_failing_row_and_goes_on(twins, tmp_path):
    root, rows = twins
    bad = tmp_path / "bad.csv"
    bad.write_text("name,robot,data,measurement\n"
                   f"good,abb_irb120,{root / rows[0]['data']},position\n"
                   f"broken,abb_irb120,{root / rows[1]['data']},distance\n")
    r = runner.invoke(app, ["fleet", str(bad), "--out", str(tmp_path / "o")], env={"COLUMNS": "200"})
    assert r.exit_code == 2
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert [x["status"] for x in res["robots"]] == ["ok", "failed"] and "L" in res["robots"][1]["error"]
    assert "broken" in r.output


def test_manifest_errors_name_row_and_column(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("robot,data,sed\nabb_irb120,x.csv,1\n")
    with pytest.raises(DataError, match=r"unknown column\(s\) \['sed'\]"):
        read_manifest(p)
    p.write_text("robot,data,seed\nabb_irb120,x.csv,one\n")
    with pytest.raises(DataError, match="row 1, column 'seed': 'one' is not a int"):
        read_manifest(p)
    p.write_text("name,robot,data\na,abb_irb120,x.csv\na,abb_irb120,y.csv\n")
    with pytest.raises(DataError, match="share the name 'a'"):
        read_manifest(p)
    p.write_text("name,robot,data\na,abb_irb120,\n")
    with pytest.raises(DataError, match="'data' is required"):
        read_manifest(p)
