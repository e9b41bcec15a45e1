"""ISO 9283 pose and distance characteristics from repeated measurements of commanded poses.

The figures robot data sheets and acceptance tests quote, computed as ISO 9283:1998 defines them
(clause 7.2, pose accuracy AP and pose repeatability RP; clause 7.3, distance accuracy AD and
distance repeatability RD). For a commanded pose with commanded position ``(x_c, y_c, z_c)`` and
``n`` attained positions ``(x_j, y_j, z_j)``, ``j = 1..n`` (one per measurement cycle):

* barycentre ``x_bar = mean(x_j)`` (likewise ``y_bar``, ``z_bar``);
* pose accuracy ``AP_p = sqrt((x_bar - x_c)^2 + (y_bar - y_c)^2 + (z_bar - z_c)^2)`` with its
  signed components ``AP_x = x_bar - x_c``, ``AP_y``, ``AP_z``;
* pose repeatability ``RP_l = l_bar + 3 S_l`` with ``l_j = |x_j - x_bar|`` (distance of each
  attained position from the barycentre), ``l_bar = mean(l_j)`` and
  ``S_l = sqrt(sum((l_j - l_bar)^2) / (n - 1))``;
* orientation (when poses carry the angles ``a, b, c`` about x, y, z, i.e. ``rx, ry, rz``):
  ``AP_a = a_bar - a_c`` and ``RP_a = 3 S_a``, ``S_a = sqrt(sum((a_j - a_bar)^2) / (n - 1))``,
  likewise for b and c; angle differences are taken wrapped to (-180, 180] degrees;
* distance between two commanded poses P1, P2 (cycle j pairs the j-th repeat of each):
  ``D_c = |P_c1 - P_c2|``, ``D_j = |P_1j - P_2j|``, ``D_bar = mean(D_j)``, ``AD_p = D_bar - D_c``,
  components ``AD_x = mean(|x_1j - x_2j|) - |x_c1 - x_c2|`` ...; ``RD_p = 3 S_D`` with
  ``S_D = sqrt(sum((D_j - D_bar)^2) / (n - 1))`` and ``RD_x`` ... from ``|x_1j - x_2j|``
  (the standard writes RD as ``+-3 S_D``; the magnitude is reported).

Lengths are mm. Orientation angles are radians on input and degrees in the output (as the
standard's figures are quoted); every key names its unit.
"""

from __future__ import annotations

from itertools import combinations
from typing import Sequence

import numpy as np

from ..errors import DataError, ShapeError
from ..validation import as_array

__all__ = ["iso9283", "iso9283_distance", "ISO9283_STANDARD"]

#: edition whose definitions are implemented
ISO9283_STANDARD = "ISO 9283:1998"

_AX = "xyz"
_ANG = "abc"


# ------------------------------------------------------------------ input checks
def _labels(pose_ids, n: int, name: str = "pose_ids") -> list:
    """Pose labels as plain Python values (int, float or str), checked for length and missing values."""
    arr = np.asarray(pose_ids, dtype=object)
    if arr.ndim != 1:
        raise ShapeError(f"{name} must be one label per sample, shape (M,), got shape {arr.shape}.")
    if len(arr) != n:
        raise ShapeError(f"mismatched lengths: {name} has {len(arr)} labels but there are {n} samples; "
                         "pass one pose label per measured sample.")
    out, bad = [], []
    for i, v in enumerate(arr.tolist()):
        if isinstance(v, np.generic):
            v = v.item()
        if v is None or (isinstance(v, float) and not np.isfinite(v)) or (isinstance(v, str) and not v.strip()):
            bad.append(i)
        if isinstance(v, float) and np.isfinite(v) and v == int(v):
            v = int(v)  # labels read as floats (1.0) name the same pose as 1
        out.append(v)
    if bad:
        shown = ", ".join(str(i) for i in bad[:8]) + (", ..." if len(bad) > 8 else "")
        raise DataError(f"{name} has {len(bad)} missing label(s) (None, NaN or empty) at row(s) {shown} (0-based); "
                        "give every sample the label of the commanded pose it repeats.")
    return out


def _positions(x, name: str) -> np.ndarray:
    a = as_array(x, name)
    if a.ndim != 2 or a.shape[1] not in (3, 6):
        raise ShapeError(f"{name} must be (M, 3) positions (x, y, z mm) or (M, 6) poses (x, y, z mm, rx, ry, rz rad), "
                         f"got shape {a.shape}.")
    return a


def _groups(labels: list) -> tuple[list, list[np.ndarray]]:
    """Pose labels in order of first appearance and the sample indices of each."""
    idx: dict = {}
    for i, lab in enumerate(labels):
        idx.setdefault(lab, []).append(i)
    return list(idx), [np.asarray(v, dtype=int) for v in idx.values()]


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return -((-a + np.pi) % (2 * np.pi) - np.pi)


def _check_inputs(commanded, attained, pose_ids, commanded_tol_mm: float, min_repeats: int = 2):
    c = _positions(commanded, "commanded")
    a = _positions(attained, "attained")
    if c.shape[0] != a.shape[0]:
        raise ShapeError(f"mismatched lengths: commanded has {c.shape[0]} rows but attained has {a.shape[0]}; "
                         "pass one commanded and one attained row per measured sample.")
    if c.shape[1] != a.shape[1]:
        raise ShapeError(f"commanded has {c.shape[1]} columns but attained has {a.shape[1]}; pass both as positions "
                         "(M, 3) or both as poses (M, 6) with orientation angles rx, ry, rz.")
    if c.shape[0] == 0:
        raise DataError("commanded and attained are empty; pass the repeated measurements of at least one pose.")
    if not np.isfinite(commanded_tol_mm) or commanded_tol_mm < 0:
        raise DataError(f"commanded_tol_mm must be a finite non-negative length (mm), got {commanded_tol_mm}.")
    labels = _labels(pose_ids, c.shape[0])
    poses, groups = _groups(labels)
    few = [(p, len(g)) for p, g in zip(poses, groups) if len(g) < min_repeats]
    if few:
        desc = ", ".join(f"{p!r} ({k})" for p, k in few[:12]) + (", ..." if len(few) > 12 else "")
        raise DataError(f"ISO 9283 needs at least {min_repeats} repeated measurements of each commanded pose (the standard "
                        f"uses 30 cycles); {len(few)} pose(s) have fewer: {desc} (pose (repeats)). Measure those poses "
                        "again, or drop them.")
    for p, g in zip(poses, groups):
        spread = float(np.max(np.ptp(c[g, :3], axis=0)))
        if spread > commanded_tol_mm:
            raise DataError(f"pose {p!r}: the commanded positions of its {len(g)} repeats differ by up to {spread:.6g} mm "
                            f"(more than commanded_tol_mm = {commanded_tol_mm:g}); each pose label must name one commanded "
                            "pose: fix the labels or the commanded columns.")
        if c.shape[1] == 6:
            aspread = float(np.max(np.abs(_wrap(c[g, 3:] - c[g[0], 3:]))))
            if aspread > 1e-6:
                raise DataError(f"pose {p!r}: the commanded orientations of its repeats differ by up to "
                                f"{np.rad2deg(aspread):.6g} deg; each pose label must name one commanded pose.")
    return c, a, poses, groups


def _pyval(v):
    return v.item() if isinstance(v, np.generic) else v


# ------------------------------------------------------------------ pose characteristics
def _pose_row(label, c: np.ndarray, a: np.ndarray) -> dict:
    """ISO 9283 AP and RP of one pose from its commanded row ``c`` (3,) or (6,) and attained rows ``a`` (n, 3|6)."""
    n = a.shape[0]
    xc = c[:3]
    bar = a[:, :3].mean(axis=0)
    ap = bar - xc
    l = np.linalg.norm(a[:, :3] - bar, axis=1)
    lbar = float(l.mean())
    s_l = float(np.sqrt(np.sum((l - lbar) ** 2) / (n - 1)))
    row = {"pose": _pyval(label), "n": int(n)}
    row.update({f"{ax}_c_mm": float(xc[i]) for i, ax in enumerate(_AX)})
    row.update({f"{ax}_bar_mm": float(bar[i]) for i, ax in enumerate(_AX)})
    row["AP_p_mm"] = float(np.linalg.norm(ap))
    row.update({f"AP_{ax}_mm": float(ap[i]) for i, ax in enumerate(_AX)})
    row.update({"l_bar_mm": lbar, "S_l_mm": s_l, "RP_l_mm": lbar + 3.0 * s_l})
    if c.shape[0] == 6:
        d = _wrap(a[:, 3:] - c[3:])  # attained minus commanded angle, rad
        dbar = d.mean(axis=0)
        s = np.sqrt(np.sum((d - dbar) ** 2, axis=0) / (n - 1))
        row.update({f"AP_{k}_deg": float(np.rad2deg(dbar[i])) for i, k in enumerate(_ANG)})
        row.update({f"S_{k}_deg": float(np.rad2deg(s[i])) for i, k in enumerate(_ANG)})
        row.update({f"RP_{k}_deg": float(np.rad2deg(3.0 * s[i])) for i, k in enumerate(_ANG)})
    return row


def _argmax_row(rows: list[dict], key: str, absolute: bool = False):
    vals = [abs(r[key]) if absolute else r[key] for r in rows]
    k = int(np.argmax(vals))
    return float(vals[k]), rows[k]["pose"]


def _pose_overall(rows: list[dict]) -> dict:
    ap_max, ap_pose = _argmax_row(rows, "AP_p_mm")
    rp_max, rp_pose = _argmax_row(rows, "RP_l_mm")
    out = {"AP_p_max_mm": ap_max, "AP_p_max_pose": ap_pose, "AP_p_mean_mm": float(np.mean([r["AP_p_mm"] for r in rows])),
           "RP_l_max_mm": rp_max, "RP_l_max_pose": rp_pose, "RP_l_mean_mm": float(np.mean([r["RP_l_mm"] for r in rows]))}
    for ax in _AX:
        out[f"AP_{ax}_max_abs_mm"] = _argmax_row(rows, f"AP_{ax}_mm", absolute=True)[0]
    if "AP_a_deg" in rows[0]:
        for k in _ANG:
            out[f"AP_{k}_max_abs_deg"] = _argmax_row(rows, f"AP_{k}_deg", absolute=True)[0]
            out[f"RP_{k}_max_deg"] = _argmax_row(rows, f"RP_{k}_deg")[0]
    return out


# ------------------------------------------------------------------ distance characteristics
def _cycle_pairs(ga: np.ndarray, gb: np.ndarray, cycles: list | None):
    """Sample indices of poses a and b paired by cycle, or a reason why they cannot be paired."""
    if cycles is None:
        if len(ga) != len(gb):
            return None, (f"{len(ga)} and {len(gb)} repeats; distance characteristics pair cycle j of one pose with "
                          "cycle j of the other, so both need the same number of repeats (or pass cycle labels)")
        return (ga, gb), None
    ca = {cycles[i]: i for i in ga}
    cb = {cycles[i]: i for i in gb}
    common = [k for k in ca if k in cb]
    if len(common) < 2:
        return None, f"only {len(common)} cycle label(s) in common; at least 2 cycles must hold both poses"
    if len(common) != len(ca) or len(common) != len(cb):
        return None, (f"cycles differ: {len(ca)} and {len(cb)} cycles, {len(common)} in common; every cycle must "
                      "measure both poses")
    return (np.array([ca[k] for k in common]), np.array([cb[k] for k in common])), None


def _distance_row(la, lb, c: np.ndarray, a: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> dict:
    n = len(ia)
    dc_vec = np.abs(c[ia[0], :3] - c[ib[0], :3])
    d_vec = np.abs(a[ia, :3] - a[ib, :3])  # (n, 3): |x_1j - x_2j| ...
    d_c = float(np.linalg.norm(c[ia[0], :3] - c[ib[0], :3]))
    d = np.linalg.norm(a[ia, :3] - a[ib, :3], axis=1)
    dbar = float(d.mean())
    s_d = float(np.sqrt(np.sum((d - dbar) ** 2) / (n - 1)))
    s_ax = np.sqrt(np.sum((d_vec - d_vec.mean(axis=0)) ** 2, axis=0) / (n - 1))
    row = {"pose_1": _pyval(la), "pose_2": _pyval(lb), "n": int(n), "D_c_mm": d_c, "D_bar_mm": dbar,
           "AD_p_mm": dbar - d_c}
    row.update({f"AD_{ax}_mm": float(d_vec[:, i].mean() - dc_vec[i]) for i, ax in enumerate(_AX)})
    row.update({"S_D_mm": s_d, "RD_p_mm": 3.0 * s_d})
    row.update({f"RD_{ax}_mm": float(3.0 * s_ax[i]) for i, ax in enumerate(_AX)})
    return row


def _pair_list(pairs, poses: list) -> tuple[list, bool]:
    """Pairs of pose labels to evaluate and whether the user named them (then a pair that fails is an error)."""
    if pairs is None or (isinstance(pairs, str) and pairs == "none"):
        return [], False
    if isinstance(pairs, str):
        if pairs == "consecutive":
            return list(zip(poses[:-1], poses[1:])), False
        if pairs == "all":
            return list(combinations(poses, 2)), False
        raise DataError(f"distance pairs must be 'consecutive', 'all', 'none' or a list of (pose_1, pose_2) label pairs, "
                        f"got {pairs!r}.")
    out = []
    known = {str(p): p for p in poses}
    for k, pr in enumerate(pairs):
        if isinstance(pr, str) or len(pr) != 2:
            raise DataError(f"distance pair {k} must be two pose labels (pose_1, pose_2), got {pr!r}.")
        resolved = []
        for lab in pr:
            lab = _pyval(lab)
            if lab in poses:
                resolved.append(lab)
            elif str(lab) in known:  # labels typed on a command line arrive as text
                resolved.append(known[str(lab)])
            else:
                shown = ", ".join(repr(p) for p in poses[:12]) + (", ..." if len(poses) > 12 else "")
                raise DataError(f"distance pair {tuple(pr)!r}: no pose labelled {lab!r}; the poses are {shown}.")
        if resolved[0] == resolved[1]:
            raise DataError(f"distance pair {tuple(pr)!r} names the same pose twice; pass two different poses.")
        out.append(tuple(resolved))
    return out, True


def _distance(c, a, poses, groups, pairs, cycles) -> dict:
    todo, explicit = _pair_list(pairs, poses)
    by = dict(zip(poses, groups))
    rows, skipped = [], []
    for la, lb in todo:
        got, why = _cycle_pairs(by[la], by[lb], cycles)
        if got is None:
            if explicit:
                raise DataError(f"distance pair ({la!r}, {lb!r}): {why}.")
            skipped.append({"pose_1": _pyval(la), "pose_2": _pyval(lb), "reason": why})
            continue
        rows.append(_distance_row(la, lb, c, a, *got))
    out: dict = {"pairs": rows, "skipped": skipped,
                 "pairing": "by cycle label" if cycles is not None else "j-th repeat of each pose, in data order"}
    if rows:
        k = int(np.argmax([abs(r["AD_p_mm"]) for r in rows]))
        m = int(np.argmax([r["RD_p_mm"] for r in rows]))
        out["overall"] = {"AD_p_max_abs_mm": abs(rows[k]["AD_p_mm"]), "AD_p_max_pair": [rows[k]["pose_1"], rows[k]["pose_2"]],
                          "RD_p_max_mm": rows[m]["RD_p_mm"], "RD_p_max_pair": [rows[m]["pose_1"], rows[m]["pose_2"]]}
    return out


def _cycle_labels(cycles, n: int, groups) -> list | None:
    if cycles is None:
        return None
    labs = _labels(cycles, n, "cycles")
    for g in groups:
        seen = [labs[i] for i in g]
        if len(set(seen)) != len(seen):
            dup = sorted({str(v) for v in seen if seen.count(v) > 1})
            raise DataError(f"cycles: cycle label(s) {', '.join(dup[:8])} appear more than once for one pose; each cycle "
                            "measures each pose once.")
    return labs


# ------------------------------------------------------------------ public API
def iso9283(commanded, attained, pose_ids, *, distance_pairs="consecutive", cycles=None,
            commanded_tol_mm: float = 1e-3) -> dict:
    """ISO 9283 pose accuracy AP and repeatability RP per commanded pose and overall (and AD, RD).

    Parameters
    ----------
    commanded : array_like, shape (M, 3) or (M, 6)
        Commanded position of each sample, ``x, y, z`` mm (the same row for every repeat of a
        pose); with 6 columns also the commanded orientation ``rx, ry, rz`` (the standard's
        ``a, b, c``, rotations about x, y, z, ``R = Rz Ry Rx``), radians.
    attained : array_like, same shape as ``commanded``
        Measured (attained) position, mm (and orientation, rad) of each sample, in the same frame.
    pose_ids : array_like, shape (M,)
        Label (int or str) of the commanded pose each sample repeats; poses are reported in order
        of first appearance.
    distance_pairs : {"consecutive", "all", "none"} or sequence of (label, label), optional
        Pose pairs whose distance accuracy AD and repeatability RD are computed:
        ``"consecutive"`` (default) each pose with the next one (in order of first appearance),
        ``"all"`` every pair, ``"none"`` (or None) none, or the pairs themselves (the standard
        uses P2-P4). Cycle j of one pose is paired with cycle j of the other: the j-th repeat of
        each in data order, or by ``cycles``. In the automatic modes a pair that cannot be
        paired (different repeat counts) is listed under ``distance["skipped"]``; a pair named
        explicitly raises instead.
    cycles : array_like, shape (M,), optional
        Measurement-cycle label of each sample, used to pair the repeats of two poses.
    commanded_tol_mm : float
        Largest spread (mm) of the commanded positions within one pose label before the labels
        are taken to be wrong.

    Returns
    -------
    dict
        ``standard`` (``"ISO 9283:1998"``), ``units`` (``{"length": "mm", "angle": "deg"}``),
        ``n_samples``, ``n_poses``, ``orientation`` (bool: angles were given);

        ``poses``: one row per commanded pose: ``pose`` (label), ``n`` (repeats), ``x_c_mm``,
        ``y_c_mm``, ``z_c_mm`` (commanded), ``x_bar_mm``, ``y_bar_mm``, ``z_bar_mm``
        (barycentre), ``AP_p_mm`` and signed ``AP_x_mm``, ``AP_y_mm``, ``AP_z_mm``, ``l_bar_mm``,
        ``S_l_mm``, ``RP_l_mm``; with orientation also ``AP_a_deg``, ``AP_b_deg``, ``AP_c_deg``
        (signed), ``S_a_deg`` ..., ``RP_a_deg``, ``RP_b_deg``, ``RP_c_deg``;

        ``overall``: ``AP_p_max_mm`` and ``AP_p_max_pose`` (the pose where it occurs),
        ``AP_p_mean_mm``, ``RP_l_max_mm``, ``RP_l_max_pose``, ``RP_l_mean_mm``,
        ``AP_x_max_abs_mm`` ... and, with orientation, ``AP_a_max_abs_deg`` ...,
        ``RP_a_max_deg`` ...;

        ``distance``: ``pairs`` (rows ``pose_1``, ``pose_2``, ``n``, ``D_c_mm``, ``D_bar_mm``,
        ``AD_p_mm``, ``AD_x_mm``, ``AD_y_mm``, ``AD_z_mm``, ``S_D_mm``, ``RD_p_mm``, ``RD_x_mm``,
        ``RD_y_mm``, ``RD_z_mm``), ``skipped`` (pairs not computed, with the reason),
        ``pairing`` (how cycles were paired) and, when any pair was computed, ``overall``
        (``AD_p_max_abs_mm``, ``AD_p_max_pair``, ``RD_p_max_mm``, ``RD_p_max_pair``).

    Raises
    ------
    DataError
        NaN or infinite values (the rows are named), missing labels, a pose with fewer than 2
        repeats (every such pose is named), commanded rows that differ within one pose, a bad
        distance pair.
    ShapeError
        Wrong shapes or mismatched lengths.

    Examples
    --------
    >>> import numpy as np
    >>> cmd = np.zeros((4, 3))
    >>> att = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]) + [0, 0, 2.0]
    >>> r = iso9283(cmd, att, ["P1"] * 4)
    >>> r["poses"][0]["AP_p_mm"], r["poses"][0]["RP_l_mm"]
    (2.0, 1.0)
    """
    c, a, poses, groups = _check_inputs(commanded, attained, pose_ids, commanded_tol_mm)
    cyc = _cycle_labels(cycles, c.shape[0], groups)
    rows = [_pose_row(p, c[g].mean(axis=0) if c.shape[1] == 3 else np.r_[c[g, :3].mean(axis=0), c[g[0], 3:]], a[g])
            for p, g in zip(poses, groups)]
    return {
        "standard": ISO9283_STANDARD,
        "units": {"length": "mm", "angle": "deg"},
        "n_samples": int(c.shape[0]),
        "n_poses": len(poses),
        "orientation": bool(c.shape[1] == 6),
        "poses": rows,
        "overall": _pose_overall(rows),
        "distance": _distance(c, a, poses, groups, distance_pairs, cyc),
    }


def iso9283_distance(commanded, attained, pose_ids, pairs: Sequence | str = "consecutive", *, cycles=None,
                     commanded_tol_mm: float = 1e-3) -> dict:
    """ISO 9283 distance accuracy AD and distance repeatability RD between pairs of commanded poses.

    The ``distance`` entry of :func:`iso9283` on its own; the arguments are those of
    :func:`iso9283` (``pairs`` is its ``distance_pairs``).

    Returns
    -------
    dict
        ``standard``, ``units`` and the keys of :func:`iso9283`'s ``distance`` entry: ``pairs``
        (rows in mm), ``skipped``, ``pairing`` and ``overall``.
    """
    c, a, poses, groups = _check_inputs(commanded, attained, pose_ids, commanded_tol_mm)
    cyc = _cycle_labels(cycles, c.shape[0], groups)
    return {"standard": ISO9283_STANDARD, "units": {"length": "mm"}, **_distance(c, a, poses, groups, pairs, cyc)}
