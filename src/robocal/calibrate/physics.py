"""Physics beyond geometry: joint compliance under gravity and payload, and thermal growth.

A loaded arm bends: every joint yields by its compliance times the static
torque it carries. The torques come from the link masses and centres of mass
(a robot file's inertials, a URDF's ``<inertial>`` or a table) and from a
payload whose mass and centre of mass may change from sample to sample. A
warm arm grows: every length of the chain scales by ``1 + alpha (T - T0)``.
Neither is learned: given the masses, a payload never measured is predicted
from its mass alone, and a learned model only has to take what physics leaves.

Model (revolute joint ``i``; a prismatic joint's compliance is mm per N and
its "torque" the force along the axis)::

    tau_i(q)   = sum_j  m_j  g . Jv_i(c_j(q))  +  m_p g . Jv_i(c_p(q))     (N m)
    q_eff      = q + 1e-6 * k_i * tau_i                                   (k in urad / (N m))
    p          = FK(q_eff)  scaled about the robot base by 1 + 1e-6 * a * (T - T0)   (a in ppm / K)

with ``Jv_i(x)`` the velocity of point ``x`` per unit motion of joint ``i``,
``c_j`` the centre of mass of link ``j`` (the link moved by joint ``j``),
``c_p`` the payload's, and gravity along ``-z`` of the robot base frame by
default. The torques are evaluated on the nominal geometry (the geometric
errors change them by far less than the measurement noise), so the model is
linear in the compliances and, with ``refine_masses``, bilinear in
compliances and masses; the Jacobian columns are analytic
(``J_q,i(q_eff) tau_i`` for a compliance). Thermal growth is one coefficient
for the whole arm (every length grows alike: the tool position in the robot
base frame scales exactly), not one per link.

:class:`PhysicsRobot` wraps a kinematic robot (a :class:`SerialRobot` or a
:class:`ChainRobot`) and behaves like one whose parameter vector has the
physical parameters appended (group ``"compliance"``, ``"mass"``,
``"thermal"``), so :class:`~robocal.calibrate.GeometricCalibrator` identifies
them jointly with the geometry in the same least-squares problem and the
same identifiability test. Per-sample conditions (payload mass and centre of
mass, temperature) are bound with :meth:`PhysicsRobot.at`.

Without a mass table (``PhysicsRobot(..., lumped=True)``; what
``GeometricCalibrator(compliance=True)`` builds when no link masses are known):
the torque on joint ``i`` is linear in every loading link's mass and mass
moment, so ``c_i tau_i`` is linear in the products ``c_i m_k`` and
``c_i m_k r_k``; those products are identified as coefficients of known
functions of ``q`` (:func:`lumped_torque_basis`, reduced to a structurally
independent set by :func:`lumped_terms`), and the payload, whose mass is known
per sample, keeps ``c_i`` itself (identified where the payload varies; from one
payload ``c_i`` is merged with the lumped terms, and another payload is not
predicted: a payload is then just a heavier last link). See
:class:`PhysicsRobot` for the parameters and their units (lumped: urad / m and
urad).

Units: mm, rad, kg, N m, degrees Celsius (or kelvin: only differences to
``reference_temperature`` matter); compliance in urad / (N m) (prismatic: um / N),
thermal coefficient in ppm / K.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ModelFileError, ShapeError
from ..kinematics.robot_io import robot_from_dict as _robot_from_dict, robot_to_dict as _robot_to_dict

__all__ = ["GRAVITY", "PhysicsRobot", "gravity_torque_basis", "gravity_torques", "check_inertials",
           "check_payload", "check_temperature", "segment_inertials", "LUMPED_COMPONENTS", "lumped_torque_basis",
           "lumped_terms", "lumped_coefficients"]

#: standard gravity, m / s^2
GRAVITY = 9.80665

_C_SCALE = 1e-6  # compliance parameter unit: urad / (N m) -> rad / (N m)
_A_SCALE = 1e-6  # thermal parameter unit: ppm / K -> 1 / K


# ---------------------------------------------------------------------------------------- input checks
def check_inertials(inertials, n: int, name: str = "link_masses") -> np.ndarray:
    """Validate link inertials: (n,) masses (centres at the link frame origins) or (n, 4) rows ``mass, cx, cy, cz``.

    Parameters
    ----------
    inertials : array_like, shape (n,) or (n, 4)
        Mass (kg) of each link and its centre of mass in the link's own frame
        (mm; DH robots: DH frame ``i``; chains and URDFs: the frame moved by
        joint ``i``).
    n : int
        Number of joints.

    Returns
    -------
    ndarray, shape (n, 4)
    """
    a = np.asarray(inertials, dtype=float)
    if a.ndim == 1:
        a = np.column_stack([a, np.zeros((a.size, 3))]) if a.size == n else a
    if a.shape != (n, 4):
        raise ShapeError(f"{name} must have one row per link, (mass_kg,) or (mass_kg, cx_mm, cy_mm, cz_mm): "
                         f"shape ({n},) or ({n}, 4), got {np.shape(inertials)}.")
    if not np.all(np.isfinite(a)):
        bad = sorted({int(i) + 1 for i in np.argwhere(~np.isfinite(a))[:, 0]})
        raise DataError(f"{name} has non-finite values for link(s) {bad}; give finite masses (kg) and centres (mm).")
    if np.any(a[:, 0] < 0):
        bad = [int(i) + 1 for i in np.flatnonzero(a[:, 0] < 0)]
        raise DataError(f"{name}: negative mass for link(s) {bad} ({a[a[:, 0] < 0, 0].tolist()} kg); masses are "
                        "non-negative kilograms.")
    return a


def segment_inertials(robot, masses) -> np.ndarray:
    """Inertials with each link's mass at the middle of its DH segment (a table when only masses are known).

    Link ``i`` of a standard-DH robot runs from the origin of DH frame ``i - 1``
    to that of frame ``i``; in frame ``i`` its middle is
    ``-(a_i, d_i sin(alpha_i), d_i cos(alpha_i)) / 2``.

    Parameters
    ----------
    robot : SerialRobot
        Standard-DH robot.
    masses : array_like, shape (n,)
        Link masses, kg.

    Returns
    -------
    ndarray, shape (n, 4)
        ``mass, cx, cy, cz`` per link (kg, mm in DH frame i).
    """
    if getattr(robot, "convention", None) != "dh" or not hasattr(robot, "dh"):
        raise DataError("segment_inertials needs a standard-DH SerialRobot; for modified DH or a chain give each "
                        "link's centre of mass explicitly, (n, 4) rows mass, cx, cy, cz.")
    n = robot.n_joints
    m = np.asarray(masses, float)
    if m.shape != (n,):
        raise ShapeError(f"masses must have one value per link ({n}), got shape {m.shape}.")
    dh = np.asarray(robot.dh, float)
    d, a, al = dh[:, 1], dh[:, 2], dh[:, 3]
    return check_inertials(np.column_stack([m, -0.5 * a, -0.5 * d * np.sin(al), -0.5 * d * np.cos(al)]), n, "masses")


def _per_sample(values, M: int, name: str, what: str) -> np.ndarray:
    """A scalar or (M,) of finite numbers -> (M,); the error names the rows that are not finite."""
    a = np.asarray(values, dtype=float)
    if a.ndim == 0:
        a = np.full(M, float(a))
    if a.shape != (M,):
        raise ShapeError(f"{name} must be a scalar or one value per sample ({M}), got shape {a.shape}.")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise DataError(f"{name} has {bad.size} NaN or infinite value(s) in rows {bad[:8].tolist()}; give {what} "
                        "for every sample (drop or fill those rows).")
    return a


def check_payload(payload_kg, M: int, name: str = "payload_kg") -> np.ndarray:
    """Payload mass per sample: a scalar or (M,) of finite non-negative kg -> (M,)."""
    a = _per_sample(payload_kg, M, name, "the payload mass in kg")
    if np.any(a < 0):
        neg = np.flatnonzero(a < 0)
        raise DataError(f"{name} has {neg.size} negative value(s) in rows {neg[:8].tolist()}; a payload mass is "
                        "non-negative kg.")
    return a


def check_temperature(temperature, M: int, name: str = "temperature") -> np.ndarray:
    """Temperature per sample: a scalar or (M,) of finite values (deg C or K) -> (M,)."""
    return _per_sample(temperature, M, name, "a temperature")


def _check_point(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
        raise DataError(f"{name} must be a finite point (x, y, z) in mm, or one per sample (M, 3), got "
                        f"shape {np.shape(v)}.")
    return a


# ---------------------------------------------------------------------------------------- gravity torques
def _link_geometry(robot, q):
    """Joint axes and points, link frames and the flange frame of the nominal robot, in the robot base frame.

    Returns ``w, o`` (n, 3, M): joint axis directions and points on them; ``R, t``
    (n, 3, 3, M) / (n, 3, M): link frames (the frame moved by joint i); ``Rt, tt``:
    the tool frame (3, 3, M) / (3, M); ``rev`` (n,).
    """
    q = np.ascontiguousarray(q, dtype=float)
    M, n = q.shape
    if hasattr(robot, "chain"):  # general chain: frames of the compiled pass
        chain = robot.chain.replace(base=np.eye(4))
        cp = chain.forward(q)
        K = cp._K  # joints 1..n (P, 4, 3, M): x, y, z (= the joint axis), origin; then base, tool
        A = np.asarray(chain._align)  # (n, 3, 3) aligned <- user
        rev = np.asarray(chain.revolute, bool)
        w = np.stack([K[i][0, 2] for i in range(n)])
        o = np.stack([K[i][0, 3] for i in range(n)])
        R = np.empty((n, 3, 3, M))
        for i in range(n):
            Ki = K[i][0]  # (4, 3, M): columns of the aligned origin frame
            if rev[i]:
                c, s = np.cos(q[:, i]), np.sin(q[:, i])
                x = Ki[0] * c + Ki[1] * s
                y = Ki[1] * c - Ki[0] * s
            else:
                x, y = Ki[0], Ki[1]
            Ra = np.stack([x, y, Ki[2]], axis=1)  # (3 comps, 3 cols, M): world <- moved aligned frame
            R[i] = np.einsum("rcm,uc->rum", Ra, A[i])  # world <- user link frame (A^T maps user -> aligned)
        t = np.stack([K[i][0, 3] + (0.0 if rev[i] else K[i][0, 2] * q[:, i]) for i in range(n)])
        Kt = K[-1][0]
        Rt, tt = np.stack([Kt[0], Kt[1], Kt[2]], axis=1), Kt[3]
        return w, o, R, t, Rt, tt, rev
    from ..kinematics.serial import chain_frames

    conv = getattr(robot, "convention", "dh")
    rev = np.asarray(robot.revolute, bool)
    cf = chain_frames(q, np.asarray(robot.dh, float), convention=conv, revolute=rev, base=np.eye(4),
                      tool=np.zeros(3))
    ax = np.arange(n) if conv == "dh" else np.arange(1, n + 1)
    w, o = cf.Z[ax], cf.O[ax]
    R = np.stack([np.stack([cf.X[i + 1], cf.Y[i + 1], cf.Z[i + 1]], axis=1) for i in range(n)])
    t = cf.O[1:]
    Rt = np.stack([cf.X[n], cf.Y[n], cf.Z[n]], axis=1)
    tool = np.asarray(robot.tool, float).reshape(3)
    tt = cf.O[n] + np.einsum("rcm,c->rm", Rt, tool)
    return w, o, R, t, Rt, tt, rev


def _torque_per_kg(w, o, rev, x, g):
    """Torque (N m per kg; N per kg for prismatic) on every joint of a unit mass at world points ``x`` (3, M).

    ``x`` is carried by the joints ``0..k-1`` only: the caller zeroes the others.
    """
    r = (x[None] - o) * 1e-3  # (n, 3, M) m
    v = np.where(rev[:, None, None], np.cross(w, r, axis=1), w)  # point velocity per unit joint motion
    return np.einsum("r,nrm->mn", g, v)  # (M, n): g . Jv_i(x)


def gravity_torque_basis(robot, q, inertials, payload_com=None, gravity=None) -> tuple[np.ndarray, np.ndarray]:
    """Static gravity torques per kilogram of each link and of the payload.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        Nominal robot (its base transform is ignored: gravity is given in the
        robot base frame).
    q : ndarray, shape (M, n)
        Joint values, rad / mm.
    inertials : ndarray, shape (n, 4)
        :func:`check_inertials` output: the centres of mass (mm, link frame) are
        used; the masses are not (the basis is per kg).
    payload_com : array_like, shape (3,) or (M, 3), optional
        Payload centre of mass in the tool frame, mm (default the tool point).
    gravity : array_like, shape (3,), optional
        Gravity vector in the robot base frame, m / s^2; default ``(0, 0, -9.80665)``.

    Returns
    -------
    A : ndarray, shape (M, n, n)
        ``A[m, i, j]``: torque on joint ``i`` per kg of link ``j`` (N m / kg).
    P : ndarray, shape (M, n)
        Torque on each joint per kg of payload (N m / kg).
    """
    q = np.ascontiguousarray(q, dtype=float)
    M, n = q.shape
    g = np.array([0.0, 0.0, -GRAVITY]) if gravity is None else np.asarray(gravity, float).reshape(3)
    w, o, R, t, Rt, tt, rev = _link_geometry(robot, q)
    com = np.asarray(inertials, float)[:, 1:4]
    A = np.zeros((M, n, n))
    for j in range(n):
        x = t[j] + np.einsum("rcm,c->rm", R[j], com[j])  # (3, M) centre of link j
        tau = _torque_per_kg(w, o, rev, x, g)
        tau[:, j + 1:] = 0.0  # link j is moved by joints 0..j only
        A[:, :, j] = tau
    pc = np.zeros((1, 3)) if payload_com is None else _check_point(payload_com, "payload_com")
    xp = tt + np.einsum("rcm,mc->rm", Rt, np.broadcast_to(pc, (M, 3)))
    P = _torque_per_kg(w, o, rev, xp, g)
    return A, P


def gravity_torques(robot, q, inertials, payload_kg=0.0, payload_com=None, gravity=None) -> np.ndarray:
    """Static gravity torque on each joint, (M, n), N m (prismatic: N).

    See :func:`gravity_torque_basis`; ``payload_kg`` is a scalar or (M,).
    """
    q = np.ascontiguousarray(q, dtype=float)
    ine = check_inertials(inertials, q.shape[1])
    A, P = gravity_torque_basis(robot, q, ine, payload_com, gravity)
    return A @ ine[:, 0] + P * check_payload(payload_kg, q.shape[0])[:, None]


# ---------------------------------------------------------------------------------------- lumped compliance
#: the four basis components of each link in the lumped model: its mass at the link frame origin, and its
#: mass moment along the link frame's x, y and z axes
LUMPED_COMPONENTS = ("m", "mx", "my", "mz")


def lumped_torque_basis(robot, q, terms, gravity=None) -> np.ndarray:
    """Basis functions of the lumped gravity deflection, one column per term, (M, T).

    A link's point mass ``m`` at ``r`` (its link frame, m) loads joint ``j`` with
    ``tau_j = m g . (w_j x (t_k - o_j)) + g . (w_j x R_k mu)``, ``mu = m r``: linear in
    ``(m, mu_x, mu_y, mu_z)``. Divided by ``|g|``, the four functions of ``q`` are::

        "m":  ghat . (w_j x (t_k - o_j))   (m; prismatic joint j: ghat . w_j, dimensionless)
        "mx": ghat . (w_j x R_k e_x)       (dimensionless; 0 for a prismatic joint), "my", "mz" alike

    with ``ghat`` the unit gravity direction, ``w_j, o_j`` joint j's axis and a point
    on it, ``t_k, R_k`` the origin and axes of link k's frame (the frame moved by
    joint k), all in the robot base frame of the nominal geometry.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        Nominal robot (its base transform is ignored: gravity is given in the robot base frame).
    q : ndarray, shape (M, n)
        Joint values, rad / mm.
    terms : array_like of int, shape (T, 3)
        0-based ``(joint j, link k, component)`` rows, component an index into
        :data:`LUMPED_COMPONENTS`; ``k >= j`` (a link loads the joints before it).
    gravity : array_like, shape (3,), optional
        Gravity in the robot base frame, m / s^2; default ``(0, 0, -9.80665)``.

    Returns
    -------
    ndarray, shape (M, T)
    """
    q = np.ascontiguousarray(q, dtype=float)
    terms = np.asarray(terms, np.intp).reshape(-1, 3)
    g = np.array([0.0, 0.0, -GRAVITY]) if gravity is None else np.asarray(gravity, float).reshape(3)
    gn = float(np.linalg.norm(g))
    gh = g / gn if gn > 0 else g
    w, o, R, t, _, _, rev = _link_geometry(robot, q)
    F = np.zeros((q.shape[0], terms.shape[0]))
    for c, (j, k, a) in enumerate(terms):
        if k < j:
            continue  # link k is not moved by joint j: no load
        if a == 0:
            v = np.cross(w[j], (t[k] - o[j]) * 1e-3, axis=0) if rev[j] else w[j]
        elif rev[j]:
            v = np.cross(w[j], R[k][:, a - 1], axis=0)
        else:
            continue  # a force along a prismatic axis does not depend on where the mass sits
        F[:, c] = gh @ v
    return F


def _sample_range(robot, M: int, seed: int = 0) -> np.ndarray:
    """M joint values spread over the robot's limits (+-pi, 0..1000 mm where it has none), (M, n)."""
    n = robot.n_joints
    rev = np.asarray(robot.revolute, bool)
    lim = getattr(robot, "limits", None)
    lo = np.where(rev, -np.pi, 0.0)
    hi = np.where(rev, np.pi, 1000.0)
    if lim is not None:
        L = np.asarray(lim, float).reshape(n, 2)
        ok = np.isfinite(L).all(axis=1) & (L[:, 1] > L[:, 0])
        lo, hi = np.where(ok, L[:, 0], lo), np.where(ok, L[:, 1], hi)
    return lo + (hi - lo) * np.random.default_rng(seed).random((M, n))


def lumped_terms(robot, joints, gravity=None, *, rel_tol: float = 1e-8, n_samples: int = 400) -> np.ndarray:
    """The structurally independent lumped terms of the compliant ``joints``: (T, 3) rows (joint, link, component).

    For each joint ``j`` the candidates are the four components of every link
    ``k >= j`` (:func:`lumped_torque_basis`), in link order, ``m, mx, my, mz``;
    a candidate that is (numerically) a linear combination of the kept ones over
    the whole joint range is left out (a moment along a parallel joint axis, a
    vertical first axis's every term, a link rigidly attached to the previous
    one's frame). Which are left out follows that order; the functions kept span
    the same space. What the data at hand cannot see is the calibrator's
    identifiability test's to fix.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        Nominal robot.
    joints : sequence of int
        0-based compliant joints.
    gravity : array_like, shape (3,), optional
    rel_tol : float
        Relative tolerance of the rank test on the unit-norm functions.
    n_samples : int
        Joint configurations (deterministic, spread over the limits) on which the functions are compared.
    """
    n = robot.n_joints
    q = _sample_range(robot, n_samples)
    keep = []
    for j in sorted({int(i) for i in joints}):
        cand = np.array([(j, k, a) for k in range(j, n) for a in range(len(LUMPED_COMPONENTS))], np.intp)
        F = lumped_torque_basis(robot, q, cand, gravity)
        norms = np.linalg.norm(F, axis=0)
        scale = max(float(norms.max()), 1e-300)
        basis = np.zeros((q.shape[0], 0))
        for c in range(cand.shape[0]):
            if norms[c] <= 1e-12 * scale:
                continue
            v = F[:, c] / norms[c]
            r = v - basis @ (basis.T @ v)
            r = r - basis @ (basis.T @ r)
            rn = float(np.linalg.norm(r))
            if rn > rel_tol:
                basis = np.column_stack([basis, r / rn])
                keep.append(cand[c])
    return np.asarray(keep, np.intp).reshape(-1, 3)


def lumped_coefficients(inertials, terms, compliance_urad, gravity=None) -> np.ndarray:
    """The lumped coefficients a known model has: ``c_j |g| m_k`` (urad / m) and ``c_j |g| m_k r_ka`` (urad).

    For a full term set (every component of every loading link) the lumped
    deflection equals ``c_j tau_j`` of the links; a reduced set
    (:func:`lumped_terms`) spans the same functions with other coefficients.

    Parameters
    ----------
    inertials : array_like, shape (n, 4)
        Mass (kg) and centre of mass (mm, link frame) per link.
    terms : array_like of int, shape (T, 3)
    compliance_urad : array_like, shape (n,)
        Compliance per joint, urad / (N m) (prismatic: the model's per-N unit).
    gravity : array_like, shape (3,), optional

    Returns
    -------
    ndarray, shape (T,)
    """
    ine = np.asarray(inertials, float)
    g = GRAVITY if gravity is None else float(np.linalg.norm(np.asarray(gravity, float)))
    c = np.asarray(compliance_urad, float).reshape(-1)
    out = []
    for j, k, a in np.asarray(terms, np.intp).reshape(-1, 3):
        mom = ine[k, 0] if a == 0 else ine[k, 0] * ine[k, a] * 1e-3
        out.append(c[j] * g * mom)
    return np.asarray(out, float)


# ---------------------------------------------------------------------------------------- the robot wrapper
class _PhysicsPass:
    """One forward pass of a :class:`PhysicsRobot`: the base robot's pass at ``q_eff``, plus physics columns.

    Quacks like :class:`~robocal.kinematics.serial.ChainFrames` / the chain
    pass view for the measurement models: ``p`` (3, M), ``position``, ``R``,
    ``jacobian_t(columns, rows)``, ``jacobian_dot(u, columns)``.
    """

    __slots__ = ("_inner", "_robot", "_tau", "_theta", "_dT", "_origin", "p", "_JqT")

    def __init__(self, inner, robot, tau, theta, dT, origin):
        self._inner, self._robot, self._tau, self._theta = inner, robot, tau, theta
        self._dT, self._origin = dT, origin
        p = inner.p
        if robot._thermal and dT is not None:
            a = theta[robot._slice("thermal")][0] * _A_SCALE
            p = p + (a * dT)[None] * (p - origin[:, None])
        self.p = np.ascontiguousarray(p)
        self._JqT = {}

    @property
    def position(self) -> np.ndarray:
        return self.p.T

    @property
    def R(self):
        return self._inner.R

    def _joint_t(self, rows: str) -> np.ndarray:
        """Joint Jacobian at q_eff, (n, 3 or 6, M)."""
        if rows not in self._JqT:
            inner = self._inner
            if hasattr(inner, "joint_jacobian_t"):
                J = inner.joint_jacobian_t(rows)
            else:  # DH pass: a joint's column is its theta (revolute) or d (prismatic) column
                if rows != "position":
                    raise DataError("orientation rows need the general chain; use parameterization='chain'.")
                n = self._robot.n_joints
                rev = np.asarray(self._robot.revolute, bool)
                J = inner.jacobian_t(4 * np.arange(n) + np.where(rev, 0, 1))
            self._JqT[rows] = J
        return self._JqT[rows]

    def jacobian_t(self, columns=None, rows: str = "position") -> np.ndarray:
        rb = self._robot
        D0 = rb._D0
        cols = np.arange(rb.n_params) if columns is None else np.asarray(columns, np.intp).reshape(-1)
        nr = 3 if rows == "position" else 6
        M = self.p.shape[1]
        out = np.empty((cols.size, nr, M))
        geo = cols < D0
        if geo.any():
            gi = cols[geo]
            out[geo] = self._inner.jacobian_t(gi) if self._robot._dh_pass else self._inner.jacobian_t(gi, rows=rows)
        phys = np.flatnonzero(~geo)
        if phys.size:
            Jq = self._joint_t(rows)  # (n, nr, M)
            if self._robot._thermal and self._dT is not None:  # the joint motion's effect grows with the arm
                a = self._theta[self._robot._slice("thermal")][0] * _A_SCALE
                Jq = Jq.copy()
                Jq[:, :3] *= (1.0 + a * self._dT)[None, None]
            th = self._theta
            cidx = rb._compliant
            for j in phys:
                c = int(cols[j])
                kind, k = rb._phys_kind(c)
                if kind == "compliance":
                    i = cidx[k]
                    out[j] = Jq[i] * (self._tau[:, i] * _C_SCALE)[None]
                elif kind == "backlash":
                    i = rb._backlash[k]
                    out[j] = Jq[i] * (0.5 * _C_SCALE * rb._settle(self._tau)[:, i])[None]
                elif kind == "lumped":  # d q_eff_i / d b = 1e-6 f_b(q), i the term's joint
                    out[j] = Jq[rb.lumped_terms[k, 0]] * (_C_SCALE * rb._F[:, k])[None]
                elif kind == "mass":  # d q_eff_i / d m_k = (d q_eff_i / d tau_i) A[:, i, k]
                    coef = self._robot._A[:, :, k] * rb._dq_dtau(self._tau, th)  # (M, n)
                    out[j] = np.einsum("irm,mi->rm", Jq, coef)
                else:  # thermal: d p / d a = 1e-6 dT (p - origin)
                    out[j] = 0.0
                    if self._dT is not None:
                        out[j, :3] = _A_SCALE * self._dT[None] * (self._inner.p - self._origin[:, None])
        return out

    def jacobian_dot(self, u, columns=None) -> np.ndarray:
        return np.einsum("krm,rm->km", self.jacobian_t(columns), u)

    def joint_jacobian_t(self, rows: str = "position") -> np.ndarray:
        return self._joint_t(rows)


class PhysicsRobot:
    """A kinematic robot with joint compliance under gravity and payload, and thermal growth.

    The parameter vector is the base robot's (``robot.param_names()``) followed
    by ``compliance_<joint>`` (urad / (N m); um / N for a prismatic joint),
    ``backlash_<joint>`` (urad), with ``lumped`` the lumped coefficients
    ``lumped_<joint>_l<link>_<m|mx|my|mz>``, with ``refine_masses``
    ``mass_<link>`` (kg), and with ``thermal`` ``thermal_ppm_per_k``. Position
    and frames include the deflection; the per-sample conditions are bound
    with :meth:`at`.

    **Lumped model** (``lumped``; no mass table). The gravity torque on joint
    ``j`` is linear in each loading link's mass ``m_k`` and mass moment
    ``mu_k = m_k r_k`` (link frame), so the deflection ``c_j tau_j`` is linear in
    the products ``c_j m_k`` and ``c_j mu_k``::

        dq_j = 1e-6 [ k_j P_j(q) m_p  +  sum_k ( b_jk,m f_jk,m(q) + sum_a b_jk,a f_jk,a(q) ) ]

    with ``P_j`` the payload's torque per kg (its mass ``m_p`` known per
    sample), ``k_j`` the compliance ``compliance_<joint>`` (urad / (N m)), and
    the basis functions of :func:`lumped_torque_basis`. The coefficients and
    their units: ``lumped_<joint>_l<k>_m = k_j |g| m_k`` in urad / m (the
    deflection, urad, per metre of horizontal lever of link k's frame origin
    from joint j's axis; prismatic joint: nm), ``lumped_<joint>_l<k>_mx`` (``my``,
    ``mz``) ``= k_j |g| m_k r_k,x`` with ``r`` in m, in urad (the deflection
    link k's centre-of-mass offset along its frame's x axis makes at its
    worst). The payload term identifies ``k_j`` itself where the payload
    varies (two payloads or more in the data). From one payload it cannot:
    a payload rigidly held by the last link acts like a heavier last link,
    so ``k_j`` m_p P_j lies in the span of the lumped terms. The lumped terms
    come first in the parameter vector, so the identifiability test then
    fixes ``k_j`` (at 0) and names the terms it is merged with: the model
    reproduces that payload and predicts no change for another one (give a
    second payload, or the link masses, to predict one). ``lumped=True``
    keeps the terms that are structurally independent over the joint range
    (:func:`lumped_terms`); the calibrator's identifiability test fixes what
    the data do not see.

    Parameters
    ----------
    robot : SerialRobot or ChainRobot
        The kinematic model (its own parameters are the geometric ones).
    inertials : array_like, shape (n,) or (n, 4)
        Link masses (kg) and centres of mass (mm, link frame): see :func:`check_inertials`.
    compliance : sequence of int
        0-based joints whose compliance is modelled (joints whose torque is
        always zero, such as a vertical first axis, are kept and reported fixed
        by the identifiability test).
    thermal : bool
        Model thermal growth (one coefficient).
    refine_masses : bool
        Append the link masses as unknowns.
    payload_kg : float or None
        Default payload (kg) when :meth:`at` is not given one; None: a payload
        must be given whenever compliance is modelled.
    payload_com : array_like, shape (3,), optional
        Default payload centre of mass in the tool frame, mm (default the tool point).
    reference_temperature : float
        Temperature at which the geometry holds (deg C or K).
    gravity : array_like, shape (3,), optional
        Gravity in the robot base frame, m / s^2; default ``(0, 0, -9.80665)``.
    params : array_like, optional
        Physical parameter values (default compliance 0, masses from
        ``inertials``, thermal 0).
    lumped : bool or array_like of int (T, 3)
        The lumped model (no mass table): True for the structurally independent
        terms of the compliant joints (:func:`lumped_terms`), or the 0-based
        ``(joint, link, component)`` rows to use (component an index into
        :data:`LUMPED_COMPONENTS`). ``inertials`` may then be None (they are kept
        as given and do not enter the deflection); no backlash, no
        ``refine_masses``.
    """

    def __init__(self, robot, inertials=None, *, compliance=(), thermal=False, refine_masses=False, payload_kg=None,
                 payload_com=None, reference_temperature=20.0, gravity=None, params=None, backlash=(),
                 backlash_torque=None, lumped=False, _nominal=None, _conditions=None):
        self.robot = robot
        n = robot.n_joints
        chain = getattr(robot, "chain", None)
        mimic = chain is not None and chain.n_frames != n
        if (len(compliance) or len(backlash) or refine_masses) and (
                mimic or getattr(robot, "coupling", None) is not None):
            raise DataError(f"{getattr(robot, 'name', 'the robot')}: joint compliance, backlash and mass refinement "
                            f"are not modelled for a robot with {'mimic joints' if mimic else 'joint coupling'} (the "
                            "gravity torques act on the kinematic joints, the commands are controller joints); "
                            "calibrate without compliance / backlash (thermal growth works).")
        self.lumped = not (lumped is None or lumped is False)
        if inertials is None and not self.lumped:
            if len(compliance) or len(backlash) or refine_masses:
                raise DataError("compliance and backlash with a mass table need the link inertials ((n,) kg or "
                                "(n, 4) kg + centre of mass in mm); without them use lumped=True.")
        self.inertials = np.zeros((n, 4)) if inertials is None else check_inertials(inertials, n)
        self._compliant = np.asarray(sorted({int(i) for i in compliance}), np.intp)
        if self._compliant.size and (self._compliant.min() < 0 or self._compliant.max() >= n):
            raise DataError(f"compliance joints must be in 1..{n}, got {(self._compliant + 1).tolist()}.")
        self._backlash = np.asarray(sorted({int(i) for i in backlash}), np.intp)
        if self._backlash.size and (self._backlash.min() < 0 or self._backlash.max() >= n):
            raise DataError(f"backlash joints must be in 1..{n}, got {(self._backlash + 1).tolist()}.")
        bt = np.ones(n) if backlash_torque is None else np.asarray(backlash_torque, float).reshape(-1)
        if bt.shape != (n,) or not np.all(np.isfinite(bt)) or np.any(bt <= 0):
            raise DataError(f"backlash_torque must be {n} positive torques (N m), one per joint, got {bt.tolist()}.")
        self.backlash_torque = bt
        self._thermal = bool(thermal)
        self._refine = bool(refine_masses)
        if payload_kg is not None:
            check_payload(payload_kg, 1, "payload_kg")
        self.payload_kg = None if payload_kg is None else float(payload_kg)
        self.payload_com = np.zeros(3) if payload_com is None else _check_point(payload_com, "payload_com")[0]
        self.reference_temperature = float(reference_temperature)
        if not np.isfinite(self.reference_temperature):
            raise DataError(f"reference_temperature must be finite, got {reference_temperature}.")
        self.gravity = np.array([0.0, 0.0, -GRAVITY]) if gravity is None else np.asarray(gravity, float).reshape(3)
        self._nominal = robot if _nominal is None else _nominal  # torques are evaluated on this geometry
        self.lumped_terms = np.zeros((0, 3), np.intp)
        if self.lumped:
            if self._backlash.size:
                raise DataError("backlash settles to the side the gravity torque pushes, and a lumped compliance "
                                "model does not know the torques' signs: give the link masses (link_masses=..., "
                                "or 'mass'/'com' in the robot file) for backlash, or drop it.")
            if self._refine:
                raise DataError("refine_masses refines a mass table; the lumped model identifies compliance x mass "
                                "products directly: drop refine_masses (or give masses without lumped).")
            self.lumped_terms = (lumped_terms(self._nominal, self._compliant, self.gravity) if lumped is True
                                 else self._check_terms(lumped, n))
        self._lumped_S = np.zeros((self.lumped_terms.shape[0], n))  # term -> its joint (one-hot)
        self._lumped_S[np.arange(self.lumped_terms.shape[0]), self.lumped_terms[:, 0]] = 1.0
        self._D0 = int(robot.n_params)
        names = self._phys_names()
        self._n_phys = len(names)
        p = self.default_params() if params is None else np.asarray(params, float).reshape(-1)
        if p.shape != (self._n_phys,):
            raise ShapeError(f"physical parameters must have shape ({self._n_phys},) ({', '.join(names)}), got {p.shape}.")
        self.params = p
        self._conditions = _conditions or {}
        self._cache = None

    def _check_terms(self, terms, n: int) -> np.ndarray:
        comp = set(self._compliant.tolist())
        if isinstance(terms, np.ndarray) and terms.dtype.kind in "iu" and terms.ndim == 2 and terms.shape[1] == 3:
            j, k, a = terms.T  # a copy's terms: integers already
            if np.all((0 <= j) & (j <= k) & (k < n) & (0 <= a) & (a < len(LUMPED_COMPONENTS))) and \
                    all(int(v) in comp for v in np.unique(j)):
                return terms.astype(np.intp, copy=False)
        t = np.asarray(terms, dtype=object).reshape(-1, 3) if np.size(terms) else np.zeros((0, 3), object)
        rows = []
        for j, k, a in t:
            a = LUMPED_COMPONENTS.index(a) if isinstance(a, str) and a in LUMPED_COMPONENTS else a
            try:
                j, k, a = int(j), int(k), int(a)
            except (TypeError, ValueError):
                raise DataError(f"lumped terms are (joint, link, component) rows, component one of "
                                f"{LUMPED_COMPONENTS}; got {(j, k, a)!r}.") from None
            if not (0 <= j <= k < n and 0 <= a < len(LUMPED_COMPONENTS)) or j not in comp:
                raise DataError(f"lumped term (joint {j + 1}, link {k + 1}, component {a}) is not valid: the joint "
                                f"must be compliant ({(self._compliant + 1).tolist()}), the link at or beyond it "
                                f"(1..{n}), the component an index into {LUMPED_COMPONENTS}.")
            rows.append((j, k, a))
        return np.asarray(rows, np.intp).reshape(-1, 3)

    # ---------------------------------------------------------------- description
    def _joint_labels(self) -> list[str]:
        jn = getattr(getattr(self.robot, "chain", None), "joint_names", None)
        return list(jn) if jn is not None else [f"j{i + 1}" for i in range(self.robot.n_joints)]

    def _phys_names(self) -> list[str]:
        lab = self._joint_labels()
        # a lumped model lists its terms first: the identifiability test takes them before the payload's
        # compliances, so that a compliance the data cannot separate from them (one payload) is the one fixed
        names = [f"lumped_{lab[j]}_l{k + 1}_{LUMPED_COMPONENTS[a]}" for j, k, a in self.lumped_terms]
        names += [f"compliance_{lab[i]}" for i in self._compliant]
        names += [f"backlash_{lab[i]}" for i in self._backlash]
        if self._refine:
            names += [f"mass_link{j + 1}" for j in range(self.robot.n_joints)]
        if self._thermal:
            names.append("thermal_ppm_per_k")
        return names

    def _slice(self, group: str) -> slice:
        nc, nb, nl = self._compliant.size, self._backlash.size, self.lumped_terms.shape[0]
        nm = self.robot.n_joints if self._refine else 0
        a = nc + nb + nl
        s = {"lumped": slice(0, nl), "compliance": slice(nl, nl + nc), "backlash": slice(nl + nc, a),
             "mass": slice(a, a + nm), "thermal": slice(a + nm, a + nm + int(self._thermal))}
        return s[group]

    def _phys_kind(self, col: int) -> tuple[str, int]:
        k = col - self._D0
        for g in ("lumped", "compliance", "backlash", "mass", "thermal"):
            s = self._slice(g)
            if s.start <= k < s.stop:
                return g, k - s.start
        raise ShapeError(f"parameter column {col} is not a physical parameter.")

    def default_params(self) -> np.ndarray:
        """Compliance, backlash and lumped coefficients 0, masses from the inertials, thermal coefficient 0."""
        parts = [np.zeros(self._compliant.size + self._backlash.size + self.lumped_terms.shape[0])]
        if self._refine:
            parts.append(self.inertials[:, 0].copy())
        if self._thermal:
            parts.append(np.zeros(1))
        return np.concatenate(parts)

    @property
    def physical_names(self) -> list[str]:
        """Names of the physical parameters, in vector order."""
        return self._phys_names()

    @property
    def physical(self) -> dict:
        """Physical parameter name -> value (urad / (N m), urad, kg, ppm / K; lumped: urad / m and urad)."""
        return dict(zip(self._phys_names(), self.params.tolist()))

    @property
    def physical_units(self) -> dict:
        """Physical parameter name -> its unit (the layout's)."""
        lay = self.layout
        return dict(zip(lay.names[self._D0:], lay.units[self._D0:]))

    @property
    def model(self) -> str:
        """``"lumped"`` (compliance x mass products, no mass table) or ``"masses"`` (a mass table)."""
        return "lumped" if self.lumped else "masses"

    @property
    def has_compliance(self) -> bool:
        """Whether gravity torques enter the model (joint compliance or backlash): a payload is then needed."""
        return self._compliant.size > 0 or self._backlash.size > 0

    def _joint_deflection(self, tau, phys, F=None) -> np.ndarray:
        """``q_eff - q`` from the torques (M, n) and the physical parameters: compliance, lumped terms (their
        basis ``F`` (M, T)) and backlash."""
        dq = np.zeros(tau.shape)
        c = self._compliant
        dq[:, c] = tau[:, c] * (phys[self._slice("compliance")] * _C_SCALE)[None]
        if self.lumped_terms.shape[0]:
            dq += (F * (_C_SCALE * phys[self._slice("lumped")])[None]) @ self._lumped_S
        b = self._backlash
        if b.size:  # the joint settles half its backlash to the side its gravity torque pushes it
            dq[:, b] += 0.5 * _C_SCALE * phys[self._slice("backlash")][None] * self._settle(tau)[:, b]
        return dq

    def _dq_dtau(self, tau, phys) -> np.ndarray:
        """Derivative of each joint's deflection by its own torque, (M, n), rad / (N m)."""
        g = np.zeros(tau.shape)
        g[:, self._compliant] = (phys[self._slice("compliance")] * _C_SCALE)[None]
        b = self._backlash
        if b.size:
            t = self._settle(tau)[:, b]
            g[:, b] += 0.5 * _C_SCALE * phys[self._slice("backlash")][None] * (1.0 - t * t) / self.backlash_torque[b][None]
        return g

    def _settle(self, tau) -> np.ndarray:
        """Smooth sign of each joint's torque, (M, n): ``tanh(tau / backlash_torque)``."""
        return np.tanh(tau / self.backlash_torque[None])

    @property
    def masses(self) -> np.ndarray:
        """Link masses in use, kg (refined ones when identified; a lumped model: as given, unused)."""
        return self.params[self._slice("mass")].copy() if self._refine else self.inertials[:, 0].copy()

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @property
    def n_params(self) -> int:
        return self._D0 + self._n_phys

    def param_names(self) -> list[str]:
        return list(self.robot.param_names()) + self._phys_names()

    def param_vector(self) -> np.ndarray:
        return np.concatenate([self.robot.param_vector(), self.params])

    @property
    def layout(self):
        from ..kinematics.layout import ParamLayout, serial_layout

        lay = getattr(self.robot, "layout", None)
        lay = lay if lay is not None else serial_layout(self.robot)
        ent = []
        rev = np.asarray(self.robot.revolute, bool)
        for nm in self._phys_names():
            if nm.startswith("compliance_"):
                i = self._joint_labels().index(nm[len("compliance_"):])
                ent.append((nm, "compliance", "urad/Nm" if rev[i] else "um/N", 100.0))
            elif nm.startswith("backlash_"):
                ent.append((nm, "backlash", "urad", 1000.0))
            elif nm.startswith("lumped_"):  # group "compliance": a compliance x mass product
                j, _, a = self.lumped_terms[len(ent)]  # the lumped terms come first
                unit = ("urad/m" if a == 0 else "urad") if rev[j] else "nm"
                ent.append((nm, "compliance", unit, 1.0e4))
            elif nm.startswith("mass_"):
                ent.append((nm, "mass", "kg", 0.0))
            else:
                ent.append((nm, "thermal", "ppm/K", 50.0))
        return lay.concat(ParamLayout.from_entries(ent))

    def __getattr__(self, name):  # kinematic attributes (revolute, limits, dh, chain, name, ...) of the base robot
        if name.startswith("_") or name in ("robot",):
            raise AttributeError(name)
        return getattr(self.robot, name)

    def __repr__(self) -> str:
        return f"PhysicsRobot({getattr(self.robot, 'name', '')!r}, {', '.join(self._phys_names()) or 'no physics'})"

    # ---------------------------------------------------------------- derived robots
    def _copy(self, robot=None, params=None, conditions=None, backlash_torque=None) -> "PhysicsRobot":
        return PhysicsRobot(self.robot if robot is None else robot, self.inertials,
                            compliance=self._compliant, thermal=self._thermal, refine_masses=self._refine,
                            backlash=self._backlash, lumped=self.lumped_terms if self.lumped else False,
                            backlash_torque=self.backlash_torque if backlash_torque is None else backlash_torque,
                            payload_kg=self.payload_kg, payload_com=self.payload_com,
                            reference_temperature=self.reference_temperature, gravity=self.gravity,
                            params=self.params if params is None else params, _nominal=self._nominal,
                            _conditions=self._conditions if conditions is None else conditions)

    def with_backlash_torque(self, backlash_torque) -> "PhysicsRobot":
        """A copy whose backlash settles over ``backlash_torque`` (n,) N m (``tanh(tau / backlash_torque)``)."""
        return self._copy(backlash_torque=backlash_torque)

    def settling_over(self, q, fraction: float = 0.02) -> "PhysicsRobot":
        """A copy whose backlash settles over ``fraction`` of each joint's gravity-torque range at ``q`` (M, n)
        (1 N m for a joint without torque there); itself when it models no backlash. The calibrator's rule
        (:meth:`GeometricCalibrator.fit` on its data, :func:`robocal.calibrate.plan_poses` on its candidates)."""
        if not self._backlash.size:
            return self
        tau = np.abs(self.torques(q)).max(axis=0)
        return self.with_backlash_torque(np.where(tau > 0, fraction * tau, 1.0))

    def from_param_vector(self, p) -> "PhysicsRobot":
        p = np.asarray(p, float).reshape(-1)
        return self._copy(self.robot.from_param_vector(p[: self._D0]), p[self._D0:].copy())

    def replace(self, **changes) -> "PhysicsRobot":
        return self._copy(self.robot.replace(**changes))

    def geometric(self):
        """The kinematic robot alone (no deflection, no growth)."""
        return self.robot

    def at(self, *, payload_kg=None, payload_com=None, temperature=None) -> "PhysicsRobot":
        """This robot under given conditions (scalars or one value per sample).

        Parameters
        ----------
        payload_kg : float or array_like (M,), optional
            Payload mass, kg (default: the robot's fixed ``payload_kg``).
        payload_com : array_like (3,) or (M, 3), optional
            Payload centre of mass in the tool frame, mm.
        temperature : float or array_like (M,), optional
            Temperature (default: ``reference_temperature``).
        """
        cond = {}
        if payload_kg is not None:
            cond["payload_kg"] = np.asarray(payload_kg, float)
            check_payload(cond["payload_kg"], cond["payload_kg"].size if cond["payload_kg"].ndim else 1)
        if payload_com is not None:
            cond["payload_com"] = _check_point(payload_com, "payload_com")
        if temperature is not None:
            t = np.asarray(temperature, float)
            check_temperature(t, t.size if t.ndim else 1)
            cond["temperature"] = t
        return self._copy(conditions=cond)

    # ---------------------------------------------------------------- physics
    def conditions_for(self, M: int):
        """The bound conditions for M samples: payload (M,) kg, payload centre (1 or M, 3) mm, temperature
        rise (M,) K or None; raises :class:`DataError` where a payload is needed and none is known."""
        return self._conditions_for(M)

    def _conditions_for(self, M: int):
        c = self._conditions
        if self.has_compliance:
            if "payload_kg" in c:
                mp = check_payload(c["payload_kg"], M)
            elif self.payload_kg is not None:
                mp = np.full(M, self.payload_kg)
            else:
                raise DataError("this model has joint compliance and no fixed payload: give the payload mass per "
                                "sample (payload_kg=..., kg; a scalar for one payload) or fit with a fixed "
                                "payload_kg; 0 for none.")
        else:
            mp = np.zeros(M)
        pc = c.get("payload_com", self.payload_com[None])
        if pc.shape[0] not in (1, M):
            raise ShapeError(f"payload_com has {pc.shape[0]} rows for {M} samples; give one (3,) point or (M, 3).")
        dT = None
        if self._thermal:
            T = check_temperature(c["temperature"], M) if "temperature" in c else np.full(M, self.reference_temperature)
            dT = T - self.reference_temperature
        return mp, pc, dT

    def _basis(self, q):
        """Gravity basis of q (cached on the joint values and the payload centre; with the lumped basis)."""
        mp, pc, dT = self._conditions_for(q.shape[0])
        key = (q.shape, q.tobytes(), pc.tobytes())
        if self._cache is None or self._cache[0] != key:
            A, P = gravity_torque_basis(self._nominal, q, self.inertials, pc, self.gravity)
            F = lumped_torque_basis(self._nominal, q, self.lumped_terms, self.gravity) if self.lumped else None
            self._cache = (key, A, P, F)
        _, A, P, _ = self._cache
        return A, P, mp, dT

    def _torques_from(self, A, P, mp) -> np.ndarray:
        return P * mp[:, None] if self.lumped else A @ self.masses + P * mp[:, None]

    def torques(self, q) -> np.ndarray:
        """Gravity torques under the bound conditions, (M, n), N m (a lumped model: the payload's alone, the
        links' being merged with the compliances)."""
        q = np.ascontiguousarray(q, dtype=float)
        if not self.has_compliance:
            return np.zeros(q.shape)
        A, P, mp, _ = self._basis(q)
        return self._torques_from(A, P, mp)

    def deflection(self, q, params=None) -> np.ndarray:
        """Joint deflection ``q_eff - q``, (M, n), rad / mm."""
        q = np.ascontiguousarray(q, dtype=float)
        rb = self if params is None else self.from_param_vector(params)
        if not rb.has_compliance:
            return np.zeros(q.shape)
        rb._cache = self._cache
        tau = rb.torques(q)
        self._cache = rb._cache
        return rb._joint_deflection(tau, rb.params, rb._cache[3] if rb.lumped else None)

    def _split(self, params):
        p = self.param_vector() if params is None else np.asarray(params, float).reshape(-1)
        return p[: self._D0], p[self._D0:]

    def chain_frames(self, q, params=None, *, on_limits: str = "ignore", check: bool = True):
        """One forward pass at ``q + deflection`` with the physical Jacobian columns."""
        q = np.ascontiguousarray(q, dtype=float)
        geo, phys = self._split(params)
        rb = self if params is None else self._copy(params=phys)
        rb._cache = self._cache
        A = P = mp = dT = F = None
        tau = None
        if rb.has_compliance:
            A, P, mp, dT = rb._basis(q)
            tau = rb._torques_from(A, P, mp)
            F = rb._cache[3]
        elif rb._thermal:
            dT = rb._conditions_for(q.shape[0])[2]
        self._cache = rb._cache
        dq = np.zeros(q.shape) if tau is None else rb._joint_deflection(tau, phys, F)
        rb._A, rb._F = A, F
        inner = self.robot.chain_frames(q + dq, geo, on_limits=on_limits, check=check)
        rb._dh_pass = not hasattr(inner, "joint_jacobian_t")
        origin = None
        if rb._thermal:  # world position of the robot base origin, the centre of the growth
            origin = inner.base_t if rb._dh_pass else inner._pass._K[-2][0, 3, :, 0]
        return _PhysicsPass(inner, rb, tau, phys, dT, origin)

    # ---------------------------------------------------------------- kinematics with physics
    def position(self, q, params=None) -> np.ndarray:
        """Tool positions with deflection and growth, (M, 3), mm."""
        return self.chain_frames(q, params, check=False).position.copy()

    def fk(self, q, params=None) -> np.ndarray:
        """Tool frames with deflection and growth, (M, 4, 4)."""
        q = np.ascontiguousarray(q, dtype=float)
        geo, _ = self._split(params)
        T = np.array(self.robot.fk(q + self.deflection(q, params), geo), float)
        T[..., :3, 3] = self.position(q, params)
        return T

    def position_from_params(self, q, params) -> np.ndarray:
        """Tool positions for a population of full parameter vectors (P, K) -> (P, M, 3), mm.

        Each set deflects the joints differently, so the sets are evaluated one
        by one (the gravity basis is shared).
        """
        P = np.atleast_2d(np.asarray(params, float))
        return np.stack([self.position(q, p) for p in P])

    def fk_from_params(self, q, params) -> np.ndarray:
        """Tool frames for a population of full parameter vectors (P, K) -> (P, M, 4, 4)."""
        P = np.atleast_2d(np.asarray(params, float))
        return np.stack([self.fk(q, p) for p in P])

    def joint_jacobian(self, q, rows: str = "position") -> np.ndarray:
        """Joint Jacobian of the base robot at the deflected joint values (the torque's own
        dependence on q is neglected, as in the closed-loop correction), (M, 3 or 6, n)."""
        cf = self.chain_frames(q, check=False)
        return np.ascontiguousarray(cf.joint_jacobian_t(rows).transpose(2, 1, 0))

    def param_jacobian(self, q, rows: str = "position") -> np.ndarray:
        """d(tool position)/d(all parameters), (M, 3, K)."""
        cf = self.chain_frames(q, check=False)
        return cf.jacobian_t(None, rows=rows).transpose(2, 1, 0)

    # ---------------------------------------------------------------- persistence
    def to_dict(self) -> dict:
        return {"type": "physics", "robot": _robot_to_dict(self.robot), "nominal": _robot_to_dict(self._nominal),
                "inertials": self.inertials.tolist(), "compliance_joints": (self._compliant + 1).tolist(),
                "backlash_joints": (self._backlash + 1).tolist(), "backlash_torque_nm": self.backlash_torque.tolist(),
                "thermal": self._thermal, "refine_masses": self._refine, "payload_kg": self.payload_kg,
                "lumped_terms": ([[int(j) + 1, int(k) + 1, LUMPED_COMPONENTS[a]] for j, k, a in self.lumped_terms]
                                 if self.lumped else None),
                "payload_com_mm": self.payload_com.tolist(), "reference_temperature": self.reference_temperature,
                "gravity": self.gravity.tolist(), "params": self.params.tolist(),
                "param_names": self._phys_names()}

    @classmethod
    def from_dict(cls, d: dict) -> "PhysicsRobot":
        try:
            lt = d.get("lumped_terms")
            lumped = False if lt is None else [(int(j) - 1, int(k) - 1, LUMPED_COMPONENTS.index(a)) for j, k, a in lt]
            r = cls(_robot_from_dict(d["robot"]), np.asarray(d["inertials"], float), lumped=lumped,
                    compliance=[int(i) - 1 for i in d["compliance_joints"]], thermal=bool(d["thermal"]),
                    backlash=[int(i) - 1 for i in d.get("backlash_joints", [])],
                    backlash_torque=d.get("backlash_torque_nm"),
                    refine_masses=bool(d["refine_masses"]), payload_kg=d.get("payload_kg"),
                    payload_com=d.get("payload_com_mm"), reference_temperature=float(d["reference_temperature"]),
                    gravity=d.get("gravity"), params=np.asarray(d["params"], float),
                    _nominal=_robot_from_dict(d["nominal"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"physics robot description is incomplete or corrupt ({type(exc).__name__}: {exc}); "
                                 "refit and save again.") from None
        return r


def model_robot_to_dict(r) -> dict:
    """A calibration's model robot as a JSON-able dict: a :class:`PhysicsRobot` or a kinematic robot
    (:func:`robocal.kinematics.robot_io.robot_to_dict`)."""
    return r.to_dict() if isinstance(r, PhysicsRobot) else _robot_to_dict(r)


def model_robot_from_dict(d: dict):
    """Inverse of :func:`model_robot_to_dict`."""
    return PhysicsRobot.from_dict(d) if d.get("type") == "physics" else _robot_from_dict(d)
