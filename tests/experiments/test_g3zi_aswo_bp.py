"""Seed 003 experiment: redundancy branch, branch IK, end-to-end quick run, determinism."""

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from robocal.errors import DataError
from robocal.experiments.g3zi_aswo_bp import G3ziConfig, branch_ik, branch_joints, branch_map, run
from robocal.robots import get

FULL = os.environ.get("ROBOCAL_FULL") == "1"
ROB = get("g3zi")
CFG = G3ziConfig()


def test_branch_joints_within_limits_and_follow_the_rule():
    q = branch_joints(ROB, 300, CFG, seed=0)
    lim = ROB.limits
    assert q.shape == (300, 7)
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    np.testing.assert_allclose(q[:, 4], -q[:, 0])
    np.testing.assert_allclose(q[:, 6] / 1600.0, q[:, 2] / 2200.0)
    # the free coordinates fill their ranges (Latin hypercube)
    span = (q[:, :3].max(0) - q[:, :3].min(0)) / (lim[:3, 1] - lim[:3, 0])
    assert np.all(span > 0.95)
    np.testing.assert_array_equal(q, branch_joints(ROB, 300, CFG, seed=0))


def test_branch_ik_recovers_branch_configurations():
    q = branch_joints(ROB, 200, CFG, seed=1)
    p = ROB.position(q)
    qi, ok = branch_ik(ROB, p, CFG, q[:, :3].mean(0), max_iter=60)
    assert ok.all()
    np.testing.assert_allclose(ROB.position(qi), p, atol=1e-2)
    np.testing.assert_allclose(qi, q, atol=1e-3)  # one solution per position on the branch


def test_branch_rejects_other_robots_and_bad_targets():
    with pytest.raises(DataError, match="g3zi"):
        branch_map(np.zeros((2, 3)), get("abb_irb120"), CFG)
    with pytest.raises(DataError, match="targets"):
        branch_ik(ROB, np.zeros((4, 2)), CFG, [0, 0, 1000])


def test_config_validation():
    with pytest.raises(DataError, match="test_size"):
        G3ziConfig(test_size=0.9)
    with pytest.raises(DataError, match="link_mass_kg"):
        G3ziConfig(link_mass_kg=(1.0, 2.0))
    with pytest.raises(DataError, match="n_samples"):
        G3ziConfig(n_samples=50)
    with pytest.raises(DataError, match="network_input"):
        G3ziConfig(network_input="joints")
    with pytest.raises(DataError, match="init_methods"):
        G3ziConfig(init_methods=("ga",))


def test_pose_input_is_the_papers_833_weight_network(tmp_path):
    cfg = replace(G3ziConfig.quick(seed=1), network_input="pose", n_samples=400)
    res = run(tmp_path, config=cfg)
    m = res["methods"]["aswo_bp"]
    assert (m["n_inputs"], m["n_weights"]) == (12, 833)
    assert res["summary"]["aswo_bp_mean_error_mm"] < 0.6 * res["summary"]["before_mean_error_mm"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("g3zi")
    return out, run(out, quick=True, seed=0)


def test_quick_run_writes_files_and_summary(quick_run):
    out, res = quick_run
    for name in ("results.json", "tables.md", "fig9_init_and_training.png", "fig12_errors_per_target.png"):
        assert (out / name).stat().st_size > 0
    s = json.loads((out / "results.json").read_text())["summary"]
    for k in ("before_mean_error_mm", "aswo_bp_mean_error_mm", "bp_mean_error_mm", "swo_bp_mean_error_mm",
              "calibrated_ik_mean_error_mm", "aswo_bp_reduction_x_pct", "aswo_bp_reduction_y_pct",
              "aswo_bp_reduction_z_pct"):
        assert isinstance(s[k], float) and np.isfinite(s[k]), k
    assert "ASWO-BP" in (out / "tables.md").read_text() and "paper" in (out / "tables.md").read_text()


def test_quick_run_is_physically_sane(quick_run):
    _, res = quick_run
    s, m = res["summary"], res["methods"]
    # the twin's errors are of the paper's order: tens to a few hundred mm on a 10 m arm
    assert 20.0 < s["before_mean_error_mm"] < 400.0
    assert s["gravity_deflection_mean_mm"] > 5.0
    # the nominal IK reaches most true target positions within the limits (some lie past the nominal reach)
    assert m["before"]["ik_converged"] >= 0.8 * res["data"]["n_test"]
    # the calibrated model removes most of the geometric error
    assert s["calibrated_ik_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
    # ASWO-BP beats the uncompensated arm by a real margin, on every axis
    assert s["aswo_bp_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
    for ax in "xyz":
        assert s[f"aswo_bp_reduction_{ax}_pct"] > 30.0
    # the weight search improved on its own starting population
    assert m["aswo_bp"]["init_mse_after"] <= m["aswo_bp"]["init_mse_before"]


def test_same_seed_same_summary(quick_run, tmp_path):
    _, res = quick_run
    again = run(tmp_path, quick=True, seed=0)
    a = {k: v for k, v in res["summary"].items() if k != "time_s"}
    b = {k: v for k, v in again["summary"].items() if k != "time_s"}
    assert a == b


@pytest.mark.slow
def test_full_size_run(tmp_path):
    cfg = G3ziConfig() if FULL else G3ziConfig(n_samples=1500, init_iter=100)
    s = run(tmp_path, config=cfg)["summary"]
    assert s["aswo_bp_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
