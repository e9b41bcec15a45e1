"""The code stays in pieces a reader can hold (issue 23): no class over 700 lines, no experiment `run` over
120 lines, experiments/ under 3500 lines."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "robocal"


def _nodes():
    for p in sorted(SRC.rglob("*.py")):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for n in ast.walk(tree):
            yield p, n


def test_no_class_over_700_lines():
    big = [(str(p.relative_to(SRC)), n.name, n.end_lineno - n.lineno + 1) for p, n in _nodes()
           if isinstance(n, ast.ClassDef) and n.end_lineno - n.lineno + 1 > 700]
    assert not big, big


def test_experiments_read_as_methods():
    exp = SRC / "experiments"
    long_runs = [(p.name, n.end_lineno - n.lineno + 1) for p, n in _nodes()
                 if p.parent == exp and isinstance(n, ast.FunctionDef) and n.name == "run"
                 and n.end_lineno - n.lineno + 1 > 120]
    assert not long_runs, long_runs
    total = sum(len(p.read_text(encoding="utf-8").splitlines()) for p in exp.glob("*.py"))
    assert total < 3500, total
