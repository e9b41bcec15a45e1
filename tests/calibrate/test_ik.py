"""robocal.calibrate.ik: model-based IK (analytic Jacobians) and LearnedIK."""

import json

import numpy as np
import pandas as pd
import pytest

from robocal.calibrate.ik import (LearnedIK, branch_ik, branch_joints, ik_dls, linear_branch, pose_features,
                                  run_learned_ik)
from robocal.errors import DataError, ModelFileError, NotFittedError, ParameterError, UnknownNameError
from robocal.kinematics.ik import g3zi_branch
from robocal.robots import get

G3 = get("g3zi")
BR = g3zi_branch(G3)


def _fd_branch_ik(robot, targets, cfg_branch, u0, max_iter=100, tol_mm=1e-3):
    """The former finite-difference branch Newton of the g3zi experiment (reference)."""
    lim = cfg_branch.u_limits
    tg = np.asarray(targets, float)
    M = tg.shape[0]
    u = np.broadcast_to(np.asarray(u0, float), (M, 3)).copy()
    h = np.array([1e-6, 1e-6, 1e-3])
    e = robot.position(cfg_branch.joints(u)) - tg
    cost = np.sum(e**2, axis=1)
    lam = np.full(M, 1e-3)
    eye = np.eye(3)
    for _ in range(max_iter):
        if np.all(cost < tol_mm**2):
            break
        us = np.concatenate([u + h[j] * eye[j] for j in range(3)], axis=0)
        P = robot.position(cfg_branch.joints(us)).reshape(3, M, 3)
        J = np.stack([(P[j] - (e + tg)) / h[j] for j in range(3)], axis=-1)
        JtJ = np.einsum("mki,mkj->mij", J, J)
        diag = np.einsum("mii->mi", JtJ)
        A = JtJ + lam[:, None, None] * diag[:, None, :] * eye + 1e-12 * eye
        du = -np.linalg.solve(A, np.einsum("mki,mk->mi", J, e)[..., None])[..., 0]
        un = np.clip(u + du, lim[:, 0], lim[:, 1])
        en = robot.position(cfg_branch.joints(un)) - tg
        cn = np.sum(en**2, axis=1)
        better = cn < cost
        u[better], e[better], cost[better] = un[better], en[better], cn[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 5.0, 1e6))
    return cfg_branch.joints(u), np.sqrt(cost)


# ----------------------------------------------------------------------------- model-based IK
def test_ik_dls_6r_frames_converge_below_1e6_mm():
    rb = get("abb_irb120")
    rng = np.random.default_rng(0)
    lim = np.asarray(rb.limits, float)
    q_true = lim[:, 0] * 0.5 + lim[:, 1] * 0.5 + (rng.random((40, 6)) - 0.5) * 0.6 * (lim[:, 1] - lim[:, 0])
    T = rb.fk(q_true)
    q, ok = ik_dls(rb, T, q_true + 0.1, max_iter=100)
    assert ok.all()
    Tq = rb.fk(q)
    assert np.linalg.norm(Tq[:, :3, 3] - T[:, :3, 3], axis=1).max() < 1e-6
    assert np.abs(Tq[:, :3, :3] - T[:, :3, :3]).max() < 1e-8


def test_ik_dls_7_joint_g3zi_positions_converge_below_1e6_mm():
    q_true = branch_joints(BR, 40, seed=4)
    p = G3.position(q_true)
    toward_middle = np.sign(np.asarray(G3.limits, float).mean(1) - q_true)  # a start inside the limits
    q, ok = ik_dls(G3, p, q_true + toward_middle * [0.02, 0.02, 20.0, 0.02, 0.02, 0.02, 20.0], max_iter=200,
                   tol_mm=1e-7)
    assert ok.all()
    assert np.linalg.norm(G3.position(q) - p, axis=1).max() < 1e-6


def test_branch_ik_converges_below_1e6_mm_and_keeps_the_branch():
    q_true = branch_joints(BR, 60, seed=5)
    p = G3.position(q_true)
    q, ok = branch_ik(G3, p, BR, q_true[:, :3].mean(0), max_iter=100, tol_mm=1e-7)
    assert ok.all()
    assert np.linalg.norm(G3.position(q) - p, axis=1).max() < 1e-6
    # on the branch: the holding rules hold exactly and the configuration is the sampled one
    np.testing.assert_allclose(BR.joints(q[:, :3]), q, atol=1e-12)
    np.testing.assert_allclose(q, q_true, atol=1e-6)


def test_analytic_branch_jacobian_matches_finite_differences_and_former_result():
    from robocal.kinematics.chain_robot import as_chain_robot

    u = branch_joints(BR, 5, seed=6)[:, :3]
    J = np.einsum("mrn,mnk->mrk", as_chain_robot(G3).joint_jacobian(BR.joints(u)), BR.jacobian(u))
    h = np.array([1e-6, 1e-6, 1e-3])
    for j in range(3):
        du = np.zeros(3)
        du[j] = h[j]
        fd = (G3.position(BR.joints(u + du)) - G3.position(BR.joints(u - du))) / (2 * h[j])
        np.testing.assert_allclose(J[:, :, j], fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    # the analytic-Jacobian branch IK lands where the former finite-difference one did
    q_true = branch_joints(BR, 50, seed=7)
    p = G3.position(q_true)
    u0 = q_true[:, :3].mean(0)
    q_old, err_old = _fd_branch_ik(G3, p, BR, u0)
    q_new, ok = branch_ik(G3, p, BR, u0, restarts=False)
    assert ok.all() and err_old.max() < 1e-2
    np.testing.assert_allclose(q_new, q_old, atol=1e-5)
    assert np.linalg.norm(G3.position(q_new) - p, axis=1).max() < 1e-2


def test_linear_branch_rules_and_errors():
    br = linear_branch(G3, free=(0, 1, 2), rules={4: (0.0, {0: -1.0}), 6: (0.0, {2: 1600.0}, 2200.0)})
    q = br.joints(np.array([[0.1, -0.2, 1100.0]]))
    np.testing.assert_allclose(q[0], [0.1, -0.2, 1100.0, 0.0, -0.1, 0.0, 800.0])
    with pytest.raises(DataError, match="free"):
        linear_branch(G3, free=(0, 0))
    with pytest.raises(DataError, match="rules"):
        linear_branch(G3, free=(0, 1, 2), rules={1: (0.0, {})})
    with pytest.raises(DataError, match="shape"):
        br.joints(np.zeros((2, 2)))


def test_sampling_reexports_the_kinematics_ik():
    from robocal.kinematics import ik as kik
    from robocal.simulate import sampling

    assert sampling.ik_dls is kik.ik_dls and sampling.finite_limits is kik.finite_limits


# ----------------------------------------------------------------------------- LearnedIK
def _data(n=400, seed=0):
    q = branch_joints(BR, n, seed=seed)
    return G3.position(q), q


SMALL = dict(hidden=(12, 10), init="aswo", init_pop=8, init_iter=5, epochs=60, lbfgs_iter=60, patience=30)


@pytest.fixture(scope="module")
def fitted():
    X, q = _data()
    return LearnedIK(**SMALL, seed=1).fit(X[:320], q[:320]), X, q


def test_learned_ik_fit_predict_shapes_and_scores(fitted):
    ik, X, q = fitted
    assert ik.n_features_in_ == 3 and ik.n_joints_ == 7
    assert ik.init_info_["method"] == "aswo" and ik.init_info_["n_evals"] > 0
    qh = ik.predict(X[320:])
    assert qh.shape == (80, 7) and np.all(np.isfinite(qh))
    s_joint = ik.score(X[320:], q[320:])
    s_land = ik.score(X[320:], robot=G3)
    assert s_joint < 0 and s_land < 0
    e = ik.landing_errors(X[320:], G3)
    assert -s_land == pytest.approx(np.sqrt(np.mean(np.sum(e**2, 1))))
    # score: minus the RMSE of the joint values in their own units, Euclidean over the joints
    assert -s_joint == pytest.approx(np.sqrt(np.mean(np.sum((q[320:] - qh) ** 2, 1))), rel=1e-12)
    w = np.r_[np.ones(40), np.zeros(40)]
    assert -ik.score(X[320:], q[320:], w) == pytest.approx(np.sqrt(np.mean(np.sum((q[320:360] - qh[:40]) ** 2, 1))))
    # it learned something: far better than predicting the mean configuration, joint by joint (standardised)
    sc = ik.net_.y_scaler.scale
    assert np.sqrt(np.mean(((qh - q[320:]) / sc) ** 2)) < 0.5 * np.sqrt(np.mean(((q[:320].mean(0) - q[320:]) / sc) ** 2))


def test_learned_ik_save_load_gives_equal_predictions(fitted, tmp_path):
    ik, X, _ = fitted
    path = ik.save(tmp_path / "ik.pt")
    back = LearnedIK.load(path)
    np.testing.assert_array_equal(back.predict(X[:50]), ik.predict(X[:50]))
    assert back.get_params() == ik.get_params()
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    with pytest.raises(ModelFileError):
        LearnedIK.load(tmp_path / "bad.pt")
    with pytest.raises(ModelFileError):
        LearnedIK.load(tmp_path / "missing.pt")


def test_learned_ik_not_fitted_and_bad_inputs(fitted):
    with pytest.raises(NotFittedError):
        LearnedIK().predict(np.zeros((2, 3)))
    ik, X, q = fitted
    with pytest.raises(DataError, match="features"):
        ik.predict(np.zeros((2, 12)))
    with pytest.raises(DataError):
        ik.predict(np.zeros((2, 5)))
    with pytest.raises(DataError):
        ik.predict(np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(DataError, match="rows"):
        LearnedIK(**SMALL).fit(X[:50], q[:40])
    with pytest.raises(UnknownNameError, match="init"):
        LearnedIK(init="nope").fit(X, q)
    with pytest.raises(UnknownNameError, match="init"):  # a least-squares method cannot search weights
        LearnedIK(init="lm").fit(X, q)
    with pytest.raises(ParameterError, match="hidden"):
        LearnedIK(hidden=()).fit(X, q)
    with pytest.raises(ParameterError, match="hidden"):
        LearnedIK(hidden=12).fit(X, q)
    with pytest.raises(ParameterError, match="lbfgs_iter"):  # no training at all
        LearnedIK(epochs=0, lbfgs_iter=0).fit(X, q)
    with pytest.raises(DataError, match="q"):
        ik.score(X[:5])


def test_learned_ik_is_an_sklearn_estimator(fitted):
    from sklearn.base import clone, is_regressor
    from sklearn.exceptions import NotFittedError as SkNotFitted
    from sklearn.utils.validation import check_is_fitted

    est = LearnedIK(**SMALL, init_params={"c": 0.5}, seed=4)
    assert is_regressor(est)
    twin = clone(est)
    assert twin.get_params() == est.get_params() and twin.init_params is not est.init_params
    assert "init_pop=8" in repr(est)
    with pytest.raises(SkNotFitted):
        check_is_fitted(est)
    with pytest.raises(ValueError, match="no_such"):
        est.set_params(no_such=1)
    check_is_fitted(fitted[0])
    assert set(LearnedIK._param_constraints) == set(est.get_params())


def test_every_learned_ik_hyperparameter_survives_save_and_load(tmp_path):
    """Every hyperparameter off its default, with types a JSON round trip would lose (list, int for a float)."""
    X, q = _data(120, seed=9)
    params = dict(hidden=[9, 7], activation="sigmoid", init="pso", init_pop=6, init_iter=3, init_bound=2,
                  init_params={"w": 0.6, "c1": 1.2}, epochs=12, lr=2e-3, batch_size=32, patience=None, lbfgs_iter=5,
                  val_fraction=0.2, dtype="float32", seed=5)
    defaults = LearnedIK().get_params()
    assert params.keys() == defaults.keys(), "the test must set every hyperparameter"
    assert all(params[k] != defaults[k] or type(params[k]) is not type(defaults[k]) for k in params)
    est = LearnedIK(**params).fit(X, q)
    back = LearnedIK.load(est.save(tmp_path / "all.pt"))
    got = back.get_params()
    assert got == params and all(type(got[k]) is type(params[k]) for k in params)
    np.testing.assert_array_equal(back.predict(X[:20]), est.predict(X[:20]))


def test_learned_ik_reads_files_with_untagged_hyperparameters(fitted, tmp_path):
    """Files written before the tagged hyperparameters (plain JSON under "hyperparameters") still load."""
    import torch

    ik, X, _ = fitted
    path = ik.save(tmp_path / "new.pt")
    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    meta["hyperparameters"] = {k: list(v) if isinstance(v, tuple) else v for k, v in ik.get_params().items()}
    del meta["params"]
    payload["meta"] = json.dumps(meta)
    torch.save(payload, tmp_path / "old.pt")
    back = LearnedIK.load(tmp_path / "old.pt")
    assert back.get_params() == ik.get_params() and isinstance(back.hidden, tuple)
    np.testing.assert_array_equal(back.predict(X[:10]), ik.predict(X[:10]))


def test_pose_features_accept_frames():
    T = G3.fk(branch_joints(BR, 4, seed=0))
    f = pose_features(T)
    assert f.shape == (4, 12)
    np.testing.assert_array_equal(f[:, :3], T[:, :3, 3])
    np.testing.assert_array_equal(f[:, 3:], T[:, :3, :3].reshape(4, 9))


def test_same_seed_same_predictions():
    X, q = _data(200, seed=3)
    kw = dict(SMALL, epochs=20, lbfgs_iter=10)
    a = LearnedIK(**kw, seed=2).fit(X, q).predict(X[:10])
    b = LearnedIK(**kw, seed=2).fit(X, q).predict(X[:10])
    np.testing.assert_array_equal(a, b)


def test_run_learned_ik_writes_model_and_results(tmp_path):
    X, q = _data(300, seed=8)
    rev = np.asarray(G3.revolute)
    cols = {f"q{i + 1}": np.rad2deg(q[:, i]) if rev[i] else q[:, i] for i in range(7)}
    df = pd.DataFrame({"x": X[:, 0], "y": X[:, 1], "z": X[:, 2], **cols})
    path = tmp_path / "meas.csv"
    df.to_csv(path, index=False)
    res = run_learned_ik(path, robot="g3zi", out=tmp_path / "out", seed=0, hidden=(10, 8), init_pop=8, init_iter=4,
                         epochs=40, lbfgs_iter=40, patience=20)
    for k in ("model", "results"):
        assert (tmp_path / "out" / res["files"][k].split("/")[-1]).stat().st_size > 0
    r = json.loads((tmp_path / "out" / "results.json").read_text())
    assert r["n_test"] == 45 and r["n_train"] == 255
    for k in ("rmse", "std", "max", "mean"):
        assert np.isfinite(r["held_out"][k])
    back = LearnedIK.load(res["files"]["model"])
    assert back.predict(X[:3]).shape == (3, 7)
    with pytest.raises(DataError):
        run_learned_ik(path, robot="g3zi", out=tmp_path / "o2", inputs=("x", "y"))
