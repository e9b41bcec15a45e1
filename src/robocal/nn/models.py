"""Torch regression models for learned error compensation.

All models map a batch of inputs ``x`` of shape (N, n_in) (joint angles in
radians, or poses, already standardised by the training loop) to outputs of
shape (N, n_out) (residual errors, standardised). Every model stores the
arguments that rebuild it in ``model.config`` (a JSON-able dict), so a saved
``state_dict`` plus that dict restore it without pickle (see
:func:`build_model`).

Models
------
MLP       BP network: any depth and width, one activation for all hidden layers.
DNN       deep MLP of seed 004 (defaults: 6 hidden layers of 13 neurons, ReLU).
ResMLP    MLP whose hidden layers add a skip connection (ResNN of seed 002).
ChainGNN  seed 002's graph network: the n_in inputs are the nodes of a chain
          graph, each with a 1-D feature; layers are
          ``H <- act(A_norm H W + B)`` with ``A_norm = D^-1 A`` and a per-node
          bias matrix ``B``; the readout sums the last layer over nodes and
          maps the summed embedding to n_out with a linear layer.
"""

from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ..errors import DataError, UnknownNameError

__all__ = [
    "ACTIVATIONS",
    "INITS",
    "MODELS",
    "MLP",
    "DNN",
    "ResMLP",
    "ChainGNN",
    "chain_adjacency",
    "activation_fn",
    "build_model",
    "model_names",
]

#: activation names (``tansig`` is MATLAB's name for tanh, ``logsig`` for sigmoid)
ACTIVATIONS = ("tanh", "tansig", "relu", "leaky_relu", "leakyrelu", "sigmoid", "logsig")
#: initialisation names: seed 002's Normal / Xavier / He, plus torch's default
INITS = ("normal", "xavier", "he", "torch")

_LEAKY_SLOPE = 0.01
_NORMAL_STD = 0.1


def _canon_activation(name: str) -> str:
    key = str(name).lower().replace("-", "_")
    alias = {"tansig": "tanh", "leakyrelu": "leaky_relu", "logsig": "sigmoid"}
    key = alias.get(key, key)
    if key not in ("tanh", "relu", "leaky_relu", "sigmoid"):
        raise UnknownNameError(
            f"activation {name!r} is not known; choose one of {', '.join(ACTIVATIONS)}."
        )
    return key


def activation_fn(name: str):
    """Return the elementwise torch function for an activation name.

    Parameters
    ----------
    name : str
        One of :data:`ACTIVATIONS`.
    """
    key = _canon_activation(name)
    if key == "tanh":
        return torch.tanh
    if key == "relu":
        return torch.relu
    if key == "leaky_relu":
        return functools.partial(torch.nn.functional.leaky_relu, negative_slope=_LEAKY_SLOPE)
    return torch.sigmoid


def _check_init(init: str) -> str:
    key = str(init).lower()
    if key not in INITS:
        raise UnknownNameError(f"init {init!r} is not known; choose one of {', '.join(INITS)}.")
    return key


def _init_weight(w: torch.Tensor, init: str, fan_in: int, fan_out: int, gen: torch.Generator | None) -> None:
    """Initialise one weight tensor in place (biases are set to zero elsewhere)."""
    with torch.no_grad():
        if init == "normal":
            w.normal_(0.0, _NORMAL_STD, generator=gen)
        elif init == "xavier":
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            w.uniform_(-bound, bound, generator=gen)
        elif init == "he":
            w.normal_(0.0, math.sqrt(2.0 / fan_in), generator=gen)
        else:  # torch's nn.Linear default: kaiming_uniform(a=sqrt(5)) -> U(-1/sqrt(fan_in), ..)
            bound = 1.0 / math.sqrt(fan_in)
            w.uniform_(-bound, bound, generator=gen)


def _generator(seed) -> torch.Generator:
    """A torch Generator seeded from an int / None / numpy Generator."""
    from ..validation import check_seed

    rng = check_seed(seed)
    g = torch.Generator()
    g.manual_seed(int(rng.integers(0, 2**63 - 1)))
    return g


def _check_hidden(hidden) -> tuple[int, ...]:
    if isinstance(hidden, (int, np.integer)):
        hidden = (int(hidden),)
    try:
        h = tuple(int(v) for v in hidden)
    except (TypeError, ValueError):
        raise DataError(f"hidden must be a sequence of positive layer widths, got {hidden!r}.") from None
    if len(h) == 0 or min(h) < 1:
        raise DataError(f"hidden must hold at least one positive layer width, got {hidden!r}; e.g. hidden=(30, 30, 30).")
    return h


class _Base(nn.Module):
    """Shared plumbing: config dict, activation, seeded initialisation."""

    kind = "base"

    def _finish(self, init: str, seed) -> None:
        gen = _generator(seed)
        for w, b, fan_in, fan_out in self._weight_list():
            _init_weight(w, init, fan_in, fan_out, gen)
            if b is not None:
                with torch.no_grad():
                    if init == "torch":
                        bound = 1.0 / math.sqrt(fan_in)
                        b.uniform_(-bound, bound, generator=gen)
                    else:
                        b.zero_()

    def _weight_list(self):  # pragma: no cover - overridden
        raise NotImplementedError

    def layer_groups(self) -> list[list[str]]:
        """Parameter names grouped by layer, input side first, output layer last.

        Used by transfer learning to freeze the first k layers.
        """
        groups: dict[str, list[str]] = {}
        for name, _ in self.named_parameters():
            groups.setdefault(name.rsplit(".", 1)[0], []).append(name)
        return list(groups.values())


class MLP(_Base):
    """Fully connected BP network.

    Parameters
    ----------
    n_in, n_out : int
        Input features and outputs.
    hidden : sequence of int
        Hidden layer widths, e.g. ``(30, 30, 30)`` for seed 002's 6-30-30-30-1 BP.
    activation : str
        Hidden activation (:data:`ACTIVATIONS`); the output layer is linear.
    init : str
        Weight initialisation (:data:`INITS`); biases start at zero.
    seed : int, numpy Generator or None
        Seeds the initial weights.
    """

    kind = "mlp"

    def __init__(self, n_in: int, n_out: int = 1, hidden: Sequence[int] = (30, 30, 30), *,
                 activation: str = "tanh", init: str = "xavier", seed=None):
        super().__init__()
        hidden = _check_hidden(hidden)
        self.config = {"kind": self.kind, "n_in": int(n_in), "n_out": int(n_out), "hidden": list(hidden),
                       "activation": _canon_activation(activation), "init": _check_init(init)}
        self.act = activation_fn(activation)
        dims = [int(n_in), *hidden]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.out = nn.Linear(dims[-1], int(n_out))
        self._finish(self.config["init"], seed)

    def _weight_list(self):
        for lin in [*self.layers, self.out]:
            yield lin.weight, lin.bias, lin.in_features, lin.out_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, n_in) -> (N, n_out)."""
        h = x
        for lin in self.layers:
            h = self.act(lin(h))
        return self.out(h)


class DNN(MLP):
    """Seed 004's deep neural network: an MLP with deep defaults.

    Defaults are the architecture seed 004's Bayesian search picked most often
    (6 hidden layers of 13 neurons); the activation is not stated there, ReLU
    is used.
    """

    kind = "dnn"

    def __init__(self, n_in: int, n_out: int = 1, hidden: Sequence[int] = (13,) * 6, *,
                 activation: str = "relu", init: str = "he", seed=None):
        super().__init__(n_in, n_out, hidden, activation=activation, init=init, seed=seed)


class ResMLP(_Base):
    """Residual MLP (seed 002's ResNN baseline).

    ``h_1 = act(W_1 x + b_1)``; for k > 1 ``h_k = act(W_k h_{k-1} + b_k) + S_k h_{k-1}``
    where ``S_k`` is the identity when widths match and a bias-free linear
    projection otherwise; ``y = W_out h_K + b_out``.

    Parameters are as for :class:`MLP`.
    """

    kind = "resmlp"

    def __init__(self, n_in: int, n_out: int = 1, hidden: Sequence[int] = (30, 30, 30), *,
                 activation: str = "tanh", init: str = "xavier", seed=None):
        super().__init__()
        hidden = _check_hidden(hidden)
        self.config = {"kind": self.kind, "n_in": int(n_in), "n_out": int(n_out), "hidden": list(hidden),
                       "activation": _canon_activation(activation), "init": _check_init(init)}
        self.act = activation_fn(activation)
        dims = [int(n_in), *hidden]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.skips = nn.ModuleList(
            nn.Identity() if a == b else nn.Linear(a, b, bias=False) for a, b in zip(hidden[:-1], hidden[1:])
        )
        self.out = nn.Linear(dims[-1], int(n_out))
        self._finish(self.config["init"], seed)

    def _weight_list(self):
        for lin in [*self.layers, self.out]:
            yield lin.weight, lin.bias, lin.in_features, lin.out_features
        for s in self.skips:
            if isinstance(s, nn.Linear):
                yield s.weight, None, s.in_features, s.out_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, n_in) -> (N, n_out)."""
        h = self.act(self.layers[0](x))
        for lin, skip in zip(self.layers[1:], self.skips):
            h = self.act(lin(h)) + skip(h)
        return self.out(h)


def chain_adjacency(n_nodes: int, *, self_loops: bool = False) -> np.ndarray:
    """Row-normalised adjacency ``D^-1 A`` of a chain (path) graph.

    Parameters
    ----------
    n_nodes : int
        Number of nodes (joints).
    self_loops : bool
        Add the identity to ``A`` before normalising. Seed 002 defines
        ``A_ij = 1`` iff ``|i - j| = 1`` (no self loops), the default.

    Returns
    -------
    ndarray, shape (n_nodes, n_nodes)
        Rows sum to one.
    """
    n = int(n_nodes)
    a = np.zeros((n, n))
    i = np.arange(n - 1)
    a[i, i + 1] = a[i + 1, i] = 1.0
    if self_loops or n == 1:
        a += np.eye(n)
    return a / a.sum(axis=1, keepdims=True)


class ChainGNN(_Base):
    """Seed 002's chain graph neural network.

    Each of the n_in inputs (joint angles) is a node of a chain graph carrying
    a 1-D feature. Hidden layer k maps node embeddings ``H`` (N, n_nodes, w_{k-1})
    to ``act(A_norm H W_k + B_k)`` (N, n_nodes, w_k), with ``A_norm = D^-1 A``
    and ``B_k`` a per-node bias matrix (n_nodes, w_k) (the paper's "bias
    matrices"). The readout sums the last layer over nodes and a linear layer
    maps the summed embedding (w_K,) to the n_out outputs, so
    ``hidden=(30, 30, 30)`` is seed 002's 6-30-30-30-1 GNN.

    Parameters
    ----------
    n_in : int
        Number of nodes (6 joints).
    n_out : int
        Outputs.
    hidden : sequence of int
        Per-node embedding widths of the hidden layers.
    activation, init, seed
        As for :class:`MLP`.
    self_loops : bool
        Add self loops to the chain before normalising (default False, as in the seed).
    node_bias : bool
        Per-node bias matrices (default) or one bias vector shared by all nodes.
    root_weight : bool
        Add a separate weight for each node's own embedding,
        ``act(A_norm H W + H R + B)`` (GraphSAGE-style root weight; not in the
        seed, off by default).
    """

    kind = "gnn"

    def __init__(self, n_in: int, n_out: int = 1, hidden: Sequence[int] = (30, 30, 30), *,
                 activation: str = "tanh", init: str = "xavier", seed=None,
                 self_loops: bool = False, node_bias: bool = True, root_weight: bool = False):
        super().__init__()
        hidden = _check_hidden(hidden)
        n = int(n_in)
        self.config = {"kind": self.kind, "n_in": n, "n_out": int(n_out), "hidden": list(hidden),
                       "activation": _canon_activation(activation), "init": _check_init(init),
                       "self_loops": bool(self_loops), "node_bias": bool(node_bias),
                       "root_weight": bool(root_weight)}
        self.act = activation_fn(activation)
        self.register_buffer("adj", torch.as_tensor(chain_adjacency(n, self_loops=self_loops), dtype=torch.float32),
                             persistent=False)
        dims = [1, *hidden]
        self.weights = nn.ParameterList(nn.Parameter(torch.empty(a, b)) for a, b in zip(dims[:-1], dims[1:]))
        self.biases = nn.ParameterList(
            nn.Parameter(torch.zeros(n if node_bias else 1, b)) for b in dims[1:]
        )
        self.roots = nn.ParameterList(
            nn.Parameter(torch.empty(a, b)) for a, b in zip(dims[:-1], dims[1:])
        ) if root_weight else None
        self.out = nn.Linear(dims[-1], int(n_out))
        self._finish(self.config["init"], seed)

    def _weight_list(self):
        for w, b in zip(self.weights, self.biases):
            yield w, b, w.shape[0], w.shape[1]
        for r in self.roots or []:
            yield r, None, r.shape[0], r.shape[1]
        yield self.out.weight, self.out.bias, self.out.in_features, self.out.out_features

    def layer_groups(self) -> list[list[str]]:
        """Parameter names per layer: (weights.k, biases.k) for each hidden layer, then the readout."""
        k = len(self.weights)
        extra = (lambda i: [f"roots.{i}"]) if self.roots is not None else (lambda i: [])
        return [[f"weights.{i}", f"biases.{i}", *extra(i)] for i in range(k)] + [["out.weight", "out.bias"]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, n_nodes) -> (N, n_out)."""
        adj = self.adj.to(x.dtype)
        n, m = x.shape[1], x.shape[0]
        h = x.T.unsqueeze(-1)  # node-major (n, N, 1): both products below are single GEMMs
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            if k == 0:  # 1-D node features: A x W is an outer product
                z = (adj @ x.T).unsqueeze(-1) * w.reshape(1, 1, -1) + b.unsqueeze(1)
            else:
                hw = h @ w  # (n, N, w_k)
                z = (adj @ hw.reshape(n, -1)).reshape(n, m, -1) + b.unsqueeze(1)
            if self.roots is not None:
                z = z + h @ self.roots[k]
            h = self.act(z)
        return self.out(h.sum(dim=0))


MODELS = {"mlp": MLP, "bp": MLP, "dnn": DNN, "resmlp": ResMLP, "resnn": ResMLP, "gnn": ChainGNN}


def model_names() -> list[str]:
    """Names accepted by :func:`build_model` (``bp`` = ``mlp``, ``resnn`` = ``resmlp``)."""
    return sorted(MODELS)


def build_model(kind: str, n_in: int, n_out: int = 1, **kwargs) -> nn.Module:
    """Construct a model by name.

    Parameters
    ----------
    kind : str
        One of :func:`model_names`.
    n_in, n_out : int
        Input features and outputs.
    **kwargs
        ``hidden``, ``activation``, ``init``, ``seed`` and model-specific
        options; ``model.config`` round-trips through here.
    """
    key = str(kind).lower()
    if key not in MODELS:
        raise UnknownNameError(f"model {kind!r} is not known; choose one of {', '.join(model_names())}.")
    kwargs = {k: v for k, v in kwargs.items() if k != "kind"}
    return MODELS[key](int(n_in), int(n_out), **kwargs)
