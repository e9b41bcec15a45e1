"""Sampling plans, batched DLS IK and the dataset writer."""

import json

import numpy as np
import pandas as pd
import pytest

from robocal.errors import DataError, UnreachableError
from robocal.robots import get
from robocal.simulate import ik_dls, sample_cartesian, sample_joints, simulate_dataset


@pytest.fixture(scope="module")
def robot():
    return get("abb_irb120")


@pytest.mark.parametrize("method", ["lhs", "mc"])
def test_joint_samples_within_limits_and_seeded(robot, method):
    q = sample_joints(robot, 64, method=method, seed=7)
    lim = np.asarray(robot.limits)
    assert q.shape == (64, 6) and np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    np.testing.assert_array_equal(q, sample_joints(robot, 64, method=method, seed=7))
    assert not np.allclose(q, sample_joints(robot, 64, method=method, seed=8))


def test_latin_hypercube_stratifies_each_joint(robot):
    n = 40
    q = sample_joints(robot, n, method="lhs", seed=0)
    lim = np.asarray(robot.limits)
    u = (q - lim[:, 0]) / (lim[:, 1] - lim[:, 0])
    for j in range(6):  # exactly one sample per 1/n stratum
        assert np.array_equal(np.sort(np.floor(u[:, j] * n).astype(int)), np.arange(n))


def test_ik_dls_recovers_reachable_frames(robot):
    q_true = sample_joints(robot, 30, seed=1, margin=0.15)
    T = robot.fk(q_true)
    q, ok = ik_dls(robot, T, q_true + 0.2)
    assert ok.mean() >= 0.9
    np.testing.assert_allclose(robot.position(q[ok]), T[ok, :3, 3], atol=1e-4)


def test_ik_dls_position_only_on_a_redundant_chain():
    """7 joints, 3-D targets: J^T J is rank 3; the damping floor keeps the solve regular (it was singular)."""
    g3 = get("g3zi")
    q_true = sample_joints(g3, 200, seed=0, margin=0.05)
    t = g3.position(q_true)
    q, ok = ik_dls(g3, t, position_only=True, max_iter=200)
    assert np.all(np.isfinite(q)) and ok.mean() >= 0.8
    assert np.linalg.norm(g3.position(q[ok]) - t[ok], axis=1).max() < 1e-2


def test_cartesian_plan_reaches_box(robot):
    box = np.array([[300.0, -150.0, 300.0], [450.0, 150.0, 500.0]])
    q, T = sample_cartesian(robot, 20, box=box, orientation=(np.pi, 0.0, 0.0), orientation_range_deg=(20, 20, 60),
                            seed=2)
    assert len(q) >= 15
    p = robot.position(q)
    assert np.all(p >= box[0] - 1e-3) and np.all(p <= box[1] + 1e-3)
    np.testing.assert_allclose(robot.fk(q)[:, :3, :3], T[:, :3, :3], atol=1e-6)
    with pytest.raises(UnreachableError, match="reachable"):
        sample_cartesian(robot, 5, box=[[5000, 5000, 5000], [5100, 5100, 5100]], restarts=1, seed=0)


def test_simulate_dataset_writes_csv_and_truth(robot, tmp_path):
    paths = simulate_dataset(robot, n=30, measurement="distance", out_dir=tmp_path, n_sessions=3,
                             session_offset_mm=1.0, seed=5)
    df = pd.read_csv(paths[0])
    truth = json.loads(paths[1].read_text())
    assert list(df.columns) == [f"q{i}" for i in range(1, 7)] + ["x", "y", "z", "L", "run", "temperature_k"]
    assert sorted(df["run"].unique()) == [0, 1, 2] and truth["measurement"] == "distance"
    q = np.deg2rad(df[[f"q{i}" for i in range(1, 7)]].to_numpy())
    np.testing.assert_allclose(robot.position(q), df[["x", "y", "z"]].to_numpy(), atol=1e-6)
    # the truth reproduces the noise-free length to within the noise
    true = robot.replace(dh=np.array(truth["true_dh"]))
    L0 = np.linalg.norm(true.position(q) - np.array(truth["pd_mm"]), axis=1)
    offs = np.array([truth["session_offsets_mm"][str(r)] for r in df["run"]])
    assert np.abs(df["L"].to_numpy() - L0 - offs).max() < 6 * truth["noise_mm"]
    again = simulate_dataset(robot, n=30, measurement="distance", out_dir=tmp_path / "b", n_sessions=3,
                             session_offset_mm=1.0, seed=5)
    assert again[0].read_text() == paths[0].read_text()
    with pytest.raises(DataError, match="measurement"):
        simulate_dataset(robot, n=5, measurement="laser", out_dir=tmp_path)


def test_simulate_position_dataset_columns(robot, tmp_path):
    csv_path, _ = simulate_dataset(robot, n=12, measurement="position", out_dir=tmp_path, seed=1)
    df = pd.read_csv(csv_path)
    assert {"x", "y", "z", "x_nom", "y_nom", "z_nom"} <= set(df.columns)
    q = np.deg2rad(df[[f"q{i}" for i in range(1, 7)]].to_numpy())
    np.testing.assert_allclose(robot.position(q), df[["x_nom", "y_nom", "z_nom"]].to_numpy(), atol=1e-6)
    # measured positions are in the tracker frame, 2 m away
    assert np.linalg.norm(df[["x", "y", "z"]].mean() - df[["x_nom", "y_nom", "z_nom"]].mean().to_numpy()) > 1000
