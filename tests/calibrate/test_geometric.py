"""GeometricCalibrator on the digital twin and on bad input."""

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator, load_calibration
from robocal.errors import DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, ShapeError, UnknownNameError
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rmse(a):
    a = np.asarray(a)
    return float(np.sqrt(np.mean(a**2 if a.ndim == 1 else np.sum(a**2, axis=1))))


@pytest.fixture(scope="module")
def robot():
    return get("abb_irb120")


def _twin_data(robot, measurement, n_train=300, n_test=300, seed=1, **kw):
    tw = make_twin(robot, dh_error_mm=0.5, dh_error_deg=0.2, measurement=measurement, noise_mm=0.02, seed=seed, **kw)
    q = sample_joints(tw.nominal, n_train + n_test, seed=seed + 10, margin=0.05)
    y, noise = tw.measure(q, seed=seed + 20, return_noise=True)
    return tw, q[:n_train], y[:n_train], q[n_train:], y[n_train:], noise[n_train:]


@pytest.mark.parametrize("measurement", ["position", "distance"])
def test_lm_reaches_noise_floor_on_twin(robot, measurement):
    tw, qtr, ytr, qte, yte, nte = _twin_data(robot, measurement)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(tw.nominal, measurement=measurement, method="lm").fit(qtr, ytr)
    held = _rmse(cal.residuals(qte, yte))
    floor = _rmse(nte)
    nominal = _rmse(yte - cal.predict_nominal(qte))
    assert held <= 1.1 * floor, (held, floor)
    assert nominal > 10 * floor  # the errors were real
    assert cal.robot_.n_joints == 6 and np.isfinite(cal.condition_number_)


def test_identifiability_names_redundant_parameters(robot):
    tw, qtr, ytr, *_ = _twin_data(robot, "distance", n_train=120, n_test=1)
    with pytest.warns(IdentifiabilityWarning, match=r"theta1 \(merged with pd_x, pd_y\).*d1 \(merged with pd_z\)"):
        cal = GeometricCalibrator(tw.nominal, measurement="distance", relinearize=0).fit(qtr, ytr)
    assert {"theta1", "d1", "d3"} <= set(cal.fixed_) and cal.merged_["d3"] == ["d2"]
    assert "theta1" not in cal.identified_ and "pd_x" in cal.identified_
    assert cal.identifiability_[0]["n_identified"] == len(cal.identified_)
    with pytest.warns(IdentifiabilityWarning, match="theta1"):
        pos = GeometricCalibrator(tw.nominal, measurement="position").fit(
            qtr, make_twin(robot, measurement="position", seed=1).measure(qtr, seed=0))
    assert "base_x" in pos.identified_ and "tool_z" in pos.identified_ and "d6" in pos.fixed_


def test_population_method_improves_and_is_seeded(robot):
    tw, qtr, ytr, qte, yte, _ = _twin_data(robot, "distance", n_train=150, n_test=100, seed=2)
    kw = dict(measurement="distance", method="mrbmo", pop_size=20, max_iter=15, tol=None, seed=3,
              fallback_to_initial=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        a = GeometricCalibrator(tw.nominal, **kw).fit(qtr, ytr)
        b = GeometricCalibrator(tw.nominal, **kw).fit(qtr, ytr)
    h = np.array(a.history_["rmse"])
    assert len(h) == 16 and np.all(np.diff(h) <= 1e-12) and h[-1] < h[0]
    np.testing.assert_array_equal(a.theta_, b.theta_)
    # the batched objective equals the model evaluated member by member
    assert a.train_rmse_ == pytest.approx(h[-1], rel=1e-9)


def test_session_offsets_recovered(robot):
    tw = make_twin(robot, measurement="distance", noise_mm=0.02, seed=4)
    q = sample_joints(tw.nominal, 200, seed=5, margin=0.05)
    groups = np.repeat(np.arange(4), 50)
    offs = {"0": 0.0, "1": 1.5, "2": -2.0, "3": 3.0}
    L = tw.measure(q, seed=6, groups=groups, session_offsets=offs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        plain = GeometricCalibrator(tw.nominal, measurement="distance").fit(q, L)
        cal = GeometricCalibrator(tw.nominal, measurement="distance", session_offsets=True).fit(q, L, groups=groups)
    got = np.array([cal.extras_[f"offset_{g}"] for g in range(4)])
    want = np.array([offs[str(g)] for g in range(4)])
    np.testing.assert_allclose(got - got[0], want - want[0], atol=0.05)
    assert cal.train_rmse_ < 0.03 < plain.train_rmse_


def test_save_load_roundtrip_and_corrupt_files(robot, tmp_path):
    tw, qtr, ytr, qte, yte, _ = _twin_data(robot, "distance", n_train=100, n_test=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        # plain LM (with priors a least-squares pass and the setup fit come first: more Jacobians than iterations)
        cal = GeometricCalibrator(tw.nominal, measurement="distance", priors=False).fit(qtr, ytr)
    path = cal.save(tmp_path / "cal.json")
    back = load_calibration(path)
    np.testing.assert_allclose(back.predict(qte), cal.predict(qte), atol=1e-10)
    np.testing.assert_allclose(back.predict_nominal(qte), cal.predict_nominal(qte), atol=1e-10)
    assert back.identified_ == cal.identified_ and back.errors_ == cal.errors_
    rows = cal.dh_table()
    assert len(rows) == 6 and rows[1]["dd_mm"] == pytest.approx(cal.errors_["d2"])
    obj = json.loads(path.read_text())
    obj["version"] = 99
    (tmp_path / "v.json").write_text(json.dumps(obj))
    with pytest.raises(ModelFileError, match="version 99"):
        GeometricCalibrator.load(tmp_path / "v.json")
    (tmp_path / "bad.json").write_text('{"format": "robocal.GeometricCalibrator", "vers')
    with pytest.raises(ModelFileError, match="not valid JSON"):
        GeometricCalibrator.load(tmp_path / "bad.json")
    del obj["theta"]
    obj["version"] = 1
    (tmp_path / "miss.json").write_text(json.dumps(obj))
    with pytest.raises(ModelFileError, match="incomplete"):
        GeometricCalibrator.load(tmp_path / "miss.json")


def test_bad_input(robot):
    tw, qtr, ytr, *_ = _twin_data(robot, "distance", n_train=40, n_test=1)
    cal = GeometricCalibrator(tw.nominal, measurement="distance")
    with pytest.raises(NotFittedError):
        cal.predict(qtr)
    with pytest.raises(DataError, match=r"10 sample\(s\) give 10 equation\(s\) for 27 parameters"):
        GeometricCalibrator(tw.nominal, measurement="distance", priors=False).fit(qtr[:10], ytr[:10])
    # with priors (the default) the geometry is regularised: only the setup (the fixed point) needs equations
    with pytest.raises(DataError, match=r"3 sample\(s\) give 3 equation\(s\).*at least 4 poses"):
        cal.fit(qtr[:3], ytr[:3])
    y = ytr.copy()
    y[[4, 9]] = np.nan
    with pytest.raises(DataError, match=r"\(4, 9\)"):
        cal.fit(qtr, y)
    q = qtr.copy()
    q[2, 3] = np.inf
    with pytest.raises(DataError, match="q has"):
        cal.fit(q, ytr)
    with pytest.raises(UnknownNameError, match="mrbmo"):
        GeometricCalibrator(tw.nominal, method="simplex").fit(qtr, ytr)
    with pytest.raises(UnknownNameError, match="choose one of"):
        GeometricCalibrator(tw.nominal, measurement="laser").fit(qtr, ytr)
    with pytest.raises(ShapeError, match="measurement='position' expects"):
        GeometricCalibrator(tw.nominal, measurement="position").fit(qtr, ytr)
    with pytest.raises(ShapeError, match="measurement='distance' expects"):
        GeometricCalibrator(tw.nominal, measurement="distance").fit(qtr, np.column_stack([ytr] * 3))
    with pytest.raises(DataError, match="groups"):
        GeometricCalibrator(tw.nominal, session_offsets=True).fit(qtr, ytr)
    with pytest.raises(UnknownNameError, match="valid names"):
        GeometricCalibrator(tw.nominal, identify=["d2", "zeta"]).fit(qtr, ytr)


def test_implausible_geometry_on_robotcali_is_flagged(robot):
    """Unbounded LM on RobotCali explains run offsets with absurd DH errors; the box keeps them physical."""
    from robocal.data import load_robotcali

    d = load_robotcali()
    q, L = d.q[:300], d.L[:300]
    with pytest.warns(IdentifiabilityWarning, match="physically implausible"):
        wild = GeometricCalibrator(robot, measurement="distance", relinearize=0).fit(q, L)
    assert wild.implausible_
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        boxed = GeometricCalibrator(robot, measurement="distance", bounds="box").fit(q, L)
    assert boxed.implausible_ == []
    assert all(abs(v) <= 2.0 + 1e-9 for k, v in boxed.errors_.items() if k[0] in "da" and not k.startswith("alpha"))


def test_population_method_never_returns_worse_than_nominal(robot):
    tw, qtr, ytr, qte, yte, _ = _twin_data(robot, "distance", n_train=100, n_test=10, seed=5)
    from robocal.errors import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        raw = GeometricCalibrator(tw.nominal, method="pso", pop_size=5, max_iter=1, tol=None, seed=0,
                                  fallback_to_initial=False).fit(qtr, ytr)
        nominal_rmse = _rmse(ytr - raw.predict_nominal(qtr))
        assert raw.train_rmse_ > nominal_rmse  # 10 random points in the box are worse than the nominal
        with pytest.warns(ConvergenceWarning, match="did not improve"):
            safe = GeometricCalibrator(tw.nominal, method="pso", pop_size=5, max_iter=1, tol=None, seed=0).fit(qtr, ytr)
    assert safe.train_rmse_ == pytest.approx(nominal_rmse, rel=1e-9)


# ---------------------------------------------------------------- the one-pass LM problem
def _generic_residuals(meas, robot, q, Y, groups, th):
    D = robot.n_params
    return (meas.predict(robot.from_param_vector(th[:D]), q, th[D:], groups) - Y).ravel()


def _batched_jacobian(robot, q, th):
    """Tool-position Jacobian (M, 3, D) through the multi-set kernel (an independent code path)."""
    dh, base, tool = robot.split_params(np.stack([th, th]))
    return robot.param_jacobian(q, dh, base=base, tool=tool)[0]


@pytest.mark.parametrize("measurement", ["distance", "position"])
def test_lm_problem_matches_generic_model(robot, measurement):
    from robocal.measure import DistanceMeasurement, get_measurement
    from robocal.measure.models import LeastSquaresProblem

    rng = np.random.default_rng(7)
    q = sample_joints(robot, 60, seed=8, margin=0.05)
    groups = np.repeat(["a", "b", "c"], 20)
    base = robot.replace(base=np.array([[0.0, -1, 0, 900], [1, 0, 0, -300], [0, 0, 1, 50], [0, 0, 0, 1]]),
                         tool=np.array([5.0, -3.0, 40.0]))
    if measurement == "distance":
        meas = DistanceMeasurement(sessions=["a", "b", "c"], default_offset=0.3)
        extras = np.array([600.0, -200.0, 100.0, 1.0, -2.0, 0.5])
    else:
        meas = get_measurement("position")
        extras = np.zeros(0)
    th = np.concatenate([base.param_vector(), extras])
    th[: 4 * 6] += rng.normal(0, 1e-2, 24)
    Y = meas.predict(base, q, extras, groups) + rng.normal(0, 0.1, (60, meas.n_values))
    free = np.sort(rng.choice(th.size, 14, replace=False))
    if measurement == "distance":
        free = np.union1d(free, [th.size - 5, th.size - 1])  # pd_y and a session offset
    prob = LeastSquaresProblem(meas, base, q, Y, groups, th, free)
    x = rng.normal(0, 1e-3, free.size)
    th_x = th.copy()
    th_x[free] += x
    np.testing.assert_allclose(prob.residuals(x), _generic_residuals(meas, base, q, Y, groups, th_x), rtol=0, atol=1e-9)
    JT = prob.jacobian_t(x)
    assert JT.shape == (free.size, 60 * meas.n_values) and JT.flags.c_contiguous
    # reference: the multi-set kernel's position Jacobian, chained through the model by hand
    D = base.n_params
    Jp = _batched_jacobian(base, q, th_x[:D])  # (M, 3, D)
    if measurement == "distance":
        diff = base.chain_frames(q, th_x[:D]).position - th_x[D:D + 3]
        u = diff / np.linalg.norm(diff, axis=1, keepdims=True)
        Jfull = np.concatenate([np.einsum("mr,mrk->mk", u, Jp), -u,
                                (groups[:, None] == np.array(["a", "b", "c"])).astype(float)], axis=1)
    else:
        Jfull = Jp.reshape(60 * 3, D)
    np.testing.assert_allclose(JT.T, Jfull[:, free], rtol=1e-10, atol=1e-9)
    # and central finite differences of the residuals
    h = 1e-6
    fd = np.stack([(prob.residuals(x + h * e) - prob.residuals(x - h * e)) / (2 * h) for e in np.eye(free.size)])
    np.testing.assert_allclose(prob.jacobian_t(x), fd, rtol=1e-5, atol=1e-5)


def test_lm_reuses_the_forward_pass_for_the_jacobian(robot, monkeypatch):
    """Each accepted LM step costs one kinematics pass: the Jacobian never recomputes the frames."""
    from robocal.kinematics import SerialRobot
    from robocal.measure.models import LeastSquaresProblem

    calls = {"frames": 0, "jac": 0, "jac_new_frames": 0}
    orig_frames, orig_jac = SerialRobot.chain_frames, LeastSquaresProblem.jacobian_t

    def frames(self, *a, **k):
        calls["frames"] += 1
        return orig_frames(self, *a, **k)

    def jac(self, x):
        before = calls["frames"]
        out = orig_jac(self, x)
        calls["jac"] += 1
        calls["jac_new_frames"] += calls["frames"] - before
        return out

    monkeypatch.setattr(SerialRobot, "chain_frames", frames)
    monkeypatch.setattr(LeastSquaresProblem, "jacobian_t", jac)
    tw, qtr, ytr, *_ = _twin_data(robot, "distance", n_train=150, n_test=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        # plain LM (with priors a least-squares pass and the setup fit come first: more Jacobians than iterations)
        cal = GeometricCalibrator(tw.nominal, measurement="distance", priors=False).fit(qtr, ytr)
    assert calls["jac"] == cal.n_iter_ >= 2
    assert calls["jac_new_frames"] == 0


def test_chain_frames_columns_and_bad_input(robot):
    from robocal.kinematics.serial import ChainFrames

    q = sample_joints(robot, 25, seed=3)
    cf = robot.chain_frames(q)
    assert isinstance(cf, ChainFrames)
    np.testing.assert_allclose(cf.position, robot.position(q), atol=1e-9)
    cols = [30, 3, 0, 27, 13, 32]
    ref = _batched_jacobian(robot, q, robot.param_vector())[:, :, cols]
    np.testing.assert_allclose(cf.jacobian(cols), ref, rtol=1e-10, atol=1e-9)
    # the projection on one direction per pose equals the contracted Jacobian, both conventions,
    # with a base pose and a tool (all 33 columns)
    from robocal.kinematics.frames import pose_to_matrix

    u = np.random.default_rng(4).normal(size=(3, 25))
    mdh = robot.replace(dh=np.column_stack([robot.dh[:, :3], np.r_[robot.dh[:-1, 3], 0.0]])).to_mdh()
    for rb in (robot, mdh):
        rb = rb.replace(base=pose_to_matrix(np.array([100.0, -50, 20, 0.1, -0.2, 0.3])), tool=np.array([3.0, -2, 60]))
        c = rb.chain_frames(q)
        ref = np.einsum("mrk,rm->km", _batched_jacobian(rb, q, rb.param_vector()), u)
        np.testing.assert_allclose(c.jacobian_dot(u), ref, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(c.jacobian_dot(u, cols), ref[cols], rtol=1e-10, atol=1e-9)
    with pytest.raises(ShapeError, match="columns must index the 33"):
        cf.jacobian_t([0, 33])
    with pytest.raises(ShapeError, match="columns must index the 33"):
        cf.jacobian_dot(u, [-1])
    with pytest.raises(ShapeError, match=r"params must have shape \(33,\)"):
        robot.chain_frames(q, np.zeros(32))


def test_bad_hyperparameters_are_named_errors(robot):
    from robocal.errors import ParameterError

    tw, qtr, ytr, *_ = _twin_data(robot, "distance", n_train=40, n_test=1)
    for bad, name in (({"relinearize": -1}, "relinearize"), ({"rank_tol": -1}, "rank_tol"),
                      ({"bounds": (2.0, 0.0)}, "bounds"), ({"n_markers": 0}, "n_markers")):
        with pytest.raises(ParameterError, match=name):
            GeometricCalibrator(tw.nominal, **bad).fit(qtr, ytr)
