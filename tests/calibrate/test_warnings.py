"""Warnings that mean something (issue 24, item 5): implausible identified values named in the robot's own terms,
with the fix."""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator
from robocal.calibrate.plausibility import warn_negative_compliance
from robocal.data import load_robotcali
from robocal.errors import IdentifiabilityWarning
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _messages(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, IdentifiabilityWarning)]


def test_a_chain_robot_s_implausible_errors_are_called_joint_frame_errors():
    """RobotCali's draw-wire data through the general chain without priors drift to geometry no robot has: the
    warning speaks of joint-frame errors (not DH errors) and suggests priors."""
    d = load_robotcali()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        GeometricCalibrator(get("abb_irb120"), measurement="distance", parameterization="chain",
                            priors=False).fit(d.q, d.L)
    msg = [m for m in _messages(rec) if "physically implausible" in m]
    assert msg, _messages(rec)
    assert "joint-frame errors (general chain)" in msg[0] and "DH errors" not in msg[0]
    assert "priors" in msg[0] and "--priors" in msg[0]


def test_dh_errors_keep_their_name():
    d = load_robotcali()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        GeometricCalibrator(get("abb_irb120"), measurement="distance", priors=False).fit(d.q, d.L)
    msg = [m for m in _messages(rec) if "physically implausible" in m]
    assert msg and "DH errors" in msg[0]


def _fake(physical, std, identified=None):
    return types.SimpleNamespace(physical_=physical, std_errors_=std,
                                 identified_=list(physical) if identified is None else identified)


def test_a_large_negative_compliance_is_flagged_even_within_two_standard_errors():
    with pytest.warns(IdentifiabilityWarning, match=r"negative joint compliance.*compliance_j2 -3\.55e\+03"):
        warn_negative_compliance(_fake({"compliance_j2": -3554.0, "compliance_j3": 12.0},
                                       {"compliance_j2": 2500.0, "compliance_j3": 1.0}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_negative_compliance(_fake({"compliance_j2": -3.0}, {"compliance_j2": 2.5}))  # noise about zero


def test_a_thermal_coefficient_far_from_a_metal_s_is_flagged():
    with pytest.warns(IdentifiabilityWarning, match=r"thermal_ppm_per_k = -410 ppm/K.*far from a metal"):
        warn_negative_compliance(_fake({"thermal_ppm_per_k": -410.0}, {"thermal_ppm_per_k": 300.0}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_negative_compliance(_fake({"thermal_ppm_per_k": 12.5}, {"thermal_ppm_per_k": 0.4}))
    with pytest.warns(IdentifiabilityWarning, match="not determined by these data"):
        warn_negative_compliance(_fake({"thermal_ppm_per_k": 15.0}, {"thermal_ppm_per_k": 60.0}))


def test_thermal_growth_fitted_from_a_narrow_temperature_span_warns():
    """A twin without thermal growth, temperatures within 0.6 K: the fitted coefficient is noise, and says so."""
    rb = get("abb_irb120")
    tw = make_twin(rb, seed=3, noise_mm=0.02)
    q = sample_joints(rb, 200, seed=4, margin=0.05)
    temp = 20.0 + np.linspace(0.0, 0.6, 200)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        cal = GeometricCalibrator(rb, measurement="position", thermal=True).fit(q, tw.measure(q, seed=5),
                                                                               temperature=temp)
    th, sd = cal.physical_["thermal_ppm_per_k"], cal.std_errors_["thermal_ppm_per_k"]
    assert sd > 5.0 or not 5.0 <= th <= 30.0, (th, sd)  # the data cannot identify it (the premise, checked)
    assert any("thermal_ppm_per_k" in m and ("far from a metal" in m or "not determined" in m)
               for m in _messages(rec)), _messages(rec)
