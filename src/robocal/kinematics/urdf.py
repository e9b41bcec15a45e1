"""URDF front-end: the serial chain between two links of a URDF, as a :class:`Chain`.

The file is parsed with `yourdfpy <https://github.com/clemense/yourdfpy>`_
(meshes are not loaded); this module then walks the link tree itself, so that
every problem is reported in robocal's terms.

Reading rules
-------------
* The chain runs from ``base_link`` to ``tip_link``. By default ``base_link``
  is the tree's root and ``tip_link`` its single leaf; when the tree under the
  base has several leaves (grippers, sensor frames, ``tool0`` beside
  ``ee_link``) a :class:`~robocal.errors.DataError` lists them and asks for
  ``tip_link``. Links and joints off the path are ignored.
* ``revolute``, ``continuous`` and ``prismatic`` joints become chain joints,
  named by their URDF names, in path order (the columns of ``q``). ``fixed``
  joints are folded into constants (into the next joint's origin, or into
  the tool after the last joint). ``floating`` and ``planar`` joints on the
  path raise :class:`~robocal.errors.DataError` (not supported).
* A joint with ``<mimic joint="leader" multiplier="m" offset="o"/>`` (both
  optional: 1 and 0) becomes a mimic joint of the chain (see
  :class:`~robocal.kinematics.chain.Joint`): it keeps its frame and its
  calibration errors but has no column in ``q``; its value is
  ``m * q_leader + o``. The leader must be a moving joint on the path (a
  mimic of a joint off the path is refused, naming it). A prismatic mimic's
  offset is converted to mm, and a multiplier between a prismatic and a
  revolute joint to mm per rad (rad per mm). A mimic joint's ``<limit>`` is
  not used (its range follows its leader's).
* Units: URDF lengths are metres and are converted **once, here, to mm**
  (joint-origin translations and prismatic joint values and limits); angles
  stay radians. A revolute or prismatic joint needs a ``<limit>`` element
  (the URDF specification requires one); a missing ``lower`` / ``upper``
  attribute reads as 0, as in urdfdom.
* A ``continuous`` joint has no position limits in URDF; it gets
  ``continuous_limits`` (default ``(-pi, pi)``, with a
  :class:`~robocal.errors.WorkspaceWarning` saying so; pass the argument to
  choose other limits and silence the warning).

Link inertials
--------------
Each moving joint's child link, with every link rigidly attached to it
through ``fixed`` joints (recursively, on the path or off it: a flange, a
``tool0``, a sensor), is one body: its masses (``<inertial><mass value>``,
kg) and centres of mass (``<inertial><origin xyz>``, metres, converted to
mm) are lumped into one mass and one mass-weighted centre in the child link
frame (the frame the joint moves), which become :attr:`Chain.inertials`.
Links before the first moving joint do not move and are ignored; links
behind a moving joint off the path (gripper fingers) are not carried by the
chain's model and are listed in ``meta["inertials_not_carried"]``. The
rotational inertia is not used. A link without ``<inertial>`` has no mass (as
in the URDF specification); a URDF with no ``<inertial>`` on any carried link
gives ``inertials = None``.

The chain's tool frame is the ``tip_link`` frame and its base frame the
``base_link`` frame (``Chain.base`` is the identity). ``Chain.meta`` keeps the
parsed document (``meta["urdf"]``, a ``yourdfpy.URDF``) and the URDF names of
every joint on the path (``meta["path_joints"]``, fixed ones included), so an
exporter can rewrite joint origins; ``Chain.source`` is the file's path.
"""

from __future__ import annotations

import io
import math
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import DataError, WorkspaceWarning
from .chain import Chain, Joint
from .inertials import check_link_inertials, lump_bodies

__all__ = ["load_urdf", "urdf_tree", "M_TO_MM"]

#: URDF lengths are metres; robocal's are millimetres.
M_TO_MM = 1000.0
_MOVING = ("revolute", "continuous", "prismatic")
_LIST_MAX = 40


def _names(items) -> str:
    items = list(items)
    s = ", ".join(map(repr, items[:_LIST_MAX]))
    return s + (f", ... ({len(items)} in all)" if len(items) > _LIST_MAX else "")


def _looks_like_xml(s: str) -> bool:
    return s.lstrip().startswith("<")


def _parse(urdf):
    """(yourdfpy.URDF, source string) from a path, an XML string/bytes or a parsed URDF."""
    try:
        import yourdfpy
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError(f"reading URDF files needs the 'yourdfpy' package ({exc}); pip install yourdfpy") from None
    if isinstance(urdf, yourdfpy.URDF):
        return urdf, ""
    kw = dict(build_scene_graph=False, build_collision_scene_graph=False, load_meshes=False,
              load_collision_meshes=False)
    if isinstance(urdf, bytes):
        src, data, label = "<urdf string>", urdf, "the URDF string"
    elif isinstance(urdf, str) and _looks_like_xml(urdf):
        src, data, label = "<urdf string>", urdf.encode("utf-8"), "the URDF string"
    elif isinstance(urdf, (str, os.PathLike)):
        path = Path(urdf)
        if not path.is_file():
            raise DataError(f"URDF file {str(path)!r} does not exist (or is not a file); check the path.")
        src, label = str(path.resolve()), f"URDF file {str(path)!r}"
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DataError(f"{label} cannot be read ({exc}).") from None
    else:
        raise DataError(
            f"load_urdf takes a file path, a URDF XML string or a yourdfpy.URDF, got {type(urdf).__name__}."
        )
    from lxml import etree  # yourdfpy's own XML parser

    try:  # strict first: yourdfpy would otherwise "recover" a broken document silently
        root = etree.fromstring(data, parser=etree.XMLParser(remove_blank_text=True))
    except etree.XMLSyntaxError as exc:
        raise DataError(f"{label} is not well-formed XML ({exc}); fix the document.") from None
    if root.tag != "robot":
        raise DataError(f"{label}: the root element is <{root.tag}>, not <robot>; is this a URDF (xacro files must "
                        "be expanded first)?")
    fobj = io.BytesIO(data)
    import logging

    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)  # yourdfpy logs, then retries, on XML errors; we raise instead
    try:
        doc = yourdfpy.URDF.load(fobj, **kw)
    except Exception as exc:  # lxml, yourdfpy or attribute errors on malformed documents
        raise DataError(f"{label} could not be parsed as URDF ({type(exc).__name__}: {exc}); "
                        "check that it is a well-formed <robot> document.") from None
    finally:
        log.setLevel(level)
    if doc.robot is None or not doc.robot.links:
        raise DataError(f"{label} has no <link> elements; it is not a robot description.")
    return doc, src


def _tree(robot, label: str):
    """Check the link graph is a tree; return (links, parent joint of each link, children joints of each link)."""
    links = [lk.name for lk in robot.links]
    linkset = set(links)
    parent_joint: dict = {}
    children: dict = {lk: [] for lk in links}
    for j in robot.joints:
        for role, lk in (("parent", j.parent), ("child", j.child)):
            if lk not in linkset:
                raise DataError(
                    f"{label}: joint {j.name!r} names the {role} link {lk!r}, which is not defined; "
                    f"links: {_names(links)}."
                )
        if j.child in parent_joint:
            raise DataError(
                f"{label}: link {j.child!r} is the child of two joints ({parent_joint[j.child].name!r} and "
                f"{j.name!r}): a closed loop or a branch merging again, which a serial chain cannot hold; "
                f"links: {_names(links)}."
            )
        parent_joint[j.child] = j
        children[j.parent].append(j)
    return links, parent_joint, children


def _leaves_under(base: str, children: dict) -> list:
    out, stack, seen = [], [base], set()
    while stack:
        lk = stack.pop()
        if lk in seen:
            continue
        seen.add(lk)
        kids = children[lk]
        if not kids and lk != base:
            out.append(lk)
        stack.extend(j.child for j in reversed(kids))
    return out


def urdf_tree(urdf) -> dict:
    """Links of a URDF's tree: what ``base_link`` and ``tip_link`` may be.

    Parameters
    ----------
    urdf : str, path-like, bytes or yourdfpy.URDF
        A URDF file path or XML text.

    Returns
    -------
    dict
        ``"name"`` (the robot's name), ``"links"`` (all, in file order),
        ``"roots"`` (links without a parent joint), ``"leaves"`` (links without
        child joints), ``"joints"`` (``{name: type}``).
    """
    doc, src = _parse(urdf)
    links, parent_joint, children = _tree(doc.robot, src or "URDF")
    return {
        "name": doc.robot.name,
        "links": links,
        "roots": [lk for lk in links if lk not in parent_joint],
        "leaves": [lk for lk in links if not children[lk]],
        "joints": {j.name: j.type for j in doc.robot.joints},
    }


def _origin_mm(j) -> np.ndarray:
    T = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
    T[:3, 3] *= M_TO_MM
    return T


def _link_inertial(link, label: str = "URDF") -> tuple[float, np.ndarray] | None:
    """(mass kg, centre mm in the link frame) of a link's ``<inertial>``, or None without one."""
    ine = getattr(link, "inertial", None)
    if ine is None:
        return None
    m = 0.0 if ine.mass is None else float(ine.mass)
    c = np.zeros(3) if ine.origin is None else np.asarray(ine.origin, float)[:3, 3] * M_TO_MM
    if not (math.isfinite(m) and np.all(np.isfinite(c))):
        raise DataError(f"{label}: link {link.name!r} has a non-finite <inertial> mass or origin ({m} kg at "
                        f"{c.tolist()} mm); fix the link's <inertial>.")
    if m < 0:
        raise DataError(f"{label}: link {link.name!r} has a negative mass ({m:g} kg) in its <inertial>; masses are "
                        "non-negative kilograms.")
    return m, c


def _body_inertials(robot, moving: list, children: dict, label: str):
    """Lumped inertials of the body each moving path joint carries.

    Returns ``(table (n, 4) or None, links per body, links not carried)``.
    """
    links = {lk.name: lk for lk in robot.links}
    n = len(moving)
    table = np.zeros((n, 4))
    bodies, found, not_carried = [], False, []
    for i, j in enumerate(moving):
        names, ms, cs = [], [], []
        stack = [(j.child, np.eye(4))]  # (link, child-link frame <- link frame)
        while stack:
            lk, T = stack.pop()
            names.append(lk)
            mc = _link_inertial(links[lk], label)
            if mc is not None:
                found = True
                ms.append(mc[0])
                cs.append(T[:3, :3] @ mc[1] + T[:3, 3])
            for cj in reversed(children[lk]):
                if (cj.type or "").lower() == "fixed":
                    stack.append((cj.child, T @ _origin_mm(cj)))
                elif i + 1 >= n or cj is not moving[i + 1]:
                    not_carried += _subtree_with_mass(cj.child, children, links, label)
        table[i, 0], table[i, 1:] = lump_bodies(ms, cs) if ms else (0.0, np.zeros(3))
        bodies.append(names)
    if not found:
        return None, bodies, not_carried
    return check_link_inertials(table, n, label), bodies, not_carried


def _subtree_with_mass(root: str, children: dict, links: dict, label: str) -> list:
    """Links with mass in the subtree under ``root`` (``root`` included)."""
    out, stack = [], [root]
    while stack:
        lk = stack.pop()
        mc = _link_inertial(links[lk], label)
        if mc is not None and mc[0] > 0:
            out.append(lk)
        stack.extend(cj.child for cj in children[lk])
    return out


def load_urdf(urdf, *, base_link: str | None = None, tip_link: str | None = None, name: str | None = None,
              continuous_limits=None) -> Chain:
    """Read the serial chain between two links of a URDF.

    Parameters
    ----------
    urdf : str, path-like, bytes or yourdfpy.URDF
        A URDF file path, or the XML text itself (a string starting with ``<``).
    base_link : str, optional
        Link whose frame is the chain's base frame; default the tree's root.
    tip_link : str, optional
        Link whose frame is the chain's tool frame; default the single leaf
        under ``base_link``.
    name : str, optional
        Chain name; default the URDF ``<robot name>``.
    continuous_limits : (float, float), optional
        Limits (rad) given to ``continuous`` joints; default ``(-pi, pi)``
        with a :class:`~robocal.errors.WorkspaceWarning`.

    Returns
    -------
    Chain
        One joint frame per revolute / continuous / prismatic URDF joint on
        the path (named as in the URDF; lengths in mm); ``q`` has one column
        per joint that is not a mimic joint (rad, prismatic mm).
        ``source`` is the file path; ``meta`` holds ``"format": "urdf"``,
        ``"robot_name"``, ``"base_link"``, ``"tip_link"``, ``"links"`` (the
        path), ``"path_joints"`` / ``"path_joint_types"`` (all URDF joints on
        the path, fixed included), ``"inertial_links"`` (per moving joint, the
        links lumped into its body), ``"inertials_not_carried"`` (links with
        mass behind off-path moving joints) and ``"urdf"`` (the parsed
        document). ``inertials`` (n, 4): each moving joint's lumped body, mass
        kg and centre of mass mm in its child link frame (None without any
        ``<inertial>``).

    Raises
    ------
    DataError
        Unparsable document; an unknown ``base_link`` / ``tip_link`` (the
        message lists the links); several candidate tips (listed); a tip not
        below the base; a link with two parents (a loop); a floating or
        planar joint on the path; a mimic joint whose leader is not a moving
        joint on the path; a revolute or prismatic joint without
        ``<limit>``; no moving joint between the links.

    Warns
    -----
    WorkspaceWarning
        For continuous joints given the default limits.
    """
    doc, src = _parse(urdf)
    robot = doc.robot
    label = f"URDF {robot.name!r}" + (f" ({src})" if src and not src.startswith("<") else "")
    links, parent_joint, children = _tree(robot, label)
    roots = [lk for lk in links if lk not in parent_joint]
    if base_link is None:
        if len(roots) != 1:
            raise DataError(
                f"{label} has {len(roots)} root links ({_names(roots) or 'none: every link has a parent, a loop'}); "
                "pass base_link= one of them."
            )
        base = roots[0]
    else:
        base = str(base_link)
        if base not in children:
            raise DataError(f"{label} has no link {base!r} (base_link); links: {_names(links)}.")
    if tip_link is None:
        leaves = _leaves_under(base, children)
        if not leaves:
            raise DataError(f"{label}: link {base!r} (base) has no child links; choose another base_link "
                            f"among {_names(links)}.")
        if len(leaves) > 1:
            raise DataError(
                f"{label}: the tree under {base!r} branches into {len(leaves)} end links, so the tip is ambiguous; "
                f"pass tip_link= one of the candidate tip links {_names(leaves)} (or any link on the way to one)."
            )
        tip = leaves[0]
    else:
        tip = str(tip_link)
        if tip not in children:
            raise DataError(f"{label} has no link {tip!r} (tip_link); links: {_names(links)}.")
    # walk up from the tip to the base
    path_joints, lk, seen = [], tip, {tip}
    while lk != base:
        j = parent_joint.get(lk)
        if j is None:
            up = [tip] + [jj.parent for jj in path_joints]
            raise DataError(
                f"{label}: tip link {tip!r} is not below base link {base!r}; the links above {tip!r} are "
                f"{_names(reversed(up))}; choose base_link among them."
            )
        path_joints.append(j)
        lk = j.parent
        if lk in seen:  # pragma: no cover - a loop is caught by _tree (two parents) or by the root check
            raise DataError(f"{label}: the links above {tip!r} form a loop through {lk!r}.")
        seen.add(lk)
    path_joints.reverse()
    path_links = [base] + [j.child for j in path_joints]
    elements: list = []
    acc = np.eye(4)
    cont_warned = []
    on_path = {j.name: (j.type or "").lower() for j in path_joints if (j.type or "").lower() in _MOVING}
    for j in path_joints:
        acc = acc @ _origin_mm(j)
        jt = (j.type or "").lower()
        if jt == "fixed":
            continue
        if jt not in _MOVING:
            raise DataError(
                f"{label}: joint {j.name!r} between {j.parent!r} and {j.child!r} is of type {j.type!r}, which a "
                "serial chain does not support (revolute, continuous, prismatic and fixed joints are); choose "
                f"other links (path: {_names(path_links)})."
            )
        mimic = None
        if j.mimic is not None:
            lead = j.mimic.joint
            if lead not in on_path:
                where = "is not a joint of this URDF" if lead not in {jj.name for jj in robot.joints} else (
                    "is not a moving joint on the chain")
                raise DataError(
                    f"{label}: joint {j.name!r} mimics joint {lead!r}, which {where} (path: {_names(path_links)}; "
                    f"moving joints on it: {_names(on_path)}); a mimic joint's leader must be on the chain: choose "
                    f"base_link / tip_link so that the path holds {lead!r}, a tip_link before {j.child!r}, or remove "
                    "the mimic."
                )
            f_me = M_TO_MM if jt == "prismatic" else 1.0
            f_lead = M_TO_MM if on_path[lead] == "prismatic" else 1.0
            mult = 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier)
            off = 0.0 if j.mimic.offset is None else float(j.mimic.offset)
            if not (math.isfinite(mult) and math.isfinite(off)):
                raise DataError(f"{label}: joint {j.name!r} has a non-finite <mimic> multiplier or offset "
                                f"({mult}, {off}); give finite numbers.")
            mimic = (lead, mult * f_me / f_lead, off * f_me)
        axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, float)
        if jt == "continuous":
            lim_el = j.limit
            if lim_el is not None and lim_el.lower is not None and lim_el.upper is not None:
                lim = (float(lim_el.lower), float(lim_el.upper))
            elif continuous_limits is not None:
                lim = tuple(float(v) for v in continuous_limits)
            else:
                lim = (-math.pi, math.pi)
                if mimic is None:  # a mimic joint's range follows its leader
                    cont_warned.append(j.name)
            kind = "R"
        elif mimic is not None and j.limit is None:  # a mimic joint's range follows its leader
            kind, lim = ("R" if jt == "revolute" else "P"), None
        else:
            if j.limit is None:
                raise DataError(
                    f"{label}: {jt} joint {j.name!r} has no <limit> element (the URDF specification requires one); "
                    "add <limit lower=... upper=... effort=... velocity=...> or make it a continuous joint."
                )
            lo = 0.0 if j.limit.lower is None else float(j.limit.lower)
            hi = 0.0 if j.limit.upper is None else float(j.limit.upper)
            kind = "R" if jt == "revolute" else "P"
            lim = (lo, hi) if kind == "R" else (lo * M_TO_MM, hi * M_TO_MM)
        elements.append(acc)
        elements.append(Joint(j.name, kind, axis, 0.0, lim, mimic))
        acc = np.eye(4)
    if not any(isinstance(e, Joint) for e in elements):
        raise DataError(
            f"{label}: no revolute, continuous or prismatic joint between {base!r} and {tip!r} "
            f"(path: {_names(path_links)}); choose other links."
        )
    if cont_warned:
        warnings.warn(
            f"{label}: continuous joint(s) {_names(cont_warned)} have no position limits in URDF; "
            "robocal gives them (-pi, pi) rad (pass continuous_limits=(lo, hi) to choose).",
            WorkspaceWarning, stacklevel=2,
        )
    elements.append(acc)
    moving = [j for j in path_joints if (j.type or "").lower() in _MOVING]
    inertials, bodies, not_carried = _body_inertials(robot, moving, children, label)
    meta = {
        "format": "urdf", "robot_name": robot.name, "base_link": base, "tip_link": tip, "links": path_links,
        "path_joints": [j.name for j in path_joints], "path_joint_types": [j.type for j in path_joints],
        "inertial_links": bodies, "inertials_not_carried": not_carried,
        "length_unit_in_file": "m", "urdf": doc,
    }
    return Chain.from_elements(
        elements, name=name or robot.name, source=src,
        description=f"URDF robot {robot.name!r}, chain {base!r} -> {tip!r}", meta=meta, inertials=inertials,
    )
