"""Two-stage compensation and closed-loop correction on the IRB 120 digital twin (``robocal reproduce twin``).

What it shows: geometric calibration plus a learned residual model brings held-out prediction errors and closed-loop
landing errors of a compliant, loaded robot down to the measurement noise, and geometry alone does not; so does
geometry identified jointly with the joint compliances (a physical model that needs only the link masses), and the
learned stage then has little left to take.

Physics stage (``geometric_compliance``): :class:`robocal.calibrate.GeometricCalibrator` with ``compliance=True``:
one compliance per joint identified with the geometry by LM, gravity torques from the link masses with their centres
at the middles of the DH segments (:func:`robocal.calibrate.segment_inertials`, what a user who knows only the
masses gives) and the 3 kg payload at its known centre of mass. The twin does not share that structure: its point
masses sit at ``com_fraction`` of each segment (not the middle) and every joint has ``backlash_rad`` of backlash,
which the model lacks. The hybrid (``geometric_compliance_gp``) fits the same learned residual model on the physical
model's residuals.

Scenario (chosen before measuring, from the physics, not from the result): an ABB IRB 120 twin with DH errors drawn
in +-0.5 mm / +-0.2 deg, joint compliance ``1e-5`` rad / (N m) on every joint (a joint stiffness of 1e5 N m / rad)
under gravity of the default link masses (about 25 kg) plus the rated 3 kg payload at the flange. The compliance
moves the tool by 0.31 mm RMS (0.6 mm max) over the joint workspace, far above the laser-tracker noise of 0.02 mm
per coordinate (0.035 mm as a 3-D RMSE). Poses are Latin-hypercube samples of joint space (5 % margin at the
limits).

Stage 1: :class:`robocal.calibrate.GeometricCalibrator` (``method="lm"``, tracker frame: DH + base + tool). Stage 2:
a learned model of the residual position error (M, 3) as a function of the joint angles q,
:class:`robocal.calibrate.ResidualModel` (default: one GP per component in the frame of joint 1, built with the
calibrated base rotation; gravity is along the base z axis, so a gravity deflection seen from joint 1 does not
depend on ``q1``).

Closed loop: targets are tool positions in the tracker frame; a command ``q`` is iterated
``q <- q + J(q)^+ (p* - robot.position(q) - e(q))`` (``J`` the position Jacobian of the calibrated model, ``e`` the
learned error) until the predicted landing is within 1e-4 mm: :meth:`robocal.calibrate.ResidualModel.compensate`,
and for geometry alone :func:`robocal.calibrate.compensate.fixed_point_commands` with ``e = 0``; their backtracking
keeps targets near the elbow singularity (stretched arm) from wandering off. Targets whose predicted landing does
not converge (the model robot cannot reach them) are counted and reported apart; the landing RMSE is given over the
converged targets and over all. Commands are then executed on the TRUE twin (noise-free tool positions) and also
measured with tracker noise.

"Before" (the ``nominal`` row) is the nominal robot with only the tracker frame (base) fitted on the training data,
:meth:`robocal.calibrate.GeometricCalibrator.predict_nominal`, the same definition as ``robocal calibrate`` and the
other experiments.

Statistics are :func:`robocal.report.landing_stats` of the 3-D errors. :func:`run` writes ``results.json``,
``tables.md`` and PNG figures; :func:`run_twin_compensation` returns the core numbers as a dict and writes nothing.

Units: mm, radians, kg, N m.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from threadpoolctl import threadpool_limits

from ..calibrate import GeometricCalibrator, ResidualModel, segment_inertials
from ..calibrate.compensate import fixed_point_commands
from ..errors import ConvergenceWarning
from ..nn import torch_threads
from ..report import landing_stats, rmse, write_json_atomic
from ..report.experiment_summaries import twin_summary
from ..report.experiment_tables import twin_outputs
from ..simulate import make_twin, sample_joints
from ..validation import Interval
from .base import ExperimentConfig, numbers
from .common import header, quiet, start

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
        Name -> :class:`robocal.calibrate.ResidualModel` keyword arguments (keys among :data:`MODEL_KEYS`); default
        one GP per component in the joint-1 frame.
    compliance : float
        Joint compliance of the twin, rad / (N m).
    payload_kg : float
        Payload at the flange, kg.
    noise_mm : float
        Tracker noise standard deviation per coordinate, mm (> 0: results are ratios to it).
    com_fraction : tuple of float
        Where each link's point mass sits between its joint frame origins in the twin (0.5: the middle, where the
        physical model puts it).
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
        "com_fraction": [numbers("6 fractions in [0, 1], one per link", 6, 0.0, 1.0)],
        "payload_com_mm": [numbers("a finite (x, y, z) in mm", 3)],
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
        JSON-able: ``scenario``, ``noise_rmse_mm`` (held-out noise, 3-D RMSE), ``held_out`` (RMSE of measured minus
        model, mm, for nominal, geometric and each learned model, with ratios to the noise), ``closed_loop``
        (landing RMSE of true and of measured positions against the targets, mm, open loop / geometric / each
        learned model, with ratios; over the targets whose corrected command converged, ``n_converged`` of
        ``n_targets``, and ``all_true_rmse_mm`` over all), timings.
    """
    cfg = TwinExperimentConfig.resolve(config)
    with threadpool_limits(limits=1), torch_threads(1):  # small dense algebra: one thread is fastest on shared cores
        return _run(cfg, lambda msg: None)[0]


class _Scores:
    """The held-out and closed-loop scores of the stages, as they are fitted (name -> record; errors kept)."""

    def __init__(self, twin, q, qh, yh, seed, noise, log):
        self.twin, self.q, self.qh, self.yh, self.seed, self.noise, self.log = twin, q, qh, yh, seed, noise, log
        self.true_h = twin.true_values(qh)
        # closed-loop targets: the nominal robot's tool positions for the held-out q, in the tracker frame
        self.targets = twin.nominal.replace(base=twin.true.base).position(qh)
        self.q_start = qh.copy()
        self.held, self.loop, self.errs = {}, {}, {"held_out": {}, "closed_loop": {}}

    def row(self, name, pred_meas, pred_true=None) -> dict:
        """Held-out measured minus predicted positions of one stage."""
        e = self.yh - pred_meas
        self.errs["held_out"][name] = e
        st = landing_stats(e)
        self.held[name] = out = {"rmse_mm": st["rmse"], "ratio_to_noise": st["rmse"] / self.noise,
                                 **{k: st[k] for k in ("rmse", "std", "max", "mean")}}
        if pred_true is not None:
            out["noise_free_rmse_mm"] = rmse(self.true_h - pred_true)
        return out

    def landing(self, name, qc, s, conv=None) -> dict:
        """Landing errors of commands ``qc`` executed on the true twin, over the converged targets (all when ``conv``
        is None) and over all targets."""
        twin, targets, noise = self.twin, self.targets, self.noise
        meas, n_l = twin.measure(qc, seed=s, return_noise=True)
        e_true = twin.true_values(qc) - targets
        ok = np.ones(len(qc), bool) if conv is None else np.asarray(conv, bool)
        self.errs["closed_loop"][name] = e_true[ok]
        st = landing_stats(e_true[ok], allow_empty=True)
        meas_rmse = landing_stats((meas - targets)[ok], allow_empty=True)["rmse"]
        noise_rmse = landing_stats(n_l[ok], allow_empty=True)["rmse"]
        all_rmse = landing_stats(e_true)["rmse"]
        self.loop[name] = out = {
            "true_std_mm": st["std"], "true_mean_mm": st["mean"], "n_targets": int(len(qc)),
            "n_converged": int(ok.sum()),
            "true_rmse_mm": st["rmse"], "true_ratio_to_noise": st["rmse"] / noise, "measured_rmse_mm": meas_rmse,
            "measured_ratio_to_noise": meas_rmse / noise_rmse, "measurement_noise_rmse_mm": noise_rmse,
            "true_max_mm": st["max"], "all_true_rmse_mm": all_rmse, "all_true_ratio_to_noise": all_rmse / noise,
            "unconverged_true_error_mm": np.linalg.norm(e_true[~ok], axis=1).tolist()}
        return out

    def model(self, name, cal, s) -> None:
        """A calibrated model alone: held out, and the closed loop on its geometry (the learned error e = 0)."""
        self.row(name, cal.predict(self.qh), cal.predict(self.qh))
        qc, info = fixed_point_commands(cal.robot_, self.targets, self.q_start, lambda qq: np.zeros((len(qq), 3)),
                                        tol=_TOL)
        self.landing(name, qc, s, info["converged"])

    def learned(self, name, kw, cal, resid, s) -> None:
        """A learned residual model on a calibrated model's residuals: held out, and its closed loop."""
        B = np.asarray(cal.robot_.base)[:3, :3]
        m = ResidualModel(base_rotation=B, seed=self.seed, **kw).fit(self.q, resid)
        pr = m.predict(self.qh)
        h = self.row(name, cal.predict(self.qh) + pr, cal.predict(self.qh) + pr)
        h["fit_time_s"] = m.fit_time_s_
        self.log(f"{name}: fitted in {m.fit_time_s_:.1f} s, held-out RMSE {h['rmse_mm']:.3f} mm")
        t1 = time.perf_counter()
        with quiet(ConvergenceWarning):  # reported as n_converged
            qc, ic = m.compensate(cal.robot_, self.targets, q0=self.q_start, tol=_TOL, return_info=True)
        c = self.landing(name, qc, s, ic["converged"])
        c.update(n_iter=ic["n_iter"], time_s=time.perf_counter() - t1)
        self.log(f"closed loop, {name}: landing RMSE {c['true_rmse_mm']:.3f} mm, {c['n_converged']}/{len(qc)} "
                 "converged")


def _run(cfg: TwinExperimentConfig, log) -> tuple[dict, dict]:
    """The twin run; returns the JSON-able results and the error vectors per stage (``held_out``,
    ``closed_loop``: name -> (M, 3) mm, closed loop over the converged targets)."""
    from ..robots import get

    seed, robot = cfg.seed, get(SCENARIO["robot"])
    geo = dict(dh_error_mm=SCENARIO["dh_error_mm"], dh_error_deg=SCENARIO["dh_error_deg"], measurement="position",
               noise_mm=cfg.noise_mm, seed=seed)
    loaded = dict(compliance=cfg.compliance, payload_kg=cfg.payload_kg, com_fraction=list(cfg.com_fraction),
                  payload_com_mm=list(cfg.payload_com_mm))
    twin = make_twin(robot, **geo, **loaded, backlash=cfg.backlash_rad)
    q = sample_joints(robot, cfg.n_train, seed=seed + 1, margin=SCENARIO["margin"])
    qh = sample_joints(robot, cfg.n_test, seed=seed + 2, margin=SCENARIO["margin"])
    y = twin.measure(q, seed=seed + 3)
    yh, nh = twin.measure(qh, seed=seed + 4, return_noise=True)
    noise = rmse(nh)
    log(f"twin: {cfg.n_train} training poses, {cfg.n_test} held-out poses, noise {noise:.3f} mm (3-D RMSE)")
    # stage 1: geometric calibration (LM; the identifiability warning, 9 fixed parameters, is expected here)
    t0 = time.perf_counter()
    with quiet():
        cal = GeometricCalibrator(robot, measurement="position", method="lm", priors=False).fit(q, y)
    geo_time = time.perf_counter() - t0
    log(f"geometric calibration (LM): {geo_time:.2f} s")
    # what the non-geometric effects are: the payload's part, the compliance's (vs a rigid twin), the backlash's
    payload_part = twin.base_frame_positions(qh) - twin.base_frame_positions(qh, payload_kg=0.0)
    compliance_defl = twin.base_frame_positions(qh) - make_twin(robot, **geo, compliance=0.0,
                                                               payload_kg=0.0).base_frame_positions(qh)
    backlash_part = twin.base_frame_positions(qh) - make_twin(robot, **geo, **loaded,
                                                             backlash=0.0).base_frame_positions(qh)
    sc = _Scores(twin, q, qh, yh, seed, noise, log)
    sc.row("nominal", cal.predict_nominal(qh))
    sc.landing("open_loop_nominal", qh, seed + 5)
    sc.model("geometric", cal, seed + 6)
    log(f"closed loop, geometric model: landing RMSE {sc.loop['geometric']['true_rmse_mm']:.3f} mm, "
        f"{sc.loop['geometric']['n_converged']}/{cfg.n_test} converged")
    # stage 2: the learned residual models on the geometric residuals, held out and in the closed loop
    res = cal.residuals(q, y)
    for i, (name, kw) in enumerate(cfg.models.items()):
        sc.learned(name, dict(kw), cal, res, seed + 7 + i)
    physics = _physics_stages(robot, twin, cfg, q, y, sc, log) if cfg.physics else {}
    if physics:
        physics["backlash_part_rmse_mm"] = rmse(backlash_part)
    return {
        "scenario": {**SCENARIO, "compliance_rad_per_nm": cfg.compliance, "payload_kg": cfg.payload_kg,
                     "noise_mm": cfg.noise_mm, "n_train": cfg.n_train, "n_test": cfg.n_test, "seed": seed,
                     "com_fraction": list(cfg.com_fraction), "payload_com_mm": list(cfg.payload_com_mm),
                     "backlash_rad": cfg.backlash_rad, "models": {name: dict(kw) for name, kw in cfg.models.items()}},
        "noise_rmse_mm": noise, "noise_rmse_expected_mm": float(cfg.noise_mm * np.sqrt(3)),
        "compliance_deflection_rmse_mm": rmse(compliance_defl), "payload_part_rmse_mm": rmse(payload_part),
        "geometric_identified": len(cal.identified_), "geometric_fixed": list(cal.fixed_), "geometric_time_s": geo_time,
        **physics, "held_out": sc.held, "closed_loop": sc.loop,
    }, sc.errs


def _physics_stages(robot, twin, cfg, q, y, sc, log) -> dict:
    """Geometry with joint compliance (LM; link masses at the segment middles, the payload at its known centre),
    its hybrid with each learned model, and the same with a backlash term."""
    def fit(**extra):
        with quiet():  # fixed parameters (incl. compliance_j1 of the vertical axis) are expected
            return GeometricCalibrator(robot, measurement="position", method="lm", compliance=True, priors=False,
                                       **extra,
                                       link_masses=segment_inertials(robot, twin.link_mass_kg),
                                       payload_kg=cfg.payload_kg, payload_com=list(cfg.payload_com_mm)).fit(q, y)

    seed, t0 = cfg.seed, time.perf_counter()
    calp = fit()
    phys_time = time.perf_counter() - t0
    log(f"geometric + compliance calibration (LM): {phys_time:.2f} s")
    sc.model("geometric_compliance", calp, seed + 20)
    lp = sc.loop["geometric_compliance"]
    log(f"closed loop, geometric + compliance: landing RMSE {lp['true_rmse_mm']:.3f} mm, "
        f"{lp['n_converged']}/{cfg.n_test} converged")
    resp = calp.residuals(q, y)
    for i, (name, kw) in enumerate(cfg.models.items()):
        sc.learned(f"geometric_compliance_{name}", dict(kw), calp, resp, seed + 21 + i)
    calb = fit(backlash=True)
    sc.model("geometric_compliance_backlash", calb, seed + 40)
    log(f"geometric + compliance + backlash: held-out RMSE {sc.held['geometric_compliance_backlash']['rmse_mm']:.3f} "
        f"mm, landing RMSE {sc.loop['geometric_compliance_backlash']['true_rmse_mm']:.3f} mm")
    return {"physics_time_s": phys_time, "physics_identified": len(calp.identified_),
            "physics_fixed": list(calp.fixed_),
            "compliance_identified_urad_per_nm": calp.physical_,
            "compliance_true_urad_per_nm": (twin.compliance * 1e6).tolist(),
            "backlash_identified_urad": {k: v for k, v in calb.physical_.items() if k.startswith("backlash_")},
            "backlash_true_urad": (twin.backlash * 1e6).tolist()}


def run(config: TwinExperimentConfig | None = None, out_dir="results/twin", *, reporter=None) -> dict:
    """The twin experiment (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    Geometric calibration, then the learned residual models, scored on held-out poses and in the closed loop against
    the tracker noise: :func:`run_twin_compensation`'s numbers plus ``stats`` (held-out and closed-loop
    :func:`robocal.report.landing_stats` per stage, mm; held-out ones with the reduction from ``nominal``),
    ``summary``, ``figures`` and the experiment's header.
    """
    t0 = time.perf_counter()
    cfg, rep, out = start(TwinExperimentConfig, config, out_dir, reporter)
    with threadpool_limits(limits=1), torch_threads(1):
        res, errs = _run(cfg, rep.log)
    before = errs["held_out"]["nominal"]
    stats = {"held_out": {name: landing_stats(e, before=None if name == "nominal" else before)
                          for name, e in errs["held_out"].items()},
             "closed_loop": {name: landing_stats(e, allow_empty=True) for name, e in errs["closed_loop"].items()}}
    results = {
        **header(cfg, "twin: IRB 120 digital twin, geometric + learned compensation and the closed loop"),
        "method": {"closed_loop": f"q <- q + J(q)^+ (p* - robot.position(q) - e(q)) until |predicted landing - "
                                  f"target| < {_TOL:g} mm; commands executed on the true (noise-free) twin and "
                                  "measured with tracker noise",
                   "errors": "3-D position errors, mm: rmse = sqrt(mean |e|^2); std, max, mean of |e| "
                             "(robocal.report.landing_stats)"},
        **res, "stats": stats, "summary": twin_summary(res, cfg.models),
    }
    results["figures"] = files = twin_outputs(out, results, errs, cfg.models)
    results["time_s"] = time.perf_counter() - t0
    write_json_atomic(out / "results.json", results)
    rep.log(f"wrote {out / 'results.json'}, tables.md and {len(files)} figures")
    return results


