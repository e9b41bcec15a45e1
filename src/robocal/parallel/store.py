"""A resumable task store: one file per completed task, keyed by the task, in the output folder.

A sweep (an experiment's cases, a seed sweep, a fleet) stores each task's
result as soon as it arrives, atomically (:func:`robocal.report.atomic_write`),
so an interrupted sweep (Ctrl-C, a lost machine, a killed job) keeps every
task that finished and a restart recomputes only what is missing. Files are
the JSON of :mod:`robocal.parallel.codec`: readable, and never executed.

Layout: ``<folder>/<slug>-<hash>.task.json`` per task key, where the slug is the
key made file-safe and the hash (12 hex digits of SHA-256) keeps distinct
keys apart. Each file holds ``{"format", "key", "result"}``.

A store belongs to one configuration: :func:`sweep_store` puts it under
``<out>/tasks/<name>-<fingerprint>`` where the fingerprint hashes the
configuration (and robocal's version), so a changed configuration never
reuses another's results.
"""

from __future__ import annotations

import hashlib
import json
import re
import warnings
from pathlib import Path
from typing import Any, Iterator

from .. import __version__
from ..report import write_text_atomic
from . import codec

__all__ = ["TaskStore", "sweep_store", "fingerprint"]

_FORMAT = 1


def _digest(text: str, n: int = 12) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


def fingerprint(obj: Any) -> str:
    """12 hex digits identifying ``obj`` (a configuration dict) and the robocal version."""
    text = json.dumps(codec.encode(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return _digest(f"{__version__}|{text}")


class TaskStore:
    """Completed task results in a folder, one atomic JSON file per task key.

    Parameters
    ----------
    folder : str or Path
        Where the files live (created on the first :meth:`put`).

    Attributes
    ----------
    reused : int
        Tasks whose stored result a sweep used instead of computing them (counted by
        :func:`robocal.parallel.run_tasks`).
    computed : int
        Tasks computed and stored through this object.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.reused = 0
        self.computed = 0

    def __repr__(self) -> str:
        return f"TaskStore({str(self.folder)!r})"

    def path(self, key: str) -> Path:
        """The file of task ``key``."""
        slug = re.sub(r"[^A-Za-z0-9_.=+-]+", "_", key).strip("._")[:80] or "task"
        return self.folder / f"{slug}-{_digest(key)}.task.json"

    def __contains__(self, key: str) -> bool:
        return self.path(key).is_file()

    def get_payload(self, key: str) -> bytes | None:
        """The stored result of ``key`` as :func:`robocal.parallel.codec.dumps` bytes, or None when absent.

        A file that cannot be read back (damaged by hand, another key) is reported with a warning and
        treated as missing, so the task is computed again.
        """
        p = self.path(key)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            warnings.warn(f"stored task {key!r} ({p}) cannot be read ({e}); it is computed again.", stacklevel=2)
            return None
        if not isinstance(doc, dict) or doc.get("key") != key or doc.get("format") != _FORMAT:
            warnings.warn(f"stored task file {p} does not hold task {key!r} in format {_FORMAT}; it is computed again.",
                          stacklevel=2)
            return None
        return json.dumps(doc["result"], separators=(",", ":"), allow_nan=True).encode("utf-8")

    def get(self, key: str, default=None):
        """The stored result of ``key`` (decoded), or ``default``."""
        payload = self.get_payload(key)
        return default if payload is None else codec.loads(payload)

    def put(self, key: str, payload: bytes) -> Path:
        """Store ``payload`` (:func:`robocal.parallel.codec.dumps` bytes) as the result of ``key``, atomically."""
        text = '{"format":%d,"key":%s,"result":%s}\n' % (_FORMAT, json.dumps(key), payload.decode("utf-8"))
        return write_text_atomic(self.path(key), text)

    def keys(self) -> Iterator[str]:
        """Keys of every stored task (in file-name order)."""
        if not self.folder.is_dir():
            return iter(())
        out = []
        for p in sorted(self.folder.glob("*.task.json")):
            try:
                out.append(json.loads(p.read_text(encoding="utf-8"))["key"])
            except (OSError, ValueError, KeyError, TypeError):
                continue
        return iter(out)

    def __len__(self) -> int:
        return sum(1 for _ in self.keys())

    def clear(self) -> int:
        """Remove every stored task; returns how many files were removed."""
        n = 0
        if self.folder.is_dir():
            for p in self.folder.glob("*.task.json"):
                p.unlink(missing_ok=True)
                n += 1
        return n


def sweep_store(out_dir, name: str, config: Any) -> TaskStore:
    """The :class:`TaskStore` of sweep ``name`` run with ``config`` (a dict) in output folder ``out_dir``:
    ``<out_dir>/tasks/<name>-<fingerprint(config)>``; a ``sweep.json`` beside the tasks records what it is."""
    fp = fingerprint({"name": name, "config": config})
    store = TaskStore(Path(out_dir) / "tasks" / f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', name)}-{fp}")
    info = store.folder / "sweep.json"
    if not info.exists():
        write_text_atomic(info, json.dumps({"name": name, "fingerprint": fp, "robocal_version": __version__,
                                            "config": codec.encode(config)}, indent=1, allow_nan=True) + "\n")
    return store
