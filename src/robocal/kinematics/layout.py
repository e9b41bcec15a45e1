"""Parameter layouts: one named, typed description of a calibration vector.

A :class:`ParamLayout` lists the entries of a flat parameter vector: a name
per entry, the group it belongs to (a joint, ``"base"``, ``"tool"``, or any
label a calibrator adds such as ``"session"``), its unit (``"mm"`` or
``"rad"``) and a default half-width of its search box. Code that needs the
offset of a parameter asks the layout (:meth:`ParamLayout.index`,
:meth:`ParamLayout.slice`) instead of computing ``4 * n + 6`` by hand.

Layouts are immutable; :meth:`ParamLayout.concat` (or ``+``) appends the
entries of another layout, :meth:`ParamLayout.select` keeps a subset.
"""

from __future__ import annotations

import difflib
from collections import Counter
from dataclasses import dataclass
from typing import Iterable, Iterator, Mapping, Sequence

import numpy as np

from ..errors import DataError, ShapeError, UnknownNameError
from ..validation import as_array

__all__ = ["ParamLayout", "DEFAULT_HALF_WIDTHS", "serial_layout"]

#: Default half-widths of the search box around the nominal value, by group kind
#: (the same numbers as ``robocal.calibrate.geometric.DEFAULT_BOUNDS``).
DEFAULT_HALF_WIDTHS = {
    "joint_length_mm": 2.0,
    "joint_angle_deg": 0.5,
    "base_length_mm": 10.0,
    "base_angle_deg": 1.0,
    "tool_length_mm": 10.0,
    "tool_angle_deg": 1.0,
}

_KIND_OF_UNIT = {"mm": "length", "rad": "angle"}


def _ro(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ParamLayout:
    """Names, groups, units and default bounds of a flat parameter vector.

    Parameters
    ----------
    names : sequence of str, length K
        Unique parameter names, in vector order.
    groups : sequence of str, length K
        Group of each parameter (e.g. ``"j2"``, ``"base"``, ``"tool"``). The
        entries of one group must be contiguous, so that :meth:`slice` exists.
    units : sequence of str, length K
        ``"mm"`` (lengths), ``"rad"`` (angles) or another unit string
        (kind ``"other"``).
    half_widths : array_like, shape (K,)
        Default half-width of the search box around the nominal value, in the
        parameter's unit (mm or rad). Non-negative.

    Notes
    -----
    A layout compares equal to another with the same names, groups, units and
    half-widths (``==``).
    """

    names: tuple
    groups: tuple
    units: tuple
    half_widths: np.ndarray

    def __post_init__(self):
        names = tuple(str(n) for n in self.names)
        groups = tuple(str(g) for g in self.groups)
        units = tuple(str(u) for u in self.units)
        K = len(names)
        if len(groups) != K or len(units) != K:
            raise ShapeError(
                f"ParamLayout needs one group and one unit per name: got {K} names, "
                f"{len(groups)} groups and {len(units)} units."
            )
        dup = [n for n, c in Counter(names).items() if c > 1]
        if dup:
            raise DataError(f"ParamLayout names must be unique; repeated: {', '.join(sorted(set(dup)))}.")
        hw = as_array(self.half_widths, "half_widths")
        if hw.shape != (K,):
            raise ShapeError(f"half_widths must have shape ({K},) (one per parameter), got {hw.shape}.")
        if (hw < 0).any():
            bad = [names[i] for i in np.flatnonzero(hw < 0)]
            raise DataError(f"half_widths must be non-negative; negative for {', '.join(bad[:8])}.")
        # groups must be contiguous
        starts: dict = {}
        for i, g in enumerate(groups):
            if g in starts and groups[i - 1] != g:
                raise DataError(
                    f"ParamLayout group {g!r} is split (entries {starts[g]} and {i} are separated by other "
                    "groups); keep each group's parameters together."
                )
            starts.setdefault(g, i)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "groups", groups)
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "half_widths", _ro(hw))
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    # -- construction --------------------------------------------------------

    @classmethod
    def from_entries(cls, entries: Iterable[Sequence]) -> "ParamLayout":
        """Layout from ``(name, group, unit, half_width)`` tuples.

        Parameters
        ----------
        entries : iterable of (str, str, str, float)

        Returns
        -------
        ParamLayout
        """
        rows = [tuple(e) for e in entries]
        bad = [r for r in rows if len(r) != 4]
        if bad:
            raise ShapeError(f"each layout entry must be (name, group, unit, half_width), got {bad[0]!r}.")
        if not rows:
            return cls((), (), (), np.zeros(0))
        n, g, u, h = zip(*rows)
        return cls(n, g, u, np.asarray(h, float))

    def concat(self, *others: "ParamLayout") -> "ParamLayout":
        """This layout followed by the entries of ``others`` (names stay unique)."""
        layouts = (self,) + others
        return ParamLayout(
            sum((lay.names for lay in layouts), ()),
            sum((lay.groups for lay in layouts), ()),
            sum((lay.units for lay in layouts), ()),
            np.concatenate([lay.half_widths for lay in layouts]),
        )

    def __add__(self, other: "ParamLayout") -> "ParamLayout":
        if not isinstance(other, ParamLayout):
            return NotImplemented
        return self.concat(other)

    def select(self, names_or_indices) -> "ParamLayout":
        """Sub-layout with the given parameters, in vector order.

        Parameters
        ----------
        names_or_indices : iterable of str or int

        Returns
        -------
        ParamLayout
        """
        idx = np.sort(self.indices(names_or_indices))
        return ParamLayout(
            tuple(self.names[i] for i in idx), tuple(self.groups[i] for i in idx),
            tuple(self.units[i] for i in idx), self.half_widths[idx],
        )

    def with_half_widths(self, mapping: Mapping[str, float]) -> "ParamLayout":
        """Copy with new half-widths for the named parameters or whole groups (unit of each parameter)."""
        hw = self.half_widths.copy()
        for key, v in mapping.items():
            if key in self._index:
                hw[self._index[key]] = float(v)
            elif key in self.group_names:
                hw[self.slice(key)] = float(v)
            else:
                raise self._unknown(key)
        return ParamLayout(self.names, self.groups, self.units, hw)

    # -- queries -------------------------------------------------------------

    @property
    def size(self) -> int:
        """Number of parameters ``K``."""
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __contains__(self, name) -> bool:
        return name in self._index

    def __eq__(self, other) -> bool:
        if not isinstance(other, ParamLayout):
            return NotImplemented
        return (self.names == other.names and self.groups == other.groups and self.units == other.units
                and np.array_equal(self.half_widths, other.half_widths))

    __hash__ = None  # mutable-free but holds an array; not hashable

    def __repr__(self) -> str:
        return f"ParamLayout({self.size} parameters, groups={list(self.group_names)})"

    @property
    def group_names(self) -> tuple:
        """Distinct groups, in vector order."""
        return tuple(dict.fromkeys(self.groups))

    @property
    def kinds(self) -> tuple:
        """``"length"``, ``"angle"`` or ``"other"`` per parameter."""
        return tuple(_KIND_OF_UNIT.get(u, "other") for u in self.units)

    @property
    def is_angle(self) -> np.ndarray:
        """Boolean mask (K,), True for angles (unit ``"rad"``)."""
        return np.array([u == "rad" for u in self.units], bool)

    @property
    def is_length(self) -> np.ndarray:
        """Boolean mask (K,), True for lengths (unit ``"mm"``)."""
        return np.array([u == "mm" for u in self.units], bool)

    def _unknown(self, name) -> UnknownNameError:
        close = difflib.get_close_matches(str(name), self.names + self.group_names, n=3)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else f"; known groups: {', '.join(self.group_names)}."
        return UnknownNameError(f"unknown parameter {name!r}{hint}")

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in the vector.

        Raises
        ------
        UnknownNameError
            Naming the closest known parameters.
        """
        try:
            return self._index[name]
        except (KeyError, TypeError):
            raise self._unknown(name) from None

    def indices(self, items) -> np.ndarray:
        """Positions of parameter names, group names (all of the group) or integer indices.

        Parameters
        ----------
        items : str or iterable of str / int

        Returns
        -------
        ndarray of int, shape (k,)
            In the order given (groups expanded in vector order).
        """
        if isinstance(items, str):
            items = [items]
        out: list[int] = []
        for it in items:
            if isinstance(it, (int, np.integer)) and not isinstance(it, bool):
                i = int(it)
                if not -self.size <= i < self.size:
                    raise ShapeError(f"parameter index {i} is out of range for a layout of {self.size} parameters.")
                out.append(i % self.size)
            elif it in self._index:
                out.append(self._index[it])
            elif it in self.group_names:
                s = self.slice(it)
                out.extend(range(s.start, s.stop))
            else:
                raise self._unknown(it)
        return np.asarray(out, dtype=np.intp)

    def slice(self, group: str) -> slice:
        """Contiguous slice of the vector holding group ``group``."""
        idx = [i for i, g in enumerate(self.groups) if g == group]
        if not idx:
            raise UnknownNameError(f"unknown parameter group {group!r}; known groups: {', '.join(self.group_names)}.")
        return slice(idx[0], idx[-1] + 1)

    def bounds(self, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Default box around the nominal value: ``(-scale * half_widths, scale * half_widths)``.

        Returns
        -------
        lo, hi : ndarray, shape (K,)
            In each parameter's unit (mm, rad).
        """
        hw = float(scale) * self.half_widths
        return -hw, hw.copy()

    def zeros(self) -> np.ndarray:
        """A zero vector, shape (K,)."""
        return np.zeros(self.size)

    def vector(self, values: Mapping[str, float], default: float = 0.0) -> np.ndarray:
        """Vector from ``{name: value}`` (missing names take ``default``).

        Returns
        -------
        ndarray, shape (K,)
        """
        v = np.full(self.size, float(default))
        for k, x in values.items():
            v[self.index(k)] = float(x)
        return v

    def as_dict(self, vector) -> dict:
        """``{name: value}`` of a vector of shape (K,)."""
        v = as_array(vector, "vector")
        if v.shape != (self.size,):
            raise ShapeError(f"vector must have shape ({self.size},) for this layout, got {v.shape}.")
        return {n: float(x) for n, x in zip(self.names, v)}

    def check_vector(self, params, name: str = "params") -> tuple[np.ndarray, bool]:
        """Validate ``(K,)`` or ``(P, K)`` parameter vectors.

        Returns
        -------
        params : ndarray, shape (P, K)
        batched : bool
            Whether the input had a leading P axis.
        """
        p = as_array(params, name)
        if p.shape == (self.size,):
            return p[None], False
        if p.ndim == 2 and p.shape[1] == self.size:
            if p.shape[0] == 0:
                raise ShapeError(f"{name} has zero parameter sets (shape {p.shape}); pass at least one.")
            return p, True
        raise ShapeError(
            f"{name} must have shape ({self.size},) or (P, {self.size}) (one entry per layout parameter: "
            f"{', '.join(self.names[:4])}, ...), got {p.shape}."
        )

    def to_dict(self) -> dict:
        """Plain-JSON description; inverse of :meth:`from_dict`."""
        return {"names": list(self.names), "groups": list(self.groups), "units": list(self.units),
                "half_widths": self.half_widths.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping) -> "ParamLayout":
        """Layout from :meth:`to_dict` output."""
        try:
            return cls(tuple(d["names"]), tuple(d["groups"]), tuple(d["units"]), d["half_widths"])
        except KeyError as exc:
            raise DataError(f"layout description lacks the key {exc}; it needs names, groups, units, half_widths.") from None


def serial_layout(robot) -> ParamLayout:
    """Layout of :meth:`SerialRobot.param_vector` (``4n + 9`` entries).

    Groups ``"joint<i>"`` (``theta<i>, d<i>, a<i>, alpha<i>``), ``"base"``
    (``base_x .. base_rz``) and ``"tool"`` (``tool_x .. tool_z``); default
    half-widths from :data:`DEFAULT_HALF_WIDTHS`.

    Parameters
    ----------
    robot : SerialRobot
        Anything with ``n_joints`` and ``param_names()`` in that order.

    Returns
    -------
    ParamLayout
    """
    n = int(robot.n_joints)
    names = list(robot.param_names())
    if len(names) != 4 * n + 9:
        raise ShapeError(f"serial_layout expects 4n + 9 = {4 * n + 9} parameter names, got {len(names)}.")
    hw = DEFAULT_HALF_WIDTHS
    la, aa = hw["joint_length_mm"], np.deg2rad(hw["joint_angle_deg"])
    entries = []
    for i in range(n):
        for k, (u, h) in enumerate((("rad", aa), ("mm", la), ("mm", la), ("rad", aa))):
            entries.append((names[4 * i + k], f"joint{i + 1}", u, h))
    for k in range(6):
        ang = k >= 3
        entries.append((names[4 * n + k], "base", "rad" if ang else "mm",
                        np.deg2rad(hw["base_angle_deg"]) if ang else hw["base_length_mm"]))
    for k in range(3):
        entries.append((names[4 * n + 6 + k], "tool", "mm", hw["tool_length_mm"]))
    return ParamLayout.from_entries(entries)
