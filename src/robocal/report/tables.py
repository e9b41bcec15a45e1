"""Markdown tables."""

from __future__ import annotations

from typing import Iterable, Mapping, Sequence

__all__ = ["markdown_table"]


def _fmt(v, floatfmt: str) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if v != v:  # NaN
            return "–"
        return format(v, floatfmt)
    return str(v)


def markdown_table(
    rows: Iterable[Mapping], columns: Sequence[str] | None = None, floatfmt: str = ".3f"
) -> str:
    """Render rows of dicts as a GitHub-flavoured markdown table.

    Parameters
    ----------
    rows : iterable of mapping
        One dict per row.
    columns : sequence of str, optional
        Column order (default: keys of the first row, then new keys in order).
    floatfmt : str
        Format for floats; missing values and NaN print as an en dash.
    """
    rows = list(rows)
    if columns is None:
        columns = []
        for r in rows:
            for k in r:
                if k not in columns:
                    columns.append(k)
    head = "| " + " | ".join(columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_fmt(r.get(c), floatfmt) for c in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"
