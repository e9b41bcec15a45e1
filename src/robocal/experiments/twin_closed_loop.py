"""Two-stage compensation and closed-loop correction on the IRB 120 digital twin (``robocal reproduce twin``).

What it shows: geometric calibration plus a learned residual model brings
held-out prediction errors and closed-loop landing errors of a compliant,
loaded robot down to the measurement noise, and geometry alone does not.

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

"Before" (the ``nominal`` row) is the nominal robot with only the tracker
frame (base) fitted on the training data,
:meth:`robocal.calibrate.GeometricCalibrator.predict_nominal`, the same
definition as ``robocal calibrate`` and the other experiments.

:func:`run` writes ``results.json``, ``tables.md`` and PNG figures;
:func:`run_twin_compensation` returns the core numbers as a dict and writes nothing.

Units: mm, radians, kg, N m.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .. import __version__
from ..calibrate import ErrorCompensator, GeometricCalibrator
from ..calibrate.compensate import fixed_point_commands
from ..errors import ConvergenceWarning, DataError, ShapeError
from ..report import error_stats, markdown_table, write_json_atomic, write_text_atomic
from ..simulate import make_twin, sample_joints
from ..validation import check_2d

__all__ = ["TwinResidualModel", "corrected_commands", "run", "run_twin_compensation", "rmse3", "SCENARIO",
           "QUICK_SIZES"]

#: the twin scenario, fixed from the physics before measuring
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
        return _run(n_train, n_test, models, compliance, payload_kg, noise_mm, seed, check_library_compensate)[0]


def _run(n_train, n_test, models, compliance, payload_kg, noise_mm, seed, check_library_compensate,
         say=lambda msg: None) -> tuple[dict, dict]:
    """The twin run; returns the JSON-able results and the error vectors per stage (``held_out``,
    ``closed_loop``: name -> (M, 3) mm, closed loop over the converged targets)."""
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
    say(f"twin: {n_train} training poses, {n_test} held-out poses, noise {noise:.3f} mm (3-D RMSE)")
    errs = {"held_out": {}, "closed_loop": {}}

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

    say(f"geometric calibration (LM): {geo_time:.2f} s")

    def row(name, pred_meas, pred_true=None):
        e = yh - pred_meas
        errs["held_out"][name] = e
        st = error_stats(e)
        out = {"rmse_mm": rmse3(e), "ratio_to_noise": rmse3(e) / noise,
               **{k: st[k] for k in ("rmse", "std", "max", "mean")}}
        if pred_true is not None:
            out["noise_free_rmse_mm"] = rmse3(true_h - pred_true)
        return out

    held = {"nominal": row("nominal", cal.predict_nominal(qh)),
            "geometric": row("geometric", cal.predict(qh), cal.predict(qh))}

    # closed-loop targets: the nominal robot's tool positions for the held-out q, in the tracker frame
    targets = twin.nominal.replace(base=twin.true.base).position(qh)
    q_start = qh.copy()

    def landing(name, qc, s, conv=None):
        """Landing errors over the converged targets (all when ``conv`` is None) and over all targets."""
        meas, n_l = twin.measure(qc, seed=s, return_noise=True)
        tru = twin.true_values(qc)
        ok = np.ones(len(qc), bool) if conv is None else np.asarray(conv, bool)
        d = np.linalg.norm(tru - targets, axis=1)
        errs["closed_loop"][name] = (tru - targets)[ok]
        st = error_stats((tru - targets)[ok])
        return {**{f"true_{k}_mm": st[k] for k in ("std", "mean")},
                "n_targets": int(len(qc)), "n_converged": int(ok.sum()),
                "true_rmse_mm": rmse3((tru - targets)[ok]), "true_ratio_to_noise": rmse3((tru - targets)[ok]) / noise,
                "measured_rmse_mm": rmse3((meas - targets)[ok]),
                "measured_ratio_to_noise": rmse3((meas - targets)[ok]) / rmse3(n_l[ok]),
                "measurement_noise_rmse_mm": rmse3(n_l[ok]), "true_max_mm": float(d[ok].max()),
                "all_true_rmse_mm": rmse3(tru - targets), "all_true_ratio_to_noise": rmse3(tru - targets) / noise,
                "unconverged_true_error_mm": d[~ok].tolist()}

    loop = {"open_loop_nominal": landing("open_loop_nominal", qh, seed + 5)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as n_converged
        qg, ig = corrected_commands(cal.robot_, targets, q_start)
    loop["geometric"] = landing("geometric", qg, seed + 6, ig["converged"])
    say(f"closed loop, geometric model: landing RMSE {loop['geometric']['true_rmse_mm']:.3f} mm")
    learned = {}
    for i, (name, kw) in enumerate((models or _default_models()).items()):
        kw = dict(kw)
        m = TwinResidualModel(base_rotation=np.asarray(cal.robot_.base)[:3, :3], seed=seed, **kw).fit(q, res)
        pr = m.predict(qh)
        held[name] = {**row(name, cal.predict(qh) + pr, cal.predict(qh) + pr), "fit_time_s": m.fit_time_s_}
        say(f"{name}: fitted in {m.fit_time_s_:.1f} s, held-out RMSE {held[name]['rmse_mm']:.3f} mm")
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            qc, ic = corrected_commands(cal.robot_, targets, q_start, m.predict)
            loop[name] = {**landing(name, qc, seed + 7 + i, ic["converged"]), "n_iter": ic["n_iter"],
                          "time_s": time.perf_counter() - t1}
            if check_library_compensate and kw.get("frame") == "instrument" and not kw.get("per_output", True):
                ql, il = m.estimators_[0].compensate(cal.robot_, targets, q0=q_start, tol=1e-4, return_info=True)
                lib = name + " (ErrorCompensator.compensate)"
                loop[lib] = landing(lib, ql, seed + 7 + i, il["converged"])
        say(f"closed loop, {name}: landing RMSE {loop[name]['true_rmse_mm']:.3f} mm")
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
    }, errs


#: sizes of ``run(quick=True)``: a smoke run of the whole pipeline (well under a minute on 2 cores)
QUICK_SIZES = {"n_train": 300, "n_test": 150}

_STAGE_DESC = {
    "nominal": "nominal robot, tracker frame fitted (before calibration)",
    "geometric": "geometric calibration (LM: DH + base + tool)",
    "open_loop_nominal": "nominal commands, no correction",
}


def _stats(e) -> dict:
    """``error_stats`` of 3-D errors (M, 3); NaN when there are none (no converged target)."""
    if len(e) == 0:
        return {"rmse": float("nan"), "std": float("nan"), "max": float("nan"), "mean": float("nan"), "n": 0}
    return error_stats(e)


def _stage_desc(name: str, models: dict) -> str:
    if name in _STAGE_DESC:
        return _STAGE_DESC[name]
    base = name.replace(" (ErrorCompensator.compensate)", "")
    kw = models.get(base, {})
    d = (f"geometric + learned residual ({kw.get('model', '?')}, {kw.get('frame', 'joint1')} frame"
         f"{', one model per axis' if kw.get('per_output', True) else ''})")
    if name != base:
        d += ", commands from ErrorCompensator.compensate"
    return d


def run(out_dir, *, quick: bool = False, seed: int = 0, progress: bool = False, n_train: int = 500,
        n_test: int = 1000) -> dict:
    """Run the twin experiment; write ``results.json``, ``tables.md`` and PNG figures in ``out_dir``.

    Geometric calibration, then the learned residual model (default: one GP
    per axis in the joint-1 frame), scored on held-out poses and in the
    closed loop (corrected commands executed on the true twin), against the
    tracker noise.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    quick : bool
        Reduced sizes for tests and smoke runs: at most :data:`QUICK_SIZES`
        (300 training, 150 held-out poses); about 15 s on 2 cores.
    seed : int
        Seeds the twin, the poses, the noise and the learners.
    progress : bool
        Print one line per stage to stderr.
    n_train, n_test : int
        Training poses and held-out poses (scoring and closed-loop targets).

    Returns
    -------
    dict
        The content of ``results.json``: :func:`run_twin_compensation`'s
        numbers plus ``stats`` (held-out and closed-loop ``rmse``, ``std``,
        ``max``, ``mean`` per stage, mm), ``summary``, ``config``, the seed,
        the package version and ``time_s``.
    """
    t0 = time.perf_counter()
    if quick:
        n_train, n_test = min(int(n_train), QUICK_SIZES["n_train"]), min(int(n_test), QUICK_SIZES["n_test"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def say(msg: str) -> None:
        if progress:
            print(f"[twin {time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    models = _default_models()
    with threadpool_limits(limits=1):
        res, errs = _run(n_train, n_test, models, SCENARIO["compliance_rad_per_nm"], SCENARIO["payload_kg"],
                         SCENARIO["noise_mm"], seed, False, say)
    stats = {part: {name: _stats(e) for name, e in errs[part].items()} for part in ("held_out", "closed_loop")}
    best = min(models, key=lambda m: res["held_out"][m]["rmse_mm"])
    summary = {
        "noise_rmse_mm": res["noise_rmse_mm"],
        "nominal_held_out_rmse_mm": res["held_out"]["nominal"]["rmse_mm"],
        "geometric_held_out_rmse_mm": res["held_out"]["geometric"]["rmse_mm"],
        "learned_held_out_rmse_mm": res["held_out"][best]["rmse_mm"],
        "learned_held_out_ratio_to_noise": res["held_out"][best]["ratio_to_noise"],
        "open_loop_landing_rmse_mm": res["closed_loop"]["open_loop_nominal"]["true_rmse_mm"],
        "geometric_landing_rmse_mm": res["closed_loop"]["geometric"]["true_rmse_mm"],
        "learned_landing_rmse_mm": res["closed_loop"][best]["true_rmse_mm"],
        "learned_landing_ratio_to_noise": res["closed_loop"][best]["true_ratio_to_noise"],
        "learned_n_converged": res["closed_loop"][best]["n_converged"],
        "n_targets": res["closed_loop"][best]["n_targets"],
        "best_model": best,
    }
    results = {
        "experiment": "twin: IRB 120 digital twin, geometric + learned compensation and the closed loop",
        "robocal_version": __version__,
        "seed": int(seed),
        "quick": bool(quick),
        "config": {"n_train": n_train, "n_test": n_test, "models": models, "scenario": dict(SCENARIO),
                   "closed_loop": "q <- q + J(q)^+ (p* - robot.position(q) - e(q)) until |predicted landing - "
                                  "target| < 1e-4 mm; commands executed on the true (noise-free) twin and "
                                  "measured with tracker noise",
                   "errors": "3-D position errors, mm: rmse = sqrt(mean |e|^2); std, max, mean of |e|"},
        **res,
        "stats": stats,
        "summary": summary,
    }
    files = _twin_outputs(out, results, errs, models)
    results["figures"] = files
    results["time_s"] = time.perf_counter() - t0
    write_json_atomic(out / "results.json", results)
    say(f"wrote {out / 'results.json'}, tables.md and {len(files)} figures")
    return results


def _twin_outputs(out: Path, R: dict, errs: dict, models: dict) -> list[str]:
    from ..report.figures import plot_histograms

    noise = R["noise_rmse_mm"]
    held_rows = []
    for name, h in R["held_out"].items():
        held_rows.append({"stage": name, "what": _stage_desc(name, models), "rmse": h["rmse"], "std": h["std"],
                          "max": h["max"], "mean": h["mean"], "rmse / noise": h["ratio_to_noise"],
                          "noise-free rmse": h.get("noise_free_rmse_mm")})
    loop_rows = []
    for name, c in R["closed_loop"].items():
        st = R["stats"]["closed_loop"][name]
        loop_rows.append({"commands": name, "what": _stage_desc(name, models), "converged": f"{c['n_converged']}/"
                          f"{c['n_targets']}", "rmse": st["rmse"], "std": st["std"], "max": st["max"],
                          "mean": st["mean"], "rmse / noise": c["true_ratio_to_noise"],
                          "measured rmse": c["measured_rmse_mm"], "rmse, all targets": c["all_true_rmse_mm"]})
    sc = R["scenario"]
    floor = [{"quantity": "tracker noise, 3-D RMSE of the held-out measurements", "mm": noise},
             {"quantity": f"expected: {sc['noise_mm']:g} mm per coordinate x sqrt(3)",
              "mm": R["noise_rmse_expected_mm"]},
             {"quantity": "joint compliance deflection (payload + links), RMS over held-out poses",
              "mm": R["compliance_deflection_rmse_mm"]},
             {"quantity": f"of which the {sc['payload_kg']:g} kg payload", "mm": R["payload_part_rmse_mm"]}]
    md = [
        "# twin: IRB 120 digital twin, geometric + learned compensation and the closed loop",
        "",
        f"Twin: DH errors +-{sc['dh_error_mm']:g} mm / +-{sc['dh_error_deg']:g} deg, joint compliance "
        f"{sc['compliance_rad_per_nm']:g} rad/(N m) under gravity with a {sc['payload_kg']:g} kg payload, tracker "
        f"noise {sc['noise_mm']:g} mm per coordinate. {sc['n_train']} training poses, {sc['n_test']} held-out poses "
        f"(Latin hypercube in joint space), seed {R['seed']}{', quick' if R['quick'] else ''}. "
        f"Geometric stage: {R['geometric_identified']} parameters identified, {len(R['geometric_fixed'])} fixed. "
        "Errors are 3-D distances (mm): rmse = sqrt(mean |e|^2); std, max, mean of |e|.",
        "",
        "## Held-out poses: measured minus predicted position (mm)",
        markdown_table(held_rows),
        "",
        "## Closed loop: true landing minus target (mm), over the converged targets",
        "Targets are the nominal robot's tool positions of the held-out poses in the tracker frame; the corrected "
        "command is executed on the true twin. 'measured rmse' is the landing as the tracker sees it (with noise); "
        "'rmse, all targets' includes targets whose corrected command did not converge.",
        "",
        markdown_table(loop_rows),
        "",
        "## Noise floor and non-geometric error size",
        markdown_table(floor),
        "",
    ]
    write_text_atomic(out / "tables.md", "\n".join(md))
    files = []
    held = {k: np.linalg.norm(v, axis=1) for k, v in errs["held_out"].items()}
    nl = f"noise {noise:.3f} mm"
    plot_histograms(held, out / "held_out_errors.png", vline=noise, logx=True, vline_label=nl,
                    title=f"held-out |measured - predicted| per stage ({len(next(iter(held.values())))} poses)",
                    xlabel="|error| (mm, log scale)")
    files.append("held_out_errors.png")
    loop = {k: np.linalg.norm(v, axis=1) for k, v in errs["closed_loop"].items() if len(v)}
    plot_histograms(loop, out / "closed_loop_landing_errors.png", vline=noise, logx=True, vline_label=nl,
                    title="closed loop: |true landing - target| (converged targets)", xlabel="|error| (mm, log scale)")
    files.append("closed_loop_landing_errors.png")
    return files
