"""Seed 003 end to end: ASWO-initialised BP inverse kinematics of the G3Zi hydraulic drilling arm.

Pipeline (seed 003, sections 2, 4 and 5):

1. True robot: the catalog arm ``g3zi`` (7 joints: theta1, theta2, d3, theta4, theta5, theta6, d7) in a digital twin
   (:func:`robocal.simulate.make_twin`) with drawn DH errors and a gravity deflection: every revolute joint yields
   by ``compliance * gravity torque`` of point link masses and a drill payload, so the error grows with reach and is
   largest in z. The twin's structure is not the model's: each link's point mass sits at ``com_fraction`` of its
   segment (not the middle), the drill's centre of mass is ``payload_com_mm`` off the tool point, and every revolute
   joint has ``backlash_rad`` of lost motion (``INTERPRETATION["twin_structure"]``).
2. Data set (seed: 3095 samples, 85 % train / 15 % test): joint values drawn by Latin hypercube
   (:func:`robocal.simulate.sample_joints`) on one redundancy branch (see ``INTERPRETATION["branch"]``), measured
   actual positions in the robot base frame (total-station noise ``noise_mm``).
3. Forward error model: a :class:`robocal.calibrate.GeometricCalibrator` (``measurement="base_position"``,
   Levenberg-Marquardt) fitted on the training measurements; its inverse (:func:`robocal.calibrate.ik.branch_ik`,
   batched damped Newton on the sampled redundancy branch, of the calibrated model) is the model-based baseline; the
   same IK on the nominal model is "before". The same calibrator with joint compliance (``compliance=`` the revolute
   joints, the link masses at their segment middles by :func:`robocal.calibrate.segment_inertials`, the drill's mass
   and centre of mass as a user knows them from the drill's data sheet) identifies the compliances jointly with the
   DH errors; the same IK on its :class:`robocal.calibrate.PhysicsRobot` (whose positions include the deflection) is
   "calibrated-model IK with compliance".
4. Networks: BP (22-18 tanh hidden layers, seed 003) mapping the *measured actual* end position to the 7 joint
   values, with random (Xavier) initial weights (BP), or initial weights chosen by GA, PSO, SWO or ASWO at the same
   budget (:func:`robocal.nn.init_weights_with_optimizer`, fitness = training MSE; seed 003's Figure 9 and Table 2),
   then gradient training (:func:`robocal.nn.train`) from the same network seed. One more ASWO-BP is trained on the
   *theoretical* (nominal-FK) positions, the seed's Experiment 1. ``network_input`` chooses the inputs: the position
   (default), or the position and the attitude (``INTERPRETATION["network_input"]``).
5. Evaluation on held-out targets: each method's joint values are commanded to the TRUE twin and the landing point
   is compared with the target: mean |error| per axis, mean Euclidean error, reduction % per axis against the
   nominal IK ("before", the seed's Jacobi iteration method).

Error sizes. The seed's "before" (Jacobi iteration on the nominal model) has mean |error| (91.3, 87.38, 117.31) mm
per axis on an arm of 7.8-11.5 m. The twin's sizes were chosen to be of that order, not fitted to it: DH errors
uniform in +-``dh_error_mm`` (20 mm) and +-``dh_error_deg`` (0.8 deg), a joint compliance of ``compliance`` (6e-8
rad / (N m), a stiffness of 1.7e7 N m / rad) with link masses of a multi-tonne boom (``link_mass_kg``) and a 400 kg
rock drill, which together give tens of mm to about 200 mm per axis depending on the draw (seed 0: 67 / 115 / 160
mm; gravity alone 27 / 11 / 76 mm, z the largest). The figures actually reached are in ``results.json`` /
``tables.md``.

Units: mm and radians inside; degrees only in tables.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import ClassVar

import numpy as np

from ..calibrate import GeometricCalibrator, segment_inertials
from ..calibrate.ik import LearnedIK, branch_ik, branch_joints
from ..kinematics.ik import g3zi_branch  # noqa: F401 - re-exported (__all__): the experiment's branch
from ..errors import IdentifiabilityWarning
from ..nn import ACTIVATIONS, n_weights, torch_threads
from ..report import landing_stats, write_json_atomic
from ..report.experiment_summaries import g3zi_summary
from ..report.experiment_tables import g3zi_figures, g3zi_label, g3zi_tables
from ..validation import Interval, Options, check_seed
from .base import ExperimentConfig, numbers
from .common import header, quiet, start, texts

__all__ = ["G3ziConfig", "Config", "PAPER", "INTERPRETATION", "g3zi_branch", "run"]

#: the seed's figures and our readings of it (texts/g3zi_aswo_bp.json: text and numbers, not code)
_TEXTS = texts("g3zi_aswo_bp")

#: Seed 003's own figures (mm, %), shown beside ours.
PAPER = _TEXTS["PAPER"]

INTERPRETATION = _TEXTS["INTERPRETATION"]


@dataclass(frozen=True)
class G3ziConfig(ExperimentConfig):
    """Configuration of the seed 003 experiment (mm, kg, rad / (N m); degrees where named).

    Attributes
    ----------
    seed : int
        Master seed; every random stream derives from it.
    n_samples : int
        Data set size (seed: 3095).
    test_size : float
        Held-out share (seed: 0.15 -> 464 of 3095).
    val_fraction : float
        Share of the training set used for early stopping.
    dh_error_mm, dh_error_deg : float
        Half-widths of the uniform DH errors of the true arm.
    compliance : float
        Joint compliance of every revolute joint, rad / (N m).
    link_mass_kg : tuple of 7 floats
        Point mass of each link, kg.
    payload_kg : float
        Rock drill, kg.
    com_fraction : tuple of 7 floats
        Twin only: where each link's point mass sits on the segment from DH frame i-1 to frame i (0 = at frame i-1,
        1 = at frame i). The model puts every mass at the middle of its DH segment
        (:func:`robocal.calibrate.segment_inertials`), so any value but 0.5 is structure the model does not share.
        The default pattern was fixed before any measurement.
    payload_com_mm : tuple of 3 floats
        The drill's centre of mass relative to the tool point, in the flange (DH frame 7) frame, mm: default 120 mm
        off the feed axis (x) and 800 mm back along it (-z). Twin and compliance model both use it (a user knows it
        from the drill's data sheet).
    backlash_rad : float
        Twin only: full backlash of every revolute joint, rad (default 1e-4: pin clearance of about 0.1 mm over a ~1
        m cylinder lever; a hydraulic boom has no gear trains). Each joint settles to the side its gravity torque
        pushes it. The models have no backlash.
    noise_mm : float
        Measurement noise per coordinate (total station), mm.
    theta6_0_deg, k6 : float
        Feed holding rule theta6 = theta6_0 - k6 * theta2.
    hidden : tuple of int
        Hidden widths (seed: 22, 18).
    activation : str
        Hidden activation (seed: tansig = tanh).
    lr, adam_epochs, lbfgs_iter, patience : float, int, int, int
        Gradient training.
    init_methods : tuple of str
        Weight-search methods compared (robocal.optim names; "swo" and "aswo" are required): each gives a network
        ``<name>_bp``.
    init_pop, init_iter : int
        Population and iterations of every weight search (the same budget for all).
    init_bound : float
        Half-width of the weight search box.
    ik_max_iter : int
        Iterations of the damped least-squares IK baselines.
    theoretical_input : bool
        Also train ASWO-BP on theoretical positions (seed's Experiment 1).
    network_input : {"position", "pose", "pose_nominal"}
        Network inputs: the 3 position coordinates (usable for position-only targets), or position plus the 9
        attitude-matrix elements (the seed's 12 inputs) queried with the target's true attitude ("pose": full-pose
        targets) or its nominal-model IK attitude ("pose_nominal"); ``INTERPRETATION["network_input"]``.
    attitude_baseline_mm : float
        Training attitudes (pose inputs) are measured with angular noise of ``noise_mm / attitude_baseline_mm`` rad
        per axis (points this far apart on the tool sighted by the same instrument).
    """

    n_samples: int = 3095
    test_size: float = 0.15
    val_fraction: float = 0.1
    dh_error_mm: float = 20.0
    dh_error_deg: float = 0.8
    compliance: float = 6e-8
    link_mass_kg: tuple[float, ...] = (1500.0, 600.0, 1400.0, 300.0, 250.0, 250.0, 700.0)
    payload_kg: float = 400.0
    com_fraction: tuple[float, ...] = (0.5, 0.4, 0.6, 0.35, 0.5, 0.6, 0.4)
    payload_com_mm: tuple[float, ...] = (120.0, 0.0, -800.0)
    backlash_rad: float = 1e-4
    noise_mm: float = 1.0
    theta6_0_deg: float = 20.0
    k6: float = 0.3
    hidden: tuple[int, ...] = (22, 18)
    activation: str = "tanh"
    lr: float = 1e-3
    adam_epochs: int = 300
    lbfgs_iter: int = 1500
    patience: int = 200
    init_methods: tuple[str, ...] = ("ga", "pso", "swo", "aswo")
    init_pop: int = 50
    init_iter: int = 400
    init_bound: float = 1.0
    ik_max_iter: int = 100
    theoretical_input: bool = True
    network_input: str = "position"
    attitude_baseline_mm: float = 1000.0

    _param_constraints: ClassVar[dict] = {
        "n_samples": [Interval(int, 100, None)],
        "test_size": [Interval(float, 0.0, 0.5, closed="neither")],
        "val_fraction": [Interval(float, 0.0, 0.5, closed="left")],
        **{k: [Interval(float, 0.0, None)] for k in ("dh_error_mm", "dh_error_deg", "compliance", "payload_kg",
                                                     "noise_mm", "init_bound", "backlash_rad")},
        "link_mass_kg": [numbers("a tuple of 7 finite masses >= 0 (kg), one per joint", 7, 0.0)],
        "com_fraction": [numbers("a tuple of 7 fractions in [0, 1], one per link (0.5 = the segment's middle)", 7,
                                 0.0, 1.0)],
        "payload_com_mm": [numbers("a tuple of 3 finite coordinates (x, y, z) in mm, flange frame", 3)],
        "hidden": [numbers("a non-empty tuple of positive integer widths, e.g. hidden=(22, 18) (the seed's layers)",
                           low=1, kind=int)],
        "activation": [Options(ACTIVATIONS)],
        "lr": [Interval(float, 0.0, None, closed="neither")],
        **{k: [Interval(int, 1, None)] for k in ("adam_epochs", "patience", "init_iter", "ik_max_iter")},
        "lbfgs_iter": [Interval(int, 0, None)],
        "init_pop": [Interval(int, 5, None)],  # SWO keeps 4 survivors
        "network_input": [Options(("position", "pose", "pose_nominal"))],
        "attitude_baseline_mm": [Interval(float, 0.0, None, closed="neither")],
    }

    def check(self) -> None:
        """Cross-field rules: enough held-out targets; weight-search names known, distinct, with SWO and ASWO."""
        from ..optim import population_names

        if self.n_samples * self.test_size < 10:
            self._fail(f"n_samples * test_size must give >= 10 held-out targets; got n_samples={self.n_samples}, "
                       f"test_size={self.test_size}. Raise n_samples or test_size.")
        valid = population_names()  # least-squares methods need residuals, not a weight search
        bad = [m for m in self.init_methods if m not in valid]
        if bad or len(set(self.init_methods)) != len(self.init_methods):
            self._fail(f"init_methods: unknown or repeated name(s) {bad or list(self.init_methods)}; each must be "
                       f"one of the population methods {valid}, each at most once.")
        if not {"swo", "aswo"} <= set(self.init_methods):
            self._fail(f"init_methods must include 'swo' and 'aswo' (the seed's comparison); got "
                       f"{self.init_methods}.")

    @classmethod
    def quick(cls, seed: int = 0) -> "G3ziConfig":
        """Reduced sizes for tests (a few seconds on one core)."""
        return cls(seed=seed, n_samples=700, adam_epochs=60, lbfgs_iter=250, patience=50, init_pop=16,
                   init_iter=25, init_methods=("swo", "aswo"), ik_max_iter=60, theoretical_input=False)


#: the module-level name every experiment exposes (robocal.experiments.base)
Config = G3ziConfig


# ----------------------------------------------------------------------------- the experiment
@torch_threads(1)
def run(config: G3ziConfig | None = None, out_dir="results/g3zi", *, reporter=None) -> dict:
    """Seed 003 end to end (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    Torch runs on one thread inside (restored afterwards), so the numbers do not depend on the machine's core count;
    ``summary`` is a flat dict of floats.
    """
    t_start = time.perf_counter()
    cfg, rep, out = start(G3ziConfig, config, out_dir, reporter)
    s_twin, s_data, s_split, s_noise, s_net = (int(v) for v in check_seed(cfg.seed).integers(0, 2**31 - 1, 5))
    # 1. the true arm: drawn DH errors, gravity deflection, a structure the models do not share
    twin, rigid = _twins(cfg, s_twin)
    nominal = twin.nominal
    # 2. the data set on one redundancy branch, measured in the base frame; train / validation / held-out targets
    branch = g3zi_branch(nominal, theta6_0_deg=cfg.theta6_0_deg, k6=cfg.k6)
    d = _dataset(twin, rigid, branch, cfg, s_data, s_split, s_noise)
    rep.log(f"data: {cfg.n_samples} samples ({len(d.tr)} train, {len(d.va)} validation, {len(d.te)} test); forward "
            f"error mean |.| = {np.abs(d.fk_err).mean(0).round(1).tolist()} mm, gravity part "
            f"{np.abs(d.grav).mean(0).round(1).tolist()} mm")
    methods, errs, timings = {}, {}, {}

    def inverse(name, timing, model, cal=None, t0=None):  # branch IK of a model, commanded to the true arm
        t0 = time.perf_counter() if t0 is None else t0
        q_ik, ok = branch_ik(model, d.targets, branch, d.u_start, max_iter=cfg.ik_max_iter)
        errs[name] = twin.base_frame_positions(q_ik) - d.targets  # landed minus target, mm
        methods[name] = {**landing_stats(errs[name], before=errs.get("before", errs[name])),
                         **({"ik_converged": int(ok.sum())} if cal is None else _model_record(cal, q_ik, ok, d))}
        timings[timing] = time.perf_counter() - t0
        rep.log(f"{g3zi_label(name)}: mean |e| = {np.abs(errs[name]).mean(0).round(2).tolist()} mm" + ("" if cal is None
                else f" (forward model held-out RMSE {methods[name]['forward_model_test_rmse_mm']:.2f} mm)"))
        return q_ik

    # the seed's "before": IK (its Jacobi iteration) on the nominal model
    q_nom = inverse("before", "nominal_ik_s", nominal)
    # 3. forward error models by LM on the training measurements, inverted by the same IK: DH errors alone, then
    # DH errors and the revolute joints' compliance (link masses at the segment middles, the drill as known)
    t0 = time.perf_counter()
    cal = _calibrate(nominal, d)
    inverse("calibrated_ik", "calibration_ik_s", cal.robot_, cal, t0)
    t0 = time.perf_counter()
    compliant = [j + 1 for j in np.flatnonzero(nominal.revolute)]  # 1-based: the revolute joints
    cal_c = _calibrate(nominal, d, compliance=compliant, link_masses=segment_inertials(nominal, cfg.link_mass_kg),
                       payload_kg=cfg.payload_kg, payload_com=np.asarray(cfg.payload_com_mm, float))
    # its PhysicsRobot carries the payload: its position includes the deflection
    inverse("calibrated_compliance_ik", "calibration_compliance_ik_s", cal_c.robot_, cal_c, t0)
    methods["calibrated_compliance_ik"].update(
        compliance_urad_per_nm=dict(cal_c.physical_),
        twin_compliance_urad_per_nm={f"compliance_j{j}": float(twin.compliance[j - 1] * 1e6) for j in compliant},
        fixed=list(cal_c.fixed_))
    # 4. BP inverse kinematics: random initial weights, or chosen by a weight search at the same budget
    query = {"position": None, "pose": d.att_true[d.te],  # the held-out targets' attitude (INTERPRETATION)
             "pose_nominal": nominal.fk(q_nom)[:, :3, :3].reshape(-1, 9)}[cfg.network_input]
    nets, inits = {}, {}
    variants = [("bp", None, "actual")] + [(f"{m}_bp", m, "actual") for m in cfg.init_methods]
    for name, init, inp in variants + ([("aswo_bp_theoretical", "aswo", "theoretical")]
                                       if cfg.theoretical_input else []):
        t0 = time.perf_counter()
        methods[name], errs[name], nets[name], info = _network(init, inp, twin, d, cfg, s_net, query, errs["before"])
        if info is not None:
            inits[name] = info["history_best"]
        timings[f"{name}_s"] = time.perf_counter() - t0
        rep.log(f"{name}: mean |e| = {np.abs(errs[name]).mean(0).round(2).tolist()} mm, "
                f"{methods[name]['train_time_s']:.1f}s")

    results = {
        **header(cfg, "g3zi_aswo_bp", seed_paper="003"), "interpretation": INTERPRETATION, "paper": PAPER,
        "network_input_note": _INPUT_NOTE[cfg.network_input], "twin": twin.truth(),
        "summary": g3zi_summary(methods, cfg.init_methods, d.fk_err, d.grav, time.perf_counter() - t_start),
        "methods": methods,
        "data": {"n_samples": cfg.n_samples, "n_train": int(len(d.tr)), "n_val": int(len(d.va)),
                 "n_test": int(len(d.te)),
                 "forward_error_mean_abs_mm": dict(zip("xyz", np.abs(d.fk_err).mean(0).tolist())),
                 "gravity_deflection_mean_abs_mm": dict(zip("xyz", np.abs(d.grav).mean(0).tolist())),
                 "target_box_mm": [d.targets.min(0).tolist(), d.targets.max(0).tolist()]},
        "init_history_best": inits,
        "training_loss": {k: {"train": v.history["train_loss"], "val": v.history["val_loss"]} for k, v in nets.items()},
        "timings_s": timings,
    }
    results["summary"]["time_s"] = time.perf_counter() - t_start
    write_json_atomic(out / "results.json", results)  # first: a table or figure failure cannot lose the results
    g3zi_tables(out, results)
    g3zi_figures(out, results, errs)
    rep.log(f"done in {results['summary']['time_s']:.1f}s -> {out / 'results.json'}")
    return results


# ----------------------------------------------------------------------------- the stages
def _twins(cfg: G3ziConfig, seed: int):
    """The true arm (drawn DH errors, compliance of the revolute joints, the twin's own link mass centres, drill
    centre of mass and backlash) and the same arm without compliance (twin - rigid = the gravity deflection)."""
    from ..robots import get
    from ..simulate import make_twin

    robot = get("g3zi")
    structure = dict(link_mass_kg=np.asarray(cfg.link_mass_kg, float), payload_kg=cfg.payload_kg,
                     com_fraction=np.asarray(cfg.com_fraction, float),
                     payload_com_mm=np.asarray(cfg.payload_com_mm, float),
                     backlash=np.where(robot.revolute, cfg.backlash_rad, 0.0))
    kw = dict(dh_error_mm=cfg.dh_error_mm, dh_error_deg=cfg.dh_error_deg, measurement="base_position", seed=seed,
              **structure)
    return (make_twin(robot, compliance=np.where(robot.revolute, cfg.compliance, 0.0), noise_mm=cfg.noise_mm, **kw),
            make_twin(robot, compliance=0.0, noise_mm=0.0, **kw))


def _dataset(twin, rigid, branch, cfg: G3ziConfig, s_data: int, s_split: int, s_noise: int) -> SimpleNamespace:
    """Joint values on the branch (Latin hypercube), measured / true / nominal positions, attitudes (9 elements:
    nominal FK, true deflected, measured), the split and the held-out targets (their true positions)."""
    nominal = twin.nominal
    q = branch_joints(branch, cfg.n_samples, seed=s_data)
    R_true = twin.true.replace(base=np.eye(4)).fk(q + twin.joint_deviation(q))[:, :3, :3]
    d = SimpleNamespace(q=q, p_meas=twin.measure(q, seed=s_noise), p_true=twin.true_values(q),
                        p_theo=nominal.position(q),
                        att_theo=nominal.fk(q)[:, :3, :3].reshape(-1, 9), att_true=R_true.reshape(-1, 9),
                        att_meas=_measured_attitude(R_true, cfg.noise_mm / cfg.attitude_baseline_mm,
                                                    np.random.default_rng([s_noise, 1])).reshape(-1, 9))
    perm = np.random.default_rng(s_split).permutation(cfg.n_samples)
    n_test = int(round(cfg.test_size * cfg.n_samples))
    d.te, trall = np.sort(perm[:n_test]), perm[n_test:]
    n_val = int(round(cfg.val_fraction * len(trall)))
    d.va, d.tr, d.trall = np.sort(trall[:n_val]), np.sort(trall[n_val:]), np.sort(trall)
    d.fk_err = d.p_true - d.p_theo
    d.grav = twin.base_frame_positions(q) - rigid.base_frame_positions(q)
    d.targets, d.u_start = d.p_true[d.te], q[d.trall, :3].mean(axis=0)
    return d


def _calibrate(nominal, d, **physics):
    """GeometricCalibrator (LM, DH errors, base-frame positions) fitted on the training measurements."""
    with quiet(IdentifiabilityWarning):  # compliance_j1 (vertical axis) is fixed, named in the results
        return GeometricCalibrator(nominal, measurement="base_position", method="lm", identify="dh", max_iter=100,
                                   priors=False, **physics).fit(d.q[d.trall], d.p_meas[d.trall])


def _network(init, inp, twin, d, cfg: G3ziConfig, seed: int, query, before) -> tuple:
    """One BP inverse-kinematics network (LearnedIK) trained on measured (or theoretical) positions, commanded
    to the true arm at the held-out targets: its record, landing errors (M, 3), network and weight-search info."""
    X = d.p_meas if inp == "actual" else d.p_theo
    if cfg.network_input != "position":  # measured attitude (noisy) / nominal-FK attitude for training
        X = np.hstack([X, d.att_meas if inp == "actual" else d.att_theo])
    t0 = time.perf_counter()
    # the same network seed for bp / swo_bp / aswo_bp: only the initial weights differ
    ik = LearnedIK(hidden=tuple(cfg.hidden), activation=cfg.activation, init=init, init_pop=cfg.init_pop,
                   init_iter=cfg.init_iter, init_bound=cfg.init_bound, epochs=cfg.adam_epochs, lr=cfg.lr,
                   batch_size=None, patience=cfg.patience, lbfgs_iter=cfg.lbfgs_iter, dtype="float64",
                   seed=seed).fit(X[d.tr], d.q[d.tr], X_val=X[d.va], q_val=d.q[d.va])
    net, info, lim = ik.net_, ik.init_info_, np.asarray(twin.nominal.limits, float)
    q_hat = ik.predict(d.targets if query is None else np.hstack([d.targets, query]))
    outside = ~np.all((q_hat >= lim[:, 0]) & (q_hat <= lim[:, 1]), axis=1)
    q_cmd = np.clip(q_hat, lim[:, 0], lim[:, 1])
    e = twin.base_frame_positions(q_cmd) - d.targets
    dq, q_te = q_cmd - d.q[d.te], d.q[d.te]
    rec = {**landing_stats(e, before=before), "n_outside_limits": int(outside.sum()),
           "test_mse_standardised": float(np.mean(((q_hat - q_te) / net.y_scaler.scale) ** 2)),
           "joint_error_range": {"theta1_deg": np.rad2deg([dq[:, 0].min(), dq[:, 0].max()]).tolist(),
                                 "theta2_deg": np.rad2deg([dq[:, 1].min(), dq[:, 1].max()]).tolist(),
                                 "d3_mm": [float(dq[:, 2].min()), float(dq[:, 2].max())]},
           "adam_best_val_mse": float(min(net.history["val_loss"])) if net.history["val_loss"] else float("nan"),
           "init": init, "input": inp, "epochs": net.history["n_epochs"], "n_weights": n_weights(net.model),
           "n_inputs": int(X.shape[1]), "stop_reason": net.history["stop_reason"],
           "train_time_s": time.perf_counter() - t0}
    if info is not None:
        rec.update(init_mse_before=info["mse_before"], init_mse_after=info["mse_after"], init_evals=info["n_evals"])
    return rec, e, net, info


_INPUT_NOTE = _TEXTS["INPUT_NOTE"]


def _model_record(cal, q_ik, ok, d) -> dict:
    """IK and forward-model figures of a fitted calibrator (mm).

    ``ik_model_residual_max_mm``: the largest |model position of the IK solution - target| over the targets the IK
    reached (the IK inverted the model it was given, deflection included); ``forward_model_test_rmse_mm``: Euclidean
    RMSE of the held-out measurements (noise included) minus the model's prediction; ``..._true_mm`` the same
    against the noise-free positions.
    """
    res = np.linalg.norm(cal.robot_.position(q_ik) - d.targets, axis=1)
    pred = cal.predict(d.q[d.te])
    return {"ik_converged": int(ok.sum()),
            "ik_model_residual_max_mm": float(res[ok].max()) if ok.any() else float("nan"),
            "forward_model_test_rmse_mm": float(np.sqrt(np.mean(np.sum((d.p_meas[d.te] - pred) ** 2, 1)))),
            "forward_model_test_rmse_true_mm": float(np.sqrt(np.mean(np.sum((d.p_true[d.te] - pred) ** 2, 1)))),
            "forward_model_train_rmse_mm": float(cal.train_rmse_), "n_identified": len(cal.identified_)}


def _measured_attitude(R: np.ndarray, sigma_rad: float, rng: np.random.Generator) -> np.ndarray:
    """Attitudes as an instrument measures them: ``R @ exp([w]x)``, ``w ~ N(0, sigma_rad^2 I3)``; (M, 3, 3)."""
    from scipy.spatial.transform import Rotation

    w = rng.normal(0.0, float(sigma_rad), size=(R.shape[0], 3))
    return np.einsum("mij,mjk->mik", R, Rotation.from_rotvec(w).as_matrix())


