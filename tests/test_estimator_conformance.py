"""Estimator conformance, in the spirit of scikit-learn's ``check_estimator``, over every robocal
calibrator and compensator.

Each estimator is a :class:`Case` in :data:`CASES`: how to build it unfitted, a small data set, and
hyperparameter values that must be refused. Adding an estimator is adding a Case. Checked for each:
clone, get/set params, ``fit`` returns self and leaves the hyperparameters alone, predict shapes,
``score`` is the negative RMSE in mm, save/load round trip (equal params, equal predictions),
NotFittedError before fit, bad hyperparameters raise a named robocal error.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pytest
import torch
from sklearn.base import BaseEstimator, clone

from robocal.calibrate import DeltaCalibrator, DeltaCompensator, GeometricCalibrator, LearnedIK, ResidualModel
from robocal.calibrate.compensate import ErrorCompensator
from robocal.errors import DataError, NotFittedError, ParameterError, RobocalError, UnknownNameError
from robocal.robots import get as get_robot
from robocal.measure import get_measurement
from robocal.kinematics.delta import DeltaErrors, DeltaRobot, default_delta
from robocal.simulate import make_twin, sample_joints


# ---------------------------------------------------------------- data
def _twin(measurement, n=80, seed=3):
    tw = make_twin(get_robot("abb_irb120"), dh_error_mm=0.5, dh_error_deg=0.2, measurement=measurement,
                   noise_mm=0.02, seed=seed)
    q = sample_joints(tw.nominal, n + 20, seed=seed + 1, margin=0.05)
    y = tw.measure(q, seed=seed + 2)
    return tw, q[:n], y[:n], q[n:], y[n:]


_CACHE: dict = {}


def _data(key):
    if key not in _CACHE:
        if key in ("position", "distance"):
            tw, qtr, ytr, qte, yte = _twin(key)
            _CACHE[key] = {"nominal": tw.nominal, "fit": (qtr, ytr), "test": (qte, yte)}
        elif key == "delta":  # a Delta twin: commanded angles (M, 3) rad -> measured positions (M, 3) mm
            rng = np.random.default_rng(4)
            robot = default_delta()
            err = DeltaErrors.random(rng, phi_range_deg=(0.0, 0.1))
            th = robot.ik(robot.workspace.sample(100, seed=rng))
            y = robot.fk(th, err) + rng.normal(0.0, 0.01, th.shape)
            _CACHE[key] = {"nominal": robot, "fit": (th[:80], y[:80]), "test": (th[80:], y[80:])}
        elif key == "delta-targets":  # workspace targets (K, 3) mm; the corrections come from the calibration
            robot = _data("delta")["nominal"]
            T = robot.workspace.sample(70, seed=6)
            _CACHE[key] = {"nominal": robot, "fit": (T[:50], None), "test": (T[50:], None)}
        elif key == "ik":  # measured tool positions (N, 3) mm of a twin -> its first three joints (N, 3) rad
            tw = make_twin(get_robot("abb_irb120"), dh_error_mm=0.5, dh_error_deg=0.2, measurement="position",
                           noise_mm=0.02, seed=8)
            rng = np.random.default_rng(9)
            q = np.zeros((100, 6))  # the wrist at zero: position <-> (q1, q2, q3) one-to-one in this box
            q[:, :3] = rng.uniform([-0.8, -0.5, -0.5], [0.8, 0.5, 0.5], (100, 3))
            X = tw.measure(q, seed=10)
            _CACHE[key] = {"fit": (X[:80], q[:80, :3]), "test": (X[80:], q[80:, :3])}
        elif key == "pose":  # commanded tool poses (x, y, z, rx, ry, rz) (N, 6) mm / rad, tool down -> error (N, 3) mm
            rng = np.random.default_rng(11)
            P = np.column_stack([rng.uniform(300, 600, 60), rng.uniform(-200, 200, 60), rng.uniform(100, 400, 60),
                                 np.pi + rng.uniform(-0.3, 0.3, 60), rng.uniform(-0.3, 0.3, 60),
                                 rng.uniform(-0.5, 0.5, 60)])
            y = np.stack([0.002 * (P[:, 0] - 450) + 0.3 * np.sin(P[:, 5]), 0.001 * P[:, 1] * np.cos(3 * P[:, 4]),
                          0.2 * np.sin(P[:, 3]) + 1e-6 * (P[:, 2] - 250) ** 2], 1)
            _CACHE[key] = {"fit": (P[:45], y[:45]), "test": (P[45:], y[45:])}
        else:  # a smooth residual on joint angles, (N, 3) mm
            rng = np.random.default_rng(0)
            q = rng.uniform(-1.5, 1.5, (60, 6))
            y = np.stack([np.sin(q[:, 0]) + 0.3 * q[:, 1], np.cos(q[:, 2]), 0.5 * q[:, 3] * q[:, 4]], 1)
            _CACHE[key] = {"fit": (q[:45], y[:45]), "test": (q[45:], y[45:])}
    return _CACHE[key]


# ---------------------------------------------------------------- cases
@dataclass
class Case:
    id: str
    make: Callable[[], object]                 # unfitted estimator
    data: str                                  # key of _data
    y_shape: Callable[[int], tuple]            # predict shape for M rows
    bad: list[dict] = field(default_factory=list)  # hyperparameters that must raise a named robocal error
    suffix: str = ".json"                      # save file suffix
    # the score it must give, computed independently (est, X, y, predict(X)) -> float; None: -RMSE(y - predict(X))
    score_ref: Callable | None = None
    # refused values the estimator mishandles today: (hyperparameter, the exception it raises instead, the defect)


def _geo(measurement, **kw):
    return lambda: GeometricCalibrator(_data(measurement)["nominal"], measurement=measurement, **kw)


_GEO_BAD = [{"rank_tol": -1}, {"rank_tol": 2.0}, {"relinearize": -1}, {"relinearize": 1.5}, {"pop_size": 0},
            {"max_iter": 0}, {"bounds": (1.0, -1.0)}, {"bounds": "wide"}, {"bounds": {"d2": (1.0, -1.0)}},
            {"method": "simplex"}, {"method": "trf"}, {"parameterization": "mdh"}, {"rotation_weight": 0.0},
            {"n_markers": 0}, {"session_offsets": "yes"}, {"seed": -3}, {"method_params": [1]},
            {"robot": "abb_irb120"}, {"measurement": "laser"}, {"identify": []}, {"tol": -1.0}, {"cable_gain": "yes"}]
_COMP_BAD = [{"model": "svm"}, {"epochs": 0}, {"lr": 0.0}, {"val_fraction": 1.0}, {"batch_size": 0},
             {"hidden": (8, 0)}, {"activation": "swish"}, {"tune": "grid"}, {"tune_budget": 1},
             {"device": "cuda"}, {"dtype": "float16"}, {"seed": -1}, {"weight_decay": -0.1}, {"progress": 1}]
_COMP_POSE_BAD = _COMP_BAD + [{"inputs": "frames"}, {"reference_rpy": (0.0, 0.0)}, {"reference_rpy": (np.nan, 0.0, 0.0)},
                              {"reference_rpy": "down"}]
_COMP_ELM_BAD = _COMP_BAD + [{"model_params": {"beta": 1.0}}]
# cross-field rules are refused with ParameterError too (they were plain DataErrors once)
_COMP_ELM_BAD += [{"hidden": (20, 20)}, {"init": "pso"}, {"model_params": {"alpha": -1.0}}]
_COMP_GP_BAD = _COMP_BAD + [{"tune": "ampso"}]

_IK_BAD = [{"hidden": ()}, {"hidden": (8, 0)}, {"hidden": 8}, {"hidden": (4.0,)}, {"activation": "swish"},
           {"init": "lm"}, {"init": "nope"}, {"init_pop": 4}, {"init_iter": 0}, {"init_bound": 0.0},
           {"init_bound": float("inf")}, {"init_params": [1]}, {"epochs": -1}, {"epochs": 2.5}, {"lr": 0.0},
           {"batch_size": 0}, {"patience": 0}, {"lbfgs_iter": -1}, {"val_fraction": 1.0}, {"dtype": "float16"},
           {"seed": -1}, {"seed": None}]
_RES_BAD = [{"model": "svm"}, {"frame": "world"}, {"per_output": 1}, {"base_rotation": np.ones((3, 3))},
            {"base_rotation": np.diag([1.0, 1.0, -1.0])}, {"base_rotation": np.eye(2)}, {"base_rotation": "eye"},
            {"compensator_params": [("epochs", 5)]}, {"compensator_params": {"no_such": 1}}, {"seed": -1},
            {"seed": 1.5}]
# compensator_params are checked by name and by value, before any fit, in ResidualModel's name
_RES_BAD += [{"compensator_params": {"seed": 3}}, {"compensator_params": {"epochs": 0}}]
_RES_J1_BAD = _RES_BAD + [{"base_rotation": None}]

_DELTA_CAL_BAD = [{"method": "simplex"}, {"method": "trf"}, {"max_iter": 0}, {"max_iter": 2.5}, {"rank_tol": 0.0},
                  {"rank_tol": 2.0}, {"params": ("dX",)}, {"params": "dR"}, {"params": ()}, {"bound": 0.0},
                  {"seed": -1}, {"robot": "delta"}]
_DELTA_COMP_BAD = [{"method": "lm"}, {"bound_deg": 0.0}, {"pop_size": 0}, {"max_iter": 0}, {"hidden": 0},
                   {"mse_goal": -1e-3}, {"max_epochs": 0}, {"seed": -1}, {"calibrator": "calibration.json"}]


def _delta_calibrator():
    """One fitted DeltaCalibrator (the compensator's model), shared by the compensator cases."""
    if "delta-calibrator" not in _CACHE:
        _CACHE["delta-calibrator"] = _fit(DeltaCalibrator(), *_data("delta")["fit"])
    return _CACHE["delta-calibrator"]


def _delta_comp_score(est, X, y, pred):
    """-RMSE (mm) of the identified model's landing error under nominal IK + predicted corrections."""
    cal = est.calibrator
    P = cal.robot_.fk(cal.robot_.ik(X) + pred, cal.errors_)
    return -_rmse(P - X)


CASES = [
    Case("geometric-position", _geo("position"), "position", lambda m: (m, 3), _GEO_BAD),
    Case("geometric-distance", _geo("distance"), "distance", lambda m: (m,), _GEO_BAD),
    Case("compensator-gp", lambda: ErrorCompensator(model="gp", gp_subsample=30, seed=0), "residual",
         lambda m: (m, 3), _COMP_GP_BAD, ".pt"),
    Case("compensator-mlp", lambda: ErrorCompensator(model="mlp", hidden=(8, 8), epochs=5, batch_size=None,
                                                     seed=0), "residual", lambda m: (m, 3), _COMP_BAD, ".pt"),
    Case("compensator-elm", lambda: ErrorCompensator(model="elm", hidden=(20,), seed=0), "residual",
         lambda m: (m, 3), _COMP_ELM_BAD, ".pt"),
    Case("compensator-pose", lambda: ErrorCompensator(model="mlp", inputs="pose", reference_rpy=(np.pi, 0.0, 0.0),
                                                      hidden=(8, 8), epochs=5, batch_size=None, seed=0),
         "pose", lambda m: (m, 3), _COMP_POSE_BAD, ".pt"),
    Case("residual-instrument", lambda: ResidualModel(model="gp", frame="instrument",
                                                      compensator_params={"gp_subsample": 30}, seed=0),
         "residual", lambda m: (m, 3), _RES_BAD, ".pt"),
    Case("residual-joint1", lambda: ResidualModel(model="mlp", frame="joint1", per_output=False,
                                                  base_rotation=np.eye(3),
                                                  compensator_params={"hidden": (6,), "epochs": 5, "batch_size": None},
                                                  seed=1),
         "residual", lambda m: (m, 3), _RES_J1_BAD, ".pt"),
    Case("learned-ik", lambda: LearnedIK(hidden=(6,), init=None, epochs=30, lbfgs_iter=10, patience=None, seed=0),
         "ik", lambda m: (m, 3), _IK_BAD, ".pt"),
    Case("learned-ik-aswo", lambda: LearnedIK(hidden=(5, 4), init="aswo", init_pop=5, init_iter=2, epochs=20,
                                              lbfgs_iter=5, patience=10, seed=1),
         "ik", lambda m: (m, 3), _IK_BAD, ".pt"),
    Case("delta-calibrator", lambda: DeltaCalibrator(), "delta", lambda m: (m, 3), _DELTA_CAL_BAD),
    Case("delta-calibrator-robot-pso", lambda: DeltaCalibrator(_data("delta")["nominal"], params=("dLa", "dtheta"),
                                                               method="pso", max_iter=5, bound=0.5, rank_tol=1e-7,
                                                               seed=2),  # every hyperparameter off its default
         "delta", lambda m: (m, 3), _DELTA_CAL_BAD),
    Case("delta-compensator", lambda: DeltaCompensator(_delta_calibrator(), hidden=6, mse_goal=1e-3, max_epochs=60,
                                                       seed=1),
         "delta-targets", lambda m: (m, 3), _DELTA_COMP_BAD, ".pt", _delta_comp_score),
    Case("delta-compensator-psoga", lambda: DeltaCompensator(_delta_calibrator(), method="psoga", pop_size=10,
                                                             max_iter=15, bound_deg=0.4, hidden=5, mse_goal=0.0,
                                                             max_epochs=20, seed=3),  # every one off its default
         "delta-targets", lambda m: (m, 3), _DELTA_COMP_BAD, ".pt", _delta_comp_score),
]

IDS = [c.id for c in CASES]


# ---------------------------------------------------------------- helpers
def _fit(est, X, y):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.set_num_threads(1)
        return est.fit(X, y)


def _fk_equal(a, b) -> bool:
    if isinstance(a, DeltaRobot):  # every field, exactly
        return type(b) is DeltaRobot and all(np.array_equal(getattr(a, k), getattr(b, k)) if k in ("phi", "limits")
                                             else getattr(a, k) == getattr(b, k)
                                             for k in ("R", "r", "La", "Lb", "phi", "limits", "workspace", "name"))
    q = sample_joints(a, 7, seed=5) if hasattr(a, "n_joints") else None
    if q is None:
        return a is b
    return type(a) is type(b) and np.allclose(np.asarray(a.fk(q)), np.asarray(b.fk(q)), rtol=0, atol=1e-9)


def assert_params_equal(p1: dict, p2: dict) -> None:
    """Equal hyperparameters: same keys, same types, equal values; robots by their FK, measurements by to_dict,
    estimators (a compensator's calibrator) by their own hyperparameters and fitted record."""
    assert p1.keys() == p2.keys()
    for k in p1:
        a, b = p1[k], p2[k]
        if k.split("__")[-1] == "robot":
            assert _fk_equal(a, b), f"{k} differs ({a!r} vs {b!r})"
        elif isinstance(a, BaseEstimator):
            assert type(a) is type(b), k
            assert_params_equal(a.get_params(deep=False), b.get_params(deep=False))
            fitted_a, fitted_b = a.__sklearn_is_fitted__(), b.__sklearn_is_fitted__()
            assert fitted_a == fitted_b, f"{k}: fitted {fitted_a} vs {fitted_b}"
            if fitted_a and hasattr(a, "to_dict"):
                assert a.to_dict() == b.to_dict(), f"{k}: fitted state differs"
        elif hasattr(a, "to_dict") and hasattr(a, "kind"):
            assert type(a) is type(b) and a.to_dict() == b.to_dict(), k
        elif isinstance(a, np.ndarray):  # e.g. a base rotation: same dtype, shape and values
            assert type(b) is np.ndarray and a.dtype == b.dtype and np.array_equal(a, b), f"{k}: {a!r} vs {b!r}"
        else:
            assert type(a) is type(b), f"{k}: {type(a).__name__} vs {type(b).__name__}"
            assert a == b, f"{k}: {a!r} vs {b!r}"


def _rmse(r):
    r = np.asarray(r, float)
    return float(np.sqrt(np.mean(r**2 if r.ndim == 1 else np.sum(r**2, axis=1))))


@pytest.fixture(scope="module")
def fitted():
    cache = {}

    def get(case):
        if case.id not in cache:
            X, y = _data(case.data)["fit"]
            cache[case.id] = _fit(case.make(), X, y)
        return cache[case.id]

    return get


# ---------------------------------------------------------------- checks
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_clone_and_get_set_params(case):
    est = case.make()
    params = est.get_params()
    twin = clone(est)
    assert twin is not est
    assert_params_equal(twin.get_params(), params)
    for k, v in params.items():  # clone copies mutable hyperparameters, it does not share them
        if isinstance(v, (dict, list, np.ndarray)) or hasattr(v, "n_joints"):
            assert twin.get_params()[k] is not v
    key = next(k for k, v in params.items() if isinstance(v, bool) or k == "seed")
    new = (not params[key]) if isinstance(params[key], bool) else 11
    assert twin.set_params(**{key: new}) is twin
    assert twin.get_params()[key] == new and est.get_params()[key] == params[key]
    with pytest.raises(ValueError, match="no_such_param"):
        twin.set_params(no_such_param=1)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_not_fitted_before_fit(case):
    est = case.make()
    X, _ = _data(case.data)["test"]
    with pytest.raises(NotFittedError):
        est.predict(X)
    from sklearn.exceptions import NotFittedError as SkNotFitted

    with pytest.raises(SkNotFitted):
        est.predict(X)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fit_returns_self_keeps_params_and_predicts_shapes(case):
    est = case.make()
    before = clone(est).get_params()
    X, y = _data(case.data)["fit"]
    assert _fit(est, X, y) is est
    assert_params_equal(est.get_params(), before)  # fit does not change a hyperparameter
    assert est.n_features_in_ == X.shape[1]
    Xte, yte = _data(case.data)["test"]
    pred = est.predict(Xte)
    assert pred.shape == case.y_shape(len(Xte))
    assert np.all(np.isfinite(pred))
    assert est.predict(Xte[:1]).shape == case.y_shape(1)
    # score: the negative RMSE in mm of the held-out residuals (or of the landing error, for compensators of commands)
    want = case.score_ref(est, Xte, yte, pred) if case.score_ref else -_rmse(np.asarray(yte) - pred)
    assert est.score(Xte, yte) == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert want < 0
    with pytest.raises(RobocalError):
        est.predict(Xte[:, :-1])  # wrong column count


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_save_load_roundtrip(case, fitted, tmp_path):
    est = fitted(case)
    path = est.save(tmp_path / f"est{case.suffix}")
    back = type(est).load(path)
    assert_params_equal(back.get_params(), est.get_params())
    Xte, _ = _data(case.data)["test"]
    np.testing.assert_allclose(back.predict(Xte), est.predict(Xte), rtol=0, atol=1e-10)


def _check_refused(case, bad):
    X, y = _data(case.data)["fit"]
    (name, value), = bad.items()
    est = case.make().set_params(**bad)
    with pytest.raises((ParameterError, UnknownNameError)) as info:
        _fit(est, X, y)
    assert name in str(info.value), f"{bad}: message does not name the parameter: {info.value}"


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_bad_hyperparameters_raise_named_errors(case):
    assert case.bad, "every estimator declares refused hyperparameter values"
    for bad in case.bad:
        _check_refused(case, bad)


# ---------------------------------------------------------------- every hyperparameter survives save/load
def _all_non_default(nominal) -> dict:
    return {
        "robot": nominal,
        "measurement": get_measurement("distance"),  # an instance: the default is the string "distance"
        "method": "pso",
        "identify": ["dh", "tool"],
        "session_offsets": True,
        "bounds": {"dh_length_mm": 1.5, "dh_angle_deg": 0.4, "d2": (-0.5, 0.8), "alpha3": (-0.2, 0.1)},
        "pop_size": 12,
        "max_iter": 4,
        "tol": 1e-5,
        "patience": 3,
        "seed": 7,
        "progress": True,
        "rank_tol": 1e-5,
        "relinearize": 1,
        "fallback_to_initial": False,
        "method_params": {"w": 0.6, "c1": 1.2},
        "parameterization": "dh",
        "rotation_weight": 50.0,
        "n_markers": 2,
        "cable_gain": True,
        "compliance": [2, 3],
        "thermal": True,
        "link_masses": np.linspace(6.0, 1.0, nominal.n_joints),
        "refine_masses": True,
        "payload_kg": 2.0,
        "payload_com": [10.0, 0.0, 20.0],
        "reference_temperature": 25.0,
        "backlash": [2],
        "priors": {"length_mm": 5.0, "angle_deg": 1.0, "d2": 0.5},
        "compliance_model": "masses",
    }


def test_every_geometric_hyperparameter_survives_save_and_load(tmp_path):
    d = _data("distance")
    params = _all_non_default(d["nominal"])
    defaults = GeometricCalibrator(d["nominal"]).get_params()
    assert params.keys() == defaults.keys(), "the test must set every hyperparameter"
    for k, v in params.items():
        if k != "robot":
            assert type(v) is not type(defaults[k]) or v != defaults[k], f"{k} is at its default"
    q, y = d["fit"]
    groups = np.arange(len(q)) % 2
    est = GeometricCalibrator(**params)
    temp = 20.0 + np.arange(len(q)) % 7
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(q, y, groups, temperature=temp)
    back = GeometricCalibrator.load(est.save(tmp_path / "all.json"))
    assert_params_equal(back.get_params(), est.get_params())
    assert_params_equal(back.get_params(), params)
    qte, _ = d["test"]
    g = np.arange(len(qte)) % 2
    np.testing.assert_allclose(back.predict(qte, g, temperature=30.0), est.predict(qte, g, temperature=30.0),
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("extra", [{"bounds": (1.0, 0.3)}, {"bounds": "box", "identify": ("d2", "a2", "tool")},
                                   {"relinearize": 0, "parameterization": "chain"},
                                   {"identify": "dh+tool", "bounds": {"tool_mm": 5.0}, "tol": None}])
def test_geometric_variants_survive_save_and_load(extra, tmp_path):
    d = _data("position")
    est = GeometricCalibrator(d["nominal"], measurement="position", **extra)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(*d["fit"])
    back = GeometricCalibrator.load(est.save(tmp_path / "v.json"))
    assert_params_equal(back.get_params(), est.get_params())
    np.testing.assert_allclose(back.predict(d["test"][0]), est.predict(d["test"][0]), rtol=0, atol=1e-10)


def test_measurement_object_and_generator_seed_are_stored(tmp_path):
    d = _data("position")
    est = GeometricCalibrator(d["nominal"], measurement=get_measurement("position"), seed=np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(*d["fit"])
    back = GeometricCalibrator.load(est.save(tmp_path / "m.json"))
    assert type(back.measurement) is type(est.measurement)
    assert back.seed is None  # a Generator's state is not stored (documented)
