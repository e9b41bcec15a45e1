"""Joint compliance and thermal growth identified with the geometry (robocal.calibrate.physics)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator, PhysicsRobot, gravity_torques, segment_inertials
from robocal.calibrate.physics import gravity_torque_basis
from robocal.errors import DataError, IdentifiabilityWarning, ShapeError
from robocal.kinematics.chain_robot import as_chain_robot
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rmse(e):
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


@pytest.fixture(scope="module")
def irb():
    return get("abb_irb120")


def _potential(robot, q, ine, payload_kg, payload_com):
    """Gravity potential -sum m g.x (J) through the robot's own forward kinematics of each centre of mass."""
    from robocal.calibrate.physics import _link_geometry

    w, o, R, t, Rt, tt, rev = _link_geometry(robot, q)
    g = np.array([0.0, 0.0, -9.80665])
    V = np.zeros(len(q))
    for j in range(robot.n_joints):
        x = t[j] + np.einsum("rcm,c->rm", R[j], ine[j, 1:])
        V -= ine[j, 0] * (g @ x) * 1e-3
    xp = tt + np.einsum("rcm,c->rm", Rt, payload_com)
    return V - payload_kg * (g @ xp) * 1e-3


@pytest.mark.parametrize("chain", [False, True])
def test_gravity_torques_are_minus_the_gradient_of_the_potential(irb, chain):
    robot = as_chain_robot(irb) if chain else irb
    q = sample_joints(irb, 20, seed=1)
    ine = np.column_stack([np.linspace(6, 1, 6), np.random.default_rng(0).normal(0, 60, (6, 3))])
    pc = np.array([15.0, -5.0, 40.0])
    tau = gravity_torques(robot, q, ine, 2.5, pc)
    h = 1e-6
    fd = np.column_stack([(_potential(robot, q - h * e, ine, 2.5, pc) - _potential(robot, q + h * e, ine, 2.5, pc))
                          / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(tau, fd, atol=1e-6 * np.abs(tau).max())
    assert np.abs(tau[:, 1]).max() > 10.0  # the shoulder carries tens of N m: the check is not of zeros


def test_gravity_torques_equal_the_twins_independent_model(irb):
    tw = make_twin(irb, dh_error_mm=0, dh_error_deg=0, compliance=1e-5, payload_kg=3.0, payload_com_mm=[10, 0, 20],
                   seed=0)
    q = sample_joints(irb, 30, seed=2)
    tau = gravity_torques(irb, q, segment_inertials(irb, tw.link_mass_kg), 3.0, [10, 0, 20])
    np.testing.assert_allclose(tau, tw.gravity_torques(q), atol=1e-9)


@pytest.mark.parametrize("chain", [False, True])
def test_physics_jacobian_columns_match_finite_differences(irb, chain):
    robot = as_chain_robot(irb) if chain else irb
    ine = segment_inertials(irb, np.linspace(6, 1, 6))
    pr = PhysicsRobot(robot, ine, compliance=range(6), thermal=True, refine_masses=True, payload_kg=3.0,
                      payload_com=[5, 0, 30], backlash=[1, 2, 4], backlash_torque=np.full(6, 2.0), _nominal=irb)
    q = sample_joints(irb, 15, seed=3)
    T = np.linspace(15, 40, 15)
    th = pr.param_vector()
    D0 = robot.n_params
    th[D0:D0 + 6] = [3, 12, 9, 20, 15, 8]  # nonzero compliances: the mass columns are then nonzero too
    th[D0 + 6:D0 + 9] = [150.0, 90.0, 300.0]  # backlash, urad: its torque dependence enters the mass columns
    th[-1] = 11.0
    rb = pr.from_param_vector(th).at(temperature=T)
    cols = np.arange(D0, rb.n_params)
    rows = "pose" if chain else "position"
    J = rb.chain_frames(q, th, check=False).jacobian_t(cols, rows=rows)  # (k, r, M)

    def pos(t):
        cf = rb.chain_frames(q, t, check=False)
        return cf.p if not chain else np.vstack([cf.p, np.zeros_like(cf.p)])

    for j, c in enumerate(cols):
        h = 1e-4 * max(1.0, abs(th[c]))
        tp, tm = th.copy(), th.copy()
        tp[c] += h
        tm[c] -= h
        fd = (pos(tp) - pos(tm)) / (2 * h)
        np.testing.assert_allclose(J[j, :3], fd[:3], atol=1e-7 + 1e-5 * np.abs(fd).max(), err_msg=rb.param_names()[c])


def _fit_twin(robot, twin, n=400, seed=1, **kw):
    q = sample_joints(robot, n, seed=seed, margin=0.05)
    mp = np.random.default_rng(seed).uniform(0.0, 6.0, n)
    y = np.concatenate([twin.measure(q[i:i + 1], payload_kg=mp[i], seed=seed * 1000 + i) for i in range(n)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(robot, measurement="position", compliance=True,
                                  link_masses=segment_inertials(robot, twin.link_mass_kg), **kw).fit(q, y, payload_kg=mp)
    return cal


def test_compliance_identified_with_geometry_predicts_an_unseen_payload(irb):
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, noise_mm=0.02, seed=4)  # model structure = twin's
    cal = _fit_twin(irb, tw)
    ph = cal.physical_
    for j in (2, 3):  # shoulder and elbow carry tens of N m: well determined
        assert ph[f"compliance_j{j}"] == pytest.approx(10.0, rel=0.1), ph
    for j in (4, 5):  # the wrist carries a few N m: its deflection is near the noise, so only the order
        assert 0.0 < ph[f"compliance_j{j}"] < 25.0, ph
    assert "compliance_j1" in cal.fixed_ and "compliance_j6" in cal.fixed_  # vertical axis; axis through the point
    qt = sample_joints(irb, 300, seed=9, margin=0.05)
    for m in (0.0, 15.0):  # 15 kg: 2.5x the heaviest payload of the training data
        e = tw.true_values(qt, payload_kg=m) - cal.predict(qt, payload_kg=m)
        assert _rmse(e) < 0.02, (m, _rmse(e))  # the noise is 0.035 mm 3-D; the deflection at 15 kg ~0.5 mm
    geo = GeometricCalibrator(irb, measurement="position").fit(
        sample_joints(irb, 400, seed=1, margin=0.05), cal.predict(sample_joints(irb, 400, seed=1, margin=0.05),
                                                                   payload_kg=3.0))
    deflect = cal.predict(qt, payload_kg=15.0) - cal.predict(qt, payload_kg=0.0)
    assert _rmse(deflect) > 0.2 and _rmse(geo.predict(qt) - tw.true_values(qt, payload_kg=15.0)) > 0.1


def test_identifiability_warning_names_the_fixed_compliances(irb):
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, seed=0)
    q = sample_joints(irb, 200, seed=1)
    with pytest.warns(IdentifiabilityWarning, match="compliance_j1"):
        GeometricCalibrator(irb, measurement="position", compliance=True, payload_kg=3.0,
                            link_masses=segment_inertials(irb, tw.link_mass_kg)).fit(q, tw.measure(q, seed=2))


def test_compliance_is_inside_the_command_correction(irb):
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, noise_mm=0.02, seed=4)
    cal = _fit_twin(irb, tw)
    qt = sample_joints(irb, 60, seed=11, margin=0.1)
    targets = cal.predict_nominal(qt)
    for m in (0.0, 12.0):
        qc, info = cal.compensate(qt, payload_kg=m, tol=1e-4, return_info=True)
        assert info["converged"].mean() > 0.95
        land = tw.true_values(qc, payload_kg=m) - targets
        open_loop = tw.true_values(qt, payload_kg=m) - targets
        ok = info["converged"]
        assert _rmse(land[ok]) < 0.03 < 0.5 * _rmse(open_loop), (m, _rmse(land[ok]), _rmse(open_loop))
    q0, q12 = cal.compensate(qt, payload_kg=0.0), cal.compensate(qt, payload_kg=12.0)
    assert np.abs(q12 - q0).max() > 1e-4  # a heavier payload: a different command for the same target


def test_thermal_model_removes_most_of_a_warm_up(irb):
    tw = make_twin(irb, compliance=0.0, noise_mm=0.02, thermal_coef=1.2e-5, seed=5)
    q = sample_joints(irb, 300, seed=1, margin=0.05)
    qh = sample_joints(irb, 300, seed=2, margin=0.05)
    T = 20.0 + 15.0 * (1.0 - np.exp(-np.linspace(0, 1, len(q)) / 0.3))
    Th = 20.0 + 15.0 * np.random.default_rng(3).uniform(size=len(qh))
    y = tw.measure(q, temperature=T - 20.0, seed=4)
    cal = GeometricCalibrator(irb, measurement="position", thermal=True).fit(q, y, temperature=T)
    part = tw.true_values(qh, temperature=Th - 20.0) - tw.true_values(qh, temperature=0.0)
    pred = cal.predict(qh, temperature=Th) - cal.predict(qh, temperature=20.0)
    removed = 1.0 - _rmse(part - pred) / _rmse(part)
    assert _rmse(part) > 0.03 and removed > 0.8, (removed, _rmse(part))
    assert cal.physical_["thermal_ppm_per_k"] == pytest.approx(12.0, rel=0.2)


def test_physics_model_saves_and_loads(irb, tmp_path):
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, seed=4)
    cal = _fit_twin(irb, tw, n=150)
    back = GeometricCalibrator.load(cal.save(tmp_path / "cal.json"))
    qt = sample_joints(irb, 40, seed=5)
    np.testing.assert_allclose(back.predict(qt, payload_kg=7.0), cal.predict(qt, payload_kg=7.0), atol=1e-10)
    assert back.physical_ == pytest.approx(cal.physical_)
    d = json.loads((tmp_path / "cal.json").read_text())
    assert d["robot"]["type"] == "physics" and "compliance_j2" in d["param_names"]


# ------------------------------------------------------------------ bad input
def test_compliance_model_without_payload_is_a_clear_error(irb):
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, seed=4)
    cal = _fit_twin(irb, tw, n=150)
    qt = sample_joints(irb, 5, seed=5)
    with pytest.raises(DataError, match="payload"):
        cal.predict(qt)
    with pytest.raises(DataError, match="payload"):
        cal.compensate(qt)
    fixed = _fit_twin(irb, tw, n=150, payload_kg=2.0)  # the documented fixed payload is used when none is given
    np.testing.assert_allclose(fixed.predict(qt), fixed.predict(qt, payload_kg=2.0))
    q = sample_joints(irb, 50, seed=1)
    with pytest.raises(DataError, match="payload"):
        GeometricCalibrator(irb, measurement="position", compliance=True,
                            link_masses=segment_inertials(irb, tw.link_mass_kg)).fit(q, tw.measure(q, seed=1))


@pytest.mark.parametrize("masses, match", [
    (np.array([6, 7, -5, 4, 2, 1.0]), "negative mass for link"),
    (np.array([6, 7, np.nan, 4, 2, 1.0]), "non-finite"),
    (np.array([6, 7, np.inf, 4, 2, 1.0]), "non-finite"),
])
def test_bad_link_masses_are_named(irb, masses, match):
    q = sample_joints(irb, 50, seed=1)
    y = irb.position(q)
    with pytest.raises(DataError, match=match):
        GeometricCalibrator(irb, measurement="base_position", compliance=True, payload_kg=1.0,
                            link_masses=masses).fit(q, y)


def test_bad_payload_and_temperature_values_name_the_rows(irb):
    q = sample_joints(irb, 40, seed=1)
    y = irb.position(q)
    mp = np.full(40, 2.0)
    mp[[3, 17]] = np.nan
    kw = dict(measurement="base_position", link_masses=np.linspace(6, 1, 6))
    with pytest.raises(DataError, match=r"payload_kg has 2 NaN or infinite value\(s\) in rows \[3, 17\]"):
        GeometricCalibrator(irb, compliance=True, **kw).fit(q, y, payload_kg=mp)
    with pytest.raises(DataError, match="negative"):
        GeometricCalibrator(irb, compliance=True, **kw).fit(q, y, payload_kg=-np.ones(40))
    T = np.full(40, 25.0)
    T[5] = np.nan
    with pytest.raises(DataError, match=r"temperature has 1 NaN .* rows \[5\]"):
        GeometricCalibrator(irb, thermal=True, **kw).fit(q, y, temperature=T)
    with pytest.raises(DataError, match="temperature"):
        GeometricCalibrator(irb, thermal=True, **kw).fit(q, y)
    with pytest.raises(ShapeError, match="one value per sample"):
        GeometricCalibrator(irb, compliance=True, **kw).fit(q, y, payload_kg=np.ones(39))
    cal = GeometricCalibrator(irb, **kw).fit(q, y)  # no physics: a payload is refused, not ignored
    with pytest.raises(DataError, match="compliance"):
        cal.predict(q, payload_kg=3.0)
    with pytest.raises(DataError, match="link masses"):  # a robot file without inertials, the mass model asked for
        GeometricCalibrator(irb.replace(inertials=None), measurement="base_position", compliance=True,
                            compliance_model="masses", payload_kg=1.0).fit(q, y)


def test_chain_parameterization_reads_the_masses_in_the_robots_own_frames(irb):
    """A DH robot fitted on the general chain (pose data, URDF-style errors) keeps the DH-frame centres of mass."""
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, seed=0)
    q = sample_joints(irb, 250, seed=1, margin=0.05)
    y = tw.measure(q, seed=2)
    qt = sample_joints(irb, 200, seed=3, margin=0.05)
    ine = segment_inertials(irb, tw.link_mass_kg)
    pred = {}
    for par in ("dh", "chain"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentifiabilityWarning)
            c = GeometricCalibrator(irb, measurement="position", parameterization=par, compliance=True, payload_kg=3.0,
                                    link_masses=ine).fit(q, y)
        pred[par] = c.predict(qt, payload_kg=10.0)
        assert _rmse(tw.true_values(qt, payload_kg=10.0) - pred[par]) < 0.02, par
    assert _rmse(pred["dh"] - pred["chain"]) < 0.005


def test_backlash_term_takes_the_lost_motion_compliance_cannot(irb):
    """1 arcmin of backlash per joint: compliance alone is left 1.5x the noise; with the backlash term near 1x."""
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, backlash=3e-4, com_fraction=[0.5, 0.4, 0.6, 0.35, 0.5, 0.6],
                   seed=0)
    q = sample_joints(irb, 400, seed=1, margin=0.05)
    qh = sample_joints(irb, 400, seed=2, margin=0.05)
    y = tw.measure(q, seed=3)
    yh, nh = tw.measure(qh, seed=4, return_noise=True)
    ratio = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        for bl in (False, True):
            cal = GeometricCalibrator(irb, measurement="position", compliance=True, backlash=bl, payload_kg=3.0,
                                      link_masses=segment_inertials(irb, tw.link_mass_kg)).fit(q, y)
            ratio[bl] = _rmse(yh - cal.predict(qh)) / _rmse(nh)
    assert ratio[False] > 1.4 and ratio[True] < 1.1, ratio
    # shoulder and elbow torques change sign over the workspace: their backlash is identified (twin 300 urad)
    assert cal.physical_["backlash_j2"] == pytest.approx(300.0, rel=0.2)
    assert cal.physical_["backlash_j3"] == pytest.approx(300.0, rel=0.2)
