"""One run per output folder: a manifest of the files a command wrote, checked before the next one writes.

Every robocal command that writes a folder (``calibrate``, ``compensate fit``, ``register``,
``simulate``, ``ik fit``, ``reproduce``, ``fleet``, ``demo``) calls :func:`prepare_output_dir`
before any work and records what it wrote in ``<folder>/.robocal-run.json``::

    {"format": "robocal.run", "version": 1, "command": "calibrate", "status": "complete",
     "started": "2025-...Z", "finished": "2025-...Z", "robocal_version": "0.1.0",
     "options": {...}, "files": ["calibration.json", "held_out.csv", ..., "tasks/"]}

``files`` are the folder's top-level entries the run wrote (a folder it created ends in ``/``).
A folder that holds another run's files (a manifest, or, from before manifests, robocal's output
names such as ``results.json`` or ``held_out.csv``) is refused, naming the folder and the
``--overwrite`` flag; with ``overwrite=True`` exactly those files are removed first, and files
robocal did not write stay. So a folder never mixes two runs, and the report, which reads only the
files the folder's manifest lists (:func:`written_by_run`), never shows an earlier run's data.

A rerun of the same command into its own folder continues it where the command resumes
(``resume_keep``: the stored tasks of ``reproduce`` and ``fleet``, the optuna study of
``compensate fit --tune optuna``): the earlier run's entries matching ``resume_keep`` are kept and
become this run's, the rest of its files are removed (the rerun writes them again).
"""

from __future__ import annotations

import fnmatch
import json
import shutil
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from .io import to_jsonable, write_json_atomic

__all__ = ["MANIFEST_NAME", "ROBOCAL_OUTPUT_NAMES", "OutputRun", "prepare_output_dir", "read_manifest", "run_files",
           "written_by_run", "add_to_manifest"]

#: the manifest's file name in an output folder
MANIFEST_NAME = ".robocal-run.json"
_FORMAT = "robocal.run"
_VERSION = 1

#: names robocal's commands write; in a folder without a manifest (written before manifests existed) they
#: mark an earlier run. Generic names (``data.csv``) count too unless the command reads that very file.
ROBOCAL_OUTPUT_NAMES = frozenset({
    "results.json", "calibration.json", "dh_calibrated.csv", "parameters.csv", "residuals.csv", "held_out.csv",
    "point_errors.png", "report.html", "fit.json", "compensator.pt", "study.db", "data.csv", "data_truth.json",
    "tables.md", "summary.csv", "learned_ik.pt", "cv_predictions.csv",
})


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z")


def _entry_name(entry) -> str | None:
    """The top-level name of a manifest entry (``"tasks/"`` -> ``"tasks"``), or None when it is not one
    (a path with separators, ``..``, the manifest itself): a hand-edited manifest cannot reach outside."""
    if not isinstance(entry, str):
        return None
    name = entry[:-1] if entry.endswith("/") else entry
    if not name or name in (".", "..", MANIFEST_NAME) or "/" in name or "\\" in name or "\0" in name:
        return None
    return name


def _transient(name: str) -> bool:
    """A write in flight (atomic writers' ``.NAME.xxx.tmp``, the writability probe)."""
    return name.startswith(".robocal-write-test.") or (name.startswith(".") and name.endswith(".tmp"))


def _snapshot(folder: Path) -> dict[str, tuple]:
    """Top-level entries of ``folder``: name -> (is_dir, mtime_ns, size)."""
    out = {}
    if not folder.is_dir():
        return out
    for p in folder.iterdir():
        if p.name == MANIFEST_NAME or _transient(p.name):
            continue
        try:
            st = p.lstat()
        except OSError:
            continue
        out[p.name] = (p.is_dir() and not p.is_symlink(), st.st_mtime_ns, st.st_size)
    return out


def read_manifest(folder) -> dict | None:
    """The manifest of ``folder`` (``.robocal-run.json``), or None when there is none or it is unreadable."""
    path = Path(folder) / MANIFEST_NAME
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(obj, dict) or obj.get("format") != _FORMAT or not isinstance(obj.get("files"), list):
        return None
    return obj


def run_files(folder) -> set[str] | None:
    """Top-level names the folder's run wrote (folders without their ``/``), or None without a manifest."""
    m = read_manifest(folder)
    if m is None:
        return None
    return {n for n in map(_entry_name, m["files"]) if n is not None}


def written_by_run(folder, name: str) -> bool:
    """Whether ``folder/name`` is a file the folder's run wrote: it exists and, where the folder has a
    manifest, the manifest lists it (or the folder it lies in). A report reads only such files.

    Parameters
    ----------
    folder : str or Path
    name : str
        A file name, or a relative path (``seed_000/results.json``: its first part is looked up).
    """
    path = Path(folder) / name
    if not path.is_file():
        return False
    listed = run_files(folder)
    return listed is None or Path(name).parts[0] in listed


def add_to_manifest(folder, *names: str) -> None:
    """Add top-level ``names`` (written into ``folder`` after its run, e.g. a regenerated report.html) to
    the folder's manifest; nothing happens without one."""
    m = read_manifest(folder)
    if m is None:
        return
    files = list(m["files"])
    files += [n for n in names if _entry_name(n) is not None and n not in files]
    write_json_atomic(Path(folder) / MANIFEST_NAME, {**m, "files": files})


def _remove(folder: Path, names: Iterable[str]) -> list[str]:
    removed = []
    for entry in names:
        name = _entry_name(entry)
        if name is None:
            continue
        p = folder / name
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
            else:
                continue
        except FileNotFoundError:
            continue
        removed.append(name + ("/" if entry.endswith("/") else ""))
    return removed


def _listing(names: Sequence[str], limit: int = 6) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


class OutputRun:
    """The current run of an output folder (from :func:`prepare_output_dir`): records what it writes.

    Attributes
    ----------
    folder : Path
    command : str
    removed : list of str
        Entries of an earlier run removed before this one (``overwrite`` or a resumed run's rewritten files).
    resumed : bool
        This run continues an earlier run of the same command (see ``resume_keep``).
    """

    def __init__(self, folder: Path, command: str, options: Mapping | None, foreign: dict, carried: Sequence[str],
                 removed: Sequence[str], resumed: bool):
        self.folder, self.command, self.options = Path(folder), command, dict(options or {})
        self._foreign, self._carried = foreign, list(carried)
        self.removed, self.resumed = list(removed), bool(resumed)
        self.started = _now()
        self.closed = False

    def files(self) -> list[str]:
        """Top-level entries this run wrote so far (created folders end in ``/``), sorted."""
        out = set(self._carried)
        for name, (is_dir, mtime, size) in _snapshot(self.folder).items():
            before = self._foreign.get(name)
            if is_dir:
                if before is None:  # a folder the run created; never a foreign folder it wrote into
                    out.add(name + "/")
            elif before is None or before[0] or before[1:] != (mtime, size):
                out.add(name)
        return sorted(out)

    def record(self, status: str = "running") -> Path:
        """Write the manifest with the files written so far (a report written next reads only those)."""
        m = {"format": _FORMAT, "version": _VERSION, "command": self.command, "status": status,
             "started": self.started, **({"finished": _now()} if status != "running" else {}),
             "robocal_version": _version(), "options": to_jsonable(self.options), "resumed": self.resumed,
             "files": self.files()}
        return write_json_atomic(self.folder / MANIFEST_NAME, m)

    def finish(self) -> Path:
        """The run ended well: the manifest, status ``complete``."""
        self.closed = True
        return self.record("complete")

    def abort(self) -> None:
        """The run failed or was interrupted: the manifest says ``incomplete`` and lists what was written (so
        ``--overwrite`` can clear it, and a resumable command can continue it); removed when nothing was."""
        self.closed = True
        if not self.folder.is_dir():
            return
        if self.files():
            self.record("incomplete")
        else:
            try:
                (self.folder / MANIFEST_NAME).unlink()
            except FileNotFoundError:
                pass


def _version() -> str:
    from .. import __version__

    return __version__


def prepare_output_dir(path, command: str, overwrite: bool = False, *, options: Mapping | None = None,
                       keep: Iterable = (), resume_keep: Sequence[str] | None = None, resume_match: Sequence[str] = (),
                       flag: str = "--overwrite", name: str = "--out") -> OutputRun:
    """Make ``path`` the folder of one new run of ``command``, before any work; write its manifest.

    Parameters
    ----------
    path : str or Path
        The output folder (created if missing).
    command : str
        What runs (``"calibrate"``, ``"reproduce irb120"``), recorded in the manifest.
    overwrite : bool
        Remove an earlier run's files first (those its manifest lists; without a manifest, the entries with
        :data:`ROBOCAL_OUTPUT_NAMES`); files robocal did not write stay. False: such a folder is refused.
    options : mapping, optional
        The command's options, recorded in the manifest.
    keep : iterable of path
        Inputs of this run (a measurement file that lies in the folder): never removed, never counted as an
        earlier run's.
    resume_keep : sequence of str, optional
        For a command that resumes: ``fnmatch`` patterns of the entries an earlier run of the same command
        keeps (``"*/"`` every folder, ``"study.db"``); that run's other files are removed (the rerun writes
        them again) and no ``overwrite`` is needed (``overwrite`` removes them all: a fresh start). None: the
        command does not resume.
    resume_match : sequence of str
        Options that must be the same (in ``options`` and the earlier run's manifest) for a rerun to continue
        (``"tune"`` of ``compensate fit``); another value is another run.
    flag, name : str
        How the user spells the overwrite flag and the folder option, for the message.

    Returns
    -------
    OutputRun
        Call its :meth:`~OutputRun.finish` when the run ended well, :meth:`~OutputRun.abort` otherwise.

    Raises
    ------
    OutputPathError
        The folder holds another run's files and ``overwrite`` is False, or a file is in the way.
    """
    from ..errors import OutputPathError

    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(f"{name} {str(folder)!r} is an existing file, not a folder; pass a folder path or move "
                              "the file away.")
    folder.mkdir(parents=True, exist_ok=True)
    here = folder.resolve()
    inputs = set()
    for k in keep:
        try:
            kp = Path(k).resolve()
        except (TypeError, OSError):
            continue
        if kp.parent == here:
            inputs.add(kp.name)
    old = read_manifest(folder)
    present = _snapshot(folder)
    carried: list[str] = []
    removed: list[str] = []
    resumed = False
    if old is not None or (folder / MANIFEST_NAME).exists():
        entries = [] if old is None else [e for e in old["files"] if _entry_name(e) is not None]
        entries = [e for e in entries if _entry_name(e) in present and _entry_name(e) not in inputs]
        if old is None:  # an unreadable manifest: robocal's own file; the known names mark the run
            entries = sorted(n for n in present if n in ROBOCAL_OUTPUT_NAMES and n not in inputs)
        what = "an earlier" if old is None else \
            f"an earlier{'' if old.get('status') == 'complete' else ', unfinished'} `robocal {old.get('command')}`"
        when = "" if old is None else f", started {old.get('started', '?')}"
        same = old is not None and old.get("command") == command and all(
            to_jsonable((options or {}).get(k)) == (old.get("options") or {}).get(k) for k in resume_match)
        if same and resume_keep is not None and not overwrite:
            resumed = True
            carried = [e for e in entries if any(fnmatch.fnmatch(e, pat) for pat in resume_keep)]
            removed = _remove(folder, [e for e in entries if e not in carried])
        elif entries and not overwrite:
            raise OutputPathError(
                f"{name} {str(folder)!r} holds the files of {what} run ({_listing(entries)}{when}); a folder holds "
                f"one run, so that its report never shows another run's data. Pass {flag} to remove that run's files "
                f"first (files robocal did not write stay), or choose another {name} folder.")
        else:
            removed = _remove(folder, entries)
    else:
        legacy = sorted(n for n in present if n in ROBOCAL_OUTPUT_NAMES and n not in inputs)
        if legacy and not overwrite:
            raise OutputPathError(
                f"{name} {str(folder)!r} already holds robocal output of an earlier run ({_listing(legacy)}); a folder "
                f"holds one run, so that its report never shows another run's data. Pass {flag} to remove these "
                f"files first (other files stay), or choose another {name} folder.")
        removed = _remove(folder, legacy)
    run = OutputRun(folder, command, options, _snapshot(folder), carried, removed, resumed)
    run.record("running")
    return run
