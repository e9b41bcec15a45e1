"""Transfer learning (seed 004): fine-tune a trained model on a new domain.

The source model's weights and scalers are copied into the target model;
fine-tuning then uses one of seed 004's three strategies:

``"freeze"``
    the transferred layers stay fixed; only the layers after them train;
``"none"``
    nothing is frozen; every weight fine-tunes from the transferred values;
``"freeze_then_unfreeze"``
    the transferred layers are frozen for the first ``unfreeze_epoch``
    epochs, then everything trains (the seed unfreezes at epoch 200 of 500).
"""

from __future__ import annotations

import copy

from ..errors import DataError, UnknownNameError
from .train import TrainConfig, TrainedNet, train

__all__ = ["STRATEGIES", "transferred_parameters", "fine_tune"]

STRATEGIES = ("freeze", "none", "freeze_then_unfreeze")


def transferred_parameters(model, n_frozen: int | None = None) -> list[str]:
    """Names of the parameters in the first ``n_frozen`` layers.

    Parameters
    ----------
    model : torch.nn.Module
        A robocal model (has ``layer_groups()``).
    n_frozen : int, optional
        Layers counted from the input side; default: all but the output layer.
    """
    groups = model.layer_groups()
    k = len(groups) - 1 if n_frozen is None else int(n_frozen)
    if not 0 <= k <= len(groups):
        raise DataError(f"n_frozen must be in 0..{len(groups)} for this model, got {n_frozen}.")
    return [name for g in groups[:k] for name in g]


def fine_tune(source: TrainedNet, x, y, strategy: str = "freeze", *, n_frozen: int | None = None,
              unfreeze_epoch: int = 200, config: TrainConfig | None = None, x_val=None, y_val=None,
              seed=None, refit_scalers: bool = False) -> TrainedNet:
    """Fine-tune a copy of a trained network on target-domain data.

    Parameters
    ----------
    source : TrainedNet
        The source-domain model (left unchanged).
    x : array_like, shape (N, n_in)
        Target-domain inputs.
    y : array_like, shape (N,) or (N, n_out)
        Target-domain targets (mm).
    strategy : {"freeze", "none", "freeze_then_unfreeze"}
    n_frozen : int, optional
        Transferred layers that are frozen, from the input side (default: all
        hidden layers; the output layer always trains).
    unfreeze_epoch : int
        For ``"freeze_then_unfreeze"``: first epoch (0-based) that trains everything.
    config : TrainConfig, optional
        Fine-tuning settings (seed 004: 500 iterations).
    x_val, y_val : array_like, optional
        Validation data for early stopping.
    seed : int, numpy Generator or None
    refit_scalers : bool
        Fit new input/output scalers on the target data instead of keeping the
        source's (the transferred weights expect the source's scaling).

    Returns
    -------
    TrainedNet
        History has ``"strategy"`` and ``"frozen"`` added.
    """
    key = str(strategy).lower()
    if key not in STRATEGIES:
        raise UnknownNameError(f"strategy {strategy!r} is not known; choose one of {', '.join(STRATEGIES)}.")
    model = copy.deepcopy(source.model)
    frozen = [] if key == "none" else transferred_parameters(model, n_frozen)
    unfreeze = int(unfreeze_epoch) if key == "freeze_then_unfreeze" else None
    if unfreeze is not None and unfreeze < 0:
        raise DataError(f"unfreeze_epoch must be >= 0, got {unfreeze_epoch}.")
    scalers = {} if refit_scalers else {"x_scaler": source.x_scaler, "y_scaler": source.y_scaler}
    net = train(model, x, y, config, x_val=x_val, y_val=y_val, seed=seed, frozen=frozen,
                unfreeze_epoch=unfreeze, **scalers)
    net.history["strategy"] = key
    net.history["frozen"] = frozen
    return net
