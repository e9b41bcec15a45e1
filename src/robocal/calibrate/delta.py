"""Delta robot calibration and actuation-angle compensation (seed 000 as a library).

* :class:`DeltaCalibrator` identifies the per-chain errors of
  :class:`~robocal.kinematics.delta.DeltaErrors` (R, r, La, Lb, actuation-angle
  offsets, base-joint misplacement, clearance) from commanded angles and
  measured platform positions, by Levenberg-Marquardt on the analytic
  :meth:`DeltaRobot.error_jacobian` (scipy ``least_squares``), after a rank
  test on the column-scaled Jacobian that fixes (and names) what the data
  cannot separate.
* Per-point angle corrections for a robot model: :func:`exact_angle_corrections`
  (batched Newton) and :func:`search_angle_corrections` (improved PSO, PSO-GA,
  ... through :func:`robocal.optim.minimize_many`, all points in one batch).
* :class:`DeltaCompensator` computes corrections from an identified model and
  trains a BP network (:class:`robocal.nn.MLP`, :func:`robocal.nn.train.train`)
  that predicts them over the workspace.
* :func:`run_delta_calibration` (a measurement table -> calibration.json +
  results.json) and :func:`simulate_delta_dataset` (a twin's CSV).

Angles are radians inside, lengths mm.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, ShapeError
from ..kinematics.delta import ERROR_PARAM_NAMES, DeltaErrors, DeltaRobot, DeltaWorkspace, default_delta
from ..validation import check_seed

__all__ = ["DeltaCalibrator", "DeltaCompensator", "correct_delta_commands", "angle_fitness", "exact_angle_corrections",
           "search_angle_corrections", "safe_corrections", "train_bp", "predict_bp", "bp_scaled_mse",
           "run_delta_calibration", "simulate_delta_dataset", "robot_from_dict", "FORMAT_VERSION"]

try:  # the declared-constraint error, where the errors module has it
    from ..errors import ParameterError as _ParamError
except ImportError:  # pragma: no cover
    _ParamError = DataError

FORMAT_VERSION = 1
_GROUPS = ("dR", "dr", "dLa", "dLb", "dtheta", "dphi", "dc")


def robot_from_dict(d: dict) -> DeltaRobot:
    """Inverse of :meth:`DeltaRobot.to_dict` (mm, degrees at the border)."""
    ws = d.get("workspace")
    return DeltaRobot(R=float(d["R_mm"]), r=float(d["r_mm"]), La=float(d["La_mm"]), Lb=float(d["Lb_mm"]),
                      phi=np.deg2rad(d["phi_deg"]), limits=np.deg2rad(d["limits_deg"]),
                      workspace=None if ws is None else DeltaWorkspace(ws["radius_mm"], ws["z_min_mm"], ws["z_max_mm"]),
                      name=d.get("name", "delta"))


def _check_xy(X, y=None, *, min_rows: int = 1):
    X = np.asarray(X, dtype=float) if not isinstance(X, np.ndarray) else X.astype(float, copy=False)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ShapeError(f"X must hold commanded actuation angles, shape (M, 3) in rad, got shape {X.shape}.")
    bad = np.flatnonzero(~np.isfinite(X).all(axis=1))
    if bad.size:
        raise DataError(f"X has non-finite values in rows {bad[:8].tolist()}; drop or fill them.")
    if np.abs(X).max(initial=0.0) > 2 * np.pi + 1e-9:
        raise DataError("X has angles above 2 pi: they look like degrees; convert with np.deg2rad.")
    if y is None:
        return X
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3:
        raise ShapeError(f"y must hold measured platform positions, shape (M, 3) in mm, got shape {y.shape}.")
    if y.shape[0] != X.shape[0]:
        raise ShapeError(f"X has {X.shape[0]} rows but y has {y.shape[0]}; pass one position per command.")
    bad = np.flatnonzero(~np.isfinite(y).all(axis=1))
    if bad.size:
        raise DataError(f"y has non-finite values in rows {bad[:8].tolist()}; drop or fill them.")
    if X.shape[0] < min_rows:
        raise DataError(f"{X.shape[0]} points are too few to identify the free parameters; measure at least "
                        f"{min_rows} poses.")
    return X, y


# ============================================================================ calibrator
class DeltaCalibrator:
    """Identify a Delta robot's per-chain errors from measured platform positions.

    Parameters
    ----------
    robot : DeltaRobot, optional
        Nominal robot (default: :func:`~robocal.kinematics.delta.default_delta`).
    params : sequence of str
        Error groups to estimate, from ``("dR", "dr", "dLa", "dLb", "dtheta",
        "dphi", "dc")`` (each one value per chain). The rank test fixes at zero
        those the data cannot separate (with the default all groups: r is not
        separable from R, nor clearance from Lb).
    method : str
        ``"lm"`` (scipy ``least_squares`` with the analytic Jacobian) or any
        registry name of :mod:`robocal.optim` (searching ``+- bound`` around 0).
    max_iter : int
        LM iterations (function evaluations ``max_iter * n``) or metaheuristic iterations.
    rank_tol : float
        Relative singular-value tolerance of the rank test.
    bound : float
        Search box half-width for metaheuristics (mm and rad alike scaled; 1.0 by default).
    seed : int
        Seed for metaheuristics.

    Attributes
    ----------
    errors_ : DeltaErrors
        Identified errors.
    free_ : list of str
        Names of the estimated parameters (``"dR_1"`` ...).
    fixed_ : list of str
        Parameters fixed by the rank test.
    rank_ : int
    cost_ : float
        Final RMSE of the training positions (mm).
    n_points_ : int
    """

    def __init__(self, robot: DeltaRobot | None = None, *, params: Sequence[str] = _GROUPS, method: str = "lm",
                 max_iter: int = 50, rank_tol: float = 1e-8, bound: float = 1.0, seed: int = 0):
        self.robot = robot
        self.params = params
        self.method = method
        self.max_iter = max_iter
        self.rank_tol = rank_tol
        self.bound = bound
        self.seed = seed

    # -- scikit-learn protocol --------------------------------------------------
    _param_names = ("robot", "params", "method", "max_iter", "rank_tol", "bound", "seed")

    def get_params(self, deep: bool = True) -> dict:
        return {k: getattr(self, k) for k in self._param_names}

    def set_params(self, **kw) -> "DeltaCalibrator":
        for k, v in kw.items():
            if k not in self._param_names:
                raise DataError(f"unknown parameter {k!r} for DeltaCalibrator; valid ones are {list(self._param_names)}.")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        return f"DeltaCalibrator(method={self.method!r}, params={tuple(self.params)!r})"

    @property
    def robot_(self) -> DeltaRobot:
        return self.robot if self.robot is not None else default_delta()

    def _check_fitted(self):
        if not hasattr(self, "errors_"):
            raise NotFittedError("this DeltaCalibrator is not fitted yet; call fit(X, y) first.")

    def _validate(self) -> None:
        from ..optim import names

        if self.robot is not None and not isinstance(self.robot, DeltaRobot):
            raise _ParamError(f"DeltaCalibrator robot must be a DeltaRobot or None, got {type(self.robot).__name__}.")
        if self.method != "lm" and self.method not in names():
            raise _ParamError(f"DeltaCalibrator method must be 'lm' or one of {', '.join(names())}, got {self.method!r}.")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise _ParamError(f"DeltaCalibrator max_iter must be an integer >= 1, got {self.max_iter!r}.")
        if not isinstance(self.rank_tol, (int, float)) or not 0 < float(self.rank_tol) < 1:
            raise _ParamError(f"DeltaCalibrator rank_tol must lie in (0, 1), got {self.rank_tol!r}.")
        if not isinstance(self.bound, (int, float)) or not float(self.bound) > 0:
            raise _ParamError(f"DeltaCalibrator bound must be > 0, got {self.bound!r}.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise _ParamError(f"DeltaCalibrator seed must be a non-negative integer, got {self.seed!r}.")
        if isinstance(self.params, str):
            raise _ParamError(f"DeltaCalibrator params must be a sequence of group names, got the string {self.params!r}.")

    # -- identifiability ----------------------------------------------------------
    def _candidate_index(self) -> np.ndarray:
        groups = list(self.params)
        unknown = [g for g in groups if g not in _GROUPS]
        if unknown or not groups:
            raise _ParamError(f"params must be a non-empty subset of {_GROUPS}, got {groups!r}.")
        return np.array([3 * _GROUPS.index(g) + i for g in _GROUPS if g in groups for i in range(3)])

    def identifiable(self, X) -> tuple[np.ndarray, list[str], int]:
        """Rank test on the column-scaled error Jacobian at the nominal robot.

        Columns are taken in ``ERROR_PARAM_NAMES`` order and kept when they
        raise the rank of those kept before (so the later of two
        indistinguishable parameters is the one fixed).

        Returns
        -------
        free : ndarray of int
            Indices into the 21-vector that are estimated.
        fixed : list of str
            Names of the requested parameters fixed at zero.
        rank : int
        """
        X = _check_xy(X)
        idx = self._candidate_index()
        J = self.robot_.error_jacobian(X).reshape(-1, 21)[:, idx]
        norms = np.linalg.norm(J, axis=0)
        Js = J / np.where(norms > 0, norms, 1.0)
        keep: list[int] = []
        rank = 0
        s_ref = None
        for j in range(Js.shape[1]):
            if norms[j] == 0:
                continue
            trial = Js[:, keep + [j]]
            s = np.linalg.svd(trial, compute_uv=False)
            s_ref = s[0] if s_ref is None else max(s_ref, s[0])
            r = int(np.sum(s > self.rank_tol * s_ref * max(trial.shape)))
            if r > rank:
                keep.append(j)
                rank = r
        free = idx[keep]
        fixed = [ERROR_PARAM_NAMES[i] for i in idx if i not in set(free.tolist())]
        return free, fixed, rank

    # -- fit / predict ------------------------------------------------------------
    def fit(self, X, y) -> "DeltaCalibrator":
        """Identify the errors.

        Parameters
        ----------
        X : array_like, shape (M, 3)
            Commanded actuation angles (rad).
        y : array_like, shape (M, 3)
            Measured platform-centre positions in the base frame (mm).

        Returns
        -------
        self
        """
        t0 = time.perf_counter()
        self._validate()
        idx = self._candidate_index()
        X, y = _check_xy(X, y, min_rows=max(2, int(np.ceil(idx.size / 3)) + 1))
        robot = self.robot_
        free, fixed, rank = self.identifiable(X)
        if fixed:
            warnings.warn(f"parameters {', '.join(fixed)} cannot be separated from the others by these measurements "
                          f"(rank {rank} of {idx.size}); they are fixed at 0.", IdentifiabilityWarning, stacklevel=2)

        def errors_of(v):
            e = np.zeros(21)
            e[free] = v
            return _errors_signed_dc(e)

        def resid(v):
            P, ok = robot.fk_reachable(X, errors_of(v))
            r = P - y
            r[~ok] = 1e6
            return r.ravel()

        def jac(v):
            return robot.error_jacobian(X, errors_of(v)).reshape(-1, 21)[:, free]

        v0 = np.zeros(free.size)
        if self.method == "lm":
            from scipy.optimize import least_squares

            sol = least_squares(resid, v0, jac=jac, method="lm", max_nfev=int(self.max_iter) * (free.size + 1),
                                xtol=1e-15, ftol=1e-15, gtol=1e-15)
            v = sol.x
            self.n_iter_ = int(sol.nfev)
        else:
            from ..optim import Problem, minimize

            def f(V):
                return np.array([float(np.sum(resid(vv) ** 2)) for vv in V])

            b = float(self.bound)
            res = minimize(Problem(f, [-b] * free.size, [b] * free.size), self.method, max_iter=int(self.max_iter),
                           seed=self.seed)
            v = res.x
            self.n_iter_ = int(res.n_iter)
        self.errors_ = errors_of(v)
        self.free_ = [ERROR_PARAM_NAMES[i] for i in free]
        self.fixed_ = fixed
        self.rank_ = int(rank)
        self.n_points_ = int(len(X))
        self.cost_ = float(np.sqrt(np.mean(np.sum((self.predict(X) - y) ** 2, axis=1))))
        self.time_s_ = time.perf_counter() - t0
        return self

    def predict(self, X) -> np.ndarray:
        """Platform positions (M, 3) mm of the identified robot for commanded angles X (M, 3) rad."""
        self._check_fitted()
        return self.robot_.fk(_check_xy(X), self.errors_)

    def predict_nominal(self, X) -> np.ndarray:
        """Positions (M, 3) mm of the nominal robot (no calibration)."""
        return self.robot_.fk(_check_xy(X))

    def score(self, X, y) -> float:
        """Negative RMSE of the 3-D position error (mm); higher is better."""
        X, y = _check_xy(X, y)
        return -float(np.sqrt(np.mean(np.sum((self.predict(X) - y) ** 2, axis=1))))

    def ik(self, P) -> np.ndarray:
        """Commands (M, 3) rad that bring the identified robot to positions P (M, 3) mm."""
        self._check_fitted()
        return self.robot_.ik(P, self.errors_)

    # -- persistence ----------------------------------------------------------------
    def to_dict(self) -> dict:
        self._check_fitted()
        e = self.errors_
        return {"format": "robocal.delta_calibration", "version": FORMAT_VERSION,
                "robot": self.robot_.to_dict(), "hyperparameters": {k: (list(v) if k == "params" else v)
                                                                    for k, v in self.get_params().items() if k != "robot"},
                "errors": e.to_dict(), "error_vector": e.vector().tolist(), "error_names": list(ERROR_PARAM_NAMES),
                "clearance_mm": e.clearance.tolist(), "free": self.free_, "fixed": self.fixed_, "rank": self.rank_,
                "n_points": self.n_points_, "train_rmse_mm": self.cost_}

    def save(self, path) -> Path:
        """Write the calibration as JSON (atomically); read back with :meth:`load`."""
        from ..report import write_text_atomic

        return write_text_atomic(path, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path) -> "DeltaCalibrator":
        """Read a calibration written by :meth:`save`."""
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ModelFileError(f"cannot read Delta calibration {path}: {exc}") from None
        if d.get("format") != "robocal.delta_calibration" or int(d.get("version", 0)) > FORMAT_VERSION:
            raise ModelFileError(f"{path} is not a robocal Delta calibration of version <= {FORMAT_VERSION}.")
        hp = d["hyperparameters"]
        c = cls(robot_from_dict(d["robot"]), **{k: (tuple(v) if k == "params" else v) for k, v in hp.items()})
        v = np.asarray(d["error_vector"], float)
        e = _errors_signed_dc(v)
        c.errors_ = e
        c.free_, c.fixed_, c.rank_ = list(d["free"]), list(d["fixed"]), int(d["rank"])
        c.n_points_, c.cost_ = int(d["n_points"]), float(d["train_rmse_mm"])
        return c


def _errors_signed_dc(e: np.ndarray) -> DeltaErrors:
    """DeltaErrors from a 21-vector whose clearance part may be negative: fold negative dc into dLb."""
    e = np.array(e, dtype=float)
    neg = e[18:] < 0
    e[9:12] += np.where(neg, e[18:], 0.0)
    e[18:] = np.where(neg, 0.0, e[18:])
    return DeltaErrors.from_vector(e)


# ============================================================================ per-point corrections
def angle_fitness(robot: DeltaRobot, errors: DeltaErrors | None, theta_ideal, targets) -> Callable:
    """Batched seed-000 fitness: position error after correcting the angles.

    Parameters
    ----------
    robot : DeltaRobot
    errors : DeltaErrors or None
        The model whose FK is used (true errors in a simulation, identified ones on a real robot).
    theta_ideal : ndarray, shape (K, 3)
        Uncorrected commands (rad), e.g. nominal IK of the targets.
    targets : ndarray, shape (K, 3)
        Target positions (mm).

    Returns
    -------
    callable
        ``f(X)`` with corrections X (K, N, 3) rad -> (K, N) errors mm; +inf where
        the command leaves the joint limits or cannot be assembled.
    """
    theta_ideal = np.asarray(theta_ideal, float)
    targets = np.asarray(targets, float)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]

    def f(X):
        K, N, _ = X.shape
        cmd = (theta_ideal[:, None, :] + X).reshape(K * N, 3)
        P, ok = robot.fk_reachable(cmd, errors)
        ok &= np.all((cmd >= lo) & (cmd <= hi), axis=1)
        e = np.linalg.norm(P.reshape(K, N, 3) - targets[:, None, :], axis=2)
        return np.where(ok.reshape(K, N), e, np.inf)

    return f


def exact_angle_corrections(robot: DeltaRobot, errors: DeltaErrors | None, theta_ideal, targets, *,
                            max_iter: int = 20, tol_mm: float = 1e-10) -> dict:
    """Exact angle-only compensation: batched Newton on ``FK(theta_ideal + x) = target``.

    Returns
    -------
    dict
        ``x`` (K, 3) corrections rad, ``residual_mm`` (K,), ``converged`` (K,),
        ``within_limits`` (K,), ``n_iter``.
    """
    theta_ideal = np.asarray(theta_ideal, float)
    targets = np.asarray(targets, float)
    x = np.zeros_like(theta_ideal)
    it = 0
    for it in range(1, max_iter + 1):
        cmd = theta_ideal + x
        P, ok = robot.fk_reachable(cmd, errors)
        r = P - targets
        res = np.where(ok, np.linalg.norm(r, axis=1), np.inf)
        active = ok & (res > tol_mm)
        if not active.any():
            break
        J = robot.jacobian(cmd[active], errors)
        x[active] -= np.linalg.solve(J, r[active][..., None])[..., 0]
    P, ok = robot.fk_reachable(theta_ideal + x, errors)
    res = np.where(ok, np.linalg.norm(P - targets, axis=1), np.inf)
    cmd = theta_ideal + x
    within = np.all((cmd >= robot.limits[:, 0]) & (cmd <= robot.limits[:, 1]), axis=1)
    return {"x": x, "residual_mm": res, "converged": ok & (res <= 1e-6), "within_limits": within, "n_iter": it}


def safe_corrections(x, f) -> tuple[np.ndarray, np.ndarray]:
    """Zero the corrections whose loss is not finite; ``(x (K, 3), status (K,) str)``."""
    ok = np.isfinite(np.asarray(f, float))
    status = np.where(ok, "ok", "no valid correction (left uncompensated)")
    return np.where(ok[:, None], x, 0.0), status


def search_angle_corrections(robot: DeltaRobot, errors: DeltaErrors | None, theta_ideal, targets, *,
                             method: str = "psoga", bound_deg: float = 0.5, pop_size: int = 30, max_iter: int = 100,
                             seed=0, **params) -> dict:
    """Per-point angle corrections by a metaheuristic, all points in one :func:`~robocal.optim.minimize_many` run.

    Returns
    -------
    dict
        ``x`` (K, 3) corrections rad (zero where none was valid), ``f`` (K,)
        model error after correction mm, ``status`` (K,), ``result``
        (:class:`~robocal.optim.MultiResult`, one History per point), ``time_s``.
    """
    from ..optim import minimize_many

    theta_ideal = np.asarray(theta_ideal, float)
    b = np.deg2rad(float(bound_deg))
    fit = angle_fitness(robot, errors, theta_ideal, targets)
    r = minimize_many(fit, [-b] * 3, [b] * 3, method, n_problems=len(theta_ideal), pop_size=pop_size,
                      max_iter=max_iter, seed=seed, **params)
    x, status = safe_corrections(r.x, r.fun)
    return {"x": x, "f": r.fun, "status": status, "result": r, "time_s": r.time_s,
            "n_evals": int(r.results[0].n_evals) if len(r) else 0}


# ============================================================================ BP network
def train_bp(X, Y, *, hidden: int = 10, mse_goal: float = 0.0025, max_epochs: int = 2000, seed: int = 0):
    """Seed 000's 3-h-3 BP network: tanh hidden layer, [-1, 1] min-max scaling, full-batch L-BFGS to an MSE goal.

    Uses :class:`robocal.nn.MLP` and :func:`robocal.nn.train.train`
    (``scaling="minmax"``, ``loss_goal=mse_goal``, L-BFGS only, float64).

    Returns
    -------
    TrainedNet
        ``history["lbfgs_loss"]`` is the MSE curve (scaled outputs), ``history["stop_reason"]``
        is ``"goal"`` when the goal was reached.
    """
    from ..nn import MLP
    from ..nn.train import TrainConfig, train

    X, Y = np.asarray(X, float), np.asarray(Y, float)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
        raise DataError(f"train_bp needs X (n, d) and Y (n, k) with the same n >= 2, got {X.shape} and {Y.shape}.")
    model = MLP(X.shape[1], Y.shape[1], hidden=(int(hidden),), activation="tanh", init="xavier", seed=int(seed))
    cfg = TrainConfig(epochs=0, lbfgs_iter=int(max_epochs), batch_size=None, val_fraction=0.0, patience=None,
                      scaling="minmax", loss_goal=float(mse_goal), dtype="float64")
    return train(model, X, Y, cfg, seed=int(seed))


def predict_bp(net, X) -> np.ndarray:
    """Predict with a network from :func:`train_bp`; X (n, 3) -> (n, 3) in Y's unit."""
    return net.predict(np.asarray(X, float))


def bp_scaled_mse(net, X, Y) -> float:
    """MSE on [-1, 1]-scaled outputs (the unit of the MSE goal)."""
    Y = np.asarray(Y, float)
    return float(np.mean(((predict_bp(net, X) - Y) / net.y_scaler.scale) ** 2))


# ============================================================================ compensator
class DeltaCompensator:
    """Actuation-angle compensation of a Delta robot from an identified model.

    Parameters
    ----------
    calibrator : DeltaCalibrator
        A fitted calibrator (its robot and ``errors_`` are the model).
    method : str
        How the training corrections are computed: ``"newton"`` (exact) or a
        swarm method (``"ipso"``, ``"psoga"``, ``"pso"``, ...) via
        :func:`search_angle_corrections`.
    bound_deg, pop_size, max_iter : search box (deg), swarm size and iterations
    hidden, mse_goal, max_epochs : the BP network (3-hidden-3)
    seed : int

    Attributes
    ----------
    net_ : TrainedNet
        The BP network: targets (mm) -> corrections (deg).
    """

    def __init__(self, calibrator: DeltaCalibrator | None = None, *, method: str = "newton", bound_deg: float = 0.5,
                 pop_size: int = 30, max_iter: int = 100, hidden: int = 10, mse_goal: float = 1e-4,
                 max_epochs: int = 2000, seed: int = 0):
        self.calibrator = calibrator
        self.method = method
        self.bound_deg = bound_deg
        self.pop_size = pop_size
        self.max_iter = max_iter
        self.hidden = hidden
        self.mse_goal = mse_goal
        self.max_epochs = max_epochs
        self.seed = seed

    _param_names = ("calibrator", "method", "bound_deg", "pop_size", "max_iter", "hidden", "mse_goal",
                    "max_epochs", "seed")

    def get_params(self, deep: bool = True) -> dict:
        return {k: getattr(self, k) for k in self._param_names}

    def set_params(self, **kw) -> "DeltaCompensator":
        for k, v in kw.items():
            if k not in self._param_names:
                raise DataError(f"unknown parameter {k!r} for DeltaCompensator; valid ones are {list(self._param_names)}.")
            setattr(self, k, v)
        return self

    def _model(self):
        c = self.calibrator
        if c is None or not hasattr(c, "errors_"):
            raise NotFittedError("DeltaCompensator needs a fitted DeltaCalibrator; pass calibrator=DeltaCalibrator().fit(X, y).")
        return c.robot_, c.errors_

    def corrections(self, targets, method: str | None = None) -> dict:
        """Per-point corrections (rad) that bring the identified model to ``targets`` (K, 3) mm.

        The uncorrected command is the nominal IK of each target. Returns the
        dict of :func:`exact_angle_corrections` or :func:`search_angle_corrections`
        plus ``theta_nominal``.
        """
        robot, errors = self._model()
        self._validate()
        targets = np.asarray(targets, float)
        if targets.ndim != 2 or targets.shape[1] != 3 or not np.isfinite(targets).all():
            raise ShapeError(f"targets must be finite positions of shape (K, 3) mm, got shape {targets.shape}.")
        theta = robot.ik(targets)
        m = self.method if method is None else method
        if m == "newton":
            out = exact_angle_corrections(robot, errors, theta, targets)
        else:
            out = search_angle_corrections(robot, errors, theta, targets, method=m, bound_deg=self.bound_deg,
                                           pop_size=self.pop_size, max_iter=self.max_iter, seed=self.seed)
        out["theta_nominal"] = theta
        return out

    def _validate(self) -> None:
        from ..optim import MULTI_METHODS

        if self.method != "newton" and self.method not in MULTI_METHODS:
            raise _ParamError(f"DeltaCompensator method must be 'newton' or one of {', '.join(MULTI_METHODS)}, "
                              f"got {self.method!r}.")
        for k in ("pop_size", "max_iter", "hidden", "max_epochs"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise _ParamError(f"DeltaCompensator {k} must be an integer >= 1, got {v!r}.")
        if not float(self.bound_deg) > 0 or not float(self.mse_goal) >= 0:
            raise _ParamError(f"DeltaCompensator needs bound_deg > 0 and mse_goal >= 0, got {self.bound_deg}, {self.mse_goal}.")

    def fit(self, targets, y=None) -> "DeltaCompensator":
        """Compute corrections for ``targets`` (K, 3) mm with ``method`` and train the BP network on them.

        ``y`` is ignored (scikit-learn signature): the corrections come from the identified model.
        """
        t0 = time.perf_counter()
        self._validate()
        targets = np.asarray(targets, float)
        out = self.corrections(targets)
        self.train_targets_ = targets
        self.train_corrections_ = out["x"]
        self.net_ = train_bp(targets, np.rad2deg(out["x"]), hidden=self.hidden, mse_goal=self.mse_goal,
                             max_epochs=self.max_epochs, seed=self.seed)
        self.time_s_ = time.perf_counter() - t0
        return self

    def predict(self, targets) -> np.ndarray:
        """Predicted corrections (K, 3) rad for targets (K, 3) mm."""
        if not hasattr(self, "net_"):
            raise NotFittedError("this DeltaCompensator is not fitted yet; call fit(targets) first.")
        return np.deg2rad(predict_bp(self.net_, targets))

    def command(self, targets) -> np.ndarray:
        """Corrected commands (K, 3) rad: nominal IK plus the predicted correction."""
        robot, _ = self._model()
        return robot.ik(np.asarray(targets, float)) + self.predict(targets)


# ============================================================================ file workflow
def simulate_delta_dataset(n: int = 200, out_dir="results/delta_twin", seed: int = 0, noise_mm: float = 0.01, *,
                           robot: DeltaRobot | None = None, length_range=(0.0, 0.1), angle_range_deg=(0.0, 0.1),
                           clearance_range=(0.0, 0.1), phi_range_deg=(0.0, 0.0)) -> dict:
    """Write a Delta twin's measurement CSV (``a1, a2, a3`` deg, ``x, y, z`` mm) and its truth.

    Returns
    -------
    dict
        ``data`` (the CSV path), ``truth`` (JSON path with the true errors), ``errors`` (DeltaErrors).
    """
    import pandas as pd

    from ..report import write_json_atomic, write_text_atomic

    if int(n) < 1:
        raise DataError(f"n must be >= 1, got {n}.")
    rng = check_seed(seed)
    robot = robot or default_delta()
    errors = DeltaErrors.random(rng, length_range=length_range, angle_range_deg=angle_range_deg,
                                clearance_range=clearance_range, phi_range_deg=phi_range_deg)
    targets = robot.workspace.sample(int(n), seed=rng)
    theta = robot.ik(targets)
    P = robot.fk(theta, errors) + rng.normal(0.0, float(noise_mm), (int(n), 3))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame({"a1": np.rad2deg(theta[:, 0]), "a2": np.rad2deg(theta[:, 1]), "a3": np.rad2deg(theta[:, 2]),
                       "x": P[:, 0], "y": P[:, 1], "z": P[:, 2]})
    data = write_text_atomic(out / "delta_measurements.csv", df.to_csv(index=False, float_format="%.9g"))
    truth = write_json_atomic(out / "truth.json", {"robot": robot.to_dict(), "errors": errors.to_dict(),
                                                    "error_vector": errors.vector().tolist(), "noise_mm": float(noise_mm),
                                                    "seed": seed, "n": int(n), "angle_unit": "deg"})
    return {"data": data, "truth": truth, "errors": errors}


def _stats(e: np.ndarray) -> dict:
    from ..report.metrics import error_stats

    s = error_stats(e)
    return {k: float(s[k]) for k in ("rmse", "std", "max", "mean")}


def run_delta_calibration(data_path, *, out="results/delta_calibrate", columns=None, angle_unit: str = "deg",
                          split: str = "random", seed: int = 0, robot: DeltaRobot | None = None,
                          test_size: float = 0.2, **calibrator_kw) -> dict:
    """Calibrate a Delta robot from a measurement table and write the results.

    The table holds ``a1, a2, a3`` (commanded actuation angles in ``angle_unit``)
    and ``x, y, z`` (measured platform positions, mm); ``columns`` maps these
    names to the file's. Held-out figures come from a calibration fitted
    without the test rows (random 80/20, or ``split="none"``: in-sample); the
    saved calibration is fitted on all rows.

    Writes ``calibration.json`` (:meth:`DeltaCalibrator.load`), ``results.json``
    and ``point_errors.png`` to ``out``.

    Returns
    -------
    dict
        ``results.json`` content with ``table`` (before/after rows: rmse, std, max, mean, mm) and ``files``.
    """
    from ..data import read_table
    from ..data.splits import random_split
    from ..report import write_json_atomic
    from ..report.figures import plot_point_errors
    from ..report.io import check_writable_dir
    from .. import __version__

    if split not in ("random", "none"):
        raise DataError(f"split must be 'random' or 'none' for Delta calibration, got {split!r}.")
    out = Path(out)
    check_writable_dir(out)
    cols = ["a1", "a2", "a3", "x", "y", "z"]
    df = read_table(data_path, columns=columns, required=cols, angle_columns=["a1", "a2", "a3"], angle_unit=angle_unit)
    q = df[["a1", "a2", "a3"]].to_numpy(float)
    y = df[["x", "y", "z"]].to_numpy(float)
    t0 = time.perf_counter()
    kw = dict(calibrator_kw, seed=seed)
    if split == "random":
        tr, te = random_split(len(q), test_size=test_size, seed=seed)
    else:
        tr = te = np.arange(len(q))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentifiabilityWarning)
        held = DeltaCalibrator(robot, **kw).fit(q[tr], y[tr])
        final = DeltaCalibrator(robot, **kw).fit(q, y)
    notes = sorted({str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)})
    e_before = held.predict_nominal(q[te]) - y[te]
    e_after = held.predict(q[te]) - y[te]
    table = [{"stage": "nominal", **_stats(e_before)},
             {"stage": f"calibrated ({final.method})", **_stats(e_after)}]
    files = {"calibration": out / "calibration.json", "results": out / "results.json", "figure": out / "point_errors.png"}
    final.save(files["calibration"])
    plot_point_errors({"nominal": np.linalg.norm(e_before, axis=1), "calibrated": np.linalg.norm(e_after, axis=1)},
                      files["figure"], title=f"Delta calibration, held-out points ({split})")
    results = {"robocal_version": __version__, "kind": "delta_calibration", "data": str(data_path),
               "split": {"random": f"random {1 - test_size:.0%}/{test_size:.0%} (held out)",
                         "none": "none: in-sample (optimistic)"}[split],
               "n_points": int(len(q)), "n_train": int(len(tr)), "n_test": int(len(te)), "seed": seed,
               "config": {"columns": columns, "angle_unit": angle_unit, "split": split, "test_size": test_size,
                          **{k: (list(v) if isinstance(v, tuple) else v) for k, v in final.get_params().items() if k != "robot"}},
               "table": table, "nominal": table[0], "calibrated": table[1],
               "errors": final.errors_.to_dict(), "free": final.free_, "fixed": final.fixed_, "warnings": notes,
               "time_s": time.perf_counter() - t0, "files": {k: str(v) for k, v in files.items()}}
    write_json_atomic(files["results"], results)
    results["files"] = files
    return results


def correct_delta_commands(calibration, targets, *, out="results/delta_corrected.csv", method: str = "newton",
                           columns=None, seed: int = 0, **compensator_kw) -> dict:
    """Corrected actuation commands for target platform positions, from a saved Delta calibration.

    Parameters
    ----------
    calibration : str or Path
        ``calibration.json`` written by :func:`run_delta_calibration` (or its folder).
    targets : str or Path
        Table with target positions ``x, y, z`` (mm; ``columns`` maps names).
    out : str or Path
        CSV to write: the targets, the nominal commands ``a1_nominal..a3_nominal`` and the
        corrected commands ``a1, a2, a3`` (deg), and the identified model's landing error after
        correction ``predicted_error_mm``.
    method : str
        ``"newton"`` (exact) or a swarm method of :data:`robocal.optim.MULTI_METHODS` (e.g. ``"ipso"``,
        ``"psoga"``), per point (:meth:`DeltaCompensator.corrections`).

    Returns
    -------
    dict
        ``{"n", "max_predicted_error_mm", "mean_predicted_error_mm", "method", "files"}``.
    """
    import pandas as pd

    from ..data import read_table
    from ..report import check_writable_file, write_text_atomic

    check_writable_file(out)
    p = Path(calibration)
    cal = DeltaCalibrator.load(p / "calibration.json" if p.is_dir() else p)
    df = read_table(targets, columns=columns, required=["x", "y", "z"], angle_columns=(), unit_check=False)
    P = df[["x", "y", "z"]].to_numpy(dtype=float)
    comp = DeltaCompensator(cal, method=method, seed=seed, **compensator_kw)
    res = comp.corrections(P)
    theta0 = res["theta_nominal"]
    cmd = theta0 + res["x"]
    err = res.get("residual_mm", res.get("f"))
    err = np.asarray(err, float).reshape(-1)
    table = pd.DataFrame({"x": P[:, 0], "y": P[:, 1], "z": P[:, 2],
                          **{f"a{i + 1}_nominal": np.rad2deg(theta0[:, i]) for i in range(3)},
                          **{f"a{i + 1}": np.rad2deg(cmd[:, i]) for i in range(3)}, "predicted_error_mm": err})
    write_text_atomic(Path(out), table.to_csv(index=False, float_format="%.12g"))
    return {"n": int(len(P)), "max_predicted_error_mm": float(err.max()), "mean_predicted_error_mm": float(err.mean()),
            "method": method, "files": {"commands": str(out)}}
