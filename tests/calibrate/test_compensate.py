import json
import warnings

import numpy as np
import pytest
import torch

from robocal.calibrate.compensate import FORMAT_VERSION, ErrorCompensator, read_model_meta
from robocal.errors import ConvergenceWarning, DataError, ModelFileError, NotFittedError, ShapeError, UnknownNameError
from sklearn.exceptions import NotFittedError as SkNotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

FAST = dict(epochs=5, batch_size=None, seed=0)


@parametrize_with_checks(
    [ErrorCompensator(model="mlp", hidden=(8,), **FAST),
     ErrorCompensator(model="gnn", hidden=(4, 4), **FAST),
     ErrorCompensator(model="resmlp", hidden=(4, 4), **FAST),
     ErrorCompensator(model="elm", hidden=20, seed=0),
     ErrorCompensator(model="gp", gp_subsample=40, seed=0)],
)
def test_sklearn_estimator_checks(estimator, check):
    torch.set_num_threads(1)
    check(estimator)


def _smooth(n, seed=0, k=1, noise=0.01):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (n, 6))
    cols = [np.sin(q[:, 0]) * (1 + j) + 0.5 * np.cos(q[:, 1] + q[:, 2]) + 0.2 * j * q[:, 3] for j in range(k)]
    y = np.stack(cols, 1) + noise * rng.normal(size=(n, k))
    return q, (y[:, 0] if k == 1 else y)


@pytest.mark.parametrize("model,hidden", [("mlp", (30, 30)), ("gnn", (16, 16)), ("resmlp", (30, 30)),
                                          ("dnn", (13,) * 4), ("gp", None)])
def test_networks_learn_residuals(model, hidden):
    q, y = _smooth(400, seed=1)
    kw = {} if hidden is None else {"hidden": hidden, "epochs": 150, "lr": 3e-3}
    if model == "gnn":
        kw["model_params"] = {"root_weight": True}  # the seed's plain GNN is weak on this function
    est = ErrorCompensator(model=model, seed=0, **kw).fit(q[:300], y[:300])
    rmse = float(np.sqrt(np.mean((est.predict(q[300:]) - y[300:]) ** 2)))
    assert rmse < 0.2 * y.std(), rmse
    assert est.n_features_in_ == 6 and est.n_outputs_ == 1


def test_predict_before_fit_raises_not_fitted():
    est = ErrorCompensator()
    with pytest.raises(NotFittedError, match="not fitted yet"):
        est.predict(np.zeros((2, 6)))
    with pytest.raises(SkNotFittedError):
        est.predict(np.zeros((2, 6)))
    with pytest.raises(NotFittedError):
        est.save("never.pt")


def test_gp_returns_std_and_networks_refuse():
    q, y = _smooth(120, seed=2)
    gp = ErrorCompensator(model="gp", seed=0).fit(q[:100], y[:100])
    mean, std = gp.predict(q[100:], return_std=True)
    assert mean.shape == std.shape == (20,) and np.all(std > 0)
    far = gp.predict(q[100:] + 10.0, return_std=True)[1]
    assert far.mean() > 3 * std.mean()  # less certain away from the data
    net = ErrorCompensator(model="mlp", hidden=(4,), **FAST).fit(q, y)
    with pytest.raises(DataError, match="return_std=True needs model='gp'"):
        net.predict(q, return_std=True)


@pytest.mark.parametrize("model", ["gnn", "mlp", "elm", "gp"])
def test_save_load_roundtrip_exact(tmp_path, model):
    q, y = _smooth(80, seed=3, k=3)
    est = ErrorCompensator(model=model, hidden=(5,) if model == "elm" else (5, 5), **FAST).fit(q, y)
    path = est.save(tmp_path / "sub" / "comp.pt")
    back = ErrorCompensator.load(path)
    np.testing.assert_array_equal(back.predict(q), est.predict(q))
    assert back.get_params() == est.get_params()
    meta = read_model_meta(path)
    assert meta["version"] == FORMAT_VERSION and meta["params"]["model"] == model
    assert not list(tmp_path.joinpath("sub").glob("*.tmp"))  # atomic write leaves no temp file
    raw = torch.load(path, weights_only=True)  # loadable without pickle
    assert set(raw) >= {"format", "version", "meta"}


def test_corrupt_and_wrong_version_files_are_clear(tmp_path):
    q, y = _smooth(40, seed=4)
    path = ErrorCompensator(model="mlp", hidden=(3,), **FAST).fit(q, y).save(tmp_path / "m.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelFileError, match="corrupt or not a robocal model file"):
        ErrorCompensator.load(bad)
    garbage = tmp_path / "garbage.pt"
    garbage.write_text("hello")
    with pytest.raises(ModelFileError, match="corrupt"):
        ErrorCompensator.load(garbage)
    payload = torch.load(path, weights_only=True)
    payload["version"] = FORMAT_VERSION + 1
    newer = tmp_path / "newer.pt"
    torch.save(payload, newer)
    with pytest.raises(ModelFileError, match=f"format version {FORMAT_VERSION + 1}.*reads version {FORMAT_VERSION}"):
        ErrorCompensator.load(newer)
    payload["version"] = FORMAT_VERSION
    payload["state_dict"] = {k: v[..., :1] for k, v in payload["state_dict"].items()}
    broken = tmp_path / "broken.pt"
    torch.save(payload, broken)
    with pytest.raises(ModelFileError, match="damaged"):
        ErrorCompensator.load(broken)
    other = tmp_path / "other.pt"
    torch.save({"format": "something else"}, other)
    with pytest.raises(ModelFileError, match="not a robocal ErrorCompensator file"):
        ErrorCompensator.load(other)
    with pytest.raises(ModelFileError, match="does not exist"):
        ErrorCompensator.load(tmp_path / "missing.pt")
    meta = json.loads(payload["meta"])
    assert meta["net_config"]["kind"] == "mlp"  # the header is plain JSON


def test_bad_parameters_are_named():
    q, y = _smooth(30)
    with pytest.raises(UnknownNameError, match="model 'svm'"):
        ErrorCompensator(model="svm").fit(q, y)
    with pytest.raises(UnknownNameError, match="tune"):
        ErrorCompensator(tune="grid").fit(q, y)
    with pytest.raises(UnknownNameError, match="neither an initialisation scheme"):
        ErrorCompensator(init="kaiming").fit(q, y)
    with pytest.raises(DataError, match="device"):
        ErrorCompensator(device="tpu").fit(q, y)
    q[0, 0] = np.inf
    with pytest.raises(DataError, match="X has 1 NaN or infinite"):
        ErrorCompensator(**FAST).fit(q, y)


def test_elm_is_robocal_nn_elm_with_the_compensator_settings():
    from robocal.nn import ELM

    q, y = _smooth(150, seed=6, k=3)
    est = ErrorCompensator(model="elm", hidden=40, activation="sigmoid", model_params={"alpha": 0.1},
                           seed=3).fit(q, y)
    ref = ELM(n_hidden=40, activation="sigmoid", alpha=0.1, seed=3).fit(q, y)
    np.testing.assert_array_equal(est.predict(q), ref.predict(q))
    assert est.hyperparameters_ == {"model": "elm", "n_hidden": 40, "activation": "sigmoid", "alpha": 0.1}
    one = ErrorCompensator(model="elm", hidden=(40,), seed=3).fit(q, y[:, 0])
    assert one.predict(q).shape == (150,)  # a 1-D residual stays 1-D
    assert one.hyperparameters_["alpha"] == 1e-3  # the default penalty


def test_elm_bad_settings_are_named():
    q, y = _smooth(30)
    with pytest.raises(DataError, match="one hidden layer"):
        ErrorCompensator(model="elm", hidden=(10, 10)).fit(q, y)
    with pytest.raises(DataError, match="tune and init do not apply"):
        ErrorCompensator(model="elm", hidden=10, init="pso").fit(q, y)
    with pytest.raises(DataError, match="tune and init do not apply"):
        ErrorCompensator(model="elm", hidden=10, tune="ampso").fit(q, y)
    with pytest.raises(UnknownNameError, match="only option is 'alpha'"):
        ErrorCompensator(model="elm", hidden=10, model_params={"lambda": 1.0}).fit(q, y)
    with pytest.raises(DataError, match="alpha"):
        ErrorCompensator(model="elm", hidden=10, model_params={"alpha": -1.0}).fit(q, y)
    est = ErrorCompensator(model="elm", hidden=10, seed=0).fit(q, y)
    with pytest.raises(DataError, match="return_std=True needs model='gp'"):
        est.predict(q, return_std=True)


def test_tuned_and_optimizer_initialised_fits():
    pytest.importorskip("robocal.optim")
    q, y = _smooth(120, seed=5)
    est = ErrorCompensator(model="gnn", tune="ampso", tune_budget=4, epochs=5, batch_size=None, seed=0).fit(q, y)
    assert est.tuning_["method"] == "ampso" and len(est.tuning_["trials"]) >= 4
    assert est.hyperparameters_["hidden"] == est.tuning_["best"]["hidden"]
    est = ErrorCompensator(model="dnn", tune="optuna", tune_budget=4, epochs=5, batch_size=None, seed=0).fit(q, y)
    assert len(est.tuning_["frequency"]) >= 1
    est = ErrorCompensator(model="mlp", hidden=(4,), init="pso", init_params={"pop_size": 10, "max_iter": 5},
                           **FAST).fit(q, y)
    assert est.hyperparameters_["weight_init"] == "pso" and est.hyperparameters_["init"] == "xavier"
    assert np.isfinite(est.predict(q)).all()
    est = ErrorCompensator(model="mlp", hidden=(4,), init="he", **FAST).fit(q, y)
    assert est.hyperparameters_["init"] == "he" and est.hyperparameters_["weight_init"] is None


# ---------------------------------------------------------------- corrected commands
def _e_true(q):
    """Smooth non-geometric position error of the 'real' robot (mm)."""
    return np.stack([0.8 * np.sin(q[:, 0]) + 0.3 * np.cos(q[:, 1]), 0.5 * np.cos(q[:, 0] + q[:, 2]),
                     0.4 * np.sin(q[:, 1]) * q[:, 2]], axis=1)


def test_compensate_closed_loop_lands_on_target():
    from robocal.kinematics.catalog import abb_irb120

    robot = abb_irb120()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, (460, 6))
    q[:, 4] = rng.uniform(0.4, 1.2, 460)  # keep the wrist away from its singularity
    noise = 0.01
    meas = robot.position(q) + _e_true(q) + noise * rng.normal(size=(460, 3))
    comp = ErrorCompensator(model="gp", gp_subsample=150, seed=0).fit(q[:400], meas[:400] - robot.position(q[:400]))
    targets = q[400:]
    p_star = robot.position(targets)
    q_cmd, info = comp.compensate(robot, targets, return_info=True)
    landed = robot.position(q_cmd) + _e_true(q_cmd)
    before = np.linalg.norm(robot.position(targets) + _e_true(targets) - p_star, axis=1)
    after = np.linalg.norm(landed - p_star, axis=1)
    assert info["converged"].all() and info["predicted_error_mm"].max() < 1e-3
    assert before.mean() > 0.5 and after.mean() < 0.05  # ~1 mm error down to a few noise levels
    # position targets with a starting guess give the same commands
    q_cmd2 = comp.compensate(robot, p_star, q0=targets)
    np.testing.assert_allclose(q_cmd2, q_cmd, atol=1e-8)


def test_compensate_shape_checks():
    from robocal.kinematics.catalog import abb_irb120

    robot = abb_irb120()
    q, y = _smooth(40)
    one_d = ErrorCompensator(model="mlp", hidden=(3,), **FAST).fit(q, y)
    with pytest.raises(ShapeError, match="position error"):
        one_d.compensate(robot, q)
    three = ErrorCompensator(model="mlp", hidden=(3,), **FAST).fit(q, np.c_[y, y, y])
    with pytest.raises(DataError, match="pass q0"):
        three.compensate(robot, np.zeros((2, 3)))


def test_compensate_warns_when_not_converged():
    from robocal.kinematics.catalog import abb_irb120

    robot = abb_irb120()
    q = np.random.default_rng(1).uniform(-1, 1, (50, 6))
    comp = ErrorCompensator(model="mlp", hidden=(3,), **FAST).fit(q, 5 * np.ones((50, 3)) + q[:, :3])
    with pytest.warns(ConvergenceWarning, match="did not reach"):
        comp.compensate(robot, q[:3], max_iter=0)


def test_correct_cartesian_fixed_point():
    rng = np.random.default_rng(2)
    x = rng.uniform(-100, 100, (300, 3))
    err = lambda p: np.c_[0.002 * p[:, 0] + 0.5, 0.3 * np.sin(p[:, 1] / 50), -0.001 * p[:, 2]]  # noqa: E731
    comp = ErrorCompensator(model="gp", gp_subsample=120, seed=0).fit(x[:250], err(x[:250]))
    targets = x[250:]
    cmd, info = comp.correct_cartesian(targets, return_info=True)
    landed = cmd + err(cmd)  # the robot lands at command + its error
    assert np.abs(landed - targets).max() < 0.02 < np.abs(err(targets)).max()
    assert info["n_iter"] >= 2


def test_fixed_point_commands_needs_analytic_geometry():
    """No finite-difference Jacobian in library code: an object with only position(q) is refused, by name."""
    import numpy as np

    from robocal.calibrate.compensate import fixed_point_commands
    from robocal.errors import DataError

    class OnlyPosition:
        n_joints = 2

        def position(self, q):
            return np.column_stack([q[:, 0], q[:, 1], 0 * q[:, 0]])

    with pytest.raises(DataError, match="analytic geometry.*OnlyPosition"):
        fixed_point_commands(OnlyPosition(), np.zeros((1, 3)), np.zeros((1, 2)), lambda q: np.zeros((len(q), 3)))
