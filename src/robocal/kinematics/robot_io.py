"""JSON records of serial robots (DH :class:`SerialRobot`, :class:`ChainRobot`, :class:`Chain`).

One place for the dictionaries a saved calibration holds its robots in, so
that every module that writes or reads them (the calibrators, the physics
model, export) imports them from below. Units as in the robots: mm and rad.
"""

from __future__ import annotations

import numpy as np

__all__ = ["robot_to_dict", "robot_from_dict", "robot_param_to_dict", "robot_param_from_dict", "delta_to_dict",
           "delta_from_dict"]


def robot_to_dict(r) -> dict:
    """A kinematic robot as a JSON-able dict (a robot with its own ``to_dict`` and ``chain`` uses it).

    A DH :class:`~robocal.kinematics.serial.SerialRobot` is written as its table
    (``dh`` (n, 4) rad / mm, ``limits``, ``base``, ``tool`` (4, 4), ``inertials``, and ``coupling`` (n, n)
    only when the robot has one, so files of uncoupled robots are unchanged).
    """
    if hasattr(r, "chain"):
        return r.to_dict()
    return {
        "name": getattr(r, "name", ""),
        "convention": getattr(r, "convention", "dh"),
        "joint_types": getattr(r, "joint_types", "R" * r.n_joints),
        "dh": np.asarray(r.dh, float).tolist(),
        "limits": None if getattr(r, "limits", None) is None else np.asarray(r.limits, float).tolist(),
        "base": np.asarray(r.base, float).tolist(),
        "tool": np.asarray(r.tool, float).tolist(),
        "inertials": None if getattr(r, "inertials", None) is None else np.asarray(r.inertials, float).tolist(),
        **({} if getattr(r, "coupling", None) is None else {"coupling": np.asarray(r.coupling, float).tolist()}),
    }


def robot_from_dict(d: dict):
    """Inverse of :func:`robot_to_dict` for kinematic robots (``type`` "chain" or a DH table)."""
    from .serial import SerialRobot

    if d.get("type") == "chain":
        from .chain_robot import ChainRobot

        return ChainRobot.from_dict(d)
    return SerialRobot(d["name"], np.asarray(d["dh"], float), convention=d["convention"],
                       joint_types=d["joint_types"],
                       limits=None if d["limits"] is None else np.asarray(d["limits"], float),
                       base=np.asarray(d["base"], float), tool=np.asarray(d["tool"], float),
                       inertials=None if d.get("inertials") is None else np.asarray(d["inertials"], float),
                       coupling=None if d.get("coupling") is None else np.asarray(d["coupling"], float))


def robot_param_to_dict(r) -> dict:
    """A robot as a user gave it (SerialRobot, ChainRobot or Chain), tagged with its class."""
    from .chain import Chain
    from .chain_robot import ChainRobot

    if isinstance(r, ChainRobot):
        return {"class": "ChainRobot", "robot": r.to_dict()}
    if isinstance(r, Chain):
        return {"class": "Chain", "robot": r.to_dict()}
    if hasattr(r, "to_dict"):
        return {"class": "SerialRobot", "robot": r.to_dict()}
    return {"class": "SerialRobot", "robot": robot_to_dict(r)}


def robot_param_from_dict(d: dict):
    """Inverse of :func:`robot_param_to_dict`."""
    from .chain import Chain
    from .chain_robot import ChainRobot
    from .serial import SerialRobot

    kind = d["class"]
    if kind == "ChainRobot":
        return ChainRobot.from_dict(d["robot"])
    if kind == "Chain":
        return Chain.from_dict(d["robot"])
    if kind == "SerialRobot":
        return SerialRobot.from_dict(d["robot"])
    raise ValueError(f"unknown robot class {kind!r}")


def delta_to_dict(robot) -> dict | None:
    """A :class:`~robocal.kinematics.delta.DeltaRobot` as JSON that :func:`delta_from_dict` restores bit for bit
    (mm, rad); None stays None."""
    if robot is None:
        return None
    ws = robot.workspace
    return {"__delta_robot__": {"R": robot.R, "r": robot.r, "La": robot.La, "Lb": robot.Lb,
                                "phi_rad": robot.phi.tolist(), "limits_rad": robot.limits.tolist(),
                                "workspace": None if ws is None else [ws.radius, ws.z_min, ws.z_max],
                                "name": robot.name}}


def delta_from_dict(d):
    """Inverse of :func:`delta_to_dict`."""
    from .delta import DeltaRobot, DeltaWorkspace

    if d is None:
        return None
    r = d["__delta_robot__"]
    ws = r["workspace"]
    return DeltaRobot(R=r["R"], r=r["r"], La=r["La"], Lb=r["Lb"], phi=np.asarray(r["phi_rad"], float),
                      limits=np.asarray(r["limits_rad"], float),
                      workspace=None if ws is None else DeltaWorkspace(*ws), name=r["name"])
