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
from pathlib import Path
from types import SimpleNamespace
from typing import ClassVar

import numpy as np

from ..calibrate import GeometricCalibrator, segment_inertials
from ..calibrate.ik import LearnedIK, branch_ik, branch_joints
from ..kinematics.ik import g3zi_branch  # noqa: F401 - re-exported (__all__): the experiment's branch
from ..errors import IdentifiabilityWarning
from ..nn import ACTIVATIONS, n_weights, torch_threads
from ..report import landing_stats, markdown_table, write_json_atomic, write_text_atomic
from ..report.plots import plot_lines
from ..validation import Interval, Options, check_seed
from .base import ExperimentConfig, numbers
from .common import header, quiet, start

__all__ = ["G3ziConfig", "Config", "PAPER", "INTERPRETATION", "g3zi_branch", "run"]

#: Seed 003's own figures (mm, %), shown beside ours.
PAPER = {
    "before_mean_abs_mm": {"x": 91.3, "y": 87.38, "z": 117.31},
    "aswo_bp_mean_abs_mm": {"x": 18.16, "y": 24.67, "z": 27.21},
    "reduction_pct": {"x": 80.11, "y": 71.78, "z": 76.81},
    "aswo_bp_mean_euclidean_mm": 32.21,
    "theoretical_input_mean_abs_mm": {"x": 104.48, "y": 94.07, "z": 128.47},
    "before_max_abs_mm": {"x": 181.26, "y": 284.74, "z": 305.81},
    "aswo_bp_max_abs_mm": {"x": 42.59, "y": 63.71, "z": 67.08},
    "table2_simulation": {
        "ga_bp": {"mse": 1.562, "dx_range_mm": [-86, 110], "dy_range_mm": [-139, 113], "dz_range_mm": [-155, 124]},
        "pso_bp": {"mse": 0.686, "dx_range_mm": [-94, 86], "dy_range_mm": [-89, 100], "dz_range_mm": [-107, 92]},
        "swo_bp": {"mse": 0.394, "dx_range_mm": [-61, 49], "dy_range_mm": [-47, 65], "dz_range_mm": [-66, 73]},
        "aswo_bp": {"mse": 0.173, "dx_range_mm": [-33, 37], "dy_range_mm": [-42, 40], "dz_range_mm": [-60, 54]},
    },
    "best_fitness": {"ga": 1.946, "pso": 0.826, "swo": 0.641, "aswo": 0.343},
    "network": "12-22-18-7 tansig (833 weights), 1500 iterations, lr 0.001; N = 100, T = 50000, N_min = 80, "
               "TR = 0.4, CR = 0.3, th_l = 0.01, th_u = 0.2, m = 50",
    "data": "3095 samples, 85 % train, 464 test; experiment: 55 field targets",
}

INTERPRETATION = {
    "branch": "with 7 joints for a 3-D position the inverse is redundant; the network learns the branch the "
              "data were sampled on. The data are sampled on one 3-parameter branch: (theta1, theta2, d3) by Latin "
              "hypercube within their limits, the feed joints held by a linear holding rule theta4 = 0, "
              "theta5 = -theta1, theta6 = theta6_0 - k6 theta2, and the two telescopes extended in proportion "
              "(d7 = d3 * 1600 / 2200). Sampling all 7 joints independently makes the map position -> joints "
              "one-to-many and a BP network then averages branches (in a probe with all 7 joints drawn "
              "independently, theta4..theta6 in +-15 deg sub-ranges, the same 22-18 network landed 320 mm from "
              "its targets on average on the error-free nominal arm).",
    "network_input": "default (network_input='position'): the measured actual end position (x, y, z), 3 inputs, "
                     "3-22-18-7 = 635 weights; the usable method for position-only targets. The seed also feeds "
                     "the 9 elements of the attitude matrix (12 inputs, 833 weights). network_input='pose' = "
                     "full-pose targets: the user specifies a reachable target attitude (as when the drill "
                     "direction is prescribed); for position-only targets this is an oracle upper bound, not a "
                     "usable method. Training attitudes are measured: the true deflected attitude rotated by a "
                     "random small rotation, per-axis std noise_mm / attitude_baseline_mm rad (an instrument "
                     "sighting points attitude_baseline_mm apart on the tool with the position's noise); at the "
                     "held-out targets the network gets the target configuration's true attitude. "
                     "network_input='pose_nominal': the same training, but queried with the attitude a user can "
                     "compute for a position-only target: nominal-model branch IK of the target, then nominal FK. "
                     "The theoretical-input network is trained on nominal-FK positions and attitudes.",
    "joint_units": "the seed expresses the two telescopic joints in decimetres so every joint weighs alike in "
                   "the MSE; here every output is standardised with training statistics, which does the same.",
    "training": "seed: 1500 iterations at learning rate 0.001 (MATLAB BP). Here: Adam (lr 0.001) for "
                "adam_epochs full-batch epochs, then up to lbfgs_iter L-BFGS iterations (the second-order "
                "stand-in for MATLAB's trainer), early stopping on a validation split of the training set.",
    "optimizer_budget": "seed: N = 100, T = 50000 iterations on 833 weights; here init_pop x init_iter "
                        "(config), N_min scaled to 80 % of the population as in the seed (80 of 100).",
    "before": "the seed's Jacobi iteration method: branch_ik (batched damped least-squares Newton on the "
              "branch coordinates) on the nominal model, started at the training set's mean configuration, "
              "commanded to the true arm; a target counts as reached when within 10 x tol_mm = 0.01 mm",
    "calibrated_ik": "the same IK on the geometrically calibrated model (DH errors identified by LM from the "
                     "training measurements); it removes geometric error but not the configuration-dependent "
                     "gravity deflection beyond what DH parameters can absorb",
    "calibrated_compliance_ik": "the same IK on a model calibrated with joint compliance: GeometricCalibrator("
                                "compliance=<the revolute joints 1, 2, 4, 5, 6>, link_masses=segment_inertials("
                                "nominal, link_mass_kg), payload_kg, payload_com=payload_com_mm) identifies the DH "
                                "errors and one compliance per revolute joint (urad / (N m)) together by LM from the "
                                "same training measurements; the IK inverts the deflected model (its position "
                                "includes the deflection; the Newton step uses the calibrated geometry's joint "
                                "Jacobian at the commanded joints, the acceptance test the deflected position). The "
                                "model knows the link masses but puts each at its segment's middle, and knows the "
                                "drill's mass and centre of mass; it has no backlash.",
    "twin_structure": "the twin does not share the model's structure: link point masses at com_fraction of each "
                      "segment from joint frame i-1 to frame i (default 0.5, 0.4, 0.6, 0.35, 0.5, 0.6, 0.4, fixed "
                      "before measuring; the model assumes 0.5 and, for the telescopes, the middle of the retracted "
                      "segment), the drill's centre of mass payload_com_mm off the tool point in the flange frame "
                      "(default 120 mm beside the feed axis and 800 mm back along it; the model is told the same), "
                      "and backlash_rad of full backlash on every revolute joint (default 1e-4 rad: a hydraulic "
                      "boom has no gear trains; its lost motion is the clearance of the pivot pins and cylinder "
                      "eyes, about 0.1 mm over the ~1 m lever between a pivot and its cylinder pin). The joint "
                      "settles to the side its gravity torque pushes it, so backlash is a constant offset (absorbed "
                      "by the DH offsets) except where the torque changes sign over the workspace (joint 6 and, "
                      "rarely, joint 5 on the sampled branch).",
    "evaluation": "targets are the true positions of the held-out configurations (reachable by construction); "
                  "the landing point is the noise-free true position of the commanded joints",
}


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
        rep.log(f"{_label(name)}: mean |e| = {np.abs(errs[name]).mean(0).round(2).tolist()} mm" + ("" if cal is None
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
        "summary": _summary(methods, cfg, d, time.perf_counter() - t_start), "methods": methods,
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
    _write_tables(out, results)
    _write_figures(out, results, errs)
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


def _summary(methods: dict, cfg: G3ziConfig, d, time_s: float) -> dict[str, float]:
    """Every method's landing_stats (Euclidean rmse/std/max/mean, per-axis mean_abs/max_abs/min/max, reduction_pct
    against the nominal IK), flattened."""
    s = {f"{k}_mean_error_mm": methods[k]["mean"] for k in ("before", "calibrated_ik", "calibrated_compliance_ik",
                                                             "bp", "swo_bp", "aswo_bp", "aswo_bp_theoretical")
         if k in methods}
    for ax in "xyz":
        s[f"before_mean_abs_{ax}_mm"] = methods["before"]["axis"][ax]["mean_abs"]
        s[f"aswo_bp_mean_abs_{ax}_mm"] = methods["aswo_bp"]["axis"][ax]["mean_abs"]
        for name in ("aswo_bp", "swo_bp", "bp", "calibrated_ik", "calibrated_compliance_ik"):
            s[f"{name}_reduction_{ax}_pct"] = methods[name]["reduction_pct"][ax]
    bp_names = ["bp"] + [f"{m}_bp" for m in cfg.init_methods]
    for name in bp_names[1:]:
        s[f"{name}_init_mse"] = methods[name]["init_mse_after"]
        s.setdefault(f"{name}_mean_error_mm", methods[name]["mean"])
    for name in bp_names:  # validation MSE after the Adam phase alone (before L-BFGS)
        s[f"{name}_adam_val_mse"] = methods[name]["adam_best_val_mse"]
    s["forward_error_mean_mm"] = float(np.linalg.norm(d.fk_err, axis=1).mean())
    s["gravity_deflection_mean_mm"] = float(np.linalg.norm(d.grav, axis=1).mean())
    s["time_s"] = time_s
    return s


_INPUT_NOTE = {
    "position": "network input: measured position (3 inputs); targets are positions only.",
    "pose": "network input: position + attitude (12 inputs). FULL-POSE TARGETS: the user specifies a reachable "
            "target attitude (as when the drill direction is prescribed); for position-only targets this is an "
            "oracle upper bound, not a usable method.",
    "pose_nominal": "network input: position + attitude (12 inputs), queried with the attitude a user can compute "
                    "for a position-only target (nominal-model branch IK of the target, then nominal FK).",
}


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


def _label(k: str) -> str:
    """Table label of a method key; unknown ``<name>_bp`` keys get ``NAME-BP``."""
    if k in _LABELS:
        return _LABELS[k]
    return f"{k[:-3].upper()}-BP" if k.endswith("_bp") else k


_LABELS = {"before": "nominal IK (before; seed: Jacobi iteration)", "calibrated_ik": "calibrated-model IK",
           "calibrated_compliance_ik": "calibrated-model IK with compliance",
           "bp": "BP (random init)", "swo_bp": "SWO-BP", "aswo_bp": "ASWO-BP", "ga_bp": "GA-BP", "pso_bp": "PSO-BP",
           "aswo_bp_theoretical": "ASWO-BP, theoretical positions as input"}


def _write_tables(out: Path, R: dict) -> None:
    P, M = R["paper"], R["methods"]
    xyz = lambda fmt, d: {fmt.format(ax): d[ax] for ax in "xyz"}  # noqa: E731
    rows = [{"method": _label(k), **xyz("mean abs e{}", {ax: v["mean_abs"] for ax, v in m["axis"].items()}),
             "mean eucl.": m["mean"], "max eucl.": m["max"], **xyz("red. {} %", m["reduction_pct"])}
            for k, m in M.items()]
    rows += [{"method": "paper: Jacobi iteration (before)", **xyz("mean abs e{}", P["before_mean_abs_mm"])},
             {"method": "paper: ASWO-BP", **xyz("mean abs e{}", P["aswo_bp_mean_abs_mm"]),
              "mean eucl.": P["aswo_bp_mean_euclidean_mm"], **xyz("red. {} %", P["reduction_pct"])},
             {"method": "paper: ASWO-BP, theoretical input", **xyz("mean abs e{}", P["theoretical_input_mean_abs_mm"])}]
    t2 = []
    for k in [k for k in M if k.endswith("bp")]:
        m = M[k]
        j, r = m["joint_error_range"], {ax: [v["min"], v["max"]] for ax, v in m["axis"].items()}
        f = lambda v: f"{v[0]:.3g} ~ {v[1]:.3g}"  # noqa: E731
        t2.append({"model": _label(k), "d theta1 (deg)": f(j["theta1_deg"]), "d theta2 (deg)": f(j["theta2_deg"]),
                   "d d3 (mm)": f(j["d3_mm"]), "test MSE (std.)": f"{m['test_mse_standardised']:.2e}",
                   "Adam-phase val. MSE": f"{m['adam_best_val_mse']:.2e}",
                   "init MSE": m.get("init_mse_after", float("nan")), "init evals": m.get("init_evals", "–"),
                   "dX (mm)": f(r["x"]), "dY (mm)": f(r["y"]), "dZ (mm)": f(r["z"])})
    for k in ("ga_bp", "pso_bp", "swo_bp", "aswo_bp"):
        p = P["table2_simulation"][k]
        f = lambda v: f"{v[0]} ~ {v[1]}"  # noqa: E731
        t2.append({"model": f"paper: {_label(k)}", "test MSE (std.)": p["mse"],
                   "init MSE": P["best_fitness"][k.split('_')[0]], "dX (mm)": f(p["dx_range_mm"]),
                   "dY (mm)": f(p["dy_range_mm"]), "dZ (mm)": f(p["dz_range_mm"])})
    d, s, c = R["data"], R["summary"], R["config"]
    calib = [{"model": lab, "parameters identified": M[k]["n_identified"],
              "train (measured)": M[k]["forward_model_train_rmse_mm"],
              "held-out (measured)": M[k]["forward_model_test_rmse_mm"],
              "held-out (true, noise-free)": M[k]["forward_model_test_rmse_true_mm"],
              "IK: max model residual at reached targets": f"{M[k]['ik_model_residual_max_mm']:.1e}"}
             for k, lab in (("calibrated_ik", "DH errors"), ("calibrated_compliance_ik", "DH errors + compliance"))]
    text = [f"# Seed 003: G3Zi hydraulic arm, ASWO-BP inverse kinematics (robocal {R['robocal_version']}, "
            f"seed {R['seed']}{', quick' if R['quick'] else ''})", "",
            f"Digital twin: DH errors +-{c['dh_error_mm']} mm / +-{c['dh_error_deg']} deg, joint compliance "
            f"{c['compliance']:g} rad/(N m) on the revolute joints, payload {c['payload_kg']} kg, noise "
            f"{c['noise_mm']} mm. Structure the models do not share: link masses at "
            f"{', '.join(f'{v:g}' for v in c['com_fraction'])} of each DH segment (models: 0.5), drill centre of "
            f"mass ({', '.join(f'{v:g}' for v in c['payload_com_mm'])}) mm from the tool point (the compliance "
            f"model is told it), backlash {c['backlash_rad']:g} rad on every revolute joint (models: none). "
            f"Forward error "
            f"(true - nominal FK) mean |.| x, y, z = "
            + ", ".join(f"{v:.1f}" for v in d["forward_error_mean_abs_mm"].values())
            + " mm, of which gravity deflection (compliance) "
            + ", ".join(f"{v:.1f}" for v in d["gravity_deflection_mean_abs_mm"].values())
            + f" mm. Data: {d['n_samples']} samples, {d['n_train']} train / {d['n_val']} validation / "
            f"{d['n_test']} held-out targets. Compute time {s['time_s']:.1f} s.", "",
            f"**{R['network_input_note']}**", "",
            "## Positioning error at held-out targets (mm; reduction against nominal IK)", "",
            f"Nominal IK reached {R['methods']['before']['ik_converged']} of {d['n_test']} true target positions "
            f"within the joint limits, calibrated-model IK {R['methods']['calibrated_ik']['ik_converged']}, with "
            f"compliance {M['calibrated_compliance_ik']['ik_converged']} "
            "(the others end at the closest point the model allows).", "",
            markdown_table(rows, floatfmt=".2f"), "",
            "## Calibrated forward models (held-out configurations, Euclidean RMSE, mm)", "",
            markdown_table(calib, floatfmt=".3f"), "",
            "Compliance identified jointly with the DH errors, urad / (N m) (twin: "
            + ", ".join(f"{k[len('compliance_'):]} {v:g}" for k, v in
                        M["calibrated_compliance_ik"]["twin_compliance_urad_per_nm"].items())
            + "; fixed by the identifiability test: "
            + (", ".join(k for k in M["calibrated_compliance_ik"]["fixed"] if k.startswith("compliance_")) or "none")
            + "): "
            + ", ".join(f"{k[len('compliance_'):]} {v:.4f}" for k, v in
                        M["calibrated_compliance_ik"]["compliance_urad_per_nm"].items()) + ".", "",
            f"## Table 2 analogue: joint and position error ranges on the held-out set "
            f"({M['aswo_bp']['n_inputs']}-{'-'.join(str(h) for h in c['hidden'])}-7 network, "
            f"{M['aswo_bp']['n_weights']} weights; paper 12-22-18-7, 833)", "",
            markdown_table(t2, floatfmt=".3f"), "",
            "Init MSE: best training MSE (standardised outputs) of the weight search; the paper's value is its best "
            "fitness (Figure 9) on its own scale. Paper budget: N = 100, T = 50000; ours: "
            f"{c['init_pop']} x {c['init_iter']}.", ""]
    write_text_atomic(out / "tables.md", "\n".join(text))


def _write_figures(out: Path, R: dict, errs: dict) -> None:
    log = {"yscale": "log", "legend": 7}
    plot_lines(out / "fig9_init_and_training.png", [
        {"lines": {_label(k): h for k, h in R["init_history_best"].items()}, "xlabel": "iteration",
         "ylabel": "best training MSE (std.)", "title": "weight search (Figure 9 analogue)", **log},
        {"lines": {_label(k): h["val"] for k, h in R["training_loss"].items()}, "xlabel": "Adam epoch",
         "ylabel": "validation MSE (std.)", **log}], figsize=(10, 3.4))
    n = min(55, len(errs["before"]))
    i = np.arange(1, n + 1)
    shown = (("before", "o"), ("calibrated_ik", "x"), ("calibrated_compliance_ik", "+"), ("aswo_bp", "*"))
    plot_lines(out / "fig12_errors_per_target.png", [
        {"lines": {_label(k): (i, errs[k][:n, j], mk) for k, mk in shown}, "ms": 4,
         "hlines": [(0, None, {"color": "k", "lw": 0.6})], "ylabel": f"{'XYZ'[j]} error (mm)",
         "legend": 7 if j == 0 else None, "xlabel": "held-out target" if j == 2 else "",
         "title": f"first {n} held-out targets (Figure 12 analogue)" if j == 0 else ""} for j in range(3)],
        figsize=(8, 7), layout=(3, 1), sharex=True)
