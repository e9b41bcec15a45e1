"""Learned residual-error compensation.

:class:`ErrorCompensator` learns what geometry cannot explain: it maps inputs
(joint angles in rad, or commanded poses) to the residual error left after
geometric calibration (a cable length in mm, or a position error (N, 3) in
mm). It is a scikit-learn regressor: hyperparameters are keyword-only and
stored as given, ``fit`` validates and sets trailing-underscore attributes,
``predict`` before ``fit`` raises :class:`robocal.errors.NotFittedError`.

Models: ``"gnn"`` (seed 002's chain GNN), ``"mlp"`` (BP), ``"resmlp"``
(ResNN), ``"dnn"`` (seed 004), ``"elm"`` (extreme learning machine,
:class:`robocal.nn.ELM`, seed 004's baseline) and ``"gp"`` (scikit-learn
Gaussian process with a Matern(5/2) ARD kernel plus white noise, a strong
baseline that also gives a predictive standard deviation).

Inputs: ``inputs="joints"`` takes X (N, d) as it is (joint angles in rad, or
any features); ``inputs="pose"`` takes commanded tool poses, frames (N, 4, 4)
or ``(x, y, z, rx, ry, rz)`` (N, 6), and turns them into seed 004's features
(position and the roll-pitch-yaw of the rotation relative to
``reference_rpy``, :func:`robocal.calibrate.poses.relative_pose_features`)
inside ``fit`` and ``predict``.

Fitted compensators save to one file written atomically: a torch archive
holding only tensors, strings and numbers (loaded back with
``torch.load(weights_only=True)``, never pickle). Its ``"meta"`` entry is a
JSON document (format, version, hyperparameters, scalers, network config,
training history summary) that :func:`read_model_meta` returns for
inspection.

Corrected commands (:meth:`ErrorCompensator.compensate`): for a serial robot
whose tool really lands at ``robot.position(q) + e(q)``, with ``e`` the
learned position error, the command ``q`` for a target position ``p*`` is
found by fixed-point iteration ``q <- q + J(q)^+ (p* - robot.position(q) - e(q))``
with ``J`` the numeric position Jacobian of the (calibrated) robot model,
repeated until the predicted landing is within ``tol`` of the target. For
compensators on Cartesian commands (seed 004), :meth:`ErrorCompensator.correct_cartesian`
iterates ``x_cmd <- target - e(x_cmd)``.
"""

from __future__ import annotations

import io
import json
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from ..errors import (ConvergenceWarning, DataError, ModelFileError, NotFittedError, ParameterError, ShapeError,
                      UnknownNameError)
from ..report.io import atomic_write
from ..validation import (Interval, Options, Satisfies, check_2d, decode_param, encode_param,
                          validate_estimator_data, validate_params)

__all__ = ["ErrorCompensator", "read_model_meta", "fixed_point_commands", "cross_validate_compensator", "FORMAT",
           "FORMAT_VERSION", "MODEL_KINDS", "INPUT_KINDS"]

FORMAT = "robocal.ErrorCompensator"
FORMAT_VERSION = 1
MODEL_KINDS = ("gnn", "mlp", "resmlp", "dnn", "elm", "gp")
INPUT_KINDS = ("joints", "pose")
_TUNERS = (None, "ampso", "optuna")
_ELM_ALPHA = 1e-3  # default ridge penalty of model="elm" (model_params={"alpha": ...})


def _activations() -> list[str]:
    from ..nn import ACTIVATIONS

    return list(ACTIVATIONS)


def _is_widths(v) -> bool:
    pos = Interval(int, 1, None)
    if pos.is_satisfied_by(v):
        return True
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(pos.is_satisfied_by(h) for h in v)


def _is_rpy(v) -> bool:
    return (isinstance(v, (list, tuple, np.ndarray)) and len(v) == 3
            and all(Interval(float).is_satisfied_by(x) for x in v))


def _validate_data(est, X, y=None, reset=True, fit=False):
    """:func:`robocal.validation.validate_estimator_data` with the compensator's names."""
    return validate_estimator_data(est, X, y, reset=reset, fit=fit, y_name="residual")


class ErrorCompensator(RegressorMixin, BaseEstimator):
    """Learned model of the residual error after geometric calibration.

    Parameters
    ----------
    model : {"gnn", "mlp", "resmlp", "dnn", "elm", "gp"}
        Network (or Gaussian process) used. ``"elm"`` is an extreme learning
        machine (:class:`robocal.nn.ELM`): one random hidden layer of
        ``hidden`` neurons (an int or a 1-tuple), output weights by ridge
        regression with penalty ``model_params["alpha"]`` (default 1e-3); no
        epochs, learning rate, ``init`` or ``tune``.
    inputs : {"joints", "pose"}
        What X holds. ``"joints"``: features (N, d) used as given (joint
        angles in rad, or anything else). ``"pose"``: commanded tool poses,
        either frames (N, 4, 4) (mm) or ``(x, y, z, rx, ry, rz)`` (N, 6) (mm,
        rad, ``R = Rz Ry Rx``); ``fit`` and ``predict`` turn them into seed
        004's features ``(x, y, z, u, v, w)``: the position and the
        roll-pitch-yaw angles of ``R_ref^T R``, the rotation relative to
        ``reference_rpy`` (:func:`robocal.calibrate.poses.relative_pose_features`),
        so ``n_features_in_`` is 6. :meth:`compensate` (joint commands) needs
        ``"joints"``; :meth:`correct_cartesian` takes poses.
    reference_rpy : tuple of 3 floats
        Reference orientation ``(rx, ry, rz)`` of ``inputs="pose"``, rad (seed
        004: the tool pointing down, ``(pi, 0, 0)``). Choose it inside the
        working range of orientations, so that the relative angles stay
        continuous (far from +-pi and from ``|v| = pi/2``). Unused with ``"joints"``.
    hidden : tuple of int
        Hidden widths (seed 002 baselines: (30, 30, 30)). For ``"dnn"`` use
        e.g. ``(13,) * 6``; for ``"elm"`` one width, e.g. ``400``.
    activation : str
        Hidden activation (``tanh``/``tansig``, ``relu``, ``leaky_relu``, ``sigmoid``).
    init : str or None
        Initial weights: None (Xavier), a scheme (``"xavier"``, ``"he"``,
        ``"normal"``, ``"torch"``), or a robocal.optim optimizer name
        (``"ooa"``, ``"aswo"``, ``"pso"``, ``"ga"``, ...) that chooses the
        initial weights by minimising the training MSE over the flat weight
        vector (box [-1, 1] in standardised units) before gradient training
        (OOA-DNN, ASWO-BP, PSO-BP, GA-BP).
    epochs : int
        Training epochs (seed 002: 500).
    lr : float
        Adam learning rate.
    batch_size : int or None
        Mini-batch size; None trains full-batch.
    val_fraction : float
        Share of the training data held out for early stopping.
    patience : int or None
        Early-stopping patience in epochs.
    weight_decay : float
        Adam L2 penalty.
    tune : {None, "ampso", "optuna"}
        Hyperparameter search before the final fit: seed 002's AMPSO over
        (h1, h2, h3, lr, activation, init) for 3-layer nets, or seed 004's
        optuna TPE over depth and width. The winner is refit on all data.
    tune_budget : int or None
        About this many candidate trainings for the search (default 100 for
        AMPSO as 20 particles x 5 generations, 50 optuna trials).
    tune_storage : str or None
        ``tune="optuna"`` only: an optuna storage URL (``"sqlite:///study.db"``,
        or a database URL such as PostgreSQL for several machines). The study
        then lives there: several processes or machines add trials to one
        study, and an interrupted search resumes (``tune_budget`` is the
        number of finished trials the study should hold). Needs an integer
        ``seed`` (every process derives the trial seeds from it).
    tune_study : str
        The study's name in ``tune_storage`` (created if missing, joined if it exists).
    tune_tasks : int
        Split each generation of the search into this many tasks (see
        :func:`robocal.nn.ampso_tune`'s ``generation_tasks``); the result depends
        on ``tune_tasks``, never on what runs them. 1 (default): one batch.
    tune_executor : robocal.parallel.Executor or None
        Runs the tasks of a split generation (e.g. ``DaskExecutor(workers=4)``
        or one connected to a cluster); None runs them here. Needs
        ``tune_tasks`` > 1. Not saved with the model.
    init_params : dict or None
        Options for optimizer-chosen initial weights (``pop_size``, ``max_iter``, ``bound``).
    model_params : dict or None
        Extra model options (e.g. ``{"root_weight": True}`` for the GNN,
        ``{"alpha": 1e-2}`` for the ELM).
    gp_subsample : int or None
        The GP's kernel hyperparameters are fitted by maximum likelihood on a
        seeded random subset of at most this many samples (the cost grows as
        N^3), then the GP is conditioned on all samples with those kernel
        parameters. None uses all samples.
    seed : int or None
        Seeds splits, initial weights, mini-batch order and the GP optimizer restarts.
    device : str
        Torch device; ``"cpu"`` only (these networks are small).
    dtype : {"float64", "float32"}
        Network precision (float64 keeps predictions independent of batch size).
    progress : bool
        Show progress bars (training epochs, tuning generations or trials) on a terminal; never in a
        pipe, on CI or under ``--quiet`` (:mod:`robocal.report.progress`).

    Notes
    -----
    Hyperparameters are declared with their constraints in ``_param_constraints``
    and checked in one place (:func:`robocal.validation.validate_params`) at the
    start of :meth:`fit`: a bad value raises :class:`robocal.errors.ParameterError`
    (a :class:`DataError`) or, for an unknown name, :class:`UnknownNameError`.
    :meth:`score` is the negative RMSE in mm (higher is better), not
    scikit-learn's R^2, as for every robocal estimator.

    Attributes
    ----------
    model_ : TrainedNet, ELM or sklearn GaussianProcessRegressor
    n_features_in_ : int
        Columns of the features (6 for ``inputs="pose"``).
    n_outputs_ : int
    hyperparameters_ : dict
        The settings actually used (after tuning).
    history_ : dict
        Loss curves (``train_loss``, ``val_loss``) and stop information (networks).
    tuning_ : dict or None
        Summary of the search when ``tune`` is set.
    x_scaler_ : Standardizer
        Input scaling (GP; networks keep theirs inside ``model_``).
    """

    def __init__(self, *, model: str = "gnn", inputs: str = "joints", reference_rpy=(0.0, 0.0, 0.0),
                 hidden=(30, 30, 30), activation: str = "tanh", init: str | None = None,
                 epochs: int = 500, lr: float = 1e-3, batch_size: int | None = 64, val_fraction: float = 0.1,
                 patience: int | None = 100, weight_decay: float = 0.0, tune: str | None = None,
                 tune_budget: int | None = None, init_params: dict | None = None, model_params: dict | None = None,
                 gp_subsample: int | None = 400, seed: int | None = None, device: str = "cpu",
                 dtype: str = "float64", progress: bool = False, tune_storage: str | None = None,
                 tune_study: str = "robocal-compensator", tune_tasks: int = 1, tune_executor=None):
        self.model = model
        self.inputs = inputs
        self.reference_rpy = reference_rpy
        self.hidden = hidden
        self.activation = activation
        self.init = init
        self.epochs = epochs
        self.lr = lr
        self.batch_size = batch_size
        self.val_fraction = val_fraction
        self.patience = patience
        self.weight_decay = weight_decay
        self.tune = tune
        self.tune_budget = tune_budget
        self.init_params = init_params
        self.model_params = model_params
        self.gp_subsample = gp_subsample
        self.seed = seed
        self.device = device
        self.dtype = dtype
        self.progress = progress
        self.tune_storage = tune_storage
        self.tune_study = tune_study
        self.tune_tasks = tune_tasks
        self.tune_executor = tune_executor

    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = {
        "model": [Options(MODEL_KINDS, ignore_case=True)],
        "inputs": [Options(INPUT_KINDS)],
        "reference_rpy": [Satisfies(_is_rpy, "three finite angles (rx, ry, rz) in radians")],
        "hidden": [Satisfies(_is_widths, "a positive int or a non-empty tuple of positive ints (hidden widths)")],
        "activation": [Options(_activations, ignore_case=True)],
        "init": [None, str],  # a scheme or an optimizer name, resolved in _init_choice
        "epochs": [Interval(int, 1, None)],
        "lr": [Interval(float, 0, None, closed="neither")],
        "batch_size": [None, Interval(int, 1, None)],
        "val_fraction": [Interval(float, 0, 1, closed="left")],
        "patience": [None, Interval(int, 1, None)],
        "weight_decay": [Interval(float, 0, None)],
        "tune": [Options(_TUNERS)],
        "tune_budget": [None, Interval(int, 2, None)],
        "tune_storage": [None, Satisfies(lambda v: isinstance(v, str) and "://" in v,
                                         "an optuna storage URL such as 'sqlite:///study.db'")],
        "tune_study": [Satisfies(lambda v: isinstance(v, str) and v.strip() != "", "a non-empty study name")],
        "tune_tasks": [Interval(int, 1, None)],
        "tune_executor": [None, Satisfies(lambda v: callable(getattr(v, "map", None)),
                                          "a robocal.parallel executor (DaskExecutor, SerialExecutor)")],
        "init_params": [None, dict],
        "model_params": [None, dict],
        "gp_subsample": [None, Interval(int, 1, None)],
        "seed": [None, Interval(int, 0, None)],
        "device": [Satisfies(lambda v: v == "cpu", "'cpu' (robocal trains these small networks on the CPU)")],
        "dtype": [Options(["float64", "float32"])],
        "progress": ["boolean"],
    }

    # ------------------------------------------------------------------ sklearn plumbing
    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        # score is the negative RMSE in mm, not R^2: sklearn's "score > 0.5" check does not apply
        tags.regressor_tags.poor_score = True
        return tags

    def score(self, X, y, sample_weight=None) -> float:
        """Negative RMSE in mm of ``y - predict(X)`` (higher is better; 0 is a perfect fit).

        The RMSE is ``sqrt(mean_i |r_i|^2)`` over the samples, ``|r_i|`` the
        Euclidean norm of sample i's residual vector (the absolute value for a
        1-D residual), the same definition as :meth:`GeometricCalibrator.score`.
        It is not scikit-learn's R^2.

        Parameters
        ----------
        X : array_like, shape (N, d)
        y : array_like, shape (N,) or (N, k)
            True residual errors, mm.
        sample_weight : array_like, shape (N,), optional
            Weights of the mean over samples.
        """
        pred = np.asarray(self.predict(X), dtype=float)
        yt = np.asarray(y, dtype=float).reshape(pred.shape)
        d = yt - pred
        sq = d**2 if d.ndim == 1 else np.sum(d**2, axis=1)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)
        return -float(np.sqrt(np.average(sq, weights=w)))

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "model_")

    def _check_fitted(self) -> None:
        if not hasattr(self, "model_"):
            raise NotFittedError(
                "this ErrorCompensator is not fitted yet; call fit(X, residual) first or load a saved one "
                "with ErrorCompensator.load(path)."
            )

    def _train_config(self, epochs=None, lr=None):
        from ..nn import TrainConfig

        return TrainConfig(epochs=int(self.epochs if epochs is None else epochs),
                           lr=float(self.lr if lr is None else lr), batch_size=self.batch_size,
                           val_fraction=float(self.val_fraction), patience=self.patience,
                           weight_decay=float(self.weight_decay), dtype=str(self.dtype),
                           progress=bool(self.progress)).validate()

    def _init_choice(self) -> tuple[str, str | None]:
        """(initialisation scheme, optimizer name or None) from ``init``."""
        from .. import optim
        from ..nn import INITS

        if self.init is None:
            return "xavier", None
        key = str(self.init).lower()
        if key in INITS:
            return key, None
        pop = [n for n in optim.names() if not getattr(optim.get(n), "least_squares", False)]
        if key in pop:
            return "xavier", key
        raise UnknownNameError(f"init {self.init!r} is neither an initialisation scheme ({', '.join(INITS)}) nor a "
                               f"robocal.optim population method ({', '.join(pop)}); pick one of those.")

    def _check_params(self) -> str:
        validate_params(self)
        kind = str(self.model).lower()
        if kind not in MODEL_KINDS:
            raise UnknownNameError(f"model {self.model!r} is not known; choose one of {', '.join(MODEL_KINDS)}.")
        if self.tune not in _TUNERS:
            raise UnknownNameError(f"tune {self.tune!r} is not known; choose None, 'ampso' or 'optuna'.")
        if self.tune is not None and kind == "gp":
            raise ParameterError("tune applies to the networks; the GP tunes its kernel by maximum likelihood. "
                            "Use tune=None with model='gp'.")
        if kind == "elm":
            if self.tune is not None or self.init is not None:
                raise ParameterError("model='elm' draws its hidden layer at random and solves its output layer by least "
                                "squares: tune and init do not apply; use tune=None and init=None (choose hidden "
                                "and model_params={'alpha': ...} by validation instead).")
            self._elm_params()
        elif kind != "gp":
            self._init_choice()
        if self.tune_storage is not None and self.tune != "optuna":
            raise ParameterError(f"tune_storage holds an optuna study: it needs tune='optuna', got tune={self.tune!r}.")
        if self.tune_storage is not None and (self.seed is None or isinstance(self.seed, np.random.Generator)):
            raise ParameterError("tune_storage needs an integer seed: every process sharing the study derives its "
                                 "trial seeds from it; pass seed=0 (or any int).")
        if self.tune_budget is not None and int(self.tune_budget) < 2:
            raise ParameterError(f"tune_budget must be >= 2 candidate trainings, got {self.tune_budget}.")
        if (self.tune_executor is not None or int(self.tune_tasks) > 1) and self.tune is None:
            raise ParameterError("tune_tasks and tune_executor split a hyperparameter search: they need "
                                 "tune='ampso' or tune='optuna', got tune=None.")
        if self.tune_executor is not None and int(self.tune_tasks) == 1:
            raise ParameterError("tune_executor was given but tune_tasks=1 leaves nothing to distribute; pass "
                                 "tune_tasks > 1 (e.g. the number of workers: the result depends on tune_tasks, "
                                 "never on the executor).")
        if str(self.device) != "cpu":
            raise ParameterError(f"device {self.device!r} is not supported: robocal trains these small networks "
                            "on the CPU; use device='cpu'.")
        return kind

    def _elm_params(self) -> dict:
        """ELM keyword arguments from ``hidden``, ``activation``, ``model_params`` and ``seed``."""
        h = self.hidden
        widths = [h] if isinstance(h, (int, np.integer)) else list(h)
        if len(widths) != 1:
            raise ParameterError(f"model='elm' has one hidden layer; pass hidden as one width (e.g. hidden=400), got "
                            f"{self.hidden!r}.")
        mp = dict(self.model_params or {})
        unknown = sorted(set(mp) - {"alpha"})
        if unknown:
            raise UnknownNameError(f"model_params {unknown} do not apply to model='elm'; its only option is 'alpha' "
                                   "(ridge penalty of the output weights).")
        alpha = mp.get("alpha", _ELM_ALPHA)
        if not Interval(float, 0, None).is_satisfied_by(alpha):
            raise ParameterError(f"model_params['alpha'] of model='elm' must be a finite number >= 0, got {alpha!r}.")
        return {"n_hidden": int(widths[0]), "activation": str(self.activation).lower(), "alpha": float(alpha),
                "seed": None if self.seed is None else int(self.seed)}

    def _features(self, X):
        """X as the model's input features: unchanged for ``inputs="joints"``, pose features for ``"pose"``."""
        if self.inputs != "pose":
            return X
        from .poses import relative_pose_features

        return relative_pose_features(X, self.reference_rpy, name="X")

    # ------------------------------------------------------------------ fit / predict
    def fit(self, X, y):
        """Learn the residual error.

        Parameters
        ----------
        X : array_like, shape (N, d), or (N, 4, 4) / (N, 6) with ``inputs="pose"``
            Inputs: joint angles (rad) or other features; with ``inputs="pose"``
            tool frames (mm) or poses ``(x, y, z, rx, ry, rz)`` (mm, rad).
        y : array_like, shape (N,) or (N, k)
            The residual: errors left after geometric calibration (mm), e.g.
            measured minus model-predicted cable length, or a position error (N, 3).

        Returns
        -------
        self
        """
        kind = self._check_params()
        X, y = _validate_data(self, self._features(X), y, reset=True, fit=True)
        self._y_1d = y.ndim == 1
        Y = y[:, None] if y.ndim == 1 else y
        self.n_outputs_ = int(Y.shape[1])
        t0 = time.perf_counter()
        self.tuning_ = None
        if kind == "gp":
            self._fit_gp(X, Y)
        elif kind == "elm":
            self._fit_elm(X, Y)
        else:
            self._fit_net(kind, X, Y)
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def _fit_net(self, kind: str, X: np.ndarray, Y: np.ndarray) -> None:
        from ..nn import ampso_tune, build_model, optuna_tune, train
        from ..validation import check_seed

        rng = check_seed(self.seed)
        scheme, weight_init = self._init_choice()
        hp = {"hidden": [int(h) for h in np.atleast_1d(self.hidden)], "lr": float(self.lr),
              "activation": str(self.activation), "init": scheme}
        cfg = self._train_config()
        mp = dict(self.model_params or {})
        if self.tune == "ampso":
            budget = int(self.tune_budget or 100)
            pop = min(20, budget)
            res = ampso_tune(X, Y, kind=kind, pop_size=pop, max_iter=max(1, budget // pop - 1), config=cfg,
                             seed=rng, batched=kind in ("gnn", "mlp", "dnn"), model_params=mp,
                             generation_tasks=int(self.tune_tasks), executor=self.tune_executor,
                             progress=bool(self.progress))
            hp.update({k: res.best[k] for k in ("hidden", "lr", "activation", "init")})
            self.tuning_ = res.to_dict()
        elif self.tune == "optuna":
            res = optuna_tune(X, Y, kind=kind, n_trials=int(self.tune_budget or 50), lr=float(self.lr),
                              activation=str(self.activation), init=scheme, config=cfg,
                              seed=rng if self.tune_storage is None else int(self.seed),
                              model_params=mp, storage=self.tune_storage, study_name=str(self.tune_study),
                              generation_tasks=int(self.tune_tasks), executor=self.tune_executor,
                              progress=bool(self.progress))
            hp.update({"hidden": list(res.best["hidden"])})
            self.tuning_ = res.to_dict()
        net_model = build_model(kind, X.shape[1], Y.shape[1], hidden=tuple(hp["hidden"]),
                                activation=hp["activation"], init=hp["init"], seed=rng, **mp)
        net = train(net_model, X, Y, self._train_config(lr=hp["lr"]), seed=rng, init=weight_init,
                    init_params=dict(self.init_params or {}))
        self.model_ = net
        self.hyperparameters_ = {**hp, "model": kind, "model_params": mp, "weight_init": weight_init}
        self.history_ = net.history

    def _fit_elm(self, X: np.ndarray, Y: np.ndarray) -> None:
        from ..nn import ELM

        p = self._elm_params()
        elm = ELM(**p).fit(X, Y)
        self.model_ = elm
        self.hyperparameters_ = {"model": "elm", **{k: v for k, v in p.items() if k != "seed"}}
        self.history_ = {"train_mse": float(elm.train_mse_)}

    def _gp_kernel(self, d: int):
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        return (ConstantKernel(1.0, (1e-3, 1e3)) * Matern(length_scale=np.ones(d), length_scale_bounds=(1e-2, 1e3), nu=2.5)
                + WhiteKernel(1e-2, (1e-8, 1e1)))

    def _fit_gp(self, X: np.ndarray, Y: np.ndarray, theta=None) -> None:
        from sklearn.gaussian_process import GaussianProcessRegressor

        from ..nn import Standardizer

        xs = Standardizer.fit(X)
        Z = xs.transform(X)
        T = Y[:, 0] if Y.shape[1] == 1 else Y
        from threadpoolctl import threadpool_limits

        rs = None if self.seed is None else int(self.seed)
        # a few hundred points: multi-threaded BLAS only contends (measured 8x slower on a loaded 2-core machine)
        with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
            warnings.filterwarnings("ignore", message=".*close to the specified (upper|lower) bound.*")
            if theta is None:
                sub = np.arange(len(Z))
                if self.gp_subsample is not None and len(Z) > int(self.gp_subsample):
                    sub = np.sort(np.random.default_rng(rs).choice(len(Z), int(self.gp_subsample), replace=False))
                learn = GaussianProcessRegressor(kernel=self._gp_kernel(X.shape[1]), normalize_y=True,
                                                 random_state=rs).fit(Z[sub], T[sub])
                theta = learn.kernel_.theta
            kernel = self._gp_kernel(X.shape[1]).clone_with_theta(np.asarray(theta, dtype=float))
            gp = GaussianProcessRegressor(kernel=kernel, normalize_y=True, optimizer=None).fit(Z, T)
        self.model_ = gp
        self.x_scaler_ = xs
        self._gp_train = (X, Y)
        self.hyperparameters_ = {"model": "gp", "kernel": str(gp.kernel_), "theta": gp.kernel_.theta.tolist()}
        self.history_ = {"log_marginal_likelihood": float(gp.log_marginal_likelihood_value_)}

    def predict(self, X, return_std: bool = False):
        """Predict the residual error.

        Parameters
        ----------
        X : array_like, shape (M, d), or (M, 4, 4) / (M, 6) with ``inputs="pose"``
        return_std : bool
            Also return the GP's predictive standard deviation (``model="gp"`` only).

        Returns
        -------
        ndarray, shape (M,) or (M, k)
            Predicted residual (mm), 1-D when fitted on a 1-D residual.
        std : ndarray, same shape (with ``return_std``)
        """
        self._check_fitted()
        X = _validate_data(self, self._features(X), reset=False)
        if str(self.hyperparameters_["model"]) == "gp":
            z = self.x_scaler_.transform(X)
            out = self.model_.predict(z, return_std=return_std)
            mean, std = (out if return_std else (out, None))
            mean = np.asarray(mean, dtype=float).reshape(len(X), -1)
            if std is not None:
                std = np.asarray(std, dtype=float).reshape(len(X), -1)
        else:
            if return_std:
                raise DataError("return_std=True needs model='gp'; networks give no predictive uncertainty.")
            mean, std = np.asarray(self.model_.predict(X), dtype=float).reshape(len(X), -1), None
        if self._y_1d:
            mean = mean[:, 0]
            std = None if std is None else std[:, 0]
        return (mean, std) if return_std else mean

    # ------------------------------------------------------------------ corrected commands
    def compensate(self, robot, targets, *, q0=None, tol: float = 1e-3, max_iter: int = 30,
                   return_info: bool = False):
        """Corrected joint commands for a serial robot (position targets).

        The compensator must map joint angles q (M, n_joints) to the tool
        position error (M, 3) in mm, so that the tool really lands at
        ``robot.position(q) + predict(q)``. Starting from ``q0`` the command
        is iterated, ``q <- q + J(q)^+ (p* - robot.position(q) - predict(q))``
        (``J`` the central-difference Jacobian of ``robot.position`` w.r.t. q,
        ``^+`` the pseudo-inverse: the minimum-norm joint step), until the
        predicted landing is within ``tol`` mm of the target. A step that does
        not lower a row's predicted error is halved and retried from the best
        command so far, and each row returns its best command
        (:func:`fixed_point_commands`), so targets near a singularity or just
        out of reach do not wander off.

        Parameters
        ----------
        robot : SerialRobot
            The (geometrically calibrated) model: ``robot.position(q) -> (M, 3)``, ``robot.n_joints``.
        targets : array_like, shape (M, n_joints) or (M, 3)
            Target joint configurations (the target position is then
            ``robot.position(targets)``, the place the model puts them) or
            target tool positions in mm (then ``q0`` is required).
        q0 : array_like, shape (M, n_joints), optional
            Starting commands (e.g. nominal IK solutions); default ``targets``
            when those are joint configurations.
        tol : float
            Convergence tolerance on the predicted landing error (mm).
        max_iter : int
        return_info : bool
            Also return ``{"predicted_error_mm" (M,), "converged" (M,), "n_iter"}``.

        Returns
        -------
        q_cmd : ndarray, shape (M, n_joints)
        info : dict (with ``return_info``)

        Warns
        -----
        ConvergenceWarning
            Some rows did not reach ``tol``.
        """
        self._check_fitted()
        if self.inputs == "pose":
            raise DataError("compensate() iterates joint commands and needs a compensator with inputs='joints'; this "
                            "one takes poses: use correct_cartesian(target_poses) (or landing-error compensation "
                            "with robocal.calibrate.poses) instead.")
        n = int(getattr(robot, "n_joints"))
        if self.n_features_in_ != n or self.n_outputs_ != 3:
            raise ShapeError(
                f"compensate needs a compensator from joint angles ({n} columns) to a position error (3 columns); "
                f"this one maps {self.n_features_in_} inputs to {self.n_outputs_} outputs. Fit it on "
                "(q, measured position - robot.position(q))."
            )
        t = check_2d(targets, "targets")
        if t.shape[1] == n and q0 is None:
            q = t.copy()
            p_star = np.asarray(robot.position(t), dtype=float)
        elif t.shape[1] == 3:
            if q0 is None:
                raise DataError("targets are positions (M, 3): pass q0 (M, n_joints) starting commands, e.g. from IK.")
            q = check_2d(q0, "q0", n).copy()
            p_star = t
            if len(q) != len(p_star):
                raise ShapeError(f"q0 has {len(q)} rows but targets has {len(p_star)}; pass one start per target.")
        else:
            q = check_2d(q0, "q0", n).copy() if q0 is not None else None
            if q is None or t.shape[1] != n:
                raise ShapeError(f"targets must have {n} (joint) or 3 (position) columns, got {t.shape[1]}.")
            p_star = np.asarray(robot.position(t), dtype=float)
        q, info = fixed_point_commands(robot, p_star, q, lambda qq: self.predict(qq).reshape(len(qq), 3),
                                       tol=tol, max_iter=max_iter)
        if not info["converged"].all():
            warnings.warn(f"compensate: {int((~info['converged']).sum())} of {len(q)} targets did not reach tol={tol} "
                          f"mm in {max_iter} iterations (worst predicted error {info['predicted_error_mm'].max():.4g} "
                          "mm); they may be near a singularity, a joint limit or out of reach. Their commands are the "
                          "best iterate found.", ConvergenceWarning, stacklevel=2)
        return (q, info) if return_info else q

    def correct_cartesian(self, targets, *, tol: float = 1e-4, max_iter: int = 50, return_info: bool = False):
        """Corrected Cartesian commands: iterate ``x_cmd <- target - e(x_cmd)`` (seed 004).

        The compensator must map a commanded pose or position (M, d) to the
        error of the landing in the same coordinates, shape (M, d) (or the
        first k coordinates when it has k < d outputs, e.g. position error of
        a pose command).

        With ``inputs="pose"`` the targets are poses ``(x, y, z, rx, ry, rz)``
        (M, 6) or frames (M, 4, 4) (returned as frames); the first ``k``
        coordinates (the position for a position-error model) are corrected,
        the others kept.

        Parameters
        ----------
        targets : array_like, shape (M, d), or (M, 6) / (M, 4, 4) with ``inputs="pose"``
        tol : float
            Stop when successive commands change by less than this (mm).
        max_iter : int

        Returns
        -------
        x_cmd : ndarray, shape (M, d) (frames (M, 4, 4) for frame targets)
        info : dict (with ``return_info``): ``{"change", "n_iter"}``
        """
        self._check_fitted()
        frames = False
        if self.inputs == "pose":
            from ..kinematics.frames import matrix_to_pose

            a = np.asarray(targets, dtype=float)
            if a.ndim == 3:
                from ..kinematics.frames import check_transform

                frames = True
                targets = matrix_to_pose(check_transform(a, "targets", batch=True))
        t = check_2d(targets, "targets", self.n_features_in_)
        k = self.n_outputs_
        if k > t.shape[1]:
            raise ShapeError(f"the compensator predicts {k} error components but targets have {t.shape[1]} columns.")
        x = t.copy()
        change = np.inf
        it = 0
        for it in range(1, int(max_iter) + 1):
            new = t.copy()
            new[:, :k] = t[:, :k] - self.predict(x).reshape(len(t), k)
            change = float(np.abs(new - x).max(initial=0.0))
            x = new
            if change < tol:
                break
        if change >= tol:
            warnings.warn(f"correct_cartesian did not settle to {tol} in {max_iter} iterations "
                          f"(last change {change:.3g}).", ConvergenceWarning, stacklevel=2)
        if frames:
            from ..kinematics.frames import pose_to_matrix

            Tx = np.array(a, dtype=float, copy=True)
            Tx[:, :3, 3] = x[:, :3]
            if k > 3:
                Tx[:, :3, :3] = pose_to_matrix(x)[:, :3, :3]
            x = Tx
        return (x, {"change": change, "n_iter": it}) if return_info else x

    # ------------------------------------------------------------------ save / load
    def _meta(self) -> dict:
        meta = {"format": FORMAT, "version": FORMAT_VERSION,
                "params": {k: encode_param(v) for k, v in self.get_params(deep=False).items()
                           if k != "tune_executor"},  # a connection, not a setting of the model
                "n_features_in": int(self.n_features_in_), "n_outputs": int(self.n_outputs_),
                "y_1d": bool(self._y_1d), "hyperparameters": _jsonable(self.hyperparameters_),
                "tuning": _jsonable(self.tuning_)}
        if self.hyperparameters_["model"] == "gp":
            meta["x_scaler"] = self.x_scaler_.to_dict()
        elif self.hyperparameters_["model"] == "elm":
            meta["history"] = _jsonable(self.history_)
        else:
            net = self.model_
            meta["net_config"] = _jsonable(net.model.config)
            meta["x_scaler"] = net.x_scaler.to_dict()
            meta["y_scaler"] = net.y_scaler.to_dict()
            meta["history"] = _jsonable(net.history)
            meta["net_dtype"] = str(net.dtype).replace("torch.", "")
        return meta

    def save(self, path) -> Path:
        """Write the fitted compensator to ``path`` atomically (no pickle).

        Returns
        -------
        Path
        """
        import torch

        self._check_fitted()
        path = Path(path)
        payload: dict = {"format": FORMAT, "version": FORMAT_VERSION, "meta": json.dumps(self._meta())}
        if self.hyperparameters_["model"] == "gp":
            X, Y = self._gp_train
            payload["gp_X"] = torch.as_tensor(X, dtype=torch.float64)
            payload["gp_Y"] = torch.as_tensor(Y, dtype=torch.float64)
        elif self.hyperparameters_["model"] == "elm":
            state = self.model_.state_dict()
            payload["elm"] = {k: torch.as_tensor(v, dtype=torch.float64) for k, v in state.items() if k != "y_1d"}
        else:
            payload["state_dict"] = {k: v.detach().cpu().clone() for k, v in self.model_.model.state_dict().items()}
        return atomic_write(path, lambda fh: torch.save(payload, fh))

    @classmethod
    def load(cls, path) -> "ErrorCompensator":
        """Read a compensator written by :meth:`save`.

        Raises
        ------
        ModelFileError
            The file is missing, corrupt, not a robocal compensator or of another format version.
        """
        from ..nn import TrainedNet

        payload = _read_payload(path)
        meta = _parse_meta(payload, path)
        params = {k: decode_param(v) for k, v in meta["params"].items()}
        if isinstance(params.get("hidden"), list):  # files before tagged tuples
            params["hidden"] = tuple(params["hidden"])
        est = cls(**params)
        est.n_features_in_ = int(meta["n_features_in"])
        est.n_outputs_ = int(meta["n_outputs"])
        est._y_1d = bool(meta["y_1d"])
        est.tuning_ = meta.get("tuning")
        try:
            if meta["hyperparameters"]["model"] == "gp":
                X = payload["gp_X"].numpy()
                Y = payload["gp_Y"].numpy()
                est._fit_gp(X, Y, theta=meta["hyperparameters"]["theta"])
            elif meta["hyperparameters"]["model"] == "elm":
                from ..nn import ELM

                state = {k: v.numpy() for k, v in payload["elm"].items()}
                hp = {k: meta["hyperparameters"][k] for k in ("n_hidden", "activation", "alpha")}
                est.model_ = ELM.from_state_dict(state, **hp, seed=est.seed)
                est.hyperparameters_ = meta["hyperparameters"]
                est.history_ = meta.get("history", {})
            else:
                hist = meta.get("history", {})
                est.model_ = TrainedNet.from_payload({"config": meta["net_config"],
                                                      "dtype": meta.get("net_dtype", "float64"),
                                                      "state": payload["state_dict"], "x_scaler": meta["x_scaler"],
                                                      "y_scaler": meta["y_scaler"], "history": hist})
                est.hyperparameters_ = meta["hyperparameters"]
                est.history_ = hist
        except ModelFileError:
            raise
        except Exception as exc:  # wrong shapes, missing keys: the file does not match its own header
            raise ModelFileError(f"model file {path} is damaged: its weights do not match its description "
                                 f"({type(exc).__name__}: {exc}); re-fit and save the compensator again.") from None
        return est


def _analytic_position_jacobian(robot):
    """``q (M, n) -> (M, 3, n)``: the analytic joint Jacobian of the tool position, or None.

    A SerialRobot is compiled once into the general chain (:meth:`Chain.from_serial`, equal
    to the DH kernel to 1e-9 mm); a ChainRobot or Chain has its own.
    """
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import ChainRobot, as_chain_robot

    if isinstance(robot, (Chain, ChainRobot)) or (hasattr(robot, "dh") and hasattr(robot, "convention")):
        cr = as_chain_robot(robot)
        return lambda qq: cr.joint_jacobian(qq, rows="position")
    return None


def fixed_point_commands(robot, p_star, q0, predict, *, tol: float = 1e-3, max_iter: int = 30):
    """Iterate joint commands until ``robot.position(q) + predict(q)`` is within ``tol`` of ``p_star``.

    Each row takes the step ``dq = J(q)^+ (p* - robot.position(q) - predict(q))``
    (``J`` the analytic joint Jacobian of ``robot``'s tool position, from the general
    chain; ``^+`` the pseudo-inverse). A step that does not lower the row's predicted error is
    halved and retried from the best command so far (backtracking): near a
    singularity, or for a target just out of reach, the full step overshoots
    and the plain iteration oscillates or wanders off to a joint limit. The
    returned command of every row is the best one found.

    Parameters
    ----------
    robot : SerialRobot, Chain or ChainRobot
        A serial chain with analytic geometry (``position(q) -> (M, 3)`` mm, ``n_joints``,
        optional ``limits`` (n, 2)).
    p_star : ndarray, shape (M, 3)
        Target positions, mm.
    q0 : ndarray, shape (M, n)
        Starting commands, rad (mm for prismatic joints).
    predict : callable
        ``q (M, n) -> (M, 3)``: predicted error of the landing, mm.
    tol : float
        mm.
    max_iter : int

    Returns
    -------
    q : ndarray, shape (M, n)
    info : dict
        ``predicted_error_mm`` (M,), ``converged`` (M,) bool, ``n_iter`` (int).
    """
    n = int(robot.n_joints)
    q = np.array(q0, dtype=float, copy=True)
    p_star = np.asarray(p_star, dtype=float)
    lim = getattr(robot, "limits", None)
    lim = None if lim is None else np.asarray(lim, dtype=float)
    m = len(q)
    jac = _analytic_position_jacobian(robot)
    if jac is None:
        raise DataError(f"fixed_point_commands needs a serial chain with analytic geometry (SerialRobot, Chain or "
                        f"ChainRobot), got {type(robot).__name__}; build one with robocal.robots.get.")

    def resid(qq, target):
        return target - (np.asarray(robot.position(qq), dtype=float) + np.asarray(predict(qq), dtype=float))

    r = resid(q, p_star)
    err = np.linalg.norm(r, axis=1)
    scale = np.ones(m)
    it = 0
    for it in range(1, int(max_iter) + 1):
        active = err > tol
        if not active.any():
            it -= 1
            break
        qa = q[active]
        J = jac(qa)  # (Ma, 3, n), analytic
        dq = np.einsum("mij,mj->mi", np.linalg.pinv(J), r[active])
        trial = qa + scale[active, None] * dq
        if lim is not None:
            trial = np.clip(trial, lim[:, 0], lim[:, 1])
        rt = resid(trial, p_star[active])
        et = np.linalg.norm(rt, axis=1)
        better = et < err[active]
        idx = np.flatnonzero(active)
        acc, rej = idx[better], idx[~better]
        q[acc], r[acc], err[acc] = trial[better], rt[better], et[better]
        scale[acc] = np.minimum(1.0, 2.0 * scale[acc])
        scale[rej] *= 0.5
    return q, {"predicted_error_mm": err, "converged": err <= tol, "n_iter": int(it)}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    return obj


def _read_payload(path, fmt: str = FORMAT, owner: str = "ErrorCompensator") -> dict:
    """The dict a robocal torch model file holds (``weights_only``), checked to be of format ``fmt``.

    Shared by :class:`ErrorCompensator` and :class:`robocal.calibrate.ik.LearnedIK` (``owner`` names
    the class in the messages).
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist; check the path or save a {owner} there first.")
    try:
        payload = torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ModelFileError(f"model file {path} is corrupt or not a robocal model file ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0][:200] if str(exc) else ''}); re-save it with "
                             f"{owner}.save.") from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise ModelFileError(f"model file {path} is not a robocal {owner} file (format "
                             f"{payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r}); "
                             f"pass a file written by {owner}.save.")
    return payload


def _parse_meta(payload: dict, path) -> dict:
    version = payload.get("version")
    if version != FORMAT_VERSION:
        raise ModelFileError(f"model file {path} has format version {version!r}, but this robocal reads version "
                             f"{FORMAT_VERSION}; re-fit and save it with this robocal version.")
    try:
        meta = json.loads(payload["meta"])
        for key in ("params", "n_features_in", "n_outputs", "y_1d", "hyperparameters"):
            meta[key]
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"model file {path} has a damaged header ({type(exc).__name__}: {exc}); "
                             "re-fit and save the compensator again.") from None
    return meta


def read_model_meta(path) -> dict:
    """Return the JSON header of a saved compensator (hyperparameters, scalers, history), without loading it.

    Raises
    ------
    ModelFileError
    """
    payload = _read_payload(path)
    return _parse_meta(payload, path)


def _settings_for_refits(est) -> dict:
    """``est``'s hyperparameters for refits on parts of its data: a tuned compensator's winning settings
    (hidden widths, learning rate, activation, initialisation) with the search switched off."""
    params = est.get_params(deep=False)
    hp = getattr(est, "hyperparameters_", None)
    if params.get("tune") is not None and isinstance(hp, dict) and "hidden" in hp:
        params.update(tune=None, tune_budget=None, tune_storage=None, tune_tasks=1, tune_executor=None,
                      hidden=tuple(int(h) for h in hp["hidden"]), lr=float(hp["lr"]), activation=str(hp["activation"]),
                      init=hp.get("weight_init") or hp.get("init"))
    return params


def cross_validate_compensator(est, X, y, *, n_splits: int = 5, seed: int | None = 0, progress: bool = False,
                               out_of_fold: bool = False) -> dict:
    """k-fold cross-validated error of a compensator's settings: the honest figure of a learned stage.

    The data are split by scikit-learn's ``KFold(n_splits, shuffle=True, random_state=seed)``; for each
    fold a fresh compensator with ``est``'s hyperparameters is fitted on the other folds and scored on
    it. A training (in-sample) RMSE says little about a model that can interpolate its training data
    (a Gaussian process, a large network: it reaches ~0 on pure noise); this figure says what the
    model does on samples it has not seen.

    Parameters
    ----------
    est : ErrorCompensator
        Fitted or not. A compensator fitted with ``tune`` is refitted with the settings its search chose
        (the search is not repeated per fold, so the figure is slightly optimistic about the choice).
    X : array_like, shape (N, d)
        Inputs, as for :meth:`ErrorCompensator.fit`.
    y : array_like, shape (N,) or (N, k)
        Residuals, mm.
    n_splits : int
        Folds (at least 2; at most N).
    seed : int or None
        Seeds the shuffle of the folds (and each refit, through ``est.seed``).
    progress : bool
        Progress bar of the folds on a terminal (:mod:`robocal.report.progress`).
    out_of_fold : bool
        Also return ``out_of_fold``: ``fold`` (N,) and ``predicted`` (N,) or (N, k), each sample's prediction
        by the model of the fold that held it out (mm), in the rows' order.

    Returns
    -------
    dict
        :func:`robocal.report.fold_stats` of the out-of-fold errors (``rmse``, ``std``, ``max``, ``mean``:
        mean over folds of each fold's figure, mm; ``n``, ``n_folds``, ``per_fold_rmse``, ``pooled``) and
        ``split`` (the split in words), ``seed``, ``refit_settings`` (``"as given"`` or ``"as tuned on all
        samples"``).

    Raises
    ------
    DataError
        Fewer samples than folds, or ``n_splits`` < 2.
    """
    from sklearn.model_selection import KFold

    from ..report import fold_stats
    from ..report.progress import progress_bar

    Xa, ya = np.asarray(X, dtype=float), np.asarray(y, dtype=float)
    n = len(Xa)
    if isinstance(n_splits, bool) or not isinstance(n_splits, (int, np.integer)) or n_splits < 2:
        raise DataError(f"n_splits must be an integer >= 2 (cross-validation folds), got {n_splits!r}.")
    if n < n_splits:
        raise DataError(f"{n} samples cannot be split into {n_splits} cross-validation folds; pass n_splits <= {n} "
                        "or more samples.")
    if len(ya) != n:
        raise DataError(f"X has {n} rows but y has {len(ya)}; pass one residual per input row.")
    params = _settings_for_refits(est)
    tuned = params.get("tune") is None and getattr(est, "tune", None) is not None
    errs = []
    fold_of, pred = np.zeros(n, dtype=int), np.zeros_like(ya)
    folds = list(KFold(n_splits=int(n_splits), shuffle=True, random_state=seed).split(Xa))
    with progress_bar(f"cross-validating: fold 1 of {len(folds)}", total=len(folds), enabled=progress) as bar:
        for k, (tr, te) in enumerate(folds):
            bar.update(description=f"cross-validating: fold {k + 1} of {len(folds)}")
            m = ErrorCompensator(**{**params, "progress": bool(progress)}).fit(Xa[tr], ya[tr])
            pred[te] = np.asarray(m.predict(Xa[te]), dtype=float).reshape(ya[te].shape)
            fold_of[te] = k
            errs.append(ya[te] - pred[te])
            bar.advance()
    out = fold_stats(errs)
    return {**out, "split": f"{len(folds)}-fold cross-validation (scikit-learn KFold, shuffled, seed {seed}) of the "
                            "training table: each fold scored by a model fitted on the other folds",
            "seed": seed, "refit_settings": "as tuned on all samples" if tuned else "as given",
            **({"out_of_fold": {"fold": fold_of, "predicted": pred}} if out_of_fold else {})}
