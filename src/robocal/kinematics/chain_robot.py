"""A general :class:`~robocal.kinematics.chain.Chain` with a current error vector: the robot protocol.

:class:`ChainRobot` gives a compiled chain the interface the calibrators and
measurement models use for :class:`~robocal.kinematics.SerialRobot`
(``param_names``, ``param_vector``, ``from_param_vector``, ``position``,
``position_from_params``, ``chain_frames``, ``layout``, ``to_dict``), so a
URDF, a transform sequence or a DH table compiled into a chain is calibrated
by the same code. Its parameters are the chain's errors (zero = nominal;
:attr:`Chain.layout`): six per joint frame, base and tool, a continuous
parameterisation with no DH singularity at parallel axes.

Units: mm and radians.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelFileError
from .chain import Chain

__all__ = ["ChainRobot", "as_chain_robot"]


class _PassView:
    """One forward pass of a :class:`ChainRobot` (one parameter set) at M poses.

    The measurement models' view of :class:`~robocal.kinematics.chain.ChainPass`:
    ``p`` (3, M) tool points, ``R`` (M, 3, 3) tool rotations, ``jacobian_t`` of the
    position (or pose) rows and ``jacobian_dot``.
    """

    __slots__ = ("_pass", "p", "_R")

    def __init__(self, cpass):
        self._pass = cpass
        self.p = np.ascontiguousarray(cpass._K[-1][0, 3])  # (3, M)
        self._R = None

    @property
    def position(self) -> np.ndarray:
        """Tool points, (M, 3), mm."""
        return self.p.T

    @property
    def R(self) -> np.ndarray:
        """Tool rotations (world <- tool), (M, 3, 3)."""
        if self._R is None:
            K = self._pass._K[-1][0, :3]  # (3 axes, 3 comps, M): K[j] is axis j
            self._R = np.ascontiguousarray(K.transpose(2, 1, 0))
        return self._R

    def jacobian_t(self, columns=None, rows: str = "position") -> np.ndarray:
        """Parameter-Jacobian columns, (k, 3, M) (``rows="position"``) or (k, 6, M) (``"pose"``: then world angular velocity)."""
        cols = None if columns is None else np.asarray(columns, np.intp)
        if cols is not None and cols.size == 0:
            return np.zeros((0, 3 if rows == "position" else 6, self.p.shape[1]))
        return self._pass.param_jacobian_t(cols, rows=rows)[0]

    def jacobian_dot(self, u: np.ndarray, columns) -> np.ndarray:
        """``u . dp/dparam`` for unit vectors ``u`` (3, M): (k, M)."""
        Jt = self.jacobian_t(columns)
        return np.einsum("krm,rm->km", Jt, u)

    def joint_jacobian_t(self, rows: str = "position") -> np.ndarray:
        """Joint Jacobian, (n, 3 or 6, M)."""
        return self._pass.joint_jacobian_t(rows)[0]


class ChainRobot:
    """A :class:`Chain` and a current error vector, with the serial-robot protocol.

    Parameters
    ----------
    chain : Chain
        Nominal compiled chain.
    params : array_like, shape (chain.n_params,), optional
        Errors (mm, rad) in :attr:`layout` order; default zeros (nominal).
    name : str, optional
        Defaults to the chain's name.
    """

    kind = "chain"

    def __init__(self, chain: Chain, params=None, name: str | None = None):
        self.chain = chain
        lay = chain.layout
        p = lay.zeros() if params is None else np.array(params, dtype=float).reshape(-1)
        if p.shape != (lay.size,):
            raise ModelFileError(f"ChainRobot params must have {lay.size} entries ({chain.name}), got {p.shape}.")
        p.setflags(write=False)
        self.params = p
        self.name = name or chain.name

    # ---------------------------------------------------------------- structure
    @property
    def n_joints(self) -> int:
        return self.chain.n_joints

    @property
    def revolute(self) -> np.ndarray:
        return self.chain.revolute

    @property
    def joint_types(self) -> str:
        return "".join("R" if r else "P" for r in self.revolute)

    @property
    def limits(self):
        return self.chain.limits

    @property
    def coupling(self):
        """Joint coupling (n, n) of the chain (kinematic joints = coupling @ controller joints), or None."""
        return self.chain.coupling

    def kinematic_q(self, q) -> np.ndarray:
        """Kinematic values of the independent joints, ``q @ coupling.T`` (see :meth:`Chain.kinematic_q`)."""
        return self.chain.kinematic_q(q)

    @property
    def layout(self):
        return self.chain.layout

    @property
    def inertials(self):
        """Link masses and centres of mass of the chain, (n, 4) ``mass_kg, cx, cy, cz`` (mm, the frame
        moved by joint i), or None; see :attr:`Chain.inertials`."""
        return self.chain.inertials

    @property
    def n_params(self) -> int:
        return self.chain.n_params

    def param_names(self) -> list[str]:
        return list(self.chain.param_names())

    def param_vector(self) -> np.ndarray:
        """The current errors (K,), mm / rad."""
        return self.params.copy()

    def from_param_vector(self, p) -> "ChainRobot":
        return ChainRobot(self.chain, p, self.name)

    def calibrated_chain(self) -> Chain:
        """The chain with the current errors folded into its geometry (zero errors again)."""
        return self.chain.with_errors(self.params)

    def replace(self, *, base=None, **_ignored) -> "ChainRobot":
        """A copy with another base transform (4, 4) and zero base errors (``base=np.eye(4)``: robot base frame)."""
        if base is None:
            return ChainRobot(self.chain, self.params, self.name)
        p = self.params.copy()
        p[self.layout.slice("base")] = 0.0
        return ChainRobot(self.chain.replace(base=np.asarray(base, float)), p, self.name)

    @property
    def base(self) -> np.ndarray:
        return np.asarray(self.chain.base, float)

    # ---------------------------------------------------------------- kinematics
    def position(self, q, params=None) -> np.ndarray:
        """Tool positions (M, 3) (or (P, M, 3) for params (P, K)), mm."""
        return self.chain.position(q, self.params if params is None else params)

    def fk(self, q, params=None) -> np.ndarray:
        """Tool frames (M, 4, 4) or (P, M, 4, 4)."""
        return self.chain.fk(q, self.params if params is None else params)

    def position_from_params(self, q, params) -> np.ndarray:
        """Tool positions for a population of error vectors (P, K) -> (P, M, 3)."""
        return self.chain.position(q, np.atleast_2d(np.asarray(params, float)))

    def fk_from_params(self, q, params) -> np.ndarray:
        """Tool frames for a population of error vectors (P, K) -> (P, M, 4, 4)."""
        return self.chain.fk(q, np.atleast_2d(np.asarray(params, float)))

    def param_jacobian(self, q, rows: str = "position") -> np.ndarray:
        """d(tool position)/d(errors), (M, 3, K) (``rows="pose"``: (M, 6, K))."""
        return self.chain.param_jacobian(q, self.params, rows=rows)

    def joint_jacobian(self, q, rows: str = "position") -> np.ndarray:
        """Geometric joint Jacobian (M, 3 or 6, n), per controller joint (mimic joints and coupling chain-ruled)."""
        return self.chain.joint_jacobian(q, self.params, rows=rows)

    def chain_frames(self, q, params=None, *, on_limits: str = "ignore", check: bool = True) -> _PassView:
        """One forward pass for measurement models (one parameter set)."""
        p = self.params if params is None else np.asarray(params, float)
        return _PassView(self.chain.forward(q, p[None, :]))

    # ---------------------------------------------------------------- persistence
    def to_dict(self) -> dict:
        return {"type": "chain", "name": self.name, "chain": self.chain.to_dict(), "params": self.params.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "ChainRobot":
        try:
            return cls(Chain.from_dict(d["chain"]), d.get("params"), d.get("name"))
        except KeyError as exc:
            raise ModelFileError(f"chain robot description lacks {exc}; it needs 'chain' (and 'params').") from None

    def __repr__(self) -> str:
        return f"ChainRobot({self.name!r}, {self.n_joints} joints)"


def as_chain_robot(robot) -> ChainRobot:
    """A :class:`ChainRobot` for a SerialRobot (compiled with :meth:`Chain.from_serial`), a Chain or a ChainRobot."""
    if isinstance(robot, ChainRobot):
        return robot
    if isinstance(robot, Chain):
        return ChainRobot(robot)
    return ChainRobot(Chain.from_serial(robot), name=getattr(robot, "name", None))
