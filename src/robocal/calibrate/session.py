"""A fitted calibration in a new measurement session, and corrected commands.

- :func:`register_calibration`: re-register a calibration to a new session
  (moved tracker, re-zeroed or re-mounted draw-wire sensor, re-glued markers)
  from a few points, the identified geometry held;
- :func:`new_session_residuals`: the "new session" protocol of the reports;
- :func:`model_commands`: joint commands that make the calibrated model land on targets.

Each works on the calibrator's public state: its problem (``problem_``), its
parameter vector (``theta_``) and its covariance (``uncertainty_``).
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.optimize import least_squares

from ..errors import DataError, NotFittedError, UnknownNameError
from ..measure import DistanceMeasurement
from ..validation import check_joints
from . import uncertainty as _unc

__all__ = ["SESSION_PARAMS", "register_calibration", "new_session_residuals", "model_commands"]

#: what each measurement kind can re-register (allowed, default)
SESSION_PARAMS = {"distance": (("offset", "fixed_point"), ("offset",)),
                  "position": (("base",), ("base",)), "pose": (("base",), ("base",)),
                  "markers": (("base", "markers"), ("base",))}


def _require_fitted(cal) -> None:
    if not hasattr(cal, "theta_"):
        raise NotFittedError(f"this {type(cal).__name__} is not fitted yet; call fit(q, y) first (or load a saved "
                             "one).")


def _fitted_joints(cal, q, name: str = "q") -> np.ndarray:
    """``q`` checked against a fitted calibrator's robot (joint count, radians, limits)."""
    _require_fitted(cal)
    rb = cal.robot_
    return check_joints(q, cal.n_features_in_, name, getattr(rb, "revolute", None), getattr(rb, "limits", None))


def register_calibration(cal, q, y, *, params="auto", session="registered", extra=None):
    """Re-register a fitted :class:`GeometricCalibrator` to a new measurement session from a few points.

    The robot's identified geometry stays fixed; only what belongs to the
    session is re-identified (least squares, analytic Jacobian): the
    instrument frame (``"base"``, 6 parameters: a moved tracker or a
    relocated robot), the cable's length offset (``"offset"``: a re-zeroed
    draw-wire sensor), its fixed point (``"fixed_point"``: a re-mounted one)
    or the marker offsets on the tool (``"markers"``). ``cal`` is not changed.

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted.
    q : array_like, shape (M, n)
        Joint values of the new session's points (rad).
    y : array_like, shape (M,) or (M, k)
        Their measurements, as for ``fit`` (mm).
    params : "auto" or sequence of str
        Session parameters to re-identify (:data:`SESSION_PARAMS`). ``"auto"``:
        ``("offset",)`` for ``"distance"``, ``("base",)`` otherwise.
    session : str
        Label of the new session (distance: the name of its offset).
    extra : array_like, shape like y, optional
        A further predicted error to add to the geometric prediction during
        the registration (e.g. a learned compensator's prediction at ``q``).

    Returns
    -------
    GeometricCalibrator
        A new fitted calibrator for the new session, with ``registration_``
        (parameters, points, RMSE on them, condition number).

    Raises
    ------
    DataError
        Fewer points than the session's parameters need (the message says the
        minimum), points that cannot fix them (collinear, or all in one place: a
        rank test), a measurement kind with nothing to register (``"base_position"``).
    UnknownNameError
        An unknown parameter name.
    """
    _require_fitted(cal)
    kind = cal.measurement_.kind
    if kind not in SESSION_PARAMS:
        raise DataError(f"measurement {kind!r} has no session parameters to re-register (positions are already in "
                        "the robot base frame); nothing to do, or measure with an instrument frame (position).")
    allowed, default = SESSION_PARAMS[kind]
    wanted = default if (isinstance(params, str) and params == "auto") else \
        ((params,) if isinstance(params, str) else tuple(params))
    bad = [p for p in wanted if p not in allowed]
    if bad or not wanted:
        raise UnknownNameError(f"register: params {list(bad) or list(wanted)} are not session parameters of a "
                               f"{kind!r} calibration; choose from {list(allowed)} (or 'auto').")
    robot = cal.robot_
    q = _fitted_joints(cal, q)
    M = q.shape[0]
    new = copy.deepcopy(cal)
    # ---- the new session's measurement model and starting values
    prob = cal.problem_
    D = prob.D
    theta = cal.theta_.copy()
    if kind == "distance":
        label = str(session)
        old = cal.measurement_
        meas = DistanceMeasurement(sessions=[label], default_offset=0.0, gain=old.gain)
        start_off = old.default_offset if old.sessions else 0.0
        theta = np.concatenate([theta[:D + 3], [start_off], theta[-1:] if old.gain else []])
    else:
        meas = cal.measurement_
    Y = meas.check_y(y, M, "y")
    X = None if extra is None else meas.check_y(extra, M, "extra")
    groups = np.full(M, str(session)) if kind == "distance" else None
    lay = prob.layout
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
        theta[lay.slice("base")] = prob.register_base(q, meas.registration_points(Y), robot=robot)
        robot = robot.from_param_vector(theta[:D])
    # ---- rank test on the scaled Jacobian of the session parameters
    J = meas.jacobian(robot, q, theta[D:], groups).reshape(M * meas.n_values, -1)[:, free]
    norms = np.linalg.norm(J, axis=0)
    s = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), compute_uv=False)
    tol = max(cal.rank_tol, 1e-6)
    if norms.min() <= 0 or s[-1] < tol * s[0]:
        raise DataError(f"register: these {M} points cannot fix the {len(free)} session parameters "
                        f"({', '.join(wanted)}): the points are collinear or too close together (scaled "
                        f"Jacobian rank {int(np.sum(s >= tol * s[0]))} of {len(free)}); "
                        "measure points spread in all three directions.")
    cond = float(s[0] / s[-1])
    sess = prob.replace(robot=robot, measurement=meas)
    lsq = sess.least_squares(theta, np.asarray(free), q, Y if X is None else Y - X, groups)
    res = least_squares(lsq.residuals, np.zeros(len(free)), jac=lambda x: lsq.jacobian_t(x).T,
                        method="lm" if M * meas.n_values >= len(free) + 1 else "trf",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    theta = theta.copy()
    theta[free] += res.x
    # ---- the new calibrator
    new.measurement_ = meas
    if kind == "distance":
        meas.default_offset = float(theta[D + 3])
    new.problem_ = prob.replace(measurement=meas)
    new.theta_ = theta
    new.robot_ = new.robot_nominal_.from_param_vector(theta[:D])
    new.param_names_ = new.problem_.names
    new.extras_ = dict(zip(meas.extra_names(), theta[D:].tolist()))
    if kind == "distance":
        g = [0.0] if cal.measurement_.gain else []
        new.theta_nominal_ = np.concatenate([cal.theta_nominal_[:D + 3], [0.0], g])
        new.theta_initial_ = np.concatenate([cal.theta_initial_[:D + 3], [0.0], g])
    if "base" in wanted or "fixed_point" in wanted:  # the "before" reference follows a moved instrument
        new.theta_reference_, new.reference_problem_ = new.problem_.reference(q, Y)
    new.set_uncertainty(_registered_covariance(cal, new, q, groups, free))
    r = res.fun
    new.registration_ = {"params": list(wanted), "parameter_names": [new.param_names_[i] for i in free],
                         "n_points": int(M), "rmse_mm": float(np.sqrt(np.sum(r**2) / M)),
                         "condition_number": cond, "session": str(session),
                         "values": {new.param_names_[i]: float(theta[i]) for i in free}}
    return new


def _registered_covariance(cal, new, q, groups, free):
    """Covariance of a re-registered calibration: ``cal``'s covariance for the parameters kept, the
    registration's least squares (with the kept ones' uncertainty propagated) for the re-registered ones."""
    cov = getattr(cal, "uncertainty_", None)
    if cov is None:
        return None
    reg_names = [new.param_names_[i] for i in free]
    kept = [nm for nm in cov.names if nm in new.param_names_ and nm not in reg_names]
    pos = {nm: i for i, nm in enumerate(cov.names)}
    ki = [pos[nm] for nm in kept]
    Cg = cov.covariance[np.ix_(ki, ki)]
    J = new.problem_.jacobian(new.theta_, q, groups)
    Jg = J[:, [new.param_names_.index(nm) for nm in kept]]
    C = _unc.registration_covariance(J[:, free], Jg, Cg, cov.residual_variance)
    std = np.sqrt(np.clip(np.diag(C), 0.0, None))
    return _unc.ParameterCovariance(kept + reg_names, C, std, cov.residual_variance, cov.dof, cov.n_equations,
                                    cov.rank, cov.condition_number)


def new_session_residuals(cal, q, y, groups, *, first: int, params="auto", extra=None, reference: bool = False):
    """The "new session" protocol: each group re-registered from its first samples, the rest scored.

    For every group (run, session) of the held-out data, ``cal`` is
    re-registered (:func:`register_calibration`) from the group's first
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
    params : see :func:`register_calibration`
    extra : array_like, shape like y, optional
        A learned stage's predicted error at ``q``, added to the geometric
        prediction for the registration and the residuals (full model).
    reference : bool
        Also return the residuals of the re-registered "before" reference
        (``predict_nominal``) on the scored samples.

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
            pn = np.asarray(reg.predict_nominal(q[rest]), float)
            yr = reg.measurement_.check_y(y[rest], len(rest), "y")
            b = reg.measurement_.difference(yr, pn.reshape(yr.shape))  # angles wrapped, as the residuals
            before.append(b[:, 0] if b.shape[1] == 1 and np.ndim(y) == 1 else b)
    if not res:
        raise DataError(f"no group has more than first={first} samples; nothing is left to score. Use a smaller "
                        "first (e.g. --register-first 3) or larger groups.")
    out = (np.concatenate(res), np.concatenate(scored))
    return out + (np.concatenate(before),) if reference else out


def model_commands(cal, targets, *, q0=None, payload_kg=None, temperature=None, payload_com=None,
                   tol: float = 1e-3, max_iter: int = 30, return_info: bool = False):
    """Corrected joint commands that make a calibrated model land on the targets.

    The command is iterated ``q <- q + J(q)^+ (p* - p_model(q))`` with the
    model's position including the joint deflection under the given payload
    and the thermal growth (:func:`robocal.calibrate.compensate.fixed_point_commands`,
    with backtracking), so compliance is inside the correction: a heavier
    payload gives a different command for the same target.

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted on position, base-position or pose data.
    targets : array_like, shape (M, n) or (M, 3)
        Nominal joint commands, whose target is where the nominal robot puts
        them in the measurement frame (``predict_nominal``), or target tool
        positions in the measurement frame, mm (then ``q0`` is needed).
    q0 : array_like, shape (M, n), optional
        Starting commands (default ``targets`` when those are joint values).
    payload_kg, temperature, payload_com : optional
        Conditions of the motion, as for ``predict``.
    tol : float
        Tolerance on the model's predicted landing, mm.
    max_iter : int
    return_info : bool
        Also return ``{"predicted_error_mm", "converged", "n_iter", "targets_mm"}``:
        the landing error the model predicts (not a measured one).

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

    _require_fitted(cal)
    kind = cal.measurement_.kind
    if kind not in ("position", "base_position", "pose"):
        raise DataError(f"compensate aims tool positions in the measurement frame; a {kind!r} calibration has "
                        "none (a draw-wire length fixes no point). Calibrate with position data, or give the "
                        "robot model to robocal.calibrate.compensate.fixed_point_commands yourself.")
    n = cal.n_features_in_
    t = np.asarray(targets, float)
    if t.ndim != 2 or t.shape[1] not in (n, 3):
        raise DataError(f"targets must be (M, {n}) joint commands or (M, 3) positions in mm, got shape {t.shape}.")
    if t.shape[1] == n and (n != 3 or q0 is None):
        qt = _fitted_joints(cal, t, "targets")
        p_star = np.asarray(cal.predict_nominal(qt), float)[:, :3]
        start = qt if q0 is None else q0
    else:
        if q0 is None:
            raise DataError("targets are positions (M, 3): give q0, starting joint commands (M, n), e.g. the "
                            "nominal inverse kinematics of the targets.")
        p_star = t
        start = q0
    start = _fitted_joints(cal, start, "q0")
    if len(start) != len(p_star):
        raise DataError(f"q0 has {len(start)} rows for {len(p_star)} targets; give one start per target.")
    M = len(start)
    cal.bound_robot(M, payload_kg, temperature, payload_com)  # checks the conditions once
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
        rb = cal.bound_robot(int(rows.sum()), kw["payload_kg"], kw["temperature"], payload_com)
        q_r, i_r = fixed_point_commands(rb, p_star[rows], start[rows], lambda qq: np.zeros((len(qq), 3)),
                                        tol=tol, max_iter=max_iter)
        qc[rows] = q_r
        info["predicted_error_mm"][rows] = i_r["predicted_error_mm"]
        info["converged"][rows] = i_r["converged"]
        info["n_iter"] = max(info["n_iter"], i_r["n_iter"])
    info["targets_mm"] = p_star
    return (qc, info) if return_info else qc
