"""robocal.calibrate.ResidualModel: the learned residual position error, in the instrument frame or joint 1's."""

import warnings

import numpy as np
import pytest
from sklearn.base import clone

from robocal.calibrate import ErrorCompensator, GeometricCalibrator, ResidualModel
from robocal.errors import (ConvergenceWarning, DataError, ModelFileError, NotFittedError, ParameterError, ShapeError,
                            UnknownNameError)
from robocal.report import rmse
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rot(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


B = _rot(0.1, -0.2, np.deg2rad(30.0))


@pytest.fixture(scope="module")
def twin_data():
    """Geometric-calibration residuals on the compliance twin: 200 training and 200 held-out poses."""
    robot = get("abb_irb120")
    twin = make_twin(robot, measurement="position", compliance=1e-5, payload_kg=3.0, noise_mm=0.02, seed=0)
    q = sample_joints(robot, 200, seed=1, margin=0.05)
    y = twin.measure(q, seed=2)
    qh = sample_joints(robot, 200, seed=3, margin=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # identifiability warning: 9 parameters fixed
        cal = GeometricCalibrator(robot, measurement="position", method="lm").fit(q, y)
    return {"robot": robot, "twin": twin, "cal": cal, "q": q, "res": cal.residuals(q, y), "qh": qh,
            "res_h": twin.true_values(qh) - cal.predict(qh), "B": np.asarray(cal.robot_.base)[:3, :3]}


def test_joint1_frame_round_trip_is_exact_and_turns_with_q1():
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (50, 6))
    r = rng.normal(size=(50, 3))
    m = ResidualModel(frame="joint1", base_rotation=B)
    np.testing.assert_allclose(m._from_model(q, m._to_model(q, r)), r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(m._to_model(q, m._from_model(q, r)), r, rtol=0, atol=1e-14)
    # a vector fixed in the joint-1 frame: B Rz(q1) v in the instrument frame, v again in the learning frame
    v = np.array([1.0, -2.0, 0.5])
    c, s = np.cos(q[:, 0]), np.sin(q[:, 0])
    in_base = np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1], np.full(50, v[2])], axis=1)
    instrument = in_base @ B.T
    assert np.ptp(instrument, axis=0).max() > 1.0  # it moves with q1 as the tracker sees it
    np.testing.assert_allclose(m._to_model(q, instrument), np.tile(v, (50, 1)), atol=1e-12)
    # the instrument frame leaves it alone
    np.testing.assert_array_equal(ResidualModel(frame="instrument")._to_model(q, r), r)


def test_joint1_frame_learns_the_twin_residual_better_than_the_instrument_frame(twin_data):
    d = twin_data
    scores = {}
    for frame in ("joint1", "instrument"):
        m = ResidualModel(frame=frame, base_rotation=d["B"], compensator_params={"gp_subsample": 100}, seed=0)
        m.fit(d["q"], d["res"])
        scores[frame] = -m.score(d["qh"], d["res_h"])  # noise-free held-out RMSE, mm
    geometric = rmse(d["res_h"])
    # measured on this twin: about 0.053 mm (joint 1) vs 0.069 mm (instrument), geometry alone 0.19 mm
    assert scores["joint1"] < 0.9 * scores["instrument"], scores
    assert scores["instrument"] < 0.5 * geometric, (scores, geometric)


def test_score_is_the_negative_rmse_and_predict_is_in_the_instrument_frame(twin_data):
    d = twin_data
    m = ResidualModel(frame="joint1", base_rotation=d["B"], compensator_params={"gp_subsample": 60}).fit(
        d["q"][:80], d["res"][:80])
    p = m.predict(d["qh"])
    assert p.shape == (200, 3)
    assert m.score(d["qh"], d["res_h"]) == pytest.approx(-rmse(d["res_h"] - p), rel=1e-12)
    # per output: three one-output compensators whose predictions, turned back, are predict()
    assert len(m.estimators_) == 3 and all(e.n_outputs_ == 1 for e in m.estimators_)
    y = np.stack([e.predict(d["qh"]) for e in m.estimators_], axis=1)
    np.testing.assert_allclose(m._from_model(d["qh"], y), p, atol=1e-14)
    assert m.n_features_in_ == 6 and m.fit_time_s_ > 0


@pytest.mark.parametrize("kw", [
    dict(frame="joint1", per_output=True, compensator_params={"gp_subsample": 60}),
    dict(model="mlp", frame="instrument", per_output=False,
         compensator_params={"hidden": (8, 8), "epochs": 20, "batch_size": None, "patience": None}),
])
def test_save_load_round_trip_gives_equal_predictions(tmp_path, twin_data, kw):
    d = twin_data
    m = ResidualModel(base_rotation=d["B"], seed=3, **kw).fit(d["q"][:80], d["res"][:80])
    path = m.save(tmp_path / "residual.pt")
    assert path == tmp_path / "residual.pt" and [p.name for p in tmp_path.iterdir()] == ["residual.pt"]
    back = ResidualModel.load(path)
    np.testing.assert_array_equal(back.predict(d["qh"]), m.predict(d["qh"]))
    assert back.get_params()["frame"] == m.frame and back.compensator_params == m.compensator_params
    np.testing.assert_array_equal(back.base_rotation, m.base_rotation)
    assert back.n_features_in_ == 6 and len(back.estimators_) == len(m.estimators_)


def test_corrupt_or_foreign_files_are_model_file_errors(tmp_path, twin_data):
    d = twin_data
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="corrupt"):
        ResidualModel.load(bad)
    with pytest.raises(ModelFileError, match="does not exist"):
        ResidualModel.load(tmp_path / "missing.pt")
    comp = ErrorCompensator(model="gp", gp_subsample=30, seed=0).fit(d["q"][:40], d["res"][:40])
    with pytest.raises(ModelFileError, match="not a robocal ResidualModel file"):
        ResidualModel.load(comp.save(tmp_path / "compensator.pt"))
    # a saved model whose inner compensator bytes are damaged
    import torch

    good = ResidualModel(frame="instrument", per_output=False, compensator_params={"gp_subsample": 30}).fit(
        d["q"][:40], d["res"][:40]).save(tmp_path / "good.pt")
    payload = torch.load(good, weights_only=True)
    payload["estimators"][0] = payload["estimators"][0][:100].clone()
    torch.save(payload, tmp_path / "damaged.pt")
    with pytest.raises(ModelFileError, match="compensator 0 is damaged"):
        ResidualModel.load(tmp_path / "damaged.pt")


@pytest.mark.parametrize("kw, err, match", [
    (dict(frame="tool", base_rotation=B), UnknownNameError, "frame"),
    (dict(model="svm", base_rotation=B), UnknownNameError, "model"),
    (dict(frame="joint1"), DataError, "base_rotation"),
    (dict(base_rotation=np.eye(2)), ParameterError, "base_rotation"),
    (dict(base_rotation=2 * np.eye(3)), ParameterError, "base_rotation"),
    (dict(base_rotation=B, per_output="yes"), ParameterError, "per_output"),
    (dict(base_rotation=B, seed=-1), ParameterError, "seed"),
    (dict(base_rotation=B, compensator_params=[1]), ParameterError, "compensator_params"),
    (dict(base_rotation=B, compensator_params={"seed": 1}), DataError, "seed"),
    (dict(base_rotation=B, compensator_params={"gp_subsampel": 10}), UnknownNameError, "gp_subsampel"),
    (dict(base_rotation=B, compensator_params={"gp_subsample": 0}), ParameterError, "gp_subsample"),
])
def test_bad_hyperparameters_are_named_errors_at_fit(twin_data, kw, err, match):
    m = ResidualModel(**kw)  # stored as given, like scikit-learn
    with pytest.raises(err, match=match):
        m.fit(twin_data["q"][:30], twin_data["res"][:30])


def test_unfitted_shapes_clone_and_compensate(twin_data):
    d = twin_data
    m = ResidualModel(frame="instrument", per_output=False, compensator_params={"gp_subsample": 40})
    for call in (lambda: m.predict(d["q"]), lambda: m.save("never.pt"),
                 lambda: m.compensate(d["cal"].robot_, d["res"], q0=d["q"])):
        with pytest.raises(NotFittedError, match="fit"):
            call()
    with pytest.raises(ShapeError, match="one residual per pose"):
        m.fit(d["q"][:40], d["res"][:39])
    with pytest.raises(ShapeError):
        m.fit(d["q"][:40], d["res"][:40, :2])
    m.fit(d["q"][:40], d["res"][:40])
    c = clone(m)
    assert c.get_params() == m.get_params() and not hasattr(c, "estimators_")
    with pytest.raises(ShapeError, match="one start per target"):
        m.compensate(d["cal"].robot_, d["res"][:5], q0=d["q"][:4])
    # an out-of-reach target: a ConvergenceWarning, the best command found kept
    robot = d["cal"].robot_
    far = robot.position(d["qh"][:1]) * 3.0
    with pytest.warns(ConvergenceWarning, match="did not reach"):
        qc, info = m.compensate(robot, far, q0=d["qh"][:1], tol=1e-4, return_info=True)
    assert not info["converged"][0]
    assert info["predicted_error_mm"][0] <= np.linalg.norm(robot.position(d["qh"][:1]) + m.predict(d["qh"][:1]) - far)
