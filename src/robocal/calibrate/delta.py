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
* The file workflow over these estimators (:func:`run_delta_calibration`,
  :func:`correct_delta_commands`, :func:`register_delta_calibration`,
  :func:`simulate_delta_dataset`) is in :mod:`robocal.calibrate.delta_runner`
  (it reads and writes files and shares helpers with
  :mod:`robocal.calibrate.runner`; this module imports neither).

Both estimators follow the scikit-learn contract of robocal (declared
``_param_constraints`` checked by :func:`robocal.validation.validate_params`,
``NotFittedError`` before ``fit``, ``score`` the negative RMSE in mm) and save
completely: the calibrator as JSON (:meth:`DeltaCalibrator.save`), the
compensator as one torch archive holding its network, hyperparameters and
calibrator (:meth:`DeltaCompensator.save`), both written atomically.

Angles are radians inside, lengths mm.
"""

from __future__ import annotations

import copy
import json
import time
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from ..errors import DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, ParameterError, ShapeError
from ..kinematics.delta import ERROR_PARAM_NAMES, DeltaErrors, DeltaRobot, DeltaWorkspace, default_delta
from ..validation import Interval, Options, Satisfies, decode_param, encode_param, validate_params
from .problem import DeltaProblem

__all__ = ["DeltaCalibrator", "DeltaCompensator", "angle_fitness", "exact_angle_corrections",
           "search_angle_corrections", "safe_corrections", "train_bp", "predict_bp", "bp_scaled_mse",
           "robot_from_dict", "FORMAT_VERSION", "COMPENSATOR_FORMAT", "COMPENSATOR_FORMAT_VERSION"]


#: version of the calibration JSON (1: hyperparameters without the robot; 2: every hyperparameter, exact)
FORMAT_VERSION = 2
#: the DeltaCompensator model file (torch archive, ``weights_only``)
COMPENSATOR_FORMAT = "robocal.DeltaCompensator"
COMPENSATOR_FORMAT_VERSION = 1
_GROUPS = ("dR", "dr", "dLa", "dLb", "dtheta", "dphi", "dc")


def _robot_to_json(robot: DeltaRobot | None):
    """The ``robot`` hyperparameter as JSON that :func:`_robot_from_json` restores bit for bit (rad, mm)."""
    from ..kinematics.robot_io import delta_to_dict

    return delta_to_dict(robot)


def _robot_from_json(d) -> DeltaRobot | None:
    from ..kinematics.robot_io import delta_from_dict

    return delta_from_dict(d)


def _is_groups(v) -> bool:
    return (not isinstance(v, str) and isinstance(v, (tuple, list)) and len(v) > 0
            and all(isinstance(g, str) and g in _GROUPS for g in v))


def _calibrator_methods() -> list[str]:
    """'lm' (scipy's MINPACK on the analytic Jacobian) and every population method of the registry."""
    from .. import optim

    return ["lm", *(n for n in optim.names() if not getattr(optim.get(n), "least_squares", False))]


def _compensator_methods() -> list[str]:
    from ..optim import MULTI_METHODS

    return ["newton", *MULTI_METHODS]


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
class DeltaCalibrator(RegressorMixin, BaseEstimator):
    """Identify a Delta robot's per-chain errors from measured platform positions.

    A scikit-learn regressor from commanded actuation angles (M, 3) rad to
    platform positions (M, 3) mm: hyperparameters are stored as given,
    :meth:`fit` validates them against ``_param_constraints``
    (:func:`robocal.validation.validate_params`; a bad value is a
    :class:`~robocal.errors.ParameterError`, an unknown name an
    :class:`~robocal.errors.UnknownNameError`), :meth:`predict` before
    :meth:`fit` raises :class:`~robocal.errors.NotFittedError`, and
    :meth:`score` is the negative RMSE in mm (not R^2), as for every robocal
    estimator.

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
        population method of the :mod:`robocal.optim` registry (searching ``+- bound`` around 0).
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
    n_features_in_ : int
        3 (the actuation angles).
    n_iter_ : int
    time_s_ : float
    covariance_ : ndarray, shape (p, p)
        Linearised covariance of the estimated parameters ``free_`` at the
        solution, ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (3 M - p)``
        (:func:`robocal.calibrate.uncertainty.parameter_covariance`); mm and rad.
        The parameters fixed by the rank test are not in it.
    std_errors_ : dict
        ``free_`` name -> standard error (mm, or rad for ``dtheta``, ``dphi``).
    intervals_ : dict
        ``free_`` name -> (low, high) 95 % interval of the identified error (Student t, mm / rad).
    uncertainty_ : ParameterCovariance
        The covariance with its residual variance and degrees of freedom.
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

    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = {
        "robot": [None, DeltaRobot],
        "params": [Satisfies(_is_groups, f"a non-empty tuple or list of error groups from {_GROUPS}")],
        "method": [Options(_calibrator_methods)],
        "max_iter": [Interval(int, 1, None)],
        "rank_tol": [Interval(float, 0, 1, closed="neither")],
        "bound": [Interval(float, 0, None, closed="neither")],
        "seed": [Interval(int, 0, None)],
    }

    def __repr__(self) -> str:
        return f"DeltaCalibrator(method={self.method!r}, params={tuple(self.params)!r})"

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        tags.regressor_tags.poor_score = True  # score is the negative RMSE in mm, not R^2
        return tags

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "errors_")

    @property
    def robot_(self) -> DeltaRobot:
        """The nominal robot: ``robot``, or :func:`~robocal.kinematics.delta.default_delta` when None."""
        return self.robot if self.robot is not None else default_delta()

    def _check_fitted(self):
        if not hasattr(self, "errors_"):
            raise NotFittedError("this DeltaCalibrator is not fitted yet; call fit(X, y) first (or "
                                 "DeltaCalibrator.load(path) a saved one).")

    # -- the problem ----------------------------------------------------------------
    def problem(self) -> DeltaProblem:
        """The identification problem these hyperparameters pose (:class:`~robocal.calibrate.problem.DeltaProblem`)."""
        return DeltaProblem(self.robot_, self.params, rank_tol=self.rank_tol)

    def identifiable(self, X) -> tuple[np.ndarray, list[str], int]:
        """Rank test on the column-scaled error Jacobian at the nominal robot.

        Columns are taken in ``ERROR_PARAM_NAMES`` order and kept when they
        raise the rank of those kept before (so the later of two
        indistinguishable parameters is the one fixed;
        :meth:`DeltaProblem.identifiability`).

        Returns
        -------
        free : ndarray of int
            Indices into the 21-vector that are estimated.
        fixed : list of str
            Names of the requested parameters fixed at zero.
        rank : int
        """
        X = _check_xy(X)
        prob = self.problem()
        dec = prob.identifiability_at(np.zeros(21), X)
        return np.asarray(dec.kept, int), [ERROR_PARAM_NAMES[i] for i in dec.fixed], len(dec.kept)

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
        validate_params(self)
        prob = self.problem()
        X, y = _check_xy(X, y, min_rows=max(2, int(np.ceil(len(prob.candidates) / 3)) + 1))
        free, fixed, rank = self.identifiable(X)
        if fixed:
            warnings.warn(f"parameters {', '.join(fixed)} cannot be separated from the others by these measurements "
                          f"(rank {rank} of {len(prob.candidates)}); they are fixed at 0.", IdentifiabilityWarning,
                          stacklevel=2)

        def theta(v):
            e = np.zeros(21)
            e[free] = v
            return e

        def resid(v):
            return prob.residuals(theta(v), X, y)

        def jac(v):
            return prob.jacobian(theta(v), X)[:, free]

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
        self.problem_ = prob
        self.errors_ = prob.errors(theta(v))
        self.free_ = [ERROR_PARAM_NAMES[i] for i in free]
        self.fixed_ = fixed
        self.rank_ = int(rank)
        self.n_points_ = int(len(X))
        self.n_features_in_ = 3
        self.cost_ = float(np.sqrt(np.mean(np.sum((self.predict(X) - y) ** 2, axis=1))))
        # at the solution, for LM and population methods alike (the residual vector the fit minimised)
        self.set_uncertainty(prob.covariance(theta(v), free, X, y))
        self.time_s_ = time.perf_counter() - t0
        return self

    # -- uncertainty ----------------------------------------------------------------
    def set_uncertainty(self, cov) -> None:
        """Set ``uncertainty_``, ``covariance_``, ``std_errors_`` and ``intervals_`` (None: none known)."""
        from .uncertainty import set_estimator_uncertainty

        vec = self.errors_.vector()
        vals = [] if cov is None else [vec[ERROR_PARAM_NAMES.index(nm)] if nm in ERROR_PARAM_NAMES else 0.0
                                       for nm in cov.names]
        # the frame perturbations (after register) have std errors but no value of their own to bracket
        set_estimator_uncertainty(self, cov, vals, keep=set(ERROR_PARAM_NAMES))

    def _prediction_jacobian(self, X):
        """Jacobian (M, 3, p) of :meth:`predict` with respect to the covariance's parameters.

        After :meth:`register` these include the frame's small perturbation ``frame_x, frame_y,
        frame_z`` (mm) and ``frame_rx, frame_ry, frame_rz`` (rad, about the measurement frame's
        axes): ``P' = P + w x P + t``.
        """
        cov = getattr(self, "uncertainty_", None)
        if cov is None:
            raise DataError("this Delta calibration has no parameter covariance (a file written by an older "
                            "robocal); fit it again with this robocal to get predicted uncertainties.")
        err_names = [nm for nm in cov.names if not nm.startswith("frame_")]
        J = self.problem().prediction_jacobian(self.errors_.vector(), X, err_names)
        F = self._frame()
        if F is not None:
            J = np.einsum("ij,mjp->mip", F[:3, :3], J)
        if len(err_names) < len(cov.names):
            J = np.concatenate([J, _frame_jacobian(self._to_measurement_frame(self.robot_.fk(X, self.errors_)))],
                               axis=2)
        return J, cov

    def _registered_covariance(self, new, X):
        """Covariance after :meth:`register`: the errors' covariance, and the new frame's from the
        registration's least squares with the errors' uncertainty propagated
        (:func:`robocal.calibrate.uncertainty.registration_covariance`)."""
        from .uncertainty import ParameterCovariance, registration_covariance

        cov = getattr(self, "uncertainty_", None)
        if cov is None:
            return None
        err_names = [nm for nm in cov.names if not nm.startswith("frame_")]
        ki = [cov.names.index(nm) for nm in err_names]
        R = new._frame()[:3, :3]
        Jg = np.einsum("ij,mjp->mip", R, self.robot_.error_jacobian(X, self.errors_)[:, :, [
            ERROR_PARAM_NAMES.index(nm) for nm in err_names]]).reshape(-1, len(err_names))
        Jr = _frame_jacobian(new.predict(X)).reshape(-1, 6)
        C = registration_covariance(Jr, Jg, cov.covariance[np.ix_(ki, ki)], cov.residual_variance)
        return ParameterCovariance(err_names + list(_FRAME_NAMES), C, np.sqrt(np.clip(np.diag(C), 0.0, None)),
                                   cov.residual_variance, cov.dof, cov.n_equations, cov.rank, cov.condition_number)

    def predict_covariance(self, X) -> np.ndarray:
        """Covariance (M, 3, 3) mm^2 of the predicted positions, ``J Cov J^T`` (linearised at the solution).

        It is the uncertainty of the identified model's prediction (true minus
        predicted position), not of a new noisy measurement.
        """
        from .uncertainty import propagate_covariance

        self._check_fitted()
        X = _check_xy(X)
        J, cov = self._prediction_jacobian(X)
        return propagate_covariance(J, cov.covariance)

    def predict_uncertainty(self, X, *, level: float = 0.95) -> dict:
        """Predicted positions with standard deviations and confidence intervals.

        Returns
        -------
        dict
            ``prediction``, ``std``, ``lower``, ``upper`` (M, 3) mm (Student t per
            component), ``covariance`` (M, 3, 3), ``quantile``, ``ellipsoid_quantile``
            (squared Mahalanobis threshold of the 3-D region) and ``radius`` (M,): a
            conservative bound on the length of the position error at ``level``, mm.
        """
        from .uncertainty import ellipsoid_quantile, t_quantile

        C = self.predict_covariance(X)
        pred = self.predict(X)
        std = np.sqrt(np.clip(np.diagonal(C, axis1=1, axis2=2), 0.0, None))
        dof = self.uncertainty_.dof
        t, c = t_quantile(level, dof), ellipsoid_quantile(3, level, dof)
        lam = np.linalg.eigvalsh(C)[:, -1]
        return {"prediction": pred, "std": std, "lower": pred - t * std, "upper": pred + t * std, "covariance": C,
                "quantile": t, "ellipsoid_quantile": c, "level": float(level),
                "radius": np.sqrt(c * np.clip(lam, 0.0, None))}

    def _frame(self):
        """Instrument <- robot-base transform (4, 4), or None for the robot base frame itself."""
        return getattr(self, "frame_", None)

    def to_robot_frame(self, P) -> np.ndarray:
        """Positions (M, 3) mm of the measurement frame (after :meth:`register`) in the robot base frame."""
        P = np.asarray(P, float)
        F = self._frame()
        return P if F is None else (P - F[:3, 3]) @ F[:3, :3]

    def _to_measurement_frame(self, P) -> np.ndarray:
        F = self._frame()
        return P if F is None else P @ F[:3, :3].T + F[:3, 3]

    def predict(self, X, return_std: bool = False):
        """Platform positions (M, 3) mm of the identified robot for commanded angles X (M, 3) rad, in the
        measurement frame (the robot base frame unless :meth:`register` moved it).

        With ``return_std=True``: ``(positions, std)``, std (M, 3) mm the standard deviation
        of each coordinate propagated from ``covariance_`` through the error Jacobian (for
        every method: the covariance at the solution; :meth:`predict_uncertainty` gives intervals).
        """
        self._check_fitted()
        X = _check_xy(X)
        P = self._to_measurement_frame(self.robot_.fk(X, self.errors_))
        if not return_std:
            return P
        J, cov = self._prediction_jacobian(X)
        var = np.einsum("mip,pq,miq->mi", J, cov.covariance, J)
        return P, np.sqrt(np.clip(var, 0.0, None))

    def predict_nominal(self, X) -> np.ndarray:
        """Positions (M, 3) mm of the nominal robot (no calibration), in the measurement frame."""
        return self._to_measurement_frame(self.robot_.fk(_check_xy(X)))

    def register(self, X, y) -> "DeltaCalibrator":
        """Re-register this calibration to a new measurement session from a few points.

        The identified errors stay; only the instrument frame (instrument <- robot base, 6
        parameters) is re-identified: the rigid least-squares fit (Kabsch) of the identified
        robot's positions at ``X`` onto the measured ``y``. The original is not changed.

        Parameters
        ----------
        X : array_like, shape (M, 3)
            Commanded actuation angles, rad.
        y : array_like, shape (M, 3)
            Measured platform positions in the new instrument frame, mm.

        Returns
        -------
        DeltaCalibrator
            A new fitted calibrator whose :meth:`predict` works in the new frame (and whose
            :meth:`ik` and a :class:`DeltaCompensator` built on it take targets in it), with
            ``frame_`` (4, 4) and ``registration_`` (points, RMSE on them, pose of the frame).

        Raises
        ------
        DataError
            Fewer than 3 points, or points that cannot fix a frame (collinear or coincident).
        """
        import copy

        from scipy.spatial.transform import Rotation

        from ..kinematics.frames import matrix_to_pose

        self._check_fitted()
        X, y = _check_xy(X, y)
        if len(X) < 3:
            raise DataError(f"register: {len(X)} point(s) cannot fix the instrument frame (6 parameters); measure at "
                            "least 3 well-spread, non-collinear points (several more are advisable).")
        P = self.robot_.fk(X, self.errors_)
        pc, yc = P.mean(axis=0), y.mean(axis=0)
        sv = np.linalg.svd(P - pc, compute_uv=False)
        if sv[0] <= 0 or sv[1] < 1e-6 * max(sv[0], 1.0):
            raise DataError(f"register: these {len(X)} points cannot fix the instrument frame: they are collinear or "
                            "too close together (a rotation about their line stays free); measure points spread in "
                            "all three directions.")
        rot, _ = Rotation.align_vectors(y - yc, P - pc)
        F = np.eye(4)
        F[:3, :3] = rot.as_matrix()
        F[:3, 3] = yc - F[:3, :3] @ pc
        new = copy.deepcopy(self)
        new.frame_ = F
        new.set_uncertainty(self._registered_covariance(new, X))
        r = new.predict(X) - y
        new.registration_ = {"params": ["frame"], "n_points": int(len(X)),
                             "rmse_mm": float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
                             "condition_number": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
                             "values": dict(zip(("x", "y", "z", "rx", "ry", "rz"), matrix_to_pose(F).tolist()))}
        return new

    def score(self, X, y, sample_weight=None) -> float:
        """Negative RMSE in mm of the 3-D position error ``y - predict(X)`` (higher is better; 0 is perfect).

        ``sqrt(mean_i |y_i - predict(X)_i|^2)`` over the M points (Euclidean norms), optionally
        weighted by ``sample_weight`` (M,); robocal's one meaning of ``score``, not R^2.
        """
        X, y = _check_xy(X, y)
        sq = np.sum((self.predict(X) - y) ** 2, axis=1)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)
        return -float(np.sqrt(np.average(sq, weights=w)))

    def ik(self, P) -> np.ndarray:
        """Commands (M, 3) rad that bring the identified robot to positions P (M, 3) mm (measurement frame)."""
        self._check_fitted()
        return self.robot_.ik(self.to_robot_frame(P), self.errors_)

    # -- persistence ----------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-able record of the fitted calibration (versioned; :meth:`from_dict` restores it exactly).

        ``robot`` is the nominal robot in mm and degrees, for reading; the ``hyperparameters`` hold
        every constructor argument exactly (the robot in rad, None when it was None).
        """
        self._check_fitted()
        e = self.errors_
        hp = {k: (_robot_to_json(v) if k == "robot" else encode_param(v))
              for k, v in self.get_params(deep=False).items()}
        return {"format": "robocal.delta_calibration", "version": FORMAT_VERSION,
                "robot": self.robot_.to_dict(), "hyperparameters": hp,
                "errors": e.to_dict(), "error_vector": e.vector().tolist(), "error_names": list(ERROR_PARAM_NAMES),
                "clearance_mm": e.clearance.tolist(), "free": self.free_, "fixed": self.fixed_, "rank": self.rank_,
                "n_points": self.n_points_, "train_rmse_mm": self.cost_,
                "n_iter": int(getattr(self, "n_iter_", 0)), "time_s": float(getattr(self, "time_s_", 0.0)),
                "frame": None if self._frame() is None else self._frame().tolist(),
                "registration": getattr(self, "registration_", None),
                "covariance": _covariance_json(getattr(self, "uncertainty_", None))}

    @classmethod
    def from_dict(cls, d: dict, source: str = "the calibration") -> "DeltaCalibrator":
        """Rebuild a fitted calibrator from :meth:`to_dict` output (``source`` names it in errors).

        Raises
        ------
        ModelFileError
            Not a Delta calibration, a newer version, or missing/damaged fields.
        """
        if not isinstance(d, dict) or d.get("format") != "robocal.delta_calibration":
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ModelFileError(f"{source} is not a robocal Delta calibration (format {got!r}); pass a file "
                                 "written by DeltaCalibrator.save or `robocal calibrate --robot delta`.")
        version = d.get("version")
        if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
            raise ModelFileError(f"{source} has Delta calibration format version {version!r}; this robocal reads "
                                 f"versions 1 to {FORMAT_VERSION}. Calibrate again with this robocal.")
        try:
            hp = dict(d["hyperparameters"])
            if version == 1:  # no robot among the hyperparameters, params as a list
                params = {k: (tuple(v) if k == "params" else v) for k, v in hp.items()}
                params["robot"] = robot_from_dict(d["robot"])
            else:
                params = {k: (_robot_from_json(v) if k == "robot" else decode_param(v)) for k, v in hp.items()}
            c = cls(**params)
            v = np.asarray(d["error_vector"], float)
            if v.shape != (21,):
                raise ValueError(f"error_vector has shape {v.shape}, expected (21,)")
            c.errors_ = _errors_signed_dc(v)
            c.problem_ = c.problem()
            c.free_, c.fixed_, c.rank_ = list(d["free"]), list(d["fixed"]), int(d["rank"])
            c.n_points_, c.cost_ = int(d["n_points"]), float(d["train_rmse_mm"])
            c.n_iter_, c.time_s_ = int(d.get("n_iter", 0)), float(d.get("time_s", 0.0))
            c.n_features_in_ = 3
            if d.get("frame") is not None:
                F = np.asarray(d["frame"], float)
                if F.shape != (4, 4) or not np.all(np.isfinite(F)):
                    raise ValueError(f"frame has shape {F.shape} or non-finite values, expected a (4, 4) transform")
                c.frame_ = F
            if d.get("registration") is not None:
                c.registration_ = dict(d["registration"])
            from .uncertainty import covariance_from_json

            unc = covariance_from_json(d.get("covariance"))
            if unc is not None and any(nm not in (*ERROR_PARAM_NAMES, *_FRAME_NAMES) for nm in unc.names):
                raise ValueError("covariance names parameters that are not Delta error parameters")
            c.set_uncertainty(unc)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"{source} is an incomplete or damaged Delta calibration ({type(exc).__name__}: "
                                 f"{exc}); calibrate and save again.") from None
        return c

    def save(self, path) -> Path:
        """Write the calibration as JSON (atomically); read back with :meth:`load`."""
        from ..report import write_text_atomic

        return write_text_atomic(path, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path) -> "DeltaCalibrator":
        """Read a calibration written by :meth:`save`.

        Raises
        ------
        ModelFileError
            The file is missing, not JSON, not a Delta calibration, or damaged (the message names it).
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"Delta calibration file {str(path)!r} does not exist; check the path (a folder "
                                 "written by `robocal calibrate --robot delta` holds calibration.json).")
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ModelFileError(f"cannot read Delta calibration {str(path)!r}: it is not valid JSON "
                                 f"({type(exc).__name__}: {str(exc)[:200]}); calibrate and save again.") from None
        return cls.from_dict(d, source=f"file {str(path)!r}")


#: small perturbation of a registered measurement frame (mm, rad), as the covariance names it
_FRAME_NAMES = ("frame_x", "frame_y", "frame_z", "frame_rx", "frame_ry", "frame_rz")


def _frame_jacobian(P) -> np.ndarray:
    """d P' / d(t, w) of ``P' = P + w x P + t`` at positions P (M, 3): (M, 3, 6)."""
    P = np.asarray(P, float)
    J = np.zeros((len(P), 3, 6))
    J[:, :, :3] = np.eye(3)
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    # w x P = -[P]x w
    J[:, 0, 4], J[:, 0, 5] = z, -y
    J[:, 1, 3], J[:, 1, 5] = -z, x
    J[:, 2, 3], J[:, 2, 4] = y, -x
    return J


def _covariance_json(cov):
    from .uncertainty import covariance_to_json

    return covariance_to_json(cov)


def _errors_signed_dc(e: np.ndarray) -> DeltaErrors:
    """DeltaErrors from a 21-vector whose clearance part may be negative: fold negative dc into dLb."""
    return DeltaProblem.errors(e)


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
class DeltaCompensator(BaseEstimator):
    """Actuation-angle compensation of a Delta robot over its workspace: a BP network of corrections.

    :meth:`fit` computes, from an identified model (a fitted :class:`DeltaCalibrator`), the
    per-point corrections that bring the model to each training target (Newton or a swarm
    method) and trains seed 000's 3-h-3 BP network on them (:func:`train_bp`); :meth:`predict`
    then gives corrections for any target without a per-point search, and :meth:`command` the
    corrected actuation commands.

    A scikit-learn estimator: hyperparameters are stored as given and validated at the start of
    :meth:`fit` and :meth:`corrections` (``_param_constraints``,
    :func:`robocal.validation.validate_params`); :meth:`predict` before :meth:`fit` raises
    :class:`~robocal.errors.NotFittedError`; :meth:`score` is the negative RMSE in mm of the
    identified model's landing error under the predicted commands. ``y`` is ignored in
    :meth:`fit` and :meth:`score` (the corrections come from the model).

    Parameters
    ----------
    calibrator : DeltaCalibrator
        A fitted calibrator (its robot and ``errors_`` are the model). It is part of the
        compensator's model, not something to refit: :func:`sklearn.base.clone` keeps a fitted
        copy of it (``__sklearn_clone__``), so the compensator's own hyperparameters can be
        searched with scikit-learn tools.
    method : str
        How the training corrections are computed: ``"newton"`` (exact) or a swarm
        method of :data:`robocal.optim.MULTI_METHODS` (``"ipso"``, ``"psoga"``, ``"pso"``, ...)
        via :func:`search_angle_corrections`.
    bound_deg : float
        Search box of every angle correction, +- this many degrees (swarm methods).
    pop_size, max_iter : int
        Swarm size and iterations (swarm methods).
    hidden : int
        Hidden width of the 3-h-3 BP network.
    mse_goal : float
        Training goal on the [-1, 1]-scaled corrections.
    max_epochs : int
        L-BFGS iteration limit.
    seed : int
        Seeds the swarms and the network's initial weights.

    Attributes
    ----------
    net_ : TrainedNet
        The BP network: targets (mm) -> corrections (deg).
    train_targets_ : ndarray, shape (K, 3)
        Training targets (mm) kept after dropping points without a valid correction.
    train_corrections_ : ndarray, shape (K, 3)
        Their corrections (rad).
    history_ : dict
        Training history of the network (``lbfgs_loss``, ``stop_reason``, ...).
    n_features_in_ : int
        3 (target x, y, z).
    time_s_ : float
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

    #: name -> constraints (any one satisfied); checked by validate_params in fit and corrections
    _param_constraints = {
        "calibrator": [None, DeltaCalibrator],
        "method": [Options(_compensator_methods)],
        "bound_deg": [Interval(float, 0, None, closed="neither")],
        "pop_size": [Interval(int, 1, None)],
        "max_iter": [Interval(int, 1, None)],
        "hidden": [Interval(int, 1, None)],
        "mse_goal": [Interval(float, 0, None)],
        "max_epochs": [Interval(int, 1, None)],
        "seed": [Interval(int, 0, None)],
    }

    # -- scikit-learn protocol ----------------------------------------------------
    def __sklearn_clone__(self) -> "DeltaCompensator":
        """An unfitted copy that keeps a fitted copy of ``calibrator`` (the model, not a hyperparameter to refit)."""
        from sklearn.base import clone

        params = self.get_params(deep=False)
        return type(self)(**{k: (copy.deepcopy(v) if k == "calibrator" else clone(v, safe=False))
                             for k, v in params.items()})

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "net_")

    def _check_fitted(self) -> None:
        if not hasattr(self, "net_"):
            raise NotFittedError("this DeltaCompensator is not fitted yet; call fit(targets) first (or "
                                 "DeltaCompensator.load(path) a saved one).")

    def _model(self):
        c = self.calibrator
        if c is None or not hasattr(c, "errors_"):
            raise NotFittedError("DeltaCompensator needs a fitted DeltaCalibrator; pass "
                                 "calibrator=DeltaCalibrator().fit(X, y) (or DeltaCalibrator.load(path)).")
        return c.robot_, c.errors_

    def _targets(self, targets) -> np.ndarray:
        """Targets (K, 3) mm checked and expressed in the robot base frame (a registered calibrator's
        measurement frame is mapped back, :meth:`DeltaCalibrator.to_robot_frame`)."""
        from ..validation import check_2d

        t = check_2d(targets, "targets", 3)
        c = self.calibrator
        return c.to_robot_frame(t) if c is not None and hasattr(c, "to_robot_frame") else t

    # -- per-point corrections ---------------------------------------------------------
    def corrections(self, targets, method: str | None = None) -> dict:
        """Per-point corrections (rad) that bring the identified model to ``targets`` (K, 3) mm.

        The uncorrected command is the nominal IK of each target. ``method`` overrides the
        hyperparameter for this call. Returns the dict of :func:`exact_angle_corrections` or
        :func:`search_angle_corrections` plus ``theta_nominal`` (K, 3) rad.
        """
        from ..validation import check_param

        self._model()
        validate_params(self)
        m = self.method if method is None else method
        check_param(type(self).__name__, "method", m, self._param_constraints["method"])
        return self._corrections_robot_frame(self._targets(targets), m)

    def _corrections_robot_frame(self, targets, m: str) -> dict:
        robot, errors = self._model()
        theta = robot.ik(targets)
        if m == "newton":
            out = exact_angle_corrections(robot, errors, theta, targets)
        else:
            out = search_angle_corrections(robot, errors, theta, targets, method=m, bound_deg=self.bound_deg,
                                           pop_size=self.pop_size, max_iter=self.max_iter, seed=self.seed)
        out["theta_nominal"] = theta
        return out

    # -- fit / predict --------------------------------------------------------------------
    def fit(self, targets, y=None) -> "DeltaCompensator":
        """Compute corrections for ``targets`` (K, 3) mm with ``method`` and train the BP network on them.

        Targets without a valid correction (the identified model cannot be assembled there)
        are left out, with a :class:`~robocal.errors.ConvergenceWarning`. ``y`` is ignored
        (scikit-learn signature): the corrections come from the identified model.

        Returns
        -------
        self
        """
        from ..errors import ConvergenceWarning
        from ..nn import torch_threads

        t0 = time.perf_counter()
        validate_params(self)
        self._model()
        targets = self._targets(targets)
        out = self._corrections_robot_frame(targets, self.method)
        res = np.asarray(out["residual_mm"] if "residual_mm" in out else out["f"], float)
        keep = np.isfinite(res)
        if not keep.all():
            warnings.warn(f"DeltaCompensator.fit: {int((~keep).sum())} of {len(targets)} targets have no valid "
                          f"correction (rows {np.flatnonzero(~keep)[:8].tolist()}); they are left out of the "
                          "training set.", ConvergenceWarning, stacklevel=2)
        if keep.sum() < 2:
            raise DataError(f"DeltaCompensator.fit needs at least 2 targets with a valid correction, got "
                            f"{int(keep.sum())} of {len(targets)}; pass targets inside the workspace.")
        with torch_threads(1):
            net = train_bp(targets[keep], np.rad2deg(out["x"][keep]), hidden=self.hidden, mse_goal=self.mse_goal,
                           max_epochs=self.max_epochs, seed=self.seed)
        self.net_ = net
        self.history_ = net.history
        self.train_targets_ = targets[keep]
        self.train_corrections_ = out["x"][keep]
        self.n_features_in_ = 3
        self.time_s_ = time.perf_counter() - t0
        return self

    def predict(self, targets) -> np.ndarray:
        """Predicted corrections (K, 3) rad for targets (K, 3) mm."""
        self._check_fitted()
        return np.deg2rad(predict_bp(self.net_, self._targets(targets)))

    def _command_robot_frame(self, t) -> np.ndarray:
        robot, _ = self._model()
        return robot.ik(t) + np.deg2rad(predict_bp(self.net_, t))

    def command(self, targets) -> np.ndarray:
        """Corrected commands (K, 3) rad: nominal IK of the targets (K, 3) mm plus the predicted correction."""
        self._check_fitted()
        return self._command_robot_frame(self._targets(targets))

    def landing_error(self, targets) -> np.ndarray:
        """The identified model's landing error (K,) mm under :meth:`command` (inf where it cannot be assembled)."""
        self._check_fitted()
        t = self._targets(targets)
        cmd = self._command_robot_frame(t)
        robot, errors = self._model()
        P, ok = robot.fk_reachable(cmd, errors)
        return np.where(ok, np.linalg.norm(P - t, axis=1), np.inf)

    def score(self, targets, y=None, sample_weight=None) -> float:
        """Negative RMSE in mm of :meth:`landing_error` over the targets (higher is better; 0 is perfect).

        ``sqrt(mean_k e_k^2)`` (weighted by ``sample_weight`` (K,) when given), robocal's one meaning
        of ``score``; ``y`` is ignored, as in :meth:`fit`.
        """
        e = self.landing_error(targets)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)
        return -float(np.sqrt(np.average(e**2, weights=w)))

    # -- persistence --------------------------------------------------------------------------
    def _meta(self) -> dict:
        from ..report.io import to_jsonable

        net = self.net_
        return {"format": COMPENSATOR_FORMAT, "version": COMPENSATOR_FORMAT_VERSION,
                "params": {k: encode_param(v) for k, v in self.get_params(deep=False).items() if k != "calibrator"},
                "calibrator": None if self.calibrator is None else self.calibrator.to_dict(),
                "net_config": to_jsonable(net.model.config), "x_scaler": net.x_scaler.to_dict(),
                "y_scaler": net.y_scaler.to_dict(), "net_dtype": str(net.dtype).replace("torch.", ""),
                "history": to_jsonable(self.history_), "time_s": float(self.time_s_)}

    def save(self, path) -> Path:
        """Write the fitted compensator to ``path`` atomically: one torch archive (no pickle).

        It holds a JSON header (every hyperparameter, the calibrator's full record, the network
        configuration, scalers and training history), the network's ``state_dict`` and the
        training targets and corrections; :meth:`load` reads it back with ``weights_only=True``.
        """
        import torch

        from ..report.io import atomic_write

        self._check_fitted()
        payload = {"format": COMPENSATOR_FORMAT, "version": COMPENSATOR_FORMAT_VERSION, "meta": json.dumps(self._meta()),
                   "state_dict": {k: v.detach().cpu().clone() for k, v in self.net_.model.state_dict().items()},
                   "train_targets": torch.as_tensor(self.train_targets_, dtype=torch.float64),
                   "train_corrections": torch.as_tensor(self.train_corrections_, dtype=torch.float64)}
        return atomic_write(Path(path), lambda fh: torch.save(payload, fh))

    @classmethod
    def load(cls, path) -> "DeltaCompensator":
        """Read a compensator written by :meth:`save`.

        Raises
        ------
        ModelFileError
            The file is missing, corrupt, not a DeltaCompensator file, of another format version,
            or its content does not match its header (the message names the file).
        """
        from ..nn import TrainedNet
        from .compensate import _read_payload

        path = Path(path)
        payload = _read_payload(path, COMPENSATOR_FORMAT, "DeltaCompensator")
        if payload.get("version") != COMPENSATOR_FORMAT_VERSION:
            raise ModelFileError(f"model file {path} has DeltaCompensator format version {payload.get('version')!r}; "
                                 f"this robocal reads version {COMPENSATOR_FORMAT_VERSION}. Fit and save it again.")
        try:
            meta = json.loads(payload["meta"])
            params = {k: decode_param(v) for k, v in meta["params"].items()}
            cal = meta["calibrator"]
            params["calibrator"] = None if cal is None else DeltaCalibrator.from_dict(
                cal, source=f"the calibrator in model file {path}")
            est = cls(**params)
            est.net_ = TrainedNet.from_payload({"config": meta["net_config"], "dtype": meta["net_dtype"],
                                                "state": payload["state_dict"], "x_scaler": meta["x_scaler"],
                                                "y_scaler": meta["y_scaler"], "history": meta["history"]})
            est.history_ = meta["history"]
            est.train_targets_ = payload["train_targets"].numpy().astype(float)
            est.train_corrections_ = payload["train_corrections"].numpy().astype(float)
            est.time_s_ = float(meta["time_s"])
            est.n_features_in_ = 3
        except ModelFileError:
            raise
        except Exception as exc:  # noqa: BLE001 - missing keys, wrong shapes: the file does not match its header
            raise ModelFileError(f"model file {path} is damaged: its content does not match its header "
                                 f"({type(exc).__name__}: {str(exc)[:200]}); fit and save the DeltaCompensator "
                                 "again.") from None
        return est
