"""Robot catalog: names, lookup errors, and known geometry of each entry."""

import numpy as np
import pytest

from robocal import robots
from robocal.errors import UnknownNameError
from robocal.kinematics import SerialRobot

EXPECTED = ["abb_irb120", "g3zi", "heavy6", "ur10", "delta"]


# tool position at q = 0 (mm), computed by hand from each entry's published geometry (DH rows, Delta sizes)
HOME = {
    # forward d4 + d6, up d1 + a2 + a3
    "abb_irb120": [302.0 + 72.0, 0.0, 290.0 + 270.0 + 70.0],
    # x = a1 + d3 + a5 + d7 (boom and feed along x), y = d5 + a6, z = -a2 + d6
    "g3zi": [200.0 + 4297.0 + 80.0 + 3058.0, 650.0 + 241.0, 35.0 + 679.5],
    # forward a1 + d4 + d6, up d1 + a2 + a3
    "heavy6": [350.0 + 1650.0 + 240.0, 0.0, 645.0 + 1500.0 + 82.0],
    # x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    "ur10": [-612.0 - 572.3, -(163.941 + 92.2), 127.3 - 115.7],
    # arms horizontal: platform centred below the base at z = -sqrt(Lb^2 - (R + La - r)^2)
    "delta": [0.0, 0.0, -np.sqrt(950.0**2 - (200.0 + 400.0 - 50.0) ** 2)],
}


def test_names_and_lookup():
    assert robots.names() == EXPECTED
    assert set(HOME) == set(EXPECTED)
    assert robots.get("ABB-IRB120").name == "abb_irb120"


@pytest.mark.parametrize("name", EXPECTED)
def test_catalog_robot_home_position_matches_hand_computation(name):
    r = robots.get(name)
    assert r.name == name
    p = np.asarray(r.position(np.zeros((1, r.n_joints))), float).reshape(-1)
    np.testing.assert_allclose(p, HOME[name], rtol=0, atol=1e-9)


def test_unknown_name_lists_known_ones():
    with pytest.raises(UnknownNameError) as info:
        robots.get("kuka_kr6")
    msg = str(info.value)
    assert "kuka_kr6" in msg
    for name in EXPECTED:
        assert name in msg
    with pytest.raises(KeyError):  # UnknownNameError is a KeyError too
        robots.get("nope")
    with pytest.raises(UnknownNameError):
        robots.get(3)


@pytest.mark.parametrize("name", EXPECTED[:4])
def test_serial_entries_are_documented_and_limited(name):
    r = robots.get(name)
    assert isinstance(r, SerialRobot)
    assert r.description and r.source
    assert np.all(np.isfinite(r.limits)) and np.all(r.limits[:, 0] < r.limits[:, 1])
    # the zero configuration is inside the limits of every entry
    assert r.within_limits(np.zeros(r.n_joints))


def test_irb120_home_position():
    # ABB IRB 120 calibration position: flange 374 mm forward, 630 mm up
    np.testing.assert_allclose(robots.get("abb_irb120").position(np.zeros(6)), [374.0, 0.0, 630.0], atol=1e-9)


def test_ur10_zero_configuration():
    # UR zero pose: arm stretched along -x; x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    p = robots.get("ur10").position(np.zeros(6))
    np.testing.assert_allclose(p, [-612 - 572.3, -(163.941 + 92.2), 127.3 - 115.7], atol=1e-9)


def test_g3zi_matches_seed_table():
    r = robots.get("g3zi")
    assert r.n_joints == 7 and r.joint_types == "RRPRRRP"
    np.testing.assert_allclose(r.limits[2], [0, 2200])
    np.testing.assert_allclose(r.limits[6], [0, 1600])
    np.testing.assert_allclose(np.rad2deg(r.limits[[0, 1, 3, 4, 5]]), [[-40, 40], [-50, 40], [-180, 180], [-130, 130], [-12, 58]])
    np.testing.assert_allclose(r.dh[:, 1], [0, 0, 4297, 0, 650, 679.5, 3058])
    np.testing.assert_allclose(r.dh[:, 2], [200, -35, 0, 0, 80, 241, 0])
    assert np.rad2deg(r.dh[2, 0]) == pytest.approx(90.0)  # fixed theta_3
    # fully extended boom and feed move the tool by up to 2200 + 1600 mm
    q0 = np.zeros(7)
    q1 = q0.copy()
    q1[[2, 6]] = [2200.0, 1600.0]
    assert np.linalg.norm(r.position(q1) - r.position(q0)) <= 3800.0 + 1e-9
    assert np.linalg.norm(r.position(q1) - r.position(q0)) > 2200.0


def test_heavy6_reach_and_initial_height():
    r = robots.get("heavy6")
    wrist = r.replace(dh=r.dh - np.array([[0, 0, 0, 0]] * 5 + [[0, 240, 0, 0]]))  # d6 = 0: flange -> wrist centre
    # initial attitude (q = 0): wrist-centre height 2227 mm (seed 004)
    assert wrist.position(np.zeros(6))[2] == pytest.approx(2227.0, abs=1e-9)
    # maximum wrist-centre reach from axis 1 over the arm plane: about 3500 mm
    g = np.linspace(-np.pi, np.pi, 721)
    q2, q3 = np.meshgrid(g, g)
    q = np.zeros((q2.size, 6))
    q[:, 1], q[:, 2] = q2.ravel(), q3.ravel()
    reach = np.hypot(*wrist.position(q)[:, :2].T).max()
    assert reach == pytest.approx(3502.0, abs=2.0)


def test_delta_entry():
    d = robots.get("delta")
    assert type(d).__name__ == "DeltaRobot"
    assert (d.La, d.Lb) == (400.0, 950.0)


def test_describe_rows():
    rows = robots.describe()
    assert [r["name"] for r in rows] == EXPECTED
    for row in rows:
        assert set(row) >= {"name", "kind", "joints", "convention", "reach_mm", "description", "source"}
        assert row["reach_mm"] > 0
    by = {r["name"]: r for r in rows}
    assert by["g3zi"]["joints"] == "7 (RRPRRRP)"
    assert 600 < by["abb_irb120"]["reach_mm"] < 700  # 580 mm wrist reach + 72 mm flange
    assert 3400 < by["heavy6"]["reach_mm"] < 3800


# link inertials: stated masses, centres at the DH segment middles
MASSES = {
    "abb_irb120": [6.0, 7.0, 5.0, 4.0, 2.0, 1.0],
    "heavy6": [300.0, 250.0, 150.0, 40.0, 20.0, 10.0],
    "g3zi": [1500.0, 600.0, 1400.0, 300.0, 250.0, 250.0, 700.0],
}


@pytest.mark.parametrize("name", list(MASSES))
def test_catalog_inertials_are_the_stated_masses_at_segment_middles(name):
    from robocal.calibrate import segment_inertials

    r = robots.get(name)
    np.testing.assert_array_equal(r.inertials[:, 0], MASSES[name])
    np.testing.assert_allclose(r.inertials, segment_inertials(r, MASSES[name]), rtol=0, atol=1e-9)
    assert "segment middles" in r.description and "segment middles" in r.source
    # the centre of link 2 (upper arm / boom base) is the middle between the origins of DH frames 1 and 2, in frame 2
    T1 = r.replace(dh=r.dh[:1], joint_types=r.joint_types[:1], limits=r.limits[:1]).fk(np.zeros(1))
    T2 = r.replace(dh=r.dh[:2], joint_types=r.joint_types[:2], limits=r.limits[:2]).fk(np.zeros(2))
    mid = 0.5 * (T1[:3, 3] + T2[:3, 3])
    np.testing.assert_allclose(T2[:3, :3] @ r.inertials[1, 1:] + T2[:3, 3], mid, atol=1e-9)


def test_irb120_arm_weighs_25_kg_ur10_carries_ur_description_masses_and_delta_none():
    assert robots.get("abb_irb120").inertials[:, 0].sum() == 25.0
    np.testing.assert_array_equal(robots.get("ur10").inertials[:, 0], [7.778, 12.93, 3.87, 1.96, 1.96, 0.202])
    assert getattr(robots.get("delta"), "inertials", None) is None


def test_g3zi_masses_are_the_experiments_default():
    from robocal.experiments.g3zi_aswo_bp import Config

    np.testing.assert_array_equal(robots.get("g3zi").inertials[:, 0], Config().link_mass_kg)
