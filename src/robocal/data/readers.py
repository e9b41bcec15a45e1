"""Readers for measurement tables (CSV, xlsx, parquet).

Units are declared at the border: angle columns named in ``angle_columns`` are
converted from degrees to radians once, here, and the conversion is recorded
in ``DataFrame.attrs["units"]`` and logged.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import DataError

__all__ = ["read_table"]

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
            return pd.read_csv(path)
        if kind == "excel":
            return pd.read_excel(path, sheet_name=0 if sheet is None else sheet)
        return pd.read_parquet(path)
    except ImportError as exc:
        raise DataError(f"{path}: reading {kind} files needs an extra package ({exc}); install it or convert to CSV.") from None
    except (ValueError, OSError, KeyError) as exc:
        raise DataError(f"{path}: could not be read as {kind} ({exc}).") from None


def read_table(
    path: str | Path | pd.DataFrame,
    *,
    columns: Mapping[str, str] | None = None,
    required: Sequence[str] | None = None,
    angle_columns: Sequence[str] = (),
    angle_unit: str = "deg",
    sheet: str | int | None = None,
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
    angle_columns : sequence of str
        Canonical names of angle columns; they are converted to radians.
    angle_unit : {"deg", "rad"}
        Unit of the angle columns in the file.
    sheet : str or int, optional
        Sheet of an xlsx file (default: the first).

    Returns
    -------
    DataFrame
        Canonical columns; angles in radians; ``attrs["units"]`` says what was converted.

    Raises
    ------
    DataError
        Missing columns (the message lists those available), non-numeric
        values, NaN (the message names column, count and rows), or an
        unknown unit.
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
    need = list(required or []) + [c for c in angle_columns if c not in (required or [])]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise DataError(
            f"{src}: required column(s) {missing} missing; the file has {list(df.columns)}. "
            "Rename them or pass a column mapping."
        )
    for c in need:
        if not pd.api.types.is_numeric_dtype(df[c]):
            conv = pd.to_numeric(df[c], errors="coerce")
            bad = np.flatnonzero(conv.isna() & df[c].notna())
            if bad.size:
                raise DataError(
                    f"{src}: column {c!r} has non-numeric values in rows {', '.join(map(str, bad[:8]))}"
                    f"{', ...' if bad.size > 8 else ''}; fix or drop them."
                )
            df[c] = conv
        nan = np.flatnonzero(df[c].isna().to_numpy())
        if nan.size:
            raise DataError(
                f"{src}: column {c!r} has {nan.size} NaN values in rows {', '.join(map(str, nan[:8]))}"
                f"{', ...' if nan.size > 8 else ''}; drop or fill them."
            )
    units = {}
    if angle_columns:
        if angle_unit == "deg":
            df[list(angle_columns)] = np.deg2rad(df[list(angle_columns)].to_numpy(dtype=float))
            log.info("%s: converted %s from degrees to radians", src, ", ".join(angle_columns))
        units = {c: f"rad (read as {angle_unit})" for c in angle_columns}
    df.attrs["units"] = units
    df.attrs["source"] = src
    return df
