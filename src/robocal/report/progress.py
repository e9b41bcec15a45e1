"""Progress bars for long work: drawn on a terminal, absent everywhere else.

One helper for every command that can run longer than a few seconds (calibration folds and
iterations, training epochs, tuning trials, pose planning, registration, fleets). A bar is drawn
(with :mod:`rich`, on standard error, so standard output keeps the tables) only when all hold:

* the caller asked for it (``enabled=True``; the library's ``progress=`` options);
* standard error is a terminal (``sys.stderr.isatty()``): nothing reaches a pipe, a file or a log;
* the environment variable ``CI`` is not set to a true value (``CI=true`` on CI services), nor
  ``ROBOCAL_QUIET``;
* the command was not told to be quiet (``--quiet``: :func:`set_quiet`).

Otherwise :func:`progress_bar` gives a handle whose methods do nothing, so call sites need no
``if``. Bars opened while another is shown become extra lines of the same display (a calibration's
fold bar and its optimizer's iteration bar); each line goes when its ``with`` block ends, and the
whole display when the outermost one ends (nothing is left on the terminal).

Examples
--------
>>> with progress_bar("calibrating", total=3) as bar:
...     for k in range(3):
...         bar.update(description=f"fold {k + 1} of 3")
...         bar.advance()
>>> [k for k in track(range(3), "folds")]
[0, 1, 2]
"""

from __future__ import annotations

import os
import sys
import threading
from contextlib import contextmanager
from typing import Iterable, Iterator

__all__ = ["progress_enabled", "progress_bar", "track", "set_quiet", "is_quiet", "use_console", "NO_PROGRESS"]

_STATE = {"quiet": False, "progress": None, "depth": 0, "console": None}
_LOCK = threading.RLock()


def _env_true(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no", "off")


def set_quiet(quiet: bool) -> None:
    """Switch every progress bar of this process off (``True``, the CLI's ``--quiet``) or back to automatic."""
    _STATE["quiet"] = bool(quiet)


def use_console(console) -> None:
    """Draw the bars on this :class:`rich.console.Console` (one on standard error): the console the caller
    prints its messages and warnings with, so that they appear above the bars instead of through them."""
    _STATE["console"] = console


def is_quiet() -> bool:
    """Whether :func:`set_quiet` switched the bars off."""
    return bool(_STATE["quiet"])


def _stderr_is_terminal() -> bool:
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # replaced or closed stream
        return False


def progress_enabled(requested: bool = True) -> bool:
    """Whether a bar asked for with ``requested`` is drawn: a terminal on standard error, not CI, not quiet."""
    if not requested or _STATE["quiet"] or _env_true("CI") or _env_true("ROBOCAL_QUIET"):
        return False
    return _stderr_is_terminal()


class _Bar:
    """Handle of one bar line: :meth:`advance` and :meth:`update`; does nothing when the bar is off."""

    def __init__(self, progress=None, task=None):
        self._p, self._t = progress, task

    @property
    def shown(self) -> bool:
        """Whether this bar is drawn."""
        return self._p is not None

    def advance(self, n: float = 1) -> None:
        """Count ``n`` more steps done."""
        if self._p is not None:
            self._p.advance(self._t, n)

    def update(self, *, completed: float | None = None, total: float | None = None,
               description: str | None = None) -> None:
        """Set the steps done, the total (None keeps it) or the text in front of the bar."""
        if self._p is not None:
            kw = {k: v for k, v in (("completed", completed), ("total", total), ("description", description))
                  if v is not None}
            self._p.update(self._t, **kw)


_OFF = _Bar()
#: a bar handle that draws nothing (for functions that take an optional bar)
NO_PROGRESS = _OFF


def _new_progress():
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    con = _STATE["console"] if _STATE["console"] is not None else Console(stderr=True)
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=con, transient=True)


@contextmanager
def progress_bar(description: str, total: float | None = None, *, enabled: bool = True) -> Iterator[_Bar]:
    """A progress bar line for the ``with`` block (see the module docstring for when it is drawn).

    Parameters
    ----------
    description : str
        Text in front of the bar (what is being counted, in words).
    total : float, optional
        Number of steps; None draws a bar without an end (work of unknown length).
    enabled : bool
        The caller's wish (a library function's ``progress=`` option); False never draws.

    Yields
    ------
    handle
        With ``advance(n=1)``, ``update(completed=, total=, description=)`` and ``shown``.
    """
    if not progress_enabled(enabled):
        yield _OFF
        return
    with _LOCK:
        if _STATE["progress"] is None:
            _STATE["progress"] = _new_progress()
            _STATE["progress"].start()
        prog = _STATE["progress"]
        _STATE["depth"] += 1
        task = prog.add_task(str(description), total=total)
    try:
        yield _Bar(prog, task)
    finally:
        with _LOCK:
            _STATE["depth"] -= 1
            if _STATE["depth"] <= 0:
                _STATE["progress"], _STATE["depth"] = None, 0
                prog.stop()
            else:
                prog.remove_task(task)


def track(iterable: Iterable, description: str, total: int | None = None, *, enabled: bool = True) -> Iterator:
    """Iterate over ``iterable`` with a progress bar of its items (``total`` defaults to ``len(iterable)``)."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    with progress_bar(description, total=total, enabled=enabled) as bar:
        for item in iterable:
            yield item
            bar.advance()
