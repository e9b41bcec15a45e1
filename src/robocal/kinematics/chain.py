"""General serial chains compiled from elementary transforms.

A :class:`Chain` is read once from a sequence of elementary transforms
(constant ``Tx, Ty, Tz, Rx, Ry, Rz``, general constant transforms, and joints
that rotate about or slide along an axis) and compiled into arrays, as
pytorch_kinematics compiles a chain: per joint one constant *origin*
transform (all constants since the previous joint folded into one 4x4, like a
URDF joint origin), the joint's unit axis, type, offset and limits, then one
constant *tool* transform after the last joint, and a *base* transform
(world <- chain base) before the first.

Kinematics
----------
With ``origin_i`` the origin of joint ``i`` and ``J_i(x)`` the rotation about
(revolute) or translation along (prismatic) ``axis_i`` by ``x``, the tool
frame is::

    T(q) = base . E(e_base) . prod_i [ origin_i . A_i E(e_i) A_i^T . J_i(q_i + offset_i) ] . tool . E(e_tool)

where ``E(e) = Trans(x, y, z) . Rz(rz) Ry(ry) Rx(rx)`` is the error transform
of a 6-vector ``e = (x, y, z, rx, ry, rz)`` (mm, rad; the pose convention of
:mod:`robocal.kinematics.frames`) and ``A_i`` is a fixed rotation whose third
column is ``axis_i`` (identity for a z axis). Each joint's error is therefore
expressed in its *error frame*: the joint's origin frame turned so that its z
axis is the joint axis; ``z`` is the translation along and ``rz`` the rotation
about the joint axis (the joint-offset error), ``x, y, rx, ry`` move and tilt
the axis. Internally every joint axis is compiled to z (``A_i`` is folded into
the constants), so the kernel only ever applies ``Rz(q)`` or ``Tz(q)``.

Calibration parameters
----------------------
The calibration vector holds the errors (zero = nominal), ordered by
:attr:`Chain.layout`: six per joint (``<joint>_x .. <joint>_rz``), then the
base (``base_x .. base_rz``, right-multiplied onto ``base``) and the tool
(``tool_x .. tool_rz``, right-multiplied onto ``tool``, in the tool frame).
The parameterisation is *continuous*: every small change of the geometry is a
small change of the parameters whatever the nominal geometry is (parallel
consecutive axes included, unlike DH whose common normal jumps), and at
``e = 0`` each error's derivative is a unit twist of its frame. The full set
is complete but redundant; :meth:`Chain.minimal_params` gives the structurally
minimal subset (``4R + 2P + 6`` for pose data, ``4R + 2P + 3`` for position
data): for a revolute joint ``x, y, rx, ry`` (the axis line, 4 DOF), for a
prismatic joint ``rx, ry`` (the axis direction), plus the tool. The dropped
errors commute with their joint and are carried by the later frames.

Mimic joints and joint coupling
-------------------------------
A joint may *mimic* another (URDF ``<mimic>``): it keeps its own frame, axis
and six calibration errors, but has no value of its own; its value is
``multiplier * q_leader + offset``. And a chain may carry a ``coupling``
matrix ``C`` (n, n): the joint values callers pass are *controller* joints,
the kinematic ones are ``q_ctrl @ C.T`` (FANUC's J2/J3 interaction,
``q3_kin = q3 + q2``). Both compile into one affine map from the caller's
joints to every joint frame's value, ``q_frames = q @ A.T + b``
(:attr:`Chain.joint_map`; see :mod:`robocal.kinematics.joint_map`).
:attr:`Chain.n_joints` (the columns of ``q``), :attr:`Chain.revolute`,
:attr:`Chain.limits` and :attr:`Chain.active_joint_names` count the
independent joints only; :attr:`Chain.n_frames`, :attr:`Chain.joint_names`,
:attr:`Chain.joint_types`, ``origins``, ``axes``, ``offsets`` and
``inertials`` describe every joint frame (mimic ones included), and the
calibration layout has six errors per joint frame. Joint Jacobians are with
respect to the caller's joints: ``J = J_frames @ A`` (a leader's column sums
its own and its mimics' columns, times their multipliers).

Batching and Jacobians
----------------------
Joint values ``q`` (M, n) and parameter sets (P, K) give frames (P, M, 4, 4)
and positions (P, M, 3) with no Python loop over M or P (only over joints).
:meth:`Chain.forward` keeps the frames of one pass as :class:`ChainPass`,
from which the analytic parameter Jacobian (P, M, 6, K) and joint Jacobian
(P, M, 6, n) follow without another pass. Jacobian rows are the tool-point
velocity (mm per unit) then the world-frame angular velocity of the tool
frame (rad per unit): column ``k`` of a rotation-type derivative is
``[w x (p - c); w]`` for a rotation about world axis ``w`` through ``c``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import KW_ONLY, dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import DataError, ModelFileError, ShapeError
from ..validation import as_array, check_joint_limits, check_radians
from .frames import check_transform, pose_to_matrix, rpy_to_matrix
from .inertials import check_link_inertials, transform_inertials
from .joint_map import check_coupling
from .layout import DEFAULT_HALF_WIDTHS, ParamLayout

__all__ = ["Chain", "ChainPass", "Joint", "ETS_TYPES", "ERROR_COMPONENTS"]

#: Components of every error 6-vector (mm, mm, mm, rad, rad, rad).
ERROR_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
_CONST_TYPES = ("tx", "ty", "tz", "rx", "ry", "rz")
#: Element types understood by :meth:`Chain.from_ets`.
ETS_TYPES = _CONST_TYPES + ("transform", "origin", "revolute", "prismatic")
_UNIT = np.eye(3)
_FORMAT = "robocal.chain"
_VERSION = 1
_RESERVED = ("base", "tool")


def _ro(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


def _rot4(R) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


def _elementary(kind: str, value: float) -> np.ndarray:
    """4x4 of one elementary transform (``tx`` .. ``rz``); mm or rad."""
    T = np.eye(4)
    ax = "xyz".index(kind[1])
    if kind[0] == "t":
        T[ax, 3] = value
    else:
        c, s = math.cos(value), math.sin(value)
        i, j = (ax + 1) % 3, (ax + 2) % 3
        T[i, i] = T[j, j] = c
        T[i, j], T[j, i] = -s, s
    return T


def _align(axis: np.ndarray) -> np.ndarray:
    """Rotation whose third column is ``axis`` (unit); identity for +z.

    The first column is the coordinate axis after the dominant one (cyclic),
    made orthogonal: x for a z axis, y for an x axis, z for a y axis.
    """
    a = np.asarray(axis, float)
    k = int(np.argmax(np.abs(a)))
    c = _UNIT[(k + 1) % 3]
    x = c - (c @ a) * a
    x /= np.linalg.norm(x)
    y = np.cross(a, x)
    return np.column_stack([x, y, a])


# ---------------------------------------------------------------------------
# elements
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Joint:
    """One joint of a chain: a rotation about or a translation along a unit axis.

    Parameters
    ----------
    name : str
        Joint name, used for parameter names (``"<name>_x"`` ...). Unique in a
        chain; ``"base"`` and ``"tool"`` are reserved.
    kind : {"R", "P"}
        Revolute or prismatic.
    axis : array_like, shape (3,)
        Axis in the joint's origin frame (normalised here).
    offset : float
        Added to the joint value (rad for R, mm for P): the motion is
        ``J(q + offset)``.
    limits : (float, float), optional
        Joint-value limits (rad for R, mm for P); default ``(-pi, pi)`` for R,
        unbounded for P. Ignored for a mimic joint (its value follows its leader).
    mimic : (str, float, float), mapping or str, optional
        This joint mimics another: ``(leader, multiplier, offset)``, a mapping
        ``{"joint": leader, "multiplier": 1.0, "offset": 0.0}`` or just the
        leader's name; its value is ``multiplier * q_leader + offset``
        (offset in this joint's unit: rad for R, mm for P; multiplier in this
        joint's unit per the leader's). Normalised to the tuple.
    """

    name: str
    kind: str = "R"
    axis: tuple = (0.0, 0.0, 1.0)
    offset: float = 0.0
    limits: tuple | None = None
    mimic: tuple | None = None

    def __post_init__(self):
        name = str(self.name)
        if not name or name in _RESERVED:
            raise DataError(f"joint name {self.name!r} is empty or reserved ('base', 'tool'); choose another name.")
        kind = str(self.kind).upper()
        if kind in ("REVOLUTE",):
            kind = "R"
        elif kind in ("PRISMATIC",):
            kind = "P"
        if kind not in ("R", "P"):
            raise DataError(f"joint {name!r}: kind must be 'R' (revolute) or 'P' (prismatic), got {self.kind!r}.")
        ax = as_array(self.axis, f"joint {name!r}: axis")
        if ax.shape != (3,):
            raise ShapeError(f"joint {name!r}: axis must have shape (3,), got {ax.shape}.")
        nrm = float(np.linalg.norm(ax))
        if nrm < 1e-12:
            raise DataError(f"joint {name!r}: axis has zero length; give a direction such as [0, 0, 1].")
        try:
            off = float(self.offset)
        except (TypeError, ValueError):
            raise DataError(f"joint {name!r}: offset must be a number, got {self.offset!r}.") from None
        if not math.isfinite(off):
            raise DataError(f"joint {name!r}: offset must be finite, got {off}.")
        if self.limits is None:
            lim = (-math.pi, math.pi) if kind == "R" else (-math.inf, math.inf)
        else:
            raw = list(self.limits) if isinstance(self.limits, (list, tuple)) else self.limits
            if isinstance(raw, list) and len(raw) == 2:  # JSON null = unbounded
                raw = [-math.inf if raw[0] is None else raw[0], math.inf if raw[1] is None else raw[1]]
            lim_a = as_array(raw, f"joint {name!r}: limits", finite=False)
            if lim_a.shape != (2,) or np.isnan(lim_a).any():
                raise ShapeError(f"joint {name!r}: limits must be a (low, high) pair of numbers, got {self.limits!r}.")
            if lim_a[0] > lim_a[1]:
                raise DataError(f"joint {name!r}: limits have low > high ({lim_a[0]:g} > {lim_a[1]:g}); swap them.")
            lim = (float(lim_a[0]), float(lim_a[1]))
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "axis", tuple(float(v) for v in ax / nrm))
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "limits", lim)
        object.__setattr__(self, "mimic", _mimic_spec(self.mimic, f"joint {name!r}"))


def _mimic_spec(spec, where: str) -> tuple | None:
    """``None``, a leader name, ``(leader, multiplier, offset)`` or ``{"joint", "multiplier", "offset"}`` -> tuple."""
    if spec is None:
        return None
    if isinstance(spec, str):
        spec = (spec,)
    if isinstance(spec, Mapping):
        extra = set(spec) - {"joint", "multiplier", "offset"}
        if extra or "joint" not in spec:
            raise DataError(f"{where}: mimic must be {{'joint': leader, 'multiplier': m, 'offset': o}} (multiplier "
                            f"default 1, offset 0), got {dict(spec)!r}.")
        spec = (spec["joint"], spec.get("multiplier", 1.0), spec.get("offset", 0.0))
    if not isinstance(spec, (tuple, list)) or not 1 <= len(spec) <= 3 or not isinstance(spec[0], str):
        raise DataError(f"{where}: mimic must be (leader_name, multiplier, offset) or a mapping with 'joint', "
                        f"'multiplier', 'offset', got {spec!r}.")
    vals = []
    for key, v, dflt in (("multiplier", spec[1] if len(spec) > 1 else None, 1.0),
                         ("offset", spec[2] if len(spec) > 2 else None, 0.0)):
        v = dflt if v is None else v
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise DataError(f"{where}: mimic {key} must be a number, got {v!r}.") from None
        if not math.isfinite(x):
            raise DataError(f"{where}: mimic {key} must be finite, got {x}.")
        vals.append(x)
    return (str(spec[0]), vals[0], vals[1])


def _compile_mimic(spec, names: tuple, nm: str) -> tuple[tuple, np.ndarray, np.ndarray]:
    """Mimic specs of a chain's joint frames -> (one spec or None per frame, S (F, n), b (F,), root (F,)).

    ``root[f]``: the column of the independent joint frame ``f`` follows (its own for an independent one).

    ``q_frames = q_independent @ S.T + b``; a leader that mimics another is followed to an independent joint.
    """
    F = len(names)
    if spec is None:
        per = [None] * F
    elif isinstance(spec, Mapping):
        unknown = [k for k in spec if k not in names]
        if unknown:
            raise DataError(f"{nm}: mimic names joint(s) {unknown} that the chain does not have; joints: {list(names)}.")
        per = [spec.get(jn) for jn in names]
    else:
        per = list(spec)
        if len(per) != F:
            raise ShapeError(f"{nm}: mimic must have one entry per joint frame ({F}: None or (leader, multiplier, "
                             f"offset)), got {len(per)}.")
    per = [_mimic_spec(m, f"{nm}: joint {jn!r}") for m, jn in zip(per, names)]
    index = {jn: i for i, jn in enumerate(names)}
    for jn, m in zip(names, per):
        if m is None:
            continue
        if m[0] not in index:
            raise DataError(f"{nm}: joint {jn!r} mimics {m[0]!r}, which is not a joint of the chain; joints: "
                            f"{list(names)}.")
        if m[0] == jn:
            raise DataError(f"{nm}: joint {jn!r} mimics itself; name another joint as its leader.")
    active = [i for i, m in enumerate(per) if m is None]
    if not active:
        raise DataError(f"{nm}: every joint mimics another ({list(names)}); at least one must be independent.")
    col = {f: k for k, f in enumerate(active)}
    S = np.zeros((F, len(active)))
    b = np.zeros(F)
    root = np.zeros(F, np.intp)
    for f in range(F):
        mult, off, cur, seen = 1.0, 0.0, f, [names[f]]
        while per[cur] is not None:  # value_f = mult * value_cur + off
            lead, m, o = per[cur]
            off += mult * o
            mult *= m
            cur = index[lead]
            if names[cur] in seen:
                raise DataError(f"{nm}: mimic joints form a loop ({' -> '.join(seen + [names[cur]])}); one of them "
                                "must be an independent joint.")
            seen.append(names[cur])
        S[f, col[cur]] = mult
        b[f] = off
        root[f] = col[cur]
    return tuple(per), S, b, root


def _const_from_item(kind: str, value, where: str) -> np.ndarray:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DataError(f"{where}: value of a '{kind}' element must be a number (mm or rad), got {value!r}.") from None
    if not math.isfinite(v):
        raise DataError(f"{where}: value of a '{kind}' element must be finite, got {v}.")
    return _elementary(kind, v)


_DICT_KEYS = {
    **{k: {"type", "value", "joint", "name", "offset", "limits", "mimic"} for k in _CONST_TYPES},
    "transform": {"type", "matrix"},
    "origin": {"type", "xyz", "rpy"},
    "revolute": {"type", "axis", "joint", "name", "offset", "limits", "mimic"},
    "prismatic": {"type", "axis", "joint", "name", "offset", "limits", "mimic"},
}


def _parse_item(item, k: int, n_joints: int):
    """One ETS item -> a 4x4 constant or a :class:`Joint`."""
    where = f"element {k}"
    if isinstance(item, Joint):
        return item
    if isinstance(item, np.ndarray) and item.shape == (4, 4):
        return check_transform(item, f"{where} (transform)")
    if isinstance(item, (tuple, list)) and item and isinstance(item[0], str):
        if len(item) not in (2, 3) or (len(item) == 3 and not isinstance(item[2], Mapping)):
            raise DataError(
                f"{where}: a tuple element is (type, value) or (type, joint_name, options), got {item!r}."
            )
        d = {"type": item[0]}
        if isinstance(item[1], str):
            d["joint"] = item[1]
        else:
            d["value"] = item[1]
        if len(item) == 3:
            d.update(item[2])
        item = d
    if not isinstance(item, Mapping):
        raise DataError(
            f"{where}: expected a dict such as {{'type': 'tz', 'value': 290}}, a tuple such as ('rz', 'j1'), "
            f"a Joint or a 4x4 array, got {type(item).__name__}."
        )
    kind = str(item.get("type", "")).lower()
    if kind not in _DICT_KEYS:
        raise DataError(f"{where}: unknown element type {item.get('type')!r}; known types: {', '.join(ETS_TYPES)}.")
    extra = set(item) - _DICT_KEYS[kind]
    if extra:
        raise DataError(
            f"{where} ({kind}): unknown key(s) {', '.join(sorted(map(str, extra)))}; "
            f"allowed: {', '.join(sorted(_DICT_KEYS[kind]))}."
        )
    if kind == "transform":
        if "matrix" not in item:
            raise DataError(f"{where} (transform) needs a 'matrix' (4x4, mm).")
        return check_transform(item["matrix"], f"{where} (transform) matrix")
    if kind == "origin":
        xyz = as_array(item.get("xyz", [0.0, 0.0, 0.0]), f"{where} (origin) xyz")
        rpy = as_array(item.get("rpy", [0.0, 0.0, 0.0]), f"{where} (origin) rpy")
        if xyz.shape != (3,) or rpy.shape != (3,):
            raise ShapeError(f"{where} (origin): xyz and rpy must have 3 entries each, got {xyz.shape} and {rpy.shape}.")
        return pose_to_matrix(np.concatenate([xyz, rpy]))
    jname = item.get("joint", item.get("name"))
    is_joint = kind in ("revolute", "prismatic") or jname is not None
    if not is_joint:
        if "value" not in item:
            raise DataError(
                f"{where} ({kind}) needs a 'value' (a constant, mm or rad) or a 'joint' name (a joint {kind[1]} axis)."
            )
        for key in ("offset", "limits", "mimic"):
            if key in item:
                raise DataError(f"{where} ({kind}): '{key}' applies to joints only; add 'joint': <name>.")
        return _const_from_item(kind, item["value"], where)
    if "value" in item:
        raise DataError(f"{where} ({kind}): give either 'value' (constant) or 'joint' (joint), not both.")
    if kind in _CONST_TYPES:
        jkind = "P" if kind[0] == "t" else "R"
        axis = _UNIT["xyz".index(kind[1])]
    else:
        jkind = "R" if kind == "revolute" else "P"
        axis = item.get("axis", (0.0, 0.0, 1.0))
    return Joint(
        str(jname) if jname is not None else f"j{n_joints + 1}", jkind, axis,
        item.get("offset", 0.0), item.get("limits"), item.get("mimic"),
    )


# ---------------------------------------------------------------------------
# kernels (column-major: a frame is (P, 4, 3, M) = columns x, y, z axes and
# origin, each a (P, 3, M) block of components; points are (P, 3, M))
# ---------------------------------------------------------------------------


def _cross1(a, b, out=None, tmp=None):
    """Cross product over axis 1 of (P, 3, ...) arrays (``tmp``: optional scratch of one component's shape)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    if tmp is None:
        tmp = np.empty(out.shape[:1] + out.shape[2:])
    np.multiply(a1, b2, out=out[:, 0])
    out[:, 0] -= np.multiply(a2, b1, out=tmp)
    np.multiply(a2, b0, out=out[:, 1])
    out[:, 1] -= np.multiply(a0, b2, out=tmp)
    np.multiply(a0, b1, out=out[:, 2])
    out[:, 2] -= np.multiply(a1, b0, out=tmp)
    return out


def _move(K, j_rev: bool, c, s, qv, out, tmp):
    """Right-multiply frames ``K`` (P, 4, 3, M) by ``Rz(q)`` or ``Tz(q)`` into ``out``.

    ``c, s, qv`` (cosine, sine, joint value) have shape (M,); ``out`` may be
    ``K`` itself (in place); ``tmp`` is scratch of shape (P, 3, M).
    """
    if j_rev:
        x, y = K[:, 0], K[:, 1]
        if out is K:
            np.multiply(x, s, out=tmp)
            x *= c
            x += y * s
            y *= c
            y -= tmp
        else:
            np.multiply(x, c, out=out[:, 0])
            out[:, 0] += np.multiply(y, s, out=tmp)
            np.multiply(y, c, out=out[:, 1])
            out[:, 1] -= np.multiply(x, s, out=tmp)
            out[:, 2:] = K[:, 2:]
    else:
        if out is not K:
            out[:, :3] = K[:, :3]
            out[:, 3] = K[:, 3]
        out[:, 3] += np.multiply(K[:, 2], qv, out=tmp)
    return out


def _to_matrices(F) -> np.ndarray:
    """(P, 4, 3, M) column-major frames -> (P, M, 4, 4) homogeneous transforms."""
    P, _, _, M = F.shape
    T = np.zeros((P, M, 4, 4))
    T[:, :, :3, :] = F.transpose(0, 3, 2, 1)
    T[:, :, 3, 3] = 1.0
    return T


class ChainPass:
    """One batched forward pass of a :class:`Chain`, kept for frames and Jacobians.

    Built by :meth:`Chain.forward`. Holds the frame after every joint origin
    (errors and offsets applied, before the joint motion), the base and the
    tool frame, so the parameter and joint Jacobians follow without another
    kinematics pass.

    Attributes
    ----------
    chain : Chain
    P, M : int
        Parameter sets and configurations of the pass.
    batched, single : bool
        Whether outputs keep the P axis (parameters were given as (P, K)) and
        whether the M axis is dropped (``q`` was 1-D).
    """

    def __init__(self, chain, frames, xi, q, batched, single):
        self.chain = chain
        self._K = frames  # F + 2 arrays (P, 4, 3, M or 1): joint frames 1..F, base, tool (layout order)
        self._xi = xi  # (P, F + 2, 6, 6) local error twists, frame order as _K
        self._q = q  # (M, F) joint-frame values (mimic and coupling applied)
        self.P = frames[-1].shape[0]
        self.M = q.shape[0]
        self.batched = batched
        self.single = single

    def _out(self, a):
        """(P, M, ...) -> the caller's shape."""
        if not self.batched:
            a = a[0]
            return a[0] if self.single else a
        return a[:, 0] if self.single else a

    @property
    def _p(self):
        return self._K[-1][:, 3]

    @property
    def position(self) -> np.ndarray:
        """Tool points, shape (M, 3) / (P, M, 3) (caller's shape), mm, world frame."""
        return self._out(np.ascontiguousarray(self._p.transpose(0, 2, 1)))

    @property
    def frames(self) -> np.ndarray:
        """Tool frames, shape (M, 4, 4) / (P, M, 4, 4); world <- tool, mm."""
        return self._out(_to_matrices(self._K[-1]))

    def param_jacobian_t(self, columns=None, rows: str = "pose") -> np.ndarray:
        """Parameter-Jacobian columns, component-major (the hot-loop form).

        Parameters
        ----------
        columns : iterable of str or int, optional
            Parameter names, group names or indices of :attr:`Chain.layout`;
            default all, in layout order.
        rows : {"pose", "position"}
            Six rows (tool-point velocity, then world angular velocity) or the
            three position rows only.

        Returns
        -------
        ndarray, shape (P, k, r, M)
            ``out[p, j, r, m]`` = d y_r / d param[columns[j]] (mm or rad per mm
            or rad), always with the P axis (as ``ChainFrames.jacobian_t`` of
            the DH kernel, per parameter set).
        """
        if rows not in ("pose", "position"):
            raise DataError(f"rows must be 'pose' (6 rows) or 'position' (3 rows), got {rows!r}.")
        lay = self.chain.layout
        cols = np.arange(lay.size) if columns is None else lay.indices(columns)
        nr = 6 if rows == "pose" else 3
        frame_of = cols // 6
        P, M = self.P, self.M
        p = self._p
        out = np.empty((P, cols.size, nr, M))
        flat = out.reshape(P, cols.size, nr * M)  # rows merged with M: blocks are plain slices
        RS = np.empty((P, 6, 3, M))
        RS2 = RS.reshape(P, 6, 3 * M)  # views of RS (a contiguous reshape and a slice)
        R2 = RS2[:, :3]
        r, tmp = np.empty((P, 3, M)), np.empty((P, M))
        for f in np.unique(frame_of):
            K = self._K[f]
            sel = np.flatnonzero(frame_of == f)
            comp = cols[sel] % 6
            xiT = np.swapaxes(self._xi[:, f][:, :, comp], 1, 2)  # (P, k, 6): rows (v, w) per column
            RS[:, :3] = K[:, :3]  # [R | S] with S_j = R_j x (p - o): linear part of the adjoint
            if f == len(self._K) - 1:  # the tool frame's origin is the tool point
                RS[:, 3:] = 0.0
            else:
                np.subtract(p, K[:, 3], out=r)
                for j in range(3):
                    _cross1(K[:, j], r, out=RS[:, 3 + j], tmp=tmp)
            if sel.size == sel[-1] - sel[0] + 1:
                dst = flat[:, sel[0] : sel[-1] + 1]
                np.matmul(xiT, RS2, out=dst[:, :, : 3 * M])
                if nr == 6:
                    np.matmul(xiT[:, :, 3:], R2, out=dst[:, :, 3 * M :])
            else:
                flat[:, sel, : 3 * M] = np.matmul(xiT, RS2)
                if nr == 6:
                    flat[:, sel, 3 * M :] = np.matmul(xiT[:, :, 3:], R2)
        return out

    def param_jacobian(self, columns=None, rows: str = "pose") -> np.ndarray:
        """Analytic Jacobian of the tool pose w.r.t. the calibration parameters.

        Parameters are as for :meth:`param_jacobian_t`.

        Returns
        -------
        ndarray, shape (M, r, k) or (P, M, r, k)
            Rows: tool-point velocity x, y, z (mm per mm / per rad), then (for
            ``rows="pose"``) world angular velocity (rad per mm / per rad).
        """
        Jt = self.param_jacobian_t(columns, rows)
        return self._out(np.ascontiguousarray(Jt.transpose(0, 3, 2, 1)))

    def joint_jacobian_t(self, rows: str = "pose") -> np.ndarray:
        """Geometric joint Jacobian, component-major, shape (P, n, r, M).

        With respect to the caller's joints (controller joints): the joint
        frames' columns chain-ruled through :attr:`Chain.joint_map`
        (``J = J_frames @ A``).
        """
        return self.chain._map_jacobian(self.frame_jacobian_t(rows))

    def frame_jacobian_t(self, rows: str = "pose") -> np.ndarray:
        """Jacobian w.r.t. each joint frame's own value, shape (P, F, r, M) (F = :attr:`Chain.n_frames`).

        Without mimic joints and coupling it is :meth:`joint_jacobian_t`.
        """
        if rows not in ("pose", "position"):
            raise DataError(f"rows must be 'pose' (6 rows) or 'position' (3 rows), got {rows!r}.")
        ch = self.chain
        F = ch.n_frames
        nr = 6 if rows == "pose" else 3
        p = self._p
        out = np.zeros((self.P, F, nr, self.M))
        for i in range(F):
            K = self._K[i]
            z = K[:, 2]
            if ch._revolute[i]:
                _cross1(z, p - K[:, 3], out=out[:, i, :3])
                if nr == 6:
                    out[:, i, 3:] = z
            else:
                out[:, i, :3] = z
        return out

    def joint_jacobian(self, rows: str = "pose") -> np.ndarray:
        """Geometric Jacobian of the tool pose w.r.t. the joint values.

        Returns
        -------
        ndarray, shape (M, r, n) or (P, M, r, n)
            Rows as for :meth:`param_jacobian`; column ``i`` is per rad
            (revolute) or per mm (prismatic).
        """
        return self._out(np.ascontiguousarray(self.joint_jacobian_t(rows).transpose(0, 3, 2, 1)))


# ---------------------------------------------------------------------------
# the chain
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Chain:
    """An immutable serial chain compiled from elementary transforms.

    Usually built with :meth:`from_ets`, :meth:`from_dh`,
    :meth:`from_serial` or :meth:`from_dict` rather than directly.

    Parameters
    ----------
    name : str
    origins : array_like, shape (F, 4, 4)
        Constant transform from the previous joint's frame (the chain base for
        joint 1) to joint ``i``'s origin frame, mm. One per joint frame
        (``F`` = :attr:`n_frames`, mimic joints included; ``F = n`` without).
    axes : array_like, shape (F, 3)
        Joint axes in their origin frames (normalised).
    joint_types : str, optional
        ``"R"``/``"P"`` per joint frame; default all revolute.
    offsets : array_like, shape (F,), optional
        Added to the joint frames' values (rad for R, mm for P); default zeros.
    limits : array_like, shape (n, 2) or (F, 2), optional
        Limits of the independent joints (the columns of ``q``); default
        ``(-pi, pi)`` (R) and unbounded (P). Given per joint frame, the mimic
        joints' rows are dropped (a mimic joint follows its leader).
    joint_names : sequence of str, optional
        One per joint frame; default ``"j1" .. "jF"``.
    base : array_like, shape (4, 4), optional
        World <- chain base, default identity.
    tool : array_like, shape (4, 4) or (3,), optional
        Last joint frame <- tool frame (a (3,) point is a pure translation);
        default identity.
    description, source : str
        Free text; ``source`` is where the chain was read from (a file path
        for file readers).
    meta : mapping, optional
        Reader metadata (e.g. for a URDF: ``"format": "urdf"``, the link path,
        the URDF names of all joints on it and the parsed document under
        ``"urdf"``, so that an exporter can rewrite joint origins). Copied into
        a plain dict; :meth:`to_dict` keeps only its JSON-ready entries.
    inertials : array_like, shape (n, 4), optional
        Link masses and centres of mass, one row per joint for the link it
        moves: ``mass_kg, cx, cy, cz`` with the centre in mm in the frame
        moved by joint ``i`` (``origin_i . J_i(q_i + offset_i)``; a URDF's
        child link frame). ``None`` (default): unknown. Kinematics ignore it;
        the physics model reads it. See :mod:`robocal.kinematics.inertials`.
        One row per joint frame.
    mimic : sequence or mapping, optional
        Mimic joints: per joint frame ``None`` (an independent joint) or
        ``(leader, multiplier, offset)`` (its value is ``multiplier *
        q_leader + offset``; offset rad / mm), or a mapping ``{name: (leader,
        multiplier, offset)}``; see :class:`Joint`. A leader may itself mimic
        another (the maps compose); at least one joint is independent.
        Normalised to a tuple with one entry per joint frame.
    coupling : array_like, shape (n, n), optional
        Joint coupling over the independent joints: kinematic joints =
        ``coupling @`` controller joints (the ``q`` callers pass). ``None``
        (default): no coupling. See :mod:`robocal.kinematics.joint_map`.

    Notes
    -----
    See the module docstring for the kinematics and the error model. Arrays
    are copied and made read-only.
    """

    name: str
    origins: np.ndarray
    axes: np.ndarray
    _: KW_ONLY
    joint_types: str | None = None
    offsets: np.ndarray | None = None
    limits: np.ndarray | None = None
    joint_names: tuple | None = None
    base: np.ndarray | None = None
    tool: np.ndarray | None = None
    description: str = ""
    source: str = ""
    meta: Mapping | None = None
    inertials: np.ndarray | None = None
    mimic: tuple | None = None
    coupling: np.ndarray | None = None

    def __post_init__(self):
        nm = self.name
        O = as_array(self.origins, f"{nm}: origins")
        if O.ndim != 3 or O.shape[1:] != (4, 4) or O.shape[0] < 1:
            raise ShapeError(f"{nm}: origins must have shape (n_joints, 4, 4) with n_joints >= 1, got {O.shape}.")
        check_transform(O, f"{nm}: origins", batch=True)
        n = O.shape[0]
        ax = as_array(self.axes, f"{nm}: axes")
        if ax.shape != (n, 3):
            raise ShapeError(f"{nm}: axes must have shape ({n}, 3) (one unit axis per joint), got {ax.shape}.")
        nrm = np.linalg.norm(ax, axis=1)
        if (nrm < 1e-12).any():
            raise DataError(f"{nm}: joint axis {int(np.argmin(nrm)) + 1} has zero length; give a direction.")
        ax = ax / nrm[:, None]
        jt = "R" * n if self.joint_types is None else str(self.joint_types).upper()
        if len(jt) != n or set(jt) - {"R", "P"}:
            raise DataError(f"{nm}: joint_types must be {n} letters 'R' or 'P', got {self.joint_types!r}.")
        rev = np.array([c == "R" for c in jt])
        off = np.zeros(n) if self.offsets is None else as_array(self.offsets, f"{nm}: offsets")
        if off.shape != (n,):
            raise ShapeError(f"{nm}: offsets must have shape ({n},), got {off.shape}.")
        names = tuple(f"j{i + 1}" for i in range(n)) if self.joint_names is None else tuple(map(str, self.joint_names))
        if len(names) != n:
            raise ShapeError(f"{nm}: joint_names must have {n} entries, got {len(names)}.")
        if len(set(names)) != n or any(not s or s in _RESERVED for s in names):
            raise DataError(
                f"{nm}: joint_names must be unique, non-empty and not 'base' or 'tool', got {list(names)}."
            )
        mimic, S, b, root = _compile_mimic(self.mimic, names, nm)
        active = np.flatnonzero([m is None for m in mimic])
        lim_in = self.limits
        if lim_in is not None and active.size < n and np.shape(lim_in)[:1] == (n,):
            lim_in = [lim_in[int(i)] for i in active]  # per joint frame: keep the independent joints' rows
        lim = check_joint_limits(lim_in, rev[active], nm)
        Cq = check_coupling(self.coupling, active.size, nm)
        Amap = S if Cq is None else S @ Cq
        base = np.eye(4) if self.base is None else check_transform(self.base, f"{nm}: base")
        if self.tool is None:
            tool = np.eye(4)
        else:
            t = as_array(self.tool, f"{nm}: tool")
            if t.shape == (3,):
                tool = np.eye(4)
                tool[:3, 3] = t
            else:
                tool = check_transform(t, f"{nm}: tool")
        # compile: every joint axis to z
        A = np.array([_align(a) for a in ax])  # (n, 3, 3)
        A4 = np.array([_rot4(a) for a in A])
        C = np.empty((n, 4, 4))
        prev = np.eye(4)
        for i in range(n):
            C[i] = prev.T @ O[i] @ A4[i]
            prev = A4[i]
        Tc = prev.T @ tool
        Joff = np.array([_elementary("rz" if rev[i] else "tz", off[i]) for i in range(n)])
        layout = _chain_layout(names)
        for k, v in (("origins", O), ("axes", ax), ("offsets", off), ("limits", lim), ("base", base), ("tool", tool)):
            object.__setattr__(self, k, _ro(v))
        object.__setattr__(self, "mimic", mimic)
        object.__setattr__(self, "coupling", Cq)
        object.__setattr__(self, "_active", _ro(active, np.intp))
        object.__setattr__(self, "_A", _ro(Amap))
        object.__setattr__(self, "_S", _ro(S))
        object.__setattr__(self, "_root", _ro(root, np.intp))
        object.__setattr__(self, "_b", _ro(b))
        object.__setattr__(self, "_identity_map", bool(active.size == n and Cq is None))
        if self.meta is not None and not isinstance(self.meta, Mapping):
            raise DataError(f"{nm}: meta must be a mapping (dict), got {type(self.meta).__name__}.")
        object.__setattr__(self, "meta", dict(self.meta or {}))
        object.__setattr__(self, "inertials", check_link_inertials(self.inertials, n, nm))
        object.__setattr__(self, "joint_types", jt)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "_revolute", _ro(rev, bool))
        object.__setattr__(self, "_align", _ro(A))
        object.__setattr__(self, "_C", _ro(C))
        object.__setattr__(self, "_Tc", _ro(Tc))
        object.__setattr__(self, "_Joff", _ro(Joff))
        object.__setattr__(self, "_layout", layout)
        rq = rev[active]
        rlim = np.abs(lim[rq]) if rq.any() else np.zeros(1)
        rlim = rlim[np.isfinite(rlim)]
        object.__setattr__(self, "_radian_limit", max(2 * np.pi, float(rlim.max()) if rlim.size else 0.0) + 1e-9)

    # -- construction ----------------------------------------------------------

    @classmethod
    def from_elements(cls, elements: Sequence, *, name: str = "chain", base=None, tool=None,
                      description: str = "", source: str = "", meta: Mapping | None = None,
                      inertials=None, coupling=None) -> "Chain":
        """Compile a list of :class:`Joint` objects and 4x4 constant transforms.

        Constants before a joint fold into its origin; constants after the
        last joint fold into the tool (before ``tool``, if given).

        Parameters
        ----------
        elements : sequence of Joint or array_like (4, 4)
        name : str
        base : array_like, shape (4, 4), optional
        tool : array_like, shape (4, 4) or (3,), optional
        inertials : array_like, shape (n, 4), optional
            Per joint's link: mass (kg), centre of mass (mm, the frame moved by the joint).
        coupling : array_like, shape (n, n), optional
            Kinematic joints = coupling @ controller joints (independent joints).

        Returns
        -------
        Chain
        """
        return cls.from_ets(list(elements), name=name, base=base, tool=tool, description=description, source=source,
                            meta=meta, inertials=inertials, coupling=coupling)

    @classmethod
    def from_ets(cls, spec: Sequence, *, name: str = "chain", base=None, tool=None,
                 description: str = "", source: str = "", meta: Mapping | None = None,
                 inertials=None, coupling=None) -> "Chain":
        """Compile an elementary-transform sequence; details: :func:`_chain_from_ets`."""
        return _chain_from_ets(cls, spec, name=name, base=base, tool=tool, description=description, source=source,
                               meta=meta, inertials=inertials, coupling=coupling)

    @classmethod
    def from_dh(cls, dh, *, convention: str = "dh", joint_types: str | None = None, limits=None,
                base=None, tool=None, name: str = "dh_chain", description: str = "", source: str = "",
                inertials=None, coupling=None) -> "Chain":
        """Compile a standard or modified DH table; details: :func:`_chain_from_dh`."""
        return _chain_from_dh(cls, dh, convention=convention, joint_types=joint_types, limits=limits, base=base,
                              tool=tool, name=name, description=description, source=source, inertials=inertials,
                              coupling=coupling)

    @classmethod
    def from_serial(cls, robot) -> "Chain":
        """The general chain of a SerialRobot (same frames, positions); details: :func:`_chain_from_serial`."""
        return _chain_from_serial(cls, robot)

    def replace(self, **changes) -> "Chain":
        """Copy with some fields replaced (``base``, ``tool``, ``limits``, ``inertials``, ...).

        The inertials are kept (centres in the same link frames). New
        ``origins`` with fewer joints and no new ``inertials`` keep the first
        rows; with more joints, give ``inertials=`` (or ``inertials=None``).
        """
        if "inertials" not in changes and self.inertials is not None and "origins" in changes:
            n = int(np.shape(changes["origins"])[0]) if np.ndim(changes["origins"]) == 3 else self.n_frames
            if n < self.n_frames:
                changes["inertials"] = self.inertials[:n]
            elif n > self.n_frames:
                raise ShapeError(
                    f"{self.name}: replace(origins=...) gives {n} joints but the chain's inertials have "
                    f"{self.n_frames} rows; pass inertials=<({n}, 4) mass_kg, cx, cy, cz> or inertials=None."
                )
        if "origins" in changes and np.ndim(changes["origins"]) == 3:
            n = int(np.shape(changes["origins"])[0])
            if n != self.n_frames:  # a sub-chain (or a longer one): mimic and coupling must be given again
                kept = list(self.mimic[:n]) + [None] * max(0, n - self.n_frames)
                names = changes.get("joint_names", self.joint_names[:n] if n <= self.n_frames else None)
                if "mimic" not in changes:
                    if any(m is not None for m in self.mimic):
                        if names is None or any(m is not None and m[0] not in names for m in kept):
                            raise ShapeError(f"{self.name}: replace(origins=...) gives {n} joints; the chain's mimic "
                                             "joints follow joints that are not kept; pass mimic=<one entry per joint>.")
                        changes["mimic"] = kept
                    else:
                        changes["mimic"] = None
                if "coupling" not in changes and self.coupling is not None:
                    raise ShapeError(f"{self.name}: replace(origins=...) gives {n} joints but the chain's coupling is "
                                     f"{self.n_joints} x {self.n_joints}; pass coupling=<matrix> or coupling=None.")
        return dataclasses.replace(self, **changes)

    def with_errors(self, params, *, name: str | None = None) -> "Chain":
        """Chain whose nominal geometry includes the errors ``params`` (shape (K,)).

        ``chain.with_errors(p).fk(q)`` equals ``chain.fk(q, p)``. The inertials
        are kept: each centre of mass stays fixed in its link frame, which the
        errors move with the link.
        """
        p2, batched = self._layout.check_vector(params)
        if batched:
            raise ShapeError(f"with_errors takes one parameter vector of shape ({self.n_params},), got {p2.shape}.")
        n = self.n_frames
        E = pose_to_matrix(p2[0].reshape(n + 2, 6))
        A4 = np.array([_rot4(a) for a in self._align])
        origins = np.array([self.origins[i] @ A4[i] @ E[i] @ A4[i].T for i in range(n)])
        return dataclasses.replace(self, name=self.name if name is None else name, origins=origins,
                                   base=self.base @ E[n], tool=self.tool @ E[n + 1])

    def to_ets(self) -> list:
        """The chain as an elementary-transform list (JSON-ready; :meth:`from_ets` input)."""
        out: list = []
        row = {int(f): k for k, f in enumerate(self._active)}
        for i in range(self.n_frames):
            if not np.array_equal(self.origins[i], np.eye(4)):
                out.append({"type": "transform", "matrix": self.origins[i].tolist()})
            el = {"type": "revolute" if self._revolute[i] else "prismatic", "joint": self.joint_names[i],
                  "axis": self.axes[i].tolist(), "offset": float(self.offsets[i])}
            if self.mimic[i] is None:
                el["limits"] = [None if not np.isfinite(v) else float(v) for v in self.limits[row[i]]]
            else:
                lead, m, o = self.mimic[i]
                el["mimic"] = {"joint": lead, "multiplier": m, "offset": o}
            out.append(el)
        return out

    def to_dict(self) -> dict:
        """Plain-JSON description (mm, rad); inverse of :meth:`from_dict`.

        ``"inertials"`` ((n, 4) rows mass kg, centre mm in the frame moved by
        joint i) is present only when the chain has them.
        """
        d = {
            "format": _FORMAT, "version": _VERSION, "name": self.name,
            "elements": self.to_ets(), "base": self.base.tolist(), "tool": self.tool.tolist(),
            "description": self.description, "source": self.source, "meta": _json_meta(self.meta),
            "units": "lengths mm, angles and revolute joints rad, prismatic joints mm",
        }
        if self.inertials is not None:
            d["inertials"] = self.inertials.tolist()
            d["units"] += "; inertials rows mass (kg), centre of mass x, y, z (mm, frame moved by joint i)"
        if self.coupling is not None:
            d["coupling"] = self.coupling.tolist()
            d["units"] += "; coupling: kinematic joints = coupling @ controller joints"
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "Chain":
        """Chain from :meth:`to_dict` output (``None`` limits read as unbounded)."""
        if not isinstance(d, Mapping):
            raise DataError(f"a chain description must be a dict, got {type(d).__name__}.")
        if d.get("format", _FORMAT) != _FORMAT or int(d.get("version", _VERSION)) > _VERSION:
            raise ModelFileError(
                f"chain description has format {d.get('format')!r} version {d.get('version')!r}; "
                f"this robocal reads {_FORMAT!r} up to version {_VERSION}."
            )
        if "elements" not in d:
            raise DataError("chain description lacks the key 'elements' (the transform sequence).")
        return cls.from_ets(d["elements"], name=d.get("name", "chain"), base=d.get("base"), tool=d.get("tool"),
                            description=d.get("description", ""), source=d.get("source", ""), meta=d.get("meta"),
                            inertials=d.get("inertials"), coupling=d.get("coupling"))

    # -- properties ------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Number of joints ``n``: the columns of ``q`` (independent joints; mimic joints not counted)."""
        return self._active.size

    @property
    def n_frames(self) -> int:
        """Number of joint frames ``F`` (moving joints on the chain, mimic joints included); ``n`` without mimics."""
        return self.origins.shape[0]

    @property
    def revolute(self) -> np.ndarray:
        """Boolean mask (n,), True for revolute joints (the columns of ``q``)."""
        return self._revolute[self._active]

    @property
    def frame_revolute(self) -> np.ndarray:
        """Boolean mask (F,), True for revolute joint frames (mimic joints included)."""
        return self._revolute

    @property
    def active_joint_names(self) -> tuple:
        """Names of the independent joints, one per column of ``q`` (``joint_names`` without the mimic joints)."""
        return tuple(self.joint_names[int(i)] for i in self._active)

    @property
    def is_mimic(self) -> np.ndarray:
        """Boolean mask (F,), True for mimic joint frames."""
        return np.array([m is not None for m in self.mimic], bool)

    @property
    def joint_map(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)``: joint-frame values ``q @ A.T + b`` of the caller's joints ``q`` (M, n); A (F, n), b (F,).

        ``A`` holds the mimic multipliers times the coupling matrix; identity
        and zeros for a chain without mimic joints and coupling.
        """
        return self._A.copy(), self._b.copy()

    @property
    def frame_limits(self) -> np.ndarray:
        """Limits (F, 2) of every joint frame's own value: the independent joints' limits, and for a mimic
        joint ``multiplier * leader limits + offset`` (its range as its leader moves; coupling not applied)."""
        out = np.empty((self.n_frames, 2))
        out[self._active] = self.limits
        for f, spec in enumerate(self.mimic):
            if spec is None:
                continue
            k = int(self._root[f])
            m, o = float(self._S[f, k]), float(self._b[f])
            lo, hi = self.limits[k]
            out[f] = (o, o) if m == 0 else sorted((m * lo + o, m * hi + o))
        return out

    def frame_values(self, q) -> np.ndarray:
        """Every joint frame's value of the caller's joints: ``q @ A.T + b`` (:attr:`joint_map`).

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
            Controller joints: rad (revolute), mm (prismatic).

        Returns
        -------
        ndarray, shape (M, F) or (F,)
        """
        qa, single = self._check_q(q)
        out = self._fq(qa)
        return out[0] if single else out

    def kinematic_q(self, q) -> np.ndarray:
        """Kinematic values of the independent joints: ``q @ coupling.T`` (``q`` itself without coupling).

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)

        Returns
        -------
        ndarray, shape (M, n) or (n,)
        """
        qa, single = self._check_q(q)
        out = qa if self.coupling is None else qa @ self.coupling.T
        return out[0] if single else out

    def _fq(self, qa: np.ndarray) -> np.ndarray:
        """Joint-frame values (M, F) of validated joints (M, n)."""
        if self._identity_map:
            return qa
        return qa @ self._A.T + self._b

    def _map_jacobian(self, Jf: np.ndarray) -> np.ndarray:
        """Joint-frame Jacobian columns (P, F, r, M) -> the caller's joints (P, n, r, M): ``J_frames @ A``."""
        if self._identity_map:
            return Jf
        return np.einsum("fj,pfrm->pjrm", self._A, Jf, optimize=True)

    @property
    def error_frames(self) -> np.ndarray:
        """Rotations (F, 3, 3) of the joint frames' error frames in their origin frames.

        Columns are the error frame's x, y, z axes; z is the joint axis, so a
        joint's ``z`` / ``rz`` errors translate along / rotate about it.
        """
        return self._align

    @property
    def layout(self) -> ParamLayout:
        """Names, groups, units and default bounds of the calibration vector (``6F + 12``: joint frames, base, tool)."""
        return self._layout

    @property
    def n_params(self) -> int:
        """Length of the calibration vector, ``6F + 12`` (``F`` = :attr:`n_frames`; ``6n + 12`` without mimic joints)."""
        return self._layout.size

    def param_names(self) -> list[str]:
        """Calibration parameter names, in vector order."""
        return list(self._layout.names)

    def __repr__(self) -> str:
        extra = ""
        if self.n_frames != self.n_joints:
            extra += f", mimic={[jn for jn, m in zip(self.joint_names, self.mimic) if m is not None]!r}"
        if self.coupling is not None:
            extra += ", coupled"
        return f"Chain({self.name!r}, n_joints={self.n_joints}, joint_types={self.joint_types!r}{extra})"

    def minimal_params(self, measure: str = "position") -> list[str]:
        """The structurally minimal, complete calibration parameters; details: :func:`_chain_minimal_params`."""
        return _chain_minimal_params(self, measure)

    # -- validation ------------------------------------------------------------

    def _check_q(self, q) -> tuple[np.ndarray, bool]:
        a = as_array(q, "q")
        single = a.ndim == 1
        if single:
            a = a[None]
        n = self.n_joints
        if a.ndim != 2 or a.shape[1] != n:
            got = a.shape[-1] if a.ndim >= 1 else 0
            raise ShapeError(
                f"q must have shape (M, {n}) or ({n},): {self.name} has {n} joints ({self.joint_types}), "
                f"got shape {np.shape(q)} ({got} column(s)); pass one column per joint."
            )
        if a.shape[0] == 0:
            raise ShapeError(f"q has no configurations (shape {a.shape}); pass at least one row.")
        check_radians(a, "q", self.revolute, limit=self._radian_limit)
        return a, single

    def within_limits(self, q) -> np.ndarray:
        """Whether each configuration (M, n) respects the joint limits; shape (M,) (scalar for 1-D q)."""
        a, single = self._check_q(q)
        ok = np.all((a >= self.limits[:, 0]) & (a <= self.limits[:, 1]), axis=1)
        return bool(ok[0]) if single else ok

    def _transforms(self, params):
        """Per-set constants: base (P, 4, 4), joint frames (P, F, 4, 4), tool (P, 4, 4), errors (P, F + 2, 6)."""
        n = self.n_frames
        if params is None:
            e = np.zeros((1, n + 2, 6))
            G = (self._C @ self._Joff)[None]
            return self.base[None], G, self._Tc[None], e, False
        p2, batched = self._layout.check_vector(params)
        e = p2.reshape(-1, n + 2, 6)
        E = pose_to_matrix(e)
        G = self._C[None] @ E[:, :n] @ self._Joff[None]
        return self.base[None] @ E[:, n], G, self._Tc[None] @ E[:, n + 1], e, batched

    def _local_twists(self, e) -> np.ndarray:
        """Error twists in each frame's own coordinates, shape (P, n + 2, 6, 6).

        Frame order: joints, base, tool (the layout's); rows (v about the frame origin, w),
        columns the error components x, y, z, rx, ry, rz.
        """
        P = e.shape[0]
        n = self.n_frames
        rx, ry = e[..., 3], e[..., 4]
        RE = rpy_to_matrix(e[..., 3:])  # (P, n + 2, 3, 3)
        cx, sx, cy, sy = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry)
        # rotation axes in the post-error frame: e_x, Rx^T e_y, Rx^T Ry^T e_z
        w = np.zeros((P, n + 2, 3, 3))
        w[..., 0, 0] = 1.0
        w[..., 1, 1], w[..., 2, 1] = cx, -sx
        w[..., 0, 2], w[..., 1, 2], w[..., 2, 2] = -sy, sx * cy, cx * cy
        # Q = J(offset)^T rotation; c = -Q t_J (prismatic offset moves the origin)
        Q = np.broadcast_to(np.eye(3), (n + 2, 3, 3)).copy()
        Q[:n] = np.swapaxes(self._Joff[:, :3, :3], 1, 2)
        c = np.zeros((n + 2, 3))
        c[:n, 2] = np.where(self._revolute, 0.0, -self.offsets)
        xi = np.zeros((P, n + 2, 6, 6))
        xi[..., :3, :3] = Q @ np.swapaxes(RE, -1, -2)
        wq = Q @ w
        xi[..., 3:, 3:] = wq
        xi[..., :3, 3:] = np.cross(np.broadcast_to(c[None, :, :, None], wq.shape), wq, axis=-2)
        return xi

    # -- kinematics ------------------------------------------------------------

    def forward(self, q, params=None) -> ChainPass:
        """One batched forward pass, kept for frames, positions and both Jacobians.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
            Joint values: rad (revolute), mm (prismatic).
        params : array_like, shape (K,) or (P, K), optional
            Calibration errors in :attr:`layout` order (zero = nominal);
            default the nominal chain.

        Returns
        -------
        ChainPass
            ``.position``, ``.frames``, ``.param_jacobian()``,
            ``.joint_jacobian()``, each in the caller's shape.
        """
        qa, single = self._check_q(q)
        B, G, Tt, e, batched = self._transforms(params)
        qf = self._fq(qa)
        frames = self._frames(qf, B, G, Tt, keep=True)
        return ChainPass(self, frames, self._local_twists(e), qf, batched, single)

    def _frames(self, q, B, G, Tt, keep: bool):
        """Column-major frames (P, 4, 3, M): the tool frame, or (``keep``) every frame in layout order."""
        M, n = q.shape
        P = G.shape[0]
        base = np.ascontiguousarray(np.swapaxes(B[:, :3, :], 1, 2))[..., None]  # (P, 4, 3, 1)
        cq, sq = np.cos(q.T), np.sin(q.T)  # (n, M)
        qT = q.T
        GT = np.swapaxes(G, -1, -2)  # (P, n, 4, 4): frame columns mix as W . G
        tmp = np.empty((P, 3, M))
        if keep:  # one buffer for all frames (joints 1..n, tool) and one for the moving frame
            buf = np.empty((n + 1, P, 4, 3, M))
            W = np.empty((P, 4, 3, M))
        else:
            bufs = (np.empty((P, 4, 3, M)), np.empty((P, 4, 3, M)))
        for i in range(n):
            K = buf[i] if keep else bufs[i % 2]
            if i == 0:
                K[...] = np.matmul(GT[:, 0], base.reshape(P, 4, 3)).reshape(P, 4, 3, 1)
            else:
                np.matmul(GT[:, i], W.reshape(P, 4, 3 * M), out=K.reshape(P, 4, 3 * M))
            W = _move(K, bool(self._revolute[i]), cq[i], sq[i], qT[i], W if keep else K, tmp)
        Kt = buf[n] if keep else np.empty((P, 4, 3, M))
        np.matmul(np.swapaxes(Tt, -1, -2), W.reshape(P, 4, 3 * M), out=Kt.reshape(P, 4, 3 * M))
        if keep:  # layout order: joints, base, tool
            return [buf[i] for i in range(n)] + [base, Kt]
        return Kt

    def fk(self, q, params=None) -> np.ndarray:
        """Tool frames.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
            rad (revolute), mm (prismatic).
        params : array_like, shape (K,) or (P, K), optional
            Errors in :attr:`layout` order; default nominal.

        Returns
        -------
        ndarray, shape (M, 4, 4) or (P, M, 4, 4) (M axis dropped for 1-D ``q``)
            World <- tool transforms, mm.
        """
        qa, single = self._check_q(q)
        B, G, Tt, _, batched = self._transforms(params)
        T = _to_matrices(self._frames(self._fq(qa), B, G, Tt, keep=False))
        if not batched:
            T = T[0]
        return T[..., 0, :, :] if single else T

    def position(self, q, params=None) -> np.ndarray:
        """Tool-point positions (backward recursion: only the point is carried).

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
        params : array_like, shape (K,) or (P, K), optional

        Returns
        -------
        ndarray, shape (M, 3) or (P, M, 3) (M axis dropped for 1-D ``q``)
            mm, world frame.
        """
        qa, single = self._check_q(q)
        B, G, Tt, _, batched = self._transforms(params)
        out = self._positions(self._fq(qa), B, G, Tt)
        if not batched:
            out = out[0]
        return out[..., 0, :] if single else out

    def _positions(self, q, B, G, Tt) -> np.ndarray:
        P, M = G.shape[0], q.shape[0]
        v = np.broadcast_to(Tt[:, :3, 3, None], (P, 3, M))  # tool point in the last joint frame
        cq, sq = np.cos(q.T), np.sin(q.T)
        GR = np.ascontiguousarray(G[:, :, :3, :3])
        Gt = G[:, :, :3, 3, None]
        w, tmp = np.empty((P, 3, M)), np.empty((P, M))
        bufs = (np.empty((P, 3, M)), np.empty((P, 3, M)))
        for k, i in enumerate(range(self.n_frames - 1, -1, -1)):
            if self._revolute[i]:  # w = Rz(q) v
                c, s = cq[i], sq[i]
                x, y = v[:, 0], v[:, 1]
                np.multiply(x, c, out=w[:, 0])
                w[:, 0] -= np.multiply(y, s, out=tmp)
                np.multiply(x, s, out=w[:, 1])
                w[:, 1] += np.multiply(y, c, out=tmp)
                w[:, 2] = v[:, 2]
            else:  # w = Tz(q) v
                w[:, :2] = v[:, :2]
                np.add(v[:, 2], q[:, i], out=w[:, 2])
            v = np.matmul(GR[:, i], w, out=bufs[k % 2])  # v = G_i w
            v += Gt[:, i]
        v = np.matmul(B[:, :3, :3], v)
        v += B[:, :3, 3, None]
        return np.ascontiguousarray(v.transpose(0, 2, 1))

    def link_frames(self, q, params=None) -> np.ndarray:
        """World <- each joint's link frame ``origin_i . J_i(q_i + offset_i)``; details: :func:`_chain_link_frames`."""
        return _chain_link_frames(self, q, params)

    def param_jacobian(self, q, params=None, *, rows: str = "pose", columns=None) -> np.ndarray:
        """Analytic Jacobian of the tool pose w.r.t. the calibration parameters.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
        params : array_like, shape (K,) or (P, K), optional
        rows : {"pose", "position"}
            Rows x, y, z (tool-point velocity, mm per unit) then world angular
            velocity (rad per unit); ``"position"`` keeps the first three.
        columns : iterable of str or int, optional
            Parameter or group names or indices; default all (``K = 6F + 12``).

        Returns
        -------
        ndarray, shape (M, r, k) or (P, M, r, k)
        """
        return self.forward(q, params).param_jacobian(columns, rows)

    def joint_jacobian(self, q, params=None, *, rows: str = "pose") -> np.ndarray:
        """Geometric Jacobian of the tool pose w.r.t. the joint values.

        Parameters
        ----------
        q : array_like, shape (M, n) or (n,)
        params : array_like, shape (K,) or (P, K), optional
        rows : {"pose", "position"}

        Returns
        -------
        ndarray, shape (M, r, n) or (P, M, r, n)
            Columns per rad (revolute) or per mm (prismatic) of the caller's
            (controller) joints: mimic joints and the coupling chain-ruled in
            (``J_frames @ A``, :attr:`joint_map`); rows as for :meth:`param_jacobian`.
        """
        return self.forward(q, params).joint_jacobian(rows)


def _jsonable(v) -> bool:
    if v is None or isinstance(v, (str, bool, int, float)):
        return not isinstance(v, float) or math.isfinite(v)
    if isinstance(v, (list, tuple)):
        return all(_jsonable(x) for x in v)
    if isinstance(v, Mapping):
        return all(isinstance(k, str) and _jsonable(x) for k, x in v.items())
    return False


def _json_meta(meta: Mapping) -> dict:
    """The JSON-ready entries of ``meta`` (a parsed document and other objects are left out)."""
    return {k: v for k, v in meta.items() if isinstance(k, str) and _jsonable(v)}


def _chain_layout(joint_names: Sequence[str]) -> ParamLayout:
    hw = DEFAULT_HALF_WIDTHS
    entries = []
    for group, (lk, ak) in [(j, ("joint_length_mm", "joint_angle_deg")) for j in joint_names] + [
        ("base", ("base_length_mm", "base_angle_deg")), ("tool", ("tool_length_mm", "tool_angle_deg"))
    ]:
        for k, comp in enumerate(ERROR_COMPONENTS):
            ang = k >= 3
            entries.append((f"{group}_{comp}", group, "rad" if ang else "mm",
                            float(np.deg2rad(hw[ak])) if ang else float(hw[lk])))
    return ParamLayout.from_entries(entries)


def _chain_from_ets(cls, spec: Sequence, *, name: str = "chain", base=None, tool=None,
             description: str = "", source: str = "", meta: Mapping | None = None,
             inertials=None, coupling=None) -> "Chain":
    """Compile an elementary-transform sequence.

    Parameters
    ----------
    spec : sequence
        Items, in chain order, each one of:

        * ``{"type": "tx"|"ty"|"tz", "value": mm}`` or ``("tz", 290.0)``:
          a constant translation; ``"rx"|"ry"|"rz"`` with a value in rad:
          a constant rotation;
        * ``{"type": "rz", "joint": "j1", "offset": rad, "limits": [lo, hi]}``
          or ``("rz", "j1")``: a revolute joint about that axis
          (``"tx"|"ty"|"tz"`` with a ``joint``: a prismatic joint, mm);
          ``("rz", "j1", {"offset": 0.1})`` adds options; ``"mimic":
          {"joint": "j1", "multiplier": m, "offset": o}`` makes a joint
          follow another (``m * q_j1 + o``; no ``q`` column of its own);
        * ``{"type": "revolute"|"prismatic", "axis": [ax, ay, az], "joint": name, ...}``:
          a joint about / along any axis of the current frame;
        * ``{"type": "origin", "xyz": [mm]*3, "rpy": [rad]*3}``: a URDF-style
          origin, ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
        * ``{"type": "transform", "matrix": 4x4}``, a 4x4 array, or a :class:`Joint`.

        Joints are numbered (q columns: the independent joints) in
        order; unnamed ones are ``"j<k>"``.
    name : str
    base : array_like, shape (4, 4), optional
        World <- chain base.
    tool : array_like, shape (4, 4) or (3,), optional
        Appended after the last element.
    inertials : array_like, shape (F, 4), optional
        Per joint's link: mass (kg), centre of mass (mm, the frame moved by
        the joint, i.e. the frame right after that joint element).
    coupling : array_like, shape (n, n), optional
        Kinematic joints = coupling @ controller joints (the independent
        joints, in order).

    Returns
    -------
    Chain

    Raises
    ------
    DataError
        Unknown element types or keys, missing values, no joint at all.
    """
    if isinstance(spec, (str, bytes, Mapping)) or not isinstance(spec, Sequence):
        raise DataError(f"{name}: the transform sequence must be a list of elements, got {type(spec).__name__}.")
    acc = np.eye(4)
    origins, joints = [], []
    for k, item in enumerate(spec):
        el = _parse_item(item, k, len(joints))
        if isinstance(el, Joint):
            origins.append(acc)
            joints.append(el)
            acc = np.eye(4)
        else:
            acc = acc @ el
    if not joints:
        raise DataError(f"{name}: the transform sequence has no joint; add e.g. ('rz', 'j1').")
    if tool is not None:
        t = as_array(tool, f"{name}: tool")
        if t.shape == (3,):
            T = np.eye(4)
            T[:3, 3] = t
        else:
            T = check_transform(t, f"{name}: tool")
        acc = acc @ T
    return cls(
        name, np.array(origins), np.array([j.axis for j in joints]),
        joint_types="".join(j.kind for j in joints), offsets=[j.offset for j in joints],
        limits=[j.limits for j in joints], joint_names=[j.name for j in joints],
        base=base, tool=acc, description=description, source=source, meta=meta, inertials=inertials,
        mimic=[j.mimic for j in joints], coupling=coupling,
    )


def _chain_from_dh(cls, dh, *, convention: str = "dh", joint_types: str | None = None, limits=None,
            base=None, tool=None, name: str = "dh_chain", description: str = "", source: str = "",
            inertials=None, coupling=None) -> "Chain":
    """Compile a standard or modified DH table.

    Parameters
    ----------
    dh : array_like, shape (n, 4)
        Columns ``[theta_offset (rad), d (mm), a (mm), alpha (rad)]``; a
        prismatic joint's value adds to ``d`` (its ``theta`` is fixed).
    convention : {"dh", "mdh"}
        ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` per row, or (modified, Craig)
        ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``.
    joint_types : str, optional
        ``"R"``/``"P"`` per row.
    limits : array_like, shape (n, 2), optional
    base : array_like, shape (4, 4), optional
    tool : array_like, shape (3,) or (4, 4), optional
        Tool point (or frame) in the flange frame.
    inertials : array_like, shape (n, 4), optional
        Per link: mass (kg), centre of mass (mm) in DH frame ``i``, as for
        :class:`~robocal.kinematics.SerialRobot`; converted to the chain's
        link frames (see :meth:`from_serial`).
    coupling : array_like, shape (n, n), optional
        Kinematic joints = coupling @ controller joints.

    Returns
    -------
    Chain
        Joints ``"j1" .. "jn"``; same tool frames as
        :class:`~robocal.kinematics.SerialRobot` with that table.
    """
    from .serial import SerialRobot

    t = None if tool is None else as_array(tool, f"{name}: tool")
    robot = SerialRobot(name, dh, convention=convention, joint_types=joint_types, limits=limits, base=base,
                        tool=t if t is not None and t.shape == (3,) else None, inertials=inertials,
                        coupling=coupling)
    chain = cls.from_serial(robot)
    if t is not None and t.shape != (3,):
        chain = chain.replace(tool=chain.tool @ check_transform(t, f"{name}: tool"))
    return dataclasses.replace(chain, description=description, source=source)


def _chain_from_serial(cls, robot) -> "Chain":
    """The general chain of a :class:`~robocal.kinematics.SerialRobot` (same frames and positions).

    Returns
    -------
    Chain
        Joints ``"j1" .. "jn"``; tool frame = flange frame moved to the tool point;
        the robot's joint coupling is kept.
        The robot's inertials (centres in DH frame ``i``) are moved into
        the chain's link frames (the frame moved by joint ``i``): standard
        DH ``c' = Tz(d_i) Tx(a_i) Rx(alpha_i) c`` (prismatic:
        ``Tx(a_i) Rx(alpha_i) c``), modified DH ``c' = Tz(d_i) c``
        (prismatic: ``c``), so gravity torques are the same.
    """
    els: list = []
    S = []  # chain link frame i <- DH frame i
    for i in range(robot.n_joints):
        th, d, a, al = (float(v) for v in robot.dh[i])
        rev = bool(robot.revolute[i])
        lim = tuple(robot.limits[i])
        jn = f"j{i + 1}"
        joint = Joint(jn, "R", (0, 0, 1), th, lim) if rev else Joint(jn, "P", (0, 0, 1), d, lim)
        if robot.convention == "dh":
            els += ([joint] if rev else [_elementary("rz", th), joint])
            els += ([_elementary("tz", d)] if rev else [])
            els += [_elementary("tx", a), _elementary("rx", al)]
            S.append((_elementary("tz", d) if rev else np.eye(4)) @ _elementary("tx", a) @ _elementary("rx", al))
        else:
            els += [_elementary("rx", al), _elementary("tx", a)]
            els += ([joint, _elementary("tz", d)] if rev else [_elementary("rz", th), joint])
            S.append(_elementary("tz", d) if rev else np.eye(4))
    ine = getattr(robot, "inertials", None)
    if ine is not None:
        ine = transform_inertials(ine, np.array(S))
    return cls.from_ets(els, name=robot.name, base=robot.base, tool=np.asarray(robot.tool),
                        description=robot.description, source=robot.source, inertials=ine,
                        coupling=getattr(robot, "coupling", None))


def _chain_minimal_params(self, measure: str = "position") -> list[str]:
    """Structurally minimal, complete subset of the calibration parameters.

    Per revolute joint ``x, y, rx, ry`` of its error frame (the axis line),
    per prismatic joint ``rx, ry`` (the axis direction), then the tool
    (``tool_x, tool_y, tool_z`` for position data, all six for pose data).
    The base and the errors that commute with their joint (``z``, ``rz``
    of a revolute joint; ``x, y, z, rz`` of a prismatic one) are carried
    by later frames. ``4R + 2P + 3`` (position) or ``4R + 2P + 6`` (pose)
    parameters.

    Parameters
    ----------
    measure : {"position", "pose"}

    Returns
    -------
    list of str

    Notes
    -----
    Minimal for the structure; particular data can still leave some
    unidentifiable (with position data and the tool point on the last
    joint axis, that joint's ``rx, ry`` act like its ``y, x``), which the
    calibrator's identifiability test then drops.
    """
    if measure not in ("position", "pose"):
        raise DataError(f"measure must be 'position' or 'pose', got {measure!r}.")
    out = []
    for jn, r in zip(self.joint_names, self._revolute):
        comps = ("x", "y", "rx", "ry") if r else ("rx", "ry")
        out += [f"{jn}_{c}" for c in comps]
    out += [f"tool_{c}" for c in (ERROR_COMPONENTS if measure == "pose" else ("x", "y", "z"))]
    return out


def _chain_link_frames(self, q, params=None) -> np.ndarray:
    """World <- the frame each joint frame moves (its link frame: ``origin_i . J_i(q_i + offset_i)``).

    Parameters
    ----------
    q : array_like, shape (M, n) or (n,)
    params : array_like, shape (K,), optional

    Returns
    -------
    ndarray, shape (M, F, 4, 4) (M axis dropped for 1-D ``q``)
        mm; the base transform included; mimic joint frames at their
        leaders' values, coupling applied.
    """
    qa, single = self._check_q(q)
    if params is not None and np.ndim(params) != 1:
        raise ShapeError(f"link_frames takes one parameter vector of shape ({self.n_params},).")
    B, G, Tt, _, _ = self._transforms(params)
    qf = self._fq(qa)
    K = self._frames(qf, B, G, Tt, keep=True)
    M, F = qf.shape
    out = np.empty((M, F, 4, 4))
    for i in range(F):
        T = _to_matrices(K[i])[0]  # (M, 4, 4): aligned origin frame, before the motion
        if self._revolute[i]:
            c, s = np.cos(qf[:, i]), np.sin(qf[:, i])
            x, y = T[:, :, 0].copy(), T[:, :, 1].copy()
            T[:, :, 0] = x * c[:, None] + y * s[:, None]
            T[:, :, 1] = y * c[:, None] - x * s[:, None]
        else:
            T[:, :, 3] += T[:, :, 2] * qf[:, i, None]
        out[:, i] = T @ _rot4(self._align[i]).T
    return out[0] if single else out
