"""Geometric (kinematic) calibration of serial robots: :class:`GeometricCalibrator`.

The calibrator is a thin estimator over an identification problem
(:class:`robocal.calibrate.problem.SerialProblem`): its hyperparameters choose
the robot's parameterisation, the physics, the measurement model and the
parameters to identify; :meth:`GeometricCalibrator.fit` builds the problem for
the data (:meth:`GeometricCalibrator.problem`), starts it at the nominal
geometry with the measurement setup registered, and optimises it
(:func:`robocal.calibrate.solvers.identify`).

Identifiability is checked at the data: the identification Jacobian is
column-scaled to unit norm, and the candidates are taken in a fixed priority
order (measurement extras, base, tool, then the joint geometry); a candidate
whose scaled column lies (numerically) in the span of the ones already kept
cannot be separated from them and is fixed at its nominal value. The fixed
parameters, and the kept ones they are merged with, are named in an
:class:`IdentifiabilityWarning`; ``condition_number_`` is the condition number
of the kept scaled columns.

Optimisation: ``method="lm"`` runs MINPACK's Levenberg-Marquardt with the
analytic Jacobian (scipy's TRF when bounded); any other name runs that
:mod:`robocal.optim` population method on the RMSE, evaluated for the whole
population in one batched forward kinematics call.

Uncertainty: at the solution the calibrator keeps the linearised covariance of
the identified parameters, ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (m - p)``
(:mod:`robocal.calibrate.uncertainty`), and ``predict(q, return_std=True)``
propagates it to every prediction; :meth:`GeometricCalibrator.bootstrap`
resamples samples or runs instead.

Units: mm and radians inside; ``dh_table`` and ``to_json`` also give degrees.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator
from threadpoolctl import threadpool_limits

from .. import __version__
from ..errors import DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, UnknownNameError
from ..kinematics.robot_io import robot_param_from_dict, robot_param_to_dict
from ..measure import DistanceMeasurement, get_measurement
from ..measure.models import MEASUREMENTS
from ..report.io import write_text_atomic
from ..validation import Interval, Options, Satisfies, check_joints, decode_param, encode_param, validate_params
from . import plausibility as _plaus
from . import uncertainty as _unc
from .physics import model_robot_from_dict, model_robot_to_dict
from .problem import DEFAULT_BOUNDS, IDENTIFY_PRESETS, SerialProblem, measurement_from_dict
from .session import SESSION_PARAMS, new_session_residuals, register_calibration
from .solvers import identify as _identify

__all__ = ["GeometricCalibrator", "load_calibration", "new_session_residuals", "FORMAT", "FORMAT_VERSION",
           "DEFAULT_BOUNDS"]

FORMAT = "robocal.GeometricCalibrator"
FORMAT_VERSION = 1


def _optim_names() -> list[str]:
    """Registered population methods (the least-squares entries need residuals, not a batched loss)."""
    from .. import optim

    return [n for n in optim.names() if not getattr(optim.get(n), "least_squares", False)]


def _method_names() -> list[str]:
    return ["lm"] + _optim_names()


def _is_robot(r) -> bool:
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import ChainRobot

    return isinstance(r, (Chain, ChainRobot)) or (hasattr(r, "param_jacobian") and hasattr(r, "revolute"))


def _is_measurement(m) -> bool:
    from ..measure.models import Measurement

    return isinstance(m, Measurement)


def _is_name_list(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, str) for x in v)


def _is_pair(v) -> bool:
    return (isinstance(v, (list, tuple)) and len(v) == 2
            and all(Interval(float, 0, None, closed="neither").is_satisfied_by(x) for x in v))


def _is_bounds_dict(v) -> bool:
    if not isinstance(v, dict) or not all(isinstance(k, str) for k in v):
        return False
    pos = Interval(float, 0, None, closed="neither")
    fin = Interval(float)
    for k, x in v.items():
        if k in DEFAULT_BOUNDS or np.ndim(x) == 0:
            if not pos.is_satisfied_by(x):
                return False
        elif not (isinstance(x, (list, tuple)) and len(x) == 2 and all(fin.is_satisfied_by(t) for t in x)
                  and x[0] <= x[1]):
            return False
    return True


def _joint_numbers(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(
        isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= 1 for x in v)


#: GeometricCalibrator's hyperparameters: name -> constraints (any one satisfied)
_CONSTRAINTS = {
    "robot": [Satisfies(_is_robot, "a SerialRobot, Chain or ChainRobot (a serial chain)")],
    "measurement": [Options(lambda: list(MEASUREMENTS)),
                    Satisfies(_is_measurement, "a robocal.measure Measurement")],
    "method": [Options(_method_names, ignore_case=True)],
    "identify": [Options(lambda: list(IDENTIFY_PRESETS)), Satisfies(_is_name_list, "a non-empty list of "
                 "parameter names (robot.param_names()) or groups 'dh', 'base', 'tool'"),
                 Satisfies(lambda v: isinstance(v, str), "a parameter name")],
    "session_offsets": ["boolean"],
    "bounds": [None, Options(["box"]), Satisfies(_is_pair, "a (length_mm, angle_deg) pair of positive numbers"),
               Satisfies(_is_bounds_dict, "a dict of parameter name -> (lo, hi) with lo <= hi, or "
                         "DEFAULT_BOUNDS key -> positive half-width")],
    "pop_size": [Interval(int, 1, None)],
    "max_iter": [Interval(int, 1, None)],
    "tol": [None, Interval(float, 0, None)],
    "patience": [None, Interval(int, 1, None)],
    "seed": [None, Interval(int, 0, None), np.random.Generator],
    "progress": ["boolean"],
    "rank_tol": [Interval(float, 0, 1, closed="neither")],
    "relinearize": [None, Interval(int, 0, None)],
    "fallback_to_initial": ["boolean"],
    "method_params": [None, dict],
    # a DataError (not UnknownNameError), as before the declared table
    "parameterization": [Satisfies(lambda v: v in ("auto", "dh", "chain"), "one of 'auto', 'dh', 'chain'")],
    "rotation_weight": [Interval(float, 0, None, closed="neither"), Options(["auto"])],  # issue 25: "auto"
    "n_markers": [Interval(int, 1, None)],
    "cable_gain": ["boolean"],
    "compliance": ["boolean", Satisfies(_joint_numbers, "a non-empty list of 1-based joint numbers")],
    "compliance_model": [Options(["auto", "masses", "lumped"])],
    "thermal": ["boolean"],
    "link_masses": [None, Satisfies(lambda v: np.ndim(v) in (1, 2), "an (n,) or (n, 4) array of link masses")],
    "refine_masses": ["boolean"],
    "payload_kg": [None, Interval(float, 0, None)],
    "payload_com": [None, Satisfies(lambda v: np.shape(v) == (3,) and np.all(np.isfinite(np.asarray(v, float))),
                                    "a finite (x, y, z) point in mm")],
    "reference_temperature": [Interval(float)],
    "backlash": ["boolean", Satisfies(_joint_numbers, "a non-empty list of 1-based joint numbers")],
    "priors": [None, "boolean", Interval(float, 0, None, closed="neither"),
               Satisfies(lambda v: isinstance(v, dict) and all(isinstance(k, str) for k in v),
                         "a dict of 'length_mm' / 'angle_deg' / parameter name -> standard deviation")],
}


class GeometricCalibrator(BaseEstimator):
    """Identify a serial robot's geometry from measurements (scikit-learn style).

    Parameters
    ----------
    robot : SerialRobot
        Nominal robot (DH table, base, tool). Not modified.
    measurement : {"distance", "position", "base_position", "pose", "markers"} or Measurement
        What the data hold: ``"distance"`` (one cable length per sample to an
        unknown fixed point, y of shape (M,)), ``"position"`` (tool x, y, z in an
        external instrument frame, (M, 3)), ``"base_position"`` (tool x, y, z in
        the robot base frame, (M, 3)).
    method : str
        ``"lm"``: MINPACK's Levenberg-Marquardt with the analytic Jacobian when
        ``bounds`` is None; with a search box (``bounds`` set) scipy's
        trust-region reflective method, MINPACK taking no bounds. Or any
        population method of the :mod:`robocal.optim` registry ("pso", "ga",
        "acor", "rbmo", "mrbmo", ...); the registry's least-squares entries
        (``"lm"``, ``"trf"`` there) are not population methods and are not
        accepted here.
    identify : {"dh", "dh+tool", "dh+base", "all"} or list of str
        Robot parameters to identify (``robot.param_names()``). Whatever the
        measurement needs (base and tool for ``"position"``) is added; what it
        cannot see (base for ``"distance"`` and ``"base_position"``) is removed.
    session_offsets : bool
        ``"distance"`` only: one additive length offset per session label given
        as ``groups`` to :meth:`fit`.
    bounds : None, "box", (length_mm, angle_deg) or dict
        Search box around the initial values. None: no box for ``"lm"`` (a local
        least-squares method), the default box for population methods: DH +-2 mm /
        +-0.5 deg, base +-10 mm / +-1 deg, tool +-10 mm, Pd and offsets +-20 mm.
        ``"box"``: the default box for every method. A pair sets the
        DH half-widths. A dict maps parameter names to ``(lo, hi)`` deltas (mm or
        deg) and/or keys of ``DEFAULT_BOUNDS`` to half-widths.
    pop_size, max_iter, tol, patience : int, int, float, int or None
        Population size, iteration budget, improvement tolerance (mm of RMSE)
        and the number of consecutive iterations below it that stop a
        population method (:func:`robocal.optim.minimize`); for ``"lm"``, ``max_iter`` caps the Jacobian
        evaluations at ``max(100, 20 * max_iter)`` and ``tol`` is unused.
    seed : int, Generator or None
        Seed of the population methods.
    progress : bool
        Show a progress bar (population methods).
    rank_tol : float
        Relative tolerance of the identifiability test: a scaled column whose
        residual after projection on the kept columns is below ``rank_tol`` is
        unidentifiable.
    relinearize : int or None
        ``"lm"`` only: after a fit, re-run the identifiability test at the
        estimate and, if parameters fixed at the nominal geometry became
        identifiable, continue with them (at most this many extra rounds).
        Default None: 0 on the DH path (such DH parameters are redundant to
        first order and, freed, tend to drift to implausible values for a
        negligible gain) and 2 on the general chain (an axis tilt that the
        nominal geometry hides, e.g. of the last joint when the nominal tool
        point lies on its axis, is a real error; leaving it fixed costs about
        0.02 mm on a UR10 twin).
    parameterization : {"auto", "dh", "chain"}
        ``"dh"``: the DH parameters of a :class:`SerialRobot`; ``"chain"``: the
        general chain's errors (six per joint frame, reduced to the minimal set,
        :mod:`robocal.kinematics.chain`), continuous at parallel axes; ``"auto"``
        (default): DH for a SerialRobot with position or distance data, the chain
        for a Chain / URDF robot and for pose or marker data.
    rotation_weight : float or "auto"
        ``measurement="pose"``: mm per rad of orientation residual. ``"auto"`` (default): chosen from the
        data by an iteratively reweighted fit: fit at 100 mm/rad, set ``w = sigma_pos / sigma_rot`` (the
        RMS of the position residual components, mm, over that of the rotation-vector components, rad),
        refit, up to three fits; the weight used is ``rotation_weight_`` and the iterations
        ``rotation_weight_history_``. Other measurements ignore it.
    n_markers : int
        ``measurement="markers"``: markers on the tool (default 3).
    cable_gain : bool
        ``measurement="distance"``: also identify the sensor's relative gain
        error ``gain_error`` (``L = (1 + gain_error) |p - Pd| + offset``), a
        property of the sensor that re-registration keeps (default False).
    fallback_to_initial : bool
        Population methods: if the best point found is not better on the
        training data than the initial values (nominal geometry, fitted
        measurement setup), keep the initial values and warn with
        :class:`ConvergenceWarning`.
    method_params : dict, optional
        Extra parameters for the optimizer.
    compliance : bool or list of int
        Identify joint compliances under gravity and payload jointly with the
        geometry (:mod:`robocal.calibrate.physics`): True for every joint, or
        the 1-based joints to model. Needs a payload per sample (``fit(...,
        payload_kg=)``) or a fixed ``payload_kg``; the link masses (``link_masses``
        or the robot's ``inertials``) where there are any, otherwise the
        lumped model (``compliance_model``). A joint whose torque barely
        varies over the data (a vertical first axis) is fixed and named by the
        identifiability test. Compliances are in urad / (N m) (prismatic: um / N).
    compliance_model : {"auto", "masses", "lumped"}
        How ``compliance`` models the gravity torques. ``"masses"``: from the
        link masses (required); ``"lumped"``: no mass table, the compliance x
        mass-moment products of every loading link are identified as
        coefficients of known functions of q (``lumped_<joint>_l<link>_m`` in
        urad / m, ``..._mx/_my/_mz`` in urad; ``compliance_<joint>`` then
        multiplies the payload's torque alone, identified where the payload
        varies; see :class:`robocal.calibrate.PhysicsRobot`); no ``backlash``
        or ``refine_masses`` with it. ``"auto"`` (default): the masses where
        known, lumped otherwise.
    thermal : bool
        Identify one linear expansion coefficient of the arm (ppm / K) from a
        temperature per sample (``fit(..., temperature=)``).
    backlash : bool or list of int
        Identify each joint's backlash (urad, full lost motion): the joint
        settles half of it to the side its gravity torque pushes it, as a smooth
        sign ``tanh(tau / tau_s)`` with ``tau_s`` 2 % of the joint's largest
        torque over the training data. Needs the same masses and payload as
        ``compliance``; True for every joint, or the 1-based joints.
    link_masses : array_like, shape (n,) or (n, 4), optional
        Mass (kg) and centre of mass (mm, in the link frame: DH frame i for a DH
        robot, the frame moved by joint i for a chain) of each link; default
        the robot's ``inertials`` (robot file or URDF).
    refine_masses : bool
        Also identify the link masses (after a first round with the given ones:
        with compliance at zero the masses have no effect).
    payload_kg : float, optional
        Fixed payload (kg) used wherever no per-sample payload is given.
    payload_com : array_like, shape (3,), optional
        Payload centre of mass in the tool frame, mm (default the tool point).
    reference_temperature : float
        Temperature at which the identified geometry holds (default 20).
    priors : None, True, float, False or dict
        Gaussian priors on the joint geometry about its nominal values: the fit
        is the MAP estimate (``"lm"``; population methods search their box
        without priors). None or True (default): the weak priors of
        :data:`robocal.calibrate.problem.DEFAULT_PRIORS` (10 mm, 2.5 deg); a
        number k: k times those (0.1: manufacturing tolerances); a dict:
        ``length_mm`` / ``angle_deg`` and/or parameter name -> standard
        deviation (mm or deg). The measurement setup (instrument frame, tool,
        markers, fixed point, offsets) has no prior and is fitted first, with
        the geometry nominal; identifiability is then judged on the samples at
        each estimate. False: plain least squares as before (no setup fit
        first, identifiability at the nominal geometry, re-tested only on the
        general chain). See :mod:`robocal.calibrate.problem`.

    Notes
    -----
    Hyperparameters are declared with their constraints in ``_param_constraints``
    and checked in one place (:func:`robocal.validation.validate_params`) at the
    start of :meth:`fit`; a bad value raises :class:`robocal.errors.ParameterError`
    (a :class:`DataError`) or, for an unknown name, :class:`UnknownNameError`.
    ``get_params``, ``set_params`` and ``sklearn.base.clone`` come from
    :class:`sklearn.base.BaseEstimator`; :meth:`save` stores every
    hyperparameter and :meth:`load` restores it (a ``numpy.random.Generator``
    seed cannot be stored and comes back as None). :meth:`score` is the
    negative RMSE in mm (higher is better), as for every robocal estimator.

    Attributes
    ----------
    identified_ : list of str
        Parameters that were optimised.
    fixed_ : list of str
        Candidates fixed as unidentifiable.
    merged_ : dict
        Fixed name -> kept names it is (numerically) a combination of.
    condition_number_ : float
        Condition number of the column-scaled Jacobian of ``identified_``.
    identifiability_ : list of dict
        One entry per identifiability test (initial, and after each
        re-linearisation round): number identified, fixed names, condition number.
    errors_ : dict
        Name -> identified value minus nominal value (mm or rad) for
        ``identified_`` (extras: the identified value itself).
    extras_ : dict
        Measurement parameters (``pd_x`` ..., ``offset_<session>``), mm.
    robot_ : SerialRobot
        The calibrated robot.
    history_ : dict
        ``{"rmse": [...], "time_s": [...]}``: training RMSE (mm) per iteration.
    implausible_ : list of str
        DH errors beyond 20 mm or 5 deg (a warning names them).
    covariance_ : ndarray, shape (p, p)
        Linearised covariance of the identified parameters at the solution,
        ``s^2 (J^T J)^-1``, ``s^2 = RSS / (m - p)`` over the m equations of the
        (weighted) residual vector the fit minimised, in the order of
        ``uncertainty_.names`` (= ``identified_`` after :meth:`fit`); mm and rad.
        Fixed and merged parameters are not in it (no uncertainty of their own).
    std_errors_ : dict
        Identified name -> standard error (mm, rad, or 1 for ``gain_error``).
    intervals_ : dict
        Identified name -> (low, high) 95 % interval of the calibrated value
        (Student t with m - p degrees of freedom; mm, rad).
    uncertainty_ : ParameterCovariance
        The above with ``residual_variance``, ``dof``, ``rank``
        (:class:`robocal.calibrate.uncertainty.ParameterCovariance`).
    bootstrap_ : dict
        Only after :meth:`bootstrap`: its summary.
    problem_ : SerialProblem
        The identification problem at the nominal geometry (no bound conditions):
        what uncertainty, registration, planning and export work on, with ``theta_``.
    theta_ : ndarray
        The identified vector, ``problem_.names`` order (mm, rad).
    theta_nominal_, theta_initial_ : ndarray
        The nominal robot with the fitted extras; the start of the fit (registered base).
    theta_reference_, reference_problem_
        The "before" reference (:meth:`predict_nominal`): nominal geometry, measurement setup fitted.
    train_rmse_, time_s_, n_iter_, stop_reason_, n_samples_
    """

    def __init__(self, robot, *, measurement="distance", method="lm", identify="dh", session_offsets=False,
                 bounds=None, pop_size=50, max_iter=50, tol=1e-3, patience=None, seed=None, progress=False,
                 rank_tol=1e-6, relinearize=None, fallback_to_initial=True, method_params=None,
                 parameterization="auto", rotation_weight="auto", n_markers=3, cable_gain=False, compliance=False,
                 thermal=False, link_masses=None, refine_masses=False, payload_kg=None, payload_com=None,
                 reference_temperature=20.0, backlash=False, priors=None, compliance_model="auto"):
        self.robot = robot
        self.measurement = measurement
        self.method = method
        self.identify = identify
        self.session_offsets = session_offsets
        self.bounds = bounds
        self.pop_size = pop_size
        self.max_iter = max_iter
        self.tol = tol
        self.patience = patience
        self.seed = seed
        self.progress = progress
        self.rank_tol = rank_tol
        self.relinearize = relinearize
        self.fallback_to_initial = fallback_to_initial
        self.method_params = method_params
        self.parameterization = parameterization
        self.rotation_weight = rotation_weight
        self.n_markers = n_markers
        self.cable_gain = cable_gain
        self.compliance = compliance
        self.thermal = thermal
        self.link_masses = link_masses
        self.refine_masses = refine_masses
        self.payload_kg = payload_kg
        self.payload_com = payload_com
        self.reference_temperature = reference_temperature
        self.backlash = backlash
        self.priors = priors
        self.compliance_model = compliance_model

    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = _CONSTRAINTS

    def __repr__(self) -> str:
        return (f"GeometricCalibrator(robot={getattr(self.robot, 'name', self.robot)!r}, "
                f"measurement={self.measurement!r}, method={self.method!r})")

    # ------------------------------------------------------------------ the problem
    def problem(self, groups=None, *, measurement=None) -> SerialProblem:
        """The identification problem these hyperparameters pose (at the nominal geometry, no conditions).

        Parameters
        ----------
        groups : array_like, optional
            Session labels of the data (with ``session_offsets``: one offset each, in first-seen order).
        measurement : str or Measurement, optional
            Another measurement kind than ``self.measurement`` (e.g. for planning).

        Returns
        -------
        SerialProblem
        """
        meas = self.measurement if measurement is None else measurement
        sessions = None if groups is None else list(dict.fromkeys(np.asarray(groups).tolist()))
        return SerialProblem.from_options(
            self.robot, meas, parameterization=self.parameterization, identify=self.identify,
            rank_tol=self.rank_tol, sessions=sessions, session_offsets=self.session_offsets,
            cable_gain=self.cable_gain, rotation_weight=self._rotation_weight_value(), n_markers=self.n_markers,
            compliance=self.compliance, backlash=self.backlash, thermal=self.thermal, link_masses=self.link_masses,
            refine_masses=self.refine_masses, payload_kg=self.payload_kg, payload_com=self.payload_com,
            reference_temperature=self.reference_temperature, compliance_model=self.compliance_model)

    # ---- issue 25: the rotation weight chosen from the data (rotation_weight="auto")
    def _rotation_weight_value(self) -> float:
        """The weight (mm/rad) a problem uses: the number given, or with "auto" the one the fit chose (100 before)."""
        if isinstance(self.rotation_weight, str) and self.rotation_weight == "auto":
            return float(getattr(self, "rotation_weight_", 100.0))
        return self.rotation_weight

    def _auto_rotation_weight(self) -> bool:
        kind = self.measurement if isinstance(self.measurement, str) else None
        return kind == "pose" and isinstance(self.rotation_weight, str) and self.rotation_weight == "auto"

    # ---- end issue 25

    @property
    def has_physics(self) -> bool:
        """Whether compliance, backlash or thermal growth is modelled."""
        return bool(self.compliance) or bool(self.thermal) or bool(self.backlash)

    def relinearize_rounds(self, problem) -> int:
        """Rounds of re-testing identifiability at the estimate (``relinearize``, or the default rule)."""
        return _geometriccalibrator_relinearize_rounds(self, problem)

    def _check_method(self) -> str:
        """The method's registry name (``"lm"`` or a population method), checked."""
        return _geometriccalibrator_check_method(self)

    # ------------------------------------------------------------------ fit
    def fit(self, q, y, groups=None, *, payload_kg=None, temperature=None, payload_com=None) -> "GeometricCalibrator":
        """Identify the geometry (and the physics asked for) from joint values and measurements.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint values (rad for revolute joints, mm for prismatic).
        y : array_like, shape (M,) or (M, k)
            Measurements: cable lengths (``"distance"``), tool positions (mm), poses, markers.
        groups : array_like, shape (M,), optional
            Session label per sample; needed with ``session_offsets=True``.
        payload_kg : float or array_like (M,), optional
            Payload mass per sample, kg (with ``compliance``; default the fixed ``payload_kg``).
        temperature : float or array_like (M,), optional
            Temperature per sample (with ``thermal``).
        payload_com : array_like (3,) or (M, 3), optional
            Payload centre of mass in the tool frame per sample, mm (default ``payload_com``).

        Returns
        -------
        self

        Raises
        ------
        UnknownNameError
            Unknown method, measurement kind or parameter name.
        ShapeError, DataError
            y does not match the measurement kind, NaN rows, too few samples.
        """
        # the matrices here are small (samples x tens of parameters): multi-threaded BLAS only
        # adds contention (measured 14x slower on a loaded 2-core machine), so run it single-threaded
        with threadpool_limits(limits=1, user_api="blas"):
            if self._auto_rotation_weight():  # issue 25: the rotation weight from the data
                validate_params(self)
                return _fit_auto_weight(self, q, y, groups, payload_kg, temperature, payload_com)
            return self._fit(q, y, groups, payload_kg, temperature, payload_com)

    @property
    def physical_(self) -> dict:
        """Identified physical parameters: name -> value (urad / (N m), kg, ppm / K); empty without physics."""
        self._check_fitted()
        return dict(getattr(self.robot_, "physical", {}))

    def _fit(self, q, y, groups, payload_kg=None, temperature=None, payload_com=None):
        t_start = time.perf_counter()
        validate_params(self)
        method = self._check_method()
        if self.session_offsets and groups is None:
            kind = self.measurement if isinstance(self.measurement, str) else getattr(self.measurement, "kind", None)
            if kind == "distance":
                raise DataError("session_offsets=True needs groups=<session label per sample> in fit(q, y, groups).")
        plane = (self.measurement if isinstance(self.measurement, str) else "") == "plane"
        prob0 = self.problem(groups if self.session_offsets or plane else None)
        robot = prob0.robot
        q = check_joints(q, robot.n_joints, "q", getattr(robot, "revolute", None), getattr(robot, "limits", None))
        M = q.shape[0]
        prob = prob0.at(M, payload_kg, temperature, payload_com).settled_over(q)
        if groups is not None:
            groups = np.asarray(groups)
            if groups.shape != (M,):
                raise DataError(f"groups must have one session label per sample, shape ({M},), got {groups.shape}.")
        meas = prob.measurement
        Y = meas.check_y(y, M, "y")
        names, D = prob.names, prob.D
        n_eq = M * meas.n_values
        # with priors the geometry is regularised (the rank test keeps what the samples can see); the
        # measurement setup has no prior and needs the equations
        need = len([i for i in prob.candidates if i in set(prob.setup_indices())]) + 1 \
            if self.priors is not False and self._check_method() == "lm" else len(prob.candidates)
        if n_eq < need:
            raise DataError(
                f"too few samples: {M} sample(s) give {n_eq} equation(s) for {len(prob.candidates)} parameters to "
                f"identify (measurement={meas.kind!r}, identify={self.identify!r}); measure at least "
                f"{int(np.ceil(need / meas.n_values))} poses (several times that is advisable) or "
                "identify fewer parameters.")

        # nominal robot, registered base, fitted extras (with priors: the whole measurement setup fitted)
        theta0 = prob.initial_theta(q, Y, groups, fit_setup=self.priors is not False)
        self.theta_nominal_ = prob.nominal_theta(theta0[D:])
        self.theta_initial_ = theta0.copy()
        self.theta_reference_, self.reference_problem_ = prob.reference(q, Y, groups=groups)

        t_opt = time.perf_counter()
        self.relinearize_ = self.relinearize_rounds(prob)
        sigma = prob.prior_sigmas(self.priors)
        sol = _identify(prob, q, Y, groups, theta0, method=method, bounds=self.bounds, relinearize=self.relinearize_,
                        prior=None if self.priors is False else (self.theta_nominal_, sigma),
                        max_iter=self.max_iter, pop_size=self.pop_size,
                        tol=self.tol, patience=self.patience, seed=self.seed, progress=self.progress,
                        fallback_to_initial=self.fallback_to_initial, method_params=self.method_params)
        self.prior_sigma_ = sol.prior_sigma  # None: no priors (population methods, priors=False)
        theta, dec = sol.theta, sol.decision
        if dec.fixed:
            desc = "; ".join(f"{names[i]}" + (f" (merged with {', '.join(dec.merged.get(names[i], []))})"
                                              if dec.merged.get(names[i]) else " (no effect)") for i in dec.fixed)
            warnings.warn(
                f"{len(dec.fixed)} parameter(s) cannot be identified from these data and stay at their initial "
                f"values: {desc}. Identified {len(dec.kept)} parameters; condition number of the scaled Jacobian "
                f"{dec.condition_number:.3g}.", IdentifiabilityWarning, stacklevel=3)
        self.identifiability_ = sol.rounds
        self.theta_ = theta
        self.param_names_ = list(names)
        self.identified_ = [names[i] for i in dec.kept]
        self.fixed_ = [names[i] for i in dec.fixed]
        self.merged_ = dec.merged
        self.condition_number_ = dec.condition_number
        self.measurement_ = meas
        self.method_ = method
        self.problem_ = prob.unbound()
        self.robot_nominal_ = self.problem_.robot
        self.robot_ = self.robot_nominal_.from_param_vector(theta[:D])
        self.extras_ = dict(zip(meas.extra_names(), theta[D:].tolist()))
        if isinstance(meas, DistanceMeasurement) and meas.sessions:
            idx = meas._session_index(groups, M)
            counts = np.bincount(idx[idx >= 0], minlength=len(meas.sessions))
            meas.default_offset = float(np.sum(theta[D + 3:D + 3 + len(meas.sessions)] * counts) / max(counts.sum(), 1))
        self.errors_ = {names[i]: float(theta[i] - (self.theta_nominal_[i] if i < D else 0.0)) for i in dec.kept}
        self.implausible_ = _plaus.warn_implausible_geometry(self, prob)
        self.history_ = sol.history
        self.n_iter_ = sol.n_iter
        self.stop_reason_ = sol.stop_reason
        self.n_samples_ = M
        self.n_features_in_ = robot.n_joints
        self.time_s_ = time.perf_counter() - t_opt
        self.fit_time_s_ = time.perf_counter() - t_start
        r = self.residuals(q, Y if meas.n_values > 1 else Y[:, 0], groups, payload_kg=payload_kg,
                           temperature=temperature, payload_com=payload_com)
        self.train_rmse_ = float(np.sqrt(np.mean(np.sum(np.atleast_2d(r.T).T ** 2, axis=-1) if r.ndim > 1 else r**2)))
        self.set_uncertainty(prob.covariance(theta, np.asarray(dec.kept, int), q, Y, groups, prior=None if
                                             sol.prior_sigma is None else (self.theta_nominal_, sigma, sol.noise)))
        _plaus.warn_negative_compliance(self)
        return self

    # ------------------------------------------------------------------ uncertainty
    def set_uncertainty(self, cov) -> None:
        """Set ``uncertainty_``, ``covariance_``, ``std_errors_`` and ``intervals_`` (None: none known)."""
        vals = [] if cov is None else [self.theta_[self.param_names_.index(nm)] for nm in cov.names]
        _unc.set_estimator_uncertainty(self, cov, vals)

    def _require_uncertainty(self):
        self._check_fitted()
        cov = getattr(self, "uncertainty_", None)
        if cov is None:
            raise DataError("this calibration has no parameter covariance (a file written by an older robocal); "
                            "refit it with this robocal to get standard errors and predicted uncertainties.")
        return cov

    def parameter_intervals(self, level: float = _unc.LEVEL) -> dict:
        """Confidence intervals of the identified parameters' calibrated values.

        Parameters
        ----------
        level : float
            Confidence level (0.95: Student t quantile with m - p degrees of freedom, about 1.96).

        Returns
        -------
        dict
            Name -> (low, high), mm or rad (1 for ``gain_error``). Fixed and
            merged parameters are absent: they have no uncertainty of their own.
        """
        cov = self._require_uncertainty()
        vals = np.array([self.theta_[self.param_names_.index(nm)] for nm in cov.names], float)
        iv = cov.intervals(vals, level) if cov.names else np.zeros((0, 2))
        return {nm: (float(a), float(b)) for nm, (a, b) in zip(cov.names, iv)}

    def prediction_jacobian(self, q, groups=None, *, payload_kg=None, temperature=None):
        """Jacobian (M, k, p) of :meth:`predict` with respect to the covariance's parameters, and that covariance."""
        cov = self._require_uncertainty()
        prob = self.problem_.at(q.shape[0], payload_kg, temperature)
        return prob.prediction_jacobian(self.theta_, q, cov.names, groups), cov

    def predict_covariance(self, q, groups=None, *, payload_kg=None, temperature=None) -> np.ndarray:
        """Covariance of the predicted measurement propagated from the parameter covariance.

        ``C_i = J_i Cov J_i^T`` with ``J_i`` the Jacobian of sample i's
        prediction with respect to the identified parameters (linearised at the
        solution): the uncertainty of the model's prediction, not of a new noisy
        measurement (add ``uncertainty_.residual_variance`` for that).

        Returns
        -------
        ndarray, shape (M, k, k)
            k = 3 for positions (mm^2), 1 for distances, 6 for poses (position
            mm, then the orientation error as a world-frame rotation vector, rad),
            3 m for m markers.
        """
        q = self._joints(q)
        J, cov = self.prediction_jacobian(q, groups, payload_kg=payload_kg, temperature=temperature)
        return _unc.propagate_covariance(J, cov.covariance)

    def predict_uncertainty(self, q, groups=None, *, level: float = _unc.LEVEL) -> dict:
        """Prediction with its standard deviation and confidence interval at any target: ``prediction``, ``std``,
        ``lower``, ``upper`` (Student t, the fit's m - p degrees of freedom), ``covariance`` (M, k, k) and, for
        positions, ``radius`` (M,) mm, as :func:`robocal.calibrate.uncertainty.prediction_summary` returns them.
        """
        q = self._joints(q)
        J, cov = self.prediction_jacobian(q, groups)
        return _unc.prediction_summary(self.predict(q, groups), J, cov, level)

    def bootstrap(self, q, y, groups=None, *, n: int = 100, seed=0, runs=None, level: float = _unc.LEVEL) -> dict:
        """Bootstrap the identified parameters: refit on resampled samples, or whole runs (``runs``).

        Each resample refits a clone (``identify`` restricted to the parameters
        identified here, no re-linearisation); see
        :func:`robocal.calibrate.uncertainty.bootstrap_calibrator`. Sets ``bootstrap_``.
        """
        self.bootstrap_ = _unc.bootstrap_calibrator(self, q, y, groups, n=n, seed=seed, runs=runs, level=level)
        return self.bootstrap_

    # ------------------------------------------------------------------ predict
    def _check_fitted(self):
        if not hasattr(self, "theta_"):
            raise NotFittedError("this GeometricCalibrator is not fitted yet; call fit(q, y) first (or load a saved one).")

    def _joints(self, q, name: str = "q") -> np.ndarray:
        self._check_fitted()
        return check_joints(q, self.n_features_in_, name, getattr(self.robot_, "revolute", None),
                            getattr(self.robot_, "limits", None))

    def bound_robot(self, M: int, payload_kg=None, temperature=None, payload_com=None):
        """The calibrated robot under the conditions of M samples (:meth:`SerialProblem.bind`)."""
        return self.problem_.bind(self.robot_, M, payload_kg, temperature, payload_com)

    def predict(self, q, groups=None, return_std: bool = False, *, payload_kg=None, temperature=None,
                payload_com=None):
        """Predicted measurement of the calibrated robot.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint values.
        groups : array_like, shape (M,), optional
            Session labels (with session offsets; unknown sessions get the mean offset).
        return_std : bool
            Also return the standard deviation of each predicted value, propagated
            from ``covariance_`` (:meth:`predict_covariance`).
        payload_kg : float or array_like (M,), optional
            Payload per sample, kg: needed by a model with compliance unless it
            was fitted with a fixed ``payload_kg``.
        temperature : float or array_like (M,), optional
            Temperature per sample: needed by a model with thermal growth.
        payload_com : array_like (3,) or (M, 3), optional
            Payload centre of mass in the tool frame, mm.

        Returns
        -------
        ndarray, shape (M,) for ``"distance"`` or (M, k), mm.
            With ``return_std``: ``(prediction, std)``, both of that shape.

        Raises
        ------
        NotFittedError
            Not fitted.
        DataError
            ``return_std`` on a calibration loaded from a file without covariance.
        """
        q = self._joints(q)
        D = self.problem_.D
        rb = self.bound_robot(q.shape[0], payload_kg, temperature, payload_com)
        out = self.measurement_.predict(rb, q, self.theta_[D:], groups)
        out = out[:, 0] if self.measurement_.n_values == 1 else out
        if not return_std:
            return out
        J, cov = self.prediction_jacobian(q, groups, payload_kg=payload_kg, temperature=temperature)
        var = np.einsum("mip,pq,miq->mi", J, cov.covariance, J)
        std = np.sqrt(np.clip(var, 0.0, None))
        return out, (std[:, 0] if out.ndim == 1 else std)

    def predict_nominal(self, q, groups=None) -> np.ndarray:
        """Predicted measurement of the nominal robot, the "before calibration" reference.

        robocal's one definition of "before", used by ``calibrate``, ``demo``
        and every ``reproduce``: the nominal geometry with only the unknown
        measurement setup fitted by least squares on the training data (the
        instrument frame and tool offset for ``"position"``, the tool offset for
        ``"base_position"``, the fixed point ``Pd`` for ``"distance"``; no
        per-session offsets). It does not depend on the calibration method,
        its bounds or its options, so one data set and split has one "before".
        ``groups`` is accepted for symmetry with :meth:`predict` and ignored.
        """
        q = self._joints(q)
        ref, th = self.reference_problem_, self.theta_reference_
        out = ref.measurement.predict(ref.reference_robot(th), q, th[ref.D:], None)
        return out[:, 0] if self.measurement_.n_values == 1 else out

    def compensate(self, targets, *, q0=None, payload_kg=None, temperature=None, payload_com=None,
                   tol: float = 1e-3, max_iter: int = 30, return_info: bool = False):
        """Corrected joint commands that make the calibrated model land on the targets.

        :func:`robocal.calibrate.session.model_commands`: the command is iterated
        ``q <- q + J(q)^+ (p* - p_model(q))`` with the model's deflection under the
        payload and the thermal growth inside. ``targets`` are nominal joint
        commands (M, n) (their target: :meth:`predict_nominal`) or tool positions
        (M, 3) in the measurement frame, mm (then ``q0`` is needed). With
        ``return_info``: ``(q, info)``, info with the model-predicted landing error.
        """
        from .session import model_commands

        return model_commands(self, targets, q0=q0, payload_kg=payload_kg, temperature=temperature,
                              payload_com=payload_com, tol=tol, max_iter=max_iter, return_info=return_info)

    def residuals(self, q, y, groups=None, *, payload_kg=None, temperature=None, payload_com=None) -> np.ndarray:
        """Measured minus predicted values: (M,) for distances, (M, k) otherwise, mm.

        ``payload_kg``, ``temperature`` and ``payload_com`` as for :meth:`predict`.
        """
        q = self._joints(q)
        Y = self.measurement_.check_y(y, q.shape[0], "y")
        rb = self.bound_robot(q.shape[0], payload_kg, temperature, payload_com)
        pred = self.measurement_.predict(rb, q, self.theta_[self.problem_.D:], groups)
        r = self.measurement_.difference(Y, pred)
        return r[:, 0] if self.measurement_.n_values == 1 else r

    def score(self, q, y, groups=None, *, payload_kg=None, temperature=None) -> float:
        """Negative RMSE in mm of :meth:`residuals` (higher is better; 0 is a perfect fit).

        The RMSE is ``sqrt(mean_i |r_i|^2)`` over the samples, ``|r_i|`` the
        Euclidean norm of sample i's residual (the absolute value for distances).
        Every robocal estimator's ``score`` has this meaning (not scikit-learn's R^2).
        """
        r = self.residuals(q, y, groups, payload_kg=payload_kg, temperature=temperature)
        return -float(np.sqrt(np.mean(r**2 if r.ndim == 1 else np.sum(r**2, axis=1))))

    # ------------------------------------------------------------------ re-registration
    #: what each measurement kind can re-register, and its default
    SESSION_PARAMS = SESSION_PARAMS

    def register(self, q, y, *, params="auto", session="registered", extra=None) -> "GeometricCalibrator":
        """Re-register this calibration to a new measurement session from a few points.

        The identified geometry stays; only the session's parameters are
        re-identified: the instrument frame (``"base"``), the cable's length
        offset (``"offset"``), its fixed point (``"fixed_point"``) or the marker
        offsets (``"markers"``); ``"auto"``: offset for distance, base otherwise.
        ``extra`` (shape like y) is a further predicted error added during the
        registration (a learned stage's). The original is not changed; see
        :func:`robocal.calibrate.session.register_calibration`.

        Returns
        -------
        GeometricCalibrator
            A new fitted calibrator for the new session, with ``registration_``.

        Raises
        ------
        DataError
            Too few points (the message says the minimum), points that cannot
            fix the parameters (a rank test), nothing to register.
        """
        return register_calibration(self, q, y, params=params, session=session, extra=extra)

    # ------------------------------------------------------------------ reporting
    def dh_table(self) -> list[dict]:
        """Calibrated DH table, one row per joint: nominal, calibrated and error (mm, deg)."""
        self._check_fitted()
        return _dh_rows(self)

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> dict:
        """JSON-able dict of the fitted calibration (versioned)."""
        self._check_fitted()
        return _to_json(self)

    def save(self, path) -> Path:
        """Write :meth:`to_json` to ``path`` atomically; returns the path."""
        path = Path(path)
        write_text_atomic(path, json.dumps(self.to_json(), indent=2))
        return path

    @classmethod
    def from_json(cls, obj: dict) -> "GeometricCalibrator":
        """Rebuild a fitted calibrator from :meth:`to_json` output.

        Raises
        ------
        ModelFileError
            Wrong format, unknown version or missing fields.
        """
        return _from_json(cls, obj)

    @classmethod
    def load(cls, path) -> "GeometricCalibrator":
        """Read a calibration written by :meth:`save`.

        Raises
        ------
        ModelFileError
            File unreadable, not JSON, wrong format or version.
        """
        path = Path(path)
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ModelFileError(f"calibration file {str(path)!r} does not exist; check the path.") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelFileError(f"calibration file {str(path)!r} is not valid JSON ({exc}); it is corrupt, refit "
                                 "and save again.") from None
        return cls.from_json(obj)


def _fit_auto_weight(self, q, y, groups, payload_kg, temperature, payload_com, fits: int = 3):
    """:meth:`GeometricCalibrator.fit` with ``rotation_weight="auto"`` (pose data).

    Iteratively reweighted: w = sigma_pos / sigma_rot of the last fit's residuals, refit (at most ``fits``).
    """
    w, hist = 100.0, []
    for k in range(fits):
        self.rotation_weight_ = w
        self._fit(q, y, groups, payload_kg, temperature, payload_com)
        r = np.asarray(self.residuals(q, y, groups, payload_kg=payload_kg, temperature=temperature,
                                      payload_com=payload_com), float)
        sp, sr = float(np.sqrt(np.mean(r[:, :3] ** 2))), float(np.sqrt(np.mean(r[:, 3:6] ** 2)))
        hist.append({"rotation_weight_mm_per_rad": w, "position_rms_mm": sp, "orientation_rms_rad": sr})
        # 3 significant digits: a weight is a setting, and refits on the same data (folds, the final fit,
        # bootstrap) then use exactly the same one despite last-bit differences in the residuals
        w_new = float(f"{np.clip(sp / sr, 1e-3, 1e7):.3g}") if sr > 0 and np.isfinite(sp / sr) else w
        if k == fits - 1 or abs(np.log(w_new / w)) < 0.02:
            break
        w = w_new
    self.rotation_weight_ = w
    self.rotation_weight_history_ = hist
    return self


def load_calibration(path) -> GeometricCalibrator:
    """Read a calibration file written by :meth:`GeometricCalibrator.save`."""
    return GeometricCalibrator.load(path)


def _dh_rows(cal) -> list[dict]:
    """:meth:`GeometricCalibrator.dh_table` of a fitted calibrator."""
    if not hasattr(cal.robot_nominal_, "dh"):
        raise DataError("this calibration uses the general chain parameterisation, which has no DH table; "
                        "use parameter rows (robocal.calibrate.runner.parameter_rows) or export it "
                        "(robocal.calibrate.export).")
    nom = np.asarray(cal.robot_nominal_.dh, float)
    val = np.asarray(cal.robot_.dh, float)
    rows = []
    for j in range(nom.shape[0]):
        row = {"joint": j + 1}
        for c, (nm, ang) in enumerate([("theta", True), ("d", False), ("a", False), ("alpha", True)]):
            unit = "deg" if ang else "mm"
            f = np.rad2deg if ang else (lambda v: v)
            row[f"{nm}_{unit}"] = float(f(val[j, c]))
            row[f"d{nm}_{unit}"] = float(f(val[j, c] - nom[j, c]))
        rows.append(row)
    return rows


def _to_json(cal) -> dict:
    rb = cal.robot_nominal_
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "robocal_version": __version__,
        "hyperparameters": _params_to_json(cal.get_params(deep=False)),
        "robot": model_robot_to_dict(rb),
        "calibrated_robot": model_robot_to_dict(cal.robot_),
        "measurement": cal.measurement_.to_dict(),
        "param_names": cal.param_names_,
        "theta": cal.theta_.tolist(),
        "theta_nominal": cal.theta_nominal_.tolist(),
        "theta_initial": cal.theta_initial_.tolist(),
        "theta_reference": cal.theta_reference_.tolist(),
        "identified": cal.identified_,
        "fixed": cal.fixed_,
        "merged": cal.merged_,
        "condition_number": cal.condition_number_ if np.isfinite(cal.condition_number_) else None,
        "errors": cal.errors_,
        "extras": cal.extras_,
        "dh_table": cal.dh_table() if hasattr(rb, "dh") else None,
        "history": cal.history_,
        "train_rmse_mm": cal.train_rmse_,
        "n_samples": cal.n_samples_,
        "n_iter": cal.n_iter_,
        "stop_reason": cal.stop_reason_,
        "time_s": cal.time_s_,
        "registration": getattr(cal, "registration_", None),
        "rotation_weight": getattr(cal, "rotation_weight_", None),  # issue 25: the weight an "auto" fit chose
        "covariance": _unc.covariance_to_json(getattr(cal, "uncertainty_", None)),
        "bootstrap": _unc.bootstrap_to_json(getattr(cal, "bootstrap_", None)),
    }


def _from_json(cls, obj):
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        got = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        raise ModelFileError(f"not a robocal geometric calibration (format field is {got!r}); pass a file written by "
                             "GeometricCalibrator.save.")
    if obj.get("version") != FORMAT_VERSION:
        raise ModelFileError(
            f"calibration file version {obj.get('version')!r} (written by robocal "
            f"{obj.get('robocal_version', 'unknown')}) is not supported (this robocal {__version__} reads version "
            f"{FORMAT_VERSION}); refit and save with this version.")
    try:
        robot = model_robot_from_dict(obj["robot"])
        meas = measurement_from_dict(obj["measurement"])
        self = cls(**_params_from_json(obj["hyperparameters"], robot))
        theta = np.asarray(obj["theta"], float)
        self.theta_ = theta
        self.problem_ = SerialProblem(robot, meas, identify=self.identify, rank_tol=self.rank_tol)
        D = self.problem_.D
        self.theta_nominal_ = np.asarray(obj["theta_nominal"], float)
        self.theta_initial_ = np.asarray(obj["theta_initial"], float)
        ref = obj.get("theta_reference")
        self.theta_reference_ = np.asarray(obj["theta_initial"] if ref is None else ref, float)
        # older files (no theta_reference): the reference had the session offsets
        self.reference_problem_ = self.problem_ if ref is None else \
            self.problem_.replace(measurement=meas.without_sessions())
        self.param_names_ = list(obj["param_names"])
        self.identified_ = list(obj["identified"])
        self.fixed_ = list(obj["fixed"])
        self.merged_ = dict(obj["merged"])
        cn = obj["condition_number"]
        self.condition_number_ = float("inf") if cn is None else float(cn)
        self.measurement_ = meas
        self.method_ = str(self.method).lower()
        self.robot_nominal_ = robot
        self.robot_ = robot.from_param_vector(theta[:D])
        self.extras_ = dict(obj["extras"])
        self.errors_ = {k: float(v) for k, v in obj["errors"].items()}
        self.history_ = obj["history"]
        self.train_rmse_ = float(obj["train_rmse_mm"])
        self.n_samples_ = int(obj["n_samples"])
        self.n_iter_ = int(obj["n_iter"])
        self.stop_reason_ = obj["stop_reason"]
        self.time_s_ = float(obj["time_s"])
        self.n_features_in_ = robot.n_joints
        self.implausible_ = []
        if obj.get("registration") is not None:
            self.registration_ = dict(obj["registration"])
        if obj.get("rotation_weight") is not None:  # issue 25
            self.rotation_weight_ = float(obj["rotation_weight"])
        if theta.size != len(self.param_names_):
            raise ValueError("theta length does not match param_names")
        unc = _unc.covariance_from_json(obj.get("covariance"))
        if unc is not None and any(nm not in self.param_names_ for nm in unc.names):
            raise ValueError("covariance names parameters that are not in param_names")
        self.set_uncertainty(unc)
        if obj.get("bootstrap") is not None:
            self.bootstrap_ = _unc.bootstrap_from_json(obj["bootstrap"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"calibration file is incomplete or corrupt ({type(exc).__name__}: {exc}); refit and "
                             "save again.") from None
    return self


def _params_to_json(params: dict) -> dict:
    """Every hyperparameter in a JSON form that :func:`_params_from_json` restores exactly."""
    out = {}
    for k, v in params.items():
        if k == "robot":
            out[k] = robot_param_to_dict(v)
        elif k == "measurement" and not isinstance(v, str):
            out[k] = {"__measurement__": v.to_dict()}
        elif k == "seed" and isinstance(v, np.random.Generator):
            out[k] = None  # a Generator's state is not stored
        else:
            out[k] = encode_param(v)
    return out


def _params_from_json(hp: dict, nominal) -> dict:
    """Constructor keywords from a file's ``hyperparameters`` (older files: defaults, nominal robot)."""
    params = {}
    for k, v in hp.items():
        if k == "robot":
            params[k] = robot_param_from_dict(v)
        elif k == "measurement" and isinstance(v, dict) and "__measurement__" in v:
            d = dict(v["__measurement__"])
            params[k] = get_measurement(d.pop("kind"), **d)
        else:
            params[k] = decode_param(v)
    params.setdefault("robot", nominal)
    return params


def _geometriccalibrator_relinearize_rounds(self, problem) -> int:
    """Rounds of re-testing identifiability at the estimate: ``relinearize``, or by default 3 with priors
    (a parameter freed at the estimate is held near nominal by its prior) and, without priors, 0 on the DH
    path and 2 on the general chain (whose errors freed at the estimate are physical)."""
    r = self.relinearize
    if r is None:
        r = 3 if self.priors is not False else (2 if hasattr(problem.robot, "chain") else 0)
    elif isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
        raise DataError(f"relinearize must be a non-negative integer or None (automatic), got {r!r}.")
    if getattr(problem.robot, "_refine", False):  # masses act only once a compliance is nonzero
        r = max(int(r), 1)
    return int(r)


def _geometriccalibrator_check_method(self) -> str:
    m = str(self.method).lower()
    if m == "lm":
        return m
    valid = _optim_names()
    if m not in valid:
        raise UnknownNameError(f"unknown calibration method {self.method!r}; choose 'lm' or one of "
                               f"{', '.join(v for v in valid if v != 'lm')}.")
    return m
