"""Compare results.json files apart from wall-time fields (which depend on the machine and the executor)."""

import json
import re
from pathlib import Path

_TIME = re.compile(r"(^|_)time(_s)?$|time \(s\)$|^timings_s$|_time_s$|^seed_time_s$")


def strip_times(obj):
    """``obj`` without the entries whose key names a wall time (``time_s``, ``*_time_s``, ``time (s)``,
    ``timings_s``)."""
    if isinstance(obj, dict):
        return {k: strip_times(v) for k, v in obj.items() if not _TIME.search(str(k))}
    if isinstance(obj, list):
        return [strip_times(v) for v in obj]
    return obj


def results_text(folder) -> str:
    """``folder/results.json`` without wall times, as canonical JSON text (byte comparison)."""
    doc = json.loads((Path(folder) / "results.json").read_text())
    return json.dumps(strip_times(doc), indent=1)


def n_time_fields(obj) -> int:
    """How many wall-time entries :func:`strip_times` removes (so a test can say it removed only those)."""
    if isinstance(obj, dict):
        return sum((1 if _TIME.search(str(k)) else n_time_fields(v)) for k, v in obj.items())
    if isinstance(obj, list):
        return sum(n_time_fields(v) for v in obj)
    return 0
