"""The twin experiment's run(): results.json, tables.md and figures, in quick mode (`robocal reproduce twin`)."""

import json
import math

import pytest

from robocal.experiments import twin_closed_loop as exp


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin")
    return out, exp.run(out, quick=True, seed=0)


def test_run_writes_results_tables_and_figures(result):
    out, res = result
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"] == pytest.approx(res["summary"])
    assert res["quick"] is True and res["seed"] == 0 and res["robocal_version"] and res["time_s"] > 0
    assert res["config"]["n_train"] == exp.QUICK_SIZES["n_train"] and res["config"]["n_test"] == exp.QUICK_SIZES["n_test"]
    for part, stages in (("held_out", ("nominal", "geometric", "gp_joint1_per_output")),
                         ("closed_loop", ("open_loop_nominal", "geometric", "gp_joint1_per_output"))):
        for stage in stages:
            st = on_disk["stats"][part][stage]
            assert {"rmse", "std", "max", "mean"} <= set(st) and all(math.isfinite(st[k]) for k in ("rmse", "max"))
            assert st["max"] >= st["mean"] > 0 and st["rmse"] >= st["mean"] - 1e-12
    # the held-out table's RMSE is the 3-D RMSE of run_twin_compensation's rows
    h = res["held_out"]["geometric"]
    assert h["rmse"] == pytest.approx(h["rmse_mm"]) == pytest.approx(res["stats"]["held_out"]["geometric"]["rmse"])
    md = (out / "tables.md").read_text()
    assert "Held-out poses" in md and "Closed loop" in md and "Noise floor" in md
    assert f"{res['noise_rmse_mm']:.3f}" in md and f"{h['rmse']:.3f}" in md
    assert "issue" not in md.lower()
    for f in res["figures"]:
        assert (out / f).stat().st_size > 1000, f


def test_quick_run_still_shows_the_two_stages(result):
    _, res = result
    s = res["summary"]
    # geometry removes most of the nominal error; the learned stage removes most of what is left
    assert s["geometric_held_out_rmse_mm"] < 0.5 * s["nominal_held_out_rmse_mm"]
    assert s["learned_held_out_rmse_mm"] < 0.6 * s["geometric_held_out_rmse_mm"]
    assert s["learned_landing_rmse_mm"] < s["geometric_landing_rmse_mm"] < s["open_loop_landing_rmse_mm"]


def test_run_twin_compensation_keeps_its_return_value():
    res = exp.run_twin_compensation(n_train=60, n_test=20, seed=1)
    assert {"scenario", "noise_rmse_mm", "held_out", "closed_loop"} <= set(res)
    assert res["held_out"]["nominal"]["rmse_mm"] > 0 and "open_loop_nominal" in res["closed_loop"]
