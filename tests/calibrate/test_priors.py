"""Priors, identifiability on the data and a box that works for any tool (issue 24, items 1 and 2).

Twins with an unknown tracker frame and a tool offset the nominal robot does not know (0, 20 and
(10, 40, 180) mm), 0.02 mm noise per coordinate: the MAP fit with the default priors reaches the noise
floor held out, where the fit before this change stopped at 1.3x with the long tool, and ``bounds="box"``
(anchored on the nominal geometry, the setup fitted first) reaches it too, where it broke (8 mm, 169 mm).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator
from robocal.calibrate.problem import DEFAULT_PRIORS
from robocal.calibrate import uncertainty as U
from robocal.errors import DataError, IdentifiabilityWarning, UnknownNameError
from robocal.kinematics.chain_robot import as_chain_robot
from robocal.measure import get_measurement
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints

TOOLS = [(0.0, 0.0, 0.0), (0.0, 0.0, 20.0), (10.0, 40.0, 180.0)]


def _rmse(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _twin_data(name, tool, n=200, seed=0):
    rb = get(name)
    tw = make_twin(rb.replace(tool=np.asarray(rb.tool) + np.asarray(tool)), seed=seed, noise_mm=0.02)
    q = sample_joints(rb, n, seed=seed + 1, margin=0.05)
    qt = sample_joints(rb, 300, seed=seed + 2, margin=0.05)
    yt, noise = tw.measure(qt, seed=seed + 4, return_noise=True)
    return rb, q, tw.measure(q, seed=seed + 3), qt, yt, _rmse(noise)


@pytest.mark.parametrize("name", ["abb_irb120", "ur10", "g3zi"])
@pytest.mark.parametrize("tool", TOOLS, ids=["tool0", "tool20", "tool180"])
def test_default_priors_reach_the_floor_for_any_tool(name, tool):
    rb, q, y, qt, yt, floor = _twin_data(name, tool)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(rb, measurement="position", priors=None).fit(q, y)
        box = GeometricCalibrator(rb, measurement="position", priors=None, bounds="box").fit(q, y)
    assert _rmse(yt - cal.predict(qt)) <= 1.05 * floor, (name, tool, _rmse(yt - cal.predict(qt)), floor)
    assert _rmse(yt - box.predict(qt)) <= 1.05 * floor, (name, tool, _rmse(yt - box.predict(qt)), floor)


def test_the_long_tool_needed_the_new_start_without_priors_it_stops_short():
    """The previous default (no priors, identifiability judged at a zero tool) stays above 1.2x the floor with
    the 180 mm tool: the failure the priors' path removes (it is measured, not assumed)."""
    rb, q, y, qt, yt, floor = _twin_data("abb_irb120", TOOLS[2])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        old = GeometricCalibrator(rb, measurement="position", priors=False).fit(q, y)
    assert _rmse(yt - old.predict(qt)) > 1.2 * floor


def test_a_chain_robot_with_three_markers_200_mm_off_the_flange_reaches_the_floor():
    """A 7-joint general chain (the G3ZI arm as a chain, like a URDF), three markers about 200 mm off the
    flange, an unknown tracker frame."""
    rb = as_chain_robot(get("g3zi"))
    rng = np.random.default_rng(0)
    true = rb.from_param_vector(rb.param_vector() + rng.normal(0, 2e-3, rb.param_vector().size))
    meas = get_measurement("markers", n_markers=3)
    markers = np.array([150.0, 0.0, 120.0, -80.0, 150.0, 110.0, -80.0, -150.0, 130.0])
    q = sample_joints(rb, 250, seed=1, margin=0.05)
    qt = sample_joints(rb, 300, seed=2, margin=0.05)
    ex = np.zeros(len(meas.extra_names()))
    ex[:markers.size] = markers
    noise_t = rng.normal(0, 0.02, (300, 9))
    y = meas.predict(true, q, ex, None) + rng.normal(0, 0.02, (250, 9))
    yt = meas.predict(true, qt, ex, None) + noise_t
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(rb, measurement="markers", priors=None).fit(q, y)
    assert _rmse(yt - cal.predict(qt)) <= 1.05 * _rmse(noise_t), (_rmse(yt - cal.predict(qt)), _rmse(noise_t))


def test_priors_keep_an_unseen_direction_near_nominal_and_are_in_the_covariance():
    """Few poses: a parameter the data barely see stays within a few prior widths of nominal, and its posterior
    standard error is at most its prior width (the prior is in the covariance)."""
    rb, q, y, qt, yt, floor = _twin_data("abb_irb120", TOOLS[0], n=12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = GeometricCalibrator(rb, measurement="position", priors=None).fit(q, y)
        plain = GeometricCalibrator(rb, measurement="position", priors=False).fit(q, y)
    sig = cal.problem_.prior_sigmas(None)
    for nm in cal.identified_:
        i = cal.param_names_.index(nm)
        if np.isfinite(sig[i]):
            assert abs(cal.errors_[nm]) <= 4 * sig[i], (nm, cal.errors_[nm], sig[i])
            assert cal.std_errors_[nm] <= 1.01 * sig[i], (nm, cal.std_errors_[nm], sig[i])
    # with 12 poses the prior predicts no worse than plain least squares
    assert _rmse(yt - cal.predict(qt)) <= 1.02 * _rmse(yt - plain.predict(qt))


def test_posterior_intervals_cover_the_truth_on_twins():
    """20 IRB 120 twins: the 95 % intervals of the identified DH parameters (the truth made identifiable by
    zeroing the errors of what the fit fixes) cover the true values about 95 % of the time."""
    hits = []
    for s in range(20):
        tw = make_twin(get("abb_irb120"), seed=s, noise_mm=0.02)
        q = sample_joints(tw.nominal, 150, seed=1000 + s, margin=0.05)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = GeometricCalibrator(tw.nominal, measurement="position", priors=None).fit(q, tw.measure(q, seed=s))
        err = np.array(tw.dh_errors, float)
        names = tw.nominal.param_names()
        for nm in cal.fixed_:  # the truth in the identified space
            if nm in names and names.index(nm) < err.size:
                err.flat[names.index(nm)] = 0.0
        tz = tw.true.replace(dh=np.asarray(tw.nominal.dh) + err)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c2 = GeometricCalibrator(tw.nominal, measurement="position", priors=None).fit(
                q, dataclasses.replace(tw, true=tz, dh_errors=err).measure(q, seed=s))
        truth = dict(zip(tz.param_names(), tz.param_vector()))
        for nm, (lo, hi) in c2.intervals_.items():
            if nm in truth and nm in names[:err.size]:
                hits.append(lo <= truth[nm] <= hi)
    frac = float(np.mean(hits))
    assert len(hits) > 200
    assert 0.90 <= frac <= 0.99, frac


def test_prior_options_are_checked():
    rb, q, y, *_ = _twin_data("abb_irb120", TOOLS[0], n=40)
    with pytest.raises(UnknownNameError, match="priors key 'nonsense'"):
        GeometricCalibrator(rb, measurement="position", priors={"nonsense": 1.0}).fit(q, y)
    with pytest.raises(DataError, match="positive standard deviation"):
        GeometricCalibrator(rb, measurement="position", priors={"length_mm": -1.0}).fit(q, y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tight = GeometricCalibrator(rb, measurement="position", priors={"d2": 1e-4}).fit(q, y)
    assert abs(tight.errors_.get("d2", 0.0)) < 1e-3  # a per-name prior of 0.1 um holds d2 at nominal
    assert DEFAULT_PRIORS == {"length_mm": 10.0, "angle_deg": 2.5}


def test_priors_false_is_plain_least_squares_and_stays_reproducible():
    rb, q, y, *_ = _twin_data("abb_irb120", TOOLS[1], n=60)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = GeometricCalibrator(rb, measurement="position", priors=False).fit(q, y)
        b = GeometricCalibrator(rb, measurement="position", priors=False).fit(q, y)
        c = GeometricCalibrator(rb, measurement="position", priors=None).fit(q, y)
    np.testing.assert_array_equal(a.theta_, b.theta_)
    assert a.prior_sigma_ is None and c.prior_sigma_ is not None
    assert U.t_quantile(0.95, c.uncertainty_.dof) > 1.9
