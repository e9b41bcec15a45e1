"""The rotation weight of pose calibrations chosen from the data (issue 25, item 4)."""

import warnings

import numpy as np
import pytest

from robocal import robots
from robocal.calibrate.geometric import GeometricCalibrator
from robocal.calibrate.runner import read_measurements
from robocal.simulate import simulate_dataset


def _held_out_rmse(g, q, y):
    r = g.residuals(q, y)
    return float(np.sqrt(np.mean(np.sum(r[:, :3] ** 2, axis=1))))


@pytest.mark.parametrize("ratio", [10.0, 1000.0])  # orientation noise = position noise / ratio (mm per rad), not 100
def test_data_chosen_weight_is_within_2_percent_of_the_best_fixed_weight(tmp_path, ratio):
    simulate_dataset("abb_irb120", n=240, measurement="pose", out_dir=tmp_path, noise_mm=0.02,
                     orientation_noise_rad=0.02 / ratio, seed=3)
    rb = robots.get("abb_irb120")
    q, y, _ = read_measurements(tmp_path / "data.csv", rb, "pose")
    tr, te = np.arange(120), np.arange(120, 240)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto = GeometricCalibrator(rb, measurement="pose").fit(q[tr], y[tr])
        grid = {w: _held_out_rmse(GeometricCalibrator(rb, measurement="pose", rotation_weight=w).fit(q[tr], y[tr]),
                                  q[te], y[te]) for w in (3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0)}
    assert auto.rotation_weight == "auto"
    assert 0.5 * ratio < auto.rotation_weight_ < 2.0 * ratio
    assert len(auto.rotation_weight_history_) >= 2
    assert _held_out_rmse(auto, q[te], y[te]) <= 1.02 * min(grid.values())
    # the chosen weight travels with the saved calibration
    back = GeometricCalibrator.from_json(auto.to_json())
    assert back.rotation_weight_ == pytest.approx(auto.rotation_weight_)
    assert back.problem().measurement.rotation_weight == pytest.approx(auto.rotation_weight_)


def test_fixed_weight_and_other_measurements_are_untouched():
    rb = robots.get("abb_irb120")
    g = GeometricCalibrator(rb, measurement="pose", rotation_weight=50.0)
    assert g.problem().measurement.rotation_weight == 50.0
    assert GeometricCalibrator(rb, measurement="pose").problem().measurement.rotation_weight == 100.0
