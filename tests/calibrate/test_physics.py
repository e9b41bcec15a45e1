"""Physics models fed by the robot's own inertials (robot files, URDFs, the catalog)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator
from robocal.errors import DataError, IdentifiabilityWarning
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rmse(e) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


def test_compliance_fit_reads_the_catalog_robots_inertials_without_link_masses():
    """abb_irb120 carries link masses 6, 7, 5, 4, 2, 1 kg at the DH segment middles, the twin's default
    structure: compliance=True finds them on the robot, and the held-out error is the noise's."""
    irb = get("abb_irb120")
    assert irb.inertials is not None
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, seed=0)
    q = sample_joints(irb, 300, seed=10, margin=0.05)
    y = tw.measure(q, seed=20)
    qt = sample_joints(irb, 300, seed=30, margin=0.05)
    yt, noise = tw.measure(qt, seed=40, return_noise=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(irb, measurement="position", compliance=True, payload_kg=3.0).fit(q, y)
        geo = GeometricCalibrator(irb, measurement="position").fit(q, y)
    noise_rmse = _rmse(noise)  # 3-D, about 0.02 * sqrt(3) mm
    held_out = _rmse(yt - cal.predict(qt))
    assert held_out < 1.2 * noise_rmse, (held_out, noise_rmse)
    assert _rmse(yt - geo.predict(qt)) > 3.0 * noise_rmse  # the deflection is there: geometry alone misses it
    for j in (2, 3):  # 1e-5 rad / (N m) = 10 urad / (N m) on the loaded shoulder and elbow
        assert cal.physical_[f"compliance_j{j}"] == pytest.approx(10.0, rel=0.1), cal.physical_
    np.testing.assert_array_equal(cal.robot_.inertials, irb.inertials)
    with pytest.raises(DataError, match="link masses"):  # without them on the robot, the mass model asks for them
        GeometricCalibrator(irb.replace(inertials=None), measurement="position", compliance=True,
                            compliance_model="masses", payload_kg=3.0).fit(q, y)


def test_ur10_catalog_inertials_serve_a_compliance_fit():
    """ur10 carries the ur_description link masses (7.778, 12.93, 3.87, 1.96, 1.96, 0.202 kg) at the DH segment
    middles: a twin built with those masses and a 10 kg payload is fitted to its noise by compliance=True alone."""
    ur = get("ur10")
    assert ur.inertials is not None
    masses = [7.778, 12.93, 3.87, 1.96, 1.96, 0.202]
    tw = make_twin(ur, compliance=2e-6, payload_kg=10.0, link_mass_kg=masses, seed=0)
    q = sample_joints(ur, 300, seed=11, margin=0.05)
    qt = sample_joints(ur, 300, seed=31, margin=0.05)
    yt, noise = tw.measure(qt, seed=41, return_noise=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(ur, measurement="position", compliance=True, payload_kg=10.0).fit(
            q, tw.measure(q, seed=21))
    assert _rmse(yt - cal.predict(qt)) < 1.2 * _rmse(noise)
    for j in (2, 3):  # 2e-6 rad / (N m) = 2 urad / (N m) on the shoulder and elbow, which carry the arm
        assert cal.physical_[f"compliance_j{j}"] == pytest.approx(2.0, rel=0.15), cal.physical_
