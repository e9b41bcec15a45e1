"""The irb120-geometric experiment in quick mode: outputs, paper numbers beside ours, sane values."""

import json
import math

import numpy as np
import pytest

from robocal.errors import ParameterError, UnknownNameError
from robocal.experiments import irb120_geometric as exp
from robocal.experiments.base import ExperimentConfig

SEEN = []  # the reporter's lines of the module's run


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("irb120_geometric")
    return out, exp.run(exp.Config.quick(0), out, reporter=SEEN.append)


def test_config_contract_and_validation():
    C = exp.Config
    assert C is exp.Irb120GeometricConfig and issubclass(C, ExperimentConfig)
    assert C().split_seeds == tuple(range(10)) and C(seed=4).split_seeds == tuple(range(4, 14))
    q = C.quick(3)
    assert q.split_seeds == (3,) and q.n_cases == 2 and not q.run_literal and C.from_dict(q.to_dict()) == q
    assert C.from_dict(C().to_dict()) == C()
    with pytest.raises(ParameterError, match="methods must include 'mrbmo' and 'lm'"):
        C(methods=("pso", "lm"))
    with pytest.raises(ParameterError, match="random_methods"):
        C(random_methods=("lm", "mrbmo", "sgd"))
    with pytest.raises(ParameterError, match="grouped_methods"):
        C(grouped_methods=("lm", "lm", "mrbmo"))
    with pytest.raises(ParameterError, match="random_split_seeds"):
        C(random_split_seeds=())
    with pytest.raises(ParameterError, match="grouped_splits"):
        C(grouped_splits=1)
    with pytest.raises(UnknownNameError, match="measurement"):
        C(measurement="position")  # RobotCali holds cable lengths only
    with pytest.raises(ParameterError, match="Irb120GeometricConfig"):
        exp.run("/tmp/never_written")  # the old call style is refused with the fix


def test_files_and_summary_keys(result):
    out, res = result
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"] == pytest.approx(res["summary"], nan_ok=True)
    for key in ("lm_random_rmse_mm", "lm_grouped_rmse_mm", "mrbmo_protocol_rmse_mm", "nominal_protocol_rmse_mm",
                "mrbmo_protocol_time_s"):
        assert math.isfinite(res["summary"][key]) and res["summary"][key] > 0, key
    for f in res["figures"]:
        assert (out / f).stat().st_size > 1000
    assert res["paper"]["table4"]["mrbmo"]["rmse"] == 0.428 and res["seed"] == 0 and res["version"]
    assert "grouped" in res["splits_used"] and res["quick"] is True
    assert exp.Config.from_dict(on_disk["config"]) == exp.Config.quick(0)
    # one reporter line per fit: protocol (2 cases x 6 methods), random split (2), run offsets (1), 5 grouped
    # folds x 2 methods
    assert len(SEEN) == 2 * 6 + 2 + 1 + 5 * 2 and SEEN[0].startswith("[protocol] case 1/2 pso")
    md = (out / "tables.md").read_text()
    assert "Table 4" in md and "0.428" in md and "Wilcoxon" in md
    # output speaks of the project and its data, not of its issue tracker
    assert not [k for k in res["summary"] if "issue" in k] and "issue" not in md.lower()


def test_numbers_are_physically_sane(result):
    _, res = result
    s = res["summary"]
    # the nominal robot with a fitted fixed point: about 2.2-2.7 mm on RobotCali
    assert 2.0 < s["nominal_protocol_rmse_mm"] < 3.0 and 2.4 < s["nominal_random_rmse_mm"] < 3.0
    # LM identifies a real improvement on random splits; per-run offsets explain most of the rest
    assert s["lm_protocol_rmse_mm"] < 0.75 * s["nominal_protocol_rmse_mm"]
    assert s["lm_random_rmse_mm"] < 0.8 * s["nominal_random_rmse_mm"]
    assert s["lm_random_rmse_mm"] < s["mrbmo_random_rmse_mm"]
    assert s["lm_random_offsets_rmse_mm"] < 0.6
    # per-case statistics are consistent with the table
    per = res["protocol"]["per_case"]["mrbmo"]
    assert len(per) == res["config"]["n_cases"]
    assert res["protocol"]["summary"]["mrbmo"]["rmse"] == pytest.approx(sum(p["rmse"] for p in per) / len(per))
    # the spread over random split seeds is consistent with the per-seed values and names the reference RMSE
    per_seed = [v["lm"] for v in res["random_split_lm_over_seeds"].values()]
    assert s["lm_random_n_splits"] == len(per_seed) == len(res["random_split_seeds"])
    seeds = [str(v) for v in res["random_split_seeds"]]
    assert list(res["random_split_lm_over_seeds"]) == seeds  # one entry per configured split seed, in order
    lo, med, hi = (s[f"lm_random_rmse_{k}_over_seeds_mm"] for k in ("min", "median", "max"))
    # the summary's spread is numpy's, recomputed from the stored per-split list
    assert med == pytest.approx(float(np.median(per_seed)), rel=1e-12)
    assert lo == pytest.approx(float(np.min(per_seed)), rel=1e-12)
    assert hi == pytest.approx(float(np.max(per_seed)), rel=1e-12)
    assert s["lm_random_rmse_mean_over_seeds_mm"] == pytest.approx(float(np.mean(per_seed)), rel=1e-12)
    assert s["lm_random_n_splits_at_most_reference"] == sum(v <= s["reference_lm_random_rmse_mm"] for v in per_seed)
    # the headline random-split number is the first seed's split, the same fit as in the per-seed list
    assert s["lm_random_rmse_mm"] == pytest.approx(res["random_split_lm_over_seeds"][seeds[0]]["lm"], rel=1e-12)
    w = res["protocol"]["wilcoxon"]["lm"]["rmse"]
    n = res["config"]["n_cases"]
    assert w["R+"] + w["R-"] == pytest.approx(n * (n + 1) / 2)
