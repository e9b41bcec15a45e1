"""Train many candidate networks together, batched.

Hyperparameter search trains one network per candidate (widths, learning
rate, activation, initialisation). :func:`train_candidates` trains them in
one loop: candidates of the same depth share one zero-padded parameter stack
of shape (K, ...) (one flat (K, n_weights) tensor with per-layer views),
whatever their activation, so one batched matmul per layer serves all K
networks. The stack is ordered by activation family, so each family is a
contiguous slice along K and takes its own elementwise kernel (tanh, ReLU,
leaky ReLU, sigmoid) in place.

The forward and backward passes are written out by hand (batched matmuls and
a few elementwise kernels, no autograd graph), and Adam updates the whole
flat tensor at once with a per-candidate step size, so one training step of
all K networks costs a few dozen tensor operations instead of K times the
autograd and optimizer overhead. Large batches run in row chunks that stay
in cache; their gradients are summed before the one Adam step, so a chunked
full batch is the same full-batch step.

Padded units stay exactly zero: their incoming and outgoing weights are zero,
act(0) = 0 for tanh / ReLU / leaky ReLU (sigmoid slices are masked), so their
gradients are zero and Adam leaves them in place. Every candidate keeps its
own learning rate, initialisation and early stopping, so each follows the
trajectory it would follow alone in :func:`robocal.nn.train.train` with the
same seeds, up to floating-point summation order (tested in float64 to 1e-9;
in float32 the rounding differences grow over long training).

Where it pays (``bench/tuning.py``: one AMPSO generation of 20 GNNs, widths
5..40, 100 epochs, one thread on a shared 2-core CPU): mini-batch training
(the default, batch 64) is 4.5-5.6x faster than one network after another;
full-batch training on several hundred samples is compute-bound (each network
alone already spends most of its step in arithmetic, and padding adds some),
so batching gains 1.4-3.4x there. Supported kinds: ``"gnn"`` (:class:`~robocal.nn.models.ChainGNN`) and ``"mlp"`` /
``"bp"`` / ``"dnn"`` (:class:`~robocal.nn.models.MLP`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import DataError, UnknownNameError
from ..validation import check_seed
from .models import _LEAKY_SLOPE, _canon_activation, build_model
from .train import TrainConfig, TrainedNet, prepare_data, torch_dtype

__all__ = ["Candidate", "train_candidates", "train_candidates_sequential"]

_BATCHED_KINDS = ("gnn", "mlp", "bp", "dnn")
_BETA1, _BETA2, _EPS = 0.9, 0.999, 1e-8
#: activation families in stack order (each one contiguous slice of the stack)
_FAMILIES = ("tanh", "relu", "leaky_relu", "sigmoid")
#: rows per chunk are chosen so that one (K, nodes, rows, width) activation holds about this many
#: elements (a few hundred kB: the working set of one layer stays in the per-core cache)
_CHUNK_ELEMENTS = 1 << 18
#: but never fewer rows per chunk than this (a mini-batch of 64 runs whole)
_CHUNK_MIN_ROWS = 64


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


class _Stack:
    """Padded, stacked parameters of K same-depth candidates of one kind, any activations.

    ``models`` must be ordered by activation family (:data:`_FAMILIES`);
    ``self.slices`` holds the (family, start, stop) range of each family.
    """

    def __init__(self, kind: str, models: list, dtype: torch.dtype):
        self.kind = "gnn" if kind == "gnn" else "mlp"
        self.models = models
        self.K = K = len(models)
        self.dtype = dtype
        cfg0 = models[0].config
        self.n_in, self.n_out = cfg0["n_in"], cfg0["n_out"]
        self.depth = len(cfg0["hidden"])
        widths = np.array([m.config["hidden"] for m in models])  # (K, depth)
        self.widths = widths
        self.hmax = widths.max(axis=0)
        fams = [m.config["activation"] for m in models]
        self.slices = []
        start = 0
        for f in _FAMILIES:
            stop = start + fams.count(f)
            if stop > start:
                self.slices.append((f, start, stop))
            start = stop
        if start != K or [f for f, a, b in self.slices for _ in range(b - a)] != fams:
            raise DataError("a batched stack needs its candidates ordered by activation family.")
        self.masks: list[torch.Tensor | None] = []
        lead = (K, 1, 1) if self.kind == "gnn" else (K, 1)
        for layer in range(self.depth):
            mask = None
            if any(f == "sigmoid" for f, _, _ in self.slices):
                # sigmoid(0) = 1/2: padded sigmoid units are zeroed explicitly
                mask = torch.zeros(*lead, int(self.hmax[layer]), dtype=dtype)
                for k in range(K):
                    mask[k, ..., :widths[k, layer]] = 1
            self.masks.append(mask)
        dims_in = [1 if self.kind == "gnn" else self.n_in, *self.hmax[:-1]]
        params: dict[str, torch.Tensor] = {}
        if self.kind == "gnn":
            self.adj = models[0].adj.to(dtype)
            adj = self.adj
            nn_ = adj.shape[0]
            band = torch.triu(torch.tril(torch.ones_like(adj), 1), -1)
            # a chain's D^-1 A is tridiagonal: applying it is two (three with self loops) fused
            # multiply-adds over shifted node slices, much cheaper than a 6 x 6 batched GEMM
            self.tri = None
            if nn_ > 1 and bool((adj * (1 - band) == 0).all()):
                lo = torch.zeros(nn_, dtype=dtype)
                up = torch.zeros(nn_, dtype=dtype)
                lo[1:] = torch.diagonal(adj, -1)
                up[:-1] = torch.diagonal(adj, 1)
                di = torch.diagonal(adj).clone()
                shape = (1, nn_, 1, 1)
                lo_t = torch.zeros(nn_, dtype=dtype)
                up_t = torch.zeros(nn_, dtype=dtype)
                lo_t[1:] = up[:-1]  # (A^T)[i, i-1] = A[i-1, i]
                up_t[:-1] = lo[1:]  # (A^T)[i, i+1] = A[i+1, i]
                has_di = bool((di != 0).any())
                self.tri = (lo.reshape(shape), di.reshape(shape) if has_di else None, up.reshape(shape))
                self.tri_t = (lo_t.reshape(shape), di.reshape(shape) if has_di else None, up_t.reshape(shape))
            self.node_bias = bool(cfg0["node_bias"])
            self.root = bool(cfg0["root_weight"])
            self.nb = self.n_in if self.node_bias else 1
            for layer in range(self.depth):
                a, b = int(dims_in[layer]), int(self.hmax[layer])
                W = torch.zeros(K, a, b, dtype=dtype)
                B = torch.zeros(K, self.nb, 1, b, dtype=dtype)
                R = torch.zeros(K, a, b, dtype=dtype) if self.root else None
                for k, m in enumerate(models):
                    w = m.weights[layer].detach()
                    W[k, :w.shape[0], :w.shape[1]] = w
                    bb = m.biases[layer].detach()
                    B[k, :, 0, :bb.shape[1]] = bb
                    if R is not None:
                        r = m.roots[layer].detach()
                        R[k, :r.shape[0], :r.shape[1]] = r
                params[f"W{layer}"] = W
                params[f"B{layer}"] = B
                if R is not None:
                    params[f"R{layer}"] = R
        else:
            self.root = False
            for layer in range(self.depth):
                a, b = int(dims_in[layer]), int(self.hmax[layer])
                W = torch.zeros(K, a, b, dtype=dtype)
                B = torch.zeros(K, 1, b, dtype=dtype)
                for k, m in enumerate(models):
                    lin = m.layers[layer]
                    W[k, :lin.in_features, :lin.out_features] = lin.weight.detach().T
                    B[k, 0, :lin.out_features] = lin.bias.detach()
                params[f"W{layer}"] = W
                params[f"B{layer}"] = B
        hl = int(self.hmax[-1])
        Wo = torch.zeros(K, hl, self.n_out, dtype=dtype)
        Bo = torch.zeros(K, 1, self.n_out, dtype=dtype)
        for k, m in enumerate(models):
            Wo[k, :m.out.in_features] = m.out.weight.detach().T
            Bo[k, 0] = m.out.bias.detach()
        params["Wo"], params["Bo"] = Wo, Bo
        # one flat (K, n_weights) tensor holds every parameter, so the optimizer update and the
        # best-weights snapshot are a handful of whole-tensor ops instead of a loop over layers
        self.layout = []
        off = 0
        for name, p in params.items():
            size = int(np.prod(p.shape[1:]))
            self.layout.append((name, off, tuple(p.shape[1:])))
            off += size
        self.n_weights = off
        self.flat = torch.cat([p.reshape(K, -1) for p in params.values()], dim=1)
        self.params = self.views(self.flat)
        self.grad = torch.zeros_like(self.flat)  # rebound to a view of one shared buffer when training
        self._grad_chunk = torch.zeros_like(self.flat)
        self._work: dict = {}

    def views(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Parameter views (K, ...) into a flat (K, n_weights) tensor."""
        return {name: flat[:, off:off + int(np.prod(shape))].view(self.K, *shape) for name, off, shape in self.layout}

    # --- data ---------------------------------------------------------------------------------------------
    def inputs(self, x: torch.Tensor) -> tuple:
        """Per-sample inputs, sample index last or first, from standardised x (N, n_in).

        GNN: ``(x^T, (A x^T))`` both (n_nodes, N) (the first layer's node features and their
        neighbour averages, shared by all candidates); MLP: ``(x,)`` (N, n_in).
        """
        if self.kind == "gnn":
            xt = x.T.contiguous()
            return xt, (self.adj @ xt).contiguous()
        return (x,)

    @staticmethod
    def take(inputs: tuple, idx, kind: str) -> tuple:
        """Rows ``idx`` (a LongTensor or a slice) of :meth:`inputs`."""
        if kind == "gnn":
            return tuple(a[:, idx] for a in inputs)
        return tuple(a[idx] for a in inputs)

    def _ws(self, name: str, shape: tuple) -> torch.Tensor:
        """A reusable work buffer: the big intermediates of a step are written into the same memory
        every step instead of freshly allocated (and page-faulted) tensors."""
        key = (name, tuple(shape))
        buf = self._work.get(key)
        if buf is None:
            buf = self._work[key] = torch.empty(shape, dtype=self.dtype)
        return buf

    def _adj_apply(self, x: torch.Tensor, transpose: bool = False, bias: torch.Tensor | None = None,
                   out: torch.Tensor | None = None):
        """``A x`` (or ``A^T x``) over the node axis of x (K, n, M, w), plus an optional bias (K, nb, 1, w)."""
        K, n, m, w = x.shape
        if self.tri is None:
            a = self.adj.T if transpose else self.adj
            out = torch.matmul(a, x.reshape(K, n, m * w)).reshape(K, n, m, w)
            return out if bias is None else out.add_(bias)
        lo, di, up = self.tri_t if transpose else self.tri
        out = torch.empty(x.shape, dtype=x.dtype) if out is None else out
        if bias is None:
            torch.mul(x[:, 1:], up[:, :-1], out=out[:, :-1])
            out[:, -1:].zero_()
        else:
            b_top = bias[:, :-1] if bias.shape[1] == n else bias
            torch.addcmul(b_top, x[:, 1:], up[:, :-1], out=out[:, :-1])
            out[:, -1:].copy_(bias[:, -1:].expand(K, 1, m, w))
        out[:, 1:].addcmul_(x[:, :-1], lo[:, 1:])
        if di is not None:
            out.addcmul_(x, di)
        return out

    # --- activations ----------------------------------------------------------------------------------------
    def _act_(self, z: torch.Tensor, layer: int) -> torch.Tensor:
        """Apply each family's activation in place to its slice of z (K, ...)."""
        for fam, a, b in self.slices:
            zs = z[a:b]
            if fam == "tanh":
                zs.tanh_()
            elif fam == "relu":
                zs.clamp_(min=0)
            elif fam == "leaky_relu":
                torch.nn.functional.leaky_relu_(zs, _LEAKY_SLOPE)
            else:
                zs.sigmoid_().mul_(self.masks[layer][a:b])
        return z

    def _act_backward(self, dh: torch.Tensor, h: torch.Tensor, dz: torch.Tensor | None = None) -> torch.Tensor:
        """dL/dz from dL/dh and the (masked) activation output h, per family slice.

        Uses ATen's fused activation-backward kernels (the ones autograd runs), one pass each.
        """
        dz = torch.empty(h.shape, dtype=h.dtype) if dz is None else dz
        aten = torch.ops.aten
        for fam, a, b in self.slices:
            hs, ds, out = h[a:b], dh[a:b], dz[a:b]
            if fam == "tanh":  # 1 - tanh^2
                aten.tanh_backward.grad_input(ds, hs, grad_input=out)
            elif fam == "relu":
                aten.threshold_backward.grad_input(ds, hs, 0.0, grad_input=out)
            elif fam == "leaky_relu":  # h > 0 exactly where z > 0
                aten.leaky_relu_backward.grad_input(ds, hs, _LEAKY_SLOPE, True, grad_input=out)
            else:  # h (1 - h); masked units have h = 0 and get no gradient
                aten.sigmoid_backward.grad_input(ds, hs, grad_input=out)
        return dz

    # --- forward / backward --------------------------------------------------------------------------------
    def forward(self, params: dict, inp: tuple, save: bool = False):
        """Outputs (K, M, n_out) for M samples; with ``save`` also the hidden activations."""
        K = self.K
        hs = []
        if self.kind == "gnn":
            x0, ax = inp
            n, m = ax.shape
            h = None
            for layer in range(self.depth):
                W, B = params[f"W{layer}"], params[f"B{layer}"]
                b = W.shape[-1]
                if layer == 0:
                    # 1-D node features: A x W is an outer product, no matmul needed
                    z = torch.addcmul(B, ax.reshape(1, n, m, 1), W.reshape(K, 1, 1, b),
                                      out=self._ws(f"z{layer}", (K, n, m, b)))
                    if self.root:
                        z.addcmul_(x0.reshape(1, n, m, 1), params["R0"].reshape(K, 1, 1, b))
                else:
                    h2 = h.reshape(K, n * m, -1)
                    hw = torch.bmm(h2, W, out=self._ws("hw", (K, n * m, b)))  # (K, n*M, b)
                    z = self._adj_apply(hw.reshape(K, n, m, b), bias=B, out=self._ws(f"z{layer}", (K, n, m, b)))
                    if self.root:
                        z.reshape(K, n * m, b).baddbmm_(h2, params[f"R{layer}"])
                h = self._act_(z, layer)
                hs.append(h)
            pooled = h.sum(dim=1)  # (K, M, w): sum readout over the nodes
        else:
            (x,) = inp
            h = x.unsqueeze(0).expand(K, *x.shape)
            for layer in range(self.depth):
                W = params[f"W{layer}"]
                z = torch.baddbmm(params[f"B{layer}"], h, W, out=self._ws(f"z{layer}", (K, h.shape[1], W.shape[-1])))
                h = self._act_(z, layer)
                hs.append(h)
            pooled = h
        out = torch.baddbmm(params["Bo"], pooled, params["Wo"])
        return (out, pooled, hs) if save else out

    def backward(self, params: dict, inp: tuple, pooled, hs, dout) -> list:
        """Gradients (in layout order) of sum_k L_k given dL/dout (K, M, n_out)."""
        K = self.K
        g: dict[str, torch.Tensor] = {}
        g["Wo"] = torch.bmm(pooled.transpose(1, 2), dout)
        g["Bo"] = dout.sum(dim=1, keepdim=True)
        dpool = torch.bmm(dout, params["Wo"].transpose(1, 2))  # (K, M, w)
        if self.kind == "gnn":
            x0, ax = inp
            n, m = ax.shape
            dh = dpool.unsqueeze(1).expand(K, n, m, dpool.shape[-1])
            for layer in range(self.depth - 1, -1, -1):
                h = hs[layer]
                b = h.shape[-1]
                dz = self._act_backward(dh, h, self._ws("dz", h.shape))
                g[f"B{layer}"] = dz.sum(dim=2, keepdim=True) if self.node_bias else dz.sum(dim=(1, 2), keepdim=True)
                dz2 = dz.reshape(K, n * m, b)
                if layer == 0:
                    g["W0"] = torch.matmul(ax.reshape(1, 1, n * m), dz2)
                    if self.root:
                        g["R0"] = torch.matmul(x0.reshape(1, 1, n * m), dz2)
                    break
                hp = hs[layer - 1].reshape(K, n * m, -1)
                W = params[f"W{layer}"]
                u = self._adj_apply(dz, transpose=True, out=self._ws("u", dz.shape)).reshape(K, n * m, b)  # A^T dz
                g[f"W{layer}"] = torch.bmm(hp.transpose(1, 2), u)
                dh2 = torch.bmm(u, W.transpose(1, 2), out=self._ws(f"dh{layer}", (K, n * m, hp.shape[-1])))
                if self.root:
                    g[f"R{layer}"] = torch.bmm(hp.transpose(1, 2), dz2)
                    dh2.baddbmm_(dz2, params[f"R{layer}"].transpose(1, 2))
                dh = dh2.reshape(K, n, m, -1)
        else:
            (x,) = inp
            dh = dpool
            for layer in range(self.depth - 1, -1, -1):
                dz = self._act_backward(dh, hs[layer], self._ws("dz", hs[layer].shape))
                g[f"B{layer}"] = dz.sum(dim=1, keepdim=True)
                if layer == 0:
                    g["W0"] = torch.matmul(x.T, dz)
                    break
                hp = hs[layer - 1]
                g[f"W{layer}"] = torch.bmm(hp.transpose(1, 2), dz)
                dh = torch.bmm(dz, params[f"W{layer}"].transpose(1, 2), out=self._ws(f"dh{layer}", hp.shape))
        return [g[name] for name, _, _ in self.layout]

    def chunk_rows(self) -> int:
        """Rows per chunk of a large batch (see :data:`_CHUNK_ELEMENTS`)."""
        per_row = self.K * (self.n_in if self.kind == "gnn" else 1) * int(self.hmax.max())
        return max(_CHUNK_MIN_ROWS, _CHUNK_ELEMENTS // max(1, per_row))

    def grad_step(self, inp: tuple, y: torch.Tensor) -> torch.Tensor:
        """Fill ``self.grad`` with the gradient of sum_k mean squared error on (inp, y).

        Returns the per-candidate sum of squared errors (K,). Rows are processed in
        chunks; chunk gradients are summed, so the result is the whole batch's gradient.
        """
        m_all = y.shape[0]
        scale = 2.0 / (m_all * y.shape[1])
        step = self.chunk_rows()
        sse = None
        for start in range(0, m_all, step):
            stop = min(m_all, start + step)
            part = inp if (start == 0 and stop == m_all) else self.take(inp, slice(start, stop), self.kind)
            out, pooled, hs = self.forward(self.params, part, save=True)
            r = out - y[start:stop].unsqueeze(0)
            s = (r * r).sum(dim=(1, 2))
            sse = s if sse is None else sse + s
            grads = self.backward(self.params, part, pooled, hs, r.mul_(scale))
            if start == 0:
                torch.cat([gi.reshape(self.K, -1) for gi in grads], dim=1, out=self.grad)
            else:
                torch.cat([gi.reshape(self.K, -1) for gi in grads], dim=1, out=self._grad_chunk)
                self.grad.add_(self._grad_chunk)
        return sse

    def predict_sse(self, inp: tuple, y: torch.Tensor, params: dict | None = None) -> torch.Tensor:
        """Per-candidate sum of squared errors (K,) on (inp, y), in row chunks."""
        params = self.params if params is None else params
        m_all = y.shape[0]
        step = self.chunk_rows()
        sse = torch.zeros(self.K, dtype=self.dtype)
        for start in range(0, m_all, step):
            stop = min(m_all, start + step)
            part = inp if (start == 0 and stop == m_all) else self.take(inp, slice(start, stop), self.kind)
            r = self.forward(params, part) - y[start:stop].unsqueeze(0)
            sse += (r * r).sum(dim=(1, 2))
        return sse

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


def _real_mask(kind: str, models: list, dtype: torch.dtype) -> torch.Tensor:
    """(K, n_weights) mask of a stack of ``models``: 1 where a weight is real, 0 where it is padding."""
    ones = [copy.deepcopy(m) for m in models]
    with torch.no_grad():
        for m in ones:
            for p in m.parameters():
                p.fill_(1.0)
    return _Stack(kind, ones, dtype).flat


def _seed_int(seed) -> int:
    """One integer seed from an int, None or Generator (so batched and sequential runs match)."""
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return int(seed)
    return int(check_seed(seed).integers(0, 2**63 - 1))


# cost model of one training step of a stack (milliseconds), fitted on a 2-core CPU in float32:
# a fixed cost per stack and chunk (kernel dispatch), a cost per padded hidden unit and sample
# (the elementwise kernels, forward and backward) and one per padded weight and sample (the matmuls)
_COST_FIXED = 0.3
_COST_UNIT = 4.0e-6
_COST_MAC = 3.0e-8


def _stack_cost(widths: np.ndarray, rows: int, nodes: int, n_in0: int) -> float:
    """Modelled time of one step of a stack of candidates with hidden widths (k, depth) on ``rows`` samples."""
    return _stack_cost_h(len(widths), widths.max(axis=0), rows, nodes, n_in0)


def _stack_cost_h(k: int, hmax: np.ndarray, rows: int, nodes: int, n_in0: int) -> float:
    """:func:`_stack_cost` from the stack size k and its padded widths hmax (depth,)."""
    hmax = np.asarray(hmax, dtype=float)
    dims = np.concatenate([[float(n_in0)], hmax])
    per_row = k * nodes * (_COST_UNIT * hmax.sum() + _COST_MAC * float((dims[:-1] * dims[1:]).sum()))
    chunk = max(_CHUNK_MIN_ROWS, _CHUNK_ELEMENTS // max(1, k * nodes * int(hmax.max())))
    return _COST_FIXED * -(-rows // chunk) + rows * per_row


def _split_by_width(idx: list[int], candidates: list, n_buckets, rows: int, nodes: int, n_in0: int
                    ) -> list[list[int]]:
    """Split one depth group into width buckets so that narrow networks are not padded to the widest.

    ``n_buckets="auto"`` merges candidates greedily (start from one stack per candidate,
    repeatedly merge the pair of stacks whose merge saves most modelled time, see
    :func:`_stack_cost`, until no merge saves time); an int sorts by total width and
    cuts that many equal buckets.
    """
    if n_buckets == 1 or len(idx) < 2:
        return [idx]
    if n_buckets != "auto":
        order = sorted(idx, key=lambda i: (sum(candidates[i].hidden), tuple(candidates[i].hidden)))
        return [list(part) for part in np.array_split(np.array(order), int(n_buckets)) if len(part)]
    groups = [[i] for i in idx]
    hmax = [np.array(candidates[i].hidden, dtype=int) for i in idx]
    costs = [_stack_cost_h(1, h, rows, nodes, n_in0) for h in hmax]
    while len(groups) > 1:
        best, pair = 0.0, None
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                merged = _stack_cost_h(len(groups[a]) + len(groups[b]), np.maximum(hmax[a], hmax[b]),
                                       rows, nodes, n_in0)
                gain = costs[a] + costs[b] - merged
                if gain > best:
                    best, pair = gain, (a, b)
        if pair is None:
            break
        a, b = pair
        groups[a] = groups[a] + groups[b]
        hmax[a] = np.maximum(hmax[a], hmax[b])
        costs[a] = _stack_cost_h(len(groups[a]), hmax[a], rows, nodes, n_in0)
        del groups[b], hmax[b], costs[b]
    return [sorted(g) for g in groups]


def _family(c: Candidate) -> str:
    return _canon_activation(c.activation)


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
        Width buckets per depth group. Every bucket is one padded stack of
        all activations; more buckets pad less (narrow networks are not
        padded to the widest one) at the price of one more set of kernel
        launches per step. ``"auto"`` (default) groups the candidates by a
        cost model of the step time (:func:`_split_by_width`); ``1`` puts
        every candidate of a depth into one stack.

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
    if n_buckets != "auto" and (isinstance(n_buckets, bool) or not isinstance(n_buckets, (int, np.integer))
                                or int(n_buckets) < 1):
        raise DataError(f"n_buckets must be a positive int or 'auto', got {n_buckets!r}.")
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

    n = xt.shape[0]
    bs = n if config.batch_size is None else min(int(config.batch_size), n)
    groups: dict[int, list[int]] = {}
    for i, c in enumerate(candidates):
        groups.setdefault(len(tuple(c.hidden)), []).append(i)
    nodes, n_in0 = (n_in, 1) if key == "gnn" else (1, n_in)
    buckets = [b for idx in groups.values()
               for b in _split_by_width(idx, candidates, n_buckets, bs, nodes, n_in0)]
    # order each stack by activation family, so every family is one contiguous slice
    buckets = [sorted(b, key=lambda i: _FAMILIES.index(_family(candidates[i]))) for b in buckets]
    stacks = [(_Stack(key, [models[i] for i in idx], dt), idx) for idx in buckets]

    has_val = xv.shape[0] > 0
    n_groups = len(stacks)
    wd = float(config.weight_decay)
    # every stack's parameters and gradients are (K, n_weights) views into one buffer each, so one
    # Adam update (a handful of whole-buffer ops) serves all stacks
    flat_all = torch.cat([st.flat.reshape(-1) for st, _ in stacks])
    grad_all = torch.zeros_like(flat_all)
    off = 0
    for st, _ in stacks:
        size = st.K * st.n_weights
        st.flat = flat_all[off:off + size].view(st.K, st.n_weights)
        st.grad = grad_all[off:off + size].view(st.K, st.n_weights)
        st.params = st.views(st.flat)
        off += size
    # padded weights have zero gradients, hence zero Adam moments; a zero second moment makes the
    # square root in the update slow on common CPUs (a slow path for 0), so the padded entries of v are
    # held at 1 instead (v <- b2 v + (1 - b2) g^2 + (1 - b2) * padded). Their update stays exactly
    # zero (the first moment is zero); the real entries are untouched (they get + 0.0).
    padded = 1.0 - torch.cat([_real_mask(key, st.models, dt).reshape(-1) for st, _ in stacks])
    m_all, v_all = torch.zeros_like(flat_all), padded.clone()
    v_pad = padded * (1 - _BETA2)
    denom, step = torch.empty_like(flat_all), torch.empty_like(flat_all)
    sizes = torch.tensor([st.n_weights for st, idx in stacks for _ in idx])
    lr_cand = torch.tensor([float(candidates[i].lr) for _, idx in stacks for i in idx], dtype=dt)
    # the inputs are the same for every stack (same data, same graph): prepared and sliced once
    st0 = stacks[0][0]
    inp_all = st0.inputs(xt)
    inp_val = st0.inputs(xv) if has_val else None
    state = []
    for st, idx in stacks:
        K = st.K
        state.append({
            "best": st.flat.clone(),
            "best_score": torch.full((K,), float("inf"), dtype=torch.float64),
            "best_epoch": torch.full((K,), -1, dtype=torch.int64),
            "active": torch.ones(K, dtype=torch.bool),
            "n_epochs": torch.zeros(K, dtype=torch.int64),
            "stop": ["epochs"] * K, "train": [], "val": [],
        })
    t_step = 0
    for epoch in range(int(config.epochs)):
        live = [(st, s) for (st, _), s in zip(stacks, state) if bool(s["active"].any())]
        if not live:
            break
        if bs == n:
            batches = [None]
        else:
            perm = torch.randperm(n, generator=torch_gen)
            batches = list(torch.split(perm, bs))
        for st, s in live:
            s["total"] = torch.zeros(st.K, dtype=dt)
        # per-candidate step size, one entry per weight; early-stopped candidates get zero, so their
        # weights stay put
        active_all = torch.cat([s["active"] for s in state]).to(dt)
        lr_act = torch.repeat_interleave(lr_cand * active_all, sizes)
        for b_idx in batches:
            yb, inp = (yt, inp_all) if b_idx is None else (yt[b_idx], st0.take(inp_all, b_idx, st0.kind))
            for st, s in live:
                s["total"] += st.grad_step(inp, yb)
            t_step += 1
            bc1 = 1 - _BETA1 ** t_step
            bc2 = 1 - _BETA2 ** t_step
            g = grad_all.add(flat_all, alpha=wd) if wd else grad_all
            m_all.mul_(_BETA1).add_(g, alpha=1 - _BETA1)
            v_all.mul_(_BETA2).addcmul_(g, g, value=1 - _BETA2).add_(v_pad)
            torch.sqrt(v_all, out=denom).div_(bc2 ** 0.5).add_(_EPS)
            flat_all.addcdiv_(torch.mul(m_all, lr_act, out=step), denom, value=-1.0 / bc1)
        for st, s in live:
            # as robocal.nn.train records it: sum over batches of (batch mean x batch rows) / n
            tl = (s["total"] / (n_out * n)).to(torch.float64)
            s["train"].append(tl)
            if has_val:
                vl = (st.predict_sse(inp_val, yv) / (yv.shape[0] * n_out)).to(torch.float64)
                s["val"].append(vl)
                score = vl
            else:
                score = tl
            active = s["active"]
            finite = torch.isfinite(score)
            for k in torch.nonzero(active & ~finite).flatten().tolist():
                s["stop"][k] = "non-finite loss"
            improved = active & finite & (score < s["best_score"])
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
