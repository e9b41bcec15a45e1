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

Units: mm, rad, kg, N m, degrees Celsius (or kelvin: only differences to
``reference_temperature`` matter); compliance in urad / (N m) (prismatic: um / N),
thermal coefficient in ppm / K.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, ModelFileError, ShapeError
from ..kinematics.robot_io import robot_from_dict as _robot_from_dict, robot_to_dict as _robot_to_dict

__all__ = ["GRAVITY", "PhysicsRobot", "gravity_torque_basis", "gravity_torques", "check_inertials",
           "check_payload", "check_temperature", "segment_inertials"]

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
    with ``refine_masses`` ``mass_<link>`` (kg), and with ``thermal``
    ``thermal_ppm_per_k``. Position and frames include the deflection; the
    per-sample conditions are bound with :meth:`at`.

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
    """

    def __init__(self, robot, inertials, *, compliance=(), thermal=False, refine_masses=False, payload_kg=None,
                 payload_com=None, reference_temperature=20.0, gravity=None, params=None, backlash=(),
                 backlash_torque=None, _nominal=None, _conditions=None):
        self.robot = robot
        n = robot.n_joints
        self.inertials = check_inertials(inertials, n)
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
        self._D0 = int(robot.n_params)
        names = self._phys_names()
        self._n_phys = len(names)
        p = self.default_params() if params is None else np.asarray(params, float).reshape(-1)
        if p.shape != (self._n_phys,):
            raise ShapeError(f"physical parameters must have shape ({self._n_phys},) ({', '.join(names)}), got {p.shape}.")
        self.params = p
        self._conditions = _conditions or {}
        self._cache = None

    # ---------------------------------------------------------------- description
    def _joint_labels(self) -> list[str]:
        jn = getattr(getattr(self.robot, "chain", None), "joint_names", None)
        return list(jn) if jn is not None else [f"j{i + 1}" for i in range(self.robot.n_joints)]

    def _phys_names(self) -> list[str]:
        lab = self._joint_labels()
        names = [f"compliance_{lab[i]}" for i in self._compliant]
        names += [f"backlash_{lab[i]}" for i in self._backlash]
        if self._refine:
            names += [f"mass_link{j + 1}" for j in range(self.robot.n_joints)]
        if self._thermal:
            names.append("thermal_ppm_per_k")
        return names

    def _slice(self, group: str) -> slice:
        nc, nb = self._compliant.size, self._backlash.size
        nm = self.robot.n_joints if self._refine else 0
        s = {"compliance": slice(0, nc), "backlash": slice(nc, nc + nb), "mass": slice(nc + nb, nc + nb + nm),
             "thermal": slice(nc + nb + nm, nc + nb + nm + int(self._thermal))}
        return s[group]

    def _phys_kind(self, col: int) -> tuple[str, int]:
        k = col - self._D0
        for g in ("compliance", "backlash", "mass", "thermal"):
            s = self._slice(g)
            if s.start <= k < s.stop:
                return g, k - s.start
        raise ShapeError(f"parameter column {col} is not a physical parameter.")

    def default_params(self) -> np.ndarray:
        """Compliance 0, masses from the inertials, thermal coefficient 0."""
        parts = [np.zeros(self._compliant.size + self._backlash.size)]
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
        """Physical parameter name -> value (urad / (N m), kg, ppm / K)."""
        return dict(zip(self._phys_names(), self.params.tolist()))

    @property
    def has_compliance(self) -> bool:
        """Whether gravity torques enter the model (joint compliance or backlash): a payload is then needed."""
        return self._compliant.size > 0 or self._backlash.size > 0

    def _joint_deflection(self, tau, phys) -> np.ndarray:
        """``q_eff - q`` from the torques (M, n) and the physical parameters: compliance and backlash."""
        dq = np.zeros(tau.shape)
        c = self._compliant
        dq[:, c] = tau[:, c] * (phys[self._slice("compliance")] * _C_SCALE)[None]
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
        """Link masses in use, kg (refined ones when identified)."""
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
                            backlash=self._backlash,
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
        """Gravity basis of q (cached on the joint values and the payload centre)."""
        mp, pc, dT = self._conditions_for(q.shape[0])
        key = (q.shape, q.tobytes(), pc.tobytes())
        if self._cache is None or self._cache[0] != key:
            A, P = gravity_torque_basis(self._nominal, q, self.inertials, pc, self.gravity)
            self._cache = (key, A, P)
        _, A, P = self._cache
        return A, P, mp, dT

    def torques(self, q) -> np.ndarray:
        """Gravity torques under the bound conditions, (M, n), N m."""
        q = np.ascontiguousarray(q, dtype=float)
        if not self.has_compliance:
            return np.zeros(q.shape)
        A, P, mp, _ = self._basis(q)
        return A @ self.masses + P * mp[:, None]

    def deflection(self, q, params=None) -> np.ndarray:
        """Joint deflection ``q_eff - q``, (M, n), rad / mm."""
        q = np.ascontiguousarray(q, dtype=float)
        rb = self if params is None else self.from_param_vector(params)
        if not rb.has_compliance:
            return np.zeros(q.shape)
        rb._cache = self._cache
        tau = rb.torques(q)
        self._cache = rb._cache
        return rb._joint_deflection(tau, rb.params)

    def _split(self, params):
        p = self.param_vector() if params is None else np.asarray(params, float).reshape(-1)
        return p[: self._D0], p[self._D0:]

    def chain_frames(self, q, params=None, *, on_limits: str = "ignore", check: bool = True):
        """One forward pass at ``q + deflection`` with the physical Jacobian columns."""
        q = np.ascontiguousarray(q, dtype=float)
        geo, phys = self._split(params)
        rb = self if params is None else self._copy(params=phys)
        rb._cache = self._cache
        A = P = mp = dT = None
        tau = None
        if rb.has_compliance:
            A, P, mp, dT = rb._basis(q)
            tau = A @ rb.masses + P * mp[:, None]
        elif rb._thermal:
            dT = rb._conditions_for(q.shape[0])[2]
        self._cache = rb._cache
        dq = np.zeros(q.shape) if tau is None else rb._joint_deflection(tau, phys)
        rb._A = A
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
                "payload_com_mm": self.payload_com.tolist(), "reference_temperature": self.reference_temperature,
                "gravity": self.gravity.tolist(), "params": self.params.tolist(),
                "param_names": self._phys_names()}

    @classmethod
    def from_dict(cls, d: dict) -> "PhysicsRobot":
        try:
            r = cls(_robot_from_dict(d["robot"]), np.asarray(d["inertials"], float),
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
