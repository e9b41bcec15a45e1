"""One training loop for every robocal network.

:func:`train` standardises inputs and outputs, holds out a validation split
for early stopping, runs Adam (optionally followed by L-BFGS), records the
loss curves and returns a :class:`TrainedNet` that predicts in the caller's
units. It is seeded: the same seed gives the same weights.
"""

from __future__ import annotations

import contextlib
import copy
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import DataError
from ..validation import check_2d, check_same_length, check_seed

__all__ = ["Standardizer", "TrainConfig", "TrainedNet", "train", "as_2d_target", "torch_dtype", "torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int = 1):
    """Run a block (``with torch_threads(1):``) or a function (``@torch_threads(1)``) with ``n`` torch
    intra-op threads, then restore the previous count.

    Float reductions are summed in a thread-count-dependent order, so a run's
    numbers depend (in the last digits, which training amplifies) on the number
    of threads; experiments pin it so that the same seed gives the same numbers
    on every machine.
    """
    if int(n) < 1:
        raise DataError(f"torch_threads needs n >= 1, got {n}.")
    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def torch_dtype(name) -> torch.dtype:
    """Map ``"float32"`` / ``"float64"`` (or a torch dtype) to a torch dtype."""
    if isinstance(name, torch.dtype):
        return name
    table = {"float32": torch.float32, "float64": torch.float64, "float": torch.float32, "double": torch.float64}
    if str(name) not in table:
        raise DataError(f"dtype must be 'float32' or 'float64', got {name!r}.")
    return table[str(name)]


@dataclass
class Standardizer:
    """Per-column affine scaling ``z = (x - mean) / scale``.

    Attributes
    ----------
    mean, scale : ndarray, shape (d,)
        Column means and standard deviations (a zero std becomes 1).
    """

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> "Standardizer":
        """Fit to x (N, d)."""
        mean = x.mean(axis=0)
        scale = x.std(axis=0)
        scale = np.where(scale > 1e-12 * max(1.0, float(np.abs(mean).max(initial=0.0))), scale, 1.0)
        return cls(mean.astype(float), scale.astype(float))

    @classmethod
    def fit_minmax(cls, x: np.ndarray) -> "Standardizer":
        """Fit to x (N, d) so that each column's training range maps to [-1, 1] (MATLAB ``mapminmax``)."""
        lo, hi = x.min(axis=0), x.max(axis=0)
        half = (hi - lo) / 2.0
        half = np.where(half > 1e-12 * max(1.0, float(np.abs(hi).max(initial=0.0))), half, 1.0)
        return cls(((lo + hi) / 2.0).astype(float), half.astype(float))

    @classmethod
    def identity(cls, d: int) -> "Standardizer":
        """No scaling, d columns."""
        return cls(np.zeros(d), np.ones(d))

    def transform(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.scale

    def inverse(self, z: np.ndarray) -> np.ndarray:
        return z * self.scale + self.mean

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Standardizer":
        return cls(np.asarray(d["mean"], dtype=float), np.asarray(d["scale"], dtype=float))


@dataclass
class TrainConfig:
    """Training settings shared by :func:`train` and the batched trainer.

    Attributes
    ----------
    epochs : int
        Passes over the training data (seed 002 uses 500).
    lr : float
        Adam learning rate.
    batch_size : int or None
        Mini-batch size; None trains full-batch (one Adam step per epoch).
    val_fraction : float
        Share of the data held out for early stopping (0 disables it unless
        validation data are given).
    patience : int or None
        Stop after this many epochs without a validation improvement; the best
        weights are restored. None runs all epochs (still restoring the best).
    weight_decay : float
        L2 penalty added by Adam.
    lbfgs_iter : int
        L-BFGS iterations after Adam (full batch); 0 disables.
    standardize : bool
        Standardise inputs and outputs with training-set statistics.
    scaling : {"standard", "minmax"}
        With ``standardize``: z-scores, or each column's training range mapped
        to [-1, 1] (MATLAB ``mapminmax``, seed 000's BP convention).
    loss_goal : float or None
        Stop as soon as the training MSE (scaled units) is <= this goal, in the
        Adam epochs and in the L-BFGS iterations (seed 000's MSE goal). With a
        goal, L-BFGS runs one iteration at a time and ``history["lbfgs_loss"]``
        records the loss after each.
    dtype : str
        ``"float32"`` or ``"float64"``.
    progress : bool
        Show a rich progress bar.
    """

    epochs: int = 500
    lr: float = 1e-3
    batch_size: int | None = 64
    val_fraction: float = 0.1
    patience: int | None = 100
    weight_decay: float = 0.0
    lbfgs_iter: int = 0
    standardize: bool = True
    scaling: str = "standard"
    loss_goal: float | None = None
    dtype: str = "float32"
    progress: bool = False

    def validate(self) -> "TrainConfig":
        if int(self.epochs) < (0 if int(self.lbfgs_iter) > 0 else 1):
            raise DataError(f"epochs must be >= 1 (or 0 with lbfgs_iter > 0: L-BFGS only), got {self.epochs}.")
        if self.scaling not in ("standard", "minmax"):
            raise DataError(f"scaling must be 'standard' or 'minmax', got {self.scaling!r}.")
        if self.loss_goal is not None and not float(self.loss_goal) >= 0:
            raise DataError(f"loss_goal must be a number >= 0 or None, got {self.loss_goal}.")
        if not (float(self.lr) > 0 and np.isfinite(self.lr)):
            raise DataError(f"lr must be a positive finite number, got {self.lr}.")
        if self.batch_size is not None and int(self.batch_size) < 1:
            raise DataError(f"batch_size must be >= 1 or None (full batch), got {self.batch_size}.")
        if not 0.0 <= float(self.val_fraction) < 1.0:
            raise DataError(f"val_fraction must be in [0, 1), got {self.val_fraction}.")
        if self.patience is not None and int(self.patience) < 1:
            raise DataError(f"patience must be >= 1 or None, got {self.patience}.")
        torch_dtype(self.dtype)
        return self


@dataclass
class TrainedNet:
    """A trained network with its scalers; predicts in the caller's units.

    Attributes
    ----------
    model : torch.nn.Module
        The network (eval mode), mapping standardised inputs to standardised outputs.
    x_scaler, y_scaler : Standardizer
    history : dict
        ``train_loss`` and ``val_loss`` per epoch (MSE in standardised units;
        ``val_loss`` is empty without a validation split), ``best_epoch``,
        ``n_epochs``, ``stop_reason``, ``time_s``.
    """

    model: torch.nn.Module
    x_scaler: Standardizer
    y_scaler: Standardizer
    history: dict = field(default_factory=dict)

    @property
    def dtype(self) -> torch.dtype:
        return next(self.model.parameters()).dtype

    def to_payload(self) -> dict:
        """Plain data (model ``config``, weights as numpy arrays, scalers, history) that
        :meth:`from_payload` turns back into a network predicting exactly as this one; what a task of a
        distributed search returns (no pickle, no torch objects)."""
        return {"config": dict(self.model.config), "dtype": str(self.dtype).replace("torch.", ""),
                "state": {k: v.detach().cpu().numpy().copy() for k, v in self.model.state_dict().items()},
                "x_scaler": self.x_scaler.to_dict(), "y_scaler": self.y_scaler.to_dict(),
                "history": dict(self.history)}

    @classmethod
    def from_payload(cls, payload: dict) -> "TrainedNet":
        """The network :meth:`to_payload` described (same weights bit for bit, eval mode); ``state`` may hold
        numpy arrays or torch tensors (the model files' ``state_dict``)."""
        from .models import build_model

        cfg = dict(payload["config"])
        kind = cfg.pop("kind")
        model = build_model(kind, cfg.pop("n_in"), cfg.pop("n_out"), **cfg)
        model.to(torch_dtype(payload["dtype"]))
        model.load_state_dict({k: v if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v))
                               for k, v in payload["state"].items()})
        model.eval()
        return cls(model, Standardizer.from_dict(payload["x_scaler"]), Standardizer.from_dict(payload["y_scaler"]),
                   dict(payload["history"]))

    def predict(self, x) -> np.ndarray:
        """Predict outputs (N, n_out) for inputs x (N, n_in), in the caller's units."""
        x = check_2d(x, "X")
        z = torch.as_tensor(self.x_scaler.transform(x), dtype=self.dtype)
        with torch.no_grad():
            out = self.model(z).cpu().numpy().astype(float)
        return self.y_scaler.inverse(out)


def as_2d_target(y, name: str = "y") -> np.ndarray:
    """Return a target as (N, k) float array (a 1-D target becomes one column)."""
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2:
        raise DataError(f"{name} must be 1-D (N,) or 2-D (N, k), got shape {y.shape}.")
    from ..validation import check_finite

    return check_finite(y, name)


def _split(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n_val = int(round(n * val_fraction))
    if val_fraction <= 0 or n_val < 1 or n - n_val < 1:
        return np.arange(n), np.arange(0)
    perm = rng.permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def prepare_data(x, y, config: TrainConfig, rng: np.random.Generator, x_val=None, y_val=None,
                 x_scaler: Standardizer | None = None, y_scaler: Standardizer | None = None):
    """Validate, split and standardise (shared with the batched trainer).

    Returns
    -------
    xt, yt, xv, yv : torch tensors (standardised); xv, yv have 0 rows without validation
    x_scaler, y_scaler : Standardizer
    """
    x = check_2d(x, "X")
    y = as_2d_target(y)
    check_same_length(X=x, y=y)
    if x_val is not None:
        xv = check_2d(x_val, "X_val", x.shape[1])
        yv = as_2d_target(y_val, "y_val")
        check_same_length(X_val=xv, y_val=yv)
        xt, yt = x, y
    else:
        tr, va = _split(len(x), float(config.val_fraction), rng)
        xt, yt, xv, yv = x[tr], y[tr], x[va], y[va]
    if len(xt) < 1:
        raise DataError("training data are empty; pass at least one sample.")
    fit = Standardizer.fit_minmax if getattr(config, "scaling", "standard") == "minmax" else Standardizer.fit
    if x_scaler is None:
        x_scaler = fit(xt) if config.standardize else Standardizer.identity(x.shape[1])
    if y_scaler is None:
        y_scaler = fit(yt) if config.standardize else Standardizer.identity(y.shape[1])
    dt = torch_dtype(config.dtype)
    t = lambda a: torch.as_tensor(a, dtype=dt)  # noqa: E731
    return (t(x_scaler.transform(xt)), t(y_scaler.transform(yt)), t(x_scaler.transform(xv)),
            t(y_scaler.transform(yv)), x_scaler, y_scaler)


def _progress(enabled: bool, total: int, label: str):
    """``(bar, close)``: a :func:`robocal.report.progress.progress_bar` over the epochs and the function that ends
    it; the bar does nothing unless ``enabled`` and a terminal."""
    from ..report.progress import progress_bar

    cm = progress_bar(label, total=total, enabled=bool(enabled))
    return cm.__enter__(), lambda: cm.__exit__(None, None, None)


def train(model: torch.nn.Module, x, y, config: TrainConfig | None = None, *, x_val=None, y_val=None,
          seed=None, init: str | None = None, init_params: dict | None = None,
          frozen: list[str] | None = None, unfreeze_epoch: int | None = None,
          x_scaler: Standardizer | None = None, y_scaler: Standardizer | None = None) -> TrainedNet:
    """Train a network on (x, y).

    Parameters
    ----------
    model : torch.nn.Module
        A model from :mod:`robocal.nn.models` (trained in place, then returned inside the result).
    x : array_like, shape (N, n_in)
        Inputs (joint angles in rad, poses in mm / rad).
    y : array_like, shape (N,) or (N, n_out)
        Targets (residual errors, mm).
    config : TrainConfig, optional
    x_val, y_val : array_like, optional
        Validation data for early stopping; default: ``config.val_fraction`` of (x, y).
    seed : int, numpy Generator or None
        Seeds the validation split, the mini-batch order and ``init``.
    init : str, optional
        Choose the initial weights with a robocal.optim optimizer first
        (``"aswo"``, ``"ooa"``, ``"pso"``, ``"ga"``, ...); see
        :func:`robocal.nn.population.init_weights_with_optimizer`.
    init_params : dict, optional
        Keyword arguments for that (``pop_size``, ``max_iter``, ``bound``, optimizer options; a ``seed``
        entry seeds the weight search instead of ``seed``). Its result dict (``mse_before``,
        ``mse_after``, ``n_evals``, ``history_best``) is returned as ``history["init"]``.
    frozen : list of str, optional
        Parameter names kept fixed (transfer learning).
    unfreeze_epoch : int, optional
        Epoch (0-based) from which the ``frozen`` parameters train too.
    x_scaler, y_scaler : Standardizer, optional
        Reuse given scalers (transfer learning) instead of fitting new ones.

    Returns
    -------
    TrainedNet
    """
    config = (config or TrainConfig()).validate()
    rng = check_seed(seed)
    t0 = time.perf_counter()
    dt = torch_dtype(config.dtype)
    model.to(dt)
    xt, yt, xv, yv, xs, ys = prepare_data(x, y, config, rng, x_val, y_val, x_scaler, y_scaler)
    if yt.shape[1] != model.config["n_out"] or xt.shape[1] != model.config["n_in"]:
        raise DataError(
            f"data have {xt.shape[1]} inputs and {yt.shape[1]} outputs but the model expects "
            f"{model.config['n_in']} and {model.config['n_out']}; build the model for these data."
        )
    init_info = None
    if init is not None:
        from .population import init_weights_with_optimizer

        kw = {"seed": rng, **(init_params or {})}  # a "seed" in init_params seeds the weight search alone
        init_info = init_weights_with_optimizer(model, xt, yt, method=init, **kw)

    frozen_set = set(frozen or [])
    named = dict(model.named_parameters())
    unknown = frozen_set - set(named)
    if unknown:
        raise DataError(f"frozen names {sorted(unknown)} are not parameters of the model; use model.layer_groups().")
    for name, p in named.items():
        p.requires_grad_(name not in frozen_set)
    opt = torch.optim.Adam(list(named.values()), lr=float(config.lr), weight_decay=float(config.weight_decay))

    n = xt.shape[0]
    bs = n if config.batch_size is None else min(int(config.batch_size), n)
    torch_gen = torch.Generator()
    torch_gen.manual_seed(int(rng.integers(0, 2**63 - 1)))
    has_val = xv.shape[0] > 0
    train_loss: list[float] = []
    val_loss: list[float] = []
    best = float("inf")
    best_state = copy.deepcopy(model.state_dict())
    best_epoch = -1
    stop_reason = "epochs"
    bar, close_bar = _progress(config.progress, int(config.epochs), f"training {model.config['kind']}: epochs")
    model.train()
    try:
        for epoch in range(int(config.epochs)):
            if unfreeze_epoch is not None and epoch == int(unfreeze_epoch):
                for p in named.values():
                    p.requires_grad_(True)
            if bs == n:
                batches = [None]
            else:
                perm = torch.randperm(n, generator=torch_gen)
                batches = list(torch.split(perm, bs))
            total = torch.zeros((), dtype=dt)
            for idx in batches:
                xb, yb = (xt, yt) if idx is None else (xt[idx], yt[idx])
                opt.zero_grad(set_to_none=True)
                loss = torch.mean((model(xb) - yb) ** 2)
                loss.backward()
                opt.step()
                total = total + loss.detach() * (n if idx is None else len(idx))
            train_loss.append(float(total) / n)
            if has_val:
                with torch.no_grad():
                    vl = float(torch.mean((model(xv) - yv) ** 2))
                val_loss.append(vl)
                score = vl
            else:
                score = train_loss[-1]
            if not np.isfinite(score):
                stop_reason = "non-finite loss"
                break
            if config.loss_goal is not None and train_loss[-1] <= float(config.loss_goal):
                best, best_epoch = score, epoch
                best_state = copy.deepcopy(model.state_dict())
                stop_reason = "goal"
                break
            if score < best:
                best, best_epoch = score, epoch
                best_state = copy.deepcopy(model.state_dict())
            elif (config.patience is not None and epoch - best_epoch >= int(config.patience)
                  and (unfreeze_epoch is None or epoch >= int(unfreeze_epoch))):
                stop_reason = "early stopping"
                break
            bar.advance()
    finally:
        close_bar()
    model.load_state_dict(best_state)
    for p in named.values():
        p.requires_grad_(True)
    lbfgs_loss: list[float] = []
    if int(config.lbfgs_iter) > 0:
        lb = torch.optim.LBFGS(list(named.values()), max_iter=int(config.lbfgs_iter), line_search_fn="strong_wolfe")

        def closure():
            lb.zero_grad()
            loss = torch.mean((model(xt) - yt) ** 2)
            loss.backward()
            return loss

        before = copy.deepcopy(model.state_dict())
        if config.loss_goal is not None:  # one iteration at a time, stopping at the goal
            lb = torch.optim.LBFGS(list(named.values()), max_iter=1, max_eval=25, line_search_fn="strong_wolfe",
                                   tolerance_grad=1e-12, tolerance_change=0.0, history_size=30)
            if stop_reason != "goal":
                for _ in range(int(config.lbfgs_iter)):
                    lb.step(closure)
                    with torch.no_grad():
                        cur = float(torch.mean((model(xt) - yt) ** 2))
                    lbfgs_loss.append(cur)
                    if not np.isfinite(cur) or cur <= float(config.loss_goal):
                        stop_reason = "goal" if np.isfinite(cur) else "non-finite loss"
                        break
        else:
            lb.step(closure)
        with torch.no_grad():
            ref = (xv, yv) if has_val else (xt, yt)
            new = float(torch.mean((model(ref[0]) - ref[1]) ** 2))
        if not np.isfinite(new) or (has_val and new > best):
            model.load_state_dict(before)  # keep Adam's weights when L-BFGS does not help
    model.eval()
    history = {"train_loss": train_loss, "val_loss": val_loss, "best_epoch": int(best_epoch),
               "n_epochs": len(train_loss), "stop_reason": stop_reason, "time_s": time.perf_counter() - t0,
               "lbfgs_loss": lbfgs_loss}
    if init_info is not None:
        history["init"] = init_info
    return TrainedNet(model, xs, ys, history)
