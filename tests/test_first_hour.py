"""A new user's first hour: unit mistakes stop, ordinary mistakes end as one line, output explains itself.

Each test here is one mistake or confusion a user met; each failed before the fix.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.cli import app
from robocal.data import load_robotcali, read_table
from robocal.errors import DataError, UnitsError

runner = CliRunner()
ENV = {"COLUMNS": "200"}
ROOT = Path(__file__).resolve().parents[1]


def _invoke(args):
    return runner.invoke(app, [str(a) for a in args], env=ENV)


def _err(r) -> str:
    return r.output  # stdout and stderr together


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A 120-pose position twin file in degrees, and the same poses in radians."""
    d = tmp_path_factory.mktemp("sim")
    r = _invoke(["simulate", "--n", 120, "--out", d])
    assert r.exit_code == 0, _err(r)
    df = pd.read_csv(d / "data.csv")
    rad = df.copy()
    for c in [f"q{i}" for i in range(1, 7)]:
        rad[c] = np.deg2rad(rad[c])
    rad.to_csv(d / "rad.csv", index=False)
    return d


@pytest.fixture
def wire_xlsx(tmp_path):
    """The README's my_wire.xlsx: J1..J6 in degrees, 'wire' in mm, no run column."""
    d = load_robotcali()
    df = pd.DataFrame(np.round(np.rad2deg(d.q), 1), columns=[f"J{i + 1}" for i in range(6)])
    df["wire"] = d.L
    p = tmp_path / "my_wire.xlsx"
    df.to_excel(p, index=False)
    return p


WIRE_COLS = [a for i in range(1, 7) for a in ("--col", f"q{i}=J{i}")] + ["--col", "L=wire"]


# ---------------------------------------------------------------- units
def test_radians_read_as_degrees_stop_with_the_flag_to_pass(sim, tmp_path):
    out = tmp_path / "c"
    r = _invoke(["calibrate", sim / "rad.csv", "--measurement", "position", "--out", out])
    assert r.exit_code == 2
    msg = _err(r)
    assert "look like radians" in msg and "--angle-unit rad" in msg and "--no-unit-check" in msg
    assert "q1 " in msg  # the range seen, per column
    assert not out.exists(), "a stopped run must leave no (empty) output folder"
    r = _invoke(["calibrate", sim / "rad.csv", "--measurement", "position", "--angle-unit", "rad", "--out", out])
    assert r.exit_code == 0, _err(r)


def test_degrees_read_as_radians_stop_once(sim, tmp_path):
    out = tmp_path / "c"
    r = _invoke(["calibrate", sim / "data.csv", "--measurement", "position", "--angle-unit", "rad", "--out", out])
    assert r.exit_code == 2
    msg = _err(r)
    assert "look like degrees" in msg and "--angle-unit deg" in msg
    assert msg.count("error:") == 1 and "UnitsWarning" not in msg
    assert not out.exists()


def test_unit_check_override(sim, tmp_path):
    r = _invoke(["calibrate", sim / "rad.csv", "--measurement", "position", "--no-unit-check", "--split", "none",
                 "--out", tmp_path / "c"])
    assert r.exit_code == 0, _err(r)  # the user said they know better; robocal obeys


def test_read_table_converts_joint_columns_by_default(tmp_path):
    p = tmp_path / "m.csv"
    pd.DataFrame({"q1": [10.0, 90.0], "q2": [0.0, 45.0], "L": [500.0, 501.0]}).to_csv(p, index=False)
    df = read_table(p, angle_unit="deg")  # no angle_columns: every q<k> column is an angle
    np.testing.assert_allclose(df["q1"], np.deg2rad([10.0, 90.0]))
    np.testing.assert_allclose(df["L"], [500.0, 501.0])
    df = read_table(p, angle_unit="deg", angle_columns=())  # explicit: convert nothing
    np.testing.assert_allclose(df["q1"], [10.0, 90.0])
    with pytest.raises(UnitsError, match="look like degrees"):
        read_table(p, angle_unit="rad")
    pd.DataFrame({"q1": [0.1, 0.5], "q2": [0.0, 1.0]}).to_csv(p, index=False)
    with pytest.raises(UnitsError, match="look like radians"):
        read_table(p, angle_unit="deg")
    # a joint that turns beyond 2 pi is fine in radians when its limits say so
    pd.DataFrame({"q6": [0.0, 6.9]}).to_csv(p, index=False)
    assert read_table(p, angle_unit="rad", angle_limits={"q6": (-6.98, 6.98)})["q6"].iloc[1] == 6.9
    with pytest.raises(UnitsError):
        read_table(p, angle_unit="rad")


# ---------------------------------------------------------------- one error path, output checked first
def test_out_under_a_file_fails_before_any_work(sim, tmp_path, monkeypatch):
    from robocal.calibrate import GeometricCalibrator

    def no_work(*a, **k):
        raise AssertionError("the calibration started although --out cannot be written")

    monkeypatch.setattr(GeometricCalibrator, "fit", no_work)
    blocker = tmp_path / "afile"
    blocker.write_text("keep me")
    for out in (blocker, blocker / "sub"):
        r = _invoke(["calibrate", sim / "data.csv", "--measurement", "position", "--out", out])
        assert r.exit_code == 2, _err(r)
        msg = _err(r)
        assert "--out" in msg and "file" in msg and "Traceback" not in msg
    assert blocker.read_text() == "keep me"


@pytest.mark.skipif(os.access("/sys", os.W_OK) and not os.path.exists("/sys/kernel"), reason="needs a read-only /sys")
def test_unwritable_out_is_one_line(sim):
    r = _invoke(["calibrate", sim / "data.csv", "--measurement", "position", "--out", "/sys/robocal-test"])
    assert r.exit_code == 2
    assert "not writable" in _err(r) and "Traceback" not in _err(r)


def test_unwritable_out_as_a_user(sim, tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders; covered by the /sys test")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    r = _invoke(["calibrate", sim / "data.csv", "--measurement", "position", "--out", ro / "x"])
    assert r.exit_code == 2 and "not writable" in _err(r)


def test_calibrate_delta_takes_delta_data_and_says_what_it_needs(sim, tmp_path):
    """--robot delta once ended in an AttributeError; now it calibrates Delta files and names their columns."""
    r = _invoke(["calibrate", sim / "data.csv", "--robot", "delta", "--measurement", "position", "--out", tmp_path / "d"])
    assert r.exit_code == 2
    msg = _err(r)
    assert "a1" in msg and "AttributeError" not in msg and "Traceback" not in msg
    r = _invoke(["simulate", "--robot", "delta", "--n", 120, "--out", tmp_path / "ds"])
    assert r.exit_code == 0, _err(r)
    r = _invoke(["calibrate", tmp_path / "ds" / "delta_measurements.csv", "--robot", "delta", "--out", tmp_path / "dc"])
    assert r.exit_code == 0, _err(r)
    res = json.loads((tmp_path / "dc" / "results.json").read_text())
    rows = {row["stage"]: row for row in res["table"]}
    assert rows["nominal"]["rmse"] > 10 * rows[next(k for k in rows if k != "nominal")]["rmse"]


@pytest.mark.parametrize("n", ["1000000000", "-5", "0"])
def test_simulate_bad_n(n, tmp_path):
    r = _invoke(["simulate", "--n", n, "--out", tmp_path / "s"])
    assert r.exit_code == 2
    msg = _err(r)
    assert "--n must lie in 1.." in msg and "n_sessions" not in msg and "MemoryError" not in msg
    assert not (tmp_path / "s").exists()


def test_simulate_api_bad_n(tmp_path):
    from robocal.simulate import simulate_dataset

    for n in (0, -5, 10**9, 2.5):
        with pytest.raises(DataError, match="poses"):
            simulate_dataset("abb_irb120", n=n, out_dir=tmp_path)


def test_corrupt_xlsx_is_a_clear_error(tmp_path):
    p = tmp_path / "broken.xlsx"
    p.write_bytes(b"this is not a workbook")
    r = _invoke(["calibrate", p, "--out", tmp_path / "c"])
    assert r.exit_code == 2
    msg = _err(r)
    assert "broken.xlsx" in msg and "corrupt" in msg and "engine" not in msg


def test_nan_errors_name_every_column_with_file_lines(tmp_path):
    p = tmp_path / "nan.csv"
    p.write_text("q1,q2,q3,q4,q5,q6,x,y,z\n10,20,30,40,50,60,1,2,3\n10,,30,40,50,60,1,2,3\n10,20,30,40,50,60,1,,3\n")
    r = _invoke(["calibrate", p, "--measurement", "position", "--out", tmp_path / "c"])
    assert r.exit_code == 2
    msg = _err(r)
    assert "'q2' has 1 at file line(s) 3" in msg and "'y' has 1 at file line(s) 4" in msg
    assert "line 1 is the header" in msg


def test_debug_shows_the_traceback(tmp_path):
    p = tmp_path / "broken.xlsx"
    p.write_bytes(b"junk")
    r = runner.invoke(app, ["--debug", "calibrate", str(p), "--out", str(tmp_path / "c")], env=ENV)
    assert r.exit_code != 0 and isinstance(r.exception, DataError)


def test_keyboard_interrupt_exits_130_and_leaves_no_empty_folder(sim, tmp_path, monkeypatch):
    from robocal.calibrate import GeometricCalibrator

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(GeometricCalibrator, "fit", interrupted)
    out = tmp_path / "new" / "cal"
    r = _invoke(["calibrate", sim / "data.csv", "--measurement", "position", "--out", out])
    assert r.exit_code == 130
    assert "interrupted" in _err(r)
    assert not out.exists() and not (tmp_path / "new").exists()


def test_sigint_on_a_real_run(tmp_path):
    """Ctrl-C in a real process: exit 130, a message, no empty output folder."""
    out = tmp_path / "g"
    env = {**os.environ, "COLUMNS": "200"}
    # a shell that starts the suite in the background ignores SIGINT, and a child would inherit that: restore it
    p = subprocess.Popen([sys.executable, "-m", "robocal.cli", "reproduce", "irb120-geometric", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    while not out.exists() and time.time() - t0 < 60:  # the output check has run: work has started
        time.sleep(0.1)
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, (stdout[-2000:], stderr[-2000:])
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists() or any(out.iterdir())


# ---------------------------------------------------------------- the tour connects
def test_readme_wire_example_needs_runs_and_says_how(wire_xlsx, tmp_path):
    r = _invoke(["calibrate", wire_xlsx, "--measurement", "distance", *WIRE_COLS, "--split", "grouped",
                 "--out", tmp_path / "c"])
    assert r.exit_code == 2 and "--run-from" in _err(r)


def test_calibrate_writes_residuals_for_compensate_and_names_every_file(wire_xlsx, tmp_path):
    out = tmp_path / "cal"
    r = _invoke(["calibrate", wire_xlsx, "--measurement", "distance", *WIRE_COLS, "--run-from", "q3,q4,q5,q6",
                 "--bounds", "box", "--out", out])
    assert r.exit_code == 0, _err(r)
    res = json.loads((out / "results.json").read_text())
    for key, path in res["files"].items():
        assert Path(path).is_file(), key
        assert Path(path).name in r.output, f"closing message does not name {path}"
    assert "calibration.json" in r.output
    resid = pd.read_csv(out / "residuals.csv")
    assert list(resid.columns) == [*(f"q{i}" for i in range(1, 7)), "L", "residual", "run"]
    from robocal.calibrate import load_calibration

    cal = load_calibration(out / "calibration.json")
    q = np.deg2rad(resid[[f"q{i}" for i in range(1, 7)]].to_numpy())
    np.testing.assert_allclose(resid["residual"], cal.residuals(q, resid["L"].to_numpy()), atol=1e-6)
    params = pd.read_csv(out / "parameters.csv")
    assert {"dh", "tool", "measurement"} <= set(params["group"])
    assert {"pd_x", "pd_y", "pd_z", "tool_x"} <= set(params["name"])
    assert set(params["unit"]) == {"mm", "deg"}
    m = tmp_path / "model"
    r = _invoke(["compensate", "fit", out / "residuals.csv", "--model", "gp", "--out", m])
    assert r.exit_code == 0, _err(r)
    assert json.loads((m / "fit.json").read_text())["targets"] == ["residual"]


def test_compensate_predict_and_fit_take_a_column_mapping(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.uniform(-90, 90, size=(80, 6))
    df = pd.DataFrame(q, columns=[f"J{i}" for i in range(1, 7)])
    df["err"] = 0.1 * np.sin(np.deg2rad(q[:, 1]))
    p = tmp_path / "r.csv"
    df.to_csv(p, index=False)
    cols = [a for i in range(1, 7) for a in ("--col", f"q{i}=J{i}")] + ["--col", "residual=err"]
    r = _invoke(["compensate", "fit", p, "--model", "gp", "--out", tmp_path / "m", *cols])
    assert r.exit_code == 0, _err(r)
    r = _invoke(["compensate", "predict", tmp_path / "m", p, "--out", tmp_path / "pred.csv", *cols])
    assert r.exit_code == 0, _err(r)
    pred = pd.read_csv(tmp_path / "pred.csv")
    assert list(pred.columns) == [*(f"q{i}" for i in range(1, 7)), "residual_pred"]
    np.testing.assert_allclose(pred[[f"q{i}" for i in range(1, 7)]].to_numpy(), q, atol=1e-6)


def test_simulate_help_names_the_files_it_writes(tmp_path):
    r = _invoke(["simulate", "--help"])
    assert "data_truth.json" in r.output and " truth.json" not in r.output
    r = _invoke(["simulate", "--n", 20, "--out", tmp_path])
    assert (tmp_path / "data_truth.json").is_file() and "data_truth.json" in r.output


# ---------------------------------------------------------------- output that explains itself
def test_one_before_whatever_the_calibration_options(wire_xlsx, tmp_path):
    """The nominal row depends on the data and split only: not on bounds, session offsets or method."""
    from robocal.calibrate.runner import run_calibration

    cols = {f"q{i}": f"J{i}" for i in range(1, 7)} | {"L": "wire"}
    kw = dict(robot="abb_irb120", measurement="distance", columns=cols, split="grouped", run_from=["q3", "q4", "q5", "q6"])
    a = run_calibration(wire_xlsx, out=tmp_path / "a", **kw)
    b = run_calibration(wire_xlsx, out=tmp_path / "b", bounds="box", **kw)
    c = run_calibration(wire_xlsx, out=tmp_path / "c", session_offsets=True, **kw)
    nb = [x["held_out"]["nominal"]["rmse"] for x in (a, b, c)]
    assert nb[0] == pytest.approx(nb[1], abs=1e-9) and nb[0] == pytest.approx(nb[2], abs=1e-9)
    assert a["held_out"]["calibrated"]["rmse"] != pytest.approx(c["held_out"]["calibrated"]["rmse"], abs=1e-3)
    # ... and it is the demo's / reproduce's "before" on the same folds (the seed 002 experiment's split code)
    from robocal.data import grouped_kfold
    from robocal.experiments.irb120_mrbmo_gnn import Irb120Config, evaluate_split

    d = load_robotcali()
    q = np.deg2rad(np.round(np.rad2deg(d.q), 1))
    rm = [np.sqrt(np.mean(evaluate_split(q, d.L, tr, te, geometric="lm", cfg=Irb120Config(), models=(), seed=0,
                                         bounds=(5.0, 2.0))["errors"]["before"] ** 2))
          for tr, te in grouped_kfold(d.run, n_splits=5, seed=0)]
    assert float(np.mean(rm)) == pytest.approx(nb[0], abs=1e-9)


def test_warnings_are_deduplicated_one_line_each(wire_xlsx, tmp_path):
    r = _invoke(["calibrate", wire_xlsx, "--measurement", "distance", *WIRE_COLS, "--run-from", "q3,q4,q5,q6",
                 "--split", "grouped", "--session-offsets", "--out", tmp_path / "c"])
    assert r.exit_code == 0, _err(r)
    msg = _err(r)
    lines = [ln for ln in msg.splitlines() if ln.startswith("warning (IdentifiabilityWarning):")]
    ident = [ln for ln in lines if "cannot be identified" in ln and "came" not in ln]
    assert len(ident) == 1, msg
    assert any("came 6 times" in ln for ln in lines)  # 5 folds + the final fit
    assert "warnings.warn" not in msg and ".py:" not in msg
    implausible = [ln for ln in lines if "physically implausible" in ln and "came" not in ln]
    for ln in implausible:  # session offsets are on: the advice must not suggest them again
        assert "--session-offsets" not in ln


def test_dependencies_torch_range_and_no_test_tools():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = meta["dependencies"]
    torch = [d for d in deps if d.replace(" ", "").startswith("torch")]
    assert torch and "==" not in torch[0], torch
    assert not any(d.split(">")[0].split("=")[0].strip() in ("pytest", "pytest-xdist", "hypothesis") for d in deps)
    assert "torch==2.13.0" in (ROOT / "Makefile").read_text()  # the CPU wheel is still installed first
