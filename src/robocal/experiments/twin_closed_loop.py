"""Two-stage compensation and closed-loop correction on the digital twin (issue 5, "must show" 2 and 3).

Scenario (chosen before measuring, from the physics, not from the result):
an ABB IRB 120 twin with DH errors drawn in +-0.5 mm / +-0.2 deg, joint
compliance ``1e-5`` rad / (N m) on every joint (a joint stiffness of 1e5
N m / rad) under gravity of the default link masses (about 25 kg) plus the
rated 3 kg payload at the flange. The compliance moves the tool by 0.31 mm RMS
(0.6 mm max) over the joint workspace, far above the laser-tracker noise of
0.02 mm per coordinate (0.035 mm as a 3-D RMSE). Poses are Latin-hypercube
samples of joint space (5 % margin at the limits).

Stage 1: :class:`robocal.calibrate.GeometricCalibrator` (``method="lm"``,
tracker frame: DH + base + tool). Stage 2: a learned model of the residual
position error (M, 3) as a function of the joint angles q.

Learned model (:class:`TwinResidualModel`): ErrorCompensators fitted on
``X = q`` and ``y`` = the residual, where ``y`` may be expressed in the frame
of joint 1 (``frame="joint1"``: tracker -> robot base with the calibrated base
rotation, then rotated by ``-q1`` about the base z axis) instead of the
tracker frame (``frame="instrument"``). Gravity is along the base z axis, so
a gravity deflection seen from joint 1 does not depend on ``q1``; the
learned function is simpler there. The prediction is rotated back. With
``per_output=True`` each of the three components gets its own compensator
(for the GP: its own kernel length scales).

Closed loop (:func:`corrected_commands`): targets are tool positions in the
tracker frame; a command ``q`` is iterated
``q <- q + J(q)^+ (p* - robot.position(q) - e(q))`` (``J`` the position
Jacobian of the calibrated model, ``e`` the learned error) until the predicted
landing is within ``tol`` mm. It is the loop of
:meth:`robocal.calibrate.ErrorCompensator.compensate`, written for any
``predict`` callable (the joint-1 frame model holds several compensators);
both run :func:`robocal.calibrate.compensate.fixed_point_commands`, whose
backtracking keeps targets near the elbow singularity (stretched arm) from
wandering off. Targets whose predicted landing does not converge (the model
robot cannot reach them) are counted and reported apart; the landing RMSE is
given over the converged targets and over all.
Commands are then executed on the TRUE twin (noise-free tool positions) and
also measured with tracker noise.

Units: mm, radians, kg, N m.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from ..calibrate import ErrorCompensator, GeometricCalibrator
from ..calibrate.compensate import fixed_point_commands
from ..errors import ConvergenceWarning, DataError, ShapeError
from ..simulate import make_twin, sample_joints
from ..validation import check_2d

__all__ = ["TwinResidualModel", "corrected_commands", "run_twin_compensation", "rmse3", "SCENARIO"]

#: the scenario of the issue-5 checks
SCENARIO = {"robot": "abb_irb120", "dh_error_mm": 0.5, "dh_error_deg": 0.2, "compliance_rad_per_nm": 1e-5,
            "payload_kg": 3.0, "noise_mm": 0.02, "measurement": "position", "margin": 0.05}


def rmse3(e) -> float:
    """RMSE of 3-D errors, ``sqrt(mean(|e_i|^2))``, mm; ``e`` of shape (M, 3)."""
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


class TwinResidualModel:
    """Learned residual position error of a serial robot, optionally in the frame of joint 1.

    Fits with BLAS limited to one thread (threadpoolctl): the GP's small
    matrix products run 10x slower multi-threaded on busy shared cores.

    Parameters
    ----------
    model : str
        ErrorCompensator model (``"gp"``, ``"mlp"``, ...).
    frame : {"joint1", "instrument"}
        Frame the residual is learned in (see the module docstring).
    per_output : bool
        One compensator per residual component (x, y, z) instead of one with 3 outputs.
    base_rotation : array_like, shape (3, 3), optional
        Instrument <- robot-base rotation (the calibrated robot's ``base[:3, :3]``);
        required for ``frame="joint1"``.
    seed : int or None
    **params
        Further ErrorCompensator hyperparameters (e.g. ``gp_subsample``, ``epochs``).

    Attributes
    ----------
    estimators_ : list of ErrorCompensator
    fit_time_s_ : float
    """

    def __init__(self, model: str = "gp", *, frame: str = "joint1", per_output: bool = True, base_rotation=None,
                 seed: int | None = 0, **params):
        if frame not in ("joint1", "instrument"):
            raise DataError(f"frame {frame!r} is not known; choose 'joint1' or 'instrument'.")
        if frame == "joint1":
            if base_rotation is None:
                raise DataError("frame='joint1' needs base_rotation, the (3, 3) instrument <- base rotation "
                                "(calibrator.robot_.base[:3, :3]).")
            base_rotation = np.asarray(base_rotation, float)
            if base_rotation.shape != (3, 3):
                raise ShapeError(f"base_rotation must have shape (3, 3), got {base_rotation.shape}.")
        self.model, self.frame, self.per_output, self.seed, self.params = model, frame, per_output, seed, params
        self.base_rotation = base_rotation

    def _to_model(self, q, r):
        if self.frame == "instrument":
            return r
        return np.einsum("mji,mj->mi", _rz(q[:, 0]), r @ self.base_rotation)

    def _from_model(self, q, r):
        if self.frame == "instrument":
            return r
        return np.einsum("mij,mj->mi", _rz(q[:, 0]), r) @ self.base_rotation.T

    def fit(self, q, residual) -> "TwinResidualModel":
        """Fit on joint angles q (M, n) rad and residual positions (M, 3) mm (tracker frame)."""
        q = check_2d(q, "q")
        residual = check_2d(residual, "residual", 3)
        if len(q) != len(residual):
            raise ShapeError(f"q has {len(q)} rows but residual has {len(residual)}; pass one residual per pose.")
        t0 = time.perf_counter()
        y = self._to_model(q, residual)
        mk = lambda: ErrorCompensator(model=self.model, seed=self.seed, **self.params)  # noqa: E731
        with threadpool_limits(limits=1):  # multi-threaded BLAS on small GP matrices is slower on shared cores
            self.estimators_ = [mk().fit(q, y[:, k]) for k in range(3)] if self.per_output else [mk().fit(q, y)]
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def predict(self, q) -> np.ndarray:
        """Predicted residual position error in the tracker frame, (M, 3) mm."""
        q = check_2d(q, "q")
        if self.per_output:
            y = np.stack([e.predict(q) for e in self.estimators_], axis=1)
        else:
            y = self.estimators_[0].predict(q).reshape(len(q), 3)
        return self._from_model(q, y)


def corrected_commands(robot, targets, q0, predict=None, *, tol: float = 1e-4, max_iter: int = 30,
                       fd_step: float = 1e-6):
    """Joint commands whose predicted landing ``robot.position(q) + predict(q)`` hits the targets.

    Parameters
    ----------
    robot : SerialRobot
        Calibrated model, ``position(q) -> (M, 3)`` in the targets' frame (mm).
    targets : array_like, shape (M, 3)
        Target tool positions, mm.
    q0 : array_like, shape (M, n)
        Starting commands, rad.
    predict : callable or None
        Learned position error ``q (M, n) -> (M, 3)`` mm; None for geometry only.
    tol : float
        Stop when every predicted landing is within ``tol`` mm.
    max_iter : int
    fd_step : float
        Central-difference step of the Jacobian, rad.

    Returns
    -------
    q : ndarray, shape (M, n)
    info : dict
        ``predicted_error_mm`` (M,), ``converged`` (M,) bool, ``n_iter``.
    """
    n = robot.n_joints
    p_star = check_2d(targets, "targets", 3)
    q = check_2d(q0, "q0", n)
    if len(q) != len(p_star):
        raise ShapeError(f"q0 has {len(q)} rows but targets has {len(p_star)}; pass one start per target.")
    pred = (lambda qq: np.zeros((len(qq), 3))) if predict is None else predict
    q, info = fixed_point_commands(robot, p_star, q, pred, tol=tol, max_iter=max_iter, fd_step=fd_step)
    if not info["converged"].all():
        warnings.warn(f"corrected_commands: {int((~info['converged']).sum())} of {len(q)} targets did not reach "
                      f"tol={tol} mm (worst {info['predicted_error_mm'].max():.3g} mm); best iterate kept.",
                      ConvergenceWarning, stacklevel=2)
    return q, info


def _default_models() -> dict:
    return {"gp_joint1_per_output": dict(model="gp", frame="joint1", per_output=True, gp_subsample=250)}


def run_twin_compensation(*, n_train: int = 500, n_test: int = 300, models: dict | None = None,
                          compliance: float = SCENARIO["compliance_rad_per_nm"],
                          payload_kg: float = SCENARIO["payload_kg"], noise_mm: float = SCENARIO["noise_mm"],
                          seed: int = 0, check_library_compensate: bool = False) -> dict:
    """Run geometric then learned compensation and the closed loop on the IRB 120 twin.

    Parameters
    ----------
    n_train, n_test : int
        Training poses (calibration and learning) and held-out poses (scoring and closed-loop targets).
    models : dict, optional
        Name -> :class:`TwinResidualModel` keyword arguments; default one
        per-output GP in the joint-1 frame.
    compliance, payload_kg, noise_mm : float
        Twin settings (rad / (N m), kg, mm).
    seed : int
        Seeds the twin (0), the poses and noise (seed + 1 ...), the learners.
    check_library_compensate : bool
        Also correct the commands with :meth:`ErrorCompensator.compensate` for
        models fitted as one instrument-frame compensator, and report those landings.

    Returns
    -------
    dict
        JSON-able: ``scenario``, ``noise_rmse_mm`` (held-out noise, 3-D RMSE),
        ``held_out`` (RMSE of measured minus model, mm, for nominal, geometric and each
        learned model, with ratios to the noise), ``closed_loop`` (landing RMSE of
        true and of measured positions against the targets, mm, open loop / geometric /
        each learned model, with ratios; over the targets whose corrected command
        converged, ``n_converged`` of ``n_targets``, and ``all_true_rmse_mm`` over
        all), timings.
    """
    with threadpool_limits(limits=1):  # small dense algebra: one BLAS thread is fastest on shared cores
        return _run(n_train, n_test, models, compliance, payload_kg, noise_mm, seed, check_library_compensate)


def _run(n_train, n_test, models, compliance, payload_kg, noise_mm, seed, check_library_compensate) -> dict:
    from ..robots import get

    robot = get(SCENARIO["robot"])
    twin = make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                     measurement="position", compliance=compliance, payload_kg=payload_kg, noise_mm=noise_mm,
                     seed=seed)
    q = sample_joints(robot, n_train, seed=seed + 1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, n_test, seed=seed + 2, margin=SCENARIO["margin"])
    y = twin.measure(q, seed=seed + 3)
    yh, nh = twin.measure(qh, seed=seed + 4, return_noise=True)
    noise = rmse3(nh)

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the identifiability warning (9 fixed parameters) is expected here
        cal = GeometricCalibrator(robot, measurement="position", method="lm").fit(q, y)
    geo_time = time.perf_counter() - t0
    res = cal.residuals(q, y)
    true_h = twin.true_values(qh)
    ng_nominal = twin.base_frame_positions(qh) - twin.base_frame_positions(qh, payload_kg=0.0)
    rigid = make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                      measurement="position", compliance=0.0, payload_kg=0.0, noise_mm=noise_mm, seed=seed)
    compliance_defl = twin.base_frame_positions(qh) - rigid.base_frame_positions(qh)

    def row(pred_meas, pred_true=None):
        e = yh - pred_meas
        out = {"rmse_mm": rmse3(e), "ratio_to_noise": rmse3(e) / noise}
        if pred_true is not None:
            out["noise_free_rmse_mm"] = rmse3(true_h - pred_true)
        return out

    held = {"nominal": row(cal.predict_nominal(qh)), "geometric": row(cal.predict(qh), cal.predict(qh))}

    # closed-loop targets: the nominal robot's tool positions for the held-out q, in the tracker frame
    targets = twin.nominal.replace(base=twin.true.base).position(qh)
    q_start = qh.copy()

    def landing(qc, s, conv=None):
        """Landing errors over the converged targets (all when ``conv`` is None) and over all targets."""
        meas, n_l = twin.measure(qc, seed=s, return_noise=True)
        tru = twin.true_values(qc)
        ok = np.ones(len(qc), bool) if conv is None else np.asarray(conv, bool)
        d = np.linalg.norm(tru - targets, axis=1)
        return {"n_targets": int(len(qc)), "n_converged": int(ok.sum()),
                "true_rmse_mm": rmse3((tru - targets)[ok]), "true_ratio_to_noise": rmse3((tru - targets)[ok]) / noise,
                "measured_rmse_mm": rmse3((meas - targets)[ok]),
                "measured_ratio_to_noise": rmse3((meas - targets)[ok]) / rmse3(n_l[ok]),
                "measurement_noise_rmse_mm": rmse3(n_l[ok]), "true_max_mm": float(d[ok].max()),
                "all_true_rmse_mm": rmse3(tru - targets), "all_true_ratio_to_noise": rmse3(tru - targets) / noise,
                "unconverged_true_error_mm": d[~ok].tolist()}

    loop = {"open_loop_nominal": landing(qh, seed + 5)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as n_converged
        qg, ig = corrected_commands(cal.robot_, targets, q_start)
    loop["geometric"] = landing(qg, seed + 6, ig["converged"])
    learned = {}
    for i, (name, kw) in enumerate((models or _default_models()).items()):
        kw = dict(kw)
        m = TwinResidualModel(base_rotation=np.asarray(cal.robot_.base)[:3, :3], seed=seed, **kw).fit(q, res)
        pr = m.predict(qh)
        held[name] = {**row(cal.predict(qh) + pr, cal.predict(qh) + pr), "fit_time_s": m.fit_time_s_}
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            qc, ic = corrected_commands(cal.robot_, targets, q_start, m.predict)
            loop[name] = {**landing(qc, seed + 7 + i, ic["converged"]), "n_iter": ic["n_iter"],
                          "time_s": time.perf_counter() - t1}
            if check_library_compensate and kw.get("frame") == "instrument" and not kw.get("per_output", True):
                ql, il = m.estimators_[0].compensate(cal.robot_, targets, q0=q_start, tol=1e-4, return_info=True)
                loop[name + " (ErrorCompensator.compensate)"] = landing(ql, seed + 7 + i, il["converged"])
        learned[name] = kw
    return {
        "scenario": {**SCENARIO, "compliance_rad_per_nm": compliance, "payload_kg": payload_kg, "noise_mm": noise_mm,
                     "n_train": n_train, "n_test": n_test, "seed": seed, "models": learned},
        "noise_rmse_mm": noise,
        "noise_rmse_expected_mm": float(noise_mm * np.sqrt(3)),
        "compliance_deflection_rmse_mm": rmse3(compliance_defl),
        "payload_part_rmse_mm": rmse3(ng_nominal),
        "geometric_identified": len(cal.identified_),
        "geometric_fixed": list(cal.fixed_),
        "geometric_time_s": geo_time,
        "held_out": held,
        "closed_loop": loop,
    }
