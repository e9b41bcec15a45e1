"""Robot files: DH / modified-DH tables, transform sequences and Delta robots in YAML or CSV.

Every file declares its units; the readers convert them **once, here**, to
robocal's millimetres and radians (a table whose angles have no declared
unit is refused, never guessed).

YAML, a DH or modified-DH table (gives a :class:`SerialRobot`)::

    format: robocal.robot        # optional
    version: 1                   # optional
    kind: dh                     # dh (standard) | mdh (modified, Craig)
    name: abb_irb120
    angle_unit: deg              # deg | rad      (theta, alpha, revolute limits, base rpy)
    length_unit: mm              # mm | cm | m    (d, a, prismatic limits, base xyz, tool)
    description: ...             # optional
    source: ...                  # optional
    joints:                      # one row per joint, in order
      - {theta: 0.0, d: 290.0, a: 0.0, alpha: -90.0, type: R, limits: [-165.0, 165.0]}
      - ...
    base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # optional; or {matrix: 4x4}; R = Rz Ry Rx
    tool: [0, 0, 0]                          # optional, tool point in the flange frame

Row keys: ``theta`` (the theta offset; for a prismatic joint the fixed
angle; alias ``theta_offset``), ``d``, ``a``, ``alpha`` (required), ``type``
(``R``/``P``, alias ``joint_type``; default ``R``) and ``limits: [lo, hi]``
or ``lower``/``upper`` (optional; ``null`` = unbounded; default ``(-pi, pi)``
for R and unbounded for P). Rows may also be lists, with a top-level
``columns: [theta, d, a, alpha, type, lower, upper]``.

Link inertials (optional, for the physics model): ``mass`` (kg) and ``com:
[x, y, z]`` (the link's centre of mass in the length unit, in DH frame ``i``:
the frame at the end of row ``i``; or ``com_x``, ``com_y``, ``com_z``) on
every row or on none (a file giving them on some rows only is refused). They
become :attr:`SerialRobot.inertials`.

CSV, the same table (comment lines hold the header keys)::

    # kind: dh
    # name: abb_irb120
    # angle_unit: deg
    # length_unit: mm
    theta,d,a,alpha,type,lower,upper
    0,290,0,-90,R,-165,165

Units may instead be given in the column names (``theta_deg``,
``alpha [deg]``, ``d (mm)``); they must then agree with each other and with a
declared ``angle_unit`` / ``length_unit``. Empty ``lower``/``upper`` cells mean
the default limits (both empty) or unbounded (one empty). Optional columns
``mass`` (kg; ``mass_kg`` or ``mass [kg]`` too), ``com_x``, ``com_y``,
``com_z`` (length unit) hold the link inertials, filled in every row or in
none.

YAML, an elementary-transform sequence (gives a :class:`Chain`): ``kind: ets``
with ``angle_unit``, ``length_unit`` and ``elements:``, a list in the
:meth:`Chain.from_ets` spec written in the declared units (constant ``value``,
joint ``offset`` and ``limits``, ``origin`` ``xyz``/``rpy``, the translation
of a ``transform`` ``matrix``); optional ``base`` and ``tool`` as above
(``tool`` may also be ``{xyz, rpy}`` or ``{matrix}``). Joint elements may
carry ``mass`` (kg) and ``com: [x, y, z]`` (length unit, in the frame the
joint moves: the frame right after the joint element), on every joint or on
none (:attr:`Chain.inertials`).

Joint coupling (DH / MDH tables and transform sequences, YAML and JSON):
``coupling: [[1, 0, ...], [0, 1, ...], ...]``, an n x n matrix with
kinematic joints = coupling @ controller joints (one row per kinematic
joint, one column per controller joint; for a transform sequence over its
independent joints). The robot then takes controller joints everywhere
(simulate, calibrate, compensate, plan, export); FANUC's J2/J3 interaction
``q3_kin = q3 + q2`` is the identity with a 1 in row 3, column 2. Entries are
unitless between joints of one type; an entry from a revolute to a
prismatic joint is in length unit per angle unit (and the inverse), as
declared. A matrix of the wrong shape, with NaN, or singular is refused.
CSV tables hold no coupling (write YAML).

Mimic joints (transform sequences): a joint element with ``mimic: {joint:
leader, multiplier: m, offset: o}`` follows its leader (``m * q_leader +
o``; offset in this joint's unit, multiplier in its unit per the
leader's) and has no column in ``q``; its ``limits`` are not used.

YAML, a Delta robot (gives a :class:`DeltaRobot`): ``kind: delta`` with
``R, r, La, Lb`` (length unit), optional ``phi`` (3 angles) and ``limits``
((3, 2), angle unit) and ``workspace: {radius, z_min, z_max}`` (length unit).

``.urdf`` files go to :func:`robocal.kinematics.urdf.load_urdf`; ``.json``
files written by ``SerialRobot.to_dict`` or ``Chain.to_dict`` (mm, rad) are
read too.

Each catalog robot ships as a file in ``robocal/kinematics/robots/``
(:func:`catalog_file`), written by :func:`export_catalog`
(``python -m robocal.kinematics.export_catalog``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import DataError, ModelFileError, OutputPathError, UnknownNameError
from .chain import Chain, _mimic_spec
from .delta import DeltaRobot, DeltaWorkspace
from .frames import matrix_to_pose, pose_to_matrix
from .serial import SerialRobot

__all__ = [
    "load_robot_file",
    "save_robot_file",
    "robot_to_text",
    "export_catalog",
    "catalog_file",
    "catalog_dir",
    "ROBOT_FILE_SUFFIXES",
    "ANGLE_UNITS",
    "LENGTH_UNITS",
]

_FORMAT = "robocal.robot"
_VERSION = 1
#: Suffixes the readers understand.
ROBOT_FILE_SUFFIXES = (".yaml", ".yml", ".csv", ".urdf", ".json")
#: Declared angle unit -> factor to radians.
ANGLE_UNITS = {"deg": math.pi / 180.0, "degree": math.pi / 180.0, "degrees": math.pi / 180.0,
               "rad": 1.0, "radian": 1.0, "radians": 1.0}
#: Declared length unit -> factor to millimetres.
LENGTH_UNITS = {"mm": 1.0, "millimetre": 1.0, "millimeter": 1.0, "cm": 10.0, "m": 1000.0, "metre": 1000.0,
                "meter": 1000.0}
_KINDS = ("dh", "mdh", "ets", "delta")
_COMMON_KEYS = {"format", "version", "kind", "name", "angle_unit", "length_unit", "description", "source"}
_KEYS = {
    "dh": _COMMON_KEYS | {"joints", "columns", "base", "tool", "convention", "coupling"},
    "ets": _COMMON_KEYS | {"elements", "base", "tool", "coupling"},
    "delta": _COMMON_KEYS | {"R", "r", "La", "Lb", "phi", "limits", "workspace"},
}
_KEYS["mdh"] = _KEYS["dh"]
_COL_ALIASES = {
    "theta": "theta", "theta_offset": "theta", "offset": "theta", "d": "d", "a": "a", "alpha": "alpha",
    "type": "type", "joint_type": "type", "joint": "type", "sigma": "type",
    "lower": "lower", "low": "lower", "min": "lower", "qmin": "lower",
    "upper": "upper", "high": "upper", "max": "upper", "qmax": "upper", "limits": "limits",
    "mass": "mass", "com": "com", "com_x": "com_x", "com_y": "com_y", "com_z": "com_z",
}
#: Declared mass unit (column names such as ``mass_kg``) -> factor to kg.
MASS_UNITS = {"kg": 1.0}
_COM_COLS = ("com_x", "com_y", "com_z")
_REQUIRED_COLS = ("theta", "d", "a", "alpha")
_ANGLE_COLS, _LENGTH_COLS = ("theta", "alpha"), ("d", "a", "com", "com_x", "com_y", "com_z")


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _yaml():
    try:
        import yaml
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError(f"robot files in YAML need the 'PyYAML' package ({exc}); pip install pyyaml") from None
    return yaml


def _unit(d: Mapping, key: str, table: dict, what: str, where: str, fallback: str | None = None) -> float:
    raw = d.get(key, fallback)
    if raw is None:
        ex = "deg or rad" if key == "angle_unit" else "mm or m"
        raise DataError(
            f"{where}: the {what} have no declared unit; add '{key}: {ex.split()[0]}' ({ex}) to the file header "
            f"(robocal never guesses units)."
        )
    u = str(raw).strip().lower()
    if u not in table:
        raise DataError(f"{where}: {key} {raw!r} is not a known unit; use one of {', '.join(table)}.")
    return table[u]


def _num(v, where: str, *, allow_none: bool = False) -> float:
    if v is None or (isinstance(v, str) and not v.strip()):
        if allow_none:
            return math.nan
        raise DataError(f"{where}: a number is missing.")
    if isinstance(v, bool):
        raise DataError(f"{where}: expected a number, got {v!r}.")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise DataError(f"{where}: expected a number, got {v!r}.") from None
    if math.isnan(x):
        raise DataError(f"{where}: NaN is not allowed; give a number.")
    return x


def _check_keys(d: Mapping, allowed: set, where: str) -> None:
    extra = sorted(map(str, set(d) - allowed))
    if extra:
        import difflib

        hints = []
        for k in extra:
            close = difflib.get_close_matches(k, sorted(allowed), n=1)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise DataError(f"{where}: unknown key(s) {', '.join(hints)}; allowed keys: {', '.join(sorted(allowed))}.")


def _coupling(v, revolute, A: float, L: float, where: str) -> np.ndarray | None:
    """A file's ``coupling`` matrix (file units) -> (n, n) per rad / mm, validated; None when absent."""
    from .joint_map import check_coupling

    if v is None:
        return None
    rev = np.asarray(revolute, bool)
    n = rev.size
    if not isinstance(v, (list, tuple)) or not all(isinstance(row, (list, tuple)) for row in v):
        raise DataError(f"{where}: coupling must be a list of {n} rows of {n} numbers (kinematic joints = coupling @ "
                        f"controller joints), got {v!r}.")
    rows = [[math.nan if x is None else x for x in row] for row in v]
    C = check_coupling(rows, n, f"{where}")
    f = np.where(rev, A, L)
    return C * f[:, None] / f[None, :]


def _coupling_out(C: np.ndarray, revolute, A: float, L: float) -> list:
    """Inverse of :func:`_coupling`: rows in file units."""
    f = np.where(np.asarray(revolute, bool), A, L)
    out = np.asarray(C, float) * f[None, :] / f[:, None]
    return [[float(x) + 0.0 for x in row] for row in out]


def _transform(v, L: float, A: float, where: str, *, point_ok: bool = False) -> np.ndarray | None:
    """A base / tool entry in file units -> 4x4 (mm); a 3-vector point when ``point_ok``."""
    if v is None:
        return None
    if isinstance(v, Mapping):
        if "matrix" in v:
            _check_keys(v, {"matrix"}, where)
            T = np.array(v["matrix"], dtype=float)
            if T.shape != (4, 4):
                raise DataError(f"{where}: matrix must be 4x4, got shape {T.shape}.")
            T[:3, 3] *= L
            return T
        _check_keys(v, {"xyz", "rpy"}, where)
        xyz = np.asarray(v.get("xyz", [0, 0, 0]), float) * L
        rpy = np.asarray(v.get("rpy", [0, 0, 0]), float) * A
        if xyz.shape != (3,) or rpy.shape != (3,):
            raise DataError(f"{where}: xyz and rpy need 3 numbers each.")
        return pose_to_matrix(np.concatenate([xyz, rpy]))
    a = np.asarray(v, dtype=float)
    if point_ok and a.shape == (3,):
        return a * L
    if a.shape == (4, 4):
        a = a.copy()
        a[:3, 3] *= L
        return a
    raise DataError(f"{where}: give {{xyz: [..], rpy: [..]}}, {{matrix: 4x4}}" + (" or a point [x, y, z]" if point_ok else "")
                    + f"; got {v!r}.")


# ---------------------------------------------------------------------------
# DH / MDH tables
# ---------------------------------------------------------------------------


def _col_name(raw: str) -> tuple[str, str | None]:
    """``"theta [deg]"`` -> ("theta", "deg"); ``"d_mm"`` -> ("d", "mm")."""
    s = str(raw).strip().lower()
    m = re.fullmatch(r"(.+?)\s*[\[(]\s*([a-z]+)\s*[\])]", s)
    if m:
        return m.group(1).strip().replace(" ", "_"), m.group(2)
    s = s.replace(" ", "_")
    if s in _COL_ALIASES:
        return s, None
    m = re.fullmatch(r"(.+)_([a-z]+)", s)
    if m and m.group(1) in _COL_ALIASES and (m.group(2) in ANGLE_UNITS or m.group(2) in LENGTH_UNITS
                                             or m.group(2) in MASS_UNITS):
        return m.group(1), m.group(2)
    return s, None


def _rows_from_columns(columns, rows, where) -> tuple[list[dict], dict]:
    """Rows as dicts keyed by canonical column names; units found in the column names."""
    canon, units = [], {}
    for c in columns:
        base, unit = _col_name(c)
        if base not in _COL_ALIASES:
            raise DataError(
                f"{where}: unknown column {c!r}; columns are theta, d, a, alpha (required), type, lower, upper, "
                "mass, com_x, com_y, com_z (optional)."
            )
        key = _COL_ALIASES[base]
        if key in canon:
            raise DataError(f"{where}: column {key!r} appears twice (as {c!r}).")
        canon.append(key)
        if unit is not None:
            units[key] = unit
    out = []
    for i, r in enumerate(rows):
        if isinstance(r, Mapping):
            raise DataError(f"{where}: row {i + 1} is a mapping but the file gives 'columns'; use lists or drop 'columns'.")
        r = list(r)
        if len(r) != len(canon):
            raise DataError(f"{where}: row {i + 1} has {len(r)} values for {len(canon)} columns ({', '.join(canon)}).")
        out.append(dict(zip(canon, r)))
    return out, units


def _table(rows: list, head: Mapping, where: str, units: dict | None = None) -> SerialRobot:
    """Build a SerialRobot from canonical rows and the header (kind, units, base, tool, ...)."""
    kind = str(head.get("kind") or head.get("convention") or "").lower()
    if kind not in ("dh", "mdh"):
        raise DataError(f"{where}: kind must be 'dh' (standard) or 'mdh' (modified, Craig) for a DH table, "
                        f"got {head.get('kind')!r}.")
    units = dict(units or {})
    if not rows:
        raise DataError(f"{where}: the table has no joint rows.")
    # rows -> canonical keys
    canon_rows = []
    for i, r in enumerate(rows):
        if not isinstance(r, Mapping):
            raise DataError(
                f"{where}: joint row {i + 1} must be a mapping such as {{theta: 0, d: 290, a: 0, alpha: -90}} "
                "(or give 'columns' and list rows)."
            )
        cr = {}
        for k, v in r.items():
            base, unit = _col_name(k)
            if base not in _COL_ALIASES:
                raise DataError(
                    f"{where}: joint row {i + 1} has the unknown key {k!r}; keys are theta, d, a, alpha (required), "
                    "type, limits or lower/upper, mass and com (optional)."
                )
            key = _COL_ALIASES[base]
            cr[key] = v
            if unit is not None:
                if units.get(key, unit) != unit:
                    raise DataError(f"{where}: column {key!r} is declared in both {units[key]!r} and {unit!r}.")
                units[key] = unit
        canon_rows.append(cr)
    present = set().union(*[set(r) for r in canon_rows])
    missing = [c for c in _REQUIRED_COLS if c not in present]
    if missing:
        raise DataError(
            f"{where}: the table lacks the column(s) {', '.join(missing)}; a DH table needs theta, d, a, alpha "
            f"(found: {', '.join(sorted(present)) or 'none'})."
        )
    for i, r in enumerate(canon_rows):
        miss = [c for c in _REQUIRED_COLS if c not in r]
        if miss:
            raise DataError(f"{where}: joint row {i + 1} lacks {', '.join(miss)}.")
    # units: header, then column-name units (must agree)
    col_angle = {units[c] for c in _ANGLE_COLS if c in units}
    col_length = {units[c] for c in _LENGTH_COLS if c in units}
    for cols_units, key, table, what in ((col_angle, "angle_unit", ANGLE_UNITS, "angles"),
                                        (col_length, "length_unit", LENGTH_UNITS, "lengths")):
        bad = [u for u in cols_units if u not in table]
        if bad:
            raise DataError(f"{where}: {what} columns are declared in {bad[0]!r}, which is not an {key[:-5]} unit "
                            f"({', '.join(table)}).")
        factors = {table[u] for u in cols_units}
        if head.get(key) is not None and str(head[key]).strip().lower() in table:
            factors.add(table[str(head[key]).strip().lower()])
        if len(factors) > 1:
            raise DataError(f"{where}: the {what} are declared in conflicting units ({', '.join(sorted(cols_units))}"
                            f", header {key}: {head.get(key)!r}); declare one.")
    A = _unit(head, "angle_unit", ANGLE_UNITS, "angles (theta, alpha, revolute limits)", where,
              fallback=next(iter(col_angle), None))
    L = _unit(head, "length_unit", LENGTH_UNITS, "lengths (d, a, prismatic limits)", where,
              fallback=next(iter(col_length), None))
    n = len(canon_rows)
    dh = np.empty((n, 4))
    types = []
    lim = np.empty((n, 2))
    for i, r in enumerate(canon_rows):
        w = f"{where}: joint row {i + 1}"
        t = str(r.get("type", "R") or "R").strip().upper()
        t = {"REVOLUTE": "R", "PRISMATIC": "P", "0": "R", "1": "P"}.get(t, t)
        if t not in ("R", "P"):
            raise DataError(f"{w}: type must be R (revolute) or P (prismatic), got {r.get('type')!r}.")
        types.append(t)
        dh[i] = [_num(r["theta"], f"{w} theta") * A, _num(r["d"], f"{w} d") * L, _num(r["a"], f"{w} a") * L,
                 _num(r["alpha"], f"{w} alpha") * A]
        f = A if t == "R" else L
        if "limits" in r and ("lower" in r or "upper" in r):
            raise DataError(f"{w}: give either limits: [lo, hi] or lower/upper, not both.")
        default = (-math.pi, math.pi) if t == "R" else (-math.inf, math.inf)
        if "limits" in r and r["limits"] is not None:
            lv = r["limits"]
            if not isinstance(lv, (list, tuple)) or len(lv) != 2:
                raise DataError(f"{w}: limits must be [lower, upper] (null for unbounded), got {lv!r}.")
            lo, hi = lv
        elif r.get("lower") is not None or r.get("upper") is not None:
            lo, hi = r.get("lower"), r.get("upper")
        else:
            lo = hi = None
        if ("limits" in r and r["limits"] is None) or (lo is None and hi is None and "limits" not in r):
            lim[i] = default
        else:  # null / empty entries: unbounded on that side
            lo_v = _num(lo, f"{w} lower limit", allow_none=True)
            hi_v = _num(hi, f"{w} upper limit", allow_none=True)
            lim[i] = (-math.inf if math.isnan(lo_v) else lo_v * f, math.inf if math.isnan(hi_v) else hi_v * f)
    base = _transform(head.get("base"), L, A, f"{where}: base")
    tool = head.get("tool")
    if tool is not None:
        tool = np.asarray(tool, float)
        if tool.shape != (3,):
            raise DataError(f"{where}: tool must be a point [x, y, z] (length unit) for a DH table, got {head['tool']!r}.")
        tool = tool * L
    mu = units.get("mass")
    if mu is not None and mu not in MASS_UNITS:
        raise DataError(f"{where}: the mass column is declared in {mu!r}; masses are in kg ({', '.join(MASS_UNITS)}).")
    ine = _row_inertials(canon_rows, L, where, "joint row", "DH frame i, the frame at the end of the row")
    name = str(head.get("name") or "robot")
    coupling = _coupling(head.get("coupling"), [t == "R" for t in types], A, L, where)
    return SerialRobot(
        name, dh, convention=kind, joint_types="".join(types), limits=lim, base=base,
        tool=tool, description=str(head.get("description") or ""), source=str(head.get("source") or ""),
        inertials=None if ine is None else _checked_inertials(ine, f"{where} ({name})"), coupling=coupling,
    )


def _blank(v) -> bool:
    return v is None or (isinstance(v, str) and not v.strip())


def _row_inertials(rows: list, L: float, where: str, what: str, frame: str) -> np.ndarray | None:
    """(n, 4) inertials (kg, mm) from rows' ``mass`` / ``com`` (or ``com_x .. com_z``) keys; None if no row has them.

    All rows or none must give them (a partial table is refused naming the rows).
    """
    given, missing = [], []
    out = np.zeros((len(rows), 4))
    for i, r in enumerate(rows):
        w = f"{where}: {what} {i + 1}"
        has_com = not _blank(r.get("com"))
        has_cxyz = [not _blank(r.get(k)) for k in _COM_COLS]
        if has_com and any(has_cxyz):
            raise DataError(f"{w}: give the centre of mass either as com: [x, y, z] or as com_x, com_y, com_z, "
                            "not both.")
        any_here = (not _blank(r.get("mass"))) or has_com or any(has_cxyz)
        if not any_here:
            missing.append(i + 1)
            continue
        given.append(i + 1)
        if _blank(r.get("mass")):
            raise DataError(f"{w}: a centre of mass without 'mass'; give the link mass (kg) too.")
        if not has_com and not all(has_cxyz):
            raise DataError(f"{w}: 'mass' without a centre of mass; give com: [x, y, z] (length unit, {frame}).")
        if has_com:
            c = r["com"]
            if not isinstance(c, (list, tuple)) or len(c) != 3:
                raise DataError(f"{w}: com must be [x, y, z] (length unit, {frame}), got {c!r}.")
        else:
            c = [r[k] for k in _COM_COLS]
        out[i, 0] = _num(r["mass"], f"{w} mass")
        out[i, 1:] = [_num(v, f"{w} com") * L for v in c]
    if not given:
        return None
    if missing:
        raise DataError(
            f"{where}: link inertials (mass, com) are given for {what}(s) {given} but not for {missing}; give "
            f"them for every joint (0 kg for a massless link) or for none."
        )
    return out


def _checked_inertials(ine: np.ndarray, where: str) -> np.ndarray:
    from .inertials import check_link_inertials

    return check_link_inertials(ine, ine.shape[0], where)


def _read_csv(text: str, where: str) -> SerialRobot:
    head: dict = {}
    body = []
    for ln in text.splitlines():
        s = ln.strip()
        if s.startswith("#"):
            m = re.fullmatch(r"#\s*([A-Za-z_]+)\s*[:=]\s*(.*?)\s*", s)
            if m:
                head[m.group(1).lower()] = m.group(2)
            continue
        if s:
            body.append(ln)
    _check_keys(head, _KEYS["dh"] - {"joints", "columns", "base", "tool", "coupling"}, f"{where} (header comments)")
    head.setdefault("kind", head.get("convention"))
    if head.get("kind") is None:
        raise DataError(f"{where}: declare the convention with a comment line '# kind: dh' (standard) or "
                        "'# kind: mdh' (modified).")
    rows = list(csv.reader(io.StringIO("\n".join(body))))
    if not rows:
        raise DataError(f"{where}: no header row (theta, d, a, alpha, type, lower, upper) and no joint rows.")
    table, units = _rows_from_columns(rows[0], rows[1:], where)
    for r in table:
        for k in ("lower", "upper", "mass") + _COM_COLS:
            if k in r and str(r[k]).strip() == "":
                r[k] = None
    if head.get("name") is None:
        head["name"] = Path(where).stem
    return _table(table, head, where, units)


# ---------------------------------------------------------------------------
# ETS and Delta
# ---------------------------------------------------------------------------


def _scale_limits(lv, f, where):
    if lv is None:
        return None
    if not isinstance(lv, (list, tuple)) or len(lv) != 2:
        raise DataError(f"{where}: limits must be [lower, upper] (null for unbounded), got {lv!r}.")
    return [None if v is None else _num(v, f"{where} limits") * f for v in lv]


def _ets_elements(elements, A: float, L: float, where: str) -> tuple[list, np.ndarray | None]:
    """Elements in mm / rad for :meth:`Chain.from_ets`, and the joints' inertials (n, 4) (or None)."""
    if not isinstance(elements, list) or not elements:
        raise DataError(f"{where}: 'elements' must be a non-empty list of transforms and joints.")
    out = []
    joint_rows = []
    items = []
    for k, it in enumerate(elements):
        w = f"{where}: element {k}"
        if isinstance(it, list) and it and isinstance(it[0], str):
            d = {"type": it[0]}
            if len(it) >= 2:
                if isinstance(it[1], str):
                    d["joint"] = it[1]
                else:
                    d["value"] = it[1]
            if len(it) == 3 and isinstance(it[2], Mapping):
                d.update(it[2])
            elif len(it) > 3 or len(it) == 3:
                raise DataError(f"{w}: a list element is [type, value] or [type, joint_name, {{options}}], got {it!r}.")
            it = d
        if not isinstance(it, Mapping):
            raise DataError(f"{w}: expected a mapping such as {{type: tz, value: 290}}, got {it!r}.")
        items.append(dict(it))
    # joint units by name (a mimic's leader may come later)
    unit_of, njoint = {}, 0
    for d in items:
        kind = str(d.get("type", "")).lower()
        if kind in ("revolute", "prismatic") or d.get("joint", d.get("name")) is not None:
            njoint += 1
            jn = d.get("joint", d.get("name"))
            unit_of[str(jn) if jn is not None else f"j{njoint}"] = L if kind in ("tx", "ty", "tz", "prismatic") else A
    for k, d in enumerate(items):
        w = f"{where}: element {k}"
        kind = str(d.get("type", "")).lower()
        is_joint = kind in ("revolute", "prismatic") or d.get("joint", d.get("name")) is not None
        if kind in ("tx", "ty", "tz", "prismatic"):
            f = L
        elif kind in ("rx", "ry", "rz", "revolute"):
            f = A
        else:
            f = None
        if "value" in d and f is not None:
            d["value"] = _num(d["value"], f"{w} value") * f
        if is_joint and f is not None:
            if "offset" in d:
                d["offset"] = _num(d["offset"], f"{w} offset") * f
            if "limits" in d:
                d["limits"] = _scale_limits(d["limits"], f, w)
            if d.get("mimic") is not None:
                lead, m, o = _mimic_spec(d["mimic"], w)
                if lead not in unit_of:
                    raise DataError(f"{w}: mimic names the joint {lead!r}, which the file does not have; joints: "
                                    f"{', '.join(map(repr, unit_of))}.")
                d["mimic"] = {"joint": lead, "multiplier": m * f / unit_of[lead], "offset": o * f}
        if kind == "origin":
            if "xyz" in d:
                d["xyz"] = (np.asarray(d["xyz"], float) * L).tolist()
            if "rpy" in d:
                d["rpy"] = (np.asarray(d["rpy"], float) * A).tolist()
        if kind == "transform" and "matrix" in d:
            T = np.array(d["matrix"], float)
            if T.shape == (4, 4):
                T[:3, 3] *= L
            d["matrix"] = T
        phys = {k: d.pop(k) for k in ("mass", "com") if k in d}
        if is_joint:
            joint_rows.append(phys)
        elif phys:
            raise DataError(f"{w} ({kind}): 'mass' and 'com' belong on joint elements (the link a joint moves); "
                            "move them to the joint.")
        out.append(d)
    ine = _row_inertials(joint_rows, L, where, "joint element", "the frame the joint moves")
    return out, ine


def _read_ets(d: Mapping, where: str) -> Chain:
    A = _unit(d, "angle_unit", ANGLE_UNITS, "angles (rotations, revolute offsets and limits)", where)
    L = _unit(d, "length_unit", LENGTH_UNITS, "lengths (translations, prismatic offsets and limits)", where)
    if "elements" not in d:
        raise DataError(f"{where}: a transform-sequence file needs 'elements:' (a list in the Chain.from_ets spec).")
    els, ine = _ets_elements(d["elements"], A, L, where)
    base = _transform(d.get("base"), L, A, f"{where}: base")
    tool = _transform(d.get("tool"), L, A, f"{where}: tool", point_ok=True)
    name = str(d.get("name") or "chain")
    chain = Chain.from_ets(els, name=name, base=base, tool=tool,
                           description=str(d.get("description") or ""), source=str(d.get("source") or ""),
                           inertials=None if ine is None else _checked_inertials(ine, f"{where} ({name})"))
    if d.get("coupling") is not None:
        chain = chain.replace(coupling=_coupling(d["coupling"], chain.revolute, A, L, where))
    return chain


def _read_delta(d: Mapping, where: str) -> DeltaRobot:
    A = _unit(d, "angle_unit", ANGLE_UNITS, "angles (phi, limits)", where)
    L = _unit(d, "length_unit", LENGTH_UNITS, "lengths (R, r, La, Lb, workspace)", where)
    miss = [k for k in ("R", "r", "La", "Lb") if k not in d]
    if miss:
        raise DataError(f"{where}: a Delta robot file needs R, r, La, Lb; missing {', '.join(miss)}.")
    kw = {k: _num(d[k], f"{where}: {k}") * L for k in ("R", "r", "La", "Lb")}
    if "phi" in d:
        kw["phi"] = np.asarray(d["phi"], float) * A
    if "limits" in d:
        kw["limits"] = np.asarray(d["limits"], float) * A
    ws = d.get("workspace")
    if ws is not None:
        if not isinstance(ws, Mapping):
            raise DataError(f"{where}: workspace must be {{radius, z_min, z_max}}, got {ws!r}.")
        _check_keys(ws, {"radius", "z_min", "z_max"}, f"{where}: workspace")
        kw["workspace"] = DeltaWorkspace(*(_num(ws.get(k), f"{where}: workspace {k}") * L
                                           for k in ("radius", "z_min", "z_max")))
    return DeltaRobot(name=str(d.get("name") or "delta"), **kw)


def _read_mapping(d, where: str):
    if isinstance(d, list):
        raise DataError(
            f"{where}: the file is a bare list; write a mapping with 'kind: ets', 'angle_unit', 'length_unit' and "
            "'elements:' (the list), so the units are declared."
        )
    if not isinstance(d, Mapping):
        raise DataError(f"{where}: expected a YAML mapping (kind, name, units, ...), got {type(d).__name__}.")
    fmt = d.get("format", _FORMAT)
    if fmt != _FORMAT or int(d.get("version", _VERSION) or _VERSION) > _VERSION:
        raise ModelFileError(f"{where}: format {fmt!r} version {d.get('version')!r}; this robocal reads "
                             f"{_FORMAT!r} up to version {_VERSION}.")
    kind = d.get("kind")
    if kind is None:
        kind = "ets" if "elements" in d else d.get("convention") if "joints" in d else None
    kind = str(kind).lower() if kind is not None else None
    if kind not in _KINDS:
        raise DataError(f"{where}: kind must be one of {', '.join(_KINDS)}, got {d.get('kind')!r}.")
    _check_keys(d, _KEYS[kind], where)
    if kind in ("dh", "mdh"):
        if "joints" not in d:
            raise DataError(f"{where}: a DH table file needs 'joints:' (one row per joint).")
        head = dict(d, kind=kind)
        rows, units = d["joints"], {}
        if not isinstance(rows, list):
            raise DataError(f"{where}: 'joints' must be a list of rows, got {type(rows).__name__}.")
        if "columns" in d:
            rows, units = _rows_from_columns(d["columns"], rows, where)
        return _table(rows, head, where, units)
    if kind == "ets":
        return _read_ets(d, where)
    return _read_delta(d, where)


# ---------------------------------------------------------------------------
# public reader
# ---------------------------------------------------------------------------


def load_robot_file(path, *, as_chain: bool = False, base_link: str | None = None, tip_link: str | None = None):
    """Read a robot file: DH / MDH table, transform sequence, Delta robot, URDF or JSON.

    Parameters
    ----------
    path : str or path-like
        ``.yaml`` / ``.yml`` (any kind), ``.csv`` (DH / MDH table), ``.urdf``
        or ``.json`` (``SerialRobot.to_dict`` / ``Chain.to_dict`` output).
        Units as declared in the file; converted to mm and rad here.
    as_chain : bool
        Return a :class:`Chain` for DH / MDH tables too (via
        :meth:`Chain.from_serial`).
    base_link, tip_link : str, optional
        For URDF files only: the links the chain runs between (see
        :func:`robocal.kinematics.urdf.load_urdf`).

    Returns
    -------
    SerialRobot, Chain or DeltaRobot
        A DH / MDH table gives a :class:`SerialRobot` (so the DH calibrator
        works with it) unless ``as_chain``; a transform sequence or URDF a
        :class:`Chain`; a Delta file a :class:`DeltaRobot`.

    Raises
    ------
    DataError
        Missing file, unknown suffix, undeclared or unknown units, missing
        columns, unknown keys, bad values.
    ModelFileError
        A file of another format or a newer version.
    """
    p = Path(path)
    where = str(p)
    suffix = p.suffix.lower()
    if suffix not in ROBOT_FILE_SUFFIXES:
        raise DataError(f"robot file {where!r}: unknown suffix {p.suffix!r}; use one of {', '.join(ROBOT_FILE_SUFFIXES)}.")
    if not p.is_file():
        raise DataError(f"robot file {where!r} does not exist (or is not a file); check the path.")
    if suffix != ".urdf" and (base_link is not None or tip_link is not None):
        raise DataError(f"robot file {where!r}: base_link / tip_link apply to URDF files only.")
    if suffix == ".urdf":
        from .urdf import load_urdf

        return load_urdf(p, base_link=base_link, tip_link=tip_link)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"robot file {where!r} cannot be read ({exc}).") from None
    if suffix == ".csv":
        robot = _read_csv(text, where)
    elif suffix == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DataError(f"robot file {where!r} is not valid JSON ({exc}).") from None
        if isinstance(d, Mapping) and d.get("format") == "robocal.chain":
            robot = Chain.from_dict(d)
        elif isinstance(d, Mapping) and "dh" in d:
            robot = SerialRobot.from_dict(d)
        elif isinstance(d, Mapping) and d.get("format", _FORMAT) == _FORMAT and "kind" in d:
            robot = _read_mapping(d, where)
        else:
            raise DataError(f"robot file {where!r}: JSON must be SerialRobot.to_dict or Chain.to_dict output.")
    else:
        yaml = _yaml()
        try:
            d = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise DataError(f"robot file {where!r} is not valid YAML ({exc}).") from None
        robot = _read_mapping(d, where)
    if isinstance(robot, SerialRobot) and not robot.source:
        robot = robot.replace(source=str(p.resolve()))
    if isinstance(robot, Chain) and not robot.source:
        robot = robot.replace(source=str(p.resolve()))
    if as_chain and isinstance(robot, SerialRobot):
        robot = Chain.from_serial(robot)
    return robot


# ---------------------------------------------------------------------------
# writer
# ---------------------------------------------------------------------------


def _out_num(x: float, f: float):
    """Value ``x`` (mm or rad) in file units (``x / f``), as short as reads back to the same float."""
    x = float(x)
    if not math.isfinite(x):
        return None
    if f == 1.0:
        return x + 0.0
    y = math.degrees(x) if f == ANGLE_UNITS["deg"] else x / f
    for nd in (6, 9, 12):
        c = round(y, nd) + 0.0
        if c * f == x:  # the readers multiply by f
            return c
    return y


def _header(robot, kind: str, angle_unit: str, length_unit: str, comment: str) -> str:
    yaml = _yaml()
    head = {"format": _FORMAT, "version": _VERSION, "kind": kind, "name": robot.name,
            "angle_unit": angle_unit, "length_unit": length_unit}
    desc = getattr(robot, "description", "")
    src = getattr(robot, "source", "")
    if desc:
        head["description"] = desc
    if src:
        head["source"] = src
    lines = "".join(f"# {c}\n" for c in comment.splitlines()) if comment else ""
    return lines + yaml.safe_dump(head, sort_keys=False, allow_unicode=True, width=1000)


def _flow(obj) -> str:
    """One-line YAML of ``obj`` (flow style; no document-end marker for scalars)."""
    s = _yaml().safe_dump(obj, default_flow_style=True, sort_keys=False, width=10000).strip()
    return s[:-3].rstrip() if s.endswith("\n...") or s.endswith("...") and "\n" in s else s


def _transform_entry(T: np.ndarray, A: float, L: float):
    """A 4x4 (mm) as {xyz, rpy} when that reads back to 1e-12, else {matrix} (file units)."""
    pose = matrix_to_pose(T)
    if np.abs(pose_to_matrix(pose) - T).max() <= 1e-12 * max(1.0, np.abs(T[:3, 3]).max()):
        return {"xyz": [_out_num(v, L) for v in pose[:3]], "rpy": [_out_num(v, A) for v in pose[3:]]}
    M = np.array(T, float)
    M[:3, 3] /= L
    return {"matrix": M.tolist()}


def robot_to_text(robot, *, angle_unit: str = "deg", length_unit: str = "mm", fmt: str = "yaml",
                  comment: str = "") -> str:
    """The text of a robot file (what :func:`save_robot_file` writes).

    Parameters
    ----------
    robot : SerialRobot, Chain or DeltaRobot
    angle_unit : {"deg", "rad"}
    length_unit : {"mm", "cm", "m"}
    fmt : {"yaml", "csv"}
        CSV holds DH / MDH tables only.
    comment : str
        Written as ``#`` lines at the top.

    Returns
    -------
    str
    """
    au, lu = str(angle_unit).lower(), str(length_unit).lower()
    if au not in ANGLE_UNITS or lu not in LENGTH_UNITS:
        raise DataError(f"angle_unit must be one of {', '.join(ANGLE_UNITS)} and length_unit one of "
                        f"{', '.join(LENGTH_UNITS)}; got {angle_unit!r}, {length_unit!r}.")
    A, L = ANGLE_UNITS[au], LENGTH_UNITS[lu]
    if fmt not in ("yaml", "csv"):
        raise DataError(f"fmt must be 'yaml' or 'csv', got {fmt!r}.")
    if isinstance(robot, SerialRobot):
        rows = []
        for i in range(robot.n_joints):
            th, d, a, al = robot.dh[i]
            f = A if robot.revolute[i] else L
            rows.append({"theta": _out_num(th, A), "d": _out_num(d, L), "a": _out_num(a, L),
                         "alpha": _out_num(al, A), "type": robot.joint_types[i],
                         "limits": [_out_num(v, f) for v in robot.limits[i]]})
            if robot.inertials is not None:
                rows[-1]["mass"] = _out_num(robot.inertials[i, 0], 1.0)
                rows[-1]["com"] = [_out_num(v, L) for v in robot.inertials[i, 1:]]
        if fmt == "csv":
            if not np.allclose(robot.base, np.eye(4), rtol=0, atol=0) or np.any(robot.tool != 0):
                raise DataError(f"{robot.name}: a CSV table holds no base or tool; save as YAML instead.")
            if robot.coupling is not None:
                raise DataError(f"{robot.name}: a CSV table holds no joint coupling; save as YAML instead.")
            buf = io.StringIO()
            if comment:
                buf.write("".join(f"# {c}\n" for c in comment.splitlines()))
            for k, v in (("kind", robot.convention), ("name", robot.name), ("angle_unit", au), ("length_unit", lu),
                         ("description", robot.description), ("source", robot.source)):
                if v:
                    buf.write(f"# {k}: {v}\n")
            w = csv.writer(buf, lineterminator="\n")
            phys = robot.inertials is not None
            w.writerow(["theta", "d", "a", "alpha", "type", "lower", "upper"] + (["mass", *_COM_COLS] if phys else []))
            for r in rows:
                lo, hi = r["limits"]
                lo = "-inf" if lo is None else repr(lo)
                hi = "inf" if hi is None else repr(hi)
                extra = [repr(r["mass"])] + [repr(v) for v in r["com"]] if phys else []
                w.writerow([repr(r[k]) for k in ("theta", "d", "a", "alpha")] + [r["type"], lo, hi] + extra)
            return buf.getvalue()
        text = _header(robot, robot.convention, au, lu, comment)
        text += "joints:\n" + "".join(f"  - {_flow(r)}\n" for r in rows)
        if not np.array_equal(robot.base, np.eye(4)):
            text += f"base: {_flow(_transform_entry(robot.base, A, L))}\n"
        if np.any(robot.tool != 0):
            text += f"tool: {_flow([_out_num(v, L) for v in robot.tool])}\n"
        if robot.coupling is not None:
            text += _coupling_text(robot.coupling, robot.revolute, A, L)
        return text
    if fmt == "csv":
        raise DataError(f"{getattr(robot, 'name', 'robot')}: CSV files hold DH / MDH tables only; save as YAML.")
    if isinstance(robot, Chain):
        text = _header(robot, "ets", au, lu, comment)
        text += "elements:\n"
        unit = {jn: (A if r else L) for jn, r in zip(robot.joint_names, robot.frame_revolute)}
        row = 0
        for i in range(robot.n_frames):
            if not np.array_equal(robot.origins[i], np.eye(4)):
                e = _transform_entry(robot.origins[i], A, L)
                e = {"type": "transform", **e} if "matrix" in e else {"type": "origin", **e}
                text += f"  - {_flow(e)}\n"
            rev = bool(robot.frame_revolute[i])
            f = A if rev else L
            j = {"type": "revolute" if rev else "prismatic", "joint": robot.joint_names[i],
                 "axis": [float(v) for v in robot.axes[i]], "offset": _out_num(robot.offsets[i], f)}
            if robot.mimic[i] is None:
                j["limits"] = [_out_num(v, f) for v in robot.limits[row]]
                row += 1
            else:
                lead, m, o = robot.mimic[i]
                j["mimic"] = {"joint": lead, "multiplier": float(m * unit[lead] / f) + 0.0, "offset": _out_num(o, f)}
            if robot.inertials is not None:
                j["mass"] = _out_num(robot.inertials[i, 0], 1.0)
                j["com"] = [_out_num(v, L) for v in robot.inertials[i, 1:]]
            text += f"  - {_flow(j)}\n"
        if not np.array_equal(robot.base, np.eye(4)):
            text += f"base: {_flow(_transform_entry(robot.base, A, L))}\n"
        if not np.array_equal(robot.tool, np.eye(4)):
            text += f"tool: {_flow(_transform_entry(robot.tool, A, L))}\n"
        if robot.coupling is not None:
            text += _coupling_text(robot.coupling, robot.revolute, A, L)
        return text
    if isinstance(robot, DeltaRobot):
        text = _header(robot, "delta", au, lu, comment)
        body = {k: _out_num(getattr(robot, k), L) for k in ("R", "r", "La", "Lb")}
        body["phi"] = [_out_num(v, A) for v in robot.phi]
        body["limits"] = [[_out_num(v, A) for v in row] for row in robot.limits]
        if robot.workspace is not None:
            body["workspace"] = {k: _out_num(getattr(robot.workspace, k), L) for k in ("radius", "z_min", "z_max")}
        return text + "".join(f"{k}: {_flow(v)}\n" for k, v in body.items())
    raise DataError(f"save_robot_file takes a SerialRobot, Chain or DeltaRobot, got {type(robot).__name__}.")


def _coupling_text(C, revolute, A: float, L: float) -> str:
    """``coupling:`` as YAML, one flow row per kinematic joint."""
    return "coupling:\n" + "".join(f"  - {_flow(row)}\n" for row in _coupling_out(C, revolute, A, L))


def _write_atomic(path: Path, text: str) -> Path:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    except OSError as exc:
        raise OutputPathError(f"cannot write robot file {str(path)!r} ({exc}); choose a writable path.") from None
    return path


def save_robot_file(robot, path, *, angle_unit: str = "deg", length_unit: str = "mm", comment: str = "") -> Path:
    """Write a robot file (atomically) that :func:`load_robot_file` reads back.

    Parameters
    ----------
    robot : SerialRobot, Chain or DeltaRobot
        A SerialRobot is written as a DH / MDH table, a Chain as a
        transform sequence (``kind: ets``; URDF metadata is not kept), a
        DeltaRobot as ``kind: delta``. Link inertials, where the robot has
        them, are written per joint (``mass`` kg, ``com`` in ``length_unit``;
        CSV columns ``mass, com_x, com_y, com_z``).
    path : str or path-like
        ``.yaml`` / ``.yml``, or ``.csv`` for a SerialRobot without base and tool.
    angle_unit, length_unit : str
        Units the file is written in (declared in it); default deg and mm.
        Values are written so that they read back to the same floats (or,
        where a unit conversion cannot, to within one rounding).
    comment : str
        ``#`` lines at the top.

    Returns
    -------
    Path
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".yaml", ".yml", ".csv"):
        raise DataError(f"robot file {str(p)!r}: save as .yaml, .yml or .csv, not {p.suffix!r}.")
    text = robot_to_text(robot, angle_unit=angle_unit, length_unit=length_unit,
                         fmt="csv" if suffix == ".csv" else "yaml", comment=comment)
    return _write_atomic(p, text)


# ---------------------------------------------------------------------------
# the catalog as files
# ---------------------------------------------------------------------------


def catalog_dir() -> Path:
    """Folder of the shipped catalog robot files (``robocal/kinematics/robots``)."""
    return Path(__file__).resolve().parent / "robots"


def catalog_file(name: str) -> Path:
    """Path of the shipped file of catalog robot ``name`` (``<name>.yaml``).

    Raises
    ------
    UnknownNameError
        Listing the shipped files.
    """
    key = str(name).strip().lower().replace("-", "_").replace(" ", "_")
    p = catalog_dir() / f"{key}.yaml"
    if not p.is_file():
        have = sorted(f.stem for f in catalog_dir().glob("*.yaml"))
        raise UnknownNameError(f"no shipped robot file for {name!r}; shipped: {', '.join(have) or 'none'}.")
    return p


_CATALOG_COMMENT = ("robocal robot file, generated from robocal.kinematics.catalog.{name}() by\n"
                    "`python -m robocal.kinematics.export_catalog`; edit catalog.py, not this file.")


def export_catalog(out_dir=None, names=None) -> list[Path]:
    """Write every catalog robot as a robot file (degrees and mm).

    Parameters
    ----------
    out_dir : str or path-like, optional
        Default :func:`catalog_dir` (the shipped files).
    names : iterable of str, optional
        Default all catalog robots.

    Returns
    -------
    list of Path
    """
    from . import catalog

    out = Path(out_dir) if out_dir is not None else catalog_dir()
    paths = []
    for nm in (names or catalog.names()):
        robot = catalog.get(nm)
        paths.append(save_robot_file(robot, out / f"{nm}.yaml", comment=_CATALOG_COMMENT.format(name=nm)))
    return paths
