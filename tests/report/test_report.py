import json

import numpy as np
import pytest

from robocal.errors import DataError
from robocal.report import (
    error_stats,
    markdown_table,
    per_axis_stats,
    percent_reduction,
    wilcoxon,
    write_json_atomic,
)


def test_error_stats_scalar_and_vector():
    s = error_stats([3.0, -4.0])
    assert s["rmse"] == pytest.approx(np.sqrt(12.5))
    assert s["max"] == 4.0 and s["mean"] == 3.5 and s["n"] == 2
    v = error_stats([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    assert v["rmse"] == pytest.approx(np.sqrt((25 + 1) / 2))
    ax = per_axis_stats(np.array([[1.0, 2.0, 3.0], [-1.0, -2.0, -3.0]]))
    assert ax["y"]["rmse"] == pytest.approx(2.0)
    with pytest.raises(DataError):
        error_stats([])
    with pytest.raises(DataError, match="NaN"):
        error_stats([1.0, np.nan])


def test_percent_reduction():
    assert percent_reduction(2.0, 0.5) == pytest.approx(75.0)
    with pytest.raises(DataError):
        percent_reduction(0.0, 1.0)


def test_wilcoxon_detects_shift_and_handles_ties():
    rng = np.random.default_rng(0)
    a = rng.normal(size=20)
    assert wilcoxon(a + 1.0, a)["p_value"] < 1e-3
    assert wilcoxon(a, a)["p_value"] == 1.0


def test_markdown_table():
    t = markdown_table([{"m": "lm", "rmse": 1.23456}, {"m": "pso", "rmse": float("nan"), "x": 2}])
    lines = t.strip().splitlines()
    assert lines[0] == "| m | rmse | x |"
    assert lines[2] == "| lm | 1.235 | – |"
    assert lines[3] == "| pso | – | 2 |"


def test_write_json_atomic_keeps_old_file_on_failure(tmp_path):
    p = tmp_path / "r.json"
    write_json_atomic(p, {"a": np.float64(1.5), "b": np.arange(3), "c": float("inf")})
    assert json.loads(p.read_text()) == {"a": 1.5, "b": [0, 1, 2], "c": None}
    with pytest.raises(TypeError):
        write_json_atomic(p, {"bad": object()})
    assert json.loads(p.read_text())["a"] == 1.5
    assert [f.name for f in tmp_path.iterdir()] == ["r.json"]


def test_atomic_write_gives_ordinary_file_mode(tmp_path):
    import os

    p = tmp_path / "r.json"
    write_json_atomic(p, {"a": 1})
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask
    os.chmod(p, 0o640)
    write_json_atomic(p, {"a": 2})
    assert p.stat().st_mode & 0o777 == 0o640
