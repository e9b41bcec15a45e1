"""Mimic joints and joint coupling through calibration, simulation, IK and export (issue 25, items 2 and 3).

* A telescopic-column URDF (tests/kinematics/test_mimic.py) calibrates to the
  noise floor on a twin, through the API and through ``robocal simulate`` /
  ``robocal calibrate``; ``export_urdf`` writes the mimic tags back.
* A coupled twin (FANUC's ``q3_kin = q3 + q2``) calibrated on controller joints
  equals the uncoupled robot calibrated on the converted joints: the same
  identified parameters and predictions, on the DH path and the chain path.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import robocal.robots as catalog
from robocal.calibrate import GeometricCalibrator
from robocal.calibrate.export import export_dh, export_ur_params, export_urdf, urdf_text
from robocal.errors import DataError, IdentifiabilityWarning
from robocal.kinematics import Chain
from robocal.kinematics.chain_robot import ChainRobot
from robocal.kinematics.robotfile import load_robot_file
from robocal.simulate import make_twin, sample_joints

pytest.importorskip("yourdfpy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "kinematics"))
from test_mimic import column_urdf, demimic  # noqa: E402 (the telescopic column)

from robocal.kinematics.urdf import load_urdf  # noqa: E402

NOISE = 0.02  # mm per coordinate


def _rmse3(r):
    return float(np.sqrt(np.mean(np.sum(np.asarray(r).reshape(-1, 3) ** 2, axis=1))))


def fanuc(n: int = 6) -> np.ndarray:
    C = np.eye(n)
    C[2, 1] = 1.0  # q3_kin = q3 + q2
    return C


@pytest.fixture(scope="module")
def column_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("urdf") / "column.urdf"
    p.write_text(column_urdf())
    return p


def _true_column(chain, seed):
    rng = np.random.default_rng(seed)
    lay = chain.layout
    e = np.where(np.array(lay.units) == "mm", rng.normal(0, 0.5, lay.size), rng.normal(0, np.deg2rad(0.1), lay.size))
    e[lay.slice("base")] = [800.0, -300.0, 50.0, 0.05, -0.02, 0.4]
    return ChainRobot(chain, e)


# ---------------------------------------------------------------------------------------------- mimic joints
def test_mimic_column_calibrates_to_the_noise_floor(column_file):
    chain = load_urdf(column_file)
    true = _true_column(chain, 11)
    qtr, qte = sample_joints(chain, 400, seed=1), sample_joints(chain, 400, seed=2)
    assert qtr.shape == (400, 4)
    rng = np.random.default_rng(3)
    ytr = true.position(qtr) + rng.normal(0, NOISE, (400, 3))
    yte = true.position(qte) + rng.normal(0, NOISE, (400, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)  # the two column stages' tilts act as one
        g = GeometricCalibrator(chain, measurement="position").fit(qtr, ytr)
    floor = NOISE * np.sqrt(3)
    held = _rmse3(g.residuals(qte, yte))
    assert held <= 1.1 * floor, (held, floor)
    nominal = _rmse3(yte - g.robot_nominal_.from_param_vector(np.zeros(chain.n_params)).position(qte))
    assert nominal > 10 * floor
    # mimic frames carry their own parameters and some are identified
    assert any(n.startswith(("lift2_", "elbow_")) for n in g.identified_)
    # the calibrated model predicts like the true one at the controller joints
    assert np.abs(g.predict(qte) - true.position(qte)).max() < 10 * NOISE


def test_mimic_urdf_through_simulate_and_calibrate_cli(column_file, tmp_path):
    from typer.testing import CliRunner

    from robocal.cli import app

    run = CliRunner()
    r = run.invoke(app, ["simulate", "--robot", str(column_file), "--measurement", "position", "--n", "400",
                         "--noise-mm", str(NOISE), "--out", str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    head = (tmp_path / "sim" / "data.csv").read_text().splitlines()[0].split(",")
    assert head[:5] == ["q1", "q2", "q3", "q4", "x"]  # one column per independent joint
    truth = json.loads((tmp_path / "sim" / "data_truth.json").read_text())
    assert "lift2_x" in truth["true_errors"] and "elbow_rz" in truth["true_errors"]
    r = run.invoke(app, ["calibrate", str(tmp_path / "sim" / "data.csv"), "--robot", str(column_file),
                         "--measurement", "position", "--out", str(tmp_path / "cal")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "cal" / "results.json").read_text())
    floor = NOISE * np.sqrt(3)
    assert res["held_out"]["calibrated"]["rmse"] <= 1.1 * floor, res["held_out"]
    # and the calibration exports as a URDF with the mimic tags
    r = run.invoke(app, ["export", str(tmp_path / "cal"), "--format", "urdf", "--out", str(tmp_path / "cal.urdf")])
    assert r.exit_code == 0, r.output
    text = (tmp_path / "cal.urdf").read_text()
    assert text.count('<mimic joint="lift1"') == 1 and text.count('<mimic joint="shoulder"') == 1
    assert load_urdf(tmp_path / "cal.urdf").mimic == load_urdf(column_file).mimic


@pytest.mark.parametrize("source", [False, None])
def test_export_urdf_round_trips_the_mimic_tags(column_file, tmp_path, source):
    chain = load_urdf(column_file)
    p = np.random.default_rng(5).normal(0, 1, chain.n_params) * np.where(chain.layout.is_angle, 0.002, 0.3)
    cal = chain.with_errors(p)
    out = export_urdf(cal, tmp_path / "c.urdf", source_urdf=source)
    text = out.read_text()
    assert text.count("<mimic ") == 2
    assert '<mimic joint="shoulder" multiplier="-0.5" offset="0.1"/>' in text
    back = load_urdf(out, tip_link="tool0")  # from the root: the calibrated base is a world joint
    assert back.mimic == chain.mimic and back.n_joints == 4
    q = sample_joints(chain, 100, seed=6)
    np.testing.assert_allclose(back.fk(q), cal.fk(q), atol=1e-6)  # URDF numbers are written to ~1e-12 m
    # a prismatic mimic of a revolute joint: multiplier and offset back in metres
    mim = {"lift2": ("yaw", 0.02, 0.01), "elbow": ("shoulder", -0.5, 0.1)}
    c2 = load_urdf(column_urdf(mimics=mim))
    t2 = urdf_text(c2, source_urdf=False)
    assert '<mimic joint="yaw" multiplier="0.02" offset="0.01"/>' in t2
    assert load_urdf(t2).mimic == c2.mimic
    with pytest.raises(DataError, match="no mimic joints"):
        export_dh(cal, tmp_path / "c_dh.yaml")


# ---------------------------------------------------------------------------------------------- coupling
@pytest.mark.parametrize("par", ["dh", "chain"])
def test_coupled_twin_on_controller_joints_equals_the_converted_joints(par, tmp_path):
    rb = catalog.get("abb_irb120")
    C = fanuc()
    rc = rb.replace(coupling=C)
    tw_c = make_twin(rc, measurement="position", dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=NOISE, seed=5)
    tw_u = make_twin(rb, measurement="position", dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=NOISE, seed=5)
    lim = rb.limits * 0.45  # q2 + q3 stays inside the joint range
    rng = np.random.default_rng(6)
    qtr = rng.uniform(lim[:, 0], lim[:, 1], (250, 6))
    qte = rng.uniform(lim[:, 0], lim[:, 1], (100, 6))
    ytr = tw_c.measure(qtr, seed=8)
    np.testing.assert_allclose(ytr, tw_u.measure(qtr @ C.T, seed=8), atol=1e-9)  # the twin speaks controller joints
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        gc = GeometricCalibrator(rc, measurement="position", parameterization=par).fit(qtr, ytr)
        gu = GeometricCalibrator(rb, measurement="position", parameterization=par).fit(qtr @ C.T, ytr)
    assert gc.identified_ == gu.identified_
    np.testing.assert_allclose(gc.theta_, gu.theta_, atol=1e-9, rtol=0)
    np.testing.assert_allclose(gc.predict(qte), gu.predict(qte @ C.T), atol=1e-9, rtol=0)
    assert _rmse3(gc.predict(qte) - tw_c.true_values(qte)) < 3 * NOISE
    # the saved calibration keeps the coupling
    from robocal.calibrate import load_calibration

    gc.save(tmp_path / "c.json")
    back = load_calibration(tmp_path / "c.json")
    np.testing.assert_allclose(back.predict(qte), gc.predict(qte), atol=1e-9)


def test_coupled_robot_ik_and_exports_speak_controller_joints(tmp_path):
    from robocal.kinematics.ik import ik_dls

    rc = catalog.get("abb_irb120").replace(coupling=fanuc(), tool=[0.0, 0.0, 50.0])
    q = sample_joints(rc, 20, seed=9) * 0.4
    T = rc.fk(q)
    qi = ik_dls(rc, T, q0=q + 0.05)
    qi = qi[0] if isinstance(qi, tuple) else qi
    np.testing.assert_allclose(rc.fk(qi), T, atol=1e-6)  # controller joints that reach the targets
    # a DH file keeps the matrix; the URDF says its joints are kinematic ones
    p = export_dh(Chain.from_serial(rc), tmp_path / "c.yaml")
    back = load_robot_file(p)
    np.testing.assert_array_equal(back.coupling, fanuc())
    np.testing.assert_allclose(back.fk(q), rc.fk(q), atol=1e-6)
    with pytest.warns(UserWarning, match="URDF has no joint coupling"):
        text = urdf_text(rc, source_urdf=False)
    assert "KINEMATIC joints" in text
    np.testing.assert_allclose(load_urdf(text).fk(q @ fanuc().T), rc.fk(q), atol=1e-6)
    with pytest.raises(DataError, match="no joint coupling or mimic joints"):
        export_ur_params(catalog.get("ur10").replace(coupling=np.eye(6) + 0.1 * np.eye(6, k=-1)), tmp_path / "ur.yaml")


def test_coupled_robot_file_through_simulate_calibrate_and_plan_cli(tmp_path):
    """A DH robot file with ``coupling``: every command reads and writes controller joints."""
    from typer.testing import CliRunner

    from robocal.cli import app
    from robocal.kinematics.robotfile import save_robot_file

    rc = catalog.get("abb_irb120").replace(coupling=fanuc(), limits=catalog.get("abb_irb120").limits * 0.45)
    f = save_robot_file(rc, tmp_path / "coupled.yaml")
    run = CliRunner()
    r = run.invoke(app, ["simulate", "--robot", str(f), "--n", "300", "--noise-mm", str(NOISE),
                         "--out", str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "sim" / "data_truth.json").read_text())
    np.testing.assert_array_equal(truth["coupling"], fanuc())
    # the measured points are the coupled twin's at the written (controller) joints
    import csv

    rows = list(csv.DictReader((tmp_path / "sim" / "data.csv").open()))
    q = np.deg2rad([[float(rw[f"q{i + 1}"]) for i in range(6)] for rw in rows])
    xyz_nom = np.array([[float(rw[c]) for c in ("x_nom", "y_nom", "z_nom")] for rw in rows])
    np.testing.assert_allclose(xyz_nom, rc.position(q), atol=1e-6)
    r = run.invoke(app, ["calibrate", str(tmp_path / "sim" / "data.csv"), "--robot", str(f),
                         "--measurement", "position", "--out", str(tmp_path / "cal")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "cal" / "results.json").read_text())
    assert res["held_out"]["calibrated"]["rmse"] <= 1.2 * NOISE * np.sqrt(3), res["held_out"]
    assert res["held_out"]["nominal"]["rmse"] > 10 * NOISE
    r = run.invoke(app, ["plan", "--robot", str(f), "--n", "40", "--candidates", "400",
                         "--out", str(tmp_path / "plan")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output


def test_twin_gravity_acts_on_kinematic_joints_and_physics_refuses_clearly(column_file):
    rb = catalog.get("abb_irb120")
    C = fanuc()
    kw = dict(measurement="position", compliance=2e-6, payload_kg=5.0, backlash=1e-5, noise_mm=0.0, seed=3)
    tw_c, tw_u = make_twin(rb.replace(coupling=C), **kw), make_twin(rb, **kw)
    q = sample_joints(rb, 50, seed=4) * 0.45
    np.testing.assert_allclose(tw_c.gravity_torques(q), tw_u.gravity_torques(q @ C.T), atol=1e-12)
    np.testing.assert_allclose(tw_c.true_values(q), tw_u.true_values(q @ C.T), atol=1e-9)
    assert np.abs(tw_u.joint_deviation(q @ C.T)).max() > 1e-5  # the effect is there
    # the physics model (compliance in the fit) is not built for coupled or mimic robots: a clear error
    with pytest.raises(DataError, match="not modelled for a robot with joint coupling"):
        GeometricCalibrator(rb.replace(coupling=C), measurement="position", compliance=True, payload_kg=0.0,
                            link_masses=np.ones(6)).fit(q, tw_c.true_values(q))
    chain = load_urdf(column_file)
    qc = sample_joints(chain, 60, seed=5)
    with pytest.raises(DataError, match="not modelled for a robot with mimic joints"):
        GeometricCalibrator(chain, measurement="position", compliance=True, payload_kg=0.0,
                            link_masses=np.ones(4)).fit(qc, chain.position(qc))
