"""All inverse kinematics in one place: model-based IK and a learned IK (:class:`LearnedIK`).

Model-based IK (re-exported from :mod:`robocal.kinematics.ik`, analytic joint
Jacobians, batched over targets):

* :func:`ik_dls` -- damped least squares over all joints (frames or positions);
* :func:`branch_ik` -- position IK on a redundancy branch (:class:`JointBranch`,
  built by :func:`linear_branch`), with :func:`branch_joints` to sample one.

Learned IK (seed 003): :class:`LearnedIK` maps *measured* tool positions (or
poses) to the joint values that produced them, so the inverse absorbs what the
forward model gets wrong (deflection, geometry). It is a BP network
(:func:`robocal.nn.build_model` ``"mlp"``) whose initial weights are chosen by
any robocal.optim population method (``init="aswo"``: ASWO-BP), then trained
by the library's training loop :func:`robocal.nn.train` (Adam, then L-BFGS,
early stopping). :func:`run_learned_ik` fits one from a measurement table with
a held-out split and writes the model and ``results.json``.

Fitted models save to one file, atomically (:func:`robocal.report.io.atomic_write`):
a torch archive holding a JSON header (``meta``: hyperparameters, scalers,
history) and the network's ``state_dict``, read back with
``torch.load(weights_only=True)`` (no pickle).

Units: mm and radians (prismatic joints in mm).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from sklearn.base import BaseEstimator, RegressorMixin

from ..errors import DataError, ModelFileError, NotFittedError, ParameterError
from ..kinematics.ik import JointBranch, branch_ik, branch_joints, branch_map, branch_newton, finite_limits, ik_dls, linear_branch
from ..report.io import atomic_write
from ..validation import Interval, Options, Satisfies, check_2d, decode_param, encode_param, validate_params

__all__ = ["LearnedIK", "run_learned_ik", "ik_dls", "branch_ik", "branch_joints", "branch_map", "branch_newton",
           "JointBranch", "linear_branch", "finite_limits", "pose_features", "FORMAT", "FORMAT_VERSION"]

FORMAT = "robocal.LearnedIK"
FORMAT_VERSION = 1
_POSE_NAMES = ("x", "y", "z", "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33")


def pose_features(X, name: str = "X") -> np.ndarray:
    """Network inputs from positions or poses.

    Parameters
    ----------
    X : array_like, shape (N, 3), (N, 12) or (N, 4, 4)
        Tool positions (mm); position + the 9 rotation-matrix elements in row
        order (r11, r12, ..., r33); or homogeneous tool frames.

    Returns
    -------
    ndarray, shape (N, 3) or (N, 12)
        Frames become ``[x, y, z, r11, ..., r33]``.
    """
    a = np.asarray(X, dtype=float) if not isinstance(X, np.ndarray) else X.astype(float, copy=False)
    if a.ndim == 3:
        if a.shape[1:] != (4, 4):
            raise DataError(f"{name} frames must have shape (N, 4, 4), got {a.shape}.")
        a = np.concatenate([a[:, :3, 3], a[:, :3, :3].reshape(-1, 9)], axis=1)
    a = check_2d(a, name)
    if a.shape[1] not in (3, 12):
        raise DataError(f"{name} must be positions (N, 3), position + rotation elements (N, 12) or frames "
                        f"(N, 4, 4), got {a.shape}.")
    return a


def _is_widths(v) -> bool:
    """A non-empty tuple / list of positive integer widths (LearnedIK's ``hidden``)."""
    pos = Interval(int, 1, None)
    return isinstance(v, (tuple, list)) and len(v) > 0 and all(pos.is_satisfied_by(h) for h in v)


def _activations() -> list[str]:
    from ..nn import ACTIVATIONS

    return list(ACTIVATIONS)


def _population_names() -> list[str]:
    from ..optim.base import population_names

    return population_names()


class LearnedIK(RegressorMixin, BaseEstimator):
    """Inverse kinematics learned from measurements: positions or poses -> joint values.

    A BP network (MLP) from the measured tool position (3 inputs) or pose (12
    inputs: position and rotation-matrix elements) to the joint values. With
    ``init`` a robocal.optim population method chooses the initial weights
    first (training MSE as fitness, :func:`robocal.nn.init_weights_with_optimizer`;
    ``"aswo"`` gives seed 003's ASWO-BP); then :func:`robocal.nn.train` trains
    them. Inputs and outputs are standardised with training statistics, so
    revolute (rad) and prismatic (mm) joints weigh alike.

    Train on data from one redundancy branch: for a redundant arm the map
    position -> joints is otherwise one-to-many and the network averages branches.

    Parameters
    ----------
    hidden : tuple of int
        Hidden widths (seed 003: (22, 18)).
    activation : str
        Hidden activation (seed 003: tansig = "tanh").
    init : str or None
        robocal.optim registry name for the weight search ("aswo", "swo", "pso", "ga", "ooa", ...);
        None keeps the random (Xavier) weights (plain BP).
    init_pop, init_iter : int
        Population and iterations of the weight search.
    init_bound : float
        Half-width of the weight search box.
    init_params : dict, optional
        Further optimizer options; for "swo" / "aswo" ``N_min`` defaults to 80 % of ``init_pop``
        (as in seed 003, 80 of 100).
    epochs : int
        Adam epochs (full batch unless ``batch_size``).
    lr : float
        Adam learning rate.
    batch_size : int or None
        None = full batch.
    patience : int or None
        Early-stopping patience (epochs) on the validation loss.
    lbfgs_iter : int
        L-BFGS iterations after Adam (0 disables); kept only if the validation loss improves.
    val_fraction : float
        Share of the fit data held out for early stopping when ``fit`` gets no validation data.
    dtype : {"float64", "float32"}
    seed : int
        Network weights use ``seed``, the weight search ``seed + 1``, training ``seed + 2``.

    Notes
    -----
    A scikit-learn regressor: hyperparameters are keyword-only and stored as
    given; they are declared with their constraints in ``_param_constraints``
    and checked in one place (:func:`robocal.validation.validate_params`) at the
    start of :meth:`fit`, where a bad value raises
    :class:`robocal.errors.ParameterError` (a :class:`DataError`) or, for an
    unknown name (``init``, ``activation``, ``dtype``),
    :class:`robocal.errors.UnknownNameError`. :meth:`predict` before :meth:`fit`
    raises :class:`robocal.errors.NotFittedError`. :meth:`score` is the
    negative RMSE of the predicted joint values (or, with ``robot=``, of the
    landing error in mm), not scikit-learn's R^2, as for every robocal estimator.

    Attributes
    ----------
    net_ : robocal.nn.TrainedNet
        The trained network with its scalers and ``history`` (``history["init"]``: the weight search).
    n_features_in_ : int
        3 (positions) or 12 (poses).
    n_joints_ : int
    init_info_ : dict or None
        ``mse_before``, ``mse_after`` (standardised training MSE), ``n_evals``, ``history_best``.
    fit_time_s_ : float
    """

    def __init__(self, *, hidden: Sequence[int] = (22, 18), activation: str = "tanh", init: str | None = "aswo",
                 init_pop: int = 50, init_iter: int = 400, init_bound: float = 1.0, init_params: dict | None = None,
                 epochs: int = 300, lr: float = 1e-3, batch_size: int | None = None, patience: int | None = 200,
                 lbfgs_iter: int = 1500, val_fraction: float = 0.1, dtype: str = "float64", seed: int = 0):
        self.hidden = hidden
        self.activation = activation
        self.init = init
        self.init_pop = init_pop
        self.init_iter = init_iter
        self.init_bound = init_bound
        self.init_params = init_params
        self.epochs = epochs
        self.lr = lr
        self.batch_size = batch_size
        self.patience = patience
        self.lbfgs_iter = lbfgs_iter
        self.val_fraction = val_fraction
        self.dtype = dtype
        self.seed = seed

    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = {
        "hidden": [Satisfies(_is_widths, "a non-empty tuple (or list) of positive integer hidden widths, e.g. (22, 18)")],
        "activation": [Options(_activations, ignore_case=True)],
        "init": [None, Options(_population_names)],
        "init_pop": [Interval(int, 5, None)],
        "init_iter": [Interval(int, 1, None)],
        "init_bound": [Interval(float, 0, None, closed="neither")],
        "init_params": [None, dict],
        "epochs": [Interval(int, 0, None)],  # 0 (L-BFGS only) needs lbfgs_iter > 0, checked in _check_params
        "lr": [Interval(float, 0, None, closed="neither")],
        "batch_size": [None, Interval(int, 1, None)],
        "patience": [None, Interval(int, 1, None)],
        "lbfgs_iter": [Interval(int, 0, None)],
        "val_fraction": [Interval(float, 0, 1, closed="left")],
        "dtype": [Options(["float64", "float32"])],
        "seed": [Interval(int, 0, None)],
    }

    # ------------------------------------------------------------------ sklearn plumbing
    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False  # q is (N, n_joints), 2-D even for one joint
        # score is the negative RMSE of the joint values, not R^2: sklearn's "score > 0.5" check does not apply
        tags.regressor_tags.poor_score = True
        return tags

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "net_")

    def _check_params(self) -> None:
        validate_params(self)
        if self.epochs == 0 and self.lbfgs_iter == 0:
            raise ParameterError("LearnedIK: epochs=0 (no Adam epochs, L-BFGS only) needs lbfgs_iter > 0; got "
                                 "lbfgs_iter=0. Pass epochs >= 1 or lbfgs_iter >= 1.")

    def _train_config(self):
        from ..nn import TrainConfig

        return TrainConfig(epochs=int(self.epochs), lr=float(self.lr), batch_size=self.batch_size,
                           val_fraction=float(self.val_fraction), patience=self.patience,
                           lbfgs_iter=int(self.lbfgs_iter), dtype=self.dtype).validate()

    def fit(self, X, q, *, X_val=None, q_val=None) -> "LearnedIK":
        """Fit the network to measured positions / poses and their joint values.

        Parameters
        ----------
        X : array_like, shape (N, 3), (N, 12) or (N, 4, 4)
            Measured tool positions (mm) or poses (see :func:`pose_features`).
        q : array_like, shape (N, n_joints)
            Joint values that produced them (rad / mm).
        X_val, q_val : array_like, optional
            Validation data for early stopping; default ``val_fraction`` of (X, q).

        Returns
        -------
        self
        """
        from ..nn import build_model, train
        from ..nn.train import torch_dtype

        self._check_params()
        t0 = time.perf_counter()
        X = pose_features(X, "X")
        q = check_2d(q, "q")
        if q.shape[0] != X.shape[0]:
            raise DataError(f"X and q must have the same number of rows, got {X.shape[0]} and {q.shape[0]}.")
        if X.shape[0] < 10:
            raise DataError(f"LearnedIK needs at least 10 samples to fit, got {X.shape[0]}.")
        if (X_val is None) != (q_val is None):
            raise DataError("pass both X_val and q_val, or neither.")
        if X_val is not None:
            X_val = pose_features(X_val, "X_val")
            q_val = check_2d(q_val, "q_val", q.shape[1])
            if X_val.shape[1] != X.shape[1] or X_val.shape[0] != q_val.shape[0]:
                raise DataError(f"X_val {X_val.shape} / q_val {q_val.shape} do not match X {X.shape} / q {q.shape}.")
        cfg = self._train_config()
        seed = int(self.seed)
        model = build_model("mlp", X.shape[1], q.shape[1], hidden=tuple(self.hidden), activation=self.activation,
                            init="xavier", seed=seed).to(torch_dtype(self.dtype))
        init_params = None
        if self.init is not None:
            init_params = {"pop_size": int(self.init_pop), "max_iter": int(self.init_iter),
                           "bound": float(self.init_bound), "seed": seed + 1}
            if self.init in ("swo", "aswo"):
                init_params["N_min"] = max(5, int(round(0.8 * int(self.init_pop))))
            init_params.update(self.init_params or {})
        self.net_ = train(model, X, q, cfg, x_val=X_val, y_val=q_val, seed=seed + 2, init=self.init,
                          init_params=init_params)
        self.init_info_ = self.net_.history.get("init")
        self.n_features_in_ = int(X.shape[1])
        self.n_joints_ = int(q.shape[1])
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "net_"):
            raise NotFittedError("this LearnedIK is not fitted yet; call fit(X, q) (or LearnedIK.load(path)) first.")

    def predict(self, targets) -> np.ndarray:
        """Joint values for target positions / poses.

        Parameters
        ----------
        targets : array_like, shape (M, 3), (M, 12) or (M, 4, 4)
            As in ``fit`` (mm).

        Returns
        -------
        ndarray, shape (M, n_joints)
            rad / mm; not clipped to the joint limits.
        """
        self._check_fitted()
        X = pose_features(targets, "targets")
        if X.shape[1] != self.n_features_in_:
            raise DataError(f"targets have {X.shape[1]} features but the model was fitted on "
                            f"{self.n_features_in_} ({'positions' if self.n_features_in_ == 3 else 'poses'}).")
        return self.net_.predict(X)

    def landing_errors(self, targets, robot, *, clip: bool = True) -> np.ndarray:
        """Where ``robot``'s forward model puts the predicted joints minus the target position, (M, 3) mm.

        Parameters
        ----------
        targets : array_like
            As in :meth:`predict`; the first three features are the target position.
        robot : SerialRobot or ChainRobot
            The model commanded (nominal, calibrated, or a twin's true model via ``position``).
        clip : bool
            Clip the predicted joints to the robot's joint limits first (what a controller does).
        """
        X = pose_features(targets, "targets")
        q = self.predict(X)
        if q.shape[1] != robot.n_joints:
            raise DataError(f"the model predicts {q.shape[1]} joints but the robot has {robot.n_joints}.")
        if clip:
            lim = finite_limits(robot)
            q = np.clip(q, lim[:, 0], lim[:, 1])
        return robot.position(q) - X[:, :3]

    def score(self, X, q=None, sample_weight=None, *, robot=None) -> float:
        """Negative RMSE of the prediction against the true joint values ``q`` (higher is better; 0 is perfect).

        The RMSE is ``sqrt(mean_i |q_i - predict(X)_i|^2)`` over the samples,
        ``|.|`` the Euclidean norm over the joints, in the joints' own units:
        **rad** for revolute joints, **mm** for prismatic ones (an arm with both
        pools rad and mm in one number; compare such scores on the same arm
        only, or score with ``robot=`` for a landing error in mm). The same
        definition as every robocal estimator's :meth:`score`; not
        scikit-learn's R^2.

        Parameters
        ----------
        X : array_like, shape (M, 3), (M, 12) or (M, 4, 4)
            Targets as in :meth:`predict` (mm).
        q : array_like, shape (M, n_joints), optional
            True joint values (rad / mm); needed without ``robot``.
        sample_weight : array_like, shape (M,), optional
            Weights of the mean over samples.
        robot : SerialRobot or ChainRobot, optional
            Score the **landing error in mm** instead: minus the RMSE of the
            Euclidean landing errors through that robot model
            (:meth:`landing_errors`, joints clipped to the limits); ``q`` is not used.

        Returns
        -------
        float
            rad / mm (joint values), or mm with ``robot``.
        """
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)
        if robot is not None:
            e = self.landing_errors(X, robot)
            return -float(np.sqrt(np.average(np.sum(e**2, axis=1), weights=w)))
        if q is None:
            raise DataError("score needs the true joint values q, or robot= for the landing error in mm.")
        qh = self.predict(X)
        q = check_2d(q, "q", self.n_joints_)
        if q.shape != qh.shape:
            raise DataError(f"q must have shape {qh.shape}, got {q.shape}.")
        return -float(np.sqrt(np.average(np.sum((q - qh) ** 2, axis=1), weights=w)))

    # ------------------------------------------------------------------ persistence
    def _meta(self) -> dict:
        from ..report.io import to_jsonable

        net = self.net_
        hist = {k: v for k, v in net.history.items()}
        return to_jsonable({"params": {k: encode_param(v) for k, v in self.get_params(deep=False).items()},
                            "n_features_in": self.n_features_in_,
                            "n_joints": self.n_joints_, "net_config": net.model.config,
                            "x_scaler": net.x_scaler.to_dict(), "y_scaler": net.y_scaler.to_dict(),
                            "history": hist, "net_dtype": str(net.dtype).replace("torch.", ""),
                            "fit_time_s": self.fit_time_s_})

    def save(self, path) -> Path:
        """Write the fitted model to ``path`` atomically (torch archive: JSON header + state_dict; no pickle)."""
        import torch

        self._check_fitted()
        payload = {"format": FORMAT, "version": FORMAT_VERSION, "meta": json.dumps(self._meta()),
                   "state_dict": {k: v.detach().cpu().clone() for k, v in self.net_.model.state_dict().items()}}
        return atomic_write(Path(path), lambda fh: torch.save(payload, fh))

    @classmethod
    def load(cls, path) -> "LearnedIK":
        """Read a model written by :meth:`save` (``torch.load(weights_only=True)``).

        Raises
        ------
        ModelFileError
            Missing, corrupt, not a LearnedIK file, or another format version.
        """
        from ..nn import TrainedNet
        from .compensate import _read_payload

        path = Path(path)
        payload = _read_payload(path, FORMAT, "LearnedIK")
        if payload.get("version") != FORMAT_VERSION:
            raise ModelFileError(f"model file {path} has format version {payload.get('version')!r}; this robocal "
                                 f"reads version {FORMAT_VERSION}.")
        try:
            meta = json.loads(payload["meta"])
            if "params" in meta:  # tagged (encode_param): every hyperparameter back with its type
                hp = {k: decode_param(v) for k, v in meta["params"].items()}
            else:  # files before tagged hyperparameters: plain JSON, hidden as a list
                hp = dict(meta["hyperparameters"])
                if isinstance(hp.get("hidden"), list):
                    hp["hidden"] = tuple(hp["hidden"])
            obj = cls(**hp)
            obj.net_ = TrainedNet.from_payload({"config": meta["net_config"], "dtype": meta["net_dtype"],
                                                "state": payload["state_dict"], "x_scaler": meta["x_scaler"],
                                                "y_scaler": meta["y_scaler"], "history": meta.get("history", {})})
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise ModelFileError(f"model file {path} is damaged ({type(exc).__name__}: {exc}); re-fit and save "
                                 "the model again.") from None
        obj.init_info_ = obj.net_.history.get("init")
        obj.n_features_in_ = int(meta["n_features_in"])
        obj.n_joints_ = int(meta["n_joints"])
        obj.fit_time_s_ = float(meta.get("fit_time_s") or 0.0)
        return obj


# ----------------------------------------------------------------------------- file in, model + results out
MODEL_FILE = "learned_ik.pt"


def run_learned_ik(data_path, *, robot, out, inputs: Sequence[str] = ("x", "y", "z"),
                   joints: Sequence[str] | None = None, columns: Mapping[str, str] | None = None,
                   angle_unit: str = "deg", init: str | None = "aswo", seed: int = 0, test_size: float = 0.15,
                   hidden: Sequence[int] = (22, 18), epochs: int = 300, lbfgs_iter: int = 1500,
                   init_pop: int = 50, init_iter: int = 400, unit_check: bool = True, **learned_ik_kw) -> dict:
    """Fit a :class:`LearnedIK` from a table of measured positions and joint values; write model and results.

    The table (csv / xlsx / parquet, :func:`robocal.data.read_table`) holds the
    measured tool positions (``inputs``, mm; 3 columns, or 12 with the
    rotation elements r11..r33) and the joint values ``q1..qn`` (revolute in
    ``angle_unit``, prismatic in mm). A random held-out split
    (:func:`robocal.data.random_split`, ``test_size``) is never seen by the
    fit; the model is fitted on the rest (its own early-stopping split inside).

    Parameters
    ----------
    data_path : str, Path or DataFrame
    robot : str or robot object
        Catalog name / robot file (:func:`robocal.robots.get`) or a robot: its
        joint count, joint types and limits, and the forward model through
        which the held-out landing errors are computed.
    out : str or Path
        Output folder (checked for writability first).
    inputs : sequence of str
        Canonical input columns (after ``columns`` mapping).
    joints : sequence of str, optional
        Joint columns; default ``q1..qn``.
    columns : mapping, optional
        Canonical name -> file column name.
    angle_unit : {"deg", "rad"}
        Unit of the revolute joint columns in the file.
    init : str or None
        Weight-search method (robocal.optim name) or None (plain BP).
    seed : int
        Split and network seed.
    test_size : float
        Held-out share.
    hidden, epochs, lbfgs_iter, init_pop, init_iter, **learned_ik_kw
        :class:`LearnedIK` hyperparameters.
    unit_check : bool
        Passed to :func:`robocal.data.read_table`.

    Returns
    -------
    dict
        ``results.json`` content: ``held_out`` = landing errors of the held-out
        targets through the robot model (``rmse``, ``std``, ``max``, ``mean``, ``n``:
        Euclidean, mm; plus per-axis mean |e|), ``held_out_joint_rmse`` per joint
        (rad / mm), ``n_train`` / ``n_test``, ``config``, and ``files`` (model, results).
    """
    from .. import __version__, robots
    from ..data import random_split, read_table
    from ..report import error_stats, write_json_atomic
    from ..report.io import check_writable_dir

    t0 = time.perf_counter()
    rb = robots.get(robot) if isinstance(robot, (str, Path)) else robot
    out = Path(out)
    check_writable_dir(out)
    inputs = [str(c) for c in inputs]
    if len(inputs) not in (3, 12):
        raise DataError(f"inputs must name 3 position columns (x, y, z) or 12 pose columns {list(_POSE_NAMES)}, "
                        f"got {inputs}.")
    n = rb.n_joints
    jcols = [f"q{i + 1}" for i in range(n)] if joints is None else [str(c) for c in joints]
    if len(jcols) != n:
        raise DataError(f"joints must name {n} columns (one per joint of {getattr(rb, 'name', 'the robot')}), got {jcols}.")
    rev = np.asarray(rb.revolute, bool)
    lim = np.asarray(rb.limits, float)
    angle_cols = [c for c, r in zip(jcols, rev) if r]
    df = read_table(data_path, columns=columns, required=inputs + jcols, angle_columns=angle_cols,
                    angle_unit=angle_unit, unit_check=unit_check,
                    angle_limits={c: tuple(lim[i]) for i, c in enumerate(jcols) if rev[i]})
    X = df[inputs].to_numpy(float)
    q = df[jcols].to_numpy(float)
    tr, te = random_split(len(X), test_size=test_size, seed=seed)
    est = LearnedIK(hidden=tuple(hidden), init=init, seed=seed, epochs=epochs, lbfgs_iter=lbfgs_iter,
                    init_pop=init_pop, init_iter=init_iter, **learned_ik_kw).fit(X[tr], q[tr])
    e = est.landing_errors(X[te], rb)
    qh = est.predict(X[te])
    files = {"model": out / MODEL_FILE, "results": out / "results.json"}
    results = {
        "robocal_version": __version__, "data": str(data_path) if not hasattr(data_path, "columns") else "DataFrame",
        "seed": seed,
        "config": {"robot": str(getattr(rb, "name", robot)), "inputs": inputs, "joints": jcols, "angle_unit": angle_unit,
                   "columns": dict(columns or {}), "test_size": test_size, **est.get_params()},
        "n_samples": int(len(X)), "n_train": int(len(tr)), "n_test": int(len(te)),
        "held_out": {**error_stats(e), "mean_abs_mm": dict(zip("xyz", np.abs(e).mean(0).tolist()))},
        "held_out_definition": "Euclidean landing error (mm) of the held-out targets through the robot model: "
                               "FK of the predicted joints (clipped to the limits) minus the measured position. "
                               "On a real arm, command the joints and measure to get the true landing error.",
        "held_out_joint_rmse": dict(zip(jcols, np.sqrt(np.mean((qh - q[te]) ** 2, axis=0)).tolist())),
        "joint_units": {c: ("rad" if r else "mm") for c, r in zip(jcols, rev)},
        "init": est.init_info_ and {k: v for k, v in est.init_info_.items() if k != "history_best"},
        "training": {k: est.net_.history[k] for k in ("n_epochs", "best_epoch", "stop_reason")},
        "time_s": None, "files": {k: str(v) for k, v in files.items()},
    }
    est.save(files["model"])
    results["time_s"] = time.perf_counter() - t0
    write_json_atomic(files["results"], results)
    return results
