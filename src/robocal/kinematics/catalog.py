"""Robot catalog: nominal models of the robots robocal's experiments use.

Every entry is a function returning a fresh robot; lengths are mm, angles
radians (the tables below are written in degrees and converted here, once).
``robocal.robots`` is the public face of this module.

Entries
-------
abb_irb120
    ABB IRB 120, standard DH, RobotCali data (seed 002).
g3zi
    7-joint hydraulic drilling arm of seed 003 (5 R + 2 P), standard DH.
heavy6
    Representative 6-axis 100 kg-class, 3.5 m robot standing for seed 004's
    Bronte BRTIRUS3511A, standard DH.
ur10
    Universal Robots UR10, nominal standard DH (no link inertials).

abb_irb120, g3zi and heavy6 carry link inertials (:attr:`SerialRobot.inertials`)
for the compliance model: stated link masses with each centre of mass at the
middle of its DH segment (:func:`segment_middles`), an approximation, not
manufacturer data.
delta
    Delta parallel robot (La = 400 mm, Lb = 950 mm) from
    :mod:`robocal.kinematics.delta`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..errors import RobocalError, UnknownNameError
from .serial import SerialRobot

__all__ = ["get", "names", "describe", "segment_middles", "CATALOG"]


def _dh_table(theta_deg, d_mm, a_mm, alpha_deg) -> np.ndarray:
    """(n, 4) table [theta, d, a, alpha] from degrees/mm columns."""
    return np.column_stack([np.deg2rad(theta_deg), d_mm, a_mm, np.deg2rad(alpha_deg)]).astype(float)


def segment_middles(dh, masses) -> np.ndarray:
    """Inertials with each link's mass at the middle of its standard-DH segment.

    Link ``i`` runs from the origin of DH frame ``i - 1`` to that of frame
    ``i``; in frame ``i`` its middle is ``-(a_i, d_i sin(alpha_i), d_i cos(alpha_i)) / 2``
    (for a prismatic joint, at the table's nominal ``d_i``). The same table as
    :func:`robocal.calibrate.segment_inertials`.

    Parameters
    ----------
    dh : array_like, shape (n, 4)
        Standard DH table ``theta, d, a, alpha`` (rad, mm, mm, rad).
    masses : array_like, shape (n,)
        Link masses, kg.

    Returns
    -------
    ndarray, shape (n, 4)
        ``mass, cx, cy, cz`` (kg, mm in DH frame i).
    """
    dh = np.asarray(dh, float)
    m = np.asarray(masses, float).reshape(-1)
    d, a, al = dh[:, 1], dh[:, 2], dh[:, 3]
    com = np.column_stack([-0.5 * a, -0.5 * d * np.sin(al), -0.5 * d * np.cos(al)])
    com = np.where(np.abs(com) < 1e-9, 0.0, com)  # cos(90 deg) rounding noise to exact zeros
    return np.column_stack([m, com])


def abb_irb120() -> SerialRobot:
    """ABB IRB 120 (3 kg payload, 580 mm reach), standard DH.

    DH (mm, deg): a = (0, 270, 70, 0, 0, 0), d = (290, 0, 0, 302, 0, 72),
    alpha = (-90, 0, -90, 90, -90, 0), theta offsets (0, -90, 0, 0, 0, 0).
    Reproduces the controller's x, y, z of the RobotCali data (seed 002) to
    the 0.1 deg resolution of its joint angles (median 0.33 mm, max 1.15 mm on
    all but one corrupt row). The tool point is the flange centre.

    Joint limits (ABB IRB 120 product specification, deg): axis 1 +/-165,
    axis 2 +/-110, axis 3 -110..+70, axis 4 +/-160, axis 5 +/-120,
    axis 6 +/-400.

    Link inertials: masses 6, 7, 5, 4, 2, 1 kg (25 kg in all, the arm's
    stated weight; the digital twin's default), each centre of mass at the
    middle of its DH segment (:func:`segment_middles`), not ABB data.
    """
    dh = _dh_table([0, -90, 0, 0, 0, 0], [290, 0, 0, 302, 0, 72], [0, 270, 70, 0, 0, 0], [-90, 0, -90, 90, -90, 0])
    lim = np.deg2rad([[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120], [-400, 400]])
    return SerialRobot(
        "abb_irb120",
        dh,
        convention="dh",
        joint_types="RRRRRR",
        limits=lim,
        description="ABB IRB 120, 6R, 3 kg, 580 mm reach; tool point = flange centre; link masses 6, 7, 5, 4, 2, "
                    "1 kg (25 kg arm) with centres of mass at the DH segment middles",
        source="RobotCali SOURCE.md (DH checked against the data); ABB IRB 120 product specification (limits); "
               "link masses split from the stated 25 kg, centres at segment middles (an approximation, not ABB data)",
        inertials=segment_middles(dh, [6.0, 7.0, 5.0, 4.0, 2.0, 1.0]),
    )


def g3zi() -> SerialRobot:
    """7-joint hydraulic rock-drilling arm of seed 003 (Table 1), standard DH.

    Joint values (in this order): theta1, theta2 (rad), d3 (mm), theta4,
    theta5, theta6 (rad), d7 (mm). Table 1 (deg, mm)::

        i  theta      d            alpha   a      range
        1  q1 + 0     0            -90     200    q1 in [-40, 40] deg
        2  q2 + 90    0             90     -35    q2 in [-50, 40] deg
        3  90 (fixed) 4297 + q3      0       0    q3 in [0, 2200] mm (boom)
        4  q4 + 90    0             90       0    q4 in [-180, 180] deg
        5  q5 + 90    650           90      80    q5 in [-130, 130] deg
        6  q6 + 90    679.5         90     241    q6 in [-12, 58] deg
        7  0 (fixed)  3058 + q7      0       0    q7 in [0, 1600] mm (feed)

    Reading (ALGORITHMS.md, "Reading the seeds"): the value in brackets after
    each theta_i is its offset (the joint ranges are of the joint value, since
    theta_2 = 90 lies outside [-50, 40]); theta_3 = 90 deg is fixed and d_3,
    d_7 are telescopic with the stated nominal lengths plus an extension.

    Link inertials: masses 1500, 600, 1400, 300, 250, 250, 700 kg (the
    ``link_mass_kg`` default of :mod:`robocal.experiments.g3zi_aswo_bp`; the
    seed gives none), each centre of mass at the middle of its DH segment at
    zero extension (:func:`segment_middles`).
    """
    dh = _dh_table(
        [0, 90, 90, 90, 90, 90, 0],
        [0, 0, 4297, 0, 650, 679.5, 3058],
        [200, -35, 0, 0, 80, 241, 0],
        [-90, 90, 0, 90, 90, 90, 0],
    )
    lim = np.array(
        [
            np.deg2rad([-40, 40]),
            np.deg2rad([-50, 40]),
            [0.0, 2200.0],
            np.deg2rad([-180, 180]),
            np.deg2rad([-130, 130]),
            np.deg2rad([-12, 58]),
            [0.0, 1600.0],
        ]
    )
    return SerialRobot(
        "g3zi",
        dh,
        convention="dh",
        joint_types="RRPRRRP",
        limits=lim,
        description="hydraulic rock-drilling arm, 5R + 2P (boom d3, feed d7); q3, q7 in mm; link masses 1500, "
                    "600, 1400, 300, 250, 250, 700 kg with centres of mass at the DH segment middles",
        source="seed 003, Table 1 (DH and joint ranges); reading per ALGORITHMS.md; link masses assumed (the "
               "g3zi experiment's default), centres at segment middles (an approximation)",
        inertials=segment_middles(dh, [1500.0, 600.0, 1400.0, 300.0, 250.0, 250.0, 700.0]),
    )


def heavy6() -> SerialRobot:
    """Representative 100 kg-class, 3.5 m reach 6-axis robot (seed 004), standard DH.

    Seed 004 uses a Bronte BRTIRUS3511A: 3500 mm maximum reach, 2227 mm
    height in its initial attitude, 100 kg rated (120 kg maximum) load. Its DH
    table is not published in the seed, so this entry takes the usual
    heavy-duty topology (the same as the IRB 120's: shoulder offset a1,
    vertical upper arm at zero, forearm offset a3, spherical wrist) with
    KUKA KR 120-class proportions, sized so that both stated figures hold:

    * wrist-centre height at q = 0: d1 + a2 + a3 = 645 + 1500 + 82 = 2227 mm;
    * wrist-centre reach from axis 1: a1 + a2 + sqrt(a3^2 + d4^2)
      = 350 + 1500 + 1652 = 3502 mm.

    DH (mm, deg): a = (350, 1500, 82, 0, 0, 0), d = (645, 0, 0, 1650, 0, 240),
    alpha = (-90, 0, -90, 90, -90, 0), theta offsets (0, -90, 0, 0, 0, 0).
    Joint limits are IRB 6700-class (deg): +/-170, -65..+85, -180..+70,
    +/-300, +/-130, +/-360. Tool point = flange centre (add the gripper
    with ``replace(tool=...)``).

    Link inertials: masses 300, 250, 150, 40, 20, 10 kg (assumed: 770 kg in
    all, heaviest at the base), each centre of mass at the middle of its DH
    segment (:func:`segment_middles`).
    """
    dh = _dh_table([0, -90, 0, 0, 0, 0], [645, 0, 0, 1650, 0, 240], [350, 1500, 82, 0, 0, 0], [-90, 0, -90, 90, -90, 0])
    lim = np.deg2rad([[-170, 170], [-65, 85], [-180, 70], [-300, 300], [-130, 130], [-360, 360]])
    return SerialRobot(
        "heavy6",
        dh,
        convention="dh",
        joint_types="RRRRRR",
        limits=lim,
        description="6R heavy-duty robot, 100 kg class, 3.5 m reach (stands for seed 004's BRTIRUS3511A); link "
                    "masses 300, 250, 150, 40, 20, 10 kg with centres of mass at the DH segment middles",
        source="representative DH sized to seed 004's stated reach (3500 mm) and initial height (2227 mm); link "
               "masses assumed, centres at segment middles (an approximation)",
        inertials=segment_middles(dh, [300.0, 250.0, 150.0, 40.0, 20.0, 10.0]),
    )


def ur10() -> SerialRobot:
    """Universal Robots UR10 (CB-series nominal), standard DH.

    DH (mm, deg): d = (127.3, 0, 0, 163.941, 115.7, 92.2),
    a = (0, -612, -572.3, 0, 0, 0), alpha = (90, 0, 0, 90, -90, 0), theta
    offsets all 0. Joint limits +/-360 deg on every joint.

    Link inertials: masses 7.778, 12.93, 3.87, 1.96, 1.96, 0.202 kg (shoulder, upper arm, forearm, wrists 1-3:
    the values of the ROS-Industrial ``ur_description`` UR10 model), each centre of mass at the middle of its
    DH segment (:func:`segment_middles`, an approximation).
    """
    dh = _dh_table([0] * 6, [127.3, 0, 0, 163.941, 115.7, 92.2], [0, -612, -572.3, 0, 0, 0], [90, 0, 0, 90, -90, 0])
    lim = np.deg2rad([[-360, 360]] * 6)
    return SerialRobot(
        "ur10",
        dh,
        convention="dh",
        joint_types="RRRRRR",
        limits=lim,
        description="Universal Robots UR10 collaborative 6R, 10 kg, 1300 mm reach; link masses 7.778, 12.93, 3.87, "
                    "1.96, 1.96, 0.202 kg with centres of mass at the DH segment middles",
        source="Universal Robots published nominal DH parameters (UR10); link masses of the ROS-Industrial "
               "ur_description UR10 model, centres at segment middles (an approximation)",
        inertials=segment_middles(dh, [7.778, 12.93, 3.87, 1.96, 1.96, 0.202]),
    )


def delta():
    """Delta parallel robot, La = 400 mm, Lb = 950 mm.

    Returns :func:`robocal.kinematics.delta.default_delta` (base and platform
    radii are stated there).
    """
    try:
        from . import delta as _delta
    except ImportError as exc:  # pragma: no cover - delta.py ships with the package
        raise RobocalError(f"the Delta robot model is not available ({exc}).") from None
    if hasattr(_delta, "default_delta"):
        return _delta.default_delta()
    return _delta.DeltaRobot(R=200.0, r=50.0, La=400.0, Lb=950.0)  # pragma: no cover


CATALOG: dict[str, Callable] = {
    "abb_irb120": abb_irb120,
    "g3zi": g3zi,
    "heavy6": heavy6,
    "ur10": ur10,
    "delta": delta,
}


def names() -> list[str]:
    """Names of the catalog robots, in catalog order."""
    return list(CATALOG)


def get(name: str):
    """A fresh nominal robot by name.

    Parameters
    ----------
    name : str
        One of :func:`names` (case-insensitive; ``-`` and spaces read as ``_``).

    Returns
    -------
    SerialRobot or DeltaRobot

    Raises
    ------
    UnknownNameError
        Listing the known names.
    """
    if not isinstance(name, str):
        raise UnknownNameError(f"robot name must be a string, got {type(name).__name__}; known robots: {', '.join(CATALOG)}.")
    key = name.strip().lower().replace("-", "_").replace(" ", "_")
    if key not in CATALOG:
        raise UnknownNameError(f"unknown robot {name!r}; known robots: {', '.join(CATALOG)}.")
    return CATALOG[key]()


def _reach_mm(robot: SerialRobot, n: int = 4096, seed: int = 0) -> float:
    """Largest horizontal distance of the tool point from the base z axis over
    ``n`` uniform random configurations inside the joint limits (seeded)."""
    rng = np.random.default_rng(seed)
    lim = robot.limits
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(n, robot.n_joints))
    p = robot.position(q)
    return float(np.hypot(p[:, 0], p[:, 1]).max())


def describe() -> list[dict]:
    """One row per catalog robot, for the ``robocal robots`` table.

    Returns
    -------
    list of dict
        Keys: ``name``, ``kind``, ``joints`` (e.g. ``"6 (RRRRRR)"``),
        ``convention``, ``reach_mm`` (sampled: largest horizontal distance of
        the tool point from the base axis over 4096 seeded random
        configurations within limits; for the Delta: its task-workspace
        radius), ``description``, ``source``. Units: mm and, for joints, rad
        (prismatic: mm).
    """
    rows = []
    for key in CATALOG:
        try:
            rob = get(key)
        except RobocalError as exc:  # pragma: no cover - delta module missing
            rows.append({"name": key, "kind": "unavailable", "joints": "", "convention": "", "reach_mm": float("nan"),
                         "description": str(exc), "source": ""})
            continue
        if isinstance(rob, SerialRobot):
            rows.append(
                {
                    "name": key,
                    "kind": "serial",
                    "joints": f"{rob.n_joints} ({rob.joint_types})",
                    "convention": rob.convention,
                    "reach_mm": round(_reach_mm(rob), 1),
                    "description": rob.description,
                    "source": rob.source,
                }
            )
        else:
            ws = getattr(rob, "workspace", None)
            rows.append(
                {
                    "name": key,
                    "kind": "parallel (delta)",
                    "joints": f"{getattr(rob, 'n_joints', 3)} (RRR)",
                    "convention": "closed form",
                    "reach_mm": float(ws.radius) if ws is not None and hasattr(ws, "radius") else float("nan"),
                    "description": f"Delta robot, R={rob.R:g} r={rob.r:g} La={rob.La:g} Lb={rob.Lb:g} mm",
                    "source": "ALGORITHMS.md Delta model; La, Lb from the error-analysis literature (seed 000)",
                }
            )
    return rows
