"""Delta parallel robot: closed-form batched kinematics and error model.

Geometry (see ``ALGORITHMS.md``, "Delta parallel robot"): base centre at the
origin, z up, moving platform below (z < 0). Chain i has its actuated revolute
joint at ``A_i = R u_i`` with ``u_i = (cos phi_i, sin phi_i, 0)``; the active
arm of length ``La`` turns by ``theta_i`` measured from the horizontal,
positive downward, so the elbow is ``B_i = A_i + La (cos theta_i u_i - sin
theta_i e_z)``; the passive parallelogram of length ``Lb`` joins the elbow to
the platform joint ``C_i = P + r u_i``. ``P`` is the platform centre (the tool
point), in mm. Angles are radians.

The true robot differs from nominal by per-chain errors (:class:`DeltaErrors`):
``R_i + dR_i``, ``r_i + dr_i``, ``La_i + dLa_i``, ``Lb_i + dLb_i``, an
actuation-angle offset ``dtheta_i`` (the arm's real angle is the commanded one
plus ``dtheta_i``), an optional angular misplacement ``dphi_i`` of the base
joint, and spherical-joint clearance. Clearance reading (``ALGORITHMS.md``,
seed 000 notes): the passive arm is under static tension, so each spherical
joint's clearance ``c`` displaces the joint centre by ``c`` along the arm; the
elbow and platform ends of chain i lengthen the passive arm by
``c_B,i + c_C,i`` (at most twice the clearance). It is deterministic for a
given robot, so compensation can learn it.

Everything is batched over samples: targets ``(M, 3)`` mm, angles ``(M, 3)``
rad, no Python loop over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import DataError, ShapeError, UnreachableError
from ..validation import check_2d, check_radians, check_seed

__all__ = [
    "DeltaRobot",
    "DeltaErrors",
    "DeltaWorkspace",
    "default_delta",
    "ERROR_PARAM_NAMES",
]

_EZ = np.array([0.0, 0.0, 1.0])

#: Names of the first-order error parameters, in :meth:`DeltaRobot.error_jacobian`'s column order.
ERROR_PARAM_NAMES: tuple[str, ...] = tuple(
    f"{p}{i}" for p in ("dR", "dr", "dLa", "dLb", "dtheta", "dphi", "dc") for i in (1, 2, 3)
)


def _vec3(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ShapeError(f"{name} must be a scalar or have shape (3,) (one value per chain), got shape {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise DataError(f"{name} has NaN or infinite values {a}; pass finite numbers.")
    return a


def _rows(idx: np.ndarray, limit: int = 8) -> str:
    s = ", ".join(str(int(i)) for i in idx[:limit])
    return s + (", ..." if idx.size > limit else "")


@dataclass(frozen=True)
class DeltaErrors:
    """Per-chain geometric errors of one Delta robot.

    All attributes are arrays of shape (3,) (one value per chain), lengths in
    mm and angles in radians; ``clearance`` has shape (3, 2): the elbow-end and
    platform-end spherical-joint clearance of each chain (mm).

    Attributes
    ----------
    dR, dr, dLa, dLb : ndarray, shape (3,)
        Errors of the base radius, platform radius, active and passive arm
        lengths (mm).
    dtheta : ndarray, shape (3,)
        Actuation-angle offsets (rad): real arm angle = commanded + dtheta.
    dphi : ndarray, shape (3,)
        Angular misplacement of each base joint about z (rad).
    clearance : ndarray, shape (3, 2)
        Spherical-joint clearance at the elbow (column 0) and platform (column 1)
        end of each passive arm (mm); lengthens the arm by the row sum.
    """

    dR: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dLa: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dLb: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dtheta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dphi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    clearance: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "clearance":
                c = np.asarray(self.clearance, dtype=float)
                if c.ndim == 0:
                    c = np.full((3, 2), float(c))
                elif c.shape == (3,):
                    c = np.repeat(c[:, None], 2, axis=1)  # same clearance at both ends
                if c.shape != (3, 2):
                    raise ShapeError(
                        f"clearance must have shape (3, 2) (chain, elbow/platform end), got {c.shape}."
                    )
                if not np.all(np.isfinite(c)) or np.any(c < 0):
                    raise DataError(f"clearance must be finite and non-negative (mm), got {c.tolist()}.")
                object.__setattr__(self, "clearance", c)
            else:
                object.__setattr__(self, f.name, _vec3(getattr(self, f.name), f.name))

    @classmethod
    def random(
        cls,
        seed=None,
        *,
        length_range: tuple[float, float] = (0.0, 0.1),
        angle_range_deg: tuple[float, float] = (0.0, 0.1),
        clearance_range: tuple[float, float] = (0.0, 0.1),
        phi_range_deg: tuple[float, float] = (0.0, 0.0),
    ) -> "DeltaErrors":
        """Draw one robot's errors uniformly in the given ranges (seed 000, section 3.2).

        Parameters
        ----------
        seed : int, Generator or None
        length_range : (lo, hi)
            Range of dR, dr, dLa, dLb (mm); seed 000 uses [0, 0.100] mm.
        angle_range_deg : (lo, hi)
            Range of the actuation-angle offsets in degrees (converted to rad);
            seed 000 uses [0, 0.100] deg.
        clearance_range : (lo, hi)
            Range of each spherical-joint clearance (mm); seed 000 uses [0, 0.100] mm.
        phi_range_deg : (lo, hi)
            Range of the base-joint angular misplacement (deg); zero by default
            because seed 000 does not list it.
        """
        rng = check_seed(seed)
        for name, (lo, hi) in (("length_range", length_range), ("angle_range_deg", angle_range_deg),
                               ("clearance_range", clearance_range), ("phi_range_deg", phi_range_deg)):
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise DataError(f"{name} must be a finite (lo, hi) with lo <= hi, got ({lo}, {hi}).")
        if clearance_range[0] < 0:
            raise DataError(f"clearance_range must be non-negative, got {clearance_range}.")
        u = lambda lo, hi, shape=(3,): rng.uniform(lo, hi, size=shape)  # noqa: E731
        return cls(
            dR=u(*length_range),
            dr=u(*length_range),
            dLa=u(*length_range),
            dLb=u(*length_range),
            dtheta=np.deg2rad(u(*angle_range_deg)),
            dphi=np.deg2rad(u(*phi_range_deg)),
            clearance=u(*clearance_range, shape=(3, 2)),
        )

    @property
    def dc(self) -> np.ndarray:
        """Equivalent passive-arm lengthening from clearance, shape (3,) mm."""
        return self.clearance.sum(axis=1)

    def vector(self) -> np.ndarray:
        """First-order parameter vector (21,) in :data:`ERROR_PARAM_NAMES` order."""
        return np.concatenate([self.dR, self.dr, self.dLa, self.dLb, self.dtheta, self.dphi, self.dc])

    @classmethod
    def from_vector(cls, v) -> "DeltaErrors":
        """Inverse of :meth:`vector`; the clearance ``dc_i`` is put at the elbow end.

        Parameters
        ----------
        v : array_like, shape (21,)
            In :data:`ERROR_PARAM_NAMES` order (mm and rad); ``dc`` must be >= 0.
        """
        v = np.asarray(v, dtype=float)
        if v.shape != (21,):
            raise ShapeError(f"error vector must have shape (21,) in ERROR_PARAM_NAMES order, got {v.shape}.")
        k = v.reshape(7, 3)
        return cls(dR=k[0], dr=k[1], dLa=k[2], dLb=k[3], dtheta=k[4], dphi=k[5],
                   clearance=np.column_stack([k[6], np.zeros(3)]))

    def to_dict(self) -> dict:
        """JSON-friendly dict (lengths mm; angles given in degrees, keys say so)."""
        return {
            "dR_mm": self.dR.tolist(),
            "dr_mm": self.dr.tolist(),
            "dLa_mm": self.dLa.tolist(),
            "dLb_mm": self.dLb.tolist(),
            "dtheta_deg": np.rad2deg(self.dtheta).tolist(),
            "dphi_deg": np.rad2deg(self.dphi).tolist(),
            "clearance_mm": self.clearance.tolist(),
        }


@dataclass(frozen=True)
class DeltaWorkspace:
    """Cylindrical task workspace of a Delta robot (mm).

    Points with ``x^2 + y^2 <= radius^2`` and ``z_min <= z <= z_max``.
    """

    radius: float
    z_min: float
    z_max: float

    def __post_init__(self) -> None:
        if not (self.radius > 0 and np.isfinite(self.radius)):
            raise DataError(f"workspace radius must be positive and finite, got {self.radius}.")
        if not (np.isfinite(self.z_min) and np.isfinite(self.z_max) and self.z_min < self.z_max):
            raise DataError(f"workspace needs finite z_min < z_max, got z_min={self.z_min}, z_max={self.z_max}.")

    def contains(self, P) -> np.ndarray:
        """Boolean mask (M,) of points (M, 3) inside the workspace."""
        P = check_2d(P, "P", 3)
        rho2 = P[:, 0] ** 2 + P[:, 1] ** 2
        return (rho2 <= self.radius**2 * (1 + 1e-12)) & (P[:, 2] >= self.z_min) & (P[:, 2] <= self.z_max)

    def sample(self, n: int, seed=None) -> np.ndarray:
        """Draw ``n`` points uniformly in the cylinder (by volume), shape (n, 3) mm."""
        if int(n) != n or n < 0:
            raise DataError(f"n must be a non-negative integer, got {n!r}.")
        rng = check_seed(seed)
        n = int(n)
        rho = self.radius * np.sqrt(rng.uniform(0.0, 1.0, n))
        ang = rng.uniform(0.0, 2 * np.pi, n)
        z = rng.uniform(self.z_min, self.z_max, n)
        return np.column_stack([rho * np.cos(ang), rho * np.sin(ang), z])

    def grid(self, n_r: int = 5, n_phi: int = 12, n_z: int = 5) -> np.ndarray:
        """A polar grid covering the cylinder (including its border), shape (M, 3) mm."""
        rho = np.linspace(0.0, self.radius, n_r)
        ang = np.linspace(0.0, 2 * np.pi, n_phi, endpoint=False)
        z = np.linspace(self.z_min, self.z_max, n_z)
        pts = [np.column_stack([np.zeros(n_z), np.zeros(n_z), z])]
        Rr, Aa, Zz = np.meshgrid(rho[1:], ang, z, indexing="ij")
        pts.append(np.column_stack([(Rr * np.cos(Aa)).ravel(), (Rr * np.sin(Aa)).ravel(), Zz.ravel()]))
        return np.vstack(pts)


@dataclass(frozen=True)
class DeltaRobot:
    """Nominal Delta parallel robot with batched closed-form kinematics.

    Parameters
    ----------
    R : float
        Base radius: distance from the base centre to each actuated joint (mm).
    r : float
        Platform radius: distance from the platform centre to each platform joint (mm).
    La : float
        Active (upper) arm length (mm).
    Lb : float
        Passive (lower, parallelogram) arm length (mm).
    phi : sequence of 3 floats
        Angular position of each chain about z (rad), default 0, 120, 240 deg.
    limits : (3, 2) array
        Actuation-angle limits (rad), default [-40, 90] deg for every chain.
    workspace : DeltaWorkspace, optional
        Task workspace used by samplers and experiments.
    name : str
    """

    R: float
    r: float
    La: float
    Lb: float
    phi: np.ndarray = field(default_factory=lambda: np.deg2rad([0.0, 120.0, 240.0]))
    limits: np.ndarray = field(default_factory=lambda: np.deg2rad([[-40.0, 90.0]] * 3))
    workspace: DeltaWorkspace | None = None
    name: str = "delta"

    n_joints = 3

    def __post_init__(self) -> None:
        for k in ("R", "r", "La", "Lb"):
            v = float(getattr(self, k))
            if not (np.isfinite(v) and v > 0):
                raise DataError(f"Delta parameter {k} must be positive and finite (mm), got {v}.")
            object.__setattr__(self, k, v)
        if self.r >= self.R + self.La:
            raise DataError(f"platform radius r={self.r} must be smaller than R + La={self.R + self.La} mm.")
        object.__setattr__(self, "phi", _vec3(self.phi, "phi"))
        lim = np.asarray(self.limits, dtype=float)
        if lim.shape != (3, 2) or not np.all(np.isfinite(lim)) or np.any(lim[:, 0] >= lim[:, 1]):
            raise DataError(f"limits must be a finite (3, 2) array of [low, high] in rad with low < high, got {lim}.")
        object.__setattr__(self, "limits", lim)

    # ------------------------------------------------------------------ params
    def replace(self, **kw) -> "DeltaRobot":
        """Return a copy with some attributes replaced (the robot is immutable)."""
        return replace(self, **kw)

    def _chains(self, errors: DeltaErrors | None):
        """Per-chain parameters (each (3,)) of the robot with ``errors`` applied."""
        e = errors if errors is not None else DeltaErrors()
        if not isinstance(e, DeltaErrors):
            raise DataError(f"errors must be a DeltaErrors instance or None, got {type(e).__name__}.")
        R = self.R + e.dR
        r = self.r + e.dr
        La = self.La + e.dLa
        Lb = self.Lb + e.dLb + e.dc
        phiA = self.phi + e.dphi  # base joint and arm plane
        u = np.column_stack([np.cos(self.phi), np.sin(self.phi), np.zeros(3)])  # platform joint direction
        ua = np.column_stack([np.cos(phiA), np.sin(phiA), np.zeros(3)])
        va = np.column_stack([-np.sin(phiA), np.cos(phiA), np.zeros(3)])
        return R, r, La, Lb, u, ua, va, e.dtheta

    # ---------------------------------------------------------------------- IK
    def ik_reachable(self, P, errors: DeltaErrors | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form IK that never raises.

        Parameters
        ----------
        P : array_like, shape (M, 3)
            Platform-centre targets (mm).
        errors : DeltaErrors, optional
            Solve for the true robot with these errors: the returned angles are
            the *commands* (real angle minus ``dtheta``) that put the true
            platform at ``P``.

        Returns
        -------
        theta : ndarray, shape (M, 3)
            Commanded actuation angles (rad), elbow-out branch; NaN where unreachable.
        ok : ndarray of bool, shape (M, 3)
            Per target and chain: reachable and within ``limits``.
        """
        P = check_2d(P, "P", 3)
        R, r, La, Lb, u, ua, _, dth = self._chains(errors)
        # Q_i = P + r_i u_i - R_i ua_i ; E cos + F sin + G = 0
        Q = P[:, None, :] + (r[:, None] * u - R[:, None] * ua)[None]  # (M, 3, 3)
        E = -2.0 * La * np.einsum("mik,ik->mi", Q, ua)
        F = 2.0 * La * Q[..., 2]
        G = np.einsum("mik,mik->mi", Q, Q) + La**2 - Lb**2
        rho = np.hypot(E, F)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = -G / rho
            reach = np.abs(c) <= 1.0
            # elbow-out branch: theta = atan2(F, E) - acos(-G / rho)  (checked against ALGORITHMS.md's root)
            th = np.arctan2(F, E) + np.arccos(np.clip(c, -1.0, 1.0))
        th = (th + np.pi) % (2 * np.pi) - np.pi  # wrap to (-pi, pi]
        th = th - dth[None]
        th = np.where(reach, th, np.nan)
        ok = reach & (th >= self.limits[None, :, 0]) & (th <= self.limits[None, :, 1])
        return th, ok

    def ik(self, P, errors: DeltaErrors | None = None) -> np.ndarray:
        """Closed-form inverse kinematics, batched.

        Parameters
        ----------
        P : array_like, shape (M, 3)
            Platform-centre targets (mm).
        errors : DeltaErrors, optional
            Solve for the true robot (see :meth:`ik_reachable`).

        Returns
        -------
        theta : ndarray, shape (M, 3)
            Actuation angles (rad).

        Raises
        ------
        UnreachableError
            Naming the first unreachable target(s) and chain(s), and whether the
            target is beyond the arm's reach or needs an angle beyond ``limits``.
        """
        P = check_2d(P, "P", 3)
        th, ok = self.ik_reachable(P, errors)
        if not ok.all():
            bad_m, bad_i = np.nonzero(~ok)
            m, i = int(bad_m[0]), int(bad_i[0])
            targets = np.unique(bad_m)
            if np.isnan(th[m, i]):
                why = f"chain {i + 1} cannot reach it (|C - B| = Lb has no solution: target beyond the arm's reach)"
            else:
                lo, hi = np.rad2deg(self.limits[i])
                why = (f"chain {i + 1} would need theta = {np.rad2deg(th[m, i]):.3f} deg, outside its limits "
                       f"[{lo:.1f}, {hi:.1f}] deg")
            raise UnreachableError(
                f"{targets.size} target(s) of P are unreachable (row(s) {_rows(targets)}); "
                f"e.g. P[{m}] = {np.round(P[m], 4).tolist()} mm: {why}. "
                "Move the target(s) inside the workspace, or use ik_reachable() to get a per-point mask."
            )
        return th

    # ---------------------------------------------------------------------- FK
    def _sphere_centres(self, theta: np.ndarray, errors: DeltaErrors | None):
        R, r, La, Lb, u, ua, va, dth = self._chains(errors)
        th = theta + dth[None]
        c, s = np.cos(th), np.sin(th)
        # elbow B_i = R ua + La (cos ua - sin ez)
        B = (R[None, :, None] + La[None, :, None] * c[..., None]) * ua[None] - (La[None] * s)[..., None] * _EZ
        p = B - (r[:, None] * u)[None]
        return p, Lb, B, th

    def fk_reachable(self, theta, errors: DeltaErrors | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form FK (three-sphere trilateration, lower root) that never raises.

        Parameters
        ----------
        theta : array_like, shape (M, 3)
            Commanded actuation angles (rad).
        errors : DeltaErrors, optional
            Evaluate the true robot with these errors.

        Returns
        -------
        P : ndarray, shape (M, 3)
            Platform centre (mm); NaN where the chains cannot be assembled.
        ok : ndarray of bool, shape (M,)
        """
        theta = check_2d(theta, "theta", 3)
        p, Lb, _, _ = self._sphere_centres(theta, errors)
        return _trilaterate(p, Lb)

    def fk(self, theta, errors: DeltaErrors | None = None) -> np.ndarray:
        """Closed-form forward kinematics, batched.

        Parameters
        ----------
        theta : array_like, shape (M, 3)
            Commanded actuation angles (rad).
        errors : DeltaErrors, optional
            Evaluate the true robot (same as :meth:`fk_actual`).

        Returns
        -------
        P : ndarray, shape (M, 3)
            Platform centre (mm).

        Raises
        ------
        UnreachableError
            If the three passive arms cannot meet for some rows (named).
        """
        theta = check_2d(theta, "theta", 3)
        check_radians(theta, "theta")
        P, ok = self.fk_reachable(theta, errors)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            raise UnreachableError(
                f"{bad.size} row(s) of theta cannot be assembled (the three passive arms do not meet): "
                f"row(s) {_rows(bad)}, e.g. theta[{bad[0]}] = {np.round(np.rad2deg(theta[bad[0]]), 4).tolist()} deg. "
                "Pass angles inside the workspace, or use fk_reachable() for a per-row mask."
            )
        return P

    def position(self, theta, errors: DeltaErrors | None = None) -> np.ndarray:
        """Alias of :meth:`fk` (platform-centre position (M, 3) mm), as ``SerialRobot.position``."""
        return self.fk(theta, errors)

    def fk_actual(self, theta, errors: DeltaErrors) -> np.ndarray:
        """Exact FK of the true robot: nominal geometry plus ``errors``.

        Parameters
        ----------
        theta : array_like, shape (M, 3)
            Commanded actuation angles (rad).
        errors : DeltaErrors

        Returns
        -------
        P : ndarray, shape (M, 3)
            Where the true platform centre lands (mm).
        """
        if errors is None:
            raise DataError("fk_actual needs errors (a DeltaErrors); use fk() for the nominal robot.")
        return self.fk(theta, errors)

    # --------------------------------------------------------------- Jacobians
    def _constraint_normals(self, theta: np.ndarray, errors: DeltaErrors | None, P: np.ndarray | None = None):
        p, Lb, B, th = self._sphere_centres(theta, errors)
        if P is None:
            P, ok = _trilaterate(p, Lb)
            if not ok.all():
                bad = np.flatnonzero(~ok)
                raise UnreachableError(f"theta row(s) {_rows(bad)} cannot be assembled; no Jacobian there.")
        n = (P[:, None, :] - p) / Lb[None, :, None]  # unit vectors C_i - B_i, (M, 3, 3)
        return n, th, P

    def jacobian(self, theta, errors: DeltaErrors | None = None) -> np.ndarray:
        """Analytic d(P)/d(theta) of the (nominal or true) robot.

        Parameters
        ----------
        theta : array_like, shape (M, 3)
            Commanded angles (rad).
        errors : DeltaErrors, optional

        Returns
        -------
        J : ndarray, shape (M, 3, 3)
            ``J[m, :, i]`` = dP/dtheta_i (mm/rad).
        """
        theta = check_2d(theta, "theta", 3)
        _, r, La, _, _, ua, _, _ = self._chains(errors)
        n, th, _ = self._constraint_normals(theta, errors)
        dB = La[None, :, None] * (-np.sin(th)[..., None] * ua[None] - np.cos(th)[..., None] * _EZ)  # (M,3,3)
        D = np.einsum("mik,mik->mi", n, dB)  # n_i . dB_i/dtheta_i
        return np.linalg.solve(n, D[..., None] * np.eye(3)[None])

    def error_jacobian(self, theta, errors: DeltaErrors | None = None) -> np.ndarray:
        """First-order error Jacobian d(P)/d(e), e in :data:`ERROR_PARAM_NAMES` order.

        From ``n_i . dP = (n_i.ua_i) dR_i - (n_i.u_i) dr_i + (n_i.w_i) dLa_i + dLb_i
        - La n_i.(sin th u_i + cos th e_z) dtheta_i + (R + La cos th)(n_i.v_i) dphi_i + dc_i``,
        stacked over chains: ``J_P dP = J_e de``.

        Parameters
        ----------
        theta : array_like, shape (M, 3)
            Commanded angles (rad).
        errors : DeltaErrors, optional
            Linearise about the robot with these errors (default: nominal).

        Returns
        -------
        J : ndarray, shape (M, 3, 21)
            mm per mm for length errors, mm per rad for angle errors.
        """
        theta = check_2d(theta, "theta", 3)
        R, _, La, _, u, ua, va, _ = self._chains(errors)
        n, th, _ = self._constraint_normals(theta, errors)
        c, s = np.cos(th), np.sin(th)
        w = c[..., None] * ua[None] - s[..., None] * _EZ
        dB_dth = La[None, :, None] * (-s[..., None] * ua[None] - c[..., None] * _EZ)
        cols = [
            np.einsum("mik,ik->mi", n, ua),  # dR
            -np.einsum("mik,ik->mi", n, u),  # dr
            np.einsum("mik,mik->mi", n, w),  # dLa
            np.ones(th.shape),  # dLb
            np.einsum("mik,mik->mi", n, dB_dth),  # dtheta
            (R[None] + La[None] * c) * np.einsum("mik,ik->mi", n, va),  # dphi
            np.ones(th.shape),  # dc
        ]
        M = theta.shape[0]
        Je = np.zeros((M, 3, 21))
        for k, col in enumerate(cols):
            Je[:, np.arange(3), 3 * k + np.arange(3)] = col
        return np.linalg.solve(n, Je)

    def to_dict(self) -> dict:
        """JSON-friendly description (mm, degrees at the border)."""
        d = {"name": self.name, "R_mm": self.R, "r_mm": self.r, "La_mm": self.La, "Lb_mm": self.Lb,
             "phi_deg": np.rad2deg(self.phi).tolist(), "limits_deg": np.rad2deg(self.limits).tolist()}
        if self.workspace is not None:
            d["workspace"] = {"radius_mm": self.workspace.radius, "z_min_mm": self.workspace.z_min,
                              "z_max_mm": self.workspace.z_max}
        return d


def _trilaterate(p: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower intersection of three spheres.

    Parameters
    ----------
    p : ndarray, shape (M, 3, 3)
        Sphere centres per sample (rows = chains).
    L : ndarray, shape (3,)
        Radii (mm).

    Returns
    -------
    P : ndarray, shape (M, 3), NaN where the spheres do not meet
    ok : ndarray of bool, shape (M,)
    """
    p1, p2, p3 = p[:, 0], p[:, 1], p[:, 2]
    a = p2 - p1
    d = np.linalg.norm(a, axis=1)
    ex = a / d[:, None]
    b = p3 - p1
    i = np.einsum("mk,mk->m", ex, b)
    ey = b - i[:, None] * ex
    j = np.linalg.norm(ey, axis=1)
    ey = ey / j[:, None]
    ez = np.cross(ex, ey)
    # make ez point down so that +h picks the lower root
    flip = np.where(ez[:, 2] > 0, -1.0, 1.0)
    ez = ez * flip[:, None]
    x = (L[0] ** 2 - L[1] ** 2 + d**2) / (2 * d)
    y = (L[0] ** 2 - L[2] ** 2 + i**2 + j**2) / (2 * j) - i * x / j
    h2 = L[0] ** 2 - x**2 - y**2
    ok = h2 >= 0
    h = np.sqrt(np.where(ok, h2, np.nan))
    P = p1 + x[:, None] * ex + y[:, None] * ey + h[:, None] * ez
    return P, ok


def default_delta() -> DeltaRobot:
    """The catalog Delta robot (``robocal.robots.get("delta")``).

    R = 200 mm (base), r = 50 mm (platform), La = 400 mm, Lb = 950 mm, chains at
    0/120/240 deg, actuation limits [-40, 90] deg, task workspace a cylinder of
    radius 300 mm for z in [-1100, -800] mm (every point reachable with margin;
    checked by the tests).
    """
    return DeltaRobot(
        R=200.0, r=50.0, La=400.0, Lb=950.0,
        workspace=DeltaWorkspace(radius=300.0, z_min=-1100.0, z_max=-800.0),
        name="delta",
    )
