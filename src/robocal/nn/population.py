"""Population-batched weights.

A network's parameters flatten to one vector of length ``n_weights``; a
population of such vectors (P, n_weights) is evaluated on the data in one
batched call (``torch.func.functional_call`` under ``torch.func.vmap``). This
lets any robocal.optim optimizer choose a network's initial weights (ASWO-BP,
OOA-DNN, PSO-BP, GA-BP): the optimizer's population is the set of weight
vectors and its loss is the training MSE of each.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.func import functional_call, vmap

from ..errors import DataError, ShapeError
from ..validation import check_seed

__all__ = [
    "n_weights",
    "flatten_weights",
    "unflatten_weights",
    "load_weights",
    "population_forward",
    "population_mse",
    "init_weights_with_optimizer",
]


def _param_items(model: torch.nn.Module):
    return [(n, p) for n, p in model.named_parameters()]


def n_weights(model: torch.nn.Module) -> int:
    """Number of trainable scalars of ``model``."""
    return int(sum(p.numel() for _, p in _param_items(model)))


def flatten_weights(model: torch.nn.Module) -> np.ndarray:
    """Parameters as one float vector (n_weights,), in ``named_parameters`` order."""
    return torch.cat([p.detach().reshape(-1) for _, p in _param_items(model)]).cpu().numpy().astype(float)


def unflatten_weights(model: torch.nn.Module, w) -> dict[str, torch.Tensor]:
    """Split weight vectors into a parameter dict.

    Parameters
    ----------
    w : array_like or Tensor, shape (n_weights,) or (P, n_weights)

    Returns
    -------
    dict of name -> Tensor of shape ``p.shape`` or ``(P, *p.shape)``
    """
    items = _param_items(model)
    dtype = items[0][1].dtype
    w = torch.as_tensor(w, dtype=dtype)
    total = n_weights(model)
    if w.shape[-1] != total or w.ndim not in (1, 2):
        raise ShapeError(f"weight vector(s) must have shape (n_weights,) or (P, n_weights) with n_weights={total}, "
                         f"got {tuple(w.shape)}.")
    lead = w.shape[:-1]
    out, k = {}, 0
    for name, p in items:
        m = p.numel()
        out[name] = w[..., k:k + m].reshape(*lead, *p.shape)
        k += m
    return out


def load_weights(model: torch.nn.Module, w) -> torch.nn.Module:
    """Copy a weight vector (n_weights,) into ``model`` in place and return it."""
    params = unflatten_weights(model, w)
    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(params[name])
    return model


def population_forward(model: torch.nn.Module, w, x) -> torch.Tensor:
    """Evaluate a population of weight vectors on the same inputs in one call.

    Parameters
    ----------
    model : torch.nn.Module
        Architecture (its own weights are not used).
    w : array_like or Tensor, shape (P, n_weights)
    x : array_like or Tensor, shape (N, n_in)

    Returns
    -------
    Tensor, shape (P, N, n_out)
    """
    params = unflatten_weights(model, w)
    if next(iter(params.values())).ndim == next(iter(model.parameters())).ndim:
        params = {k: v.unsqueeze(0) for k, v in params.items()}
    x = torch.as_tensor(x, dtype=next(model.parameters()).dtype)
    buffers = dict(model.named_buffers())

    def one(p):
        return functional_call(model, (p, buffers), (x,))

    return vmap(one)(params)


def population_mse(model: torch.nn.Module, w, x, y) -> np.ndarray:
    """Mean squared error of each weight vector: (P, n_weights) -> (P,); non-finite becomes inf."""
    y = torch.as_tensor(y, dtype=next(model.parameters()).dtype)
    if y.ndim == 1:
        y = y[:, None]
    with torch.no_grad():
        err = population_forward(model, w, x) - y.unsqueeze(0)
        mse = torch.mean(err.reshape(err.shape[0], -1) ** 2, dim=1).cpu().numpy().astype(float)
    return np.where(np.isfinite(mse), mse, np.inf)


def init_weights_with_optimizer(model: torch.nn.Module, x, y, method: str = "pso", *, pop_size: int = 30,
                                max_iter: int = 50, bound: float = 1.0, include_current: bool = False,
                                seed=None, **params) -> dict:
    """Choose a network's initial weights with a robocal.optim optimizer.

    The optimizer searches the box ``[-bound, bound]^n_weights`` for the weight
    vector with the lowest training MSE (the whole population evaluated per
    call by :func:`population_mse`); the best vector is loaded into ``model``.
    This is how ASWO-BP (seed 003), OOA-DNN (seed 004), PSO-BP and GA-BP
    choose their starting weights before gradient training.

    Parameters
    ----------
    model : torch.nn.Module
        Network whose weights are replaced in place.
    x : array_like, shape (N, n_in)
        Training inputs (standardised when called from :func:`robocal.nn.train`).
    y : array_like, shape (N,) or (N, n_out)
    method : str
        A robocal.optim registry name (``"aswo"``, ``"ooa"``, ``"pso"``, ``"ga"``, ...).
    pop_size, max_iter : int
        Optimizer population and iterations.
    bound : float
        Half-width of the search box for every weight.
    include_current : bool
        Keep the model's current weights if they beat the optimizer's best (default off,
        so the optimizer's choice is what gradient training starts from).
    seed : int, numpy Generator or None
    **params
        Passed to the optimizer.

    Returns
    -------
    dict
        ``{"method", "mse_before", "mse_after", "n_evals", "history_best"}``.
    """
    from .. import optim

    if not float(bound) > 0:
        raise DataError(f"bound must be positive, got {bound}.")
    rng = check_seed(seed)
    d = n_weights(model)
    f = lambda w: population_mse(model, w, x, y)  # noqa: E731
    current = flatten_weights(model)
    mse_before = float(f(current[None])[0])
    problem = optim.Problem(f, np.full(d, -float(bound)), np.full(d, float(bound)), name=f"init-{model.config['kind']}")
    res = optim.minimize(problem, method, pop_size=int(pop_size), max_iter=int(max_iter), seed=rng, **params)
    best = np.asarray(res.x, dtype=float)
    best_f = float(f(best[None])[0])
    if include_current and mse_before <= best_f:
        best, best_f = current, mse_before
    load_weights(model, best)
    hist = getattr(res, "history", None)
    return {"method": str(method), "mse_before": mse_before, "mse_after": best_f, "n_evals": int(res.n_evals),
            "history_best": [float(v) for v in np.asarray(getattr(hist, "best", []), dtype=float)]}
