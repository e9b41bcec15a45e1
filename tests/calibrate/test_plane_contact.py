"""Plane contact (issue 25, item 6): calibrating from touches on unknown planes, without a tracker."""

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator, load_calibration
from robocal.calibrate.plan import plan_poses
from robocal.errors import IdentifiabilityWarning
from robocal.kinematics.ik import ik_dls
from robocal.measure import PlaneMeasurement
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

NOISE = 0.01  # mm, contact noise (the probe's trigger repeatability)
#: three planes of different orientations (base frame): a table, a wall, a 45 deg ramp
NORMALS = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 1.0]]) / np.array([[1.0], [1.0], [np.sqrt(2)]])


def _rmse(a):
    return float(np.sqrt(np.mean(np.square(a))))


def plane_contacts(robot, normals, d, n_per, noise, seed):
    """Joint values of ``robot`` touching each plane ``n_k . p = d_k`` (within ``noise`` mm, Gaussian):
    random configurations near a plane, moved onto it by IK. Returns q (M, n), labels (M,), the true contact
    distances (M,)."""
    rng = np.random.default_rng(seed)
    q0 = sample_joints(robot, 30 * n_per * len(normals), seed=seed, margin=0.05)
    p = robot.position(q0)
    s = p @ normals.T - d
    qs, labels, eps = [], [], []
    for k in range(len(normals)):
        near = np.flatnonzero((np.abs(s[:, k]) < 150.0) & (np.argmin(np.abs(s), axis=1) == k))[: int(1.3 * n_per)]
        e = rng.normal(0.0, noise, near.size)
        qk, ok = ik_dls(robot, p[near] - (s[near, k] - e)[:, None] * normals[k], q0=q0[near], position_only=True)
        ok &= np.arange(ok.size) < n_per + np.cumsum(~ok)  # n_per converged contacts
        qs.append(qk[ok][:n_per])
        labels += [f"P{k + 1}"] * len(qs[-1])
        eps.append(e[ok][:n_per])
    return np.vstack(qs), np.array(labels), np.concatenate(eps)


@pytest.fixture(scope="module")
def twin():
    robot = get("abb_irb120").replace(tool=np.array([0.0, 0.0, 120.0]))  # a touch probe 120 mm off the flange
    tw = make_twin(robot, dh_error_mm=0.5, dh_error_deg=0.2, measurement="base_position", tool_error_mm=0.5,
                   noise_mm=0.0, seed=3)
    centre = np.array([300.0, 0.0, 400.0])
    d = NORMALS @ centre
    q, lab, e = plane_contacts(tw.true, NORMALS, d, 150, NOISE, seed=5)
    perm = np.random.default_rng(0).permutation(len(q))
    tr, te = perm[: len(q) // 2], perm[len(q) // 2:]
    return tw, q, lab, e, tr, te


@pytest.fixture(scope="module")
def fitted(twin):
    tw, q, lab, e, tr, te = twin
    meas = PlaneMeasurement.from_samples(tw.nominal, q[tr], lab[tr])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = GeometricCalibrator(tw.nominal, measurement=meas,
                                  identify=PlaneMeasurement.geometry_names(tw.nominal)).fit(
            q[tr], np.zeros(len(tr)), groups=lab[tr])
    return cal, [str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)]


def test_contact_reaches_the_noise_floor_held_out(twin, fitted):
    tw, q, lab, e, tr, te = twin
    cal, _ = fitted
    held = _rmse(cal.residuals(q[te], np.zeros(len(te)), lab[te]))
    floor = _rmse(e[te])
    nominal = _rmse(cal.predict_nominal(q[te]))  # nominal geometry, planes refitted: the "before"
    assert held <= 1.1 * floor, (held, floor)
    assert nominal > 20 * floor, nominal
    # the fitted planes are the true ones, up to what contact cannot see: the joint-1 rotation error (theta1
    # stays nominal, so the planes turn with it about the base z axis)
    N = PlaneMeasurement.normals(cal.theta_[cal.problem_.D:])
    dtheta1 = abs(tw.true.param_vector()[0] - tw.nominal.param_vector()[0])
    angle = np.arccos(np.clip(np.einsum("ki,ki->k", N, NORMALS), -1, 1))
    assert np.all(angle <= dtheta1 + 1e-4), (angle, dtheta1)


def test_identifiable_set_is_named(twin, fitted):
    """What contact cannot see: the base frame (never a candidate), the joint-1 rotation and offset (the planes
    move with them), the last joint's offsets that only the tool point carries, and one length scale (held)."""
    tw, *_ = twin
    cal, warned = fitted
    assert not any(n.startswith("base") for n in cal.identified_)
    assert "d4" not in cal.identified_ and "d4" not in cal.fixed_  # the length scale, held at nominal by identify=
    assert {"theta1", "d1"} <= set(cal.fixed_)
    assert any(m.startswith("plane_") for m in cal.merged_["theta1"]) and \
        any(m.startswith("plane_") for m in cal.merged_["d1"])
    assert {"d6", "a6", "alpha6"} <= set(cal.fixed_)
    assert {"tool_x", "tool_y", "tool_z"} <= set(cal.identified_)
    assert {"a1", "a2", "a3", "d2", "d3", "theta2", "alpha2", "alpha5"} <= set(cal.identified_)
    assert all(f"plane_P{k}_{c}" in cal.identified_ for k in (1, 2, 3) for c in "abd")
    assert warned and "theta1" in warned[0] and "d1" in warned[0]


def test_without_a_length_scale_the_fit_shrinks_the_robot(twin):
    """Why the scale is held: scaling every length keeps each contact on a (scaled) plane, so a free fit
    drives the residuals toward zero by shrinking the robot."""
    tw, q, lab, e, tr, te = twin
    meas = PlaneMeasurement.from_samples(tw.nominal, q[tr], lab[tr])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # every joint length free (a list, not the preset, so the scale reference is not held) and no priors
        cal = GeometricCalibrator(tw.nominal, measurement=meas, priors=False, identify=["dh"]).fit(
            q[tr], np.zeros(len(tr)), groups=lab[tr])
    assert cal.train_rmse_ < 0.5 * _rmse(e[tr])
    assert abs(cal.robot_.param_vector()[tw.nominal.param_names().index("d4")] - 302.0) > 1.0


def test_save_load_round_trip(twin, fitted, tmp_path):
    tw, q, lab, e, tr, te = twin
    cal, _ = fitted
    path = cal.save(tmp_path / "plane.json")
    back = load_calibration(path)
    rec = json.loads(path.read_text())
    assert rec["measurement"]["kind"] == "plane" and rec["measurement"]["planes"] == ["P1", "P2", "P3"]
    assert back.measurement_.planes == cal.measurement_.planes
    np.testing.assert_allclose(back.residuals(q[te], np.zeros(len(te)), lab[te]),
                               cal.residuals(q[te], np.zeros(len(te)), lab[te]), atol=1e-12)
    np.testing.assert_allclose(back.predict_nominal(q[te]), cal.predict_nominal(q[te]), atol=1e-12)
    assert back.identified_ == cal.identified_ and back.fixed_ == cal.fixed_


def test_plan_poses_for_contact(twin):
    tw, q, lab, e, tr, te = twin
    meas = PlaneMeasurement(planes=["P1", "P2", "P3"])
    extras = np.column_stack([meas.angles(NORMALS), NORMALS @ np.array([300.0, 0.0, 400.0])]).ravel()
    cal = GeometricCalibrator(tw.nominal, measurement=meas, identify=PlaneMeasurement.geometry_names(tw.nominal))
    plan = plan_poses(cal, 40, candidates=q, extras=extras, seed=0)  # candidates: contact poses on the planes
    assert plan.measurement == "plane" and plan.q.shape == (40, 6)
    assert "theta1" in plan.fixed and "d1" in plan.fixed and not any(n.startswith("base") for n in plan.parameters)
    assert "d4" not in plan.parameters
    # the plan beats random draws of as many contacts on the D criterion
    assert plan.values["D"] > plan.random_values["D"]
    with pytest.raises(Exception, match="extras"):
        plan_poses(GeometricCalibrator(tw.nominal, measurement=meas), 40, candidates=q)


def test_cli_calibrate_from_a_contact_file(twin, tmp_path):
    import pandas as pd
    from typer.testing import CliRunner

    from robocal.cli import app

    tw, q, lab, e, tr, te = twin
    from robocal.kinematics.robotfile import save_robot_file

    robot_file = save_robot_file(tw.nominal, tmp_path / "probe_robot.yaml")  # the IRB 120 with its 120 mm probe
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i + 1}" for i in range(6)])
    df["face"] = lab
    df.to_csv(tmp_path / "contacts.csv", index=False)
    env = {"COLUMNS": "200"}
    r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "contacts.csv"), "--robot", str(robot_file),
                                 "--measurement", "plane", "--plane-col", "face", "--out", str(tmp_path / "c"),
                                 "--no-report"], env=env)
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "c" / "results.json").read_text())
    assert res["config"]["measurement"] == "plane" and res["config"]["plane_col"] == "face"
    assert "d4" not in res["config"]["identify"] and {"theta1", "d1"} <= set(res["fixed"])
    assert res["held_out"]["calibrated"]["rmse"] <= 1.2 * NOISE < res["held_out"]["nominal"]["rmse"]
    back = load_calibration(tmp_path / "c" / "calibration.json")
    assert back.measurement_.planes == ["P1", "P2", "P3"]
    # the plane column is named when it is missing, and --plane-col needs --measurement plane
    r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "contacts.csv"), "--robot", str(robot_file),
                                 "--measurement", "plane", "--out", str(tmp_path / "d"), "--no-report"], env=env)
    assert r.exit_code == 2 and "--plane-col" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "contacts.csv"), "--plane-col", "face",
                                 "--out", str(tmp_path / "e"), "--no-report"], env=env)
    assert r.exit_code == 2 and "--measurement plane" in r.output


def test_cli_plan_contacts_on_given_planes(tmp_path):
    import pandas as pd
    from typer.testing import CliRunner

    from robocal.cli import app

    planes = "0,0,1,400;1,0,0,300;0,-0.7071,0.7071,282.8"
    r = CliRunner().invoke(app, ["plan", "--measurement", "plane", "--planes", planes, "--n", "40", "--candidates",
                                 "800", "--out", str(tmp_path / "poses.csv")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    poses = pd.read_csv(tmp_path / "poses.csv")
    p = poses[["x_nom", "y_nom", "z_nom"]].to_numpy()
    meas = PlaneMeasurement.from_normals([[0, 0, 1], [1, 0, 0], [0, -0.7071, 0.7071]], [400.0, 300.0, 282.8])
    N, d = meas.normals(meas.initial.ravel()), meas.initial[:, 2]
    assert len(poses) == 40 and np.abs(p @ N.T - d).min(axis=1).max() < 1e-3  # every planned pose touches a plane
    r = CliRunner().invoke(app, ["plan", "--measurement", "plane", "--n", "30", "--out", str(tmp_path / "p2.csv")])
    assert r.exit_code == 2 and "--planes" in r.output


def test_the_bare_measurement_name_works_like_the_instance(twin, fitted):
    """GeometricCalibrator(robot, measurement="plane") takes its planes from the labels (groups) and holds the
    length scale itself: the same held-out contact error as the explicit measurement and identify list."""
    tw, q, lab, e, tr, te = twin
    cal, _ = fitted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bare = GeometricCalibrator(tw.nominal, measurement="plane", priors=False).fit(
            q[tr], np.zeros(len(tr)), groups=lab[tr])
    assert PlaneMeasurement.scale_reference(tw.nominal) not in bare.identified_
    held = _rmse(bare.residuals(q[te], np.zeros(len(te)), lab[te]))
    assert held <= 1.1 * _rmse(e[te]), (held, _rmse(e[te]))
    np.testing.assert_allclose(held, _rmse(cal.residuals(q[te], np.zeros(len(te)), lab[te])), rtol=0.05)
