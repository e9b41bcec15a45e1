"""Train many candidate networks together, batched.

Hyperparameter search trains one network per candidate (widths, learning
rate, activation, initialisation). :func:`train_candidates` trains them in
one loop: candidates of the same depth and activation are stacked into
zero-padded parameter tensors of shape (K, ...) (one flat (K, n_weights)
leaf with per-layer views), so one batched matmul per layer serves all K
networks. Padded units stay exactly zero: their inputs and outputs are zero
weights, act(0) = 0 for tanh / ReLU / leaky ReLU (sigmoid stacks are masked
explicitly), so their gradients are zero and Adam leaves them in place. Every
candidate keeps its own learning rate (a batched Adam with a per-candidate
step size), its own initialisation and its own early stopping, so each
follows the trajectory it would follow alone in :func:`robocal.nn.train.train`
with the same seeds, up to floating-point summation order (tested in float64
to 1e-9; in float32 the rounding differences grow over long training).

Where it pays (measured in ``bench/tuning.py``): the one-after-another loop
costs about one millisecond of dispatch overhead per Adam step whatever the
width, so mini-batch training of small networks gains most; full-batch
training on several hundred samples is compute-bound and gains little,
because padding every candidate to the widest one costs arithmetic.

Supported kinds: ``"gnn"`` (:class:`~robocal.nn.models.ChainGNN`) and
``"mlp"`` / ``"bp"`` / ``"dnn"`` (:class:`~robocal.nn.models.MLP`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import DataError, UnknownNameError
from ..validation import check_seed
from .models import _canon_activation, build_model
from .train import TrainConfig, TrainedNet, prepare_data, torch_dtype

__all__ = ["Candidate", "train_candidates", "train_candidates_sequential"]

_BATCHED_KINDS = ("gnn", "mlp", "bp", "dnn")
_BETA1, _BETA2, _EPS = 0.9, 0.999, 1e-8


@dataclass
class Candidate:
    """One network to train.

    Attributes
    ----------
    hidden : tuple of int
        Hidden widths.
    lr : float
        Adam learning rate.
    activation : str
    init : str
    seed : int or None
        Seeds this candidate's initial weights.
    """

    hidden: tuple
    lr: float = 1e-3
    activation: str = "tanh"
    init: str = "xavier"
    seed: int | None = None
    extra: dict = field(default_factory=dict)

    def build(self, kind: str, n_in: int, n_out: int, model_params: dict | None = None):
        return build_model(kind, n_in, n_out, hidden=tuple(int(h) for h in self.hidden),
                           activation=self.activation, init=self.init, seed=self.seed,
                           **{**(model_params or {}), **self.extra})


_FAMILY = {"tanh": "tanh", "relu": "relu", "leaky_relu": "leaky_relu", "sigmoid": "sigmoid"}


def _apply_act(z: torch.Tensor, family: str) -> torch.Tensor:
    if family == "tanh":
        return torch.tanh(z)
    if family == "relu":
        return torch.relu(z)
    if family == "leaky_relu":
        return torch.nn.functional.leaky_relu(z, 0.01)
    return torch.sigmoid(z)


class _Stack:
    """Padded, stacked parameters of K same-depth candidates of one kind."""

    def __init__(self, kind: str, models: list, dtype: torch.dtype):
        self.kind = "gnn" if kind == "gnn" else "mlp"
        self.models = models
        self.K = len(models)
        cfg0 = models[0].config
        self.n_in, self.n_out = cfg0["n_in"], cfg0["n_out"]
        self.depth = len(cfg0["hidden"])
        widths = np.array([m.config["hidden"] for m in models])  # (K, depth)
        self.widths = widths
        self.hmax = widths.max(axis=0)
        K = self.K
        acts = [m.config["activation"] for m in models]
        families = {_FAMILY[a] for a in acts}
        if len(families) != 1:
            raise DataError("a batched stack needs one activation family; group candidates first.")
        self.family = families.pop()
        # act(0) = 0 for tanh / relu / leaky relu: zero-padded units then stay exactly zero
        # (zero in, zero out, zero gradient), so only sigmoid needs explicit masks.
        self.use_mask = self.family == "sigmoid"
        dims_in = [1 if self.kind == "gnn" else self.n_in, *self.hmax[:-1]]
        self.params: dict[str, torch.Tensor] = {}
        self.masks: list[torch.Tensor] = []
        if self.kind == "gnn":
            self.adj = models[0].adj.to(dtype)
            self.node_bias = bool(cfg0["node_bias"])
            self.root = bool(cfg0["root_weight"])
            nb = self.n_in if self.node_bias else 1
            for layer in range(self.depth):
                a, b = int(dims_in[layer]), int(self.hmax[layer])
                W = torch.zeros(K, a, b, dtype=dtype)
                B = torch.zeros(K, nb, 1, b, dtype=dtype)
                R = torch.zeros(K, a, b, dtype=dtype) if self.root else None
                for k, m in enumerate(models):
                    w = m.weights[layer].detach()
                    W[k, :w.shape[0], :w.shape[1]] = w
                    bb = m.biases[layer].detach()
                    B[k, :, 0, :bb.shape[1]] = bb
                    if R is not None:
                        r = m.roots[layer].detach()
                        R[k, :r.shape[0], :r.shape[1]] = r
                self.params[f"W{layer}"] = W
                self.params[f"B{layer}"] = B
                if R is not None:
                    self.params[f"R{layer}"] = R
                mask = torch.zeros(K, 1, 1, b, dtype=dtype)
                for k in range(K):
                    mask[k, ..., :widths[k, layer]] = 1
                self.masks.append(mask)
        else:
            for layer in range(self.depth):
                a, b = int(dims_in[layer]), int(self.hmax[layer])
                W = torch.zeros(K, a, b, dtype=dtype)
                B = torch.zeros(K, 1, b, dtype=dtype)
                for k, m in enumerate(models):
                    lin = m.layers[layer]
                    W[k, :lin.in_features, :lin.out_features] = lin.weight.detach().T
                    B[k, 0, :lin.out_features] = lin.bias.detach()
                self.params[f"W{layer}"] = W
                self.params[f"B{layer}"] = B
                mask = torch.zeros(K, 1, b, dtype=dtype)
                for k in range(K):
                    mask[k, ..., :widths[k, layer]] = 1
                self.masks.append(mask)
        hl = int(self.hmax[-1])
        Wo = torch.zeros(K, hl, self.n_out, dtype=dtype)
        Bo = torch.zeros(K, 1, self.n_out, dtype=dtype)
        for k, m in enumerate(models):
            Wo[k, :m.out.in_features] = m.out.weight.detach().T
            Bo[k, 0] = m.out.bias.detach()
        self.params["Wo"], self.params["Bo"] = Wo, Bo
        # one flat (K, n_weights) leaf holds every parameter, so the optimizer update and the
        # best-weights snapshot are a handful of whole-tensor ops instead of a loop over layers
        self.layout = []
        off = 0
        for name, p in self.params.items():
            size = int(np.prod(p.shape[1:]))
            self.layout.append((name, off, tuple(p.shape[1:])))
            off += size
        self.flat = torch.cat([p.reshape(K, -1) for p in self.params.values()], dim=1).requires_grad_(True)
        self.params = self.views(self.flat)

    def views(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Parameter views (K, ...) into a flat (K, n_weights) tensor."""
        return {name: flat[:, off:off + int(np.prod(shape))].view(self.K, *shape) for name, off, shape in self.layout}

    def forward(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """x (N, n_in) standardised -> (K, N, n_out)."""
        K = self.K
        if self.kind == "gnn":
            n, m = x.shape[1], x.shape[0]
            x0 = x.T.reshape(n, m, 1)  # node-major (n, N, 1), shared by all candidates
            ax0 = (self.adj @ x.T).reshape(1, n, m, 1)  # A x, computed once for the whole stack
            h = None
            for layer in range(self.depth):
                W = params[f"W{layer}"]
                if layer == 0:
                    # 1-D node features: A x W is an outer product, no matmul needed
                    z = ax0 * W.reshape(K, 1, 1, -1) + params["B0"]
                    if self.root:
                        z = z + x0.unsqueeze(0) * params["R0"].reshape(K, 1, 1, -1)
                else:
                    hw = torch.bmm(h.reshape(K, n * m, -1), W)  # (K, n*N, w)
                    z = torch.matmul(self.adj, hw.reshape(K, n, -1)).reshape(K, n, m, -1) + params[f"B{layer}"]
                    if self.root:
                        z = z + torch.bmm(h.reshape(K, n * m, -1), params[f"R{layer}"]).reshape(K, n, m, -1)
                h = _apply_act(z, self.family)
                if self.use_mask:
                    h = h * self.masks[layer]
            pooled = h.sum(dim=1)  # (K, N, w)
        else:
            h = x.unsqueeze(0).expand(K, *x.shape)
            for layer in range(self.depth):
                z = torch.baddbmm(params[f"B{layer}"], h, params[f"W{layer}"])
                h = _apply_act(z, self.family)
                if self.use_mask:
                    h = h * self.masks[layer]
            pooled = h
        return torch.baddbmm(params["Bo"], pooled, params["Wo"])

    def export(self, params: dict[str, torch.Tensor]) -> list:
        """Copy each candidate's slice back into its own model."""
        with torch.no_grad():
            for k, m in enumerate(self.models):
                if self.kind == "gnn":
                    for layer in range(self.depth):
                        w = m.weights[layer]
                        w.copy_(params[f"W{layer}"][k, :w.shape[0], :w.shape[1]])
                        b = m.biases[layer]
                        b.copy_(params[f"B{layer}"][k, :, 0, :b.shape[1]])
                        if self.root:
                            r = m.roots[layer]
                            r.copy_(params[f"R{layer}"][k, :r.shape[0], :r.shape[1]])
                else:
                    for layer in range(self.depth):
                        lin = m.layers[layer]
                        lin.weight.copy_(params[f"W{layer}"][k, :lin.in_features, :lin.out_features].T)
                        lin.bias.copy_(params[f"B{layer}"][k, 0, :lin.out_features])
                m.out.weight.copy_(params["Wo"][k, :m.out.in_features].T)
                m.out.bias.copy_(params["Bo"][k, 0])
        return self.models


def _seed_int(seed) -> int:
    """One integer seed from an int, None or Generator (so batched and sequential runs match)."""
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return int(seed)
    return int(check_seed(seed).integers(0, 2**63 - 1))


# cost model of one stack step, fitted to bench/tuning.py --scaling on a 2-core CPU:
# about 0.45 ms of fixed dispatch per stack and 0.13 ms per 20-20-20 network
_STACK_OVERHEAD = 0.45
_NET_COST_20 = 0.13


def _net_cost(hmax: np.ndarray) -> float:
    """Relative work of one padded network: elementwise (sum of widths) + matmul (neighbour products)."""
    h = hmax.astype(float)
    return float(h.sum() + (h[:-1] * h[1:]).sum() / 20.0)


def _stack_cost(widths: np.ndarray) -> float:
    scale = _NET_COST_20 / _net_cost(np.full(widths.shape[1], 20.0))
    return _STACK_OVERHEAD + len(widths) * scale * _net_cost(widths.max(axis=0))


def _split_by_width(idx: list[int], candidates: list, n_buckets) -> list[list[int]]:
    """Split one group into width buckets (sorted by total width) to cut padding.

    ``n_buckets="auto"`` chooses the contiguous split of the sorted group that
    minimises a fitted cost model (fixed cost per stack plus padded work per
    network), by dynamic programming; an int gives that many equal buckets.
    """
    if n_buckets == 1 or len(idx) < 2:
        return [idx]
    order = sorted(idx, key=lambda i: (sum(candidates[i].hidden), tuple(candidates[i].hidden)))
    w = np.array([candidates[i].hidden for i in order])
    if n_buckets != "auto":
        return [list(part) for part in np.array_split(np.array(order), int(n_buckets)) if len(part)]
    n = len(order)
    best = [0.0] + [np.inf] * n
    cut = [0] * (n + 1)
    for j in range(1, n + 1):
        for i in range(j):
            c = best[i] + _stack_cost(w[i:j])
            if c < best[j]:
                best[j], cut[j] = c, i
    parts, j = [], n
    while j > 0:
        parts.append(order[cut[j]:j])
        j = cut[j]
    return parts[::-1]


def _group_key(c: Candidate) -> tuple:
    return len(tuple(c.hidden)), _FAMILY[_canon_activation(c.activation)]


def train_candidates(kind: str, candidates: list[Candidate], x, y, config: TrainConfig | None = None, *,
                     x_val=None, y_val=None, seed=None, model_params: dict | None = None,
                     n_buckets="auto") -> list[TrainedNet]:
    """Train K candidate networks together, batched.

    Candidates of equal depth share one padded parameter stack and one
    training loop (full batch or the same mini-batch order for all); each has
    its own learning rate ``candidate.lr`` (``config.lr`` is ignored), its own
    activation, initialisation and early stopping.

    Parameters
    ----------
    kind : {"gnn", "mlp", "bp", "dnn"}
    candidates : list of Candidate
    x : array_like, shape (N, n_in)
    y : array_like, shape (N,) or (N, n_out)
    config : TrainConfig
        ``epochs``, ``batch_size``, ``val_fraction``, ``patience``,
        ``weight_decay``, ``standardize``, ``dtype`` are used.
    x_val, y_val : array_like, optional
        Validation data (default: ``config.val_fraction`` of the data, the
        same split for all candidates).
    seed : int, numpy Generator or None
        Seeds the split and the mini-batch order (as in :func:`robocal.nn.train`).
    model_params : dict, optional
        Extra model options for every candidate (e.g. ``{"root_weight": True}``).
    n_buckets : int or "auto"
        Width buckets per (depth, activation family) group: candidates are
        sorted by total width and split so that narrow networks are not
        padded to the widest one; ``"auto"`` picks the split by a cost model.

    Returns
    -------
    list of TrainedNet, in the order of ``candidates``
    """
    key = str(kind).lower()
    if key not in _BATCHED_KINDS:
        raise UnknownNameError(f"batched training supports {', '.join(_BATCHED_KINDS)}, got {kind!r}; "
                               "use train_candidates_sequential for other models.")
    if not candidates:
        raise DataError("candidates is empty; pass at least one Candidate.")
    config = (config or TrainConfig()).validate()
    for c in candidates:
        if not (float(c.lr) > 0 and np.isfinite(c.lr)):
            raise DataError(f"candidate learning rate must be positive and finite, got {c.lr}.")
        _canon_activation(c.activation)
    rng = np.random.default_rng(_seed_int(seed))
    t0 = time.perf_counter()
    dt = torch_dtype(config.dtype)
    xt, yt, xv, yv, xs, ys = prepare_data(x, y, config, rng, x_val, y_val)
    torch_gen = torch.Generator()
    torch_gen.manual_seed(int(rng.integers(0, 2**63 - 1)))
    n_in, n_out = xt.shape[1], yt.shape[1]
    models = [c.build(key, n_in, n_out, model_params).to(dt) for c in candidates]

    groups: dict[int, list[int]] = {}
    for i, c in enumerate(candidates):
        groups.setdefault(_group_key(c), []).append(i)
    buckets = [b for idx in groups.values() for b in _split_by_width(idx, candidates, n_buckets)]
    stacks = [(_Stack(key, [models[i] for i in idx], dt), idx) for idx in buckets]
    lrs = [torch.tensor([float(candidates[i].lr) for i in idx], dtype=dt) for _, idx in stacks]

    n = xt.shape[0]
    bs = n if config.batch_size is None else min(int(config.batch_size), n)
    has_val = xv.shape[0] > 0
    n_groups = len(stacks)
    state = []
    for (st, idx), lr in zip(stacks, lrs):
        K = st.K
        state.append({
            "m": torch.zeros_like(st.flat),
            "v": torch.zeros_like(st.flat),
            "best": st.flat.detach().clone(),
            "best_score": torch.full((K,), float("inf"), dtype=torch.float64),
            "best_epoch": torch.full((K,), -1, dtype=torch.int64),
            "active": torch.ones(K, dtype=torch.bool),
            "stop": ["epochs"] * K,
            "train": [], "val": [], "lr": lr, "t": 0,
        })
    wd = float(config.weight_decay)
    for epoch in range(int(config.epochs)):
        if not any(bool(s["active"].any()) for s in state):
            break
        if bs == n:
            batches = [None]
        else:
            perm = torch.randperm(n, generator=torch_gen)
            batches = list(torch.split(perm, bs))
        live = [(st, s) for (st, _), s in zip(stacks, state) if bool(s["active"].any())]
        for st, s in live:
            s["total"] = torch.zeros(st.K, dtype=dt)
            # per-candidate step size; early-stopped candidates get zero, so their weights stay put
            s["lr_act"] = (s["lr"] * s["active"].to(dt)).reshape(st.K, 1)
        for b_idx in batches:
            xb, yb = (xt, yt) if b_idx is None else (xt[b_idx], yt[b_idx])
            yb3 = yb.unsqueeze(0)
            for st, s in live:
                st.flat.grad = None
                out = st.forward(st.params, xb)
                per = torch.mean(((out - yb3) ** 2).reshape(st.K, -1), dim=1)  # (K,)
                per.sum().backward()
                s["t"] += 1
                t = s["t"]
                bc1 = 1 - _BETA1 ** t
                bc2 = 1 - _BETA2 ** t
                with torch.no_grad():
                    g = st.flat.grad
                    if wd:
                        g = g + wd * st.flat
                    m_, v_ = s["m"], s["v"]
                    m_.mul_(_BETA1).add_(g, alpha=1 - _BETA1)
                    v_.mul_(_BETA2).addcmul_(g, g, value=1 - _BETA2)
                    denom = v_.sqrt().div_(bc2 ** 0.5).add_(_EPS)
                    st.flat.addcdiv_(m_ * s["lr_act"], denom, value=-1.0 / bc1)
                    s["total"] += per * (1 if b_idx is None else len(b_idx))
        for (st, idx), s in zip(stacks, state):
            if not any(st is lst for lst, _ in live):
                continue
            total = s["total"]
            tl = (total / n).to(torch.float64)
            s["train"].append(tl)
            if has_val:
                with torch.no_grad():
                    vo = st.forward(st.views(st.flat), xv)
                    vl = torch.mean(((vo - yv.unsqueeze(0)) ** 2).reshape(st.K, -1), dim=1).to(torch.float64)
                s["val"].append(vl)
                score = vl
            else:
                score = tl
            active = s["active"]
            finite = torch.isfinite(score)
            for k in torch.nonzero(active & ~finite).flatten().tolist():
                s["stop"][k] = "non-finite loss"
            improved = active & finite & (score < s["best_score"])
            with torch.no_grad():
                s["best"].copy_(torch.where(improved.reshape(st.K, 1), st.flat, s["best"]))
            s["best_score"] = torch.where(improved, score, s["best_score"])
            s["best_epoch"] = torch.where(improved, torch.full_like(s["best_epoch"], epoch), s["best_epoch"])
            new_active = active & finite
            if config.patience is not None:
                stale = (epoch - s["best_epoch"]) >= int(config.patience)
                for k in torch.nonzero(new_active & stale & ~improved).flatten().tolist():
                    s["stop"][k] = "early stopping"
                new_active = new_active & ~(stale & ~improved)
            s["active"] = new_active
            s.setdefault("n_epochs", torch.zeros(st.K, dtype=torch.int64))
            s["n_epochs"] += active.to(torch.int64)
    elapsed = time.perf_counter() - t0
    results: list[TrainedNet | None] = [None] * len(candidates)
    for (st, idx), s in zip(stacks, state):
        st.export(st.views(s["best"]))
        train_curves = torch.stack(s["train"]).numpy() if s["train"] else np.zeros((0, st.K))
        val_curves = torch.stack(s["val"]).numpy() if s["val"] else np.zeros((0, st.K))
        for k, i in enumerate(idx):
            ne = int(s["n_epochs"][k])
            m = st.models[k]
            m.eval()
            hist = {"train_loss": train_curves[:ne, k].tolist(), "val_loss": val_curves[:ne, k].tolist(),
                    "best_epoch": int(s["best_epoch"][k]), "n_epochs": ne, "stop_reason": s["stop"][k],
                    "time_s": elapsed / len(candidates), "batched_group_size": st.K, "n_groups": n_groups}
            results[i] = TrainedNet(m, xs, ys, hist)
    return results  # type: ignore[return-value]


def train_candidates_sequential(kind: str, candidates: list[Candidate], x, y, config: TrainConfig | None = None,
                                *, x_val=None, y_val=None, seed=None, model_params: dict | None = None
                                ) -> list[TrainedNet]:
    """Train the same candidates one after another with :func:`robocal.nn.train.train`.

    The reference for :func:`train_candidates`: same arguments, same seeds,
    same results up to floating-point summation order. Any model kind works.
    """
    from dataclasses import replace

    from .train import train

    config = (config or TrainConfig()).validate()
    s0 = _seed_int(seed)
    out = []
    x_arr = np.asarray(x, dtype=float)
    n_in = x_arr.shape[1] if x_arr.ndim == 2 else 0
    n_out = 1 if np.ndim(y) == 1 else np.shape(y)[1]
    for c in candidates:
        rng = np.random.default_rng(s0)  # every candidate sees the same split and batch order
        model = c.build(str(kind).lower(), n_in, n_out, model_params)
        out.append(train(model, x, y, replace(config, lr=float(c.lr)), x_val=x_val, y_val=y_val, seed=rng))
    return out
