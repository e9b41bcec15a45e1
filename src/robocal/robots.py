"""Robot catalog: ``robocal.robots.get("abb_irb120")``.

Thin public face of :mod:`robocal.kinematics.catalog`; see there for each
robot's DH table, units and source.
"""

from __future__ import annotations

from .kinematics.catalog import describe, get, names

__all__ = ["get", "names", "describe"]
