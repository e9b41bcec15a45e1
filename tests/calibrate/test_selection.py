"""The calibration stack chosen by cross-validation (issue 24, item 4)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator
from robocal.calibrate.selection import StagedCalibration, load_calibration, select_calibration
from robocal.errors import DataError, ModelFileError
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rmse(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.fixture(scope="module")
def geometric_twin():
    rb = get("abb_irb120")
    tw = make_twin(rb, seed=0, noise_mm=0.02)
    q = sample_joints(rb, 200, seed=1, margin=0.05)
    qt = sample_joints(rb, 300, seed=2, margin=0.05)
    yt, noise = tw.measure(qt, seed=4, return_noise=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = select_calibration(rb, q, tw.measure(q, seed=3), measurement="position")
    return rb, sc, qt, yt, _rmse(noise)


def test_a_purely_geometric_twin_keeps_no_learned_stage(geometric_twin):
    rb, sc, qt, yt, floor = geometric_twin
    assert sc.stages == ["geometric"], sc.selection["table"]
    assert sc.learned is None
    table = sc.selection["table"]
    assert sum(r["kept"] for r in table) == 1
    steps = {r["step"] for r in table}
    assert {"geometry", "learned stage"} <= steps
    assert sc.selection["split"] == "random 5-fold"
    for r in table:
        if r["applicable"]:
            assert len(r["fold_rmse_mm"]) == 5 and r["cv_se_mm"] >= 0
    assert _rmse(yt - sc.predict(qt)) <= 1.05 * floor


def test_the_kept_candidate_is_the_simplest_within_one_standard_error(geometric_twin):
    rows = [r for r in geometric_twin[1].selection["table"] if r["applicable"] and r["step"] == "geometry"]
    best = min(rows, key=lambda r: r["cv_rmse_mm"])
    kept_geo = next(r for r in rows if r["candidate"] in geometric_twin[1].selection["chosen"])
    assert kept_geo["cv_rmse_mm"] <= best["cv_rmse_mm"] + best["cv_se_mm"]
    earlier = rows[:rows.index(kept_geo)]
    assert all(r["cv_rmse_mm"] > best["cv_rmse_mm"] + best["cv_se_mm"] for r in earlier)


def test_a_learned_stage_is_kept_where_the_data_hold_a_smooth_unmodelled_error():
    """Backlash on the shoulder and elbow (no model of it among the candidates' physics): a GP stage on top of the
    geometry predicts held-out positions better, and the selection keeps it; the folder predicts through it."""
    rb = get("abb_irb120")
    tw = make_twin(rb, seed=1, noise_mm=0.01, backlash=[0.0, 4e-4, 4e-4, 0.0, 0.0, 0.0])
    q = sample_joints(rb, 250, seed=5, margin=0.05)
    qt = sample_joints(rb, 300, seed=6, margin=0.05)
    y, yt = tw.measure(q, seed=7), tw.measure(qt, seed=8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = select_calibration(rb, q, y, measurement="position", payload_kg=0.0)
        geo = GeometricCalibrator(rb, measurement="position", priors=None).fit(q, y)
    assert sc.learned is not None or "compliance" in sc.stages, sc.selection["table"]
    assert _rmse(yt - sc.predict(qt)) < 0.9 * _rmse(yt - geo.predict(qt))


def test_forced_stages_and_the_folder_round_trip(geometric_twin, tmp_path):
    rb, _, qt, yt, _ = geometric_twin
    tw = make_twin(rb, seed=0, noise_mm=0.02)
    q = sample_joints(rb, 200, seed=1, margin=0.05)
    y = tw.measure(q, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = select_calibration(rb, q, y, measurement="position", stages="geometric,compensator")
    assert sc.stages == ["geometric", "compensator"] and sc.selection["forced"]
    expected = sc.geometric.predict(qt) + sc.learned.predict(qt)
    np.testing.assert_allclose(sc.predict(qt), expected, rtol=0, atol=1e-12)
    folder = sc.save(tmp_path / "cal")
    back = load_calibration(folder)
    assert isinstance(back, StagedCalibration) and back.stages == sc.stages
    np.testing.assert_allclose(back.predict(qt), sc.predict(qt), rtol=0, atol=1e-9)
    rec = json.loads((folder / "stages.json").read_text())
    assert rec["selection"]["stages"] == ["geometric", "compensator"]
    # a calibration.json file still loads as the geometric calibrator it is
    assert isinstance(load_calibration(folder / "calibration.json"), GeometricCalibrator)


def test_bad_stages_and_folders_are_named(tmp_path):
    rb = get("abb_irb120")
    q = sample_joints(rb, 30, seed=1)
    y = make_twin(rb, seed=0).measure(q, seed=2)
    with pytest.raises(DataError, match="stages"):
        select_calibration(rb, q, y, measurement="position", stages="geometric,wizardry")
    with pytest.raises(DataError, match="'geometric' must be among them"):
        select_calibration(rb, q, y, measurement="position", stages="compensator")
    with pytest.raises(ModelFileError, match="holds no robocal calibration"):
        load_calibration(tmp_path)


def test_folds_follow_the_runs_when_there_are_groups():
    rb = get("abb_irb120")
    tw = make_twin(rb, seed=2, noise_mm=0.02)
    q = sample_joints(rb, 120, seed=1, margin=0.05)
    y = tw.measure(q, seed=2)
    runs = np.repeat(np.arange(6), 20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = select_calibration(rb, q, y, runs, measurement="position", learned=False)
    assert sc.selection["split"] == "grouped 5-fold (by run)"
