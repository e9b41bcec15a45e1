"""Re-registration of a calibrated robot to a new session (GeometricCalibrator.register, robocal register).

Twins whose instrument moves between sessions (TwinRobot.new_session): the identified geometry is kept,
only the session's frame / cable offset is re-identified from a few points.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.calibrate import GeometricCalibrator, new_session_residuals
from robocal.calibrate.runner import register_calibration, run_calibration
from robocal.cli import app
from robocal.errors import DataError, UnknownNameError
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints, simulate_dataset

NOISE = 0.02
FLOOR = NOISE * np.sqrt(3)  # 3-D RMSE of the tracker noise alone
MOVED = [-1500.0, 1200.0, 200.0, 0.05, -0.03, np.deg2rad(150.0)]  # the tracker on the other side of the cell


def _spread(P: np.ndarray, k: int) -> list[int]:
    """k well-spread points: farthest-point selection from the point farthest from the centroid."""
    idx = [int(np.argmax(np.linalg.norm(P - P.mean(0), axis=1)))]
    for _ in range(k - 1):
        d = np.min(np.linalg.norm(P[:, None] - P[idx][None], axis=2), axis=1)
        idx.append(int(np.argmax(d)))
    return idx


def _rmse3(e) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


@pytest.fixture(scope="module", params=[("abb_irb120", "dh", 1), ("ur10", "chain", 3)], ids=["irb120-dh", "ur10-chain"])
def moved(request):
    name, par, seed = request.param
    tw = make_twin(get(name), dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=NOISE, seed=seed)
    q = sample_joints(tw.nominal, 300, seed=seed + 10, margin=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = GeometricCalibrator(tw.nominal, measurement="position", parameterization=par).fit(q, tw.measure(q, seed=3))
    tw2 = tw.new_session(base_pose=MOVED)
    qn = sample_joints(tw.nominal, 1300, seed=seed + 30, margin=0.05)
    return cal, tw2, qn, tw2.measure(qn, seed=6)


@pytest.mark.parametrize("k, limit", [(6, 1.2), (3, 2.0)])
def test_moved_tracker_reregistered_from_a_few_points(moved, k, limit):
    cal, tw2, qn, yn = moved
    theta_before = cal.theta_.copy()
    idx = _spread(tw2.nominal.position(qn[:1000]), k)
    reg = cal.register(qn[idx], yn[idx])
    held = _rmse3(reg.predict(qn[1000:]) - yn[1000:])
    assert held <= limit * FLOOR, f"{k} points: held-out {held:.4f} mm = {held / FLOOR:.2f} x the noise floor"
    # the old frame is metres off on the new session, and the original calibrator is untouched
    assert _rmse3(cal.predict(qn[1000:]) - yn[1000:]) > 1000.0
    np.testing.assert_array_equal(cal.theta_, theta_before)
    assert reg.registration_["params"] == ["base"] and reg.registration_["n_points"] == k
    # the geometry is the calibrated one: only the six base parameters moved
    D = len(cal.robot_.param_names())
    lay = cal.problem_.layout.slice("base")
    keep = np.ones(D, bool)
    keep[lay] = False
    np.testing.assert_array_equal(reg.theta_[:D][keep], cal.theta_[:D][keep])


def test_registered_calibration_saves_loads_and_exports(moved, tmp_path):
    from robocal.calibrate.export import export_calibration

    cal, tw2, qn, yn = moved
    reg = cal.register(qn[:8], yn[:8])
    path = reg.save(tmp_path / "calibration.json")
    back = GeometricCalibrator.load(path)
    np.testing.assert_allclose(back.predict(qn[900:]), reg.predict(qn[900:]), rtol=0, atol=1e-9)
    assert back.registration_ == json.loads(json.dumps(reg.registration_))
    assert back.get_params(deep=False).keys() == reg.get_params(deep=False).keys()
    out = export_calibration(back, "urdf", tmp_path / "robot.urdf")
    assert out.exists() and "<robot" in out.read_text()


def test_too_few_or_collinear_points_are_clear_errors(moved):
    cal, tw2, qn, yn = moved
    with pytest.raises(DataError, match="at least 3"):
        cal.register(qn[:2], yn[:2])
    same = np.repeat(qn[:1], 4, axis=0)  # four measurements of one pose: rank-deficient
    with pytest.raises(DataError, match="collinear or too close together"):
        cal.register(same, np.repeat(yn[:1], 4, axis=0))
    with pytest.raises(UnknownNameError, match="offset"):
        cal.register(qn[:6], yn[:6], params=["offset"])


def test_rezeroed_cable_offset_and_the_new_session_protocol():
    """Distance twin with a per-session cable offset: the new session's offset from 3 points lands at the
    noise floor; the grouped 'new session' protocol scores only the samples after the first k."""
    tw = make_twin(get("abb_irb120"), measurement="distance", dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=NOISE,
                   session_offset_mm=3.0, seed=4)
    q = sample_joints(tw.nominal, 400, seed=5, margin=0.05)
    g = np.repeat(np.arange(8), 50)
    y = tw.measure(q, seed=6, groups=g)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = GeometricCalibrator(tw.nominal, measurement="distance", session_offsets=True).fit(q[:300], y[:300], g[:300])
    r_old = cal.residuals(q[300:], y[300:], g[300:])  # unseen sessions get the mean offset: mm off
    r, scored = new_session_residuals(cal, q[300:], y[300:], g[300:], first=3)
    assert scored.size == 100 - 2 * 3 and not set(scored) & {0, 1, 2, 50, 51, 52}
    rm = float(np.sqrt(np.mean(r**2)))
    assert rm <= 1.3 * NOISE, rm
    assert float(np.sqrt(np.mean(r_old**2))) > 5 * rm
    with pytest.raises(DataError, match="at least 1|nothing is left"):
        new_session_residuals(cal, q[300:], y[300:], g[300:], first=60)


def test_register_first_in_run_calibration_and_cli(tmp_path):
    csv, _ = simulate_dataset("abb_irb120", n=240, measurement="distance", out_dir=tmp_path / "sim", n_sessions=8,
                              session_offset_mm=3.0, noise_mm=NOISE, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = run_calibration(csv, measurement="distance", split="grouped", session_offsets=True,
                                out=tmp_path / "plain")
        reg = run_calibration(csv, measurement="distance", split="grouped", session_offsets=True, register_first=5,
                              out=tmp_path / "reg")
    a_plain = plain["held_out"]["calibrated"]["rmse"]
    a_reg = reg["held_out"]["calibrated"]["rmse"]
    assert a_reg <= 1.3 * NOISE < a_plain / 5, (a_plain, a_reg)
    assert "first 5 samples" in reg["split"] and reg["config"]["register_first"] == 5
    with pytest.raises(DataError, match="split='grouped'"):
        run_calibration(csv, measurement="distance", split="random", register_first=5, out=tmp_path / "bad")
    # CLI: calibrate, then register a new session's points into a new folder, then export it
    runner = CliRunner()
    r = runner.invoke(app, ["calibrate", str(csv), "--measurement", "distance", "--angle-unit", "deg",
                            "--out", str(tmp_path / "cal"), "--session-offsets", "--split", "grouped",
                            "--register-first", "5"])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(csv)
    new = df[df["run"] == 7].head(6).copy()
    new["L"] += 4.0  # the cable re-zeroed: every length reads 4 mm long
    new.to_csv(tmp_path / "new.csv", index=False)
    r = runner.invoke(app, ["register", str(tmp_path / "cal"), str(tmp_path / "new.csv"), "--out", str(tmp_path / "cal2")])
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "cal2" / "results.json").read_text())
    assert res["registration"]["params"] == ["offset"] and res["registration"]["n_points"] == 6
    assert res["rmse_on_points_mm"] < 3 * NOISE
    cal1 = GeometricCalibrator.load(tmp_path / "cal" / "calibration.json")
    cal2 = GeometricCalibrator.load(tmp_path / "cal2" / "calibration.json")
    qq = np.deg2rad(df[[f"q{i}" for i in range(1, 7)]].to_numpy()[:20])
    d = cal2.predict(qq) - cal1.predict(qq, groups=np.full(20, "7"))
    assert np.allclose(d, d.mean(), atol=1e-9) and 3.9 < d.mean() < 4.1  # same geometry, offset 4 mm longer
    r = runner.invoke(app, ["export", str(tmp_path / "cal2"), "--format", "csv", "--out", str(tmp_path / "p.csv")])
    assert r.exit_code == 0, r.output
    # the original folder is not a valid --out, and too few points are one clear line
    r = runner.invoke(app, ["register", str(tmp_path / "cal"), str(tmp_path / "new.csv"), "--out", str(tmp_path / "cal")])
    assert r.exit_code == 2 and "new folder" in r.output
