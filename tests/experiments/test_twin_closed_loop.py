"""The twin experiment's run(): results.json, tables.md and figures, at the quick size (`robocal reproduce twin`)."""

import json
import math

import pytest

from robocal.errors import ParameterError
from robocal.experiments import twin_closed_loop as exp
from robocal.experiments.base import ExperimentConfig, get_experiment


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin")
    lines = []
    return out, exp.run(exp.Config.quick(0), out, reporter=lines.append), lines


def test_run_writes_results_tables_and_figures(result):
    out, res, lines = result
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"] == pytest.approx(res["summary"])
    assert res["quick"] is True and res["seed"] == 0 and res["robocal_version"] and res["time_s"] > 0
    assert res["config"] == exp.Config.quick(0).to_dict() == on_disk["config"]
    assert res["config"]["n_train"] == 300 and res["config"]["n_test"] == 150
    assert exp.Config.from_dict(on_disk["config"]) == exp.Config.quick(0)
    for part, stages in (("held_out", ("nominal", "geometric", "gp_joint1_per_output")),
                         ("closed_loop", ("open_loop_nominal", "geometric", "gp_joint1_per_output"))):
        for stage in stages:
            st = on_disk["stats"][part][stage]
            assert {"rmse", "std", "max", "mean", "n", "axis"} <= set(st)
            assert all(math.isfinite(st[k]) for k in ("rmse", "max"))
            assert st["max"] >= st["mean"] > 0 and st["rmse"] >= st["mean"] - 1e-12
    # held-out reductions are from the nominal row, over the same poses
    red = res["stats"]["held_out"]["gp_joint1_per_output"]["reduction_pct"]
    h0, h = res["held_out"]["nominal"], res["held_out"]["gp_joint1_per_output"]
    assert red["rmse"] == pytest.approx(100 * (h0["rmse"] - h["rmse"]) / h0["rmse"])
    # the held-out table's RMSE is the 3-D RMSE of run_twin_compensation's rows
    h = res["held_out"]["geometric"]
    assert h["rmse"] == pytest.approx(h["rmse_mm"]) == pytest.approx(res["stats"]["held_out"]["geometric"]["rmse"])
    c = res["closed_loop"]["gp_joint1_per_output"]
    assert c["true_rmse_mm"] == res["stats"]["closed_loop"]["gp_joint1_per_output"]["rmse"]
    assert c["true_max_mm"] == res["stats"]["closed_loop"]["gp_joint1_per_output"]["max"]
    md = (out / "tables.md").read_text()
    assert "Held-out poses" in md and "Closed loop" in md and "Noise floor" in md
    assert f"{res['noise_rmse_mm']:.3f}" in md and f"{h['rmse']:.3f}" in md
    assert "issue" not in md.lower()
    for f in res["figures"]:
        assert (out / f).stat().st_size > 1000, f
    # progress goes to the reporter, one line per stage
    assert any("geometric calibration" in ln for ln in lines) and any("wrote" in ln for ln in lines)


def test_quick_run_still_shows_the_two_stages(result):
    _, res, _ = result
    s = res["summary"]
    # geometry removes most of the nominal error; the learned stage removes most of what is left
    assert s["geometric_held_out_rmse_mm"] < 0.5 * s["nominal_held_out_rmse_mm"]
    assert s["learned_held_out_rmse_mm"] < 0.6 * s["geometric_held_out_rmse_mm"]
    assert s["learned_landing_rmse_mm"] < s["geometric_landing_rmse_mm"] < s["open_loop_landing_rmse_mm"]


def test_quick_run_physics_stage_reaches_the_floor_without_learning(result):
    _, res, _ = result
    s = res["summary"]
    # geometry + joint compliance (masses at the segment middles, the twin's elsewhere, backlash unmodelled)
    # predicts held-out poses near the noise floor and far better than geometry alone
    assert s["physics_held_out_ratio_to_noise"] < 1.2
    assert s["physics_held_out_rmse_mm"] < 0.3 * s["geometric_held_out_rmse_mm"]
    assert s["physics_landing_rmse_mm"] < 0.3 * s["geometric_landing_rmse_mm"]
    assert s["physics_n_converged"] >= 0.95 * s["n_targets"]
    # the vertical first axis carries no gravity torque: fixed and named, not identified
    assert "compliance_j1" in res["physics_fixed"]
    ident = res["compliance_identified_urad_per_nm"]
    # joints 2 and 3 carry most of the torque: their compliance comes out near the twin's 10 urad/(N m)
    assert 7.0 < ident["compliance_j2"] < 13.0 and 7.0 < ident["compliance_j3"] < 13.0
    assert res["scenario"]["backlash_rad"] > 0 and res["scenario"]["com_fraction"] != [0.5] * 6


def test_run_twin_compensation_keeps_its_return_value():
    res = exp.run_twin_compensation(exp.Config(n_train=60, n_test=20, seed=1))
    assert {"scenario", "noise_rmse_mm", "held_out", "closed_loop"} <= set(res)
    assert res["held_out"]["nominal"]["rmse_mm"] > 0 and "open_loop_nominal" in res["closed_loop"]
    assert res["scenario"]["n_train"] == 60 and res["scenario"]["seed"] == 1


def test_config_contract_and_named_errors():
    cfg = exp.Config()
    assert isinstance(cfg, ExperimentConfig) and exp.Config is exp.TwinExperimentConfig
    assert get_experiment("twin").config_class is exp.Config
    assert (cfg.n_train, cfg.n_test, cfg.seed) == (500, 1000, 0)
    assert exp.Config.quick(3).seed == 3 and exp.Config.quick(3) != cfg
    assert list(cfg.models) == ["gp_joint1_per_output"]
    with pytest.raises(ParameterError, match="n_train"):
        exp.Config(n_train=5)
    with pytest.raises(ParameterError, match="noise_mm"):
        exp.Config(noise_mm=0.0)
    with pytest.raises(ParameterError, match="models"):
        exp.Config(models={})
    with pytest.raises(ParameterError, match="gp_subsample"):
        exp.Config(models={"gp": {"model": "gp", "gp_subsample": 250}})  # belongs in compensator_params
