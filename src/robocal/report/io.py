"""Atomic writers for results and figures."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "write_json_atomic", "write_text_atomic", "save_figure_atomic", "to_jsonable",
           "check_writable_dir", "check_writable_file", "remove_empty_dirs"]


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, paths and tuples to JSON types; NaN/inf become None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _first_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable_dir(path: str | Path, name: str = "--out", *, create: bool = True) -> list[Path]:
    """Check, before any work starts, that ``path`` can be (or is) a writable folder.

    Parameters
    ----------
    path : str or Path
        Output folder.
    name : str
        How the user gave it (e.g. ``"--out"``), for the message.
    create : bool
        Create the folder (and missing parents) and probe it with a temp file.

    Returns
    -------
    list of Path
        The folders this call created (outermost first), so a caller can remove
        them again if the run is interrupted before writing anything.

    Raises
    ------
    OutputPathError
        A file is in the way, or the folder or a parent is not writable.
    """
    from ..errors import OutputPathError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{name} {str(path)!r} is an existing file, not a folder; pass a folder path "
                              "(it is created if missing) or move the file away.")
    anc = _first_existing(path)
    if not anc.is_dir():
        raise OutputPathError(f"{name} {str(path)!r} cannot be created: {str(anc)!r} is a file, not a folder; "
                              "choose another output path.")
    created: list[Path] = []
    if not create:
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OutputPathError(f"{name} {str(path)!r} is not writable (no permission on {str(anc)!r}); "
                                  "choose a folder you can write to.")
        return created
    missing = []
    p = path.absolute()
    while not p.exists():
        missing.append(p)
        p = p.parent
    try:
        path.mkdir(parents=True, exist_ok=True)
        created = list(reversed(missing))
        fd, tmp = tempfile.mkstemp(prefix=".robocal-write-test.", dir=path)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        remove_empty_dirs(created)
        raise OutputPathError(f"{name} {str(path)!r} is not writable ({exc.strerror or exc}); "
                              "choose a folder you can write to, or fix its permissions.") from None
    return created


def check_writable_file(path: str | Path, name: str = "--out") -> list[Path]:
    """Check that a single output file can be written (its folder is created if missing).

    Returns the folders created, like :func:`check_writable_dir`.

    Raises
    ------
    OutputPathError
        ``path`` is a folder, or its folder cannot be written.
    """
    from ..errors import OutputPathError

    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{name} {str(path)!r} is a folder; pass a file path such as {str(path / 'out.csv')!r}.")
    return check_writable_dir(path.parent if str(path.parent) else Path("."), name=f"{name} {str(path)!r}: its folder")


def remove_empty_dirs(dirs) -> None:
    """Remove the given folders, innermost first, where they are (still) empty."""
    for d in reversed(list(dirs)):
        try:
            Path(d).rmdir()
        except OSError:
            pass


def _target_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write(path: str | Path, write) -> Path:
    """Call ``write(fh)`` on a binary temp file beside ``path``, then rename it over ``path``.

    Nothing the user had at ``path`` is lost if ``write`` fails half-way. The
    file gets the mode an ordinary ``open`` would give it (the umask's, or the
    replaced file's), not the owner-only mode of the temp file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _target_mode(path))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file in the same folder, then rename)."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically; numpy types are converted."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
    return write_text_atomic(path, text + "\n")


def save_figure_atomic(fig, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi, bbox_inches="tight"))
    finally:
        plt.close(fig)
