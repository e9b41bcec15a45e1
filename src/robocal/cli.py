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
Output folders are checked for writability before any work starts.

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
_STATE: dict = {"debug": False, "created": [], "warnings": {}}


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


def _fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=code)


def _cleanup_created() -> None:
    from .report import remove_empty_dirs

    remove_empty_dirs(_STATE["created"])
    _STATE["created"] = []


def _guard(fn: Callable) -> Callable:
    """Run a command with robocal's one error path and one-line, deduplicated warnings."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        debug = _STATE["debug"] or _env_flag("ROBOCAL_DEBUG")
        _STATE["warnings"] = {}
        _STATE["created"] = []
        old_show = warnings.showwarning
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("always")
                warnings.filterwarnings("ignore", category=DeprecationWarning)
                warnings.filterwarnings("ignore", category=FutureWarning)
                warnings.showwarning = _show_warning
                try:
                    return fn(*args, **kwargs)
                finally:
                    warnings.showwarning = old_show
                    _warning_summary()
        except typer.Exit:
            raise
        except KeyboardInterrupt:
            _cleanup_created()
            err_console.print("[bold red]interrupted[/] (Ctrl-C): nothing more was written; files written before "
                              "the interruption are complete (every file is written atomically).")
            raise typer.Exit(code=130) from None
        except (RobocalError, OSError, MemoryError) as exc:
            _cleanup_created()
            if debug:
                raise
            if isinstance(exc, RobocalError):
                msg = str(exc)
            elif isinstance(exc, MemoryError):
                msg = "out of memory; reduce the problem size (fewer samples, --n, a smaller population) and retry."
            else:
                msg = _os_message(exc)
            _fail(msg + ("" if debug else "  (--debug shows the traceback)"))

    return wrapper


class _App(typer.Typer):
    """A typer app whose every command runs inside :func:`_guard`."""

    def command(self, *args, **kwargs):
        register = super().command(*args, **kwargs)
        return lambda fn: register(_guard(fn))


def _out_dir(path: Path, name: str = "--out") -> Path:
    """Check an output folder before any work starts (created if missing; removed again on failure while empty)."""
    from .report import check_writable_dir

    _STATE["created"].extend(check_writable_dir(path, name))
    return path


def _out_file(path: Path, name: str = "--out") -> Path:
    from .report import check_writable_file

    _STATE["created"].extend(check_writable_file(path, name))
    return path


app = _App(add_completion=False, no_args_is_help=True, help="robocal: calibrate robots and compensate their errors.")
reproduce_app = _App(no_args_is_help=True, help="Reproduce a seed paper's experiment end to end.")
compensate_app = _App(no_args_is_help=True, help="Learned residual compensation: fit, predict, correct.")
ik_app = _App(no_args_is_help=True, help="Learned inverse kinematics: measured positions (or poses) -> joint commands.")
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


def _is_delta(robot: str) -> bool:
    from . import robots as catalog

    try:
        return type(catalog.get(robot)).__name__ == "DeltaRobot"
    except RobocalError:
        return False


def _files_line(files: dict) -> str:
    return "wrote " + ", ".join(str(v) for v in files.values())


_COL_HELP = "Column mapping CANONICAL=FILE_COLUMN, repeatable (e.g. --col q1=J1 --col L=wire)."
_UNIT_HELP = "Unit of revolute joint columns in the file: deg or rad."
_NO_UNIT_CHECK_HELP = "Accept joint values that look impossible in --angle-unit (only if you know they are right)."


class AngleUnit(str, Enum):
    deg = "deg"
    rad = "rad"


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error.")) -> None:
    """robocal: calibrate robots and compensate their errors."""
    _STATE["debug"] = debug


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


class Parameterization(str, Enum):
    auto = "auto"
    dh = "dh"
    chain = "chain"


_ROBOT_HELP = "Catalog robot name (see `robocal robots`) or a robot file: URDF, DH/MDH table (YAML/CSV), transform sequence."
_MEAS_HELP = ("distance (draw wire: column L), position (tracker: x, y, z), base_position (x, y, z in the base frame), "
              "pose (6-DoF probe: x, y, z and rx, ry, rz in --angle-unit), markers (x1, y1, z1, ..., per marker; "
              "see --markers).")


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
    rotation_weight: float = typer.Option(100.0, min=1e-9, help="pose only: mm per rad of orientation residual."),
    parameterization: Parameterization = typer.Option(Parameterization.auto, help="dh (DH parameters), chain (six errors per joint frame, continuous at parallel axes) or auto (dh for DH robots with position/distance data)."),
    base_link: Optional[str] = typer.Option(None, help="URDF only: first link of the chain (default: the root)."),
    tip_link: Optional[str] = typer.Option(None, help="URDF only: last link of the chain (default: the single leaf)."),
    method: str = typer.Option("lm", help="Optimizer name (see `robocal optimizers`)."),
    out: Path = typer.Option(Path("results/calibrate"), help="Output folder."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP + " Canonical names q1..qn, L, x, y, z, run."),
    angle_unit: AngleUnit = typer.Option(AngleUnit.deg, help=_UNIT_HELP),
    no_unit_check: bool = typer.Option(False, "--no-unit-check", help=_NO_UNIT_CHECK_HELP),
    split: SplitKind = typer.Option(SplitKind.random, help="Held-out evaluation: random 80/20, grouped 5-fold by run, or none."),
    session_offsets: bool = typer.Option(False, help="Identify one cable-length offset per run (distance only; needs runs)."),
    run_from: Optional[str] = typer.Option(None, help="Comma-separated joint columns whose consecutive equal values define runs (e.g. q3,q4,q5,q6), when the file has no 'run' column."),
    bounds: Optional[str] = typer.Option(None, help="Search box around nominal: 'box' (the default box), 'MM,DEG' DH half-widths (e.g. 5,2), or omit for unbounded LM."),
    pop_size: int = typer.Option(50, min=1, help="Population size (population methods)."),
    max_iter: int = typer.Option(50, min=1, help="Iteration budget (population methods)."),
    relinearize: Optional[int] = typer.Option(None, min=0, help="lm only: rounds of re-testing identifiability at the estimate and freeing parameters that became identifiable (default: 0 for DH, 2 for the chain; on DH freed parameters may take implausible values)."),
    seed: int = typer.Option(0, min=0, help="Random seed."),
) -> None:
    """Identify a robot's geometry from measurements; print a before/after table and write results.

    For the Delta robot (--robot delta) the file holds a1, a2, a3 (actuation angles) and x, y, z.
    Otherwise it writes calibration.json, dh_calibrated.csv, parameters.csv, residuals.csv (input of
    `robocal compensate fit`), point_errors.png and results.json to --out.
    """
    from .calibrate.runner import run_calibration

    box = None
    if bounds:
        if bounds == "box":
            box = "box"
        else:
            try:
                mm, deg = (float(v) for v in bounds.split(","))
            except ValueError:
                raise typer.BadParameter(f"--bounds expects 'box' or 'MM,DEG' (e.g. 5,2), got {bounds!r}") from None
            box = (mm, deg)
    columns = _parse_cols(col)
    _out_dir(out)
    if _is_delta(robot):
        from .calibrate.delta import run_delta_calibration

        if split == SplitKind.grouped:
            _fail("--split grouped is not available for the Delta robot yet; use --split random or none.")
        res = run_delta_calibration(data, out=out, columns=columns, angle_unit=angle_unit.value, split=split.value,
                                    seed=seed)
        console.print(_table(f"delta calibration, platform positions ({res['split']})", res["table"]))
        console.print(_files_line(res["files"]), soft_wrap=True)
        return
    res = run_calibration(
        data, robot=robot, measurement=measurement.value, method=method, out=out, columns=columns,
        angle_unit=angle_unit.value, split=split.value, session_offsets=session_offsets,
        run_from=run_from.split(",") if run_from else None, seed=seed, progress=True,
        bounds=box, pop_size=pop_size, max_iter=max_iter, relinearize=relinearize, unit_check=not no_unit_check,
        base_link=base_link, tip_link=tip_link, n_markers=markers, rotation_weight=rotation_weight,
        parameterization=parameterization.value,
    )
    console.print(_table(f"{Path(robot).name if robot.endswith(('.urdf', '.yaml', '.yml', '.csv')) else robot} calibration, "
                         f"{measurement.value}, {method}, {res['config']['parameterization']} ({res['split']})", res["table"]))
    console.print("nominal = nominal geometry with only the measurement setup fitted on the training samples")
    console.print(_files_line(res["files"]), soft_wrap=True)


@app.command()
def simulate(
    robot: str = typer.Option("abb_irb120", help=_ROBOT_HELP),
    n: int = typer.Option(300, help="Number of poses (1 to 1,000,000)."),
    measurement: Measurement = typer.Option(Measurement.position),
    out: Path = typer.Option(Path("results/simulate"), help="Output folder (writes data.csv and data_truth.json)."),
    dh_error_mm: float = typer.Option(0.5), dh_error_deg: float = typer.Option(0.2),
    noise_mm: float = typer.Option(0.02), payload_kg: float = typer.Option(0.0),
    seed: int = typer.Option(0, min=0),
) -> None:
    """Write a digital-twin dataset: data.csv (joint values in degrees, measurements) and data_truth.json."""
    from .simulate import simulate_dataset
    from .simulate.dataset import MAX_POSES

    if not 1 <= n <= MAX_POSES:
        _fail(f"--n must lie in 1..{MAX_POSES:,} (number of poses), got {n}; pass e.g. --n 300.")
    _out_dir(out)
    if _is_delta(robot):
        from .calibrate.delta import simulate_delta_dataset

        if measurement != Measurement.position:
            _fail("the Delta twin measures platform positions: pass --measurement position.")
        info = simulate_delta_dataset(n=n, out_dir=out, seed=seed, noise_mm=noise_mm)
        console.print(f"wrote {info['data']}, {info['truth']} (a1..a3 in degrees, x, y, z in mm)", soft_wrap=True)
        return
    paths = simulate_dataset(
        robot, n=n, measurement=measurement.value, out_dir=out, dh_error_mm=dh_error_mm,
        dh_error_deg=dh_error_deg, noise_mm=noise_mm, payload_kg=payload_kg, seed=seed,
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

        path = export_urdf(Chain.from_serial(rb), out, source_urdf=False, robot_name=rb.name)
    console.print(f"wrote {path}", soft_wrap=True)


# ------------------------------------------------------------------ reproduce: one table of experiments
#: command name -> (experiment module, one-line description)
EXPERIMENTS = {
    "delta": ("delta_psoga_bp", "Seed 000: Delta robot angle compensation (IPSO, PSO-GA, exact) and the BP network."),
    "irb120-geometric": ("irb120_geometric", "Seed 002 stage 1: geometric calibration of the IRB 120 on RobotCali (Tables 3-5, Figure 7)."),
    "irb120": ("irb120_mrbmo_gnn", "Seed 002 full framework: MRBMO geometry, then BP/ResNN/GNN/AMPSO-GNN/GP residuals (Tables 6-7)."),
    "g3zi": ("g3zi_aswo_bp", "Seed 003: G3Zi hydraulic arm, calibrated-model IK vs BP / SWO-BP / ASWO-BP inverse kinematics (digital twin)."),
    "heavy-load": ("heavy_ooa_dnn", "Seed 004: heavy6 OOA-DNN error compensation and transfer to a heavier load (digital twin)."),
    "twin": ("twin_closed_loop", "IRB 120 digital twin with payload compliance: geometric + learned compensation and the closed loop."),
}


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


def _make_reproduce(name: str, module: str, doc: str):
    def command(out: Path = typer.Option(Path(f"results/{name}"), help="Output folder."),
                quick: bool = typer.Option(False, help="Reduced sizes (a smoke run, under 2 minutes)."),
                seed: int = typer.Option(0, min=0, help="Random seed.")) -> None:
        import importlib

        _out_dir(out)
        mod = importlib.import_module(f".experiments.{module}", __package__)
        res = mod.run(out, quick=quick or _quick_env(), seed=seed, progress=True)
        _print_summary(res, out)

    command.__doc__ = doc
    command.__name__ = f"reproduce_{name.replace('-', '_')}"
    return command


for _name, (_module, _doc) in EXPERIMENTS.items():
    reproduce_app.command(_name)(_make_reproduce(_name, _module, _doc))


@app.command()
def demo(out: Path = typer.Option(Path("results/demo"), help="Output folder."), seed: int = typer.Option(0, min=0)) -> None:
    """Two-stage calibration of the bundled RobotCali data (geometric + learned), beside the paper."""
    from .experiments.irb120_mrbmo_gnn import demo as run_demo

    _out_dir(out)
    run_demo(out, seed=seed, console=console)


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
) -> None:
    """Fit a residual model and save it (compensator.pt and fit.json)."""
    from .calibrate.runner import fit_compensator

    if _quick_env():
        epochs = min(epochs, 50)
    columns = _parse_cols(col)
    _out_dir(out)
    info = fit_compensator(data, inputs=inputs.split(","), targets=targets.split(",") if targets else None, model=model,
                           angle_unit=angle_unit.value, epochs=epochs, seed=seed, out=out, columns=columns,
                           unit_check=not no_unit_check)
    console.print(f"fitted {model} on {info['n_samples']} samples ({', '.join(info['inputs'])} -> "
                  f"{', '.join(info['targets'])}): train RMSE {info['train_rmse']:.4f} mm")
    console.print(_files_line(info["files"]), soft_wrap=True)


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
    method: str = typer.Option("newton", help="Per-point correction: newton (exact) or a swarm method (ipso, psoga, pso, ga)."),
    col: Optional[List[str]] = typer.Option(None, help=_COL_HELP),
    out: Path = typer.Option(Path("results/delta_corrected.csv"), help="CSV of nominal and corrected commands a1..a3 (deg)."),
    seed: int = typer.Option(0, min=0),
) -> None:
    """Delta robot: corrected actuation commands for target positions, from the identified model (seed 000)."""
    from .calibrate.delta import correct_delta_commands

    _out_file(out)
    info = correct_delta_commands(cal_dir, targets, out=out, method=method, columns=_parse_cols(col), seed=seed)
    console.print(f"corrected {info['n']} targets ({method}); identified model's landing error after correction: "
                  f"mean {info['mean_predicted_error_mm']:.2e} mm, max {info['max_predicted_error_mm']:.2e} mm")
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
) -> None:
    """Turn target commands into corrected commands (target minus predicted error, iterated)."""
    from .calibrate.runner import correct_commands

    columns = _parse_cols(col)
    _out_file(out)
    info = correct_commands(model_dir, targets, robot=robot, calibration=calibration, out=out,
                            angle_unit=angle_unit.value, tol=tol, columns=columns, unit_check=not no_unit_check)
    console.print(f"wrote {out}; predicted landing error after correction: max {info['max_residual_mm']:.4f} mm")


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
) -> None:
    """Fit a network from measured positions to joints (seed 003's learned IK), held out through the robot model."""
    from .calibrate.ik import run_learned_ik

    columns = _parse_cols(col)
    _out_dir(out)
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
