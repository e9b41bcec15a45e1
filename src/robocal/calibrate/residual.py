"""Learned residual position error of a serial robot, optionally in the frame of joint 1.

:class:`ResidualModel` learns what geometric calibration leaves: the
residual position error ``r(q)`` (M, 3) mm, measured minus calibrated-model
position in the instrument (tracker) frame, as a function of the joint angles
``q`` (M, n) rad. It holds one :class:`~robocal.calibrate.ErrorCompensator`
with three outputs, or one per component (``per_output=True``; for the GP each
component then gets its own kernel length scales).

Frames (``frame``):

``"instrument"``
    The residual is learned as measured, in the instrument frame.
``"joint1"``
    The residual is first turned into the robot base frame with the calibrated
    base rotation ``B`` (instrument <- base, e.g. ``calibrator.robot_.base[:3, :3]``),
    then rotated by ``-q1`` about the base z axis::

        y = Rz(q1)^T B^T r        r = B Rz(q1) y

    Gravity acts along the base z axis, so a gravity (compliance, payload)
    deflection seen from joint 1 does not depend on ``q1``: the function to
    learn has one input fewer in effect. This assumes joint 1 turns about the
    base z axis (DH and most serial arms) and that ``q[:, 0]`` is its angle in rad.

Predictions are always returned in the instrument frame.

:meth:`ResidualModel.compensate` gives corrected joint commands with
:func:`robocal.calibrate.compensate.fixed_point_commands`.

Units: mm, radians.
"""

from __future__ import annotations

import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator
from threadpoolctl import threadpool_limits

from ..errors import (ConvergenceWarning, DataError, ModelFileError, NotFittedError, ParameterError, ShapeError,
                      UnknownNameError)
from ..report.io import atomic_write
from ..validation import Interval, Options, Satisfies, check_2d, decode_param, encode_param, validate_params
from .compensate import MODEL_KINDS, ErrorCompensator, fixed_point_commands

__all__ = ["ResidualModel", "FRAMES", "FORMAT", "FORMAT_VERSION"]

FORMAT = "robocal.ResidualModel"
FORMAT_VERSION = 1
FRAMES = ("joint1", "instrument")
#: hyperparameters of ErrorCompensator that ResidualModel sets itself (not in compensator_params)
_OWN = ("model", "seed")


def _is_rotation(v) -> bool:
    try:
        R = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return False
    return (R.shape == (3, 3) and bool(np.all(np.isfinite(R))) and np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0)


def _rz(a: np.ndarray) -> np.ndarray:
    """Rotations about z by the angles ``a`` (M,), shape (M, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


class ResidualModel(BaseEstimator):
    """Learned residual position error ``q -> r`` (mm), in the instrument frame or the frame of joint 1.

    A scikit-learn style regressor: hyperparameters are keyword-only and
    stored as given; :meth:`fit` validates them
    (:func:`robocal.validation.validate_params`), fits and returns ``self``;
    :meth:`predict` before :meth:`fit` raises :class:`robocal.errors.NotFittedError`.
    Fitting runs with BLAS limited to one thread (small GP matrices are
    several times slower multi-threaded on busy shared cores).

    Parameters
    ----------
    model : {"gp", "mlp", "resmlp", "dnn", "gnn"}
        :class:`ErrorCompensator` model of each compensator.
    frame : {"joint1", "instrument"}
        Frame the residual is learned in (see the module docstring).
    per_output : bool
        One compensator per residual component (x, y, z) instead of one with three outputs.
    base_rotation : array_like, shape (3, 3), optional
        Instrument <- robot-base rotation (the calibrated robot's ``base[:3, :3]``, a proper
        rotation); required for ``frame="joint1"``, unused for ``"instrument"``.
    compensator_params : dict, optional
        Further :class:`ErrorCompensator` hyperparameters (e.g. ``{"gp_subsample": 250}`` or
        ``{"hidden": (30, 30, 30), "epochs": 500}``), the same for every compensator;
        ``model`` and ``seed`` are set here, not there.
    seed : int or None
        Seed of every compensator (their splits, initial weights, GP restarts).

    Attributes
    ----------
    estimators_ : list of ErrorCompensator
        Three (x, y, z of the learning frame) with ``per_output``, else one with three outputs.
    base_rotation_ : ndarray, shape (3, 3)
        The rotation used (identity for ``frame="instrument"``).
    n_features_in_ : int
        Number of joints.
    fit_time_s_ : float
        Wall time of :meth:`fit`, s.

    Examples
    --------
    >>> cal = GeometricCalibrator(robot, measurement="position").fit(q, y)            # doctest: +SKIP
    >>> m = ResidualModel(model="gp", base_rotation=cal.robot_.base[:3, :3],
    ...                   compensator_params={"gp_subsample": 250}).fit(q, cal.residuals(q, y))  # doctest: +SKIP
    >>> q_cmd = m.compensate(cal.robot_, targets, q0=q_start)                         # doctest: +SKIP
    """

    def __init__(self, *, model: str = "gp", frame: str = "joint1", per_output: bool = True, base_rotation=None,
                 compensator_params: dict | None = None, seed: int | None = 0):
        self.model = model
        self.frame = frame
        self.per_output = per_output
        self.base_rotation = base_rotation
        self.compensator_params = compensator_params
        self.seed = seed

    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = {
        "model": [Options(MODEL_KINDS, ignore_case=True)],
        "frame": [Options(FRAMES)],
        "per_output": ["boolean"],
        "base_rotation": [None, Satisfies(_is_rotation, "a (3, 3) proper rotation matrix (orthonormal, det +1), "
                                                        "the instrument <- robot-base rotation")],
        "compensator_params": [None, dict],
        "seed": [None, Interval(int, 0, None)],
    }

    # ------------------------------------------------------------------ checks
    def _check_params(self) -> None:
        validate_params(self)
        if self.frame == "joint1" and self.base_rotation is None:
            raise ParameterError("ResidualModel: frame='joint1' needs base_rotation, the (3, 3) instrument <- robot-base "
                            "rotation (e.g. calibrator.robot_.base[:3, :3]); pass it or use frame='instrument'.")
        cp = dict(self.compensator_params or {})
        own = sorted(set(cp) & set(_OWN))
        if own:
            raise ParameterError(f"ResidualModel: compensator_params must not set {own}; pass them as ResidualModel's "
                            f"own {', '.join(own)}.")
        known = set(ErrorCompensator().get_params(deep=False))
        unknown = sorted(set(cp) - known)
        if unknown:
            raise UnknownNameError(f"ResidualModel: compensator_params has unknown name(s) {unknown}; "
                                   f"ErrorCompensator takes {sorted(known - set(_OWN))}.")
        try:  # the values too, before any fit, with this estimator's name
            validate_params(ErrorCompensator(model=self.model, **cp))
        except (ParameterError, UnknownNameError) as exc:
            raise type(exc)(f"ResidualModel: compensator_params: {exc}") from None

    def _check_fitted(self) -> None:
        if not hasattr(self, "estimators_"):
            raise NotFittedError("this ResidualModel is not fitted yet; call fit(q, residual) first or load a saved "
                                 "one with ResidualModel.load(path).")

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "estimators_")

    def _rotation(self) -> np.ndarray:
        return np.eye(3) if self.frame == "instrument" else np.asarray(self.base_rotation, dtype=float)

    # ------------------------------------------------------------------ frames
    def _to_model(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Instrument-frame residuals (M, 3) -> the learning frame, for joint angles q (M, n) rad."""
        if self.frame == "instrument":
            return r
        B = getattr(self, "base_rotation_", None)
        B = self._rotation() if B is None else B
        return np.einsum("mji,mj->mi", _rz(q[:, 0]), r @ B)

    def _from_model(self, q: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`_to_model`: learning-frame vectors (M, 3) -> the instrument frame."""
        if self.frame == "instrument":
            return y
        B = getattr(self, "base_rotation_", None)
        B = self._rotation() if B is None else B
        return np.einsum("mij,mj->mi", _rz(q[:, 0]), y) @ B.T

    def _compensator(self) -> ErrorCompensator:
        return ErrorCompensator(**{**dict(self.compensator_params or {}), "model": self.model, "seed": self.seed})

    # ------------------------------------------------------------------ fit / predict / score
    def fit(self, q, residual) -> "ResidualModel":
        """Learn the residual position error.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint angles, rad (the first column is joint 1 for ``frame="joint1"``).
        residual : array_like, shape (M, 3)
            Measured minus model-predicted tool position in the instrument frame, mm
            (e.g. ``GeometricCalibrator.residuals(q, y)``).

        Returns
        -------
        self
        """
        self._check_params()
        q = check_2d(q, "q")
        residual = check_2d(residual, "residual", 3)
        if len(q) != len(residual):
            raise ShapeError(f"q has {len(q)} rows but residual has {len(residual)}; pass one residual per pose.")
        t0 = time.perf_counter()
        self.base_rotation_ = self._rotation()
        y = self._to_model(q, residual)
        with threadpool_limits(limits=1):  # multi-threaded BLAS on small GP matrices is slower on shared cores
            if self.per_output:
                self.estimators_ = [self._compensator().fit(q, y[:, k]) for k in range(3)]
            else:
                self.estimators_ = [self._compensator().fit(q, y)]
        self.n_features_in_ = int(q.shape[1])
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def predict(self, q) -> np.ndarray:
        """Predicted residual position error in the instrument frame.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint angles, rad.

        Returns
        -------
        ndarray, shape (M, 3)
            mm.
        """
        self._check_fitted()
        q = check_2d(q, "q", self.n_features_in_)
        if self.per_output:
            y = np.stack([e.predict(q) for e in self.estimators_], axis=1)
        else:
            y = np.asarray(self.estimators_[0].predict(q), dtype=float).reshape(len(q), 3)
        return self._from_model(q, y)

    def score(self, q, residual) -> float:
        """Negative RMSE in mm of ``residual - predict(q)`` (higher is better; 0 is perfect).

        RMSE ``sqrt(mean_i |r_i|^2)`` of the 3-D differences (:func:`robocal.report.rmse`), as for
        every robocal estimator; not scikit-learn's R^2.

        Parameters
        ----------
        q : array_like, shape (M, n)
        residual : array_like, shape (M, 3)
            True residual errors, mm.
        """
        from ..report import rmse

        pred = self.predict(q)
        r = check_2d(residual, "residual", 3)
        if len(r) != len(pred):
            raise ShapeError(f"q has {len(pred)} rows but residual has {len(r)}; pass one residual per pose.")
        return -rmse(r - pred)

    # ------------------------------------------------------------------ corrected commands
    def compensate(self, robot, targets, *, q0, tol: float = 1e-3, max_iter: int = 30, return_info: bool = False):
        """Joint commands whose predicted landing ``robot.position(q) + predict(q)`` hits the targets.

        Fixed-point iteration with backtracking,
        :func:`robocal.calibrate.compensate.fixed_point_commands`; every row returns the best command found.

        Parameters
        ----------
        robot : SerialRobot or ChainRobot
            The calibrated model, ``position(q) -> (M, 3)`` mm in the instrument frame.
        targets : array_like, shape (M, 3)
            Target tool positions in the instrument frame, mm.
        q0 : array_like, shape (M, n)
            Starting commands (e.g. the nominal IK solutions), rad.
        tol : float
            Stop when every predicted landing is within ``tol`` mm of its target.
        max_iter : int
        return_info : bool
            Also return ``{"predicted_error_mm" (M,), "converged" (M,) bool, "n_iter"}``.

        Returns
        -------
        q_cmd : ndarray, shape (M, n)
        info : dict (with ``return_info``)

        Warns
        -----
        ConvergenceWarning
            Some targets did not reach ``tol`` (near a singularity, a joint limit or out of reach).
        """
        self._check_fitted()
        p_star = check_2d(targets, "targets", 3)
        q = check_2d(q0, "q0", self.n_features_in_)
        if len(q) != len(p_star):
            raise ShapeError(f"q0 has {len(q)} rows but targets has {len(p_star)}; pass one start per target.")
        q, info = fixed_point_commands(robot, p_star, q, self.predict, tol=tol, max_iter=max_iter)
        if not info["converged"].all():
            warnings.warn(f"ResidualModel.compensate: {int((~info['converged']).sum())} of {len(q)} targets did not "
                          f"reach tol={tol} mm in {max_iter} iterations (worst predicted error "
                          f"{info['predicted_error_mm'].max():.4g} mm); they may be near a singularity, a joint limit "
                          "or out of reach. Their commands are the best iterate found.", ConvergenceWarning,
                          stacklevel=2)
        return (q, info) if return_info else q

    # ------------------------------------------------------------------ save / load
    def save(self, path) -> Path:
        """Write the fitted model to ``path`` atomically: one torch archive, no pickle.

        The archive holds a JSON header (format, version, hyperparameters, base rotation) and
        each compensator's own file (:meth:`ErrorCompensator.save`) as bytes.

        Returns
        -------
        Path
        """
        import torch

        self._check_fitted()
        path = Path(path)
        blobs = []
        with tempfile.TemporaryDirectory(prefix="robocal-residual-") as tmp:
            for k, est in enumerate(self.estimators_):
                f = est.save(Path(tmp) / f"compensator_{k}.pt")
                blobs.append(torch.frombuffer(bytearray(f.read_bytes()), dtype=torch.uint8).clone())
        meta = {"format": FORMAT, "version": FORMAT_VERSION,
                "params": {k: encode_param(v) for k, v in self.get_params(deep=False).items()},
                "base_rotation_": np.asarray(self.base_rotation_, dtype=float).tolist(),
                "n_features_in": int(self.n_features_in_), "n_estimators": len(blobs),
                "fit_time_s": float(self.fit_time_s_)}
        payload = {"format": FORMAT, "version": FORMAT_VERSION, "meta": json.dumps(meta), "estimators": blobs}
        return atomic_write(path, lambda fh: torch.save(payload, fh))

    @classmethod
    def load(cls, path) -> "ResidualModel":
        """Read a model written by :meth:`save` (``torch.load(weights_only=True)``).

        Raises
        ------
        ModelFileError
            The file is missing, corrupt, not a ResidualModel file, of another format version, or
            one of its compensators is damaged.
        """
        import torch

        from .compensate import _read_payload

        path = Path(path)
        payload = _read_payload(path, FORMAT, "ResidualModel")
        if payload.get("version") != FORMAT_VERSION:
            raise ModelFileError(f"model file {path} has format version {payload.get('version')!r}, but this robocal "
                                 f"reads version {FORMAT_VERSION}; re-fit and save the ResidualModel again.")
        try:
            meta = json.loads(payload["meta"])
            params = {k: decode_param(v) for k, v in meta["params"].items()}
            if isinstance(params.get("base_rotation"), list):
                params["base_rotation"] = np.asarray(params["base_rotation"], dtype=float)
            obj = cls(**params)
            B = np.asarray(meta["base_rotation_"], dtype=float)
            n_in = int(meta["n_features_in"])
            blobs = payload["estimators"]
            n_expected = 3 if obj.per_output else 1
            if B.shape != (3, 3) or len(blobs) != int(meta["n_estimators"]) or len(blobs) != n_expected:
                raise ValueError(f"{len(blobs)} compensators and a base rotation of shape {B.shape} do not match "
                                 "the header")
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"model file {path} has a damaged header ({type(exc).__name__}: {exc}); re-fit and "
                                 "save the ResidualModel again.") from None
        ests = []
        with tempfile.TemporaryDirectory(prefix="robocal-residual-") as tmp:
            for k, blob in enumerate(blobs):
                f = Path(tmp) / f"compensator_{k}.pt"
                if not isinstance(blob, torch.Tensor) or blob.dtype != torch.uint8:
                    raise ModelFileError(f"model file {path}: compensator {k} is not stored as bytes; re-fit and save "
                                         "the ResidualModel again.")
                f.write_bytes(blob.numpy().tobytes())
                try:
                    ests.append(ErrorCompensator.load(f))
                except ModelFileError as exc:
                    raise ModelFileError(f"model file {path}: compensator {k} is damaged ({exc}); re-fit and save "
                                         "the ResidualModel again.") from None
        obj.estimators_ = ests
        obj.base_rotation_ = B
        obj.n_features_in_ = n_in
        obj.fit_time_s_ = float(meta.get("fit_time_s") or 0.0)
        return obj
