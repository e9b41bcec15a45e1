"""Seed 004 experiment (heavy6, OOA-DNN, transfer to a heavier load): quick run end to end."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch

from robocal.errors import DataError, UnreachableError
from robocal.experiments import heavy_ooa_dnn as hv
from robocal.experiments.heavy_ooa_dnn import HeavyLoadConfig, error_stats, landing_errors, pose_features, run

KEYS = ("before_mean_error_mm", "ooa_dnn_mean_error_mm", "dnn_mean_error_mm", "heavy_before_mean_error_mm",
        "heavy_source_as_is_mean_error_mm", "heavy_scratch_mean_error_mm", "heavy_transfer_mean_error_mm")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("heavy")
    t0 = time.perf_counter()
    res = run(out, quick=True, seed=0)
    return out, res, time.perf_counter() - t0


def test_quick_run_writes_files(quick_run):
    out, res, dt = quick_run  # the time is reported by `robocal reproduce heavy-load --quick`; tests check correctness
    for name in ("results.json", "tables.md", "fig_compensation.png", "fig_transfer_sweep.png"):
        assert (out / name).stat().st_size > 0
    disk = json.loads((out / "results.json").read_text())
    assert disk["summary"] == pytest.approx(res["summary"])
    assert set(KEYS) <= set(res["summary"])
    assert all(isinstance(v, float) and np.isfinite(v) for v in res["summary"].values())
    text = (out / "tables.md").read_text()
    assert "OOA-DNN" in text and "92.1" in text and "91.9" in text
    assert "by construction" in text  # the load-increase row that was matched on purpose says so


def test_best_epoch_is_reported_and_consistent_with_early_stopping(quick_run):
    out, res, _ = quick_run
    cfg = HeavyLoadConfig.quick()
    for name in ("dnn", "ooa_dnn"):
        for st in res["base_load"]["runs"][name]:
            assert 1 <= st["best_epoch"] <= st["epochs"] <= cfg.epochs
            if st["epochs"] < cfg.epochs:  # stopped early: exactly `patience` epochs after the best
                assert st["epochs"] - st["best_epoch"] == cfg.patience
    assert res["summary"]["ooa_dnn_best_epoch"] == res["base_load"]["median"]["ooa_dnn"]["best_epoch"]
    assert "best epoch" in (out / "tables.md").read_text()


def test_physics_and_compensation(quick_run):
    s = quick_run[1]["summary"]
    # a heavy robot's uncompensated error is of the order of a millimetre and grows with load
    assert 0.3 < s["before_mean_error_mm"] < 10.0
    assert s["heavy_before_mean_error_mm"] > s["before_mean_error_mm"] + 0.1
    # compensation removes most of the error at the base load (both inits)
    assert s["ooa_dnn_mean_error_mm"] < 0.25 * s["before_mean_error_mm"]
    assert s["dnn_mean_error_mm"] < 0.25 * s["before_mean_error_mm"]
    # not below what the tracker noise allows (3-D noise of 0.03 mm per axis has mean ~0.048 mm)
    assert s["ooa_dnn_mean_error_mm"] > 0.03
    # the 60 kg model helps at 120 kg but misses the extra sag; adapting it does better
    assert s["heavy_source_as_is_mean_error_mm"] < s["heavy_before_mean_error_mm"]
    assert s["heavy_transfer_mean_error_mm"] < s["heavy_source_as_is_mean_error_mm"]
    # every fine-tuning strategy of seed 004 section 4.1 adapts the source model
    for k in ("freeze", "none", "freeze_then_unfreeze"):
        assert s[f"heavy_strategy_{k}_mean_error_mm"] < s["heavy_source_as_is_mean_error_mm"]


def test_transfer_beats_scratch_at_smallest_size(quick_run):
    cfg = HeavyLoadConfig.quick()
    s = quick_run[1]["summary"]
    n = min(cfg.transfer_sizes)
    assert s[f"heavy_transfer_mean_error_mm_n{n}"] < 0.8 * s[f"heavy_scratch_mean_error_mm_n{n}"]


def test_same_seed_same_numbers(quick_run, tmp_path):
    again = run(tmp_path, quick=True, seed=0)
    assert again["summary"] == quick_run[1]["summary"]


def test_pose_features_are_relative_to_reference():
    cfg = HeavyLoadConfig.quick()
    T = np.eye(4)[None].repeat(2, axis=0)
    T[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # rx = 180 deg: the reference
    T[1, :3, 3] = [1800.0, 10.0, 1000.0]
    x = pose_features(T, cfg)
    assert x.shape == (2, 6)
    np.testing.assert_allclose(x[:, 3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(x[1, :3], [1800.0, 10.0, 1000.0])


def test_bad_config_is_named():
    with pytest.raises(DataError, match="transfer_main"):
        HeavyLoadConfig(transfer_sizes=(20, 50), transfer_main=150)
    with pytest.raises(DataError, match="heavy_payload_kg"):
        HeavyLoadConfig(base_payload_kg=120.0, heavy_payload_kg=60.0)
    with pytest.raises(DataError, match="strategy"):
        HeavyLoadConfig(strategy="thaw")
    with pytest.raises(DataError, match=r"unfreeze_epoch.*600"):
        HeavyLoadConfig(fine_tune_epochs=500, unfreeze_epoch=600)
    with pytest.raises(DataError, match="unfreeze_epoch"):
        HeavyLoadConfig(fine_tune_epochs=500, unfreeze_epoch=500)  # epoch 500 never runs
    with pytest.raises(DataError, match="unfreeze_epoch"):
        HeavyLoadConfig(unfreeze_epoch=-1)
    for bad in (0.9, 0.0, -0.1, 0.51):
        with pytest.raises(DataError, match=rf"val_fraction.*{bad}"):
            HeavyLoadConfig(val_fraction=bad)
    HeavyLoadConfig(val_fraction=0.5, fine_tune_epochs=300, unfreeze_epoch=299)  # edges accepted


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True])
def test_bad_seed_is_named(seed, tmp_path):
    with pytest.raises(DataError, match="seed must be a non-negative integer"):
        run(tmp_path, quick=True, seed=seed)
    assert not any(tmp_path.iterdir())  # rejected before anything is written


def test_error_stats_has_rmse_beside_mean_max_std():
    e = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [0.0, 2.0, 0.0]])  # norms 5, 1, 2
    s = error_stats(e)
    assert s["mean_mm"] == pytest.approx(8.0 / 3.0)
    assert s["max_mm"] == pytest.approx(5.0)
    assert s["std_mm"] == pytest.approx(np.std([5.0, 1.0, 2.0], ddof=1))
    assert s["rmse_mm"] == pytest.approx(np.sqrt(30.0 / 3.0))
    assert s["rmse_mm"] >= s["mean_mm"]


@pytest.mark.filterwarnings("ignore::robocal.errors.UnitsWarning")  # IK wanders for a 100 m target
def test_unreachable_compensation_says_how_to_fix():
    from robocal.simulate import make_twin

    cfg = HeavyLoadConfig.quick()
    robot = hv._robot(cfg)
    q_ref = hv._reference_q(robot, cfg)
    q, T = hv.sample_poses(robot, 3, cfg, q_ref, seed=0)
    twin = make_twin(robot, measurement="base_position", seed=0)
    far = np.tile([1.0e5, 0.0, 0.0], (3, 1))  # a "predicted error" of 100 m: out of reach
    with pytest.raises(UnreachableError, match=r"shrink config\.box_mm or config\.orientation_half_range_deg"):
        landing_errors(twin, robot, T, q, far, 60.0, seed=0)
