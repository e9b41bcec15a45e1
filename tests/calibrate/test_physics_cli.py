"""`robocal calibrate --compliance / --thermal`, the runner's payload and temperature columns, export and correct."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.calibrate import load_calibration
from robocal.calibrate.runner import run_calibration
from robocal.cli import app
from robocal.errors import DataError
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

runner = CliRunner()


@pytest.fixture(scope="module")
def loaded_file(tmp_path_factory):
    """An IRB 120 twin measured with three payloads and a warm-up, as a tracker file with payload and temperature."""
    r = get("abb_irb120")
    tw = make_twin(r, compliance=1e-5, payload_kg=0.0, com_fraction=[0.5, 0.4, 0.6, 0.35, 0.5, 0.6], seed=0)
    n = 300
    q = sample_joints(r, n, seed=1, margin=0.05)
    mp = np.random.default_rng(0).choice([0.0, 1.5, 3.0], n)
    T = 20.0 + 12.0 * (1.0 - np.exp(-np.linspace(0.0, 1.0, n) / 0.3))
    y = np.concatenate([tw.measure(q[i:i + 1], payload_kg=mp[i], temperature=T[i] - 20.0, seed=i) for i in range(n)])
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i + 1}" for i in range(6)])
    df[["x", "y", "z"]] = y
    df["load"] = mp
    df["temp_c"] = T
    path = tmp_path_factory.mktemp("phys") / "loaded.csv"
    df.to_csv(path, index=False)
    return path, tw, df


def test_calibrate_cli_identifies_compliance_and_thermal_from_columns(loaded_file, tmp_path):
    path, tw, df = loaded_file
    out = tmp_path / "cal"
    r = runner.invoke(app, ["calibrate", str(path), "--measurement", "position", "--compliance", "--payload-col", "load",
                            "--backlash", "--thermal", "--temperature-col", "temp_c", "--out", str(out), "--no-report"],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "compliance_j2" in r.output and "thermal_ppm_per_k" in r.output and "backlash_j2" in r.output
    res = json.loads((out / "results.json").read_text())
    ph = res["physics"]["parameters"]
    assert ph["compliance_j2"] == pytest.approx(10.0, rel=0.15) and ph["thermal_ppm_per_k"] == pytest.approx(12.0, rel=0.2)
    assert "compliance_j1" in res["physics"]["fixed"]
    assert res["config"]["payload_col"] == "load" and res["config"]["compliance"] is True
    # held out: the physical model is near the 0.035 mm noise; the nominal robot is far off
    assert res["held_out"]["calibrated"]["rmse"] < 0.05 < 0.5 < res["held_out"]["nominal"]["rmse"]
    params = pd.read_csv(out / "parameters.csv")
    row = params.set_index("name").loc["compliance_j2"]
    assert row["unit"] == "urad/Nm" and row["group"] == "compliance" and row["ci95_low"] < row["calibrated"] < row["ci95_high"]
    assert params.set_index("name").loc["thermal_ppm_per_k", "unit"] == "ppm/K"
    resid = pd.read_csv(out / "residuals.csv")
    np.testing.assert_allclose(resid["payload_kg"], df["load"])  # inputs for a learned stage
    np.testing.assert_allclose(resid["temperature"], df["temp_c"])
    cal = load_calibration(out / "calibration.json")
    q = np.deg2rad(df[[f"q{i + 1}" for i in range(6)]].to_numpy()[:20])
    e = tw.true_values(q, payload_kg=8.0, temperature=10.0) - cal.predict(q, payload_kg=8.0, temperature=30.0)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.05  # an unseen payload and temperature
    # the kinematic model exports as before; the physics is in the parameter CSV
    r = runner.invoke(app, ["export", str(out), "--format", "csv", "--out", str(tmp_path / "p.csv")])
    assert r.exit_code == 0, r.output
    assert "compliance_j3" in (tmp_path / "p.csv").read_text()
    r = runner.invoke(app, ["export", str(out), "--format", "dh", "--out", str(tmp_path / "dh.yaml")])
    assert r.exit_code == 0, r.output
    # payload and temperature are inputs a learned stage can take, from the same residuals.csv
    r = runner.invoke(app, ["compensate", "fit", str(out / "residuals.csv"), "--inputs",
                            "q1,q2,q3,q4,q5,q6,payload_kg,temperature", "--model", "mlp", "--epochs", "5",
                            "--out", str(tmp_path / "comp")])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "comp" / "fit.json").read_text())["inputs"][-2:] == ["payload_kg", "temperature"]
    # the HTML report evaluates the saved calibration without knowing the payloads: nothing is left out
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert "compliance_j2" in html and "could not be evaluated" not in html


@pytest.mark.parametrize("args, match", [
    (["--payload-col", "load"], "--compliance"),
    (["--compliance"], "payload"),
    (["--thermal"], "temperature"),
    (["--backlash"], "--compliance"),
    (["--compliance", "--payload-col", "nope"], "nope"),
])
def test_calibrate_cli_physics_options_fail_clearly(loaded_file, tmp_path, args, match):
    path, _, _ = loaded_file
    r = runner.invoke(app, ["calibrate", str(path), "--measurement", "position", *args, "--out", str(tmp_path / "o"),
                            "--no-report"], env={"COLUMNS": "200"})
    assert r.exit_code != 0
    assert match in r.output, r.output


def test_runner_names_nan_payload_and_temperature_rows(loaded_file, tmp_path):
    path, _, df = loaded_file
    bad = df.copy()
    bad.loc[[4, 9], "load"] = np.nan
    bad.loc[7, "temp_c"] = np.nan
    p = tmp_path / "bad.csv"
    bad.to_csv(p, index=False)
    with pytest.raises(DataError, match=r"column 'load' has 2 at file line\(s\) 6, 11"):
        run_calibration(p, measurement="position", out=tmp_path / "a", compliance=True, payload_col="load")
    with pytest.raises(DataError, match=r"column 'temp_c' has 1 at file line\(s\) 9"):
        run_calibration(p, measurement="position", out=tmp_path / "b", thermal=True, temperature_col="temp_c")
    assert not (tmp_path / "a" / "calibration.json").exists()  # nothing half-written


def test_fleet_row_with_physics_columns_equals_calibrate(loaded_file, tmp_path):
    """A manifest row's physics columns go through the options function `robocal calibrate` uses: same numbers."""
    path, _, _ = loaded_file
    (tmp_path / "fleet.csv").write_text("name,robot,data,measurement,compliance,payload_col,payload_com,thermal,"
                                        f"temperature_col\ncell,abb_irb120,{path},position,true,load,\"0,0,0\",true,"
                                        "temp_c\n")
    r = runner.invoke(app, ["fleet", str(tmp_path / "fleet.csv"), "--out", str(tmp_path / "fleet")],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["calibrate", str(path), "--measurement", "position", "--compliance", "--payload-col",
                            "load", "--payload-com", "0,0,0", "--thermal", "--temperature-col", "temp_c", "--out",
                            str(tmp_path / "one"), "--no-report"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    fleet = json.loads((tmp_path / "fleet" / "cell" / "results.json").read_text())
    one = json.loads((tmp_path / "one" / "results.json").read_text())
    assert fleet["held_out"] == one["held_out"] and fleet["physics"] == one["physics"]
    assert fleet["physics"]["parameters"]["compliance_j2"] > 0 and fleet["config"]["payload_col"] == "load"


@pytest.mark.parametrize("kw, match", [
    ({"bounds": "5"}, "bounds .*'MM,DEG'"),
    ({"compliance": True, "payload_kg": 1.0, "payload_com": "1,2"}, "payload_com .*X,Y,Z"),
    ({"compliance": True, "payload_kg": -1.0}, "payload_kg .*>= 0"),
    ({"temperature_col": "t"}, "needs thermal"),
    ({"columns": "q1:J1"}, "CANONICAL=FILE_COLUMN"),
])
def test_calibration_options_name_the_option(kw, match):
    from robocal.calibrate.runner import calibration_options

    with pytest.raises(DataError, match=match):
        calibration_options(**kw)
    ok = calibration_options(bounds="5,2", run_from="q3,q4", columns="q1=J1 L=wire")
    assert ok["bounds"] == (5.0, 2.0) and ok["run_from"] == ["q3", "q4"] and ok["columns"] == {"q1": "J1", "L": "wire"}
