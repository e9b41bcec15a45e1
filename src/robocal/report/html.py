"""Self-contained HTML reports of a calibration folder or an experiment folder.

One file, viewable offline: inline CSS, no scripts to run (the results are
embedded as a JSON data block, ``<script type="application/json"
id="results">``, which a browser does not execute), every figure a PNG data
URI. All text is escaped with :func:`html.escape`.

Every number the page shows from ``results.json`` sits in an element with
``data-key`` (the JSON pointer, RFC 6901, of the value in ``results.json``)
and ``data-value`` (the raw value as JSON), so a reader or a test can check
the page against the file; numbers from ``parameters.csv`` carry
``data-source="parameters.csv"``, ``data-row`` and ``data-col`` and the
raw CSV text in ``data-value``; a count of a list in ``results.json`` carries
``data-count-of`` (the list's pointer). Shown numbers have 6 significant digits.

The calibration report draws what the folder's files hold; what needs the
calibrated model (the nominal, "before", residual of each row of
``residuals.csv`` and the tool points of the spatial map) is computed by the
caller and passed in (:func:`robocal.calibrate.calibration_report_inputs`,
which ``robocal calibrate`` and ``robocal report`` use): this package imports
nothing from :mod:`robocal.calibrate`.

Lengths are mm, angles degrees (as in the folder's files).
"""

from __future__ import annotations

import base64
import contextvars
import csv
import html
import io
import json
import math
import re
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import DataError
from .io import check_writable_file, write_text_atomic
from .outdir import written_by_run

__all__ = ["write_calibration_report", "write_compensator_report", "write_experiment_report", "write_report",
           "report_kind", "markdown_to_html", "calibration_samples"]

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_NUM_FMT = ".6g"

_CSS = """
:root { --fg: #1d2330; --muted: #5b6475; --line: #d5dae3; --head: #eef1f6; --accent: #2a5db0; }
* { box-sizing: border-box; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--fg);
       background: #fff; margin: 0; line-height: 1.45; }
main { max-width: 1150px; margin: 0 auto; padding: 24px 28px 60px; }
h1 { font-size: 1.7em; margin: 0 0 4px; color: var(--accent); }
h2 { font-size: 1.3em; margin: 34px 0 10px; padding-bottom: 4px; border-bottom: 2px solid var(--line); }
h3 { font-size: 1.1em; margin: 22px 0 8px; }
h4 { font-size: 1em; margin: 16px 0 6px; color: var(--muted); }
h5, h6 { font-size: 0.95em; margin: 12px 0 4px; color: var(--muted); font-style: italic; }
p.sub, p.note, figcaption { color: var(--muted); font-size: 0.92em; }
table { border-collapse: collapse; margin: 8px 0 14px; font-size: 0.92em; }
th, td { border: 1px solid var(--line); padding: 4px 9px; text-align: left; vertical-align: top; }
th { background: var(--head); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.kv td, table.kv td.num { text-align: left; }
tr.fixed td { color: var(--muted); }
.scroll { overflow-x: auto; }
figure { margin: 14px 0 22px; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); }
code { background: var(--head); padding: 0 3px; border-radius: 3px; }
ul.names { columns: 4 160px; margin: 4px 0 10px; }
"""


# ---------------------------------------------------------------------- small HTML helpers
def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _pointer(parts: Iterable) -> str:
    """JSON pointer (RFC 6901) of a path of keys / indices."""
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1") for p in parts)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _fmt_num(f: float) -> str:
    """A measured number as a reader needs it: 4 significant digits, at most 4 decimals (0.0318 mm, 2.597 mm,
    555.3 s); whole numbers as integers; below 1e-4 in scientific notation (1.23e-05)."""
    f = float(f)
    if not math.isfinite(f):
        return "–"
    a = abs(f)
    if a == 0.0:
        return "0"
    if f.is_integer() and a < 1e15:
        return str(int(f))
    if a < 1e-4 or a >= 1e7:
        return f"{f:.2e}"
    dec = min(4, max(0, 3 - math.floor(math.log10(a))))
    return f"{f:.{dec}f}"


def _fmt_value(v: Any) -> str:
    """Display text of a scalar: numbers by :func:`_fmt_num`, None as an en dash, lists of numbers rounded."""
    if v is None:
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return _fmt_num(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "; ".join(f"{_label(k)}: {_fmt_value(x)}" for k, x in v.items())
    return _words(str(v))


# ---------------------------------------------------------------------- keys and jargon in words
#: The words (and unit) shown for a results key; keys not listed go through :func:`_label`'s fallback.
LABELS: dict[str, str] = {
    # statistics
    "rmse": "RMSE (mm)", "std": "std (mm)", "max": "max (mm)", "mean": "mean (mm)", "n": "points",
    "n_folds": "folds", "per_fold_rmse": "RMSE per fold (mm)", "pooled": "all held-out points together",
    "time_s": "time (s)", "seed": "random seed", "quick": "reduced (quick) sizes", "robocal_version": "robocal version",
    "experiment": "experiment", "data": "data", "split": "split", "interpretation": "interpretation",
    "cv_rmse_mm": "cross-validated RMSE (mm)", "cv_se_mm": "standard error of the cross-validated RMSE (mm)",
    "fold_rmse_mm": "RMSE per fold (mm)", "train_rmse": "training (in-sample) RMSE (mm)",
    "cv_rmse": "cross-validated RMSE (mm)", "n_samples": "samples", "n_points": "points", "n_train": "training samples",
    "n_test": "test samples", "n_cases": "protocol cases", "paper": "the paper's figures",
    "refit_settings": "settings of each fold's refit",
    # the demo / RobotCali summary
    "nominal_protocol_rmse_mm": "before calibration (nominal model), paper's protocol: RMSE (mm)",
    "geometric_protocol_rmse_mm": "geometric calibration, paper's protocol: RMSE (mm)",
    "full_protocol_rmse_mm": "geometric + best learned stage, paper's protocol: RMSE (mm)",
    "ampso_gnn_protocol_rmse_mm": "geometric + AMPSO-tuned GNN, paper's protocol: RMSE (mm)",
    "full_geometric_bounds": "search box of the geometric parameters (mm, deg)",
    "geometric_bounds": "search box of the geometric parameters (mm, deg)",
    "cpu": "CPU", "pinned": "numerical kernels pinned", "elm_n_hidden": "ELM hidden neurons",
}

_SPLIT_WORDS = {"random": "random split", "grouped": "grouped split (by measurement run)",
                "new_session": "new session", "protocol": "paper's protocol"}

_TOKENS = {
    "rmse": "RMSE", "cv": "cross-validated", "se": "standard error", "std": "std", "n": "number of",
    "gnn": "GNN", "gp": "GP", "bp": "BP", "mlp": "MLP", "resmlp": "ResMLP", "resnn": "ResNN", "dnn": "DNN",
    "elm": "ELM", "ampso": "AMPSO", "mrbmo": "MRBMO", "rbmo": "RBMO", "lm": "LM", "pso": "PSO", "ipso": "IPSO",
    "psoga": "PSO-GA", "ga": "GA", "acor": "ACOR", "swo": "SWO", "aswo": "ASWO", "ooa": "OOA", "dh": "DH",
    "mdh": "modified DH", "ik": "IK", "fk": "FK", "iso": "ISO", "iso9283": "ISO 9283", "ap": "AP", "rp": "RP",
    "ad": "AD", "rd": "RD", "ci95": "95 % interval", "lr": "learning rate", "xyz": "x, y, z", "tcp": "TCP",
    "urdf": "URDF", "gpu": "GPU", "cpu": "CPU", "id": "id", "pct": "%", "nominal": "nominal", "full": "full",
    "vs": "vs", "dof": "degrees of freedom", "g3zi": "G3Zi", "rms": "RMS", "mse": "MSE", "tol": "tolerance",
}
#: Method and model names as people write them (gnn -> GNN), also where a results value or a table cell names one.
_METHODS = {"gnn", "gp", "bp", "mlp", "resmlp", "resnn", "dnn", "elm", "ampso", "mrbmo", "rbmo", "lm", "pso", "ipso",
            "psoga", "aswo", "swo", "ooa", "acor", "dh", "mdh", "urdf"}
_METHOD_RE = re.compile(r"(?<![\w./-])(" + "|".join(sorted(_METHODS, key=len, reverse=True)) + r")(?![\w/-])")
_UNITS = {"mm": "mm", "s": "s", "deg": "deg", "rad": "rad", "pct": "%", "um": "µm", "kg": "kg", "ms": "ms",
          "mm2": "mm²", "n": None}
_RESULT_KEYS: contextvars.ContextVar[frozenset] = contextvars.ContextVar("_RESULT_KEYS", default=frozenset())


def _all_keys(obj, out: set) -> set:
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(str(k))
            _all_keys(v, out)
    elif isinstance(obj, list):
        for v in obj:
            _all_keys(v, out)
    return out


def _keys_of(results: dict) -> frozenset:
    """The snake_case keys of a results file, less the parameter names (base_rx, tool_z: the model's own names)."""
    names = {str(n) for k in ("identified", "fixed", "free") for n in (results.get(k) or []) if isinstance(n, str)}
    names |= _all_keys(results.get("parameters") or {}, set()) | _all_keys(results.get("errors") or {}, set())
    return frozenset(k for k in _all_keys(results, set()) if "_" in k and k not in names)


_SNAKE = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:_[A-Za-z0-9]+)+")


def _label(key: Any) -> str:
    """The words a reader sees for a results key: :data:`LABELS`, else the key in words (underscores to spaces,
    abbreviations spelled as people write them, a unit suffix as "(mm)"). Never snake_case."""
    k = str(key)
    if k in LABELS:
        return LABELS[k]
    m = re.fullmatch(r"(nominal|geometric|full|[a-z0-9_]+?)_(random|grouped|new_session|protocol)_(rmse_mm|best_model)", k)
    if m:
        who = {"nominal": "before calibration (nominal model)", "geometric": "geometric calibration",
               "full": "geometric + best learned stage"}.get(m.group(1), "geometric + " + _label(m.group(1)))
        what = "RMSE (mm)" if m.group(3) == "rmse_mm" else "best learned model"
        if m.group(3) == "best_model":
            who = ""
        return f"{who + ', ' if who else ''}{_SPLIT_WORDS[m.group(2)]}: {what}"
    m = re.fullmatch(r"learned_helps_(random|grouped|new_session|protocol)", k)
    if m:
        return f"learned stage helps ({_SPLIT_WORDS[m.group(1)]})"
    if not re.search(r"_", k):
        return _TOKENS.get(k, k) if k.islower() or k.isdigit() else k
    toks = [t for t in k.split("_") if t]
    unit = None
    if len(toks) > 1 and toks[-1].lower() in _UNITS and _UNITS[toks[-1].lower()]:
        unit = _UNITS[toks.pop().lower()]
    if len(toks) > 1 and toks[0] == "n":  # n_samples: number of samples
        toks = ["number", "of", *toks[1:]]
    words = []
    for i, t in enumerate(toks):
        if i and toks[i - 1] + "_" + t in _SPLIT_WORDS and len(words) and words[-1] == _SPLIT_WORDS[toks[i - 1] + "_" + t]:
            continue
        if i + 1 < len(toks) and t + "_" + toks[i + 1] in _SPLIT_WORDS:
            words.append(_SPLIT_WORDS[t + "_" + toks[i + 1]])
        else:
            words.append(_TOKENS.get(t.lower(), t))
    joined = []  # ampso_gnn: AMPSO-GNN, ooa_dnn: OOA-DNN (an optimiser tuning a network)
    for w in words:
        if joined and joined[-1] in ("AMPSO", "PSO", "IPSO", "GA", "SWO", "ASWO", "OOA", "PSO-GA") \
                and w in ("GNN", "DNN", "BP", "MLP", "ELM", "ResMLP", "ResNN"):
            joined[-1] += "-" + w
        else:
            joined.append(w)
    words = joined
    text = " ".join(words).strip() or k.replace("_", " ")
    return text + (f" ({unit})" if unit else "")


_SEEDS = {"000": "the Delta-robot PSO / BP compensation paper", "002": "the RobotCali MRBMO + GNN paper",
          "003": "the hydraulic-arm ASWO-BP inverse-kinematics paper", "004": "the heavy-load OOA-DNN paper"}


def _seed_words(m: re.Match) -> str:
    text = _SEEDS.get(m.group(2), "the seed paper") + ("'s" if m.group(3) else "")
    return text[0].upper() + text[1:] if m.group(1)[0] == "S" else text


def _words(text: str) -> str:
    """Text as a reader of a clone needs it: the seed papers named in words (not "seed 003"), no reference
    to files a clone does not have (ALGORITHMS.md, ARCHITECTURE.md, ../shared), snake_case result keys in
    words."""
    s = re.sub(r"\b([Ss]eed) (00\d)('s)?", _seed_words, text)
    s = re.sub(r"\s*\((?:see )?(?:\.\./shared/)?(?:ALGORITHMS|ARCHITECTURE)\.md[^)]*\)", "", s)
    s = re.sub(r"\b(?:see |in )?(?:\.\./shared/)?(?:ALGORITHMS|ARCHITECTURE)\.md(?:\s*§\s*[\w.-]+)?",
               "robocal's documentation", s)
    s = re.sub(r"(?:\.\./)+shared/[\w./-]*", "the seed paper's data", s)
    s = re.sub(r"(paper) (protocol)", r"\1's \2", s)
    s = _METHOD_RE.sub(lambda m: _TOKENS[m.group(1)], s)
    return _SNAKE.sub(lambda m: _label(m.group(0)) if _is_key_like(m.group(0), m.string, m.end()) else m.group(0), s)


def _is_key_like(tok: str, text: str = "", end: int = 0) -> bool:
    """A snake_case token that is a results key (words, a unit or a known abbreviation), not a robot name
    (abb_irb120) or a file (held_out.csv is handled by its dot)."""
    if text[end:end + 1] == "." and text[end + 1:end + 2].isalpha():  # a file name (held_out.csv)
        return False
    if tok in _RESULT_KEYS.get():  # a key of the results this page shows
        return True
    toks = tok.split("_")
    known = sum(t.lower() in _TOKENS or t.lower() in _UNITS or t.lower() in {"split", "rmse", "best", "model",
                "helps", "geometric", "learned", "session", "new", "protocol", "random", "grouped", "bounds",
                "residual", "held", "out", "train", "test", "time", "fold", "folds", "samples", "stage", "stages"}
                for t in toks)
    return tok.islower() and known >= 1


def _val(v: Any, parts: Sequence | None = None, tag: str = "td", cls: str | None = None) -> str:
    """A cell (or span) showing ``v``; with ``parts`` it carries the value's JSON pointer and raw JSON value."""
    classes = [c for c in (cls, "num" if _is_number(v) and tag == "td" else None) if c]
    attrs = f' class="{" ".join(classes)}"' if classes else ""
    if parts is not None:
        attrs += f' data-key="{_e(_pointer(parts))}" data-value="{_e(json.dumps(v))}"'
    return f"<{tag}{attrs}>{_e(_fmt_value(v))}</{tag}>"


def _table(header: Sequence[str] | None, rows: Iterable[Sequence[str]], cls: Iterable[str | None] | None = None) -> str:
    """An HTML table; ``rows`` hold ready-made ``<td>`` strings; ``header=None``: a key/value table, no head row."""
    rows = list(rows)
    cls = list(cls) if cls is not None else [None] * len(rows)
    head = "" if header is None else "<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead>"
    body = "".join(("<tr>" if not c else f'<tr class="{c}">') + "".join(r) + "</tr>" for r, c in zip(rows, cls))
    kv = ' class="kv"' if header is None else ""
    return f'<div class="scroll"><table{kv}>{head}<tbody>{body}</tbody></table></div>'


def _kv_table(items: Iterable[tuple[str, Any, Sequence | None]]) -> str:
    """Two-column table of (label, value, JSON path or None)."""
    return _table(None, [[f"<th>{_e(k)}</th>", _val(v, p)] for k, v, p in items])


def _png_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _figure(data: bytes, alt: str, caption: str) -> str:
    return (f'<figure><img alt="{_e(alt)}" src="{_png_uri(data)}"><figcaption>{_e(caption)}</figcaption></figure>')


def _note(text: str) -> str:
    return f'<p class="note">{_e(text)}</p>'


def _results_block(results: dict) -> str:
    """The results as a JSON data block (not executed); ``<`` escaped so no text can close the element."""
    text = json.dumps(results, indent=1, allow_nan=False).replace("<", "\\u003c").replace(">", "\\u003e")
    return f'<script type="application/json" id="results">{text}</script>'


def _page(title: str, subtitle: str, body: str, results: dict) -> str:
    title = _words(title)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{_e(title)}</title><style>{_CSS}</style></head>\n<body><main>"
            f"<h1>{_e(title)}</h1><p class=\"sub\">{_e(subtitle)}</p>\n{body}\n"
            f"{_results_block(results)}\n</main></body></html>\n")


# ---------------------------------------------------------------------- generic JSON rendering
def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (str, bool, int, float, np.integer, np.floating, np.bool_))


def _list_cell(v: list, parts: list) -> str:
    """A list of scalars in one cell, each value a span with its own pointer."""
    if all(_scalar(x) for x in v):
        inner = ", ".join(_val(x, parts + [i], tag="span") for i, x in enumerate(v))
        return f"<td>[{inner}]</td>"
    return f"<td>{_e(_fmt_value(v))}</td>"


def _cell(v: Any, parts: list) -> str:
    if isinstance(v, list):
        return _list_cell(v, parts)
    if isinstance(v, dict):
        return f"<td>{_e(_fmt_value(v))}</td>"
    return _val(v, parts)


def _records_table(rows: Sequence[dict], parts: list) -> str:
    """Table of a list of dicts: a column per key (in order of appearance), a row per dict."""
    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    return _table([_label(c) for c in cols], [[_cell(r[c], parts + [i, c]) if c in r else "<td>–</td>" for c in cols]
                         for i, r in enumerate(rows)])


def _json_html(obj: Any, parts: list, depth: int = 0) -> str:
    """Render a JSON value as tables: scalars as key/value rows, records as tables, nested dicts as sub-headings."""
    if isinstance(obj, list):
        if obj and all(isinstance(r, dict) and all(_scalar(x) or isinstance(x, list) for x in r.values()) for r in obj):
            return _records_table(obj, parts)
        return _table(None, [[_list_cell(obj, parts)]])
    if not isinstance(obj, dict):
        return _table(None, [[_cell(obj, parts)]])
    flat = [(k, v) for k, v in obj.items() if _scalar(v) or (isinstance(v, list) and all(_scalar(x) for x in v))]
    rest = [(k, v) for k, v in obj.items() if (k, v) not in flat]
    out = []
    if flat:
        out.append(_table(None, [[f"<th>{_e(_label(k))}</th>", _cell(v, parts + [k])] for k, v in flat]))
    # a dict of flat dicts: one table, a row per key
    table_like = [(k, v) for k, v in rest if isinstance(v, dict) and v and all(_scalar(x) for x in v.values())]
    if len(table_like) >= 2 and len(table_like) == len(rest):
        rows = [{"__label__": k, "__key__": k, **v} for k, v in table_like]
        cols = [c for c in dict.fromkeys(c for r in rows for c in r) if c not in ("__label__", "__key__")]
        out.append(_table([""] + [_label(c) for c in cols], [[f"<th>{_e(_label(r['__label__']))}</th>"]
                                         + [_cell(r[c], parts + [r["__key__"], c]) if c in r else "<td>–</td>"
                                            for c in cols] for r in rows]))
        return "".join(out)
    tag = f"h{min(max(depth, 1) + 2, 6)}"  # depth 0 and 1: h3, then h4, h5, h6
    for k, v in rest:
        out.append(f"<{tag}>{_e(_label(k))}</{tag}>")
        out.append(_json_html(v, parts + [k], depth + 1) if depth < 5 else f"<p>{_e(_fmt_value(v))}</p>")
    return "".join(out)


# ---------------------------------------------------------------------- markdown (tables.md)
_MD_TABLE_SEP = re.compile(r"^\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")
_MD_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*%?")


def _md_inline(text: str) -> str:
    """Escape, then ``code``, **bold** and *italic*; links keep their text and show the target as text."""
    s = _e(_words(text))
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)
    s = re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"<em>\1</em>", s)
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r"\1 (\2)", s)


def _md_cells(line: str) -> list[str]:
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") else s
    return [c.strip() for c in s.split("|")]


def _md_cell(c: str) -> str:
    """A table cell: a number with more than 4 decimals rounded (:func:`_fmt_num`), other text in words."""
    m = re.fullmatch(r"([-+]?\d*\.(\d{5,})(?:[eE][-+]?\d+)?)(\s*%?)", c.strip())
    if m:
        return _e(_fmt_num(float(m.group(1))) + m.group(3))
    if _SNAKE.fullmatch(c.strip()):
        return _e(_label(c.strip()))
    if c.strip() in _METHODS:
        return _e(_TOKENS[c.strip()])
    return _md_inline(c)


def markdown_to_html(text: str) -> str:
    """Convert the markdown robocal writes (headings, pipe tables, lists, paragraphs) to escaped HTML.

    Parameters
    ----------
    text : str
        Markdown, e.g. an experiment's ``tables.md``.

    Returns
    -------
    str
        HTML fragment: ``#`` headings become ``h2``-``h6`` (one level down, the page has its own ``h1``),
        pipe tables become ``<table>``, ``-``/``*`` items ``<ul>``, other lines paragraphs. Links are
        not made clickable (the report needs no network); their target is shown as text.
    """
    lines = text.splitlines()
    out: list[str] = []
    para: list[str] = []
    i = 0

    def flush():
        if para:
            out.append(f"<p>{_md_inline(' '.join(para))}</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        m = re.match(r"^(#{1,6})\s+(.*)$", line)
        if not line.strip():
            flush()
            i += 1
        elif m:
            flush()
            level = min(len(m.group(1)) + 1, 6)
            out.append(f"<h{level}>{_md_inline(m.group(2).strip())}</h{level}>")
            i += 1
        elif "|" in line and i + 1 < len(lines) and _MD_TABLE_SEP.match(lines[i + 1]):
            flush()
            head = _md_cells(line)
            i += 2
            rows = []
            while i < len(lines) and "|" in lines[i] and lines[i].strip():
                rows.append(_md_cells(lines[i]))
                i += 1
            th = "".join(f"<th>{_e(_label(h)) if h in LABELS or _SNAKE.fullmatch(h) else _md_inline(h)}</th>"
                         for h in head)
            body = "".join("<tr>" + "".join(('<td class="num">' if _MD_NUMBER.fullmatch(c) else "<td>")
                                            + _md_cell(c) + "</td>" for c in r) + "</tr>" for r in rows)
            out.append(f'<div class="scroll"><table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table></div>')
        elif re.match(r"^\s*[-*]\s+", line):
            flush()
            items = []
            while i < len(lines) and re.match(r"^\s*[-*]\s+", lines[i]):
                items.append(re.sub(r"^\s*[-*]\s+", "", lines[i]))
                i += 1
            out.append("<ul>" + "".join(f"<li>{_md_inline(t)}</li>" for t in items) + "</ul>")
        else:
            para.append(line.strip())
            i += 1
    flush()
    return "\n".join(out)


# ---------------------------------------------------------------------- reading the folder
def _read_json(path: Path, what: str) -> dict:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: no such file; {what}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path} is not valid JSON ({exc}); the file is corrupt: rerun the command that wrote it.") from None
    if not isinstance(obj, dict):
        raise DataError(f"{path} holds a JSON {type(obj).__name__}, not an object; pass the results.json that "
                        "robocal wrote.")
    return obj


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r]
    if not rows:
        raise DataError(f"{path} is empty; rerun `robocal calibrate` to write it again.")
    return rows[0], rows[1:]


def _png_bytes(path: Path) -> bytes | None:
    data = path.read_bytes()
    return data if data.startswith(_PNG_MAGIC) else None


def _floats(rows: list[list[str]], idx: list[int], path: Path, header: list[str]) -> np.ndarray:
    try:
        return np.array([[float(r[j]) for j in idx] for r in rows], dtype=float).reshape(len(rows), len(idx))
    except (ValueError, IndexError):
        raise DataError(f"{path}: columns {[header[j] for j in idx]} must be numbers on every line; rerun "
                        "`robocal calibrate` to write the file again.") from None


def _point_errors(r: np.ndarray) -> np.ndarray:
    """Per-point error magnitude (mm) of residual rows as ``robocal calibrate`` scores them: |r| for distances,
    the norm of x, y, z for positions and poses (orientation left out), the RMS over markers of their norms."""
    if r.shape[1] == 1:
        return np.abs(r[:, 0])
    if r.shape[1] == 6:
        return np.linalg.norm(r[:, :3], axis=1)
    return np.sqrt(np.mean(np.sum(r.reshape(len(r), -1, 3) ** 2, axis=-1), axis=1))


def _cal_wrote(cal_dir: Path, name: str) -> bool:
    """Whether ``cal_dir/name`` is a file of the folder's current run: the folder's manifest lists it
    (:func:`robocal.report.outdir.written_by_run`) and, where its results.json names the files the run wrote
    (``"files"``), it is one of them; a file an earlier run left in the folder is never read."""
    if not written_by_run(cal_dir, name):
        return False
    try:
        files = json.loads((Path(cal_dir) / "results.json").read_text(encoding="utf-8")).get("files")
    except (OSError, ValueError, AttributeError):
        return True
    if not isinstance(files, dict) or not files:
        return True
    return name in {Path(str(v)).name for v in files.values()}


def calibration_samples(cal_dir) -> dict:
    """The per-sample rows of a calibration folder, as its files hold them (no model is evaluated).

    Parameters
    ----------
    cal_dir : str or Path
        A ``robocal calibrate`` output folder.

    Returns
    -------
    dict
        ``n``; ``source`` (``"held_out.csv"`` when the folder has it, else ``"residuals.csv"``) and
        ``held_out`` (bool); ``columns`` (residual column names); ``after`` (M, k) residuals: of each fold's
        calibration at its test points (``held_out.csv``, ``robocal calibrate`` writes it for a random or
        grouped split), else of the saved calibration at every sample (``residuals.csv``, in-sample); mm,
        degrees for a pose's orientation; ``before`` (M, k) held_out.csv's ``nominal_residual*`` columns, or
        None; ``n_folds`` (held_out.csv with a fold column); ``q`` (M, n) joint columns as the file holds them
        (degrees revolute, mm prismatic) and ``y`` (M, k) measured columns (a pose's orientation in degrees),
        each None when the file lacks them; ``xyz`` (M, 3) measured positions or None; ``notes`` (list of str).

    Raises
    ------
    DataError
        The file has no residual column, or non-numbers in the columns read.
    """
    cal_dir = Path(cal_dir)
    held_out = _cal_wrote(cal_dir, "held_out.csv")
    path = cal_dir / ("held_out.csv" if held_out else "residuals.csv")
    if not _cal_wrote(cal_dir, path.name):
        return {"n": 0, "columns": [], "after": None, "before": None, "q": None, "y": None, "xyz": None,
                "held_out": False, "source": "", "notes": [f"no residuals.csv in {cal_dir}: the per-sample "
                                                           "figures are left out."]}
    header, rows = _read_csv(path)
    qidx = [j for j, c in enumerate(header) if re.fullmatch(r"q[1-9][0-9]*", c)]
    ridx = [j for j, c in enumerate(header) if c == "residual" or c.startswith("residual_")]
    nidx = [header.index(f"nominal_{header[j]}") for j in ridx if f"nominal_{header[j]}" in header]
    if not ridx:
        raise DataError(f"{path} has no residual column (expected 'residual' or 'residual_<column>', as "
                        f"`robocal calibrate` writes); it has {header}.")
    rcols = [header[j] for j in ridx]
    ycols = [c[len("residual_"):] if c.startswith("residual_") else "L" for c in rcols]
    yidx = [header.index(c) for c in ycols if c in header]
    out = {"n": len(rows), "columns": rcols, "after": _floats(rows, ridx, path, header), "before": None,
           "q": _floats(rows, qidx, path, header) if qidx else None,
           "y": _floats(rows, yidx, path, header) if len(yidx) == len(ycols) else None,
           "xyz": _floats(rows, [header.index(c) for c in "xyz"], path, header) if all(c in header for c in "xyz")
           else None, "held_out": held_out, "source": path.name, "notes": []}
    if held_out and len(nidx) == len(ridx):
        out["before"] = _floats(rows, nidx, path, header)
    if held_out and "fold" in header:
        jf = header.index("fold")
        out["n_folds"] = len({r[jf] for r in rows})
    return out


def _calibration_arrays(cal_dir: Path, nominal_residuals=None, tool_points=None, notes: Sequence[str] = ()) -> dict:
    """Per-sample arrays behind the calibration report's figures.

    Parameters
    ----------
    cal_dir : Path
    nominal_residuals : array_like, shape (M, k), optional
        Residuals of the nominal reference at the rows of :func:`calibration_samples` (used where the file
        has none), computed by the caller from the saved calibration (mm; degrees for orientations).
    tool_points : array_like, shape (M, 3), optional
        Tool points of the calibrated model at those rows, in its world frame (mm).
    notes : sequence of str
        What the caller could not compute, and why.

    Returns
    -------
    dict
        :func:`calibration_samples` with ``before`` (the file's nominal reference, else
        ``nominal_residuals``, else None), ``positions`` (M, 3) (``tool_points``, or the measured x, y, z,
        or None) and ``positions_from`` (str) added, and ``notes`` extended.
    """
    out = calibration_samples(cal_dir)
    out["positions"], out["positions_from"] = None, ""
    out["notes"] = list(out["notes"]) + list(notes)
    n, k = out["n"], len(out["columns"])
    if n and out["before"] is None and nominal_residuals is not None:
        out["before"] = _sample_array(nominal_residuals, (n, k), "nominal_residuals", out["source"])
    if n and tool_points is not None:
        out["positions"] = _sample_array(tool_points, (n, 3), "tool_points", out["source"])
        out["positions_from"] = "tool points of the calibrated model, in its world frame"
    if n and out["before"] is None and not notes and (Path(cal_dir) / "calibration.json").is_file():
        out["notes"].append("the nominal reference per sample is left out: it needs the calibrated model (`robocal "
                            "report` computes it; from Python pass robocal.calibrate.calibration_report_inputs(folder) "
                            "to write_calibration_report).")
    if out["positions"] is None and out["xyz"] is not None:
        out["positions"] = out["xyz"]
        out["positions_from"] = "measured positions (instrument frame)"
    return out


def _sample_array(a, shape: tuple[int, int], name: str, source: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        raise DataError(f"{name} must have one row per sample of {source}, shape {shape}, got {a.shape}; compute it "
                        "with robocal.calibrate.calibration_report_inputs on the same folder.")
    return a


# ---------------------------------------------------------------------- figures (matplotlib, no pyplot state)
def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return buf.getvalue()


def _new_figure(w: float, h: float):
    from matplotlib.figure import Figure  # Agg canvas; nothing global is touched

    return Figure(figsize=(w, h), layout="constrained")


_COLORS = {"nominal": "#d62728", "calibrated": "#1f77b4"}


def _fig_histogram(series: dict[str, np.ndarray], title: str) -> bytes:
    """Histogram of per-point error magnitudes on log-spaced bins (before and after differ by orders of magnitude)."""
    fig = _new_figure(8, 3.6)
    ax = fig.subplots()
    vals = np.concatenate([v for v in series.values()])
    pos = vals[vals > 0]
    lo, hi = (pos.min(), pos.max()) if pos.size else (1e-3, 1.0)
    if hi <= lo:
        lo, hi = lo / 2, hi * 2
    bins = np.logspace(np.log10(lo) - 0.05, np.log10(hi) + 0.05, 40)
    for name, v in series.items():
        ax.hist(np.clip(v, bins[0], None), bins=bins, alpha=0.6, label=f"{name} ({v.size} points)",
                color=_COLORS.get(name))
    ax.set_xscale("log")
    ax.set_xlabel("error magnitude (mm, log scale)")
    ax.set_ylabel("points")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _fig_png(fig)


def _fig_axes(series: dict[str, np.ndarray], columns: list[str]) -> bytes:
    """Box plots of the signed residual per measured column, one panel per stage (and per unit)."""
    names = [c[len("residual_"):] if c.startswith("residual_") else c for c in columns]
    groups = [("mm", [i for i, n in enumerate(names) if n not in ("rx", "ry", "rz")]),
              ("deg", [i for i, n in enumerate(names) if n in ("rx", "ry", "rz")])]
    groups = [g for g in groups if g[1]]
    fig = _new_figure(4.2 * len(series) + 0.5, 3.4 * len(groups) + 0.3)
    axes = np.asarray(fig.subplots(len(groups), len(series), squeeze=False))
    for row, (unit, idx) in enumerate(groups):  # a row per unit (mm; degrees for a pose's orientation)
        for col, (name, r) in enumerate(series.items()):
            ax = axes[row, col]
            ax.boxplot([r[:, i] for i in idx], tick_labels=[names[i] for i in idx], showfliers=True,
                       flierprops={"markersize": 2})
            ax.axhline(0.0, color="0.5", lw=0.8)
            ax.set_title(f"{name}", fontsize=10, color=_COLORS.get(name, "k"))
            ax.set_ylabel(f"residual ({unit})")
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle("signed residual per measured axis (measured minus predicted)", fontsize=10)
    return _fig_png(fig)


def _fig_spatial(positions: np.ndarray, series: dict[str, np.ndarray], where: str) -> bytes:
    """Tool positions in the x-y and x-z planes coloured by error magnitude, a row per stage."""
    fig = _new_figure(10, 3.9 * len(series))
    axes = np.atleast_2d(fig.subplots(len(series), 2))
    for row, (name, err) in enumerate(series.items()):
        for col, (j, lab) in enumerate(((1, "y"), (2, "z"))):
            ax = axes[row, col]
            order = np.argsort(err)  # the largest errors drawn last, on top
            sc = ax.scatter(positions[order, 0], positions[order, j], c=err[order], s=14, cmap="viridis",
                            vmin=0.0, vmax=float(err.max()) if err.size and err.max() > 0 else 1.0)
            ax.set_xlabel("x (mm)")
            ax.set_ylabel(f"{lab} (mm)")
            ax.set_title(f"{name}: x-{lab}", fontsize=10)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            fig.colorbar(sc, ax=ax, label="error (mm)")
    fig.suptitle(f"error magnitude over the workspace ({where})", fontsize=10)
    return _fig_png(fig)


# ---------------------------------------------------------------------- calibration report
def _get(d: Any, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _summary_section(res: dict, cal_dir: Path) -> str:
    cfg = res.get("config") if isinstance(res.get("config"), dict) else {}
    items = []
    for label, parts in (("robot", ["config", "robot"]), ("measurement", ["config", "measurement"]),
                         ("method", ["config", "method"]), ("parameterization", ["config", "parameterization"]),
                         ("samples", ["n_samples"]), ("samples", ["n_points"]), ("training samples", ["n_train"]),
                         ("test samples", ["n_test"]), ("data file", ["data"]), ("seed", ["seed"]),
                         ("time (s)", ["time_s"]), ("robocal version", ["robocal_version"]),
                         ("CPU", ["numerics", "cpu"]), ("numerical kernels pinned", ["numerics", "pinned"])):
        v = _get(res, *parts, default=KeyError)
        if v is not KeyError:
            items.append((label, v, parts))
    if not cfg and "kind" in res:
        items.insert(0, ("kind", res["kind"], ["kind"]))
    items.append(("folder", str(cal_dir), None))
    return "<h2>Robot and data</h2>" + _kv_table(items)


def _in_sample_split(split) -> bool:
    """Whether a results.json ``split`` says nothing was held out (``robocal calibrate --split none``)."""
    return isinstance(split, str) and split.strip().lower().startswith("none")


def _accuracy_section(res: dict) -> str:
    keys = ("rmse", "std", "max", "mean")
    ho = res.get("held_out")
    rows, stage_rows = [], []
    if isinstance(ho, dict) and ho:
        for stage, st in ho.items():
            if isinstance(st, dict):
                stage_rows.append((stage, st, ["held_out", stage]))
        extra = [k for k in ("n", "n_folds") if any(k in st for _, st, _ in stage_rows)]
    elif isinstance(res.get("table"), list):
        stage_rows = [(str(r.get("stage", i)), r, ["table", i]) for i, r in enumerate(res["table"]) if isinstance(r, dict)]
        extra = []
    else:
        return ""
    for stage, st, parts in stage_rows:
        rows.append([f"<th>{_e(stage)}</th>"] + [_val(st.get(k), parts + [k] if k in st else None)
                                                 for k in (*keys, *extra)])
    split = res.get("split")
    in_sample = _in_sample_split(split)  # --split none: nothing was held out
    head = f"<h2>Accuracy before and after ({'in-sample' if in_sample else 'held out'})</h2>"
    if split is not None:
        head += f'<p>Split: {_val(split, ["split"], tag="span")}</p>'
    text = _table(["stage", "RMSE (mm)", "std (mm)", "max (mm)", "mean (mm)", *map(_label, extra)], rows)
    orientation = _orientation_table(stage_rows, in_sample)
    if orientation:
        text = "<h3>Position error</h3>" + text + orientation
    if res.get("nominal_definition"):
        text += f'<p class="note">nominal: {_val(res["nominal_definition"], ["nominal_definition"], tag="span")}</p>'
    if isinstance(ho, dict) and in_sample:
        text += _note("RMSE, std, max and mean are of the per-point error magnitudes on the samples the calibration "
                      "was fitted on (no split: in-sample, optimistic).")
    elif isinstance(ho, dict):
        text += _note("RMSE, std, max and mean are of the per-point error magnitudes on the held-out samples "
                      "(mean over folds where the split has several; the pooled figures are in the results JSON).")
    return head + text


def _selection_reason(r: dict, kept: dict | None) -> str:
    """Why a candidate was kept or not, from its row and the kept row of its step (the one-standard-error rule)."""
    if not r.get("applicable", True):
        return "not applicable to these data"
    if r.get("kept"):
        return "kept: the simplest candidate of this step within one standard error of the best"
    e, se = r.get("cv_rmse_mm"), r.get("cv_se_mm")
    if kept is None or not _is_number(e) or not _is_number(kept.get("cv_rmse_mm")):
        return ""
    k = float(kept["cv_rmse_mm"])
    if e >= k:
        return f"higher error than the kept stack ({_fmt_num(k)} mm)"
    return (f"lower by {_fmt_num(k - e)} mm, within one standard error ({_fmt_num(se) if _is_number(se) else '–'} mm): "
            "the simpler kept stack is preferred")


def _selection_section(res: dict) -> str:
    """The cross-validation table of the stage choice (results.json ``selection``) in words."""
    sel = res.get("selection")
    table = sel.get("table") if isinstance(sel, dict) else None
    if not isinstance(table, list) or not table:
        return ""
    rows, classes = [], []
    kept_by_step = {r.get("step"): r for r in table if isinstance(r, dict) and r.get("kept")}
    last_kept = None  # a step without a kept row of its own is judged against the stack kept so far
    for i, r in enumerate(table):
        if not isinstance(r, dict):
            continue
        p = ["selection", "table", i]
        kept = r.get("kept")
        reason = r.get("reason") or _selection_reason(r, kept_by_step.get(r.get("step"), last_kept))
        last_kept = r if kept else last_kept
        rows.append([f"<td>{_e(_words(str(r.get('candidate', '–'))))}</td>",
                     f"<td>{_e(_words(str(r.get('step', '–'))))}</td>",
                     _val(r.get("cv_rmse_mm"), p + ["cv_rmse_mm"] if "cv_rmse_mm" in r else None),
                     _val(r.get("cv_se_mm"), p + ["cv_se_mm"] if "cv_se_mm" in r else None),
                     f"<td>{'yes' if kept else 'no'}</td>", f"<td>{_e(_words(str(reason)) or '–')}</td>"])
        classes.append(None if kept else "fixed")
    head = "<h2>Choice of the stages (cross-validated)</h2>"
    if sel.get("split"):
        head += f'<p>Split: {_val(sel["split"], ["selection", "split"], tag="span")}</p>'
    note = ("Each candidate stack refitted on every fold and scored on the fold it did not see: RMSE and its "
            "standard error in mm.")
    if sel.get("rule"):
        note += f" Rule: {_words(str(sel['rule']))}."
    return head + _table(["candidate", "step", "cross-validated RMSE (mm)", "standard error (mm)", "kept", "reason"],
                         rows, classes) + _note(note)


def _orientation_table(stage_rows: list, in_sample: bool) -> str:
    """The orientation error (deg) of the stages that carry ``orientation_deg`` (pose calibrations), else ""."""
    rows = []
    for stage, st, parts in stage_rows:
        o = st.get("orientation_deg") if isinstance(st, dict) else None
        if not isinstance(o, dict):
            continue
        p = parts + ["orientation_deg"]
        rows.append([f"<th>{_e(stage)}</th>"] + [_val(o.get(k), p + [k]) for k in ("rmse", "max", "mean", "std")]
                    + [_val(_get(o, "per_axis", ax), p + ["per_axis", ax]) for ax in ("rx", "ry", "rz")])
    if not rows:
        return ""
    where = "the samples the calibration was fitted on" if in_sample else "the held-out samples (mean over folds)"
    return ("<h3>Orientation error</h3>"
            + _table(["stage", "RMSE (deg)", "max (deg)", "mean (deg)", "std (deg)", "RMSE about x, rx (deg)",
                      "RMSE about y, ry (deg)", "RMSE about z, rz (deg)"], rows)
            + _note(f"Orientation error of a sample: the rotation angle (0 to 180 degrees) of its residual rotation "
                    f"R_measured R_predicted^T; per axis: the root mean square of the x, y and z components of that "
                    f"rotation's rotation vector. On {where}."))


_PARAM_LABELS = {"std_error": "std error", "ci95_low": "95 % low", "ci95_high": "95 % high",
                 "difference": "difference", "identified": "identified"}


def _parameters_section(cal_dir: Path, res: dict) -> str:
    path = cal_dir / "parameters.csv"
    if _cal_wrote(cal_dir, "parameters.csv"):
        header, rows = _read_csv(path)
        ident = header.index("identified") if "identified" in header else None
        body, classes = [], []
        for i, r in enumerate(rows):
            cells = []
            for j, c in enumerate(header):
                raw = r[j] if j < len(r) else ""
                try:
                    num = float(raw)
                    is_num = raw.strip() != "" and c not in ("name", "group", "unit", "identified")
                except ValueError:
                    is_num = False
                if is_num:  # mm and degrees to 4 decimals (a 270.0932 mm length is not 270.1)
                    shown = str(int(num)) if float(num).is_integer() else f"{num:.4f}"
                    cells.append(f'<td class="num" data-source="parameters.csv" data-row="{i}" data-col="{_e(c)}" '
                                 f'data-value="{_e(raw)}">{_e(shown)}</td>')
                elif c == "identified" and raw.strip().lower() in ("true", "false", "1", "0"):
                    cells.append(f"<td>{'yes' if raw.strip().lower() in ('true', '1') else 'no'}</td>")
                else:
                    cells.append(f"<td>{_e(raw if raw != '' else '–')}</td>")
            body.append(cells)
            classes.append("fixed" if ident is not None and r[ident].strip().lower() in ("false", "0") else None)
        has_ci = any(c in header for c in ("std_error", "ci95_low", "ci95_high"))
        note = ("Lengths in mm, angles in degrees (the unit column); nominal, calibrated and difference as in "
                "parameters.csv. Greyed rows were not identified and stay at their initial values.")
        if has_ci:
            note += (" Standard errors and 95 % intervals as in parameters.csv (how they were computed: the "
                     "Uncertainty section); empty for parameters that were not identified.")
        return ("<h2>Parameters</h2>" + _table([_PARAM_LABELS.get(c, c) for c in header], body, classes)
                + _note(note))
    err = res.get("errors")
    if isinstance(err, dict) and err:
        return ("<h2>Identified errors</h2>" + _json_html(err, ["errors"], depth=1)
                + _note("From results.json (this folder has no parameters.csv)."))
    return ""


def _identifiability_section(res: dict, cal_dir: Path) -> str:
    # serial calibrations list "identified", the Delta calibrator "free"
    ident_key = next((k for k in ("identified", "free") if isinstance(res.get(k), list)), None)
    fixed = res.get("fixed") if isinstance(res.get("fixed"), list) else None
    if ident_key is None and fixed is None and "condition_number" not in res:
        return ""
    merged = {}
    try:
        cal_obj = json.loads((cal_dir / "calibration.json").read_text(encoding="utf-8"))
        merged = cal_obj.get("merged") or {} if isinstance(cal_obj, dict) else {}
    except (OSError, ValueError):
        pass
    parts = ["<h2>Identifiability</h2>"]
    items = []
    if "condition_number" in res:
        items.append(("condition number of the scaled identification Jacobian", res["condition_number"],
                      ["condition_number"]))
    counts = []
    if ident_key:
        counts.append(("identified parameters", ident_key))
    if fixed is not None:
        counts.append(("fixed (not identifiable from these data)", "fixed"))
    rows = [[f"<th>{_e(k)}</th>", _val(v, p)] for k, v, p in items]
    # a count is the length of a list in results.json: data-count-of names it
    rows += [[f"<th>{_e(k)}</th>", f'<td class="num" data-count-of="{_e(_pointer([key]))}">{len(res[key])}</td>']
             for k, key in counts]
    parts.append(_table(None, rows))
    if ident_key:
        parts.append("<h3>Identified</h3><ul class=\"names\">"
                     + "".join(f"<li>{_val(n, [ident_key, i], tag='span')}</li>" for i, n in enumerate(res[ident_key]))
                     + "</ul>")
    if fixed:
        rows = []
        for i, n in enumerate(fixed):
            why = merged.get(n) if isinstance(merged, dict) else None
            if why:
                reason = "merged with " + ", ".join(map(str, why))
            else:
                reason = "no effect on the measurements" if why == [] else ""
            rows.append([_val(n, ["fixed", i]), f"<td>{_e(reason or '–')}</td>"])
        parts.append("<h3>Fixed</h3>" + _table(["parameter", "why (from calibration.json)"], rows))
    for key, label in (("implausible", "Implausible values"), ("warnings", "Warnings")):
        v = res.get(key)
        if isinstance(v, list) and v:
            parts.append(f"<h3>{label}</h3><ul>" + "".join(f"<li>{_val(x, [key, i], tag='span')}</li>"
                                                            for i, x in enumerate(v)) + "</ul>")
    return "".join(parts)


def _figures_section(cal_dir: Path, arrays: dict) -> str:
    out = ["<h2>Figures</h2>"]
    pe = cal_dir / "point_errors.png"
    try:
        in_sample = _in_sample_split(json.loads((cal_dir / "results.json").read_text(encoding="utf-8")).get("split"))
    except (OSError, ValueError, AttributeError):
        in_sample = False
    if _cal_wrote(cal_dir, "point_errors.png"):
        data = _png_bytes(pe)
        if data is not None and in_sample:
            out.append("<h3>Error per point (in-sample)</h3>"
                       + _figure(data, "in-sample error per point", "point_errors.png, as written by "
                                 "`robocal calibrate`: every sample, which the calibration was fitted on (no split)."))
        elif data is not None:
            out.append("<h3>Held-out error per test point</h3>"
                       + _figure(data, "held-out error per test point", "point_errors.png, as written by "
                                 "`robocal calibrate`: the held-out points of the split above."))
    after = arrays.get("after")
    if after is not None and arrays["n"]:
        series = {}
        if arrays.get("before") is not None:
            series["nominal"] = arrays["before"]
        series["calibrated"] = after
        if arrays.get("held_out"):
            folds = arrays.get("n_folds", 1)
            where = (f"the {arrays['n']} held-out points of held_out.csv, "
                     + ("each fold's test points against that fold's calibration and nominal reference"
                        if folds > 1 else "the test points against the calibration fitted on the rest")
                     + " (held out: the statistics of the table above)")
        else:
            where = (f"all {arrays['n']} samples of residuals.csv; the saved calibration was fitted on all of "
                     "them, so these are in-sample " + ("(no split: nothing was held out)" if in_sample else
                                                       "(the held-out figures are in the table above)"))
        tag = " (held out)" if arrays.get("held_out") else " (in-sample)"
        out.append(f"<h3>Error histograms, before and after{tag}</h3>"
                   + _figure(_fig_histogram({k: _point_errors(v) for k, v in series.items()},
                                            "per-point error magnitude"),
                             "error histograms before and after calibration",
                             f"Per-point error magnitude (position part; mm), {where}."))
        out.append(f"<h3>Per-axis residuals{tag}</h3>"
                   + _figure(_fig_axes(series, arrays["columns"]), "per-axis residuals before and after",
                             f"Signed residuals per measured column, {where}."))
        if arrays.get("positions") is not None:
            out.append(f"<h3>Spatial error map{tag}</h3>"
                       + _figure(_fig_spatial(arrays["positions"], {k: _point_errors(v) for k, v in series.items()},
                                              arrays["positions_from"]),
                                 "error magnitude over the workspace",
                                 f"Positions: {arrays['positions_from']}; colour: per-point error magnitude (mm), "
                                 f"{where}."))
    for n in arrays.get("notes", []):
        out.append(_note(n))
    return "".join(out) if len(out) > 1 else ""


def _optional_section(res: dict, key: str, title: str, note: str = "", skip: Sequence[str] = ()) -> str:
    """``res[key]`` rendered as tables under ``title`` (nothing when absent); entries in ``skip`` left out."""
    v = res.get(key)
    if v is None or v == {} or v == []:
        return ""
    if isinstance(v, dict) and skip:
        v = {k: x for k, x in v.items() if k not in skip}
    return f"<h2>{_e(title)}</h2>" + (_note(note) if note else "") + _json_html(v, [key], depth=1)


def _uncertainty_section(res: dict, cal_dir: Path) -> str:
    """The uncertainty summary; per-parameter entries are left to the parameter table when it has them."""
    path = cal_dir / "parameters.csv"
    in_table = _cal_wrote(cal_dir, "parameters.csv") and "std_error" in _read_csv(path)[0]
    if not in_table:
        return _optional_section(res, "uncertainty", "Uncertainty")
    return _optional_section(res, "uncertainty", "Uncertainty",
                             "The standard error and 95 % interval of each parameter are in the parameter table "
                             "(parameters.csv); the full lists are in the results JSON.", skip=("std_errors", "ci95"))


def _files_section(folder: Path) -> str:
    names = sorted(p.name for p in folder.iterdir() if not p.name.startswith(".") and _cal_wrote(folder, p.name))
    items = "".join(f"<li><code>{_e(n)}</code></li>" for n in names)
    return f'<h2>Files in the folder</h2><ul class="names">{items}</ul>'


def _out_path(folder: Path, out) -> Path:
    out = folder / "report.html" if out is None else Path(out)
    check_writable_file(out)
    return out


def write_calibration_report(cal_dir, out=None, *, nominal_residuals=None, tool_points=None,
                             notes: Sequence[str] = ()) -> Path:
    """Write a self-contained HTML report of a ``robocal calibrate`` output folder.

    Parameters
    ----------
    cal_dir : str or Path
        Folder with ``results.json`` (required), and, as ``robocal calibrate`` writes them,
        ``calibration.json``, ``parameters.csv``, ``residuals.csv``, ``held_out.csv`` and ``point_errors.png``;
        sections whose files are missing are left out (the page says so).
    out : str or Path, optional
        HTML file to write (default ``cal_dir/report.html``); written atomically.
    nominal_residuals : array_like, shape (M, k), optional
        The nominal reference's residuals at the M rows of ``held_out.csv`` (or ``residuals.csv``), used
        where the file has none (mm; degrees for orientations); left out when None (the page says so).
    tool_points : array_like, shape (M, 3), optional
        The calibrated model's tool points at those rows (mm, its world frame), for the spatial map; the
        measured x, y, z when None.
    notes : sequence of str
        Shown under the figures (what the caller could not compute).

    The last three need the calibrated model: :func:`robocal.calibrate.calibration_report_inputs` computes
    them from the folder (``write_calibration_report(d, **calibration_report_inputs(d))``); this package
    evaluates no model.

    Returns
    -------
    Path
        The written file.

    Notes
    -----
    The page shows the robot and data summary, the split, the held-out before/after table
    (``held_out``: RMSE, std, max, mean in mm), the parameter table (every column of
    ``parameters.csv``, with standard errors and 95 % intervals where present), the held-out
    per-point figure, histograms, per-axis box plots and an x-y / x-z map of the per-sample
    errors before and after: held out from ``held_out.csv`` (each fold's calibration and nominal
    reference at its test points) where the folder has it, otherwise in-sample from
    ``residuals.csv`` (the nominal reference passed in, from ``calibration.json``; the page says
    which), the identifiability result, and, when ``results.json`` has
    them, the ``iso9283`` and ``uncertainty`` entries. Raw values sit in ``data-key`` /
    ``data-value`` attributes and in a ``<script type="application/json" id="results">`` block.

    Raises
    ------
    DataError
        ``cal_dir`` is not a folder, or ``results.json`` is missing or not valid JSON.
    """
    cal_dir = Path(cal_dir)
    if not cal_dir.is_dir():
        raise DataError(f"calibration folder {str(cal_dir)!r} does not exist or is not a folder; pass the --out "
                        "folder of `robocal calibrate`.")
    res = _read_json(cal_dir / "results.json", "pass a folder written by `robocal calibrate` (it writes results.json).")
    _RESULT_KEYS.set(_keys_of(res))
    out = _out_path(cal_dir, out)
    arrays = _calibration_arrays(cal_dir, nominal_residuals, tool_points, notes)
    robot = _get(res, "config", "robot", default=None) or res.get("kind") or "robot"
    meas = _get(res, "config", "measurement", default=None)
    title = f"Calibration report: {robot}"
    subtitle = (f"{meas + ' measurement, ' if meas else ''}robocal {res.get('robocal_version', '?')}; "
                f"folder {cal_dir}")
    body = "".join([
        _summary_section(res, cal_dir),
        _accuracy_section(res),
        _figures_section(cal_dir, arrays),
        _selection_section(res),
        _parameters_section(cal_dir, res),
        _identifiability_section(res, cal_dir),
        _uncertainty_section(res, cal_dir),
        _optional_section(res, "iso9283", "ISO 9283 pose accuracy and repeatability",
                          "Pose accuracy AP and repeatability RP (and distance accuracy AD, RD where available), "
                          "mm, from repeated measurements of commanded poses."),
        _optional_section(res, "registration", "Registration"),
        _optional_section(res, "config", "Configuration"),
        _files_section(cal_dir),
    ])
    write_text_atomic(out, _page(title, subtitle, body, res))
    return out


# ---------------------------------------------------------------------- experiment report
def write_experiment_report(results_dir, out=None) -> Path:
    """Write a self-contained HTML report of a ``robocal reproduce`` or ``robocal demo`` output folder.

    Parameters
    ----------
    results_dir : str or Path
        Folder with ``results.json`` and/or ``tables.md`` and PNG figures.
    out : str or Path, optional
        HTML file to write (default ``results_dir/report.html``); written atomically.

    Returns
    -------
    Path
        The written file.

    Notes
    -----
    The page shows the summary (the top-level scalars of ``results.json`` and its ``summary``
    entry, with ``data-key`` / ``data-value`` attributes), ``tables.md`` converted to HTML
    (:func:`markdown_to_html`), every PNG of the folder embedded, the interpretation and the
    configuration; ``results.json`` itself is embedded as a JSON data block.

    Raises
    ------
    DataError
        Not a folder, or neither ``results.json`` nor ``tables.md`` is in it.
    """
    d = Path(results_dir)
    if not d.is_dir():
        raise DataError(f"results folder {str(d)!r} does not exist or is not a folder; pass the --out folder of "
                        "`robocal reproduce NAME` or `robocal demo`.")
    has_json, has_md = written_by_run(d, "results.json"), written_by_run(d, "tables.md")
    if not (has_json or has_md):
        raise DataError(f"{d} has neither results.json nor tables.md; pass the --out folder of `robocal reproduce "
                        "NAME` or `robocal demo`.")
    res = _read_json(d / "results.json", "") if has_json else {}
    _RESULT_KEYS.set(_keys_of(res))
    out = _out_path(d, out)
    parts = []
    top = [(_label(k), v, [k]) if k != "seed_paper" else ("paper", _SEEDS.get(str(v), str(v)), None)
           for k, v in res.items() if _scalar(v) and k != "interpretation"]
    if top:
        parts.append("<h2>Summary</h2>" + _kv_table(top))
    if isinstance(res.get("summary"), dict):
        parts.append("<h3>Headline figures</h3>" + _headline_table(res["summary"]))
    elif isinstance(res.get("summary"), list):
        parts.append("<h3>Headline figures</h3>" + _json_html(res["summary"], ["summary"], depth=1))
    interp = res.get("interpretation")
    if isinstance(interp, str):
        parts.append("<h2>Interpretation</h2>" + f"<p>{_val(interp, ['interpretation'], tag='span')}</p>")
    elif isinstance(interp, list):
        parts.append("<h2>Interpretation</h2><ul>" + "".join(f"<li>{_val(x, ['interpretation', i], tag='span')}</li>"
                                                             for i, x in enumerate(interp)) + "</ul>")
    if has_md:
        parts.append("<h2>Tables</h2>" + _note("tables.md, as written by the run.")
                     + markdown_to_html((d / "tables.md").read_text(encoding="utf-8")))
    pngs = sorted(p for p in d.glob("*.png") if written_by_run(d, p.name))
    figs = [(p, _png_bytes(p)) for p in pngs]
    if figs:
        parts.append("<h2>Figures</h2>" + "".join(_figure(b, _label(p.stem), _figure_caption(p.stem)) if b is not None
                                                  else _note(f"{p.name} is not a PNG file; left out.")
                                                  for p, b in figs))
    if isinstance(res.get("paper"), dict) and not has_md:
        parts.append(_optional_section(res, "paper", "The paper's figures"))
    for key, title in (("uncertainty", "Uncertainty"), ("iso9283", "ISO 9283 pose accuracy and repeatability")):
        parts.append(_optional_section(res, key, title))
    parts.append(_optional_section(res, "config", "Configuration"))
    parts.append(_optional_section(res, "numerics", "Numerical kernels (robocal.numerics)"))
    parts.append(_files_section(d))
    title = f"Experiment report: {res.get('experiment') or d.name}"
    subtitle = f"robocal {res.get('robocal_version', '?')}; folder {d}"
    write_text_atomic(out, _page(title, subtitle, "".join(parts), res))
    return out


def _figure_caption(stem: str) -> str:
    """A figure's file stem in words: fig12_errors_per_target -> "Figure 12: errors per target"."""
    m = re.match(r"fig(\d+)(?:_fig(\d+))?_(.*)", stem)
    if m:
        nums = " and ".join(x for x in m.group(1, 2) if x)
        return f"Figure{'s' if m.group(2) else ''} {nums} of the paper: {_label(m.group(3))}."
    text = _label(stem)
    return text[0].upper() + text[1:] + "."


def _material_gain(geo: float, full: float) -> str:
    """The console's rule (``robocal demo``): a learned stage helps when it cuts the RMSE by more than 1 %."""
    return ("yes: a gain of more than 1 %" if full < 0.99 * geo else "no material gain (under 1 %)")


def _headline_table(summary: dict) -> str:
    """The summary entry as labelled rows; "learned stage helps" by the console's 1 % rule, one answer."""
    rows = []
    for k, v in summary.items():
        m = re.fullmatch(r"learned_helps_(\w+)", str(k))
        geo, full = summary.get(f"geometric_{m.group(1)}_rmse_mm") if m else None, \
            summary.get(f"full_{m.group(1)}_rmse_mm") if m else None
        if m and _is_number(geo) and _is_number(full):
            rows.append([f"<th>{_e(_label(k))}</th>", f"<td>{_e(_material_gain(float(geo), float(full)))} "
                         f"({_e(_fmt_num(geo))} → {_e(_fmt_num(full))} mm)</td>"])
        elif _scalar(v) or (isinstance(v, list) and all(_scalar(x) for x in v)):
            rows.append([f"<th>{_e(_label(k))}</th>", _cell(v, ["summary", k])])
        else:
            rows.append([f"<th>{_e(_label(k))}</th>", f"<td>{_e(_fmt_value(v))}</td>"])
    return _table(None, rows)


# ---------------------------------------------------------------------- dispatch
def _fig_cv_histogram(before: np.ndarray, after: np.ndarray) -> bytes:
    """Histogram of the per-point error magnitude without compensation and after the held-out prediction."""
    return _fig_histogram({"without compensation": before, "compensated (held out)": after},
                          "error magnitude per sample: without compensation and compensated by the model of the "
                          "fold that held it out")


def _fig_pred_vs_measured(y: np.ndarray, p: np.ndarray, names: list[str]) -> bytes:
    """Held-out prediction against the measured residual, a panel per target (markers only)."""
    k = y.shape[1]
    fig = _new_figure(3.6 * k + 0.4, 3.6)
    axes = np.atleast_1d(fig.subplots(1, k))
    for j, ax in enumerate(axes):
        ax.plot(y[:, j], p[:, j], ".", ms=4, alpha=0.7, ls="none")
        lo, hi = float(min(y[:, j].min(), p[:, j].min())), float(max(y[:, j].max(), p[:, j].max()))
        ax.plot([lo, hi], [lo, hi], color="0.5", lw=0.8, label="prediction = measurement")
        ax.set_xlabel(f"measured {_label(names[j])} (mm)")
        ax.set_ylabel("held-out prediction (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("held-out (cross-validated) prediction against the measured residual", fontsize=10)
    return _fig_png(fig)


def _compensation_verdict(stats: dict) -> str:
    """One sentence: does the compensator help on samples it did not see (the 1 % rule of the demo)?"""
    (b, _), (a, _) = stats["without compensation"], stats["compensated, held out (cross-validated)"]
    if a < 0.99 * b:
        return f"On samples it did not see the compensator helps: RMSE {_fmt_num(b)} → {_fmt_num(a)} mm."
    if a <= b:
        return f"On samples it did not see the compensator gives no material gain (under 1 %): {_fmt_num(b)} → {_fmt_num(a)} mm."
    return (f"On samples it did not see the compensator makes the error larger ({_fmt_num(b)} → {_fmt_num(a)} mm): "
            "these residuals hold nothing it can learn; do not apply it.")


def _compensator_figures(d: Path, info: dict) -> tuple[str, dict]:
    """Figures and before/after statistics from ``cv_predictions.csv`` (each sample's measured residual and the
    prediction of the fold model that held it out); ("", {}) when the folder has none."""
    path = d / "cv_predictions.csv"
    if not written_by_run(d, "cv_predictions.csv"):
        return "", {}
    header, rows = _read_csv(path)
    targets = [t for t in info.get("targets", []) if t in header and f"{t}_pred" in header]
    if not targets or not rows:
        return "", {}
    y = _floats(rows, [header.index(t) for t in targets], path, header)
    pr = _floats(rows, [header.index(f"{t}_pred") for t in targets], path, header)
    before, after = np.linalg.norm(y, axis=1), np.linalg.norm(y - pr, axis=1)
    rms = lambda v: float(np.sqrt(np.mean(v ** 2)))  # noqa: E731
    stats = {"without compensation": (rms(before), float(before.max())),
             "compensated, held out (cross-validated)": (rms(after), float(after.max()))}
    html_text = ("<h2>Figures</h2><h3>Error per sample, without and with compensation (held out)</h3>"
                 + _figure(_fig_cv_histogram(before, after), "held-out error histogram",
                           f"Error magnitude per sample (mm) of the {len(rows)} samples of the training table: the "
                           "measured residual (without compensation) and what is left after subtracting the "
                           "prediction of the cross-validation model that did not see the sample.")
                 + "<h3>Predicted against measured (held out)</h3>"
                 + _figure(_fig_pred_vs_measured(y, pr, targets), "held-out prediction against measurement",
                           "Each marker a sample: its measured residual and the held-out prediction (mm); on the "
                           "grey line the prediction is exact. A model that learned nothing lies along y = 0."))
    return html_text, stats


def write_compensator_report(model_dir, out=None) -> Path:
    """Write a self-contained HTML report of a ``robocal compensate fit`` output folder (``fit.json``).

    The model, its inputs and outputs, the cross-validated (held-out) figures (the ones to judge it by)
    beside the training RMSE, figures of the held-out errors (``cv_predictions.csv``) and the
    configuration, with the raw values keyed to ``fit.json`` (``data-key``) and the whole file embedded.
    """
    d = Path(model_dir)
    info = _read_json(d / "fit.json", "the compensator's fit.json")
    _RESULT_KEYS.set(_keys_of(info))
    out = _out_path(d, out)
    labels = {"model": "model", "n_samples": "training samples", "cv_rmse": "cross-validated RMSE (mm)",
              "train_rmse": "training (in-sample) RMSE (mm)", "time_s": "fit time (s)", "seed": "random seed",
              "angle_unit_in_file": "joint angle unit in the file"}
    rows = [(lab, info.get(k), [k]) for k, lab in labels.items() if k in info and not (k == "cv_rmse" and info[k] is None)]
    cv = info.get("cv") if isinstance(info.get("cv"), dict) else None
    held = (f"The cross-validated RMSE ({_words(str(cv.get('split', 'k-fold cross-validation')))}) is the figure to "
            "judge the compensator by. " if cv else "No cross-validated figure was computed (--cv-folds 0): judge "
                                                    "the compensator on points it was not fitted on (`robocal "
                                                    "compensate predict`). ")
    figs, stats = _compensator_figures(d, info)
    cv_html = ""
    if cv:
        items = [(LABELS.get(k, _label(k)), cv[k], ["cv", k]) for k in ("rmse", "std", "max", "mean", "n", "n_folds")
                 if k in cv]
        if isinstance(cv.get("per_fold_rmse"), list):
            items.append(("RMSE per fold (mm)", cv["per_fold_rmse"], ["cv", "per_fold_rmse"]))
        cv_html = ("<h2>Cross-validated (held-out) error</h2>" + _kv_table(items)
                   + _note("Mean over folds of each fold's figure, of the 3-D error left after compensation, on "
                           "samples the fold's model was not fitted on."))
        if stats:
            cv_html += ("<h3>Without and with compensation</h3>"
                        + _table(["", "RMSE (mm)", "max (mm)"],
                                 [[f"<th>{_e(k)}</th>", f'<td class="num">{_e(_fmt_num(r))}</td>',
                                   f'<td class="num">{_e(_fmt_num(m))}</td>'] for k, (r, m) in stats.items()])
                        + _note("All samples pooled, from cv_predictions.csv.")
                        + f"<p><strong>{_e(_compensation_verdict(stats))}</strong></p>")
    cfg = info.get("config") if isinstance(info.get("config"), dict) else None
    body = ("<h2>Model</h2>" + _kv_table(rows)
            + _note(held + "The training (in-sample) RMSE is the error on the samples the model was fitted on; a "
                    "model that can interpolate them (a Gaussian process, a large network) drives it to about zero "
                    "even on pure noise.")
            + cv_html + figs
            + "<h2>Inputs and outputs</h2>" + _kv_table([("inputs", ", ".join(map(str, info.get("inputs", []))), None),
                                                         ("targets", ", ".join(map(str, info.get("targets", []))), None)])
            + (_optional_section({"config": cfg}, "config", "Configuration") if cfg else "") + _files_section(d))
    html_text = _page("robocal compensator", f"{_words(str(info.get('model', '?')))} fitted on {info.get('n_samples', '?')} samples "
                      f"({d})", body, info)
    write_text_atomic(out, html_text)
    return out


def report_kind(folder) -> str:
    """``"calibration"`` (``calibration.json`` and ``results.json``), ``"compensator"`` (``fit.json`` of
    ``robocal compensate fit``) or ``"experiment"`` (``tables.md`` or ``results.json``) for a robocal
    output folder.

    Raises
    ------
    DataError
        Not a folder, or neither kind (the message lists what the folder holds).
    """
    d = Path(folder)
    if not d.is_dir():
        raise DataError(f"{str(d)!r} is not a folder; pass the --out folder of `robocal calibrate`, "
                        "`robocal reproduce NAME` or `robocal demo`.")
    if (d / "calibration.json").is_file():
        if not (d / "results.json").is_file():
            raise DataError(f"{d} has calibration.json but no results.json; the report needs both (rerun "
                            "`robocal calibrate` with --out to this folder).")
        return "calibration"
    if (d / "fit.json").is_file() and (d / "compensator.pt").is_file():
        return "compensator"
    if (d / "tables.md").is_file() or (d / "results.json").is_file():
        return "experiment"
    found = sorted(p.name for p in d.iterdir())[:12]
    raise DataError(f"{d} is neither a calibration folder (calibration.json + results.json, from `robocal "
                    "calibrate`) nor an experiment folder (results.json and tables.md, from `robocal reproduce` "
                    f"or `robocal demo`); it holds {found or 'nothing'}. Pass one of those folders.")


def write_report(folder, out=None) -> Path:
    """Write the HTML report of a calibration or experiment folder (:func:`report_kind` decides which).

    Parameters
    ----------
    folder : str or Path
    out : str or Path, optional
        Default ``folder/report.html``.

    Returns
    -------
    Path
    """
    kind = report_kind(folder)
    return {"calibration": write_calibration_report, "compensator": write_compensator_report,
            "experiment": write_experiment_report}[kind](folder, out)
