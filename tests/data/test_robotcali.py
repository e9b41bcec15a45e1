import numpy as np
import pandas as pd
import pytest

from robocal.data import grouped_kfold, load_robotcali, protocol_cases, random_split, read_table, runs_from_joints
from robocal.errors import DataError


def test_load_shapes_units_and_runs():
    d = load_robotcali()
    assert len(d) == 1042
    assert d.q.shape == (1042, 6) and d.L.shape == (1042,) and d.xyz.shape == (1042, 3)
    # degrees converted once: the file's first q1 is -74.5 deg
    assert d.q[0, 0] == pytest.approx(np.deg2rad(-74.5))
    assert np.abs(d.q).max() < np.pi
    assert d.run.max() + 1 == 51
    assert np.all(np.diff(d.run) >= 0)


def test_bundled_copy_matches_shared_xlsx(shared_dir):
    raw = pd.read_excel(shared_dir / "data" / "robotcali" / "RobotCali-new.xlsx", sheet_name="Sheet1")
    d = load_robotcali()
    np.testing.assert_allclose(np.rad2deg(d.q), raw[[f"q{i}" for i in range(1, 7)]].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(d.L, raw["L"].to_numpy(), atol=1e-9)


def test_runs_from_joints_tolerates_display_jitter():
    q = np.deg2rad(np.array([[0, 0, 10, 20, 30, 40], [1, 0, 10.1, 20, 30, 40], [2, 0, 12, 20, 30, 40]]))
    np.testing.assert_array_equal(runs_from_joints(q), [0, 0, 1])


def test_splits_are_seeded_disjoint_and_grouped():
    d = load_robotcali()
    tr, te = random_split(len(d), seed=3)
    tr2, te2 = random_split(len(d), seed=3)
    np.testing.assert_array_equal(te, te2)
    assert np.intersect1d(tr, te).size == 0 and tr.size + te.size == len(d)
    folds = grouped_kfold(d.run, n_splits=5, seed=0)
    assert len(folds) == 5
    for tr, te in folds:
        assert np.intersect1d(d.run[tr], d.run[te]).size == 0
    assert np.sort(np.concatenate([te for _, te in folds])).tolist() == list(range(len(d)))


def test_protocol_cases():
    cases = protocol_cases(1042, n_cases=10, size=200, seed=1)
    assert len(cases) == 10
    for tr, te in cases:
        assert tr.size == 160 and te.size == 40 and np.intersect1d(tr, te).size == 0
    again = protocol_cases(1042, n_cases=10, size=200, seed=1)
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(cases, again))
    assert not np.array_equal(cases[0][1], cases[1][1])
    with pytest.raises(DataError, match="exceeds"):
        protocol_cases(100, size=200)


def test_grouped_kfold_needs_enough_groups():
    with pytest.raises(DataError, match="groups"):
        grouped_kfold([0, 0, 1, 1], n_splits=5)


def test_read_table_mapping_units_and_errors(tmp_path):
    p = tmp_path / "m.csv"
    pd.DataFrame({"J1": [10.0, 20.0], "J2": [0.0, 90.0], "wire": [500.0, 501.0]}).to_csv(p, index=False)
    df = read_table(p, columns={"q1": "J1", "q2": "J2", "L": "wire"}, required=["L"], angle_columns=["q1", "q2"])
    assert df["q2"].iloc[1] == pytest.approx(np.pi / 2)
    assert "rad" in df.attrs["units"]["q1"]
    with pytest.raises(DataError, match=r"not found; the file has \['J1', 'J2', 'wire'\]"):
        read_table(p, columns={"q1": "Joint1"})
    with pytest.raises(DataError, match="required column"):
        read_table(p, required=["L"])
    pd.DataFrame({"q1": [1.0, np.nan, np.nan], "L": [1.0, 2.0, 3.0]}).to_csv(p, index=False)
    # 1-based file lines (line 1 is the header): data rows 1, 2 are lines 3, 4
    with pytest.raises(DataError, match=r"column 'q1' has 2 at file line\(s\) 3, 4 \(file line 1 is the header\)"):
        read_table(p, angle_columns=["q1"], unit_check=False)
    pd.DataFrame({"q1": ["1.0", "abc"], "L": [1.0, 2.0]}).to_csv(p, index=False)
    with pytest.raises(DataError, match=r"non-numeric values in column 'q1' at file line\(s\) 3 "):
        read_table(p, angle_columns=["q1"], unit_check=False)
    with pytest.raises(DataError, match="unknown file type"):
        read_table(tmp_path / "m.json")
    with pytest.raises(DataError, match="no such file"):
        read_table(tmp_path / "absent.csv")
