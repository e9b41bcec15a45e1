"""Measurement models: what an instrument reads for a robot pose.

A measurement model maps the tool point of a :class:`~robocal.kinematics.SerialRobot`
to the values an instrument records, and gives the analytic Jacobian of those
values with respect to every robot parameter (built from the robot's
``param_jacobian``) and to the model's own parameters ("extras").

Three models are provided:

``PositionMeasurement`` (``"position"``)
    Tool position in an external instrument frame (laser tracker). The unknown
    instrument <- robot-base transform (6 parameters) is the robot's ``base``
    and the unknown tool offset (3) is the robot's ``tool``; both must be
    identified. No extras.
``DistanceMeasurement`` (``"distance"``)
    Distance from the tool point to an unknown fixed point ``Pd`` (draw-wire
    sensor, seed 002): extras ``pd_x, pd_y, pd_z`` (mm) and, optionally, one
    additive length offset per measurement session (``offset_<label>``, mm).
    The base transform is redundant with ``Pd`` and is never identified.
``BasePositionMeasurement`` (``"base_position"``)
    Tool position already expressed in the robot base frame. No extras.
``PlaneMeasurement`` (``"plane"``)
    Plane contact (touch probe): the signed distance of the tool point to the
    plane its sample touches (label per sample: ``groups``), 0 at contact.
    Extras: each plane's normal angles and offset. No length scale: see the class.

For optimiser loops, :class:`LeastSquaresProblem` evaluates a model's
residuals and the Jacobian columns of a parameter subset from one forward
kinematics pass per parameter vector (``SerialRobot.chain_frames``), without
rebuilding a robot or re-validating inputs.

Units: mm and radians.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import DataError, ShapeError, UnknownNameError

__all__ = [
    "Measurement",
    "PositionMeasurement",
    "DistanceMeasurement",
    "BasePositionMeasurement",
    "PoseMeasurement",
    "MarkersMeasurement",
    "PlaneMeasurement",
    "MEASUREMENTS",
    "get_measurement",
    "tool_positions_batch",
    "LeastSquaresProblem",
]


def tool_positions_batch(robot, q: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Tool positions for a population of full robot parameter vectors, in one FK call.

    Parameters
    ----------
    robot : SerialRobot
        Supplies the structure (convention, joint types); its own DH, base and
        tool values are ignored.
    q : ndarray, shape (M, n)
        Joint values (rad for revolute joints, mm for prismatic).
    params : ndarray, shape (P, robot.n_params)
        Full parameter vectors in ``robot.param_names()`` order: DH row-major,
        base pose (x, y, z mm, rx, ry, rz rad), tool offset (mm).

    Returns
    -------
    ndarray, shape (P, M, 3)
        Tool-point positions in the frame the base pose maps into, mm.
    """
    return robot.position_from_params(q, np.atleast_2d(np.asarray(params, float)))


class Measurement:
    """Base class of measurement models.

    Attributes
    ----------
    kind : str
        Registry name.
    n_values : int
        Values per sample (3 for positions, 1 for a distance).
    columns : tuple of str
        Default column names of the measured values in a data file.
    robot_groups : tuple of str
        Robot parameter groups the model needs identified ("base", "tool").
    robot_excluded : tuple of str
        Robot parameter groups that have no effect on (or are redundant for)
        this measurement and are never identified.
    """

    kind = ""
    n_values = 3
    columns: tuple[str, ...] = ()
    robot_groups: tuple[str, ...] = ()
    robot_excluded: tuple[str, ...] = ()
    description = ""
    #: the model needs tool frames (orientation), not only tool points: general chains only
    needs_frames = False

    # ---------------------------------------------------------------- residuals
    def difference(self, y: np.ndarray, pred: np.ndarray) -> np.ndarray:
        """Measured minus predicted values, (M, n_values) (mm; rad for orientations)."""
        return np.asarray(y, float) - np.asarray(pred, float)

    def residual_vector(self, pred: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Least-squares residuals (predicted minus measured, weighted), flattened over (M, n_values).

        ``pred`` may carry leading population axes: (..., M, n_values) -> (..., M * n_values).
        """
        r = np.asarray(pred, float) - np.asarray(y, float)
        return r.reshape(*r.shape[:-2], -1)

    def without_sessions(self) -> "Measurement":
        """The same model without per-session parameters (the "before" reference's model)."""
        return self

    def registration_points(self, y: np.ndarray) -> np.ndarray:
        """Points (M, 3) that a rigid registration of the nominal tool points should match (mm)."""
        return np.asarray(y, float)[:, :3]

    # ---------------------------------------------------------------- extras
    def extra_names(self) -> list[str]:
        """Names of the model's own parameters, in order."""
        return []

    def extra_is_length(self) -> np.ndarray:
        """Boolean mask over :meth:`extra_names`: True for mm-valued extras."""
        return np.ones(len(self.extra_names()), bool)

    def init_extras(self, positions: np.ndarray, y: np.ndarray, groups=None) -> np.ndarray:
        """Initial extras estimated from nominal tool positions (M, 3) and data."""
        return np.zeros(0)

    # ---------------------------------------------------------------- data
    def check_y(self, y, n_samples: int, name: str = "y") -> np.ndarray:
        """Validate measured values.

        Returns
        -------
        ndarray, shape (M, n_values)
        """
        a = np.asarray(y, dtype=float) if not isinstance(y, np.ndarray) else y.astype(float, copy=False)
        if self.n_values == 1 and a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != self.n_values:
            other = {1: "'distance'", 3: "'position' or 'base_position'"}.get(a.shape[1] if a.ndim == 2 else 1, "another kind")
            raise ShapeError(
                f"measurement={self.kind!r} expects {name} of shape ({n_samples},"
                f"{'' if self.n_values == 1 else ' 3'}) ({self.description}), got shape {a.shape}; "
                f"pass the measured columns {', '.join(self.columns)} or choose measurement={other}."
            )
        if a.shape[0] != n_samples:
            raise ShapeError(
                f"{name} has {a.shape[0]} rows but q has {n_samples}; pass one measurement per joint configuration."
            )
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            rows = ", ".join(str(int(i)) for i in np.flatnonzero(bad)[:8])
            raise DataError(
                f"{name} has NaN or infinite values in {int(bad.sum())} row(s) ({rows}{', ...' if bad.sum() > 8 else ''}); "
                "drop those rows (and the matching rows of q) before fitting."
            )
        return a

    # ---------------------------------------------------------------- model
    def from_positions(self, positions: np.ndarray, extras: np.ndarray, groups=None) -> np.ndarray:
        """Measured values from tool positions.

        Parameters
        ----------
        positions : ndarray, shape (..., M, 3)
            Tool positions (mm).
        extras : ndarray, shape (..., e)
            Model parameters, broadcast against the leading axes of ``positions``.
        groups : array_like, shape (M,), optional
            Session label per sample.

        Returns
        -------
        ndarray, shape (..., M, n_values)
        """
        raise NotImplementedError

    def predict(self, robot, q: np.ndarray, extras=None, groups=None) -> np.ndarray:
        """Predicted measurement of ``robot`` at joint values ``q`` (M, n) -> (M, n_values)."""
        ex = np.zeros(0) if extras is None else np.asarray(extras, float)
        return self.from_positions(robot.position(q), ex, groups)

    def jacobian(self, robot, q: np.ndarray, extras=None, groups=None) -> np.ndarray:
        """Analytic Jacobian of the measurement.

        Returns
        -------
        ndarray, shape (M, n_values, robot.n_params + e)
            Derivatives with respect to ``robot.param_names()`` then
            :meth:`extra_names` (mm per mm, mm per rad).
        """
        raise NotImplementedError

    # ---------------------------------------------------------------- one-pass hooks (optimiser loops)
    def session_index(self, groups, M: int) -> np.ndarray:
        """Per-sample index of the model's session parameters (-1: none), shape (M,)."""
        return np.full(M, -1)

    def values_from_chain(self, chain, extras, sidx) -> np.ndarray:
        """Predicted values from :class:`~robocal.kinematics.serial.ChainFrames`.

        Parameters
        ----------
        chain : ChainFrames
            One forward pass of the robot at M poses.
        extras : ndarray, shape (e,)
        sidx : ndarray of int, shape (M,)
            :meth:`session_index` of the samples.

        Returns
        -------
        ndarray, shape (M, n_values), mm
        """
        return self.from_positions(chain.position, extras)

    def jacobian_t_from_chain(self, chain, extras, sidx, robot_columns, extra_columns) -> np.ndarray:
        """Transposed Jacobian of :meth:`values_from_chain` for some parameters.

        Parameters
        ----------
        chain : ChainFrames
        extras : ndarray, shape (e,)
        sidx : ndarray of int, shape (M,)
        robot_columns : ndarray of int, shape (kr,)
            Robot parameters (``robot.param_names()`` indices).
        extra_columns : ndarray of int, shape (ke,)
            Extras (:meth:`extra_names` indices).

        Returns
        -------
        ndarray, shape (kr + ke, M * n_values), C-contiguous
            Row j is the derivative of the flattened (M, n_values) values with
            respect to the j-th requested parameter (robot ones first).
        """
        if len(extra_columns):
            raise ShapeError(f"measurement {self.kind!r} has no extra parameters; got extra columns {list(extra_columns)}.")
        Jt = chain.jacobian_t(robot_columns)  # (k, 3, M)
        return np.ascontiguousarray(Jt.transpose(0, 2, 1)).reshape(Jt.shape[0], -1)

    def to_dict(self) -> dict:
        """JSON-able description (kind and configuration)."""
        return {"kind": self.kind}

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class PositionMeasurement(Measurement):
    """Tool position in an external instrument frame (laser tracker).

    The instrument <- robot-base transform is the robot's ``base`` (6 unknowns)
    and the tool offset in the flange frame its ``tool`` (3 unknowns). Values:
    (M, 3) mm.
    """

    kind = "position"
    n_values = 3
    columns = ("x", "y", "z")
    robot_groups = ("base", "tool")
    description = "tool x, y, z in the instrument frame, mm"

    def from_positions(self, positions, extras, groups=None):
        return np.asarray(positions, float)

    def jacobian(self, robot, q, extras=None, groups=None):
        return robot.param_jacobian(q)


class BasePositionMeasurement(PositionMeasurement):
    """Tool position already expressed in the robot base frame. Values: (M, 3) mm.

    The base transform is known (the robot's ``base``) and never identified; the
    tool offset may be added to the identified set by the calibrator.
    """

    kind = "base_position"
    robot_groups = ()
    robot_excluded = ("base",)
    description = "tool x, y, z in the robot base frame, mm"


class DistanceMeasurement(Measurement):
    """Distance from the tool point to an unknown fixed point ``Pd`` (draw-wire sensor).

    ``L = (1 + gain_error) |p(q) - Pd| + offset[session]`` in mm. Extras:
    ``pd_x, pd_y, pd_z``, when ``sessions`` is given one length offset per
    session label (``offset_<label>``), and with ``gain=True`` the sensor's
    relative gain error ``gain_error`` (a draw-wire drum whose circumference is
    off by 1 % reads every length 1 % long; without it the fit bends the
    geometry to explain it).

    Parameters
    ----------
    sessions : sequence, optional
        Session labels that get their own additive length offset (a re-zeroed
        or drifting cable sensor). Samples whose label is not among them (a new
        session at prediction time) get the sample-weighted mean offset stored in
        ``default_offset``.
    default_offset : float
        Offset used for unknown sessions, mm.
    gain : bool
        Identify the relative gain error of the sensor (dimensionless).
    """

    kind = "distance"
    n_values = 1
    columns = ("L",)
    robot_excluded = ("base",)
    description = "one cable length per sample, mm"

    def __init__(self, sessions: Sequence | None = None, default_offset: float = 0.0, gain: bool = False):
        self.sessions = tuple(_label(s) for s in sessions) if sessions is not None else ()
        if len(set(self.sessions)) != len(self.sessions):
            raise DataError("DistanceMeasurement sessions must be unique labels; pass each session once.")
        self.default_offset = float(default_offset)
        self.gain = bool(gain)

    def extra_names(self) -> list[str]:
        return ["pd_x", "pd_y", "pd_z"] + [f"offset_{s}" for s in self.sessions] + (["gain_error"] if self.gain else [])

    def _scale(self, extras: np.ndarray):
        """``1 + gain_error`` (shape extras.shape[:-1]), or 1.0 without a gain."""
        return 1.0 + extras[..., -1] if self.gain else 1.0

    def _session_index(self, groups, M: int) -> np.ndarray:
        """Index into the offsets per sample; -1 for unknown sessions; (M,)."""
        if not self.sessions:
            return np.full(M, -1)
        if groups is None:
            return np.full(M, -1)
        g = np.asarray(groups)
        if g.shape != (M,):
            raise ShapeError(f"groups must have one label per sample, shape ({M},), got {g.shape}.")
        lookup = {s: i for i, s in enumerate(self.sessions)}
        return np.array([lookup.get(_label(x), -1) for x in g], dtype=int)

    def _offsets(self, extras: np.ndarray, groups, M: int) -> np.ndarray:
        """Per-sample offsets, shape (..., M)."""
        idx = self._session_index(groups, M)
        off = extras[..., 3:3 + len(self.sessions)]
        if off.shape[-1] == 0:
            return np.zeros(extras.shape[:-1] + (M,))
        full = np.concatenate([off, np.full(off.shape[:-1] + (1,), self.default_offset)], axis=-1)
        return full[..., idx]  # idx == -1 takes the default

    def init_extras(self, positions, y, groups=None):
        """Linear least-squares multilateration of ``Pd`` (then mean offsets per session)."""
        p = np.asarray(positions, float)
        L = np.asarray(y, float).reshape(-1)
        # |p - Pd|^2 = L^2  ->  2 p.Pd - c = |p|^2 - L^2, c = |Pd|^2
        A = np.column_stack([2 * p, -np.ones(len(p))])
        b = np.einsum("ij,ij->i", p, p) - L**2
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        pd = sol[:3]
        g = [0.0] if self.gain else []
        if not self.sessions:
            return np.concatenate([pd, g])
        r = L - np.linalg.norm(p - pd, axis=1)
        idx = self._session_index(groups, len(L))
        off = np.array([r[idx == i].mean() if np.any(idx == i) else 0.0 for i in range(len(self.sessions))])
        return np.concatenate([pd, off, g])

    def from_positions(self, positions, extras, groups=None):
        positions = np.asarray(positions, float)
        extras = np.asarray(extras, float)
        M = positions.shape[-2]
        pd = extras[..., None, :3]
        scale = self._scale(extras)
        scale = scale[..., None] if np.ndim(scale) else scale
        L = scale * np.linalg.norm(positions - pd, axis=-1) + self._offsets(extras, groups, M)
        return L[..., None]

    def jacobian(self, robot, q, extras=None, groups=None):
        extras = np.asarray(extras, float)
        chain = robot.chain_frames(q)  # one forward pass: tool points and all Jacobian columns
        M = chain.p.shape[1]
        JT = self.jacobian_t_from_chain(chain, extras, self.session_index(groups, M),
                                        np.arange(robot.n_params), np.arange(len(self.extra_names())))
        return JT.T[:, None, :]

    def session_index(self, groups, M):
        return self._session_index(groups, M)

    def values_from_chain(self, chain, extras, sidx):
        diff = chain.p - extras[:3, None]  # (3, M)
        L = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
        if self.gain:
            L = L * (1.0 + extras[-1])
        if len(self.sessions):
            L = L + np.append(extras[3:3 + len(self.sessions)], self.default_offset)[sidx]
        return L[:, None]

    def jacobian_t_from_chain(self, chain, extras, sidx, robot_columns, extra_columns):
        diff = chain.p - extras[:3, None]
        dist = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
        u = diff / dist  # (3, M) unit vectors
        rc, ec = np.asarray(robot_columns, np.intp), np.asarray(extra_columns, np.intp)
        M = u.shape[1]
        S = len(self.sessions)
        scale = 1.0 + extras[-1] if self.gain else 1.0
        us = u * scale if self.gain else u
        JT = np.empty((rc.size + ec.size, M))
        if rc.size:
            JT[: rc.size] = chain.jacobian_dot(us, rc)  # u . dp/dparam without the (kr, 3, M) Jacobian
        for j, c in enumerate(ec, start=rc.size):
            if c < 3:
                np.negative(us[c], out=JT[j])
            elif c < 3 + S:  # session offset: 1 on that session's samples
                np.equal(sidx, c - 3, out=JT[j], casting="unsafe")
            else:  # gain error: the distance itself
                JT[j] = dist
        return JT

    def to_dict(self) -> dict:
        return {"kind": self.kind, "sessions": list(self.sessions), "default_offset": self.default_offset,
                "gain": self.gain}

    def without_sessions(self) -> "DistanceMeasurement":
        """The "before" reference's model: the fixed point only (no session offsets, no gain error)."""
        return DistanceMeasurement()

    def __repr__(self) -> str:
        return f"DistanceMeasurement(sessions={len(self.sessions)}, gain={self.gain})"


class LeastSquaresProblem:
    """Residuals and Jacobian of a measurement model over a parameter subset, for optimiser loops.

    The full vector is ``theta = theta0`` with ``theta[free] += x``: robot
    parameters (``robot.param_names()``) then the model's extras. Each new
    ``x`` costs one forward kinematics pass (no robot object is built, no
    input re-validated); :meth:`jacobian_t` at the ``x`` last passed to
    :meth:`residuals` reuses that pass and computes only the ``free`` columns.

    Parameters
    ----------
    meas : Measurement
    robot : SerialRobot
        Supplies the structure (:meth:`~robocal.kinematics.SerialRobot.chain_frames`).
    q : ndarray, shape (M, n)
        Joint values, already validated (``robocal.validation.check_joints``):
        the loop does not re-check them.
    y : ndarray, shape (M, n_values)
        Measured values, mm.
    groups : array_like, shape (M,), optional
        Session labels.
    theta0 : ndarray, shape (robot.n_params + e,)
    free : ndarray of int, shape (k,)
        Indices into ``theta0`` of the parameters ``x`` moves.
    """

    def __init__(self, meas, robot, q, y, groups, theta0, free):
        self.meas, self.robot = meas, robot
        self.q = np.ascontiguousarray(q, dtype=float)  # validated by the caller; the loop skips validation
        self.y = np.asarray(y, float).reshape(self.q.shape[0], meas.n_values)
        self.theta0 = np.array(theta0, dtype=float)
        self.free = np.asarray(free, np.intp)
        self.D = robot.n_params
        self.sidx = meas.session_index(groups, self.q.shape[0])
        self.rcols = self.free[self.free < self.D]
        self.ecols = self.free[self.free >= self.D] - self.D
        if not np.all(np.diff(self.free) > 0):
            raise ShapeError("free must list increasing parameter indices (robot parameters before extras).")
        self._key = None

    def theta(self, x) -> np.ndarray:
        """Full parameter vector for step ``x`` (k,) -> (robot.n_params + e,)."""
        th = self.theta0.copy()
        th[self.free] += x
        return th

    def _state(self, x):
        key = np.asarray(x, float).tobytes()
        if key != self._key:
            th = self.theta(x)
            self._chain = self.robot.chain_frames(self.q, th[: self.D], check=False)
            self._extras = th[self.D :]
            self._key = key
        return self._chain, self._extras

    def residuals(self, x) -> np.ndarray:
        """Predicted minus measured values, flattened (M * n_values,), mm."""
        chain, ex = self._state(x)
        return self.meas.residual_vector(self.meas.values_from_chain(chain, ex, self.sidx), self.y)

    def jacobian_t(self, x) -> np.ndarray:
        """Transposed Jacobian of :meth:`residuals`, shape (k, M * n_values), C-contiguous."""
        chain, ex = self._state(x)
        return self.meas.jacobian_t_from_chain(chain, ex, self.sidx, self.rcols, self.ecols)


def _label(x) -> str:
    """Canonical string label of a session id (ints and numpy ints alike)."""
    if isinstance(x, (np.integer,)):
        x = int(x)
    if isinstance(x, float) and x.is_integer():
        x = int(x)
    return str(x)


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3), rad."""
    from scipy.spatial.transform import Rotation

    sh = R.shape[:-2]
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(*sh, 3)


class PoseMeasurement(Measurement):
    """Full tool pose in an external instrument frame (laser tracker with a 6-DoF probe).

    Values per sample: ``x, y, z`` (mm) and the orientation ``rx, ry, rz`` of the
    tool frame in the instrument frame, rad, in robocal's pose convention
    (``R = Rz(rz) Ry(ry) Rx(rx)``, :func:`robocal.kinematics.frames.pose_to_matrix`).
    Orientation residuals are rotation vectors ``log(R_measured R_predicted^T)``
    (world frame, rad); in the least-squares problem they are weighted by
    ``rotation_weight`` mm per rad against the position residuals (default 100:
    1 mrad of orientation error counts as 0.1 mm, roughly a tracker's 6-DoF probe
    accuracy ratio). Unknowns: the instrument frame (robot ``base``) and the tool
    frame (``tool``, all six for a general chain).

    Parameters
    ----------
    rotation_weight : float
        mm per rad; positive.
    """

    kind = "pose"
    n_values = 6
    columns = ("x", "y", "z", "rx", "ry", "rz")
    robot_groups = ("base", "tool")
    description = "tool x, y, z (mm) and orientation rx, ry, rz in the instrument frame"
    needs_frames = True

    def __init__(self, rotation_weight: float = 100.0):
        w = float(rotation_weight)
        if not np.isfinite(w) or w <= 0:
            raise DataError(f"rotation_weight must be a positive number (mm per rad), got {rotation_weight!r}.")
        self.rotation_weight = w

    @staticmethod
    def _pose(p: np.ndarray, R: np.ndarray) -> np.ndarray:
        from ..kinematics.frames import matrix_to_pose

        T = np.zeros(R.shape[:-2] + (4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = p
        T[..., 3, 3] = 1.0
        return matrix_to_pose(T)

    @staticmethod
    def _R(y: np.ndarray) -> np.ndarray:
        from ..kinematics.frames import pose_to_matrix

        return pose_to_matrix(np.concatenate([np.zeros(y.shape[:-1] + (3,)), y[..., 3:6]], axis=-1))[..., :3, :3]

    def from_frames(self, frames, extras, groups=None):
        frames = np.asarray(frames, float)
        return self._pose(frames[..., :3, 3], frames[..., :3, :3])

    def from_positions(self, positions, extras, groups=None):
        raise DataError("the pose measurement needs tool frames, not only positions; calibrate a general chain "
                        "(parameterization='chain').")

    def predict(self, robot, q, extras=None, groups=None):
        return self.from_frames(robot.fk(q), None)

    def values_from_chain(self, chain, extras, sidx):
        return self._pose(chain.position, chain.R)

    def difference(self, y, pred):
        y, pred = np.asarray(y, float), np.asarray(pred, float)
        rot = _rotvec(self._R(y) @ np.swapaxes(self._R(pred), -1, -2))
        return np.concatenate([y[..., :3] - pred[..., :3], rot], axis=-1)

    def residual_vector(self, pred, y):
        d = -self.difference(y, pred)  # predicted minus measured
        d[..., 3:] *= self.rotation_weight
        return d.reshape(*d.shape[:-2], -1)

    def jacobian_t_from_chain(self, chain, extras, sidx, robot_columns, extra_columns):
        if len(extra_columns):
            raise ShapeError(f"measurement {self.kind!r} has no extra parameters; got extra columns {list(extra_columns)}.")
        Jt = chain.jacobian_t(robot_columns, rows="pose").copy()  # (k, 6, M): velocity, world angular velocity
        Jt[:, 3:] *= self.rotation_weight
        return np.ascontiguousarray(Jt.transpose(0, 2, 1)).reshape(Jt.shape[0], -1)

    def jacobian(self, robot, q, extras=None, groups=None):
        chain = robot.chain_frames(q)
        JT = self.jacobian_t_from_chain(chain, extras, None, np.arange(robot.n_params), [])
        return JT.T.reshape(q.shape[0], 6, -1)

    def init_extras_from_frames(self, frames, y, groups=None):
        return np.zeros(0)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "rotation_weight": self.rotation_weight}

    def __repr__(self) -> str:
        return f"PoseMeasurement(rotation_weight={self.rotation_weight:g})"


class MarkersMeasurement(Measurement):
    """Several markers on one tool, each measured in one instrument frame (tracker, camera system).

    Values per sample: ``x1, y1, z1, ..., xm, ym, zm`` (mm), the positions of the
    ``m`` markers in the instrument frame. Unknowns: the instrument frame (robot
    ``base``) and each marker's offset on the flange (extras ``marker<k>_x, _y,
    _z``, mm, in the tool frame); the robot's ``tool`` is redundant with the
    offsets and never identified.

    Parameters
    ----------
    n_markers : int
        Number of markers, at least 1.
    """

    kind = "markers"
    robot_groups = ("base",)
    robot_excluded = ("tool",)
    description = "x, y, z of each marker in the instrument frame, mm"
    needs_frames = True

    def __init__(self, n_markers: int = 3):
        if isinstance(n_markers, bool) or not isinstance(n_markers, (int, np.integer)) or n_markers < 1:
            raise DataError(f"n_markers must be a positive integer, got {n_markers!r}.")
        self.n_markers = int(n_markers)
        self.n_values = 3 * self.n_markers
        self.columns = tuple(f"{c}{k + 1}" for k in range(self.n_markers) for c in "xyz")

    def extra_names(self) -> list[str]:
        return [f"marker{k + 1}_{c}" for k in range(self.n_markers) for c in "xyz"]

    def registration_points(self, y):
        return np.asarray(y, float).reshape(len(y), self.n_markers, 3).mean(axis=1)

    def from_frames(self, frames, extras, groups=None):
        frames = np.asarray(frames, float)
        o = np.asarray(extras, float).reshape(*np.shape(extras)[:-1], self.n_markers, 3)  # (..., m, 3)
        R, p = frames[..., :3, :3], frames[..., :3, 3]  # (..., M, 3, 3), (..., M, 3)
        pts = p[..., None, :] + np.einsum("...mij,...kj->...mki", R, o)
        return pts.reshape(*pts.shape[:-2], -1)

    def from_positions(self, positions, extras, groups=None):
        raise DataError("the markers measurement needs tool frames; calibrate a general chain (parameterization='chain').")

    def predict(self, robot, q, extras=None, groups=None):
        return self.from_frames(robot.fk(q), extras)

    def values_from_chain(self, chain, extras, sidx):
        o = np.asarray(extras, float).reshape(self.n_markers, 3)
        pts = chain.position[:, None, :] + np.einsum("mij,kj->mki", chain.R, o)
        return pts.reshape(pts.shape[0], -1)

    def jacobian_t_from_chain(self, chain, extras, sidx, robot_columns, extra_columns):
        o = np.asarray(extras, float).reshape(self.n_markers, 3)
        R = chain.R  # (M, 3, 3)
        M = R.shape[0]
        rc, ec = np.asarray(robot_columns, np.intp), np.asarray(extra_columns, np.intp)
        JT = np.zeros((rc.size + ec.size, M, self.n_markers, 3))
        if rc.size:
            Jt = chain.jacobian_t(rc, rows="pose")  # (k, 6, M)
            v, w = Jt[:, :3].transpose(0, 2, 1), Jt[:, 3:].transpose(0, 2, 1)  # (k, M, 3)
            for k in range(self.n_markers):
                d = R @ o[k]  # (M, 3): marker arm from the tool point
                JT[: rc.size, :, k] = v + np.cross(w, d[None])
        for j, c in enumerate(ec, start=rc.size):
            k, comp = divmod(int(c), 3)
            JT[j, :, k] = R[:, :, comp]
        return np.ascontiguousarray(JT.reshape(JT.shape[0], -1))

    def jacobian(self, robot, q, extras=None, groups=None):
        chain = robot.chain_frames(q)
        JT = self.jacobian_t_from_chain(chain, extras, None, np.arange(robot.n_params), np.arange(3 * self.n_markers))
        return JT.T.reshape(q.shape[0], self.n_values, -1)

    def init_extras_from_frames(self, frames, y, groups=None):
        """Marker offsets from the registered nominal frames: mean of R^T (y_k - p), mm."""
        frames = np.asarray(frames, float)
        R, p = frames[:, :3, :3], frames[:, :3, 3]
        Y = np.asarray(y, float).reshape(len(y), self.n_markers, 3)
        return np.einsum("mji,mkj->mki", R, Y - p[:, None, :]).mean(axis=0).ravel()

    def to_dict(self) -> dict:
        return {"kind": self.kind, "n_markers": self.n_markers}

    def __repr__(self) -> str:
        return f"MarkersMeasurement(n_markers={self.n_markers})"


def _plane_pole_frame() -> np.ndarray:
    """Columns e1, e2, s: the frame whose third axis s = (1, 1, 1)/sqrt(3) is the pole of the plane angles."""
    s = np.ones(3) / np.sqrt(3.0)
    e1 = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    return np.column_stack([e1, np.cross(s, e1), s])


_PLANE_POLE = _plane_pole_frame()


class PlaneMeasurement(Measurement):
    """Plane contact: the tool point touches one of several planes whose poses are unknown (touch probe).

    Each sample is the tool point pressed against one plane, named by its label
    (``groups``, ``--plane-col``). The value of a sample is the signed distance
    of the predicted tool point ``p`` (robot base frame) to its plane,
    ``n_k . p - d_k`` (mm); the measured value ``y`` is 0 for a contact (give a
    probe's known stand-off, mm, if it has one), so ``fit(q, np.zeros(M), groups=labels)``.

    Unknowns: each plane's unit normal ``n_k`` (two angles) and offset ``d_k`` (mm),
    the measurement's extras ``plane_<label>_a``, ``plane_<label>_b`` (rad) and
    ``plane_<label>_d`` (mm), fitted with the geometry; and the tool point (robot
    ``tool``). The normal is ``n = C (cos b cos a, cos b sin a, sin b)``, ``C`` the
    frame whose pole is the base diagonal ``(1, 1, 1)/sqrt(3)`` (so that neither a
    horizontal table nor a wall along a base axis sits at the angles' pole). The
    robot ``base`` is redundant with the unknown planes and never identified.

    What contact cannot see, against a tracker: any frame outside the robot (the
    base is excluded; the joint-1 rotation and offset along its axis, DH
    ``theta1`` and ``d1``, merge with the planes, where a tracker merges them with
    its instrument frame: the identifiability test fixes and names them), and the
    length scale: scaling every length of the robot (and each plane's offset)
    keeps every contact on its plane, so the residuals scale with it and a free
    least-squares fit shrinks the robot toward a point. One length must be known:
    fit with ``identify=PlaneMeasurement.geometry_names(robot)``, every joint
    parameter but :meth:`scale_reference` (held at nominal; ``robocal calibrate
    --measurement plane`` does this). As for a tracker on the DH path, the last
    joint's ``theta6, d6, a6, alpha6`` merge with the tool point.

    A sample whose label is not one of ``planes`` (or with no labels at all, as
    in :meth:`~robocal.calibrate.GeometricCalibrator.predict_nominal`) is taken
    to touch the plane nearest to its predicted tool point.

    Parameters
    ----------
    planes : sequence of labels or int
        Plane labels (first-seen order of ``groups``); an int K names them 1..K.
    initial : array_like, shape (K, 3), optional
        Starting planes ``a, b`` (rad), ``d`` (mm) per plane, used where the labels
        of the samples are not given (the "before" reference). :meth:`from_samples`
        fits them to the nominal tool points.
    """

    kind = "plane"
    n_values = 1
    columns = ("contact",)
    robot_groups = ("tool",)
    robot_excluded = ("base",)
    description = "signed distance of the tool point to its plane (0 at contact), mm, with the plane label per sample"

    def __init__(self, planes=None, initial=None):
        if planes is None:
            planes = []
        if isinstance(planes, (int, np.integer)) and not isinstance(planes, bool):
            planes = list(range(1, int(planes) + 1))
        self.planes = [_label(p) for p in planes]
        if len(set(self.planes)) != len(self.planes):
            raise DataError(f"plane labels must be distinct, got {self.planes}.")
        if initial is not None:
            initial = np.asarray(initial, float).reshape(-1, 3) if np.size(initial) else np.zeros((0, 3))
            if initial.shape != (len(self.planes), 3) or not np.isfinite(initial).all():
                raise ShapeError(f"initial must give a, b (rad), d (mm) of each of the {len(self.planes)} planes, "
                                 f"shape ({len(self.planes)}, 3), finite; got shape {initial.shape}.")
        self.initial = initial

    @classmethod
    def from_samples(cls, robot, q, groups, y=None) -> "PlaneMeasurement":
        """The planes of labelled contacts: labels in first-seen order, starting planes fitted to the nominal
        tool points of ``robot`` at ``q`` (M, n) (least-squares plane per label)."""
        g = np.asarray(groups)
        labels = list(dict.fromkeys(_label(x) for x in g.tolist()))
        m = cls(labels)
        p = np.asarray(robot.position(np.asarray(q, float)), float).reshape(-1, 3)
        m.initial = m.init_extras(p, np.zeros(len(p)) if y is None else y, g).reshape(-1, 3)
        return m

    @classmethod
    def from_normals(cls, normals, d, planes=None) -> "PlaneMeasurement":
        """The measurement of planes ``n_k . p = d_k`` given by their normals (K, 3) and offsets (K,) mm (robot
        base frame); labels ``planes`` (default 1..K). Its ``initial`` holds them (the extras: ``initial.ravel()``)."""
        n = np.atleast_2d(np.asarray(normals, float))
        dd = np.atleast_1d(np.asarray(d, float))
        if n.ndim != 2 or n.shape[1] != 3 or dd.shape != (n.shape[0],) or not np.isfinite(n).all() \
                or not np.isfinite(dd).all():
            raise ShapeError(f"planes need a normal (nx, ny, nz) and an offset d (mm) each: normals of shape (K, 3) "
                             f"and d of shape (K,), finite; got {n.shape} and {dd.shape}.")
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm < 1e-9):
            raise DataError("a plane normal is zero; give each plane's normal direction (nx, ny, nz).")
        m = cls(n.shape[0] if planes is None else planes)
        if len(m.planes) != n.shape[0]:
            raise ShapeError(f"{len(m.planes)} plane labels for {n.shape[0]} planes.")
        m.initial = np.column_stack([cls.angles(n / norm[:, None]), dd / norm])
        return m

    @staticmethod
    def contact_poses(robot, q, extras, *, max_distance: float = 150.0):
        """Configurations moved onto the planes: each of ``q`` (M, n) whose tool point lies within
        ``max_distance`` mm of a plane is moved onto its nearest plane by damped least-squares IK
        (:func:`robocal.kinematics.ik.ik_dls`, position only); those that converge are returned.

        Returns
        -------
        q : ndarray, shape (m, n)
            Contact configurations of ``robot``.
        plane : ndarray of int, shape (m,)
            Index of the plane each touches.
        """
        from ..kinematics.ik import ik_dls

        q = np.asarray(q, float)
        e = np.asarray(extras, float)
        N = PlaneMeasurement.normals(e)
        d = e.reshape(-1, 3)[:, 2]
        p = np.asarray(robot.position(q), float)
        s = p @ N.T - d
        k = np.argmin(np.abs(s), axis=1)
        near = np.flatnonzero(np.abs(s[np.arange(len(q)), k]) <= float(max_distance))
        if not near.size:
            return np.zeros((0, q.shape[1])), np.zeros(0, int)
        tgt = p[near] - s[near, k[near]][:, None] * N[k[near]]
        qc, ok = ik_dls(robot, tgt, q0=q[near], position_only=True)
        return qc[ok], k[near][ok]

    # ------------------------------------------------------------ the length scale
    @staticmethod
    def scale_reference(robot) -> str:
        """The joint length contact holds at nominal as its length scale.

        Scaling every length of the robot (and every plane's offset) leaves each
        contact on its plane, so contact alone has no length scale (and a free fit
        shrinks the robot toward a point). One length must be known: by default
        the longest nominal joint length beyond the first joint (whose offset
        along its axis the planes absorb anyway).

        Returns
        -------
        str
            A name of ``robot.param_names()``.
        """
        from ..kinematics.layout import serial_layout

        lay = getattr(robot, "layout", None) or serial_layout(robot)
        vals = np.asarray(robot.param_vector(), float)
        first = lay.groups[0]
        best, name = -1.0, None
        for i, (nm, g, u) in enumerate(zip(lay.names, lay.groups, lay.units)):
            if g in ("base", "tool", "physics") or g == first or u != "mm":
                continue
            if abs(vals[i]) > best:
                best, name = abs(vals[i]), nm
        if name is None or best <= 0:
            raise DataError(f"robot {getattr(robot, 'name', '')!r} has no nonzero joint length beyond the first "
                            "joint to hold as the length scale of a plane-contact calibration.")
        return name

    @classmethod
    def geometry_names(cls, robot, reference=None) -> list[str]:
        """The joint geometry a plane-contact fit identifies: every joint parameter but the length scale
        (:meth:`scale_reference`, or ``reference``); ``GeometricCalibrator(identify=...)``."""
        from ..kinematics.layout import serial_layout

        lay = getattr(robot, "layout", None) or serial_layout(robot)
        ref = cls.scale_reference(robot) if reference is None else str(reference)
        if ref not in lay.names:
            raise UnknownNameError(f"scale reference {ref!r} is not a parameter of the robot; choose one of "
                                   f"{', '.join(lay.names)}.")
        return [nm for nm, g in zip(lay.names, lay.groups) if g not in ("base", "tool", "physics") and nm != ref]

    # ------------------------------------------------------------ planes
    def extra_names(self) -> list[str]:
        return [f"plane_{k}_{c}" for k in self.planes for c in "abd"]

    def extra_is_length(self) -> np.ndarray:
        return np.tile([False, False, True], len(self.planes))

    @staticmethod
    def normals(extras) -> np.ndarray:
        """Unit normals (..., K, 3) of extras (..., 3K) (base frame)."""
        e = np.asarray(extras, float)
        e = e.reshape(*e.shape[:-1], -1, 3)
        a, b = e[..., 0], e[..., 1]
        u = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], axis=-1)
        return u @ _PLANE_POLE.T

    @staticmethod
    def angles(n) -> np.ndarray:
        """Angles ``a, b`` (rad) (..., 2) of unit normals (..., 3)."""
        u = np.asarray(n, float) @ _PLANE_POLE
        return np.stack([np.arctan2(u[..., 1], u[..., 0]), np.arcsin(np.clip(u[..., 2], -1.0, 1.0))], axis=-1)

    def plane_table(self, extras) -> dict:
        """Label -> {"normal": [nx, ny, nz], "d_mm": d} of extras (3K,)."""
        e = np.asarray(extras, float)
        N = self.normals(e)
        d = e.reshape(-1, 3)[:, 2]
        return {k: {"normal": N[i].tolist(), "d_mm": float(d[i])} for i, k in enumerate(self.planes)}

    def session_index(self, groups, M):
        """Plane index per sample (-1: no or unknown label: the nearest plane), shape (M,)."""
        if groups is None or not self.planes:
            return np.full(M, -1)
        g = np.asarray(groups)
        if g.shape != (M,):
            raise ShapeError(f"groups (the plane label per sample, --plane-col) must have shape ({M},), got {g.shape}.")
        lookup = {s: i for i, s in enumerate(self.planes)}
        return np.array([lookup.get(_label(x), -1) for x in g.tolist()], dtype=int)

    def _need_planes(self):
        if not self.planes:
            raise DataError("measurement='plane' needs its plane labels: pass "
                            "measurement=PlaneMeasurement.from_samples(robot, q, plane_labels) (or "
                            "PlaneMeasurement(planes=[...])) and fit(q, y, groups=plane_labels); on the command line "
                            "--measurement plane --plane-col COL.")

    @staticmethod
    def _pick(s, sidx):
        """Per-sample distances (..., M) and plane indices (..., M) from the distances to every plane
        (..., M, K) and the labelled plane index (M,) (-1: the nearest plane)."""
        k = np.where(sidx >= 0, sidx, np.argmin(np.abs(s), axis=-1))
        return np.take_along_axis(s, k[..., None], axis=-1)[..., 0], k

    def from_positions(self, positions, extras, groups=None):
        self._need_planes()
        positions = np.asarray(positions, float)
        extras = np.asarray(extras, float)
        M = positions.shape[-2]
        sidx = self.session_index(groups, M)
        N = self.normals(extras)  # (..., K, 3)
        d = extras.reshape(*extras.shape[:-1], -1, 3)[..., 2]  # (..., K)
        s = np.einsum("...mi,...ki->...mk", positions, N) - d[..., None, :]
        return self._pick(s, sidx)[0][..., None]

    def values_from_chain(self, chain, extras, sidx):
        self._need_planes()
        N = self.normals(extras)
        d = np.asarray(extras, float).reshape(-1, 3)[:, 2]
        s = (N @ chain.p).T - d  # (M, K)
        return self._pick(s, np.asarray(sidx))[0][:, None]

    def jacobian_t_from_chain(self, chain, extras, sidx, robot_columns, extra_columns):
        self._need_planes()
        e = np.asarray(extras, float).reshape(-1, 3)
        N = self.normals(extras)
        s = (N @ chain.p).T - e[:, 2]
        _, k = self._pick(s, np.asarray(sidx))
        rc, ec = np.asarray(robot_columns, np.intp), np.asarray(extra_columns, np.intp)
        M = k.size
        JT = np.zeros((rc.size + ec.size, M))
        if rc.size:
            JT[: rc.size] = chain.jacobian_dot(np.ascontiguousarray(N[k].T), rc)  # n_k . dp/dparam
        p = chain.p  # (3, M)
        for j, c in enumerate(ec, start=rc.size):
            pl, comp = divmod(int(c), 3)
            on = k == pl
            a, b = e[pl, 0], e[pl, 1]
            if comp == 0:
                dn = _PLANE_POLE @ np.array([-np.cos(b) * np.sin(a), np.cos(b) * np.cos(a), 0.0])
            elif comp == 1:
                dn = _PLANE_POLE @ np.array([-np.sin(b) * np.cos(a), -np.sin(b) * np.sin(a), np.cos(b)])
            else:
                JT[j, on] = -1.0
                continue
            JT[j, on] = dn @ p[:, on]
        return JT

    def jacobian(self, robot, q, extras=None, groups=None):
        extras = np.asarray(extras, float)
        chain = robot.chain_frames(q)
        M = chain.p.shape[1]
        JT = self.jacobian_t_from_chain(chain, extras, self.session_index(groups, M),
                                        np.arange(robot.n_params), np.arange(len(self.extra_names())))
        return JT.T[:, None, :]

    def init_extras(self, positions, y, groups=None):
        """Least-squares plane of the tool points of each label (normal: the smallest principal axis; ``d`` from
        the measured stand-off ``y``); without labels the ``initial`` planes."""
        self._need_planes()
        p = np.asarray(positions, float).reshape(-1, 3)
        yy = np.zeros(len(p)) if y is None else np.asarray(y, float).reshape(-1)
        idx = self.session_index(groups, len(p))
        if groups is None:
            if self.initial is None:
                raise DataError("the plane measurement needs the plane label of each sample (groups=, --plane-col) to "
                                "start its planes; pass groups or build it with PlaneMeasurement.from_samples.")
            return np.asarray(self.initial, float).ravel().copy()
        out = np.zeros((len(self.planes), 3))
        for i, lab in enumerate(self.planes):
            on = idx == i
            if on.sum() < 3:
                if self.initial is not None:
                    out[i] = self.initial[i]
                    continue
                raise DataError(f"plane {lab!r} has {int(on.sum())} contact(s); a plane needs at least 3 (several "
                                "times that, spread over the plane, is advisable).")
            c = p[on].mean(axis=0)
            n = np.linalg.svd(p[on] - c, full_matrices=False)[2][-1]
            d = float(np.mean(p[on] @ n - yy[on]))
            if d < 0:
                n, d = -n, -d
            out[i, :2] = self.angles(n)
            out[i, 2] = d
        return out.ravel()

    def to_dict(self) -> dict:
        return {"kind": self.kind, "planes": list(self.planes),
                "initial": None if self.initial is None else np.asarray(self.initial, float).tolist()}

    def __repr__(self) -> str:
        return f"PlaneMeasurement(planes={self.planes})"


MEASUREMENTS = {
    "position": PositionMeasurement,
    "distance": DistanceMeasurement,
    "base_position": BasePositionMeasurement,
    "pose": PoseMeasurement,
    "markers": MarkersMeasurement,
    "plane": PlaneMeasurement,
}


def get_measurement(kind, **kwargs) -> Measurement:
    """Return a measurement model by name (or pass an instance through).

    Raises
    ------
    UnknownNameError
        ``kind`` is not one of ``MEASUREMENTS``.
    """
    if isinstance(kind, Measurement):
        return kind
    try:
        cls = MEASUREMENTS[str(kind)]
    except KeyError:
        raise UnknownNameError(
            f"unknown measurement kind {kind!r}; choose one of {', '.join(MEASUREMENTS)}."
        ) from None
    return cls(**kwargs)
