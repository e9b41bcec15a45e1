"""Pose-input compensation: robocal.calibrate.poses and ErrorCompensator(inputs="pose")."""

import warnings

import numpy as np
import pytest

from robocal.calibrate.compensate import ErrorCompensator
from robocal.calibrate.poses import landing_errors, relative_pose_features, sample_box_poses
from robocal.errors import DataError, ParameterError, ShapeError, UnknownNameError, UnreachableError
from robocal.kinematics.frames import matrix_to_pose, rpy_to_matrix

DOWN = (np.pi, 0.0, 0.0)  # tool pointing down
BOX = ((1600.0, -300.0, 900.0), (2000.0, 300.0, 1200.0))
H = np.deg2rad(15.0)


def _frames(n, seed=0):
    """Random frames in BOX, orientation DOWN * rpy(rel) with rel within +-15 deg; also the truth (pos, rel)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(BOX[0], BOX[1], (n, 3))
    rel = rng.uniform(-H, H, (n, 3))
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    T[:, :3, :3] = rpy_to_matrix(DOWN) @ rpy_to_matrix(rel)
    T[:, :3, 3] = pos
    return T, pos, rel


def _error(pos, rel):
    """A smooth pose-dependent position error (mm), written in the true position and relative angles."""
    x, y, z = ((pos - np.mean(BOX, axis=0)) / 200.0).T
    u, v, w = (rel / H).T
    return np.stack([0.5 * np.sin(x) + 0.3 * u + 0.1 * y * z,
                     0.3 * np.cos(y) + 0.2 * v * w,
                     0.2 * z + 0.2 * np.sin(2 * w) + 0.1 * x * u], axis=1)


@pytest.fixture(scope="module")
def heavy6():
    from robocal.kinematics.ik import ik_dls
    from robocal.kinematics.frames import pose_to_matrix
    from robocal.robots import get

    robot = get("heavy6").replace(tool=np.array([0.0, 0.0, 250.0]))
    T = pose_to_matrix(np.concatenate([np.mean(BOX, axis=0), DOWN])[None])
    q, ok = ik_dls(robot, T, np.deg2rad([0.0, 0.0, 20.0, 0.0, 70.0, 0.0])[None])
    assert ok[0]
    return robot, q[0]


# ------------------------------------------------------------------ features
def test_relative_features_recover_position_and_relative_angles():
    T, pos, rel = _frames(50)
    f = relative_pose_features(T, DOWN)
    assert f.shape == (50, 6)
    np.testing.assert_allclose(f[:, :3], pos, atol=1e-12)
    np.testing.assert_allclose(f[:, 3:], rel, atol=1e-12)
    np.testing.assert_allclose(relative_pose_features(matrix_to_pose(T), DOWN), f, atol=1e-12)  # (N, 6) poses
    ref = relative_pose_features(np.broadcast_to(np.diag([1.0, -1.0, -1.0, 1.0]), (2, 4, 4)), DOWN)
    np.testing.assert_allclose(ref[:, 3:], 0.0, atol=1e-12)  # the reference itself is (0, 0, 0)
    p = matrix_to_pose(T)
    p[:, 3:] = rel  # with the identity reference, a (N, 6) pose is its own feature
    np.testing.assert_allclose(relative_pose_features(p), p, atol=1e-12)


def test_relative_features_are_continuous_where_absolute_angles_wrap():
    T, _, _ = _frames(200, seed=1)
    absolute = matrix_to_pose(T)[:, 3]  # rx around +-pi: jumps by 2 pi across the reference
    assert np.ptp(absolute) > np.pi
    assert np.ptp(relative_pose_features(T, DOWN)[:, 3]) < 2 * H + 1e-9


def test_relative_features_bad_input():
    with pytest.raises(ShapeError, match=r"tool frames \(N, 4, 4\) or poses \(N, 6\)"):
        relative_pose_features(np.zeros((5, 3)))
    with pytest.raises(ShapeError, match="reference_rpy"):
        relative_pose_features(np.zeros((5, 6)), (0.0, 0.0))
    T, _, _ = _frames(3)
    T[1, :3, :3] *= 2.0
    with pytest.raises(DataError, match="not a rigid transform"):
        relative_pose_features(T)
    p = np.zeros((4, 6))
    p[2, 1] = np.nan
    with pytest.raises(DataError, match="NaN"):
        relative_pose_features(p)


# ------------------------------------------------------------------ sampling and landing
def test_sample_box_poses_in_box_on_one_branch(heavy6):
    robot, q_ref = heavy6
    q, T = sample_box_poses(robot, 40, BOX, H, DOWN, q_ref, seed=3)
    assert q.shape == (40, 6) and T.shape == (40, 4, 4)
    f = relative_pose_features(T, DOWN)
    assert np.all(f[:, :3] >= np.array(BOX[0]) - 1e-9) and np.all(f[:, :3] <= np.array(BOX[1]) + 1e-9)
    assert np.all(np.abs(f[:, 3:]) <= H + 1e-9)
    np.testing.assert_allclose(robot.fk(q), T, atol=1e-4)  # the IK solved each target
    assert np.all(np.abs(q - q_ref) < np.pi / 2)  # one branch
    q2, T2 = sample_box_poses(robot, 40, BOX, H, DOWN, q_ref, seed=3)
    np.testing.assert_array_equal(T2, T)
    np.testing.assert_array_equal(q2, q)
    assert not np.allclose(sample_box_poses(robot, 40, BOX, H, DOWN, q_ref, seed=4)[1], T)


def test_sample_box_poses_errors(heavy6):
    robot, q_ref = heavy6
    with pytest.raises(DataError, match="min < max"):
        sample_box_poses(robot, 5, (BOX[1], BOX[0]), H, DOWN, q_ref)
    with pytest.raises(ShapeError, match=r"box_mm.*\(2, 3\)"):
        sample_box_poses(robot, 5, BOX[0], H, DOWN, q_ref)
    with pytest.raises(DataError, match="degrees"):
        sample_box_poses(robot, 5, BOX, 15.0, DOWN, q_ref)
    with pytest.raises(ShapeError, match="q_ref"):
        sample_box_poses(robot, 5, BOX, H, DOWN, q_ref[:5])
    with pytest.raises(DataError, match="positive integer"):
        sample_box_poses(robot, 0, BOX, H, DOWN, q_ref)
    far = ((9000.0, 0.0, 0.0), (9100.0, 100.0, 100.0))  # 9 m away: out of reach
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the IK may warn on its way to the limits
        with pytest.raises(UnreachableError, match="move or shrink the box"):
            sample_box_poses(robot, 5, far, H, DOWN, q_ref, seed=0)


def test_landing_errors_with_the_true_error_as_correction(heavy6):
    """A perfect one-shot correction on a stiff twin without noise lands (almost) on target."""
    from robocal.simulate import make_twin

    robot, q_ref = heavy6
    q, T = sample_box_poses(robot, 20, BOX, H, DOWN, q_ref, seed=5)
    twin = make_twin(robot, dh_error_mm=0.3, dh_error_deg=0.02, measurement="base_position", noise_mm=0.0, seed=1)
    before, before_true = landing_errors(twin, robot, T, q, None, seed=0, return_true=True)
    np.testing.assert_allclose(before, before_true, atol=1e-12)  # no noise
    assert np.linalg.norm(before, axis=1).mean() > 0.1
    after = landing_errors(twin, robot, T, q, before, seed=0)
    # one-shot: the residual is the change of the error over the correction's few tenths of a mm
    assert np.linalg.norm(after, axis=1).mean() < 0.05 * np.linalg.norm(before, axis=1).mean()
    with pytest.raises(ShapeError, match="correction"):
        landing_errors(twin, robot, T, q, before[:, :2], seed=0)
    with pytest.raises(ShapeError, match="q_target"):
        landing_errors(twin, robot, T, q[:5], None, seed=0)


# ------------------------------------------------------------------ ErrorCompensator(inputs="pose")
@pytest.mark.parametrize("model,kw", [("mlp", dict(hidden=(30, 30), epochs=300, lr=3e-3, batch_size=None)),
                                      ("elm", dict(hidden=200))])
def test_pose_input_fit_predicts_a_smooth_pose_error(model, kw):
    T, pos, rel = _frames(500, seed=2)
    Tt, post, relt = _frames(200, seed=3)
    Y, Yt = _error(pos, rel), _error(post, relt)
    est = ErrorCompensator(model=model, inputs="pose", reference_rpy=DOWN, seed=0, **kw).fit(T, Y)
    assert est.n_features_in_ == 6 and est.n_outputs_ == 3
    pred = est.predict(Tt)
    assert pred.shape == (200, 3)
    rmse = float(np.sqrt(np.mean((pred - Yt) ** 2)))
    assert rmse < 0.2 * Yt.std(), rmse  # measured: mlp 0.095, elm 0.16 of the std
    np.testing.assert_allclose(est.predict(matrix_to_pose(Tt)), pred, atol=1e-9)  # (M, 6) poses, same features


def test_the_reference_orientation_matters():
    """Around a tool pointing down, absolute angles wrap at +-pi; relative to the reference they do not."""
    T, pos, rel = _frames(500, seed=2)
    Tt, post, relt = _frames(200, seed=3)
    Y, Yt = _error(pos, rel), _error(post, relt)
    rmse = {}
    for name, ref in (("down", DOWN), ("identity", (0.0, 0.0, 0.0))):
        est = ErrorCompensator(model="elm", hidden=200, inputs="pose", reference_rpy=ref, seed=0).fit(T, Y)
        rmse[name] = float(np.sqrt(np.mean((est.predict(Tt) - Yt) ** 2)))
    assert rmse["down"] < 0.7 * rmse["identity"], rmse  # measured 0.16 vs 0.32 of the std


def test_pose_input_equals_joint_input_on_the_features():
    """inputs='pose' is exactly inputs='joints' fitted on relative_pose_features."""
    T, pos, rel = _frames(120, seed=4)
    Y = _error(pos, rel)
    kw = dict(model="mlp", hidden=(8,), epochs=20, batch_size=None, seed=0)
    a = ErrorCompensator(inputs="pose", reference_rpy=DOWN, **kw).fit(T, Y)
    b = ErrorCompensator(**kw).fit(relative_pose_features(T, DOWN), Y)
    np.testing.assert_array_equal(a.predict(T), b.predict(relative_pose_features(T, DOWN)))


@pytest.mark.parametrize("model", ["mlp", "elm", "gp"])
def test_pose_compensator_save_load_exact(tmp_path, model):
    T, pos, rel = _frames(60, seed=5)
    Y = _error(pos, rel)
    kw = {"mlp": dict(hidden=(5,), epochs=5, batch_size=None), "elm": dict(hidden=20), "gp": dict(gp_subsample=60)}
    est = ErrorCompensator(model=model, inputs="pose", reference_rpy=DOWN, seed=0, **kw[model]).fit(T, Y)
    back = ErrorCompensator.load(est.save(tmp_path / "pose.pt"))
    assert back.get_params() == est.get_params()
    assert back.inputs == "pose" and back.reference_rpy == DOWN and isinstance(back.reference_rpy, tuple)
    np.testing.assert_array_equal(back.predict(T), est.predict(T))


def test_pose_compensator_bad_input():
    T, pos, rel = _frames(40, seed=6)
    Y = _error(pos, rel)
    est = ErrorCompensator(model="elm", hidden=10, inputs="pose", reference_rpy=DOWN, seed=0)
    with pytest.raises(ShapeError, match=r"tool frames \(N, 4, 4\) or poses \(N, 6\).*inputs='joints'"):
        est.fit(T[:, :3, 3], Y)
    est.fit(T, Y)
    with pytest.raises(ShapeError, match=r"\(N, 4, 4\) or poses \(N, 6\)"):
        est.predict(np.zeros((3, 7)))
    bad = T.copy()
    bad[0, 3, 0] = 1.0
    with pytest.raises(DataError, match="not a rigid transform"):
        est.predict(bad)
    with pytest.raises(DataError, match="compensate\\(\\) iterates joint commands and needs a compensator with "
                                        "inputs='joints'"):
        est.compensate(object(), np.zeros((2, 6)))
    with pytest.raises(UnknownNameError, match="inputs 'cartesian'"):
        ErrorCompensator(inputs="cartesian").fit(T, Y)
    with pytest.raises(ParameterError, match="reference_rpy"):
        ErrorCompensator(model="elm", hidden=5, inputs="pose", reference_rpy=(0.0, 1.0)).fit(T, Y)
    with pytest.raises(ParameterError, match="reference_rpy"):
        ErrorCompensator(model="elm", hidden=5, inputs="pose", reference_rpy=(0.0, np.nan, 0.0)).fit(T, Y)


def test_correct_cartesian_takes_poses_and_frames():
    T, pos, rel = _frames(150, seed=7)
    Y = 0.1 * _error(pos, rel)  # small errors: the fixed point converges fast
    est = ErrorCompensator(model="elm", hidden=100, inputs="pose", reference_rpy=DOWN, seed=0).fit(T, Y)
    targets = T[:5]
    x = est.correct_cartesian(matrix_to_pose(targets))
    assert x.shape == (5, 6)
    np.testing.assert_allclose(x[:, :3] + est.predict(x), targets[:, :3, 3], atol=1e-3)  # lands on target
    np.testing.assert_allclose(x[:, 3:], matrix_to_pose(targets)[:, 3:])  # orientation kept
    Tx = est.correct_cartesian(targets)
    assert Tx.shape == (5, 4, 4)
    np.testing.assert_allclose(Tx[:, :3, 3], x[:, :3], atol=1e-9)
    np.testing.assert_allclose(Tx[:, :3, :3], targets[:, :3, :3])
