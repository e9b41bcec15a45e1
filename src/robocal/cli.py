"""robocal command-line interface (typer): thin; parses, calls the API, prints with rich.

Degrees live only here and in the readers: joint angles in user files are
declared with ``--angle-unit`` and converted once; values impossible in the
declared unit stop the command (``--no-unit-check`` overrides).

One error path: every command runs inside :func:`_guard`, so a
:class:`~robocal.errors.RobocalError`, a predictable OS error (a missing,
unreadable or unwritable path, a full disk) or a ``MemoryError`` ends as one
red line that says what to do, exit code 2, no traceback (``--debug`` or
``ROBOCAL_DEBUG=1`` shows it); Ctrl-C ends with exit code 130 and removes the
output folders the command created while they are still empty. Warnings print
once each, as one line; repeats (one per fold, say) are counted instead.
Output folders are checked for writability before any work starts, and hold one run each: a folder with
another run's files is refused (``--overwrite`` removes them first; files robocal did not write stay), and
the files a run wrote are listed in the folder's ``.robocal-run.json`` (:mod:`robocal.report.outdir`), the
only files its report reads.

``ROBOCAL_QUICK=1`` runs every ``reproduce`` at its reduced (``--quick``) size
and caps ``compensate fit`` epochs: the README tour runs that way in the tests.
"""

from __future__ import annotations

import functools
import os
import re
import sys
import warnings
from enum import Enum
from pathlib import Path
from typing import Callable, List, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .errors import RobocalError

console = Console()
err_console = Console(stderr=True)

#: state of the running command: --debug, folders created by output checks, warnings seen
_STATE: dict = {"debug": False, "created": [], "warnings": {}, "runs": []}


def _env_flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def _quick_env() -> bool:
    return _env_flag("ROBOCAL_QUICK")


# ------------------------------------------------------------------ warnings: once each, one line
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", re.IGNORECASE)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    text = " ".join(str(message).split())
    # one kind of warning per key: its text up to the first detail list, numbers ignored, so the
    # per-fold variants of one warning (other numbers, other parameter names) count as repeats
    head = re.split(r"[:(]", _NUMBER.sub("#", text), maxsplit=1)[0]
    key = (category.__name__, head if len(head) >= 30 else _NUMBER.sub("#", text))
    seen = _STATE["warnings"]
    if key in seen:
        seen[key][0] += 1
        return
    seen[key] = [1, text]
    err_console.print(f"[yellow]warning ({category.__name__}):[/] {escape(text)}", soft_wrap=True, highlight=False)


def _warning_summary() -> None:
    for (cat, _), (n, text) in _STATE["warnings"].items():
        if n > 1:
            short = text if len(text) <= 60 else text[:57] + "..."
            err_console.print(f"[yellow]warning ({cat}):[/] {escape(repr(short))} came {n} times in all (once per fit: "
                              "folds, cases or restarts); shown once, with the first fit's details.",
                              highlight=False, soft_wrap=True)


# ------------------------------------------------------------------ one error path
def _os_message(exc: OSError) -> str:
    path = exc.filename or ""
    what = exc.strerror or str(exc)
    fixes = {
        FileNotFoundError: "check the path",
        PermissionError: "fix its permissions or choose another path",
        NotADirectoryError: "a file is in the way of a folder: choose another path",
        IsADirectoryError: "a folder is in the way of a file: pass a file path",
    }
    fix = next((v for k, v in fixes.items() if isinstance(exc, k)), "check the path and the disk (space, permissions)")
    return f"{what}{f': {path!r}' if path else ''}; {fix}."


#: library keywords a message may name -> the flag of the CLI (the library keeps its Python names; the CLI translates)
_KW_FLAGS = {"base_link": "--base-link", "tip_link": "--tip-link", "bounds": "--bounds", "angle_unit": "--angle-unit",
             "length_unit": "--length-unit", "orientation": "--orientation", "orientation_unit": "--orientation-unit",
             "split": "--split", "parameterization": "--parameterization", "stages": "--stages", "priors": "--priors",
             "rotation_weight": "--rotation-weight", "register_first": "--register-first", "run_from": "--run-from",
             "payload_col": "--payload-col", "payload_kg": "--payload-kg", "payload_com": "--payload-com",
             "temperature_col": "--temperature-col", "session_offsets": "--session-offsets", "n_markers": "--markers",
             "position_only": "--position-only", "compliance": "--compliance", "thermal": "--thermal",
             "backlash": "--backlash", "cable_gain": "--cable-gain", "unit_check": "--unit-check"}
_KW_VALUE = re.compile(r"\b(" + "|".join(sorted(_KW_FLAGS, key=len, reverse=True)) + r")=(?:'([^']*)'|\"([^\"]*)\"|([\w.:+-]*))")


def cli_message(message: str) -> str:
    """A library error message as the command line says it: Python keywords (``tip_link=``, ``bounds='box'``,
    ``position_only=True``, ``unit_check=False``) become the flags (``--tip-link``, ``--bounds box``,
    ``--position-only``, ``--no-unit-check``); Python-only hints ("... in Python") are dropped."""
    msg = re.sub(r"\s*\([^()]*\bin Python\)", "", message)
    msg = re.sub(r"\(export_urdf\)", "(--format urdf)", msg)

    def flag(m: re.Match) -> str:
        name, value = m.group(1), next((g for g in m.groups()[1:] if g is not None), "")
        f = _KW_FLAGS[name]
        if value == "True":
            return f
        if value == "False":
            return "--no-" + f[2:]
        return f if value in ("", "None") else f"{f} {value}"

    msg = _KW_VALUE.sub(flag, msg)
    msg = re.sub(r"(--[\w-]+(?: [\w.:,+-]+)?)((?:;| /)? ?)\((?:[^()]*?; )?\1\)", r"\1", msg)  # "--x v (--x v)"
    msg = re.sub(r"(--[\w-]+(?: [\w.:,+-]+)?) \(\1(?:; ([^()]*))?\)", lambda m: m.group(1) + (f" ({m.group(2)})" if m.group(2) else ""), msg)
    msg = re.sub(r"\((--[\w-]+(?: [\w.:,+-]+)?); \1\)", r"(\1)", msg)
    return msg


def _fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=code)


def _cleanup_created() -> None:
    from .report import remove_empty_dirs

    remove_empty_dirs(_STATE["created"])
    _STATE["created"] = []


def _close_runs(ok: bool) -> None:
    """Close the output folders' runs (robocal.report.outdir): manifest ``complete``, or ``incomplete`` (removed
    when the run wrote nothing, so that a failed start leaves no folder behind)."""
    runs, _STATE["runs"] = _STATE["runs"], []
    for run in runs:
        if not run.closed:
            run.finish() if ok else run.abort()


def _guard(fn: Callable, command: str | None = None) -> Callable:
    """Run a command with robocal's one error path and one-line, deduplicated warnings; ``command`` (its name,
    e.g. ``"compensate fit"``) and its options are what an output folder's manifest records."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        debug = _STATE["debug"] or _env_flag("ROBOCAL_DEBUG")
        _STATE["warnings"] = {}
        _STATE["created"] = []
        _STATE["runs"] = []
        _STATE["command"], _STATE["params"] = command or fn.__name__, dict(kwargs)
        old_show = warnings.showwarning
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("always")
                warnings.filterwarnings("ignore", category=DeprecationWarning)
                warnings.filterwarnings("ignore", category=FutureWarning)
                warnings.showwarning = _show_warning
                try:
                    out = fn(*args, **kwargs)
                finally:
                    warnings.showwarning = old_show
                    _warning_summary()
            _close_runs(True)
            return out
        except typer.Exit as exc:
            _close_runs(not exc.exit_code)
            if exc.exit_code:
                _cleanup_created()
            raise
        except KeyboardInterrupt:
            _close_runs(False)
            _cleanup_created()
            err_console.print("[bold red]interrupted[/] (Ctrl-C): nothing more was written; files written before "
                              "the interruption are complete (every file is written atomically).")
            raise typer.Exit(code=130) from None
        except (RobocalError, OSError, MemoryError) as exc:
            _close_runs(False)
            _cleanup_created()
            if debug:
                raise
            if isinstance(exc, RobocalError):
                msg = cli_message(str(exc))
            elif isinstance(exc, MemoryError):
                msg = "out of memory; reduce the problem size (fewer samples, --n, a smaller population) and retry."
            else:
                msg = _os_message(exc)
            _fail(msg + ("" if debug else "  (--debug shows the traceback)"))

    return wrapper


class _App(typer.Typer):
    """A typer app whose every command runs inside :func:`_guard`; ``prefix`` names its group
    (``"compensate"``) in the command recorded with an output folder's run."""

    prefix = ""

    def command(self, *args, **kwargs):
        register = super().command(*args, **kwargs)
        given = args[0] if args and isinstance(args[0], str) else kwargs.get("name")
        return lambda fn: register(_guard(fn, f"{self.prefix} {given or fn.__name__.replace('_', '-')}".strip()))


_OVERWRITE_HELP = ("Remove the files of an earlier run from the output folder first (only the files robocal wrote; "
                   "others stay). Without it a folder holding another run's files is refused: a folder holds one run.")


def _out_dir(path: Path, name: str = "--out", *, overwrite: bool = False, resume_keep=None, resume_match=()) -> Path:
    """Check an output folder before any work starts (created if missing; removed again on failure while empty)
    and make it the folder of this one run (robocal.report.prepare_output_dir: an earlier run's files refused,
    or removed with --overwrite; the files this run writes are recorded in its manifest)."""
    from .report import check_writable_dir, prepare_output_dir

    _STATE["created"].extend(check_writable_dir(path, name))
    params = _STATE.get("params") or {}
    inputs = [v for v in params.values() if isinstance(v, Path)]  # a data file inside the folder stays
    run = prepare_output_dir(path, _STATE.get("command") or "robocal", overwrite, options=params, keep=inputs,
                             resume_keep=resume_keep, resume_match=resume_match, name=name)
    _STATE["runs"].append(run)
    if run.removed:
        what = "continuing the earlier run; removed its" if run.resumed else "--overwrite: removed the earlier run's"
        err_console.print(f"[dim]{escape(str(path))}: {what} {len(run.removed)} file(s) "
                          f"({escape(', '.join(run.removed[:6]))}{', ...' if len(run.removed) > 6 else ''})[/]",
                          soft_wrap=True, highlight=False)
    return path


def _out_file(path: Path, name: str = "--out") -> Path:
    from .report import check_writable_file

    _STATE["created"].extend(check_writable_file(path, name))
    return path


app = _App(add_completion=False, no_args_is_help=True, help="robocal: calibrate robots and compensate their errors.")
reproduce_app = _App(no_args_is_help=True, help="Reproduce a seed paper's experiment end to end.")
compensate_app = _App(no_args_is_help=True, help="Learned residual compensation: fit, predict, correct.")
ik_app = _App(no_args_is_help=True, help="Learned inverse kinematics: measured positions (or poses) -> joint commands.")
reproduce_app.prefix, compensate_app.prefix, ik_app.prefix = "reproduce", "compensate", "ik"
app.add_typer(reproduce_app, name="reproduce")
app.add_typer(compensate_app, name="compensate")
app.add_typer(ik_app, name="ik")


def main() -> None:
    """Console entry point (``robocal``)."""
    app()


def _table(title: str, rows: list[dict], columns: list[str] | None = None, floatfmt: str = ".3f") -> Table:
    columns = columns or (list(rows[0].keys()) if rows else [])
    t = Table(title=title)
    for c in columns:
        t.add_column(str(c))
    for r in rows:
        t.add_row(*[format(v, floatfmt) if isinstance(v, float) else ("–" if v is None else str(v)) for v in (r.get(c) for c in columns)])
    return t


def _parse_cols(cols: list[str] | None) -> dict[str, str]:
    out = {}
    for c in cols or []:
        if "=" not in c:
            raise typer.BadParameter(f"--col expects CANONICAL=FILE_COLUMN (e.g. q1=J1), got {c!r}")
        k, v = c.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _report(folder: Path, skip: bool = False) -> dict:
    """Write ``folder/report.html`` (:func:`_write_report`); {"report": path}, or {} when skipped."""
    if skip:
        return {}
    for run in _STATE["runs"]:  # the report reads only the files the manifest lists: record them first
        if Path(run.folder).resolve() == Path(folder).resolve():
            run.record()
    return {"report": _write_report(folder)}


def _write_report(folder: Path, out: Path | None = None) -> Path:
    """robocal.report.write_report; for a calibration folder with the per-sample nominal reference and tool
    points its figures need, computed from the saved model here (robocal.report evaluates no calibrator)."""
    from .report import report_kind, write_calibration_report, write_report

    if report_kind(folder) == "calibration":
        from .calibrate.report_inputs import calibration_report_inputs

        return write_calibration_report(folder, out, **calibration_report_inputs(folder))
    return write_report(folder, out)


def _files_line(files: dict) -> str:
    return "wrote " + ", ".join(str(v) for v in files.values())


_COL_HELP = "Column mapping CANONICAL=FILE_COLUMN, repeatable (e.g. --col q1=J1 --col L=wire)."
_UNIT_HELP = "Unit of revolute joint columns in the file: deg or rad."
_NO_UNIT_CHECK_HELP = "Accept joint values that look impossible in --angle-unit (only if you know they are right)."


class AngleUnit(str, Enum):
    deg = "deg"
    rad = "rad"


class LengthUnit(str, Enum):
    mm = "mm"
    m = "m"


_ORIENTATION_HELP = ("pose only: the file's orientation format: rpy (rx, ry, rz; R = Rz Ry Rx), quaternion (qw, qx, qy, "
                     "qz), rotvec (rx, ry, rz: axis * angle) or euler:SEQ (a1, a2, a3; scipy sequence, upper case "
                     "intrinsic e.g. euler:XYZ, lower case extrinsic e.g. euler:zyx); angles in --orientation-unit.")
_ORIENTATION_UNIT_HELP = "pose only: unit of the orientation angles, deg or rad (default: --angle-unit)."
_LENGTH_UNIT_HELP = "Unit of the measured positions and distances in the file: mm or m (converted to mm on reading)."


_QUIET_HELP = ("No progress bars (they are drawn only on a terminal anyway, never in a pipe, a log or on CI "
               "with CI=true).")


def _quiet(quiet: bool) -> None:
    """``--quiet`` of a command: no progress bars (robocal.report.progress) for the rest of this command."""
    if quiet:
        from .report.progress import set_quiet

        set_quiet(True)


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error."),
          quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP)) -> None:
    """robocal: calibrate robots and compensate their errors."""
    from .report.progress import set_quiet, use_console

    _STATE["debug"] = debug
    import os

    cols = os.environ.get("COLUMNS", "")
    for c in (console, err_console):  # the width of this command's terminal, not the one at import
        c.width = int(cols) if cols.isdigit() else None
    set_quiet(quiet)  # every command starts here: automatic bars unless --quiet (before or after the command name)
    use_console(err_console)  # bars and warnings share one console: warnings print above the bars


@app.command()
def version() -> None:
    """Print the installed robocal version."""
    from . import __version__

    typer.echo(__version__)


@app.command()
def robots() -> None:
    """List the robot catalog."""
    from . import robots as catalog

    rows = catalog.describe()
    console.print(_table("robot catalog (lengths mm)", rows, ["name", "kind", "joints", "convention", "reach_mm", "description"], ".0f"))
    console.print("sources: " + "; ".join(f"{r['name']}: {r['source']}" for r in rows))


@app.command()
def optimizers() -> None:
    """List the optimizer registry with each method's parameters and defaults."""
    from . import optim

    rows = [{"name": name, "parameters": ", ".join(f"{k}={v}" for k, v in d.items())} for name, d in optim.describe()]
    console.print(_table("optimizer registry", rows))


class Measurement(str, Enum):
    distance = "distance"
    position = "position"
    base_position = "base_position"
    pose = "pose"
    markers = "markers"
    plane = "plane"


class Parameterization(str, Enum):
    auto = "auto"
    dh = "dh"
    chain = "chain"


_ROBOT_HELP = "Catalog robot name (see `robocal robots`) or a robot file: URDF, DH/MDH table (YAML/CSV), transform sequence."
_MEAS_HELP = ("distance (draw wire: column L), position (tracker: x, y, z), base_position (x, y, z in the base frame), "
              "pose (6-DoF probe: x, y, z and rx, ry, rz in --angle-unit), markers (x1, y1, z1, ..., per marker; "
              "see --markers), plane (touch probe on unknown planes: the plane label per row, see --plane-col).")


class SplitKind(str, Enum):
    none = "none"
    random = "random"
    grouped = "grouped"


@app.command()
def calibrate(
    data: Path = typer.Argument(..., help="CSV/xlsx/parquet of joint values and measurements."),
    robot: str = typer.Option("abb_irb120", help=_ROBOT_HELP),
    measurement: Measurement = typer.Option(Measurement.distance, help=_MEAS_HELP),
    markers: int = typer.Option(3, min=1, help="markers only: number of markers on the tool (columns x1..zN)."),
    plane_col: Optional[str] = typer.Option(None, help="plane only: column with the plane label of each contact (default 'plane'); an optional 'contact' column gives the probe's signed stand-off, mm (default 0)."),
    rotation_weight: str = typer.Option("auto", help="pose only: mm per rad of orientation residual, or auto (default: chosen from the data, w = sigma_pos / sigma_rot of a first fit's residuals, refitted; printed and in results.json)."),
    parameterization: Parameterization = typer.Option(Parameterization.auto, help="dh (DH parameters), chain (six errors per joint frame, continuous at parallel axes) or auto (dh for DH robots with position/distance data)."),
    base_link: Optional[str] = typer.Option(None, help="URDF only: first link of the chain (default: the root)."),
    tip_link: Optional[str] = typer.Option(None, help="URDF only: last link of the chain (default: the single leaf)."),
    method: str = typer.Option("lm", help="Optimizer name (see `robocal optimizers`)."),
    out: Path = typer.Option(Path("results/calibrate"), help="Output folder."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP + " Canonical names q1..qn, L, x, y, z, run."),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    orientation: str = typer.Option("rpy", help=_ORIENTATION_HELP),
    orientation_unit: Optional[AngleUnit] = typer.Option(None, help=_ORIENTATION_UNIT_HELP),
    length_unit: LengthUnit = typer.Option(LengthUnit.mm, help=_LENGTH_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    split: SplitKind = typer.Option(SplitKind.random, help="Held-out evaluation: random 80/20, grouped 5-fold by run, or none."),
    session_offsets: bool = typer.Option(False, help="Identify one cable-length offset per run (distance only; needs runs)."),
    run_from: Optional[str] = typer.Option(None, help="Comma-separated joint columns whose consecutive equal values define runs (e.g. q3,q4,q5,q6), when the file has no 'run' column."),
    bounds: Optional[str] = typer.Option(None, help="Search box around nominal: 'box' (the default box), 'MM,DEG' DH half-widths (e.g. 5,2), or omit for unbounded LM."),
    pop_size: int = typer.Option(50, min=1, help="Population size (population methods)."),
    max_iter: int = typer.Option(50, min=1, help="Iteration budget (population methods)."),
    relinearize: Optional[int] = typer.Option(None, min=0, help="lm only: rounds of re-testing identifiability at the estimate and freeing parameters that became identifiable (default: 3 with priors; without priors 0 for DH, 2 for the chain)."),
    cable_gain: bool = typer.Option(False, "--cable-gain", help="distance only: also identify the draw-wire sensor's relative gain error (L = (1 + g) |p - Pd| + offset)."),
    register_first: Optional[int] = typer.Option(None, min=1, help="with --split grouped: re-register each held-out run from its first K samples (its cable offset or instrument frame) and score only the rest (the 'new session' protocol)."),
    seed: int = typer.Option(0, min=0, help="Random seed."),
    no_report: bool = typer.Option(False, "--no-report", help="Do not write report.html (the self-contained HTML report)."),
    compliance: bool = typer.Option(False, "--compliance", help="Also identify joint compliances under gravity and payload (link masses from the robot file; payload from --payload-col or --payload-kg)."),
    payload_col: Optional[str] = typer.Option(None, help="Column with the payload mass of each sample, kg (with --compliance)."),
    payload_kg: Optional[float] = typer.Option(None, min=0.0, help="Fixed payload, kg (with --compliance; used where no --payload-col is given)."),
    payload_com: Optional[str] = typer.Option(None, help="Payload centre of mass in the tool frame, 'X,Y,Z' mm (default the tool point)."),
    thermal: bool = typer.Option(False, "--thermal", help="Also identify the arm's linear expansion coefficient (ppm/K) from --temperature-col."),
    temperature_col: Optional[str] = typer.Option(None, help="Column with the temperature of each sample (with --thermal)."),
    reference_temperature: float = typer.Option(20.0, help="Temperature at which the identified geometry holds (with --thermal)."),
    backlash: bool = typer.Option(False, "--backlash", help="With --compliance: also identify each joint's backlash (it settles to the side its gravity torque pushes)."),
    stages: Optional[str] = typer.Option(None, help="Force the stages instead of choosing them by cross-validation: comma-separated from geometric, compliance, thermal, residual (joint-frame GP), compensator (GP), e.g. geometric,compliance. Default: chosen from the data (lm without physics options)."),
    priors: Optional[str] = typer.Option(None, help="Priors on the geometry about nominal: tolerance (1 mm, 0.25 deg), weak (10 mm, 2.5 deg), very-weak, none (plain least squares) or a scale of weak. Default: chosen by cross-validation (weak with physics options or another method)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP),
) -> None:
    """Identify a robot's geometry from measurements; print a before/after table and write results.

    By default (LM, no physics options) the stages are chosen by cross-validation on the samples (grouped by
    run where there is a run column): the geometry's prior width, then joint compliance and thermal growth,
    then a learned GP stage, keeping the simplest candidate within one standard error of the best. The table
    is printed and written to results.json; the folder holds the chosen calibration (load it with
    robocal.calibrate.load_calibration(FOLDER)). --stages forces a stack.

    For the Delta robot (--robot delta) the file holds a1, a2, a3 (actuation angles) and x, y, z.
    Otherwise it writes calibration.json, dh_calibrated.csv (DH models only, not the general chain that URDF
    robots and pose or marker data use), parameters.csv, residuals.csv (input of `robocal compensate fit`),
    held_out.csv (each fold's test points and residuals; not with --split none), point_errors.png,
    results.json and report.html to --out. The folder holds this one run: one holding another run's files
    is refused unless --overwrite.
    """
    from .calibrate.runner import calibration_options, run_calibration
    from .robots import is_delta as catalog_is_delta

    _quiet(quiet)
    columns = _parse_cols(col)
    kw = None if catalog_is_delta(robot) else calibration_options(
        robot=robot, measurement=measurement.value, method=method, columns=columns, angle_unit=angle_unit.value,
        split=split.value, session_offsets=session_offsets, run_from=run_from, seed=seed, bounds=bounds,
        pop_size=pop_size, max_iter=max_iter, relinearize=relinearize, unit_check=not no_unit_check,
        base_link=base_link, tip_link=tip_link, markers=markers, rotation_weight=rotation_weight,
        parameterization=parameterization.value, register_first=register_first, cable_gain=cable_gain,
        compliance=compliance, payload_col=payload_col, payload_kg=payload_kg, payload_com=payload_com,
        backlash=backlash, thermal=thermal, temperature_col=temperature_col,
        reference_temperature=reference_temperature, stages=stages, priors=priors, orientation=orientation,
        orientation_unit=None if orientation_unit is None else orientation_unit.value, length_unit=length_unit.value,
        plane_col=plane_col)
    _out_dir(out, overwrite=overwrite)
    if kw is None:
        from .calibrate.delta_runner import run_delta_calibration

        if split == SplitKind.grouped:
            _fail("--split grouped is not available for the Delta robot yet; use --split random or none.")
        res = run_delta_calibration(data, out=out, columns=columns, angle_unit=angle_unit.value, split=split.value,
                                    seed=seed)
        console.print(_table(f"delta calibration, platform positions ({res['split']})", res["table"]))
        console.print(_files_line({**res["files"], **_report(out, no_report)}), soft_wrap=True)
        return
    res = run_calibration(data, out=out, progress=True, **kw)
    sel = res.get("selection")
    if sel:
        console.print(_table(f"stages chosen by cross-validation ({sel['split']} on the samples; kept: the simplest "
                             "within one standard error of the best)", [
            {"step": r.get("step", ""), "candidate": r["candidate"],
             "CV RMSE (mm)": r["cv_rmse_mm"] if r["applicable"] else None,
             "std error (mm)": r["cv_se_mm"] if r["applicable"] else None,
             "kept": "yes" if r.get("kept") else ("" if r["applicable"] else "n/a: " + r.get("reason", ""))}
            for r in sel["table"]], floatfmt=".4f"))
    pose = measurement == Measurement.pose
    labels = {"stage": "stage", "rmse": "RMSE (mm)", "std": "std (mm)", "max": "max (mm)", "mean": "mean (mm)"}
    console.print(_table(f"{Path(robot).name if robot.endswith(('.urdf', '.yaml', '.yml', '.csv')) else robot} calibration, "
                         f"{measurement.value}, {method}, {res['config']['parameterization']} ({res['split']})"
                         + (": position error (mm)" if pose else ""),
                         [{labels[k]: v for k, v in row.items() if k in labels} for row in res["table"]]))
    console.print("nominal = nominal geometry with only the measurement setup fitted on the training samples")
    if pose and res.get("rotation_weight"):
        rw = res["rotation_weight"]
        console.print(f"rotation weight: {rw['mm_per_rad']:.4g} mm/rad ({rw['chosen']})", soft_wrap=True)
    if pose:
        ho = res["held_out"]
        console.print(_table("orientation error (deg): angle of the residual rotation R_measured R_predicted^T; per "
                             "axis: RMSE of its rotation vector", [
                                 {"stage": row["stage"], "RMSE (deg)": ho[k]["orientation_deg"]["rmse"],
                                  "max (deg)": ho[k]["orientation_deg"]["max"],
                                  **{f"{ax} RMSE (deg)": ho[k]["orientation_deg"]["per_axis"][ax] for ax in ("rx", "ry", "rz")}}
                                 for k, row in zip(("nominal", "calibrated"), res["table"])], floatfmt=".4f"))
    if "iso9283" in res:
        iso = res["iso9283"]
        ori = bool(iso["after"].get("orientation"))
        console.print(_table("ISO 9283 (in-sample; commanded = each model's position" + (" and orientation" if ori else "")
                             + " of the pose)", [
            {"model": k, "AP_p max (mm)": iso[k]["overall"]["AP_p_max_mm"], "AP_p mean (mm)": iso[k]["overall"]["AP_p_mean_mm"],
             "RP_l max (mm)": iso[k]["overall"]["RP_l_max_mm"],
             **({f"AP_{a} max abs (deg)": iso[k]["overall"][f"AP_{a}_max_abs_deg"] for a in "abc"} if ori else {})}
            for k in ("before", "after")], floatfmt=".4f"))
    if res.get("physics"):
        console.print(_table("physical parameters (identified with the geometry)",
                             [{"parameter": k, "value": v, "fixed": k in res["physics"]["fixed"]}
                              for k, v in res["physics"]["parameters"].items()], floatfmt=".4g"))
        console.print(res["physics"]["units"])
    console.print(_files_line({**res["files"], **_report(out, no_report)}), soft_wrap=True)


@app.command()
def register(
    cal_dir: Path = typer.Argument(..., help="Folder written by `robocal calibrate` (or its calibration.json)."),
    data: Path = typer.Argument(..., help="The new session's points: joint values and measurements, as for calibrate."),
    out: Path = typer.Option(..., "--out", help="New calibration folder (the original is kept)."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    params: str = typer.Option("auto", help="Session parameters to re-identify, comma-separated: auto, base (instrument frame), offset, fixed_point (draw wire), markers."),
    session: str = typer.Option("registered", help="Label of the new session."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP),
) -> None:
    """Re-register a calibration (a serial robot or the Delta) to a new session from a few points: moved tracker, re-zeroed cable, relocated robot.

    The identified geometry stays; only the session's parameters are re-identified. The new folder
    works with `compensate correct --calibration` and `export` like any calibration.
    """
    from .calibrate.paths import registration_paths
    from .calibrate.runner import register_calibration

    _quiet(quiet)
    src = cal_dir / "calibration.json" if cal_dir.is_dir() else cal_dir
    if out.resolve() == src.parent.resolve():  # never the original's folder, --overwrite or not: refused here
        registration_paths(src, out)
    _out_dir(out, overwrite=overwrite)
    res = register_calibration(cal_dir, data, out=out, columns=_parse_cols(col), angle_unit=angle_unit.value,
                               params=params if params == "auto" else [p.strip() for p in params.split(",")],
                               session=session, unit_check=not no_unit_check, progress=True)
    reg = res["registration"]
    console.print(_table(f"re-registered {', '.join(reg['params'])} from {reg['n_points']} points "
                         f"(RMSE on them {reg['rmse_mm']:.4f} mm, condition {reg['condition_number']:.3g})",
                         res["parameters"], floatfmt=".6g"))
    console.print(_files_line(res["files"]), soft_wrap=True)


@app.command()
def simulate(
    robot: str = typer.Option("abb_irb120", help=_ROBOT_HELP),
    n: int = typer.Option(300, help="Number of poses (1 to 1,000,000)."),
    measurement: Measurement = typer.Option(Measurement.position),
    out: Path = typer.Option(Path("results/simulate"), help="Output folder (writes data.csv and data_truth.json)."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    dh_error_mm: float = typer.Option(0.5), dh_error_deg: float = typer.Option(0.2),
    noise_mm: float = typer.Option(0.02), payload_kg: float = typer.Option(0.0),
    seed: int = typer.Option(0, min=0),
    base_link: Optional[str] = typer.Option(None, help="URDF only: first link of the chain (default: the root)."),
    tip_link: Optional[str] = typer.Option(None, help="URDF only: last link of the chain (default: the single leaf)."),
    orientation: str = typer.Option("rpy", help="pose only: the orientation format written (degrees): rpy (rx, ry, "
                                     "rz), quaternion (qw, qx, qy, qz), rotvec or euler:SEQ (a1, a2, a3)."),
) -> None:
    """Write a digital-twin dataset: data.csv (joint values in degrees, measurements) and data_truth.json."""
    from .simulate import simulate_dataset
    from .data.orientation import parse_orientation
    from .simulate.dataset import MAX_POSES
    from .robots import is_delta as catalog_is_delta

    if not 1 <= n <= MAX_POSES:
        _fail(f"--n must lie in 1..{MAX_POSES:,} (number of poses), got {n}; pass e.g. --n 300.")
    _out_dir(out, overwrite=overwrite)
    if catalog_is_delta(robot):
        from .calibrate.delta_runner import simulate_delta_dataset

        if measurement != Measurement.position:
            _fail("the Delta twin measures platform positions: pass --measurement position.")
        info = simulate_delta_dataset(n=n, out_dir=out, seed=seed, noise_mm=noise_mm)
        console.print(f"wrote {info['data']}, {info['truth']} (a1..a3 in degrees, x, y, z in mm)", soft_wrap=True)
        return
    from . import robots as _robots

    rb = _robots.get(robot, base_link=base_link, tip_link=tip_link) if (base_link or tip_link) else robot
    paths = simulate_dataset(
        rb, n=n, measurement=measurement.value, out_dir=out, dh_error_mm=dh_error_mm,
        dh_error_deg=dh_error_deg, noise_mm=noise_mm, payload_kg=payload_kg, seed=seed,
        orientation=parse_orientation(orientation),
    )
    console.print(f"wrote {', '.join(str(p) for p in paths)}", soft_wrap=True)


class ExportFormat(str, Enum):
    urdf = "urdf"
    dh = "dh"
    mdh = "mdh"
    ur = "ur"
    csv = "csv"


@app.command()
def export(
    cal_dir: Path = typer.Argument(..., help="Folder written by `robocal calibrate` (or its calibration.json)."),
    format: ExportFormat = typer.Option(..., "--format", help="urdf (the source URDF with the changed joint origins rewritten, or a fresh one), dh / mdh (a DH table file, where the model is one), ur (Universal Robots' kinematics_params_file), csv (every parameter)."),
    out: Path = typer.Option(..., help="File to write."),
    without_instrument_frame: bool = typer.Option(False, "--without-instrument-frame", help="Leave the identified instrument frame (world <- robot base) out: the robot alone, for a controller or ROS."),
    position_only: bool = typer.Option(False, "--position-only", help="dh / mdh only: keep the tool point, not the tool orientation (DH cannot hold a general tool frame)."),
) -> None:
    """Write a calibration in a format a controller or ROS reads."""
    from .calibrate.export import export_calibration

    _out_file(out)
    kw = {"position_only": True} if position_only and format.value in ("dh", "mdh") else {}
    path = export_calibration(cal_dir, format.value, out, include_base=not without_instrument_frame, **kw)
    console.print(f"wrote {path}", soft_wrap=True)
    from .calibrate.export import left_out

    for what in left_out(cal_dir):
        console.print(f"left out of {Path(path).name}: {what}", soft_wrap=True)


class RobotFileFormat(str, Enum):
    yaml = "yaml"
    urdf = "urdf"


@app.command("robot-file")
def robot_file(
    name: str = typer.Argument(..., help="Catalog robot name (see `robocal robots`)."),
    format: RobotFileFormat = typer.Option(RobotFileFormat.yaml, "--format", help="yaml (DH table, units declared) or urdf."),
    out: Path = typer.Option(..., help="File to write; copy and edit it for your own robot."),
) -> None:
    """Write a catalog robot as a robot file (DH table YAML or URDF), the start of your own robot's file."""
    from . import robots as catalog
    from .kinematics.chain import Chain

    rb = catalog.get(name)
    if not hasattr(rb, "dh"):
        _fail(f"{name!r} is not a serial robot; only serial catalog robots are written as DH or URDF files.")
    _out_file(out)
    if format.value == "yaml":
        from .kinematics.robotfile import save_robot_file

        path = save_robot_file(rb, out)
    else:
        from .calibrate.export import export_urdf

        path = export_urdf(Chain.from_serial(rb), out, source_urdf=False, robot_name=rb.name,
                           model="nominal")  # the catalog's model, not a calibration
    console.print(f"wrote {path}", soft_wrap=True)


# ------------------------------------------------------------------ reproduce: one table of experiments
class _RichReporter:
    """The experiments' :class:`~robocal.experiments.base.Reporter` on the terminal: timed log lines and a
    progress bar for counted stages (stderr, so stdout keeps the tables)."""

    def __init__(self, name: str):
        import time

        self._name, self._t0, self._time, self._bar, self._task = name, time.perf_counter(), time.perf_counter, None, None

    def log(self, message: str) -> None:
        err_console.print(f"[dim][{self._name} {self._time() - self._t0:6.1f} s][/] {escape(str(message))}",
                          soft_wrap=True, highlight=False)

    def start(self, total: int, description: str) -> None:
        """A bar (robocal.report.progress: on a terminal only, not on CI or under --quiet) until :meth:`stop`."""
        from .report.progress import progress_bar

        self.stop()
        self._task = progress_bar(description, total=total)  # the context manager; its handle is the bar
        self._bar = self._task.__enter__()

    def advance(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.advance(n)

    def stop(self) -> None:
        if self._bar is not None:
            cm, self._bar, self._task = self._task, None, None
            cm.__exit__(None, None, None)


def _print_summary(res: dict, out: Path) -> None:
    md = out / "tables.md"
    if md.exists():
        console.print(md.read_text())
    summ = res.get("summary", {})
    if summ:
        console.print(_table("summary", [{"key": k, "value": v} for k, v in summ.items()], floatfmt=".4g"))
    figs = sorted(p.name for p in out.glob("*.png"))
    console.print(f"results: {out / 'results.json'}, {md}" + (f"; figures: {', '.join(figs)}" if figs else ""),
                  soft_wrap=True)


def _parse_setting(text: str) -> tuple[str, object]:
    """``name=value`` of ``--set``: the value read as YAML (numbers, lists [1, 2], null, true), else a string."""
    import yaml

    from .errors import ParameterError

    if "=" not in text:
        raise ParameterError(f"--set {text!r}: write NAME=VALUE, e.g. --set n_train=200.")
    k, v = text.split("=", 1)
    try:
        val = yaml.safe_load(v)
    except yaml.YAMLError:
        val = v
    if isinstance(val, str):  # YAML 1.1 reads 2e-5 (no dot) as a string
        try:
            val = float(val) if val.strip().lower() not in ("nan", "inf", "-inf", "+inf") else val
        except ValueError:
            pass
    return k.strip(), val


def _experiment_config(exp, *, quick: bool, seed: int, config_file: Optional[Path], settings: List[str]):
    """The experiment's Config: full or quick size for ``seed``, then a config file, then ``--set`` values."""
    cls = exp.config_class
    cfg = cls.quick(seed) if quick else cls(seed=seed)
    if config_file is not None:
        cfg = cls.from_file(config_file, base=cfg)
    if settings:
        cfg = cls.from_dict(dict(_parse_setting(t) for t in settings), base=cfg)
    return cfg


_WORKERS_HELP = ("Worker processes of a Dask local cluster on this machine (0: serial, in this process). The same "
                 "numbers either way.")
_SCHEDULER_HELP = ("Address of an existing Dask scheduler (tcp://HOST:8786) whose workers run the tasks (same robocal "
                   "installed there; OUT on a shared filesystem for --seeds).")


class _executor:
    """``with _executor(workers, scheduler, reporter) as ex``: robocal.parallel.make_executor, closed on exit."""

    def __init__(self, workers: int, scheduler: Optional[str], rep=None):
        self._args, self._rep, self._ex = (workers, scheduler), rep, None

    def __enter__(self):
        from .parallel import make_executor

        self._ex = make_executor(*self._args)
        if self._ex.kind != "serial" and self._rep is not None:
            self._rep.log(f"tasks run on {self._ex.describe()}")
        return self._ex

    def __exit__(self, *exc) -> None:
        self._ex.close()


def _remove_stored_tasks(out: Path) -> None:
    import shutil

    tasks = out / "tasks"
    if tasks.is_dir():
        shutil.rmtree(tasks)
    for sub in out.glob("seed_*/tasks"):
        shutil.rmtree(sub)


def _make_reproduce(exp):
    def command(out: Path = typer.Option(Path(f"results/{exp.name}"), help="Output folder."),
                quick: bool = typer.Option(False, help="Reduced sizes (a smoke run, under 2 minutes)."),
                seed: int = typer.Option(0, min=0, help="Random seed."),
                config: Optional[Path] = typer.Option(None, "--config", help="JSON or YAML file of configuration "
                                                      "fields (a results.json's config is accepted); applied after "
                                                      "--quick/--seed."),
                set_: Optional[List[str]] = typer.Option(None, "--set", help="NAME=VALUE of one configuration field "
                                                         "(repeatable), applied last; `--show-config` lists them."),
                show_config: bool = typer.Option(False, "--show-config", help="Print the configuration and exit."),
                seeds: Optional[str] = typer.Option(None, "--seeds", help="Run once per seed (e.g. 0-9 or 0,3,7), each "
                                                    "in OUT/seed_NNN, with the spread over seeds in OUT; one task "
                                                    "per seed. Overrides --seed."),
                workers: int = typer.Option(0, "--workers", min=0, help=_WORKERS_HELP),
                scheduler: Optional[str] = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
                fresh: bool = typer.Option(False, "--fresh", help="Remove the tasks stored in OUT/tasks by an earlier "
                                           "(interrupted) run and compute everything again."),
                overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP)) -> None:
        cfg = _experiment_config(exp, quick=quick or _quick_env(), seed=seed, config_file=config, settings=set_ or [])
        if show_config:
            console.print(_table(f"{exp.name}: {type(cfg).__name__}", [{"field": k, "value": v} for k, v in cfg.to_dict().items()],
                                 floatfmt=".6g"))
            return
        seed_list = None
        if seeds is not None:
            from .parallel import parse_seeds

            seed_list = parse_seeds(seeds)
        _out_dir(out, overwrite=overwrite, resume_keep=("*/",))  # a rerun continues from tasks/ (and seed_*/)
        if fresh:
            _remove_stored_tasks(out)
        rep = _RichReporter(exp.name)
        with _executor(workers, scheduler, rep) as ex:
            if seed_list is None and ex.kind != "serial" and not exp.parallel:
                rep.log(f"{exp.name} runs its cases in one process; --workers/--scheduler spread --seeds sweeps")
            try:
                if seed_list is not None:
                    from .experiments.base import run_seeds

                    res = run_seeds(exp, cfg, seed_list, out, reporter=rep, executor=ex, resume=True)
                else:
                    res = exp.run(cfg, out, reporter=rep, executor=ex, resume=True)
            finally:
                rep.stop()
        _print_summary(res, out)
        console.print(f"report: {_report(out)['report']}", soft_wrap=True)

    command.__doc__ = exp.description
    command.__name__ = f"reproduce_{exp.name.replace('-', '_')}"
    return command


def _register_experiments() -> None:
    from .experiments.base import EXPERIMENTS

    for exp in EXPERIMENTS.values():
        reproduce_app.command(exp.name)(_make_reproduce(exp))


_register_experiments()


# ------------------------------------------------------------------ fleet: many robots from one manifest
@app.command()
def fleet(
    manifest: Path = typer.Argument(..., help="CSV (or YAML) with one row per robot: name, robot, data, measurement "
                                    "and any `robocal calibrate` option as a column (method, split, seed, bounds, "
                                    "columns, ...; see robocal.parallel.fleet)."),
    out: Path = typer.Option(Path("results/fleet"), help="Output folder: one calibration folder per robot, "
                             "summary.csv, tables.md, results.json."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    workers: int = typer.Option(0, "--workers", min=0, help=_WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
    fresh: bool = typer.Option(False, "--fresh", help="Recalibrate every robot, also those an earlier "
                               "(interrupted) run finished."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP),
) -> None:
    """Calibrate many robots from a manifest, one `robocal calibrate` per row, into one summary table."""
    from .parallel import calibrate_fleet, read_manifest

    _quiet(quiet)
    rows = read_manifest(manifest)  # checked before any work
    _out_dir(out, overwrite=overwrite, resume_keep=("*/",),  # a rerun continues: the robots' folders, tasks/
             resume_match=("manifest",))
    if fresh:
        _remove_stored_tasks(out)
    rep = _RichReporter("fleet")
    with _executor(workers, scheduler, rep) as ex:
        rep.start(len(rows), f"fleet: calibrating {len(rows)} robots")
        try:
            res = calibrate_fleet(manifest, out, executor=ex, resume=True, on_result=lambda rec: rep.advance())
        finally:
            rep.stop()
    from .parallel.fleet import SUMMARY_COLUMNS

    console.print(_table(f"fleet: {res['n_ok']} of {res['n_robots']} robots calibrated (held-out mm)",
                         res["robots"], list(SUMMARY_COLUMNS), floatfmt=".4f"))
    for r in res["robots"]:
        if r["status"] != "ok":
            err_console.print(f"[bold red]{escape(r['name'])}:[/] {escape(r['error'])}", soft_wrap=True, highlight=False)
    console.print(f"wrote {out / 'summary.csv'}, {out / 'tables.md'}, {out / 'results.json'} and one folder per robot",
                  soft_wrap=True)
    if res["n_failed"]:
        raise typer.Exit(code=2)


def _print_demo(res: dict, out: Path) -> None:
    """The demo's before / geometric / full table beside the paper, and its notes."""
    rows = res.get("demo_rows", [])
    if rows:
        console.print(_table("held-out cable-length RMSE (mm): before / geometric / full = geometric + learned residual",
                             rows))
    for line in res.get("demo_notes", []):
        console.print(line, soft_wrap=True)
    console.print(f"wrote {out / 'results.json'}, {out / 'tables.md'} and PNG figures in {out} "
                  f"({res.get('time_s', float('nan')):.0f} s)", soft_wrap=True)


@app.command()
def demo(out: Path = typer.Option(Path("results/demo"), help="Output folder."), seed: int = typer.Option(0, min=0),
         overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP)) -> None:
    """Two-stage calibration of the bundled RobotCali data (geometric + learned), beside the paper."""
    from .data import load_robotcali
    from .experiments.irb120_mrbmo_gnn import DEMO_CONFIG, demo as run_demo

    _out_dir(out, overwrite=overwrite)
    console.print(f"[bold]robocal demo[/]: two-stage calibration of RobotCali ({len(load_robotcali())} samples, "
                  f"ABB IRB 120, draw-wire lengths) -> {out}")
    rep = _RichReporter("demo")
    try:
        res = run_demo(DEMO_CONFIG.replace(seed=seed), out, reporter=rep)
    finally:
        rep.stop()
    _print_demo(res, out)
    console.print(f"report: {_report(out)['report']} (open it in a browser; no network needed)", soft_wrap=True)


# ------------------------------------------------------------------ plan (pose planning)
class PlanCriterion(str, Enum):
    D = "D"
    O1 = "O1"
    I = "I"  # noqa: E741 - the criterion's name


def _floats(text: Optional[str], count: int, option: str, example: str) -> Optional[list]:
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != count:
        raise typer.BadParameter(f"{option} expects {count} comma-separated numbers (e.g. {example}), got {text!r}")
    return vals


@app.command()
def plan(
    robot: str = typer.Option("abb_irb120", help=_ROBOT_HELP),
    n: int = typer.Option(..., "--n", help="Number of poses to choose (at least the identifiable parameters / values per pose)."),
    candidates: int = typer.Option(5000, "--candidates", min=1, help="Candidate configurations drawn in the joint limits (Latin hypercube; the Delta: in its workspace)."),
    measurement: Measurement = typer.Option(Measurement.position, help="What will be measured: position (tracker), base_position, pose or distance (needs --instrument, the wire's fixed point), plane (contacts; needs --planes)."),
    planes: Optional[str] = typer.Option(None, help="plane only: the planes the probe will touch, NX,NY,NZ,D each (normal and offset, mm, robot frame: n . p = D), separated by ';'; candidates are moved onto their nearest plane (within 150 mm) by IK."),
    criterion: PlanCriterion = typer.Option(PlanCriterion.D, help="D: maximise log det of the scaled information matrix; O1: its smallest singular value; I: minimise the first-order mean squared model error over the candidates (rms_gain)."),
    box: Optional[str] = typer.Option(None, help="Keep candidates whose nominal tool point lies in X0,Y0,Z0,X1,Y1,Z1 (mm, robot frame)."),
    instrument: Optional[str] = typer.Option(None, help="Instrument position X,Y,Z (mm, robot frame): with --range and --fov, what it can see; for distance the wire's fixed point."),
    range_mm: Optional[str] = typer.Option(None, "--range", help="Instrument distance range MIN,MAX (mm); needs --instrument."),
    fov: Optional[str] = typer.Option(None, help="Instrument field of view DX,DY,DZ,HALF_ANGLE_DEG (viewing direction and half-angle); needs --instrument."),
    margin: float = typer.Option(0.05, min=0.0, max=0.49, help="Fraction of each joint range left out at both ends."),
    parameterization: Parameterization = typer.Option(Parameterization.auto, help="dh, chain or auto, as for `robocal calibrate`."),
    base_link: Optional[str] = typer.Option(None, help="URDF only: first link of the chain."),
    tip_link: Optional[str] = typer.Option(None, help="URDF only: last link of the chain."),
    candidates_file: Optional[Path] = typer.Option(None, "--candidates-file", help="Your own candidate configurations (CSV/xlsx, q1..qn; a1..a3 for the Delta; degrees unless --angle-unit rad), e.g. collision-free poses or poses from your own IK inside a box and orientation range; replaces --candidates."),
    targets_file: Optional[Path] = typer.Option(None, "--targets-file", help="Configurations where the model must be accurate (same columns): --criterion I's M and rms_gain are taken over them instead of the candidates."),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help="Unit of the joint columns of --candidates-file and --targets-file."),
    compliance: bool = typer.Option(False, "--compliance", help="Plan for a joint geometric + compliance fit (`robocal calibrate --compliance`; link masses from the robot file); needs --payload-kg."),
    backlash: bool = typer.Option(False, "--backlash", help="With --compliance: the fit also identifies each joint's backlash."),
    payload_kg: Optional[float] = typer.Option(None, min=0.0, help="Payload the poses will be measured with, kg (with --compliance)."),
    target_payload_kg: Optional[float] = typer.Option(None, min=0.0, help="Payload the model must predict, kg (with --compliance; default --payload-kg): use --criterion I to choose poses for predicting another load."),
    out: Path = typer.Option(Path("poses.csv"), help="CSV of the chosen poses (q1..qn in degrees); <stem>_plan.json beside it."),
    seed: int = typer.Option(0, min=0, help="Random seed (candidates, random comparison)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP),
) -> None:
    """Choose the poses to measure: greedy + exchange D-optimal (or O1) selection from candidates.

    Writes the joint configurations in degrees (q1..qn; a1..a3 for the Delta) with their nominal tool
    points and leverage, and the criteria beside them; prints the plan's criteria against random poses.
    """
    from . import robots as catalog
    from .calibrate import GeometricCalibrator
    from .calibrate.plan import plan_poses, write_plan

    _quiet(quiet)
    b = _floats(box, 6, "--box", "300,-200,100,600,200,500")
    pos = _floats(instrument, 3, "--instrument", "2000,0,500")
    rng_mm = _floats(range_mm, 2, "--range", "1500,6000")
    view = _floats(fov, 4, "--fov", "-1,0,0,30")
    if pos is None and (rng_mm or view):
        raise typer.BadParameter("--range and --fov describe an instrument: give its position with --instrument X,Y,Z")
    inst = None
    if pos is not None:
        inst = {"position": pos}
        if rng_mm:
            inst.update(min_range_mm=rng_mm[0], max_range_mm=rng_mm[1])
        if view:
            inst.update(direction=view[:3], half_angle_deg=view[3])
    _out_file(out)
    r = catalog.get(robot, base_link=base_link, tip_link=tip_link)
    if backlash and not compliance:
        raise typer.BadParameter("--backlash models the settling under gravity torque: add --compliance")
    if (payload_kg is not None or target_payload_kg is not None) and not compliance:
        raise typer.BadParameter("--payload-kg and --target-payload-kg plan for a compliance model: add --compliance")
    plane_meas = plane_extras = None
    if planes is not None and measurement != Measurement.plane:
        raise typer.BadParameter("--planes gives the planes of a contact plan: add --measurement plane")
    if measurement == Measurement.plane:
        import numpy as np

        from .measure import PlaneMeasurement

        vals = [_floats(part, 4, "--planes", "0,0,1,200;1,0,0,400") for part in (planes or "").split(";") if part.strip()]
        if not vals:
            raise typer.BadParameter("--measurement plane plans contacts on planes: give them with --planes "
                                     "NX,NY,NZ,D;... (normal and offset, mm, robot frame), e.g. '0,0,1,200;1,0,0,400'")
        plane_meas = PlaneMeasurement.from_normals(np.array([v[:3] for v in vals]), np.array([v[3] for v in vals]))
        plane_extras = plane_meas.initial.ravel()
    target = r if type(r).__name__ == "DeltaRobot" else GeometricCalibrator(
        r, measurement=plane_meas if plane_meas is not None else measurement.value,
        parameterization=parameterization.value, compliance=compliance, backlash=backlash,
        **({"identify": PlaneMeasurement.geometry_names(r)} if plane_meas is not None else {}))
    from .calibrate.runner import read_joints

    cand = None if candidates_file is None else read_joints(candidates_file, r, angle_unit=angle_unit.value,
                                                           what="candidates")
    if plane_meas is not None:  # contact poses: the candidates moved onto their nearest plane
        from .simulate import sample_joints

        c0 = sample_joints(r, candidates, method="lhs", margin=margin, seed=seed) if cand is None else cand
        cand, _ = PlaneMeasurement.contact_poses(r, c0, plane_extras)
        if len(cand) < n:
            raise typer.BadParameter(f"only {len(cand)} of {len(c0)} candidates reach a plane of --planes (within "
                                     "150 mm of one); check the planes lie in the workspace, or give more --candidates")
    tq = None if targets_file is None else read_joints(targets_file, r, angle_unit=angle_unit.value, what="targets")
    res = plan_poses(target, n, n_candidates=candidates, candidates=cand, targets=tq, criterion=criterion.value,
                     measurement=measurement.value if target is r else None, extras=plane_extras,
                     box=None if b is None else [b[:3], b[3:]], instrument=inst, margin=margin,
                     payload_kg=payload_kg, target_payload_kg=target_payload_kg, seed=seed, progress=True)
    files = write_plan(res, out)
    rows = [{"poses": f"planned ({criterion.value})", **res.values},
            {"poses": "greedy only", **res.greedy_values},
            {"poses": f"random (mean of {res.settings['n_random']})", **res.random_values}]
    console.print(_table(f"{getattr(r, 'name', robot)}: {res.n} poses, {res.measurement}, {len(res.parameters)} "
                         f"parameters (at least {int(-(-len(res.parameters) // res.n_values))} poses)", rows,
                         ["poses", "D", "O1", "condition_number", "rms_gain"]))
    console.print(f"{int(res.feasible.sum())} of {len(res.candidates)} candidates feasible; {res.n_swaps} exchanges "
                  f"in {res.n_sweeps} sweeps; {res.time_s:.2f} s. rms_gain: predicted model error per mm of "
                  "measurement noise.", soft_wrap=True)
    console.print(_files_line({"csv": files[0], "json": files[1]}), soft_wrap=True)



# ------------------------------------------------------------------ iso9283
class DistancePairs(str, Enum):
    consecutive = "consecutive"
    all = "all"
    none = "none"


@app.command()
def iso9283(
    data: Path = typer.Argument(..., help="CSV/xlsx/parquet, one row per measured sample: pose, x_c, y_c, z_c (commanded, mm), x, y, z (attained, mm); optional rx_c, ry_c, rz_c, rx, ry, rz (orientation) and cycle."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP + " Canonical names pose, x_c, y_c, z_c, x, y, z, rx_c..rz_c, rx..rz, cycle."),
    distance: DistancePairs = typer.Option(DistancePairs.consecutive, help="Pose pairs for distance accuracy AD and repeatability RD: each pose with the next, every pair, or none."),
    pair: Optional[List[str]] = typer.Option(None, help="Distance pair POSE_1,POSE_2 (repeatable, e.g. --pair P2,P4, the standard's pair); replaces --distance."),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help="Unit of the orientation columns in the file: deg or rad."),
    tol: float = typer.Option(1e-3, min=0.0, help="Largest spread (mm) of the commanded positions within one pose label."),
    out: Optional[Path] = typer.Option(None, help="Write the figures as JSON to this file."),
) -> None:
    """ISO 9283 pose accuracy AP and repeatability RP per commanded pose and overall (and distance AD, RD).

    Each commanded pose needs at least 2 repeated measurements (the standard uses 30 cycles).
    """
    from .calibrate.runner import run_iso9283

    pairs = distance.value
    if pair:
        pairs = []
        for p in pair:
            parts = [v.strip() for v in p.split(",")]
            if len(parts) != 2 or not all(parts):
                raise typer.BadParameter(f"--pair expects POSE_1,POSE_2 (e.g. P2,P4), got {p!r}")
            pairs.append(tuple(parts))
    if out is not None:
        _out_file(out)
    res = run_iso9283(data, columns=_parse_cols(col), out=out, distance_pairs=pairs, angle_unit=angle_unit.value,
                      commanded_tol_mm=tol)
    cols = ["pose", "n", "AP_p_mm", "AP_x_mm", "AP_y_mm", "AP_z_mm", "RP_l_mm"]
    if res["orientation"]:
        cols += ["AP_a_deg", "AP_b_deg", "AP_c_deg", "RP_a_deg", "RP_b_deg", "RP_c_deg"]
    console.print(_table(f"{res['standard']} pose accuracy and repeatability, {res['n_poses']} poses, "
                         f"{res['n_samples']} samples", res["poses"], cols, floatfmt=".4f"))
    ov = res["overall"]
    rows = [{"figure": k, "value": v} for k, v in ov.items() if not k.endswith("_pose")]
    for r in rows:
        where = ov.get(r["figure"].replace("_mm", "_pose"))
        r["pose"] = where if where is not None else ""
    console.print(_table("overall (over poses)", rows, ["figure", "value", "pose"], floatfmt=".4f"))
    dist = res["distance"]
    if dist["pairs"]:
        console.print(_table(f"distance accuracy and repeatability (cycles paired {dist['pairing']})", dist["pairs"],
                             ["pose_1", "pose_2", "n", "D_c_mm", "D_bar_mm", "AD_p_mm", "RD_p_mm"], floatfmt=".4f"))
    for s in dist["skipped"]:
        console.print(f"distance {s['pose_1']}-{s['pose_2']} skipped: {escape(s['reason'])}")
    if res["files"]:
        console.print(_files_line(res["files"]), soft_wrap=True)



# ------------------------------------------------------------------ report (HTML)
@app.command("report")
def report_command(
    folder: Path = typer.Argument(..., help="Folder written by `robocal calibrate`, `robocal reproduce NAME` or `robocal demo`."),
    out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default FOLDER/report.html)."),
) -> None:
    """Write a self-contained HTML report of a calibration or experiment folder (figures embedded; no network needed to view it).

    A folder with calibration.json gets the calibration report (summary, split, before/after table, parameters with intervals, error histograms, per-axis plots, spatial error map, identifiability, ISO 9283 where present); a reproduce/demo folder gets its summary, tables.md and figures.
    """
    from .report import report_kind

    kind = report_kind(folder)
    if out is not None:
        _out_file(out)
    path = _write_report(folder, out)
    if Path(path).resolve().parent == Path(folder).resolve():  # a regenerated report belongs to the folder's run
        from .report import add_to_manifest

        add_to_manifest(folder, Path(path).name)
    console.print(f"wrote {path} ({kind} report)", soft_wrap=True)



# ------------------------------------------------------------------ compensate
@compensate_app.command("fit")
def compensate_fit(
    data: Path = typer.Argument(..., help="Table with input columns and residual columns (e.g. residuals.csv from `robocal calibrate`)."),
    inputs: str = typer.Option("q1,q2,q3,q4,q5,q6", help="Comma-separated input columns."),
    targets: Optional[str] = typer.Option(None, help="Comma-separated residual columns (mm); default 'residual' or 'residual_x,residual_y,residual_z'."),
    model: str = typer.Option("gnn", help="gnn, mlp, resmlp, dnn or gp."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help="Unit of q1..qn input columns: deg or rad."),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    epochs: int = typer.Option(500, min=1), seed: int = typer.Option(0, min=0),
    out: Path = typer.Option(Path("results/compensator"), help="Model folder to write."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    tune: Optional[str] = typer.Option(None, help="Hyperparameter search before the fit: ampso (seed 002) or optuna (seed 004)."),
    tune_budget: Optional[int] = typer.Option(None, min=2, help="Candidate trainings of the search (optuna: finished trials the study should hold)."),
    storage: Optional[str] = typer.Option(None, help="optuna only: study storage URL (default sqlite:///OUT/study.db; a database URL such as postgresql://... lets several machines add trials to one study; a rerun resumes it)."),
    study_name: str = typer.Option("robocal-compensator", help="optuna only: the study's name in --storage."),
    tune_tasks: int = typer.Option(1, "--tune-tasks", min=1, help="Split each generation of the search into this "
                                   "many tasks (the result depends on it, never on --workers); with --workers or "
                                   "--scheduler they run in parallel."),
    workers: int = typer.Option(0, "--workers", min=0, help=_WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
    cv_folds: int = typer.Option(5, "--cv-folds", min=0, help="Folds of the cross-validation that gives the "
                                 "model's held-out RMSE (the figure to judge it by; 0: none)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help=_QUIET_HELP),
) -> None:
    """Fit a residual model and save it (compensator.pt and fit.json); report its cross-validated RMSE."""
    from .calibrate.runner import fit_compensator

    _quiet(quiet)
    if _quick_env():
        epochs = min(epochs, 50)
    columns = _parse_cols(col)
    # an optuna study in the folder (the default --storage, study.db) is continued by a rerun: it keeps it
    _out_dir(out, overwrite=overwrite, resume_keep=("*.db",) if tune == "optuna" else None,
             resume_match=("tune", "storage", "study_name"))
    tkw = {}
    if tune is not None:
        if tune not in ("ampso", "optuna"):
            _fail(f"--tune must be ampso or optuna, got {tune!r}.")
        tkw["tune"] = tune
        if tune_budget is not None:
            tkw["tune_budget"] = int(tune_budget)
    if storage is not None and tune != "optuna":
        _fail("--storage holds an optuna study: add --tune optuna.")
    if tune == "optuna":
        from .nn.tuning import study_storage

        tkw["tune_storage"] = storage or study_storage(out)
        tkw["tune_study"] = study_name
    distributed = workers > 0 or scheduler is not None
    if (tune_tasks > 1 or distributed) and tune is None:
        _fail("--tune-tasks, --workers and --scheduler split a hyperparameter search: add --tune ampso or --tune optuna.")
    if distributed and tune_tasks == 1:
        _fail("--workers/--scheduler run the tasks of a split search: add --tune-tasks N (N > 1, e.g. the number "
              "of workers; the result depends on --tune-tasks, never on --workers).")
    if tune_tasks > 1:
        tkw["tune_tasks"] = int(tune_tasks)
    with _executor(workers, scheduler, _RichReporter("compensate fit") if distributed else None) as ex:
        if distributed:
            tkw["tune_executor"] = ex
        info = fit_compensator(data, inputs=inputs.split(","), targets=targets.split(",") if targets else None,
                               model=model, angle_unit=angle_unit.value, epochs=epochs, seed=seed, out=out,
                               columns=columns, unit_check=not no_unit_check, cv_folds=cv_folds, progress=True,
                               **tkw)
    cv = info.get("cv")
    held = (f"{cv['n_folds']}-fold cross-validated RMSE {cv['rmse']:.4f} mm (on samples each fold's model was not "
            "fitted on)" if cv else "no held-out figure (--cv-folds 0): judge it on points it was not fitted on")
    console.print(f"fitted {model} on {info['n_samples']} samples ({', '.join(info['inputs'])} -> "
                  f"{', '.join(info['targets'])}): {held}; training (in-sample) RMSE {info['train_rmse']:.4f} mm",
                  soft_wrap=True)
    console.print(_files_line({**info["files"], **_report(out)}), soft_wrap=True)


@compensate_app.command("predict")
def compensate_predict(
    model_dir: Path = typer.Argument(..., help="Folder written by `robocal compensate fit`."),
    data: Path = typer.Argument(..., help="Table with the same input columns."),
    out: Path = typer.Option(Path("results/predicted.csv"), help="CSV to write: the inputs and one <target>_pred column per residual."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
) -> None:
    """Predict residuals for new inputs and write them, beside the inputs, as CSV."""
    from .calibrate.runner import predict_compensator

    columns = _parse_cols(col)
    _out_file(out)
    predict_compensator(model_dir, data, out=out, angle_unit=angle_unit.value, columns=columns,
                        unit_check=not no_unit_check)
    console.print(f"wrote {out}", soft_wrap=True)


@compensate_app.command("delta")
def compensate_delta(
    cal_dir: Path = typer.Argument(..., help="Folder written by `robocal calibrate --robot delta` (or its calibration.json)."),
    targets: Path = typer.Argument(..., help="Table of target platform positions x, y, z (mm)."),
    method: str = typer.Option("newton", help="Per-point correction (or the network's training corrections): newton "
                               "(exact) or a swarm method (ipso, psoga, pso, ga)."),
    fit_network: Optional[Path] = typer.Option(None, "--fit-network", metavar="MODEL_FILE",
                                               help="Fit the workspace BP network on TARGETS (or --fit-targets), "
                                               "save it to MODEL_FILE (.pt) and correct TARGETS with it."),
    network: Optional[Path] = typer.Option(None, "--network", metavar="MODEL_FILE",
                                           help="Correct TARGETS with a network saved by --fit-network (no per-point search)."),
    fit_targets: Optional[Path] = typer.Option(None, help="Training targets x, y, z (mm) for --fit-network."),
    hidden: int = typer.Option(10, min=1, help="Hidden width of the 3-h-3 network (--fit-network)."),
    max_epochs: int = typer.Option(2000, min=1, help="L-BFGS iteration limit of the network (--fit-network)."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    out: Path = typer.Option(Path("results/delta_corrected.csv"), help="CSV of nominal and corrected commands a1..a3 (deg)."),
    seed: int = typer.Option(0, min=0),
) -> None:
    """Delta robot: corrected actuation commands for target positions, from the identified model (seed 000)."""
    from .calibrate.delta_runner import correct_delta_commands

    _out_file(out)
    if fit_network is not None:
        _out_file(fit_network, "--fit-network")
        if _quick_env():
            max_epochs = min(max_epochs, 50)
    kw = {"hidden": hidden, "max_epochs": max_epochs} if fit_network is not None else {}
    info = correct_delta_commands(cal_dir, targets, out=out, method=method, columns=_parse_cols(col), seed=seed,
                                  network=network, fit_network=fit_network, fit_targets=fit_targets, **kw)
    how = f"network trained on {info['n_train']} targets ({info['method']})" if info["source"] == "network" else method
    console.print(f"corrected {info['n']} targets ({how}); model-predicted landing error after correction (what the "
                  f"identified model expects, not a measurement): mean {info['mean_predicted_error_mm']:.2e} mm, "
                  f"max {info['max_predicted_error_mm']:.2e} mm", soft_wrap=True)
    if info.get("n_outside_limits"):
        console.print(f"[yellow]{info['n_outside_limits']} corrected commands are outside the joint limits[/yellow]")
    console.print(_files_line(info["files"]), soft_wrap=True)


@compensate_app.command("correct")
def compensate_correct(
    model_dir: Path = typer.Argument(..., help="Folder written by `robocal compensate fit` with position residuals (x, y, z)."),
    targets: Path = typer.Argument(..., help="Table of commanded joint values q1..qn (the nominal commands)."),
    robot: str = typer.Option("abb_irb120"),
    calibration: Optional[Path] = typer.Option(None, help="calibration.json from `robocal calibrate` (default: nominal robot)."),
    out: Path = typer.Option(Path("results/corrected.csv")),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    tol: float = typer.Option(1e-3, help="Tolerance on the predicted landing error (mm)."),
    payload_kg: Optional[float] = typer.Option(None, min=0.0, help="Payload of the motion, kg, for a --calibration with joint compliance (default: its fixed payload)."),
) -> None:
    """Turn target commands into corrected commands (target minus predicted error, iterated)."""
    from .calibrate.runner import correct_commands

    columns = _parse_cols(col)
    _out_file(out)
    info = correct_commands(model_dir, targets, robot=robot, calibration=calibration, out=out,
                            angle_unit=angle_unit.value, tol=tol, columns=columns, unit_check=not no_unit_check,
                            payload_kg=payload_kg)
    console.print(f"wrote {out}; model-predicted landing error after correction: max {info['max_residual_mm']:.4f} mm "
                  "(what the compensator and the robot model expect, not a measurement: measure the corrected poses "
                  "to know the real error)", soft_wrap=True)


@ik_app.command("fit")
def ik_fit(
    data: Path = typer.Argument(..., help="Table of measured tool positions x, y, z (mm) and the joint values q1..qn."),
    robot: str = typer.Option("g3zi", help=_ROBOT_HELP + " Used for the held-out landing errors."),
    inputs: str = typer.Option("x,y,z", help="Comma-separated input columns (positions, mm)."),
    init: str = typer.Option("aswo", help="Weight initialisation: a registry method (see `robocal optimizers`) or 'none'."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    epochs: int = typer.Option(300, min=1), seed: int = typer.Option(0, min=0),
    out: Path = typer.Option(Path("results/learned_ik"), help="Folder to write (learned_ik.pt, results.json)."),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
) -> None:
    """Fit a network from measured positions to joints (seed 003's learned IK), held out through the robot model."""
    from .calibrate.ik import run_learned_ik

    columns = _parse_cols(col)
    _out_dir(out, overwrite=overwrite)
    if _quick_env():
        epochs = min(epochs, 30)
    res = run_learned_ik(data, robot=robot, out=out, inputs=tuple(c.strip() for c in inputs.split(",")),
                         columns=columns, angle_unit=angle_unit.value, init=None if init.lower() == "none" else init,
                         seed=seed, epochs=epochs,
                         unit_check=not no_unit_check)
    h = res["held_out"]
    console.print(f"learned IK ({init}): held-out landing error through {robot}: RMSE {h['rmse']:.3f} mm, "
                  f"mean {h['mean']:.3f}, max {h['max']:.3f} ({res['n_test']} targets)")
    console.print(_files_line(res["files"]), soft_wrap=True)


if __name__ == "__main__":  # pragma: no cover
    main()
