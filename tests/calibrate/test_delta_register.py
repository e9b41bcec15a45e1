"""DeltaCalibrator.register: a calibrated Delta robot measured by a moved tracker, re-registered from a few points."""

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import DeltaCalibrator, DeltaCompensator
from robocal.errors import DataError
from robocal.kinematics.delta import DeltaErrors, default_delta
from robocal.kinematics.frames import pose_to_matrix

ROB = default_delta()
SIG = 0.01
FLOOR = SIG * np.sqrt(3)
F = pose_to_matrix(np.array([1200.0, -400.0, 350.0, 0.2, -0.1, np.deg2rad(75.0)]))  # the new tracker frame


def _spread(P, k):
    idx = [int(np.argmax(np.linalg.norm(P - P.mean(0), axis=1)))]
    for _ in range(k - 1):
        idx.append(int(np.argmax(np.min(np.linalg.norm(P[:, None] - P[idx][None], axis=2), axis=1))))
    return idx


@pytest.fixture(scope="module")
def session():
    rng = np.random.default_rng(7)
    err = DeltaErrors.random(rng, phi_range_deg=(0.0, 0.1))
    th = ROB.ik(ROB.workspace.sample(200, seed=rng))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = DeltaCalibrator().fit(th, ROB.fk(th, err) + rng.normal(0, SIG, (200, 3)))
    th2 = ROB.ik(ROB.workspace.sample(600, seed=rng))
    y2 = (ROB.fk(th2, err) @ F[:3, :3].T + F[:3, 3]) + rng.normal(0, SIG, (600, 3))  # measured in the new frame
    return cal, err, th2, y2


@pytest.mark.parametrize("k, limit", [(6, 1.2), (3, 2.0)])
def test_moved_tracker(session, k, limit):
    cal, err, th2, y2 = session
    idx = _spread(ROB.fk(th2[:300]), k)
    reg = cal.register(th2[idx], y2[idx])
    held = -reg.score(th2[300:], y2[300:])
    assert held <= limit * FLOOR, held / FLOOR
    assert -cal.score(th2[300:], y2[300:]) > 100.0  # the old frame is far off; the original is untouched
    assert getattr(cal, "frame_", None) is None
    np.testing.assert_allclose(reg.frame_[:3, :3], F[:3, :3], atol=3e-4)  # rad-sized entries
    np.testing.assert_allclose(reg.frame_[:3, 3], F[:3, 3], atol=0.5)  # mm, far from the tracker origin


def test_compensation_in_the_new_frame_and_save_load(session, tmp_path):
    cal, err, th2, y2 = session
    reg = cal.register(th2[:10], y2[:10])
    T = (ROB.workspace.sample(40, seed=3) @ F[:3, :3].T + F[:3, 3])  # targets given in the new tracker frame
    comp = DeltaCompensator(reg)
    out = comp.corrections(T)
    landed = ROB.fk(out["theta_nominal"] + out["x"], err) @ F[:3, :3].T + F[:3, 3]  # the TRUE robot, seen by the tracker
    assert np.linalg.norm(landed - T, axis=1).mean() < 0.02
    np.testing.assert_allclose(reg.predict(reg.ik(T)), T, atol=1e-6)
    back = DeltaCalibrator.load(reg.save(tmp_path / "calibration.json"))
    np.testing.assert_array_equal(back.frame_, reg.frame_)
    np.testing.assert_allclose(back.predict(th2[:50]), reg.predict(th2[:50]), atol=1e-9)
    assert back.registration_ == json.loads(json.dumps(reg.registration_))


def test_too_few_or_collinear_points(session):
    cal, err, th2, y2 = session
    with pytest.raises(DataError, match="at least 3"):
        cal.register(th2[:2], y2[:2])
    line = ROB.ik(np.array([[0.0, 0.0, -800.0], [10.0, 0.0, -800.0], [20.0, 0.0, -800.0], [30.0, 0.0, -800.0]]))
    with pytest.raises(DataError, match="collinear"):
        cal.register(line, ROB.fk(line, err))


def test_cli_register_for_the_delta(tmp_path):
    """simulate -> calibrate --robot delta -> the tracker moves -> robocal register from 8 points -> a calibration
    folder that predicts the new session's held-out points at the noise floor."""
    import pandas as pd
    from typer.testing import CliRunner

    from robocal.calibrate import simulate_delta_dataset
    from robocal.cli import app

    sim = simulate_delta_dataset(200, tmp_path / "twin", seed=2, noise_mm=SIG)
    runner = CliRunner()
    r = runner.invoke(app, ["calibrate", str(sim["data"]), "--robot", "delta", "--out", str(tmp_path / "cal")])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(sim["data"])
    P = df[["x", "y", "z"]].to_numpy(float) @ F[:3, :3].T + F[:3, 3]  # the same points seen by the moved tracker
    moved = df.copy()
    moved[["x", "y", "z"]] = P
    idx = _spread(df[["x", "y", "z"]].to_numpy(float)[:100], 8)
    moved.iloc[idx].to_csv(tmp_path / "new.csv", index=False)
    r = runner.invoke(app, ["register", str(tmp_path / "cal"), str(tmp_path / "new.csv"), "--out", str(tmp_path / "cal2")])
    assert r.exit_code == 0, r.output
    reg = DeltaCalibrator.load(tmp_path / "cal2" / "calibration.json")
    q = np.deg2rad(moved[["a1", "a2", "a3"]].to_numpy(float)[100:])
    assert -reg.score(q, P[100:]) <= 1.5 * FLOOR
    assert json.loads((tmp_path / "cal2" / "results.json").read_text())["registration"]["n_points"] == 8
