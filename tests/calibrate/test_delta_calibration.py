"""DeltaCalibrator and DeltaCompensator on a Delta twin."""

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import DeltaCalibrator, DeltaCompensator, run_delta_calibration, simulate_delta_dataset
from robocal.errors import DataError, IdentifiabilityWarning, NotFittedError, ShapeError
from robocal.kinematics.delta import DeltaErrors, default_delta

ROB = default_delta()
SIG = 0.01


def _twin(seed=0):
    rng = np.random.default_rng(seed)
    err = DeltaErrors.random(rng, phi_range_deg=(0.0, 0.1))  # errors in every chain, every group
    def meas(n):
        T = ROB.workspace.sample(n, seed=rng)
        th = ROB.ik(T)
        return th, ROB.fk(th, err) + rng.normal(0, SIG, (n, 3))
    return err, meas, rng


@pytest.fixture(scope="module")
def fitted():
    err, meas, rng = _twin()
    q, y = meas(200)
    with pytest.warns(IdentifiabilityWarning, match="dr1"):
        cal = DeltaCalibrator().fit(q, y)
    return cal, err, meas, rng


def test_held_out_rmse_at_noise_floor(fitted):
    cal, err, meas, _ = fitted
    qt, yt = meas(300)
    floor = SIG * np.sqrt(3)
    rmse = -cal.score(qt, yt)
    assert rmse <= 1.1 * floor
    nominal = float(np.sqrt(np.mean(np.sum((cal.predict_nominal(qt) - yt) ** 2, axis=1))))
    assert nominal > 20 * floor
    assert set(cal.fixed_) == {"dr1", "dr2", "dr3", "dc1", "dc2", "dc3"} and cal.rank_ == 15


@pytest.mark.parametrize("method", ["newton", "ipso", "psoga"])
def test_compensation_from_identified_model(fitted, method):
    cal, err, _, rng = fitted
    T = ROB.workspace.sample(60, seed=rng)
    out = DeltaCompensator(cal, max_iter=60).corrections(T, method)
    th = out["theta_nominal"]
    before = np.linalg.norm(ROB.fk(th, err) - T, axis=1).mean()
    after = np.linalg.norm(ROB.fk(th + out["x"], err) - T, axis=1).mean()  # the TRUE robot
    assert after <= 0.02 * before


def test_bp_compensator_learns_corrections(fitted):
    cal, err, _, rng = fitted
    comp = DeltaCompensator(cal, hidden=10, mse_goal=1e-3, max_epochs=300).fit(ROB.workspace.sample(300, seed=rng))
    T = ROB.workspace.sample(60, seed=rng)
    before = np.linalg.norm(ROB.fk(ROB.ik(T), err) - T, axis=1).mean()
    after = np.linalg.norm(ROB.fk(comp.command(T), err) - T, axis=1).mean()
    assert after <= 0.15 * before


def test_save_load_round_trip(fitted, tmp_path):
    cal, _, meas, _ = fitted
    q, _ = meas(20)
    p = cal.save(tmp_path / "cal.json")
    back = DeltaCalibrator.load(p)
    np.testing.assert_allclose(back.predict(q), cal.predict(q), atol=1e-12)
    assert back.get_params()["params"] == tuple(cal.params) and back.fixed_ == cal.fixed_
    assert json.loads(p.read_text())["format"] == "robocal.delta_calibration"


def test_sklearn_protocol_and_bad_input(fitted):
    c = DeltaCalibrator(max_iter=10)
    assert c.get_params()["max_iter"] == 10 and c.set_params(max_iter=20).max_iter == 20
    with pytest.raises(NotFittedError):
        c.predict(np.zeros((2, 3)))
    with pytest.raises(NotFittedError):
        DeltaCompensator(c).corrections(np.zeros((1, 3)))
    _, _, meas, _ = fitted
    q, y = meas(30)
    with pytest.raises(ShapeError, match="shape"):
        c.fit(q[:, :2], y)
    with pytest.raises(ShapeError, match="rows"):
        c.fit(q, y[:-1])
    yb = y.copy(); yb[3, 1] = np.nan
    with pytest.raises(DataError, match="rows \\[3\\]"):
        c.fit(q, yb)
    with pytest.raises(DataError, match="too few"):
        c.fit(q[:4], y[:4])
    with pytest.raises(DataError, match="degrees"):
        c.fit(np.rad2deg(q), y)
    with pytest.raises(DataError):
        DeltaCalibrator(params=("dX",)).fit(q, y)


def test_file_workflow(tmp_path):
    sim = simulate_delta_dataset(150, tmp_path / "twin", seed=1, noise_mm=SIG)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        res = run_delta_calibration(sim["data"], out=tmp_path / "out", seed=0)
    assert [r["stage"] for r in res["table"]] == ["nominal", "calibrated (lm)"]
    assert res["table"][1]["rmse"] <= 1.2 * SIG * np.sqrt(3) < res["table"][0]["rmse"]
    for k in ("calibration", "results", "figure"):
        assert res["files"][k].exists()
    assert np.isfinite(DeltaCalibrator.load(res["files"]["calibration"]).predict(np.zeros((1, 3)))).all()


@pytest.mark.parametrize("bad", [{"method": "simplex"}, {"max_iter": 0}, {"rank_tol": 2.0}, {"params": ("dX",)},
                                 {"seed": -1}, {"robot": "delta"}])
def test_bad_hyperparameters_named(fitted, bad):
    _, _, meas, _ = fitted
    q, y = meas(30)
    with pytest.raises(DataError, match=next(iter(bad))):
        DeltaCalibrator(**bad).fit(q, y)


def test_delta_cli_simulate_calibrate_compensate_on_the_true_robot(tmp_path):
    """The whole Delta workflow from the CLI; the corrected commands are executed on the twin's TRUE robot."""
    import json

    import pandas as pd
    from typer.testing import CliRunner

    from robocal.cli import app
    from robocal.kinematics.delta import DeltaErrors, default_delta

    run = CliRunner()
    for args in (["simulate", "--robot", "delta", "--n", "200", "--noise-mm", "0.01", "--seed", "3", "--out", tmp_path / "sim"],
                 ["calibrate", tmp_path / "sim" / "delta_measurements.csv", "--robot", "delta", "--out", tmp_path / "cal"],
                 ["simulate", "--robot", "delta", "--n", "100", "--noise-mm", "0.01", "--seed", "3", "--out", tmp_path / "tgt"],
                 ["compensate", "delta", tmp_path / "cal", tmp_path / "tgt" / "delta_measurements.csv", "--out",
                  tmp_path / "cmd.csv"]):
        r = run.invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})
        assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    robot = default_delta()
    errors = DeltaErrors.from_vector(np.asarray(truth["error_vector"], float))
    cmd = pd.read_csv(tmp_path / "cmd.csv")
    targets = cmd[["x", "y", "z"]].to_numpy()
    nominal = np.deg2rad(cmd[["a1_nominal", "a2_nominal", "a3_nominal"]].to_numpy())
    corrected = np.deg2rad(cmd[["a1", "a2", "a3"]].to_numpy())
    before = np.linalg.norm(robot.fk(nominal, errors) - targets, axis=1).mean()
    after = np.linalg.norm(robot.fk(corrected, errors) - targets, axis=1).mean()
    assert after < 0.02 * before, (before, after)  # >= 98 % of the mean error removed, from the identified model
