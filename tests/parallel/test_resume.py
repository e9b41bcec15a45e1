"""An interrupted sweep (SIGINT) restarted recomputes only the missing tasks and ends as an uninterrupted one."""

import re
import signal
import subprocess
import sys
import time

from _compare import results_text

from robocal.experiments import irb120_geometric

SETTINGS = ["--set", "methods=[pso, mrbmo, lm]", "--set", "grouped_splits=2"]
CFG = irb120_geometric.Config.quick(0).replace(methods=("pso", "mrbmo", "lm"), grouped_splits=2)
N_FITS = 2 * 3 + 2 + 1 + 2 * 2


def _cli(out):
    return [sys.executable, "-c", "from robocal.cli import main; main()", "reproduce", "irb120-geometric", "--quick",
            *SETTINGS, "--out", str(out)]


def _stored(out) -> int:
    return sum(1 for _ in out.glob("tasks/*/*.task.json"))


def test_sigint_then_restart_recomputes_only_missing_tasks(tmp_path):
    ref = tmp_path / "uninterrupted"
    irb120_geometric.run(CFG, ref)
    out = tmp_path / "interrupted"
    with open(tmp_path / "first.log", "wb") as log:
        # a shell that starts the suite in the background ignores SIGINT, and a child would inherit it: restore it
        p = subprocess.Popen(_cli(out), stdout=log, stderr=subprocess.STDOUT,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.time() + 240
        while _stored(out) < 3 and p.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=120)
    text = (tmp_path / "first.log").read_text()
    assert rc == 130, text
    assert "interrupted" in text and not (out / "results.json").exists()
    kept = _stored(out)
    assert 3 <= kept < N_FITS, kept
    assert not list(out.glob("tasks/*/.*.tmp"))  # atomic writes: no half-written task
    r = subprocess.run(_cli(out), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    m = re.search(r"(\d+) of (\d+) fits read back from .*?; (\d+) computed now", r.stderr)
    assert m, r.stderr[-3000:]
    reused, total, computed = map(int, m.groups())
    assert (reused, total, computed) == (kept, N_FITS, N_FITS - kept)
    assert _stored(out) == N_FITS
    assert results_text(out) == results_text(ref)
