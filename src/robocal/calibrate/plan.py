"""Measurement pose planning: choose the configurations to measure (D-optimal or max-min singular value).

A calibration engineer pays for every measured pose. :func:`plan_poses` picks
``n`` joint configurations out of a candidate set so that the identification
Jacobian of the chosen poses is as well conditioned as possible, for the
measurement model and the parameter set the calibrator would identify:

* **candidates**: sampled in the joint limits (:func:`robocal.simulate.sample_joints`,
  Latin hypercube) or given; the Delta's are drawn in its task workspace and
  solved by its closed-form IK, the way its calibration data are taken.
  Optionally only those whose nominal tool point lies in a Cartesian box, and
  within an instrument's range and field of view (:class:`Instrument`);
* **Jacobian**: the measurement model's analytic rows ``meas.jacobian(robot, q,
  extras, groups)`` (``(M, k, n_params)``, k values per pose) on the columns of
  the parameters that are identifiable from the candidate set (the
  calibrator's own candidate list and priority-ordered rank test:
  :meth:`SerialProblem.identifiability` of :meth:`GeometricCalibrator.problem`;
  :meth:`DeltaCalibrator.identifiable` and :meth:`DeltaRobot.error_jacobian`
  for the Delta). Each column is divided by its RMS over the candidates (per
  pose), so lengths and angles weigh alike and a random pose adds about 1 to
  every diagonal entry of the information matrix; the scale is fixed by the
  candidate set, so criteria of different pose sets compare directly;
* **criteria** of the chosen scaled rows ``J`` (``n k`` by ``p``): ``"D"``,
  ``log det(J^T J)`` (D-optimality), and ``"O1"``, the smallest singular value
  of ``J`` (the weakest direction in parameter space; Borm and Menq call the
  minimum singular value O3, the issue and this module O1), and ``"I"``,
  ``trace(M A^-1)`` minimised (I-optimality: ``rms_gain`` squared, the
  first-order mean squared model error over the candidate poses; its greedy
  and exchange gains come from the Woodbury identity, for every candidate at
  once, like D's);
* **algorithm**: a greedy start (add the candidate that most increases the
  criterion; for D the gain of pose i is ``log det(I_k + J_i A^-1 J_i^T)`` by
  the matrix determinant lemma, for every candidate at once with numpy), then
  exchange refinement (for each chosen pose in turn, remove it and add the best
  candidate if that improves the criterion; sweeps until none does). O1 has no
  determinant lemma: until the chosen rows have full rank it starts like D,
  then each step evaluates the exact smallest eigenvalue of ``A + J_i^T J_i``
  on a shortlist of candidates (the best by the first-order gain along the
  weakest eigenvectors and by the D gain); exchange steps likewise.

With a physical model (``GeometricCalibrator(..., compliance=True)``, backlash,
thermal growth) the rows are those of the joint geometric + physical fit under
the payload (temperature) the poses will be measured at (``payload_kg=``), and
``criterion="I"`` can aim at another condition (``target_payload_kg=``): its
``M`` is then the information of the targets under that payload, so the plan
minimises the first-order error of the model's prediction at the load it will
carry (seed 004: 1500 poses measured at 60 kg, planned for 120 kg, predict the
120 kg errors with zero samples there to 0.079 mm against 0.126 mm for the
seed's Latin-hypercube poses; docs/results/heavy_load.md). ``targets=`` gives
the configurations where the model must be accurate, when they are not the
candidates.

``rms_gain`` (:attr:`PosePlan.values`) predicts, to first order, the RMS model
error over the candidate poses per mm of measurement noise; ``bench/planning.py``
checks it against calibrations of digital twins and compares planned with
random poses (docs/results/planning.md: against Latin-hypercube poses from the
same joint space as the held-out ones, planned poses are worth about 1.0 to 1.7
times as many random ones, largest near the minimum number of poses (I-optimal
1.74x, D-optimal 1.63x at the IRB 120's minimum of 11), and no selection from
the candidates can be worth more than ``max leverage / p`` times to first order).

Units: mm and radians inside; :func:`write_plan` writes revolute joints in
degrees (as :func:`robocal.simulate.simulate_dataset` does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import DataError, ParameterError, ShapeError
from ..validation import check_2d, check_finite, check_seed

__all__ = ["plan_poses", "PosePlan", "Instrument", "write_plan", "pose_criteria", "CRITERIA"]

#: the criteria :func:`plan_poses` optimises: D-optimality, the smallest singular value, and I-optimality (the
#: first-order mean squared model error over the candidate poses, ``rms_gain`` squared, minimised)
CRITERIA = ("D", "O1", "I")

#: Tikhonov term (scaled units: one random pose adds about 1 per diagonal entry) that makes the
#: information matrix of fewer poses than parameters invertible during the greedy start
_EPS = 1e-8


# ============================================================================ instrument
@dataclass(frozen=True)
class Instrument:
    """Where the instrument stands and what it can see.

    Parameters
    ----------
    position : array_like, shape (3,)
        Instrument position in the robot's frame (the frame of ``robot.position(q)``,
        its base applied), mm. For ``measurement="distance"`` it is also the
        draw-wire sensor's fixed point ``Pd`` (unless ``extras`` give one).
    min_range_mm, max_range_mm : float
        Distance range of the tool point from ``position``, mm.
    direction : array_like, shape (3,), optional
        Viewing direction (any length); with ``half_angle_deg`` the field of view
        is the cone of that half-angle about it.
    half_angle_deg : float, optional
        Half-angle of the field of view, degrees (0, 180].
    """

    position: tuple
    min_range_mm: float = 0.0
    max_range_mm: float = float("inf")
    direction: tuple | None = None
    half_angle_deg: float | None = None

    def __post_init__(self):
        p = np.asarray(self.position, float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ShapeError(f"instrument position must be a finite point (x, y, z) in mm, shape (3,); "
                             f"got {self.position!r}.")
        object.__setattr__(self, "position", tuple(float(v) for v in p))
        lo, hi = float(self.min_range_mm), float(self.max_range_mm)
        if not (np.isfinite(lo) and lo >= 0 and hi > lo) or np.isnan(hi):
            raise DataError(f"instrument range must satisfy 0 <= min_range_mm < max_range_mm; got "
                            f"min_range_mm={self.min_range_mm!r}, max_range_mm={self.max_range_mm!r}.")
        object.__setattr__(self, "min_range_mm", lo)
        object.__setattr__(self, "max_range_mm", hi)
        if (self.direction is None) != (self.half_angle_deg is None):
            raise DataError("the instrument's field of view needs both direction (a viewing direction (dx, dy, dz)) "
                            "and half_angle_deg (its half-angle); give both or neither.")
        if self.direction is not None:
            d = np.asarray(self.direction, float)
            if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
                raise DataError(f"instrument direction must be a non-zero vector (dx, dy, dz); got {self.direction!r}.")
            a = float(self.half_angle_deg)
            if not 0 < a <= 180:
                raise DataError(f"instrument half_angle_deg must lie in (0, 180] degrees; got {self.half_angle_deg!r}.")
            object.__setattr__(self, "direction", tuple(float(v) for v in d / np.linalg.norm(d)))
            object.__setattr__(self, "half_angle_deg", a)

    @classmethod
    def coerce(cls, value) -> "Instrument | None":
        """An :class:`Instrument`, from itself, a dict of its fields, a position (3,), or None."""
        if value is None or isinstance(value, Instrument):
            return value
        if isinstance(value, dict):
            unknown = set(value) - {"position", "min_range_mm", "max_range_mm", "direction", "half_angle_deg"}
            if unknown:
                raise DataError(f"instrument has unknown key(s) {sorted(unknown)}; use position, min_range_mm, "
                                "max_range_mm, direction, half_angle_deg.")
            if "position" not in value:
                raise DataError("instrument needs a position (x, y, z) in mm.")
            return cls(**value)
        return cls(position=value)

    def contains(self, points) -> np.ndarray:
        """Boolean mask (M,): tool points (M, 3) mm within range and field of view."""
        d = np.asarray(points, float) - np.asarray(self.position)
        r = np.linalg.norm(d, axis=1)
        ok = (r >= self.min_range_mm) & (r <= self.max_range_mm)
        if self.direction is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                c = (d @ np.asarray(self.direction)) / r
            ok &= np.where(r > 0, c >= np.cos(np.deg2rad(self.half_angle_deg)) - 1e-12, False)
        return ok

    def to_dict(self) -> dict:
        return {"position": list(self.position), "min_range_mm": self.min_range_mm,
                "max_range_mm": self.max_range_mm if np.isfinite(self.max_range_mm) else None,
                "direction": None if self.direction is None else list(self.direction),
                "half_angle_deg": self.half_angle_deg}


# ============================================================================ the plan
@dataclass
class PosePlan:
    """The chosen measurement poses and how observable they make the parameters.

    Attributes
    ----------
    q : ndarray, shape (n, n_joints)
        Chosen joint configurations (rad for revolute joints, mm for prismatic;
        the Delta's actuation angles, rad), in the order chosen.
    index : ndarray of int, shape (n,)
        Rows of ``candidates`` chosen.
    positions : ndarray, shape (n, 3)
        Nominal tool (platform) points of the chosen poses in the robot's frame, mm.
    criterion : {"D", "O1", "I"}
        The criterion optimised.
    values : dict
        Criteria of the chosen poses: ``"D"`` (log det of the scaled
        information matrix), ``"O1"`` (smallest singular value of the scaled
        Jacobian), ``"condition_number"`` (largest / smallest singular value)
        and ``"rms_gain"``: ``sqrt(trace(M A^-1))`` with ``A`` the chosen
        poses' information and ``M`` the mean information of one feasible
        candidate (or target), the first-order RMS error of the calibrated
        model over the candidate (target) poses per unit of measurement noise (a tracker noise of
        0.02 mm per coordinate and ``rms_gain`` 0.75 predict a model error of
        0.015 mm RMS; independent of the column scale).
    greedy_values : dict
        The same after the greedy start alone (before exchange).
    random_values : dict
        Mean criteria of ``n_random`` random draws of ``n`` feasible candidates.
    parameters : list of str
        Parameters the plan makes observable (the identifiable candidates).
    fixed : list of str
        Candidate parameters the candidate set cannot identify (left out).
    scale : ndarray, shape (p,)
        Column scale (RMS per pose over the feasible candidates; mm per mm or per rad).
    candidate_information : ndarray, shape (p, p)
        ``M``: mean scaled information ``J_c^T J_c`` of one feasible candidate
        (of one of ``targets``, under the target conditions, when given).
    leverage : ndarray, shape (n,)
        ``trace(J_i A^-1 J_i^T)`` per chosen pose (sums to p): its share of the
        information; a pose with a high leverage is the one to re-measure if in doubt.
    candidates : ndarray, shape (C, n_joints)
        Every candidate (rad / mm), feasible or not.
    feasible : ndarray of bool, shape (C,)
        Candidates within the box and the instrument's range and field of view.
    measurement : str
    n_values : int
        Values per pose of the measurement (3 for positions).
    joint_columns : list of str
        File column names of the joints (``q1..qn``; ``a1..a3`` for the Delta).
    revolute : ndarray of bool, shape (n_joints,)
    n_swaps, n_sweeps : int
        Exchanges made and sweeps run by the refinement.
    history : list of float
        Criterion after the greedy start and after each exchange sweep.
    time_s : float
        Wall time of :func:`plan_poses` (candidates, Jacobian, greedy, exchange).
    settings : dict
        The arguments, for the record (JSON-able).
    """

    q: np.ndarray
    index: np.ndarray
    positions: np.ndarray
    criterion: str
    values: dict
    greedy_values: dict
    random_values: dict
    parameters: list
    fixed: list
    scale: np.ndarray
    candidate_information: np.ndarray
    leverage: np.ndarray
    candidates: np.ndarray
    feasible: np.ndarray
    measurement: str
    n_values: int
    joint_columns: list
    revolute: np.ndarray
    n_swaps: int
    n_sweeps: int
    history: list
    time_s: float
    settings: dict = field(default_factory=dict)
    _model: object = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    def rows(self, q) -> np.ndarray:
        """Scaled identification rows of poses on this plan's parameters, shape (M, k, p).

        Parameters
        ----------
        q : array_like, shape (M, n_joints)
            Joint configurations (rad / mm).
        """
        return self._model.scaled_rows(self._model.check_q(q))

    def criteria(self, q) -> dict:
        """:attr:`values` of other poses (e.g. a random plan to compare with), on this plan's parameters and scale.

        Parameters
        ----------
        q : array_like, shape (M, n_joints)
            Joint configurations (rad / mm).
        """
        return pose_criteria(self.rows(q), self.candidate_information)

    def summary(self) -> dict:
        """JSON-able record of the plan (what :func:`write_plan` stores beside the CSV)."""
        from .. import __version__

        return {"format": "robocal.PosePlan", "version": 1, "robocal_version": __version__,
                "criterion": self.criterion, "n": self.n, "values": self.values,
                "greedy_values": self.greedy_values, "random_values": self.random_values,
                "measurement": self.measurement, "n_values": self.n_values,
                "parameters": list(self.parameters), "fixed": list(self.fixed),
                "n_parameters": len(self.parameters), "min_poses": int(np.ceil(len(self.parameters) / self.n_values)),
                "scale": self.scale.tolist(), "n_candidates": int(len(self.candidates)),
                "n_feasible": int(self.feasible.sum()), "n_swaps": self.n_swaps, "n_sweeps": self.n_sweeps,
                "history": self.history, "time_s": self.time_s, "columns": self.columns(),
                "angle_unit": "deg", "settings": self.settings}

    def columns(self) -> list[str]:
        """Column names of :func:`write_plan`'s CSV."""
        return list(self.joint_columns) + ["x_nom", "y_nom", "z_nom", "leverage"]

    def table(self) -> np.ndarray:
        """The CSV's rows: joints (deg for revolute joints, mm for prismatic), nominal point (mm), leverage."""
        qout = np.where(self.revolute, np.rad2deg(self.q), self.q)
        return np.column_stack([qout, self.positions, self.leverage])


def pose_criteria(J, M=None) -> dict:
    """Observability criteria of scaled identification rows.

    Parameters
    ----------
    J : array_like, shape (P, k, p) or (P * k, p)
        Column-scaled Jacobian rows of P poses.
    M : array_like, shape (p, p), optional
        Mean information of one pose of the region predicted (e.g.
        :attr:`PosePlan.candidate_information`); adds ``"rms_gain"``.

    Returns
    -------
    dict
        ``"D"``: ``log det(J^T J)`` (``-inf`` when rank deficient), ``"O1"``: the
        smallest singular value of J, ``"condition_number"``: largest over
        smallest singular value (``inf`` when rank deficient) and, with ``M``,
        ``"rms_gain"``: ``sqrt(trace(M (J^T J)^-1))`` (``inf`` when rank deficient).
    """
    J = np.asarray(J, float)
    J = J.reshape(-1, J.shape[-1])
    return _criteria_of(J.T @ J, None if M is None else np.asarray(M, float))


def _criteria_of(A: np.ndarray, M: np.ndarray | None = None) -> dict:
    w = np.linalg.eigvalsh(A)
    lmin, lmax = float(w[0]), float(w[-1])
    tiny = 1e-12 * max(lmax, 1e-300)
    sign, ld = np.linalg.slogdet(A)
    full = lmin > tiny and sign > 0
    out = {"D": float(ld) if full else float("-inf"),
           "O1": float(np.sqrt(max(lmin, 0.0))) if full else 0.0,
           "condition_number": float(np.sqrt(lmax / lmin)) if full else float("inf")}
    if M is not None:
        out["rms_gain"] = float(np.sqrt(max(np.trace(np.linalg.solve(A, M)), 0.0))) if full else float("inf")
    return out


# ============================================================================ the Jacobian models
class _SerialModel:
    """Scaled identification rows of a serial chain for a GeometricCalibrator's setup."""

    kind = "serial"

    def __init__(self, cal, measurement, extras, instrument):
        from ..measure.models import MEASUREMENTS
        from ..validation import validate_params

        if measurement is not None and measurement != cal.measurement:
            from sklearn.base import clone

            cal = clone(cal).set_params(measurement=measurement)
        validate_params(cal)
        self.cal = cal
        m = cal.measurement
        kind = m if isinstance(m, str) else getattr(m, "kind", None)
        if isinstance(m, str) and m not in MEASUREMENTS:
            raise DataError(f"unknown measurement kind {m!r}; choose one of {', '.join(MEASUREMENTS)}.")
        # the problem GeometricCalibrator.fit poses for these hyperparameters (one session)
        self.groups = None
        sessions = np.array(["planned"]) if kind == "distance" and cal.session_offsets else None
        self.problem = prob = cal.problem(sessions)
        meas = prob.measurement
        self.meas = meas
        self.kind_name = meas.kind
        fitted = hasattr(cal, "theta_")
        # linearised at the nominal geometry, where GeometricCalibrator.fit runs its identifiability test (at an
        # estimate, parameters redundant to first order look barely identifiable); a fitted calibrator gives the
        # measurement's own parameters (fixed point, marker offsets)
        # physics (compliance under gravity and payload, backlash, thermal growth): the rows of the model the fit
        # identifies, under the conditions the poses are measured at (``set_conditions``)
        self.physics = prob.has_physics
        self._phys = prob.robot if self.physics else None
        self.nominal = prob.robot.geometric() if self.physics else prob.robot
        self.robot = self.nominal
        names = prob.names
        D = prob.D
        self.extras = self._extras(meas, extras, instrument, cal.theta_[D:] if fitted and
                                   len(cal.theta_) == len(names) else None)
        self.all_names = names
        self.cand = prob.candidates
        self.target_robot = None
        self.n_values = int(meas.n_values)
        self.n_joints = int(self.nominal.n_joints)
        self.revolute = np.asarray(getattr(self.nominal, "revolute", np.ones(self.n_joints, bool)), bool)
        self.joint_columns = [f"q{i + 1}" for i in range(self.n_joints)]
        self.cols = None
        self.scale = None

    @staticmethod
    def _extras(meas, extras, instrument, fitted) -> np.ndarray:
        names = meas.extra_names()
        if not names:
            return np.zeros(0)
        if extras is not None:
            if isinstance(extras, dict):
                missing = [k for k in names if k not in extras]
                if missing:
                    raise DataError(f"extras is missing {missing}; the {meas.kind!r} measurement needs "
                                    f"{', '.join(names)}.")
                return np.array([float(extras[k]) for k in names])
            e = np.asarray(extras, float)
            if e.shape != (len(names),):
                raise ShapeError(f"extras must give {', '.join(names)} (shape ({len(names)},)); got shape {e.shape}.")
            return check_finite(e, "extras")
        if fitted is not None:
            return np.asarray(fitted, float)
        if meas.kind == "distance" and instrument is not None:
            e = np.zeros(len(names))
            e[:3] = instrument.position  # the sensor's fixed point; offsets 0, gain error 0
            return e
        if meas.kind == "distance":
            raise DataError("planning for measurement='distance' needs the draw-wire sensor's fixed point: pass "
                            "instrument=(x, y, z) (mm, robot frame), extras={'pd_x': .., 'pd_y': .., 'pd_z': ..} "
                            "or a fitted calibrator.")
        raise DataError(f"planning for measurement={meas.kind!r} needs the values of {', '.join(names)} (e.g. the "
                        "marker offsets on the tool, mm): pass extras={...} or a fitted calibrator.")

    def sample(self, n, margin, rng) -> np.ndarray:
        from ..simulate import sample_joints

        return sample_joints(self.nominal, n, method="lhs", margin=margin, seed=rng)

    def set_conditions(self, q, payload_kg, temperature, target_payload_kg, target_temperature) -> None:
        """Bind the physics model to the measured conditions (and the targets' conditions).

        ``q`` are the feasible candidates: like the fit, the model's backlash
        settles over 2 % of each joint's torque range over them.
        """
        given = {"payload_kg": payload_kg, "temperature": temperature, "target_payload_kg": target_payload_kg,
                 "target_temperature": target_temperature}
        if not self.physics:
            extra = [k for k, v in given.items() if v is not None]
            if extra:
                raise DataError(f"{', '.join(extra)} given, but this calibrator models no physics (compliance, "
                                "thermal growth): plan for GeometricCalibrator(robot, compliance=True, ...) (or "
                                f"thermal=True), or drop {', '.join(extra)}.")
            return
        cal, rb = self.cal, self._phys
        if rb.has_compliance and payload_kg is None and cal.payload_kg is None:
            raise DataError("this calibrator models joint compliance: give payload_kg=<the payload the poses will be "
                            "measured with, kg> (0 for none; --payload-kg), and target_payload_kg=<the payload the "
                            "model must predict> if that differs.")
        if getattr(rb, "_thermal", False) and temperature is None:
            raise DataError("this calibrator models thermal growth: give temperature=<the temperature the poses will "
                            f"be measured at> (the geometry holds at {rb.reference_temperature:g}), and "
                            "target_temperature=<where the model must predict> if that differs.")
        for k, v in given.items():
            if v is not None and (np.ndim(v) or not np.isfinite(float(v))):
                raise DataError(f"{k} must be one finite number for the planned poses, got {v!r}.")
        m = self.problem.bind(rb, len(q), payload_kg, temperature).settling_over(q)
        self.robot = m
        tp = payload_kg if target_payload_kg is None else target_payload_kg
        tt = temperature if target_temperature is None else target_temperature
        if (tp, tt) != (payload_kg, temperature):
            self.target_robot = self.problem.bind(m, len(q), tp, tt)

    def check_q(self, q, name: str = "candidates") -> np.ndarray:
        from ..validation import check_radians

        a = check_2d(q, name, self.n_joints)
        lim = np.asarray(getattr(self.nominal, "limits", None) if getattr(self.nominal, "limits", None) is not None
                         else np.full((self.n_joints, 2), np.nan), float)
        rev = lim[self.revolute] if self.revolute.any() else np.zeros((0, 2))
        big = np.nanmax(np.abs(rev)) if rev.size and np.isfinite(rev).any() else 0.0
        check_radians(a, name, self.revolute, limit=max(2 * np.pi, big) + 1e-9)  # joints beyond 2 pi
        return a

    def positions(self, q) -> np.ndarray:
        return self.nominal.position(q)

    def identify(self, q) -> tuple[list[str], list[str]]:
        """Identifiable candidate parameters at ``q`` (the calibrator's rank test); sets the columns."""
        if getattr(self.meas, "sessions", ()):
            self.groups = np.full(len(q), "planned")
        J = self.meas.jacobian(self.robot, q, self.extras, self.groups)
        M = len(q)
        dec = self.problem.identifiability(J.reshape(M * self.n_values, -1))
        kept, fixed = dec.kept, dec.fixed
        self.cols = np.asarray(kept, int)
        self.n_tested = len(self.cand)  # GeometricCalibrator.fit wants one value per tested parameter
        return [self.all_names[i] for i in kept], [self.all_names[i] for i in fixed]

    def rows(self, q, target: bool = False) -> np.ndarray:
        groups = None if self.groups is None else np.full(len(q), "planned")
        robot = self.target_robot if target and self.target_robot is not None else self.robot
        return self.meas.jacobian(robot, q, self.extras, groups)[:, :, self.cols]

    def scaled_rows(self, q, target: bool = False) -> np.ndarray:
        return self.rows(q, target) / self.scale


class _DeltaModel:
    """Scaled identification rows of a Delta robot for a DeltaCalibrator's setup."""

    kind = "delta"
    kind_name = "position"

    def __init__(self, cal, measurement):
        from ..validation import validate_params

        if measurement not in (None, "position"):
            raise DataError(f"the Delta calibrator measures platform positions; pass measurement='position' "
                            f"(or leave it out), not {measurement!r}.")
        validate_params(cal)
        self.cal = cal
        self.robot = cal.robot_
        self.n_values = 3
        self.n_joints = 3
        self.revolute = np.ones(3, bool)
        self.joint_columns = ["a1", "a2", "a3"]
        self.errors = None  # the nominal robot, where DeltaCalibrator.identifiable runs its rank test
        self.cols = None
        self.scale = None

    def sample(self, n, margin, rng) -> np.ndarray:
        ws = self.robot.workspace
        lim = self.robot.limits
        lo = lim[:, 0] + margin * (lim[:, 1] - lim[:, 0])
        hi = lim[:, 1] - margin * (lim[:, 1] - lim[:, 0])
        if ws is not None:  # the task workspace, solved by the closed-form IK (as the Delta's data are taken)
            theta, ok = self.robot.ik_reachable(ws.sample(n, seed=rng))
            good = ok.all(axis=1) & np.all((theta >= lo) & (theta <= hi), axis=1)
            return theta[good]
        from ..simulate import sample_joints

        th = sample_joints(self.robot, n, method="lhs", margin=margin, seed=rng)
        _, ok = self.robot.fk_reachable(th)
        return th[np.asarray(ok, bool).reshape(len(th), -1).all(axis=1)]

    def check_q(self, q, name: str = "candidates") -> np.ndarray:
        return check_2d(q, name, 3)

    def positions(self, q) -> np.ndarray:
        return self.robot.fk(q)

    def identify(self, q) -> tuple[list[str], list[str]]:
        from ..kinematics.delta import ERROR_PARAM_NAMES

        free, fixed, _rank = self.cal.identifiable(q)
        self.cols = np.asarray(free, int)
        return [ERROR_PARAM_NAMES[i] for i in free], list(fixed)

    def set_conditions(self, q, payload_kg, temperature, target_payload_kg, target_temperature) -> None:
        extra = [k for k, v in {"payload_kg": payload_kg, "temperature": temperature,
                                "target_payload_kg": target_payload_kg,
                                "target_temperature": target_temperature}.items() if v is not None]
        if extra:
            raise DataError(f"{', '.join(extra)} given, but the Delta calibrator models no physics; drop them.")

    def rows(self, q, target: bool = False) -> np.ndarray:
        return self.robot.error_jacobian(q, self.errors)[:, :, self.cols]

    def scaled_rows(self, q, target: bool = False) -> np.ndarray:
        return self.rows(q) / self.scale


def _model_for(obj, measurement, extras, instrument):
    """The Jacobian model of a calibrator, a robot, or a catalog name / robot file."""
    from .delta import DeltaCalibrator
    from .geometric import GeometricCalibrator
    from ..kinematics.delta import DeltaRobot

    if isinstance(obj, (str, Path)):
        from .. import robots

        obj = robots.get(str(obj))
    if isinstance(obj, DeltaRobot):
        obj = DeltaCalibrator(obj)
    if isinstance(obj, DeltaCalibrator):
        return _DeltaModel(obj, measurement)
    if isinstance(obj, GeometricCalibrator):
        return _SerialModel(obj, measurement, extras, instrument)
    if hasattr(obj, "n_joints") and (hasattr(obj, "param_jacobian") or hasattr(obj, "layout")
                                     or hasattr(obj, "chain") or type(obj).__name__ == "Chain"):
        cal = GeometricCalibrator(obj, measurement="position" if measurement is None else measurement)
        return _SerialModel(cal, None, extras, instrument)
    raise DataError(f"plan_poses needs a GeometricCalibrator, a DeltaCalibrator, a robot (SerialRobot, Chain, "
                    f"ChainRobot, DeltaRobot) or a catalog name; got {type(obj).__name__}.")


# ============================================================================ the algorithm
def _d_gains(Gt: np.ndarray, Ainv: np.ndarray) -> np.ndarray:
    """``log det(I_k + G_i A^-1 G_i^T)`` for every candidate i (matrix determinant lemma).

    ``Gt`` is the scaled rows laid out (k, C, p) (row-major slices per value), ``Ainv`` (p, p); returns (C,).
    """
    k, C, p = Gt.shape
    B = (Gt.reshape(k * C, p) @ Ainv).reshape(k, C, p)
    Q = np.empty((k, k, C))
    for a in range(k):
        for b in range(a, k):
            Q[a, b] = Q[b, a] = np.einsum("cp,cp->c", B[a], Gt[b])
        Q[a, a] += 1.0
    if k == 1:
        return np.log(np.maximum(Q[0, 0], 1e-300))
    if k == 2:
        return np.log(np.maximum(Q[0, 0] * Q[1, 1] - Q[0, 1] * Q[1, 0], 1e-300))
    if k == 3:  # closed form, several times faster than a batched LU of 3 x 3 blocks
        det = (Q[0, 0] * (Q[1, 1] * Q[2, 2] - Q[1, 2] * Q[2, 1])
               - Q[0, 1] * (Q[1, 0] * Q[2, 2] - Q[1, 2] * Q[2, 0])
               + Q[0, 2] * (Q[1, 0] * Q[2, 1] - Q[1, 1] * Q[2, 0]))
        return np.log(np.maximum(det, 1e-300))
    return np.linalg.slogdet(np.moveaxis(Q, 2, 0))[1]


def _i_gains(Gt: np.ndarray, Ainv: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Decrease of ``trace(M A^-1)`` when candidate i is added, for every candidate (Woodbury):
    ``trace(S_i^-1 B_i M B_i^T)`` with ``B_i = G_i A^-1`` and ``S_i = I_k + B_i G_i^T``; (C,)."""
    k, C, p = Gt.shape
    B = (Gt.reshape(k * C, p) @ Ainv).reshape(k, C, p)
    BM = (B.reshape(k * C, p) @ M).reshape(k, C, p)
    S = np.empty((C, k, k))
    W = np.empty((C, k, k))
    for a in range(k):
        for b in range(k):
            S[:, a, b] = np.einsum("cp,cp->c", B[a], Gt[b])
            W[:, a, b] = np.einsum("cp,cp->c", BM[a], B[b])
        S[:, a, a] += 1.0
    return np.einsum("cii->c", np.linalg.solve(S, W))


def _logdet_inv(A: np.ndarray) -> tuple[float, np.ndarray]:
    """log det and inverse of a symmetric positive definite matrix (Cholesky)."""
    L = np.linalg.cholesky(A)
    Linv = np.linalg.inv(L)
    return float(2.0 * np.sum(np.log(np.diag(L)))), Linv.T @ Linv


def _info(G: np.ndarray, idx) -> np.ndarray:
    Gi = G[np.asarray(idx, int)]
    Gi = Gi.reshape(-1, G.shape[2])
    return Gi.T @ Gi


def _shortlist(G, Gt, A, avail, K):
    """Candidates worth an exact O1 evaluation: the best K by each of the first-order gain along
    the weakest eigenvector of A, an inverse-eigenvalue-weighted gain along the three weakest,
    and the D gain."""
    idx = np.flatnonzero(avail)
    if idx.size <= K:
        return idx
    C, k, p = G.shape
    w, V = np.linalg.eigh(A + _EPS * np.eye(p))
    m = min(p, 3)
    proj = (G.reshape(C * k, p) @ V[:, :m]).reshape(C, k, m)
    e = np.sum(proj * proj, axis=1)  # (C, m): energy along each weak direction
    s1 = e[:, 0]
    s2 = e @ (1.0 / np.maximum(w[:m], 1e-12) ** 2)
    s3 = _d_gains(Gt, V @ (V.T / w[:, None]))
    out: set = set()
    for sc in (s1, s2, s3):
        out.update(idx[np.argpartition(-sc[idx], K - 1)[:K]].tolist())
    return np.array(sorted(out), int)


def _best_o1(G, A, cand):
    """Exact smallest eigenvalue of ``A + G_j^T G_j`` for candidates ``cand``; (best j, its value)."""
    if len(cand) == 0:
        return -1, -np.inf
    Gc = G[cand]
    B = A[None] + np.matmul(Gc.transpose(0, 2, 1), Gc)
    lmin = np.linalg.eigvalsh(B)[:, 0]
    j = int(np.argmax(lmin))
    return int(cand[j]), float(lmin[j])


def _lmin(A) -> float:
    return float(np.linalg.eigvalsh(A)[0])


def _greedy(G, n, criterion, K, M=None):
    C, k, p = G.shape
    Gt = np.ascontiguousarray(G.transpose(1, 0, 2))
    chosen: list[int] = []
    avail = np.ones(C, bool)
    A = _EPS * np.eye(p)
    n_rank = int(np.ceil(p / k))
    for t in range(n):
        use_d = criterion == "D" or t < n_rank or _lmin(A) <= 1e-9 * max(np.trace(A) / p, 1e-300)
        if use_d or criterion == "I":
            _, Ainv = _logdet_inv(A)
            g = _d_gains(Gt, Ainv) if use_d else _i_gains(Gt, Ainv, M)
            g[~avail] = -np.inf
            j = int(np.argmax(g))
        else:
            j, _ = _best_o1(G, A, _shortlist(G, Gt, A, avail, K))
        chosen.append(j)
        avail[j] = False
        A = A + G[j].T @ G[j]
    return chosen


def _exchange(G, chosen, criterion, K, max_sweeps, tol=1e-7, M=None):
    """Sequential exchange: each chosen pose in turn is swapped for the best candidate if that improves."""
    C, k, p = G.shape
    Gt = np.ascontiguousarray(G.transpose(1, 0, 2))
    chosen = list(chosen)
    avail = np.ones(C, bool)
    avail[chosen] = False
    A = _EPS * np.eye(p) + _info(G, chosen)
    cur = _value(A, criterion, M)
    hist = [cur]
    swaps = 0
    sweeps = 0
    for _ in range(int(max_sweeps)):
        sweeps += 1
        changed = False
        for t in range(len(chosen)):
            i = chosen[t]
            Am = A - G[i].T @ G[i]
            if criterion in ("D", "I"):
                try:
                    ldm, Aminv = _logdet_inv(Am)
                except np.linalg.LinAlgError:  # numerically singular without pose i: nothing safe to compare
                    continue
                g = _d_gains(Gt, Aminv) if criterion == "D" else _i_gains(Gt, Aminv, M)
                g[~avail] = -np.inf
                j = int(np.argmax(g))
                if criterion == "D":
                    new = ldm + float(g[j])
                    better = new > cur + tol * max(1.0, abs(cur))
                else:  # trace(M A^-1), lower is better
                    new = float(np.sum(Aminv * M)) - float(g[j])
                    better = new < cur - tol * max(1.0, abs(cur))
            else:
                j, new = _best_o1(G, Am, _shortlist(G, Gt, Am, avail, K))
                better = new > cur * (1.0 + tol) + 1e-15
            if better:
                chosen[t] = j
                avail[i], avail[j] = True, False
                A = Am + G[j].T @ G[j]
                A = 0.5 * (A + A.T)
                cur = _value(A, criterion, M)
                swaps += 1
                changed = True
        hist.append(cur)
        if not changed:
            break
    return chosen, swaps, sweeps, hist


def _value(A, criterion, M=None) -> float:
    """The exchange's running value: log det A (D), smallest eigenvalue (O1), trace(M A^-1) (I)."""
    if criterion == "D":
        return _logdet_inv(A)[0]
    if criterion == "I":
        return float(np.sum(_logdet_inv(A)[1] * M))
    return _lmin(A)


def _check_box(box) -> np.ndarray | None:
    if box is None:
        return None
    from .poses import check_box

    return check_box(box, "box")


def _int(v, name, minimum):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}; got {v!r}.")
    return int(v)


# ============================================================================ public entry point
def plan_poses(calibrator_or_robot, n: int, *, candidates=None, n_candidates: int = 5000, measurement=None,
               criterion: str = "D", box=None, instrument=None, extras=None, margin: float = 0.05,
               exchange: bool = True, max_sweeps: int = 20, shortlist: int = 16, n_random: int = 20,
               payload_kg=None, temperature=None, targets=None, target_payload_kg=None, target_temperature=None,
               seed=0, progress: bool = False) -> PosePlan:
    """Choose ``n`` measurement poses that make the calibration parameters most observable.

    Parameters
    ----------
    calibrator_or_robot : GeometricCalibrator, DeltaCalibrator, robot or str
        What will be calibrated: a calibrator (its measurement, ``identify``,
        parameterisation and options decide the parameters), or a robot (SerialRobot, Chain /
        ChainRobot from a URDF, DeltaRobot) or catalog name / robot file, which
        gets the default calibrator (``GeometricCalibrator(robot,
        measurement=measurement)``; ``DeltaCalibrator(robot)``). The rows are
        linearised at the nominal geometry, where the calibrators run their
        identifiability test; a fitted GeometricCalibrator contributes its
        measurement parameters (a draw-wire sensor's fixed point, marker offsets).
    n : int
        Number of poses to choose. At least ``ceil(p / k)`` for p identifiable
        parameters and k values per pose (the error says the minimum).
    candidates : array_like, shape (C, n_joints), optional
        Candidate joint configurations (rad / mm; the Delta's actuation angles,
        rad). Default: ``n_candidates`` drawn by Latin hypercube within the joint
        limits (``margin`` kept free at both ends); for a Delta with a task
        workspace, drawn in that workspace and solved by IK.
    n_candidates : int
        Number of candidates drawn when ``candidates`` is None.
    measurement : str or Measurement, optional
        Measurement model (``"position"``, ``"distance"``, ``"base_position"``,
        ``"pose"``, ``"markers"``). Default: the calibrator's, ``"position"`` for a robot.
    criterion : {"D", "O1", "I"}
        ``"D"``: maximise ``log det(J^T J)`` of the column-scaled Jacobian;
        ``"O1"``: maximise its smallest singular value; ``"I"``: minimise
        ``trace(M (J^T J)^-1)`` (``rms_gain`` squared: the first-order mean
        squared model error over the candidate poses per unit noise, M the
        mean information of one candidate), the criterion for accuracy over
        the candidates' workspace rather than for the parameters.
    box : array_like, shape (2, 3), optional
        ``((x0, y0, z0), (x1, y1, z1))``: keep candidates whose nominal tool
        point (robot frame, mm) lies inside.
    instrument : Instrument, dict or array_like (3,), optional
        Keep candidates within the instrument's range and field of view
        (:class:`Instrument`); a point is a position with unlimited range.
    extras : dict or array_like, optional
        Values of the measurement's own parameters at which to linearise
        (``pd_x, pd_y, pd_z`` of a draw-wire sensor, marker offsets, mm);
        default from a fitted calibrator or, for ``"distance"``, ``instrument.position``.
    margin : float
        Fraction of each joint range left out at both ends when sampling (0 <= margin < 0.5).
    exchange : bool
        Refine the greedy start by exchanges (default True).
    max_sweeps : int
        Most exchange sweeps over the chosen poses.
    shortlist : int
        ``"O1"``: candidates per ranking evaluated exactly in each step.
    n_random : int
        Random draws of ``n`` feasible candidates whose mean criteria are
        reported for comparison (0: none).
    payload_kg : float, optional
        Payload the poses will be measured with, kg: needed when the
        calibrator models joint compliance (``compliance=True``) and has no
        fixed ``payload_kg``. The rows are then those of the joint geometric +
        physical fit (compliances and backlash columns, linearised at zero
        compliance; the torques are the nominal model's under this payload).
    temperature : float, optional
        Temperature the poses will be measured at (a calibrator with
        ``thermal=True``).
    targets : array_like, shape (T, n_joints), optional
        Joint configurations where the calibrated model must be accurate: ``M``
        (``"I"``'s criterion and ``rms_gain``) is their mean information instead
        of the feasible candidates'. Default: the feasible candidates.
    target_payload_kg, target_temperature : float, optional
        Conditions at the targets when they differ from the measured ones: with
        ``criterion="I"`` the poses are chosen for predicting another payload
        (measure at 60 kg, use at 120 kg: the compliance columns weigh by the
        torque change). Default: ``payload_kg`` / ``temperature``.
    seed : int, Generator or None
        Seeds the candidates and the random comparison; same seed, same plan.
    progress : bool
        A progress bar of the planning stages on a terminal (:mod:`robocal.report.progress`).

    Returns
    -------
    PosePlan

    Raises
    ------
    DataError
        Fewer candidates (or feasible candidates) than ``n``; ``n`` below the
        minimum ``ceil(p / k)`` (the message says it); no candidate inside the
        box or the instrument's range and field of view; ``"distance"`` or
        ``"markers"`` without their measurement parameters; a compliance
        model without ``payload_kg`` (a thermal one without ``temperature``),
        or conditions given for a calibrator without physics.
    ParameterError
        A bad ``n``, ``criterion``, ``n_candidates``, ``margin`` ...
    """
    from ..report.progress import progress_bar

    t0 = time.perf_counter()
    # small matrices: BLAS threads only add contention
    with threadpool_limits(limits=1, user_api="blas"), progress_bar(f"planning {n} poses", total=4,
                                                                    enabled=progress) as bar:
        plan = _plan(calibrator_or_robot, n, candidates=candidates, n_candidates=n_candidates,
                     measurement=measurement, criterion=criterion, box=box, instrument=instrument, extras=extras,
                     margin=margin, exchange=exchange, max_sweeps=max_sweeps, shortlist=shortlist,
                     n_random=n_random, payload_kg=payload_kg, temperature=temperature, targets=targets,
                     target_payload_kg=target_payload_kg, target_temperature=target_temperature, seed=seed, bar=bar)
    plan.time_s = time.perf_counter() - t0
    return plan


def _plan(obj, n, *, candidates, n_candidates, measurement, criterion, box, instrument, extras, margin, exchange,
          max_sweeps, shortlist, n_random, payload_kg, temperature, targets, target_payload_kg, target_temperature,
          seed, bar=None) -> PosePlan:
    from ..report.progress import NO_PROGRESS

    bar = NO_PROGRESS if bar is None else bar
    n = _int(n, "n (poses to plan)", 1)
    if criterion not in CRITERIA:
        raise ParameterError(f"criterion must be one of {', '.join(CRITERIA)} (D-optimality, minimum singular "
                             f"value, I-optimality); got {criterion!r}.")
    _int(max_sweeps, "max_sweeps", 0)
    K = _int(shortlist, "shortlist", 1)
    n_random = _int(n_random, "n_random", 0)
    if not (isinstance(margin, (int, float, np.floating)) and 0 <= margin < 0.5):
        raise ParameterError(f"margin must lie in [0, 0.5); got {margin!r}.")
    b = _check_box(box)
    inst = Instrument.coerce(instrument)
    rng = check_seed(seed)
    model = _model_for(obj, measurement, extras, inst)
    # ---- candidates
    if candidates is not None:
        Q = model.check_q(candidates)
        source = "given"
    else:
        nc = _int(n_candidates, "n_candidates", 1)
        if nc < n:
            raise DataError(f"n_candidates={nc} is fewer than the n={n} poses to choose; draw at least n "
                            f"candidates (several times n: the default is 5000).")
        Q = model.sample(nc, float(margin), rng)
        source = "sampled"
    C = len(Q)
    if C < n:
        what = "candidates were given" if source == "given" else "candidates are reachable"
        raise DataError(f"only {C} {what}, fewer than the n={n} poses to choose; pass more candidates "
                        f"(several times n) or choose fewer poses.")
    P = model.positions(Q)
    ok = np.ones(C, bool)
    reasons = []
    if b is not None:
        inb = np.all((P >= b[0]) & (P <= b[1]), axis=1)
        reasons.append(f"{int(inb.sum())} in the box {b.tolist()} mm")
        ok &= inb
    if inst is not None:
        ini = inst.contains(P)
        reasons.append(f"{int(ini.sum())} within the instrument's range and field of view ({inst.to_dict()})")
        ok &= ini
    nf = int(ok.sum())
    if nf == 0:
        raise DataError(f"no candidate satisfies the constraints: of {C} candidates {'; '.join(reasons)}. Move or "
                        "widen the box, or place the instrument where it sees the workspace (range, field of view).")
    if nf < n:
        raise DataError(f"only {nf} of {C} candidates satisfy the constraints ({'; '.join(reasons)}), fewer than "
                        f"the n={n} poses to choose; draw more candidates (n_candidates) or relax the constraints.")
    feas = np.flatnonzero(ok)
    Qf = Q[feas]
    Qt = None if targets is None else model.check_q(targets, "targets")
    if Qt is not None and len(Qt) == 0:
        raise DataError("targets is empty; give at least one joint configuration where the model must be accurate "
                        "(or leave targets out: the candidates).")
    model.set_conditions(Qf, payload_kg, temperature, target_payload_kg, target_temperature)
    bar.update(description=f"planning: identifiability and Jacobian rows of {nf} candidates")
    # ---- identifiable parameters and scaled rows
    params, fixed = model.identify(Qf)
    p, k = len(params), model.n_values
    if p == 0:
        raise DataError("no parameter is identifiable from these candidates; check the measurement and identify "
                        "settings.")
    n_tested = max(p, int(getattr(model, "n_tested", p)))
    n_min = int(np.ceil(n_tested / k))
    if n < n_min:
        why = "" if n_tested == p else (f"; the calibrator tests all {n_tested} candidate parameters before fixing "
                                        f"the {n_tested - p} unidentifiable ones, so its fit needs {n_tested} values")
        raise DataError(f"n={n} poses give {n * k} values for {p} identifiable parameters ({model.kind_name} "
                        f"measurement, {k} values per pose{why}); plan at least {n_min} poses (several times that "
                        "is advisable), or identify fewer parameters.")
    J = model.rows(Qf)
    scale = np.sqrt(np.mean(np.sum(J**2, axis=1), axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    model.scale = scale
    G = np.ascontiguousarray(J / scale)
    if Qt is None and getattr(model, "target_robot", None) is None:
        Mc = _info(G, np.arange(nf)) / nf
    else:  # the information of the poses (and conditions) the model must predict
        Gm = model.scaled_rows(Qf if Qt is None else Qt, target=True)
        Mc = _info(Gm, np.arange(len(Gm))) / len(Gm)
    # ---- greedy start, exchange refinement
    bar.advance()
    bar.update(description=f"planning: greedy choice of {n} of {nf} candidates")
    chosen = _greedy(G, n, criterion, K, Mc)
    bar.advance()
    bar.update(description=f"planning: exchange sweeps (at most {max_sweeps})")
    greedy_values = _criteria_of(_info(G, chosen), Mc)
    swaps, sweeps = 0, 0
    hist = [{"D": greedy_values["D"], "O1": greedy_values["O1"] ** 2,
             "I": greedy_values["rms_gain"] ** 2}[criterion]]
    if exchange and max_sweeps > 0:
        chosen, swaps, sweeps, hist = _exchange(G, chosen, criterion, K, max_sweeps, M=Mc)
    A = _info(G, chosen)
    values = _criteria_of(A, Mc)
    if criterion in ("O1", "I"):
        hist = [float(np.sqrt(max(h, 0.0))) for h in hist]  # O1: singular value; I: rms_gain
    # ---- random comparison
    bar.advance()
    bar.update(description=f"planning: comparing with {n_random} random plans")
    rand = {}
    if n_random:
        draws = [_criteria_of(_info(G, rng.choice(nf, size=n, replace=False)), Mc) for _ in range(n_random)]
        for key in ("D", "O1", "condition_number", "rms_gain"):
            v = np.array([d[key] for d in draws])
            rand[key] = float(np.mean(v)) if np.all(np.isfinite(v)) else float(np.median(v))
    Gi = G[chosen]
    try:
        Ainv = np.linalg.inv(A)
        lev = np.einsum("ckp,pq,ckq->c", Gi, Ainv, Gi)
    except np.linalg.LinAlgError:
        lev = np.full(n, np.nan)
    idx = feas[np.asarray(chosen, int)]
    bar.advance()
    settings = {"n": n, "criterion": criterion, "measurement": model.kind_name, "candidates": source,
                "n_candidates": int(C), "box": None if b is None else b.tolist(),
                "instrument": None if inst is None else inst.to_dict(), "margin": float(margin),
                "exchange": bool(exchange), "max_sweeps": int(max_sweeps), "shortlist": K, "n_random": n_random,
                "seed": seed if isinstance(seed, (int, type(None))) else None,
                **{k: None if v is None else float(v) for k, v in (
                    ("payload_kg", payload_kg), ("temperature", temperature),
                    ("target_payload_kg", target_payload_kg), ("target_temperature", target_temperature))},
                "targets": None if Qt is None else int(len(Qt)),
                "robot": getattr(getattr(model, "nominal", getattr(model, "robot", None)), "name", None)}
    return PosePlan(q=Q[idx].copy(), index=idx, positions=P[idx].copy(), criterion=criterion, values=values,
                    greedy_values=greedy_values, random_values=rand, parameters=params, fixed=fixed, scale=scale,
                    candidate_information=Mc,
                    leverage=lev, candidates=Q, feasible=ok, measurement=model.kind_name, n_values=k,
                    joint_columns=model.joint_columns, revolute=model.revolute, n_swaps=int(swaps),
                    n_sweeps=int(sweeps), history=[float(h) for h in hist], time_s=0.0, settings=settings,
                    _model=model)


def write_plan(plan: PosePlan, path) -> list[Path]:
    """Write a plan's poses as CSV (``q1..qn`` in degrees, like simulated data files) and its record as JSON.

    Parameters
    ----------
    plan : PosePlan
    path : str or Path
        The CSV file; ``<stem>_plan.json`` (criteria, parameters, settings) is written beside it.

    Returns
    -------
    list of Path
        ``[csv_path, json_path]``, both written atomically.

    Notes
    -----
    CSV columns: the joints (``q1..qn``, degrees for revolute joints and mm for
    prismatic ones; ``a1, a2, a3`` in degrees for the Delta), the nominal tool
    point ``x_nom, y_nom, z_nom`` (robot frame, mm) and ``leverage`` (the pose's
    share of the information, summing to the number of parameters).
    """
    from ..report.io import write_json_atomic, write_text_atomic

    path = Path(path)
    cols = plan.columns()
    lines = [",".join(cols)] + [",".join(repr(float(v)) for v in row) for row in plan.table()]
    jpath = path.with_name(path.stem + "_plan.json")
    write_text_atomic(path, "\n".join(lines) + "\n")
    write_json_atomic(jpath, plan.summary())  # non-finite values (a rank-deficient plan) become null
    return [path, jpath]
