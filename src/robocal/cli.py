"""robocal command-line interface (typer): thin; parses, calls the API, prints with rich.

Degrees live only here and in the readers: joint angles in user files are
declared with ``--angle-unit`` and converted once.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.table import Table

from .errors import RobocalError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="robocal: calibrate robots and compensate their errors.")
reproduce_app = typer.Typer(no_args_is_help=True, help="Reproduce a seed paper's experiment end to end.")
compensate_app = typer.Typer(no_args_is_help=True, help="Learned residual compensation: fit, predict, correct.")
app.add_typer(reproduce_app, name="reproduce")
app.add_typer(compensate_app, name="compensate")

console = Console()


def _fail(exc: Exception) -> None:
    console.print(f"[bold red]error:[/] {exc}")
    raise typer.Exit(code=2)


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


@app.callback()
def _main() -> None:
    """robocal: calibrate robots and compensate their errors."""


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


class SplitKind(str, Enum):
    none = "none"
    random = "random"
    grouped = "grouped"


@app.command()
def calibrate(
    data: Path = typer.Argument(..., help="CSV/xlsx/parquet of joint values and measurements."),
    robot: str = typer.Option("abb_irb120", help="Catalog robot name (see `robocal robots`)."),
    measurement: Measurement = typer.Option(Measurement.distance, help="distance (draw wire), position (laser tracker), base_position."),
    method: str = typer.Option("lm", help="Optimizer name (see `robocal optimizers`)."),
    out: Path = typer.Option(Path("results/calibrate"), help="Output folder."),
    col: Optional[List[str]] = typer.Option(None, help="Column mapping CANONICAL=FILE_COLUMN; canonical names q1..qn, L, x, y, z, run."),
    angle_unit: str = typer.Option("deg", help="Unit of revolute joint columns in the file: deg or rad."),
    split: SplitKind = typer.Option(SplitKind.random, help="Held-out evaluation: random 80/20, grouped 5-fold by run, or none."),
    session_offsets: bool = typer.Option(False, help="Identify one cable-length offset per run (distance only; needs runs)."),
    run_from: Optional[str] = typer.Option(None, help="Comma-separated joint columns whose consecutive equal values define runs (e.g. q3,q4,q5,q6), when the file has no 'run' column."),
    bounds: Optional[str] = typer.Option(None, help="Search box around nominal: 'box' (the default box), 'MM,DEG' DH half-widths (e.g. 5,2), or omit for unbounded LM."),
    pop_size: int = typer.Option(50, help="Population size (population methods)."),
    max_iter: int = typer.Option(50, help="Iteration budget (population methods)."),
    relinearize: int = typer.Option(0, min=0, help="lm only: rounds of re-testing identifiability at the estimate and freeing parameters that became identifiable (reaches the full least-squares optimum; freed parameters may take implausible values)."),
    seed: int = typer.Option(0, help="Random seed."),
) -> None:
    """Identify a robot's geometry from measurements; print a before/after table and write results."""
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
    try:
        res = run_calibration(
            data, robot=robot, measurement=measurement.value, method=method, out=out, columns=_parse_cols(col),
            angle_unit=angle_unit, split=split.value, session_offsets=session_offsets,
            run_from=run_from.split(",") if run_from else None, seed=seed, progress=True,
            bounds=box, pop_size=pop_size, max_iter=max_iter, relinearize=relinearize,
        )
    except RobocalError as exc:
        _fail(exc)
    console.print(_table(f"{robot} calibration, {measurement.value}, {method} ({res['split']})", res["table"]))
    console.print(f"wrote {out / 'results.json'}, {out / 'dh_calibrated.csv'} and figures in {out}")


@app.command()
def simulate(
    robot: str = typer.Option("abb_irb120", help="Catalog robot name."),
    n: int = typer.Option(300, help="Number of poses."),
    measurement: Measurement = typer.Option(Measurement.position),
    out: Path = typer.Option(Path("results/simulate"), help="Output folder (data.csv and truth.json)."),
    dh_error_mm: float = typer.Option(0.5), dh_error_deg: float = typer.Option(0.2),
    noise_mm: float = typer.Option(0.02), payload_kg: float = typer.Option(0.0),
    seed: int = typer.Option(0),
) -> None:
    """Write a digital-twin dataset (measurements and the truth beside them)."""
    from .simulate import simulate_dataset

    try:
        paths = simulate_dataset(
            robot, n=n, measurement=measurement.value, out_dir=out, dh_error_mm=dh_error_mm,
            dh_error_deg=dh_error_deg, noise_mm=noise_mm, payload_kg=payload_kg, seed=seed,
        )
    except RobocalError as exc:
        _fail(exc)
    console.print(f"wrote {', '.join(str(p) for p in paths)}")


def _reproduce(module: str, out: Path, quick: bool, seed: int, **kw) -> dict:
    import importlib

    mod = importlib.import_module(f".experiments.{module}", __package__)
    try:
        return mod.run(out, quick=quick, seed=seed, progress=True, **kw)
    except RobocalError as exc:
        _fail(exc)


def _print_summary(res: dict, out: Path) -> None:
    md = out / "tables.md"
    if md.exists():
        console.print(md.read_text())
    summ = res.get("summary", {})
    console.print(_table("summary", [{"key": k, "value": v} for k, v in summ.items()], floatfmt=".4g"))
    console.print(f"results: {out / 'results.json'}")


@reproduce_app.command("delta")
def reproduce_delta(out: Path = typer.Option(Path("results/delta")), quick: bool = False, seed: int = 0) -> None:
    """Seed 000: Delta robot angle compensation (IPSO, PSO-GA, exact) and the BP network."""
    _print_summary(_reproduce("delta_psoga_bp", out, quick, seed), out)


@reproduce_app.command("irb120-geometric")
def reproduce_irb120_geometric(out: Path = typer.Option(Path("results/irb120-geometric")), quick: bool = False, seed: int = 0) -> None:
    """Seed 002 stage 1: geometric calibration of the IRB 120 on RobotCali (Tables 3-5, Figure 7)."""
    _print_summary(_reproduce("irb120_geometric", out, quick, seed), out)


@reproduce_app.command("irb120")
def reproduce_irb120(out: Path = typer.Option(Path("results/irb120")), quick: bool = False, seed: int = 0) -> None:
    """Seed 002 full framework: MRBMO geometry, then BP/ResNN/GNN/AMPSO-GNN/GP residuals (Tables 6-7)."""
    _print_summary(_reproduce("irb120_mrbmo_gnn", out, quick, seed), out)


@reproduce_app.command("g3zi")
def reproduce_g3zi(out: Path = typer.Option(Path("results/g3zi")), quick: bool = False, seed: int = 0) -> None:
    """Seed 003: G3Zi hydraulic arm, calibrated-model IK vs BP / SWO-BP / ASWO-BP inverse kinematics (digital twin)."""
    _print_summary(_reproduce("g3zi_aswo_bp", out, quick, seed), out)


@reproduce_app.command("heavy-load")
def reproduce_heavy_load(out: Path = typer.Option(Path("results/heavy-load")), quick: bool = False, seed: int = 0) -> None:
    """Seed 004: heavy6 OOA-DNN error compensation and transfer to a heavier load (digital twin)."""
    _print_summary(_reproduce("heavy_ooa_dnn", out, quick, seed), out)


@reproduce_app.command("twin")
def reproduce_twin(out: Path = typer.Option(Path("results/twin")), n_train: int = 500, n_test: int = 1000, seed: int = 0) -> None:
    """IRB 120 digital twin with payload compliance: geometric + learned compensation and the closed loop."""
    from .experiments.twin_closed_loop import run_twin_compensation
    from .report import write_json_atomic

    try:
        res = run_twin_compensation(n_train=n_train, n_test=n_test, seed=seed)
    except RobocalError as exc:
        _fail(exc)
    write_json_atomic(out / "results.json", res)
    console.print_json(data={k: res[k] for k in ("noise_rmse_mm", "held_out", "closed_loop") if k in res})
    console.print(f"results: {out / 'results.json'}")


@app.command()
def demo(out: Path = typer.Option(Path("results/demo"), help="Output folder."), seed: int = 0) -> None:
    """Two-stage calibration of the bundled RobotCali data (geometric + learned), beside the paper."""
    from .experiments.irb120_mrbmo_gnn import demo as run_demo

    try:
        run_demo(out, seed=seed, console=console)
    except RobocalError as exc:
        _fail(exc)


@compensate_app.command("fit")
def compensate_fit(
    data: Path = typer.Argument(..., help="Table with input columns and residual columns."),
    inputs: str = typer.Option("q1,q2,q3,q4,q5,q6", help="Comma-separated input columns."),
    targets: str = typer.Option("residual", help="Comma-separated residual columns (mm)."),
    model: str = typer.Option("gnn", help="gnn, mlp, resmlp, dnn or gp."),
    angle_unit: str = typer.Option("deg", help="Unit of q* input columns: deg or rad."),
    epochs: int = typer.Option(500), seed: int = typer.Option(0),
    out: Path = typer.Option(Path("results/compensator"), help="Model folder to write."),
) -> None:
    """Fit a residual model and save it."""
    from .calibrate.runner import fit_compensator

    try:
        info = fit_compensator(data, inputs=inputs.split(","), targets=targets.split(","), model=model,
                               angle_unit=angle_unit, epochs=epochs, seed=seed, out=out)
    except RobocalError as exc:
        _fail(exc)
    console.print(f"fitted {model}: train RMSE {info['train_rmse']:.4f} mm; saved to {out}")


@compensate_app.command("predict")
def compensate_predict(
    model_dir: Path = typer.Argument(..., help="Folder written by `robocal compensate fit`."),
    data: Path = typer.Argument(..., help="Table with the same input columns."),
    out: Path = typer.Option(Path("results/predicted.csv")),
    angle_unit: str = typer.Option("deg"),
) -> None:
    """Predict residuals for new inputs and write them as CSV."""
    from .calibrate.runner import predict_compensator

    try:
        predict_compensator(model_dir, data, out=out, angle_unit=angle_unit)
    except RobocalError as exc:
        _fail(exc)
    console.print(f"wrote {out}")


@compensate_app.command("correct")
def compensate_correct(
    model_dir: Path = typer.Argument(..., help="Folder written by `robocal compensate fit` with position residuals (x, y, z)."),
    targets: Path = typer.Argument(..., help="Table of commanded joint values q1..qn (the nominal commands)."),
    robot: str = typer.Option("abb_irb120"),
    calibration: Optional[Path] = typer.Option(None, help="calibration.json from `robocal calibrate` (default: nominal robot)."),
    out: Path = typer.Option(Path("results/corrected.csv")),
    angle_unit: str = typer.Option("deg"),
    tol: float = typer.Option(1e-3, help="Tolerance on the predicted landing error (mm)."),
) -> None:
    """Turn target commands into corrected commands (target minus predicted error, iterated)."""
    from .calibrate.runner import correct_commands

    try:
        info = correct_commands(model_dir, targets, robot=robot, calibration=calibration, out=out,
                                angle_unit=angle_unit, tol=tol)
    except RobocalError as exc:
        _fail(exc)
    console.print(f"wrote {out}; predicted landing error after correction: max {info['max_residual_mm']:.4f} mm")


if __name__ == "__main__":  # pragma: no cover
    app()
