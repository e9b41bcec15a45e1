"""Calibration of general chains: position, full pose and several markers, against the noise floor.

The twin's true robot is the nominal chain with errors in every joint frame
(all six components), the base (instrument frame) and the tool; measurements
carry Gaussian noise. The chain's own parameterisation (six errors per joint
frame, reduced to the structurally minimal set and then by the rank test) must
reach the noise floor on held-out poses; on the DH twins of the IRB 120 and
the UR10 it must be at least as accurate as the DH path.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import robocal.robots as catalog
from robocal.calibrate import GeometricCalibrator
from robocal.errors import DataError, IdentifiabilityWarning, ShapeError
from robocal.kinematics.chain import Chain
from robocal.kinematics.chain_robot import ChainRobot
from robocal.kinematics.frames import matrix_to_pose, pose_to_matrix
from robocal.simulate import make_twin, sample_joints

NOISE = 0.02  # mm per coordinate
ROT_NOISE = 2e-4  # rad per axis
MARKERS = np.array([[50.0, 0.0, 30.0], [0.0, 60.0, 40.0], [-40.0, -40.0, 20.0]])


def _true_chain(chain: Chain, seed: int) -> ChainRobot:
    rng = np.random.default_rng(seed)
    lay = chain.layout
    e = np.where(np.array(lay.units) == "mm", rng.normal(0, 0.5, lay.size), rng.normal(0, np.deg2rad(0.1), lay.size))
    e[lay.slice("base")] = [500.0, -200.0, 100.0, 0.1, -0.05, 0.3]
    e[lay.slice("tool")] = [10.0, -5.0, 80.0, 0.02, 0.01, 0.03]
    return ChainRobot(chain, e)


def _measure(true: ChainRobot, q, kind: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = true.fk(q)
    M = len(q)
    if kind == "position":
        return T[:, :3, 3] + rng.normal(0, NOISE, (M, 3))
    if kind == "pose":
        dR = pose_to_matrix(np.column_stack([np.zeros((M, 3)), rng.normal(0, ROT_NOISE, (M, 3))]))[:, :3, :3]
        Tm = T.copy()
        Tm[:, :3, :3] = dR @ T[:, :3, :3]
        Tm[:, :3, 3] += rng.normal(0, NOISE, (M, 3))
        return matrix_to_pose(Tm)
    pts = T[:, None, :3, 3] + np.einsum("mij,kj->mki", T[:, :3, :3], MARKERS)
    return (pts + rng.normal(0, NOISE, pts.shape)).reshape(M, -1)


def _rmse3(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(r.reshape(len(r), -1, 3) ** 2, axis=-1))))


@pytest.fixture(scope="module")
def ur10_chain():
    return Chain.from_serial(catalog.get("ur10"))


@pytest.mark.parametrize("kind", ["position", "pose", "markers"])
def test_chain_calibration_reaches_the_noise_floor(ur10_chain, kind):
    rb = catalog.get("ur10")
    true = _true_chain(ur10_chain, seed=0)
    qtr, qte = sample_joints(rb, 300, seed=1), sample_joints(rb, 300, seed=2)
    ytr, yte = _measure(true, qtr, kind, 3), _measure(true, qte, kind, 4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        g = GeometricCalibrator(ur10_chain, measurement=kind, n_markers=3).fit(qtr, ytr)
    r = g.residuals(qte, yte)
    floor = NOISE * np.sqrt(3)
    nominal = _rmse3(g.measurement_.difference(yte, g.predict_nominal(qte))[:, :3] if kind == "pose"
                     else yte - g.predict_nominal(qte))
    pos = r[:, :3] if kind == "pose" else r
    assert _rmse3(pos) <= 1.1 * floor, (kind, _rmse3(pos), floor)
    assert nominal > 10 * floor  # the errors were real
    if kind == "pose":
        rot = float(np.sqrt(np.mean(np.sum(r[:, 3:] ** 2, axis=1))))
        assert rot <= 1.1 * ROT_NOISE * np.sqrt(3)
    if kind == "markers":
        found = np.array([[g.extras_[f"marker{k + 1}_{c}"] for c in "xyz"] for k in range(3)])
        # offsets are in the identified tool frame: their pairwise distances are frame-free
        d_true = np.linalg.norm(MARKERS[:, None] - MARKERS[None], axis=-1)
        d_found = np.linalg.norm(found[:, None] - found[None], axis=-1)
        np.testing.assert_allclose(d_found, d_true, atol=0.05)


@pytest.mark.parametrize("name", ["abb_irb120", "ur10"])
def test_chain_parameterisation_at_least_as_accurate_as_dh(name):
    """On the DH twin (errors in DH parameters), the chain's errors fit as well, better conditioned."""
    rb = catalog.get(name)
    tw = make_twin(rb, measurement="position", dh_error_mm=0.5, dh_error_deg=0.2, noise_mm=NOISE, seed=5)
    qtr, qte = sample_joints(rb, 300, seed=6), sample_joints(rb, 300, seed=7)
    ytr, yte = tw.measure(qtr, seed=8), tw.measure(qte, seed=9)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        for par in ("dh", "chain"):
            # plain least squares from the nominal geometry: the conditioning of the minimal set there
            g = GeometricCalibrator(rb, measurement="position", parameterization=par, priors=False).fit(qtr, ytr)
            out[par] = (_rmse3(g.residuals(qte, yte)), g.identifiability_[0]["condition_number"], g.condition_number_)
    print(f"{name}: held-out RMSE, condition number at nominal, after re-linearisation: {out}")
    assert out["chain"][0] <= 1.02 * out["dh"][0], out
    assert out["chain"][0] <= 1.1 * NOISE * np.sqrt(3), out
    assert out["chain"][1] < 100, out  # the minimal chain set at the nominal geometry is well conditioned


def test_chain_calibration_save_load_roundtrip(ur10_chain, tmp_path):
    true = _true_chain(ur10_chain, seed=1)
    q = sample_joints(catalog.get("ur10"), 120, seed=3)
    y = _measure(true, q, "pose", 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        g = GeometricCalibrator(ur10_chain, measurement="pose", rotation_weight=50.0).fit(q, y)
    g.save(tmp_path / "cal.json")
    h = GeometricCalibrator.load(tmp_path / "cal.json")
    np.testing.assert_allclose(h.predict(q), g.predict(q), atol=1e-9)
    np.testing.assert_allclose(h.predict_nominal(q), g.predict_nominal(q), atol=1e-9)
    assert h.measurement_.rotation_weight == 50.0 and h.identified_ == g.identified_


def test_frame_measurements_bad_input(ur10_chain):
    rb = catalog.get("ur10")
    q = sample_joints(rb, 40, seed=0)
    with pytest.raises(DataError, match="orientation"):
        GeometricCalibrator(rb, measurement="pose", parameterization="dh").fit(q, np.zeros((40, 6)))
    with pytest.raises(DataError, match="n_markers"):
        GeometricCalibrator(ur10_chain, measurement="markers", n_markers=0).fit(q, np.zeros((40, 3)))
    with pytest.raises(ShapeError, match="markers"):
        GeometricCalibrator(ur10_chain, measurement="markers", n_markers=3).fit(q, np.zeros((40, 6)))
    with pytest.raises(DataError, match="rotation_weight"):
        GeometricCalibrator(ur10_chain, measurement="pose", rotation_weight=-1).fit(q, np.zeros((40, 6)))
    with pytest.raises(DataError, match="parameterization"):
        GeometricCalibrator(rb, measurement="position", parameterization="pox").fit(q, np.zeros((40, 3)))


# ---------------------------------------------------------------- through a URDF file and the CLI
ARM_URDF = Path(__file__).resolve().parents[1] / "kinematics"


@pytest.fixture(scope="module")
def arm_urdf(tmp_path_factory):
    import sys

    sys.path.insert(0, str(ARM_URDF))
    from test_urdf import ARM  # the test arm: tilted axes, rpy origins, fixed joints, a prismatic joint

    p = tmp_path_factory.mktemp("urdf") / "arm.urdf"
    p.write_text(ARM)
    return p


@pytest.mark.parametrize("kind", ["position", "pose", "markers"])
def test_urdf_twin_calibrates_to_the_noise_floor(arm_urdf, tmp_path, kind):
    """simulate from a URDF (errors in every joint origin), calibrate through the CLI, held out."""
    pytest.importorskip("yourdfpy")
    from typer.testing import CliRunner

    from robocal.cli import app

    run = CliRunner()
    r = run.invoke(app, ["simulate", "--robot", str(arm_urdf), "--measurement", kind, "--n", "400",
                         "--noise-mm", str(NOISE), "--out", str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    r = run.invoke(app, ["calibrate", str(tmp_path / "sim" / "data.csv"), "--robot", str(arm_urdf),
                         "--measurement", kind, "--out", str(tmp_path / "cal")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    import json

    res = json.loads((tmp_path / "cal" / "results.json").read_text())
    assert res["config"]["parameterization"] == "chain"
    floor = NOISE * np.sqrt(3)
    assert res["held_out"]["calibrated"]["rmse"] <= 1.1 * floor, res["held_out"]
    assert res["held_out"]["nominal"]["rmse"] > 5 * floor


def test_marker_columns_must_match_markers(arm_urdf, tmp_path):
    pytest.importorskip("yourdfpy")
    from typer.testing import CliRunner

    from robocal.cli import app

    run = CliRunner()
    r = run.invoke(app, ["simulate", "--robot", str(arm_urdf), "--measurement", "markers", "--n", "50",
                         "--out", str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    r = run.invoke(app, ["calibrate", str(tmp_path / "sim" / "data.csv"), "--robot", str(arm_urdf),
                         "--measurement", "markers", "--markers", "2", "--out", str(tmp_path / "cal")],
                   env={"COLUMNS": "200"})
    assert r.exit_code == 2
    assert "--markers 2 needs columns" in r.output and "Pass --markers 3" in r.output
