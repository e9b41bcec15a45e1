"""On the twin: geometric + learned compensation and the closed loop, against the noise level.

Scenario (robocal.experiments.twin_closed_loop.SCENARIO, fixed before measuring):
IRB 120, DH errors +-0.5 mm / +-0.2 deg, joint compliance 1e-5 rad/(N m) under
gravity + 3 kg payload (0.31 mm RMS tool deflection), tracker noise 0.02 mm per
coordinate (0.035 mm 3-D RMSE); 500 LHS training poses, 200 held-out poses.
The default learned model: one GP per residual component in the joint-1 frame
(robocal.calibrate.ResidualModel). The twin here is the smooth one the learned stage
was specified on: link masses at the segment middles, the payload at the tool point,
no backlash (``robocal reproduce twin`` now adds those three to test the physical
model, which leaves the GP's measured landing at 1.52x the noise; tests/experiments
covers that scenario).
"""

import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from robocal.calibrate import ErrorCompensator, GeometricCalibrator, ResidualModel
from robocal.calibrate.compensate import fixed_point_commands
from robocal.experiments.twin_closed_loop import SCENARIO, Config, run_twin_compensation
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


@pytest.fixture(scope="module")
def result():
    return run_twin_compensation(Config(n_train=500, n_test=200, seed=0, backlash_rad=0.0, com_fraction=(0.5,) * 6,
                                        payload_com_mm=(0.0, 0.0, 0.0), physics=False))


def test_scenario_has_non_geometric_errors_well_above_noise(result):
    assert result["noise_rmse_mm"] == pytest.approx(SCENARIO["noise_mm"] * np.sqrt(3), rel=0.15)
    assert 0.1 < result["compliance_deflection_rmse_mm"] < 0.5
    # what geometry cannot explain stays far above the noise: the learned stage has work to do
    assert result["held_out"]["geometric"]["noise_free_rmse_mm"] > 3 * result["noise_rmse_mm"]


def test_geometric_plus_learned_within_1_5x_noise_and_geometric_alone_clearly_worse(result):
    h = result["held_out"]
    best = h["gp_joint1_per_output"]
    assert best["ratio_to_noise"] <= 1.5, best
    assert h["geometric"]["ratio_to_noise"] > 3.0, h["geometric"]
    assert h["geometric"]["rmse_mm"] > 2.5 * best["rmse_mm"]
    assert h["nominal"]["rmse_mm"] > h["geometric"]["rmse_mm"]


def test_closed_loop_lands_within_1_5x_noise(result):
    c = result["closed_loop"]
    best = c["gp_joint1_per_output"]
    # targets the calibrated model cannot reach (stretched arm) are counted apart: at most 1 %
    assert best["n_converged"] >= 0.99 * result["scenario"]["n_test"]
    assert best["true_ratio_to_noise"] <= 1.5, best       # noise-free true landing vs target
    assert best["measured_ratio_to_noise"] <= 1.5, best   # landing as the tracker sees it
    # without the learned stage (or without any calibration) the landings are clearly worse
    assert c["geometric"]["true_rmse_mm"] > 3 * best["true_rmse_mm"]
    assert c["geometric"]["all_true_rmse_mm"] > 2 * best["all_true_rmse_mm"]
    assert c["open_loop_nominal"]["true_rmse_mm"] > 5 * c["geometric"]["true_rmse_mm"]


def _small_setup(n=120, seed=0):
    robot = get("abb_irb120")
    twin = make_twin(robot, measurement="position", compliance=1e-5, payload_kg=3.0, noise_mm=0.02, seed=seed)
    q = sample_joints(robot, n, seed=seed + 1, margin=0.05)
    y = twin.measure(q, seed=seed + 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = GeometricCalibrator(robot, measurement="position", method="lm").fit(q, y)
    return robot, twin, q, cal, cal.residuals(q, y)


def test_residual_model_compensate_matches_error_compensator_compensate():
    """One instrument-frame compensator inside a ResidualModel gives the commands of the compensator itself."""
    robot, twin, q, cal, res = _small_setup()
    with threadpool_limits(limits=1):
        comp = ErrorCompensator(model="gp", gp_subsample=60, seed=0).fit(q, res)
    m = ResidualModel(model="gp", frame="instrument", per_output=False, compensator_params={"gp_subsample": 60},
                      seed=0).fit(q, res)
    qt = sample_joints(robot, 20, seed=9, margin=0.05)
    targets = twin.nominal.replace(base=twin.true.base).position(qt)
    np.testing.assert_allclose(m.predict(qt), comp.predict(qt), atol=1e-12)
    q_lib, info = comp.compensate(cal.robot_, targets, q0=qt, tol=1e-4, return_info=True)
    q_own, own = m.compensate(cal.robot_, targets, q0=qt, tol=1e-4, return_info=True)
    assert info["converged"].all() and own["converged"].all()
    np.testing.assert_allclose(q_own, q_lib, atol=1e-9)
    landing = cal.robot_.position(q_own) + m.predict(q_own)
    assert np.linalg.norm(landing - targets, axis=1).max() < 1e-4


def test_fixed_point_backtracks_on_an_out_of_reach_target():
    """A target 5 mm beyond the arm's reach: no convergence, the best command found, never worse than the start."""
    robot = get("abb_irb120")
    q = np.array([[0.3, 0.2, -np.arctan2(302.0, 70.0) + 0.02, 0.1, 0.4, 0.0]])  # elbow nearly stretched
    p = robot.position(q)
    shoulder = robot.replace(dh=robot.dh[:1], joint_types=robot.joint_types[:1], limits=robot.limits[:1]).fk(q[:, :1])
    c = shoulder[0, :3, 3]
    reach = 270.0 + np.hypot(302.0, 70.0) + 72.0  # upper arm + forearm to wrist + flange, from the shoulder
    far = c + (p[0] - c) / np.linalg.norm(p[0] - c) * (reach + 5.0)
    zero = lambda qq: np.zeros((len(qq), 3))  # noqa: E731
    qc, info = fixed_point_commands(robot, far[None], q, zero, tol=1e-4, max_iter=30)
    assert not info["converged"][0]
    start_err = np.linalg.norm(robot.position(q) - far)
    assert info["predicted_error_mm"][0] <= start_err  # never worse than the start
    # and it ends near the closest reachable point, exactly 5 mm away (the arm fully stretched towards it)
    assert 5.0 - 1e-6 <= info["predicted_error_mm"][0] < 5.5
    assert np.all(qc >= robot.limits[:, 0]) and np.all(qc <= robot.limits[:, 1])
