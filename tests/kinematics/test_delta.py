"""Delta robot kinematics: closed-form IK/FK, error model, Jacobians, workspace."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robocal.errors import DataError, ShapeError, UnreachableError
from robocal.kinematics.delta import (
    ERROR_PARAM_NAMES,
    DeltaErrors,
    DeltaRobot,
    DeltaWorkspace,
    default_delta,
)

ROB = default_delta()
ERR = DeltaErrors.random(3, phi_range_deg=(0.0, 0.1))


def test_default_dimensions():
    assert (ROB.R, ROB.r, ROB.La, ROB.Lb) == (200.0, 50.0, 400.0, 950.0)
    # home pose: all arms horizontal -> platform centred below the base
    P = ROB.fk(np.zeros((1, 3)))
    expected_z = -np.sqrt(950.0**2 - (200.0 + 400.0 - 50.0) ** 2)
    np.testing.assert_allclose(P[0], [0.0, 0.0, expected_z], atol=1e-9)


def test_ik_fk_round_trip_on_workspace_grid():
    P = ROB.workspace.grid(8, 24, 8)
    th = ROB.ik(P)
    assert np.abs(ROB.fk(th) - P).max() < 1e-9
    np.testing.assert_array_equal(ROB.position(th), ROB.fk(th))


def test_ik_matches_published_tangent_half_angle_root():
    P = ROB.workspace.sample(200, seed=1)
    th = ROB.ik(P)
    d = ROB.R - ROB.r
    x, y, z = P.T
    ref = []
    for ph in ROB.phi:
        s = x * np.cos(ph) + y * np.sin(ph)
        E = 2 * ROB.La * (d - s)
        F = 2 * ROB.La * z
        G = x**2 + y**2 + z**2 + d**2 + ROB.La**2 - ROB.Lb**2 - 2 * d * s
        ref.append(2 * np.arctan((-F - np.sqrt(E**2 + F**2 - G**2)) / (G - E)))
    np.testing.assert_allclose(th, np.array(ref).T, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(np.deg2rad(-15.0), np.deg2rad(70.0)), min_size=3, max_size=3),
)
def test_fk_then_ik_returns_the_angles(theta):
    th = np.array([theta])
    P, ok = ROB.fk_reachable(th)
    if not ok.all():  # only assembled poses have an inverse
        return
    t2, ok2 = ROB.ik_reachable(P)
    assert ok2.all()
    np.testing.assert_allclose(t2, th, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(np.deg2rad(-15.0), np.deg2rad(70.0)), min_size=3, max_size=3))
def test_fk_then_ik_of_true_robot_returns_the_commands(theta):
    th = np.array([theta])
    P, ok = ROB.fk_reachable(th, ERR)
    if not ok.all():
        return
    t2, ok2 = ROB.ik_reachable(P, ERR)
    assert ok2.all()
    np.testing.assert_allclose(t2, th, atol=1e-9)


def test_true_robot_ik_round_trip_and_error_size():
    P = ROB.workspace.sample(500, seed=2)
    th_ideal = ROB.ik(P)
    miss = np.linalg.norm(ROB.fk_actual(th_ideal, ERR) - P, axis=1)
    # 0.1 deg on a 400 mm arm is ~0.7 mm: errors are of that order, never zero
    assert 0.1 < miss.mean() < 3.0
    th = ROB.ik(P, ERR)
    assert np.abs(ROB.fk_actual(th, ERR) - P).max() < 1e-9


def test_batch_equals_loop():
    P = ROB.workspace.sample(50, seed=4)
    th = ROB.ik(P, ERR)
    loop_th = np.vstack([ROB.ik(p[None], ERR) for p in P])
    np.testing.assert_array_equal(th, loop_th)
    loop_P = np.vstack([ROB.fk(t[None], ERR) for t in th])
    np.testing.assert_allclose(ROB.fk(th, ERR), loop_P, atol=1e-9)


def test_unreachable_target_names_target_and_chain():
    P = np.array([[0.0, 0.0, -900.0], [0.0, 0.0, -900.0], [2000.0, 0.0, -900.0]])
    with pytest.raises(UnreachableError, match=r"row\(s\) 2.*P\[2\].*chain \d"):
        ROB.ik(P)
    th, ok = ROB.ik_reachable(P)
    assert ok[:2].all() and not ok[2].any()
    assert np.isnan(th[2]).all() and np.isfinite(th[:2]).all()


def test_target_needing_angle_beyond_limits_is_reported():
    tight = ROB.replace(limits=np.deg2rad([[-40.0, 20.0]] * 3))
    with pytest.raises(UnreachableError, match=r"chain \d would need theta = .* outside its limits"):
        tight.ik([[0.0, 0.0, -1100.0]])


def test_fk_that_cannot_assemble_raises():
    # short passive arms (300 mm): at theta = 0 the sphere centres lie 550 mm out, too far to meet;
    # folded down by 80 deg they lie 120 mm out and meet
    short = ROB.replace(Lb=300.0)
    th = np.deg2rad([[80.0, 80.0, 80.0], [0.0, 0.0, 0.0]])
    P, ok = short.fk_reachable(th)
    assert ok[0] and not ok[1] and np.isnan(P[1]).all()
    with pytest.raises(UnreachableError, match=r"row\(s\) 1"):
        short.fk(th)


def test_jacobian_matches_central_differences():
    th = ROB.ik(ROB.workspace.sample(20, seed=5))
    J = ROB.jacobian(th, ERR)
    h = 1e-6
    Jfd = np.stack(
        [(ROB.fk(th + h * np.eye(3)[k], ERR) - ROB.fk(th - h * np.eye(3)[k], ERR)) / (2 * h) for k in range(3)],
        axis=-1,
    )
    assert np.abs(J - Jfd).max() / np.abs(J).max() < 1e-6


def test_error_jacobian_matches_central_differences_for_every_parameter():
    th = ROB.ik(ROB.workspace.sample(10, seed=6))
    J = ROB.error_jacobian(th, ERR)
    assert J.shape == (10, 3, len(ERROR_PARAM_NAMES))
    v0 = ERR.vector()
    h = 1e-6
    for k, name in enumerate(ERROR_PARAM_NAMES):
        vp, vm = v0.copy(), v0.copy()
        vp[k] += h
        vm[k] -= h
        fd = (ROB.fk_actual(th, DeltaErrors.from_vector(vp)) - ROB.fk_actual(th, DeltaErrors.from_vector(vm))) / (2 * h)
        scale = max(np.abs(J[:, :, k]).max(), 1e-3)
        assert np.abs(J[:, :, k] - fd).max() / scale < 1e-6, name


def test_first_order_model_predicts_small_errors():
    th = ROB.ik(ROB.workspace.sample(100, seed=7))
    small = DeltaErrors.random(8)
    pred = np.einsum("mkj,j->mk", ROB.error_jacobian(th), small.vector())
    exact = ROB.fk_actual(th, small) - ROB.fk(th)
    # second-order remainder for ~1 mm errors is micrometres
    assert np.abs(pred - exact).max() < 0.01 * np.abs(exact).max()


def test_errors_random_seeded_and_in_range():
    a, b = DeltaErrors.random(11), DeltaErrors.random(11)
    np.testing.assert_array_equal(a.vector(), b.vector())
    assert not np.array_equal(a.vector(), DeltaErrors.random(12).vector())
    for v in (a.dR, a.dr, a.dLa, a.dLb, a.clearance):
        assert v.min() >= 0 and v.max() <= 0.1
    assert np.rad2deg(a.dtheta).max() <= 0.1 and a.dtheta.min() >= 0
    assert np.all(a.dphi == 0)
    np.testing.assert_allclose(a.dc, a.clearance.sum(axis=1))
    assert DeltaErrors.from_vector(a.vector()).vector() == pytest.approx(a.vector())


def test_clearance_lengthens_passive_arm():
    th = np.zeros((1, 3))
    c = DeltaErrors(clearance=np.full((3, 2), 0.05))
    same = DeltaErrors(dLb=np.full(3, 0.1))
    np.testing.assert_allclose(ROB.fk_actual(th, c), ROB.fk_actual(th, same), atol=1e-12)


def test_bad_inputs_give_clear_errors():
    with pytest.raises(ShapeError, match="P must have 3 columns"):
        ROB.ik(np.zeros((4, 2)))
    with pytest.raises(DataError, match="NaN"):
        ROB.fk([[0.0, np.nan, 0.0]])
    with pytest.raises(DataError, match="La must be positive"):
        DeltaRobot(R=200, r=50, La=-1, Lb=950)
    with pytest.raises(ShapeError, match="dR must be"):
        DeltaErrors(dR=[1.0, 2.0])
    with pytest.raises(DataError, match="clearance must be finite and non-negative"):
        DeltaErrors(clearance=-np.ones((3, 2)))
    with pytest.raises(DataError, match="needs errors"):
        ROB.fk_actual(np.zeros((1, 3)), None)
    with pytest.raises(DataError, match="z_min < z_max"):
        DeltaWorkspace(300, -800, -1100)


def test_degrees_passed_as_radians_warn():
    from robocal.errors import UnitsWarning

    with pytest.warns(UnitsWarning):
        ROB.fk_reachable(np.array([[10.0, 20.0, 30.0]]))  # fk_reachable does not warn ...
        ROB.fk(np.array([[10.0, 20.0, 30.0]]))  # ... fk does (then fails to assemble or not)


def test_workspace_sampler_seeded_inside_and_reachable():
    ws = ROB.workspace
    a = ws.sample(2000, seed=9)
    np.testing.assert_array_equal(a, ws.sample(2000, seed=9))
    assert ws.contains(a).all()
    assert not ws.contains([[ws.radius + 1.0, 0.0, -900.0]]).any()
    # the whole workspace (grid incl. border) is reachable for the nominal and a worst-case true robot
    worst = DeltaErrors(dR=np.full(3, 0.1), dr=np.full(3, 0.1), dLa=np.full(3, 0.1), dLb=np.full(3, 0.1),
                        dtheta=np.full(3, np.deg2rad(0.1)), clearance=np.full((3, 2), 0.1))
    g = ws.grid(10, 36, 10)
    assert ROB.ik_reachable(g)[1].all() and ROB.ik_reachable(g, worst)[1].all()
