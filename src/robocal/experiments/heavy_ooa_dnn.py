"""Seed 004 end to end: OOA-DNN position-error compensation of a heavy-load robot, and transfer to a heavier load.

Pipeline (seed 004, sections 2-4), on a digital twin because the seed's data
are not public:

1. Robot: catalog ``heavy6`` (the seed's 3.5 m, 100 kg-class BRTIRUS3511A
   stand-in) with a 250 mm gripper. The true robot
   (:func:`robocal.simulate.make_twin`) has DH errors and joint compliance
   under gravity of heavy links plus the payload at the tool point, so the
   error grows with load (seed Table 3: 60 kg -> 120 kg raises the mean error
   by 0.395 mm). Positions are measured in the robot base frame (the seed
   transforms tracker data there, its equations 1-2) with tracker noise.
2. Poses: a Latin hypercube in the seed's sampling space (Table 2): a
   400 x 600 x 300 mm box (X, Y, Z) and +-15 deg on each of u, v, w around a
   tool pointing down. Each pose is solved by batched DLS inverse kinematics
   of the nominal robot from one reference configuration (one IK branch, as a
   controller would). The network input is the commanded pose
   ``(x, y, z, u, v, w)``: mm, and radians relative to the reference
   orientation (``R = Rz(w) Ry(v) Rx(u)`` of the rotation from the reference),
   the output the measured position error ``E = p_measured - p_commanded``
   (mm, 3 components).
3. Base load (seed 60 kg, 1500 training poses): a 6 x 13 ReLU DNN
   (:class:`robocal.nn.models.DNN`, the seed's Bayesian-search pick) trained
   from random (He) weights, and the same network whose initial weights the
   osprey optimisation algorithm chose (``robocal.optim`` "ooa" through
   :func:`robocal.nn.population.init_weights_with_optimizer`), then the same
   gradient training (OOA-DNN).
4. Compensation (seed: "the theoretical values adjusted inversely with their
   predicted errors"): the command sent for a target pose is the target
   position minus the predicted error, orientation unchanged; the nominal IK
   turns it into joint commands, the TRUE twin at that load executes them and
   the tracker measures where the tool lands. Errors are Euclidean distances
   to the target (mean, max, std and reduction %), on held-out poses.
5. Heavier load (seed 120 kg): few target-load samples. Compared: the source
   OOA-DNN applied as is, a DNN trained from scratch on the few samples, and
   transfer (:func:`robocal.nn.transfer.fine_tune` of the source model, the
   seed's best strategy "freeze then unfreeze", 500 iterations, unfrozen at
   200). A sweep over the number of target-load samples, repeated over
   sample draws, gives the gain of transfer over scratch.

Units: mm, radians inside, degrees only in tables; kg.
"""

from __future__ import annotations

import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import DataError, UnreachableError
from ..kinematics.frames import matrix_to_rpy, pose_to_matrix, rpy_to_matrix
from ..report import markdown_table, save_figure_atomic, write_json_atomic, write_text_atomic
from ..nn import torch_threads
from ..nn.transfer import STRATEGIES
from ..validation import check_seed, check_seed_int

__all__ = ["HeavyLoadConfig", "PAPER", "sample_poses", "pose_features", "landing_errors", "error_stats", "run"]

#: Seed 004's own figures (%, mm), shown beside ours. Its Tables 3, 5 and 6
#: (absolute errors) were lost in text extraction; the percentages and
#: differences below are quoted in its text.
PAPER = {
    "base_load_kg": 60.0,
    "heavy_load_kg": 120.0,
    "n_train": 1500,
    "n_test": 100,
    "hidden": "6 x 13",
    "ooa_dnn_mean_reduction_pct": 92.1,
    "ooa_dnn_max_reduction_pct": 91.5,
    "ooa_dnn_std_reduction_pct": 91.0,
    "transfer_n": 150,
    "transfer_mean_reduction_pct": 91.9,
    "transfer_max_reduction_pct": 89.9,
    "transfer_std_reduction_pct": 88.4,
    "load_increase_mean_mm": 0.395,
    "load_increase_std_mm": 0.007,
    "load_increase_max_mm": 0.279,
    "fine_tune_iterations": 500,
    "unfreeze_iteration": 200,
    "r2_above_0_95_from_n": 120,
}

INTERPRETATION = {
    "data": "the seed's measurements are not public: a heavy6 digital twin (DH errors + joint compliance under "
            "gravity and payload + tracker noise) stands in; its load sensitivity is set so that 60 -> 120 kg adds "
            "about the seed's 0.4 mm of mean error",
    "input": "commanded pose (x, y, z, u, v, w); u, v, w are the roll-pitch-yaw angles of the rotation from the "
             "reference orientation (tool pointing down), so the +-15 deg ranges are continuous",
    "compensation": "one-shot: command = target position - predicted error (orientation unchanged), as the seed",
    "ooa_init": "OOA searches the network's weight vector in [-bound, bound]^n_weights for the lowest training MSE "
                "(population evaluated in one batch); gradient training (Adam, same budget as the random-init "
                "DNN) starts from its best",
    "scratch": "the from-scratch DNN on the few target-load samples gets the base-load training configuration "
               "(random He init, same network)",
    "transfer": "robocal.nn.transfer.fine_tune of the source OOA-DNN with the source scalers, the seed's "
                "freeze-then-unfreeze strategy (hidden layers frozen for the first unfreeze_epoch iterations)",
    "table_parameters": "the seed's Table 4 (algorithm parameters) was lost; Adam, learning rate and OOA "
                        "population/iterations are ours (config)",
}


@dataclass(frozen=True)
class HeavyLoadConfig:
    """Configuration of the seed 004 experiment (mm, kg; degrees at the border).

    Attributes
    ----------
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
        Independent trainings per base-load method; medians reported, the best
        OOA-DNN by validation MSE is the transfer source (the seed keeps the best-scoring model).
    hidden, activation : network (seed: 6 hidden layers of 13).
    epochs, lr, batch_size, patience, val_fraction : base-load training (Adam).
    ooa_pop, ooa_iter, ooa_bound : OOA initial-weight search.
    fine_tune_epochs, unfreeze_epoch, fine_tune_lr, strategy : transfer (seed: 500, 200).
    strategy_n : int
        Target-load samples of the comparison of the three fine-tuning strategies (seed: 300).
    dh_error_mm, dh_error_deg, compliance, link_mass_kg, noise_mm : the twin.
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

    def __post_init__(self) -> None:
        for k in ("n_train", "n_test", "n_repeats", "n_source_repeats", "epochs", "ooa_pop", "ooa_iter",
                  "fine_tune_epochs"):
            v = getattr(self, k)
            if int(v) != v or v < 1:
                raise DataError(f"config.{k} must be a positive integer, got {v!r}.")
        if not self.transfer_sizes or min(self.transfer_sizes) < 5:
            raise DataError(f"config.transfer_sizes must hold sizes >= 5, got {self.transfer_sizes}.")
        if self.transfer_main not in self.transfer_sizes:
            raise DataError(f"config.transfer_main={self.transfer_main} must be one of transfer_sizes "
                            f"{self.transfer_sizes}; add it there.")
        if self.strategy not in STRATEGIES:
            raise DataError(f"config.strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}.")
        if not 5 <= int(self.strategy_n) <= max(self.transfer_sizes):
            raise DataError(f"config.strategy_n must be in 5..max(transfer_sizes)={max(self.transfer_sizes)} "
                            f"(it draws from the same target-load pool), got {self.strategy_n}.")
        if not 0 <= self.base_payload_kg < self.heavy_payload_kg:
            raise DataError(f"config loads must satisfy 0 <= base_payload_kg < heavy_payload_kg, got "
                            f"{self.base_payload_kg} and {self.heavy_payload_kg}.")
        if not 0 < self.orientation_half_range_deg < 90:
            raise DataError(f"config.orientation_half_range_deg must be in (0, 90), got {self.orientation_half_range_deg}.")
        if int(self.unfreeze_epoch) != self.unfreeze_epoch or not 0 <= self.unfreeze_epoch < self.fine_tune_epochs:
            raise DataError(f"config.unfreeze_epoch must be an integer in 0..fine_tune_epochs-1="
                            f"{int(self.fine_tune_epochs) - 1} (freeze then unfreeze would otherwise never unfreeze "
                            f"and quietly become 'freeze'), got {self.unfreeze_epoch!r}; lower unfreeze_epoch or "
                            "raise fine_tune_epochs.")
        if not 0.0 < float(self.val_fraction) <= 0.5:
            raise DataError(f"config.val_fraction must be in (0, 0.5] (the validation split drives early stopping "
                            f"and the choice of the transfer source), got {self.val_fraction!r}; use e.g. 0.1.")
        b = np.asarray(self.box_mm, float)
        if b.shape != (2, 3) or np.any(b[0] >= b[1]):
            raise DataError(f"config.box_mm must be ((x0, y0, z0), (x1, y1, z1)) with min < max, got {self.box_mm}.")

    @classmethod
    def quick(cls) -> "HeavyLoadConfig":
        """Reduced sizes for tests: 3 heavy-load draws (the median of one draw at 20 samples is not a
        result: one unlucky draw doubled it), about 45 s on one core."""
        return cls(n_train=400, n_test=80, transfer_sizes=(20, 100), transfer_main=100, n_repeats=3,
                   n_source_repeats=1, epochs=600, patience=200, ooa_pop=16, ooa_iter=10, fine_tune_epochs=300,
                   unfreeze_epoch=100, strategy_n=100)


# ----------------------------------------------------------------------------- poses
def _robot(cfg: HeavyLoadConfig):
    from ..robots import get

    return get("heavy6").replace(tool=np.asarray(cfg.tool_mm, float))


def _reference_q(robot, cfg: HeavyLoadConfig) -> np.ndarray:
    """IK of the box centre with the reference orientation, from an elbow-up, non-flipped wrist start; (6,)."""
    from ..simulate.sampling import ik_dls

    b = np.asarray(cfg.box_mm, float)
    T = pose_to_matrix(np.concatenate([b.mean(axis=0), np.deg2rad(cfg.reference_rpy_deg)])[None])
    q, ok = ik_dls(robot, T, np.deg2rad([0.0, 0.0, 20.0, 0.0, 70.0, 0.0])[None])
    if not ok[0]:
        raise UnreachableError(f"the centre of config.box_mm {cfg.box_mm} is not reachable by heavy6 with "
                               f"orientation {cfg.reference_rpy_deg} deg; move the box into the workspace.")
    return q[0]


def sample_poses(robot, n: int, cfg: HeavyLoadConfig, q_ref, seed=None) -> tuple[np.ndarray, np.ndarray]:
    """Latin hypercube of target poses in the seed's sampling space, solved on one IK branch.

    Parameters
    ----------
    robot : SerialRobot
        Nominal robot.
    n : int
        Poses wanted.
    cfg : HeavyLoadConfig
    q_ref : ndarray, shape (6,)
        IK start for every pose (keeps all on one branch), rad.
    seed : int, Generator or None

    Returns
    -------
    q : ndarray, shape (n, 6)
        Nominal joint commands, rad.
    T : ndarray, shape (n, 4, 4)
        Target tool frames (mm).
    """
    from scipy.stats import qmc

    from ..simulate.sampling import ik_dls

    rng = check_seed(seed)
    b = np.asarray(cfg.box_mm, float)
    h = np.deg2rad(cfg.orientation_half_range_deg)
    m = int(n) + max(5, int(0.05 * n))
    u = qmc.LatinHypercube(d=6, rng=rng).random(m)
    pos = b[0] + u[:, :3] * (b[1] - b[0])
    rel = (2.0 * u[:, 3:] - 1.0) * h
    R = rpy_to_matrix(np.deg2rad(cfg.reference_rpy_deg))[None] @ rpy_to_matrix(rel)
    T = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
    T[:, :3, :3] = R
    T[:, :3, 3] = pos
    q, ok = ik_dls(robot, T, q_ref[None])
    near = np.all(np.abs(q - q_ref) < np.deg2rad(90.0), axis=1)
    keep = np.flatnonzero(ok & near)[: int(n)]
    if keep.size < n:
        raise UnreachableError(f"only {keep.size} of {n} poses in config.box_mm were reached on one IK branch; "
                               "move or shrink the box or the orientation range.")
    return q[keep], T[keep]


def pose_features(T, cfg: HeavyLoadConfig) -> np.ndarray:
    """The seed's network input (x, y, z, u, v, w) of tool frames.

    Parameters
    ----------
    T : ndarray, shape (M, 4, 4)
        Commanded tool frames, mm.
    cfg : HeavyLoadConfig

    Returns
    -------
    ndarray, shape (M, 6)
        Position (mm) and the roll-pitch-yaw angles (rad) of the rotation from
        the reference orientation (``R_ref^T R``).
    """
    T = np.asarray(T, float)
    Rr = rpy_to_matrix(np.deg2rad(cfg.reference_rpy_deg))
    rel = np.einsum("ji,mjk->mik", Rr, T[:, :3, :3])
    return np.concatenate([T[:, :3, 3], matrix_to_rpy(rel)], axis=1)


def landing_errors(twin, robot, T_target, q_target, correction, payload_kg: float, seed, *,
                   return_true: bool = False):
    """Command ``target - correction``, execute on the true twin, measure the landing error.

    Parameters
    ----------
    twin : TwinRobot
    robot : SerialRobot
        Nominal robot (its IK turns the command into joints).
    T_target : ndarray, shape (M, 4, 4)
        Target tool frames, mm.
    q_target : ndarray, shape (M, 6)
        Nominal IK of the targets (start of the command's IK), rad.
    correction : ndarray, shape (M, 3) or None
        Predicted position error subtracted from the target position, mm (None: no compensation).
    payload_kg : float
    seed : int or Generator
        Tracker noise.
    return_true : bool
        Also return the noise-free landing error (what the tracker noise hides).

    Returns
    -------
    ndarray, shape (M, 3)
        Measured landing position minus target position, mm.
    ndarray, shape (M, 3)
        Noise-free landing error, mm (only with ``return_true``).
    """
    from ..simulate.sampling import ik_dls

    if correction is None:
        q = q_target
    else:
        Tc = np.array(T_target, float, copy=True)
        Tc[:, :3, 3] -= np.asarray(correction, float)
        q, ok = ik_dls(robot, Tc, q_target)
        if not ok.all():
            raise UnreachableError(f"{int((~ok).sum())} of {len(ok)} compensated commands (target - predicted error) "
                                   "have no IK solution near their target; shrink config.box_mm or "
                                   "config.orientation_half_range_deg to keep the poses away from the workspace "
                                   "border, or check that the predicted errors are of the size of the robot's "
                                   "(mm, not m).")
    p = T_target[:, :3, 3]
    measured = twin.measure(q, payload_kg=payload_kg, seed=seed) - p
    if return_true:
        return measured, twin.base_frame_positions(q, payload_kg=payload_kg) - p
    return measured


def error_stats(e, before=None, e_true=None) -> dict:
    """Mean, max, std and RMS of Euclidean errors (mm), reductions (%) against ``before`` stats.

    Parameters
    ----------
    e : array_like, shape (M, 3)
        Measured landing errors, mm.
    before : dict, optional
        Stats of the uncompensated errors (adds ``*_reduction_pct``).
    e_true : array_like, shape (M, 3), optional
        Noise-free landing errors (adds ``true_mean_mm``, ``true_max_mm``).

    Returns
    -------
    dict
        ``mean_mm``, ``max_mm``, ``std_mm`` (sample std, ddof=1) and ``rmse_mm``
        (root mean square) of the per-pose Euclidean error norms, mm; plus the
        optional keys above.
    """
    n = np.linalg.norm(np.asarray(e, float), axis=1)
    s = {"mean_mm": float(n.mean()), "max_mm": float(n.max()), "std_mm": float(n.std(ddof=1)),
         "rmse_mm": float(np.sqrt(np.mean(n * n)))}
    if e_true is not None:
        nt = np.linalg.norm(np.asarray(e_true, float), axis=1)
        s["true_mean_mm"] = float(nt.mean())
        s["true_max_mm"] = float(nt.max())
    if before is not None:
        for k in ("mean", "max", "std"):
            s[f"{k}_reduction_pct"] = float(100.0 * (1.0 - s[f"{k}_mm"] / before[f"{k}_mm"]))
    return s


# ----------------------------------------------------------------------------- networks
def _train_config(cfg: HeavyLoadConfig):
    from ..nn import TrainConfig

    return TrainConfig(epochs=cfg.epochs, lr=cfg.lr, batch_size=cfg.batch_size, patience=cfg.patience,
                       val_fraction=cfg.val_fraction)


def _fit(cfg: HeavyLoadConfig, X, Y, seed: int, init: str | None):
    from ..nn import build_model, train

    model = build_model("dnn", 6, 3, hidden=tuple(cfg.hidden), activation=cfg.activation, seed=seed)
    ip = dict(pop_size=cfg.ooa_pop, max_iter=cfg.ooa_iter, bound=cfg.ooa_bound) if init else None
    return train(model, X, Y, _train_config(cfg), seed=seed, init=init, init_params=ip)


def _fine_tune(cfg: HeavyLoadConfig, source, X, Y, seed: int, strategy: str | None = None):
    from ..nn import TrainConfig
    from ..nn.transfer import fine_tune

    tc = TrainConfig(epochs=cfg.fine_tune_epochs, lr=cfg.fine_tune_lr, batch_size=None, patience=None,
                     val_fraction=cfg.val_fraction)
    return fine_tune(source, X, Y, strategy=strategy or cfg.strategy, unfreeze_epoch=cfg.unfreeze_epoch, config=tc, seed=seed)


def _val_mse(net) -> float:
    h = net.history
    v = h.get("val_loss") or h.get("train_loss")
    return float(np.min(v)) if v else float("inf")


# ----------------------------------------------------------------------------- run
@torch_threads(1)
def run(out_dir, *, quick: bool = False, seed: int = 0, progress: bool = False,
        config: HeavyLoadConfig | None = None) -> dict:
    """Run the seed 004 experiment and write ``results.json``, ``tables.md`` and figures.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    quick : bool
        Reduced sizes (:meth:`HeavyLoadConfig.quick`).
    seed : int
        Master seed: twin errors, poses, noise, networks.
    progress : bool
        Print one line per stage to stderr.
    config : HeavyLoadConfig, optional
        Overrides ``quick``.

    Torch runs on one thread inside (restored afterwards), so the numbers do
    not depend on the machine's core count.

    Returns
    -------
    dict
        The content of ``results.json``; ``summary`` is a flat dict of floats.
    """
    import torch

    from ..simulate import make_twin

    seed = check_seed_int(seed)  # the SeedSequence entropy: rejected before anything is written
    cfg = config or (HeavyLoadConfig.quick() if quick else HeavyLoadConfig())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if progress:
            print(f"[heavy-load {time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    ss = np.random.SeedSequence([seed, 4])
    s_twin, s_pose, s_noise, s_sub, s_net = (np.random.default_rng(c) for c in ss.spawn(5))
    net_seeds = [int(v) for v in s_net.integers(0, 2**31 - 1, size=4096)]
    ns = iter(net_seeds)
    noise = lambda: int(s_noise.integers(0, 2**31 - 1))  # noqa: E731

    robot = _robot(cfg)
    twin = make_twin(robot, dh_error_mm=cfg.dh_error_mm, dh_error_deg=cfg.dh_error_deg, measurement="base_position",
                     compliance=cfg.compliance, link_mass_kg=list(cfg.link_mass_kg), noise_mm=cfg.noise_mm,
                     payload_kg=cfg.base_payload_kg, seed=s_twin)
    q_ref = _reference_q(robot, cfg)
    n_heavy_pool = max(cfg.transfer_sizes)
    with torch.random.fork_rng(), warnings.catch_warnings():
        torch.manual_seed(seed)
        q_all, T_all = sample_poses(robot, cfg.n_train + n_heavy_pool + cfg.n_test, cfg, q_ref, s_pose)
        X_all = pose_features(T_all, cfg)
        tr = slice(0, cfg.n_train)
        hp = slice(cfg.n_train, cfg.n_train + n_heavy_pool)
        te = slice(cfg.n_train + n_heavy_pool, None)
        # training data: commanded pose -> measured position minus commanded position
        Y_base = twin.measure(q_all[tr], payload_kg=cfg.base_payload_kg, seed=noise()) - T_all[tr, :3, 3]
        Y_heavy = twin.measure(q_all[hp], payload_kg=cfg.heavy_payload_kg, seed=noise()) - T_all[hp, :3, 3]
        Tt, qt, Xt = T_all[te], q_all[te], X_all[te]
        say(f"{len(q_all)} poses sampled on one IK branch; training {cfg.n_train} at {cfg.base_payload_kg:g} kg")

        def evaluate(pred, payload, before_stats=None):
            e, et = landing_errors(twin, robot, Tt, qt, pred, payload, noise(), return_true=True)
            return e, error_stats(e, before_stats, et)

        # ------------------------------------------------ base load
        before_e, before = evaluate(None, cfg.base_payload_kg)
        heavy_before_e, heavy_before = evaluate(None, cfg.heavy_payload_kg)
        runs = {"dnn": [], "ooa_dnn": []}
        errs = {}
        src_nets = []
        for r in range(cfg.n_source_repeats):
            for name, init in (("dnn", None), ("ooa_dnn", "ooa")):
                ts = time.perf_counter()
                net = _fit(cfg, X_all[tr], Y_base, next(ns), init)
                e, st = evaluate(net.predict(Xt), cfg.base_payload_kg, before)
                st.update(val_mse=_val_mse(net), epochs=int(net.history.get("n_epochs", 0)),
                          best_epoch=int(net.history.get("best_epoch", -1)) + 1,
                          time_s=time.perf_counter() - ts)
                runs[name].append(st)
                errs.setdefault(name, e)
                if name == "ooa_dnn":
                    src_nets.append(net)
                say(f"base load {name} run {r + 1}/{cfg.n_source_repeats}: mean {st['mean_mm']:.3f} mm "
                    f"({st['mean_reduction_pct']:.1f} %), {st['time_s']:.1f} s")
        best = int(np.argmin([_val_mse(n) for n in src_nets]))
        source = src_nets[best]

        # ------------------------------------------------ heavier load
        src_e, source_as_is = evaluate(source.predict(Xt), cfg.heavy_payload_kg, heavy_before)
        say(f"heavy load {cfg.heavy_payload_kg:g} kg: before {heavy_before['mean_mm']:.3f} mm, "
            f"source as is {source_as_is['mean_mm']:.3f} mm")
        sweep = {}
        heavy_errs = {}
        for n in cfg.transfer_sizes:
            rows = {"scratch": [], "transfer": []}
            for r in range(cfg.n_repeats):
                idx = s_sub.permutation(n_heavy_pool)[:n]
                Xs, Ys = X_all[hp][idx], Y_heavy[idx]
                s1 = next(ns)
                for name, fit in (("scratch", lambda: _fit(cfg, Xs, Ys, s1, None)),
                                  ("transfer", lambda: _fine_tune(cfg, source, Xs, Ys, s1))):
                    net = fit()
                    e, st = evaluate(net.predict(Xt), cfg.heavy_payload_kg, heavy_before)
                    rows[name].append(st)
                    if n == cfg.transfer_main and r == 0:
                        heavy_errs[name] = e
            sweep[n] = {name: _median_stats(v) for name, v in rows.items()}
            sweep[n]["repeats"] = {name: v for name, v in rows.items()}
            say(f"n = {n}: scratch {sweep[n]['scratch']['mean_mm']:.3f} mm, "
                f"transfer {sweep[n]['transfer']['mean_mm']:.3f} mm (median of {cfg.n_repeats})")
        # seed 4.1: the three fine-tuning strategies on the same draws
        strat_rows = {k: [] for k in STRATEGIES}
        for r in range(cfg.n_repeats):
            idx = s_sub.permutation(n_heavy_pool)[: cfg.strategy_n]
            Xs, Ys = X_all[hp][idx], Y_heavy[idx]
            s1 = next(ns)
            for k in STRATEGIES:
                net = _fine_tune(cfg, source, Xs, Ys, s1, strategy=k)
                strat_rows[k].append(evaluate(net.predict(Xt), cfg.heavy_payload_kg, heavy_before)[1])
        strategies = {k: _median_stats(v) for k, v in strat_rows.items()}
        say("strategies at n = {}: {}".format(cfg.strategy_n, ", ".join(
            f"{k} {v['mean_mm']:.3f} mm" for k, v in strategies.items())))

    base = {k: _median_stats(v) for k, v in runs.items()}
    main = sweep[cfg.transfer_main]
    summary = {
        "before_mean_error_mm": before["mean_mm"],
        "before_max_error_mm": before["max_mm"],
        "before_std_error_mm": before["std_mm"],
        "dnn_mean_error_mm": base["dnn"]["mean_mm"],
        "dnn_max_error_mm": base["dnn"]["max_mm"],
        "dnn_mean_reduction_pct": base["dnn"]["mean_reduction_pct"],
        "dnn_true_mean_error_mm": base["dnn"]["true_mean_mm"],
        "ooa_dnn_true_mean_error_mm": base["ooa_dnn"]["true_mean_mm"],
        "dnn_epochs": base["dnn"]["epochs"],
        "ooa_dnn_epochs": base["ooa_dnn"]["epochs"],
        "dnn_best_epoch": base["dnn"]["best_epoch"],
        "ooa_dnn_best_epoch": base["ooa_dnn"]["best_epoch"],
        "noise_floor_mean_mm": float(cfg.noise_mm * np.sqrt(8.0 / np.pi)),
        "ooa_dnn_mean_error_mm": base["ooa_dnn"]["mean_mm"],
        "ooa_dnn_max_error_mm": base["ooa_dnn"]["max_mm"],
        "ooa_dnn_std_error_mm": base["ooa_dnn"]["std_mm"],
        "ooa_dnn_mean_reduction_pct": base["ooa_dnn"]["mean_reduction_pct"],
        "ooa_dnn_max_reduction_pct": base["ooa_dnn"]["max_reduction_pct"],
        "ooa_dnn_std_reduction_pct": base["ooa_dnn"]["std_reduction_pct"],
        "heavy_before_mean_error_mm": heavy_before["mean_mm"],
        "heavy_before_max_error_mm": heavy_before["max_mm"],
        "heavy_before_std_error_mm": heavy_before["std_mm"],
        "load_increase_mean_mm": heavy_before["mean_mm"] - before["mean_mm"],
        "load_increase_max_mm": heavy_before["max_mm"] - before["max_mm"],
        "heavy_source_as_is_mean_error_mm": source_as_is["mean_mm"],
        "heavy_scratch_mean_error_mm": main["scratch"]["mean_mm"],
        "heavy_scratch_max_error_mm": main["scratch"]["max_mm"],
        "heavy_transfer_mean_error_mm": main["transfer"]["mean_mm"],
        "heavy_transfer_max_error_mm": main["transfer"]["max_mm"],
        "heavy_scratch_true_mean_error_mm": main["scratch"]["true_mean_mm"],
        "heavy_transfer_true_mean_error_mm": main["transfer"]["true_mean_mm"],
        "heavy_transfer_mean_reduction_pct": main["transfer"]["mean_reduction_pct"],
        "heavy_transfer_max_reduction_pct": main["transfer"]["max_reduction_pct"],
        "heavy_transfer_std_reduction_pct": main["transfer"]["std_reduction_pct"],
        "heavy_transfer_n": float(cfg.transfer_main),
    }
    for n in cfg.transfer_sizes:
        summary[f"heavy_scratch_mean_error_mm_n{n}"] = sweep[n]["scratch"]["mean_mm"]
        summary[f"heavy_transfer_mean_error_mm_n{n}"] = sweep[n]["transfer"]["mean_mm"]
    for k, v in strategies.items():
        summary[f"heavy_strategy_{k}_mean_error_mm"] = v["mean_mm"]
    summary = {k: float(v) for k, v in summary.items()}
    results = {
        "experiment": "heavy6 (seed 004): OOA-DNN compensation and transfer learning to a heavier load",
        "robocal_version": __version__,
        "seed": seed,
        "config": _jsonable_config(cfg),
        "interpretation": INTERPRETATION,
        "paper": PAPER,
        "twin": twin.truth(),
        "summary": summary,
        "base_load": {"before": before, "runs": runs, "median": base, "source_index": best},
        "heavy_load": {"before": heavy_before, "source_as_is": source_as_is,
                       "sweep": {str(n): v for n, v in sweep.items()},
                       "strategies": {"n": cfg.strategy_n, "median": strategies, "repeats": strat_rows}},
        "time_s": time.perf_counter() - t0,
    }
    write_json_atomic(out / "results.json", results)
    write_text_atomic(out / "tables.md", _tables(results, cfg))
    _figures(out, cfg, before_e, errs, heavy_before_e, src_e, heavy_errs, sweep, heavy_before, source_as_is)
    say(f"done, wrote {out}")
    return results


def _median_stats(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if isinstance(rows[0][k], (int, float))]
    return {k: float(np.median([r[k] for r in rows])) for k in keys}


def _jsonable_config(cfg: HeavyLoadConfig) -> dict:
    d = asdict(cfg)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _tables(R: dict, cfg: HeavyLoadConfig) -> str:
    P, S = PAPER, R["summary"]
    b = R["base_load"]
    rows = [{"model": "before compensation", "mean (mm)": b["before"]["mean_mm"], "max (mm)": b["before"]["max_mm"],
             "std (mm)": b["before"]["std_mm"], "noise-free mean (mm)": b["before"]["true_mean_mm"], "mean red. %": None, "max red. %": None, "std red. %": None,
             "paper mean red. %": None, "paper max red. %": None, "paper std red. %": None}]
    for name, label in (("dnn", "DNN (random init)"), ("ooa_dnn", "OOA-DNN")):
        m = b["median"][name]
        rows.append({"model": label, "mean (mm)": m["mean_mm"], "max (mm)": m["max_mm"], "std (mm)": m["std_mm"],
                     "mean red. %": m["mean_reduction_pct"], "max red. %": m["max_reduction_pct"],
                     "std red. %": m["std_reduction_pct"], "noise-free mean (mm)": m["true_mean_mm"],
                     "epochs run": int(m["epochs"]), "best epoch": int(m["best_epoch"]),
                     "paper mean red. %": P["ooa_dnn_mean_reduction_pct"] if name == "ooa_dnn" else None,
                     "paper max red. %": P["ooa_dnn_max_reduction_pct"] if name == "ooa_dnn" else None,
                     "paper std red. %": P["ooa_dnn_std_reduction_pct"] if name == "ooa_dnn" else None})
    h = R["heavy_load"]
    main = h["sweep"][str(cfg.transfer_main)]
    hrows = [{"model": "before compensation", "n target samples": 0, **_row(h["before"])},
             {"model": f"source OOA-DNN ({cfg.base_payload_kg:g} kg) as is", "n target samples": 0,
              **_row(h["source_as_is"])},
             {"model": "DNN from scratch", "n target samples": cfg.transfer_main, **_row(main["scratch"])},
             {"model": f"transfer ({cfg.strategy})", "n target samples": cfg.transfer_main, **_row(main["transfer"]),
              "paper mean red. %": P["transfer_mean_reduction_pct"], "paper max red. %": P["transfer_max_reduction_pct"],
              "paper std red. %": P["transfer_std_reduction_pct"]}]
    srows = []
    for n, v in h["sweep"].items():
        sc, tr = v["scratch"]["mean_mm"], v["transfer"]["mean_mm"]
        srows.append({"n target samples": int(n), "scratch mean (mm)": sc, "transfer mean (mm)": tr,
                      "scratch / transfer": sc / tr, "scratch max (mm)": v["scratch"]["max_mm"],
                      "transfer max (mm)": v["transfer"]["max_mm"]})
    lrows = [{"quantity": "mean error increase (mm)", "ours": S["load_increase_mean_mm"], "paper": P["load_increase_mean_mm"],
              "note": "matched by construction (twin compliance set to it)"},
             {"quantity": "max error increase (mm)", "ours": S["load_increase_max_mm"], "paper": P["load_increase_max_mm"]},
             {"quantity": "std increase (mm)", "ours": h["before"]["std_mm"] - b["before"]["std_mm"],
              "paper": P["load_increase_std_mm"]}]
    st = h["strategies"]
    strows = [{"strategy": k, "mean (mm)": v["mean_mm"], "max (mm)": v["max_mm"],
               "noise-free mean (mm)": v["true_mean_mm"], "mean red. %": v["mean_reduction_pct"]}
              for k, v in st["median"].items()]
    return "\n".join([
        f"# Seed 004: OOA-DNN compensation of heavy6 (seed {R['seed']})\n",
        f"Held-out poses: {cfg.n_test} (paper: {P['n_test']}); errors are tracker-measured landings of the "
        "compensated command on the true twin, Euclidean, mm. Medians over "
        f"{cfg.n_source_repeats} trainings (base load) and {cfg.n_repeats} draws (heavy load). Tracker noise "
        f"{cfg.noise_mm} mm per axis: a perfect compensation still measures a mean of "
        f"{R['summary']['noise_floor_mean_mm']:.3f} mm; the noise-free column is the true landing error. "
        "Epochs run: epochs trained before early stopping (or the budget); best epoch: the epoch (from 1) whose "
        "weights were kept, lowest validation MSE.\n",
        f"## Base load {cfg.base_payload_kg:g} kg, {cfg.n_train} training poses (paper Table 5)\n",
        markdown_table(rows),
        f"## Load {cfg.base_payload_kg:g} kg -> {cfg.heavy_payload_kg:g} kg, uncompensated (paper Table 3)\n",
        markdown_table(lrows),
        f"## Heavy load {cfg.heavy_payload_kg:g} kg, {cfg.transfer_main} target samples (paper Table 6)\n",
        markdown_table(hrows),
        "## Transfer vs scratch over the number of target-load samples (paper Figure 13)\n",
        markdown_table(srows),
        f"## Fine-tuning strategies, {st['n']} target samples (paper Section 4.1: freeze then unfreeze best)\n",
        markdown_table(strows),
    ])


def _row(s: dict) -> dict:
    return {"mean (mm)": s["mean_mm"], "max (mm)": s["max_mm"], "std (mm)": s["std_mm"],
            "noise-free mean (mm)": s.get("true_mean_mm"),
            "mean red. %": s.get("mean_reduction_pct"), "max red. %": s.get("max_reduction_pct"),
            "std red. %": s.get("std_reduction_pct")}


def _figures(out, cfg, before_e, errs, heavy_before_e, src_e, heavy_errs, sweep, heavy_before, source_as_is):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nrm = lambda e: np.linalg.norm(e, axis=1)  # noqa: E731
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    i = np.arange(1, len(before_e) + 1)
    ax = axes[0]
    ax.plot(i, nrm(before_e), "o-", ms=2, lw=0.7, label="before")
    ax.plot(i, nrm(errs["dnn"]), "s-", ms=2, lw=0.7, label="DNN")
    ax.plot(i, nrm(errs["ooa_dnn"]), "^-", ms=2, lw=0.7, label="OOA-DNN")
    ax.set_xlabel("held-out pose"); ax.set_ylabel("position error (mm)")
    ax.set_title(f"{cfg.base_payload_kg:g} kg"); ax.legend(fontsize=7); ax.grid(alpha=0.3)
    ax = axes[1]
    ax.plot(i, nrm(heavy_before_e), "o-", ms=2, lw=0.7, label="before")
    ax.plot(i, nrm(src_e), "d-", ms=2, lw=0.7, label="source as is")
    for k, mk in (("scratch", "s-"), ("transfer", "^-")):
        if k in heavy_errs:
            ax.plot(i, nrm(heavy_errs[k]), mk, ms=2, lw=0.7, label=f"{k} (n={cfg.transfer_main})")
    ax.set_xlabel("held-out pose"); ax.set_title(f"{cfg.heavy_payload_kg:g} kg"); ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, out / "fig_compensation.png")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ns = sorted(sweep)
    ax.plot(ns, [sweep[n]["scratch"]["mean_mm"] for n in ns], "s-", label="DNN from scratch")
    ax.plot(ns, [sweep[n]["transfer"]["mean_mm"] for n in ns], "^-", label="transfer")
    ax.axhline(heavy_before["mean_mm"], color="k", ls="--", lw=0.8, label="before")
    ax.axhline(source_as_is["mean_mm"], color="C3", ls=":", lw=1.0, label="source as is")
    ax.set_xlabel(f"target-load ({cfg.heavy_payload_kg:g} kg) training samples"); ax.set_ylabel("mean error (mm)")
    ax.set_yscale("log"); ax.legend(fontsize=7); ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, out / "fig_transfer_sweep.png")
    plt.close(fig)
