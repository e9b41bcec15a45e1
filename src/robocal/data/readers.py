"""Readers for measurement tables (CSV, xlsx, parquet).

Units are declared at the border: angle columns (by default every canonical
joint column ``q1``, ``q2``, ...) are converted from the declared
``angle_unit`` to radians once, here, and the conversion is recorded in
``DataFrame.attrs["units"]`` and logged. Values impossible in the declared
unit stop with a :class:`~robocal.errors.UnitsError` that names the column,
the range seen and the flag to pass (``unit_check=False`` overrides).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import DataError, UnitsError

__all__ = ["read_table", "check_angle_units", "JOINT_COLUMN", "DuplicateRowsWarning"]

#: canonical joint column names: q1, q2, ...
JOINT_COLUMN = re.compile(r"^q[1-9][0-9]*$")

#: first data row's line number in a file (line 1 is the header)
_FIRST_LINE = 2

log = logging.getLogger(__name__)

_READERS = {".csv": "csv", ".txt": "csv", ".xlsx": "excel", ".xls": "excel", ".parquet": "parquet"}


def _load(path: Path, sheet) -> pd.DataFrame:
    kind = _READERS.get(path.suffix.lower())
    if kind is None:
        raise DataError(f"{path}: unknown file type {path.suffix!r}; use one of {sorted(_READERS)}.")
    if not path.is_file():
        raise DataError(f"{path}: no such file.")
    try:
        if kind == "csv":
            return _read_csv(path)
        if kind == "excel":
            engine = "openpyxl" if path.suffix.lower() == ".xlsx" else None
            return pd.read_excel(path, sheet_name=0 if sheet is None else sheet, engine=engine)
        return pd.read_parquet(path)
    except ImportError as exc:
        raise DataError(f"{path}: reading {kind} files needs an extra package ({exc}); install it or convert to CSV.") from None
    except PermissionError:
        raise DataError(f"{path}: permission denied; make the file readable (chmod) or copy it somewhere readable.") from None
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty; pass a table with a header line and one row per sample.") from None
    except Exception as exc:  # corrupt zip/xml, bad encoding, ragged csv ...: one clear message, whatever the engine
        what = {"excel": "an Excel workbook", "csv": "CSV", "parquet": "parquet"}[kind]
        raise DataError(f"{path}: not readable as {what} ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no detail'}); "
                        "the file is corrupt or of another format: re-export it (or save it as CSV) and try again.") from None


class DuplicateRowsWarning(UserWarning):
    """A measurement table holds identical rows (a copy-paste or a logger that wrote a sample twice)."""


_DECIMAL_COMMA = re.compile(r"^\s*[-+]?\d+,\d+(?:[eE][-+]?\d+)?\s*$")


def _read_csv(path: Path) -> pd.DataFrame:
    """A CSV with its separator sniffed: ``,`` (the default), ``;`` (with decimal commas when its numbers have them,
    the European export), tab or ``|``; what was used is in ``attrs["csv_dialect"]``."""
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
        head = [ln for _, ln in zip(range(20), fh)]
    first = head[0] if head else ""
    counts = {sep: first.count(sep) for sep in (",", ";", "\t", "|")}
    sep = max(counts, key=counts.get) if max(counts.values()) > 0 else ","
    if counts[","] and counts[sep] == counts[","]:
        sep = ","
    decimal = "."
    if sep != ",":
        fields = [f for ln in head[1:] for f in ln.rstrip("\r\n").split(sep)]
        if any(_DECIMAL_COMMA.match(f) for f in fields):
            decimal = ","
    df = pd.read_csv(path, sep=sep, decimal=decimal, encoding="utf-8-sig")
    if sep != "," or decimal != ".":
        log.info("%s: read as CSV with separator %r and decimal %r", path, sep, decimal)
    df.attrs["csv_dialect"] = {"separator": sep, "decimal": decimal}
    return df


def _warn_duplicates(df: pd.DataFrame, cols: Sequence[str], src: str, where: str, first: int) -> None:
    """Warn (:class:`DuplicateRowsWarning`) about rows identical to an earlier row in every column."""
    if len(df) < 2 or not len(df.columns):
        return
    dup = df.duplicated(keep="first").to_numpy()
    if not dup.any():
        return
    import warnings

    idx = np.flatnonzero(dup)
    firsts = df.duplicated(keep=False).to_numpy() & ~dup
    warnings.warn(f"{src}: {idx.size} row(s) repeat an earlier row exactly, at {where}(s) {_lines(idx, first)} "
                  f"(first copies at {where}(s) {_lines(np.flatnonzero(firsts), first)}); a sample counted twice weighs "
                  "twice in the fit and can sit in both the training and the test split: drop the copies if they are "
                  "not real repeat measurements.", DuplicateRowsWarning, stacklevel=3)


def read_table(
    path: str | Path | pd.DataFrame,
    *,
    columns: Mapping[str, str] | None = None,
    required: Sequence[str] | None = None,
    angle_columns: Sequence[str] | None = None,
    angle_unit: str = "deg",
    sheet: str | int | None = None,
    angle_limits: Mapping[str, tuple[float, float]] | None = None,
    unit_check: bool = True,
    numeric: Sequence[str] = (),
) -> pd.DataFrame:
    """Read a measurement table and return it with canonical column names.

    Parameters
    ----------
    path : str, Path or DataFrame
        CSV, xlsx or parquet file (or an already loaded DataFrame).
    columns : mapping, optional
        Canonical name -> name in the file, e.g. ``{"q1": "J1 [deg]", "L": "wire"}``.
        Columns not mentioned keep their names.
    required : sequence of str, optional
        Canonical names that must be present (after mapping).
    angle_columns : sequence of str, optional
        Canonical names of angle columns; they are converted to radians.
        Default (None): every canonical joint column ``q1``, ``q2``, ... present
        after mapping (pass the revolute ones explicitly when the robot has
        prismatic joints, whose values are mm); ``()`` converts nothing.
    angle_unit : {"deg", "rad"}
        Unit of the angle columns in the file.
    sheet : str or int, optional
        Sheet of an xlsx file (default: the first).
    angle_limits : mapping, optional
        Canonical angle column -> joint limits ``(lo, hi)`` in radians; with it
        the unit check also accepts radian values up to the limit (joints that
        turn beyond 2 pi).
    unit_check : bool
        Stop on values impossible in ``angle_unit`` (see :func:`check_angle_units`).
        Pass False only when you know the values are right.
    numeric : sequence of str
        Further canonical columns validated like the required ones (numbers, no
        NaN) when present, so one error reports every bad column.

    Returns
    -------
    DataFrame
        Canonical columns; angles in radians; ``attrs["units"]`` says what was converted.

    Raises
    ------
    DataError
        Missing columns (the message lists those available), non-numeric
        values, NaN (the message names every such column with its count and
        1-based file line numbers, line 1 being the header), or an unknown unit.
    UnitsError
        Angle values impossible in the declared unit.
    """
    if angle_unit not in ("deg", "rad"):
        raise DataError(f"angle_unit must be 'deg' or 'rad', got {angle_unit!r}.")
    src = "table" if isinstance(path, pd.DataFrame) else str(path)
    df = path.copy() if isinstance(path, pd.DataFrame) else _load(Path(path), sheet)
    df.columns = [str(c).strip() for c in df.columns]
    columns = dict(columns or {})
    missing_src = [f for f in columns.values() if f not in df.columns]
    if missing_src:
        raise DataError(
            f"{src}: column(s) {missing_src} not found; the file has {list(df.columns)}. "
            "Fix the column mapping (e.g. --col q1=J1)."
        )
    df = df.rename(columns={v: k for k, v in columns.items()})
    if angle_columns is None:
        angle_columns = [c for c in df.columns if JOINT_COLUMN.match(c)]
    angle_columns = list(angle_columns)
    need = list(required or []) + [c for c in angle_columns if c not in (required or [])]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise DataError(
            f"{src}: required column(s) {missing} missing; the file has {list(df.columns)}. "
            "Rename them or map them with --col CANONICAL=FILE_COLUMN (columns={'q1': 'J1'} in Python)."
            + _dialect_hint(df)
        )
    need += [c for c in numeric if c in df.columns and c not in need]
    where = "file line" if src != "table" else "row"
    first = _FIRST_LINE if src != "table" else 0
    non_numeric, nans = [], []
    for c in need:
        was_na = df[c].isna().to_numpy()
        if not pd.api.types.is_numeric_dtype(df[c]):
            conv = pd.to_numeric(df[c], errors="coerce")
            bad = np.flatnonzero(conv.isna().to_numpy() & ~was_na)
            if bad.size:
                non_numeric.append(f"{c!r} at {where}(s) {_lines(bad, first)}")
            df[c] = conv
        nan = np.flatnonzero(was_na)
        if nan.size:
            nans.append(f"{c!r} has {nan.size} at {where}(s) {_lines(nan, first)}")
    if non_numeric or nans:
        head = f" ({where} 1 is the header)" if src != "table" else " (0-based)"
        parts = []
        if non_numeric:
            parts.append("non-numeric values in column " + "; ".join(non_numeric))
        if nans:
            parts.append("empty or NaN values: column " + "; column ".join(nans))
        raise DataError(f"{src}: {'; '.join(parts)}{head}; fix, fill or drop those rows.")
    _warn_duplicates(df, need, src, where, first)
    if unit_check and angle_columns:
        check_angle_units(df[angle_columns].to_numpy(dtype=float), angle_columns, angle_unit, src=src,
                          limits=angle_limits)
    units = {}
    if angle_columns:
        if angle_unit == "deg":
            df[list(angle_columns)] = np.deg2rad(df[list(angle_columns)].to_numpy(dtype=float))
            log.info("%s: converted %s from degrees to radians", src, ", ".join(angle_columns))
        units = {c: f"rad (read as {angle_unit})" for c in angle_columns}
    df.attrs["units"] = units
    df.attrs["source"] = src
    return df


def _dialect_hint(df: pd.DataFrame) -> str:
    """A note when a table has one column whose name holds separators: a CSV whose separator was not found."""
    if len(df.columns) == 1 and any(c in str(df.columns[0]) for c in ";\t|,"):
        return (f" The file has one column named {str(df.columns[0])[:40]!r}: its separator was not recognised; save it "
                "with ',' separators (or ';' with decimal commas, which are read too).")
    return ""


def _lines(idx: np.ndarray, first: int, limit: int = 8) -> str:
    shown = ", ".join(str(int(i) + first) for i in idx[:limit])
    return shown + (", ..." if idx.size > limit else "")


def check_angle_units(values: np.ndarray, columns: Sequence[str], angle_unit: str, *, src: str = "table",
                      limits: Mapping[str, tuple[float, float]] | None = None) -> None:
    """Stop on joint angles that are impossible in the declared unit.

    Two mistakes are caught:

    * declared ``"rad"`` but a column holds values beyond ``2 pi`` (or beyond
      its joint limit, when ``limits`` are given and wider): degrees read as
      radians;
    * declared ``"deg"`` but every moving angle column (two or more) stays
      within ``+-2 pi``: radians read as degrees (no real measurement campaign
      moves several joints by less than 6.3 degrees each).

    Parameters
    ----------
    values : ndarray, shape (M, k)
        The angle columns as read (in ``angle_unit``).
    columns : sequence of str
        Their canonical names, length k.
    angle_unit : {"deg", "rad"}
    limits : mapping, optional
        Column -> ``(lo, hi)`` joint limits in radians.

    Raises
    ------
    UnitsError
        Names the column(s), the range seen and the flag that fixes it
        (``--angle-unit``), and the override (``--no-unit-check`` /
        ``unit_check=False``).
    """
    v = np.asarray(values, float)
    if v.size == 0:
        return
    override = "if the values really are right, pass --no-unit-check (unit_check=False in Python)"
    lo, hi = np.nanmin(v, axis=0), np.nanmax(v, axis=0)
    rng = ", ".join(f"{c} {a:.4g}..{b:.4g}" for c, a, b in zip(columns, lo, hi))
    if angle_unit == "rad":
        lim = np.array([max(2 * np.pi, *(abs(x) for x in (limits or {}).get(c, (0.0, 0.0)))) for c in columns])
        bad = [c for c, a, b, L in zip(columns, lo, hi, lim) if max(abs(a), abs(b)) > L + 1e-9]
        if bad:
            ranges = ", ".join(f"{c} {a:.4g}..{b:.4g}" for c, a, b in zip(columns, lo, hi) if c in bad)
            raise UnitsError(
                f"{src}: joint column(s) {', '.join(bad)} hold values beyond 2 pi rad{' and the joint limits' if limits else ''} "
                f"({ranges}): these look like degrees, but the angle unit is declared 'rad'. "
                f"Pass --angle-unit deg (angle_unit='deg'); {override}."
            )
    else:
        moving = [(c, a, b) for c, a, b in zip(columns, lo, hi) if b - a > 1e-9]
        if len(moving) >= 2 and all(max(abs(a), abs(b)) <= 2 * np.pi + 1e-9 for _, a, b in moving):
            raise UnitsError(
                f"{src}: every moving joint column stays within +-2 pi ({rng}) although the angle unit is "
                "declared 'deg': these look like radians (a calibration moves joints by more than 6.3 degrees). "
                f"Pass --angle-unit rad (angle_unit='rad'); {override}."
            )
