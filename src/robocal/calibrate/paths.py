"""Paths of the calibration file workflows (serial :mod:`.runner` and Delta :mod:`.delta_runner`).

Below both runners, so that either can use them without importing the other.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError
from ..report import check_writable_dir

__all__ = ["registration_paths"]


def registration_paths(calibration, out) -> tuple[Path, Path]:
    """The calibration file to re-register and a checked, writable output folder that is not its folder."""
    p = Path(calibration)
    src = p / "calibration.json" if p.is_dir() else p
    out = Path(out)
    if out.resolve() == src.parent.resolve():
        raise DataError(f"--out {out} is the folder of the calibration being re-registered; write the re-registered "
                        "calibration to a new folder so that the original is kept.")
    check_writable_dir(out)
    return src, out
