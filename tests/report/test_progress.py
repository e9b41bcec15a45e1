"""robocal.report.progress: bars on a terminal only; `robocal calibrate` under a pseudo-terminal and without one."""

from __future__ import annotations

import io
import os
import select
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from robocal.report import progress as prog


@pytest.fixture
def terminal(monkeypatch):
    """Standard error as a terminal, CI unset, bars drawn on a console we can read."""
    monkeypatch.setattr(prog, "_stderr_is_terminal", lambda: True)  # (pytest swaps sys.stderr between phases)
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("ROBOCAL_QUIET", raising=False)
    con = Console(file=io.StringIO(), force_terminal=True, width=100)
    prog.use_console(con)
    prog.set_quiet(False)
    yield con
    prog.use_console(None)
    prog.set_quiet(False)


def test_enabled_only_on_a_terminal_without_ci_or_quiet(terminal, monkeypatch):
    assert prog.progress_enabled() and not prog.progress_enabled(False)
    monkeypatch.setenv("CI", "true")
    assert not prog.progress_enabled()
    monkeypatch.setenv("CI", "false")
    assert prog.progress_enabled()
    prog.set_quiet(True)
    assert not prog.progress_enabled() and prog.is_quiet()
    prog.set_quiet(False)
    monkeypatch.setattr(prog, "_stderr_is_terminal", lambda: False)  # a pipe or a file
    assert not prog.progress_enabled()


def test_nested_bars_share_one_display_and_leave_nothing_running(terminal):
    with prog.progress_bar("outer work", total=2) as outer:
        assert outer.shown
        outer.update(description="outer: step 1 of 2")
        with prog.progress_bar("inner epochs", total=3) as inner:
            for _ in range(3):
                inner.advance()
            assert prog._STATE["depth"] == 2
        outer.advance()
    assert prog._STATE["progress"] is None and prog._STATE["depth"] == 0
    text = terminal.file.getvalue()
    assert "outer: step 1 of 2" in text and "inner epochs" in text
    assert list(prog.track([1, 2, 3], "items")) == [1, 2, 3]


def test_disabled_bars_do_nothing(monkeypatch):
    monkeypatch.setattr(prog, "_stderr_is_terminal", lambda: False)
    assert not prog.progress_enabled()
    with prog.progress_bar("never drawn", total=3) as bar:
        bar.advance()
        bar.update(description="x", completed=2, total=5)
        assert not bar.shown
    assert prog._STATE["progress"] is None
    assert list(prog.track(range(3), "quietly")) == [0, 1, 2]


# ---------------------------------------------------------------------- the command, with and without a terminal
@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    from robocal.robots import get
    from robocal.simulate import make_twin, sample_joints

    tw = make_twin(get("abb_irb120"), noise_mm=0.02, seed=1)
    q = sample_joints(tw.nominal, 60, seed=2, margin=0.1)
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i}" for i in range(1, 7)])
    df[["x", "y", "z"]] = tw.measure(q, seed=3)
    p = tmp_path_factory.mktemp("progress") / "d.csv"
    df.to_csv(p, index=False)
    return p


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "ROBOCAL_QUIET")}
    env.update(TERM="xterm", COLUMNS="120", **extra)
    return env


def _under_pty(args, env) -> tuple[int, str]:
    """Run a command with stdin, stdout and stderr on a pseudo-terminal; all it wrote, decoded."""
    import pty

    master, slave = pty.openpty()
    p = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    out = b""
    while True:
        r, _, _ = select.select([master], [], [], 0.2)
        if r:
            try:
                data = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            out += data
        elif p.poll() is not None:
            break
    p.wait(timeout=120)
    os.close(master)
    return p.returncode, out.decode("utf-8", "replace")


def _calibrate_args(path, out, *extra):
    return [sys.executable, "-m", "robocal.cli", "calibrate", str(path), "--measurement", "position", "--no-report",
            "--out", str(out), *extra]


def test_calibrate_shows_progress_on_a_terminal_and_none_elsewhere(small_file, tmp_path):
    rc, text = _under_pty(_calibrate_args(small_file, tmp_path / "tty"), _env())
    assert rc == 0, text
    assert "calibrating" in text and "final fit on all 60 samples" in text, text  # the bar's lines
    assert "RMSE (mm)" in text  # and the table after it

    p = subprocess.run(_calibrate_args(small_file, tmp_path / "pipe"), env=_env(), capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert "calibrating" not in p.stderr + p.stdout and "\x1b[?25l" not in p.stderr  # no bar, no cursor codes
    assert "RMSE (mm)" in p.stdout

    for args, env in ((_calibrate_args(small_file, tmp_path / "ci"), _env(CI="true")),
                      (_calibrate_args(small_file, tmp_path / "quiet", "--quiet"), _env())):
        rc, text = _under_pty(args, env)
        assert rc == 0, text
        assert "calibrating" not in text and "RMSE (mm)" in text, text
