"""Export a calibrated model: URDF, DH / MDH table, Universal Robots kinematics file, parameter CSV.

Every function takes plain arguments: models are a
:class:`~robocal.kinematics.Chain` or a :class:`~robocal.kinematics.SerialRobot`
(converted with :meth:`Chain.from_serial`), never a calibrator object. Inside,
lengths are millimetres and angles radians; each file format's units are
written at the border (URDF and the UR file: metres and radians; DH tables and
parameter CSV: millimetres and degrees). Every file is written atomically
(:func:`robocal.report.write_text_atomic`).

Functions
---------
:func:`export_urdf`
    A URDF of the calibrated chain: the source URDF with only the changed joint
    origins rewritten, or (no source) a fresh URDF.
:func:`fit_dh`, :func:`export_dh`
    A DH or modified-DH table (a :class:`SerialRobot`) with the same tool
    positions (and, where DH can hold it, tool orientation) as a chain; written
    in the robot-file format of :mod:`robocal.kinematics.robotfile`.
:func:`ur_kinematics`, :func:`export_ur_params`
    The ``kinematics:`` YAML that Universal Robots' ROS description and driver
    read (``kinematics_parameters_file``, as written by ``ur_calibration``).
:func:`parameter_table`, :func:`export_parameters_csv`
    Every calibration parameter: nominal, calibrated, difference, unit.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
from pathlib import Path

import numpy as np

from ..errors import DataError, ShapeError
from ..kinematics.chain import Chain
from ..kinematics.frames import pose_to_matrix
from ..kinematics.layout import ParamLayout, serial_layout
from ..kinematics.serial import SerialRobot
from ..report import write_text_atomic

__all__ = [
    "export_urdf",
    "urdf_text",
    "fit_dh",
    "export_dh",
    "ur_kinematics",
    "export_ur_params",
    "parameter_table",
    "export_parameters_csv",
    "PARAMETER_COLUMNS",
    "UR_SEGMENTS",
    "UR_JOINTS",
    "EXPORT_FORMATS",
    "calibrated_model",
    "export_calibration",
]

#: Columns of :func:`parameter_table` rows and of the CSV (those of ``runner.parameter_rows``).
PARAMETER_COLUMNS = ("name", "group", "unit", "nominal", "calibrated", "difference", "identified")
#: Keys of the UR kinematics file, one per joint, base to wrist.
UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
#: The URDF joints of ur_description the segments belong to.
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
_MM_TO_M = 1e-3
_MOVING = ("revolute", "continuous", "prismatic")


# ---------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------


def _as_chain(model, what: str) -> Chain:
    if isinstance(model, Chain):
        return model
    if isinstance(model, SerialRobot):
        return Chain.from_serial(model)
    raise DataError(f"{what} must be a Chain or a SerialRobot, got {type(model).__name__}; pass the calibrated "
                    "model itself (e.g. GeometricCalibrator.robot_ or chain.with_errors(params)).")


def _rz(a: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(a), math.sin(a)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _tz(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _ry3(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz3(a: float) -> np.ndarray:
    return _rz(a)[:3, :3]


def _inv(T: np.ndarray) -> np.ndarray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def _rpy(R) -> np.ndarray:
    """``(roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's convention), rad.

    Sequential: yaw first, then pitch and roll from the de-rotated matrix, so
    that near pitch = +-pi/2 the error of yaw is absorbed by roll and the three
    angles reproduce ``R`` to rounding (a one-shot ``atan2`` split loses up to
    ``eps / cos(pitch)`` there).
    """
    R = np.asarray(R, float)[:3, :3]
    yaw = math.atan2(R[1, 0], R[0, 0]) if math.hypot(R[1, 0], R[0, 0]) > 1e-300 else 0.0
    R1 = _rz3(yaw).T @ R
    pitch = math.atan2(-R1[2, 0], R1[0, 0])
    R2 = _ry3(pitch).T @ R1
    roll = math.atan2(R2[2, 1], R2[1, 1])
    return np.array([roll, pitch, yaw])


def _num(v: float) -> float:
    """A float for a file: exact (shortest repr round-trips), tiny rounding noise snapped to 0, no -0."""
    v = float(v)
    return 0.0 if abs(v) < 1e-15 else v + 0.0


def _s(v: float) -> str:
    return repr(_num(v))


def _vec(v) -> str:
    return " ".join(_s(x) for x in v)


def _motion(revolute: bool, axis, value: float) -> np.ndarray:
    """Joint motion: rotation about the unit ``axis`` by ``value`` rad, or translation along it by ``value`` mm."""
    a = np.asarray(axis, float)
    T = np.eye(4)
    if revolute:
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        T[:3, :3] = np.eye(3) + math.sin(value) * K + (1 - math.cos(value)) * (K @ K)
    else:
        T[:3, 3] = value * a
    return T


def _folded_origins(chain: Chain) -> np.ndarray:
    """Joint origins with each joint offset folded in: ``origin_i . J_i(offset_i)`` (n, 4, 4), mm."""
    return np.array([chain.origins[i] @ _motion(bool(chain.frame_revolute[i]), chain.axes[i], float(chain.offsets[i]))
                     for i in range(chain.n_frames)])


def _sample_q(chain: Chain, m: int, seed: int) -> np.ndarray:
    """``m`` random configurations within the limits (infinite limits: +-pi rad, +-1000 mm)."""
    rng = np.random.default_rng(seed)
    lo, hi = chain.limits[:, 0].copy(), chain.limits[:, 1].copy()
    wide = np.where(chain.revolute, np.pi, 1000.0)
    lo = np.where(np.isfinite(lo), lo, -wide)
    hi = np.where(np.isfinite(hi), hi, wide)
    return lo + (hi - lo) * rng.random((m, chain.n_joints))


def _rot_err(R1, R2) -> np.ndarray:
    """Rotation angle (rad) between stacks of rotations (..., 3, 3), accurate for small angles."""
    D = np.swapaxes(R1, -1, -2) @ R2
    s = 0.5 * np.linalg.norm(np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0],
                                       D[..., 1, 0] - D[..., 0, 1]], -1), axis=-1)
    c = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def _out_path(out_path, suffixes: tuple, what: str) -> Path:
    p = Path(out_path)
    if p.suffix.lower() not in suffixes:
        raise DataError(f"{what} file {str(p)!r}: use the suffix {' or '.join(suffixes)}, not {p.suffix!r}.")
    return p


# ---------------------------------------------------------------------------
# URDF
# ---------------------------------------------------------------------------


def _fresh_urdf(chain: Chain, robot_name: str | None = None, model: str = "calibrated") -> str:
    """A new URDF of ``chain``: links base_link, link1..n, tool0 (and world when the base is not identity);
    its header comment calls the chain the ``model`` one ("calibrated", "nominal")."""
    n = chain.n_frames
    name = robot_name or chain.name
    O = _folded_origins(chain)
    lines = ['<?xml version="1.0"?>',
             f"<!-- Written by robocal.calibrate.export.export_urdf: the {model} kinematic chain only",
             "     (no visuals, collisions or inertias). Lengths in metres, angles in radians.",
             "     Joint limit effort / velocity are placeholders (0): robocal does not know them. -->",
             *_coupling_comment(chain),
             f'<robot name="{_xml_attr(name)}">']
    links = (["world"] if not _is_identity(chain.base) else []) + ["base_link"] + [f"link{i + 1}" for i in range(n)]
    links.append("tool0")
    for lk in links:
        lines.append(f'  <link name="{lk}"/>')

    def origin(T):
        return f'    <origin xyz="{_vec(T[:3, 3] * _MM_TO_M)}" rpy="{_vec(_rpy(T))}"/>'

    if not _is_identity(chain.base):
        lines += ['  <joint name="world_to_base_link" type="fixed">', '    <parent link="world"/>',
                  '    <child link="base_link"/>', origin(chain.base), "  </joint>"]
    flim = chain.frame_limits
    for i in range(n):
        rev = bool(chain.frame_revolute[i])
        lo, hi = (float(v) for v in flim[i])
        unbounded = not (math.isfinite(lo) and math.isfinite(hi))
        jtype = "continuous" if rev and unbounded else ("revolute" if rev else "prismatic")
        parent = "base_link" if i == 0 else f"link{i}"
        lines += [f'  <joint name="{_xml_attr(chain.joint_names[i])}" type="{jtype}">',
                  f'    <parent link="{parent}"/>',
                  f'    <child link="link{i + 1}"/>', origin(O[i]), f'    <axis xyz="{_vec(chain.axes[i])}"/>']
        if jtype != "continuous":
            f = 1.0 if rev else _MM_TO_M
            big = 1e6  # m: URDF needs finite prismatic limits; robocal's are unbounded
            lo_s = _s(lo * f) if math.isfinite(lo) else repr(-big)
            hi_s = _s(hi * f) if math.isfinite(hi) else repr(big)
            note = "" if not unbounded else "  <!-- unbounded in robocal -->"
            lines.append(f'    <limit lower="{lo_s}" upper="{hi_s}" effort="0" velocity="0"/>{note}')
        if chain.mimic[i] is not None:
            lines.append("    " + _mimic_tag(chain, i))
        lines.append("  </joint>")
    lines += ['  <joint name="flange_to_tool0" type="fixed">', f'    <parent link="link{n}"/>',
              '    <child link="tool0"/>', origin(chain.tool), "  </joint>", "</robot>", ""]
    return "\n".join(lines)


def _mimic_urdf(chain: Chain, i: int) -> tuple[str, float, float]:
    """(leader, multiplier, offset) of mimic joint frame ``i`` in URDF units (m for prismatic joints)."""
    lead, m, o = chain.mimic[i]
    fu = {jn: (1.0 if r else _MM_TO_M) for jn, r in zip(chain.joint_names, chain.frame_revolute)}
    me = fu[chain.joint_names[i]]
    return lead, m * me / fu[lead], o * me


def _mimic_tag(chain: Chain, i: int) -> str:
    lead, m, o = _mimic_urdf(chain, i)
    return f'<mimic joint="{_xml_attr(lead)}" multiplier="{_s(m)}" offset="{_s(o)}"/>'


def _coupling_comment(chain: Chain) -> list:
    """XML comment lines about a chain's joint coupling (URDF has none), with a warning; [] without one."""
    if chain.coupling is None:
        return []
    import warnings

    rows = "; ".join(", ".join(_s(float(v)) for v in row) for row in chain.coupling)
    warnings.warn(f"{chain.name}: URDF has no joint coupling; the URDF's joint values are the kinematic joints "
                  f"(coupling @ controller joints, coupling rows {rows}); convert controller joints before using it.",
                  UserWarning, stacklevel=4)
    return ["<!-- Joint coupling (not expressible in URDF): the joints of this file are the KINEMATIC joints,",
            f"     q_kin = coupling @ q_controller, coupling rows (rad / mm per unit): {rows}. -->"]


def _xml_attr(s: str) -> str:
    return (str(s).replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;"))


def _is_identity(T, tol: float = 0.0) -> bool:
    return bool(np.abs(np.asarray(T, float) - np.eye(4)).max() <= tol)


def _same_transform(A, B) -> bool:
    """Equal to rounding: rotations to 1e-14, translations to 1e-11 mm (relative to their size)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    scale = max(1.0, float(np.abs(A[:3, 3]).max()), float(np.abs(B[:3, 3]).max()))
    return bool(np.abs(A[:3, :3] - B[:3, :3]).max() <= 1e-14 and np.abs(A[:3, 3] - B[:3, 3]).max() <= 1e-14 * scale)


def _parse_xml(path: Path):
    """(tree, lxml-or-not) of a URDF file, comments and whitespace kept."""
    data = path.read_bytes()
    try:
        from lxml import etree

        parser = etree.XMLParser(remove_blank_text=False, remove_comments=False, strip_cdata=False)
        try:
            root = etree.fromstring(data, parser=parser)
        except etree.XMLSyntaxError as exc:
            raise DataError(f"source URDF {str(path)!r} is not well-formed XML ({exc}).") from None
        return root.getroottree(), True
    except ImportError:  # pragma: no cover - lxml comes with yourdfpy
        import xml.etree.ElementTree as ET

        try:
            root = ET.fromstring(data, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
        except ET.ParseError as exc:
            raise DataError(f"source URDF {str(path)!r} is not well-formed XML ({exc}).") from None
        return ET.ElementTree(root), False


def _floats(s: str | None, n: int, default, where: str) -> np.ndarray:
    if s is None:
        return np.asarray(default, float)
    try:
        v = np.array([float(x) for x in s.split()], float)
    except ValueError:
        raise DataError(f"{where}: {s!r} is not {n} numbers.") from None
    if v.shape != (n,):
        raise DataError(f"{where}: {s!r} is not {n} numbers.")
    return v


def _el_origin(joint, where: str) -> np.ndarray:
    """A URDF joint's ``<origin>`` as a 4x4 in mm."""
    o = joint.find("origin")
    if o is None:
        return np.eye(4)
    xyz = _floats(o.get("xyz"), 3, (0, 0, 0), f"{where} origin xyz") * 1000.0
    rpy = _floats(o.get("rpy"), 3, (0, 0, 0), f"{where} origin rpy")
    return pose_to_matrix(np.concatenate([xyz, rpy]))


def _set_origin(joint, T: np.ndarray) -> None:
    """Write ``T`` (mm) into a joint's ``<origin>`` (created after ``<child>`` when missing)."""
    o = joint.find("origin")
    if o is None:
        kids = list(joint)
        pos = 0
        for k, c in enumerate(kids):
            if c.tag in ("parent", "child"):
                pos = k + 1
        o = joint.makeelement("origin", {})
        joint.insert(pos, o)
        if pos > 0:  # copy the layout of the element before it
            prev = kids[pos - 1]
            o.tail, prev.tail = prev.tail, prev.tail
    o.set("xyz", _vec(np.asarray(T)[:3, 3] * _MM_TO_M))
    o.set("rpy", _vec(_rpy(T)))


def _new_element(parent, tag: str, attrib: dict, index: int, indent: str):
    el = parent.makeelement(tag, attrib)
    parent.insert(index, el)
    el.tail = indent
    return el


def _urdf_rewrite(chain: Chain, src: Path, base_link, tip_link, nominal) -> str:
    tree, lxml = _parse_xml(src)
    root = tree.getroot()
    label = f"source URDF {str(src)!r}"
    if root.tag != "robot":
        raise DataError(f"{label}: the root element is <{root.tag}>, not <robot>.")
    links = [lk.get("name") for lk in root.findall("link")]
    joints = root.findall("joint")
    parent_joint = {}
    children: dict = {lk: [] for lk in links}
    for j in joints:
        par, chi = j.find("parent"), j.find("child")
        if par is None or chi is None:
            raise DataError(f"{label}: joint {j.get('name')!r} lacks <parent> or <child>.")
        parent_joint[chi.get("link")] = j
        children.setdefault(par.get("link"), []).append(j)
    meta = chain.meta or {}
    base = base_link or meta.get("base_link")
    tip = tip_link or meta.get("tip_link")
    if base is None:
        roots = [lk for lk in links if lk not in parent_joint]
        if len(roots) != 1:
            raise DataError(f"{label} has {len(roots)} root links ({', '.join(map(repr, roots))}); pass base_link=.")
        base = roots[0]
    if tip is None:
        # the tip: the child of the last chain joint, then down fixed joints while they do not branch
        byname = {j.get("name"): j for j in joints}
        last = byname.get(chain.joint_names[-1])
        if last is None:
            raise DataError(f"{label} has no joint {chain.joint_names[-1]!r} (the chain's last joint); pass the "
                            "URDF the chain was read from.")
        tip = last.find("child").get("link")
        while len(children.get(tip, [])) == 1 and children[tip][0].get("type") == "fixed":
            tip = children[tip][0].find("child").get("link")
    for lk, role in ((base, "base_link"), (tip, "tip_link")):
        if lk not in children and lk not in parent_joint:
            raise DataError(f"{label} has no link {lk!r} ({role}); links: {', '.join(map(repr, links))}.")
    path, lk = [], tip
    while lk != base:
        j = parent_joint.get(lk)
        if j is None:
            raise DataError(f"{label}: link {tip!r} is not below link {base!r}; pass base_link= / tip_link=.")
        path.append(j)
        lk = j.find("parent").get("link")
    path.reverse()
    moving = [j for j in path if (j.get("type") or "").lower() in _MOVING]
    names = [j.get("name") for j in moving]
    if names != list(chain.joint_names):
        raise DataError(
            f"{label}: the moving joints from {base!r} to {tip!r} are {names}, but the chain's joints are "
            f"{list(chain.joint_names)}; pass the URDF the chain was read from (and its base_link / tip_link), "
            "or source_urdf=False for a fresh URDF."
        )
    if nominal is not None:
        from ..kinematics.urdf import load_urdf

        nom = _as_chain(nominal, "nominal")
        file_chain = load_urdf(src, base_link=base, tip_link=tip)
        q = _sample_q(file_chain, 200, 1)
        if nom.n_joints != file_chain.n_joints:
            raise DataError(f"{label} has {file_chain.n_joints} joints from {base!r} to {tip!r}; the nominal "
                            f"model has {nom.n_joints}.")
        dev = float(np.abs(nom.position(q) - file_chain.position(q)).max())
        if dev > 1e-6:
            raise DataError(f"{label} is not the nominal model: tool positions differ by up to {dev:.3g} mm; pass the "
                            "URDF the nominal chain was read from.")
    O = _folded_origins(chain)
    k = 0
    prefix = np.eye(4)  # fixed joints since the previous moving joint (mm)
    fixed_tail = []
    first = path[0]
    for j in path:
        where = f"{label}: joint {j.get('name')!r}"
        if (j.get("type") or "").lower() not in _MOVING:
            prefix = prefix @ _el_origin(j, where)
            fixed_tail.append(j)
            continue
        fixed_tail = []
        U = _inv(prefix) @ O[k]
        if not _same_transform(U, _el_origin(j, where)):
            _set_origin(j, U)
        ax_el = j.find("axis")
        ax_file = _floats(None if ax_el is None else ax_el.get("xyz"), 3, (1, 0, 0), f"{where} axis")
        ax_file = ax_file / np.linalg.norm(ax_file)
        if np.abs(ax_file - chain.axes[k]).max() > 1e-14:
            if ax_el is None:
                ax_el = j.makeelement("axis", {})
                j.append(ax_el)
            ax_el.set("xyz", _vec(chain.axes[k]))
        if chain.mimic[k] is not None:
            lead, m, o = _mimic_urdf(chain, k)
            mi = j.find("mimic")
            if mi is None:
                mi = j.makeelement("mimic", {})
                j.append(mi)
            old = (mi.get("joint"), float(mi.get("multiplier") or 1.0), float(mi.get("offset") or 0.0))
            if old[0] != lead or abs(old[1] - m) > 1e-15 * max(1.0, abs(m)) or abs(old[2] - o) > 1e-15:
                mi.set("joint", lead)
                mi.set("multiplier", _s(m))
                mi.set("offset", _s(o))
        prefix = np.eye(4)
        k += 1
    # tool: the fixed joints after the last moving joint must compose to chain.tool
    if not _same_transform(prefix, chain.tool):
        if fixed_tail:
            last = fixed_tail[-1]
            before = np.eye(4)
            for j in fixed_tail[:-1]:
                before = before @ _el_origin(j, label)
            _set_origin(last, _inv(before) @ chain.tool)
        else:
            nm = _unique("tool0", links)
            tip_parent = tip
            idx = list(root).index(path[-1]) + 1
            indent = path[-1].tail or "\n  "
            _new_element(root, "link", {"name": nm}, idx, indent)
            jt = _new_element(root, "joint", {"name": _unique(f"{tip_parent}_to_{nm}", [j.get("name") for j in joints]),
                                              "type": "fixed"}, idx + 1, indent)
            for tag, lkn in (("parent", tip_parent), ("child", nm)):
                jt.append(jt.makeelement(tag, {"link": lkn}))
            _set_origin(jt, chain.tool)
    # base: world <- base_link
    if not _is_identity(chain.base, 1e-15):
        if (first.get("type") or "").lower() == "fixed":
            _set_origin(first, chain.base @ _el_origin(first, label))
        elif base not in parent_joint:
            nm = _unique("world", links)
            kids = list(root)
            idx = next((i for i, c in enumerate(kids) if c.tag in ("link", "joint")), 0)
            indent = (kids[idx].tail if kids else None) or "\n  "
            jt = _new_element(root, "joint", {"name": _unique(f"{nm}_to_{base}", [j.get("name") for j in joints]),
                                              "type": "fixed"}, idx, indent)
            for tag, lkn in (("parent", nm), ("child", base)):
                jt.append(jt.makeelement(tag, {"link": lkn}))
            _set_origin(jt, chain.base)
            _new_element(root, "link", {"name": nm}, idx, indent)
        else:
            raise DataError(
                f"{label}: the calibrated base (world <- {base!r}) is not the identity, but {base!r} has a parent "
                f"joint {parent_joint[base].get('name')!r} and the chain starts with a moving joint, so there is no "
                "fixed joint to hold it; read the chain from the root link (load_urdf without base_link) or "
                "export with source_urdf=False."
            )
    return _serialize(tree, lxml, src.read_text(encoding="utf-8", errors="replace"))


def _unique(name: str, taken) -> str:
    taken = set(taken)
    if name not in taken:
        return name
    k = 1
    while f"{name}_{k}" in taken:
        k += 1
    return f"{name}_{k}"


def _serialize(tree, lxml: bool, original: str) -> str:
    """The edited document: the source's own text before and after the root element, the root re-serialised."""
    if lxml:
        from lxml import etree

        body = etree.tostring(tree.getroot(), encoding="unicode", with_tail=False)
    else:  # pragma: no cover
        import xml.etree.ElementTree as ET

        body = ET.tostring(tree.getroot(), encoding="unicode")
    blank = re.sub(r"<!--.*?-->", lambda m: " " * len(m.group()), original, flags=re.S)
    m0 = re.search(r"<robot[\s>/]", blank)
    m1 = None
    for m1 in re.finditer(r"</robot\s*>", blank):
        pass
    if m0 is None:  # pragma: no cover - the parser found a <robot> root
        return body + "\n"
    head = original[: m0.start()]
    if m1 is not None and m1.start() > m0.start():
        tail = original[m1.end():]
    else:  # <robot .../> as the whole document
        tail = original[blank.index(">", m0.start()) + 1:]
    text = head + body + tail
    return text if text.endswith("\n") else text + "\n"


def urdf_text(calibrated, *, source_urdf=None, nominal=None, base_link: str | None = None,
              tip_link: str | None = None, robot_name: str | None = None, model: str = "calibrated") -> str:
    """The text :func:`export_urdf` writes (same parameters, no file)."""
    chain = _as_chain(calibrated, "calibrated")
    src = source_urdf
    if src is None and (chain.meta or {}).get("format") == "urdf" and chain.source and Path(chain.source).is_file():
        src = chain.source
    if src is None or src is False:
        return _fresh_urdf(chain, robot_name, model)
    p = Path(src)
    if not p.is_file():
        raise DataError(f"source URDF {str(p)!r} does not exist (or is not a file); check the path or pass "
                        "source_urdf=False for a fresh URDF.")
    text = _urdf_rewrite(chain, p, base_link, tip_link, nominal)
    note = _coupling_comment(chain)
    if note:  # after the XML declaration, before <robot>
        m = re.search(r"<robot[\s>/]", text)
        text = text[:m.start()] + "\n".join(note) + "\n" + text[m.start():] if m else text
    return text


def export_urdf(calibrated, out_path, *, source_urdf=None, nominal=None, base_link: str | None = None,
                tip_link: str | None = None, robot_name: str | None = None, model: str = "calibrated") -> Path:
    """Write the calibrated chain as a URDF (metres, radians).

    Parameters
    ----------
    calibrated : Chain or SerialRobot
        The calibrated model, e.g. ``nominal.with_errors(params)`` (mm, rad).
    out_path : str or path-like
        ``.urdf`` file to write (atomically).
    source_urdf : str, path-like, None or False
        The URDF the nominal chain was read from. Default (``None``): the
        chain's own ``source`` when :func:`~robocal.kinematics.urdf.load_urdf`
        made it (``meta["format"] == "urdf"``), else a fresh URDF. ``False``:
        always a fresh URDF.
    nominal : Chain or SerialRobot, optional
        With a source URDF: checked to be the model that file describes
        (tool positions equal to 1e-6 mm), so a wrong file is refused.
    base_link, tip_link : str, optional
        With a source URDF: the links the chain runs between; default the
        chain's ``meta`` (set by ``load_urdf``), else the root and the last
        chain joint's child followed down unbranched fixed joints.
    robot_name : str, optional
        Fresh URDF only: ``<robot name>``; default the chain's name.
    model : str
        Fresh URDF only: what the header comment calls the chain (``"calibrated"``; ``robocal robot-file``
        writes a catalog robot's ``"nominal"`` one).

    Returns
    -------
    Path

    Notes
    -----
    **With a source URDF** the file is the source document with only these
    edits (made on the parsed XML with lxml, so comments, visuals, inertials,
    transmissions, gazebo tags and whitespace are kept; lxml re-serialises
    attribute quoting and empty-element spacing):

    * the ``<origin xyz rpy>`` of each chain joint whose calibrated origin
      differs from the file's. Fixed joints between moving joints are left
      untouched: joint ``i``'s new origin is ``F^-1 . O_i . J_i(offset_i)``
      with ``F`` the product of the fixed origins since the previous moving
      joint, so every intermediate link frame keeps its place on its parent
      link. A joint offset is folded into the origin (URDF has none).
    * ``<axis>`` only if the chain's axis differs from the file's. A
      calibration (:meth:`Chain.with_errors`) keeps each axis in its origin
      frame and expresses an axis tilt in the origin's rpy, so the axes stay.
    * the tool: the last fixed joint after the last moving joint gets the
      origin that makes the tail compose to the calibrated tool (earlier
      fixed joints of the tail, e.g. ``flange``, stay); with no fixed joint
      there, a link ``tool0`` and a fixed joint to it are added.
    * the base (world <- base link), when not the identity: premultiplied
      onto the first joint of the path if that is fixed (e.g. ``world`` ->
      ``base_link``), else a new root link ``world`` with a fixed joint to
      the base link is added.

    Reading the file back with ``load_urdf(path, base_link=<the root>,
    tip_link=<the same tip>)`` gives the calibrated tool frames.

    **Without a source URDF** a fresh URDF is written: links ``base_link``,
    ``link1`` .. ``linkn``, ``tool0`` (and ``world`` when the base is not the
    identity), joints named as the chain's with origins ``O_i . J_i(offset_i)``,
    the chain's axes and limits (revolute joints without finite limits become
    ``continuous``; limit ``effort``/``velocity`` are placeholders 0), fixed
    joints ``world_to_base_link`` (the base) and ``flange_to_tool0`` (the
    tool). No visuals.

    rpy angles are computed so that they reproduce the rotation to rounding
    also near pitch = +-90 deg; numbers are written with full precision.
    """
    p = _out_path(out_path, (".urdf", ".xml"), "URDF")
    text = urdf_text(calibrated, source_urdf=source_urdf, nominal=nominal, base_link=base_link, tip_link=tip_link,
                     robot_name=robot_name, model=model)
    return write_text_atomic(p, text)


# ---------------------------------------------------------------------------
# DH / MDH tables
# ---------------------------------------------------------------------------


def _unit(v) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(v, u) -> np.ndarray | None:
    """``v`` made perpendicular to unit ``u`` and normalised (None if ``v`` is along ``u``)."""
    w = v - (v @ u) * u
    n = np.linalg.norm(w)
    return None if n < 1e-9 else w / n


def _common_normal(p1, u1, p2, u2, anchor, ref):
    """Common normal from line (p1, u1) to line (p2, u2).

    Returns ``(f1, f2, x, parallel)``: its feet on line 1 and line 2, its unit
    direction (sign chosen to agree with ``ref``) and whether the lines are
    parallel (then the normal through ``anchor``, a point of line 1, is used).
    """
    n = np.cross(u1, u2)
    sn = np.linalg.norm(n)
    if sn > 1e-12:
        w = p2 - p1
        den = sn * sn  # |u1 x u2|^2, not 1 - (u1.u2)^2, which cancels for nearly parallel axes
        s = np.cross(w, u2) @ n / den
        t = np.cross(w, u1) @ n / den
        f1, f2 = p1 + s * u1, p2 + t * u2
        x = n / sn
        parallel = False
    else:
        f1 = anchor
        f2 = p2 + ((anchor - p2) @ u2) * u2
        d = f2 - f1
        x = _perp(d, u1) if np.linalg.norm(d) > 1e-9 else None
        if x is None:
            x = _perp(ref, u1)
            if x is None:
                x = _perp(np.eye(3)[int(np.argmin(np.abs(u1)))], u1)
        parallel = True
    if x @ ref < 0:
        x = -x
    return f1, f2, x, parallel


def _foot(p, u, point) -> np.ndarray:
    """Foot of ``point`` on the line (p, u)."""
    return p + ((point - p) @ u) * u


def _frame(x, z, o) -> np.ndarray:
    T = np.eye(4)
    y = np.cross(z, x)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, o
    return T


def _dh_params(T: np.ndarray, convention: str) -> tuple[float, float, float, float]:
    """``(theta, d, a, alpha)`` of a relative transform that has DH (or MDH) form."""
    if convention == "dh":  # Rz(th) Tz(d) Tx(a) Rx(al): p = (a cos th, a sin th, d)
        th = math.atan2(T[1, 0], T[0, 0])
        al = math.atan2(T[2, 1], T[2, 2])
        a = T[0, 3] * math.cos(th) + T[1, 3] * math.sin(th)
        d = T[2, 3]
    else:  # Rx(al) Tx(a) Rz(th) Tz(d): p = (a, -sin al d, cos al d)
        al = math.atan2(-T[1, 2], T[2, 2])
        th = math.atan2(-T[0, 1], T[0, 0])
        a = T[0, 3]
        d = -T[1, 3] * math.sin(al) + T[2, 3] * math.cos(al)
    return th, d, a, al


def _joint_lines(chain: Chain):
    """Per joint at q = 0 (chain-base coordinates): axis frame Z_i (z = axis), moved frame M_i; tool frame."""
    n = chain.n_joints
    A = chain.error_frames
    F = np.eye(4)
    Z, M = [], []
    for i in range(n):
        F = F @ chain.origins[i]
        A4 = np.eye(4)
        A4[:3, :3] = A[i]
        Zi = F @ A4
        Mi = Zi @ (_rz(chain.offsets[i]) if chain.frame_revolute[i] else _tz(chain.offsets[i]))
        Z.append(Zi)
        M.append(Mi)
        F = Mi @ A4.T
    return Z, M, F @ chain.tool


def fit_dh(model, *, convention: str = "dh", tool_point=None, position_only: bool = False,
           n_check: int = 1000, tol_mm: float = 1e-6, tol_rad: float = 1e-9, seed: int = 0) -> SerialRobot:
    """A DH or modified-DH table with the same tool frames as a chain.

    Parameters
    ----------
    model : Chain or SerialRobot
        A SerialRobot already in ``convention`` is returned as it is.
    convention : {"dh", "mdh"}
        Standard (``Rz Tz Tx Rx``) or modified, Craig (``Rx Tx Rz Tz``).
    tool_point : array_like, shape (3,), optional
        Tool point (mm) in the chain's tool frame that stays a separate tool
        offset: the last DH frame is placed at the tool frame moved back by it
        (the flange). Default zeros for a Chain, the robot's ``tool`` for a
        SerialRobot.
    position_only : bool
        Accept a table that reproduces the tool positions but not the tool
        orientation (see Notes).
    n_check : int
        Random configurations (within the limits) of the FK check.
    tol_mm, tol_rad : float
        FK check tolerances on the tool position (mm) and orientation (rad).
    seed : int
        Seed of the check configurations.

    Returns
    -------
    SerialRobot
        Same joint order, types, limits and joint-value zero; ``base`` world
        <- DH frame 0 (4x4, mm); ``tool`` the tool point in the last frame (mm).

    Raises
    ------
    DataError
        The FK check fails: (a) the tool orientation is not expressible and
        ``position_only`` is False, or (b) two consecutive joint axes are
        nearly but not exactly parallel, so that the common normal lies far
        away and the table loses precision (DH's known singularity). The
        message names the cause and suggests the URDF or ETS/CSV exports.

    Notes
    -----
    Construction (at q = 0, the offsets applied): frame 0 has z on joint 1's
    axis, its origin at the foot of the chain base origin on that axis and x
    along the chain base's x (made perpendicular). Each later frame lies on
    the common normal of consecutive joint axes (DH: origin on axis k+1; MDH:
    on axis k), with the sign of x taken from the chain's own frames, so a
    chain made from a DH table gives that table back. Parallel axes take the
    normal through the previous origin (d = 0). Every relative placement of
    two joint-axis lines has DH form, so joint errors of any kind (axis
    shifts and tilts, offsets along and about the axis) are always
    expressible; the tool *point* always is. What DH cannot hold is a general
    tool orientation: the last DH frame's x must be perpendicular to the
    last joint axis (MDH: its z must be the last axis), and a SerialRobot's
    tool is only a point. Such a tool orientation (e.g. a calibrated tool
    rotation error) needs ``position_only=True`` (positions exact, tool frame
    roll about its z different), a URDF or an ETS robot file.
    """
    if convention not in ("dh", "mdh"):
        raise DataError(f"convention must be 'dh' (standard) or 'mdh' (modified, Craig), got {convention!r}.")
    if isinstance(model, SerialRobot):
        if model.convention == convention and (tool_point is None or np.allclose(tool_point, model.tool, 0, 0)):
            return model
        if tool_point is None:
            tool_point = model.tool
    chain = _as_chain(model, "model")
    if chain.n_frames != chain.n_joints:
        mim = ", ".join(repr(chain.joint_names[int(i)]) for i in np.flatnonzero(chain.is_mimic))
        raise DataError(f"{chain.name}: a DH table has no mimic joints ({mim} mimic others); export a URDF "
                        "(export_urdf) or an ETS robot file (save_robot_file), which keep them.")
    n = chain.n_joints
    tcp = np.zeros(3) if tool_point is None else np.asarray(tool_point, float).reshape(-1)
    if tcp.shape != (3,):
        raise ShapeError(f"tool_point must have shape (3,) (mm), got {np.shape(tool_point)}.")
    Z, M, T = _joint_lines(chain)
    flange = T.copy()
    flange[:3, 3] = T[:3, 3] - T[:3, :3] @ tcp
    P = [z[:3, 3] for z in Z]
    U = [z[:3, 2] for z in Z]
    # frame 0
    z0, p0 = U[0], P[0]
    o0 = p0 + ((np.zeros(3) - p0) @ z0) * z0
    x0 = _perp(np.eye(3)[0], z0)
    if x0 is None:
        x0 = _perp(np.eye(3)[1], z0)
    D = [_frame(x0, z0, o0)]
    if convention == "dh":
        for k in range(1, n):  # frame k on axis k+1 (index k)
            f1, f2, x, par = _common_normal(P[k - 1], U[k - 1], P[k], U[k], _foot(P[k - 1], U[k - 1], Z[k][:3, 3]),
                                            Z[k][:3, 0])
            D.append(_frame(x, U[k], f2))
        # frame n: match the flange rotation where DH allows it
        prev, un = D[-1], U[n - 1]
        Rt = flange[:3, :3]
        if abs(Rt[:, 0] @ un) < 1e-12:
            xn, zn = _unit(Rt[:, 0] - (Rt[:, 0] @ un) * un), Rt[:, 2]
            zn = _unit(zn - (zn @ xn) * xn)
        else:
            zn = Rt[:, 2]
            c = np.cross(un, zn)
            xn = c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-12 else _perp(Rt[:, 0], un)
            if xn @ Rt[:, 0] < 0:
                xn = -xn
            zn = _unit(zn - (zn @ xn) * xn)
        pn = prev[:3, 3]
        tp = flange[:3, 3] - pn
        on = pn + (tp @ un) * un + (tp @ xn) * xn
        D.append(_frame(xn, zn, on))
    else:
        frames = [D[0]]
        for k in range(n - 1):  # frame k+1 on axis k+1 (index k), x along the normal to axis k+2
            f1, f2, x, par = _common_normal(P[k], U[k], P[k + 1], U[k + 1], _foot(P[k], U[k], Z[k + 1][:3, 3]),
                                            M[k][:3, 0])
            frames.append(_frame(x, U[k], f1))
        un = U[n - 1]
        xn = _perp(flange[:3, 0], un)
        if xn is None:
            xn = _perp(flange[:3, 1], un)
        on = P[n - 1] + ((flange[:3, 3] - P[n - 1]) @ un) * un
        frames.append(_frame(xn, un, on))
        D = frames
    dh = np.array([_dh_params(_inv(D[k]) @ D[k + 1], convention) for k in range(n)])
    tool = D[n][:3, :3].T @ (T[:3, 3] - D[n][:3, 3])
    # rounding noise (1e-16 rad alphas, 1e-13 mm offsets) to exact zeros; the FK check below sees the result
    dh[:, [0, 3]] = np.where(np.abs(dh[:, [0, 3]]) < 1e-13, 0.0, dh[:, [0, 3]])
    dh[:, [1, 2]] = np.where(np.abs(dh[:, [1, 2]]) < 1e-10, 0.0, dh[:, [1, 2]])
    tool = np.where(np.abs(tool) < 1e-10, 0.0, tool)
    robot = SerialRobot(chain.name, dh, convention=convention, joint_types=chain.joint_types, limits=chain.limits,
                        base=chain.base @ D[0], tool=tool, description=chain.description, source=chain.source,
                        coupling=chain.coupling)
    # check
    q = _sample_q(chain, int(n_check), seed)
    Tc = chain.fk(q)
    Tr = robot.fk(q)
    dp = float(np.linalg.norm(Tc[:, :3, 3] - Tr[:, :3, 3], axis=1).max())
    dr = float(_rot_err(Tc[:, :3, :3], Tr[:, :3, :3]).max())
    if dp > tol_mm:
        big = [k + 1 for k in range(n) if abs(dh[k, 1]) > 1e5]
        why = (f"; joints {big} get |d| > 1e5 mm: consecutive joint axes are nearly but not exactly parallel, "
               "where the DH common normal runs off to infinity (DH's singularity)") if big else ""
        raise DataError(
            f"{chain.name}: the {convention.upper()} table does not reproduce the calibrated tool positions "
            f"(max difference {dp:.3g} mm > {tol_mm:g} mm){why}; export a URDF (export_urdf) or an ETS robot "
            "file (save_robot_file) instead, or the parameter CSV."
        )
    if dr > tol_rad and not position_only:
        raise DataError(
            f"{chain.name}: the tool orientation is not expressible as a {convention.upper()} table with a tool "
            f"point (orientation differs by up to {math.degrees(dr):.3g} deg; positions agree to {dp:.2g} mm): "
            + ("the last frame's x axis must be perpendicular to the last joint axis. " if convention == "dh" else
               "the last frame's z axis must be the last joint axis. ")
            + "Pass position_only=True to keep the positions only, or export a URDF (export_urdf) or an ETS robot "
            "file (save_robot_file) to keep the full tool frame."
        )
    if getattr(chain, "inertials", None) is not None:  # the link masses travel with the model, in its DH frames
        from ..kinematics import transfer_inertials

        robot = robot.replace(inertials=transfer_inertials(chain.inertials, chain, robot))
    return robot


def export_dh(calibrated, out_path, *, convention: str = "dh", tool_point=None, position_only: bool = False,
              angle_unit: str = "deg", length_unit: str = "mm", comment: str = "") -> Path:
    """Write the calibrated model as a DH or modified-DH robot file.

    Parameters
    ----------
    calibrated : SerialRobot or Chain
        A SerialRobot in ``convention`` is written as it is; any other model
        is converted by :func:`fit_dh` (FK checked to 1e-6 mm).
    out_path : str or path-like
        ``.yaml`` / ``.yml`` (DH table with base and tool; the format of
        :func:`robocal.kinematics.robotfile.save_robot_file`, read back by
        ``load_robot_file``) or ``.csv`` (table only: needs identity base and
        zero tool).
    convention : {"dh", "mdh"}
    tool_point, position_only
        See :func:`fit_dh`.
    angle_unit, length_unit : str
        Units declared in and used by the file; default degrees and mm.
    comment : str
        ``#`` lines at the top (a default one names robocal).

    Returns
    -------
    Path

    Raises
    ------
    DataError
        The model is not expressible as a table (see :func:`fit_dh`), or a
        CSV cannot hold its base / tool.
    """
    from ..kinematics.robotfile import robot_to_text

    p = _out_path(out_path, (".yaml", ".yml", ".csv"), "DH table")
    robot = fit_dh(calibrated, convention=convention, tool_point=tool_point, position_only=position_only)
    note = comment or (f"Calibrated {convention.upper()} table written by robocal.calibrate.export.export_dh"
                       + ("; tool orientation not kept (position_only)" if position_only else ""))
    text = robot_to_text(robot, angle_unit=angle_unit, length_unit=length_unit,
                         fmt="csv" if p.suffix.lower() == ".csv" else "yaml", comment=note)
    return write_text_atomic(p, text)


# ---------------------------------------------------------------------------
# Universal Robots
# ---------------------------------------------------------------------------


def _ur_base_frame(chain: Chain, base_frame: str | None) -> str:
    if base_frame is not None:
        if base_frame not in ("base_link_inertia", "base_link"):
            raise DataError(f"base_frame must be 'base_link_inertia' (UR's Base frame) or 'base_link' (REP-103), "
                            f"got {base_frame!r}.")
        return base_frame
    meta = chain.meta or {}
    links = list(meta.get("links") or [])
    if meta.get("format") == "urdf" and len(links) > 1 and links[0].endswith("base_link") \
            and links[1].endswith("base_link_inertia"):
        return "base_link"
    return "base_link_inertia"


def ur_kinematics(calibrated, *, tcp=None, base_frame: str | None = None, split: str = "auto",
                  hash: str | None = None) -> dict:
    """UR kinematics parameters of a 6-joint chain (what :func:`export_ur_params` writes).

    Parameters
    ----------
    calibrated : Chain or SerialRobot
        Six revolute joints, base to wrist (shoulder pan .. wrist 3).
    tcp : array_like, shape (3,), optional
        Tool point (mm) in the chain's tool frame that is *not* part of the
        flange (a TCP offset); default zeros for a Chain, the robot's ``tool``
        for a SerialRobot.
    base_frame : {"base_link_inertia", "base_link"}, optional
        What the chain's base frame is: UR's controller Base frame
        (``base_link_inertia``; DH tables such as the catalog ``ur10``) or
        ROS's REP-103 ``base_link`` (a chain read from a UR URDF at
        ``base_link``, which is ``base_link_inertia`` turned by pi about z).
        Default: ``base_link`` for a URDF chain whose path starts
        ``base_link`` -> ``base_link_inertia``, else ``base_link_inertia``.
    split : {"auto", "dh", "keep"}
        Where each link frame sits on its joint axis (the segments are not
        unique: a link frame may slide along and spin about its joint axis).
        ``"dh"``: UR's own split for chains made from DH tables
        (:meth:`Chain.from_serial`, robot files), whose link frames sit at
        the start of each DH row: the z translation of each following origin
        (along the joint axis, where it commutes with the joint) is moved in
        front of the joint, and the flange's along-axis offset into
        ``wrist_3``; so ``shoulder z = d1``, ``wrist_1 z = d4`` as in UR's
        ``default_kinematics.yaml``, and the mesh-carrying link frames of
        ``ur_description`` land where UR puts them. ``"keep"``: the chain's
        own link frames (a chain read from a UR URDF); ``wrist_3_link`` is the
        frame after the last joint and the whole tool is reported as
        ``tool``. ``"auto"``: ``"keep"`` for chains read from a URDF, else
        ``"dh"``.
    hash : str, optional
        The ``hash`` entry; default ``"robocal_<16 hex digits of the
        parameters>"``.

    Returns
    -------
    dict
        ``"kinematics"``: ``{segment: {x, y, z, roll, pitch, yaw}, "hash": str}``
        (m, rad; the file's content); ``"base"``: world <- base_link_inertia
        (4x4, mm); ``"base_link"``: world <- base_link (4x4, mm);
        ``"tool"``: wrist_3_link (= tool0) <- the chain's tool frame (4x4, mm;
        the TCP included); ``"segments"``: the six origins (6, 4, 4), mm.

    Raises
    ------
    DataError
        Not six joints, or a prismatic joint.

    Notes
    -----
    The UR description (``ur_macro.xacro``) builds ``base_link`` ->
    ``base_link_inertia`` (rpy 0 0 pi, fixed) -> six revolute joints, each
    ``<origin xyz="x y z" rpy="roll pitch yaw"/>`` then ``<axis xyz="0 0 1"/>``
    -> ``wrist_3_link`` -> ``flange`` (rpy 0 -pi/2 -pi/2) -> ``tool0`` (rpy
    pi/2 0 pi/2), the last two composing to the identity. So::

        base_link_inertia <- wrist_3_link = prod_i Trans(x_i, y_i, z_i) Rz(yaw_i) Ry(pitch_i) Rx(roll_i) Rz(q_i)

    with no joint offsets. Each chain joint's frame is turned so that its
    axis is the local z (the turn and the joint offset fold into the
    origins), then the link frames are placed on their axes as ``split``
    says. The file covers exactly
    ``base_link_inertia`` -> ``wrist_3_link``; the base (world <-
    ``base_link_inertia`` / ``base_link``) and the tool (``tool0`` <- TCP
    frame) are not in it and are returned (and written as comments).
    """
    if isinstance(calibrated, SerialRobot) and tcp is None:
        tcp = calibrated.tool
    chain = _as_chain(calibrated, "calibrated")
    if chain.coupling is not None or chain.n_frames != chain.n_joints:
        raise DataError(f"{chain.name}: the UR kinematics file has no joint coupling or mimic joints; use export_urdf "
                        "or export_dh.")
    if chain.n_joints != 6 or chain.joint_types != "RRRRRR":
        raise DataError(f"{chain.name}: the UR kinematics file holds six revolute joints (shoulder pan .. wrist 3); "
                        f"this chain has {chain.n_joints} joints ({chain.joint_types}). Use export_urdf or export_dh.")
    tcp = np.zeros(3) if tcp is None else np.asarray(tcp, float).reshape(-1)
    if tcp.shape != (3,):
        raise ShapeError(f"tcp must have shape (3,) (mm), got {np.shape(tcp)}.")
    bf = _ur_base_frame(chain, base_frame)
    if split not in ("auto", "dh", "keep"):
        raise DataError(f"split must be 'auto', 'dh' or 'keep', got {split!r}.")
    if split == "auto":
        split = "keep" if (chain.meta or {}).get("format") == "urdf" else "dh"
    A = chain.error_frames
    S = np.empty((6, 4, 4))
    prev = np.eye(4)
    for i in range(6):
        A4 = np.eye(4)
        A4[:3, :3] = A[i]
        S[i] = prev.T @ chain.origins[i] @ A4 @ _rz(chain.offsets[i])
        prev = A4
    tool = prev.T @ chain.tool  # last joint frame (z = axis) <- tool frame
    if bf == "base_link":  # express from base_link_inertia = base_link . Rz(pi)
        S[0] = _rz(math.pi).T @ S[0]
    if split == "dh":
        for i in range(5):  # the z translation of origin i+1 slides along joint i's axis: move it before joint i
            d = S[i + 1][2, 3]
            S[i] = S[i] @ _tz(d)
            S[i + 1] = _tz(-d) @ S[i + 1]
        fl_z = (tool[:3, 3] - tool[:3, :3] @ tcp)[2]
        S[5] = S[5] @ _tz(fl_z)
        tool = _tz(-fl_z) @ tool
    base_inertia = chain.base @ (_rz(math.pi) if bf == "base_link" else np.eye(4))
    kin = {}
    for seg, T in zip(UR_SEGMENTS, S):
        r = _rpy(T)
        xyz = T[:3, 3] * _MM_TO_M
        kin[seg] = {"x": _num(xyz[0]), "y": _num(xyz[1]), "z": _num(xyz[2]),
                    "roll": _num(r[0]), "pitch": _num(r[1]), "yaw": _num(r[2])}
    if hash is None:
        digest = hashlib.sha256(repr([sorted(v.items()) for v in kin.values()]).encode()).hexdigest()[:16]
        hash = f"robocal_{digest}"
    kin["hash"] = str(hash)
    return {"kinematics": kin, "base": base_inertia, "base_link": base_inertia @ _rz(math.pi),
            "tool": tool, "segments": S, "base_frame": bf}


def _pose_comment(T: np.ndarray) -> str:
    r = _rpy(T)
    return (f"xyz [{', '.join(f'{v:.9g}' for v in T[:3, 3])}] mm, "
            f"rpy [{', '.join(f'{v:.12g}' for v in r)}] rad")


def export_ur_params(calibrated, out_path, *, tcp=None, base_frame: str | None = None, split: str = "auto",
                     hash: str | None = None) -> Path:
    """Write Universal Robots' kinematics parameter file (metres, radians).

    The YAML ``kinematics: {shoulder: {x, y, z, roll, pitch, yaw}, upper_arm,
    forearm, wrist_1, wrist_2, wrist_3, hash}`` that ``ur_description`` reads
    as ``kinematics_parameters_file`` (``ur_robot_driver``'s launch argument;
    the format ``ur_calibration`` writes). Base and tool are not part of that
    file: they are written as comments at its top and returned by
    :func:`ur_kinematics`.

    Parameters
    ----------
    calibrated : Chain or SerialRobot
        Six revolute joints (UR robots); other chains raise DataError.
    out_path : str or path-like
        ``.yaml`` / ``.yml``.
    tcp, base_frame, split, hash
        See :func:`ur_kinematics`. The driver compares ``hash`` with the
        controller's own calibration checksum and logs a mismatch warning
        unless it is the robot's value (pass that to silence it).

    Returns
    -------
    Path

    Notes
    -----
    Frames: the file covers ``base_link_inertia`` (the controller's Base
    frame, pi about z from ROS's ``base_link``) to ``wrist_3_link`` (= ``tool0``
    = the flange); see :func:`ur_kinematics` for the convention.
    """
    import yaml

    p = _out_path(out_path, (".yaml", ".yml"), "UR kinematics")
    res = ur_kinematics(calibrated, tcp=tcp, base_frame=base_frame, split=split, hash=hash)
    chain = _as_chain(calibrated, "calibrated")
    head = [
        f"UR kinematics parameters of {chain.name!r}, written by robocal.calibrate.export.export_ur_params.",
        "Pass as kinematics_params_file (ur_robot_driver) / kinematics_parameters_file (ur_description).",
        "Frames: base_link_inertia (UR Base) -> wrist_3_link (= tool0, the flange); per joint",
        "  Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll) Rz(q); metres, radians.",
        "Not in this file (report them to the cell / TCP setup):",
        f"  base  world <- base_link_inertia: {_pose_comment(res['base'])}",
        f"  base  world <- base_link (REP-103): {_pose_comment(res['base_link'])}",
        f"  tool  tool0 <- calibrated tool frame: {_pose_comment(res['tool'])}",
        "The driver warns when 'hash' is not the controller's calibration checksum.",
    ]
    body = yaml.safe_dump({"kinematics": res["kinematics"]}, sort_keys=False, default_flow_style=False, width=1000)
    text = "".join(f"# {h}\n" for h in head) + body
    return write_text_atomic(p, text)


# ---------------------------------------------------------------------------
# parameter table
# ---------------------------------------------------------------------------


def parameter_table(nominal, calibrated, layout: ParamLayout | None = None, *, identified=None,
                    nominal_values=None) -> list[dict]:
    """Every calibration parameter: nominal, calibrated, difference and unit (mm or deg).

    Parameters
    ----------
    nominal : Chain or SerialRobot
        The nominal model.
    calibrated : array_like, shape (K,), or SerialRobot
        For a Chain: the error vector in ``layout`` order (mm, rad; zero =
        nominal, as :meth:`Chain.with_errors` takes it), so the nominal value
        of every chain parameter is 0. For a SerialRobot: the calibrated
        robot, or its values in ``layout`` order (:meth:`SerialRobot.param_vector`
        order first).
    layout : ParamLayout, optional
        Names, groups and units; default ``nominal.layout`` (Chain) or
        :func:`~robocal.kinematics.layout.serial_layout` (SerialRobot). It may
        extend the model's layout with further entries (e.g. measurement
        parameters) whose nominal value is 0 unless ``nominal_values`` says.
    identified : iterable of str, optional
        Names of the identified parameters; default all.
    nominal_values : array_like, shape (K,), optional
        Overrides the nominal column (layout units).

    Returns
    -------
    list of dict
        One per parameter with the keys :data:`PARAMETER_COLUMNS`
        (``runner.parameter_rows``'s): angles (unit ``"rad"`` in the layout)
        in degrees, lengths in mm, other units as they are.
    """
    if isinstance(nominal, Chain):
        lay = layout if layout is not None else nominal.layout
        base_vals = np.zeros(lay.size)
        if isinstance(calibrated, (Chain, SerialRobot)):
            raise DataError("for a Chain, pass the calibrated error vector (the parameters given to with_errors), "
                            "not a model: a calibrated chain does not record which errors made it.")
    elif isinstance(nominal, SerialRobot):
        lay = layout if layout is not None else serial_layout(nominal)
        base_vals = np.zeros(lay.size)
        pv = nominal.param_vector()
        names = nominal.param_names()
        for i, nm in enumerate(names):
            if nm in lay:
                base_vals[lay.index(nm)] = pv[i]
        if isinstance(calibrated, SerialRobot):
            cv = np.zeros(lay.size) + base_vals
            for nm, v in zip(calibrated.param_names(), calibrated.param_vector()):
                if nm in lay:
                    cv[lay.index(nm)] = v
            calibrated = cv
    else:
        raise DataError(f"nominal must be a Chain or a SerialRobot, got {type(nominal).__name__}.")
    cal = np.asarray(calibrated, float)
    if cal.shape != (lay.size,):
        raise ShapeError(f"calibrated must have shape ({lay.size},) (one value per layout parameter: "
                         f"{', '.join(lay.names[:4])}, ...), got {cal.shape}.")
    if nominal_values is not None:
        base_vals = np.asarray(nominal_values, float)
        if base_vals.shape != (lay.size,):
            raise ShapeError(f"nominal_values must have shape ({lay.size},), got {base_vals.shape}.")
    ident = None if identified is None else set(identified)
    if ident is not None:
        unknown = sorted(ident - set(lay.names))
        if unknown:
            raise DataError(f"identified names {unknown[:5]} are not in the layout.")
    rows = []
    for i, (nm, grp, unit) in enumerate(zip(lay.names, lay.groups, lay.units)):
        f = math.degrees if unit == "rad" else float
        nom, cv = float(base_vals[i]), float(cal[i])
        rows.append({"name": nm, "group": grp, "unit": "deg" if unit == "rad" else unit, "nominal": f(nom),
                     "calibrated": f(cv), "difference": f(cv - nom), "identified": ident is None or nm in ident})
    return rows


def export_parameters_csv(rows, out_path) -> Path:
    """Write parameter rows (:func:`parameter_table` or ``runner.parameter_rows``) as CSV.

    Parameters
    ----------
    rows : list of dict
        Keys :data:`PARAMETER_COLUMNS`; the uncertainty keys ``std_error,
        ci95_low, ci95_high`` of ``runner.parameter_rows`` (a calibration's
        standard error and 95 % interval of each calibrated value, mm / deg)
        follow them when present, then any other keys.
    out_path : str or path-like
        ``.csv``.

    Returns
    -------
    Path
        Header ``name,group,unit,nominal,calibrated,difference,identified`` (then
        ``std_error,ci95_low,ci95_high`` for a calibration: empty for parameters
        without an uncertainty of their own, fixed or merged by the
        identifiability test); numbers with 12 significant digits (mm and deg).
    """
    p = _out_path(out_path, (".csv",), "parameter table")
    rows = list(rows)
    if not rows:
        raise DataError("no parameter rows to write.")
    missing = [c for c in PARAMETER_COLUMNS if c not in rows[0]]
    if missing:
        raise DataError(f"parameter rows lack the column(s) {', '.join(missing)}; build them with parameter_table.")
    unc_cols = [c for c in ("std_error", "ci95_low", "ci95_high") if c in rows[0]]
    cols = list(PARAMETER_COLUMNS) + unc_cols + [k for k in rows[0] if k not in PARAMETER_COLUMNS and k not in unc_cols]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if v is None else f"{float(v):.12g}" if isinstance(v, (float, np.floating)) else v
                    for v in (r.get(c) for c in cols)])
    return write_text_atomic(p, buf.getvalue())


# ---------------------------------------------------------------------------
# a saved calibration, exported
# ---------------------------------------------------------------------------

#: formats of :func:`export_calibration` (``robocal export --format``)
EXPORT_FORMATS = ("urdf", "dh", "mdh", "ur", "csv")


def calibrated_model(calibration, *, include_base: bool = True):
    """The calibrated model of a fitted calibrator as a :class:`Chain` (errors folded) or :class:`SerialRobot`.

    Parameters
    ----------
    calibration : GeometricCalibrator, or path to ``calibration.json`` or to the folder holding it
    include_base : bool
        Keep the identified base transform (for position, pose and marker data: the
        instrument frame, world <- robot base). False resets it to the nominal base, for a
        controller or ROS model of the robot alone.

    Returns
    -------
    (nominal, calibrated, calibrator)
    """
    from .geometric import GeometricCalibrator

    cal = calibration
    if not isinstance(cal, GeometricCalibrator):
        p = Path(cal)
        cal = GeometricCalibrator.load(p / "calibration.json" if p.is_dir() else p)
    rb, nominal = cal.robot_, cal.robot_nominal_
    if hasattr(rb, "geometric"):  # a physical model: the kinematic part is exported; compliance and thermal
        rb, nominal = rb.geometric(), nominal.geometric()  # parameters are rows of the parameter CSV
    if hasattr(rb, "calibrated_chain"):
        params = np.array(rb.params)
        if not include_base:
            params[rb.layout.slice("base")] = 0.0
        return nominal.chain, rb.from_param_vector(params).calibrated_chain(), cal
    if not include_base:
        rb = rb.replace(base=nominal.base)
    return nominal, rb, cal


def export_calibration(calibration, fmt: str, out_path, *, include_base: bool = True, **kwargs) -> Path:
    """Write a calibration in one of :data:`EXPORT_FORMATS` (``robocal export``).

    Parameters
    ----------
    calibration : GeometricCalibrator, or path to ``calibration.json`` or its folder
    fmt : {"urdf", "dh", "mdh", "ur", "csv"}
        ``urdf``: for a URDF-based calibration the source file with only the changed joint
        origins rewritten (when the source file is still where it was read), else a fresh
        URDF; ``dh`` / ``mdh``: a DH / modified-DH robot file where the model is expressible
        as one (a clear error when not); ``ur``: Universal Robots' kinematics parameter file
        (6-joint UR arms); ``csv``: every parameter, nominal, calibrated, difference, unit.
    include_base : bool
        See :func:`calibrated_model`.
    **kwargs
        Passed to the format's writer.
    """
    if fmt not in EXPORT_FORMATS:
        raise DataError(f"unknown export format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}.")
    nominal, calibrated, cal = calibrated_model(calibration, include_base=include_base)
    if fmt == "csv":
        from .runner import parameter_rows

        return export_parameters_csv(parameter_rows(cal), out_path)
    if fmt == "urdf":
        src = getattr(nominal, "source", None) if isinstance(nominal, Chain) else None
        meta = getattr(nominal, "meta", None) or {}
        if src and meta.get("format") == "urdf" and Path(src).is_file():
            return export_urdf(calibrated, out_path, source_urdf=src, nominal=nominal, **kwargs)
        return export_urdf(calibrated, out_path, source_urdf=False, **kwargs)
    if fmt in ("dh", "mdh"):
        return export_dh(calibrated, out_path, convention=fmt, **kwargs)
    return export_ur_params(calibrated if isinstance(calibrated, Chain) else Chain.from_serial(calibrated),
                            out_path, **kwargs)


def left_out(calibration) -> list[str]:
    """What an export of ``calibration`` (a folder written by ``robocal calibrate``) leaves out, in words.

    A controller file holds geometry: the kept learned stage and the physical terms (joint compliance,
    backlash, thermal growth) of a staged calibration (``stages.json``) are not in it.
    """
    import json

    folder = Path(calibration)
    folder = folder if folder.is_dir() else folder.parent
    man = folder / "stages.json"
    if not man.is_file():
        return []
    try:
        stages = json.loads(man.read_text(encoding="utf-8")).get("stages", [])
    except (OSError, ValueError):
        return []
    words = {"compliance": "the joint compliance (the export is the geometry at zero load)",
             "thermal": "the thermal growth (the export is the geometry at the reference temperature)",
             "residual": "the learned joint-frame GP stage (learned_stage.pt; use robocal compensate correct)",
             "compensator": "the learned GP error compensator (learned_stage.pt; use robocal compensate correct)"}
    return [words[s] for s in stages if s in words]

