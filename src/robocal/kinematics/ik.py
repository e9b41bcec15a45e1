"""Model-based inverse kinematics: batched damped least squares and redundancy branches.

Two solvers, both batched over targets and both driven by the analytic joint
Jacobian of the general chain (:meth:`robocal.kinematics.chain_robot.ChainRobot.joint_jacobian`;
no finite differences):

* :func:`ik_dls` moves every joint: damped least-squares (Levenberg-Marquardt)
  IK of tool frames (6 rows) or tool positions (3 rows), with a per-target
  adaptive damping. On a redundant chain it returns *a* solution near the start.
* :func:`branch_ik` solves position targets on a **redundancy branch**
  (:class:`JointBranch`): the joints are an affine function of ``k`` free
  coordinates, ``q = clip(offset + matrix @ u, limits)``, as when a
  controller resolves the redundancy of a hydraulic boom by holding rules
  (seed 003: theta4 = 0, theta5 = -theta1, ...). With ``k = 3`` free
  coordinates a position target has a locally unique solution on the branch,
  which is what a learned IK trained on data from the same branch predicts.

:func:`branch_joints` samples a branch (Latin hypercube on the free
coordinates) and :func:`linear_branch` builds one from holding rules.

Units: mm and radians (prismatic joints in mm).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import DataError

__all__ = ["finite_limits", "ik_dls", "JointBranch", "linear_branch", "g3zi_branch", "branch_map", "branch_joints",
           "branch_ik", "branch_newton"]


def finite_limits(robot, limits=None, prismatic_span: float = 100.0) -> np.ndarray:
    """Joint limits as a finite (n, 2) array (infinite prismatic limits become +-``prismatic_span`` mm)."""
    lim = np.array(robot.limits if limits is None else limits, dtype=float)
    if lim.shape != (robot.n_joints, 2):
        raise DataError(f"limits must have shape ({robot.n_joints}, 2) (low, high per joint), got {lim.shape}.")
    lim[:, 0] = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -prismatic_span)
    lim[:, 1] = np.where(np.isfinite(lim[:, 1]), lim[:, 1], prismatic_span)
    if np.any(lim[:, 0] > lim[:, 1]):
        raise DataError("limits have low > high for some joint; swap them.")
    return lim


def _pose_error(T: np.ndarray, Tt: np.ndarray) -> np.ndarray:
    """Position (mm) and rotation-vector (rad) error of ``Tt`` relative to ``T``; (M, 6)."""
    from scipy.spatial.transform import Rotation

    dp = Tt[:, :3, 3] - T[:, :3, 3]
    Rerr = Tt[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2)
    dr = Rotation.from_matrix(Rerr).as_rotvec()
    return np.concatenate([dp, dr], axis=1)


def ik_dls(robot, targets: np.ndarray, q0=None, *, position_only: bool = False, damping: float = 1e-2,
           orientation_weight: float = 200.0, max_iter: int = 200, tol_mm: float = 1e-6, tol_rad: float = 1e-8,
           step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Batched damped least-squares inverse kinematics (all joints move).

    Each iteration solves ``(J^T W J + lambda^2 I) dq = J^T W e`` for all targets
    at once, with the analytic pose Jacobian ``J`` (6, n) of the general chain
    (:meth:`ChainRobot.joint_jacobian`) and a per-target adaptive ``lambda``
    (raised when a step does not reduce the error); steps stay inside the
    joint limits (:func:`finite_limits`).

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
    targets : ndarray, shape (M, 4, 4) or (M, 3)
        Target tool frames (or tool positions, mm, when ``position_only`` or given as (M, 3)).
    q0 : ndarray, shape (M, n) or (n,), optional
        Start configurations (rad / mm); default the middle of the joint limits.
    position_only : bool
        Solve the 3 position rows only (implied by (M, 3) targets).
    damping : float
        Initial damping ``lambda``.
    orientation_weight : float
        mm per rad used to weigh orientation against position errors.
    max_iter : int
    tol_mm, tol_rad : float
        Convergence tolerances on position (mm) and orientation (rad) error.
    step : float
        Unused (kept for callers of the former finite-difference version).

    Returns
    -------
    q : ndarray, shape (M, n)
        Joint values, rad / mm.
    converged : ndarray of bool, shape (M,)
        Position error below ``10 * max(tol_mm, 1e-4)`` mm (and orientation
        below ``10 * max(tol_rad, 1e-7)`` rad unless position-only).
    """
    from .chain_robot import as_chain_robot

    targets = np.asarray(targets, float)
    if targets.ndim == 2 and targets.shape[1] == 3:
        position_only = True
        T_t = np.broadcast_to(np.eye(4), (targets.shape[0], 4, 4)).copy()
        T_t[:, :3, 3] = targets
    elif targets.ndim == 3 and targets.shape[1:] == (4, 4):
        T_t = targets
    else:
        raise DataError(f"targets must have shape (M, 4, 4) or (M, 3), got {targets.shape}.")
    M, n = T_t.shape[0], robot.n_joints
    lim = finite_limits(robot)
    if q0 is None:
        q = np.broadcast_to(lim.mean(axis=1), (M, n)).copy()
    else:
        q = np.broadcast_to(np.asarray(q0, float), (M, n)).copy()
    chain = as_chain_robot(robot)  # one compile; equal to the DH kernel to 1e-9 mm
    k = 3 if position_only else 6
    w = np.ones(6)
    w[3:] = orientation_weight
    w = w[:k]
    lam = np.full(M, float(damping))

    def err(qq):
        return _pose_error(robot.fk(qq), T_t)[:, :k]

    e = err(q)
    cost = np.sum((e * w) ** 2, axis=1)
    eye = np.eye(n)
    for _ in range(int(max_iter)):
        done = (np.linalg.norm(e[:, :3], axis=1) < tol_mm)
        if not position_only:
            done &= np.linalg.norm(e[:, 3:], axis=1) < tol_rad
        if done.all():
            break
        # analytic geometric Jacobian (tool-point velocity, world angular velocity): the rows of _pose_error
        J = chain.joint_jacobian(q, rows="pose")[:, :k]
        Jw = J * w[None, :, None]
        ew = e * w
        JtJ = np.einsum("mki,mkj->mij", Jw, Jw)
        lam2 = lam**2
        if n > k:  # redundant chain: J^T J is rank-deficient by construction, so the damping needs a
            # floor relative to the matrix scale (an absolute 1e-9 would leave the solve singular)
            lam2 = np.maximum(lam2, 1e-12 * np.maximum(np.max(np.diagonal(JtJ, axis1=1, axis2=2), axis=1), 1.0))
        A = JtJ + lam2[:, None, None] * eye
        b = np.einsum("mki,mk->mi", Jw, ew)
        dq = np.linalg.solve(A, b[..., None])[..., 0]
        qn = np.clip(q + dq, lim[:, 0], lim[:, 1])
        en = err(qn)
        cn = np.sum((en * w) ** 2, axis=1)
        better = (cn < cost) & ~done
        q[better], e[better], cost[better] = qn[better], en[better], cn[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 4.0, 1e6))
    conv = np.linalg.norm(e[:, :3], axis=1) < max(tol_mm, 1e-4) * 10
    if not position_only:
        conv &= np.linalg.norm(e[:, 3:], axis=1) < max(tol_rad, 1e-7) * 10
    return q, conv


# ----------------------------------------------------------------------------- redundancy branches
@dataclass(frozen=True)
class JointBranch:
    """An affine redundancy branch ``q = clip(offset + (matrix @ u) / divisor, limits)``.

    Attributes
    ----------
    matrix : ndarray, shape (n, k)
        d(joint)/d(free coordinate) times ``divisor`` (rad or mm per unit of ``u``).
    offset : ndarray, shape (n,)
        Joint values at ``u = 0`` (rad / mm).
    limits : ndarray, shape (n, 2)
        Joint limits; the mapped joints are clipped to them.
    u_limits : ndarray, shape (k, 2)
        Range of the free coordinates (sampling range, IK box, restart grid).
    divisor : ndarray, shape (n,), optional
        Per-joint divisor of the coupling (default ones), so a ratio such as
        span7 / span3 is applied as ``u * span7 / span3`` exactly as written.
    """

    matrix: np.ndarray
    offset: np.ndarray
    limits: np.ndarray
    u_limits: np.ndarray
    divisor: np.ndarray | None = None

    def __post_init__(self):
        A = np.array(self.matrix, float)
        c = np.array(self.offset, float)
        lim = np.array(self.limits, float)
        ul = np.array(self.u_limits, float)
        if A.ndim != 2 or c.shape != (A.shape[0],) or lim.shape != (A.shape[0], 2) or ul.shape != (A.shape[1], 2):
            raise DataError(f"JointBranch needs matrix (n, k), offset (n,), limits (n, 2) and u_limits (k, 2); got "
                            f"{A.shape}, {c.shape}, {lim.shape}, {ul.shape}.")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(c)) and np.all(np.isfinite(ul))):
            raise DataError("JointBranch matrix, offset and u_limits must be finite.")
        if np.any(ul[:, 0] > ul[:, 1]):
            raise DataError("JointBranch u_limits have low > high for some free coordinate; swap them.")
        dv = np.ones(A.shape[0]) if self.divisor is None else np.array(self.divisor, float)
        if dv.shape != (A.shape[0],) or not np.all(np.isfinite(dv)) or np.any(dv == 0):
            raise DataError(f"JointBranch divisor must be (n,) finite and non-zero, got {dv}.")
        for name, v in (("matrix", A), ("offset", c), ("limits", lim), ("u_limits", ul), ("divisor", dv)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def n_joints(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def n_free(self) -> int:
        return int(self.matrix.shape[1])

    def _u(self, u) -> np.ndarray:
        u = np.asarray(u, float)
        if u.ndim != 2 or u.shape[1] != self.n_free:
            raise DataError(f"branch coordinates must have shape (M, {self.n_free}), got {u.shape}.")
        return u

    def joints(self, u) -> np.ndarray:
        """Joint values (M, n), rad / mm, of free coordinates ``u`` (M, k), clipped to the limits."""
        u = self._u(u)
        return np.clip(self._raw(u), self.limits[:, 0], self.limits[:, 1])

    def _raw(self, u: np.ndarray) -> np.ndarray:
        acc = np.zeros((u.shape[0], self.n_joints))
        for j in range(self.n_free):  # column by column: a 0 / 1 entry is exact (free joints copy u bit for bit)
            col = self.matrix[:, j]
            nz = col != 0.0
            acc[:, nz] += u[:, j:j + 1] * col[nz]
        return self.offset + acc / self.divisor

    def jacobian(self, u) -> np.ndarray:
        """d(joints)/d(u), (M, n, k); rows of joints held at a limit by the clip are zero."""
        u = self._u(u)
        raw = self._raw(u)
        inside = (raw >= self.limits[:, 0]) & (raw <= self.limits[:, 1])
        return inside[:, :, None] * (self.matrix / self.divisor[:, None])[None]

    def __repr__(self) -> str:
        return f"JointBranch({self.n_joints} joints from {self.n_free} free coordinates)"


def linear_branch(robot, free: Sequence[int], rules: Mapping[int, tuple] | None = None, *,
                  u_limits=None) -> JointBranch:
    """A :class:`JointBranch` from holding rules.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        The arm (its joint count and limits).
    free : sequence of int
        Joints (0-based) that are the free coordinates ``u`` (in this order);
        each copies its ``u`` entry.
    rules : mapping, optional
        ``{joint: (constant, {free joint: coefficient, ...}[, divisor])}``: the
        other joints as ``constant + sum(coefficient * q_free) / divisor``
        (rad / mm; divisor default 1). Joints neither free nor in ``rules`` are
        held at 0.
    u_limits : array_like, shape (k, 2), optional
        Range of the free coordinates; default the free joints' (finite) limits.

    Returns
    -------
    JointBranch

    Examples
    --------
    Seed 003's boom: theta4 = 0, theta5 = -theta1, theta6 = 0.35 - 0.3 theta2,
    d7 = d3 * 1600 / 2200::

        linear_branch(robot, free=(0, 1, 2),
                      rules={4: (0.0, {0: -1.0}), 5: (0.35, {1: -0.3}), 6: (0.0, {2: 1600.0}, 2200.0)})
    """
    n = robot.n_joints
    lim = finite_limits(robot)
    free = [int(i) for i in free]
    if not free or len(set(free)) != len(free) or not all(0 <= i < n for i in free):
        raise DataError(f"free must be distinct joint indices in 0..{n - 1}, got {free}.")
    A = np.zeros((n, len(free)))
    c = np.zeros(n)
    dv = np.ones(n)
    for k, i in enumerate(free):
        A[i, k] = 1.0
    for j, rule in (rules or {}).items():
        j = int(j)
        if not 0 <= j < n or j in free:
            raise DataError(f"rules: joint {j} must be a joint index in 0..{n - 1} that is not free.")
        try:
            const, coefs, *div = rule
            if len(div) > 1:
                raise ValueError
            c[j] = float(const)
            dv[j] = float(div[0]) if div else 1.0
            for i, a in dict(coefs).items():
                A[j, free.index(int(i))] = float(a)
        except (TypeError, ValueError):
            raise DataError(f"rules[{j}] must be (constant, {{free joint: coefficient}}[, divisor]) with free joints "
                            f"{free}, got {rule!r}.") from None
    ul = lim[free] if u_limits is None else np.asarray(u_limits, float)
    return JointBranch(A, c, lim, ul, dv)


def g3zi_branch(robot, *, theta6_0_deg: float = 20.0, k6: float = 0.3):
    """The redundancy branch of the catalog ``g3zi`` arm that seed 003's data lie on, as a :class:`JointBranch`.

    (The holding rule of :mod:`robocal.experiments.g3zi_aswo_bp`, ``INTERPRETATION["branch"]``; a user with
    that arm solves IK on it with :func:`branch_ik`.)

    Free coordinates ``u`` = (theta1 rad, theta2 rad, d3 mm) within their limits;
    theta4 = 0, theta5 = -theta1, theta6 = theta6_0 - k6 theta2,
    d7 = (d3 - low3) * span7 / span3 + low7 (telescopes in proportion).

    Parameters
    ----------
    robot : SerialRobot
        The ``g3zi`` arm (7 joints, RRPRRRP), for its limits.
    theta6_0_deg : float
        Feed-holding angle theta6 at theta2 = 0, degrees (the experiment's
        ``G3ziConfig.theta6_0_deg``, 20).
    k6 : float
        Slope of the holding rule theta6 = theta6_0 - k6 theta2 (``G3ziConfig.k6``, 0.3).

    Returns
    -------
    JointBranch
    """
    if robot.n_joints != 7 or robot.joint_types != "RRPRRRP":
        raise DataError(f"the branch needs the 7-joint g3zi arm (joint types RRPRRRP), got {robot.joint_types!r}.")
    lim = np.asarray(robot.limits, float)
    span3, span7 = lim[2, 1] - lim[2, 0], lim[6, 1] - lim[6, 0]
    return linear_branch(robot, free=(0, 1, 2),
                         rules={3: (0.0, {}), 4: (0.0, {0: -1.0}), 5: (np.deg2rad(theta6_0_deg), {1: -k6}),
                                6: (lim[6, 0] - lim[2, 0] * span7 / span3, {2: span7}, span3)})


def branch_map(u, branch: JointBranch) -> np.ndarray:
    """Joint values (M, n) of branch coordinates ``u`` (M, k); same as ``branch.joints(u)``."""
    return branch.joints(u)


def branch_joints(branch: JointBranch, n: int, *, method: str = "lhs", seed=None) -> np.ndarray:
    """Joint configurations on a branch: free coordinates by Latin hypercube (or Monte Carlo) in ``u_limits``.

    Parameters
    ----------
    branch : JointBranch
    n : int
        Number of configurations.
    method : {"lhs", "mc"}
        :class:`scipy.stats.qmc.LatinHypercube` or independent uniform draws.
    seed : int, Generator or None

    Returns
    -------
    ndarray, shape (n, n_joints)
        rad / mm, from :meth:`JointBranch.joints`.
    """
    from scipy.stats import qmc

    from ..validation import check_seed

    if int(n) < 1:
        raise DataError(f"n must be a positive number of configurations, got {n}.")
    rng = check_seed(seed)
    lo, hi = branch.u_limits[:, 0], branch.u_limits[:, 1]
    if method == "lhs":
        s = qmc.LatinHypercube(d=branch.n_free, rng=rng).random(int(n))
    elif method == "mc":
        s = rng.random((int(n), branch.n_free))
    else:
        raise DataError(f"unknown branch sampling method {method!r}; choose 'lhs' or 'mc'.")
    return branch.joints(lo + s * (hi - lo))


def _check_branch(robot, branch) -> None:
    if not isinstance(branch, JointBranch):
        raise DataError(f"branch must be a JointBranch (see linear_branch), got {type(branch).__name__}.")
    if branch.n_joints != robot.n_joints:
        raise DataError(f"the branch maps to {branch.n_joints} joints but the robot has {robot.n_joints}; "
                        "build the branch for this robot.")


def branch_newton(robot, targets, branch: JointBranch, u0=None, *, max_iter: int = 100, tol_mm: float = 1e-3,
                  damping: float = 1e-3, chain=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched damped Newton (Levenberg-Marquardt) on the branch coordinates, one start.

    The Jacobian of the tool position with respect to ``u`` is analytic:
    ``J = J_q(q) @ dq/du`` (:meth:`ChainRobot.joint_jacobian`, :meth:`JointBranch.jacobian`).
    Marquardt scaling (``lambda * diag(J^T J)``), per-target adaptive ``lambda``,
    steps clipped to ``branch.u_limits``.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
    targets : ndarray, shape (M, 3)
        Target tool positions, mm.
    branch : JointBranch
    u0 : array_like, shape (k,) or (M, k), optional
        Start; default the middle of ``branch.u_limits``.
    max_iter : int
    tol_mm : float
        Stops once every target is within ``tol_mm``.
    damping : float
        Initial ``lambda``.
    chain : ChainRobot, optional
        ``as_chain_robot(robot)`` if already compiled.

    Returns
    -------
    u : ndarray, shape (M, k)
    q : ndarray, shape (M, n)
    cost : ndarray, shape (M,)
        Squared position error, mm^2.
    """
    from .chain_robot import as_chain_robot

    _check_branch(robot, branch)
    tg = np.asarray(targets, float)
    if tg.ndim != 2 or tg.shape[1] != 3:
        raise DataError(f"targets must have shape (M, 3) (x, y, z mm), got {tg.shape}.")
    chain = as_chain_robot(robot) if chain is None else chain
    M, k = tg.shape[0], branch.n_free
    lim = branch.u_limits
    u = np.broadcast_to(np.asarray(lim.mean(axis=1) if u0 is None else u0, float), (M, k)).copy()
    e = robot.position(branch.joints(u)) - tg
    cost = np.sum(e**2, axis=1)
    lam = np.full(M, float(damping))
    eye = np.eye(k)
    for _ in range(int(max_iter)):
        if np.all(cost < tol_mm**2):
            break
        q = branch.joints(u)
        J = np.einsum("mrn,mnk->mrk", chain.joint_jacobian(q, rows="position"), branch.jacobian(u))  # (M, 3, k)
        JtJ = np.einsum("mki,mkj->mij", J, J)
        diag = np.einsum("mii->mi", JtJ)
        A = JtJ + lam[:, None, None] * diag[:, None, :] * eye + 1e-12 * eye
        du = -np.linalg.solve(A, np.einsum("mki,mk->mi", J, e)[..., None])[..., 0]
        un = np.clip(u + du, lim[:, 0], lim[:, 1])
        en = robot.position(branch.joints(un)) - tg
        cn = np.sum(en**2, axis=1)
        better = cn < cost
        u[better], e[better], cost[better] = un[better], en[better], cn[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 5.0, 1e6))
    return u, branch.joints(u), cost


def branch_ik(robot, targets, branch: JointBranch, u0=None, *, max_iter: int = 100, tol_mm: float = 1e-3,
              restarts: bool = True, converged_mm: float | None = None,
              restart_levels: Sequence[float] = (0.2, 0.5, 0.8)) -> tuple[np.ndarray, np.ndarray]:
    """Position IK on a redundancy branch (the solution stays on the branch).

    A controller's Jacobi iteration with the redundancy resolved by the
    branch's holding rules: :func:`branch_newton` from ``u0``, then, for the
    targets not reached, from every point of a grid inside ``u_limits`` (the
    best result is kept). :func:`ik_dls` instead moves all joints and leaves
    the branch.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        Model to invert (nominal or calibrated).
    targets : ndarray, shape (M, 3)
        Target positions, mm.
    branch : JointBranch
    u0 : array_like, shape (k,) or (M, k), optional
        Start; default the middle of ``branch.u_limits``.
    max_iter : int
    tol_mm : float
        Stopping tolerance: the iteration stops once every target's position
        error is below ``tol_mm``.
    restarts : bool
        Retry unreached targets from the ``len(restart_levels) ** k`` grid points.
    converged_mm : float, optional
        A target counts as reached when its final position error is below
        ``converged_mm``; default ``10 * tol_mm`` (a target outside the model's
        reach stays far above it).
    restart_levels : sequence of float
        Grid levels as fractions of each free coordinate's range.

    Returns
    -------
    q : ndarray, shape (M, n)
        Joint values on the branch, rad / mm.
    converged : ndarray of bool, shape (M,)
    """
    from .chain_robot import as_chain_robot

    _check_branch(robot, branch)
    if not (np.isfinite(tol_mm) and tol_mm > 0):
        raise DataError(f"tol_mm must be finite and > 0 (mm), got {tol_mm}.")
    acc = 10.0 * float(tol_mm) if converged_mm is None else float(converged_mm)
    if not (np.isfinite(acc) and acc > 0):
        raise DataError(f"converged_mm must be finite and > 0 (mm), got {converged_mm}.")
    chain = as_chain_robot(robot)
    tg = np.asarray(targets, float)
    _, q, cost = branch_newton(robot, tg, branch, u0, max_iter=max_iter, tol_mm=tol_mm, chain=chain)
    ok = np.sqrt(cost) < acc
    if restarts and not ok.all():
        lim = branch.u_limits
        g = lim[:, 0] + np.asarray(restart_levels, float)[:, None] * (lim[:, 1] - lim[:, 0])  # (levels, k)
        for idx in itertools.product(range(g.shape[0]), repeat=branch.n_free):
            bad = np.flatnonzero(~ok)
            if bad.size == 0:
                break
            start = g[list(idx), np.arange(branch.n_free)]
            _, qb, cb = branch_newton(robot, tg[bad], branch, start, max_iter=max_iter, tol_mm=tol_mm, chain=chain)
            imp = cb < cost[bad]
            q[bad[imp]], cost[bad[imp]] = qb[imp], cb[imp]
            ok[bad[imp]] = np.sqrt(cb[imp]) < acc
    return q, ok
