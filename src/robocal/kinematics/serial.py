"""Serial chains from Denavit-Hartenberg tables, batched over parameter sets.

Conventions
-----------
A chain has ``n`` joints and an ``(n, 4)`` parameter table whose columns are
``[theta, d, a, alpha]`` (rad, mm, mm, rad):

* ``"dh"`` (standard, Denavit-Hartenberg 1955)::

      A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

* ``"mdh"`` (modified, Craig 1986); row ``i`` holds ``theta_i, d_i`` of joint
  ``i`` and ``a_{i-1}, alpha_{i-1}`` of the link before it::

      A_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)

For a revolute joint the joint value adds to ``theta`` (the table holds the
joint offset); for a prismatic joint it adds to ``d`` and ``theta`` is the
fixed angle. The tool point is ``base @ A_1 ... A_n @ [tool, 1]``.

Everything is vectorised: joint values ``q`` of shape (M, n) and parameter
sets ``dh`` of shape (P, n, 4) give positions (P, M, 3), frames
(P, M, 4, 4) and parameter Jacobians (P, M, 3, 4n + 9) without any Python
loop over M or P (only over the n joints). Positions are computed by a
backward recursion that carries only the tool point (about 14 flops per
joint and pose); frames and Jacobians by one forward pass that carries the
frame axes and origins. For one parameter set, :func:`chain_frames` (or
:meth:`SerialRobot.chain_frames`) keeps that pass as :class:`ChainFrames`, from
which the tool point, any subset of Jacobian columns, or their projection on a
direction per pose (a distance sensor) follow without recomputing the
kinematics: the inner loop of least-squares calibration.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import KW_ONLY, dataclass
from typing import Iterator

import numpy as np

from ..errors import DataError, ShapeError, WorkspaceWarning
from ..validation import as_array, check_joint_limits, check_radians
from .frames import check_transform, matrix_to_rpy, pose_to_matrix
from .inertials import check_link_inertials, transform_inertials
from .joint_map import check_coupling

__all__ = ["SerialRobot", "ChainFrames", "chain_frames", "fk_frames", "fk_positions", "param_jacobian"]

_CONVENTIONS = ("dh", "mdh")
_LIMIT_ACTIONS = ("ignore", "warn", "raise")
_BASE_NAMES = ("base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz")
_TOOL_NAMES = ("tool_x", "tool_y", "tool_z")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------
# input preparation
# ---------------------------------------------------------------------------


def _as_dh_batch(dh, n: int, name: str = "dh") -> tuple[np.ndarray, bool]:
    """Return (P, n, 4) and whether the input had a batch axis."""
    a = as_array(dh, name)
    if a.shape == (n, 4):
        return a[None], False
    if a.ndim == 3 and a.shape[1:] == (n, 4):
        if a.shape[0] == 0:
            raise ShapeError(f"{name} has zero parameter sets (shape {a.shape}); pass at least one.")
        return a, True
    raise ShapeError(
        f"{name} must have shape ({n}, 4) or (P, {n}, 4) (columns theta, d, a, alpha per joint), got {a.shape}."
    )


def _as_base_batch(base, name: str = "base") -> tuple[np.ndarray, bool]:
    T = check_transform(base, name, batch=True)
    return (T[None], False) if T.ndim == 2 else (T, True)


def _as_tool_batch(tool, name: str = "tool") -> tuple[np.ndarray, bool]:
    t = as_array(tool, name)
    if t.shape == (3,):
        return t[None], False
    if t.ndim == 2 and t.shape[1] == 3:
        return t, True
    raise ShapeError(f"{name} must have shape (3,) or (P, 3) (tool offset in the flange frame, mm), got {t.shape}.")


def _batch_size(*arrays: np.ndarray) -> int:
    sizes = {a.shape[0] for a in arrays}
    sizes.discard(1)
    if len(sizes) > 1:
        raise ShapeError(
            f"parameter batches disagree in size ({sorted(sizes)}); dh, base and tool batches "
            "must share one P (or have P = 1)."
        )
    return sizes.pop() if sizes else 1


def _joint_terms(q: np.ndarray, dh: np.ndarray, revolute: np.ndarray) -> Iterator[tuple]:
    """Yield per joint ``(ct, st, d, a, ca, sa)`` broadcastable to (P, M).

    ``q`` (M, n), ``dh`` (P, n, 4). Angles of revolute joints combine the
    shared joint value with the per-set offset through the addition theorem,
    so only (M, n) and (P, n) trigonometric calls are made.
    """
    P = dh.shape[0]
    th, dd, aa, al = (dh[:, :, k] for k in range(4))
    ca_all, sa_all = np.cos(al), np.sin(al)
    if P > 1:
        cq, sq = np.cos(q), np.sin(q)
        co, so = np.cos(th), np.sin(th)
    for i in range(q.shape[1]):
        if revolute[i]:
            if P > 1:
                ct = np.multiply.outer(co[:, i], cq[:, i])
                ct -= np.multiply.outer(so[:, i], sq[:, i])
                st = np.multiply.outer(so[:, i], cq[:, i])
                st += np.multiply.outer(co[:, i], sq[:, i])
            else:
                t = q[:, i] + th[0, i]
                ct, st = np.cos(t)[None], np.sin(t)[None]
            d = dd[:, i, None]
        else:
            ct, st = np.cos(th[:, i, None]), np.sin(th[:, i, None])
            d = dd[:, i, None] + q[None, :, i]
        yield ct, st, d, aa[:, i, None], ca_all[:, i, None], sa_all[:, i, None]


def _is_identity(T: np.ndarray) -> bool:
    return bool(np.array_equal(T, np.broadcast_to(np.eye(4), T.shape)))


# ---------------------------------------------------------------------------
# pure batched kernels
# ---------------------------------------------------------------------------


def fk_positions(q, dh, *, convention: str = "dh", revolute=None, base=None, tool=None) -> np.ndarray:
    """Tool-point positions, batched over parameter sets and configurations.

    Parameters
    ----------
    q : ndarray, shape (M, n)
        Joint values (rad for revolute, mm for prismatic). Not validated here;
        :class:`SerialRobot` validates.
    dh : ndarray, shape (P, n, 4)
        Columns theta, d, a, alpha (rad, mm, mm, rad).
    convention : {"dh", "mdh"}
    revolute : ndarray of bool, shape (n,), optional
        Default: all revolute.
    base : ndarray, shape (4, 4) or (P, 4, 4), optional
    tool : ndarray, shape (3,) or (P, 3), optional
        Tool point in the flange frame (mm).

    Returns
    -------
    ndarray, shape (P, M, 3)
        mm.
    """
    q = np.asarray(q, dtype=float)
    dh = np.asarray(dh, dtype=float)
    M, n = q.shape
    revolute = np.ones(n, bool) if revolute is None else np.asarray(revolute, bool)
    tool = np.zeros((1, 3)) if tool is None else np.asarray(tool, float).reshape(-1, 3)
    P = max(dh.shape[0], tool.shape[0], 1 if base is None else np.asarray(base).reshape(-1, 4, 4).shape[0])
    # backward recursion: v_{i-1} = A_i v_i, starting at the tool point
    vx, vy, vz = tool[:, 0, None], tool[:, 1, None], tool[:, 2, None]
    terms = list(_joint_terms(q, dh, revolute))
    std = convention == "dh"
    for ct, st, d, a, ca, sa in reversed(terms):
        if std:  # Rz(theta) Tz(d) Tx(a) Rx(alpha)
            vy, vz = ca * vy - sa * vz, sa * vy + ca * vz
            vx = vx + a
            vz = vz + d
            vx, vy = ct * vx - st * vy, st * vx + ct * vy
        else:  # Rx(alpha) Tx(a) Rz(theta) Tz(d)
            vz = vz + d
            vx, vy = ct * vx - st * vy, st * vx + ct * vy
            vx = vx + a
            vy, vz = ca * vy - sa * vz, sa * vy + ca * vz
    out = np.empty((P, M, 3))
    if base is None or _is_identity(np.asarray(base)):
        out[..., 0], out[..., 1], out[..., 2] = vx, vy, vz
    else:
        B = np.asarray(base, float).reshape(-1, 4, 4)
        for r in range(3):
            out[..., r] = B[:, r, 0, None] * vx + B[:, r, 1, None] * vy + B[:, r, 2, None] * vz + B[:, r, 3, None]
    return out


def _forward(q, dh, convention, revolute, base, tool, keep_frames: bool):
    """Forward pass carrying frame axes and origins (component arrays)."""
    M, n = q.shape
    B = np.eye(4)[None] if base is None else np.asarray(base, float).reshape(-1, 4, 4)
    x = [B[:, r, 0, None] for r in range(3)]
    y = [B[:, r, 1, None] for r in range(3)]
    z = [B[:, r, 2, None] for r in range(3)]
    o = [B[:, r, 3, None] for r in range(3)]
    frames = [(x, y, z, o)] if keep_frames else None
    std = convention == "dh"
    for ct, st, d, a, ca, sa in _joint_terms(q, dh, revolute):
        if std:
            x1 = [x[r] * ct + y[r] * st for r in range(3)]
            y1 = [y[r] * ct - x[r] * st for r in range(3)]
            o = [o[r] + d * z[r] + a * x1[r] for r in range(3)]
            y2 = [y1[r] * ca + z[r] * sa for r in range(3)]
            z = [z[r] * ca - y1[r] * sa for r in range(3)]
            x, y = x1, y2
        else:
            y1 = [y[r] * ca + z[r] * sa for r in range(3)]
            z = [z[r] * ca - y[r] * sa for r in range(3)]
            o = [o[r] + a * x[r] for r in range(3)]
            x1 = [x[r] * ct + y1[r] * st for r in range(3)]
            y = [y1[r] * ct - x[r] * st for r in range(3)]
            x = x1
            o = [o[r] + d * z[r] for r in range(3)]
        if keep_frames:
            frames.append((x, y, z, o))
    t = np.zeros((1, 3)) if tool is None else np.asarray(tool, float).reshape(-1, 3)
    p = [o[r] + t[:, 0, None] * x[r] + t[:, 1, None] * y[r] + t[:, 2, None] * z[r] for r in range(3)]
    return x, y, z, p, frames


def fk_frames(q, dh, *, convention: str = "dh", revolute=None, base=None, tool=None) -> np.ndarray:
    """Tool frames (flange orientation, tool-point origin), batched.

    Parameters are as for :func:`fk_positions`.

    Returns
    -------
    ndarray, shape (P, M, 4, 4)
        World <- tool transforms; translation in mm.
    """
    q = np.asarray(q, dtype=float)
    dh = np.asarray(dh, dtype=float)
    M, n = q.shape
    revolute = np.ones(n, bool) if revolute is None else np.asarray(revolute, bool)
    x, y, z, p, _ = _forward(q, dh, convention, revolute, base, tool, keep_frames=False)
    P = max(v.shape[0] for v in (*x, *p))
    T = np.zeros((P, M, 4, 4))
    for r in range(3):
        T[..., r, 0], T[..., r, 1], T[..., r, 2], T[..., r, 3] = x[r], y[r], z[r], p[r]
    T[..., 3, 3] = 1.0
    return T


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def param_jacobian(q, dh, *, convention: str = "dh", revolute=None, base=None, tool=None) -> np.ndarray:
    """Analytic Jacobian of the tool position w.r.t. all chain parameters.

    Parameters are as for :func:`fk_positions`.

    Returns
    -------
    ndarray, shape (P, M, 3, 4n + 9)
        Columns: for each joint ``theta, d, a, alpha`` (mm/rad, 1, 1, mm/rad),
        then the base pose ``x, y, z, rx, ry, rz`` (with ``R = Rz Ry Rx``),
        then the tool offset ``x, y, z`` (flange frame).

    Notes
    -----
    For standard DH, ``theta_i`` and ``d_i`` rotate about / translate along
    ``z_{i-1}`` through ``o_{i-1}``, ``a_i`` and ``alpha_i`` translate along /
    rotate about ``x_i`` through ``o_i``. For modified DH, ``alpha_{i-1}`` and
    ``a_{i-1}`` act along ``x_{i-1}`` at ``o_{i-1}`` and ``theta_i``, ``d_i``
    along ``z_i`` at ``o_i``. A rotation about axis ``w`` through ``c`` moves
    the tool point ``p`` by ``w x (p - c)``.
    """
    q = np.asarray(q, dtype=float)
    dh = np.asarray(dh, dtype=float)
    M, n = q.shape
    revolute = np.ones(n, bool) if revolute is None else np.asarray(revolute, bool)
    Bs = None if base is None else np.asarray(base, float).reshape(-1, 4, 4)
    ts = None if tool is None else np.asarray(tool, float).reshape(-1, 3)
    if dh.shape[0] == 1 and (Bs is None or Bs.shape[0] == 1) and (ts is None or ts.shape[0] == 1):
        # one parameter set: the single-set kernel (all joints' columns in a few vectorised steps)
        cf = chain_frames(q, dh[0], convention=convention, revolute=revolute,
                          base=None if Bs is None else Bs[0], tool=None if ts is None else ts[0])
        return np.ascontiguousarray(cf.jacobian_t().transpose(2, 1, 0))[None]
    x, y, z, p, frames = _forward(q, dh, convention, revolute, base, tool, keep_frames=True)
    P = max(v.shape[0] for v in (*x, *p))
    K = 4 * n + 9
    # columns are computed into a (K, 3, P, M) buffer (contiguous writes) and
    # transposed once at the end
    Jt = np.empty((K, 3, P, M))

    def put(k, v):
        for r in range(3):
            Jt[k, r] = v[r]

    def put_cross(k, w, c):  # w x (p - c), c a frame origin
        rel = [p[r] - c[r] for r in range(3)]
        out = Jt[k]
        np.multiply(w[1], rel[2], out=out[0])
        out[0] -= w[2] * rel[1]
        np.multiply(w[2], rel[0], out=out[1])
        out[1] -= w[0] * rel[2]
        np.multiply(w[0], rel[1], out=out[2])
        out[2] -= w[1] * rel[0]

    std = convention == "dh"
    for i in range(n):
        xa, _, za, oa = frames[i]  # frame i-1
        xb, _, zb, ob = frames[i + 1]  # frame i
        if std:
            put_cross(4 * i + 0, za, oa)
            put(4 * i + 1, za)
            put(4 * i + 2, xb)
            put_cross(4 * i + 3, xb, ob)
        else:
            put_cross(4 * i + 0, zb, ob)
            put(4 * i + 1, zb)
            put(4 * i + 2, xa)
            put_cross(4 * i + 3, xa, oa)
    # base pose: p = R(rx, ry, rz) p_r + t with R = Rz Ry Rx
    B = np.eye(4)[None] if base is None else np.asarray(base, float).reshape(-1, 4, 4)
    Pb = B.shape[0]
    k0 = 4 * n
    Jt[k0 : k0 + 3] = np.eye(3)[:, :, None, None]
    rpy = matrix_to_rpy(B)  # (Pb, 3)
    cz, sz, cy, sy = np.cos(rpy[:, 2]), np.sin(rpy[:, 2]), np.cos(rpy[:, 1]), np.sin(rpy[:, 1])
    zero, one = np.zeros((Pb, 1)), np.ones((Pb, 1))
    w_x = [(cz * cy)[:, None], (sz * cy)[:, None], (-sy)[:, None]]  # Rz Ry e_x
    w_y = [(-sz)[:, None], cz[:, None], zero]  # Rz e_y
    w_z = [zero, zero, one]
    t_b = [B[:, r, 3, None] for r in range(3)]
    put_cross(k0 + 3, w_x, t_b)
    put_cross(k0 + 4, w_y, t_b)
    put_cross(k0 + 5, w_z, t_b)
    put(k0 + 6, x)
    put(k0 + 7, y)
    put(k0 + 8, z)
    return np.ascontiguousarray(np.moveaxis(Jt, (0, 1), (3, 2)))


# ---------------------------------------------------------------------------
# one parameter set: one forward pass gives the tool point and any Jacobian columns
# ---------------------------------------------------------------------------


class ChainFrames:
    """Frames of one serial chain (one parameter set) at M configurations.

    Built by :meth:`SerialRobot.chain_frames` (or :func:`chain_frames`): one
    forward pass stores every joint frame's axes and origin in
    component-major arrays, from which the tool point and any subset of the
    parameter-Jacobian columns follow without another kinematics pass (the
    hot path of least-squares calibration).

    Attributes
    ----------
    X, Y, Z, O : ndarray, shape (n + 1, 3, M)
        Axes and origins (mm) of frames 0 (the base) to n (the flange), world
        frame, component-major.
    p : ndarray, shape (3, M)
        Tool point, mm, component-major.
    """

    __slots__ = ("X", "Y", "Z", "O", "p", "convention", "base_w", "base_t", "n")

    def __init__(self, X, Y, Z, O, p, convention, base_w, base_t):
        self.X, self.Y, self.Z, self.O, self.p = X, Y, Z, O, p
        self.convention = convention
        self.base_w = base_w  # (3, 3): rotation axes of base rx, ry, rz (rows)
        self.base_t = base_t  # (3,): base translation
        self.n = X.shape[0] - 1

    @property
    def position(self) -> np.ndarray:
        """Tool points, shape (M, 3), mm (a transposed view of :attr:`p`)."""
        return self.p.T

    def jacobian_t(self, columns=None) -> np.ndarray:
        """Parameter-Jacobian columns, component-major.

        Parameters
        ----------
        columns : array_like of int, optional
            Indices into the ``4n + 9`` parameters (``SerialRobot.param_names``
            order); default all.

        Returns
        -------
        ndarray, shape (k, 3, M)
            ``out[j, r, m]`` = d p_r(q_m) / d param[columns[j]] (mm per mm or per rad).
        """
        n = self.n
        K = 4 * n + 9
        cols = np.arange(K) if columns is None else np.asarray(columns, dtype=np.intp).reshape(-1)
        if cols.size and (cols.min() < 0 or cols.max() >= K):
            raise ShapeError(f"columns must index the {K} chain parameters (0 .. {K - 1}), got {cols.tolist()}.")
        X, Y, Z, O, p = self.X, self.Y, self.Z, self.O, self.p
        M = p.shape[1]
        out = np.empty((cols.size, 3, M))
        pos = np.arange(cols.size)
        dh = cols < 4 * n
        joint, kind = cols[dh] // 4, cols[dh] % 4
        pdh = pos[dh]
        std = self.convention == "dh"
        # frame index of each kind's axis: std theta/d about z_{i-1}, a/alpha along x_i;
        # mdh theta/d about z_i, a/alpha along x_{i-1}
        zf = joint if std else joint + 1
        xf = joint + 1 if std else joint
        for k, (W, f) in enumerate(((Z, zf), (Z, zf), (X, xf), (X, xf))):
            sel = kind == k
            if not sel.any():
                continue
            idx = f[sel]
            if k in (1, 2):  # translations along the axis
                out[pdh[sel]] = W[idx]
            else:  # rotations about the axis through the frame origin: w x (p - o)
                out[pdh[sel]] = _cross3(W[idx], p - O[idx])
        rest = ~dh
        for j, c in zip(pos[rest], cols[rest]):
            c = int(c) - 4 * n
            if c < 3:
                out[j] = 0.0
                out[j, c] = 1.0
            elif c < 6:
                out[j] = _cross3(self.base_w[c - 3][:, None], p - self.base_t[:, None])
            else:
                out[j] = (X, Y, Z)[c - 6][n]
        return out

    def jacobian(self, columns=None) -> np.ndarray:
        """Parameter-Jacobian columns, shape (M, 3, k) (a transposed view of :meth:`jacobian_t`)."""
        return self.jacobian_t(columns).transpose(2, 1, 0)

    def jacobian_dot(self, u, columns=None) -> np.ndarray:
        """Jacobian columns projected on one direction per pose: ``sum_r u[r, m] J[m, r, k]``.

        The derivative of ``u . p`` with ``u`` held fixed (a distance sensor's
        Jacobian, with ``u`` the unit cable direction), without forming the
        (k, 3, M) Jacobian: a rotation about axis ``w`` through ``o`` gives
        ``u . (w x (p - o)) = w . ((p - o) x u)``, a translation along ``w``
        gives ``u . w``.

        Parameters
        ----------
        u : ndarray, shape (3, M)
            Directions, component-major.
        columns : array_like of int, optional
            As for :meth:`jacobian_t`; default all.

        Returns
        -------
        ndarray, shape (k, M)
        """
        n = self.n
        K = 4 * n + 9
        cols = np.arange(K) if columns is None else np.asarray(columns, dtype=np.intp).reshape(-1)
        if cols.size and (cols.min() < 0 or cols.max() >= K):
            raise ShapeError(f"columns must index the {K} chain parameters (0 .. {K - 1}), got {cols.tolist()}.")
        X, Z, O, p = self.X, self.Z, self.O, self.p
        u = np.asarray(u, float)
        V = _cross3(p - O, u)  # (n + 1, 3, M): (p - o_f) x u for every frame
        # table rows: 0 z.V, 1 z.u, 2 x.u, 3 x.V, each (n + 1, M)
        T = np.empty((4, n + 1, p.shape[1]))
        np.einsum("frm,frm->fm", Z, V, out=T[0])
        np.einsum("frm,rm->fm", Z, u, out=T[1])
        np.einsum("frm,rm->fm", X, u, out=T[2])
        np.einsum("frm,frm->fm", X, V, out=T[3])
        out = np.empty((cols.size, p.shape[1]))
        dh = cols < 4 * n
        joint, kind = cols[dh] // 4, cols[dh] % 4
        std = self.convention == "dh"
        frame = np.where(kind < 2, joint if std else joint + 1, joint + 1 if std else joint)
        out[dh] = T[kind, frame]
        for j in np.flatnonzero(~dh):
            c = int(cols[j]) - 4 * n
            if c < 3:
                out[j] = u[c]
            elif c < 6:
                w = self.base_w[c - 3]
                out[j] = w @ _cross3(p - self.base_t[:, None], u)
            else:
                out[j] = np.einsum("rm,rm->m", (X, self.Y, Z)[c - 6][n], u)
        return out


def _cross3(w, r):
    """Cross product over axis -2 of (..., 3, M) arrays, same operation order as the batched kernel."""
    out = np.empty(np.broadcast_shapes(w.shape, r.shape))
    np.multiply(w[..., 1, :], r[..., 2, :], out=out[..., 0, :])
    out[..., 0, :] -= w[..., 2, :] * r[..., 1, :]
    np.multiply(w[..., 2, :], r[..., 0, :], out=out[..., 1, :])
    out[..., 1, :] -= w[..., 0, :] * r[..., 2, :]
    np.multiply(w[..., 0, :], r[..., 1, :], out=out[..., 2, :])
    out[..., 2, :] -= w[..., 1, :] * r[..., 0, :]
    return out


def _base_axes(base_rpy) -> np.ndarray:
    """Rows: world axes of the base rotations rx, ry, rz (``R = Rz Ry Rx``), shape (3, 3)."""
    cz, sz, cy, sy = np.cos(base_rpy[2]), np.sin(base_rpy[2]), np.cos(base_rpy[1]), np.sin(base_rpy[1])
    return np.array([[cz * cy, sz * cy, -sy], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])


def chain_frames(q, dh, *, convention: str = "dh", revolute=None, base=None, tool=None, base_rpy=None) -> ChainFrames:
    """One forward pass of a single parameter set, kept for positions and Jacobian columns.

    Parameters
    ----------
    q : ndarray, shape (M, n)
        Joint values (rad for revolute, mm for prismatic). Not validated here.
    dh : ndarray, shape (n, 4)
        Columns theta, d, a, alpha (rad, mm, mm, rad).
    convention : {"dh", "mdh"}
    revolute : ndarray of bool, shape (n,), optional
    base : ndarray, shape (4, 4), optional
    tool : ndarray, shape (3,), optional
        Tool point in the flange frame, mm.
    base_rpy : ndarray, shape (3,), optional
        Base rotation angles the base Jacobian columns differentiate; default
        ``matrix_to_rpy(base)``.

    Returns
    -------
    ChainFrames
    """
    q = np.asarray(q, dtype=float)
    dh = np.asarray(dh, dtype=float)
    M, n = q.shape
    revolute = np.ones(n, bool) if revolute is None else np.asarray(revolute, bool)
    B = np.eye(4) if base is None else np.asarray(base, float).reshape(4, 4)
    t = np.zeros(3) if tool is None else np.asarray(tool, float).reshape(3)
    th, dd, aa, al = dh[:, 0], dh[:, 1], dh[:, 2], dh[:, 3]
    ca, sa = np.cos(al), np.sin(al)
    ang = np.where(revolute, q + th, th).T  # (n, M)
    C, S = np.cos(ang), np.sin(ang)
    X, Y, Z, O = (np.empty((n + 1, 3, M)) for _ in range(4))
    for A, c in ((X, 0), (Y, 1), (Z, 2), (O, 3)):
        A[0] = B[:3, c, None]
    std = convention == "dh"
    for i in range(n):
        ct, st = C[i], S[i]
        d = dd[i] if revolute[i] else dd[i] + q[:, i]
        x, y, z, o = X[i], Y[i], Z[i], O[i]
        if std:  # Rz(theta) Tz(d) Tx(a) Rx(alpha)
            x1 = X[i + 1]
            np.multiply(x, ct, out=x1)
            x1 += y * st
            y1 = y * ct
            y1 -= x * st
            on = O[i + 1]
            np.add(o, d * z, out=on)
            on += aa[i] * x1
            np.multiply(y1, ca[i], out=Y[i + 1])
            Y[i + 1] += z * sa[i]
            np.multiply(z, ca[i], out=Z[i + 1])
            Z[i + 1] -= y1 * sa[i]
        else:  # Rx(alpha) Tx(a) Rz(theta) Tz(d)
            y1 = y * ca[i]
            y1 += z * sa[i]
            zn = Z[i + 1]
            np.multiply(z, ca[i], out=zn)
            zn -= y * sa[i]
            on = O[i + 1]
            np.add(o, aa[i] * x, out=on)
            np.multiply(x, ct, out=X[i + 1])
            X[i + 1] += y1 * st
            np.multiply(y1, ct, out=Y[i + 1])
            Y[i + 1] -= x * st
            on += d * zn
    p = O[n] + t[0] * X[n]
    p += t[1] * Y[n]
    p += t[2] * Z[n]
    rpy = matrix_to_rpy(B) if base_rpy is None else np.asarray(base_rpy, float).reshape(3)
    return ChainFrames(X, Y, Z, O, p, convention, _base_axes(rpy), B[:3, 3].copy())


# ---------------------------------------------------------------------------
# the robot object
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SerialRobot:
    """An immutable serial robot described by a DH table.

    Parameters
    ----------
    name : str
        Name shown in messages and tables.
    dh : array_like, shape (n, 4)
        Columns ``[theta_offset (rad), d (mm), a (mm), alpha (rad)]``. For a
        prismatic joint the joint value adds to ``d`` and ``theta`` is fixed.
        With ``convention="mdh"`` row ``i`` holds ``a_{i-1}, alpha_{i-1}``.
    convention : {"dh", "mdh"}
        Standard or modified (Craig) DH.
    joint_types : str, optional
        One ``"R"`` (revolute) or ``"P"`` (prismatic) per joint; default all
        revolute.
    limits : array_like, shape (n, 2), optional
        Joint limits, rad for R and mm for P. Default ``(-pi, pi)`` for
        revolute and ``(-inf, inf)`` for prismatic joints.
    base : array_like, shape (4, 4), optional
        World <- robot-base transform (mm). Default identity.
    tool : array_like, shape (3,), optional
        Tool point in the flange frame (mm). Default zeros.
    description, source : str
        Free text: what the robot is and where its numbers come from.
    inertials : array_like, shape (n, 4), optional
        Link masses and centres of mass, one row per joint for the link it
        moves: ``mass_kg, cx, cy, cz`` with the centre in mm in DH frame ``i``
        (standard DH: the frame at the end of DH row ``i``; modified DH:
        frame ``i``). ``None`` (default): unknown. Read by the physics model
        (``GeometricCalibrator(..., compliance=True)``); kinematics ignore it.
        See :mod:`robocal.kinematics.inertials`.
    coupling : array_like, shape (n, n), optional
        Joint coupling: kinematic joints (the DH table's) = ``coupling @``
        controller joints. Every method takes controller joints ``q`` and
        applies ``q @ coupling.T`` before the kinematics (FANUC's J2/J3
        interaction: ``coupling[2, 1] = 1``, i.e. ``q3_kin = q3 + q2``).
        ``None`` (default): none. See :mod:`robocal.kinematics.joint_map`.

    Notes
    -----
    Arrays are copied and made read-only; use :meth:`replace` to derive a
    modified robot.
    """

    name: str
    dh: np.ndarray
    _: KW_ONLY
    convention: str = "dh"
    joint_types: str | None = None
    limits: np.ndarray | None = None
    base: np.ndarray | None = None
    tool: np.ndarray | None = None
    description: str = ""
    source: str = ""
    inertials: np.ndarray | None = None
    coupling: np.ndarray | None = None

    def __post_init__(self):
        dh = as_array(self.dh, f"{self.name}: dh")
        if dh.ndim != 2 or dh.shape[1] != 4 or dh.shape[0] < 1:
            raise ShapeError(
                f"{self.name}: dh must have shape (n_joints, 4) with columns theta, d, a, alpha, got {dh.shape}."
            )
        n = dh.shape[0]
        if self.convention not in _CONVENTIONS:
            raise DataError(
                f"{self.name}: convention must be 'dh' (standard) or 'mdh' (modified, Craig), got {self.convention!r}."
            )
        jt = "R" * n if self.joint_types is None else str(self.joint_types).upper()
        if len(jt) != n or set(jt) - {"R", "P"}:
            raise DataError(
                f"{self.name}: joint_types must be a string of {n} letters 'R' or 'P' (one per DH row), "
                f"got {self.joint_types!r}."
            )
        rev = np.array([c == "R" for c in jt])
        lim = check_joint_limits(self.limits, rev, self.name)
        base = np.eye(4) if self.base is None else check_transform(self.base, f"{self.name}: base")
        tool = np.zeros(3) if self.tool is None else as_array(self.tool, f"{self.name}: tool")
        if tool.shape != (3,):
            raise ShapeError(f"{self.name}: tool must have shape (3,) (x, y, z in the flange frame, mm), got {tool.shape}.")
        object.__setattr__(self, "dh", _readonly(dh))
        object.__setattr__(self, "joint_types", jt)
        object.__setattr__(self, "limits", _readonly(lim))
        object.__setattr__(self, "base", _readonly(base))
        object.__setattr__(self, "tool", _readonly(tool))
        object.__setattr__(self, "inertials", check_link_inertials(self.inertials, n, self.name))
        object.__setattr__(self, "coupling", check_coupling(self.coupling, n, self.name))
        object.__setattr__(self, "_revolute", _readonly(rev).astype(bool))
        # revolute values beyond 2*pi (or beyond the widest revolute limit, e.g.
        # +/-400 deg on a wrist axis) look like degrees
        rlim = np.abs(lim[rev]) if rev.any() else np.zeros(1)
        rlim = rlim[np.isfinite(rlim)]
        object.__setattr__(self, "_radian_limit", max(2 * np.pi, float(rlim.max()) if rlim.size else 0.0) + 1e-9)

    # -- basic properties --------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return self.dh.shape[0]

    @property
    def revolute(self) -> np.ndarray:
        """Boolean mask (n,), True for revolute joints."""
        return self._revolute

    @property
    def n_params(self) -> int:
        """Length of :meth:`param_vector`: ``4n + 6 + 3``."""
        return 4 * self.n_joints + 9

    def __repr__(self) -> str:
        return f"SerialRobot({self.name!r}, n_joints={self.n_joints}, joint_types={self.joint_types!r}, convention={self.convention!r})"

    def replace(self, **changes) -> "SerialRobot":
        """Return a copy with some fields replaced (``dh``, ``base``, ``tool``, ``inertials``, ...).

        The inertials are kept (their centres stay in the same DH frames). A
        ``dh`` with fewer rows and no new ``inertials`` keeps the first rows
        (the sub-chain's links); with more rows, give ``inertials=`` (or
        ``inertials=None``).
        """
        if "inertials" not in changes and self.inertials is not None and "dh" in changes:
            n = int(np.shape(changes["dh"])[0]) if np.ndim(changes["dh"]) == 2 else self.n_joints
            if n < self.n_joints:
                changes["inertials"] = self.inertials[:n]
            elif n > self.n_joints:
                raise ShapeError(
                    f"{self.name}: replace(dh=...) gives {n} joints but the robot's inertials have "
                    f"{self.n_joints} rows; pass inertials=<({n}, 4) mass_kg, cx, cy, cz> or inertials=None."
                )
        if "coupling" not in changes and self.coupling is not None and "dh" in changes:
            n = int(np.shape(changes["dh"])[0]) if np.ndim(changes["dh"]) == 2 else self.n_joints
            if n != self.n_joints:  # the first n joints: exact only if they are not driven by the later ones
                C = self.coupling
                if n > self.n_joints or np.any(C[:n, n:] != 0):
                    raise ShapeError(
                        f"{self.name}: replace(dh=...) gives {n} joints but the robot's coupling is "
                        f"{self.n_joints} x {self.n_joints}" + ("" if n > self.n_joints else
                                                                f" and couples joints 1..{n} to later ones")
                        + f"; pass coupling=<({n}, {n}) matrix> or coupling=None."
                    )
                changes["coupling"] = C[:n, :n]
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-JSON description (lists of floats; mm and rad); inverse of :meth:`from_dict`.

        ``"inertials"`` ((n, 4) rows mass kg, centre mm in DH frame i) is
        present only when the robot has them.
        """
        d = {
            "name": self.name,
            "convention": self.convention,
            "joint_types": self.joint_types,
            "dh": self.dh.tolist(),
            "limits": [[None if not np.isfinite(v) else float(v) for v in row] for row in self.limits],
            "base": self.base.tolist(),
            "tool": self.tool.tolist(),
            "description": self.description,
            "source": self.source,
            "units": "dh columns theta (rad), d (mm), a (mm), alpha (rad); limits rad (R) / mm (P); base, tool mm",
        }
        if self.inertials is not None:
            d["inertials"] = self.inertials.tolist()
            d["units"] += "; inertials rows mass (kg), centre of mass x, y, z (mm, DH frame i)"
        if self.coupling is not None:
            d["coupling"] = self.coupling.tolist()
            d["units"] += "; coupling: kinematic joints = coupling @ controller joints"
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SerialRobot":
        """Robot from :meth:`to_dict` output (``None`` limits read as unbounded; no ``inertials``: None)."""
        try:
            lim = d.get("limits")
            if lim is not None:
                lim = [[-np.inf if (k == 0 and v is None) else np.inf if v is None else v for k, v in enumerate(row)] for row in lim]
            return cls(
                d["name"], d["dh"], convention=d.get("convention", "dh"), joint_types=d.get("joint_types"),
                limits=lim, base=d.get("base"), tool=d.get("tool"),
                description=d.get("description", ""), source=d.get("source", ""), inertials=d.get("inertials"),
                coupling=d.get("coupling"),
            )
        except KeyError as exc:
            raise DataError(f"robot description lacks the key {exc}; it needs at least 'name' and 'dh'.") from None

    # -- parameters --------------------------------------------------------

    def param_names(self) -> list[str]:
        """Names of :meth:`param_vector` entries, e.g. ``theta1, d1, a1, alpha1, ..., tool_z``."""
        names = [f"{p}{i + 1}" for i in range(self.n_joints) for p in ("theta", "d", "a", "alpha")]
        return names + list(_BASE_NAMES) + list(_TOOL_NAMES)

    def param_vector(self) -> np.ndarray:
        """All parameters as one vector, shape (4n + 9,).

        Order: DH row-major (theta, d, a, alpha per joint), base pose
        ``(x, y, z, rx, ry, rz)`` (mm, rad; ``R = Rz Ry Rx``), tool ``(x, y, z)``.
        """
        from .frames import matrix_to_pose

        return np.concatenate([self.dh.ravel(), matrix_to_pose(self.base), self.tool])

    def from_param_vector(self, p) -> "SerialRobot":
        """New robot with parameters from a vector in :meth:`param_vector` order."""
        p = as_array(p, "p")
        if p.shape != (self.n_params,):
            raise ShapeError(
                f"p must have shape ({self.n_params},) for {self.name} "
                f"(4 x {self.n_joints} DH + 6 base + 3 tool), got {p.shape}."
            )
        dh, base, tool = self.split_params(p)
        return self.replace(dh=dh[0], base=base[0], tool=tool[0])

    def split_params(self, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Split parameter vectors into DH tables, base transforms and tools.

        Parameters
        ----------
        p : array_like, shape (4n + 9,) or (P, 4n + 9)

        Returns
        -------
        dh : ndarray, shape (P, n, 4)
        base : ndarray, shape (P, 4, 4)
        tool : ndarray, shape (P, 3)
        """
        p = as_array(p, "p")
        p2 = p[None] if p.ndim == 1 else p
        if p2.ndim != 2 or p2.shape[1] != self.n_params:
            raise ShapeError(
                f"p must have shape ({self.n_params},) or (P, {self.n_params}) for {self.name}, got {p.shape}."
            )
        n = self.n_joints
        return p2[:, : 4 * n].reshape(-1, n, 4), pose_to_matrix(p2[:, 4 * n : 4 * n + 6]), p2[:, 4 * n + 6 :]

    # -- validation --------------------------------------------------------

    def _check_q(self, q, on_limits: str = "ignore") -> tuple[np.ndarray, bool]:
        a = as_array(q, "q")
        single = a.ndim == 1
        if single:
            a = a[None]
        n = self.n_joints
        if a.ndim != 2 or a.shape[1] != n:
            got = a.shape[-1] if a.ndim >= 1 else 0
            raise ShapeError(
                f"q must have shape (M, {n}): {self.name} has {n} joints ({self.joint_types}), "
                f"got shape {np.shape(q)} ({got} column(s)); pass one column per joint."
            )
        check_radians(a, "q", self.revolute, limit=self._radian_limit)
        if on_limits != "ignore":
            self.check_limits(a, action=on_limits)
        return a, single

    def _kin(self, a: np.ndarray) -> np.ndarray:
        """Kinematic joints of validated controller joints (M, n): ``a @ coupling.T`` (``a`` without coupling)."""
        return a if self.coupling is None else a @ self.coupling.T

    def kinematic_q(self, q) -> np.ndarray:
        """Kinematic joints (the DH table's) of controller joints: ``q @ coupling.T`` (``q`` without coupling).

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)

        Returns
        -------
        ndarray, shape (M, n) or (n,)
        """
        a, single = self._check_q(q)
        out = self._kin(a)
        return out[0] if single else out

    def within_limits(self, q) -> np.ndarray:
        """Whether each configuration respects the joint limits.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)

        Returns
        -------
        ndarray of bool, shape (M,) (or a scalar bool for 1-D ``q``)
        """
        a, single = self._check_q(q)
        ok = np.all((a >= self.limits[:, 0]) & (a <= self.limits[:, 1]), axis=1)
        return bool(ok[0]) if single else ok

    def check_limits(self, q, action: str = "raise") -> np.ndarray:
        """Report joint values outside the limits.

        Parameters
        ----------
        q : array_like, shape (M, n)
        action : {"raise", "warn", "ignore"}
            Raise :class:`~robocal.errors.DataError`, warn with
            :class:`~robocal.errors.WorkspaceWarning`, or do nothing.

        Returns
        -------
        ndarray of bool, shape (M,)
            True where all joints are within limits.
        """
        if action not in _LIMIT_ACTIONS:
            raise DataError(f"on_limits/action must be one of {_LIMIT_ACTIONS}, got {action!r}.")
        a = np.atleast_2d(np.asarray(q, float))
        low, high = a < self.limits[:, 0], a > self.limits[:, 1]
        bad = low | high
        ok = ~bad.any(axis=1)
        if action != "ignore" and not ok.all():
            rows = np.flatnonzero(~ok)
            joints = np.flatnonzero(bad.any(axis=0))
            j = int(joints[0])
            unit = "rad" if self.revolute[j] else "mm"
            msg = (
                f"q has {rows.size} configuration(s) outside {self.name}'s joint limits (rows "
                f"{', '.join(map(str, rows[:8]))}{', ...' if rows.size > 8 else ''}; joints "
                f"{', '.join(str(int(k) + 1) for k in joints)}; e.g. joint {j + 1} allows "
                f"[{self.limits[j, 0]:.4g}, {self.limits[j, 1]:.4g}] {unit}); "
                "clip q to robot.limits or pass on_limits='ignore'."
            )
            if action == "raise":
                raise DataError(msg)
            warnings.warn(msg, WorkspaceWarning, stacklevel=3)
        return ok

    def _params(self, dh, base, tool):
        n = self.n_joints
        if dh is None:
            dhb, bdh = self.dh[None], False
        else:
            dhb, bdh = _as_dh_batch(dh, n)
        if base is None:
            bb, bbase = self.base[None], False
        else:
            bb, bbase = _as_base_batch(base)
        if tool is None:
            tb, btool = self.tool[None], False
        else:
            tb, btool = _as_tool_batch(tool)
        _batch_size(dhb, bb, tb)
        return dhb, bb, tb, (bdh or bbase or btool)

    def _kw(self, bb, tb):
        return dict(convention=self.convention, revolute=self.revolute, base=bb, tool=tb)

    # -- kinematics --------------------------------------------------------

    def position(self, q, dh=None, *, base=None, tool=None, on_limits: str = "ignore") -> np.ndarray:
        """Tool-point positions.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
            Joint values: rad (revolute), mm (prismatic).
        dh : array_like, shape (n, 4) or (P, n, 4), optional
            Parameter sets; default the robot's own table.
        base : array_like, shape (4, 4) or (P, 4, 4), optional
        tool : array_like, shape (3,) or (P, 3), optional
        on_limits : {"ignore", "warn", "raise"}
            What to do with joint values outside :attr:`limits`.

        Returns
        -------
        ndarray, shape (M, 3), (P, M, 3), or (3,) / (P, 3) for 1-D ``q``
            mm, in the world frame.
        """
        qa, single = self._check_q(q, on_limits)
        dhb, bb, tb, batched = self._params(dh, base, tool)
        out = fk_positions(self._kin(qa), dhb, **self._kw(bb, tb))
        if not batched:
            out = out[0]
        return out[..., 0, :] if single else out

    def fk(self, q, dh=None, *, base=None, tool=None, on_limits: str = "ignore") -> np.ndarray:
        """Tool frames (flange orientation, origin at the tool point).

        Parameters are as for :meth:`position`.

        Returns
        -------
        ndarray, shape (M, 4, 4), (P, M, 4, 4), or (4, 4) / (P, 4, 4) for 1-D ``q``
        """
        qa, single = self._check_q(q, on_limits)
        dhb, bb, tb, batched = self._params(dh, base, tool)
        out = fk_frames(self._kin(qa), dhb, **self._kw(bb, tb))
        if not batched:
            out = out[0]
        return out[..., 0, :, :] if single else out

    def position_from_params(self, q, params, *, on_limits: str = "ignore") -> np.ndarray:
        """Tool positions for a population of full parameter vectors.

        Parameters
        ----------
        q : array_like, shape (M, n)
        params : array_like, shape (P, 4n + 9) or (4n + 9,)
            In :meth:`param_vector` order.

        Returns
        -------
        ndarray, shape (P, M, 3) (or (M, 3) for 1-D ``params``)
        """
        qa, _ = self._check_q(q, on_limits)
        single = np.ndim(params) == 1
        dh, base, tool = self.split_params(params)
        out = fk_positions(self._kin(qa), dh, **self._kw(base, tool))
        return out[0] if single else out

    def param_jacobian(self, q, dh=None, *, base=None, tool=None) -> np.ndarray:
        """Analytic Jacobian of the tool position w.r.t. all parameters.

        Parameters
        ----------
        q : array_like, shape (M, n)
        dh, base, tool : optional parameter sets as in :meth:`position`.

        Returns
        -------
        ndarray, shape (M, 3, 4n + 9) or (P, M, 3, 4n + 9)
            Columns in :meth:`param_names` order; units mm per parameter unit.
        """
        qa, _ = self._check_q(q)
        dhb, bb, tb, batched = self._params(dh, base, tool)
        J = param_jacobian(self._kin(qa), dhb, **self._kw(bb, tb))
        return J if batched else J[0]

    def chain_frames(self, q, params=None, *, on_limits: str = "ignore", check: bool = True) -> ChainFrames:
        """One forward pass for one parameter set, kept for the tool point and Jacobian columns.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Joint values: rad (revolute), mm (prismatic).
        params : array_like, shape (4n + 9,), optional
            Full parameter vector in :meth:`param_vector` order; default this
            robot's own. No robot object is built (cheap inside an optimiser loop).
        on_limits : {"ignore", "warn", "raise"}
        check : bool
            Validate ``q`` and ``params``. ``False`` skips it (and ``on_limits``)
            for loops that validated once: then ``q`` must be a float (M, n)
            array in radians / mm and ``params`` a float (4n + 9,) array.

        Returns
        -------
        ChainFrames
            ``.position`` (M, 3) mm; ``.jacobian(columns)`` (M, 3, k) and
            ``.jacobian_t(columns)`` (k, 3, M) equal to the matching columns of
            :meth:`param_jacobian` (base columns differentiate the given angles).
            With a coupling the pass is at the kinematic joints ``q @ coupling.T``.
        """
        qa = self._kin(self._check_q(q, on_limits)[0] if check else q)
        if params is None:
            return chain_frames(qa, self.dh, convention=self.convention, revolute=self.revolute,
                                base=self.base, tool=self.tool)
        p = as_array(params, "params") if check else params
        if p.shape != (self.n_params,):
            raise ShapeError(
                f"params must have shape ({self.n_params},) for {self.name} "
                f"(4 x {self.n_joints} DH + 6 base + 3 tool), got {p.shape}."
            )
        n = self.n_joints
        return chain_frames(qa, p[: 4 * n].reshape(n, 4), convention=self.convention, revolute=self.revolute,
                            base=pose_to_matrix(p[4 * n : 4 * n + 6]), tool=p[4 * n + 6 :],
                            base_rpy=p[4 * n + 3 : 4 * n + 6])

    def to_mdh(self) -> "SerialRobot":
        """Equivalent modified-DH robot (same tool positions and frames).

        Only for ``convention="dh"``. The standard chain
        ``prod Rz Tz Tx Rx`` is regrouped as ``prod (Rx Tx)_{i-1} (Rz Tz)_i``;
        the last link's ``Tx(a_n) Rx(alpha_n)`` moves into the tool: its
        translation into :attr:`tool` only if ``alpha_n = 0`` (else a
        :class:`DataError` is raised, since the tool is a point). Centres of
        mass move into the modified frames (``c' = (a_i, 0, 0) + Rx(alpha_i) c``),
        so the gravity torques are unchanged.
        """
        if self.convention != "dh":
            raise DataError(f"{self.name} is already modified DH.")
        dh = self.dh
        n = self.n_joints
        if abs(dh[-1, 3]) > 1e-15:
            raise DataError(
                f"{self.name}: cannot convert to modified DH with alpha_{n} != 0 (the flange rotation "
                "would change); set the last alpha to zero first."
            )
        m = np.zeros_like(dh)
        m[:, 0:2] = dh[:, 0:2]
        m[1:, 2:4] = dh[:-1, 2:4]
        tool = self.tool + np.array([dh[-1, 2], 0.0, 0.0])
        ine = None
        if self.inertials is not None:  # standard frame i = modified frame i . Tx(a_i) Rx(alpha_i)
            S = np.array([_tx_rx(a, al) for a, al in dh[:, 2:4]])
            ine = transform_inertials(self.inertials, S)
        return self.replace(dh=m, convention="mdh", tool=tool, name=self.name + "_mdh", inertials=ine)


def _tx_rx(a: float, alpha: float) -> np.ndarray:
    """``Tx(a) Rx(alpha)`` as a 4x4 (mm, rad)."""
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0, a], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])
