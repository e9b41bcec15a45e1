"""The identification problem: robot + measurement + conditions + parameter layout.

Every capability that needs the model of a calibration (the solvers, the
identifiability test, uncertainty, the bootstrap, registration, pose planning,
export, the reports) takes an :class:`IdentificationProblem` and a parameter
vector ``theta``, never an estimator's internals. Two kinds share one
interface:

- :class:`SerialProblem`: a serial chain (DH table or general chain, optionally
  wrapped in a :class:`~robocal.calibrate.physics.PhysicsRobot` for compliance,
  backlash and thermal growth) seen through a measurement model
  (:mod:`robocal.measure`). ``theta`` is the robot's parameter vector followed by
  the measurement's own parameters ("extras": fixed point, session offsets,
  marker offsets), ``names`` names every entry.
- :class:`DeltaProblem`: a Delta parallel robot's 21 per-chain errors seen
  through platform positions.

Both give residuals (the vector the fit minimises), the full Jacobian with
respect to ``theta``, the identifiability decision (:class:`Identifiability`),
the linearised covariance of the identified parameters, and predictions with
their Jacobian. Conditions (payload, temperature) are bound with
:meth:`SerialProblem.at`. Both serialize on their own (``to_dict`` /
:func:`problem_from_dict`).

Where things go:

- a new measurement type: a :class:`robocal.measure.Measurement` subclass (its
  predictions, Jacobian and extras); the problem uses it through that interface;
- a new physical term: :class:`~robocal.calibrate.physics.PhysicsRobot` (its
  parameters join the layout, group "physics"), plus a default half-width in
  :data:`DEFAULT_BOUNDS`;
- a new solver: :mod:`robocal.calibrate.solvers`, over a problem and ``theta``.

Units: mm and radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..errors import DataError, UnknownNameError
from ..measure import DistanceMeasurement, get_measurement
from ..measure.models import MEASUREMENTS, LeastSquaresProblem, Measurement
from . import uncertainty as _unc

__all__ = ["IdentificationProblem", "SerialProblem", "DeltaProblem", "Identifiability", "DEFAULT_BOUNDS",
           "DEFAULT_PRIORS",
           "IDENTIFY_PRESETS", "problem_from_dict", "model_robot", "physics_robot", "build_measurement"]

#: default half-widths of the search box around the initial value
DEFAULT_BOUNDS = {
    "dh_length_mm": 2.0,
    "dh_angle_deg": 0.5,
    "base_length_mm": 10.0,
    "base_angle_deg": 1.0,
    "tool_mm": 10.0,
    "tool_angle_deg": 1.0,
    "pd_mm": 20.0,
    "offset_mm": 20.0,
    "gain": 0.05,
    "compliance_urad_per_nm": 100.0,
    "mass_fraction": 0.5,
    "thermal_ppm_per_k": 50.0,
    "backlash_urad": 1000.0,
}

#: default prior standard deviations of the joint geometry about its nominal value: weakly informative,
#: ten times a typical manufacturing tolerance (1 mm, 0.25 deg). A robot's nominal model is often off by
#: more than its tolerances (a data sheet's rounded lengths, a joint zero set by eye); on RobotCali's real
#: draw-wire data, tolerance-wide priors predicted held-out lengths worse than plain least squares from 100
#: samples, these as well or better from 30, 50 and 100 (bench/defaults_accuracy.py). They keep directions
#: the data cannot see near nominal instead of letting them drift. Lengths: link lengths, offsets, a chain
#: frame's translations; angles: twists, joint zero offsets, a chain frame's rotations. The measurement
#: setup (instrument frame, tool, markers, fixed point, cable offsets) has no prior: it is unknown, not
#: toleranced. robocal.calibrate.select_calibration also tries priors 10 times tighter (the tolerances
#: themselves), 10 times wider and none, by cross-validation.
DEFAULT_PRIORS = {"length_mm": 10.0, "angle_deg": 2.5}

#: layout groups of the physical parameters (robocal.calibrate.physics)
PHYSICS_GROUPS = ("compliance", "backlash", "mass", "thermal")

#: ``identify`` presets: the robot parameter groups they name
IDENTIFY_PRESETS = {"dh": ("dh",), "dh+tool": ("dh", "tool"), "dh+base": ("dh", "base"), "all": ("dh", "base", "tool")}


@dataclass(frozen=True)
class Identifiability:
    """The identifiability decision on a scaled Jacobian.

    Attributes
    ----------
    kept : list of int
        Indices into ``theta`` of the identified parameters, ascending.
    fixed : list of int
        Candidates that cannot be separated from the kept ones (held at their values), ascending.
    merged : dict
        Fixed name -> the kept names it is (numerically) a combination of (empty: no effect at all).
    condition_number : float
        Condition number of the kept scaled columns (nan when nothing is kept).
    """

    kept: list
    fixed: list
    merged: dict = field(default_factory=dict)
    condition_number: float = float("nan")


# ---------------------------------------------------------------------------- building blocks
def model_robot(robot, kind, parameterization: str = "auto"):
    """The robot a fit works on: the DH kernel, or the general chain (its errors as parameters).

    ``parameterization="auto"`` keeps a :class:`SerialRobot` on its DH parameters for
    position and distance data and uses the general chain for a :class:`Chain` input
    and for measurements that need the tool orientation (pose, markers).
    """
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import ChainRobot, as_chain_robot

    par = parameterization
    if par not in ("auto", "dh", "chain"):
        raise DataError(f"parameterization must be 'auto', 'dh' or 'chain', got {par!r}.")
    needs_frames = bool(getattr(MEASUREMENTS.get(kind), "needs_frames", False))
    if isinstance(robot, (Chain, ChainRobot)):
        if par == "dh":
            raise DataError("parameterization='dh' needs a DH robot (SerialRobot); this robot is a general "
                            "chain: use parameterization='chain' (or 'auto').")
        return as_chain_robot(robot)
    if not hasattr(robot, "param_jacobian") or not hasattr(robot, "revolute"):
        raise DataError(f"robot must be a SerialRobot, Chain or ChainRobot (a serial chain), got "
                        f"{type(robot).__name__}.")
    if par == "dh" and needs_frames:
        raise DataError(f"measurement {kind!r} needs the tool orientation, which the DH path does not give; "
                        "use parameterization='chain' (or 'auto').")
    if par == "chain" or (par == "auto" and needs_frames):
        return as_chain_robot(robot)
    return robot


def _joint_list(v, what: str, n: int) -> list[int]:
    if v is True:
        return list(range(n))
    if v is False or v is None:
        return []
    bad = [j for j in v if not 1 <= int(j) <= n]
    if bad:
        raise DataError(f"{what} names joint(s) {bad}; this robot has joints 1..{n}.")
    return [int(j) - 1 for j in v]


def physics_robot(given, model, *, compliance=False, backlash=False, thermal=False, link_masses=None,
                  refine_masses=False, payload_kg=None, payload_com=None, reference_temperature=20.0,
                  compliance_model="auto"):
    """``model`` wrapped in a :class:`~robocal.calibrate.physics.PhysicsRobot` when physics is asked for.

    Parameters
    ----------
    given : robot
        The robot as the user gave it: the centres of mass are read in its frames
        (DH frames for a SerialRobot, even when the fit runs on the general chain).
    model : robot
        The robot the fit works on (:func:`model_robot`).
    compliance, backlash : bool or list of int
        True for every joint, or the 1-based joints.
    thermal, refine_masses : bool
    link_masses : array_like (n,) or (n, 4), optional
        Default: ``given.inertials``.
    payload_kg, payload_com, reference_temperature
        As for :class:`~robocal.calibrate.GeometricCalibrator`.
    compliance_model : {"auto", "masses", "lumped"}
        ``"masses"``: compliances under the torques of a mass table (needed);
        ``"lumped"``: compliance x mass-moment products, no mass table
        (:class:`~robocal.calibrate.physics.PhysicsRobot` ``lumped``); ``"auto"``:
        the mass table where there is one, else lumped.
    """
    if not (bool(compliance) or bool(thermal) or bool(backlash)):
        return model
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import as_chain_robot
    from .physics import PhysicsRobot

    n = model.n_joints
    joints = _joint_list(compliance, "compliance", n)
    lash = _joint_list(backlash, "backlash", n)
    masses = link_masses if link_masses is not None else getattr(given, "inertials", None)
    # --- compliance model (lumped compliance, issue 24): "auto" takes the mass table where there is one
    if compliance_model not in ("auto", "masses", "lumped"):
        raise DataError(f"compliance_model must be 'auto', 'masses' or 'lumped', got {compliance_model!r}.")
    lumped = bool(joints) and (compliance_model == "lumped" or (compliance_model == "auto" and masses is None))
    name = getattr(model, "name", "the robot")
    if lumped and lash:
        raise DataError(f"backlash settles to the side the gravity torque pushes, which needs the link masses of "
                        f"{name!r} (a lumped compliance model does not know the torques' signs): give "
                        "link_masses=<(n,) kg or (n, 4) kg + centre of mass in mm> or add 'mass' and 'com' to each "
                        "joint of the robot file, or drop backlash.")
    if lumped and refine_masses:
        raise DataError("refine_masses refines a mass table, and this compliance model is lumped (no masses: "
                        "compliance x mass products are identified directly); drop refine_masses, or give "
                        "link_masses with compliance_model='masses'.")
    if masses is None and not lumped:
        if joints or lash:
            raise DataError(f"compliance needs the link masses of {name!r}: give "
                            "link_masses=<(n,) kg or (n, 4) kg + centre of mass in mm> or add 'mass' and 'com' "
                            "to each joint of the robot file (a URDF's <inertial> is read), or use "
                            "compliance_model='lumped' (compliance x mass products, no mass table).")
        masses = np.zeros(n)
    # --- end compliance model
    nominal = as_chain_robot(given) if isinstance(given, Chain) else given
    return PhysicsRobot(model, masses, compliance=joints, thermal=bool(thermal),
                        refine_masses=bool(refine_masses) and bool(joints), payload_kg=payload_kg,
                        payload_com=payload_com, reference_temperature=float(reference_temperature),
                        backlash=lash, lumped=lumped, _nominal=nominal)


def build_measurement(measurement, *, session_offsets: bool = False, sessions=None, cable_gain: bool = False,
                      rotation_weight: float = 100.0, n_markers: int = 3) -> Measurement:
    """The measurement model for a calibrator's options.

    Parameters
    ----------
    measurement : str or Measurement
        A kind of :data:`robocal.measure.MEASUREMENTS` or a ready model (returned as is).
    session_offsets : bool
        ``"distance"``: one length offset per label of ``sessions``.
    sessions : list, optional
        Session labels (with ``session_offsets``).
    cable_gain : bool
        ``"distance"``: also a relative gain error.
    rotation_weight : float
        ``"pose"``: mm per rad of orientation residual.
    n_markers : int
        ``"markers"``: markers on the tool.
    """
    kind = measurement if isinstance(measurement, str) else getattr(measurement, "kind", None)
    if isinstance(measurement, str) and measurement not in MEASUREMENTS:
        raise UnknownNameError(f"unknown measurement kind {measurement!r}; choose one of {', '.join(MEASUREMENTS)}.")
    if session_offsets:
        if kind != "distance":
            raise DataError(f"session_offsets=True needs measurement='distance', got {kind!r}; drop session_offsets.")
        if sessions is None:
            raise DataError("session_offsets=True needs groups=<session label per sample> in fit(q, y, groups).")
        return DistanceMeasurement(sessions=list(sessions), gain=cable_gain)
    if cable_gain:
        if kind != "distance":
            raise DataError(f"cable_gain=True needs measurement='distance', got {kind!r}; drop cable_gain.")
        return DistanceMeasurement(gain=True)
    if isinstance(measurement, Measurement):
        return measurement
    if measurement == "plane":  # one plane per label of the data (the groups)
        return get_measurement("plane", planes=list(sessions or []))
    if measurement == "pose":
        return get_measurement("pose", rotation_weight=rotation_weight)
    if measurement == "markers":
        return get_measurement("markers", n_markers=n_markers)
    return get_measurement(measurement)


def _layout_of(robot):
    from ..kinematics.layout import serial_layout

    lay = getattr(robot, "layout", None)
    return lay if lay is not None else serial_layout(robot)


def _scaled_rank_test(J, cand, names, priority, rank_tol) -> Identifiability:
    """Priority-ordered rank test on the column-scaled Jacobian ``J`` (rows, all parameters)."""
    cols = J[:, cand]
    norms = np.linalg.norm(cols, axis=0)
    order = sorted(range(len(cand)), key=lambda k: priority(cand[k]))
    kept: list[int] = []
    fixed: list[int] = []
    basis = np.zeros((cols.shape[0], 0))
    scaled = np.where(norms > 0, cols / np.where(norms > 0, norms, 1.0), 0.0)
    tiny = 1e-12 * max(norms.max(), 1.0) if norms.size else 0.0
    for k in order:
        if norms[k] <= tiny:
            fixed.append(k)
            continue
        v = scaled[:, k]
        r = v - basis @ (basis.T @ v)
        r = r - basis @ (basis.T @ r)  # re-orthogonalise
        rn = np.linalg.norm(r)
        if rn < rank_tol:
            fixed.append(k)
        else:
            kept.append(k)
            basis = np.column_stack([basis, r / rn])
    merged = {}
    if fixed and kept:
        A = scaled[:, kept]
        for k in fixed:
            if norms[k] <= tiny:
                merged[names[cand[k]]] = []
                continue
            coef, *_ = np.linalg.lstsq(A, scaled[:, k], rcond=None)
            top = np.argsort(-np.abs(coef))[:3]
            merged[names[cand[k]]] = [names[cand[kept[j]]] for j in top if abs(coef[j]) > 0.05]
    kept_sorted = sorted(kept, key=lambda k: cand[k])
    if kept_sorted:
        s = np.linalg.svd(scaled[:, kept_sorted], compute_uv=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    else:
        cond = float("nan")
    return Identifiability([cand[k] for k in kept_sorted], [cand[k] for k in sorted(fixed, key=lambda k: cand[k])],
                           merged, cond)


# ---------------------------------------------------------------------------- the problem
class IdentificationProblem:
    """Interface of an identification problem (see the module docstring).

    Attributes
    ----------
    kind : str
        ``"serial"`` or ``"delta"``.
    names : list of str
        Name of every entry of ``theta``.
    candidates : list of int
        Indices into ``theta`` that the identifiability test may identify.
    n_values : int
        Measured values per sample (3 for positions, 1 for a distance, ...).
    """

    kind = ""
    names: list
    candidates: list
    n_values: int

    def residuals(self, theta, q, Y, groups=None) -> np.ndarray:  # pragma: no cover - interface
        """Residual vector (M * n_values,) at ``theta``: what the fit minimises (weighted), mm."""
        raise NotImplementedError

    def jacobian(self, theta, q, groups=None) -> np.ndarray:  # pragma: no cover - interface
        """Jacobian (M * n_values, len(names)) of the residual vector's prediction with respect to ``theta``."""
        raise NotImplementedError

    def identifiability(self, J) -> Identifiability:  # pragma: no cover - interface
        """The identifiability decision on a Jacobian from :meth:`jacobian`."""
        raise NotImplementedError

    def identifiability_at(self, theta, q, groups=None) -> Identifiability:
        """The identifiability decision on the samples ``q`` at the estimate ``theta``."""
        return self.identifiability(self.jacobian(theta, q, groups))

    def covariance(self, theta, free, q, Y, groups=None) -> "_unc.ParameterCovariance":
        """Linearised covariance ``s^2 (J^T J)^-1`` of the ``free`` entries of ``theta`` at ``theta``."""
        free = np.asarray(free, int)
        r = self.residuals(theta, q, Y, groups)
        J = self.jacobian(theta, q, groups)[:, free] if free.size else np.zeros((r.size, 0))
        return _unc.parameter_covariance(J, r, [self.names[i] for i in free])

    def to_dict(self) -> dict:  # pragma: no cover - interface
        raise NotImplementedError


class SerialProblem(IdentificationProblem):
    """Identification problem of a serial chain seen through a measurement model.

    Parameters
    ----------
    robot : SerialRobot, ChainRobot or PhysicsRobot
        The model robot (:func:`model_robot`, :func:`physics_robot`), at its
        nominal parameters, optionally bound to conditions (:meth:`at`).
    measurement : Measurement
        The measurement model (:func:`build_measurement`).
    identify : str or list of str
        Robot parameters to identify: a preset of :data:`IDENTIFY_PRESETS`, a
        parameter name or a list of names / groups. What the measurement needs is
        added, what it cannot see is removed, physical parameters are always in.
    rank_tol : float
        Relative tolerance of the rank test on the scaled Jacobian.

    Attributes
    ----------
    layout : ParamLayout
        Names, groups and units of the robot's parameters.
    D : int
        Number of robot parameters (``theta[:D]``; the measurement's extras follow).
    param_groups : list of str
        Per robot parameter: "dh" (joint geometry), "base", "tool" or "physics".
    names, candidates, n_values
    """

    kind = "serial"

    def __init__(self, robot, measurement: Measurement, *, identify="dh", rank_tol: float = 1e-6):
        self.robot = robot
        self.measurement = measurement
        self.identify = identify
        self.rank_tol = float(rank_tol)
        self.layout = _layout_of(robot)
        self.D = len(robot.param_names())
        self.param_groups = [g if g in ("base", "tool") else ("physics" if g in PHYSICS_GROUPS else "dh")
                             for g in self.layout.groups]
        self.names = list(robot.param_names()) + list(measurement.extra_names())
        self.n_values = int(measurement.n_values)
        self.candidates = self._candidates()

    @classmethod
    def from_options(cls, robot, measurement="distance", *, parameterization="auto", identify="dh",
                     rank_tol=1e-6, sessions=None, session_offsets=False, cable_gain=False, rotation_weight=100.0,
                     n_markers=3, **physics) -> "SerialProblem":
        """The problem for a calibrator's options (the keywords of :class:`GeometricCalibrator`).

        ``physics`` takes ``compliance``, ``backlash``, ``thermal``, ``link_masses``,
        ``refine_masses``, ``payload_kg``, ``payload_com``, ``reference_temperature``
        (:func:`physics_robot`).
        """
        kind = measurement if isinstance(measurement, str) else getattr(measurement, "kind", None)
        model = physics_robot(robot, model_robot(robot, kind, parameterization), **physics)
        meas = build_measurement(measurement, session_offsets=session_offsets, sessions=sessions,
                                 cable_gain=cable_gain, rotation_weight=rotation_weight, n_markers=n_markers)
        return cls(model, meas, identify=identify, rank_tol=rank_tol)

    def __repr__(self) -> str:
        return (f"SerialProblem({getattr(self.robot, 'name', '')!r}, {self.measurement.kind!r}, "
                f"{len(self.candidates)} candidates of {len(self.names)})")

    # ------------------------------------------------------------ derived problems
    def replace(self, *, robot=None, measurement=None) -> "SerialProblem":
        """The same problem with another robot (e.g. bound to conditions) or measurement model."""
        return SerialProblem(self.robot if robot is None else robot,
                             self.measurement if measurement is None else measurement,
                             identify=self.identify, rank_tol=self.rank_tol)

    @property
    def has_physics(self) -> bool:
        """Whether the robot models compliance, backlash or thermal growth."""
        return hasattr(self.robot, "at")

    def bind(self, robot, M: int, payload_kg=None, temperature=None, payload_com=None):
        """``robot`` (this problem's kind of robot) under the conditions of M samples.

        A robot without physics is returned as is (and conditions given to it are an error).
        """
        if not hasattr(robot, "at"):
            if payload_kg is not None or temperature is not None:
                what = "payload_kg" if payload_kg is not None else "temperature"
                raise DataError(f"{what} was given but this calibration models no "
                                f"{'compliance' if what == 'payload_kg' else 'thermal growth'}; fit with "
                                f"{'compliance=True' if what == 'payload_kg' else 'thermal=True'} or drop {what}.")
            return robot
        from .physics import check_payload, check_temperature

        if payload_kg is not None:  # a scalar stays a scalar: it holds for any subset of the rows
            payload_kg = check_payload(payload_kg, M) if np.ndim(payload_kg) else float(check_payload(payload_kg, 1)[0])
        if temperature is not None:
            temperature = check_temperature(temperature, M) if np.ndim(temperature) \
                else float(check_temperature(temperature, 1)[0])
        if robot._thermal and temperature is None:
            raise DataError("this calibration models thermal growth: give temperature=<one value per sample or a "
                            f"scalar> (the geometry holds at {robot.reference_temperature:g}; pass that for none).")
        rb = robot.at(payload_kg=payload_kg, temperature=temperature, payload_com=payload_com)
        rb.conditions_for(M)  # a missing payload is an error here, not deep inside the model
        return rb

    def at(self, M: int, payload_kg=None, temperature=None, payload_com=None) -> "SerialProblem":
        """This problem under the conditions of M samples (payload kg, temperature, payload centre mm)."""
        return self.replace(robot=self.bind(self.robot, M, payload_kg, temperature, payload_com))

    def settled_over(self, q) -> "SerialProblem":
        """With backlash: the settling torque taken over the samples ``q`` (2 % of each joint's torque range)."""
        return self.replace(robot=self.robot.settling_over(q)) if hasattr(self.robot, "settling_over") else self

    def unbound(self) -> "SerialProblem":
        """This problem without bound conditions (a physics robot's settling torque is kept)."""
        return self.replace(robot=self.robot.at()) if self.has_physics else self

    # ------------------------------------------------------------ parameters
    def _candidates(self) -> list[int]:
        robot, meas, groups = self.robot, self.measurement, self.param_groups
        names = robot.param_names()
        ident = self.identify
        if isinstance(ident, str) and ident not in IDENTIFY_PRESETS:
            if ident not in names:
                raise UnknownNameError(f"identify={ident!r} is not a preset; use one of {', '.join(IDENTIFY_PRESETS)} "
                                       "or a list of parameter names from robot.param_names().")
            ident = [ident]
        if isinstance(ident, str):
            want = {i for i, g in enumerate(groups) if g in IDENTIFY_PRESETS[ident]}
        else:
            want = set()
            for nm in ident:
                if nm in names:
                    want.add(names.index(nm))
                elif nm in ("dh", "base", "tool"):
                    want |= {i for i, g in enumerate(groups) if g == nm}
                else:
                    raise UnknownNameError(f"identify names unknown parameter {nm!r}; valid names are "
                                           f"{', '.join(names)}.")
        want |= {i for i, g in enumerate(groups) if g in meas.robot_groups or g == "physics"}
        want -= {i for i, g in enumerate(groups) if g in meas.robot_excluded}
        if hasattr(meas, "scale_reference") and isinstance(self.identify, str):  # contact has no length scale
            ref = meas.scale_reference(robot)
            want -= {names.index(ref)} if ref in names else set()
        if hasattr(robot, "chain") and isinstance(ident, str) and ident in IDENTIFY_PRESETS:
            # general chain: of each joint's six errors only the structurally minimal ones are candidates
            # (the others commute with the joint and are carried by later frames)
            minimal = set(robot.chain.minimal_params("pose"))
            want = {i for i in want if groups[i] != "dh" or names[i] in minimal}
        return sorted(want) + [self.D + k for k in range(len(meas.extra_names()))]

    def priority(self, idx: int) -> tuple:
        """Order of the identifiability test: measurement extras, base, tool, joint geometry, physics."""
        if idx >= self.D:
            return (0, idx)
        return ({"base": 1, "tool": 2, "physics": 4}.get(self.param_groups[idx], 3), idx)

    def nominal_theta(self, extras=None) -> np.ndarray:
        """``theta`` at the nominal robot, with the given extras (default zeros)."""
        ex = np.zeros(len(self.names) - self.D) if extras is None else np.asarray(extras, float)
        return np.concatenate([self.robot.param_vector(), ex])

    def setup_indices(self) -> list[int]:
        """Indices into ``theta`` of the measurement setup: the robot's base / tool parameters the measurement
        needs (instrument frame, tool offset) and the measurement's own extras."""
        groups = self.measurement.robot_groups
        return [i for i, g in enumerate(self.param_groups) if g in groups] + list(range(self.D, len(self.names)))

    def prior_sigmas(self, priors=None) -> np.ndarray:
        """Prior standard deviation of every entry of ``theta`` about its nominal value (inf: no prior).

        Parameters
        ----------
        priors : None, True, float, False or dict
            None or True: :data:`DEFAULT_PRIORS` on the joint geometry (group "dh")
            and none elsewhere; a positive number k: k times those; False: no
            prior at all (plain least squares); a dict
            overrides ``length_mm`` / ``angle_deg`` and/or gives a parameter name
            -> standard deviation (mm or deg; ``inf`` for none).

        Returns
        -------
        ndarray, shape (len(names),)
            mm or rad (physics and setup entries: inf).
        """
        sig = np.full(len(self.names), np.inf)
        if priors is False:
            return sig
        cfg = dict(DEFAULT_PRIORS)
        per_name = {}
        if isinstance(priors, dict):
            for k, v in priors.items():
                if k in cfg:
                    cfg[k] = float(v)
                elif k in self.names:
                    per_name[k] = float(v)
                else:
                    raise UnknownNameError(f"priors key {k!r} is neither a parameter name nor one of "
                                           f"{', '.join(DEFAULT_PRIORS)}.")
        elif isinstance(priors, (int, float, np.floating, np.integer)) and not isinstance(priors, bool) \
                and np.isfinite(priors) and priors > 0:
            cfg = {k: float(priors) * v for k, v in cfg.items()}  # a scale of the default tolerances
        elif priors is not None and priors is not True:
            raise DataError(f"priors must be True or None (the default tolerances), a positive scale of them, "
                            f"False (none) or a dict, got {priors!r}.")
        for nm, v in cfg.items():
            if not v > 0:
                raise DataError(f"priors[{nm!r}] must be a positive standard deviation, got {v!r}.")
        lay = self.layout
        for i, g in enumerate(self.param_groups):
            if g == "dh":
                sig[i] = np.deg2rad(cfg["angle_deg"]) if lay.is_angle[i] else cfg["length_mm"]
        for nm, v in per_name.items():
            i = self.names.index(nm)
            if not v > 0:
                raise DataError(f"priors[{nm!r}] must be a positive standard deviation (inf for none), got {v!r}.")
            sig[i] = np.deg2rad(v) if i < self.D and lay.is_angle[i] else v
        return sig

    def robot_at(self, theta):
        """The model robot at ``theta``."""
        return self.robot.from_param_vector(np.asarray(theta, float)[: self.D])

    def half_widths(self, bounds=None) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) delta bounds for every entry of ``theta`` (mm, rad; physical units for physics).

        ``bounds`` as for :class:`GeometricCalibrator`: None or "box" (the
        defaults of :data:`DEFAULT_BOUNDS`), a (length_mm, angle_deg) pair for the
        joint geometry, or a dict of parameter name -> (lo, hi) deltas (mm or deg)
        and/or DEFAULT_BOUNDS keys -> half-widths.
        """
        all_names = self.names
        cfg = dict(DEFAULT_BOUNDS)
        per_name: dict = {}
        b = bounds
        if b is None or (isinstance(b, str) and b == "box"):
            pass
        elif isinstance(b, dict):
            for k, v in b.items():
                if k in cfg:
                    cfg[k] = float(v)
                elif k in all_names:
                    lo, hi = (float(v[0]), float(v[1])) if np.ndim(v) else (-float(v), float(v))
                    if lo > hi:
                        raise DataError(f"bounds[{k!r}] = {v!r} has lo > hi; give (lo, hi) with lo <= hi.")
                    per_name[k] = (lo, hi)
                else:
                    raise UnknownNameError(
                        f"bounds key {k!r} is neither a parameter name nor one of {', '.join(DEFAULT_BOUNDS)}.")
        else:
            try:
                lm, ad = (float(x) for x in b)
            except (TypeError, ValueError):
                raise DataError(f"bounds must be None, a (length_mm, angle_deg) pair or a dict, got {b!r}.") from None
            if lm <= 0 or ad <= 0:
                raise DataError(f"bounds half-widths must be positive, got ({lm}, {ad}).")
            cfg["dh_length_mm"], cfg["dh_angle_deg"] = lm, ad
        hw = np.zeros(len(all_names))
        is_angle = np.zeros(len(all_names), bool)
        lay, groups, D = self.layout, self.param_groups, self.D
        keys = {"dh": ("dh_length_mm", "dh_angle_deg"), "base": ("base_length_mm", "base_angle_deg"),
                "tool": ("tool_mm", "tool_angle_deg")}
        nonneg = np.zeros(len(all_names), bool)
        pvec = self.robot.param_vector()
        for i, nm in enumerate(all_names):
            if i < D and groups[i] == "physics":
                g = lay.groups[i]
                if nm.startswith("lumped_"):  # signed compliance x mass-moment products: wide, both ways
                    hw[i] = 100.0 * cfg["compliance_urad_per_nm"] * 100.0
                elif g == "mass":
                    hw[i] = cfg["mass_fraction"] * abs(float(pvec[i]))
                else:
                    hw[i] = cfg["compliance_urad_per_nm" if g == "compliance" else "thermal_ppm_per_k"]
                    nonneg[i] = g == "compliance"
            elif i < D:
                ang = bool(lay.is_angle[i])
                lk, ak = keys[groups[i]]
                hw[i] = np.deg2rad(cfg[ak]) if ang else cfg[lk]
                is_angle[i] = ang
            elif nm.startswith("pd_"):
                hw[i] = cfg["pd_mm"]
            elif nm.startswith("marker"):
                hw[i] = cfg["tool_mm"]
            elif nm == "gain_error":
                hw[i] = cfg["gain"]
            else:
                hw[i] = cfg["offset_mm"]
        lo, hi = -hw, hw.copy()
        lo[nonneg] = 0.0  # a compliance is not negative (the box is around an initial value of 0)
        for k, (a, c) in per_name.items():
            i = all_names.index(k)
            s = np.deg2rad(1.0) if is_angle[i] else 1.0
            lo[i], hi[i] = a * s, c * s
        return lo, hi

    # ------------------------------------------------------------ model values
    def predict(self, theta, q, groups=None) -> np.ndarray:
        """Predicted measurement values (M, n_values) at ``theta`` (unweighted; mm, rad)."""
        theta = np.asarray(theta, float)
        return self.measurement.predict(self.robot_at(theta), q, theta[self.D:], groups)

    def residuals(self, theta, q, Y, groups=None) -> np.ndarray:
        """Residual vector (M * n_values,) at ``theta``, weighted as the fit minimises it."""
        return self.measurement.residual_vector(self.predict(theta, q, groups), Y)

    def jacobian(self, theta, q, groups=None) -> np.ndarray:
        """Jacobian (M * n_values, len(names)) of the (weighted) prediction with respect to ``theta``."""
        theta = np.asarray(theta, float)
        J = self.measurement.jacobian(self.robot_at(theta), q, theta[self.D:], groups)
        return np.asarray(J).reshape(np.shape(q)[0] * self.n_values, -1)

    def identifiability(self, J) -> Identifiability:
        """Priority-ordered rank test on the column-scaled Jacobian ``J`` (rows, ``len(names)``).

        The candidates are taken in :meth:`priority` order; one whose scaled column
        lies (numerically, ``rank_tol``) in the span of those kept is fixed.
        """
        return _scaled_rank_test(np.asarray(J), self.candidates, self.names, self.priority, self.rank_tol)

    def covariance(self, theta, free, q, Y, groups=None, *, prior=None) -> "_unc.ParameterCovariance":
        """Covariance of the ``free`` entries at ``theta``: one kinematics pass gives residuals and columns.

        With ``prior=(mu, sigma, s)`` (Gaussian priors about ``mu``, standard
        deviations ``sigma`` over ``theta``, noise ``s``): the posterior covariance
        ``(J^T J / s^2 + diag(1 / sigma^2))^-1`` of the MAP estimate.
        """
        D = self.D
        meas = self.measurement
        free = np.asarray(free, int)
        theta = np.asarray(theta, float)
        q = np.ascontiguousarray(q, dtype=float)
        chain = self.robot.chain_frames(q, theta[:D], check=False)
        sidx = meas.session_index(groups, q.shape[0])
        ex = theta[D:]
        r = meas.residual_vector(meas.values_from_chain(chain, ex, sidx), np.asarray(Y, float).reshape(q.shape[0], -1))
        J = meas.jacobian_t_from_chain(chain, ex, sidx, free[free < D], free[free >= D] - D).T if free.size \
            else np.zeros((r.size, 0))
        m = r.size
        if prior is not None:
            mu, sigma, s_noise = prior
            sig = np.asarray(sigma, float)[free]
            rows = np.flatnonzero(np.isfinite(sig))
            if rows.size:
                w = s_noise / sig[rows]
                P = np.zeros((rows.size, free.size))
                P[np.arange(rows.size), rows] = w
                J = np.vstack([J, P])
                r = np.concatenate([r, np.zeros(rows.size)])  # s^2 from the data residuals alone
        return _unc.parameter_covariance(J, r, [self.names[i] for i in free], n_equations=m)

    def prediction_jacobian(self, theta, q, names, groups=None) -> np.ndarray:
        """Jacobian (M, n_values, len(names)) of :meth:`predict` (unweighted) with respect to ``names``."""
        meas = self.measurement
        J = np.asarray(self.jacobian(theta, q, groups), float).reshape(np.shape(q)[0], meas.n_values, -1)
        J = J[:, :, [self.names.index(nm) for nm in names]]
        w = getattr(meas, "rotation_weight", None)
        if meas.kind == "pose" and w:  # the fit's Jacobian weights the orientation rows; predictions are unweighted
            J = J.copy()
            J[:, 3:] /= w
        return J

    def least_squares(self, theta0, free, q, Y, groups=None) -> LeastSquaresProblem:
        """Residuals and transposed Jacobian of the ``free`` entries around ``theta0`` (one FK pass a point)."""
        return LeastSquaresProblem(self.measurement, self.robot, q, Y, groups, theta0, np.asarray(free, int))

    def population_loss(self, theta0, free, q, Y, groups=None):
        """RMSE (P,) mm of a population of steps X (P, len(free)) from ``theta0``, one batched FK call."""
        from ..measure import tool_positions_batch

        D, meas, robot = self.D, self.measurement, self.robot
        M = np.shape(q)[0]
        theta0 = np.asarray(theta0, float)

        def f(X):
            P = X.shape[0]
            th = np.broadcast_to(theta0, (P, theta0.size)).copy()
            th[:, free] += X
            if getattr(meas, "needs_frames", False):
                pred = meas.from_frames(robot.fk_from_params(q, th[:, :D]), th[:, D:], groups)
            else:
                pred = meas.from_positions(tool_positions_batch(robot, q, th[:, :D]), th[:, D:], groups)
            r = meas.residual_vector(pred, Y).reshape(P, -1)
            return np.sqrt(np.sum(r**2, axis=1) / M)

        return f

    # ------------------------------------------------------------ starting values
    def register_base(self, q, Y, robot=None) -> np.ndarray:
        """Base parameters from a rigid registration (Kabsch) of base-frame positions onto instrument points.

        ``robot`` defaults to the problem's (nominal) robot; its base is replaced by the identity.
        """
        from ..kinematics.frames import matrix_to_pose

        robot = self.robot if robot is None else robot
        p = robot.replace(base=np.eye(4)).position(q)
        pc, yc = p.mean(axis=0), Y.mean(axis=0)
        if len(p) >= 3:
            rot, _ = Rotation.align_vectors(Y - yc, p - pc)
            R = rot.as_matrix()
        else:
            R = np.eye(3)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = yc - R @ pc
        if hasattr(robot, "chain"):  # a chain's base parameters are errors right-multiplied onto its base
            return matrix_to_pose(np.linalg.solve(robot.base, T))
        return matrix_to_pose(T)

    def fit_extras(self, robot, q, Y, groups, extras0=None) -> np.ndarray:
        """Least-squares fit of the measurement's extras alone, the robot held at ``robot``."""
        meas = self.measurement
        if extras0 is None:
            extras0 = meas.init_extras(robot.position(q), Y, groups) if not getattr(meas, "needs_frames", False) \
                else meas.init_extras_from_frames(robot.fk(q), Y, groups)
        if extras0.size == 0:
            return extras0
        M = q.shape[0]
        D = len(robot.param_names())

        def fun(e):
            return meas.residual_vector(meas.predict(robot, q, e, groups), Y)

        def jac(e):
            return meas.jacobian(robot, q, e, groups).reshape(M * meas.n_values, -1)[:, D:]

        return least_squares(fun, extras0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12).x

    def initial_theta(self, q, Y, groups=None, *, fit_setup: bool = True) -> np.ndarray:
        """Starting ``theta``: the nominal geometry with the measurement setup fitted.

        The instrument frame is registered (Kabsch), the extras fitted, and with
        ``fit_setup`` the whole setup (instrument frame, tool, extras:
        :meth:`setup_indices`) refined by least squares with the geometry held
        nominal, so that a long tool or marker offset is known before the
        geometry is identified (and before identifiability is judged).
        """
        D, meas = self.D, self.measurement
        theta0 = self.nominal_theta()
        if "base" in meas.robot_groups:
            theta0[self.layout.slice("base")] = self.register_base(q, meas.registration_points(Y))
        r0 = self.robot_at(theta0)
        theta0[D:] = self.fit_extras(r0, q, Y, groups)
        if fit_setup:
            theta0 = self.refine(theta0, self.setup_indices(), q, Y, groups)
        return theta0

    def refine(self, theta, free, q, Y, groups=None) -> np.ndarray:
        """``theta`` with the ``free`` entries fitted by Levenberg-Marquardt (the others held)."""
        free = np.asarray(free, int)
        M = np.shape(q)[0]
        if not free.size or M * self.n_values < free.size:
            return np.array(theta, float)
        lsq = self.least_squares(theta, free, q, Y, groups)
        res = least_squares(lsq.residuals, np.zeros(free.size), jac=lambda x: lsq.jacobian_t(x).T, method="lm",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12)
        out = np.array(theta, float)
        out[free] += res.x
        return out

    def reference(self, q, Y, robot=None, groups=None) -> tuple[np.ndarray, "SerialProblem"]:
        """The "before" reference: nominal geometry with only the measurement setup fitted.

        The instrument frame and tool offset for ``"position"``, the tool offset for
        ``"base_position"``, the fixed point for ``"distance"`` (no session offsets).

        Returns
        -------
        theta : ndarray
            ``theta`` of the reference (the reference problem's layout).
        problem : SerialProblem
            The reference's problem (its measurement has no sessions).
        """
        robot = self.robot if robot is None else robot
        ref = self.replace(robot=robot, measurement=self.measurement.without_sessions())
        ref_meas, D = ref.measurement, ref.D
        theta = ref.nominal_theta()
        if "base" in ref_meas.robot_groups:
            theta[ref.layout.slice("base")] = ref.register_base(q, ref_meas.registration_points(Y))
        r0 = ref.robot_at(theta)
        labels = groups if getattr(ref_meas, "kind", "") == "plane" else None  # planes need their labels
        theta[D:] = ref.fit_extras(r0, q, Y, labels)
        free = np.array([i for i, g in enumerate(ref.param_groups) if g in ref_meas.robot_groups] +
                        [D + k for k in range(len(ref_meas.extra_names()))], int)
        M = q.shape[0]
        if free.size and M * ref_meas.n_values >= free.size:
            def at(x):
                th = theta.copy()
                th[free] += x
                return th

            res = least_squares(lambda x: ref.residuals(at(x), q, Y, labels), np.zeros(free.size),
                                jac=lambda x: ref.jacobian(at(x), q, labels)[:, free], method="lm",
                                xtol=1e-12, ftol=1e-12, gtol=1e-12)
            theta = at(res.x)
        return theta, ref

    def reference_robot(self, theta):
        """The reference's robot at ``theta``: the geometry alone (a physics robot's terms are not in it)."""
        rn = self.robot
        if hasattr(rn, "geometric"):
            return rn.geometric().from_param_vector(np.asarray(theta, float)[: rn._D0])
        return self.robot_at(theta)

    # ------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """JSON-able record: robot, measurement, identify, rank_tol (and the names, for reading)."""
        from .physics import model_robot_to_dict

        ident = self.identify if isinstance(self.identify, str) else list(self.identify)
        return {"type": "serial", "robot": model_robot_to_dict(self.robot), "measurement": self.measurement.to_dict(),
                "identify": ident, "rank_tol": self.rank_tol, "names": list(self.names)}

    @classmethod
    def from_dict(cls, d: dict) -> "SerialProblem":
        from .physics import model_robot_from_dict

        return cls(model_robot_from_dict(d["robot"]), measurement_from_dict(d["measurement"]),
                   identify=d.get("identify", "dh"), rank_tol=float(d.get("rank_tol", 1e-6)))


def measurement_from_dict(mdesc: dict) -> Measurement:
    """A measurement model from its ``to_dict`` record (a distance sensor keeps sessions, offset and gain)."""
    if mdesc["kind"] == "distance":
        return DistanceMeasurement(sessions=mdesc.get("sessions") or None,
                                   default_offset=mdesc.get("default_offset", 0.0), gain=bool(mdesc.get("gain", False)))
    return get_measurement(mdesc["kind"], **{k: v for k, v in mdesc.items() if k != "kind"})


# ---------------------------------------------------------------------------- Delta
class DeltaProblem(IdentificationProblem):
    """Identification problem of a Delta robot's per-chain errors from platform positions.

    ``theta`` is the 21-vector of :data:`robocal.kinematics.delta.ERROR_PARAM_NAMES`
    (mm, rad; the clearance entries signed), the samples ``q`` are actuation
    angles (M, 3) rad and the measurements platform positions (M, 3) mm in the
    robot base frame.

    Parameters
    ----------
    robot : DeltaRobot
    groups : sequence of str
        Error groups to estimate (each one value per chain).
    rank_tol : float
        Relative singular-value tolerance of the rank test.
    """

    kind = "delta"
    n_values = 3
    GROUPS = ("dR", "dr", "dLa", "dLb", "dtheta", "dphi", "dc")

    def __init__(self, robot, groups=GROUPS, *, rank_tol: float = 1e-8):
        from ..errors import ParameterError
        from ..kinematics.delta import ERROR_PARAM_NAMES

        groups = list(groups)
        unknown = [g for g in groups if g not in self.GROUPS]
        if unknown or not groups:
            raise ParameterError(f"params must be a non-empty subset of {self.GROUPS}, got {groups!r}.")
        self.robot = robot
        self.groups = groups
        self.rank_tol = float(rank_tol)
        self.names = list(ERROR_PARAM_NAMES)
        self.candidates = [3 * self.GROUPS.index(g) + i for g in self.GROUPS if g in groups for i in range(3)]

    def __repr__(self) -> str:
        return f"DeltaProblem({len(self.candidates)} candidates of 21)"

    @staticmethod
    def errors(theta):
        """:class:`~robocal.kinematics.delta.DeltaErrors` of a 21-vector whose clearance part may be negative
        (a negative clearance is folded into ``dLb``: a shorter rod)."""
        from ..kinematics.delta import DeltaErrors

        e = np.array(theta, dtype=float)
        neg = e[18:] < 0
        e[9:12] += np.where(neg, e[18:], 0.0)
        e[18:] = np.where(neg, 0.0, e[18:])
        return DeltaErrors.from_vector(e)

    def predict(self, theta, q, groups=None) -> np.ndarray:
        """Platform positions (M, 3) mm at ``theta`` (base frame)."""
        return self.robot.fk(q, self.errors(theta))

    def residuals(self, theta, q, Y, groups=None) -> np.ndarray:
        """Predicted minus measured positions (3 M,); an unreachable pose gives 1e6 mm."""
        P, ok = self.robot.fk_reachable(q, self.errors(theta))
        r = P - Y
        r[~ok] = 1e6
        return r.ravel()

    def jacobian(self, theta, q, groups=None) -> np.ndarray:
        """Error Jacobian (3 M, 21)."""
        return self.robot.error_jacobian(q, self.errors(theta)).reshape(-1, 21)

    def identifiability(self, J) -> Identifiability:
        """Columns in ``names`` order kept when they raise the rank of those kept before (SVD, ``rank_tol``)."""
        idx = np.asarray(self.candidates, int)
        Jc = np.asarray(J)[:, idx]
        norms = np.linalg.norm(Jc, axis=0)
        Js = Jc / np.where(norms > 0, norms, 1.0)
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
        kept = idx[keep].tolist()
        fixed = [int(i) for i in idx if i not in set(kept)]
        if kept:
            s = np.linalg.svd(Js[:, keep], compute_uv=False)
            cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        else:
            cond = float("nan")
        return Identifiability(kept, fixed, {}, cond)

    def prediction_jacobian(self, theta, q, names, groups=None) -> np.ndarray:
        """Jacobian (M, 3, len(names)) of :meth:`predict` with respect to error names."""
        return self.robot.error_jacobian(q, self.errors(theta))[:, :, [self.names.index(nm) for nm in names]]

    def to_dict(self) -> dict:
        from ..kinematics.robot_io import delta_to_dict

        return {"type": "delta", "robot": delta_to_dict(self.robot), "groups": list(self.groups),
                "rank_tol": self.rank_tol}

    @classmethod
    def from_dict(cls, d: dict) -> "DeltaProblem":
        from ..kinematics.robot_io import delta_from_dict

        return cls(delta_from_dict(d["robot"]), d["groups"], rank_tol=float(d["rank_tol"]))


def problem_from_dict(d: dict) -> IdentificationProblem:
    """An :class:`IdentificationProblem` from its ``to_dict`` record."""
    kinds = {"serial": SerialProblem, "delta": DeltaProblem}
    if not isinstance(d, dict) or d.get("type") not in kinds:
        raise DataError(f"not an identification problem record (type {d.get('type') if isinstance(d, dict) else d!r});"
                        " pass the output of IdentificationProblem.to_dict().")
    return kinds[d["type"]].from_dict(d)
