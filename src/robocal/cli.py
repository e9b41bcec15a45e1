"""robocal command-line interface (typer): thin; parses, calls the API, prints with rich."""

from __future__ import annotations

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help="robocal: calibrate robots and compensate their errors.")


@app.callback()
def _main() -> None:
    """robocal: calibrate robots and compensate their errors."""


@app.command()
def version() -> None:
    """Print the installed robocal version."""
    from . import __version__

    typer.echo(__version__)


if __name__ == "__main__":  # pragma: no cover
    app()
