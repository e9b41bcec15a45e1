"""Seed 004 end to end: OOA-DNN position-error compensation of a heavy-load robot, and transfer to a heavier load.

Pipeline (seed 004, sections 2-4), on a digital twin because the seed's data are not public:

1. Robot: catalog ``heavy6`` (the seed's 3.5 m, 100 kg-class BRTIRUS3511A stand-in) with a 250 mm gripper. The true
   robot (:func:`robocal.simulate.make_twin`) has DH errors and joint compliance under gravity of heavy links plus
   the payload, so the error grows with load (seed Table 3: 60 kg -> 120 kg raises the mean error by 0.395 mm). Its
   structure is not the physical model's (step 6): each link's point mass sits at ``com_fraction`` of its segment
   (not the middle), the payload's centre of mass is ``payload_com_mm`` off the gripper point, and every joint has
   ``backlash_rad`` of backlash. Positions are measured in the robot base frame (the seed transforms tracker data
   there, its equations 1-2) with tracker noise.
2. Poses: a Latin hypercube in the seed's sampling space (Table 2): a 400 x 600 x 300 mm box (X, Y, Z) and +-15 deg
   on each of u, v, w around a tool pointing down (:func:`robocal.calibrate.poses.sample_box_poses`). Each pose is
   solved by batched DLS inverse kinematics of the nominal robot from one reference configuration (one IK branch, as
   a controller would). The network input is the commanded pose ``(x, y, z, u, v, w)``: mm, and radians relative to
   the reference orientation (``R = R_ref Rz(w) Ry(v) Rx(u)``,
   :func:`robocal.calibrate.poses.relative_pose_features`), the output the measured position error
   ``E = p_measured - p_commanded`` (mm, 3 components). The models are :class:`robocal.calibrate.ErrorCompensator`
   with ``inputs="pose"``: they take the target frames and compute these features.
3. Base load (seed 60 kg, 1500 training poses), the seed's four models (its Table 5): a 6 x 13 ReLU DNN
   (:class:`robocal.nn.models.DNN`, the seed's Bayesian-search pick) trained from random (He) weights; the same
   network whose initial weights the osprey optimisation algorithm chose (``robocal.optim`` "ooa", through
   :func:`robocal.nn.population.init_weights_with_optimizer`), then the same gradient training (OOA-DNN); the same
   with particle swarm optimisation ("pso", same population, iterations and box: PSO-DNN); and an extreme learning
   machine (:class:`robocal.nn.ELM`, one random sigmoid hidden layer, output weights by ridge regression; its size
   and penalty chosen by validation MSE, since the seed's Table 4 with its parameters was lost).
4. Compensation (seed: "the theoretical values adjusted inversely with their predicted errors"): the command sent
   for a target pose is the target position minus the predicted error, orientation unchanged; the nominal IK turns
   it into joint commands, the TRUE twin at that load executes them and the tracker measures where the tool lands
   (:func:`robocal.calibrate.poses.landing_errors`). Errors are Euclidean distances to the target
   (:func:`robocal.report.landing_stats`: mean, max, std with ddof 0, reduction %), on held-out poses.
5. Heavier load (seed 120 kg): few target-load samples. Compared: the source OOA-DNN applied as is, a DNN trained
   from scratch on the few samples, and transfer (:func:`robocal.nn.transfer.fine_tune` of the source model, the
   seed's best strategy "freeze then unfreeze", 500 iterations, unfrozen at 200). A sweep over the number of
   target-load samples, repeated over sample draws, gives the gain of transfer over scratch.
6. Physics beyond geometry (not in the seed): a :class:`robocal.calibrate.GeometricCalibrator` with
   ``compliance=True``, given the link masses with their centres at the segment middles
   (:func:`robocal.calibrate.segment_inertials`: the right masses, the wrong centres) and the payload's true centre
   of mass (a user who knows the gripper), identifies the geometry and the joint compliances from the base-load
   poses (payload per sample). Its predicted error at a target is its position at the target's command minus the
   commanded position, and it is compensated like the networks. At the heavier load it predicts from the payload
   mass alone (zero target-load samples); with a few target-load samples it is refitted on the base-load data plus
   those (payload per sample). The hybrid adds an ELM compensator (``inputs="pose"``) trained on the physical
   model's residuals; held-out residual RMSEs say whether that learned stage is worth it. A cause check repeats the
   zero-shot prediction on twins that differ only in their backlash.

Units: mm, radians inside, degrees only in the configuration and tables; kg.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import ClassVar

import numpy as np

from ..errors import IdentifiabilityWarning, UnreachableError
from ..nn import ACTIVATIONS, ELM_ACTIVATIONS, TrainedNet, torch_threads
from ..nn.elm import select_elm_size
from ..nn.transfer import STRATEGIES
from ..parallel import Task
from ..report import landing_stats, write_json_atomic, write_text_atomic
from ..report.experiment_summaries import heavy_load_summary
from ..report.experiment_tables import heavy_load_figures, heavy_load_tables, median_stats
from ..validation import Interval, Options, Satisfies
from .base import ExperimentConfig, numbers
from .common import header, log_reused, quiet, run_keyed, start, task_store, texts

__all__ = ["HeavyLoadConfig", "Config", "PAPER", "INTERPRETATION", "BASE_MODELS", "run"]

#: the seed's figures and our readings of it (texts/heavy_ooa_dnn.json: text and numbers, not code)
_TEXTS = texts("heavy_ooa_dnn")

#: the repeated cases (base-load model runs, target-load draws, fine-tuning strategies) are keyed tasks on the
#: executor in scope (robocal.parallel); their seeds are drawn in the client, in the serial loop's order
RUNS_TASKS = True

#: Seed 004's own figures (%, mm), shown beside ours. Its Tables 3, 5 and 6
#: (absolute errors) were lost in text extraction; the percentages and
#: differences below are quoted in its text.
PAPER = _TEXTS["PAPER"]

INTERPRETATION = _TEXTS["INTERPRETATION"]

#: base-load models: result key -> (table label, ErrorCompensator init of the DNN, or None for the ELM)
BASE_MODELS = {"dnn": ("DNN (random init)", "he"), "ooa_dnn": ("OOA-DNN", "ooa"), "pso_dnn": ("PSO-DNN", "pso"),
               "elm": ("ELM", None)}


def _box_ok(v) -> bool:
    b = np.asarray(v, float)
    return b.shape == (2, 3) and bool(np.all(np.isfinite(b))) and bool(np.all(b[0] < b[1]))


@dataclass(frozen=True)
class HeavyLoadConfig(ExperimentConfig):
    """Configuration of the seed 004 experiment (mm, kg; degrees at the border).

    Attributes
    ----------
    seed : int
        Master seed: twin errors, poses, noise, networks.
    tool_mm : tuple of 3 floats
        Gripper offset from the flange, mm (the payload sits at this point).
    box_mm : ((x0, y0, z0), (x1, y1, z1))
        Sampling box of the tool point in the robot base frame, mm (seed: 400 x 600 x 300).
    reference_rpy_deg : tuple of 3 floats
        Reference tool orientation (rx, ry, rz), degrees, ``R = Rz Ry Rx``.
    orientation_half_range_deg : float
        u, v, w range +- this (seed: 15).
    base_payload_kg, heavy_payload_kg : float
        Source and target loads (seed: 60 and 120).
    n_train, n_test : int
        Base-load training poses (seed: 1500) and held-out test poses (seed: 100).
    transfer_sizes : tuple of int
        Target-load training-set sizes of the sweep.
    transfer_main : int
        Size reported as the headline (seed: 150); must be in ``transfer_sizes``.
    n_repeats : int
        Draws of the target-load subset (and network seeds) per size; medians are reported.
    n_source_repeats : int
        Independent trainings per base-load method; medians reported, the best OOA-DNN by validation MSE is the
        transfer source (the seed keeps the best-scoring model).
    hidden, activation : network (seed: 6 hidden layers of 13).
    epochs, lr, batch_size, patience, val_fraction : base-load training (Adam).
    ooa_pop, ooa_iter, ooa_bound : initial-weight search of OOA-DNN and PSO-DNN (the same budget for both).
    elm_hidden, elm_alpha : tuples
        ELM hidden sizes and ridge penalties searched (by validation MSE) per training.
    elm_activation : str
        ELM hidden activation.
    fine_tune_epochs, unfreeze_epoch, fine_tune_lr, strategy : transfer (seed: 500, 200).
    strategy_n : int
        Target-load samples of the comparison of the three fine-tuning strategies (seed: 300).
    dh_error_mm, dh_error_deg, compliance, link_mass_kg, noise_mm : the twin.
    com_fraction : tuple of 6 floats
        Where each link's point mass sits on its segment between consecutive joint frame origins, in [0, 1] (0.5:
        the middle, where the physical model puts it). A fixed pattern, chosen before any measurement.
    payload_com_mm : tuple of 3 floats
        Payload centre of mass relative to the gripper point, flange (tool) frame, mm; the twin's and what the
        physical model is told.
    backlash_rad : float
        Full backlash of every joint of the twin, rad (the physical model has none).
    backlash_sensitivity_rad : tuple of float
        Twin backlash values (rad; may be empty) at which the physical model's zero-shot prediction is repeated, on
        twins otherwise identical.
    model_backlash : bool
        The physical model also identifies each joint's backlash (``GeometricCalibrator(backlash=True)``: half of it
        to the side the gravity torque pushes, a smooth sign over 2 % of the joint's torque range; the twin's own
        settling is over a fixed 0.5 N m).
    """

    tool_mm: tuple[float, float, float] = (0.0, 0.0, 250.0)
    box_mm: tuple[tuple[float, float, float], tuple[float, float, float]] = ((1600.0, -300.0, 900.0),
                                                                            (2000.0, 300.0, 1200.0))
    reference_rpy_deg: tuple[float, float, float] = (180.0, 0.0, 0.0)
    orientation_half_range_deg: float = 15.0
    base_payload_kg: float = 60.0
    heavy_payload_kg: float = 120.0
    n_train: int = 1500
    n_test: int = 200
    transfer_sizes: tuple[int, ...] = (20, 50, 100, 150, 300)
    transfer_main: int = 150
    n_repeats: int = 5
    n_source_repeats: int = 3
    hidden: tuple[int, ...] = (13,) * 6
    activation: str = "relu"
    epochs: int = 2000
    lr: float = 3e-3
    batch_size: int | None = None
    patience: int | None = 400
    val_fraction: float = 0.1
    ooa_pop: int = 30
    ooa_iter: int = 50
    ooa_bound: float = 1.0
    elm_hidden: tuple[int, ...] = (100, 200, 400, 800)
    elm_alpha: tuple[float, ...] = (1e-4, 1e-2, 1.0, 100.0)
    elm_activation: str = "sigmoid"
    fine_tune_epochs: int = 500
    unfreeze_epoch: int = 200
    fine_tune_lr: float = 1e-3
    strategy: str = "freeze_then_unfreeze"
    strategy_n: int = 300
    dh_error_mm: float = 0.3
    dh_error_deg: float = 0.02
    compliance: float = 1.5e-7
    link_mass_kg: tuple[float, ...] = (300.0, 250.0, 150.0, 40.0, 20.0, 10.0)
    noise_mm: float = 0.03
    com_fraction: tuple[float, ...] = (0.5, 0.4, 0.6, 0.35, 0.5, 0.6)
    payload_com_mm: tuple[float, float, float] = (30.0, -20.0, -70.0)
    backlash_rad: float = 2e-4
    backlash_sensitivity_rad: tuple[float, ...] = (0.0, 1e-4)
    model_backlash: bool = True
    plan_candidates: int = 20000
    plan_noise_repeats: int = 10

    _param_constraints: ClassVar[dict] = {
        **{k: [Interval(int, 1, None)] for k in ("n_train", "n_test", "n_repeats", "n_source_repeats", "epochs",
                                                 "ooa_pop", "ooa_iter", "fine_tune_epochs", "batch_size",
                                                 "patience")},
        **{k: [Interval(int, 0, None)] for k in ("plan_candidates", "plan_noise_repeats")},
        "tool_mm": [numbers("three finite numbers (x, y, z), mm", 3)],
        "box_mm": [Satisfies(_box_ok, "((x0, y0, z0), (x1, y1, z1)) in mm with min < max on every axis")],
        "reference_rpy_deg": [numbers("three finite angles (rx, ry, rz), degrees", 3)],
        "orientation_half_range_deg": [Interval(float, 0.0, 90.0, closed="neither")],
        "base_payload_kg": [Interval(float, 0.0, None)],
        "heavy_payload_kg": [Interval(float, 0.0, None)],
        "transfer_sizes": [numbers("a non-empty tuple of sizes >= 5", low=5, kind=int)],
        "transfer_main": [Interval(int, 5, None)],
        "hidden": [numbers("a non-empty tuple of positive layer widths, e.g. (13,) * 6", low=1, kind=int)],
        "activation": [Options(ACTIVATIONS)],
        "lr": [Interval(float, 0.0, None, closed="neither")],
        "fine_tune_lr": [Interval(float, 0.0, None, closed="neither")],
        "val_fraction": [Interval(float, 0.0, 0.5, closed="right")],
        "ooa_bound": [Interval(float, 0.0, None, closed="neither")],
        "elm_hidden": [numbers("a non-empty tuple of positive hidden sizes, e.g. (100, 200)", low=1, kind=int)],
        "elm_alpha": [numbers("a non-empty tuple of ridge penalties >= 0", low=0.0)],
        "elm_activation": [Options(ELM_ACTIVATIONS)],
        "unfreeze_epoch": [Interval(int, 0, None)],
        "strategy": [Options(STRATEGIES)],
        "strategy_n": [Interval(int, 5, None)],
        **{k: [Interval(float, 0.0, None)] for k in ("dh_error_mm", "dh_error_deg", "compliance", "noise_mm")},
        "link_mass_kg": [numbers("six finite link masses >= 0, kg", 6, 0.0)],
        "com_fraction": [numbers("six fractions in [0, 1] (0.5: the middle of each link's segment)", 6, 0.0, 1.0)],
        "payload_com_mm": [numbers("three finite numbers (x, y, z), mm from the gripper point", 3)],
        "backlash_rad": [Interval(float, 0.0, 0.01)],
        "backlash_sensitivity_rad": [numbers("a tuple (possibly empty) of backlash values in [0, 0.01] rad",
                                             low=0.0, high=0.01, allow_empty=True)],
    }

    def check(self) -> None:
        """Cross-field rules: the headline size is swept, loads increase, fine-tuning unfreezes, the strategy
        comparison draws from the target-load pool."""
        if self.transfer_main not in self.transfer_sizes:
            self._fail(f"transfer_main={self.transfer_main} must be one of transfer_sizes {self.transfer_sizes}; "
                       "add it there.")
        if not self.base_payload_kg < self.heavy_payload_kg:
            self._fail(f"loads must satisfy base_payload_kg < heavy_payload_kg, got {self.base_payload_kg} and "
                       f"{self.heavy_payload_kg}.")
        if not self.unfreeze_epoch < self.fine_tune_epochs:
            self._fail(f"unfreeze_epoch must be an integer in 0..fine_tune_epochs-1={self.fine_tune_epochs - 1} "
                       "(freeze then unfreeze would otherwise never unfreeze and quietly become 'freeze'), got "
                       f"{self.unfreeze_epoch!r}; lower unfreeze_epoch or raise fine_tune_epochs.")
        if self.plan_candidates and self.plan_candidates < self.n_train:
            self._fail(f"plan_candidates must be 0 (no planned base-load poses) or at least n_train={self.n_train} "
                       f"(the planner picks n_train of them; several times more is the point), got "
                       f"{self.plan_candidates}.")
        if self.strategy_n > max(self.transfer_sizes):
            self._fail(f"strategy_n must be in 5..max(transfer_sizes)={max(self.transfer_sizes)} (it draws from the "
                       f"same target-load pool), got {self.strategy_n}.")

    @classmethod
    def quick(cls, seed: int = 0) -> "HeavyLoadConfig":
        """Reduced sizes for tests: 3 heavy-load draws (the median of one draw at 20 samples is not a
        result: one unlucky draw doubled it), about a minute on one core."""
        return cls(seed=seed, n_train=400, n_test=80, transfer_sizes=(20, 100), transfer_main=100, n_repeats=3,
                   n_source_repeats=1, epochs=600, patience=200, ooa_pop=16, ooa_iter=10, elm_hidden=(50, 200),
                   elm_alpha=(1e-2, 1.0), fine_tune_epochs=300, unfreeze_epoch=100, strategy_n=100,
                   plan_candidates=2000, plan_noise_repeats=2)


#: the module-level name every experiment exposes (robocal.experiments.base)
Config = HeavyLoadConfig


# ----------------------------------------------------------------------------- robot and poses
def _robot(cfg: HeavyLoadConfig):
    from ..robots import get

    return get("heavy6").replace(tool=np.asarray(cfg.tool_mm, float))


def _reference_rpy(cfg: HeavyLoadConfig) -> tuple[float, float, float]:
    return tuple(float(a) for a in np.deg2rad(cfg.reference_rpy_deg))


def _reference_q(robot, cfg: HeavyLoadConfig) -> np.ndarray:
    """IK of the box centre with the reference orientation, from an elbow-up, non-flipped wrist start; (6,)."""
    from ..kinematics.frames import pose_to_matrix
    from ..kinematics.ik import ik_dls

    b = np.asarray(cfg.box_mm, float)
    T = pose_to_matrix(np.concatenate([b.mean(axis=0), np.deg2rad(cfg.reference_rpy_deg)])[None])
    q, ok = ik_dls(robot, T, np.deg2rad([0.0, 0.0, 20.0, 0.0, 70.0, 0.0])[None])
    if not ok[0]:
        raise UnreachableError(f"the centre of config.box_mm {cfg.box_mm} is not reachable by heavy6 with "
                               f"orientation {cfg.reference_rpy_deg} deg; move the box into the workspace.")
    return q[0]


# ----------------------------------------------------------------------------- models
def _dnn(cfg: HeavyLoadConfig, seed: int, init: str):
    """The seed's 6 x 13 DNN as a pose-input ErrorCompensator; ``init`` "he" (random) or a weight-search method."""
    from ..calibrate import ErrorCompensator

    ip = dict(pop_size=cfg.ooa_pop, max_iter=cfg.ooa_iter, bound=cfg.ooa_bound) if init != "he" else None
    return ErrorCompensator(model="dnn", inputs="pose", reference_rpy=_reference_rpy(cfg), hidden=tuple(cfg.hidden),
                            activation=cfg.activation, init=init, epochs=cfg.epochs, lr=cfg.lr,
                            batch_size=cfg.batch_size, val_fraction=cfg.val_fraction, patience=cfg.patience,
                            init_params=ip, seed=seed)


def _elm(cfg: HeavyLoadConfig, n_hidden: int, alpha: float, seed: int):
    from ..calibrate import ErrorCompensator

    return ErrorCompensator(model="elm", inputs="pose", reference_rpy=_reference_rpy(cfg), hidden=int(n_hidden),
                            activation=cfg.elm_activation, model_params={"alpha": float(alpha)}, seed=seed)


def _fit_elm(cfg: HeavyLoadConfig, T, Y, seed: int):
    """ELM with hidden size and penalty chosen by validation MSE (mm^2), refitted on all of (T, Y)."""
    return select_elm_size(lambda m, a: _elm(cfg, m, a, seed), T, Y, hidden=cfg.elm_hidden, alpha=cfg.elm_alpha,
                           val_fraction=cfg.val_fraction, seed=seed)


def _fine_tune(cfg: HeavyLoadConfig, source, X, Y, seed: int, strategy: str | None = None):
    from ..nn import TrainConfig
    from ..nn.transfer import fine_tune

    tc = TrainConfig(epochs=cfg.fine_tune_epochs, lr=cfg.fine_tune_lr, batch_size=None, patience=None,
                     val_fraction=cfg.val_fraction)
    return fine_tune(source, X, Y, strategy=strategy or cfg.strategy, unfreeze_epoch=cfg.unfreeze_epoch, config=tc,
                     seed=seed)


def _val_mse(history: dict) -> float:
    v = history.get("val_loss") or history.get("train_loss")
    return float(np.min(v)) if v else float("inf")


def _physics(cfg: HeavyLoadConfig, robot):
    """The physical model: geometry + joint compliance under gravity and payload, identified by LM.

    The link masses are the twin's, with their centres at the segment middles (what a user knowing only the masses
    gives); the payload's centre of mass is the twin's (a user who knows the gripper).
    """
    from ..calibrate import GeometricCalibrator, segment_inertials

    return GeometricCalibrator(robot, measurement="base_position", compliance=True, backlash=bool(cfg.model_backlash),
                               priors=False,
                               link_masses=segment_inertials(robot, np.asarray(cfg.link_mass_kg, float)),
                               payload_com=np.asarray(cfg.payload_com_mm, float))


def _physics_error(cal, q, T, payload_kg) -> np.ndarray:
    """Predicted position error at the targets, (M, 3) mm: the model's position at the commanded joints ``q``
    (M, 6) under ``payload_kg`` minus the commanded positions of the frames ``T`` (M, 4, 4)."""
    return cal.predict(q, payload_kg=payload_kg) - T[:, :3, 3]


def _compliances(cal) -> dict:
    """Identified compliances, joint label (``"j2"``) -> urad / (N m)."""
    return {k[len("compliance_"):]: float(v) for k, v in cal.physical_.items() if k.startswith("compliance_")}


def _compliance_std_errors(cal) -> dict:
    """Linearised standard errors of the identified compliances, joint label -> urad / (N m) (fixed ones absent)."""
    return {k[len("compliance_"):]: float(v) for k, v in cal.std_errors_.items() if k.startswith("compliance_")}


# ----------------------------------------------------------------------------- tasks
def _evaluate(twin, robot, Tt, qt, pred, payload, seed, before_e=None):
    """Landing errors (M, 3) at the held-out targets with predicted errors ``pred`` (None: uncompensated) and
    their :func:`landing_stats`."""
    from ..calibrate.poses import landing_errors

    e, et = landing_errors(twin, robot, Tt, qt, pred, payload, seed, return_true=True)
    return e, landing_stats(e, before=before_e, true_err=et)


def _base_task(cfg, robot, twin, name, seed, eval_seed, T_tr, Y_base, Tt, qt, before_e) -> dict:
    """One base-load run of model ``name``: fit on (T_tr, Y_base), landing statistics at the held-out targets.

    Returns ``e`` (M, 3), ``stats`` and, for the OOA-DNN (the transfer source), its network
    (:meth:`~robocal.nn.TrainedNet.to_payload`)."""
    ts = time.perf_counter()
    init = BASE_MODELS[name][1]
    with quiet(IdentifiabilityWarning):
        if init is None:
            comp, best_elm, grid = _fit_elm(cfg, T_tr, Y_base, seed)
            extra = {**best_elm, "grid": grid}
        else:
            comp = _dnn(cfg, seed, init).fit(T_tr, Y_base)
            h = comp.history_
            extra = {"val_mse": _val_mse(h), "epochs": int(h.get("n_epochs", 0)),
                     "best_epoch": int(h.get("best_epoch", -1)) + 1}
        e, st = _evaluate(twin, robot, Tt, qt, comp.predict(Tt), cfg.base_payload_kg, eval_seed, before_e)
    st.update(extra, time_s=time.perf_counter() - ts)
    out = {"e": e, "stats": st}
    if name == "ooa_dnn":
        out["net"] = comp.model_.to_payload()
    return out


def _draw_task(cfg, robot, twin, source, idx, seeds, data, keep_errors) -> dict:
    """One draw of target-load samples (pool indices ``idx``): the network from scratch, the fine-tuned
    source, the physical model refitted on the base-load data plus the draw, and the hybrid on its residuals.

    ``seeds``: net, scratch noise, transfer noise, hybrid ELM, physics noise, hybrid noise. ``data``: the
    arrays the run shares (training, pool, held-out). Returns each row's statistics (and errors when
    ``keep_errors``)."""
    d = data
    B, H = cfg.base_payload_kg, cfg.heavy_payload_kg
    s1, n_scr, n_tr, p_hy, p_ph, p_hb = seeds
    src = TrainedNet.from_payload(source)
    hyb_n, hyb_a = d["hyb_choice"]["n_hidden"], d["hyb_choice"]["alpha"]
    Ts, Xs, Ys = d["T_hp"][idx], d["X_hp"][idx], d["Y_heavy"][idx]
    Tt, qt, Xt, hb = d["Tt"], d["qt"], d["Xt"], d["heavy_before_e"]
    rows, errs = {}, {}
    with quiet(IdentifiabilityWarning):
        for name, ns in (("scratch", n_scr), ("transfer", n_tr)):
            if name == "scratch":
                pred = _dnn(cfg, s1, "he").fit(Ts, Ys).predict(Tt)
            else:
                pred = _fine_tune(cfg, src, Xs, Ys, s1).predict(Xt)
            errs[name], rows[name] = _evaluate(twin, robot, Tt, qt, pred, H, ns, hb)
        q_f = np.concatenate([d["q_tr"], d["q_hp"][idx]])
        P_f = np.concatenate([d["P_base"], d["P_heavy"][idx]])
        pl_f = np.concatenate([np.full(len(d["q_tr"]), B), np.full(len(idx), H)])
        pr = _physics(cfg, robot).fit(q_f, P_f, payload_kg=pl_f)
        hy = _elm(cfg, hyb_n, hyb_a, p_hy).fit(np.concatenate([d["T_tr"], Ts]), pr.residuals(q_f, P_f, payload_kg=pl_f))
        errs["physics"], rows["physics"] = _evaluate(twin, robot, Tt, qt, _physics_error(pr, qt, Tt, H), H, p_ph, hb)
        rows["physics"]["compliance_urad_per_nm"] = _compliances(pr)
        rows["hybrid"] = _evaluate(twin, robot, Tt, qt, _physics_error(pr, qt, Tt, H) + hy.predict(Tt), H, p_hb,
                                   hb)[1]
        rest = np.setdiff1d(np.arange(len(d["q_hp"])), idx)  # target-load pool samples not drawn
        if rest.size >= 5:
            r_rest = pr.residuals(d["q_hp"][rest], d["P_heavy"][rest], payload_kg=H)
            r_hyb = r_rest - hy.predict(d["T_hp"][rest])
            rows["held_out"] = {"n": int(rest.size), "physics_rmse_mm": landing_stats(r_rest)["rmse"],
                                "hybrid_rmse_mm": landing_stats(r_hyb)["rmse"]}
    return {"rows": rows, "errors": errs if keep_errors else {}}


def _strategy_task(cfg, robot, twin, source, idx, s1, noise_seeds, data) -> dict:
    """Seed 004's three fine-tuning strategies on one draw of ``strategy_n`` target-load samples."""
    d = data
    src = TrainedNet.from_payload(source)
    Xs, Ys = d["X_hp"][idx], d["Y_heavy"][idx]
    out = {}
    for k, ns in zip(STRATEGIES, noise_seeds):
        net = _fine_tune(cfg, src, Xs, Ys, s1, strategy=k)
        out[k] = _evaluate(twin, robot, d["Tt"], d["qt"], net.predict(d["Xt"]), cfg.heavy_payload_kg, ns,
                           d["heavy_before_e"])[1]
    return out


# ----------------------------------------------------------------------------- planned base-load poses
def _planned_zero_shot(c, rep) -> dict:
    """The physical model identified at the base load on poses planned for the heavier load (not in the seed).

    ``n_train`` poses are chosen by :func:`robocal.calibrate.plan_poses` (I-optimal: the first-order mean squared
    error of the model's prediction at ``plan_candidates`` box poses under the heavy payload, measured under the
    base payload) out of ``plan_candidates`` poses drawn like the seed's (Latin hypercube in the seed's box and
    orientation ranges, one IK branch); the plan is linearised at the nominal geometry with zero compliance, from
    the link masses and payload centre the model is given. Measured at the base load (zero samples at the heavy
    one), fitted like the seed-pose model, and evaluated at the same held-out targets. The zero-shot prediction is
    then repeated over ``plan_noise_repeats`` tracker-noise draws on both pose sets.
    """
    from ..calibrate import plan_poses
    from ..calibrate.poses import sample_box_poses

    cfg, robot, twin, rng, evaluate, Tt, qt = c.cfg, c.robot, c.twin, c.s_plan, c.evaluate, c.Tt, c.qt
    B, H, q_seed = cfg.base_payload_kg, cfg.heavy_payload_kg, c.q_all[c.tr]
    before_e, heavy_before_e = c.before_e, c.heavy_before_e
    ts = time.perf_counter()
    q_cand, _ = sample_box_poses(robot, cfg.plan_candidates, cfg.box_mm, np.deg2rad(cfg.orientation_half_range_deg),
                                 c.ref, c.q_ref, rng)
    # greedy only: exchange sweeps over 1500 chosen poses take minutes and moved rms_gain by < 0.1 % (measured
    # on 10000 candidates: 2.7097 -> 2.7090)
    plan = plan_poses(_physics(cfg, robot), cfg.n_train, candidates=q_cand, criterion="I", payload_kg=B,
                      target_payload_kg=H, exchange=False, n_random=0, seed=0)
    plan_time = time.perf_counter() - ts
    seeds = _seeds(rng)
    q_pl = plan.q
    ts = time.perf_counter()
    cal = _physics(cfg, robot).fit(q_pl, twin.measure(q_pl, payload_kg=B, seed=next(seeds)), payload_kg=B)
    fit_time = time.perf_counter() - ts
    _, base = evaluate(_physics_error(cal, qt, Tt, B), B, before_e, next(seeds))
    base["time_s"] = fit_time
    zero_e, zero = evaluate(_physics_error(cal, qt, Tt, H), H, heavy_before_e, next(seeds))
    designs = {"seed": q_seed, "planned": q_pl}
    repeats = {k: [] for k in designs}
    for _ in range(cfg.plan_noise_repeats):
        for key, qd in designs.items():
            c = _physics(cfg, robot).fit(qd, twin.measure(qd, payload_kg=B, seed=next(seeds)), payload_kg=B)
            st = evaluate(_physics_error(c, qt, Tt, H), H, heavy_before_e, next(seeds))[1]
            repeats[key].append({"mean": st["mean"], "max": st["max"], "true_mean": st["true"]["mean"],
                                 "compliance_urad_per_nm": _compliances(c)})

    def design(key, qd):
        tau3 = twin.gravity_torques(qd, B)[:, 2]
        out = {"rms_gain": plan.criteria(qd)["rms_gain"], "tau3_min_nm": float(tau3.min()),
               "tau3_max_nm": float(tau3.max()), "tau3_std_nm": float(tau3.std())}
        out["predicted_rms_model_error_mm"] = float(cfg.noise_mm * out["rms_gain"])
        r = repeats[key]
        if r:
            for stat in ("mean", "true_mean"):
                v = np.array([x[stat] for x in r])
                out[f"repeats_{stat}_mm"] = {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
                                          "max": float(v.max()), "n_at_most_0.08": int(np.sum(v <= 0.08))}
            j3 = np.array([x["compliance_urad_per_nm"].get("j3", np.nan) for x in r])
            out["repeats_compliance_j3"] = {"mean": float(np.mean(j3)), "std": float(np.std(j3))}
        return out

    res = {"n": int(cfg.n_train), "n_candidates": int(cfg.plan_candidates), "criterion": "I",
           "plan_time_s": plan_time, "plan_values": plan.values, "base_load": base, "zero_shot": zero,
           "compliance_urad_per_nm": _compliances(cal), "compliance_std_error_urad_per_nm":
           _compliance_std_errors(cal), "fixed": list(cal.fixed_), "plan_fixed": list(plan.fixed),
           "designs": {k: design(k, qd) for k, qd in designs.items()}, "repeats": repeats,
           "n_noise_repeats": int(cfg.plan_noise_repeats), "errors": zero_e}
    d = res["designs"]
    rep.log(f"planned {cfg.n_train} of {cfg.plan_candidates} box poses for {H:g} kg in {plan_time:.1f} s: rms_gain "
            f"{d['planned']['rms_gain']:.3f} (seed poses {d['seed']['rms_gain']:.3f}); zero-shot {zero['mean']:.3f} mm"
            + (f"; over {cfg.plan_noise_repeats} noise draws {d['planned']['repeats_mean_mm']['mean']:.3f} mm "
               f"(seed poses {d['seed']['repeats_mean_mm']['mean']:.3f})" if cfg.plan_noise_repeats else ""))
    return res


# ----------------------------------------------------------------------------- run
@torch_threads(1)
def run(config: HeavyLoadConfig | None = None, out_dir="results/heavy-load", *, reporter=None) -> dict:
    """Seed 004 end to end (:mod:`robocal.experiments.base`: the contract of ``config``, ``out_dir``, ``reporter``).

    The repeated cases are tasks (``RUNS_TASKS``); torch and BLAS run on one thread inside (restored afterwards), so
    the numbers do not depend on the machine's core count; ``summary`` is a flat dict of floats.
    """
    import torch
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    cfg, rep, out = start(HeavyLoadConfig, config, out_dir, reporter)
    store = task_store(out, "heavy-load", cfg)
    # one BLAS thread too (the ELM's SVD, the IK); the physical model's identifiability test fixes the same
    # parameters in every fit: recorded in results.json ("physics" -> "fixed"), not warned about at each fit
    with torch.random.fork_rng(), quiet(IdentifiabilityWarning), threadpool_limits(limits=1):
        torch.manual_seed(cfg.seed)
        # 1-2. the twin, poses in the seed's box on one IK branch, tracker measurements at both loads
        c = _setup(cfg)
        rep.log(f"{len(c.q_all)} poses sampled on one IK branch; training {cfg.n_train} at {cfg.base_payload_kg:g} kg")
        n_tasks = cfg.n_source_repeats * len(BASE_MODELS) + (len(cfg.transfer_sizes) + 1) * cfg.n_repeats
        rep.start(n_tasks, f"seed 004: {n_tasks} repeated cases")
        # 3. base load: OOA-DNN, DNN, PSO-DNN and ELM over repeated trainings; the best OOA-DNN is the source
        base, base_errs, source = _base_load(c, store, rep)
        # 6. physics beyond geometry: geometry + joint compliance, the hybrid, zero-shot at the heavier load
        phys, phys_errs = _physics_stage(c, rep)
        # 4-5. the heavier load: the source as is, from scratch, transfer, physics refitted, over sample sizes
        heavy, heavy_errs = _heavy_load(c, source, phys, phys_errs["zero-shot"], store, rep)
        rep.stop()
        log_reused(rep, store, n_tasks)
        # the cause check (backlash) and planned base-load poses (not in the seed)
        phys["backlash_sensitivity"] = _backlash_check(c, phys_errs["zero_noise"], rep)
        planned = _planned_zero_shot(c, rep) if cfg.plan_candidates else None
        phys["planned"] = None if planned is None else {k: v for k, v in planned.items() if k != "errors"}
        heavy["strategies"] = _strategies(c, heavy.pop("strategy_rows"), rep)  # computed with the draws

    results = {**header(cfg, "heavy6 (seed 004): OOA-DNN compensation and transfer learning to a heavier load"),
               "interpretation": INTERPRETATION, "paper": PAPER, "twin": c.twin.truth(),
               "summary": heavy_load_summary(dataclasses.asdict(cfg), c.before, c.heavy_before, base, phys, heavy,
                                                 planned, BASE_MODELS), "base_load": base, "heavy_load": heavy,
               "physics": phys, "time_s": time.perf_counter() - t0}
    write_json_atomic(out / "results.json", results)
    write_text_atomic(out / "tables.md", heavy_load_tables(results, dataclasses.asdict(cfg), PAPER, BASE_MODELS))
    heavy_load_figures(out, dataclasses.asdict(cfg), c.before_e, c.heavy_before_e,
                       {**base_errs, "physics": phys_errs["base"]}, heavy_errs, heavy, phys, BASE_MODELS)
    rep.log(f"done in {results['time_s']:.1f} s, wrote {out}")
    return results


def _seeds(rng, n: int = 4096):
    """A stream of task seeds drawn at once from ``rng``."""
    return iter(int(v) for v in rng.integers(0, 2**31 - 1, size=n))


def _setup(cfg: HeavyLoadConfig) -> SimpleNamespace:
    """What every stage shares: the seed streams, robot, twin, poses (training, target-load pool, held-out), the
    measurements at both loads, the uncompensated landings and ``evaluate`` (landing statistics at the held-out
    targets of predicted errors)."""
    from ..calibrate.poses import relative_pose_features, sample_box_poses
    from ..simulate import make_twin

    ss = np.random.SeedSequence([cfg.seed, 4])
    # the sixth stream (PSO-DNN and ELM seeds and noise) leaves the first five as they were without those rows,
    # the seventh (physical model: noise and ELM seeds) the first six, the eighth (planned base-load poses:
    # candidates and noise) the first seven
    s_twin, s_pose, s_noise, s_sub, s_net, s_more, s_phys, s_plan = (np.random.default_rng(c) for c in ss.spawn(8))
    c = SimpleNamespace(cfg=cfg, s_sub=s_sub, s_phys=s_phys, s_plan=s_plan, ns=_seeds(s_net), more=_seeds(s_more),
                        ps=_seeds(s_phys), noise=lambda: int(s_noise.integers(0, 2**31 - 1)))
    c.robot = robot = _robot(cfg)
    c.twin = twin = make_twin(robot, dh_error_mm=cfg.dh_error_mm, dh_error_deg=cfg.dh_error_deg,
                              measurement="base_position", compliance=cfg.compliance,
                              link_mass_kg=list(cfg.link_mass_kg), noise_mm=cfg.noise_mm,
                              payload_kg=cfg.base_payload_kg, com_fraction=list(cfg.com_fraction),
                              payload_com_mm=list(cfg.payload_com_mm), backlash=cfg.backlash_rad, seed=s_twin)
    c.q_ref, c.ref, c.pool = _reference_q(robot, cfg), _reference_rpy(cfg), max(cfg.transfer_sizes)
    c.q_all, c.T_all = sample_box_poses(robot, cfg.n_train + c.pool + cfg.n_test, cfg.box_mm,
                                        np.deg2rad(cfg.orientation_half_range_deg), c.ref, c.q_ref, s_pose)
    c.X_all = relative_pose_features(c.T_all, c.ref)  # the compensators' features, for fine-tuning their networks
    n = cfg.n_train
    c.tr, c.hp, c.te = slice(0, n), slice(n, n + c.pool), slice(n + c.pool, None)
    # training data: commanded pose -> measured position minus commanded position
    c.base_noise = c.noise()
    c.P_base = twin.measure(c.q_all[c.tr], payload_kg=cfg.base_payload_kg, seed=c.base_noise)
    c.P_heavy = twin.measure(c.q_all[c.hp], payload_kg=cfg.heavy_payload_kg, seed=c.noise())
    c.Y_base, c.Y_heavy = c.P_base - c.T_all[c.tr, :3, 3], c.P_heavy - c.T_all[c.hp, :3, 3]
    c.Tt, c.qt, c.Xt = c.T_all[c.te], c.q_all[c.te], c.X_all[c.te]

    def evaluate(pred, payload, before_e=None, noise_seed=None):
        return _evaluate(twin, robot, c.Tt, c.qt, pred, payload, c.noise() if noise_seed is None else noise_seed,
                         before_e)

    c.evaluate = evaluate
    c.before_e, c.before = evaluate(None, cfg.base_payload_kg)
    c.heavy_before_e, c.heavy_before = evaluate(None, cfg.heavy_payload_kg)
    return c


def _base_load(c, store, rep) -> tuple[dict, dict, dict]:
    """The seed's four base-load models, ``n_source_repeats`` trainings each (tasks): the record (before, runs,
    medians, source index), the first run's landing errors per model, and the transfer source's network."""
    cfg, tasks = c.cfg, []
    for r in range(cfg.n_source_repeats):  # seeds drawn here in the serial loop's order (network, then noise)
        for name in BASE_MODELS:
            seed, eval_seed = (next(c.ns), c.noise()) if name in ("dnn", "ooa_dnn") else (next(c.more), next(c.more))
            tasks.append(Task(f"base/repeat={r}/{name}", _base_task, (cfg, c.robot, c.twin, name, seed, eval_seed,
                                                                      c.T_all[c.tr], c.Y_base, c.Tt, c.qt, c.before_e)))

    def done(task, res):
        rep.advance()
        r, name = task.key.split("/")[1:]
        st = res["stats"]
        rep.log(f"base load {BASE_MODELS[name][0]} run {int(r.split('=')[1]) + 1}/{cfg.n_source_repeats}: mean "
                f"{st['mean']:.3f} mm ({st['reduction_pct']['mean']:.1f} %), {st['time_s']:.1f} s")

    runs, errs, src = {k: [] for k in BASE_MODELS}, {}, []
    for key, res in run_keyed(tasks, store, done).items():
        name = key.rsplit("/", 1)[1]
        runs[name].append(res["stats"])
        errs.setdefault(name, res["e"])
        if name == "ooa_dnn":
            src.append(res["net"])
    best = int(np.argmin([_val_mse(s["history"]) for s in src]))
    return ({"before": c.before, "runs": runs, "median": {k: median_stats(v) for k, v in runs.items()},
             "source_index": best}, errs, src[best])


def _physics_stage(c, rep) -> tuple[dict, dict]:
    """The physical model (geometry + joint compliance, LM) and the hybrid (an ELM on its residuals) at the base
    load, both zero-shot at the heavier load, and their residuals on base-load poses neither was fitted on."""
    cfg, ev = c.cfg, c.evaluate
    B, H, Tt, qt = cfg.base_payload_kg, cfg.heavy_payload_kg, c.Tt, c.qt
    q_b, T_b, P = c.q_all[c.tr], c.T_all[c.tr], c.P_base
    ts = time.perf_counter()
    phys = _physics(cfg, c.robot).fit(q_b, P, payload_kg=np.full(cfg.n_train, B))
    phys_time = time.perf_counter() - ts
    phys_e, phys_base = ev(_physics_error(phys, qt, Tt, B), B, c.before_e, next(c.ps))
    phys_base["time_s"] = phys_time
    ts = time.perf_counter()  # size and penalty by validation, kept for the sweep
    hyb, choice, grid = _fit_elm(cfg, T_b, phys.residuals(q_b, P, payload_kg=B), next(c.ps))
    hyb_time = time.perf_counter() - ts
    _, hyb_base = ev(_physics_error(phys, qt, Tt, B) + hyb.predict(Tt), B, c.before_e, next(c.ps))
    hyb_base.update(n_hidden=choice["n_hidden"], alpha=choice["alpha"], time_s=phys_time + hyb_time)
    zero_noise = next(c.ps)  # the heavier load from the payload mass alone: zero target-load samples
    zero_e, zero = ev(_physics_error(phys, qt, Tt, H), H, c.heavy_before_e, zero_noise)
    _, hyb_zero = ev(_physics_error(phys, qt, Tt, H) + hyb.predict(Tt), H, c.heavy_before_e, next(c.ps))
    perm = c.s_phys.permutation(cfg.n_train)  # held out: base-load poses neither stage was fitted on
    n_val = max(1, int(round(cfg.n_train * cfg.val_fraction)))
    va, fi = perm[:n_val], perm[n_val:]
    p_fi = _physics(cfg, c.robot).fit(q_b[fi], P[fi], payload_kg=B)
    h_fi = _elm(cfg, choice["n_hidden"], choice["alpha"], next(c.ps)).fit(T_b[fi], p_fi.residuals(q_b[fi], P[fi],
                                                                                                 payload_kg=B))
    r_va = p_fi.residuals(q_b[va], P[va], payload_kg=B)
    comp = _compliances(phys)
    rep.log(f"physical model at {B:g} kg: mean {phys_base['mean']:.3f} mm, hybrid {hyb_base['mean']:.3f} mm; "
            f"zero-shot at {H:g} kg {zero['mean']:.3f} mm (hybrid {hyb_zero['mean']:.3f}); compliance "
            + ", ".join(f"{k} {v:.3f}" for k, v in comp.items()) + " urad/(N m); fixed by the "
            f"identifiability test: {', '.join(phys.fixed_) or 'none'}")
    return ({"base_load": phys_base, "hybrid_base_load": hyb_base, "zero_shot": zero, "hybrid_zero_shot": hyb_zero,
             "compliance_urad_per_nm": comp, "compliance_std_error_urad_per_nm": _compliance_std_errors(phys),
             "twin_compliance_urad_per_nm": {f"j{i + 1}": 1e6 * float(v) for i, v in enumerate(c.twin.compliance)},
             "identified": list(phys.identified_), "fixed": list(phys.fixed_),
             "hybrid_elm": {**choice, "grid": grid},
             "held_out_base_load": {"n": int(n_val), "physics_rmse_mm": landing_stats(r_va)["rmse"],
                                    "hybrid_rmse_mm": landing_stats(r_va - h_fi.predict(T_b[va]))["rmse"]}},
            {"base": phys_e, "zero-shot": zero_e, "zero_noise": zero_noise})


def _heavy_load(c, source, phys, zero_e, store, rep) -> tuple[dict, dict]:
    """The heavier load: the source OOA-DNN as is, then per sample size and draw (tasks) a DNN from scratch,
    transfer, the physical model refitted and its hybrid; and the strategy comparison's draws (tasks)."""
    cfg = c.cfg
    src_e, as_is = c.evaluate(TrainedNet.from_payload(source).predict(c.Xt), cfg.heavy_payload_kg, c.heavy_before_e)
    rep.log(f"heavy load {cfg.heavy_payload_kg:g} kg: before {c.heavy_before['mean']:.3f} mm, "
            f"source as is {as_is['mean']:.3f} mm")
    shared = {"T_tr": c.T_all[c.tr], "q_tr": c.q_all[c.tr], "P_base": c.P_base, "T_hp": c.T_all[c.hp],
              "X_hp": c.X_all[c.hp], "q_hp": c.q_all[c.hp], "P_heavy": c.P_heavy, "Y_heavy": c.Y_heavy, "Tt": c.Tt,
              "qt": c.qt, "Xt": c.Xt, "heavy_before_e": c.heavy_before_e, "hyb_choice": phys["hybrid_elm"]}
    tasks = []
    for n in cfg.transfer_sizes:  # seeds in the serial loop's order: the draw, the network, the noises
        for r in range(cfg.n_repeats):
            idx = c.s_sub.permutation(c.pool)[:n]
            seeds = (next(c.ns), c.noise(), c.noise(), next(c.ps), next(c.ps), next(c.ps))
            tasks.append(Task(f"heavy/n={n}/repeat={r}", _draw_task, (cfg, c.robot, c.twin, source, idx, seeds, shared,
                                                                      n == cfg.transfer_main and r == 0)))
    for r in range(cfg.n_repeats):
        idx = c.s_sub.permutation(c.pool)[: cfg.strategy_n]
        tasks.append(Task(f"strategies/repeat={r}", _strategy_task, (cfg, c.robot, c.twin, source, idx, next(c.ns),
                                                                     [c.noise() for _ in STRATEGIES], shared)))

    def done(task, res):
        rep.advance()
        if task.key.startswith("heavy/"):
            n, r = (int(v.split("=")[1]) for v in task.key.split("/")[1:])
            rep.log(f"n = {n} draw {r + 1}/{cfg.n_repeats}: scratch {res['rows']['scratch']['mean']:.3f} mm, "
                    f"transfer {res['rows']['transfer']['mean']:.3f} mm, physics "
                    f"{res['rows']['physics']['mean']:.3f} mm")

    res = run_keyed(tasks, store, done)
    sweep, errs = {}, {"physics zero-shot": zero_e}
    for n in cfg.transfer_sizes:
        rows = {"scratch": [], "transfer": [], "physics": [], "hybrid": [], "held_out": []}
        for r in range(cfg.n_repeats):
            d = res[f"heavy/n={n}/repeat={r}"]
            for name in rows:
                if name in d["rows"]:
                    rows[name].append(d["rows"][name])
            errs.update(d["errors"])
        if not rows["held_out"]:
            del rows["held_out"]
        sweep[str(n)] = {**{name: median_stats(v) for name, v in rows.items()}, "repeats": rows}
        rep.log(f"n = {n}: " + ", ".join(f"{k} {sweep[str(n)][k]['mean']:.3f} mm" for k in ("scratch", "transfer",
                                                                                             "physics", "hybrid"))
                + f" (median of {cfg.n_repeats})")
    return ({"before": c.heavy_before, "source_as_is": as_is, "sweep": sweep,
             "strategy_rows": {k: [res[f"strategies/repeat={r}"][k] for r in range(cfg.n_repeats)]
                               for k in STRATEGIES}},
            {**errs, "source as is": src_e})


def _strategies(c, rows: dict, rep) -> dict:
    """Seed 4.1: the three fine-tuning strategies on the same draws (medians over the draws)."""
    med = {k: median_stats(v) for k, v in rows.items()}
    rep.log("strategies at n = {}: {}".format(c.cfg.strategy_n, ", ".join(f"{k} {v['mean']:.3f} mm"
                                                                            for k, v in med.items())))
    return {"n": c.cfg.strategy_n, "median": med, "repeats": rows}


def _backlash_check(c, zero_noise: int, rep) -> list[dict]:
    """The physical model's zero-shot prediction on twins that differ from this one only in their backlash (same
    poses, same noise)."""
    from ..calibrate.poses import landing_errors

    cfg, q_b, sens = c.cfg, c.q_all[c.tr], []
    B, H = cfg.base_payload_kg, cfg.heavy_payload_kg
    for b in cfg.backlash_sensitivity_rad:
        tw_b = dataclasses.replace(c.twin, backlash=float(b))
        cal_b = _physics(cfg, c.robot).fit(q_b, tw_b.measure(q_b, payload_kg=B, seed=c.base_noise), payload_kg=B)
        e_b, et_b = landing_errors(tw_b, c.robot, c.Tt, c.qt, _physics_error(cal_b, c.qt, c.Tt, H), H, zero_noise,
                                   return_true=True)
        st_b = landing_stats(e_b, true_err=et_b)
        sens.append({"backlash_rad": float(b), "mean": st_b["mean"], "max": st_b["max"],
                     "true_mean": st_b["true"]["mean"], "compliance_urad_per_nm": _compliances(cal_b)})
    if sens:
        rep.log("physical model zero-shot at {:g} kg vs twin backlash: {}".format(H, ", ".join(
            f"{v['backlash_rad']:g} rad {v['mean']:.3f} mm" for v in sens)))
    return sens


