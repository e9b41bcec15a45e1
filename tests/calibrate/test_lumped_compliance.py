"""Lumped gravity compliance: compliance x mass-moment products identified without a mass table (issue 24).

``GeometricCalibrator(compliance=True)`` on a robot with no link masses builds
``PhysicsRobot(..., lumped=True)``: per compliant joint, coefficients of the
gravity moments of unit mass and unit mass moment of every loading link, plus
the compliance itself on the payload's (known) torque.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from robocal.calibrate import GeometricCalibrator, PhysicsRobot, gravity_torques, segment_inertials
from robocal.calibrate.physics import LUMPED_COMPONENTS, lumped_coefficients, lumped_terms, lumped_torque_basis
from robocal.errors import DataError, IdentifiabilityWarning
from robocal.kinematics.chain_robot import as_chain_robot
from robocal.robots import get
from robocal.simulate import make_twin, sample_joints


def _rmse(e) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=1))))


@pytest.fixture(scope="module")
def irb():
    return get("abb_irb120")


@pytest.fixture(scope="module")
def bare(irb):
    """The IRB 120 without its mass table."""
    return irb.replace(inertials=None)


def _idx(pr, prefix: str) -> np.ndarray:
    """Indices of the parameters named ``prefix...`` in ``pr``'s vector."""
    return np.array([i for i, nm in enumerate(pr.param_names()) if nm.startswith(prefix)], int)


def _full_terms(n: int) -> np.ndarray:
    return np.array([(j, k, a) for j in range(n) for k in range(j, n) for a in range(len(LUMPED_COMPONENTS))])


@pytest.mark.parametrize("chain", [False, True])
def test_full_lumped_basis_with_true_products_is_the_mass_tables_deflection(irb, chain):
    """With every component of every loading link and the coefficients c_j |g| m_k, c_j |g| m_k r_k, the lumped
    deflection is c_j tau_j of the mass table exactly (any centres of mass, a payload off the tool point)."""
    robot = as_chain_robot(irb) if chain else irb
    ine = np.column_stack([np.linspace(6, 1, 6), np.random.default_rng(0).normal(0, 60, (6, 3))])
    c = np.array([3.0, 12.0, 9.0, 20.0, 15.0, 8.0])
    full = _full_terms(6)
    pc = [10.0, -5.0, 30.0]
    pr = PhysicsRobot(robot, None, compliance=range(6), lumped=full, payload_kg=2.0, payload_com=pc, _nominal=irb)
    th = pr.param_vector()
    D0 = robot.n_params
    th[_idx(pr, "compliance_")] = c
    th[_idx(pr, "lumped_")] = lumped_coefficients(ine, full, c)
    q = sample_joints(irb, 20, seed=1)
    tau = gravity_torques(irb, q, ine, 2.0, pc)
    np.testing.assert_allclose(pr.deflection(q, th), 1e-6 * c * tau, atol=1e-12 * np.abs(1e-6 * c * tau).max())
    # the masses-and-moments model of the same robot gives the same positions
    mass = PhysicsRobot(robot, ine, compliance=range(6), payload_kg=2.0, payload_com=pc, _nominal=irb)
    tm = mass.param_vector()
    tm[D0:D0 + 6] = c
    np.testing.assert_allclose(pr.position(q, th), mass.position(q, tm), atol=1e-9)


def test_structural_reduction_spans_the_full_basis(irb):
    """lumped_terms drops only functions that the kept ones span: the full set's least-squares fit by the reduced
    set is exact over random joint values, and a vertical first axis keeps no term."""
    T = lumped_terms(irb, range(6))
    assert T.shape[1] == 3 and 0 < len(T) < len(_full_terms(6))
    assert not np.any(T[:, 0] == 0)  # joint 1 (vertical) carries no gravity torque
    q = sample_joints(irb, 200, seed=5)
    F_full = lumped_torque_basis(irb, q, _full_terms(6))
    F_red = lumped_torque_basis(irb, q, T)
    for j in range(6):
        A, B = F_red[:, T[:, 0] == j], F_full[:, _full_terms(6)[:, 0] == j]
        if A.shape[1] == 0:
            assert np.abs(B).max() < 1e-12
            continue
        coef, *_ = np.linalg.lstsq(A, B, rcond=None)
        assert np.abs(A @ coef - B).max() < 1e-9 * max(np.abs(B).max(), 1.0)
        assert np.linalg.matrix_rank(A) == A.shape[1]


@pytest.mark.parametrize("name, chain", [("abb_irb120", False), ("abb_irb120", True), ("g3zi", False)])
def test_lumped_jacobian_columns_match_finite_differences(name, chain):
    """Compliance (payload), lumped and thermal columns, with a payload and a temperature per sample (g3zi: two
    prismatic joints)."""
    given = get(name)
    robot = as_chain_robot(given) if chain else given
    n = given.n_joints
    pr = PhysicsRobot(robot, None, compliance=range(n), lumped=True, thermal=True, payload_com=[5, 0, 30],
                      _nominal=given)
    q = sample_joints(given, 15, seed=3)
    D0 = robot.n_params
    th = pr.param_vector()
    rng = np.random.default_rng(7)
    th[_idx(pr, "compliance_")] = rng.uniform(3.0, 20.0, n)
    lump = _idx(pr, "lumped_")
    th[lump] = rng.normal(0.0, 300.0, lump.size)  # urad / m and urad: deflections of ~1e-4 rad
    th[_idx(pr, "thermal_")] = 11.0
    rb = pr.from_param_vector(th).at(payload_kg=np.linspace(0.0, 6.0, 15), temperature=np.linspace(15, 40, 15))
    cols = np.arange(D0, rb.n_params)
    rows = "pose" if chain else "position"
    J = rb.chain_frames(q, th, check=False).jacobian_t(cols, rows=rows)  # (k, r, M)
    assert np.abs(J[lump - D0]).max() > 0 and np.abs(J[_idx(pr, "compliance_j2") - D0]).max() > 0

    def pos(t):
        return rb.chain_frames(q, t, check=False).p

    for j, c in enumerate(cols):
        h = 1e-3 * max(1.0, abs(th[c]))
        tp, tm = th.copy(), th.copy()
        tp[c] += h
        tm[c] -= h
        fd = (pos(tp) - pos(tm)) / (2 * h)
        np.testing.assert_allclose(J[j, :3], fd, atol=1e-9 + 1e-6 * np.abs(fd).max(), err_msg=rb.param_names()[c])


def _fit(robot, q, y, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        return GeometricCalibrator(robot, measurement="position", **kw)


def test_twin_with_compliance_calibrated_without_masses_reaches_the_noise_floor(irb, bare):
    """compliance=True on a robot with no mass table switches to the lumped model: held out within 1.1x the
    noise floor, where the geometry alone is clearly worse."""
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, seed=0)
    q = sample_joints(irb, 300, seed=10, margin=0.05)
    y = tw.measure(q, seed=20)
    qt = sample_joints(irb, 300, seed=30, margin=0.05)
    yt, noise = tw.measure(qt, seed=40, return_noise=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(bare, measurement="position", compliance=True, payload_kg=3.0).fit(q, y)
        geo = GeometricCalibrator(bare, measurement="position").fit(q, y)
    floor = _rmse(noise)
    assert cal.robot_.model == "lumped"
    assert _rmse(yt - cal.predict(qt)) <= 1.1 * floor, (_rmse(yt - cal.predict(qt)), floor)
    assert _rmse(yt - geo.predict(qt)) > 1.5 * floor
    ph = cal.physical_
    assert any(k.startswith("lumped_j2_l3_") for k in ph) and "compliance_j2" in ph
    units = cal.robot_.physical_units
    assert units["lumped_j2_l2_m"] == "urad/m" and units["compliance_j2"] == "urad/Nm"
    assert {units[k] for k in ph if k.startswith("lumped_") and not k.endswith("_m")} == {"urad"}
    # one payload: it acts like a heavier last link, so a compliance is not separable from the lumped terms, and
    # the identifiability test says so (it fixes the compliance, named with the terms it is merged with)
    for j in (2, 3):
        assert f"compliance_j{j}" in cal.fixed_ and f"compliance_j{j}" not in cal.identified_
        assert any(m.startswith(f"lumped_j{j}_") for m in cal.merged_[f"compliance_j{j}"]), cal.merged_
    # the mass table is asked for only where the model needs one
    with pytest.raises(DataError, match="link masses"):
        GeometricCalibrator(bare, measurement="position", compliance=True, compliance_model="masses",
                            payload_kg=3.0).fit(q, y)
    with pytest.raises(DataError, match="backlash"):
        GeometricCalibrator(bare, measurement="position", compliance=True, backlash=True, payload_kg=3.0).fit(q, y)


def test_lumped_model_is_chosen_explicitly_with_masses_known(irb):
    """compliance_model='lumped' ignores a mass table the robot has; 'auto' keeps the mass table."""
    tw = make_twin(irb, compliance=1e-5, payload_kg=3.0, seed=1)
    q = sample_joints(irb, 120, seed=2, margin=0.05)
    y = tw.measure(q, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        lump = GeometricCalibrator(irb, measurement="position", compliance=True, payload_kg=3.0,
                                   compliance_model="lumped").fit(q, y)
        auto = GeometricCalibrator(irb, measurement="position", compliance=True, payload_kg=3.0).fit(q, y)
    assert lump.robot_.model == "lumped" and any(k.startswith("lumped_") for k in lump.physical_)
    assert auto.robot_.model == "masses" and not any(k.startswith("lumped_") for k in auto.physical_)


def _payload_data(tw, robot, n, payloads, seed):
    q = sample_joints(robot, n, seed=seed, margin=0.05)
    mp = np.repeat(np.asarray(payloads, float), n // len(payloads))
    y = np.concatenate([tw.measure(q[mp == m], payload_kg=m, seed=seed + 1 + i) for i, m in enumerate(payloads)])
    return q, y, mp


def test_varying_payloads_identify_the_compliance_and_predict_an_unseen_payload(irb, bare):
    """Three payloads in training (0, 3, 6 kg): the payload term identifies c_j itself; the model predicts 10 kg,
    never measured, within 1.1x the noise floor."""
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, seed=0)
    q, y, mp = _payload_data(tw, irb, 300, [0.0, 3.0, 6.0], 10)
    qt = sample_joints(irb, 300, seed=30, margin=0.05)
    yt, noise = tw.measure(qt, payload_kg=10.0, seed=40, return_noise=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(bare, measurement="position", compliance=True).fit(q, y, payload_kg=mp)
    floor = _rmse(noise)
    err = _rmse(yt - cal.predict(qt, payload_kg=10.0))
    assert err <= 1.1 * floor, (err, floor)
    for j in (2, 3):  # 10 urad / (N m) on the loaded shoulder and elbow
        tol = max(3 * cal.std_errors_[f"compliance_j{j}"], 0.5)
        assert cal.physical_[f"compliance_j{j}"] == pytest.approx(10.0, abs=tol)
    assert cal.physical_["compliance_j2"] == pytest.approx(10.0, rel=0.1)


def test_lumped_calibration_saves_loads_and_predicts_identically(irb, bare, tmp_path):
    tw = make_twin(irb, compliance=1e-5, payload_kg=0.0, thermal=0.0, seed=2)
    q, y, mp = _payload_data(tw, irb, 150, [1.0, 5.0], 50)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = GeometricCalibrator(bare, measurement="position", compliance=True).fit(q, y, payload_kg=mp)
    path = tmp_path / "lumped.json"
    cal.save(path)
    back = GeometricCalibrator.load(path)
    qt = sample_joints(irb, 40, seed=9)
    for m in (0.0, 4.0, 8.0):
        np.testing.assert_array_equal(back.predict(qt, payload_kg=m), cal.predict(qt, payload_kg=m))
    assert back.physical_ == cal.physical_ and back.robot_.model == "lumped"
    np.testing.assert_array_equal(back.robot_.lumped_terms, cal.robot_.lumped_terms)
    d = json.loads(path.read_text())["robot"]
    assert d["lumped_terms"][0][2] in LUMPED_COMPONENTS and d["lumped_terms"][0][0] >= 1  # 1-based, named
    # the robot alone round-trips too
    pr = PhysicsRobot.from_dict(json.loads(json.dumps(cal.robot_.to_dict())))
    np.testing.assert_array_equal(pr.at(payload_kg=2.0).position(qt), cal.robot_.at(payload_kg=2.0).position(qt))


def test_lumped_terms_are_validated(irb):
    with pytest.raises(DataError, match="lumped term"):
        PhysicsRobot(irb, None, compliance=[1], lumped=[(1, 0, 0)])  # link before the joint
    with pytest.raises(DataError, match="lumped term"):
        PhysicsRobot(irb, None, compliance=[1], lumped=[(2, 3, "m")])  # joint 3 is not compliant
    pr = PhysicsRobot(irb, None, compliance=[1], lumped=[(1, 2, "mz"), (1, 1, 0)], payload_kg=0.0)
    assert pr.physical_names == ["lumped_j2_l3_mz", "lumped_j2_l2_m", "compliance_j2"]
    with pytest.raises(DataError, match="mass table"):
        PhysicsRobot(irb, None, compliance=[1])
    with pytest.raises(DataError, match="refine_masses"):
        PhysicsRobot(irb, segment_inertials(irb, np.ones(6)), compliance=[1], lumped=True, refine_masses=True)
