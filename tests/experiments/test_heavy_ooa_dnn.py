"""Seed 004 experiment (heavy6, OOA-DNN, PSO-DNN, ELM, transfer to a heavier load, physical model): quick run
end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from robocal.errors import DataError, ParameterError, UnknownNameError, UnreachableError
from robocal.experiments import heavy_ooa_dnn as hv
from robocal.experiments.heavy_ooa_dnn import BASE_MODELS, Config, HeavyLoadConfig, run

KEYS = ("before_mean_error_mm", "ooa_dnn_mean_error_mm", "dnn_mean_error_mm", "pso_dnn_mean_error_mm",
        "elm_mean_error_mm", "heavy_before_mean_error_mm", "heavy_source_as_is_mean_error_mm",
        "heavy_scratch_mean_error_mm", "heavy_transfer_mean_error_mm", "physics_mean_error_mm",
        "hybrid_mean_error_mm", "heavy_physics_zero_shot_mean_error_mm", "heavy_hybrid_zero_shot_mean_error_mm",
        "heavy_physics_mean_error_mm", "heavy_hybrid_mean_error_mm")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("heavy")
    lines = []
    res = run(Config.quick(0), out, reporter=lines.append)
    return out, res, lines


def test_contract():
    assert Config is HeavyLoadConfig
    assert Config.quick(3).seed == 3 and Config.quick(3) != Config()
    with pytest.raises(ParameterError, match="config must be a HeavyLoadConfig.*second argument"):
        run("/tmp/somewhere")  # the old run(out_dir, ...) call


def test_quick_run_writes_files(quick_run):
    out, res, lines = quick_run
    for name in ("results.json", "tables.md", "fig_compensation.png", "fig_transfer_sweep.png"):
        assert (out / name).stat().st_size > 0
    disk = json.loads((out / "results.json").read_text())
    assert disk["summary"] == pytest.approx(res["summary"])
    assert disk["quick"] is True and disk["config"] == Config.quick(0).to_dict()
    from robocal.numerics import numerics

    assert disk["numerics"] == numerics()  # the kernels that ran, recorded (robocal.numerics)
    assert set(KEYS) <= set(res["summary"])
    assert all(isinstance(v, float) and np.isfinite(v) for v in res["summary"].values())
    text = (out / "tables.md").read_text()
    for label in ("OOA-DNN", "PSO-DNN", "ELM", "DNN (random init)"):
        assert f"| {label} |" in text
    assert "92.1" in text and "91.9" in text
    assert "by construction" in text  # the load-increase row that was matched on purpose says so
    assert any("PSO-DNN" in m for m in lines) and lines[-1].startswith("done")  # progress went to the reporter


def test_stats_are_landing_stats_of_the_runs(quick_run):
    """Base-load records are robocal.report.landing_stats (std ddof 0, reductions vs the same poses)."""
    res = quick_run[1]
    b = res["base_load"]
    assert {"rmse", "std", "max", "mean", "n", "axis", "reduction_pct", "true", "points_made_worse"} <= set(
        b["runs"]["ooa_dnn"][0])
    before = b["before"]
    for name in BASE_MODELS:
        st = b["runs"][name][0]
        assert st["n"] == Config.quick(0).n_test
        assert st["reduction_pct"]["mean"] == pytest.approx(100.0 * (1.0 - st["mean"] / before["mean"]))
        assert st["rmse"] >= st["mean"]
    assert res["summary"]["load_increase_std_mm"] == pytest.approx(
        res["heavy_load"]["before"]["std"] - before["std"])


def test_best_epoch_is_reported_and_consistent_with_early_stopping(quick_run):
    out, res, _ = quick_run
    cfg = HeavyLoadConfig.quick()
    for name in ("dnn", "ooa_dnn", "pso_dnn"):
        for st in res["base_load"]["runs"][name]:
            assert 1 <= st["best_epoch"] <= st["epochs"] <= cfg.epochs
            if st["epochs"] < cfg.epochs:  # stopped early: exactly `patience` epochs after the best
                assert st["epochs"] - st["best_epoch"] == cfg.patience
    assert res["summary"]["ooa_dnn_best_epoch"] == res["base_load"]["median"]["ooa_dnn"]["best_epoch"]
    assert "best epoch" in (out / "tables.md").read_text()


def test_elm_choice_comes_from_its_grid(quick_run):
    cfg = HeavyLoadConfig.quick()
    for st in quick_run[1]["base_load"]["runs"]["elm"]:
        assert len(st["grid"]) == len(cfg.elm_hidden) * len(cfg.elm_alpha)
        best = min(st["grid"], key=lambda g: g["val_mse_mm2"])
        assert (st["n_hidden"], st["alpha"]) == (best["n_hidden"], best["alpha"])


def test_physics_and_compensation(quick_run):
    s = quick_run[1]["summary"]
    # a heavy robot's uncompensated error is of the order of a millimetre and grows with load
    assert 0.3 < s["before_mean_error_mm"] < 10.0
    assert s["heavy_before_mean_error_mm"] > s["before_mean_error_mm"] + 0.1
    # compensation removes most of the error at the base load (every model of the seed's Table 5)
    for name in BASE_MODELS:
        assert s[f"{name}_mean_error_mm"] < 0.25 * s["before_mean_error_mm"], name
        # not below what the tracker noise allows (3-D noise of 0.03 mm per axis has mean ~0.048 mm)
        assert s[f"{name}_mean_error_mm"] > 0.03, name
    # the 60 kg model helps at 120 kg but misses the extra sag; adapting it does better
    assert s["heavy_source_as_is_mean_error_mm"] < s["heavy_before_mean_error_mm"]
    assert s["heavy_transfer_mean_error_mm"] < s["heavy_source_as_is_mean_error_mm"]
    # every fine-tuning strategy of seed 004 section 4.1 adapts the source model
    for k in ("freeze", "none", "freeze_then_unfreeze"):
        assert s[f"heavy_strategy_{k}_mean_error_mm"] < s["heavy_source_as_is_mean_error_mm"]


def test_physical_model_rows(quick_run):
    """The compliance model compensates the base load like the networks; refitted with the smallest number of
    target-load samples it beats transfer there; its tables are written."""
    out, res, lines = quick_run
    cfg = HeavyLoadConfig.quick()
    s = res["summary"]
    n = min(cfg.transfer_sizes)
    assert s["physics_mean_error_mm"] < 0.25 * s["before_mean_error_mm"]
    assert s["physics_mean_error_mm"] > 0.03  # not below the tracker noise
    # a few samples at the second load beat transfer at that size by a margin, at every swept size
    for m in cfg.transfer_sizes:
        assert s[f"heavy_physics_mean_error_mm_n{m}"] < 0.8 * s[f"heavy_transfer_mean_error_mm_n{m}"], m
    assert s[f"heavy_physics_mean_error_mm_n{n}"] < 0.2 * s["heavy_source_as_is_mean_error_mm"]
    # zero-shot (no sample at the heavy load) still removes most of the uncompensated error
    assert s["heavy_physics_zero_shot_mean_error_mm"] < 0.5 * s["heavy_before_mean_error_mm"]
    text = (out / "tables.md").read_text()
    for label in ("physical model (compliance; no network)", "physical model from 60 kg (zero-shot)",
                  "physical model refitted (60 kg + 120 kg samples)", "hybrid refitted"):
        assert f"| {label} |" in text, label
    assert "identified joint compliance" in text and "Cause check" in text
    assert any(m.startswith("physical model at 60 kg") for m in lines)


def test_identified_compliance_against_the_twin(quick_run):
    """Joint 2 (the shoulder, largest torque) is identified at one load; joints 2 and 3 within a few % once a
    second load is in the data; the vertical joint 1 and joint 6 (tool point on its axis) are fixed as without
    effect."""
    res = quick_run[1]
    s, ph = res["summary"], res["physics"]
    twin = 1e6 * Config.quick().compliance  # rad/(N m) -> urad/(N m)
    assert s["twin_compliance_j2_urad_per_nm"] == pytest.approx(twin)
    # (with the backlash term beside it, one load pins the shoulder's compliance less tightly than without: 30 %)
    assert s["physics_compliance_j2_urad_per_nm"] == pytest.approx(twin, rel=0.3)
    for j in ("j2", "j3"):
        assert s[f"heavy_physics_compliance_{j}_urad_per_nm"] == pytest.approx(twin, rel=0.1), j
    # one load identifies joint 3 poorly: its standard error is larger than for joint 2 and than its error
    # after the refit
    se = ph["compliance_std_error_urad_per_nm"]
    assert se["j3"] > 2.0 * se["j2"]
    assert {"compliance_j1", "compliance_j6"} <= set(ph["fixed"])


def test_backlash_term_makes_zero_shot_insensitive_to_backlash(quick_run):
    """Twins differing only in backlash: with the model's backlash term the zero-shot error hardly changes with
    it (without the term it grew 0.33 -> 0.55 -> 0.78 mm over 0, 1e-4, 2e-4 rad at this size); what is left is
    joint 3's compliance, poorly determined at one load."""
    res = quick_run[1]
    sens = res["physics"]["backlash_sensitivity"]
    cfg = HeavyLoadConfig.quick()
    assert cfg.model_backlash
    assert [v["backlash_rad"] for v in sens] == list(cfg.backlash_sensitivity_rad)
    means = [v["mean"] for v in sens] + [res["summary"]["heavy_physics_zero_shot_mean_error_mm"]]
    assert max(means) < 1.5 * min(means), means
    se = res["physics"]["compliance_std_error_urad_per_nm"]
    assert se["j3"] > 2.0 * se["j2"]


def test_planned_base_load_poses_for_the_heavier_load(quick_run):
    """The planned 60 kg poses are better on the plan's own criterion (the first-order zero-shot error at 120 kg)
    than the seed's Latin-hypercube poses, their rows and repeats are recorded, and the zero-shot rows are
    landings at the heavier load."""
    res = quick_run[1]
    cfg = HeavyLoadConfig.quick()
    pl = res["physics"]["planned"]
    s = res["summary"]
    assert pl["n"] == cfg.n_train and pl["n_candidates"] == cfg.plan_candidates and pl["criterion"] == "I"
    d = pl["designs"]
    assert d["planned"]["rms_gain"] < 0.9 * d["seed"]["rms_gain"]
    for k in ("seed", "planned"):
        assert d[k]["predicted_rms_model_error_mm"] == pytest.approx(cfg.noise_mm * d[k]["rms_gain"])
        r = pl["repeats"][k]
        assert len(r) == cfg.plan_noise_repeats
        assert d[k]["repeats_mean_mm"]["mean"] == pytest.approx(np.mean([x["mean"] for x in r]))
        assert s[f"heavy_physics_{k}_zero_shot_repeats_mean_mm"] == d[k]["repeats_mean_mm"]["mean"]
    assert s["heavy_physics_planned_zero_shot_mean_error_mm"] == pl["zero_shot"]["mean"]
    assert pl["zero_shot"]["mean"] < 0.5 * s["heavy_before_mean_error_mm"]
    assert "compliance_j2" in res["physics"]["identified"] and "compliance_j2" not in pl["fixed"]
    tables = (quick_run[0] / "tables.md").read_text()
    assert "poses planned for 120 kg (zero-shot)" in tables and "Zero-shot at 120 kg from planned" in tables


def test_held_out_comparison_of_the_learned_stage(quick_run):
    res = quick_run[1]
    s = res["summary"]
    floor = s["noise_floor_rmse_mm"]
    assert floor == pytest.approx(0.03 * np.sqrt(3.0))
    for k in ("physics_val_rmse_mm", "hybrid_val_rmse_mm"):
        assert floor < s[k] < 0.2, k  # above the noise, far below the uncompensated error
    n = min(HeavyLoadConfig.quick().transfer_sizes)
    assert floor < s[f"heavy_physics_heldout_rmse_mm_n{n}"] < 0.2


def test_transfer_beats_scratch_at_smallest_size(quick_run):
    cfg = HeavyLoadConfig.quick()
    s = quick_run[1]["summary"]
    n = min(cfg.transfer_sizes)
    assert s[f"heavy_transfer_mean_error_mm_n{n}"] < 0.8 * s[f"heavy_scratch_mean_error_mm_n{n}"]


def test_same_seed_same_numbers(tmp_path):
    """Two runs of one seed give the same numbers, every row (a smaller configuration than quick, run twice)."""
    cfg = Config.quick(0).replace(n_train=200, n_test=40, transfer_sizes=(20,), transfer_main=20, n_repeats=1,
                                  epochs=150, patience=50, ooa_pop=8, ooa_iter=4, fine_tune_epochs=60,
                                  unfreeze_epoch=20, strategy_n=20, backlash_sensitivity_rad=(0.0,))
    a = run(cfg, tmp_path / "a")["summary"]
    b = run(cfg, tmp_path / "b")["summary"]
    assert a == b and len(a) > 40


def test_bad_config_is_named():
    with pytest.raises(ParameterError, match="transfer_main"):
        HeavyLoadConfig(transfer_sizes=(20, 50), transfer_main=150)
    with pytest.raises(ParameterError, match="heavy_payload_kg"):
        HeavyLoadConfig(base_payload_kg=120.0, heavy_payload_kg=60.0)
    with pytest.raises(UnknownNameError, match="strategy"):
        HeavyLoadConfig(strategy="thaw")
    with pytest.raises(UnknownNameError, match="elm_activation"):
        HeavyLoadConfig(elm_activation="swish")
    with pytest.raises(ParameterError, match="elm_alpha"):
        HeavyLoadConfig(elm_alpha=(-1.0,))
    with pytest.raises(ParameterError, match=r"unfreeze_epoch.*600"):
        HeavyLoadConfig(fine_tune_epochs=500, unfreeze_epoch=600)
    with pytest.raises(ParameterError, match="unfreeze_epoch"):
        HeavyLoadConfig(fine_tune_epochs=500, unfreeze_epoch=500)  # epoch 500 never runs
    with pytest.raises(ParameterError, match="unfreeze_epoch"):
        HeavyLoadConfig(unfreeze_epoch=-1)
    for bad in (0.9, 0.0, -0.1, 0.51):
        with pytest.raises(ParameterError, match=rf"val_fraction.*{bad}"):
            HeavyLoadConfig(val_fraction=bad)
    with pytest.raises(ParameterError, match="box_mm"):
        HeavyLoadConfig(box_mm=((2000.0, -300.0, 900.0), (1600.0, 300.0, 1200.0)))
    with pytest.raises(ParameterError, match="com_fraction"):
        HeavyLoadConfig(com_fraction=(0.5, 0.4, 1.2, 0.35, 0.5, 0.6))
    with pytest.raises(ParameterError, match="com_fraction"):
        HeavyLoadConfig(com_fraction=(0.5, 0.4))
    with pytest.raises(ParameterError, match="payload_com_mm"):
        HeavyLoadConfig(payload_com_mm=(30.0, float("nan"), 0.0))
    with pytest.raises(ParameterError, match="backlash_rad"):
        HeavyLoadConfig(backlash_rad=-1e-4)
    with pytest.raises(ParameterError, match="backlash_sensitivity_rad"):
        HeavyLoadConfig(backlash_sensitivity_rad=(0.0, -1e-4))
    with pytest.raises(ParameterError, match="plan_candidates.*n_train=1500"):
        HeavyLoadConfig(plan_candidates=1000)
    HeavyLoadConfig(plan_candidates=0)  # no planned rows
    HeavyLoadConfig(backlash_sensitivity_rad=(), com_fraction=(0.0,) * 6)  # no cause check; masses at the joints
    HeavyLoadConfig(val_fraction=0.5, fine_tune_epochs=300, unfreeze_epoch=299)  # edges accepted


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True])
def test_bad_seed_is_named(seed):
    with pytest.raises(DataError, match="seed"):
        HeavyLoadConfig.quick(seed)


@pytest.mark.filterwarnings("ignore::robocal.errors.UnitsWarning")  # IK wanders for a 100 m target
def test_unreachable_compensation_says_how_to_fix():
    from robocal.calibrate.poses import landing_errors, sample_box_poses
    from robocal.simulate import make_twin

    cfg = HeavyLoadConfig.quick()
    robot = hv._robot(cfg)
    q_ref = hv._reference_q(robot, cfg)
    q, T = sample_box_poses(robot, 3, cfg.box_mm, np.deg2rad(cfg.orientation_half_range_deg),
                            np.deg2rad(cfg.reference_rpy_deg), q_ref, seed=0)
    twin = make_twin(robot, measurement="base_position", seed=0)
    far = np.tile([1.0e5, 0.0, 0.0], (3, 1))  # a "predicted error" of 100 m: out of reach
    with pytest.raises(UnreachableError, match=r"shrink the sampling box or the orientation range"):
        landing_errors(twin, robot, T, q, far, 60.0, seed=0)
