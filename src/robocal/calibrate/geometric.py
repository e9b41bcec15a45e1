"""Geometric (kinematic) calibration of serial robots: :class:`GeometricCalibrator`.

The calibrator identifies the errors of a robot's DH parameters, plus the
parameters its measurement model needs (instrument base transform and tool
offset for ``"position"``, the fixed point ``Pd`` and optional per-session
length offsets for ``"distance"``), from joint values and measurements.

Before optimising it checks identifiability at the data: the identification
Jacobian (measurement values by candidate parameters) is column-scaled to unit
norm, and the candidates are taken in a fixed priority order (measurement
extras, base, tool, then DH row by row); a candidate whose scaled column lies
(numerically) in the span of the ones already kept cannot be separated from
them and is fixed at its nominal value. The fixed parameters, and the kept
ones they are merged with, are named in an :class:`IdentifiabilityWarning`;
``condition_number_`` is the condition number of the kept scaled columns.

Optimisation: ``method="lm"`` runs MINPACK's Levenberg-Marquardt (``lmder``
through :func:`scipy.optimize.leastsq`, Jacobian column scaling; scipy's TRF
when bounded) with the analytic Jacobian, evaluated by
:class:`robocal.measure.models.LeastSquaresProblem` (one kinematics pass per
trial point, only the identified columns); any other name runs that :mod:`robocal.optim` population
method on the RMSE, evaluated for the whole population in one batched forward
kinematics call.

Uncertainty: at the solution the calibrator keeps the linearised covariance of
the identified parameters, ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (m - p)``
(:mod:`robocal.calibrate.uncertainty`; fixed and merged parameters have none),
their standard errors and 95 % intervals, and ``predict(q, return_std=True)``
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
from scipy.optimize import least_squares, leastsq
from sklearn.base import BaseEstimator
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from .. import __version__
from ..errors import ConvergenceWarning, DataError, IdentifiabilityWarning, ModelFileError, NotFittedError, UnknownNameError
from ..measure import DistanceMeasurement, get_measurement, tool_positions_batch
from ..measure.models import MEASUREMENTS, LeastSquaresProblem
from ..report.io import write_text_atomic
from . import uncertainty as _unc
from ..validation import Interval, Options, Satisfies, check_joints, decode_param, encode_param, validate_params

__all__ = ["GeometricCalibrator", "load_calibration", "new_session_residuals", "FORMAT", "FORMAT_VERSION"]

FORMAT = "robocal.GeometricCalibrator"
FORMAT_VERSION = 1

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

#: layout groups of the physical parameters (robocal.calibrate.physics)
_PHYSICS_GROUPS = ("compliance", "backlash", "mass", "thermal")

_IDENTIFY_PRESETS = {"dh": ("dh",), "dh+tool": ("dh", "tool"), "dh+base": ("dh", "base"),
                     "all": ("dh", "base", "tool")}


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
    rotation_weight : float
        ``measurement="pose"``: mm per rad of orientation residual (default 100).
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
        the 1-based joints to model. Needs link masses (``link_masses`` or the
        robot's ``inertials``) and a payload per sample (``fit(...,
        payload_kg=)``) or a fixed ``payload_kg``. A joint whose torque barely
        varies over the data (a vertical first axis) is fixed and named by the
        identifiability test. Compliances are in urad / (N m) (prismatic: um / N).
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
    train_rmse_, time_s_, n_iter_, stop_reason_, n_samples_
    """

    def __init__(self, robot, *, measurement="distance", method="lm", identify="dh", session_offsets=False,
                 bounds=None, pop_size=50, max_iter=50, tol=1e-3, patience=None, seed=None, progress=False,
                 rank_tol=1e-6, relinearize=None, fallback_to_initial=True, method_params=None,
                 parameterization="auto", rotation_weight=100.0, n_markers=3, cable_gain=False, compliance=False,
                 thermal=False, link_masses=None, refine_masses=False, payload_kg=None, payload_com=None,
                 reference_temperature=20.0, backlash=False):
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

    # ------------------------------------------------------------------ declared hyperparameters
    #: name -> constraints (any one satisfied); checked by validate_params at the start of fit
    _param_constraints = {
        "robot": [Satisfies(_is_robot, "a SerialRobot, Chain or ChainRobot (a serial chain)")],
        "measurement": [Options(lambda: list(MEASUREMENTS)),
                        Satisfies(_is_measurement, "a robocal.measure Measurement")],
        "method": [Options(_method_names, ignore_case=True)],
        "identify": [Options(lambda: list(_IDENTIFY_PRESETS)), Satisfies(_is_name_list, "a non-empty list of "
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
        "rotation_weight": [Interval(float, 0, None, closed="neither")],
        "n_markers": [Interval(int, 1, None)],
        "cable_gain": ["boolean"],
        "compliance": ["boolean", Satisfies(lambda v: isinstance(v, (list, tuple)) and len(v) > 0 and all(
            isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= 1 for x in v),
            "a non-empty list of 1-based joint numbers")],
        "thermal": ["boolean"],
        "link_masses": [None, Satisfies(lambda v: np.ndim(v) in (1, 2), "an (n,) or (n, 4) array of link masses")],
        "refine_masses": ["boolean"],
        "payload_kg": [None, Interval(float, 0, None)],
        "payload_com": [None, Satisfies(lambda v: np.shape(v) == (3,) and np.all(np.isfinite(np.asarray(v, float))),
                                        "a finite (x, y, z) point in mm")],
        "reference_temperature": [Interval(float)],
        "backlash": ["boolean", Satisfies(lambda v: isinstance(v, (list, tuple)) and len(v) > 0 and all(
            isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= 1 for x in v),
            "a non-empty list of 1-based joint numbers")],
    }

    def __repr__(self) -> str:
        return (f"GeometricCalibrator(robot={getattr(self.robot, 'name', self.robot)!r}, "
                f"measurement={self.measurement!r}, method={self.method!r})")

    # ------------------------------------------------------------------ helpers
    def _model_robot(self, kind: str):
        """The robot the fit works on: the DH kernel, or the general chain (its errors as parameters).

        ``parameterization="auto"`` keeps a :class:`SerialRobot` on its DH parameters for
        position and distance data and uses the general chain for a :class:`Chain` input
        and for measurements that need the tool orientation (pose, markers).
        """
        from ..kinematics.chain import Chain
        from ..kinematics.chain_robot import ChainRobot, as_chain_robot

        r = self.robot
        par = self.parameterization
        if par not in ("auto", "dh", "chain"):
            raise DataError(f"parameterization must be 'auto', 'dh' or 'chain', got {par!r}.")
        needs_frames = bool(getattr(MEASUREMENTS.get(kind), "needs_frames", False))
        if isinstance(r, (Chain, ChainRobot)):
            if par == "dh":
                raise DataError("parameterization='dh' needs a DH robot (SerialRobot); this robot is a general "
                                "chain: use parameterization='chain' (or 'auto').")
            return as_chain_robot(r)
        if not hasattr(r, "param_jacobian") or not hasattr(r, "revolute"):
            raise DataError(f"robot must be a SerialRobot, Chain or ChainRobot (a serial chain), got {type(r).__name__}.")
        if par == "chain" or (par == "auto" and needs_frames):
            if par == "dh":
                raise DataError(f"measurement {kind!r} needs the tool orientation, which the DH path does not give; "
                                "use parameterization='chain' (or 'auto').")
            return as_chain_robot(r)
        if par == "dh" and needs_frames:
            raise DataError(f"measurement {kind!r} needs the tool orientation, which the DH path does not give; "
                            "use parameterization='chain' (or 'auto').")
        return r

    @staticmethod
    def _layout(robot):
        from ..kinematics.layout import serial_layout

        lay = getattr(robot, "layout", None)
        return lay if lay is not None else serial_layout(robot)

    def _relinearize_rounds(self, robot) -> int:
        """Rounds of re-testing identifiability at the estimate: ``relinearize``, or by default 0 on
        the DH path and 2 on the general chain (whose errors freed at the estimate are physical)."""
        r = self.relinearize
        if r is None:
            return 2 if hasattr(robot, "chain") else 0
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise DataError(f"relinearize must be a non-negative integer or None (automatic), got {r!r}.")
        return int(r)

    def _check_method(self) -> str:
        m = str(self.method).lower()
        if m == "lm":
            return m
        valid = _optim_names()
        if m not in valid:
            raise UnknownNameError(f"unknown calibration method {self.method!r}; choose 'lm' or one of {', '.join(v for v in valid if v != 'lm')}.")
        return m

    def _robot_groups(self, robot) -> list[str]:
        """Per robot parameter: "dh" (geometry of a joint), "base" or "tool"."""
        return [g if g in ("base", "tool") else ("physics" if g in _PHYSICS_GROUPS else "dh")
                for g in self._layout(robot).groups]

    def _candidates(self, robot, meas) -> list[int]:
        """Indices into the full vector (robot params then extras) of the candidate parameters."""
        names = robot.param_names()
        groups = self._robot_groups(robot)
        ident = self.identify
        if isinstance(ident, str):
            if ident not in _IDENTIFY_PRESETS:
                if ident in names:
                    ident = [ident]
                else:
                    raise UnknownNameError(
                        f"identify={ident!r} is not a preset; use one of {', '.join(_IDENTIFY_PRESETS)} "
                        "or a list of parameter names from robot.param_names()."
                    )
        if isinstance(ident, str):
            want = {i for i, g in enumerate(groups) if g in _IDENTIFY_PRESETS[ident]}
        else:
            want = set()
            for nm in ident:
                if nm in names:
                    want.add(names.index(nm))
                elif nm in ("dh", "base", "tool"):
                    want |= {i for i, g in enumerate(groups) if g == nm}
                else:
                    raise UnknownNameError(
                        f"identify names unknown parameter {nm!r}; valid names are {', '.join(names)}."
                    )
        want |= {i for i, g in enumerate(groups) if g in meas.robot_groups or g == "physics"}
        want -= {i for i, g in enumerate(groups) if g in meas.robot_excluded}
        if hasattr(robot, "chain") and ident == "dh" or (isinstance(ident, str) and ident in _IDENTIFY_PRESETS
                                                          and hasattr(robot, "chain")):
            # general chain: of each joint's six errors only the structurally minimal ones are candidates
            # (the others commute with the joint and are carried by later frames)
            minimal = set(robot.chain.minimal_params("pose"))
            want = {i for i in want if groups[i] != "dh" or names[i] in minimal}
        D = len(names)
        return sorted(want) + [D + k for k in range(len(meas.extra_names()))]

    def _priority(self, idx: int, groups: list[str]) -> tuple:
        """Order of the identifiability test: measurement extras, base, tool, then joint geometry."""
        if idx >= len(groups):
            return (0, idx)
        return ({"base": 1, "tool": 2, "physics": 4}.get(groups[idx], 3), idx)

    def _half_widths(self, all_names: list[str], robot) -> tuple[np.ndarray, np.ndarray]:
        """Default (lo, hi) delta bounds for every parameter of the full vector."""
        cfg = dict(DEFAULT_BOUNDS)
        per_name: dict = {}
        b = self.bounds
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
                        f"bounds key {k!r} is neither a parameter name nor one of {', '.join(DEFAULT_BOUNDS)}."
                    )
        else:
            try:
                lm, ad = (float(x) for x in b)
            except (TypeError, ValueError):
                raise DataError(
                    f"bounds must be None, a (length_mm, angle_deg) pair or a dict, got {b!r}."
                ) from None
            if lm <= 0 or ad <= 0:
                raise DataError(f"bounds half-widths must be positive, got ({lm}, {ad}).")
            cfg["dh_length_mm"], cfg["dh_angle_deg"] = lm, ad
        hw = np.zeros(len(all_names))
        is_angle = np.zeros(len(all_names), bool)
        lay = self._layout(robot)
        groups = self._robot_groups(robot)
        D = lay.size
        keys = {"dh": ("dh_length_mm", "dh_angle_deg"), "base": ("base_length_mm", "base_angle_deg"),
                "tool": ("tool_mm", "tool_angle_deg")}
        nonneg = np.zeros(len(all_names), bool)
        for i, nm in enumerate(all_names):
            if i < D and groups[i] == "physics":
                g = lay.groups[i]
                if g == "mass":
                    hw[i] = cfg["mass_fraction"] * abs(float(robot.param_vector()[i]))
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

    def _identifiability(self, J: np.ndarray, cand: list[int], all_names: list[str], groups: list[str]):
        """Priority-ordered rank test on the column-scaled Jacobian.

        Returns kept indices (in candidate order), fixed indices, merged map and
        the condition number of the kept scaled columns.
        """
        cols = J[:, cand]
        norms = np.linalg.norm(cols, axis=0)
        order = sorted(range(len(cand)), key=lambda k: self._priority(cand[k], groups))
        kept: list[int] = []
        fixed: list[int] = []
        basis = np.zeros((cols.shape[0], 0))
        scaled = np.where(norms > 0, cols / np.where(norms > 0, norms, 1.0), 0.0)
        for k in order:
            if norms[k] <= 1e-12 * max(norms.max(), 1.0):
                fixed.append(k)
                continue
            v = scaled[:, k]
            r = v - basis @ (basis.T @ v)
            r = r - basis @ (basis.T @ r)  # re-orthogonalise
            rn = np.linalg.norm(r)
            if rn < self.rank_tol:
                fixed.append(k)
            else:
                kept.append(k)
                basis = np.column_stack([basis, r / rn])
        merged = {}
        if fixed and kept:
            A = scaled[:, kept]
            for k in fixed:
                if norms[k] <= 1e-12 * max(norms.max(), 1.0):
                    merged[all_names[cand[k]]] = []
                    continue
                coef, *_ = np.linalg.lstsq(A, scaled[:, k], rcond=None)
                top = np.argsort(-np.abs(coef))[:3]
                merged[all_names[cand[k]]] = [all_names[cand[kept[j]]] for j in top if abs(coef[j]) > 0.05]
        kept_sorted = sorted(kept, key=lambda k: cand[k])
        if kept_sorted:
            s = np.linalg.svd(scaled[:, kept_sorted], compute_uv=False)
            cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        else:
            cond = float("nan")
        return ([cand[k] for k in kept_sorted], [cand[k] for k in sorted(fixed, key=lambda k: cand[k])],
                merged, cond)

    # ------------------------------------------------------------------ fit
    def fit(self, q, y, groups=None, *, payload_kg=None, temperature=None, payload_com=None) -> "GeometricCalibrator":
        """Identify the geometry (and the physics asked for) from joint values and measurements.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint values (rad for revolute joints, mm for prismatic).
        y : array_like, shape (M,) or (M, 3)
            Measurements: cable lengths (``"distance"``) or tool positions (mm).
        groups : array_like, shape (M,), optional
            Session label per sample; needed with ``session_offsets=True``.
        payload_kg : float or array_like (M,), optional
            Payload mass per sample, kg (with ``compliance``; default the fixed
            ``payload_kg`` hyperparameter).
        temperature : float or array_like (M,), optional
            Temperature per sample (with ``thermal``).
        payload_com : array_like (3,) or (M, 3), optional
            Payload centre of mass in the tool frame per sample, mm (default the
            ``payload_com`` hyperparameter).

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
            return self._fit(q, y, groups, payload_kg, temperature, payload_com)

    # ------------------------------------------------------------------ physics
    @property
    def has_physics(self) -> bool:
        """Whether compliance or thermal growth is modelled."""
        return bool(self.compliance) or bool(self.thermal) or bool(self.backlash)

    def _physics_robot(self, robot):
        """Wrap the kinematic model in :class:`~robocal.calibrate.physics.PhysicsRobot` when physics is asked for."""
        if not self.has_physics:
            return robot
        from .physics import PhysicsRobot

        n = robot.n_joints

        def joint_list(v, what):
            if v is True:
                return list(range(n))
            if v is False:
                return []
            bad = [j for j in v if not 1 <= int(j) <= n]
            if bad:
                raise DataError(f"{what} names joint(s) {bad}; this robot has joints 1..{n}.")
            return [int(j) - 1 for j in v]

        joints = joint_list(self.compliance, "compliance")
        lash = joint_list(self.backlash, "backlash")
        masses = self.link_masses
        if masses is None:
            masses = getattr(self.robot, "inertials", None)
        if masses is None:
            if joints or lash:
                raise DataError(f"compliance needs the link masses of {getattr(robot, 'name', 'the robot')!r}: give "
                                "link_masses=<(n,) kg or (n, 4) kg + centre of mass in mm> or add 'mass' and 'com' "
                                "to each joint of the robot file (a URDF's <inertial> is read).")
            masses = np.zeros(n)
        # the torques are evaluated on the robot as given, so that the centres of mass are read in its frames
        # (DH frames for a SerialRobot, even when the fit runs on the general chain)
        from ..kinematics.chain import Chain
        from ..kinematics.chain_robot import as_chain_robot

        given = as_chain_robot(self.robot) if isinstance(self.robot, Chain) else self.robot
        return PhysicsRobot(robot, masses, compliance=joints, thermal=bool(self.thermal),
                            refine_masses=bool(self.refine_masses) and bool(joints), payload_kg=self.payload_kg,
                            payload_com=self.payload_com, reference_temperature=float(self.reference_temperature),
                            backlash=lash, _nominal=given)

    def _bound(self, robot, M: int, payload_kg=None, temperature=None, payload_com=None):
        """``robot`` under the conditions of M samples (a robot without physics is returned as is)."""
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
        rb._conditions_for(M)  # a missing payload is an error here, not deep inside the model
        return rb

    @property
    def physical_(self) -> dict:
        """Identified physical parameters: name -> value (urad / (N m), kg, ppm / K); empty without physics."""
        self._check_fitted()
        return dict(getattr(self.robot_, "physical", {}))

    def _fit(self, q, y, groups, payload_kg=None, temperature=None, payload_com=None):
        t_start = time.perf_counter()
        validate_params(self)
        kind0 = self.measurement if isinstance(self.measurement, str) else getattr(self.measurement, "kind", None)
        robot = self._physics_robot(self._model_robot(kind0))
        method = self._check_method()
        n = robot.n_joints
        q = check_joints(q, n, "q", getattr(robot, "revolute", None), getattr(robot, "limits", None))
        M = q.shape[0]
        robot = self._bound(robot, M, payload_kg, temperature, payload_com)
        if hasattr(robot, "settling_over"):  # the model's own settling torque: 2 % of each joint's range
            robot = robot.settling_over(q)
        if groups is not None:
            groups = np.asarray(groups)
            if groups.shape != (M,):
                raise DataError(f"groups must have one session label per sample, shape ({M},), got {groups.shape}.")
        kind = self.measurement if isinstance(self.measurement, str) else getattr(self.measurement, "kind", None)
        if isinstance(self.measurement, str) and self.measurement not in MEASUREMENTS:
            raise UnknownNameError(
                f"unknown measurement kind {self.measurement!r}; choose one of {', '.join(MEASUREMENTS)}."
            )
        if self.session_offsets:
            if kind != "distance":
                raise DataError(f"session_offsets=True needs measurement='distance', got {kind!r}; drop session_offsets.")
            if groups is None:
                raise DataError("session_offsets=True needs groups=<session label per sample> in fit(q, y, groups).")
            sessions = list(dict.fromkeys(groups.tolist()))
            meas = DistanceMeasurement(sessions=sessions, gain=self.cable_gain)
        elif self.cable_gain:
            if kind != "distance":
                raise DataError(f"cable_gain=True needs measurement='distance', got {kind!r}; drop cable_gain.")
            meas = DistanceMeasurement(gain=True)
        elif isinstance(self.measurement, str) and self.measurement == "pose":
            meas = get_measurement("pose", rotation_weight=self.rotation_weight)
        elif isinstance(self.measurement, str) and self.measurement == "markers":
            meas = get_measurement("markers", n_markers=self.n_markers)
        else:
            meas = get_measurement(self.measurement)
        Y = meas.check_y(y, M, "y")
        k_vals = meas.n_values

        rnames = robot.param_names()
        D = len(rnames)
        all_names = rnames + meas.extra_names()
        cand = self._candidates(robot, meas)
        n_eq = M * k_vals
        if n_eq < len(cand):
            raise DataError(
                f"too few samples: {M} sample(s) give {n_eq} equation(s) for {len(cand)} parameters to identify "
                f"(measurement={kind!r}, identify={self.identify!r}); measure at least "
                f"{int(np.ceil(len(cand) / k_vals))} poses (several times that is advisable) or identify fewer parameters."
            )

        # ---- initial values
        theta0 = np.concatenate([robot.param_vector(), np.zeros(len(meas.extra_names()))])
        lay = self._layout(robot)
        rgroups = self._robot_groups(robot)
        if "base" in meas.robot_groups:
            theta0[lay.slice("base")] = self._register_base(robot, q, meas.registration_points(Y))
        r0 = robot.from_param_vector(theta0[:D])
        extras0 = meas.init_extras(r0.position(q), Y, groups) if not getattr(meas, "needs_frames", False) \
            else meas.init_extras_from_frames(r0.fk(q), Y, groups)
        extras0 = self._refine_extras(meas, r0, q, Y, groups, extras0)
        theta0[D:] = extras0
        self._theta_nominal = np.concatenate([robot.param_vector(), extras0])
        self._theta_initial = theta0.copy()  # nominal robot, registered base, fitted extras
        self._fit_reference(robot, meas, q, Y)

        # ---- identifiability
        J = meas.jacobian(r0, q, theta0[D:], groups).reshape(n_eq, -1)
        kept, fixed, merged, cond = self._identifiability(J, cand, all_names, rgroups)
        rounds = [{"at": "initial", "n_identified": len(kept), "fixed": [all_names[i] for i in fixed],
                   "condition_number": cond}]
        lo_all, hi_all = self._half_widths(all_names, robot)
        unbounded = method == "lm" and self.bounds is None  # a local least-squares method needs no search box

        # ---- optimise
        t_opt = time.perf_counter()
        theta = theta0.copy()
        hist: dict = {}
        n_iter = 0
        relin = self._relinearize_rounds(robot)
        if getattr(robot, "_refine", False):  # masses act only once a compliance is nonzero: a second round frees them
            relin = max(relin, 1)
        self.relinearize_ = relin
        for rnd in range(1 + (relin if method == "lm" else 0)):
            free = np.asarray(kept, int)
            if unbounded:
                lb, ub = np.full(free.size, -np.inf), np.full(free.size, np.inf)
            else:  # the box stays anchored at the initial values
                lb = lo_all[free] - (theta[free] - theta0[free])
                ub = hi_all[free] - (theta[free] - theta0[free])
            if method == "lm":
                x, h, it, stop = self._fit_lm(robot, meas, q, Y, groups, theta, free, lb, ub)
            else:
                x, h, it, stop = self._fit_population(method, robot, meas, q, Y, groups, theta, free, lb, ub)
            theta = theta.copy()
            theta[free] += x
            n_iter += it
            for key, v in h.items():
                if key == "time_s" and hist.get(key):
                    v = [t + hist[key][-1] for t in v]
                hist.setdefault(key, []).extend(v if not hist.get(key) else v[1:])
            if rnd == relin or method != "lm":
                break
            # identifiability re-checked at the estimate: parameters redundant at the nominal
            # geometry can become identifiable once the others moved
            rb = robot.from_param_vector(theta[:D])
            J = meas.jacobian(rb, q, theta[D:], groups).reshape(n_eq, -1)
            kept2, fixed2, merged2, cond2 = self._identifiability(J, cand, all_names, rgroups)
            if set(kept2) <= set(kept):
                break
            rounds.append({"at": f"estimate after round {rnd + 1}", "n_identified": len(kept2),
                           "fixed": [all_names[i] for i in fixed2], "condition_number": cond2})
            kept, fixed, merged, cond = kept2, fixed2, merged2, cond2
        if fixed:
            desc = "; ".join(
                f"{all_names[i]}" + (f" (merged with {', '.join(merged.get(all_names[i], []))})" if merged.get(all_names[i]) else " (no effect)")
                for i in fixed
            )
            warnings.warn(
                f"{len(fixed)} parameter(s) cannot be identified from these data and stay at their initial values: "
                f"{desc}. Identified {len(kept)} parameters; condition number of the scaled Jacobian {cond:.3g}.",
                IdentifiabilityWarning,
                stacklevel=4,
            )
        self.identifiability_ = rounds
        self.theta_ = theta
        self.param_names_ = all_names
        self.identified_ = [all_names[i] for i in kept]
        self.fixed_ = [all_names[i] for i in fixed]
        self.merged_ = merged
        self.condition_number_ = cond
        self.measurement_ = meas
        self.method_ = method
        self.robot_nominal_ = robot.at() if hasattr(robot, "at") else robot
        self.robot_ = self.robot_nominal_.from_param_vector(theta[:D])
        self.extras_ = dict(zip(meas.extra_names(), theta[D:].tolist()))
        if isinstance(meas, DistanceMeasurement) and meas.sessions:
            idx = meas._session_index(groups, M)
            counts = np.bincount(idx[idx >= 0], minlength=len(meas.sessions))
            meas.default_offset = float(np.sum(theta[D + 3:D + 3 + len(meas.sessions)] * counts) / max(counts.sum(), 1))
        nominal = self._theta_nominal
        self.errors_ = {all_names[i]: float(theta[i] - (nominal[i] if i < D else 0.0)) for i in kept}
        self._warn_implausible(robot)
        self.history_ = hist
        self.n_iter_ = int(n_iter)
        self.stop_reason_ = stop
        self.n_samples_ = M
        self.n_features_in_ = n
        self.time_s_ = time.perf_counter() - t_opt
        self.fit_time_s_ = time.perf_counter() - t_start
        r = self.residuals(q, Y if k_vals > 1 else Y[:, 0], groups, payload_kg=payload_kg, temperature=temperature,
                           payload_com=payload_com)
        self.train_rmse_ = float(np.sqrt(np.mean(np.sum(np.atleast_2d(r.T).T ** 2, axis=-1) if r.ndim > 1 else r**2)))
        self._set_uncertainty(self._covariance_at(robot, meas, q, Y, groups, theta, np.asarray(kept, int)))
        self._warn_negative_compliance()
        return self

    def _warn_negative_compliance(self) -> None:
        """Warn about compliances identified negative beyond twice their standard error (no joint is springier
        than rigid): usually a torque too small over the data to separate from the geometry."""
        std = getattr(self, "std_errors_", None) or {}
        bad = [f"{nm} {v:.3g} (std {std[nm]:.2g})" for nm, v in self.physical_.items()
               if nm.startswith("compliance_") and nm in self.identified_ and nm in std and v < -2.0 * std[nm]]
        if bad:
            warnings.warn(
                f"negative joint compliance identified (urad/(N m)): {', '.join(bad)}; the joint's gravity torque "
                "varies too little over these poses to separate its deflection from the geometry. Measure poses "
                "that load it more (other payloads, wider wrist angles), or leave it out (compliance=[...] "
                "listing the other joints; --compliance models all).",
                IdentifiabilityWarning, stacklevel=4)

    # ------------------------------------------------------------------ uncertainty
    def _covariance_at(self, robot, meas, q, Y, groups, theta, free) -> "_unc.ParameterCovariance":
        """Covariance of the ``free`` parameters at ``theta``: the fit's own (weighted) residuals and Jacobian."""
        D = len(robot.param_names())
        q = np.ascontiguousarray(q, dtype=float)
        chain = robot.chain_frames(q, theta[:D], check=False)  # one pass: residuals and Jacobian columns
        sidx = meas.session_index(groups, q.shape[0])
        ex = theta[D:]
        r = meas.residual_vector(meas.values_from_chain(chain, ex, sidx), np.asarray(Y, float).reshape(q.shape[0], -1))
        J = meas.jacobian_t_from_chain(chain, ex, sidx, free[free < D], free[free >= D] - D).T if free.size \
            else np.zeros((r.size, 0))
        names = robot.param_names() + meas.extra_names()
        return _unc.parameter_covariance(J, r, [names[i] for i in free])

    def _set_uncertainty(self, cov) -> None:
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

    def _prediction_jacobian(self, q, groups, robot=None):
        """Jacobian (M, k, p) of :meth:`predict` with respect to the covariance's parameters (mm per mm or rad)."""
        cov = self._require_uncertainty()
        D = len(self.robot_.param_names())
        meas = self.measurement_
        J = meas.jacobian(self.robot_ if robot is None else robot, q, self.theta_[D:], groups)
        J = np.asarray(J, float).reshape(q.shape[0], meas.n_values, -1)
        idx = [self.param_names_.index(nm) for nm in cov.names]
        J = J[:, :, idx]
        w = getattr(meas, "rotation_weight", None)
        if meas.kind == "pose" and w:  # the fit's Jacobian weights the orientation rows; predictions are unweighted
            J = J.copy()
            J[:, 3:] /= w
        return J, cov

    def predict_covariance(self, q, groups=None, *, payload_kg=None, temperature=None) -> np.ndarray:
        """Covariance of the predicted measurement propagated from the parameter covariance.

        ``C_i = J_i Cov J_i^T`` with ``J_i`` the Jacobian of sample i's
        prediction with respect to the identified parameters (linearised at the
        solution). It is the uncertainty of the calibrated model's prediction
        (the "true minus predicted" error of a noise-free measurement), not of a
        new noisy measurement (add ``uncertainty_.residual_variance`` for that).

        Parameters
        ----------
        q : array_like, shape (M, n)
        groups : array_like, shape (M,), optional

        Returns
        -------
        ndarray, shape (M, k, k)
            k = 3 for positions (mm^2), 1 for distances, 6 for poses (position
            mm, then the orientation error as a world-frame rotation vector, rad),
            3 m for m markers.
        """
        self._check_fitted()
        q = check_joints(q, self.n_features_in_, "q", getattr(self.robot_, "revolute", None),
                         getattr(self.robot_, "limits", None))
        J, cov = self._prediction_jacobian(q, groups, self._bound(self.robot_, q.shape[0], payload_kg, temperature))
        return _unc.propagate_covariance(J, cov.covariance)

    def predict_uncertainty(self, q, groups=None, *, level: float = _unc.LEVEL) -> dict:
        """Prediction with its standard deviation and confidence interval at any target.

        Parameters
        ----------
        q : array_like, shape (M, n)
        groups : array_like, shape (M,), optional
        level : float
            Confidence level of the intervals (default 0.95).

        Returns
        -------
        dict
            ``prediction`` and ``std`` (the shape of :meth:`predict`; mm),
            ``lower``, ``upper`` (``prediction -+ t std`` per component, Student
            t with the fit's m - p degrees of freedom), ``covariance`` (M, k, k),
            ``quantile`` (t), ``ellipsoid_quantile`` (threshold of the squared
            Mahalanobis distance of the k-dimensional region,
            :func:`~robocal.calibrate.uncertainty.ellipsoid_quantile`), and for
            position data ``radius`` (M,): a bound on the length of the position
            error at ``level`` (the radius of the sphere around the confidence
            ellipsoid, conservative: coverage at least ``level``), mm.
        """
        self._check_fitted()
        q = check_joints(q, self.n_features_in_, "q", getattr(self.robot_, "revolute", None),
                         getattr(self.robot_, "limits", None))
        pred = self.predict(q, groups)
        J, cov = self._prediction_jacobian(q, groups)
        C = _unc.propagate_covariance(J, cov.covariance)
        std = np.sqrt(np.clip(np.diagonal(C, axis1=1, axis2=2), 0.0, None))
        std = std[:, 0] if pred.ndim == 1 else std
        t = _unc.t_quantile(level, cov.dof)
        k = C.shape[1]
        c = _unc.ellipsoid_quantile(min(k, 3), level, cov.dof)
        out = {"prediction": pred, "std": std, "lower": pred - t * std, "upper": pred + t * std, "covariance": C,
               "quantile": t, "ellipsoid_quantile": c, "level": float(level)}
        if k >= 3:
            lam = np.linalg.eigvalsh(C[:, :3, :3])[:, -1]
            out["radius"] = np.sqrt(c * np.clip(lam, 0.0, None))
        return out

    def bootstrap(self, q, y, groups=None, *, n: int = 100, seed=0, runs=None, level: float = _unc.LEVEL) -> dict:
        """Bootstrap the identified parameters: refit on resampled data (samples, or whole runs).

        Each resample refits a clone of this calibrator (same hyperparameters,
        ``identify`` restricted to the parameters identified here, no
        re-linearisation) on ``n_samples`` samples drawn with replacement, or on
        whole runs drawn with replacement (``runs``: a cluster bootstrap, for
        measurements whose errors are shared within a run, which the
        covariance formula does not see). Sets ``bootstrap_`` and returns it.

        Parameters
        ----------
        q, y, groups
            The training data, as given to :meth:`fit`.
        n : int
            Number of resamples (at least 2; 100 or more for intervals).
        seed : int or Generator
        runs : array_like, shape (M,), optional
            Run label per sample: resample runs instead of samples.
        level : float
            Level of the percentile intervals.

        Returns
        -------
        dict
            ``names`` (the identified parameters), ``estimate``, ``std`` (mm, rad),
            ``interval`` (p, 2) percentile intervals, ``covariance``, ``samples``
            (n, p; nan where a refit did not identify a parameter), ``n``,
            ``n_valid``, ``over`` ("samples" or "groups"), ``seed``.
        """
        from sklearn.base import clone

        cov = self._require_uncertainty()
        q = np.asarray(q, float)
        M = q.shape[0]
        y = np.asarray(y, float)
        if len(y) != M:
            raise DataError(f"q has {M} rows but y has {len(y)}; pass the training data given to fit.")
        g = None if groups is None else np.asarray(groups)
        rb_names = set(self.robot_nominal_.param_names())
        ident = [nm for nm in self.identified_ if nm in rb_names] or self.identify
        names = list(cov.names)
        est = np.array([self.theta_[self.param_names_.index(nm)] for nm in names], float)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise DataError(f"the bootstrap needs at least 2 resamples (100 or more for intervals); got n={n!r}.")
        S = np.full((int(n), len(names)), np.nan)
        for b, idx in enumerate(_unc.bootstrap_indices(M, n, seed=seed, groups=runs)):
            est_b = clone(self).set_params(identify=ident, relinearize=0, progress=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    est_b.fit(q[idx], y[idx], None if g is None else g[idx])
                except (DataError, np.linalg.LinAlgError):
                    continue
            pos = {nm: i for i, nm in enumerate(est_b.param_names_)}
            got = set(est_b.identified_)
            S[b] = [est_b.theta_[pos[nm]] if nm in got else np.nan for nm in names]
        out = _unc.bootstrap_summary(S, est, names, level=level, groups=runs is not None)
        out["seed"] = seed if isinstance(seed, (int, np.integer, type(None))) else None
        self.bootstrap_ = out
        return out

    #: DH errors beyond these are reported as physically implausible
    PLAUSIBLE_LENGTH_MM = 20.0
    PLAUSIBLE_ANGLE_DEG = 5.0

    def _warn_implausible(self, robot) -> None:
        big = []
        lay = self._layout(robot)
        geometry = {nm for nm, g in zip(lay.names, self._robot_groups(robot)) if g == "dh"}
        angles = {nm for nm, a in zip(lay.names, lay.is_angle) if a}
        for nm, v in self.errors_.items():
            if nm not in geometry:
                continue
            if nm in angles:
                if abs(np.rad2deg(v)) > self.PLAUSIBLE_ANGLE_DEG:
                    big.append(f"{nm} {np.rad2deg(v):+.1f} deg")
            elif abs(v) > self.PLAUSIBLE_LENGTH_MM:
                big.append(f"{nm} {v:+.1f} mm")
        self.implausible_ = big
        if big:
            advice = []
            kind = self.measurement if isinstance(self.measurement, str) else getattr(self.measurement, "kind", "")
            if kind == "distance" and not self.session_offsets:
                advice.append("per-session sensor offsets (session_offsets=True with groups; --session-offsets)")
            if self.bounds is None:
                advice.append("a search box around the nominal geometry (bounds='box'; --bounds box)")
            elif self.method == "lm" and getattr(self, "relinearize_", 0) > 0:
                advice.append("relinearize=0, which keeps redundant parameters at nominal")
            else:
                advice.append("tighter bounds (e.g. bounds=(2, 1); --bounds 2,1)")
            warnings.warn(
                f"the identified DH errors are physically implausible ({', '.join(big[:6])}"
                f"{', ...' if len(big) > 6 else ''}): the fit explains the data with a geometry no robot has, "
                "which usually means an effect the model lacks and poor extrapolation to new poses; try "
                + " or ".join(advice) + ".",
                IdentifiabilityWarning,
                stacklevel=5,
            )

    def _fit_reference(self, robot, meas, q, Y) -> None:
        """Fit the "before" reference: nominal geometry, measurement setup only (see :meth:`predict_nominal`)."""
        ref_meas = meas.without_sessions()
        D = len(robot.param_names())
        theta = np.concatenate([robot.param_vector(), np.zeros(len(ref_meas.extra_names()))])
        if "base" in ref_meas.robot_groups:
            theta[self._layout(robot).slice("base")] = self._register_base(robot, q, ref_meas.registration_points(Y))
        r0 = robot.from_param_vector(theta[:D])
        init = ref_meas.init_extras(r0.position(q), Y, None) if not getattr(ref_meas, "needs_frames", False) \
            else ref_meas.init_extras_from_frames(r0.fk(q), Y, None)
        theta[D:] = self._refine_extras(ref_meas, r0, q, Y, None, init)
        groups = self._robot_groups(robot)
        free = np.array([i for i, g in enumerate(groups) if g in ref_meas.robot_groups] +
                        [D + k for k in range(len(ref_meas.extra_names()))], int)
        M = q.shape[0]
        if free.size and M * ref_meas.n_values >= free.size:
            def at(x):
                th = theta.copy()
                th[free] += x
                return th, robot.from_param_vector(th[:D])

            def fun(x):
                th, rb = at(x)
                return ref_meas.residual_vector(ref_meas.predict(rb, q, th[D:], None), Y)

            def jac(x):
                th, rb = at(x)
                return ref_meas.jacobian(rb, q, th[D:], None).reshape(M * ref_meas.n_values, -1)[:, free]

            res = least_squares(fun, np.zeros(free.size), jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
            theta, _ = at(res.x)
        self._theta_reference = theta
        self._reference_measurement = ref_meas

    @staticmethod
    def _refine_extras(meas, robot, q, Y, groups, extras0) -> np.ndarray:
        """Least-squares fit of the measurement extras alone, the robot held nominal."""
        if extras0.size == 0:
            return extras0
        M = q.shape[0]

        def fun(e):
            return meas.residual_vector(meas.predict(robot, q, e, groups), Y)

        D = len(robot.param_names())

        def jac(e):
            return meas.jacobian(robot, q, e, groups).reshape(M * meas.n_values, -1)[:, D:]

        res = least_squares(fun, extras0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12)
        return res.x

    def _register_base(self, robot, q, Y) -> np.ndarray:
        """Rigid registration (Kabsch) of nominal base-frame positions onto the instrument data."""
        from ..kinematics.frames import matrix_to_pose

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

    def _fit_lm(self, robot, meas, q, Y, groups, theta0, free, lb, ub):
        """Levenberg-Marquardt (MINPACK ``lmder``, Jacobian scaling) or, with bounds, scipy's TRF.

        Residuals and Jacobian come from :class:`robocal.measure.LeastSquaresProblem`:
        one forward-kinematics pass per trial point, reused for the Jacobian at an
        accepted point, and only the ``free`` columns computed. The unbounded
        case calls MINPACK through :func:`scipy.optimize.leastsq` with the
        Jacobian delivered transposed (``col_deriv``), which is MINPACK's own
        column-major layout (no copy per iteration); it is the same ``lmder``
        iteration as ``least_squares(method="lm", x_scale="jac")``.
        """
        M = q.shape[0]
        prob = LeastSquaresProblem(meas, robot, q, Y, groups, theta0, free)
        hist = {"rmse": [], "time_s": []}
        t0 = time.perf_counter()
        last = {}

        def fun(x):
            r = prob.residuals(x)
            last["x"], last["r"] = x.copy(), r
            return r

        def jac_t(x):  # MINPACK evaluates the Jacobian once per accepted step: record the iteration here
            r = last["r"] if "x" in last and np.array_equal(last["x"], x) else fun(x)
            hist["rmse"].append(float(np.sqrt(np.dot(r, r) / M)))
            hist["time_s"].append(time.perf_counter() - t0)
            return prob.jacobian_t(x)

        bounded = np.isfinite(lb).any() or np.isfinite(ub).any()
        x0 = np.zeros(free.size)
        max_nfev = max(100, 20 * int(self.max_iter))
        if bounded:
            x0 = np.clip(x0, lb, ub)
            res = least_squares(fun, x0, jac=lambda x: jac_t(x).T, bounds=(lb, ub), method="trf", x_scale="jac",
                                ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
            x, ok = res.x, res.status > 0
        else:
            x, _, _, _, ier = leastsq(fun, x0, Dfun=jac_t, full_output=True, col_deriv=True,
                                      ftol=1e-10, xtol=1e-10, gtol=1e-10, maxfev=max_nfev)
            ok = ier in (1, 2, 3, 4)
        r = fun(x)
        hist["rmse"].append(float(np.sqrt(np.dot(r, r) / M)))
        hist["time_s"].append(time.perf_counter() - t0)
        stop = "tol" if ok else "max_iter"
        return x, hist, len(hist["rmse"]) - 1, stop

    def _fit_population(self, method, robot, meas, q, Y, groups, theta0, free, lb, ub):
        from ..optim import Problem, minimize

        D = len(robot.param_names())
        M = q.shape[0]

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

        prob = Problem(f, lb, ub, name=f"geometric-{meas.kind}")
        res = minimize(prob, method, pop_size=self.pop_size, max_iter=self.max_iter, tol=self.tol,
                       patience=self.patience, seed=self.seed, progress=self.progress, **(self.method_params or {}))
        hist = {"rmse": res.history.best.tolist(), "time_s": res.history.time_s.tolist(),
                "evals": res.history.evals.tolist()}
        x = res.x
        x0 = np.clip(np.zeros(free.size), lb, ub)
        f0 = float(f(x0[None])[0])
        if self.fallback_to_initial and not res.fun < f0:
            warnings.warn(
                f"{method} did not improve on the initial (nominal) geometry within its budget "
                f"(training RMSE {res.fun:.4g} mm vs {f0:.4g} mm after {res.n_iter} iterations); the initial "
                "values are kept. Raise max_iter or pop_size, or use method='lm'.",
                ConvergenceWarning,
                stacklevel=5,
            )
            x = x0
            hist["rmse"].append(f0)
            hist["time_s"].append(hist["time_s"][-1] if hist["time_s"] else 0.0)
            hist["evals"].append(hist["evals"][-1] if hist["evals"] else 0)
        return x, hist, res.n_iter, res.stop_reason

    # ------------------------------------------------------------------ predict
    def _check_fitted(self):
        if not hasattr(self, "theta_"):
            raise NotFittedError("this GeometricCalibrator is not fitted yet; call fit(q, y) first (or load a saved one).")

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
            Also return the standard deviation of each predicted value,
            propagated from the parameter covariance (``covariance_``) through
            the prediction's Jacobian with respect to the identified parameters
            (:meth:`predict_covariance`; :meth:`predict_uncertainty` gives the
            intervals). For every method (LM or a population method): the
            covariance is evaluated at the solution.
        payload_kg : float or array_like (M,), optional
            Payload per sample, kg: needed by a model with compliance unless it
            was fitted with a fixed ``payload_kg`` (a new payload is predicted
            from its mass alone).
        temperature : float or array_like (M,), optional
            Temperature per sample: needed by a model with thermal growth.
        payload_com : array_like (3,) or (M, 3), optional
            Payload centre of mass in the tool frame, mm.

        Returns
        -------
        ndarray, shape (M,) for ``"distance"`` or (M, 3) for positions, mm.
            With ``return_std``: ``(prediction, std)``, both of that shape (for
            poses the orientation std is that of the world-frame rotation
            vector, rad).

        Raises
        ------
        NotFittedError
            Not fitted.
        DataError
            ``return_std`` on a calibration loaded from a file without covariance.
        """
        self._check_fitted()
        q = check_joints(q, self.n_features_in_, "q", getattr(self.robot_, "revolute", None),
                         getattr(self.robot_, "limits", None))
        D = len(self.robot_.param_names())
        rb = self._bound(self.robot_, q.shape[0], payload_kg, temperature, payload_com)
        out = self.measurement_.predict(rb, q, self.theta_[D:], groups)
        out = out[:, 0] if self.measurement_.n_values == 1 else out
        if not return_std:
            return out
        J, cov = self._prediction_jacobian(q, groups, rb)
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
        self._check_fitted()
        q = check_joints(q, self.n_features_in_, "q", getattr(self.robot_, "revolute", None),
                         getattr(self.robot_, "limits", None))
        D = len(self.robot_nominal_.param_names())
        th = self._theta_reference
        rn = self.robot_nominal_
        if hasattr(rn, "geometric"):  # the reference has no physics (its physical parameters are at zero)
            rb = rn.geometric().from_param_vector(th[: rn._D0])
        else:
            rb = rn.from_param_vector(th[:D])
        out = self._reference_measurement.predict(rb, q, th[D:], None)
        return out[:, 0] if self.measurement_.n_values == 1 else out

    def compensate(self, targets, *, q0=None, payload_kg=None, temperature=None, payload_com=None,
                   tol: float = 1e-3, max_iter: int = 30, return_info: bool = False):
        """Corrected joint commands that make the calibrated model land on the targets.

        The command is iterated ``q <- q + J(q)^+ (p* - p_model(q))`` with the
        model's position including the joint deflection under the given payload
        and the thermal growth (:func:`robocal.calibrate.compensate.fixed_point_commands`,
        with backtracking), so compliance is inside the correction: a heavier
        payload gives a different command for the same target.

        Parameters
        ----------
        targets : array_like, shape (M, n) or (M, 3)
            Nominal joint commands, whose target is where the nominal robot puts
            them in the measurement frame (:meth:`predict_nominal`), or target
            tool positions in the measurement frame, mm (then ``q0`` is needed).
        q0 : array_like, shape (M, n), optional
            Starting commands (default ``targets`` when those are joint values).
        payload_kg, temperature, payload_com : optional
            Conditions of the motion, as for :meth:`predict`.
        tol : float
            Tolerance on the model's predicted landing, mm.
        max_iter : int
        return_info : bool
            Also return ``{"predicted_error_mm", "converged", "n_iter", "targets_mm"}``.

        Returns
        -------
        q : ndarray, shape (M, n)
            Corrected commands (rad / mm). With ``return_info``: ``(q, info)``.

        Raises
        ------
        DataError
            A distance calibration (no frame to aim in), wrong target shapes, a
            compliance model without payload.
        """
        from .compensate import fixed_point_commands

        self._check_fitted()
        kind = self.measurement_.kind
        if kind not in ("position", "base_position", "pose"):
            raise DataError(f"compensate aims tool positions in the measurement frame; a {kind!r} calibration has "
                            "none (a draw-wire length fixes no point). Calibrate with position data, or give the "
                            "robot model to robocal.calibrate.compensate.fixed_point_commands yourself.")
        n = self.n_features_in_
        t = np.asarray(targets, float)
        if t.ndim != 2 or t.shape[1] not in (n, 3):
            raise DataError(f"targets must be (M, {n}) joint commands or (M, 3) positions in mm, got shape {t.shape}.")
        if t.shape[1] == n and (n != 3 or q0 is None):
            qt = check_joints(t, n, "targets", getattr(self.robot_, "revolute", None), getattr(self.robot_, "limits", None))
            p_star = np.asarray(self.predict_nominal(qt), float)[:, :3]
            start = qt if q0 is None else q0
        else:
            if q0 is None:
                raise DataError("targets are positions (M, 3): give q0, starting joint commands (M, n), e.g. the "
                                "nominal inverse kinematics of the targets.")
            p_star = t
            start = q0
        start = check_joints(start, n, "q0", getattr(self.robot_, "revolute", None), getattr(self.robot_, "limits", None))
        if len(start) != len(p_star):
            raise DataError(f"q0 has {len(start)} rows for {len(p_star)} targets; give one start per target.")
        M = len(start)
        self._bound(self.robot_, M, payload_kg, temperature, payload_com)  # checks the conditions once
        cond = {k: np.broadcast_to(np.asarray(v, float), (M,)) for k, v in
                (("payload_kg", payload_kg), ("temperature", temperature)) if v is not None and np.ndim(v)}
        qc = np.empty_like(start)
        info = {"predicted_error_mm": np.empty(M), "converged": np.zeros(M, bool), "n_iter": 0}
        # the iteration works on subsets of rows: per-sample conditions are solved one condition value at a time
        keys = np.column_stack([cond[k] for k in sorted(cond)]) if cond else np.zeros((M, 0))
        for key in np.unique(keys, axis=0) if cond else [None]:
            rows = np.ones(M, bool) if key is None else np.all(keys == key, axis=1)
            kw = {"payload_kg": payload_kg, "temperature": temperature}
            if key is not None:
                kw.update(dict(zip(sorted(cond), key.tolist())))
            rb = self._bound(self.robot_, int(rows.sum()), kw["payload_kg"], kw["temperature"], payload_com)
            q_r, i_r = fixed_point_commands(rb, p_star[rows], start[rows], lambda qq: np.zeros((len(qq), 3)),
                                            tol=tol, max_iter=max_iter)
            qc[rows] = q_r
            info["predicted_error_mm"][rows] = i_r["predicted_error_mm"]
            info["converged"][rows] = i_r["converged"]
            info["n_iter"] = max(info["n_iter"], i_r["n_iter"])
        info["targets_mm"] = p_star
        return (qc, info) if return_info else qc

    def residuals(self, q, y, groups=None, *, payload_kg=None, temperature=None, payload_com=None) -> np.ndarray:
        """Measured minus predicted values: (M,) for distances, (M, 3) for positions, mm.

        ``payload_kg``, ``temperature`` and ``payload_com`` as for :meth:`predict`.
        """
        self._check_fitted()
        q = check_joints(q, self.n_features_in_, "q", getattr(self.robot_, "revolute", None),
                         getattr(self.robot_, "limits", None))
        Y = self.measurement_.check_y(y, q.shape[0], "y")
        rb = self._bound(self.robot_, q.shape[0], payload_kg, temperature, payload_com)
        pred = self.measurement_.predict(rb, q, self.theta_[len(self.robot_.param_names()):], groups)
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
    SESSION_PARAMS = {"distance": (("offset", "fixed_point"), ("offset",)),
                      "position": (("base",), ("base",)), "pose": (("base",), ("base",)),
                      "markers": (("base", "markers"), ("base",))}

    def register(self, q, y, *, params="auto", session="registered", extra=None) -> "GeometricCalibrator":
        """Re-register this calibration to a new measurement session from a few points.

        The robot's identified geometry stays fixed; only what belongs to the
        session is re-identified (least squares, analytic Jacobian): the
        instrument frame (``"base"``, 6 parameters: a moved tracker or a
        relocated robot), the cable's length offset (``"offset"``: a re-zeroed
        draw-wire sensor), its fixed point (``"fixed_point"``: a re-mounted one)
        or the marker offsets on the tool (``"markers"``). The original
        calibrator is not changed.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint values of the new session's points (rad).
        y : array_like, shape (M,) or (M, k)
            Their measurements, as for :meth:`fit` (mm).
        params : "auto" or sequence of str
            Session parameters to re-identify. ``"auto"``: ``("offset",)`` for
            ``"distance"``, ``("base",)`` for ``"position"``, ``"pose"`` and
            ``"markers"``. Allowed: distance ``"offset"``, ``"fixed_point"``;
            position and pose ``"base"``; markers ``"base"``, ``"markers"``.
        session : str
            Label of the new session (distance: the name of its offset).
        extra : array_like, shape like y, optional
            A further predicted error to add to the geometric prediction during
            the registration (e.g. a learned compensator's prediction at ``q``),
            so that the session is registered for the full model.

        Returns
        -------
        GeometricCalibrator
            A new fitted calibrator for the new session (``predict(q)`` without
            groups uses it), with ``registration_`` describing the fit
            (parameters, points, RMSE on them, condition number).

        Raises
        ------
        DataError
            Fewer points than the session's parameters need (the message says
            the minimum), points that cannot fix them (collinear, or all in one
            place: a rank test), a measurement kind with nothing to register
            (``"base_position"``), an unknown parameter name.
        """
        import copy

        self._check_fitted()
        kind = self.measurement_.kind
        if kind not in self.SESSION_PARAMS:
            raise DataError(f"measurement {kind!r} has no session parameters to re-register (positions are already in "
                            "the robot base frame); nothing to do, or measure with an instrument frame (position).")
        allowed, default = self.SESSION_PARAMS[kind]
        wanted = default if (isinstance(params, str) and params == "auto") else \
            ((params,) if isinstance(params, str) else tuple(params))
        bad = [p for p in wanted if p not in allowed]
        if bad or not wanted:
            raise UnknownNameError(f"register: params {list(bad) or list(wanted)} are not session parameters of a "
                                   f"{kind!r} calibration; choose from {list(allowed)} (or 'auto').")
        robot = self.robot_
        q = check_joints(q, self.n_features_in_, "q", getattr(robot, "revolute", None), getattr(robot, "limits", None))
        M = q.shape[0]
        new = copy.deepcopy(self)
        # ---- the new session's measurement model and starting values
        D = len(robot.param_names())
        theta = self.theta_.copy()
        if kind == "distance":
            label = str(session)
            old = self.measurement_
            meas = DistanceMeasurement(sessions=[label], default_offset=0.0, gain=old.gain)
            start_off = old.default_offset if old.sessions else 0.0
            theta = np.concatenate([theta[:D + 3], [start_off], theta[-1:] if old.gain else []])
        else:
            meas = self.measurement_
        Y = meas.check_y(y, M, "y")
        X = None if extra is None else meas.check_y(extra, M, "extra")
        groups = np.full(M, str(session)) if kind == "distance" else None
        lay = self._layout(robot)
        free: list[int] = []
        for p in wanted:
            if p == "base":
                sl = lay.slice("base")
                free += list(range(sl.start, sl.stop))
            elif p == "fixed_point":
                free += [D, D + 1, D + 2]
            elif p == "offset":
                free += [D + 3]
            elif p == "markers":
                free += list(range(D, D + len(meas.extra_names())))
        free = sorted(free)
        need = {"base": 3 if kind in ("position",) else 1, "offset": 1, "fixed_point": 4 if "offset" in wanted else 3,
                "markers": 2}
        minimum = max(int(np.ceil(len(free) / meas.n_values)), max(need[p] for p in wanted))
        if M < minimum:
            raise DataError(f"register: {M} point(s) cannot re-register {', '.join(wanted)} of a {kind!r} calibration "
                            f"({len(free)} parameters); measure at least {minimum} well-spread points "
                            f"(several more are advisable).")
        # ---- a rigid pre-alignment of the instrument frame (any move of the tracker, not only small ones),
        # as fit does it: Kabsch of the calibrated robot's base-frame points onto the new measurements
        if "base" in wanted:
            theta[lay.slice("base")] = self._register_base(robot, q, meas.registration_points(Y))
            robot = robot.from_param_vector(theta[:D])
        # ---- rank test on the scaled Jacobian of the session parameters
        J = meas.jacobian(robot, q, theta[D:], groups).reshape(M * meas.n_values, -1)[:, free]
        norms = np.linalg.norm(J, axis=0)
        s = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), compute_uv=False)
        if norms.min() <= 0 or s[-1] < max(self.rank_tol, 1e-6) * s[0]:
            raise DataError(f"register: these {M} points cannot fix the {len(free)} session parameters "
                            f"({', '.join(wanted)}): the points are collinear or too close together (scaled "
                            f"Jacobian rank {int(np.sum(s >= max(self.rank_tol, 1e-6) * s[0]))} of {len(free)}); "
                            "measure points spread in all three directions.")
        cond = float(s[0] / s[-1])
        prob = LeastSquaresProblem(meas, robot, q, Y if X is None else Y - X, groups, theta, np.asarray(free))
        res = least_squares(prob.residuals, np.zeros(len(free)), jac=lambda x: prob.jacobian_t(x).T,
                            method="lm" if M * meas.n_values >= len(free) + 1 else "trf",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12)
        theta = theta.copy()
        theta[free] += res.x
        # ---- the new calibrator
        new.measurement_ = meas
        if kind == "distance":
            meas.default_offset = float(theta[D + 3])
        new.theta_ = theta
        new.robot_ = new.robot_nominal_.from_param_vector(theta[:D])
        new.param_names_ = robot.param_names() + meas.extra_names()
        new.extras_ = dict(zip(meas.extra_names(), theta[D:].tolist()))
        if kind == "distance":
            g = [0.0] if self.measurement_.gain else []
            new._theta_nominal = np.concatenate([self._theta_nominal[:D + 3], [0.0], g])
            new._theta_initial = np.concatenate([self._theta_initial[:D + 3], [0.0], g])
        if "base" in wanted or "fixed_point" in wanted:  # the "before" reference follows a moved instrument
            new._fit_reference(new.robot_nominal_, meas, q, Y)
        new._set_uncertainty(self._registered_covariance(new, meas, q, groups, free))
        r = res.fun
        new.registration_ = {"params": list(wanted), "parameter_names": [new.param_names_[i] for i in free],
                             "n_points": int(M), "rmse_mm": float(np.sqrt(np.sum(r**2) / M)),
                             "condition_number": cond, "session": str(session),
                             "values": {new.param_names_[i]: float(theta[i]) for i in free}}
        return new

    def _registered_covariance(self, new, meas, q, groups, free):
        """Covariance of a re-registered calibration: this fit's covariance for the parameters kept, the
        registration's least squares (with the kept ones' uncertainty propagated) for the re-registered ones."""
        cov = getattr(self, "uncertainty_", None)
        if cov is None:
            return None
        reg_names = [new.param_names_[i] for i in free]
        kept = [nm for nm in cov.names if nm in new.param_names_ and nm not in reg_names]
        pos = {nm: i for i, nm in enumerate(cov.names)}
        ki = [pos[nm] for nm in kept]
        Cg = cov.covariance[np.ix_(ki, ki)]
        D = len(new.robot_.param_names())
        J = np.asarray(meas.jacobian(new.robot_, q, new.theta_[D:], groups), float).reshape(-1, len(new.param_names_))
        Jg = J[:, [new.param_names_.index(nm) for nm in kept]]
        C = _unc.registration_covariance(J[:, free], Jg, Cg, cov.residual_variance)
        std = np.sqrt(np.clip(np.diag(C), 0.0, None))
        return _unc.ParameterCovariance(kept + reg_names, C, std, cov.residual_variance, cov.dof, cov.n_equations,
                                        cov.rank, cov.condition_number)

    # ------------------------------------------------------------------ reporting
    def dh_table(self) -> list[dict]:
        """Calibrated DH table, one row per joint: nominal, calibrated and error (mm, deg)."""
        self._check_fitted()
        if not hasattr(self.robot_nominal_, "dh"):
            raise DataError("this calibration uses the general chain parameterisation, which has no DH table; "
                            "use parameter rows (robocal.calibrate.runner.parameter_rows) or export it "
                            "(robocal.calibrate.export).")
        nom = np.asarray(self.robot_nominal_.dh, float)
        cal = np.asarray(self.robot_.dh, float)
        rows = []
        for j in range(nom.shape[0]):
            row = {"joint": j + 1}
            for c, (nm, ang) in enumerate([("theta", True), ("d", False), ("a", False), ("alpha", True)]):
                unit = "deg" if ang else "mm"
                f = np.rad2deg if ang else (lambda v: v)
                row[f"{nm}_{unit}"] = float(f(cal[j, c]))
                row[f"d{nm}_{unit}"] = float(f(cal[j, c] - nom[j, c]))
            rows.append(row)
        return rows

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> dict:
        """JSON-able dict of the fitted calibration (versioned)."""
        self._check_fitted()
        rb = self.robot_nominal_
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "robocal_version": __version__,
            "hyperparameters": _params_to_json(self.get_params(deep=False)),
            "robot": _robot_to_dict(rb),
            "calibrated_robot": _robot_to_dict(self.robot_),
            "measurement": self.measurement_.to_dict(),
            "param_names": self.param_names_,
            "theta": self.theta_.tolist(),
            "theta_nominal": self._theta_nominal.tolist(),
            "theta_initial": self._theta_initial.tolist(),
            "theta_reference": self._theta_reference.tolist(),
            "identified": self.identified_,
            "fixed": self.fixed_,
            "merged": self.merged_,
            "condition_number": self.condition_number_ if np.isfinite(self.condition_number_) else None,
            "errors": self.errors_,
            "extras": self.extras_,
            "dh_table": self.dh_table() if hasattr(rb, "dh") else None,
            "history": self.history_,
            "train_rmse_mm": self.train_rmse_,
            "n_samples": self.n_samples_,
            "n_iter": self.n_iter_,
            "stop_reason": self.stop_reason_,
            "time_s": self.time_s_,
            "registration": getattr(self, "registration_", None),
            "covariance": _unc.covariance_to_json(getattr(self, "uncertainty_", None)),
            "bootstrap": _bootstrap_to_json(getattr(self, "bootstrap_", None)),
        }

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
        if not isinstance(obj, dict) or obj.get("format") != FORMAT:
            raise ModelFileError(f"not a robocal geometric calibration (format field is {obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r}); pass a file written by GeometricCalibrator.save.")
        if obj.get("version") != FORMAT_VERSION:
            raise ModelFileError(
                f"calibration file version {obj.get('version')!r} is not supported (this robocal reads version {FORMAT_VERSION}); "
                "refit and save with this version."
            )
        try:
            hp = obj["hyperparameters"]
            robot = _robot_from_dict(obj["robot"])
            mdesc = obj["measurement"]
            if mdesc["kind"] == "distance":
                meas = DistanceMeasurement(sessions=mdesc.get("sessions") or None,
                                           default_offset=mdesc.get("default_offset", 0.0),
                                           gain=bool(mdesc.get("gain", False)))
            else:
                meas = get_measurement(mdesc["kind"], **{k: v for k, v in mdesc.items() if k != "kind"})
            self = cls(**_params_from_json(hp, robot))
            theta = np.asarray(obj["theta"], float)
            D = len(robot.param_names())
            self.theta_ = theta
            self._theta_nominal = np.asarray(obj["theta_nominal"], float)
            self._theta_initial = np.asarray(obj["theta_initial"], float)
            ref = obj.get("theta_reference")
            self._theta_reference = np.asarray(obj["theta_initial"] if ref is None else ref, float)
            self._reference_measurement = meas.without_sessions()
            if ref is None:  # older files: the reference had the session offsets
                self._reference_measurement = meas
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
            if theta.size != len(self.param_names_):
                raise ValueError("theta length does not match param_names")
            unc = _unc.covariance_from_json(obj.get("covariance"))
            if unc is not None and any(nm not in self.param_names_ for nm in unc.names):
                raise ValueError("covariance names parameters that are not in param_names")
            self._set_uncertainty(unc)
            if obj.get("bootstrap") is not None:
                self.bootstrap_ = _bootstrap_from_json(obj["bootstrap"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"calibration file is incomplete or corrupt ({type(exc).__name__}: {exc}); refit and save again.") from None
        return self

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
            raise ModelFileError(f"calibration file {str(path)!r} is not valid JSON ({exc}); it is corrupt, refit and save again.") from None
        return cls.from_json(obj)


def new_session_residuals(cal: GeometricCalibrator, q, y, groups, *, first: int, params="auto", extra=None,
                          reference: bool = False):
    """The "new session" protocol: each group re-registered from its first samples, the rest scored.

    For every group (run, session) of the held-out data, ``cal`` is
    re-registered (:meth:`GeometricCalibrator.register`) from the group's first
    ``first`` samples in the given order, and the residuals of the remaining
    samples are returned; nothing of the scored samples is used to fit.

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted on other groups.
    q : array_like, shape (M, n)
    y : array_like, shape (M,) or (M, k)
    groups : array_like, shape (M,)
        Group label per sample.
    first : int
        Samples per group used to re-register it (groups with no more than
        ``first`` samples are skipped: nothing is left to score).
    params : see :meth:`GeometricCalibrator.register`
    extra : array_like, shape like y, optional
        A learned stage's predicted error at ``q``, added to the geometric
        prediction for the registration and the residuals (full model).
    reference : bool
        Also return the residuals of the re-registered "before" reference
        (:meth:`GeometricCalibrator.predict_nominal`) on the scored samples.

    Returns
    -------
    residuals : ndarray, shape (S,) or (S, k)
        Measured minus predicted values of the scored samples, mm.
    scored : ndarray of int, shape (S,)
        Indices of the scored samples into ``q``.
    before : ndarray
        Only with ``reference=True``: nominal-reference residuals of the scored samples.
    """
    q = np.asarray(q, float)
    y = np.asarray(y, float)
    groups = np.asarray(groups)
    if groups.shape != (len(q),) or len(y) != len(q):
        raise DataError(f"q ({len(q)} rows), y ({len(y)} rows) and groups ({groups.shape}) must have one row per "
                        "sample; pass matching arrays.")
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 1:
        raise DataError(f"first must be a positive integer (samples per group that re-register it), got {first!r}.")
    X = None if extra is None else np.asarray(extra, float)
    res, scored, before = [], [], []
    for g in dict.fromkeys(groups.tolist()):
        idx = np.flatnonzero(groups == g)
        if idx.size <= first:
            continue
        reg_i, rest = idx[:first], idx[first:]
        reg = cal.register(q[reg_i], y[reg_i], params=params, session=str(g),
                           extra=None if X is None else X[reg_i])
        r = reg.residuals(q[rest], y[rest])
        if X is not None:
            r = r - (X[rest] if r.ndim == X.ndim else X[rest].reshape(r.shape))
        res.append(r)
        scored.append(rest)
        if reference:
            before.append(y[rest] - reg.predict_nominal(q[rest]))
    if not res:
        raise DataError(f"no group has more than first={first} samples; nothing is left to score. Use a smaller "
                        "first (e.g. --register-first 3) or larger groups.")
    out = (np.concatenate(res), np.concatenate(scored))
    return out + (np.concatenate(before),) if reference else out


def _bootstrap_to_json(b):
    """A bootstrap summary without its samples (names, std, interval, covariance, counts), JSON-able."""
    if b is None:
        return None

    def f(x):
        x = float(x)
        return x if np.isfinite(x) else str(x)

    return {"names": list(b["names"]), "estimate": [f(v) for v in b["estimate"]], "std": [f(v) for v in b["std"]],
            "interval": [[f(v) for v in row] for row in np.asarray(b["interval"])],
            "covariance": [[f(v) for v in row] for row in np.atleast_2d(b["covariance"])],
            "n": int(b["n"]), "n_valid": int(b["n_valid"]), "over": b["over"], "level": float(b["level"]),
            "seed": b.get("seed")}


def _bootstrap_from_json(d) -> dict:
    out = dict(d)
    for k in ("estimate", "std", "interval", "covariance"):
        out[k] = np.array(d[k], dtype=float)
    return out


def load_calibration(path) -> GeometricCalibrator:
    """Read a calibration file written by :meth:`GeometricCalibrator.save`."""
    return GeometricCalibrator.load(path)


def _params_to_json(params: dict) -> dict:
    """Every hyperparameter in a JSON form that :func:`_params_from_json` restores exactly."""
    out = {}
    for k, v in params.items():
        if k == "robot":
            out[k] = _robot_param_to_dict(v)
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
            params[k] = _robot_param_from_dict(v)
        elif k == "measurement" and isinstance(v, dict) and "__measurement__" in v:
            d = dict(v["__measurement__"])
            params[k] = get_measurement(d.pop("kind"), **d)
        else:
            params[k] = decode_param(v)
    params.setdefault("robot", nominal)
    return params


def _robot_param_to_dict(r) -> dict:
    """The ``robot`` hyperparameter as given (SerialRobot, ChainRobot or Chain), tagged with its type."""
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import ChainRobot

    if isinstance(r, ChainRobot):
        return {"class": "ChainRobot", "robot": r.to_dict()}
    if isinstance(r, Chain):
        return {"class": "Chain", "robot": r.to_dict()}
    if hasattr(r, "to_dict"):
        return {"class": "SerialRobot", "robot": r.to_dict()}
    return {"class": "SerialRobot", "robot": _robot_to_dict(r)}


def _robot_param_from_dict(d: dict):
    from ..kinematics import SerialRobot
    from ..kinematics.chain import Chain
    from ..kinematics.chain_robot import ChainRobot

    kind = d["class"]
    if kind == "ChainRobot":
        return ChainRobot.from_dict(d["robot"])
    if kind == "Chain":
        return Chain.from_dict(d["robot"])
    if kind == "SerialRobot":
        return SerialRobot.from_dict(d["robot"])
    raise ValueError(f"unknown robot class {kind!r}")


def _robot_to_dict(r) -> dict:
    from .physics import PhysicsRobot

    if isinstance(r, PhysicsRobot):
        return r.to_dict()
    if hasattr(r, "chain"):
        return r.to_dict()
    return {
        "name": getattr(r, "name", ""),
        "convention": getattr(r, "convention", "dh"),
        "joint_types": getattr(r, "joint_types", "R" * r.n_joints),
        "dh": np.asarray(r.dh, float).tolist(),
        "limits": None if getattr(r, "limits", None) is None else np.asarray(r.limits, float).tolist(),
        "base": np.asarray(r.base, float).tolist(),
        "tool": np.asarray(r.tool, float).tolist(),
        "inertials": None if getattr(r, "inertials", None) is None else np.asarray(r.inertials, float).tolist(),
    }


def _robot_from_dict(d: dict):
    from ..kinematics import SerialRobot

    if d.get("type") == "physics":
        from .physics import PhysicsRobot

        return PhysicsRobot.from_dict(d)
    if d.get("type") == "chain":
        from ..kinematics.chain_robot import ChainRobot

        return ChainRobot.from_dict(d)
    return SerialRobot(d["name"], np.asarray(d["dh"], float), convention=d["convention"],
                       joint_types=d["joint_types"],
                       limits=None if d["limits"] is None else np.asarray(d["limits"], float),
                       base=np.asarray(d["base"], float), tool=np.asarray(d["tool"], float),
                       inertials=None if d.get("inertials") is None else np.asarray(d["inertials"], float))
