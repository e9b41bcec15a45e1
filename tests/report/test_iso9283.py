"""ISO 9283 pose accuracy AP, repeatability RP, distance accuracy AD and repeatability RD.

Known answers worked out on paper, a digital twin with repeated poses checked against a direct
numpy computation of the standard's formulas (written here independently of the library), the
file workflow and command, and bad input.
"""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.calibrate.runner import run_iso9283
from robocal.cli import app
from robocal.errors import DataError, ShapeError
from robocal.report import iso9283, iso9283_distance

cli = CliRunner()

def _same_row(a, b, rel=1e-9):
    """Rows equal: labels and counts exactly, figures to ``rel``."""
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(b[k], float):
            assert a[k] == pytest.approx(b[k], rel=rel, abs=1e-12), k
        else:
            assert a[k] == b[k], k


OCTAHEDRON = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


# ------------------------------------------------------------------ known answers
def test_regular_octahedron_around_offset_barycentre():
    """Repeats at the vertices of a regular octahedron of radius r around x_c + offset:
    barycentre = x_c + offset, AP = |offset|, every l_j = r so S_l = 0 and RP = r."""
    xc = np.array([500.0, -200.0, 300.0])
    offset = np.array([0.3, -0.4, 1.2])  # |offset| = 1.3
    r = 0.05
    att = xc + offset + r * OCTAHEDRON
    res = iso9283(np.tile(xc, (6, 1)), att, ["P1"] * 6)
    row = res["poses"][0]
    assert row["pose"] == "P1" and row["n"] == 6
    assert row["AP_p_mm"] == pytest.approx(1.3, abs=1e-12)
    assert [row["AP_x_mm"], row["AP_y_mm"], row["AP_z_mm"]] == pytest.approx([0.3, -0.4, 1.2], abs=1e-12)
    assert [row["x_bar_mm"], row["y_bar_mm"], row["z_bar_mm"]] == pytest.approx(xc + offset, abs=1e-12)
    assert row["l_bar_mm"] == pytest.approx(r, abs=1e-12)
    assert row["S_l_mm"] == pytest.approx(0.0, abs=1e-12)
    assert row["RP_l_mm"] == pytest.approx(r, abs=1e-12)
    assert res["standard"] == "ISO 9283:1998" and res["units"]["length"] == "mm"


def test_unequal_distances_give_the_3_sigma_term():
    """Four repeats at (+-1, 0, 0) and (0, +-3, 0) around the barycentre: l = 1, 1, 3, 3,
    l_bar = 2, S_l = sqrt(4 * 1^2 / 3) = 2 / sqrt(3), RP = 2 + 6 / sqrt(3) = 2 + 2 sqrt(3)."""
    xc = np.array([10.0, 20.0, 30.0])
    bar = xc + [0.0, 0.0, -2.0]
    att = bar + np.array([[1.0, 0, 0], [-1, 0, 0], [0, 3, 0], [0, -3, 0]])
    row = iso9283(np.tile(xc, (4, 1)), att, [7, 7, 7, 7])["poses"][0]
    assert row["pose"] == 7
    assert row["AP_p_mm"] == pytest.approx(2.0) and row["AP_z_mm"] == pytest.approx(-2.0)
    assert row["l_bar_mm"] == pytest.approx(2.0)
    assert row["S_l_mm"] == pytest.approx(2.0 / np.sqrt(3.0))
    assert row["RP_l_mm"] == pytest.approx(2.0 + 2.0 * np.sqrt(3.0))


def test_per_pose_rows_and_overall_max():
    """Two poses in interleaved order (cycle by cycle): rows keep first-appearance order; overall max names the pose."""
    c1, c2 = np.zeros(3), np.array([100.0, 0, 0])
    a1 = c1 + [0, 0, 2.0] + 0.1 * OCTAHEDRON       # AP 2, RP 0.1
    a2 = c2 + [0.5, 0, 0] + 0.4 * OCTAHEDRON       # AP 0.5, RP 0.4
    cmd = np.empty((12, 3))
    att = np.empty((12, 3))
    cmd[0::2], cmd[1::2] = c2, c1
    att[0::2], att[1::2] = a2, a1
    labels = ["B", "A"] * 6
    res = iso9283(cmd, att, labels, distance_pairs="none")
    assert [r["pose"] for r in res["poses"]] == ["B", "A"]
    assert res["n_poses"] == 2 and res["n_samples"] == 12
    ov = res["overall"]
    assert ov["AP_p_max_mm"] == pytest.approx(2.0) and ov["AP_p_max_pose"] == "A"
    assert ov["AP_p_mean_mm"] == pytest.approx(1.25)
    assert ov["RP_l_max_mm"] == pytest.approx(0.4) and ov["RP_l_max_pose"] == "B"
    assert ov["RP_l_mean_mm"] == pytest.approx(0.25)
    assert ov["AP_x_max_abs_mm"] == pytest.approx(0.5) and ov["AP_z_max_abs_mm"] == pytest.approx(2.0)
    assert res["distance"]["pairs"] == []


def test_orientation_accuracy_and_repeatability_with_wrap():
    """Angle deviations +d + e, +d - e (twice each): AP_a = d, S_a = sqrt(4 e^2 / 3), RP_a = 3 S_a.
    The c angle is commanded at 179.9 deg and attained across +-180: the difference wraps."""
    d, e = np.deg2rad(0.02), np.deg2rad(0.1)
    ac = np.deg2rad([10.0, -5.0, 179.9])
    dev = np.array([d + e, d - e, d + e, d - e])
    att_ang = ac + np.column_stack([dev, -dev, dev])
    att_ang[:, 2] = (att_ang[:, 2] + np.pi) % (2 * np.pi) - np.pi  # 180.02 deg etc. written as -179.98
    assert np.any(att_ang[:, 2] < 0)
    pos = np.array([1.0, 2.0, 3.0])
    cmd = np.tile(np.r_[pos, ac], (4, 1))
    att = np.column_stack([np.tile(pos, (4, 1)), att_ang])
    res = iso9283(cmd, att, ["P"] * 4)
    row = res["poses"][0]
    assert res["orientation"] and res["units"]["angle"] == "deg"
    assert row["AP_a_deg"] == pytest.approx(0.02, abs=1e-9)
    assert row["AP_b_deg"] == pytest.approx(-0.02, abs=1e-9)
    assert row["AP_c_deg"] == pytest.approx(0.02, abs=1e-9)
    s = np.sqrt(4 * 0.1**2 / 3)
    for k in "abc":
        assert row[f"S_{k}_deg"] == pytest.approx(s, rel=1e-9)
        assert row[f"RP_{k}_deg"] == pytest.approx(3 * s, rel=1e-9)
    assert row["AP_p_mm"] == pytest.approx(0.0, abs=1e-12) and row["RP_l_mm"] == pytest.approx(0.0, abs=1e-12)
    assert res["overall"]["RP_c_max_deg"] == pytest.approx(3 * s, rel=1e-9)


def test_distance_accuracy_and_repeatability_known_answer():
    """P1 commanded (0,0,0), P2 (100,0,0), D_c = 100. P1 attained at (0,0,0); P2 at x = 100.1, 99.9, 100.3
    with y = +3, -3, +3: D_j = sqrt(x^2 + 9); AD_x = mean|x| - 100 = 0.1, RD_x = 3 * 0.2 = 0.6;
    AD_y = mean|y_1j - y_2j| - |0| = 3 (the standard takes absolute coordinate differences), RD_y = 0."""
    x2 = np.array([100.1, 99.9, 100.3])
    y2 = np.array([3.0, -3.0, 3.0])
    cmd = np.array([[0, 0, 0.0]] * 3 + [[100.0, 0, 0]] * 3)
    att = np.vstack([np.zeros((3, 3)), np.column_stack([x2, y2, np.zeros(3)])])
    res = iso9283(cmd, att, ["P1"] * 3 + ["P2"] * 3)
    (row,) = res["distance"]["pairs"]
    dj = np.sqrt(x2**2 + 9.0)
    assert row["pose_1"] == "P1" and row["pose_2"] == "P2" and row["n"] == 3
    assert row["D_c_mm"] == pytest.approx(100.0)
    assert row["D_bar_mm"] == pytest.approx(dj.mean())
    assert row["AD_p_mm"] == pytest.approx(dj.mean() - 100.0)
    assert row["AD_x_mm"] == pytest.approx(0.1) and row["RD_x_mm"] == pytest.approx(0.6)
    assert row["AD_y_mm"] == pytest.approx(3.0) and row["RD_y_mm"] == pytest.approx(0.0, abs=1e-12)
    assert row["AD_z_mm"] == pytest.approx(0.0) and row["RD_z_mm"] == pytest.approx(0.0)
    assert row["RD_p_mm"] == pytest.approx(3 * np.std(dj, ddof=1))
    assert res["distance"]["overall"]["AD_p_max_pair"] == ["P1", "P2"]
    # the same through iso9283_distance
    alone = iso9283_distance(cmd, att, ["P1"] * 3 + ["P2"] * 3)
    assert alone["pairs"] == res["distance"]["pairs"]


def test_distance_pairs_by_cycle_label_ignore_row_order():
    rng = np.random.default_rng(4)
    cmd = np.array([[0, 0, 0.0]] * 5 + [[50.0, 20, 0]] * 5)
    att = cmd + rng.normal(0, 0.1, cmd.shape)
    ids = ["A"] * 5 + ["B"] * 5
    cyc = list(range(5)) * 2
    ref = iso9283(cmd, att, ids, cycles=cyc)["distance"]["pairs"]
    perm = rng.permutation(10)
    got = iso9283(cmd[perm], att[perm], [ids[i] for i in perm], cycles=[cyc[i] for i in perm])
    assert {r["pose"] for r in got["poses"]} == {"A", "B"}
    row = got["distance"]["pairs"][0]
    if row["pose_1"] == "B":  # first-appearance order may swap the pair; distance is symmetric
        row = {**row, "pose_1": "A", "pose_2": "B"}
    _same_row(row, ref[0], rel=1e-12)
    # without the labels the shuffled rows pair other cycles, so RD changes (the labels matter)
    unl = iso9283(cmd[perm], att[perm], [ids[i] for i in perm])["distance"]["pairs"][0]
    assert unl["RD_p_mm"] != pytest.approx(ref[0]["RD_p_mm"])


def test_distance_modes_and_skipped_pairs():
    cmd = np.array([[0, 0, 0.0]] * 3 + [[10.0, 0, 0]] * 3 + [[0, 10.0, 0]] * 4)
    att = cmd + np.random.default_rng(0).normal(0, 0.01, cmd.shape)
    ids = ["A"] * 3 + ["B"] * 3 + ["C"] * 4
    cons = iso9283(cmd, att, ids)["distance"]
    assert [(r["pose_1"], r["pose_2"]) for r in cons["pairs"]] == [("A", "B")]
    assert [(s["pose_1"], s["pose_2"]) for s in cons["skipped"]] == [("B", "C")]
    assert "same number of repeats" in cons["skipped"][0]["reason"]
    allp = iso9283(cmd, att, ids, distance_pairs="all")["distance"]
    assert len(allp["pairs"]) == 1 and len(allp["skipped"]) == 2
    named = iso9283(cmd, att, ids, distance_pairs=[("B", "A")])["distance"]["pairs"]
    assert [(r["pose_1"], r["pose_2"]) for r in named] == [("B", "A")]
    with pytest.raises(DataError, match=r"\('A', 'C'\).*same number of repeats"):
        iso9283(cmd, att, ids, distance_pairs=[("A", "C")])
    with pytest.raises(DataError, match="no pose labelled 'Z'"):
        iso9283(cmd, att, ids, distance_pairs=[("A", "Z")])
    with pytest.raises(DataError, match="consecutive"):
        iso9283(cmd, att, ids, distance_pairs="nearest")


# ------------------------------------------------------------------ twin with repeated poses
def _twin_repeats(n_poses=8, n_cycles=30, noise_mm=0.05, seed=0):
    """A twin data set: IRB 120 with geometric errors, each commanded pose measured once per cycle.

    Returns commanded (K n, 3), attained (K n, 3), pose ids (K n,), cycle labels (K n,), the
    noise-free attained positions of the K poses (K, 3) and the commanded ones (K, 3).
    """
    from robocal.simulate import make_twin, sample_joints

    twin = make_twin("abb_irb120", measurement="base_position", noise_mm=noise_mm, seed=seed)
    q = sample_joints(twin.nominal, n_poses, margin=0.1, seed=seed + 1)  # joint 6 stays within 2 pi
    q_all = np.tile(q, (n_cycles, 1))  # cycle j visits pose 0, 1, ..., K-1
    cmd_k = twin.nominal.position(q)
    commanded = np.tile(cmd_k, (n_cycles, 1))
    attained = twin.measure(q_all, seed=seed + 2)
    ids = np.tile([f"P{k + 1}" for k in range(n_poses)], n_cycles)
    cycles = np.repeat(np.arange(n_cycles), n_poses)
    return commanded, attained, ids, cycles, twin.true_values(q), cmd_k


def _direct_iso9283(commanded, attained, n_poses, n_cycles):
    """The standard's formulas written straight from the text, on arrays ordered cycle by cycle."""
    X = attained.reshape(n_cycles, n_poses, 3)
    C = commanded.reshape(n_cycles, n_poses, 3)[0]
    out = []
    for k in range(n_poses):
        x, y, z = X[:, k, 0], X[:, k, 1], X[:, k, 2]
        xb, yb, zb = x.sum() / n_cycles, y.sum() / n_cycles, z.sum() / n_cycles
        ap = np.sqrt((xb - C[k, 0]) ** 2 + (yb - C[k, 1]) ** 2 + (zb - C[k, 2]) ** 2)
        lj = np.sqrt((x - xb) ** 2 + (y - yb) ** 2 + (z - zb) ** 2)
        lb = lj.sum() / n_cycles
        sl = np.sqrt(((lj - lb) ** 2).sum() / (n_cycles - 1))
        out.append({"AP_p_mm": ap, "AP_x_mm": xb - C[k, 0], "AP_y_mm": yb - C[k, 1], "AP_z_mm": zb - C[k, 2],
                    "l_bar_mm": lb, "S_l_mm": sl, "RP_l_mm": lb + 3 * sl})
    dist = []
    for k in range(n_poses - 1):
        p1, p2 = X[:, k], X[:, k + 1]
        dc = np.sqrt(((C[k] - C[k + 1]) ** 2).sum())
        dj = np.sqrt(((p1 - p2) ** 2).sum(axis=1))
        db = dj.sum() / n_cycles
        sd = np.sqrt(((dj - db) ** 2).sum() / (n_cycles - 1))
        dx = np.abs(p1[:, 0] - p2[:, 0])
        dist.append({"D_c_mm": dc, "AD_p_mm": db - dc, "RD_p_mm": 3 * sd,
                     "AD_x_mm": dx.mean() - abs(C[k, 0] - C[k + 1, 0]),
                     "RD_x_mm": 3 * np.sqrt(((dx - dx.mean()) ** 2).sum() / (n_cycles - 1))})
    return out, dist


def test_twin_matches_direct_computation_of_the_standard():
    K, n, sigma = 8, 30, 0.05
    cmd, att, ids, cyc, true_k, cmd_k = _twin_repeats(K, n, sigma, seed=3)
    res = iso9283(cmd, att, ids)
    ref, ref_d = _direct_iso9283(cmd, att, K, n)
    assert [r["pose"] for r in res["poses"]] == [f"P{k + 1}" for k in range(K)]
    for row, exp in zip(res["poses"], ref):
        assert row["n"] == n
        for key, v in exp.items():
            assert row[key] == pytest.approx(v, rel=1e-10, abs=1e-12), key
    assert res["overall"]["AP_p_max_mm"] == pytest.approx(max(r["AP_p_mm"] for r in ref), rel=1e-12)
    assert res["overall"]["RP_l_max_mm"] == pytest.approx(max(r["RP_l_mm"] for r in ref), rel=1e-12)
    assert len(res["distance"]["pairs"]) == K - 1
    for row, exp in zip(res["distance"]["pairs"], ref_d):
        for key, v in exp.items():
            assert row[key] == pytest.approx(v, rel=1e-10, abs=1e-12), key
    # cycle labels give the same pairing as the data order here
    assert iso9283(cmd, att, ids, cycles=cyc)["distance"]["pairs"] == res["distance"]["pairs"]


def test_twin_figures_mean_what_they_say():
    """AP recovers the robot's true (noise-free) pose error within the barycentre's noise; RP is the
    instrument's scatter: for isotropic noise sigma, l follows a chi distribution with 3 degrees of
    freedom, E l = 2 sqrt(2 / pi) sigma, sd l = sqrt(3 - 8 / pi) sigma, so RP ~ 3.6 sigma (times
    sqrt((n - 1) / n) for the sample barycentre)."""
    K, n, sigma = 8, 30, 0.05
    cmd, att, ids, _, true_k, cmd_k = _twin_repeats(K, n, sigma, seed=5)
    res = iso9283(cmd, att, ids)
    ap = np.array([[r["AP_x_mm"], r["AP_y_mm"], r["AP_z_mm"]] for r in res["poses"]])
    true_err = true_k - cmd_k
    assert np.min(np.linalg.norm(true_err, axis=1)) > 0.2  # the geometric error is well above the noise
    assert np.all(np.abs(ap - true_err) < 4.5 * sigma / np.sqrt(n))
    expected_rp = (2 * np.sqrt(2 / np.pi) + 3 * np.sqrt(3 - 8 / np.pi)) * sigma * np.sqrt((n - 1) / n)
    mean_rp = np.mean([r["RP_l_mm"] for r in res["poses"]])
    assert mean_rp == pytest.approx(expected_rp, rel=0.1)


# ------------------------------------------------------------------ bad input
def test_too_few_repeats_names_every_such_pose():
    cmd = np.zeros((6, 3))
    att = np.random.default_rng(1).normal(0, 0.01, (6, 3))
    ids = ["P1", "P1", "P1", "P2", "P3", "P3"]
    ids_bad = ["P1", "P1", "P3", "P2", "P3", "P4"]
    with pytest.raises(DataError, match=r"2 pose\(s\) have fewer: 'P2' \(1\), 'P4' \(1\)") as ei:
        iso9283(cmd, att, ids_bad)
    assert "'P1'" not in str(ei.value) and "'P3'" not in str(ei.value)
    with pytest.raises(DataError, match=r"'P2' \(1\)"):
        iso9283(cmd, att, ids)


def test_mismatched_lengths_shapes_and_nan():
    cmd = np.zeros((4, 3))
    att = np.zeros((4, 3))
    with pytest.raises(ShapeError, match="commanded has 4 rows but attained has 3"):
        iso9283(cmd, att[:3], ["a"] * 4)
    with pytest.raises(ShapeError, match="pose_ids has 3 labels but there are 4 samples"):
        iso9283(cmd, att, ["a"] * 3)
    with pytest.raises(ShapeError, match=r"\(M, 3\) positions"):
        iso9283(np.zeros((4, 2)), att, ["a"] * 4)
    with pytest.raises(ShapeError, match="both as positions"):
        iso9283(np.zeros((4, 6)), att, ["a"] * 4)
    bad = att.copy()
    bad[2, 1] = np.nan
    with pytest.raises(DataError, match=r"attained has 1 NaN .* row\(s\) 2"):
        iso9283(cmd, bad, ["a"] * 4)
    with pytest.raises(DataError, match=r"missing label.*row\(s\) 1"):
        iso9283(cmd, att, ["a", np.nan, "a", "a"])


def test_commanded_rows_must_agree_within_a_pose():
    cmd = np.zeros((4, 3))
    cmd[3, 0] = 0.5
    with pytest.raises(DataError, match="pose 'a'.*differ by up to 0.5 mm"):
        iso9283(cmd, np.zeros((4, 3)), ["a"] * 4)
    iso9283(cmd, np.zeros((4, 3)), ["a"] * 4, commanded_tol_mm=1.0)  # a looser tolerance accepts it


def test_duplicate_cycle_label_within_a_pose():
    with pytest.raises(DataError, match="cycle label.*more than once"):
        iso9283(np.zeros((4, 3)), np.zeros((4, 3)), ["a"] * 4, cycles=[0, 1, 1, 2])


# ------------------------------------------------------------------ file workflow and command
def _write_table(tmp_path, orientation=False, names=None):
    cmd, att, ids, cyc, _, _ = _twin_repeats(4, 5, 0.05, seed=7)
    df = pd.DataFrame({"pose": ids, "x_c": cmd[:, 0], "y_c": cmd[:, 1], "z_c": cmd[:, 2],
                       "x": att[:, 0], "y": att[:, 1], "z": att[:, 2]})
    if orientation:
        rng = np.random.default_rng(0)
        ang_c = np.tile(rng.uniform(-90, 90, (4, 3)), (5, 1))
        df[["rx_c", "ry_c", "rz_c"]] = ang_c
        df[["rx", "ry", "rz"]] = ang_c + rng.normal(0, 0.01, ang_c.shape)
    if names:
        df = df.rename(columns=names)
    p = tmp_path / "repeats.csv"
    df.to_csv(p, index=False)
    return p, cmd, att, ids, df


def test_run_iso9283_reads_the_file_and_writes_json(tmp_path):
    p, cmd, att, ids, _ = _write_table(tmp_path)
    out = tmp_path / "iso" / "iso9283.json"
    res = run_iso9283(p, out=out)
    direct = iso9283(cmd, att, ids)
    for a, b in zip(res["poses"], direct["poses"]):
        _same_row(a, b)  # the CSV round trip keeps ~15 digits
    saved = json.loads(out.read_text())
    assert saved["overall"]["RP_l_max_mm"] == pytest.approx(res["overall"]["RP_l_max_mm"])
    assert saved["files"] == {"results": str(out)} and saved["standard"] == "ISO 9283:1998"


def test_run_iso9283_orientation_in_degrees(tmp_path):
    p, _, _, _, df = _write_table(tmp_path, orientation=True)
    res = run_iso9283(p)
    assert res["orientation"]
    g = df[df["pose"] == "P2"]
    dev = g[["rx", "ry", "rz"]].to_numpy() - g[["rx_c", "ry_c", "rz_c"]].to_numpy()  # degrees, no wrap here
    row = next(r for r in res["poses"] if r["pose"] == "P2")
    assert [row["AP_a_deg"], row["AP_b_deg"], row["AP_c_deg"]] == pytest.approx(dev.mean(axis=0), abs=1e-9)
    assert row["RP_b_deg"] == pytest.approx(3 * dev[:, 1].std(ddof=1), rel=1e-6)
    res_rad = run_iso9283(df.assign(**{c: np.deg2rad(df[c]) for c in ["rx_c", "ry_c", "rz_c", "rx", "ry", "rz"]}),
                          angle_unit="rad")
    assert res_rad["poses"][1]["RP_b_deg"] == pytest.approx(row["RP_b_deg"], rel=1e-9)


def test_run_iso9283_file_errors(tmp_path):
    p, *_ = _write_table(tmp_path, names={"pose": "label"})
    with pytest.raises(DataError, match="column 'pose'.*--col pose=NAME"):
        run_iso9283(p)
    p2, _, _, _, df = _write_table(tmp_path, orientation=True)
    df.drop(columns=["rz"]).to_csv(p2, index=False)
    with pytest.raises(DataError, match="orientation needs all of"):
        run_iso9283(p2)
    df.loc[3, "pose"] = None
    df.to_csv(p2, index=False)
    with pytest.raises(DataError, match=r"column 'pose' is empty at 1 row\(s\), file line\(s\) \(line 1 is the header\) 5"):
        run_iso9283(p2)


def test_cli_iso9283_prints_tables_and_writes_json(tmp_path):
    names = {"pose": "Target", "x": "X meas", "x_c": "X cmd"}
    p, cmd, att, ids, _ = _write_table(tmp_path, names=names)
    out = tmp_path / "out" / "iso.json"
    r = cli.invoke(app, ["iso9283", str(p), "--col", "pose=Target", "--col", "x=X meas", "--col", "x_c=X cmd",
                         "--out", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    direct = iso9283(cmd, att, ids)
    assert "AP_p_mm" in r.output and "RP_l_mm" in r.output and "P4" in r.output
    assert f"{direct['overall']['RP_l_max_mm']:.4f}" in r.output
    assert f"{direct['poses'][2]['AP_p_mm']:.4f}" in r.output
    saved = json.loads(out.read_text())
    assert saved["overall"]["AP_p_max_mm"] == pytest.approx(direct["overall"]["AP_p_max_mm"], rel=1e-9)
    assert len(saved["distance"]["pairs"]) == 3


def test_cli_iso9283_pair_and_errors(tmp_path):
    p, cmd, att, ids, _ = _write_table(tmp_path)
    r = cli.invoke(app, ["iso9283", str(p), "--pair", "P2,P4"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    row = iso9283(cmd, att, ids, distance_pairs=[("P2", "P4")])["distance"]["pairs"][0]
    assert f"{row['AD_p_mm']:.4f}" in r.output and f"{row['RD_p_mm']:.4f}" in r.output
    r = cli.invoke(app, ["iso9283", str(p), "--pair", "P2,P9"], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "no pose labelled 'P9'" in r.output
    df = pd.read_csv(p)
    df[df["pose"] != "P3"].pipe(lambda d: pd.concat([d, df[df["pose"] == "P3"].head(1)])).to_csv(p, index=False)
    r = cli.invoke(app, ["iso9283", str(p)], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "'P3' (1)" in r.output and "Traceback" not in r.output
