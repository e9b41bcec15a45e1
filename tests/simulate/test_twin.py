"""Digital twin: drawn errors, non-geometric effects and noise behave as documented."""

import numpy as np
import pytest

from robocal.errors import DataError
from robocal.robots import get
from robocal.simulate import GRAVITY, make_twin, sample_joints


@pytest.fixture(scope="module")
def robot():
    return get("abb_irb120")


@pytest.fixture(scope="module")
def q(robot):
    return sample_joints(robot, 50, seed=3, margin=0.05)


def test_dh_errors_within_ranges_and_seeded(robot):
    tw = make_twin(robot, dh_error_mm=0.5, dh_error_deg=0.2, seed=4)
    err = tw.dh_errors
    assert np.all(np.abs(err[:, [1, 2]]) <= 0.5) and np.all(np.abs(err[:, [0, 3]]) <= np.deg2rad(0.2))
    assert np.abs(err[:, [1, 2]]).max() > 0.3  # they are actually drawn across the range
    np.testing.assert_allclose(np.asarray(tw.true.dh) - np.asarray(robot.dh), err)
    np.testing.assert_array_equal(make_twin(robot, seed=4).dh_errors, err)
    assert not np.allclose(make_twin(robot, seed=5).dh_errors, err)


def test_noise_is_what_was_added(robot, q):
    tw = make_twin(robot, measurement="position", noise_mm=0.05, seed=1)
    y, noise = tw.measure(q, seed=2, return_noise=True)
    np.testing.assert_allclose(y - tw.true_values(q), noise)
    assert 0.035 < noise.std() < 0.065
    np.testing.assert_array_equal(tw.measure(q, seed=2), y)


def test_position_measurement_is_in_instrument_frame(robot, q):
    tw = make_twin(robot, measurement="position", noise_mm=0.0, seed=1)
    p_base = tw.base_frame_positions(q)
    y = tw.measure(q)
    # far away: the tracker frame is 2 m off the robot base
    assert np.linalg.norm(y.mean(0) - p_base.mean(0)) > 1000
    # rigid: pairwise distances preserved
    i, j = np.triu_indices(len(q), 1)
    np.testing.assert_allclose(np.linalg.norm(y[i] - y[j], axis=1), np.linalg.norm(p_base[i] - p_base[j], axis=1), atol=1e-9)


def test_payload_gravity_torque_matches_lever_arm(robot):
    """Payload only: joint 2 torque is m g times the horizontal lever arm from joint 2's axis."""
    tw = make_twin(robot, dh_error_mm=0, dh_error_deg=0, measurement="base_position", link_mass_kg=np.zeros(6),
                   noise_mm=0, seed=0)
    q = np.array([[0.0, 0.3, -0.2, 0.0, 0.4, 0.0], [0.0, -0.5, 0.1, 0.0, -0.3, 0.0]])
    tau = tw.gravity_torques(q, payload_kg=2.0)
    p = tw.base_frame_positions(q, payload_kg=2.0)
    # joint 2's axis passes through (0, 0, 290) along +-y for q1 = 0
    lever_m = p[:, 0] * 1e-3
    np.testing.assert_allclose(np.abs(tau[:, 1]), 2.0 * GRAVITY * np.abs(lever_m), rtol=1e-9)
    assert np.allclose(tau[:, 0], 0.0, atol=1e-9)  # gravity has no moment about a vertical axis


def test_compliance_error_grows_with_payload(robot, q):
    tw = make_twin(robot, dh_error_mm=0, dh_error_deg=0, measurement="base_position", compliance=2e-6,
                   noise_mm=0, seed=0)
    rigid = tw.true.position(q)
    dev = [np.linalg.norm(tw.base_frame_positions(q, payload_kg=m) - rigid, axis=1).mean() for m in (0.0, 1.0, 3.0)]
    assert dev[0] > 0.005 and dev[0] < dev[1] < dev[2]
    # errors grow with reach: far poses deflect more than near ones
    reach = np.linalg.norm(rigid[:, :2], axis=1)
    d3 = np.linalg.norm(tw.base_frame_positions(q, payload_kg=3.0) - rigid, axis=1)
    assert np.corrcoef(reach, d3)[0, 1] > 0.3
    stiff = make_twin(robot, dh_error_mm=0, dh_error_deg=0, measurement="base_position", noise_mm=0, seed=0)
    np.testing.assert_allclose(stiff.base_frame_positions(q, payload_kg=3.0), rigid, atol=1e-9)


def test_thermal_growth_scales_lengths(robot, q):
    tw = make_twin(robot, measurement="base_position", thermal=10.0, noise_mm=0, seed=0)
    cold = tw.base_frame_positions(q, temperature=0.0)
    warm = tw.base_frame_positions(q)
    np.testing.assert_allclose(warm, cold * (1 + 10.0 * tw.thermal_coef))
    ramp = tw.base_frame_positions(q, temperature=np.linspace(0, 10, len(q)))
    np.testing.assert_allclose(ramp[0], cold[0]) and np.testing.assert_allclose(ramp[-1], warm[-1])


def test_backlash_bounded_by_half_play(robot, q):
    b = np.deg2rad(0.05)
    tw = make_twin(robot, backlash=b, noise_mm=0, seed=0)
    dq = tw.joint_deviation(q)
    assert np.all(np.abs(dq) <= b / 2 + 1e-15) and np.abs(dq[:, 1]).max() > 0.4 * b


def test_distance_session_offsets(robot, q):
    tw = make_twin(robot, measurement="distance", session_offset_mm=2.0, noise_mm=0.0, seed=0)
    groups = np.repeat([0, 1], 25)
    offs = {"0": 1.0, "1": -2.0}
    L = tw.measure(q, groups=groups, session_offsets=offs)
    base = np.linalg.norm(tw.base_frame_positions(q) - tw.pd, axis=1)
    np.testing.assert_allclose(L - base, np.repeat([1.0, -2.0], 25))


def test_bad_twin_input(robot):
    with pytest.raises(DataError, match="noise_mm"):
        make_twin(robot, noise_mm=-1)
    with pytest.raises(DataError, match="compliance"):
        make_twin(robot, compliance=[1e-6, 2e-6])
    with pytest.raises(DataError, match="measurement"):
        make_twin(robot, measurement="laser")
