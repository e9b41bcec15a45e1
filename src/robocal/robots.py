"""Robots by catalog name or from a robot file: ``robocal.robots.get("abb_irb120")``.

Thin public face of :mod:`robocal.kinematics.catalog` (each robot's DH table,
units and source) and of the robot-file readers
(:mod:`robocal.kinematics.robotfile`, :mod:`robocal.kinematics.urdf`):
everywhere a catalog name is accepted, a path to a ``.urdf``, ``.yaml`` /
``.yml``, ``.csv`` or ``.json`` robot file is too.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import DataError, RobocalError, UnknownNameError
from .kinematics import catalog as _catalog
from .kinematics.catalog import describe, names
from .kinematics.robotfile import ROBOT_FILE_SUFFIXES, catalog_file, load_robot_file

__all__ = ["get", "names", "describe", "is_robot_file", "is_delta", "catalog_file"]


def _catalog_key(name: str) -> str:
    return name.strip().lower().replace("-", "_").replace(" ", "_")


def is_robot_file(name_or_path) -> bool:
    """Whether ``name_or_path`` is read as a robot file rather than a catalog name.

    True for path objects, for strings ending in a robot-file suffix
    (``.urdf``, ``.yaml``, ``.yml``, ``.csv``, ``.json``) and for strings naming
    an existing file that is not a catalog name.
    """
    if isinstance(name_or_path, os.PathLike):
        return True
    if not isinstance(name_or_path, str):
        return False
    s = name_or_path.strip()
    if Path(s).suffix.lower() in ROBOT_FILE_SUFFIXES:
        return True
    return _catalog_key(s) not in _catalog.CATALOG and os.path.isfile(s)


def get(name_or_path, *, base_link: str | None = None, tip_link: str | None = None, as_chain: bool = False):
    """A fresh nominal robot, by catalog name or from a robot file.

    Parameters
    ----------
    name_or_path : str or path-like
        A catalog name (:func:`names`; case-insensitive, ``-`` and spaces read
        as ``_``) or a robot-file path (see :func:`is_robot_file`): a URDF, a
        DH / MDH table (YAML or CSV, units declared in the file), a
        transform-sequence or Delta YAML file.
    base_link, tip_link : str, optional
        For URDF files: the links the chain runs between (default the root and
        the single leaf; see :func:`robocal.kinematics.urdf.load_urdf`).
    as_chain : bool
        Return a general :class:`~robocal.kinematics.Chain` for DH robots too.

    Returns
    -------
    SerialRobot, Chain or DeltaRobot
        Catalog and DH-table robots are SerialRobots (unless ``as_chain``),
        URDF and transform-sequence files Chains, the Delta a DeltaRobot.

    Raises
    ------
    UnknownNameError
        An unknown name, listing the known names.
    DataError
        A bad robot file (see :func:`robocal.kinematics.robotfile.load_robot_file`);
        ``base_link`` / ``tip_link`` for something that is not a URDF;
        ``as_chain`` for the Delta.
    """
    if is_robot_file(name_or_path):
        return load_robot_file(name_or_path, as_chain=as_chain, base_link=base_link, tip_link=tip_link)
    if base_link is not None or tip_link is not None:
        raise DataError(f"base_link / tip_link apply to URDF files only, not to the catalog robot {name_or_path!r}.")
    if isinstance(name_or_path, str) and _catalog_key(name_or_path) not in _catalog.CATALOG:
        raise UnknownNameError(
            f"unknown robot {name_or_path!r}; known robots: {', '.join(_catalog.CATALOG)}, or a robot file path "
            f"ending in {', '.join(ROBOT_FILE_SUFFIXES)}."
        )
    robot = _catalog.get(name_or_path)
    if as_chain:
        from .kinematics.chain import Chain
        from .kinematics.serial import SerialRobot

        if not isinstance(robot, SerialRobot):
            raise DataError(f"robot {name_or_path!r} is a {type(robot).__name__}, not a serial chain; drop as_chain.")
        robot = Chain.from_serial(robot)
    return robot


def is_delta(name_or_path) -> bool:
    """Whether ``name_or_path`` names a Delta (parallel) robot: the catalog ``delta`` or a Delta robot file.

    False for serial robots and for names that cannot be read (the caller's own
    :func:`get` then says why).
    """
    try:
        return type(get(name_or_path)).__name__ == "DeltaRobot"
    except RobocalError:
        return False
