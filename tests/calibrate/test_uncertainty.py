"""Parameter covariance, predicted uncertainty and their coverage on digital twins (issue 14).

Coverage is measured on twins whose truth is known. Per-twin fractions vary a
lot (all held-out points of one twin share its one parameter error), so the
rates asserted are pooled over 20 twins:

* held-out positions: the TRUE error (noise-free true position minus the
  calibrated prediction) inside the predicted 95 % interval, per component
  (``prediction +- t std``) and as the 3-D ellipsoid (``e^T C^-1 e <= 3 F``);
* parameters: the interval of each identified parameter that has a true
  counterpart (DH rows, base pose, tool offset of the twin) covering the true
  value. The twin's errors in the parameters that the identifiability test
  fixes (theta1, d1, d3, a5, alpha5, theta6, d6, a6, alpha6 on the IRB 120) are
  set to zero, so that the truth lies in the identified parameter space;
  otherwise base_rz carries theta1's error and so on, and the identified values
  have no true counterpart of their own.

The position checks use the twin as drawn (default ``make_twin``: DH errors in
every parameter, the tool on the last axis, where the fixed parameters' errors
are absorbed by the identified ones). With the true tool point 1 mm off the last
axis (``tool_error_mm=1``) a5 and alpha5, fixed at the nominal geometry, become
real unmodelled errors and the pooled coverage drops (about 92 % per component,
90 % ellipsoid over 100 twins; 94 % / 93 % with ``relinearize=2``): the
covariance covers the noise, not a model that lacks a parameter.
"""

import dataclasses
import json
import os
import warnings

import numpy as np
import pandas as pd
import pytest

from robocal import robots
from robocal.calibrate import DeltaCalibrator, GeometricCalibrator
from robocal.calibrate import uncertainty as U
from robocal.calibrate.runner import parameter_rows, run_calibration
from robocal.errors import DataError, NotFittedError, ShapeError
from robocal.kinematics.delta import ERROR_PARAM_NAMES, DeltaErrors, default_delta
from robocal.simulate import make_twin, sample_joints

FULL = os.environ.get("ROBOCAL_FULL") == "1"
# joint 6 of the IRB 120 turns beyond 2 pi, which the unit check flags as a possible degree value
pytestmark = pytest.mark.filterwarnings("ignore::robocal.errors.UnitsWarning")
IRB = robots.get("abb_irb120")
NOISE = 0.02
N_TRAIN, N_TEST = 150, 100


def _fit(est, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return est.fit(*args)


def _q(robot, n, seed):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # joint 6 of the IRB 120 turns beyond 2 pi (a UnitsWarning)
        return sample_joints(robot, n, seed=seed)


def _truth_in_identified_space(tw, fixed, names):
    """The twin with zero error in the parameters the calibration fixes (the truth is then identifiable)."""
    err = np.array(tw.dh_errors, float)
    for nm in fixed:
        i = names.index(nm)
        if i < err.size:
            err.flat[i] = 0.0
    return dataclasses.replace(tw, true=tw.true.replace(dh=np.asarray(tw.nominal.dh) + err), dh_errors=err)


def _irb_coverage(n_twins, seed0=0):
    """Per twin: position z-checks (twin as drawn, and after a re-registration) and parameter z-scores."""
    comp, ell, reg_comp, zs, sig, per_twin = [], [], [], [], [], []
    fixed = names = None
    for k in range(n_twins):
        s = seed0 + k
        tw = make_twin(IRB, seed=s, noise_mm=NOISE)
        q, qt = _q(tw.nominal, N_TRAIN, 1000 + s), _q(tw.nominal, N_TEST, 2000 + s)
        # plain least squares: the s^2 (J^T J)^-1 formula under test (the priors' posterior: test_priors.py)
        cal = _fit(GeometricCalibrator(tw.nominal, measurement="position", priors=False), q,
                   tw.measure(q, seed=3000 + s))
        dof = cal.uncertainty_.dof
        pred, std = cal.predict(qt, return_std=True)
        err = tw.true_values(qt) - pred  # TRUE error of the calibrated prediction
        f, _ = U.interval_coverage(err, std**2, dof=dof)
        comp.append(f)
        per_twin.append(f)
        ell.append(U.interval_coverage(err, cal.predict_covariance(qt), dof=dof, kind="ellipsoid")[0])
        sig.append(np.sqrt(cal.uncertainty_.residual_variance))
        # the same calibration re-registered in a moved instrument frame from 10 points
        tw2 = tw.new_session(base_pose=[1500.0, -300.0, 100.0, 0.01, -0.02, 1.0])
        qr = _q(tw.nominal, 10, 4000 + s)
        reg = cal.register(qr, tw2.measure(qr, seed=5000 + s))
        p2, s2 = reg.predict(qt, return_std=True)
        reg_comp.append(U.interval_coverage(tw2.true_values(qt) - p2, s2**2, dof=dof)[0])
        # parameters: truth made identifiable
        if fixed is None:
            fixed, names = list(cal.fixed_), list(cal.param_names_)
        tz = _truth_in_identified_space(tw, fixed, names)
        c2 = _fit(GeometricCalibrator(tz.nominal, measurement="position", priors=False), q,
                  tz.measure(q, seed=3000 + s))
        assert c2.fixed_ == fixed
        truth = dict(zip(tz.true.param_names(), tz.true.param_vector()))  # DH, base pose, tool
        t = U.t_quantile(0.95, c2.uncertainty_.dof)
        for nm in c2.uncertainty_.names:
            if nm in truth:
                lo, hi = c2.intervals_[nm]
                zs.append(((c2.theta_[c2.param_names_.index(nm)] - truth[nm]) / c2.std_errors_[nm], lo <= truth[nm] <= hi))
        assert abs(t - 1.966) < 0.01  # m - p = 450 - 24 = 426 degrees of freedom
    z = np.array([a for a, _ in zs])
    return {"component": float(np.mean(comp)), "ellipsoid": float(np.mean(ell)),
            "registered": float(np.mean(reg_comp)), "param": float(np.mean([b for _, b in zs])),
            "n_params": len(zs), "z_std": float(z.std()), "sigma": np.array(sig), "per_twin": np.array(per_twin),
            "fixed": fixed}


@pytest.fixture(scope="module")
def irb20():
    return _irb_coverage(20)


# ---------------------------------------------------------------------------- the formula
def test_parameter_covariance_is_s2_inverse_normal_matrix_for_badly_scaled_columns():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(60, 4)) * np.array([1e3, 1.0, 1e-3, 5.0])  # mm vs rad columns
    x = np.array([0.1, -2.0, 300.0, 1.0])
    y = A @ x + rng.normal(0, 0.05, 60)
    xh, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = A @ xh - y
    cov = U.parameter_covariance(A, r, ["a", "b", "c", "d"])
    s2 = r @ r / (60 - 4)
    np.testing.assert_allclose(cov.covariance, s2 * np.linalg.inv(A.T @ A), rtol=1e-9)
    np.testing.assert_allclose(cov.std, np.sqrt(np.diag(cov.covariance)))
    assert cov.dof == 56 and cov.rank == 4 and cov.residual_variance == pytest.approx(s2)
    iv = cov.intervals(xh)
    from scipy import stats

    np.testing.assert_allclose(iv[:, 1] - xh, stats.t.ppf(0.975, 56) * cov.std)
    assert U.t_quantile(0.95) == pytest.approx(1.959964, abs=1e-6)
    assert U.ellipsoid_quantile(3, 0.95) == pytest.approx(7.814728, abs=1e-6)
    with pytest.raises(ShapeError):
        U.parameter_covariance(A, r[:-1])
    with pytest.raises(DataError, match="level"):
        U.t_quantile(1.5)


def test_interval_coverage_of_gaussian_draws_is_the_level():
    rng = np.random.default_rng(1)
    L = rng.normal(size=(3, 3))
    C = L @ L.T + 0.1 * np.eye(3)
    e = rng.multivariate_normal(np.zeros(3), C, size=20000)
    Cs = np.broadcast_to(C, (20000, 3, 3))
    assert U.interval_coverage(e, Cs)[0] == pytest.approx(0.95, abs=0.006)
    assert U.interval_coverage(e, Cs, kind="ellipsoid")[0] == pytest.approx(0.95, abs=0.006)
    assert U.interval_coverage(e[:, 0], C[0, 0] * np.ones(20000))[0] == pytest.approx(0.95, abs=0.006)


# ---------------------------------------------------------------------------- coverage on IRB 120 twins
def test_held_out_positions_true_error_within_the_95_interval_irb120(irb20):
    """IRB 120 twin, position measurement, 150 poses, 0.02 mm noise, 20 twins pooled (2000 held-out points)."""
    assert 0.90 <= irb20["component"] <= 0.98, irb20  # per component: |e_k| <= t std_k
    assert 0.90 <= irb20["ellipsoid"] <= 0.98, irb20  # 3-D: e^T C^-1 e <= 3 F(3, dof)
    assert 0.90 <= irb20["registered"] <= 0.98, irb20  # re-registered from 10 points in a moved frame
    np.testing.assert_allclose(irb20["sigma"], NOISE, rtol=0.12)  # s estimates the noise


def test_parameter_intervals_cover_the_true_parameters_over_20_twins(irb20):
    assert irb20["fixed"] == ["theta1", "d1", "d3", "a5", "alpha5", "theta6", "d6", "a6", "alpha6"]
    assert irb20["n_params"] == 20 * 24  # 15 DH + 6 base + 3 tool per twin
    assert 0.90 <= irb20["param"] <= 0.98, irb20
    assert 0.85 <= irb20["z_std"] <= 1.15, irb20  # standardised errors have unit spread


@pytest.mark.slow
def test_coverage_over_100_twins():
    """The rates above over 100 twins (about 40 s; ROBOCAL_FULL=1)."""
    if not FULL:
        pytest.skip("100 twins take about 40 s; run with ROBOCAL_FULL=1")
    res = _irb_coverage(100, seed0=100)
    for k in ("component", "ellipsoid", "registered", "param"):
        assert 0.92 <= res[k] <= 0.975, (k, res)


# ---------------------------------------------------------------------------- Delta
def test_delta_calibrator_covariance_coverage_over_20_twins():
    rob = default_delta()
    zs, pos, reg = [], [], []
    for s in range(20):
        rng = np.random.default_rng(s)
        v = DeltaErrors.random(rng, phi_range_deg=(0.0, 0.1)).vector()
        v[[3, 4, 5, 18, 19, 20]] = 0.0  # dr and dc: fixed by the rank test (not separable from dR, dLb)
        err = DeltaErrors.from_vector(v)
        th = rob.ik(rob.workspace.sample(150, seed=rng))
        cal = _fit(DeltaCalibrator(), th, rob.fk(th, err) + rng.normal(0, 0.01, (150, 3)))
        assert set(cal.fixed_) == {"dr1", "dr2", "dr3", "dc1", "dc2", "dc3"}
        assert list(cal.std_errors_) == cal.free_ and cal.covariance_.shape == (15, 15)
        idx = [ERROR_PARAM_NAMES.index(nm) for nm in cal.free_]
        lo, hi = np.array([cal.intervals_[nm] for nm in cal.free_]).T
        zs.extend((lo <= v[idx]) & (v[idx] <= hi))
        tht = rob.ik(rob.workspace.sample(100, seed=rng))
        P, sd = cal.predict(tht, return_std=True)
        pos.append(U.interval_coverage(rob.fk(tht, err) - P, sd**2, dof=cal.uncertainty_.dof)[0])
        from robocal.kinematics.frames import pose_to_matrix

        F = pose_to_matrix([10.0, -20.0, 5.0, 0.01, 0.02, 0.3])
        ths = rob.ik(rob.workspace.sample(8, seed=rng))
        r = cal.register(ths, rob.fk(ths, err) @ F[:3, :3].T + F[:3, 3] + rng.normal(0, 0.01, (8, 3)))
        P2, sd2 = r.predict(tht, return_std=True)
        reg.append(U.interval_coverage(rob.fk(tht, err) @ F[:3, :3].T + F[:3, 3] - P2, sd2**2)[0])
        assert np.all(sd2 > sd)  # the frame from 8 points adds its own uncertainty
    assert 0.90 <= np.mean(zs) <= 0.98 and len(zs) == 300
    assert 0.90 <= np.mean(pos) <= 0.98
    assert 0.90 <= np.mean(reg) <= 0.98


def test_delta_save_load_round_trip_with_covariance(tmp_path):
    rob = default_delta()
    rng = np.random.default_rng(3)
    err = DeltaErrors.random(rng)
    th = rob.ik(rob.workspace.sample(60, seed=rng))
    cal = _fit(DeltaCalibrator(), th, rob.fk(th, err) + rng.normal(0, 0.01, (60, 3)))
    back = DeltaCalibrator.load(cal.save(tmp_path / "d.json"))
    np.testing.assert_array_equal(back.covariance_, cal.covariance_)
    assert back.std_errors_ == cal.std_errors_ and back.intervals_ == cal.intervals_
    assert back.to_dict() == cal.to_dict()
    reg = cal.register(th[:6], cal.predict(th[:6]) + 1.0)
    back = DeltaCalibrator.from_dict(json.loads(json.dumps(reg.to_dict())))
    np.testing.assert_array_equal(back.predict(th, return_std=True)[1], reg.predict(th, return_std=True)[1])
    d = cal.to_dict()
    d.pop("covariance")  # a file written before covariances existed
    old = DeltaCalibrator.from_dict(d)
    np.testing.assert_array_equal(old.predict(th), cal.predict(th))
    with pytest.raises(DataError, match="no parameter covariance"):
        old.predict(th, return_std=True)
    with pytest.raises(NotFittedError):
        DeltaCalibrator().predict(th, return_std=True)


def test_delta_population_method_has_covariance_at_its_solution():
    rob = default_delta()
    rng = np.random.default_rng(4)
    err = DeltaErrors.random(rng)
    th = rob.ik(rob.workspace.sample(80, seed=rng))
    y = rob.fk(th, err) + rng.normal(0, 0.01, (80, 3))
    cal = _fit(DeltaCalibrator(params=("dLa", "dtheta"), method="pso", max_iter=20, bound=0.5), th, y)
    P, sd = cal.predict(th, return_std=True)
    r = (P - y).ravel()
    assert cal.uncertainty_.residual_variance == pytest.approx(r @ r / (240 - len(cal.free_)), rel=1e-9)
    assert sd.shape == (80, 3) and np.all(np.isfinite(sd)) and np.all(sd > 0)


# ---------------------------------------------------------------------------- GeometricCalibrator API
@pytest.fixture(scope="module")
def pos_fit():
    tw = make_twin(IRB, seed=7, noise_mm=NOISE)
    q = _q(tw.nominal, 120, 7)
    y = tw.measure(q, seed=8)
    return tw, q, y, _fit(GeometricCalibrator(tw.nominal, measurement="position"), q, y)


def test_covariance_attributes_exclude_fixed_and_merged_parameters(pos_fit):
    _, q, y, cal = pos_fit
    p = len(cal.identified_)
    assert cal.covariance_.shape == (p, p) and cal.uncertainty_.names == cal.identified_
    assert set(cal.std_errors_) == set(cal.identified_) and not set(cal.std_errors_) & set(cal.fixed_)
    assert cal.uncertainty_.dof == 3 * 120 - p
    r = cal.residuals(q, y)
    assert cal.uncertainty_.residual_variance == pytest.approx(np.sum(r**2) / (360 - p), rel=1e-9)
    for nm, (lo, hi) in cal.intervals_.items():
        v = cal.theta_[cal.param_names_.index(nm)]
        assert lo < v < hi and (hi - v) == pytest.approx(U.t_quantile(0.95, 360 - p) * cal.std_errors_[nm])
    assert cal.parameter_intervals(0.99)["a2"][1] > cal.intervals_["a2"][1]
    rows = {r["name"]: r for r in parameter_rows(cal)}
    for nm in cal.fixed_:
        assert rows[nm]["std_error"] is None and rows[nm]["ci95_low"] is None and not rows[nm]["identified"]
    th2 = rows["theta2"]
    assert th2["unit"] == "deg" and th2["std_error"] == pytest.approx(np.rad2deg(cal.std_errors_["theta2"]))
    assert th2["ci95_low"] < th2["calibrated"] < th2["ci95_high"]
    assert rows["a2"]["std_error"] == pytest.approx(cal.std_errors_["a2"])


def test_predict_return_std_shapes_and_uncertainty(pos_fit):
    _, q, _, cal = pos_fit
    p, s = cal.predict(q[:7], return_std=True)
    np.testing.assert_array_equal(p, cal.predict(q[:7]))
    assert s.shape == (7, 3) and np.all(s > 0)
    u = cal.predict_uncertainty(q[:7])
    np.testing.assert_allclose(u["std"], s)
    np.testing.assert_allclose(u["upper"] - u["prediction"], u["quantile"] * s)
    C = cal.predict_covariance(q[:7])
    np.testing.assert_allclose(np.sqrt(np.diagonal(C, axis1=1, axis2=2)), s)
    assert np.all(u["radius"] >= np.sqrt(u["ellipsoid_quantile"] * np.diagonal(C, axis1=1, axis2=2)).max(axis=1) - 1e-15)
    with pytest.raises(NotFittedError):
        GeometricCalibrator(IRB, measurement="position").predict(q, return_std=True)


def test_predicted_std_matches_monte_carlo_over_the_parameter_covariance_for_pose_data():
    """The propagated std equals the spread of predictions of parameters drawn from N(theta, Cov)."""
    from scipy.spatial.transform import Rotation

    from robocal.kinematics.chain import Chain
    from robocal.kinematics.frames import matrix_to_pose

    tw = make_twin(IRB, seed=2, noise_mm=NOISE)
    chain = Chain.from_serial(tw.nominal)
    q = _q(tw.nominal, 80, 2)
    pose = matrix_to_pose(tw.true.fk(q))
    pose += np.random.default_rng(2).normal(0, 1, pose.shape) * np.r_[[NOISE] * 3, [NOISE / 100] * 3]
    cal = _fit(GeometricCalibrator(chain, measurement="pose"), q, pose)
    qt = q[:5]
    pred, std = cal.predict(qt, return_std=True)
    assert pred.shape == std.shape == (5, 6)
    rng = np.random.default_rng(0)
    idx = [cal.param_names_.index(nm) for nm in cal.uncertainty_.names]
    draws = rng.multivariate_normal(np.zeros(len(idx)), cal.covariance_, size=400)
    D = len(cal.robot_nominal_.param_names())
    pos, rot = [], []
    R0 = cal.robot_.fk(qt)[:, :3, :3]
    for d in draws:
        th = cal.theta_.copy()
        th[idx] += d
        F = cal.robot_nominal_.from_param_vector(th[:D]).fk(qt)
        pos.append(F[:, :3, 3])
        rot.append(Rotation.from_matrix(F[:, :3, :3] @ np.swapaxes(R0, 1, 2)).as_rotvec())
    np.testing.assert_allclose(np.std(pos, axis=0), std[:, :3], rtol=0.15)
    np.testing.assert_allclose(np.std(rot, axis=0), std[:, 3:], rtol=0.15)


def test_distance_and_population_methods_return_std(pos_fit):
    tw = make_twin(IRB, seed=1, noise_mm=NOISE, measurement="distance")
    q = _q(tw.nominal, 100, 1)
    L = tw.measure(q, seed=2)
    cal = _fit(GeometricCalibrator(tw.nominal, measurement="distance"), q, L)
    p, s = cal.predict(q[:4], return_std=True)
    assert p.shape == s.shape == (4,) and np.all(s > 0)
    assert {"pd_x", "pd_y", "pd_z"} <= set(cal.std_errors_)
    _, qp, yp, _ = pos_fit
    pso = _fit(GeometricCalibrator(IRB, measurement="position", method="pso", max_iter=15, pop_size=20, seed=0), qp, yp)
    p, s = pso.predict(qp[:4], return_std=True)
    r = pso.residuals(qp, yp)
    assert pso.uncertainty_.residual_variance == pytest.approx(np.sum(r**2) / pso.uncertainty_.dof, rel=1e-9)
    assert s.shape == (4, 3) and np.all(np.isfinite(s)) and np.all(s > 0)


def test_save_load_round_trip_keeps_the_covariance_exactly(pos_fit, tmp_path):
    tw, q, y, cal = pos_fit
    back = GeometricCalibrator.load(cal.save(tmp_path / "cal.json"))
    np.testing.assert_array_equal(back.covariance_, cal.covariance_)
    assert back.std_errors_ == cal.std_errors_ and back.intervals_ == cal.intervals_
    assert back.uncertainty_.dof == cal.uncertainty_.dof
    np.testing.assert_array_equal(back.predict(q, return_std=True)[1], cal.predict(q, return_std=True)[1])
    assert back.to_json() == cal.to_json()
    obj = cal.to_json()
    obj.pop("covariance")  # a file written before covariances existed
    old = GeometricCalibrator.from_json(obj)
    assert old.covariance_ is None and old.std_errors_ == {}
    assert all(r["std_error"] is None for r in parameter_rows(old))
    with pytest.raises(DataError, match="no parameter covariance"):
        old.predict(q, return_std=True)


def test_bootstrap_over_samples_and_runs(pos_fit):
    _, q, y, cal = pos_fit
    b = cal.bootstrap(q, y, n=30, seed=0)
    assert b["names"] == cal.uncertainty_.names and b["samples"].shape == (30, len(b["names"]))
    assert b["n_valid"] == 30 and b["over"] == "samples"
    ratio = b["std"] / cal.uncertainty_.std
    assert 0.7 <= np.median(ratio) <= 1.4, ratio  # bootstrap and covariance agree on these data
    assert np.all((b["interval"][:, 0] < b["estimate"]) & (b["estimate"] < b["interval"][:, 1]))
    b2 = cal.bootstrap(q[:60], y[:60], n=2, seed=5, runs=np.repeat(np.arange(12), 5))
    b3 = cal.bootstrap(q[:60], y[:60], n=2, seed=5, runs=np.repeat(np.arange(12), 5))
    assert b2["over"] == "groups"
    np.testing.assert_array_equal(b2["samples"], b3["samples"])  # seeded
    with pytest.raises(DataError, match="at least 2"):
        cal.bootstrap(q, y, n=1)


# ---------------------------------------------------------------------------- files
def test_run_calibration_writes_std_errors_and_intervals(tmp_path):
    tw = make_twin(IRB, seed=3, noise_mm=NOISE)
    q = _q(tw.nominal, 80, 3)
    y = tw.measure(q, seed=4)
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i}" for i in range(1, 7)])
    df[["x", "y", "z"]] = y
    df["run"] = np.repeat(np.arange(8), 10)
    df.to_csv(tmp_path / "d.csv", index=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_calibration(tmp_path / "d.csv", robot="abb_irb120", measurement="position", out=tmp_path / "cal",
                              split="random", bootstrap=5, bootstrap_runs=True)
    u = res["uncertainty"]
    assert u["dof"] == 240 - len(res["identified"]) and set(u["std_errors"]) == set(res["identified"])
    assert u["excluded"]["fixed"] == res["fixed"] and u["bootstrap"]["over"] == "runs"
    on_disk = json.loads((tmp_path / "cal" / "results.json").read_text())
    assert on_disk["uncertainty"]["std_errors"] == u["std_errors"]
    p = pd.read_csv(tmp_path / "cal" / "parameters.csv")
    assert list(p.columns[-3:]) == ["std_error", "ci95_low", "ci95_high"]
    ident = p[p["identified"]]
    assert ident["std_error"].notna().all() and p[~p["identified"]]["std_error"].isna().all()
    assert ((ident["ci95_low"] < ident["calibrated"]) & (ident["calibrated"] < ident["ci95_high"])).all()
    row = p.set_index("name").loc["theta2"]
    assert row["std_error"] == pytest.approx(u["std_errors"]["theta2"], rel=1e-9)  # degrees in both
    assert [r["name"] for r in on_disk["parameters"]] == list(p["name"])
    from robocal.calibrate import export_calibration

    e = pd.read_csv(export_calibration(tmp_path / "cal", "csv", tmp_path / "export.csv"))
    assert list(e.columns) == ["name", "group", "unit", "nominal", "calibrated", "difference", "identified",
                               "std_error", "ci95_low", "ci95_high"]
    np.testing.assert_allclose(e["std_error"], p["std_error"])
