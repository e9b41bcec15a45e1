"""Two-stage compensation and closed-loop correction on the IRB 120 digital twin (``robocal reproduce twin``).

What it shows: geometric calibration plus a learned residual model brings
held-out prediction errors and closed-loop landing errors of a compliant,
loaded robot down to the measurement noise, and geometry alone does not; so
does geometry identified jointly with the joint compliances (a physical
model that needs only the link masses), and the learned stage then has
little left to take.

Physics stage (``geometric_compliance``): :class:`robocal.calibrate.GeometricCalibrator`
with ``compliance=True``: one compliance per joint identified with the
geometry by LM, gravity torques from the link masses with their centres at
the middles of the DH segments (:func:`robocal.calibrate.segment_inertials`,
what a user who knows only the masses gives) and the 3 kg payload at its
known centre of mass. The twin does not share that structure: its point masses
sit at ``com_fraction`` of each segment (not the middle) and every joint has
``backlash_rad`` of backlash, which the model lacks. The hybrid
(``geometric_compliance_gp``) fits the same learned residual model on the
physical model's residuals.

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
position error (M, 3) as a function of the joint angles q,
:class:`robocal.calibrate.ResidualModel` (default: one GP per component in
the frame of joint 1, built with the calibrated base rotation; gravity is
along the base z axis, so a gravity deflection seen from joint 1 does not
depend on ``q1``).

Closed loop: targets are tool positions in the tracker frame; a command ``q``
is iterated ``q <- q + J(q)^+ (p* - robot.position(q) - e(q))`` (``J`` the
position Jacobian of the calibrated model, ``e`` the learned error) until the
predicted landing is within 1e-4 mm:
:meth:`robocal.calibrate.ResidualModel.compensate`, and for geometry alone
:func:`robocal.calibrate.compensate.fixed_point_commands` with ``e = 0``;
their backtracking keeps targets near the elbow singularity (stretched arm)
from wandering off. Targets whose predicted landing does not converge (the
model robot cannot reach them) are counted and reported apart; the landing
RMSE is given over the converged targets and over all. Commands are then
executed on the TRUE twin (noise-free tool positions) and also measured with
tracker noise.

"Before" (the ``nominal`` row) is the nominal robot with only the tracker
frame (base) fitted on the training data,
:meth:`robocal.calibrate.GeometricCalibrator.predict_nominal`, the same
definition as ``robocal calibrate`` and the other experiments.

Statistics are :func:`robocal.report.landing_stats` of the 3-D errors.
:func:`run` writes ``results.json``, ``tables.md`` and PNG figures;
:func:`run_twin_compensation` returns the core numbers as a dict and writes nothing.

Units: mm, radians, kg, N m.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from threadpoolctl import threadpool_limits

from .. import __version__
from ..numerics import numerics
from ..calibrate import GeometricCalibrator, ResidualModel, segment_inertials
from ..calibrate.compensate import fixed_point_commands
from ..errors import ConvergenceWarning
from ..nn import torch_threads
from ..report import landing_stats, markdown_table, rmse, write_json_atomic, write_text_atomic
from ..simulate import make_twin, sample_joints
from ..validation import Interval, Satisfies
from .base import ExperimentConfig, as_reporter

__all__ = ["TwinExperimentConfig", "Config", "run", "run_twin_compensation", "SCENARIO", "MODEL_KEYS"]

#: the twin scenario, fixed from the physics before measuring (the ``Config`` defaults repeat the last four)
SCENARIO = {"robot": "abb_irb120", "dh_error_mm": 0.5, "dh_error_deg": 0.2, "compliance_rad_per_nm": 1e-5,
            "payload_kg": 3.0, "noise_mm": 0.02, "measurement": "position", "margin": 0.05,
            "com_fraction": (0.5, 0.4, 0.6, 0.35, 0.5, 0.6), "payload_com_mm": (20.0, 0.0, 30.0),
            "backlash_rad": 1e-4}

#: keys a model entry of ``Config.models`` may have: ResidualModel keyword arguments (the experiment
#: supplies ``base_rotation`` from the calibration and ``seed`` from the config)
MODEL_KEYS = ("model", "frame", "per_output", "compensator_params")

#: closed-loop tolerance on the predicted landing, mm
_TOL = 1e-4


def _default_models() -> dict:
    return {"gp_joint1_per_output": {"model": "gp", "frame": "joint1", "per_output": True,
                                     "compensator_params": {"gp_subsample": 250}}}


@dataclass(frozen=True)
class TwinExperimentConfig(ExperimentConfig):
    """Configuration of the twin experiment (``Config()`` is the published full size).

    Attributes
    ----------
    n_train : int
        Training poses (geometric calibration and the learned model).
    n_test : int
        Held-out poses: scoring, and the closed-loop targets.
    models : dict
        Name -> :class:`robocal.calibrate.ResidualModel` keyword arguments (keys among
        :data:`MODEL_KEYS`); default one GP per component in the joint-1 frame.
    compliance : float
        Joint compliance of the twin, rad / (N m).
    payload_kg : float
        Payload at the flange, kg.
    noise_mm : float
        Tracker noise standard deviation per coordinate, mm (> 0: results are ratios to it).
    com_fraction : tuple of float
        Where each link's point mass sits between its joint frame origins in the twin (0.5: the middle,
        where the physical model puts it).
    payload_com_mm : tuple of float
        Payload centre of mass relative to the tool point (flange frame), mm; the physical model is told it.
    backlash_rad : float
        Full backlash of every joint of the twin, rad (the model has none).
    physics : bool
        Also run the physical stage (geometry + joint compliance) and its hybrid with the learned models.
    seed : int
        Seeds the twin (seed), the poses and noise (seed + 1 ...), the learners (seed).
    """

    n_train: int = 500
    n_test: int = 1000
    models: dict = field(default_factory=_default_models)
    compliance: float = SCENARIO["compliance_rad_per_nm"]
    payload_kg: float = SCENARIO["payload_kg"]
    noise_mm: float = SCENARIO["noise_mm"]
    com_fraction: tuple = SCENARIO["com_fraction"]
    payload_com_mm: tuple = SCENARIO["payload_com_mm"]
    backlash_rad: float = SCENARIO["backlash_rad"]
    physics: bool = True

    _param_constraints: ClassVar[dict] = {
        "n_train": [Interval(int, 20, None)],
        "n_test": [Interval(int, 1, None)],
        "compliance": [Interval(float, 0, None)],
        "payload_kg": [Interval(float, 0, None)],
        "noise_mm": [Interval(float, 0, None, closed="neither")],
        "com_fraction": [Satisfies(lambda v: isinstance(v, (list, tuple)) and len(v) == 6 and all(
            isinstance(x, (int, float)) and 0.0 <= x <= 1.0 for x in v), "6 fractions in [0, 1], one per link")],
        "payload_com_mm": [Satisfies(lambda v: isinstance(v, (list, tuple)) and len(v) == 3 and all(
            isinstance(x, (int, float)) and np.isfinite(x) for x in v), "a finite (x, y, z) in mm")],
        "backlash_rad": [Interval(float, 0, None)],
        "physics": ["boolean"],
    }

    def check(self) -> None:
        if not self.models:
            self._fail("models must name at least one learned model, e.g. "
                       f"{_default_models()}; got {self.models!r}.")
        for name, spec in self.models.items():
            if not isinstance(name, str) or not isinstance(spec, dict):
                self._fail(f"models must map names (str) to dicts of ResidualModel keyword arguments; got "
                           f"{name!r}: {spec!r}.")
            bad = sorted(set(spec) - set(MODEL_KEYS))
            if bad:
                self._fail(f"models[{name!r}] has unknown key(s) {bad}; allowed are {list(MODEL_KEYS)} "
                           "(ErrorCompensator settings go in 'compensator_params').")

    @classmethod
    def quick(cls, seed: int = 0) -> "TwinExperimentConfig":
        """A smoke run of the whole pipeline: 300 training, 150 held-out poses (about 15 s on 2 cores)."""
        return cls(seed=seed, n_train=300, n_test=150)


Config = TwinExperimentConfig


def run_twin_compensation(config: TwinExperimentConfig | None = None) -> dict:
    """Run geometric then learned compensation and the closed loop on the IRB 120 twin; write nothing.

    Parameters
    ----------
    config : TwinExperimentConfig, optional
        Sizes, models and twin settings; default ``Config()`` (full size).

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
    cfg = TwinExperimentConfig.resolve(config)
    with threadpool_limits(limits=1), torch_threads(1):  # small dense algebra: one thread is fastest on shared cores
        return _run(cfg, lambda msg: None)[0]


def _run(cfg: TwinExperimentConfig, log) -> tuple[dict, dict]:
    """The twin run; returns the JSON-able results and the error vectors per stage (``held_out``,
    ``closed_loop``: name -> (M, 3) mm, closed loop over the converged targets)."""
    from ..robots import get

    seed = cfg.seed
    robot = get(SCENARIO["robot"])
    twin = make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                     measurement="position", compliance=cfg.compliance, payload_kg=cfg.payload_kg,
                     noise_mm=cfg.noise_mm, com_fraction=list(cfg.com_fraction),
                     payload_com_mm=list(cfg.payload_com_mm), backlash=cfg.backlash_rad, seed=seed)
    q = sample_joints(robot, cfg.n_train, seed=seed + 1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, cfg.n_test, seed=seed + 2, margin=SCENARIO["margin"])
    y = twin.measure(q, seed=seed + 3)
    yh, nh = twin.measure(qh, seed=seed + 4, return_noise=True)
    noise = rmse(nh)
    log(f"twin: {cfg.n_train} training poses, {cfg.n_test} held-out poses, noise {noise:.3f} mm (3-D RMSE)")
    errs: dict = {"held_out": {}, "closed_loop": {}}

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the identifiability warning (9 fixed parameters) is expected here
        cal = GeometricCalibrator(robot, measurement="position", method="lm").fit(q, y)
    geo_time = time.perf_counter() - t0
    res = cal.residuals(q, y)
    true_h = twin.true_values(qh)
    ng_nominal = twin.base_frame_positions(qh) - twin.base_frame_positions(qh, payload_kg=0.0)
    rigid = make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                      measurement="position", compliance=0.0, payload_kg=0.0, noise_mm=cfg.noise_mm, seed=seed)
    compliance_defl = twin.base_frame_positions(qh) - rigid.base_frame_positions(qh)
    no_backlash = make_twin(robot, dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"],
                            measurement="position", compliance=cfg.compliance, payload_kg=cfg.payload_kg,
                            noise_mm=cfg.noise_mm, com_fraction=list(cfg.com_fraction),
                            payload_com_mm=list(cfg.payload_com_mm), backlash=0.0, seed=seed)
    backlash_part = twin.base_frame_positions(qh) - no_backlash.base_frame_positions(qh)

    log(f"geometric calibration (LM): {geo_time:.2f} s")

    def row(name, pred_meas, pred_true=None):
        e = yh - pred_meas
        errs["held_out"][name] = e
        st = landing_stats(e)
        out = {"rmse_mm": st["rmse"], "ratio_to_noise": st["rmse"] / noise,
               **{k: st[k] for k in ("rmse", "std", "max", "mean")}}
        if pred_true is not None:
            out["noise_free_rmse_mm"] = rmse(true_h - pred_true)
        return out

    held = {"nominal": row("nominal", cal.predict_nominal(qh)),
            "geometric": row("geometric", cal.predict(qh), cal.predict(qh))}

    # closed-loop targets: the nominal robot's tool positions for the held-out q, in the tracker frame
    targets = twin.nominal.replace(base=twin.true.base).position(qh)
    q_start = qh.copy()

    def landing(name, qc, s, conv=None):
        """Landing errors over the converged targets (all when ``conv`` is None) and over all targets."""
        meas, n_l = twin.measure(qc, seed=s, return_noise=True)
        e_true = twin.true_values(qc) - targets
        ok = np.ones(len(qc), bool) if conv is None else np.asarray(conv, bool)
        errs["closed_loop"][name] = e_true[ok]
        st = landing_stats(e_true[ok], allow_empty=True)
        meas_rmse = landing_stats((meas - targets)[ok], allow_empty=True)["rmse"]
        noise_rmse = landing_stats(n_l[ok], allow_empty=True)["rmse"]
        all_rmse = landing_stats(e_true)["rmse"]
        return {"true_std_mm": st["std"], "true_mean_mm": st["mean"],
                "n_targets": int(len(qc)), "n_converged": int(ok.sum()),
                "true_rmse_mm": st["rmse"], "true_ratio_to_noise": st["rmse"] / noise,
                "measured_rmse_mm": meas_rmse, "measured_ratio_to_noise": meas_rmse / noise_rmse,
                "measurement_noise_rmse_mm": noise_rmse, "true_max_mm": st["max"],
                "all_true_rmse_mm": all_rmse, "all_true_ratio_to_noise": all_rmse / noise,
                "unconverged_true_error_mm": np.linalg.norm(e_true[~ok], axis=1).tolist()}

    loop = {"open_loop_nominal": landing("open_loop_nominal", qh, seed + 5)}
    qg, ig = fixed_point_commands(cal.robot_, targets, q_start, lambda qq: np.zeros((len(qq), 3)), tol=_TOL)
    loop["geometric"] = landing("geometric", qg, seed + 6, ig["converged"])
    log(f"closed loop, geometric model: landing RMSE {loop['geometric']['true_rmse_mm']:.3f} mm, "
        f"{loop['geometric']['n_converged']}/{cfg.n_test} converged")
    learned = {}

    def learned_stage(name, kw, calib, resid, s):
        B = np.asarray(calib.robot_.base)[:3, :3]
        m = ResidualModel(base_rotation=B, seed=seed, **kw).fit(q, resid)
        pr = m.predict(qh)
        held[name] = {**row(name, calib.predict(qh) + pr, calib.predict(qh) + pr), "fit_time_s": m.fit_time_s_}
        log(f"{name}: fitted in {m.fit_time_s_:.1f} s, held-out RMSE {held[name]['rmse_mm']:.3f} mm")
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # reported as n_converged
            qc, ic = m.compensate(calib.robot_, targets, q0=q_start, tol=_TOL, return_info=True)
        loop[name] = {**landing(name, qc, s, ic["converged"]), "n_iter": ic["n_iter"],
                      "time_s": time.perf_counter() - t1}
        log(f"closed loop, {name}: landing RMSE {loop[name]['true_rmse_mm']:.3f} mm, "
            f"{loop[name]['n_converged']}/{cfg.n_test} converged")

    for i, (name, kw) in enumerate(cfg.models.items()):
        learned_stage(name, dict(kw), cal, res, seed + 7 + i)
        learned[name] = dict(kw)
    physics = {}
    if cfg.physics:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # fixed parameters (incl. compliance_j1 of the vertical axis) are expected
            calp = GeometricCalibrator(robot, measurement="position", method="lm", compliance=True,
                                       link_masses=segment_inertials(robot, twin.link_mass_kg),
                                       payload_kg=cfg.payload_kg, payload_com=list(cfg.payload_com_mm)).fit(q, y)
        phys_time = time.perf_counter() - t0
        log(f"geometric + compliance calibration (LM): {phys_time:.2f} s")
        held["geometric_compliance"] = row("geometric_compliance", calp.predict(qh), calp.predict(qh))
        qp, ip = fixed_point_commands(calp.robot_, targets, q_start, lambda qq: np.zeros((len(qq), 3)), tol=_TOL)
        loop["geometric_compliance"] = landing("geometric_compliance", qp, seed + 20, ip["converged"])
        log(f"closed loop, geometric + compliance: landing RMSE {loop['geometric_compliance']['true_rmse_mm']:.3f} "
            f"mm, {loop['geometric_compliance']['n_converged']}/{cfg.n_test} converged")
        resp = calp.residuals(q, y)
        for i, (name, kw) in enumerate(cfg.models.items()):
            learned_stage(f"geometric_compliance_{name}", dict(kw), calp, resp, seed + 21 + i)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            calb = GeometricCalibrator(robot, measurement="position", method="lm", compliance=True, backlash=True,
                                       link_masses=segment_inertials(robot, twin.link_mass_kg),
                                       payload_kg=cfg.payload_kg, payload_com=list(cfg.payload_com_mm)).fit(q, y)
        held["geometric_compliance_backlash"] = row("geometric_compliance_backlash", calb.predict(qh), calb.predict(qh))
        qb, ib = fixed_point_commands(calb.robot_, targets, q_start, lambda qq: np.zeros((len(qq), 3)), tol=_TOL)
        loop["geometric_compliance_backlash"] = landing("geometric_compliance_backlash", qb, seed + 40, ib["converged"])
        log(f"geometric + compliance + backlash: held-out RMSE {held['geometric_compliance_backlash']['rmse_mm']:.3f} "
            f"mm, landing RMSE {loop['geometric_compliance_backlash']['true_rmse_mm']:.3f} mm")
        physics = {"physics_time_s": phys_time, "physics_identified": len(calp.identified_),
                   "physics_fixed": list(calp.fixed_),
                   "compliance_identified_urad_per_nm": calp.physical_,
                   "compliance_true_urad_per_nm": (twin.compliance * 1e6).tolist(),
                   "backlash_identified_urad": {k: v for k, v in calb.physical_.items() if k.startswith("backlash_")},
                   "backlash_true_urad": (twin.backlash * 1e6).tolist(),
                   "backlash_part_rmse_mm": rmse(backlash_part)}
    return {
        "scenario": {**SCENARIO, "compliance_rad_per_nm": cfg.compliance, "payload_kg": cfg.payload_kg,
                     "noise_mm": cfg.noise_mm, "n_train": cfg.n_train, "n_test": cfg.n_test, "seed": seed,
                     "com_fraction": list(cfg.com_fraction), "payload_com_mm": list(cfg.payload_com_mm),
                     "backlash_rad": cfg.backlash_rad, "models": learned},
        "noise_rmse_mm": noise,
        "noise_rmse_expected_mm": float(cfg.noise_mm * np.sqrt(3)),
        "compliance_deflection_rmse_mm": rmse(compliance_defl),
        "payload_part_rmse_mm": rmse(ng_nominal),
        "geometric_identified": len(cal.identified_),
        "geometric_fixed": list(cal.fixed_),
        "geometric_time_s": geo_time,
        **physics,
        "held_out": held,
        "closed_loop": loop,
    }, errs


_STAGE_DESC = {
    "nominal": "nominal robot, tracker frame fitted (before calibration)",
    "geometric": "geometric calibration (LM: DH + base + tool)",
    "open_loop_nominal": "nominal commands, no correction",
    "geometric_compliance": "geometry + joint compliance (LM, masses at segment middles, payload at its centre)",
    "geometric_compliance_backlash": "geometry + joint compliance + backlash (LM, the same masses)",
}


def _stage_desc(name: str, models: dict) -> str:
    if name in _STAGE_DESC:
        return _STAGE_DESC[name]
    if name.startswith("geometric_compliance_") and name not in _STAGE_DESC:
        return "geometry + compliance, then " + _stage_desc(name[len("geometric_compliance_"):], models)[
            len("geometric + "):]
    kw = models.get(name, {})
    return (f"geometric + learned residual ({kw.get('model', 'gp')}, {kw.get('frame', 'joint1')} frame"
            f"{', one model per axis' if kw.get('per_output', True) else ''})")


def run(config: TwinExperimentConfig | None = None, out_dir="results/twin", *, reporter=None) -> dict:
    """Run the twin experiment; write ``results.json``, ``tables.md`` and PNG figures in ``out_dir``.

    Geometric calibration, then the learned residual models (default: one GP
    per axis in the joint-1 frame), scored on held-out poses and in the
    closed loop (corrected commands executed on the true twin), against the
    tracker noise.

    Parameters
    ----------
    config : TwinExperimentConfig, optional
        Default ``Config()``, the published full size; ``Config.quick(seed)`` for smoke runs.
    out_dir : str or Path
        Output folder (created).
    reporter : Reporter or callable, optional
        Receives one progress line per stage (:func:`robocal.experiments.base.as_reporter`).

    Returns
    -------
    dict
        The content of ``results.json``: :func:`run_twin_compensation`'s
        numbers plus ``stats`` (held-out and closed-loop :func:`robocal.report.landing_stats`
        per stage, mm; held-out ones with the reduction from ``nominal``), ``summary``,
        ``config``, ``quick``, the seed, the package version and ``time_s``.
    """
    t0 = time.perf_counter()
    rep = as_reporter(reporter)
    cfg = TwinExperimentConfig.resolve(config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with threadpool_limits(limits=1), torch_threads(1):
        res, errs = _run(cfg, rep.log)
    before = errs["held_out"]["nominal"]
    stats = {"held_out": {name: landing_stats(e, before=None if name == "nominal" else before)
                          for name, e in errs["held_out"].items()},
             "closed_loop": {name: landing_stats(e, allow_empty=True) for name, e in errs["closed_loop"].items()}}
    models = cfg.models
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
    if "geometric_compliance" in res["held_out"]:
        hp, lp = res["held_out"]["geometric_compliance"], res["closed_loop"]["geometric_compliance"]
        hyb = f"geometric_compliance_{best}"
        summary.update({
            "physics_held_out_rmse_mm": hp["rmse_mm"], "physics_held_out_ratio_to_noise": hp["ratio_to_noise"],
            "physics_landing_rmse_mm": lp["true_rmse_mm"], "physics_landing_ratio_to_noise": lp["true_ratio_to_noise"],
            "physics_n_converged": lp["n_converged"],
            "hybrid_held_out_rmse_mm": res["held_out"][hyb]["rmse_mm"],
            "hybrid_held_out_ratio_to_noise": res["held_out"][hyb]["ratio_to_noise"],
            "hybrid_landing_rmse_mm": res["closed_loop"][hyb]["true_rmse_mm"],
            "hybrid_landing_ratio_to_noise": res["closed_loop"][hyb]["true_ratio_to_noise"],
            "backlash_model_held_out_ratio_to_noise": res["held_out"]["geometric_compliance_backlash"]["ratio_to_noise"],
            "backlash_model_landing_rmse_mm": res["closed_loop"]["geometric_compliance_backlash"]["true_rmse_mm"],
        })
    results = {
        "experiment": "twin: IRB 120 digital twin, geometric + learned compensation and the closed loop",
        "robocal_version": __version__, "numerics": numerics(),
        "seed": int(cfg.seed),
        "quick": cfg == Config.quick(cfg.seed),
        "config": cfg.to_dict(),
        "method": {"closed_loop": f"q <- q + J(q)^+ (p* - robot.position(q) - e(q)) until |predicted landing - "
                                  f"target| < {_TOL:g} mm; commands executed on the true (noise-free) twin and "
                                  "measured with tracker noise",
                   "errors": "3-D position errors, mm: rmse = sqrt(mean |e|^2); std, max, mean of |e| "
                             "(robocal.report.landing_stats)"},
        **res,
        "stats": stats,
        "summary": summary,
    }
    files = _twin_outputs(out, results, errs, models)
    results["figures"] = files
    results["time_s"] = time.perf_counter() - t0
    write_json_atomic(out / "results.json", results)
    rep.log(f"wrote {out / 'results.json'}, tables.md and {len(files)} figures")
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
    if "backlash_part_rmse_mm" in R:
        floor.append({"quantity": f"backlash ({sc['backlash_rad']:g} rad per joint), RMS over held-out poses",
                      "mm": R["backlash_part_rmse_mm"]})
    comp_rows = []
    if "compliance_identified_urad_per_nm" in R:
        ident = R["compliance_identified_urad_per_nm"]
        for i, tv in enumerate(R["compliance_true_urad_per_nm"]):
            nm = f"compliance_j{i + 1}"
            comp_rows.append({"joint": i + 1, "twin (urad/(N m))": tv,
                              "identified": ident.get(nm) if nm not in R["physics_fixed"] else "fixed (no effect on the data)"})
    md = [
        "# twin: IRB 120 digital twin, geometric + learned compensation and the closed loop",
        "",
        f"Twin: DH errors +-{sc['dh_error_mm']:g} mm / +-{sc['dh_error_deg']:g} deg, joint compliance "
        f"{sc['compliance_rad_per_nm']:g} rad/(N m) under gravity with a {sc['payload_kg']:g} kg payload "
        f"(centre {list(sc['payload_com_mm'])} mm from the tool point), link point masses at fractions "
        f"{list(sc['com_fraction'])} of their segments, backlash {sc['backlash_rad']:g} rad per joint, tracker "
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
    if comp_rows:
        md += ["## Joint compliance: twin and identified (geometry + compliance stage)",
               "The model puts each link's mass at the middle of its segment; the twin does not, so the identified "
               "values absorb the difference in torque and are not expected to equal the twin's.", "",
               markdown_table(comp_rows), ""]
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
