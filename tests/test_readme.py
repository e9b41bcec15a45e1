"""The README's tour, run as written: its bash block and its Python snippet.

The bash block of "## A short tour" is extracted and every command runs in a
scratch folder, in order, with ``ROBOCAL_QUICK=1`` (reproduce at their quick
size, capped training epochs), so the README cannot drift from the CLI. The
commands that build on each other run as one chain; each ``reproduce`` line is
its own test so the two CI workers share them.
"""

from __future__ import annotations

import json

import io
import os
import re
import shlex
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _block(lang: str, after: str) -> str:
    text = README.read_text()
    start = text.index(after)
    m = re.search(rf"```{lang}\n(.*?)```", text[start:], re.S)
    assert m, f"no ```{lang} block after {after!r} in README.md"
    return m.group(1)


def tour_commands() -> list[str]:
    """The tour's commands: continuation lines joined, comments dropped."""
    joined = _block("bash", "## A short tour").replace("\\\n", " ")
    cmds = []
    for line in joined.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            cmds.append(" ".join(line.split()))
    return cmds


def _as_clone_top(folder: Path) -> None:
    """Let the scratch folder see the clone's shipped files as the tour does from the clone's top folder."""
    (folder / "src").symlink_to(ROOT / "src", target_is_directory=True)


_PATHLIKE = re.compile(r"(/|\.(csv|xlsx|parquet|urdf|yaml|yml|json|pt)$)")


def _reads_and_writes(cmd: str) -> tuple[list[str], list[str]]:
    """The paths a tour line reads (path-like arguments other than --out) and the --out it writes."""
    argv = shlex.split(cmd)
    reads, writes = [], []
    for i, a in enumerate(argv[1:], start=1):
        if a.startswith("-"):
            continue
        if argv[i - 1] == "--out":
            writes.append(a)
        elif _PATHLIKE.search(a):
            reads.append(a)
    return reads, writes


def _run(cmd: str, cwd: Path) -> subprocess.CompletedProcess:
    argv = shlex.split(cmd)
    assert argv[0] == "robocal", f"tour line does not start with robocal: {cmd!r}"
    env = {**os.environ, "ROBOCAL_QUICK": "1", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "robocal.cli", *argv[1:]], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def _check(cmd: str, p: subprocess.CompletedProcess) -> None:
    assert p.returncode == 0, f"README tour line failed (exit {p.returncode}): {cmd}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    assert "Traceback" not in p.stderr, f"{cmd}: traceback\n{p.stderr[-3000:]}"


_CMDS = tour_commands()
_CHAIN = [c for c in _CMDS if not c.startswith("robocal reproduce")]
_REPRODUCE = [c for c in _CMDS if c.startswith("robocal reproduce") and "--show-config" not in c]
_SHOW = [c for c in _CMDS if c.startswith("robocal reproduce") and "--show-config" in c]


def test_tour_has_the_workflow():
    """The tour shows simulate -> calibrate -> compensate and every reproduce command."""
    from robocal.experiments.base import EXPERIMENTS

    assert any(c.startswith("robocal simulate") for c in _CHAIN)
    assert any("compensate fit cal/residuals.csv" in c for c in _CHAIN)
    assert {c.split()[2] for c in _REPRODUCE} == set(EXPERIMENTS)


def test_readme_says_how_to_run_the_command_after_make_demo():
    text = README.read_text()
    assert ".venv/bin/robocal" in text and "source .venv/bin/activate" in text
    assert text.index(".venv/bin/robocal") < text.index("## A short tour")


def test_tour_reads_only_files_that_ship_or_an_earlier_line_writes():
    """Every file a tour line reads is in the clone (git-tracked) or under the --out of a line before it."""
    tracked = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split())
    written: list[str] = []
    for cmd in _CMDS:
        reads, writes = _reads_and_writes(cmd)
        for r in reads:
            r0 = r.rstrip("/")
            earlier = any(r0 == w or r0.startswith(w + "/") for w in written)
            ships = r0 in tracked or (ROOT / r0).is_file() and not tracked
            assert earlier or ships, f"README tour line reads {r!r}, which neither ships nor an earlier line writes: {cmd}"
        written += [w.rstrip("/") for w in writes]


def test_tour_chain(tmp_path):
    _as_clone_top(tmp_path)
    for cmd in _CHAIN:
        p = _run(cmd, tmp_path)
        _check(cmd, p)
    # what the commands said they wrote is there
    for f in ["sim/data.csv", "sim/data_truth.json", "cal/calibration.json", "cal/residuals.csv", "cal/parameters.csv",
              "model/compensator.pt", "predicted.csv", "corrected.csv", "cal_wire/results.json", "ur10.urdf",
              "ur10_calibrated.urdf", "cal_urdf/calibration.json", "cal_moved/calibration.json"]:
        assert (tmp_path / f).is_file(), f"the tour did not write {f}"
    # the files per case, as the README lists them: DH model with a split / general chain / --split none
    always = {"calibration.json", "parameters.csv", "residuals.csv", "point_errors.png", "results.json", "report.html",
              "stages.json"}
    for folder, extra in (("cal", {"dh_calibrated.csv", "held_out.csv"}), ("cal_urdf", {"held_out.csv"}),
                          ("cal_check", set()), ("cal_wire", {"dh_calibrated.csv", "held_out.csv"})):
        names = {p.name for p in (tmp_path / folder).iterdir() if not p.name.startswith(".")}
        res = json.loads((tmp_path / folder / "results.json").read_text())
        learned = {"learned_stage.pt"} if set(res["stages"]) & {"residual", "compensator"} else set()
        assert names == always | extra | learned, (folder, sorted(names))
    assert "nominal kinematic chain" in (tmp_path / "ur10.urdf").read_text()  # robot-file writes the catalog model
    # the exported URDF, loaded back as the nominal robot, already explains the data: its "nominal" is calibrated

    cal_urdf = json.loads((tmp_path / "cal_urdf" / "results.json").read_text())
    check = json.loads((tmp_path / "cal_check" / "results.json").read_text())
    assert check["held_out"]["nominal"]["rmse"] < 1.2 * cal_urdf["held_out"]["calibrated"]["rmse"] + 0.005
    assert cal_urdf["held_out"]["nominal"]["rmse"] > 10 * cal_urdf["held_out"]["calibrated"]["rmse"]
    assert (tmp_path / "ur10_kinematics.yaml").read_text().count("yaw:") == 6
    pred = pd.read_csv(tmp_path / "predicted.csv")
    assert [c for c in pred.columns[:6]] == [f"q{i}" for i in range(1, 7)]
    assert {"residual_x_pred", "residual_y_pred", "residual_z_pred"} <= set(pred.columns)


@pytest.mark.parametrize("cmd", _REPRODUCE, ids=[c.split()[2] for c in _REPRODUCE])
def test_tour_reproduce(cmd, tmp_path):
    p = _run(cmd, tmp_path)
    _check(cmd, p)
    out = tmp_path / shlex.split(cmd)[shlex.split(cmd).index("--out") + 1]
    assert (out / "results.json").is_file() and (out / "tables.md").is_file()
    assert list(out.glob("*.png")), f"{cmd} wrote no figure"


@pytest.mark.parametrize("cmd", _SHOW)
def test_tour_show_config(cmd, tmp_path):
    p = _run(cmd, tmp_path)
    _check(cmd, p)
    name, value = shlex.split(cmd)[shlex.split(cmd).index("--set") + 1].split("=")
    assert any(name in line and value in line for line in p.stdout.splitlines()), p.stdout


def test_python_snippet_runs_and_fits_plausibly():
    code = _block("python", "From Python:")
    buf = io.StringIO()
    ns: dict = {}
    with redirect_stdout(buf):
        exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own snippet
    lines = buf.getvalue().strip().splitlines()
    score, implausible, full = float(lines[0]), lines[1], float(lines[2])
    assert implausible == "[]", f"README snippet fits an implausible geometry: {implausible}"
    assert ns["geo"].implausible_ == []
    assert abs(score - (-1.95)) < 0.05, f"README says about -1.95, the snippet printed {score}"
    assert abs(full - 0.33) < 0.05, f"README says about 0.33 mm, the snippet printed {full}"
