"""Digital twin of a serial robot: geometric errors, non-geometric effects, measurement noise.

The true robot is the nominal one plus DH errors drawn uniformly in given
ranges. On top of the geometry the twin models:

* joint compliance under gravity and payload: each joint yields by
  ``compliance * torque`` (rad per N m), the gravity torque of point link masses
  (on the segment between consecutive joint frame origins, at ``com_fraction``
  of the way: the middle by default) and of the payload (at the tool point plus
  ``payload_com_mm`` in the flange frame), so errors grow with load and with reach;
* backlash: each joint settles ``backlash / 2`` to the side its gravity torque
  pushes it (a smooth ``tanh`` of the torque), a deterministic lost motion;
* thermal growth: every length of the arm grows by ``thermal_coef * dT``, which
  scales the tool position in the base frame by ``1 + thermal_coef * dT``
  exactly; ``dT`` may differ per sample (a warm-up ramp);
* per-session additive offsets of a distance sensor (re-zeroed cable), and
* Gaussian measurement noise of ``noise_mm`` per measured coordinate.

Units: mm, radians, kg, N m, kelvin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from ..validation import check_joints, check_seed

__all__ = ["TwinRobot", "make_twin", "GRAVITY"]

GRAVITY = 9.80665  # m / s^2


def _vec(x, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise DataError(f"{name} must be a scalar or have one value per joint ({n}), got shape {a.shape}.")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise DataError(f"{name} must be finite and non-negative, got {a.tolist()}.")
    return a


@dataclass
class TwinRobot:
    """A simulated robot and measurement setup with known truth.

    Attributes
    ----------
    nominal : SerialRobot
        What the controller believes (base identity for the measurement frame).
    true : SerialRobot
        Nominal DH plus errors; its ``base`` is the instrument <- robot-base
        transform (``"position"``) and its ``tool`` the true tool offset.
    measurement : str
        ``"position"``, ``"distance"`` or ``"base_position"``.
    pd : ndarray, shape (3,)
        Fixed point of the distance sensor in the robot base frame, mm.
    compliance : ndarray, shape (n,)
        Joint compliance, rad / (N m).
    backlash : ndarray, shape (n,)
        Full backlash per joint, rad.
    link_mass_kg : ndarray, shape (n,)
        Point mass of each link, kg.
    com_fraction : ndarray, shape (n,)
        Where each link's point mass sits on the segment from its joint frame
        origin to the next (0.5: the middle).
    payload_com_mm : ndarray, shape (3,)
        Payload centre of mass relative to the tool point, in the flange frame, mm.
    payload_kg : float
        Default payload at the tool point, kg.
    thermal : float
        Default temperature rise, K.
    thermal_coef : float
        Linear expansion coefficient of the arm, 1 / K.
    noise_mm : float
        Standard deviation of the measurement noise per coordinate, mm.
    session_offset_mm : float
        Standard deviation of the per-session offsets of a distance sensor, mm.
    dh_errors : ndarray, shape (n, 4)
        True minus nominal DH (rad, mm).
    seed : int or None
        Seed the errors were drawn with.
    """

    nominal: object
    true: object
    measurement: str = "position"
    pd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    compliance: np.ndarray | None = None
    backlash: np.ndarray | None = None
    link_mass_kg: np.ndarray | None = None
    payload_kg: float = 0.0
    thermal: float = 0.0
    thermal_coef: float = 1.2e-5
    noise_mm: float = 0.02
    session_offset_mm: float = 0.0
    dh_errors: np.ndarray | None = None
    seed: int | None = None
    backlash_torque_nm: float = 0.5
    com_fraction: np.ndarray | None = None
    payload_com_mm: np.ndarray | None = None

    def __post_init__(self):
        n = self.nominal.n_joints
        self.com_fraction = _vec(0.5 if self.com_fraction is None else self.com_fraction, n, "com_fraction")
        pc = np.zeros(3) if self.payload_com_mm is None else np.asarray(self.payload_com_mm, float)
        if pc.shape != (3,) or not np.all(np.isfinite(pc)):
            raise DataError(f"payload_com_mm must be a finite (x, y, z) offset in mm, got {pc.tolist()}.")
        self.payload_com_mm = pc
        self.compliance = _vec(0.0 if self.compliance is None else self.compliance, n, "compliance")
        self.backlash = _vec(0.0 if self.backlash is None else self.backlash, n, "backlash")
        self.link_mass_kg = _vec(_default_masses(n) if self.link_mass_kg is None else self.link_mass_kg, n, "link_mass_kg")
        if self.measurement not in ("position", "distance", "base_position"):
            raise DataError(f"unknown measurement {self.measurement!r}; choose position, distance or base_position.")

    # ------------------------------------------------------------------ physics
    def _kinematic(self, q: np.ndarray) -> np.ndarray:
        """Kinematic joints of commanded (controller) joints: ``q @ coupling.T`` (q itself without coupling)."""
        C = getattr(self.true, "coupling", None)
        return q if C is None else q @ np.asarray(C, float).T

    def _uncoupled(self, **changes):
        """The true robot with ``changes``, taking kinematic joints (coupling dropped)."""
        if getattr(self.true, "coupling", None) is not None:
            changes["coupling"] = None
        return self.true.replace(**changes)

    def _joint_frames(self, q: np.ndarray) -> np.ndarray:
        """Frames 0..n of the true robot in its base frame (no base, no tool) at kinematic joints q; (n + 1, M, 4, 4)."""
        rb = self._uncoupled(base=np.eye(4), tool=np.zeros(3))
        M = q.shape[0]
        out = np.empty((rb.n_joints + 1, M, 4, 4))
        out[0] = np.eye(4)
        for k in range(1, rb.n_joints + 1):
            sub = rb.replace(dh=rb.dh[:k], joint_types=rb.joint_types[:k], limits=rb.limits[:k])
            out[k] = sub.fk(q[:, :k])
        return out

    def gravity_torques(self, q, payload_kg: float | None = None) -> np.ndarray:
        """Static gravity torque on each joint, N m; (M, n).

        Gravity acts along -z of the robot base frame. Link ``i`` is a point
        mass on the segment between its joint frame origins (``com_fraction``
        of the way); the payload sits at the tool point plus ``payload_com_mm``
        (flange frame).
        """
        q = check_joints(q, self.nominal.n_joints, "q", self.nominal.revolute, getattr(self.nominal, "limits", None))
        q = self._kinematic(q)  # gravity acts on the kinematic joints
        payload = self.payload_kg if payload_kg is None else float(payload_kg)
        F = self._joint_frames(q)  # (n+1, M, 4, 4)
        n = self.nominal.n_joints
        org = F[:, :, :3, 3]  # (n+1, M, 3) in mm
        mdh = getattr(self.true, "convention", "dh") == "mdh"
        # joint j axis (0-based): DH -> z of frame j; MDH -> z of frame j+1
        ax_idx = np.arange(1, n + 1) if mdh else np.arange(n)
        axes = F[ax_idx, :, :3, 2]  # (n, M, 3)
        aorg = org[ax_idx]
        f = self.com_fraction[:, None, None]
        mids = (1.0 - f) * org[:-1] + f * org[1:]  # (n, M, 3) link i point mass
        tool_pt = self._uncoupled(base=np.eye(4), tool=np.asarray(self.true.tool, float) + self.payload_com_mm).position(q)
        g = np.array([0.0, 0.0, -GRAVITY])
        tau = np.zeros((q.shape[0], n))
        for j in range(n):  # loop over joints, vectorised over samples
            Fm = (self.link_mass_kg[j:, None, None] * g)  # (n-j, 1, 3) N
            r = (mids[j:] - aorg[j][None]) * 1e-3  # m
            mom = np.cross(r, np.broadcast_to(Fm, r.shape)).sum(axis=0)
            rp = (tool_pt - aorg[j]) * 1e-3
            mom = mom + np.cross(rp, payload * g)
            tau[:, j] = np.einsum("mi,mi->m", mom, axes[j])
        tau[:, ~self.nominal.revolute] = 0.0
        return tau

    def joint_deviation(self, q, payload_kg: float | None = None) -> np.ndarray:
        """Compliance plus backlash joint deviation of the kinematic joints, rad; (M, n)."""
        tau = self.gravity_torques(q, payload_kg)
        dq = self.compliance * tau + 0.5 * self.backlash * np.tanh(tau / self.backlash_torque_nm)
        dq[:, ~self.nominal.revolute] = 0.0
        return dq

    def base_frame_positions(self, q, *, payload_kg: float | None = None, temperature=None) -> np.ndarray:
        """True tool positions in the robot base frame, mm; (M, 3)."""
        q = check_joints(q, self.nominal.n_joints, "q", self.nominal.revolute, getattr(self.nominal, "limits", None))
        qe = self._kinematic(q) + self.joint_deviation(q, payload_kg)
        p = self._uncoupled(base=np.eye(4)).position(qe)
        dT = self.thermal if temperature is None else np.asarray(temperature, float)
        scale = 1.0 + self.thermal_coef * np.broadcast_to(dT, (q.shape[0],))
        return p * scale[:, None]

    def true_values(self, q, *, payload_kg: float | None = None, temperature=None, groups=None,
                    session_offsets: dict | None = None) -> np.ndarray:
        """Noise-free measured values: (M, 3) positions or (M,) distances (mm)."""
        p = self.base_frame_positions(q, payload_kg=payload_kg, temperature=temperature)
        if self.measurement == "base_position":
            return p
        if self.measurement == "position":
            B = np.asarray(self.true.base, float)
            return p @ B[:3, :3].T + B[:3, 3]
        L = np.linalg.norm(p - self.pd, axis=1)
        if groups is not None and session_offsets:
            L = L + np.array([session_offsets.get(_lab(g), 0.0) for g in np.asarray(groups)])
        return L

    def session_offsets(self, groups, seed=None) -> dict:
        """Draw one distance-sensor offset per session label, N(0, session_offset_mm); label -> mm."""
        rng = check_seed(seed)
        labels = list(dict.fromkeys(_lab(g) for g in np.asarray(groups).tolist()))
        return {lab: float(rng.normal(0.0, self.session_offset_mm)) if self.session_offset_mm > 0 else 0.0
                for lab in labels}

    def measure(self, q, *, seed=None, payload_kg: float | None = None, temperature=None, groups=None,
                session_offsets: dict | None = None, return_noise: bool = False):
        """Simulated measurements with noise.

        Parameters
        ----------
        q : array_like, shape (M, n)
            Commanded joint values.
        seed : int, Generator or None
            Seed of the noise (and of the session offsets when drawn here).
        payload_kg, temperature : optional
            Override the twin's payload (kg) and temperature rise (K; scalar or (M,)).
        groups : array_like, shape (M,), optional
            Session labels (distance sensor offsets).
        session_offsets : dict, optional
            Offsets per label; drawn from ``session_offset_mm`` when omitted.
        return_noise : bool
            Also return the noise that was added.

        Returns
        -------
        y : ndarray, shape (M, 3) or (M,)
        noise : ndarray, same shape (only with ``return_noise``)
        """
        rng = check_seed(seed)
        if groups is not None and session_offsets is None and self.measurement == "distance":
            session_offsets = self.session_offsets(groups, rng)
        y = self.true_values(q, payload_kg=payload_kg, temperature=temperature, groups=groups,
                             session_offsets=session_offsets)
        noise = rng.normal(0.0, self.noise_mm, size=y.shape) if self.noise_mm > 0 else np.zeros(y.shape)
        return (y + noise, noise) if return_noise else y + noise

    # ------------------------------------------------------------------ truth
    def new_session(self, *, base_pose=None, pd=None) -> "TwinRobot":
        """The same robot measured in a new session: the instrument moved or the sensor re-mounted.

        The robot itself (geometry, compliance, backlash, noise) is unchanged.

        Parameters
        ----------
        base_pose : array_like, shape (6,), optional
            New instrument <- robot-base pose ``(x, y, z mm, rx, ry, rz rad)``
            (``"position"``: a moved tracker, or a relocated robot).
        pd : array_like, shape (3,), optional
            New fixed point of the distance sensor in the robot base frame, mm.

        Returns
        -------
        TwinRobot
        """
        from dataclasses import replace as _replace

        from ..kinematics.frames import pose_to_matrix

        true = self.true
        if base_pose is not None:
            bp = np.asarray(base_pose, float)
            if bp.shape != (6,) or not np.all(np.isfinite(bp)):
                raise DataError(f"base_pose must be a finite (x, y, z, rx, ry, rz), shape (6,), got {bp.tolist()}.")
            if self.measurement != "position":
                raise DataError(f"base_pose moves an instrument frame, which a {self.measurement!r} twin does not "
                                "have; use pd for a distance sensor.")
            true = true.replace(base=pose_to_matrix(bp))
        new_pd = self.pd
        if pd is not None:
            new_pd = np.asarray(pd, float)
            if new_pd.shape != (3,) or not np.all(np.isfinite(new_pd)):
                raise DataError(f"pd must be a finite point (x, y, z) in mm, got {new_pd.tolist()}.")
        return _replace(self, true=true, pd=new_pd, compliance=self.compliance, backlash=self.backlash,
                        link_mass_kg=self.link_mass_kg, com_fraction=self.com_fraction,
                        payload_com_mm=self.payload_com_mm)

    def truth(self) -> dict:
        """JSON-able description of the true robot and effects."""
        from ..kinematics.frames import matrix_to_pose

        return {
            "robot": getattr(self.nominal, "name", ""),
            "convention": getattr(self.nominal, "convention", "dh"),
            "measurement": self.measurement,
            "nominal_dh": np.asarray(self.nominal.dh).tolist(),
            "true_dh": np.asarray(self.true.dh).tolist(),
            "dh_errors": np.asarray(self.dh_errors).tolist() if self.dh_errors is not None else None,
            "dh_columns": ["theta_rad", "d_mm", "a_mm", "alpha_rad"],
            "base_pose": matrix_to_pose(np.asarray(self.true.base)).tolist(),
            "base_pose_units": "x, y, z mm; rx, ry, rz rad; R = Rz Ry Rx (instrument <- robot base)",
            "tool_mm": np.asarray(self.true.tool).tolist(),
            **({} if getattr(self.true, "coupling", None) is None else {
                "coupling": np.asarray(self.true.coupling).tolist(),
                "coupling_meaning": "kinematic joints = coupling @ controller joints (the q columns)"}),
            "pd_mm": np.asarray(self.pd).tolist(),
            "compliance_rad_per_nm": self.compliance.tolist(),
            "backlash_rad": self.backlash.tolist(),
            "link_mass_kg": self.link_mass_kg.tolist(),
            "com_fraction": self.com_fraction.tolist(),
            "payload_com_mm": self.payload_com_mm.tolist(),
            "payload_kg": self.payload_kg,
            "thermal_k": self.thermal,
            "thermal_coef_per_k": self.thermal_coef,
            "noise_mm": self.noise_mm,
            "session_offset_mm": self.session_offset_mm,
            "seed": self.seed,
        }


def _lab(x) -> str:
    if isinstance(x, np.integer):
        x = int(x)
    if isinstance(x, float) and x.is_integer():
        x = int(x)
    return str(x)


def _default_masses(n: int) -> np.ndarray:
    """Link masses of a small 6-axis arm (about 25 kg in all), spread over ``n`` links."""
    six = np.array([6.0, 7.0, 5.0, 4.0, 2.0, 1.0])
    if n == 6:
        return six
    return np.interp(np.linspace(0, 5, n), np.arange(6), six)


def _resolve_robot(robot):
    if isinstance(robot, str):
        from ..robots import get

        robot = get(robot)
    if not hasattr(robot, "param_jacobian"):
        raise DataError(f"robot must be a SerialRobot or a catalog name, got {type(robot).__name__}.")
    return robot


def make_twin(robot, *, dh_error_mm: float = 0.5, dh_error_deg: float = 0.2, measurement: str = "position",
              base_pose=None, tool_error_mm: float = 0.0, pd=None, compliance=0.0, payload_kg: float = 0.0,
              link_mass_kg=None, thermal: float = 0.0, thermal_coef: float = 1.2e-5, backlash=0.0,
              noise_mm: float = 0.02, session_offset_mm: float = 0.0, com_fraction=0.5, payload_com_mm=None,
              seed=None) -> TwinRobot:
    """Build a digital twin: nominal robot + drawn DH errors + non-geometric effects + noise.

    Parameters
    ----------
    robot : SerialRobot or str
        Nominal robot or catalog name (``robocal.robots``).
    dh_error_mm, dh_error_deg : float
        DH errors are drawn uniformly in ``+-dh_error_mm`` (d, a) and
        ``+-dh_error_deg`` (theta, alpha).
    measurement : {"position", "distance", "base_position"}
    base_pose : array_like, shape (6,), optional
        Instrument <- robot-base pose ``(x, y, z mm, rx, ry, rz rad)`` for
        ``"position"``; default a tracker 2 m away, turned 30 deg about z.
    tool_error_mm : float
        True tool offset = nominal + uniform(+-tool_error_mm) per axis.
    pd : array_like, shape (3,), optional
        Distance sensor's fixed point in the base frame (mm); default a point on
        the floor in front of and beside the robot.
    compliance : float or array_like (n,)
        Joint compliance, rad / (N m) (e.g. 2e-6).
    payload_kg : float
    link_mass_kg : array_like (n,), optional
    thermal : float
        Temperature rise, K (default for measurements).
    thermal_coef : float
        Expansion coefficient, 1 / K.
    backlash : float or array_like (n,)
        Full backlash per joint, rad.
    noise_mm : float
        Measurement noise standard deviation per coordinate, mm.
    session_offset_mm : float
        Standard deviation of per-session distance offsets, mm.
    com_fraction : float or array_like (n,)
        Position of each link's point mass between its joint frame origins (0.5: the middle).
    payload_com_mm : array_like (3,), optional
        Payload centre of mass relative to the tool point, flange frame, mm.
    seed : int, Generator or None

    Returns
    -------
    TwinRobot
    """
    robot = _resolve_robot(robot)
    for name, v in [("dh_error_mm", dh_error_mm), ("dh_error_deg", dh_error_deg), ("noise_mm", noise_mm),
                    ("tool_error_mm", tool_error_mm), ("payload_kg", payload_kg),
                    ("session_offset_mm", session_offset_mm)]:
        if not np.isfinite(v) or v < 0:
            raise DataError(f"{name} must be a finite non-negative number, got {v}.")
    rng = check_seed(seed)
    n = robot.n_joints
    half = np.array([np.deg2rad(dh_error_deg), dh_error_mm, dh_error_mm, np.deg2rad(dh_error_deg)])
    err = rng.uniform(-1.0, 1.0, size=(n, 4)) * half
    true_dh = np.asarray(robot.dh, float) + err
    tool = np.asarray(robot.tool, float) + rng.uniform(-1.0, 1.0, 3) * tool_error_mm
    from ..kinematics.frames import pose_to_matrix

    if measurement == "position":
        bp = np.array([2000.0, 500.0, -300.0, 0.0, 0.0, np.deg2rad(30.0)]) if base_pose is None else np.asarray(base_pose, float)
        if bp.shape != (6,):
            raise DataError(f"base_pose must be (x, y, z, rx, ry, rz), shape (6,), got {bp.shape}.")
        base = pose_to_matrix(bp)
    else:
        base = np.eye(4)
    reach = float(np.sum(np.abs(np.asarray(robot.dh)[:, 1:3])))
    pd_ = np.array([0.4 * reach, -0.6 * reach, 0.0]) if pd is None else np.asarray(pd, float)
    if pd_.shape != (3,):
        raise DataError(f"pd must be a point (x, y, z) in mm, shape (3,), got {pd_.shape}.")
    true = robot.replace(dh=true_dh, base=base, tool=tool)
    nominal = robot.replace(base=np.eye(4))
    return TwinRobot(nominal=nominal, true=true, measurement=measurement, pd=pd_, compliance=compliance,
                     backlash=backlash, link_mass_kg=link_mass_kg, payload_kg=float(payload_kg),
                     thermal=float(thermal), thermal_coef=float(thermal_coef), noise_mm=float(noise_mm),
                     session_offset_mm=float(session_offset_mm), dh_errors=err, com_fraction=com_fraction,
                     payload_com_mm=payload_com_mm,
                     seed=seed if isinstance(seed, (int, type(None))) else None)
