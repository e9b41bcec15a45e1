"""Start-up time of robocal's commands beside importing NumPy + SciPy's optimizers + pandas (issue 27).

Each command runs as a fresh ``python`` process (the same interpreter as this script), ``--n`` times,
round robin (one run of every command per round, the order rotated each round), after one untimed
warm-up run each (byte-code caches). Medians per command, and each median as a ratio of the
baseline's, ``python -c "import numpy, scipy.optimize, pandas"``, measured in the same rounds: on a
shared, loaded machine only these ratios compare between runs. One more run of each reports which
heavy libraries it loaded (``sys.modules`` at exit).

Target (issue 27): ``robocal --help`` and ``robocal calibrate --help`` within 1.5x of the baseline.

Usage: ``python bench/startup.py [--n 15] [--out bench/out/startup.json]``. Prints a markdown table and
writes JSON. :func:`measure_startup` is the same measurement for other benches (``bench/scale.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "import numpy, scipy.optimize, pandas"
TARGET = 1.5
HEAVY = ("numpy", "scipy", "pandas", "sklearn", "torch", "matplotlib", "dask", "distributed", "optuna", "pydantic",
         "yaml")
#: label -> what runs: ("cli", argv of the robocal command) or ("code", python source)
COMMANDS = {
    "python -c 'import numpy, scipy.optimize, pandas'": ("code", BASELINE),
    "robocal --help": ("cli", ["--help"]),
    "robocal calibrate --help": ("cli", ["calibrate", "--help"]),
    "robocal simulate --help": ("cli", ["simulate", "--help"]),
    "python -c 'import robocal.calibrate'": ("code", "import robocal.calibrate"),
    "python -c 'from robocal.calibrate import GeometricCalibrator'": (
        "code", "from robocal.calibrate import GeometricCalibrator"),
}
WITH_TARGET = ("robocal --help", "robocal calibrate --help")


def _robocal_script() -> str | None:
    """The installed ``robocal`` entry point beside this interpreter (what a user runs), if any."""
    here = Path(sys.executable).parent / "robocal"
    return str(here) if here.exists() else shutil.which("robocal")


def _argv(kind: str, what) -> list[str]:
    if kind == "code":
        return [sys.executable, "-c", what]
    script = _robocal_script()
    return [sys.executable, script, *what] if script else [sys.executable, "-m", "robocal.cli", *what]


def _loaded(kind: str, what) -> list[str]:
    """The heavy libraries the command has in ``sys.modules`` when it ends."""
    if kind == "code":
        run = f"exec({what!r})"
    else:
        script = _robocal_script()
        target = repr(script) if script else "None"
        run = (f"sys.argv = ['robocal', *{list(what)!r}]\n"
               f"try:\n    runpy.run_path({target}, run_name='__main__') if {target} else "
               "runpy.run_module('robocal.cli', run_name='__main__')\nexcept SystemExit:\n    pass")
    code = (f"import sys, runpy, json\n{run}\n"
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]), file=sys.__stderr__)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    try:
        return json.loads(proc.stderr.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return ["?"]


def _time_once(argv: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stderr.decode()[-2000:]}")
    return dt


def _machine() -> dict:
    cpu = None
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="ignore") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), None)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def measure_startup(n: int = 15, commands: dict | None = None) -> dict:
    """Median start-up of each command over ``n`` round-robin runs, and its ratio to the baseline's.

    Returns
    -------
    dict
        ``machine``, ``load_before`` / ``load_after`` (1, 5, 15 minute load averages), ``n``,
        ``baseline`` (its label), ``target`` (1.5) and ``commands``: label -> ``{"argv", "median_s",
        "min_s", "max_s", "times_s", "ratio", "loads"}``, with ``"within_target"`` for the two commands
        the issue sets a target for.
    """
    commands = dict(commands or COMMANDS)
    labels = list(commands)
    argvs = {k: _argv(*commands[k]) for k in labels}
    load_before = os.getloadavg()
    for k in labels:  # warm-up: byte-code caches, page cache
        _time_once(argvs[k])
    times: dict[str, list[float]] = {k: [] for k in labels}
    for r in range(n):
        order = labels[r % len(labels):] + labels[:r % len(labels)]
        for k in order:
            times[k].append(_time_once(argvs[k]))
    load_after = os.getloadavg()
    base = statistics.median(times[labels[0]])
    out = {}
    for k in labels:
        med = statistics.median(times[k])
        row = {"argv": argvs[k][1:], "median_s": round(med, 4), "min_s": round(min(times[k]), 4),
               "max_s": round(max(times[k]), 4), "times_s": [round(t, 4) for t in times[k]],
               "ratio": round(med / base, 3), "loads": _loaded(*commands[k])}
        if k in WITH_TARGET:
            row["within_target"] = bool(med / base <= TARGET)
        out[k] = row
    return {"machine": _machine(), "load_before": [round(x, 2) for x in load_before],
            "load_after": [round(x, 2) for x in load_after], "n": n, "baseline": labels[0], "target": TARGET,
            "commands": out}


def table(res: dict) -> str:
    lines = ["| command | median (s) | min (s) | ratio to baseline | target | heavy modules loaded |",
             "|---|---:|---:|---:|---|---|"]
    for k, row in res["commands"].items():
        tgt = "" if "within_target" not in row else (f"<= {res['target']}x: " + ("yes" if row["within_target"] else "NO"))
        lines.append(f"| `{k}` | {row['median_s']:.3f} | {row['min_s']:.3f} | {row['ratio']:.2f}x | {tgt} | "
                     f"{', '.join(row['loads']) or '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=15, help="timed runs of each command (default 15)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "startup.json")
    args = ap.parse_args(argv)
    res = measure_startup(args.n)
    m = res["machine"]
    print(f"{m['cpu']}, {m['cores']} cores, Python {m['python']}; load average {res['load_before']} before, "
          f"{res['load_after']} after; medians of {res['n']} runs each, round robin\n")
    print(table(res))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out}")
    return 0 if all(r.get("within_target", True) for r in res["commands"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
