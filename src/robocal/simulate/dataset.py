"""Write a simulated calibration dataset (CSV) with its truth (JSON) beside it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..report.io import write_text_atomic
from .sampling import sample_joints
from .twin import make_twin

__all__ = ["simulate_dataset", "MEASURED_COLUMNS"]

#: measured-value columns written per measurement kind
#: largest dataset one call writes (poses); a CSV row is about 200 bytes
MAX_POSES = 1_000_000

MEASURED_COLUMNS = {"position": ("x", "y", "z"), "base_position": ("x", "y", "z"), "distance": ("L",),
                    "pose": ("x", "y", "z", "rx", "ry", "rz"), "markers": ("x1", "y1", "z1", "x2", "y2", "z2",
                                                                          "x3", "y3", "z3")}

#: marker offsets on the flange of the simulated marker tool (mm, tool frame)
SIM_MARKERS = ((50.0, 0.0, 30.0), (0.0, 60.0, 40.0), (-40.0, -40.0, 20.0))


def simulate_dataset(robot="abb_irb120", *, n: int = 300, measurement: str = "position", out_dir="results/simulate",
                     dh_error_mm: float = 0.5, dh_error_deg: float = 0.2, noise_mm: float = 0.02,
                     payload_kg: float = 0.0, compliance=0.0, backlash=0.0, thermal: float = 0.0,
                     n_sessions: int = 1, session_offset_mm: float = 0.0, plan: str = "lhs", margin: float = 0.05,
                     seed=0, stem: str = "data", orientation: str = "rpy",
                     orientation_noise_rad: float | None = None) -> list[Path]:
    """Simulate measurements of a digital twin and write them with the truth.

    Parameters
    ----------
    robot : SerialRobot or str
        Nominal robot or catalog name.
    n : int
        Number of poses (joint-space plan ``plan``: "lhs" or "mc").
    measurement : {"position", "distance", "base_position"}
    out_dir : path
        Folder; ``<stem>.csv`` and ``<stem>_truth.json`` are written there atomically.
    dh_error_mm, dh_error_deg, noise_mm, payload_kg, compliance, backlash : see :func:`make_twin`
    thermal : float
        Final temperature rise, K: the samples warm up linearly from 0 to it in order.
    n_sessions : int
        Consecutive blocks of samples labelled 0..n_sessions-1 in column ``run``.
    session_offset_mm : float
        Standard deviation of a per-session offset of the distance sensor, mm.
    margin : float
        Fraction of each joint range left out at both ends.
    seed : int or None
        One seed for errors, poses and noise.
    orientation : {"rpy", "quaternion", "rotvec", "euler:SEQ"}
        pose only: the orientation format written (:mod:`robocal.data.orientation`; angles in degrees),
        what ``robocal calibrate --orientation`` reads back.
    orientation_noise_rad : float, optional
        pose only: noise per rotation axis, rad (default ``noise_mm / 100``).

    Returns
    -------
    list of Path
        ``[csv_path, truth_json_path]``.

    Notes
    -----
    CSV columns: ``q1..qn`` (degrees for revolute joints, mm for prismatic),
    the nominal tool position in the base frame, like a controller's readout
    (``x, y, z`` beside a distance ``L``, as in RobotCali; ``x_nom, y_nom, z_nom``
    beside measured positions), the measured columns (``L``, or ``x, y, z`` in
    the instrument or base frame), ``run`` and ``temperature_k``.
    """
    if measurement not in MEASURED_COLUMNS:
        raise DataError(f"unknown measurement {measurement!r}; choose one of {', '.join(MEASURED_COLUMNS)}.")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise DataError(f"n (number of poses) must be a positive integer, got {n!r}; pass e.g. n=300.")
    if n > MAX_POSES:
        raise DataError(f"n={n} poses is more than robocal simulates in one file (at most {MAX_POSES:,}, "
                        f"about {MAX_POSES * 200 / 1e6:.0f} MB of CSV); simulate several files with different seeds.")
    if int(n_sessions) < 1 or int(n_sessions) > int(n):
        raise DataError(f"n_sessions must lie in 1..n ({n}), got {n_sessions}.")
    if isinstance(robot, str):
        from .. import robots as _robots

        robot = _robots.get(robot)
    if measurement in ("pose", "markers") or hasattr(robot, "layout") and not hasattr(robot, "dh"):
        return _simulate_chain(robot, n=int(n), measurement=measurement, out_dir=out_dir, dh_error_mm=dh_error_mm,
                               dh_error_deg=dh_error_deg, noise_mm=noise_mm, plan=plan, margin=margin, seed=seed,
                               stem=stem, orientation=orientation,
                               orientation_noise_rad=orientation_noise_rad)
    rng = np.random.default_rng(seed)
    s_twin, s_pose, s_noise = (int(x) for x in rng.integers(0, 2**31 - 1, size=3))
    twin = make_twin(robot, dh_error_mm=dh_error_mm, dh_error_deg=dh_error_deg, measurement=measurement,
                     compliance=compliance, payload_kg=payload_kg, thermal=thermal, backlash=backlash,
                     noise_mm=noise_mm, session_offset_mm=session_offset_mm, seed=s_twin)
    q = sample_joints(twin.nominal, int(n), method=plan, margin=margin, seed=s_pose)
    runs = (np.arange(int(n)) * int(n_sessions)) // int(n)
    temp = np.linspace(0.0, float(thermal), int(n))
    offsets = twin.session_offsets(runs, s_noise + 1) if measurement == "distance" else None
    y = twin.measure(q, seed=s_noise, temperature=temp, groups=runs, session_offsets=offsets)
    xyz = twin.nominal.position(q)
    rev = np.asarray(twin.nominal.revolute)
    qout = np.where(rev, np.rad2deg(q), q)
    nominal_cols = ["x", "y", "z"] if measurement == "distance" else ["x_nom", "y_nom", "z_nom"]
    cols = [f"q{i + 1}" for i in range(q.shape[1])] + nominal_cols + list(MEASURED_COLUMNS[measurement]) + ["run", "temperature_k"]
    data = np.column_stack([qout, xyz, np.reshape(y, (int(n), -1)), runs, temp])
    lines = [",".join(cols)]
    for row in data:  # writing text, not a hot path
        lines.append(",".join(repr(float(v)) if j < len(cols) - 2 or j == len(cols) - 1 else str(int(v))
                              for j, v in enumerate(row)))
    out = Path(out_dir)
    csv_path = out / f"{stem}.csv"
    json_path = out / f"{stem}_truth.json"
    truth = twin.truth()
    truth.update({"n": int(n), "plan": plan, "margin": margin, "columns": cols, "angle_unit": "deg",
                  "session_offsets_mm": offsets, "thermal_ramp_k": [0.0, float(thermal)], "seed": seed})
    write_text_atomic(csv_path, "\n".join(lines) + "\n")
    write_text_atomic(json_path, json.dumps(truth, indent=2))
    return [csv_path, json_path]


def _simulate_chain(robot, *, n, measurement, out_dir, dh_error_mm, dh_error_deg, noise_mm, plan, margin, seed,
                    stem, orientation="rpy", orientation_noise_rad=None) -> list[Path]:
    """Digital twin of a general chain (URDF, transform sequence, or a DH robot compiled to one).

    True robot: the nominal chain with every joint frame's six errors drawn uniformly in
    +-``dh_error_mm`` / +-``dh_error_deg``, the tool's likewise, and (position, pose and
    marker data) an instrument frame drawn in +-1000 mm / +-30 deg. Noise: ``noise_mm`` per
    coordinate, and ``noise_mm / 100`` rad per axis on pose orientations (robocal's default
    rotation weight of 100 mm per rad). Markers: :data:`SIM_MARKERS` on the flange.
    """
    from ..kinematics.chain_robot import as_chain_robot
    from ..kinematics.frames import matrix_to_pose, pose_to_matrix

    if measurement == "distance":
        raise DataError("simulating draw-wire distances is available for DH robots; for a general chain use "
                        "measurement 'position', 'pose' or 'markers'.")
    nominal = as_chain_robot(robot)
    lay = nominal.layout
    rng = np.random.default_rng(seed)
    s_err, s_pose, s_noise = (int(x) for x in rng.integers(0, 2**31 - 1, size=3))
    er = np.random.default_rng(s_err)
    ang = np.asarray(lay.is_angle)
    e = np.where(ang, er.uniform(-1, 1, lay.size) * np.deg2rad(dh_error_deg), er.uniform(-1, 1, lay.size) * dh_error_mm)
    base = lay.slice("base")
    if measurement == "base_position":
        e[base] = 0.0
    else:
        e[base] = np.concatenate([er.uniform(-1000, 1000, 3), er.uniform(-1, 1, 3) * np.deg2rad(30.0)])
    true = nominal.from_param_vector(e)
    q = sample_joints(nominal, int(n), method=plan, margin=margin, seed=s_pose)
    T = true.fk(q)
    nr = np.random.default_rng(s_noise)
    if measurement in ("position", "base_position"):
        y = T[:, :3, 3] + nr.normal(0, noise_mm, (n, 3))
    elif measurement == "pose":
        dR = pose_to_matrix(np.column_stack([np.zeros((n, 3)), nr.normal(0, noise_mm / 100.0 if orientation_noise_rad is None
                                                                      else float(orientation_noise_rad), (n, 3))]))[:, :3, :3]
        Tm = T.copy()
        Tm[:, :3, :3] = dR @ T[:, :3, :3]
        Tm[:, :3, 3] += nr.normal(0, noise_mm, (n, 3))
        from ..data.orientation import rpy_to_orientation

        y = matrix_to_pose(Tm)
        y = np.column_stack([y[:, :3], rpy_to_orientation(y[:, 3:], orientation, "deg")])
    else:
        off = np.asarray(SIM_MARKERS)
        pts = T[:, None, :3, 3] + np.einsum("mij,kj->mki", T[:, :3, :3], off)
        y = (pts + nr.normal(0, noise_mm, pts.shape)).reshape(n, -1)
    rev = np.asarray(nominal.revolute)
    qout = np.where(rev, np.rad2deg(q), q)
    mcols = list(MEASURED_COLUMNS[measurement])
    if measurement == "pose":
        from ..data.orientation import orientation_columns

        mcols = mcols[:3] + orientation_columns(orientation)
    cols = [f"q{i + 1}" for i in range(q.shape[1])] + mcols
    data = np.column_stack([qout, y])
    lines = [",".join(cols)] + [",".join(repr(float(v)) for v in row) for row in data]
    out = Path(out_dir)
    csv_path, json_path = out / f"{stem}.csv", out / f"{stem}_truth.json"
    truth = {"robot": nominal.name, "kind": "chain", "measurement": measurement, "n": int(n), "plan": plan,
             "margin": margin, "seed": seed, "columns": cols, "angle_unit": "deg", "noise_mm": noise_mm,
             **({"orientation": orientation} if measurement == "pose" else {}),
             "true_errors": dict(zip(lay.names, e.tolist())),
             "units": {nm: u for nm, u in zip(lay.names, lay.units)},
             "markers_mm": [list(m) for m in SIM_MARKERS] if measurement == "markers" else None}
    write_text_atomic(csv_path, "\n".join(lines) + "\n")
    write_text_atomic(json_path, json.dumps(truth, indent=2))
    return [csv_path, json_path]
