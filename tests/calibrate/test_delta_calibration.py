"""DeltaCalibrator and DeltaCompensator on a Delta twin."""

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import DeltaCalibrator, DeltaCompensator, run_delta_calibration, simulate_delta_dataset
from robocal.errors import (DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, ParameterError,
                            ShapeError, UnknownNameError)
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
    assert back.robot is None and cal.robot is None  # the hyperparameter as given, not the default it stood for
    assert json.loads(p.read_text())["format"] == "robocal.delta_calibration"
    assert back.to_dict() == cal.to_dict()


def test_version_1_calibration_files_still_load(fitted, tmp_path):
    cal, _, meas, _ = fitted
    d = cal.to_dict()
    d["version"] = 1
    d["hyperparameters"] = {k: (list(cal.params) if k == "params" else getattr(cal, k))
                            for k in ("params", "method", "max_iter", "rank_tol", "bound", "seed")}
    (tmp_path / "v1.json").write_text(json.dumps(d))
    back = DeltaCalibrator.load(tmp_path / "v1.json")
    q, _ = meas(10)
    np.testing.assert_allclose(back.predict(q), cal.predict(q), atol=1e-9)


@pytest.mark.parametrize("content", ["{not json", json.dumps({"format": "robocal.GeometricCalibrator"}),
                                     json.dumps({"format": "robocal.delta_calibration", "version": 2}),
                                     json.dumps({"format": "robocal.delta_calibration", "version": 9})])
def test_corrupt_or_wrong_calibration_file_is_a_model_file_error_naming_it(tmp_path, content):
    f = tmp_path / "bad_cal.json"
    f.write_text(content)
    with pytest.raises(ModelFileError, match="bad_cal.json"):
        DeltaCalibrator.load(f)
    with pytest.raises(ModelFileError, match="nothing_here.json"):
        DeltaCalibrator.load(tmp_path / "nothing_here.json")


def test_compensator_save_load_round_trip_and_bad_files(fitted, tmp_path):
    cal, err, _, rng = fitted
    T = ROB.workspace.sample(80, seed=1)
    comp = DeltaCompensator(cal, hidden=6, mse_goal=1e-3, max_epochs=100, seed=4).fit(T)
    f = comp.save(tmp_path / "net.pt")
    back = DeltaCompensator.load(f)
    Tt = ROB.workspace.sample(30, seed=2)
    np.testing.assert_array_equal(back.predict(Tt), comp.predict(Tt))
    np.testing.assert_array_equal(back.command(Tt), comp.command(Tt))
    assert back.score(Tt) == comp.score(Tt)
    assert {k: v for k, v in back.get_params(deep=False).items() if k != "calibrator"} == \
        {k: v for k, v in comp.get_params(deep=False).items() if k != "calibrator"}
    assert back.calibrator.to_dict() == cal.to_dict()
    np.testing.assert_array_equal(back.train_corrections_, comp.train_corrections_)
    # corrupt, wrong kind, missing: a ModelFileError naming the file
    (tmp_path / "garbage.pt").write_bytes(b"not a torch archive")
    cal.save(tmp_path / "a_calibration.pt")
    from robocal.calibrate import ErrorCompensator

    ec = ErrorCompensator(model="mlp", hidden=(4,), epochs=2, batch_size=None, seed=0).fit(T, T[:, :1])
    ec.save(tmp_path / "error_comp.pt")
    for name in ("garbage.pt", "a_calibration.pt", "error_comp.pt", "missing.pt"):
        with pytest.raises(ModelFileError, match=name):
            DeltaCompensator.load(tmp_path / name)
    with pytest.raises(ModelFileError, match="net.pt"):
        DeltaCalibrator.load(f)  # a network is not a calibration


def test_compensator_score_is_negative_rmse_of_the_model_landing_error(fitted):
    cal, _, _, _ = fitted
    comp = DeltaCompensator(cal, hidden=6, mse_goal=1e-3, max_epochs=100).fit(ROB.workspace.sample(80, seed=1))
    T = ROB.workspace.sample(25, seed=3)
    cmd = ROB.ik(T) + comp.predict(T)
    e = np.linalg.norm(ROB.fk(cmd, cal.errors_) - T, axis=1)  # independent: FK of the identified model
    assert comp.score(T) == pytest.approx(-np.sqrt(np.mean(e**2)), rel=1e-12)
    before = np.linalg.norm(ROB.fk(ROB.ik(T), cal.errors_) - T, axis=1)
    assert -comp.score(T) < 0.3 * np.sqrt(np.mean(before**2))


def test_sklearn_protocol_and_bad_input(fitted):
    c = DeltaCalibrator(max_iter=10)
    assert c.get_params()["max_iter"] == 10 and c.set_params(max_iter=20).max_iter == 20
    with pytest.raises(NotFittedError):
        c.predict(np.zeros((2, 3)))
    with pytest.raises(NotFittedError):
        DeltaCompensator(c).corrections(np.zeros((1, 3)))
    with pytest.raises(NotFittedError):
        DeltaCompensator(c).fit(np.zeros((5, 3)))
    with pytest.raises(NotFittedError):
        DeltaCompensator(fitted[0]).predict(np.zeros((1, 3)))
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


@pytest.mark.parametrize("bad", [{"method": "simplex"}, {"method": "trf"}, {"max_iter": 0}, {"rank_tol": 2.0},
                                 {"params": ("dX",)}, {"params": "dR"}, {"seed": -1}, {"robot": "delta"}])
def test_bad_hyperparameters_named(fitted, bad):
    _, _, meas, _ = fitted
    q, y = meas(30)
    with pytest.raises((ParameterError, UnknownNameError), match=next(iter(bad))):
        DeltaCalibrator(**bad).fit(q, y)


@pytest.mark.parametrize("bad", [{"method": "lm"}, {"hidden": 0}, {"mse_goal": -1.0}, {"bound_deg": 0.0},
                                 {"calibrator": "cal.json"}, {"max_epochs": 1.5}])
def test_compensator_bad_hyperparameters_named(fitted, bad):
    with pytest.raises((ParameterError, UnknownNameError), match=next(iter(bad))):
        DeltaCompensator(**{"calibrator": fitted[0], **bad}).fit(ROB.workspace.sample(10, seed=0))
    if "method" in bad:
        with pytest.raises(UnknownNameError, match="method"):
            DeltaCompensator(fitted[0]).corrections(ROB.workspace.sample(3, seed=0), method=bad["method"])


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


def test_delta_cli_workspace_network_fit_then_use_on_the_true_robot(tmp_path):
    """simulate -> calibrate -> compensate delta --fit-network -> compensate delta --network, executed on the TRUE robot.

    Measured (seed 3 twin, 200 training targets, 300 L-BFGS iterations): the network's commands on 100
    held-out targets leave 0.48 % of the mean error (0.0030 of 0.621 mm).
    """
    import pandas as pd
    from typer.testing import CliRunner

    from robocal.cli import app

    run = CliRunner()

    def invoke(*args):
        return run.invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})

    for args in (["simulate", "--robot", "delta", "--n", "200", "--noise-mm", "0.01", "--seed", "3", "--out", tmp_path / "sim"],
                 ["calibrate", tmp_path / "sim" / "delta_measurements.csv", "--robot", "delta", "--out", tmp_path / "cal"],
                 ["simulate", "--robot", "delta", "--n", "200", "--seed", "5", "--out", tmp_path / "train"],
                 ["simulate", "--robot", "delta", "--n", "100", "--seed", "7", "--out", tmp_path / "tgt"],
                 ["compensate", "delta", tmp_path / "cal", tmp_path / "train" / "delta_measurements.csv",
                  "--fit-network", tmp_path / "net.pt", "--max-epochs", "300", "--out", tmp_path / "train_cmd.csv"],
                 ["compensate", "delta", tmp_path / "cal", tmp_path / "tgt" / "delta_measurements.csv",
                  "--network", tmp_path / "net.pt", "--out", tmp_path / "cmd.csv"]):
        r = invoke(*args)
        assert r.exit_code == 0, r.output
    assert "network trained on 200 targets" in r.output
    back = DeltaCompensator.load(tmp_path / "net.pt")
    assert back.max_epochs == 300 and back.method == "newton" and len(back.train_targets_) == 200
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    errors = DeltaErrors.from_vector(np.asarray(truth["error_vector"], float))
    cmd = pd.read_csv(tmp_path / "cmd.csv")
    targets = cmd[["x", "y", "z"]].to_numpy()
    held = pd.read_csv(tmp_path / "tgt" / "delta_measurements.csv")[["x", "y", "z"]].to_numpy()
    np.testing.assert_allclose(targets, held, rtol=0, atol=1e-9)  # the held-out targets, not the training ones
    nominal = np.deg2rad(cmd[["a1_nominal", "a2_nominal", "a3_nominal"]].to_numpy())
    corrected = np.deg2rad(cmd[["a1", "a2", "a3"]].to_numpy())
    before = np.linalg.norm(ROB.fk(nominal, errors) - targets, axis=1).mean()
    after = np.linalg.norm(ROB.fk(corrected, errors) - targets, axis=1).mean()
    assert before > 0.3
    # >= 99 % of the mean error removed: measured 0.48 % left; a network stopped after 3 L-BFGS iterations
    # leaves 1.24 %, uncorrected commands 100 %, corrections of the wrong sign or unit about 100 % or more
    assert after < 0.01 * before, (before, after)
    # the commands are the network's (a per-point Newton solve would leave ~1e-10 mm on the model)
    assert cmd["predicted_error_mm"].mean() > 1e-5
    np.testing.assert_allclose(corrected, back.command(targets), rtol=0, atol=1e-9)
    # both network options at once, and a network from another calibration: one clear error line each
    r = invoke("compensate", "delta", tmp_path / "cal", tmp_path / "tgt" / "delta_measurements.csv", "--network",
               tmp_path / "net.pt", "--fit-network", tmp_path / "net2.pt", "--out", tmp_path / "x.csv")
    assert r.exit_code == 2 and "not both" in r.output
    d = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    d["error_vector"][0] += 0.01
    (tmp_path / "other.json").write_text(json.dumps(d))
    r = invoke("compensate", "delta", tmp_path / "other.json", tmp_path / "tgt" / "delta_measurements.csv",
               "--network", tmp_path / "net.pt", "--out", tmp_path / "x.csv")
    assert r.exit_code == 2 and "another Delta calibration" in r.output, r.output


def test_correct_delta_commands_network_from_separate_training_targets(fitted, tmp_path):
    import pandas as pd

    from robocal.calibrate import correct_delta_commands

    cal, err, _, _ = fitted
    cal.save(tmp_path / "calibration.json")
    for name, seed, n in (("train.csv", 11, 120), ("targets.csv", 12, 30)):
        T = ROB.workspace.sample(n, seed=seed)
        pd.DataFrame({"X": T[:, 0], "Y": T[:, 1], "Z": T[:, 2]}).to_csv(tmp_path / name, index=False)
    cols = {"x": "X", "y": "Y", "z": "Z"}
    info = correct_delta_commands(tmp_path, tmp_path / "targets.csv", out=tmp_path / "cmd.csv", columns=cols,
                                  fit_network=tmp_path / "net.pt", fit_targets=tmp_path / "train.csv",
                                  hidden=8, max_epochs=200)
    assert info["source"] == "network" and info["n"] == 30 and info["n_train"] == 120
    comp = DeltaCompensator.load(tmp_path / "net.pt")
    np.testing.assert_array_equal(comp.train_targets_, ROB.workspace.sample(120, seed=11))
    cmd = pd.read_csv(tmp_path / "cmd.csv")
    T = cmd[["x", "y", "z"]].to_numpy()
    landed = ROB.fk(np.deg2rad(cmd[["a1", "a2", "a3"]].to_numpy()), err)  # the true robot
    before = np.linalg.norm(ROB.fk(ROB.ik(T), err) - T, axis=1).mean()
    after = np.linalg.norm(landed - T, axis=1).mean()
    assert after < 0.02 * before  # measured 0.63 % of the mean error left (120 training targets, 200 iterations)
    # at the targets as given (cmd.csv holds them to 12 significant digits, which moves the error by ~1e-12 mm)
    T_given = pd.read_csv(tmp_path / "targets.csv")[["X", "Y", "Z"]].to_numpy()
    np.testing.assert_allclose(T, T_given, rtol=1e-11, atol=0)
    np.testing.assert_allclose(cmd["predicted_error_mm"], comp.landing_error(T_given), rtol=1e-11, atol=1e-15)
    with pytest.raises(DataError, match="fit_network"):
        correct_delta_commands(tmp_path, tmp_path / "targets.csv", out=tmp_path / "x.csv", columns=cols,
                               fit_targets=tmp_path / "train.csv")
