"""Calibrate a fleet: many robots from one manifest, one task per robot, one summary table.

A plant recalibrates many robots at once. The manifest (CSV or YAML) has one
row per robot: its name, the robot (catalog name or robot file), the data file
and the measurement, and any option of ``robocal calibrate``. Each row runs
:func:`robocal.calibrate.runner.run_calibration` (or, for the Delta,
:func:`robocal.calibrate.run_delta_calibration`), the function behind
``robocal calibrate``, with that command's defaults, into ``OUT/<name>/``, so a
fleet's numbers are those of one ``robocal calibrate`` per robot. Rows run as
tasks of :mod:`robocal.parallel` (serial, a local cluster or an existing Dask
cluster) and resume after an interruption. Each robot's seed is its row's
``seed`` (default 0, as for ``robocal calibrate``).

Manifest columns (``robot`` and ``data`` required; an empty cell keeps the default):

====================  ==================================================================
``name``              folder and row label (default ``robot<row number>``); unique
``robot``             catalog name or robot file (relative paths: the manifest's folder)
``data``              measurement file (CSV/xlsx/parquet; relative to the manifest)
``measurement``       distance (default), position, base_position, pose, markers
``method``            optimizer name (default lm)
``split``             random (default), grouped, none
``seed``              integer (default 0)
``angle_unit``        deg (default) or rad
``bounds``            empty (unbounded LM), ``box``, or ``MM,DEG`` (e.g. ``5,2``)
``columns``           column mapping, e.g. ``q1=J1 q2=J2 L=wire`` (space- or ;-separated)
``session_offsets``, ``cable_gain``, ``unit_check``: true/false;
``run_from`` (e.g. ``q3,q4``), ``pop_size``, ``max_iter``, ``relinearize``, ``register_first``,
``markers``, ``rotation_weight``, ``parameterization``, ``base_link``, ``tip_link``
physics               ``compliance``, ``backlash``, ``thermal``: true/false; ``payload_col``,
                      ``payload_kg``, ``payload_com`` (``X,Y,Z`` mm), ``temperature_col``,
                      ``reference_temperature`` (as ``robocal calibrate --compliance ...``)
====================  ==================================================================

A row that fails with a robocal error (a missing file, wrong columns) is
reported in the summary with its message and the other robots go on.
"""

from __future__ import annotations

import csv
import re
import time
from pathlib import Path
from typing import Any, Callable

from .. import __version__
from ..errors import DataError, RobocalError
from ..report import markdown_table, write_json_atomic, write_text_atomic
from .executor import Executor
from .store import sweep_store
from .sweep import run_tasks
from .tasks import Task

__all__ = ["FLEET_COLUMNS", "read_manifest", "calibration_kwargs", "calibrate_fleet"]

#: manifest column -> (type, default), the defaults of ``robocal calibrate``
FLEET_COLUMNS: dict[str, tuple[type, Any]] = {
    "name": (str, None), "robot": (str, None), "data": (str, None), "measurement": (str, "distance"),
    "method": (str, "lm"), "split": (str, "random"), "seed": (int, 0), "angle_unit": (str, "deg"),
    "bounds": (str, None), "columns": (str, None), "session_offsets": (bool, False), "cable_gain": (bool, False),
    "unit_check": (bool, True), "run_from": (str, None), "pop_size": (int, 50), "max_iter": (int, 50),
    "relinearize": (int, None), "register_first": (int, None), "markers": (int, 3),
    "rotation_weight": (str, "auto"), "parameterization": (str, "auto"), "base_link": (str, None),
    "tip_link": (str, None), "compliance": (bool, False), "payload_col": (str, None), "payload_kg": (float, None),
    "payload_com": (str, None), "backlash": (bool, False), "thermal": (bool, False), "temperature_col": (str, None),
    "reference_temperature": (float, 20.0), "stages": (str, None), "priors": (str, None),
}

_ROBOT_FILE = (".urdf", ".yaml", ".yml", ".csv")


def _value(path, i, col, raw, tp):
    where = f"manifest {path}, row {i + 1}, column {col!r}"
    if raw is None or (isinstance(raw, str) and raw.strip() == "") or (isinstance(raw, float) and raw != raw):
        return FLEET_COLUMNS[col][1]
    try:
        if tp is bool:
            if isinstance(raw, bool):
                return raw
            t = str(raw).strip().lower()
            if t in ("1", "true", "yes", "y"):
                return True
            if t in ("0", "false", "no", "n"):
                return False
            raise ValueError
        if tp is int:
            v = float(raw)
            if v != int(v):
                raise ValueError
            return int(v)
        return tp(raw) if tp is not str else str(raw).strip()
    except (TypeError, ValueError):
        raise DataError(f"{where}: {raw!r} is not a {tp.__name__}"
                        + (" (true or false)" if tp is bool else "") + "; fix the cell or leave it empty for the "
                        f"default ({FLEET_COLUMNS[col][1]!r}).") from None


def read_manifest(path) -> list[dict]:
    """Rows of a fleet manifest (CSV with a header, or a YAML list of mappings), validated and with defaults.

    Relative ``data`` and robot-file paths are resolved against the manifest's folder.

    Raises
    ------
    DataError
        A missing file, an unknown or missing column, a bad value, duplicate names (each message names the
        row and column).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise DataError(f"cannot read the fleet manifest {p}: {e.strerror or e}; check the path.") from None
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        raw = yaml.safe_load(text) or []
        if isinstance(raw, dict) and "robots" in raw:
            raw = raw["robots"]
        if not isinstance(raw, list) or not all(isinstance(r, dict) for r in raw):
            raise DataError(f"fleet manifest {p}: a YAML manifest is a list of rows (mappings of column to value), "
                            "or a mapping with such a list under 'robots'.")
    else:
        raw = list(csv.DictReader(text.splitlines()))
        if raw and None in raw[0]:
            raise DataError(f"fleet manifest {p}: row 1 has more cells than the header has columns.")
    if not raw:
        raise DataError(f"fleet manifest {p} has no rows; write a header (robot,data,...) and one row per robot.")
    rows, names = [], {}
    for i, r in enumerate(raw):
        r = {str(k).strip(): v for k, v in r.items() if k is not None}
        unknown = sorted(set(r) - set(FLEET_COLUMNS))
        if unknown:
            raise DataError(f"fleet manifest {p}: unknown column(s) {unknown}; valid ones are "
                            f"{', '.join(FLEET_COLUMNS)}.")
        row = {c: _value(p, i, c, r.get(c), tp) for c, (tp, _) in FLEET_COLUMNS.items()}
        for c in ("robot", "data"):
            if not row[c]:
                raise DataError(f"fleet manifest {p}, row {i + 1}: column {c!r} is required and empty.")
        if row["name"] is None:
            row["name"] = f"robot{i + 1:03d}"
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", row["name"]):
            raise DataError(f"fleet manifest {p}, row {i + 1}: name {row['name']!r} must be a folder name (letters, "
                            "digits, _ . -).")
        if row["name"] in names:
            raise DataError(f"fleet manifest {p}: rows {names[row['name']] + 1} and {i + 1} share the name "
                            f"{row['name']!r}; every robot needs its own.")
        names[row["name"]] = i
        data = Path(row["data"])
        row["data"] = str(data if data.is_absolute() else (p.parent / data))
        if row["robot"].lower().endswith(_ROBOT_FILE) and not Path(row["robot"]).is_absolute():
            row["robot"] = str(p.parent / row["robot"])
        rows.append(row)
    return rows


def calibration_kwargs(row: dict) -> dict:
    """Keyword arguments of :func:`robocal.calibrate.runner.run_calibration` for a manifest row: the row's options
    through :func:`robocal.calibrate.runner.calibration_options`, as ``robocal calibrate`` passes them (without
    ``data`` and ``out``)."""
    from ..calibrate.runner import calibration_options

    return calibration_options(**{k: row[k] for k in FLEET_COLUMNS if k not in ("name", "data")})


def _calibrate_row(row: dict, out_dir: str) -> dict:
    """One robot of the fleet (a task): its calibration folder and its summary record."""
    from ..robots import is_delta

    t0 = time.perf_counter()
    rec = {"name": row["name"], "robot": row["robot"], "measurement": row["measurement"], "method": row["method"],
           "seed": row["seed"], "data": row["data"], "out": out_dir}
    try:
        if is_delta(row["robot"]):
            from ..calibrate.delta_runner import run_delta_calibration

            if row["split"] == "grouped":
                raise DataError("split 'grouped' is not available for the Delta robot yet; use random or none.")
            from ..calibrate.runner import parse_columns

            res = run_delta_calibration(row["data"], out=out_dir, columns=parse_columns(row["columns"]),
                                        angle_unit=row["angle_unit"], split=row["split"], seed=row["seed"])
        else:
            from ..calibrate.runner import run_calibration

            res = run_calibration(row["data"], out=out_dir, progress=False, **calibration_kwargs(row))
    except RobocalError as e:
        return {**rec, "status": "failed", "error": f"{type(e).__name__}: {e}", "time_s": time.perf_counter() - t0}
    table = res["table"]
    b, a = table[0], table[-1]
    return {**rec, "status": "ok", "split": res.get("split"), "n_samples": res.get("n_samples"),
            "nominal_rmse": b["rmse"], "calibrated_rmse": a["rmse"], "calibrated_std": a["std"],
            "calibrated_max": a["max"], "calibrated_mean": a["mean"],
            "improvement_pct": 100.0 * (1.0 - a["rmse"] / b["rmse"]) if b["rmse"] else None,
            "held_out": res.get("held_out"), "table": table, "time_s": time.perf_counter() - t0}


#: columns of summary.csv and of the printed table
SUMMARY_COLUMNS = ("name", "robot", "measurement", "method", "seed", "n_samples", "status", "nominal_rmse",
                   "calibrated_rmse", "calibrated_std", "calibrated_max", "improvement_pct", "time_s")


def calibrate_fleet(manifest, out, *, executor: Executor | None = None, resume: bool = True,
                    on_result: Callable[[dict], None] | None = None) -> dict:
    """Calibrate every robot of a manifest (see the module docstring) into ``out/<name>/``.

    Parameters
    ----------
    manifest : str or Path
        The fleet manifest (CSV or YAML).
    out : str or Path
        Output folder: one calibration folder per robot, ``summary.csv``, ``tables.md`` and ``results.json``.
    executor : robocal.parallel.Executor, optional
        Runs the robots (one task each); default serial. Same numbers whatever runs them. Workers write the
        robots' folders: on a cluster of several machines put ``out`` on a filesystem they share.
    resume : bool
        Skip the robots a previous (interrupted) run of the same manifest finished (``out/tasks``).
    on_result : callable, optional
        Called with each robot's summary record as it finishes.

    Returns
    -------
    dict
        The content of ``results.json``: ``robots`` (one record per row, manifest order: status, held-out
        nominal and calibrated RMSE / std / max / mean in mm, the full before/after table), ``n_ok``,
        ``n_failed``, ``summary`` (fleet-wide figures), ``time_s``.
    """
    rows = read_manifest(manifest)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tasks = [Task(f"robot={r['name']}", _calibrate_row, (r, str(out / r["name"]))) for r in rows]
    store = sweep_store(out, "fleet", rows) if resume else None
    done = run_tasks(tasks, executor=executor, store=store,
                     on_result=None if on_result is None else (lambda t, rec: on_result(rec)))
    ok = [d for d in done if d["status"] == "ok"]
    summary_rows = [{c: d.get(c) for c in SUMMARY_COLUMNS} for d in done]
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SUMMARY_COLUMNS) + ["error"], lineterminator="\n")
    w.writeheader()
    for d, r in zip(done, summary_rows):
        w.writerow({**{k: ("" if v is None else v) for k, v in r.items()}, "error": d.get("error", "")})
    write_text_atomic(out / "summary.csv", buf.getvalue())
    import numpy as np

    fleet = {"n_robots": len(done), "n_ok": len(ok), "n_failed": len(done) - len(ok)}
    if ok:
        cal = np.array([d["calibrated_rmse"] for d in ok])
        nom = np.array([d["nominal_rmse"] for d in ok])
        fleet.update(calibrated_rmse_median_mm=float(np.median(cal)), calibrated_rmse_max_mm=float(cal.max()),
                     nominal_rmse_median_mm=float(np.median(nom)),
                     worst_robot=ok[int(np.argmax(cal))]["name"])
    write_text_atomic(out / "tables.md", "\n".join([
        f"# Fleet calibration: {len(done)} robots from {Path(manifest).name}", "",
        "Held-out errors (mm) of each robot's calibration, as `robocal calibrate` reports them (nominal = the "
        "nominal geometry with only the measurement setup fitted). Each robot's folder holds its full results.",
        "", markdown_table(summary_rows, floatfmt=".4f"), ""]))
    results = {"fleet": str(manifest), "robocal_version": __version__, "n_robots": len(done), "n_ok": len(ok),
               "n_failed": len(done) - len(ok), "summary": fleet, "robots": done,
               "time_s": time.perf_counter() - t0}
    write_json_atomic(out / "results.json", results)
    return results
